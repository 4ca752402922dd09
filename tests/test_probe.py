"""`seabotd probe`: every device checked once, a wrong or missing one named in one line."""

from __future__ import annotations

import asyncio
import json
import os
import threading
import time
import tty
from pathlib import Path

import pytest

from seabotd.cli import main
from seabotd.config import Config
from seabotd.probe import ProbeRow, probe_devices
from seabotd.sim.hardware import sim_hardware
from tests.conftest import RunVirtual

DEVICES = {
    "pressure",
    "piston",
    "internal_sensor",
    "water_temperature",
    "power",
    "thrusters",
    "imu",
    "gnss",
    "modem",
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


@pytest.mark.parametrize("sim", [True, False], ids=["sim-with-a-real-power-board", "hardware"])
def test_a_missing_i2c_bus_fails_each_device_on_it_and_probes_the_rest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], sim: bool
) -> None:
    """No I2C bus: one row per device, each on that bus failing with why (it was one line
    for the whole probe, no row, and nothing else checked)."""
    cfg = tmp_path / "c.toml"
    cfg.write_text('[i2c]\ndevice = "/nonexistent/i2c-9"\n[power]\nbackend = "hardware"\n')
    args = ["probe", "--json", "--config", str(cfg)]
    assert main([*args, "--sim"] if sim else args) == 1
    rows = {r["device"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(rows) == DEVICES
    on_the_bus = {"power"} if sim else {d for d in DEVICES if rows[d]["bus"] == "i2c-9"}
    if not sim:
        assert on_the_bus == DEVICES - {"imu", "gnss", "modem"}
    for device in on_the_bus:
        row = rows[device]
        assert not row["ok"] and not row["found"]
        where = f"{device} on i2c-9 at {row['address']}: "
        assert (
            row["problem"]
            == where + "cannot open I2C bus '/nonexistent/i2c-9': No such file or directory"
        )
    if sim:
        assert all(r["ok"] for d, r in rows.items() if d != "power"), rows


def test_a_bad_config_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[power]\nwatchdog_min = 0\n")
    assert main(["probe", "--sim", "--config", str(cfg)]) == 2
    assert capsys.readouterr().err.startswith("seabotd: error: ")


def probe_sim(run_virtual: RunVirtual, cfg: Config) -> list[ProbeRow]:
    async def scenario() -> list[ProbeRow]:
        hardware, _ = sim_hardware(cfg, None, asyncio.get_running_loop())
        return await probe_devices(cfg, hardware)

    return run_virtual(scenario())


def with_faults(*rows: tuple[str, str]) -> Config:
    faults = [{"device": d, "kind": k, "start_s": 0.0} for d, k in rows]
    return Config.model_validate({"sim": {"faults": faults}})


def test_a_wrong_identity_is_named(run_virtual: RunVirtual) -> None:
    """A BMP280 where the BME280 should be: the leak detector has no humidity sensor."""
    rows = probe_sim(run_virtual, with_faults(("internal_sensor", "identity")))
    bad = [r for r in rows if not r.ok]
    assert [r.device for r in bad] == ["internal_sensor"]
    assert bad[0].problem.startswith("internal_sensor on sim-i2c at 0x76: ")
    assert "BMP280" in bad[0].problem


@pytest.mark.parametrize(
    ("device", "expected"),
    [
        ("piston", "piston on sim-i2c at 0x38: firmware 0x07, expected 0x08"),
        ("power", "power on sim-i2c at 0x39: firmware 0x08, expected 0x09"),
        ("pressure", "pressure on sim-i2c at 0x77: "),
    ],
)
def test_every_identity_fault_is_named(run_virtual: RunVirtual, device: str, expected: str) -> None:
    rows = probe_sim(run_virtual, with_faults((device, "identity")))
    bad = [r for r in rows if not r.ok]
    assert [r.device for r in bad] == [device]
    assert bad[0].problem.startswith(expected), bad[0].problem


def test_a_device_that_does_not_answer_is_found_no(run_virtual: RunVirtual) -> None:
    off = ("piston", "internal_sensor", "water_temperature", "power", "thrusters")
    rows = probe_sim(run_virtual, with_faults(*((d, "off") for d in off)))
    missing = {r.device for r in rows if not r.found}
    assert missing == set(off)
    piston = next(r for r in rows if r.device == "piston")
    assert piston.problem.startswith("piston on sim-i2c at 0x38: ")


def test_a_real_capture_on_a_pty_reaches_probe_through_the_hardware_backend(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A real receiver capture (Quectel L76K) written to a pty, [gnss] backend =
    "hardware": probe --sim reads it through pyserial-asyncio-fast as it would a USB
    receiver (in real time)."""
    capture = Path(__file__).parent / "data" / "nmea" / "quectel-l76k-nmea.log"
    data = capture.read_bytes()
    master, slave = os.openpty()
    tty.setraw(master)
    stop = threading.Event()

    def feed() -> None:
        pos = 0
        while not stop.is_set():
            try:
                pos += os.write(master, data[pos % len(data) : pos % len(data) + 256])
            except OSError:
                return
            time.sleep(0.01)

    writer = threading.Thread(target=feed, daemon=True)
    writer.start()
    port = os.ttyname(slave)
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[gnss]\nbackend = "hardware"\nport = "{port}"\nbaud = 9600\n')
    try:
        code = main(["probe", "--sim", "--json", "--config", str(cfg)])
    finally:
        stop.set()
        writer.join(2.0)
        os.close(master)
        os.close(slave)
    rows = json.loads(capsys.readouterr().out)
    assert code == 0, rows
    gnss = next(r for r in rows if r["device"] == "gnss")
    assert gnss["address"] == port and gnss["bus"] == "serial"
    assert gnss["ok"] and gnss["identity"].startswith("NMEA 0183")
    # the capture's position (Seattle), not the simulated float's start (48.19830, -3.01680)
    assert gnss["reading"].startswith("47.66"), gnss["reading"]


@pytest.mark.parametrize(
    ("device", "fault", "expected"),
    [
        (
            "pressure",
            {"kind": "wrong", "bias": 600_000.0},
            "outside the plausible 85000..600000 Pa",
        ),
        (
            "power",
            {"kind": "drop"},
            "pack 0 8.41 V, pack 1 8.41 V, pack 2 8.41 V, pack 3 8.41 V below 10 V",
        ),
        (
            "internal_sensor",
            {"kind": "wrong", "bias": 80.0},
            "humidity 100 %RH above 70 % (a leak?)",
        ),
        (
            "water_temperature",
            {"kind": "wrong", "bias": -600.0},
            "is no natural water (-5..45 degC)",
        ),
    ],
)
def test_a_device_that_answers_with_a_reading_the_float_cannot_use_fails(
    run_virtual: RunVirtual, device: str, fault: dict[str, object], expected: str
) -> None:
    """Identity right, reading wrong: a sensor beyond its range, flat batteries, a wet
    hull, an impossible water temperature were all 'ok' (the daemon would refuse or
    abort the dive on most of them)."""
    cfg = Config.model_validate({"sim": {"faults": [{"device": device, "start_s": 0.0, **fault}]}})
    rows = probe_sim(run_virtual, cfg)
    bad = [r for r in rows if not r.ok]
    assert [r.device for r in bad] == [device]
    assert bad[0].found and bad[0].reading
    assert bad[0].problem.startswith(f"{device} on sim-i2c at "), bad[0].problem
    assert bad[0].problem.endswith(expected), bad[0].problem


class Talker:
    """A GNSS port that sends `chunks`, one every 0.1 s, then nothing."""

    def __init__(self, chunks: list[bytes]) -> None:
        self.chunks = chunks

    async def receive(self, max_bytes: int = 4096) -> bytes:
        await asyncio.sleep(0.1)
        if self.chunks:
            return self.chunks.pop(0)
        await asyncio.Event().wait()
        return b""

    async def send(self, data: bytes) -> None:
        pass

    async def close(self) -> None:
        pass


def probe_gnss(run_virtual: RunVirtual, chunks: list[bytes]) -> ProbeRow:
    cfg = Config()

    async def scenario() -> list[ProbeRow]:
        hardware, _ = sim_hardware(cfg, None, asyncio.get_running_loop())

        async def talker() -> Talker:
            return Talker(list(chunks))

        hardware.serial["gnss"] = talker
        return await probe_devices(cfg, hardware, only={"gnss"})

    (row,) = run_virtual(scenario())
    return row


def nmea(body: str) -> bytes:
    checksum = 0
    for c in body.encode():
        checksum ^= c
    return f"${body}*{checksum:02X}\r\n".encode()


def test_a_receiver_that_talks_without_valid_nmea_is_not_said_silent(
    run_virtual: RunVirtual,
) -> None:
    """Bytes but no sentence (a wrong baud, UBX only): named as such, not 'no answer'."""
    row = probe_gnss(run_virtual, [bytes(range(256))] * 4 + [b"$GPGGA,1,2*00\r\n"])
    assert not row.ok and not row.found
    assert "1039 bytes in 3 s but no valid NMEA sentence" in row.problem, row.problem
    assert "1 bad checksums" in row.problem and "wrong baud" in row.problem


def test_the_gnss_reading_is_a_whole_epoch_not_the_half_one_before_it(
    run_virtual: RunVirtual,
) -> None:
    """Listening began after an epoch's GGA: its RMC alone (no satellites) was given."""
    rmc = "GNRMC,{t},A,4811.898,N,00301.008,W,0.1,90.0,170626,,,A"
    gga = "GNGGA,{t},4811.898,N,00301.008,W,1,14,0.9,10.0,M,50.0,M,,"
    row = probe_gnss(
        run_virtual,
        [
            nmea(rmc.format(t="120000.00")),
            nmea(gga.format(t="120001.00")) + nmea(rmc.format(t="120001.00")),
        ],
    )
    assert row.ok, row.problem
    assert row.reading == "48.19830, -3.01680, 14 satellites", row.reading


def test_valid_sentences_that_never_make_an_epoch_are_not_said_invalid(
    run_virtual: RunVirtual,
) -> None:
    """GGA sentences, always of one time and no RMC: 'no valid NMEA sentence (0 bad
    checksums, 0 garbage bytes): wrong baud?' of a receiver that talked good NMEA. Its
    epoch, waiting for the RMC, is the reading."""
    gga = nmea("GNGGA,120000.00,4811.898,N,00301.008,W,1,14,0.9,10.0,M,50.0,M,,")
    row = probe_gnss(run_virtual, [gga] * 5)
    assert row.ok, row.problem
    assert row.identity == "NMEA 0183 (an epoch without its GGA or RMC)"
    assert row.reading == "48.19830, -3.01680, 14 satellites", row.reading
    gsv = nmea("GPGSV,1,1,00")
    row = probe_gnss(run_virtual, [gsv] * 5)
    assert not row.ok
    assert "5 valid NMEA sentences in 3 s but no fix" in row.problem, row.problem
