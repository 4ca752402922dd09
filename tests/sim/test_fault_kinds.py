"""The fault kinds "wrong", "slow" and "intermittent": their configuration, what each
emulator does with them, and what the real drivers make of it."""

from __future__ import annotations

import asyncio
import math
import random
import statistics
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from seabotd.bus import Bus
from seabotd.config import (
    Config,
    FaultConfig,
    GnssConfig,
    PistonConfig,
    PowerConfig,
    PressureSensorConfig,
    ThrustersConfig,
    WaterTemperatureConfig,
    load_config,
)
from seabotd.devices import BY_ID, DEVICES, FAULT_PARAMETERS
from seabotd.drivers.bme280 import Bme280, run_internal_sensor
from seabotd.drivers.bsd89 import PROM_ADDRESSES as BSD89_PROM
from seabotd.drivers.bsd89 import Bsd89, run_pressure_sensor
from seabotd.drivers.gnss import run_gnss
from seabotd.drivers.icm20948 import ICM20948_ID, SPI_READ, WHO_AM_I, run_imu
from seabotd.drivers.iridium import IridiumModem, ModemTimeout
from seabotd.drivers.ms5837 import Ms5837
from seabotd.drivers.piston import REG_VERSION as PISTON_VERSION
from seabotd.drivers.piston import PistonBoard
from seabotd.drivers.power import REG_VERSION as POWER_VERSION
from seabotd.drivers.power import VOLTAGE_LSB_V, PowerBoard, run_power
from seabotd.drivers.thrusters import ThrusterBoard
from seabotd.drivers.tsys01 import PROM_ADDRESSES as TSYS01_PROM
from seabotd.drivers.tsys01 import Tsys01, run_water_temperature
from seabotd.errors import ConfigError, DeviceIOError, DeviceTimeout
from seabotd.messages import (
    Attitude,
    BatteryState,
    DeviceHealth,
    GnssFix,
    InternalSample,
    PressureSample,
    WaterTemperature,
)
from seabotd.sim.bme280 import Bme280Emulator
from seabotd.sim.bsd89 import Bsd89Emulator
from seabotd.sim.faults import FaultGate, FaultSchedule
from seabotd.sim.gnss import GnssEmulator, GnssState
from seabotd.sim.hardware import sim_hardware
from seabotd.sim.i2c import EmulatedI2CBus, NackError
from seabotd.sim.iridium import IridiumEmulator
from seabotd.sim.ms5837 import Ms5837Emulator
from seabotd.sim.power import PowerBoardEmulator
from seabotd.sim.tsys01 import Tsys01Emulator
from seabotd.sim.world import SimWorld
from tests.conftest import RunVirtual, Windows


def fault(
    device: str,
    kind: str,
    start_s: float = 0.0,
    duration_s: float | None = None,
    **params: float,
) -> FaultConfig:
    row: dict[str, Any] = {"device": device, "kind": kind, "start_s": start_s, **params}
    if duration_s is not None:
        row["duration_s"] = duration_s
    return FaultConfig.model_validate(row)


def with_faults(*faults: FaultConfig) -> Config:
    cfg = Config()
    return cfg.model_copy(update={"sim": cfg.sim.model_copy(update={"faults": faults})})


# ---------------------------------------------------------------- configuration


def test_the_new_kinds_are_offered_where_they_act() -> None:
    wrong = {d.id for d in DEVICES if "wrong" in d.faults}
    assert wrong == {"pressure", "internal_sensor", "water_temperature", "power"}
    assert {d.id for d in DEVICES if "slow" in d.faults} == set(BY_ID)
    intermittent = {d.id for d in DEVICES if "intermittent" in d.faults}
    assert intermittent == {d.id for d in DEVICES if d.bus == "i2c"} | {"imu", "gnss"}


def test_parameters_are_read_with_their_kind() -> None:
    wrong = fault("pressure", "wrong", 10.0, 5.0, bias=-500.0, scale=1.02)
    assert (wrong.kind, wrong.bias, wrong.scale) == ("wrong", -500.0, 1.02)
    assert fault("power", "wrong", scale=0.5).bias == 0.0
    assert fault("power", "wrong", bias=1).scale == 1.0  # an integer is a float
    assert fault("gnss", "slow", latency_s=30).latency_s == 30.0
    assert fault("imu", "intermittent", drop_probability=1).drop_probability == 1.0
    plain = fault("piston", "nack")
    assert (plain.bias, plain.scale, plain.latency_s, plain.drop_probability) == (
        0.0,
        1.0,
        None,
        None,
    )
    assert set(FAULT_PARAMETERS) == {"wrong", "slow", "intermittent"}


@pytest.mark.parametrize(
    ("row", "message"),
    [
        # "wrong" that would be right
        ({"device": "pressure", "kind": "wrong"}, "needs bias != 0 or scale != 1"),
        (
            {"device": "pressure", "kind": "wrong", "bias": 0.0, "scale": 1.0},
            "needs bias != 0 or scale != 1",
        ),
        # missing parameters
        ({"device": "pressure", "kind": "slow"}, "kind 'slow' needs latency_s"),
        ({"device": "gnss", "kind": "intermittent"}, "'intermittent' needs drop_probability"),
        # misplaced parameters: named with the kind
        (
            {"device": "pressure", "kind": "nack", "bias": 1.0},
            "bias is not a parameter of kind 'nack': only 'wrong' takes it",
        ),
        (
            {"device": "pressure", "kind": "off", "latency_s": 1.0},
            "latency_s is not a parameter of kind 'off': only 'slow' takes it",
        ),
        (
            {"device": "pressure", "kind": "wrong", "bias": 1.0, "latency_s": 1.0},
            "latency_s is not a parameter of kind 'wrong'",
        ),
        (
            {"device": "pressure", "kind": "slow", "latency_s": 1.0, "drop_probability": 0.5},
            "drop_probability is not a parameter of kind 'slow'",
        ),
        (
            {"device": "piston", "kind": "intermittent", "drop_probability": 0.5, "scale": 2.0},
            "scale is not a parameter of kind 'intermittent'",
        ),
        (
            {"device": "piston", "kind": "jam", "scale": 0.5},
            "scale is not a parameter of kind 'jam'",
        ),
        # out of range
        ({"device": "pressure", "kind": "slow", "latency_s": 0.0}, "greater than 0"),
        ({"device": "pressure", "kind": "slow", "latency_s": 30.5}, "less than or equal to 30"),
        ({"device": "pressure", "kind": "slow", "latency_s": -1.0}, "greater than 0"),
        (
            {"device": "pressure", "kind": "intermittent", "drop_probability": 0.0},
            "greater than 0",
        ),
        (
            {"device": "pressure", "kind": "intermittent", "drop_probability": 1.01},
            "less than or equal to 1",
        ),
        ({"device": "pressure", "kind": "wrong", "scale": 0.0}, "greater than 0"),
        ({"device": "pressure", "kind": "wrong", "scale": -2.0}, "greater than 0"),
        ({"device": "pressure", "kind": "wrong", "scale": 101.0}, "less than or equal to 100"),
        ({"device": "pressure", "kind": "wrong", "bias": 2e6}, "less than or equal to 1000000"),
        ({"device": "pressure", "kind": "wrong", "bias": "1"}, "valid number"),
        # kinds a device cannot suffer
        ({"device": "piston", "kind": "wrong", "bias": 1.0}, "piston board cannot suffer 'wrong'"),
        ({"device": "imu", "kind": "wrong", "scale": 2.0}, "IMU cannot suffer 'wrong'"),
        ({"device": "gnss", "kind": "wrong", "bias": 1.0}, "GNSS receiver cannot suffer 'wrong'"),
        (
            {"device": "modem", "kind": "intermittent", "drop_probability": 0.5},
            "Iridium modem cannot suffer 'intermittent'",
        ),
    ],
)
def test_bad_fault_parameters_are_refused(row: dict[str, Any], message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        FaultConfig.model_validate({"start_s": 0.0, **row})


def test_parameters_at_their_defaults_are_no_parameters() -> None:
    """A configuration is dumped and validated again with the command line's overrides
    (`seabotd.cli`), which writes every field out: the defaults must pass."""
    plain = fault("pressure", "nack", bias=0.0, scale=1.0)
    assert plain.kind == "nack"
    rows = (
        fault("pressure", "off", 1.0, 2.0),
        fault("pressure", "wrong", bias=-1.0),
        fault("power", "wrong", scale=0.9),
        fault("gnss", "slow", latency_s=0.5),
        fault("imu", "intermittent", drop_probability=0.1),
        fault("piston", "jam", 5.0),
    )
    cfg = with_faults(*rows)
    assert Config.model_validate(cfg.model_dump()) == cfg
    assert Config.model_validate(cfg.model_dump(mode="json")) == cfg


def test_a_bad_fault_in_a_file_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(
        '[[sim.faults]]\ndevice = "power"\nkind = "stuck"\nstart_s = 5.0\nlatency_s = 2.0\n'
    )
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert "\n" not in message
    assert "sim.faults.0" in message
    assert "latency_s is not a parameter of kind 'stuck'" in message
    path.write_text(
        "[sim]\nfaults = [\n"
        '  { device = "pressure", kind = "wrong", start_s = 5.0, bias = 2000.0 },\n'
        '  { device = "gnss", kind = "slow", start_s = 0.0, latency_s = 0.5 },\n'
        '  { device = "piston", kind = "intermittent", start_s = 0.0, drop_probability = 0.1 },\n'
        "]\n"
    )
    faults = load_config(path).sim.faults
    assert [(f.kind, f.bias, f.latency_s, f.drop_probability) for f in faults] == [
        ("wrong", 2000.0, None, None),
        ("slow", 0.0, 0.5, None),
        ("intermittent", 0.0, None, 0.1),
    ]


def test_a_schedule_gives_each_window_its_parameters() -> None:
    schedule = FaultSchedule(
        [
            fault("pressure", "slow", 10.0, 5.0, latency_s=0.25),
            fault("pressure", "wrong", 15.0, 5.0, bias=100.0),
            fault("pressure", "wrong", 20.0, 5.0, scale=2.0),
            fault("piston", "slow", 0.0, latency_s=9.0),
        ],
        "pressure",
    )
    assert schedule.kinds == {"slow", "wrong"}
    assert schedule.latency_s(9.99) == 0.0
    assert schedule.latency_s(10.0) == 0.25
    assert schedule.latency_s(15.0) == 0.0
    at = schedule.fault_at(16.0)
    assert at is not None and (at.bias, at.scale) == (100.0, 1.0)
    at = schedule.fault_at(20.0)
    assert at is not None and (at.bias, at.scale) == (0.0, 2.0)
    assert schedule.fault_at(25.0) is None
    assert schedule.active(12.0) == "slow"


def test_back_to_back_wrong_windows_each_apply_their_own() -> None:
    schedule = FaultSchedule(
        [
            fault("pressure", "wrong", 0.0, 1.0, bias=100.0),
            fault("pressure", "wrong", 1.0, 1.0, scale=2.0),
        ],
        "pressure",
    )
    gate = FaultGate(schedule, "test", lambda: 0)
    assert gate.check(0.5) == "wrong" and gate.distort(10.0) == 110.0
    assert gate.check(1.5) == "wrong" and gate.distort(10.0) == 20.0
    assert gate.check(2.5) is None and gate.distort(10.0) == 10.0


def test_a_bare_fault_source_cannot_give_parameters() -> None:
    gate = FaultGate(Windows(("wrong", 0.0, 1.0)), "test", lambda: 0)
    with pytest.raises(TypeError, match="needs its parameters"):
        gate.check(0.5)
    assert FaultGate(Windows(("wrong", 0.0, 1.0)), "test", lambda: 0).check(2.0) is None


# ---------------------------------------------------------------- "wrong"


def test_wrong_pressure_is_decoded_by_the_89bsd_driver(run_virtual: RunVirtual) -> None:
    """value * scale + bias, within the noise, and right again after the window."""
    true_pa, scale, bias = 2.5e5, 1.02, -3000.0

    async def scenario() -> tuple[list[float], list[float], list[float]]:
        loop = asyncio.get_running_loop()
        emu = Bsd89Emulator(
            lambda: (true_pa, 12.5),
            loop.time,
            FaultSchedule(
                [fault("pressure", "wrong", 10.0, 10.0, bias=bias, scale=scale)], "pressure"
            ),
            random.Random(3),
            noise_pa=10.0,
        )
        sensor = Bsd89(EmulatedI2CBus({0x77: emu}), PressureSensorConfig())
        await sensor.init()
        before, during, after = [], [], []
        while loop.time() < 30.0:
            t = loop.time()
            reading = await sensor.sample()
            if t < 10.0 or 10.0 <= t < 19.95 or t >= 20.0:  # the D1 conversion is at t
                (before if t < 10.0 else during if t < 20.0 else after).append(reading.pressure_pa)
            assert reading.temperature_c == pytest.approx(12.5, abs=1e-3)
            await asyncio.sleep(0.2)
        return before, during, after

    before, during, after = run_virtual(scenario())
    assert len(during) > 40
    assert statistics.fmean(during) == pytest.approx(true_pa * scale + bias, abs=5.0)
    assert all(abs(p - (true_pa * scale + bias)) < 60.0 for p in during)
    # The noise is the sensor's too: scaled with the rest.
    assert 7.0 < statistics.stdev(during) < 14.0
    for right in (before, after):
        assert statistics.fmean(right) == pytest.approx(true_pa, abs=5.0)


def test_wrong_pressure_is_decoded_by_the_ms5837_driver(run_virtual: RunVirtual) -> None:
    true_pa = 12.5e5

    async def scenario() -> list[float]:
        loop = asyncio.get_running_loop()
        emu = Ms5837Emulator(
            lambda: (true_pa, 8.5),
            loop.time,
            FaultSchedule([fault("pressure", "wrong", bias=25_000.0)], "pressure"),
            random.Random(3),
            0.0,
        )
        sensor = Ms5837(EmulatedI2CBus({0x76: emu}), PressureSensorConfig(address=0x76))
        await sensor.init()
        return [(await sensor.sample()).pressure_pa for _ in range(5)]

    readings = run_virtual(scenario())
    # The MS5837 counts 10 Pa: within half a count of the wrong value.
    assert readings == [pytest.approx(true_pa + 25_000.0, abs=5.0)] * 5


def test_wrong_humidity_is_decoded_by_the_bme280_driver(run_virtual: RunVirtual) -> None:
    """Humidity only: the hull's pressure and temperature stay right."""

    async def scenario() -> list[tuple[float, float, float]]:
        loop = asyncio.get_running_loop()
        emu = Bme280Emulator(
            lambda: (70_000.0, 20.0, 30.0),
            loop.time,
            FaultSchedule(
                [fault("internal_sensor", "wrong", 5.0, bias=5.0, scale=1.5)], "internal_sensor"
            ),
            rng=random.Random(1),
        )
        sensor = Bme280(EmulatedI2CBus({0x76: emu}), Config().internal_sensor)
        await sensor.init()
        out = []
        for _ in range(10):
            r = await sensor.measure()
            out.append((r.pressure_pa, r.temperature_c, r.humidity_pct))
            await asyncio.sleep(1.0)
        return out

    readings = run_virtual(scenario())
    right, wrong = readings[:4], readings[6:]
    for _, _, humidity in right:
        assert humidity == pytest.approx(30.0, abs=0.1)
    for pressure, temperature, _ in readings:
        assert pressure == pytest.approx(70_000.0, abs=15.0)
        assert temperature == pytest.approx(20.0, abs=0.03)
    for _, _, humidity in wrong:
        assert humidity == pytest.approx(30.0 * 1.5 + 5.0, abs=0.15)


def test_wrong_water_temperature_is_decoded_by_the_tsys01_driver(run_virtual: RunVirtual) -> None:
    async def scenario() -> list[float]:
        loop = asyncio.get_running_loop()
        emu = Tsys01Emulator(
            lambda: 12.0,
            loop.time,
            FaultSchedule([fault("water_temperature", "wrong", bias=-3.0)], "water_temperature"),
            rng=random.Random(2),
        )
        sensor = Tsys01(EmulatedI2CBus({0x45: emu}), WaterTemperatureConfig())
        await sensor.init()
        return [(await sensor.measure()).temperature_c for _ in range(20)]

    readings = run_virtual(scenario())
    assert statistics.fmean(readings) == pytest.approx(9.0, abs=0.002)
    assert all(abs(t - 9.0) < 0.01 for t in readings)


def test_wrong_pack_voltages_are_decoded_by_the_power_driver(run_virtual: RunVirtual) -> None:
    volts = (12.0, 12.1, 12.2, 12.3)

    async def scenario() -> tuple[tuple[float, ...], tuple[float, ...]]:
        loop = asyncio.get_running_loop()
        emu = PowerBoardEmulator(
            loop.time,
            lambda: volts,
            FaultSchedule([fault("power", "wrong", 1.0, 1.0, bias=-0.5, scale=0.9)], "power"),
        )
        board = PowerBoard(EmulatedI2CBus({0x39: emu}), PowerConfig())
        right = await board.read_voltages()
        await asyncio.sleep(1.5)
        return right, await board.read_voltages()

    right, wrong = run_virtual(scenario())
    assert right == pytest.approx(volts, abs=VOLTAGE_LSB_V / 2)
    assert wrong == pytest.approx([v * 0.9 - 0.5 for v in volts], abs=VOLTAGE_LSB_V / 2)


# ---------------------------------------------------------------- "intermittent"

I2C_READS = {
    # device: (register, length) of a read every emulator answers
    "pressure": (BSD89_PROM[0], 2),
    "piston": (PISTON_VERSION, 2),
    "power": (POWER_VERSION, 1),
    "internal_sensor": (0xD0, 1),
    "water_temperature": (TSYS01_PROM[0], 2),
    "thrusters": (0xC0, 1),
}


def intermittent_nacks(
    run_virtual: RunVirtual, device: str, p: float, seed: int, transfers: int = 2000
) -> list[bool]:
    """Which of `transfers` reads of `device` on the simulated float's bus failed."""
    cfg = with_faults(fault(device, "intermittent", drop_probability=p))
    cfg = cfg.model_copy(update={"sim": cfg.sim.model_copy(update={"seed": seed})})
    address = getattr(cfg, BY_ID[device].section).address
    register, length = I2C_READS[device]

    async def scenario() -> list[bool]:
        world = SimWorld(cfg, asyncio.get_running_loop().time)
        failed = []
        for _ in range(transfers):
            try:
                await world.i2c.read(address, register, length)
            except DeviceIOError as exc:
                assert "intermittent" in str(exc)
                failed.append(True)
            else:
                failed.append(False)
        # The other devices are untouched.
        for other, (reg, n) in I2C_READS.items():
            if other != device:
                await world.i2c.read(getattr(cfg, BY_ID[other].section).address, reg, n)
        return failed

    return run_virtual(scenario())


@pytest.mark.parametrize("device", sorted(I2C_READS))
def test_intermittent_drops_about_p_of_the_transfers(run_virtual: RunVirtual, device: str) -> None:
    failed = intermittent_nacks(run_virtual, device, 0.25, seed=1)
    # 2000 draws: the standard deviation of the fraction is 0.0097.
    assert sum(failed) / len(failed) == pytest.approx(0.25, abs=0.035)
    assert not all(failed[:20]) and any(failed[:20])
    # Deterministic for a seed, different for another.
    assert intermittent_nacks(run_virtual, device, 0.25, seed=1) == failed
    assert intermittent_nacks(run_virtual, device, 0.25, seed=2) != failed


def test_intermittent_with_probability_one_drops_everything(run_virtual: RunVirtual) -> None:
    assert all(intermittent_nacks(run_virtual, "pressure", 1.0, seed=1, transfers=200))


def test_intermittent_lasts_its_window_only() -> None:
    clock = [0.0]
    emu = Bsd89Emulator(
        lambda: (1e5, 15.0),
        lambda: clock[0],
        FaultSchedule(
            [fault("pressure", "intermittent", 1.0, 1.0, drop_probability=1.0)], "pressure"
        ),
        random.Random(1),
        0.0,
    )
    emu.read(BSD89_PROM[0], 2)
    clock[0] = 1.5
    with pytest.raises(NackError, match="intermittent"):
        emu.read(BSD89_PROM[0], 2)
    clock[0] = 2.0
    emu.read(BSD89_PROM[0], 2)


def test_intermittent_imu_reads_a_floating_miso(run_virtual: RunVirtual) -> None:
    cfg = with_faults(fault("imu", "intermittent", drop_probability=0.3))

    async def scenario() -> tuple[list[int], int]:
        world = SimWorld(cfg, asyncio.get_running_loop().time)
        read_id = bytes((SPI_READ | WHO_AM_I, 0))
        ids = [(await world.imu_spi.transfer(read_id))[1] for _ in range(2000)]
        return ids, world.imu_spi.floating

    ids, floating = run_virtual(scenario())
    assert set(ids) == {0, ICM20948_ID}
    assert ids.count(0) == floating
    assert floating / 2000 == pytest.approx(0.3, abs=0.035)


EPOCH = datetime(2024, 6, 1, 12, 0, 0, tzinfo=UTC)


def gnss_state() -> GnssState:
    """The receiver's state, its UTC on the loop clock."""
    utc = EPOCH + timedelta(seconds=asyncio.get_running_loop().time())
    return (utc, 48.2, -3.0, True, 0.0, 0.0)


def test_intermittent_gnss_drops_about_p_of_its_sentences(run_virtual: RunVirtual) -> None:
    def run(seed: int) -> tuple[bytes, int]:
        async def scenario() -> tuple[bytes, int]:
            loop = asyncio.get_running_loop()
            emu = GnssEmulator(
                loop.time,
                gnss_state,
                random.Random(seed),
                FaultSchedule([fault("gnss", "intermittent", drop_probability=0.2)], "gnss"),
                ubx_probability=0.0,
                corrupt_probability=0.0,
            )
            data = b"".join([await emu.receive() for _ in range(500)])  # 500 epochs
            return data, emu.dropped

        return run_virtual(scenario())

    data, dropped = run(5)
    sentences = data.count(b"$")
    assert sentences + dropped == 4 * 500  # four sentences an epoch
    assert dropped / 2000 == pytest.approx(0.2, abs=0.03)
    assert data.count(b"\r\n") == sentences  # whole sentences go, never parts
    assert run(5) == (data, dropped)
    assert run(6)[0] != data


# ---------------------------------------------------------------- "slow": the wiring


def elapsed(run_virtual: RunVirtual, coro: Callable[[], Coroutine[Any, Any, object]]) -> float:
    async def timed() -> float:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await coro()
        return loop.time() - t0

    return run_virtual(timed())


def test_the_bus_waits_a_devices_latency_before_it_answers(run_virtual: RunVirtual) -> None:
    late = [0.0]
    asked: list[float] = []

    class Device:
        def write(self, register: int, data: bytes) -> None:
            asked.append(asyncio.get_running_loop().time())

        def read(self, register: int, length: int) -> bytes:
            asked.append(asyncio.get_running_loop().time())
            return bytes(length)

    bus = EmulatedI2CBus({0x10: Device(), 0x11: Device()}, latency={0x10: lambda: late[0]})

    async def scenario() -> list[float]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await bus.read(0x10, 0, 1)  # no latency now
        late[0] = 0.3
        await bus.write(0x10, 0, b"\x01")
        await bus.read(0x10, 0, 2)
        await bus.read(0x11, 0, 1)  # another device: not late
        # A timeout shorter than the latency aborts the transfer before the device.
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(0.2):
                await bus.read(0x10, 0, 1)
        return [t - t0 for t in asked]

    assert run_virtual(scenario()) == pytest.approx([0.0, 0.3, 0.6, 0.6])
    assert bus.delayed == 3


def slow_world_cfg(device: str, latency_s: float) -> Config:
    return with_faults(fault(device, "slow", 1.0, 10.0, latency_s=latency_s))


@pytest.mark.parametrize("device", [d.id for d in DEVICES])
def test_every_device_can_be_slow(run_virtual: RunVirtual, device: str) -> None:
    """In its window each transfer to the device takes latency_s longer; before it, and
    on every other device, nothing waits."""
    cfg = slow_world_cfg(device, 0.25)
    spec = BY_ID[device]

    async def scenario() -> tuple[float, float, float]:
        loop = asyncio.get_running_loop()
        _, world = sim_hardware(cfg, None, loop)
        assert world.modem is not None
        modem = world.modem

        async def transfer() -> None:
            if spec.bus == "i2c":
                register, length = I2C_READS[device]
                await world.i2c.read(getattr(cfg, spec.section).address, register, length)
            elif device == "imu":
                await world.imu_spi.transfer(bytes((SPI_READ | WHO_AM_I, 0)))
            elif device == "gnss":
                await world.gnss.send(b"$PUBX,00*33\r\n")
            else:
                await modem.send(b"AT\r")

        async def others() -> None:
            for other, (register, length) in I2C_READS.items():
                if other != device:
                    address = getattr(cfg, BY_ID[other].section).address
                    await world.i2c.read(address, register, length)
            if device != "imu":
                await world.imu_spi.transfer(bytes((SPI_READ | WHO_AM_I, 0)))

        async def took(step: Callable[[], Coroutine[Any, Any, None]]) -> float:
            t0 = loop.time()
            await step()
            return loop.time() - t0

        before = await took(transfer)
        await asyncio.sleep(1.5)
        during = await took(transfer)
        beside = await took(others)
        return before, during, beside

    before, during, beside = run_virtual(scenario())
    assert (before, during, beside) == (0.0, pytest.approx(0.25), 0.0)


def test_a_slow_gnss_delivers_its_sentences_late(run_virtual: RunVirtual) -> None:
    """The times at which each receive() returned: the window's bursts 0.4 s late."""

    async def timed() -> list[float]:
        loop = asyncio.get_running_loop()
        emu = GnssEmulator(
            loop.time,
            gnss_state,
            random.Random(1),
            FaultSchedule([fault("gnss", "slow", 3.0, 3.0, latency_s=0.4)], "gnss"),
            ubx_probability=0.0,
            corrupt_probability=0.0,
        )
        times = []
        for _ in range(8):
            data = await emu.receive()
            assert data.count(b"$") == 4
            times.append(loop.time())
        return times

    assert run_virtual(timed()) == pytest.approx([0, 1, 2, 3.4, 4.4, 5.4, 6, 7])


# ---------------------------------------------------------------- "slow": the drivers


@dataclass
class FrontendRun:
    samples: list[tuple[float, float]]
    """(time_s of each reading, loop time it was published at); not the pressure
    sensor's explicit "no reading" (NaN) samples."""
    health: list[DeviceHealth]


FRONTENDS: dict[str, tuple[type, Callable[[Bus, SimWorld, Config], Coroutine[Any, Any, None]]]] = {
    "pressure": (
        PressureSample,
        lambda bus, world, cfg: run_pressure_sensor(bus, world.i2c, cfg.pressure_sensor),
    ),
    "internal_sensor": (
        InternalSample,
        lambda bus, world, cfg: run_internal_sensor(bus, world.i2c, cfg.internal_sensor),
    ),
    "water_temperature": (
        WaterTemperature,
        lambda bus, world, cfg: run_water_temperature(bus, world.i2c, cfg.water_temperature),
    ),
    "power": (
        BatteryState,
        lambda bus, world, cfg: run_power(bus, world.i2c, cfg.power, cfg.float.battery_capacity_wh),
    ),
    "imu": (Attitude, lambda bus, world, cfg: run_imu(bus, world.imu_spi, cfg.imu)),
}
TIMEOUTS = {
    # the frontend's timeout of one measurement (s), from the default configuration
    "pressure": 0.5 + 0.03 + 2 * 0.02,
    "internal_sensor": 2 * 0.5,
    "water_temperature": 0.5 + 0.06 + 0.01,
    "power": 2 * 0.5,
    "imu": 0.5,
}
WINDOW = (20.0, 40.0)


def run_slow_frontend(run_virtual: RunVirtual, device: str, latency_s: float) -> FrontendRun:
    start, end = WINDOW
    cfg = with_faults(fault(device, "slow", start, end - start, latency_s=latency_s))
    kind, task = FRONTENDS[device]

    async def scenario() -> FrontendRun:
        loop = asyncio.get_running_loop()
        bus = Bus()
        world = SimWorld(cfg, loop.time)
        health = bus.subscribe(DeviceHealth, maxsize=10_000)
        samples = bus.subscribe(kind, maxsize=100_000)
        received: list[tuple[float, float]] = []

        async def receive() -> None:
            while True:
                message = await samples.get()
                if not (isinstance(message, PressureSample) and math.isnan(message.pressure_pa)):
                    received.append((message.time_s, loop.time()))

        async with asyncio.TaskGroup() as tg:
            tasks = [tg.create_task(task(bus, world, cfg)), tg.create_task(receive())]
            await asyncio.sleep(end + 20.0)
            for t in tasks:
                t.cancel()
        return FrontendRun(received, [h for h in health.drain() if h.device == device])

    return run_virtual(scenario())


@pytest.mark.parametrize("device", sorted(FRONTENDS))
def test_a_latency_beyond_the_timeout_is_a_device_down(
    run_virtual: RunVirtual, device: str
) -> None:
    run = run_slow_frontend(run_virtual, device, TIMEOUTS[device] + 0.2)
    start, end = WINDOW
    assert run.health[0].healthy and run.health[0].time_s < start
    downs = [h for h in run.health if not h.healthy]
    assert downs, run.health
    assert start <= downs[0].time_s < start + 2.0
    assert "no answer" in downs[0].reason and device in downs[0].reason
    assert all(start <= h.time_s < end + 1.0 for h in downs)
    # Nothing measured in the window is published, and the device comes back after it.
    assert not [t for t, _ in run.samples if start + 0.5 <= t < end - 0.5]
    assert run.health[-1].healthy and run.health[-1].time_s >= end


SMALL = {
    # device: (a latency well inside its timeout and period, s; its period, s; the
    # transfers of a measurement after the time it is stamped with)
    "pressure": (0.02, 0.2, 1),  # read the ADC (and every 5th, D2 too); stamped when
    # the D1 conversion begins, once its command is through: when the sensor sampled
    "internal_sensor": (0.05, 1.0, 3),  # forced mode, status and control, data
    "water_temperature": (0.05, 1.0, 2),  # convert, read the ADC
    "power": (0.1, 5.0, 2),  # voltages, version
    "imu": (0.005, 0.1, 1),  # one burst read
}


@pytest.mark.parametrize("device", sorted(FRONTENDS))
def test_a_small_latency_makes_late_samples(run_virtual: RunVirtual, device: str) -> None:
    latency, period, transfers = SMALL[device]
    run = run_slow_frontend(run_virtual, device, latency)
    start, end = WINDOW
    assert [h.healthy for h in run.health] == [True]  # never down
    delay = [(t, published - t) for t, published in run.samples]
    inside = [d for t, d in delay if start + 1.0 <= t < end - 1.0]
    outside = [d for t, d in delay if t < start - 1.0 or t >= end + 1.0]
    # Every period still gives its reading...
    assert len(inside) >= round((end - start - 2.0) / period) - 1
    # ... later: each transfer of a measurement is latency_s later.
    assert min(inside) == pytest.approx(min(outside) + transfers * latency)
    assert sorted(outside)[len(outside) // 2] < sorted(inside)[len(inside) // 2]


def test_slow_piston_board_exchange_times_out_beyond_its_timeout(run_virtual: RunVirtual) -> None:
    def exchange(latency_s: float) -> float:
        cfg = slow_world_cfg("piston", latency_s)

        async def scenario() -> float:
            loop = asyncio.get_running_loop()
            world = SimWorld(cfg, loop.time)
            board = PistonBoard(world.i2c, PistonConfig())
            await asyncio.sleep(1.0)
            t0 = loop.time()
            await board.exchange(100)  # a write and a read
            return loop.time() - t0

        return run_virtual(scenario())

    assert exchange(0.2) == pytest.approx(0.4)
    with pytest.raises(DeviceTimeout, match=r"piston board at 0x38: no answer within 0\.5 s"):
        exchange(0.3)


def test_slow_power_board_and_thruster_board_time_out(run_virtual: RunVirtual) -> None:
    async def power(latency_s: float) -> float:
        loop = asyncio.get_running_loop()
        world = SimWorld(slow_world_cfg("power", latency_s), loop.time)
        board = PowerBoard(world.i2c, PowerConfig())
        await asyncio.sleep(1.0)
        t0 = loop.time()
        block, version = await board.sample()
        assert len(block) == 8 and version == 0x09
        return loop.time() - t0

    async def thrusters(latency_s: float) -> float:
        loop = asyncio.get_running_loop()
        world = SimWorld(slow_world_cfg("thrusters", latency_s), loop.time)
        board = ThrusterBoard(world.i2c, ThrustersConfig())
        await asyncio.sleep(1.0)
        t0 = loop.time()
        await board.command(0.5, 0.5)
        return loop.time() - t0

    assert run_virtual(power(0.1)) == pytest.approx(0.2)
    with pytest.raises(DeviceTimeout, match="power board at 0x39: no answer"):
        run_virtual(power(0.3))
    assert run_virtual(thrusters(0.4)) == pytest.approx(0.4)
    with pytest.raises(DeviceTimeout, match="thruster board at 0x20: no answer"):
        run_virtual(thrusters(0.6))


def test_slow_gnss_is_late_below_its_timeout_and_down_beyond(run_virtual: RunVirtual) -> None:
    def run(latency_s: float) -> tuple[list[GnssFix], list[DeviceHealth]]:
        async def scenario() -> tuple[list[GnssFix], list[DeviceHealth]]:
            loop = asyncio.get_running_loop()
            bus = Bus()
            sub = bus.subscribe(GnssFix, DeviceHealth, maxsize=10_000)
            emu = GnssEmulator(
                loop.time,
                gnss_state,
                random.Random(1),
                FaultSchedule([fault("gnss", "slow", 10.0, 20.0, latency_s=latency_s)], "gnss"),
                ubx_probability=0.0,
                corrupt_probability=0.0,
            )
            task = asyncio.create_task(run_gnss(bus, emu, GnssConfig()))
            await asyncio.sleep(50.0)
            task.cancel()
            messages = sub.drain()
            return (
                [m for m in messages if isinstance(m, GnssFix)],
                [m for m in messages if isinstance(m, DeviceHealth)],
            )

        return run_virtual(scenario())

    fixes, health = run(0.5)
    assert [h.healthy for h in health] == [True]
    late = [f.time_s % 1.0 for f in fixes if 11.0 <= f.time_s < 29.0]
    on_time = [f.time_s % 1.0 for f in fixes if f.time_s < 10.0 or f.time_s >= 31.0]
    assert len(late) == 18 and late == pytest.approx([0.5] * 18)
    assert on_time == pytest.approx([0.0] * len(on_time))

    fixes, health = run(4.0)  # beyond [gnss] timeout_s (3 s)
    assert [h.healthy for h in health] == [True, False, True]
    assert 10.0 < health[1].time_s <= 14.0 and "no valid NMEA for 3 s" in health[1].reason
    assert not [f for f in fixes if 11.0 <= f.time_s < 30.0]
    assert health[2].time_s >= 30.0


def test_slow_modem_answers_late_or_times_out(run_virtual: RunVirtual) -> None:
    async def command(latency_s: float) -> float:
        loop = asyncio.get_running_loop()
        emulator = IridiumEmulator(
            loop.time,
            faults=FaultSchedule([fault("modem", "slow", latency_s=latency_s)], "modem"),
        )
        modem = IridiumModem(emulator, timeout_s=2.0)
        t0 = loop.time()
        assert await modem.command("AT") == []
        return loop.time() - t0

    # The command's send, then each receive() of its reply (echo and OK), are late.
    assert run_virtual(command(0.3)) >= 0.6
    with pytest.raises(ModemTimeout):
        run_virtual(command(2.5))
