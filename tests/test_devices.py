"""The device registry: every row has its section, its emulator, its probe and its faults."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from pydantic import ValidationError

from seabotd.cli import main
from seabotd.config import Config, FaultConfig
from seabotd.devices import BY_ID, DEVICES, device
from seabotd.drivers.piston import FIRMWARE_VERSION as PISTON_FIRMWARE
from seabotd.errors import DeviceIOError
from seabotd.hardware import device_locations, hardware_devices
from seabotd.probe import probe_devices
from seabotd.sim.hardware import sim_hardware
from tests.conftest import RunVirtual


def test_ids_are_unique_and_every_section_has_a_backend() -> None:
    assert len(BY_ID) == len(DEVICES)
    cfg = Config()
    for spec in DEVICES:
        section = getattr(cfg, spec.section)
        assert section.backend == "sim", spec
        assert {"off", "nack", "garbage", "stuck"} <= spec.faults, spec
    assert {d.id for d in DEVICES if d.required} == {"pressure", "piston", "power"}


def test_unknown_device_is_named_with_the_known_ones() -> None:
    with pytest.raises(KeyError, match="known: pressure, piston"):
        device("sonar")


def test_every_device_is_located_and_probed_in_simulation(run_virtual: RunVirtual) -> None:
    cfg = Config()
    where = device_locations(cfg, "i2c-1")
    assert set(where) == set(BY_ID)
    assert where["piston"] == ("i2c-1", "0x38")
    assert where["gnss"] == ("serial", "/dev/ttyAMA0")

    async def scenario() -> list[str]:
        hardware, _ = sim_hardware(cfg, None, asyncio.get_running_loop())
        return [r.device for r in await probe_devices(cfg, hardware) if r.ok]

    assert set(run_virtual(scenario())) == set(BY_ID)


def test_a_fault_kind_a_device_cannot_suffer_is_refused_by_name() -> None:
    with pytest.raises(ValidationError, match="the water temperature cannot suffer 'jam'"):
        FaultConfig.model_validate({"device": "water_temperature", "kind": "jam", "start_s": 0})
    with pytest.raises(ValidationError, match="unknown device 'sonar'"):
        FaultConfig.model_validate({"device": "sonar", "kind": "off", "start_s": 0})
    off = FaultConfig.model_validate({"device": "gnss", "kind": "off", "start_s": 0})
    assert off.kind == "nack"


def test_hardware_backends_are_listed() -> None:
    cfg = Config.model_validate(
        {"gnss": {"backend": "hardware"}, "water_temperature": {"backend": "hardware"}}
    )
    assert hardware_devices(cfg) == ("water_temperature", "gnss")
    assert hardware_devices(Config()) == ()


def test_a_real_i2c_device_needs_the_real_bus(run_virtual: RunVirtual) -> None:
    """Without the Pi's bus, the real device's transfers fail with why; the emulated
    devices beside it still answer."""
    cfg = Config.model_validate(
        {"i2c": {"device": "/dev/i2c-nope"}, "water_temperature": {"backend": "hardware"}}
    )

    async def scenario() -> bytes:
        hardware, _ = sim_hardware(cfg, None, asyncio.get_running_loop())
        with pytest.raises(DeviceIOError, match="cannot open I2C bus '/dev/i2c-nope'"):
            await hardware.i2c.write(cfg.water_temperature.address, 0x1E)
        return await hardware.i2c.read(cfg.piston.address, 0xC0, 1)  # the emulated board

    assert run_virtual(scenario()) == bytes([PISTON_FIRMWARE])


def test_the_cli_refuses_max_speed_with_a_real_device(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[imu]\nbackend = "hardware"\n')
    assert main(["--sim", "--speed", "max", "--config", str(cfg), "--no-log"]) == 2
    err = capsys.readouterr().err
    assert 'imu on backend = "hardware": the simulation runs in real time' in err
