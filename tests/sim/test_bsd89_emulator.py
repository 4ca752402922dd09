"""The 89BSD driver and frontend against the byte-exact emulator, with injected faults."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import random
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import pytest

from seabotd.bus import Bus
from seabotd.config import FaultConfig, PressureSensorConfig
from seabotd.drivers.bsd89 import (
    ADC_MAX,
    REFERENCE_CALIBRATION,
    Bsd89,
    Bsd89Reading,
    d1_for_pressure,
    d2_for_temperature,
    encode_prom,
    run_pressure_sensor,
)
from seabotd.errors import DeviceError, DeviceIOError, ProtocolError
from seabotd.messages import DeviceHealth, PressureSample
from seabotd.sim.bsd89 import Bsd89Emulator
from seabotd.sim.faults import FaultSchedule
from seabotd.sim.i2c import EmulatedI2CBus, NackError
from tests.conftest import RunVirtual

TRUE_PA = 2.5e5
TRUE_C = 12.5
ADDRESS = 0x77


def constant(pa: float = TRUE_PA, t_c: float = TRUE_C) -> Callable[[], tuple[float, float]]:
    return lambda: (pa, t_c)


def make(
    now: Callable[[], float],
    source: Callable[[], tuple[float, float]] | None = None,
    faults: Sequence[FaultConfig] = (),
    noise_pa: float = 0.0,
) -> tuple[Bsd89Emulator, EmulatedI2CBus]:
    emu = Bsd89Emulator(
        source or constant(),
        now,
        FaultSchedule(faults, "pressure"),
        random.Random(3),
        noise_pa,
    )
    return emu, EmulatedI2CBus({ADDRESS: emu})


def fault(kind: str, start_s: float, duration_s: float) -> FaultConfig:
    return FaultConfig.model_validate(
        {"device": "pressure", "kind": kind, "start_s": start_s, "duration_s": duration_s}
    )


# ---------------------------------------------------------------- emulator bytes


def test_emulator_answers_byte_for_byte() -> None:
    clock = [0.0]
    emu, _ = make(lambda: clock[0])
    words = encode_prom(REFERENCE_CALIBRATION)
    for i, word in enumerate(words):
        assert emu.read(0xA2 + 2 * i, 2) == word.to_bytes(2, "big")
    assert emu.read(0x00, 3) == bytes(3)  # no conversion yet
    emu.write(0x48, b"")
    clock[0] = 0.005
    assert emu.read(0x00, 3) == bytes(3)  # too early
    clock[0] = 0.0092
    d2 = d2_for_temperature(TRUE_C, REFERENCE_CALIBRATION)
    d1 = d1_for_pressure(TRUE_PA / 1e5, d2, REFERENCE_CALIBRATION)
    assert emu.read(0x00, 3) == d1.to_bytes(3, "big")
    assert emu.read(0x00, 3) == d1.to_bytes(3, "big")  # the result stays
    emu.write(0x58, b"")
    clock[0] = 0.02
    assert emu.read(0x00, 3) == d2.to_bytes(3, "big")
    emu.write(0x1E, b"")
    assert emu.read(0x00, 3) == bytes(3)
    emu.write(0x00, b"")  # an ADC read command without the read phase is fine
    for register in (0x40, 0xA0, 0xB0):
        with pytest.raises(NackError):
            emu.write(register, b"")
    for register in (0x01, 0xA1, 0xB0):
        with pytest.raises(NackError):
            emu.read(register, 2)


def test_emulator_noise_is_gaussian_at_the_conversion_start() -> None:
    clock = [0.0]
    emu, _ = make(lambda: clock[0], noise_pa=10.0)
    d2 = d2_for_temperature(TRUE_C, REFERENCE_CALIBRATION)
    base = d1_for_pressure(TRUE_PA / 1e5, d2, REFERENCE_CALIBRATION)
    deltas = []
    for _ in range(2000):
        emu.write(0x48, b"")
        clock[0] += 0.01
        deltas.append(int.from_bytes(emu.read(0x00, 3), "big") - base)
    pa_per_count = 6e5 / 0.8 / (0.95 * 2**24)
    assert abs(statistics.fmean(deltas)) * pa_per_count < 1.0
    assert 9.0 < statistics.stdev(deltas) * pa_per_count < 11.0


# ---------------------------------------------------------------- driver


async def test_init_and_sample_give_the_source() -> None:
    emu, i2c = make(asyncio.get_running_loop().time)
    sensor = Bsd89(i2c, PressureSensorConfig())
    assert await sensor.init() == REFERENCE_CALIBRATION
    reading = await sensor.sample()
    assert reading.pressure_pa == pytest.approx(TRUE_PA, abs=0.1)
    assert reading.temperature_c == pytest.approx(TRUE_C, abs=1e-3)
    assert reading.d2 == d2_for_temperature(TRUE_C, REFERENCE_CALIBRATION)
    assert reading.d1 == d1_for_pressure(TRUE_PA / 1e5, reading.d2, REFERENCE_CALIBRATION)
    assert not reading.over_range
    # reset, 7 PROM reads, then 2 x (convert, read)
    assert i2c.statistics().transfers == 12
    assert emu.conversions == 2


async def test_adc_read_too_early_is_a_protocol_error() -> None:
    clock = [0.0]
    _, i2c = make(lambda: clock[0])
    sensor = Bsd89(i2c, PressureSensorConfig(conversion_wait_s=0.0))
    await sensor.init()
    with pytest.raises(ProtocolError, match="ADC read 0"):
        await sensor.sample()  # the emulator's clock has not moved: 0 s < 9.1 ms


def test_conversion_time_boundary(run_virtual: RunVirtual) -> None:
    async def main(wait_s: float) -> float:
        _, i2c = make(asyncio.get_running_loop().time)
        sensor = Bsd89(i2c, PressureSensorConfig(conversion_wait_s=wait_s))
        await sensor.init()
        return (await sensor.sample()).pressure_pa

    async def both() -> None:  # one after the other, on the same loop
        assert await main(0.0092) == pytest.approx(TRUE_PA, abs=0.1)
        with pytest.raises(ProtocolError):
            await main(0.009)

    run_virtual(both())


def test_a_reading_is_stamped_when_its_conversion_began(run_virtual: RunVirtual) -> None:
    """On a slow bus the D1 command arrives late, and the sensor samples then: the
    reading carries that time, not the one it was asked at (the pressure task stamps
    its sample with it). Stamped when asked, a float sinking at 9 cm/s on a bus 0.1 s
    slow had its every reading 9 mm off the estimate's truth."""

    async def main() -> tuple[float, float, float]:
        loop = asyncio.get_running_loop()
        emu = Bsd89Emulator(
            lambda: (TRUE_PA + 1000.0 * loop.time(), TRUE_C),  # 1 kPa/s
            loop.time,
            FaultSchedule((), "pressure"),
            random.Random(3),
            0.0,
        )
        bus = EmulatedI2CBus({ADDRESS: emu}, latency={ADDRESS: lambda: 0.1})
        sensor = Bsd89(bus, PressureSensorConfig())
        await sensor.init()
        await asyncio.sleep(10.0 - loop.time())
        reading = await sensor.sample()
        return reading.sampled_s, reading.pressure_pa, loop.time()

    sampled_s, pressure_pa, done_s = run_virtual(main())
    assert sampled_s == pytest.approx(10.1)  # the D1 command's own 0.1 s
    assert pressure_pa == pytest.approx(TRUE_PA + 1000.0 * 10.1, abs=0.5)
    assert done_s > sampled_s + 0.2  # the ADC read and the D2 came later still


async def test_sample_before_init_is_a_programming_error() -> None:
    _, i2c = make(asyncio.get_running_loop().time)
    with pytest.raises(RuntimeError):
        await Bsd89(i2c, PressureSensorConfig()).sample()


class BlankProm:
    def __init__(self, word: int) -> None:
        self.word = word

    def write(self, register: int, data: bytes) -> None:
        pass

    def read(self, register: int, length: int) -> bytes:
        return self.word.to_bytes(2, "big")[:length]


@pytest.mark.parametrize("word", [0x0000, 0xFFFF])
async def test_init_refuses_a_blank_prom(word: int) -> None:
    sensor = Bsd89(EmulatedI2CBus({ADDRESS: BlankProm(word)}), PressureSensorConfig())
    with pytest.raises(ProtocolError, match="PROM"):
        await sensor.init()


async def test_nack_fault_is_a_device_io_error() -> None:
    _, i2c = make(lambda: 1.0, faults=[fault("nack", 0.0, 2.0)])
    with pytest.raises(DeviceIOError):
        await Bsd89(i2c, PressureSensorConfig()).init()


def test_over_range_is_flagged_not_dropped(run_virtual: RunVirtual) -> None:
    async def main() -> list[tuple[float, bool, int]]:
        loop = asyncio.get_running_loop()
        out = []
        for bar in (5.9, 6.5, 7.5):
            _, i2c = make(loop.time, source=constant(bar * 1e5))
            sensor = Bsd89(i2c, PressureSensorConfig())
            await sensor.init()
            r = await sensor.sample()
            out.append((r.pressure_pa, r.over_range, r.d1))
        return out

    (p59, o59, _), (p65, o65, _), (p75, o75, d75) = run_virtual(main())
    assert (p59, o59) == (pytest.approx(5.9e5, abs=1.0), False)
    assert (p65, o65) == (pytest.approx(6.5e5, abs=1.0), True)
    assert o75 and d75 == ADC_MAX  # saturated: reported at the ADC limit, about 6.86 bar
    assert 6.8e5 < p75 < 6.9e5


# ---------------------------------------------------------------- frontend


@dataclass
class Run:
    samples: list[PressureSample]
    health: list[DeviceHealth]


def run_frontend(
    run_virtual: RunVirtual,
    duration_s: float,
    faults: Sequence[FaultConfig] = (),
    noise_pa: float = 10.0,
    cfg: PressureSensorConfig | None = None,
    source: Callable[[], tuple[float, float]] | None = None,
) -> Run:
    cfg = cfg or PressureSensorConfig()

    async def main() -> Run:
        loop = asyncio.get_running_loop()
        bus = Bus()
        sub = bus.subscribe(PressureSample, DeviceHealth, maxsize=1_000_000)
        _, i2c = make(loop.time, source=source, faults=faults, noise_pa=noise_pa)
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(run_pressure_sensor(bus, i2c, cfg))
            await asyncio.sleep(duration_s)
            task.cancel()
        msgs = sub.drain()
        return Run(
            samples=[m for m in msgs if isinstance(m, PressureSample)],
            health=[m for m in msgs if isinstance(m, DeviceHealth)],
        )

    return run_virtual(main())


def test_frontend_samples_on_a_drift_free_schedule(run_virtual: RunVirtual) -> None:
    run = run_frontend(run_virtual, 40.0)
    assert len(run.samples) == 200
    t0 = run.samples[0].time_s
    assert t0 == pytest.approx(0.03)  # after the reset wait
    for k, s in enumerate(run.samples):
        assert s.time_s == pytest.approx(t0 + 0.2 * k, abs=1e-6)
        assert not s.over_range
        # A new stream earns trust: the first readings only confirm each other, and
        # the temperature is confirmed by the second conversion (sample 5).
        assert s.valid == (k >= 5), s.reason
    pressures = [s.pressure_pa for s in run.samples]
    assert statistics.fmean(pressures) == pytest.approx(TRUE_PA, abs=3.0)
    assert 7.0 < statistics.stdev(pressures) < 13.0
    assert all(s.temperature_c == pytest.approx(TRUE_C, abs=1e-3) for s in run.samples)
    # Healthy once a reading is plausible: the fifth of five agreeing ones.
    assert [(h.healthy, h.time_s) for h in run.health] == [(True, pytest.approx(t0 + 0.8))]


def test_frontend_publishes_over_range_samples(run_virtual: RunVirtual) -> None:
    run = run_frontend(run_virtual, 2.0, source=constant(6.5e5))
    assert len(run.samples) == 10
    # Reported, flagged, and never trusted: a saturating sensor says nothing of depth.
    assert all(s.over_range and not s.valid for s in run.samples)
    assert all("beyond the sensor's range" in s.reason for s in run.samples)
    assert all(s.pressure_pa == pytest.approx(6.5e5, abs=50.0) for s in run.samples)


def test_nack_fault_reports_down_once_and_up_once(
    run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.INFO, logger="seabotd.pressure"):
        run = run_frontend(run_virtual, 5.0, faults=[fault("nack", 2.0, 1.0)])
    assert [h.healthy for h in run.health] == [True, False, True]
    assert all(h.device == "pressure" for h in run.health)
    down, up = run.health[1], run.health[2]
    assert 2.0 <= down.time_s < 2.2 and "NACK" in down.reason.upper()
    # Back at the first reading after the second of NACKs: it agrees with the readings
    # before (the chain of agreeing readings survives failed reads up to 5 s apart).
    assert 3.0 <= up.time_s < 3.1
    during = [s for s in run.samples if 1.99 < s.time_s < 3.0]
    assert len(during) == 5  # one explicit "no reading" per period
    assert all(not s.valid and math.isnan(s.pressure_pa) for s in during)
    valid_times = [s.time_s for s in run.samples if s.valid]
    # 10 readings each side of the gap, all trusted after it.
    assert len([t for t in valid_times if t < 2.0]) == 5  # first temperature at sample 5
    assert len([t for t in valid_times if t >= 3.0]) == 10
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1
    assert [r.getMessage() for r in caplog.records if r.levelno == logging.INFO] == [
        "pressure available",
        "pressure back",
    ]


def test_init_is_retried_every_second(run_virtual: RunVirtual) -> None:
    run = run_frontend(run_virtual, 4.0, faults=[fault("nack", 0.0, 2.5)])
    assert [(h.healthy, h.time_s) for h in run.health] == [
        (False, pytest.approx(0.0)),
        (True, pytest.approx(3.83)),  # the fifth agreeing reading after the start
    ]
    assert run.health[0].reason.startswith("init")
    # While init fails, the estimator still hears "no reading" once per retry.
    blind = [s for s in run.samples if math.isnan(s.pressure_pa)]
    assert [s.time_s for s in blind] == pytest.approx([0.0, 1.0, 2.0])
    assert all(not s.valid and s.reason == "init" for s in blind)
    readings = [s for s in run.samples if not math.isnan(s.pressure_pa)]
    assert readings[0].time_s == pytest.approx(3.03)


def test_garbage_gives_wildly_wrong_values(run_virtual: RunVirtual) -> None:
    run = run_frontend(run_virtual, 6.0, faults=[fault("garbage", 2.0, 2.0)])
    inside = [s for s in run.samples if 2.0 <= s.time_s < 4.0]
    outside = [s for s in run.samples if s.time_s < 1.98 or s.time_s >= 4.0]
    assert len(inside) == 10
    wrong = [s for s in inside if abs(s.pressure_pa - TRUE_PA) > 10_000.0]
    assert len(wrong) >= 8
    assert all(abs(s.pressure_pa - TRUE_PA) < 60.0 for s in outside)


def test_stuck_is_detected_after_stuck_samples(run_virtual: RunVirtual) -> None:
    cfg = PressureSensorConfig(stuck_samples=10)
    run = run_frontend(run_virtual, 12.0, faults=[fault("stuck", 2.0, 8.0)], cfg=cfg)
    # The fault freezes the last D1 before it (sample at 1.83), so the 10th identical D1
    # is the sample at 1.83 + 9 * 0.2.
    first_invalid = 1.83 + 9 * 0.2
    # Once it moves again (10.03 s), 6.4 s after the last plausible reading, the stream
    # earns trust again: five agreeing readings.
    trusted_again = 10.03 + 4 * 0.2
    for k, s in enumerate(run.samples):
        expected_valid = k >= 5 and not (first_invalid - 0.01 < s.time_s < trusted_again - 0.01)
        assert s.valid == expected_valid, s
    frozen = {s.pressure_pa for s in run.samples if 1.8 < s.time_s < 10.0}
    assert len(frozen) == 1
    assert [h.healthy for h in run.health] == [True, False, True]
    assert run.health[1].time_s == pytest.approx(first_invalid)
    assert run.health[1].reason.startswith("stuck")
    assert run.health[2].time_s == pytest.approx(trusted_again)


def test_without_noise_a_constant_pressure_looks_stuck(run_virtual: RunVirtual) -> None:
    run = run_frontend(run_virtual, 3.0, noise_pa=0.0, cfg=PressureSensorConfig(stuck_samples=8))
    # The temperature is confirmed at sample 5, then the 8th identical count is stuck.
    assert [s.valid for s in run.samples[:9]] == [False] * 5 + [True] * 2 + [False] * 2


async def test_temperature_is_refreshed_every_few_samples() -> None:
    emu, i2c = make(asyncio.get_running_loop().time)
    sensor = Bsd89(i2c, PressureSensorConfig(conversion_wait_s=0.01, temperature_every=5))
    await sensor.init()
    for _ in range(10):
        reading = await sensor.sample()
        assert reading.pressure_pa == pytest.approx(TRUE_PA, abs=0.1)
        assert reading.temperature_c == pytest.approx(TRUE_C, abs=1e-3)
    # 10 pressure conversions, 2 temperature conversions (samples 1 and 6).
    assert emu.conversions == 12


async def test_a_garbage_temperature_is_ignored() -> None:
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    shift = [0.0]
    _, i2c = make(lambda: loop.time() - t0 + shift[0], faults=[fault("garbage", 10.0, 5.0)])
    sensor = Bsd89(i2c, PressureSensorConfig(conversion_wait_s=0.01, temperature_every=2))
    await sensor.init()
    good = await sensor.sample()  # D1 and D2
    await sensor.sample()  # D1 only
    shift[0] = 11.0  # inside the burst: D1 and D2 random, the D2 refused
    await sensor.sample()
    shift[0] = 20.0  # after the burst (D1 only, on the kept D2) the pressure is right
    after = await sensor.sample()
    assert after.pressure_pa == pytest.approx(TRUE_PA, abs=0.1)
    assert after.temperature_c == pytest.approx(good.temperature_c, abs=1e-3)
    # Until two conversions agree again, the compensation is not vouched for.
    assert not after.temperature_trusted


@pytest.mark.parametrize("seed", range(8))
def test_garbage_temperatures_cannot_walk_the_compensation_away(
    run_virtual: RunVirtual, seed: int
) -> None:
    """A random D2 that happens to land near the adopted one must not be a step of a walk
    that ends far from the truth and then refuses the true temperature (a lock-up)."""

    async def scenario() -> list[tuple[float, Bsd89Reading]]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        emu = Bsd89Emulator(
            constant(),
            lambda: loop.time() - t0,
            FaultSchedule([fault("garbage", 2.0, 60.0)], "pressure"),
            random.Random(seed),
            0.0,
        )
        i2c = EmulatedI2CBus({ADDRESS: emu})
        sensor = Bsd89(i2c, PressureSensorConfig(conversion_wait_s=0.01, temperature_every=1))
        await sensor.init()
        await sensor.sample()
        readings = []
        while loop.time() - t0 < 70.0:
            with contextlib.suppress(DeviceError):  # a garbage D1 of 0: "not finished"
                readings.append((loop.time() - t0, await sensor.sample()))
            await asyncio.sleep(0.2)
        return readings

    readings = run_virtual(scenario())
    after = [r for t, r in readings if t > 63.0]
    assert len(after) > 20 and all(r.temperature_trusted for r in after[2:])
    assert all(r.temperature_c == pytest.approx(TRUE_C, abs=0.05) for r in after[2:])
    assert all(r.pressure_pa == pytest.approx(TRUE_PA, abs=60.0) for r in after[2:])


class _NackD2:
    """An I2C bus whose D2 command is NACKed while `failing` (the D1s go through)."""

    def __init__(self, inner: EmulatedI2CBus, command: int) -> None:
        self._inner = inner
        self._command = command
        self.failing = False

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        if self.failing and register == self._command:
            raise DeviceIOError("injected NACK of the D2 command")
        await self._inner.write(address, register, data)

    async def read(self, address: int, register: int, length: int) -> bytes:
        return await self._inner.read(address, register, length)


def test_a_failed_temperature_conversion_keeps_its_pressure_reading() -> None:
    """A D2 that fails leaves its sample to the adopted one, up to twice
    `temperature_every` samples old: the D1 was good. A failed D2 used to fail its
    sample too, and the next one tried again: at 30 % of the transfers lost, three
    readings in five were lost, in runs of up to 28."""
    from seabotd.drivers.bsd89 import TemperatureConfirmation

    t = TemperatureConfirmation()
    assert t.due(3) and not t.failed(3)  # nothing adopted: the sample fails
    assert t.offer(d2_for_temperature(TRUE_C, REFERENCE_CALIBRATION), TRUE_C)
    assert [t.due(3) for _ in range(3)] == [False, False, True]  # one in 3
    assert [t.failed(3) for _ in range(4)] == [True, True, True, False]  # 6 old: no more
    assert t.due(3)  # still due, at every sample, until one succeeds
    assert t.offer(d2_for_temperature(TRUE_C, REFERENCE_CALIBRATION), TRUE_C)
    assert not t.due(3)


@pytest.mark.parametrize("model", ["89bsd", "ms5837"])
async def test_a_driver_keeps_its_d1_when_the_d2_fails(model: str) -> None:
    from seabotd.drivers.bsd89 import CMD_CONVERT_D2, pressure_backend
    from seabotd.drivers.ms5837 import CMD_CONVERT_D2 as MS_D2
    from seabotd.sim.ms5837 import Ms5837Emulator

    loop = asyncio.get_running_loop()
    cfg = PressureSensorConfig(model=model, conversion_wait_s=0.02, temperature_every=2)
    if model == "89bsd":
        _, inner = make(loop.time)
        command = CMD_CONVERT_D2
    else:
        emu = Ms5837Emulator(
            constant(), loop.time, FaultSchedule((), "pressure"), random.Random(3), 0.0
        )
        inner = EmulatedI2CBus({cfg.address: emu})
        command = MS_D2
    i2c = _NackD2(inner, command)
    sensor = pressure_backend(i2c, cfg)
    await sensor.init()
    await sensor.sample()  # D1 and D2
    await sensor.sample()  # D1 only (the D2 one sample old, as every other sample)
    i2c.failing = True
    kept = [await sensor.sample() for _ in range(2)]  # D2 due at each, NACKed
    assert all(r.pressure_pa == pytest.approx(TRUE_PA, abs=5.0) for r in kept)
    with pytest.raises(DeviceIOError):  # the adopted D2 would be 4 samples old: no more
        await sensor.sample()
    i2c.failing = False
    assert (await sensor.sample()).pressure_pa == pytest.approx(TRUE_PA, abs=5.0)
