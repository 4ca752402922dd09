"""`seabotd probe`: every device checked once, a wrong or missing one named in one line."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest

from seabotd.cli import main
from seabotd.clock import VirtualTimeLoop
from seabotd.config import Config
from seabotd.drivers.serial import ByteStream
from seabotd.probe import ProbeRow, probe_devices
from seabotd.sim.bme280 import Bme280Emulator
from seabotd.sim.i2c import EmulatedI2CBus
from seabotd.sim.world import SimWorld

DEVICES = {
    "pressure",
    "piston",
    "internal_sensor",
    "water_temperature",
    "power",
    "thrusters",
    "gnss",
}


def test_probe_sim_finds_every_device(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["probe", "--sim", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["device"] for r in rows} == DEVICES
    for r in rows:
        assert {"device", "bus", "address", "found", "identity", "reading", "ok"} <= set(r)
        assert r["found"] and r["ok"] and r["reading"], r
    gnss = next(r for r in rows if r["device"] == "gnss")
    assert "48.19830" in gnss["reading"]


def test_a_gnss_port_that_does_not_exist_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[gnss]\nbackend = "hardware"\nport = "/dev/ttyNOPE9"\n')
    assert main(["probe", "--sim", "--config", str(cfg)]) == 1
    out = capsys.readouterr()
    assert "Traceback" not in out.err + out.out
    assert "gnss on serial at /dev/ttyNOPE9:" in out.out
    assert "FAIL" in out.out


def test_a_bad_config_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[power]\nwatchdog_min = 0\n")
    assert main(["probe", "--sim", "--config", str(cfg)]) == 2
    assert capsys.readouterr().err.startswith("seabotd: error: ")


def test_a_wrong_identity_is_named() -> None:
    """A BMP280 where the BME280 should be: the leak detector has no humidity sensor."""

    async def scenario() -> list[ProbeRow]:
        loop = asyncio.get_running_loop()
        cfg = Config()
        world = SimWorld(cfg, loop.time)
        bmp = Bme280Emulator(lambda: (70e3, 20.0, 30.0), loop.time, chip_id=0x58)
        devices = {
            cfg.pressure_sensor.address: world.pressure,
            cfg.piston.address: world.piston,
            cfg.internal_sensor.address: bmp,
            cfg.water_temperature.address: world.water,
            cfg.power.address: world.power,
            cfg.thrusters.address: world.thrusters,
        }

        async def gnss() -> ByteStream:
            return world.gnss

        return await probe_devices(cfg, EmulatedI2CBus(devices), "sim-i2c", gnss, "emulated")

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        rows = runner.run(scenario())
    bad = [r for r in rows if not r.ok]
    assert [r.device for r in bad] == ["internal_sensor"]
    assert bad[0].problem.startswith("internal_sensor on sim-i2c at 0x76: ")
    assert "BMP280" in bad[0].problem


def test_a_device_that_does_not_answer_is_found_no() -> None:
    async def scenario() -> list[ProbeRow]:
        loop = asyncio.get_running_loop()
        cfg = Config()
        world = SimWorld(cfg, loop.time)
        devices = {cfg.pressure_sensor.address: world.pressure}  # nothing else on the bus

        async def gnss() -> ByteStream:
            return world.gnss

        return await probe_devices(cfg, EmulatedI2CBus(devices), "sim-i2c", gnss, "emulated")

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        rows = runner.run(scenario())
    missing = {r.device for r in rows if not r.found}
    assert missing == {"piston", "internal_sensor", "water_temperature", "power", "thrusters"}
    piston = next(r for r in rows if r.device == "piston")
    assert piston.problem.startswith("piston on sim-i2c at 0x38: ")
