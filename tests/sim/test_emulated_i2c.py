"""The emulated I2C bus: routing, NACK mapping, statistics, physics hook."""

from __future__ import annotations

import pytest

from seabotd.errors import DeviceIOError
from seabotd.sim.i2c import NACK_ERRNO, EmulatedI2CBus, NackError, sized_reply


class Echo:
    def __init__(self) -> None:
        self.writes: list[tuple[int, bytes]] = []

    def write(self, register: int, data: bytes) -> None:
        if register == 0xFF:
            raise NackError()
        self.writes.append((register, data))

    def read(self, register: int, length: int) -> bytes:
        if register == 0xFF:
            raise NackError()
        return bytes([register] * length)


async def test_routes_transfers_and_calls_the_hook_first() -> None:
    echo = Echo()
    events: list[str] = []
    bus = EmulatedI2CBus({0x10: echo}, before_transfer=lambda: events.append("tick"))
    await bus.write(0x10, 0x1E)
    await bus.write(0x10, 0x02, b"\x01\x02")
    assert await bus.read(0x10, 0x07, 3) == b"\x07\x07\x07"
    assert echo.writes == [(0x1E, b""), (0x02, b"\x01\x02")]
    assert events == ["tick"] * 3
    stats = bus.statistics()
    assert (stats.transfers, stats.writes, stats.reads, stats.nacks) == (3, 2, 1, 0)


async def test_nacks_become_device_io_errors_and_are_counted() -> None:
    bus = EmulatedI2CBus({0x10: Echo()})
    with pytest.raises(DeviceIOError, match="0x11"):
        await bus.write(0x11, 0x00)
    with pytest.raises(DeviceIOError, match="0x11"):
        await bus.read(0x11, 0x00, 1)
    with pytest.raises(DeviceIOError, match="0x10") as info:
        await bus.read(0x10, 0xFF, 1)
    assert isinstance(info.value.__cause__, NackError)
    with pytest.raises(DeviceIOError):
        await bus.write(0x10, 0xFF, b"\x00")
    assert bus.statistics().nacks == 4
    assert bus.statistics().transfers == 4


def test_nack_error_is_an_os_error_with_eremoteio() -> None:
    err = NackError("x")
    assert isinstance(err, OSError)
    assert err.errno == NACK_ERRNO == 121


def test_sized_reply_pads_and_truncates() -> None:
    assert sized_reply(b"\x01\x02", 2) == b"\x01\x02"
    assert sized_reply(b"\x01\x02", 4) == b"\x01\x02\x00\x00"
    assert sized_reply(b"\x01\x02", 1) == b"\x01"
