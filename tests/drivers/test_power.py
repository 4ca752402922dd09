"""Power board codec, energy curve and backend driver (against a recording fake bus)."""

from __future__ import annotations

import asyncio
import logging

import pytest

from seabotd.config import PowerConfig
from seabotd.drivers.power import (
    LIPO_OCV_CURVE,
    TRANSFER_ATTEMPTS,
    PowerBoard,
    cell_voltage_from_soc,
    decode_voltages,
    decode_wakeup,
    encode_voltages,
    encode_wakeup,
    implausible_voltages,
    remaining_energy_wh,
    soc_from_cell_voltage,
)
from seabotd.errors import DeviceIOError, DeviceTimeout, ProtocolError
from tests.conftest import RunVirtual


class FakeBus:
    """Records writes; answers reads from a dict of (register, length) -> bytes."""

    def __init__(self, replies: dict[tuple[int, int], bytes] | None = None) -> None:
        self.writes: list[tuple[int, int, bytes]] = []
        self.reads: list[tuple[int, int, int]] = []
        self.replies = replies or {}

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        self.writes.append((address, register, data))

    async def read(self, address: int, register: int, length: int) -> bytes:
        self.reads.append((address, register, length))
        return self.replies[(register, length)]


class HangingBus(FakeBus):
    async def read(self, address: int, register: int, length: int) -> bytes:
        await asyncio.sleep(10.0)
        return bytes(length)


# ---------------------------------------------------------------- codec


def test_decode_voltages_hand_computed() -> None:
    # 710 = 0x02C6, 768 = 0x0300, 1023 = 0x03FF, 640 = 0x0280 counts of 1/64 V
    block = bytes([0xC6, 0x02, 0x00, 0x03, 0xFF, 0x03, 0x80, 0x02])
    assert decode_voltages(block) == (11.09375, 12.0, 15.984375, 10.0)
    assert encode_voltages((11.09375, 12.0, 15.984375, 10.0)) == block
    assert encode_voltages((11.1, 12.0, 99.0, -1.0)) == bytes(
        [0xC6, 0x02, 0x00, 0x03, 0xFF, 0x03, 0x00, 0x00]
    )


def test_decode_voltages_refuses_bad_blocks() -> None:
    with pytest.raises(ProtocolError, match="7 bytes"):
        decode_voltages(bytes(7))
    with pytest.raises(ProtocolError, match="pack 3 count 0x0400"):
        decode_voltages(bytes([0, 0, 0, 0, 0x00, 0x04, 0, 0]))


def test_encode_wakeup_hand_computed_and_range_checked() -> None:
    assert encode_wakeup(0) == b"\x00\x00\x00"
    assert encode_wakeup(3725) == bytes([1, 2, 5])  # 1 h 2 min 5 s
    assert encode_wakeup(86_399) == bytes([23, 59, 59])
    top = 255 * 3600 + 59 * 60 + 59
    assert encode_wakeup(top) == bytes([255, 59, 59])
    assert decode_wakeup(bytes([1, 2, 5])) == 3725
    for bad in (-1, top + 1):
        with pytest.raises(ValueError, match="outside"):
            encode_wakeup(bad)
    with pytest.raises(ValueError, match="whole seconds"):
        encode_wakeup(1.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        decode_wakeup(bytes([0, 60, 0]))


def test_energy_curve_anchors_and_interpolation() -> None:
    assert LIPO_OCV_CURVE[0] == (3.30, 0.0) and LIPO_OCV_CURVE[-1] == (4.20, 1.0)
    assert remaining_energy_wh(12.6, 3, 226.0) == pytest.approx(226.0)  # 4.2 V/cell full
    assert remaining_energy_wh(11.1, 3, 226.0) == pytest.approx(113.0)  # 3.7 V nominal 50 %
    assert remaining_energy_wh(9.9, 3, 226.0) == pytest.approx(0.0, abs=1e-9)  # 3.3 V empty
    assert remaining_energy_wh(9.0, 3, 226.0) == 0.0
    assert remaining_energy_wh(13.0, 3, 226.0) == 226.0
    # 3.65 V/cell: halfway between (3.60, 25 %) and (3.70, 50 %)
    assert remaining_energy_wh(10.95, 3, 200.0) == pytest.approx(75.0)
    assert remaining_energy_wh(14.6, 4, 100.0) == pytest.approx(37.5)  # 3.65 V x 4
    volts = [3.3 + 0.01 * i for i in range(91)]
    socs = [soc_from_cell_voltage(v) for v in volts]
    assert socs == sorted(socs)
    for soc in (0.0, 0.05, 0.3, 0.5, 0.7, 0.99, 1.0):
        assert soc_from_cell_voltage(cell_voltage_from_soc(soc)) == pytest.approx(soc)
    with pytest.raises(ValueError):
        remaining_energy_wh(11.1, 0, 226.0)
    with pytest.raises(ValueError):
        remaining_energy_wh(float("nan"), 3, 226.0)


def test_implausible_voltages_scale_with_cells() -> None:
    assert implausible_voltages((6.0, 13.0, 11.1, 12.6), 3) is None
    assert implausible_voltages((11.0, 13.02, 11.1, 12.6), 3) == (
        "pack 2 reads 13.02 V, outside 6.00..13.00 V"
    )
    assert implausible_voltages((11.0, 11.0, 11.0, 5.98), 3) is not None
    assert implausible_voltages((17.3, 8.0, 15.0, 16.0), 4) is None
    assert implausible_voltages((17.4, 15.0, 15.0, 15.0), 4) is not None
    assert implausible_voltages((12.0, 15.0, 15.0, 15.0), 4) is None
    assert implausible_voltages((7.9, 15.0, 15.0, 15.0), 4) is not None


# ---------------------------------------------------------------- backend


def test_backend_writes_the_register_map(run_virtual: RunVirtual) -> None:
    bus = FakeBus()
    board = PowerBoard(bus, PowerConfig())

    async def main() -> None:
        await board.set_watchdog(30)
        await board.request_sleep(3725, 10)
        await board.flash(3)
        await board.led(False)

    run_virtual(main())
    assert bus.writes == [
        (0x39, 0x07, b"\x1e"),
        (0x39, 0x03, bytes([1, 2, 5])),
        (0x39, 0x06, b"\x0a"),
        (0x39, 0x00, b"\x02"),
        (0x39, 0x02, b"\x03"),
        (0x39, 0x01, b"\x01"),
        (0x39, 0x01, b"\x00"),
    ]

    async def bad() -> None:
        for call in (
            board.set_watchdog(0),
            board.set_watchdog(256),
            board.request_sleep(10, 256),
            board.request_sleep(-5, 1),
            board.flash(300),
        ):
            with pytest.raises(ValueError):
                await call

    run_virtual(bad())
    assert len(bus.writes) == 7


def test_backend_reads_and_checks_the_version(
    run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    block = bytes([0xC6, 0x02, 0x00, 0x03, 0xC6, 0x02, 0x80, 0x02])
    bus = FakeBus({(0x00, 8): block, (0xC0, 1): b"\x09"})
    board = PowerBoard(bus, PowerConfig())

    async def main() -> None:
        assert await board.read_voltages() == (11.09375, 12.0, 11.09375, 10.0)
        assert await board.sample() == (block, 0x09)
        with caplog.at_level(logging.WARNING, logger="seabotd.power"):
            assert await board.check_version() == 0x09
            assert not caplog.records
            bus.replies[(0xC0, 1)] = b"\x0a"
            assert await board.check_version() == 0x0A
            assert "firmware 0x0a" in caplog.records[0].getMessage()

    run_virtual(main())
    assert bus.reads[:3] == [(0x39, 0x00, 8), (0x39, 0x00, 8), (0x39, 0xC0, 1)]


def test_backend_short_read_and_timeout(run_virtual: RunVirtual) -> None:
    bus = FakeBus({(0x00, 8): bytes(6)})

    async def main() -> None:
        with pytest.raises(ProtocolError, match="gave 6 bytes"):
            await PowerBoard(bus, PowerConfig()).read_block()
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        with pytest.raises(DeviceTimeout):
            await PowerBoard(HangingBus(), PowerConfig(timeout_s=0.5)).read_block()
        assert loop.time() - t0 == pytest.approx(0.5)

    run_virtual(main())


class FlakyBus(FakeBus):
    """NACKs the transfers whose ordinal number (from 0) is in `nacked`."""

    def __init__(self, replies: dict[tuple[int, int], bytes], nacked: set[int]) -> None:
        super().__init__(replies)
        self.nacked = nacked
        self.count = 0

    def _maybe_nack(self) -> None:
        n, self.count = self.count, self.count + 1
        if n in self.nacked:
            raise DeviceIOError(f"I2C 0x39: transfer {n} NACKed")

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        self._maybe_nack()
        await super().write(address, register, data)

    async def read(self, address: int, register: int, length: int) -> bytes:
        self._maybe_nack()
        return await super().read(address, register, length)


def test_backend_retries_a_failed_transfer(run_virtual: RunVirtual) -> None:
    """A NACK is tried again at once, up to TRANSFER_ATTEMPTS in all; the third NACK in a
    row of one transfer is the board's failure."""
    block = bytes([0xC6, 0x02, 0x00, 0x03, 0xC6, 0x02, 0x80, 0x02])
    replies = {(0x00, 8): block, (0xC0, 1): b"\x09"}
    bus = FlakyBus(replies, nacked={0, 2, 3})
    board = PowerBoard(bus, PowerConfig())

    async def main() -> None:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        # block: 0 NACK, 1 read; version: 2, 3 NACK, 4 read.
        assert await board.sample() == (block, 0x09)
        assert loop.time() == t0  # no wait between attempts
        assert board.recovered == 2
        await board.set_watchdog(30)  # 5: written
        assert bus.writes == [(0x39, 0x07, b"\x1e")]
        bus.nacked = set(range(6, 6 + TRANSFER_ATTEMPTS))
        with pytest.raises(DeviceIOError, match=f"transfer {5 + TRANSFER_ATTEMPTS} NACKed"):
            await board.read_block()
        assert board.recovered == 2

    run_virtual(main())
    assert bus.reads == [(0x39, 0x00, 8), (0x39, 0xC0, 1)]


def test_backend_does_not_retry_a_reply_that_breaks_the_protocol(
    run_virtual: RunVirtual,
) -> None:
    bus = FakeBus({(0x00, 8): bytes(6)})
    board = PowerBoard(bus, PowerConfig())

    async def main() -> None:
        with pytest.raises(ProtocolError, match="gave 6 bytes"):
            await board.read_block()

    run_virtual(main())
    assert len(bus.reads) == 1 and board.recovered == 0
