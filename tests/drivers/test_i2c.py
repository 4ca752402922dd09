"""The I2C seam's shared frontend parts, and the smbus2 backend over a fake SMBus."""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import pytest

from seabotd.bus import Bus
from seabotd.drivers.i2c import (
    HealthReporter,
    I2CRouter,
    LateI2CBus,
    RetryingI2C,
    Smbus2Bus,
    Ticker,
)
from seabotd.errors import DeviceIOError, DeviceTimeout
from seabotd.messages import DeviceHealth
from tests.conftest import RunVirtual


def test_health_is_published_and_logged_on_change_only(caplog: pytest.LogCaptureFixture) -> None:
    bus = Bus()
    sub = bus.subscribe(DeviceHealth)
    health = HealthReporter(bus, "pressure", logging.getLogger("seabotd.test"))
    assert health.healthy is None
    with caplog.at_level(logging.INFO, logger="seabotd.test"):
        health.up(1.0)
        health.up(1.2)
        health.down(2.0, "NACK")
        health.down(2.2, "NACK again")
        health.down(2.4, "timeout")
        health.up(3.0)
        health.up(3.2)
    got = [(m.time_s, m.device, m.healthy, m.reason) for m in sub.drain()]
    assert got == [
        (1.0, "pressure", True, "ok"),
        (2.0, "pressure", False, "NACK"),
        (3.0, "pressure", True, "ok"),
    ]
    assert [(r.levelname, r.getMessage()) for r in caplog.records] == [
        ("INFO", "pressure available"),
        ("WARNING", "pressure unavailable: NACK"),
        ("INFO", "pressure back"),
    ]


def test_a_flapping_device_logs_its_outages_once_a_minute_and_publishes_all(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """Down and up every second for 150 s (a loose connector), then down for good: every
    change is published, but the log says the first outage, then one line a minute with
    the count of those in between, and the outage for good within a minute of it."""
    bus = Bus()
    sub = bus.subscribe(DeviceHealth, maxsize=10_000)
    health = HealthReporter(bus, "pressure", logging.getLogger("seabotd.test"))
    with caplog.at_level(logging.WARNING, logger="seabotd.test"):
        health.up(0.0)
        for k in range(150):
            health.down(k + 1.0, "NACK")
            health.up(k + 1.5)
        for k in range(151, 240):
            health.down(float(k), "NACK")  # the frontend says so each failed period
    published = sub.drain()
    assert sum(not m.healthy for m in published) == 151
    lines = [r.getMessage() for r in caplog.records]
    assert lines == [
        "pressure unavailable: NACK",
        "pressure unavailable: NACK (down 59 more times in the last 60 s)",
        "pressure unavailable: NACK (down 59 more times in the last 60 s)",
        "pressure still unavailable: NACK (down 30 more times in the last 60 s)",
    ]


def test_a_flapping_device_that_comes_back_for_good_says_how_often_it_went_down(
    caplog: pytest.LogCaptureFixture,
) -> None:
    bus = Bus()
    health = HealthReporter(bus, "imu", logging.getLogger("seabotd.test"))
    with caplog.at_level(logging.WARNING, logger="seabotd.test"):
        health.up(0.0)
        for t in (1.0, 10.0, 20.0):
            health.down(t, "timeout")
            health.up(t + 1.0)
        health.down(62.0, "timeout")
        health.up(70.0)  # and it stays up
    assert [r.getMessage() for r in caplog.records] == [
        "imu unavailable: timeout",
        "imu unavailable: timeout (down 2 more times in the last 61 s)",
    ]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="seabotd.test"):
        health.down(80.0, "timeout")
        health.up(130.0)
    assert [r.getMessage() for r in caplog.records] == [
        "imu back; it went down 1 more times in 68 s",
    ]


def test_first_outcome_down_is_published() -> None:
    bus = Bus()
    health = HealthReporter(bus, "piston", logging.getLogger("seabotd.test"))
    health.down(0.0, "absent")
    assert bus.latest(DeviceHealth) == DeviceHealth(0.0, "piston", False, "absent")


def test_ticker_is_drift_free_and_skips_missed_slots(run_virtual: RunVirtual) -> None:
    async def main() -> list[float]:
        loop = asyncio.get_running_loop()
        ticker = Ticker(0.2, loop)
        times = []
        for i in range(12):
            await asyncio.sleep(0.05 if i != 5 else 0.45)  # work; one cycle overruns
            times.append(await ticker.wait_next())
            assert loop.time() == pytest.approx(times[-1])
        return times

    times = run_virtual(main())
    expected = [0.2 * k for k in (1, 2, 3, 4, 5, 8, 9, 10, 11, 12, 13, 14)]
    assert times == pytest.approx(expected, abs=1e-9)


def test_ticker_refuses_a_zero_period() -> None:
    loop = asyncio.new_event_loop()
    try:
        with pytest.raises(ValueError):
            Ticker(0.0, loop)
    finally:
        loop.close()


class FakeSMBus:
    instances: list[FakeSMBus] = []  # noqa: RUF012

    def __init__(self, bus: Any) -> None:
        self.bus = bus
        self.calls: list[tuple[Any, ...]] = []
        self.fail = False
        FakeSMBus.instances.append(self)

    def _maybe_fail(self) -> None:
        if self.fail:
            raise OSError(121, "Remote I/O error")

    def write_byte(self, address: int, value: int) -> None:
        self._maybe_fail()
        self.calls.append(("write_byte", address, value))

    def write_i2c_block_data(self, address: int, register: int, data: list[int]) -> None:
        self._maybe_fail()
        self.calls.append(("write_block", address, register, data))

    def read_i2c_block_data(self, address: int, register: int, length: int) -> list[int]:
        self._maybe_fail()
        self.calls.append(("read_block", address, register, length))
        return list(range(length))

    def close(self) -> None:
        self.calls.append(("close",))


async def test_smbus2_backend_maps_calls_and_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    import smbus2

    monkeypatch.setattr(smbus2, "SMBus", FakeSMBus)
    bus = Smbus2Bus(1)
    fake = FakeSMBus.instances[-1]
    assert fake.bus == 1
    await bus.write(0x77, 0x1E)
    await bus.write(0x38, 0x10, b"\x58\x09")
    assert await bus.read(0x77, 0x00, 3) == b"\x00\x01\x02"
    assert fake.calls == [
        ("write_byte", 0x77, 0x1E),
        ("write_block", 0x38, 0x10, [0x58, 0x09]),
        ("read_block", 0x77, 0x00, 3),
    ]
    fake.fail = True
    with pytest.raises(DeviceIOError, match="0x77"):
        await bus.write(0x77, 0x48)
    with pytest.raises(DeviceIOError, match="0x38"):
        await bus.read(0x38, 0x00, 6)
    bus.close()
    assert fake.calls[-1] == ("close",)


def test_the_router_sends_each_address_to_its_bus(run_virtual: RunVirtual) -> None:
    seen: list[tuple[str, int]] = []

    class Recording:
        def __init__(self, name: str) -> None:
            self.name = name

        async def write(self, address: int, register: int, data: bytes = b"") -> None:
            seen.append((self.name, address))

        async def read(self, address: int, register: int, length: int) -> bytes:
            seen.append((self.name, address))
            return bytes(length)

    router = I2CRouter({0x45: Recording("real")}, Recording("sim"))

    async def scenario() -> None:
        await router.write(0x45, 0x1E)
        await router.read(0x77, 0xA2, 2)
        await router.read(0x45, 0x00, 3)

    run_virtual(scenario())
    assert seen == [("real", 0x45), ("sim", 0x77), ("real", 0x45)]


def test_a_bus_missing_at_start_fails_each_transfer_then_opens_when_it_appears(
    run_virtual: RunVirtual, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No /dev/i2c-1 yet (the module not loaded): each transfer fails with why, the bus
    is tried again at most every second, and used once it opens."""
    import smbus2

    opened: list[float] = []
    present = [False]

    def open_bus(bus: int | str) -> FakeSMBus:
        opened.append(asyncio.get_running_loop().time())
        if not present[0]:
            raise FileNotFoundError(2, "No such file or directory")
        return FakeSMBus(bus)

    monkeypatch.setattr(smbus2, "SMBus", open_bus)

    async def scenario() -> bytes:
        bus = LateI2CBus("/dev/i2c-1")
        for _ in range(3):  # one attempt, then the same reason without trying again
            with pytest.raises(DeviceIOError, match="cannot open I2C bus '/dev/i2c-1'"):
                await bus.write(0x77, 0x1E)
        assert opened == [0.0]
        present[0] = True
        await asyncio.sleep(0.5)
        with pytest.raises(DeviceIOError):
            await bus.read(0x77, 0x00, 3)
        await asyncio.sleep(0.5)
        data = await bus.read(0x77, 0x00, 3)
        assert opened == [0.0, 1.0]
        bus.close()
        return data

    assert run_virtual(scenario()) == b"\x00\x01\x02"


class _Failing:
    """Fails each transfer with the next of `errors` (None: answers), recording it."""

    def __init__(self, *errors: Exception | None) -> None:
        self.errors = list(errors)
        self.calls: list[tuple[str, int]] = []

    def _next(self, what: str, register: int) -> None:
        self.calls.append((what, register))
        error = self.errors.pop(0) if self.errors else None
        if error is not None:
            raise error

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        self._next("write", register)

    async def read(self, address: int, register: int, length: int) -> bytes:
        self._next("read", register)
        return bytes(length)


def test_retrying_bus_tries_an_io_error_again_and_nothing_else(run_virtual: RunVirtual) -> None:
    nack = DeviceIOError("NACK")

    async def main() -> None:
        inner = _Failing(nack, None, nack, nack, None)
        bus = RetryingI2C(inner, 3)
        assert await bus.read(0x39, 0x00, 2) == b"\x00\x00"
        await bus.write(0x39, 0x07, b"\x01")
        assert inner.calls == [("read", 0), ("read", 0), ("write", 7), ("write", 7), ("write", 7)]
        assert bus.recovered == 2  # the read at its 2nd attempt, the write at its 3rd
        inner.errors = [nack, nack, nack, None]
        with pytest.raises(DeviceIOError):
            await bus.read(0x39, 0xC0, 1)
        assert len(inner.calls) == 8 and bus.recovered == 2  # failed 3 times: not recovered
        inner.errors = [DeviceTimeout("late")]
        with pytest.raises(DeviceTimeout):  # a timeout is not a NACK: not retried
            await bus.write(0x39, 0x01)
        assert len(inner.calls) == 9 and bus.recovered == 2
        single = RetryingI2C(_Failing(nack), 1)
        with pytest.raises(DeviceIOError):
            await single.read(0x39, 0, 1)
        assert single.recovered == 0

    run_virtual(main())
    with pytest.raises(ValueError, match="at least 1"):
        RetryingI2C(_Failing(), 0)
