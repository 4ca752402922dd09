"""`seabotd probe [--config F] [--sim] [--json]`: check each of the float's devices once.

One row per device: bus, address or port, found, identity, one live reading, verdict.
Exit 0 when every device answers as expected, 1 otherwise, 2 for a bad config. Each
check is bounded by its device's timeout; a missing or wrong device is one line naming
the device, the bus, the address and what was expected.
"""

from __future__ import annotations

import asyncio
import json
import math
import sys
from collections.abc import Awaitable, Callable, Collection, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from seabotd.config import Config, load_config
from seabotd.devices import DEVICES
from seabotd.drivers.bme280 import Bme280
from seabotd.drivers.bsd89 import plausibility_limits, pressure_backend
from seabotd.drivers.icm20948 import INIT_WAITS_S, Icm20948, attitude_of
from seabotd.drivers.nmea import FixAssembler, NmeaReader
from seabotd.drivers.piston import FIRMWARE_VERSION as PISTON_FIRMWARE
from seabotd.drivers.piston import PistonBoard
from seabotd.drivers.power import FIRMWARE_VERSION as POWER_FIRMWARE
from seabotd.drivers.power import PowerBoard
from seabotd.drivers.thrusters import ThrusterBoard
from seabotd.drivers.tsys01 import Tsys01
from seabotd.errors import SeabotError
from seabotd.estimation.attitude import MagnetometerCorrection
from seabotd.hardware import Hardware, hardware_devices
from seabotd.immutable import immutable
from seabotd.messages import GnssFix
from seabotd.usage import OneLineParser

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
IMU_TRIES = 5
"""Reads probe makes for one with a magnetometer measurement (the AK09916 runs at 100 Hz)."""
GNSS_LISTEN_S = 3.0
"""How long probe listens to the GNSS receiver for one valid sentence (it talks at 1 Hz)."""


@immutable
class ProbeRow:
    device: str
    bus: str
    address: str
    found: bool
    identity: str
    reading: str
    ok: bool
    problem: str


Check = Callable[[], Awaitable[tuple[str, str, str]]]
"""Returns (identity, reading, problem: '' when as expected); raises on no answer."""


async def _row(device: str, bus: str, address: str, timeout_s: float, check: Check) -> ProbeRow:
    try:
        async with asyncio.timeout(timeout_s):
            identity, reading, problem = await check()
    except (SeabotError, OSError, TimeoutError) as exc:
        why = str(exc) or "no answer within the timeout"
        return ProbeRow(
            device, bus, address, False, "", "", False, f"{device} on {bus} at {address}: {why}"
        )
    problem = f"{device} on {bus} at {address}: {problem}" if problem else ""
    return ProbeRow(device, bus, address, True, identity, reading, not problem, problem)


def _hex(address: int) -> str:
    return f"0x{address:02x}"


MODEM_BOOT_S = 10.0
"""The modem answers `AT` about a second after it is powered; it is given this long."""


async def probe_devices(
    cfg: Config,
    hardware: Hardware,
    only: Collection[str] | None = None,
    readings: bool = True,
) -> list[ProbeRow]:
    """Check every device of the registry once (or those in `only`), in turn: the I2C
    bus is shared. `readings=False` checks only that each device answers with the
    right identity (the daemon's preflight: a bad reading is the drivers' business)."""
    i2c = hardware.i2c

    async def pressure() -> tuple[str, str, str]:
        sensor = pressure_backend(i2c, cfg.pressure_sensor)
        await sensor.init()  # checks the PROM (the MS5837's CRC-4 too)
        name = "MS5837-30BA" if cfg.pressure_sensor.model == "ms5837" else "89BSD"
        if not readings:
            return f"{name}, PROM ok", "", ""
        reading = await sensor.sample()
        return (
            f"{name}, PROM ok",
            f"{reading.pressure_pa:.0f} Pa, {reading.temperature_c:.1f} degC",
            pressure_problem(reading.pressure_pa, reading.over_range, cfg),
        )

    async def piston() -> tuple[str, str, str]:
        board = PistonBoard(i2c, cfg.piston)
        version = await board.version()
        problem = (
            ""
            if version == PISTON_FIRMWARE
            else f"firmware 0x{version:02x}, expected 0x{PISTON_FIRMWARE:02x}"
        )
        if not readings:
            return f"piston board, firmware 0x{version:02x}", "", problem
        state = await board.read_state()
        return (
            f"piston board, firmware 0x{version:02x}",
            f"position {state.position_ticks} ticks, {state.mode}",
            problem,
        )

    async def internal() -> tuple[str, str, str]:
        sensor = Bme280(i2c, cfg.internal_sensor)
        await sensor.init()  # refuses a BMP280 (no humidity) by name
        r = await sensor.measure()
        return (
            "BME280",
            f"{r.pressure_pa:.0f} Pa, {r.temperature_c:.1f} degC, {r.humidity_pct:.0f} %RH",
            hull_problem(r.pressure_pa, r.humidity_pct, cfg),
        )

    async def water() -> tuple[str, str, str]:
        sensor = Tsys01(i2c, cfg.water_temperature)
        await sensor.init()
        r = await sensor.measure()
        return "TSYS01", f"{r.temperature_c:.2f} degC", water_problem(r.temperature_c)

    async def power() -> tuple[str, str, str]:
        board = PowerBoard(i2c, cfg.power)
        version = await board.version()
        problem = (
            ""
            if version == POWER_FIRMWARE
            else f"firmware 0x{version:02x}, expected 0x{POWER_FIRMWARE:02x}"
        )
        if not readings:
            return f"power board, firmware 0x{version:02x}", "", problem
        volts = await board.read_voltages()
        return (
            f"power board, firmware 0x{version:02x}",
            "packs " + " ".join(f"{v:.2f}" for v in volts) + " V",
            problem or battery_problem(volts, cfg),
        )

    async def thrusters() -> tuple[str, str, str]:
        board = ThrusterBoard(i2c, cfg.thrusters)
        await board.stop()  # the board has nothing to read: an acknowledged stop is its answer
        return "thruster board (write only)", "stop acknowledged", ""

    async def imu() -> tuple[str, str, str]:
        spi = hardware.spi["imu"]()
        sensor = Icm20948(spi, cfg.imu)
        await sensor.init()  # WHO_AM_I (an MPU-9250 is refused by name) and the AK09916
        if not readings:
            return "ICM-20948 + AK09916", "", ""
        correct = MagnetometerCorrection(cfg.imu.hard_iron_ut, cfg.imu.soft_iron)
        attitude = None
        for _ in range(IMU_TRIES):
            await asyncio.sleep(cfg.imu.period_s)
            attitude = attitude_of(0.0, await sensor.measure(), correct, cfg.imu.declination_deg)
            if math.isfinite(attitude.heading_deg):
                break
        assert attitude is not None
        return (
            "ICM-20948 + AK09916",
            f"roll {attitude.roll_deg:.1f}, pitch {attitude.pitch_deg:.1f}, "
            f"heading {attitude.heading_deg:.0f} deg",
            "",
        )

    async def gnss() -> tuple[str, str, str]:
        stream = await hardware.serial["gnss"]()
        reader, fixes = NmeaReader(), FixAssembler()
        received = 0
        half: tuple[str, GnssFix] | None = None  # a half epoch, if nothing better comes

        def row(what: str, fix: GnssFix) -> tuple[str, str, str]:
            where = f"{fix.lat_deg:.5f}, {fix.lon_deg:.5f}" if fix.positioned else "no fix"
            return f"NMEA 0183 ({what})", f"{where}, {fix.satellites} satellites", ""

        try:
            async with asyncio.timeout(GNSS_LISTEN_S):
                while True:
                    data = await stream.receive()
                    if not data:
                        raise SeabotError("the port closed")
                    received += len(data)
                    for s in reader.feed(data):
                        for fix in fixes.add(s, 0.0):
                            if not fixes.waiting:  # a whole epoch (GGA and RMC)
                                return row(s[1:6], fix)
                            half = half or (s[1:6], fix)
        except TimeoutError:
            if half is not None:
                return row(*half)
            pending = fixes.flush()  # an epoch still waiting for its other sentence
            if pending:
                return row("an epoch without its GGA or RMC", pending[0])
            if not received:
                raise
            st = reader.statistics()
            if st.sentences:
                used = fixes.statistics()
                raise SeabotError(
                    f"{st.sentences} valid NMEA sentences in {GNSS_LISTEN_S:g} s but no fix "
                    f"({used.used} GGA/RMC/ZDA used, {used.parse_errors} unparsable, "
                    f"{used.ignored} of other types): is the receiver's GGA/RMC output off?"
                ) from None
            raise SeabotError(
                f"{received} bytes in {GNSS_LISTEN_S:g} s but no valid NMEA sentence "
                f"({st.ubx_frames} UBX frames, {st.bad_checksum} bad checksums, "
                f"{st.garbage_bytes} garbage bytes): wrong baud, or NMEA output off?"
            ) from None
        finally:
            await stream.close()

    async def modem() -> tuple[str, str, str]:
        from seabotd.drivers.iridium import IridiumModem

        line = hardware.gpio["modem_power"]()
        stream = await hardware.serial["modem"]()
        driver = IridiumModem(stream, timeout_s=cfg.modem.timeout_s)
        try:
            await driver.power_on(line, MODEM_BOOT_S)
            bars = await driver.signal_quality(fast=True)
            return "Iridium SBD (AT)", f"signal {bars}/5", ""
        finally:
            driver.power_off(line)
            await stream.close()

    checks: dict[str, tuple[float, Check]] = {
        "pressure": (cfg.pressure_sensor.timeout_s + 0.5, pressure),
        "piston": (cfg.piston.timeout_s * 4, piston),
        "power": (cfg.power.timeout_s * 4, power),
        "internal_sensor": (cfg.internal_sensor.timeout_s * 4, internal),
        "water_temperature": (cfg.water_temperature.timeout_s * 4, water),
        "thrusters": (cfg.thrusters.timeout_s * 2, thrusters),
        "imu": (cfg.imu.timeout_s + INIT_WAITS_S + IMU_TRIES * cfg.imu.period_s + 1.0, imu),
        "gnss": (GNSS_LISTEN_S + 2.0, gnss),
        "modem": (MODEM_BOOT_S + 2 * cfg.modem.timeout_s + 1.0, modem),
    }
    rows = []
    for spec in DEVICES:
        if (only is not None and spec.id not in only) or spec.id not in checks:
            continue
        bus, address = hardware.where[spec.id]
        timeout_s, check = checks[spec.id]
        rows.append(await _row(spec.id, bus, address, timeout_s, check))
    return rows


WATER_RANGE_C = (-5.0, 45.0)
"""Natural water, from brine below 0 degC to a warm lagoon: a TSYS01 outside is wrong."""


def pressure_problem(pressure_pa: float, over_range: bool, cfg: Config) -> str:
    """Why a pressure reading is not one the float can use ('' when it is). Pure."""
    limits = plausibility_limits(cfg.pressure_sensor)
    if over_range or not limits.min_pa <= pressure_pa <= limits.max_pa:
        return (
            f"reading {pressure_pa:.0f} Pa outside the plausible "
            f"{limits.min_pa:.0f}..{limits.max_pa:.0f} Pa"
        )
    return ""


def hull_problem(pressure_pa: float, humidity_pct: float, cfg: Config) -> str:
    """Why the hull's reading would refuse a dive (a leak), as the pre-dive checks do. Pure."""
    if not humidity_pct <= cfg.safety.max_humidity_pct:
        return f"humidity {humidity_pct:.0f} %RH above {cfg.safety.max_humidity_pct:g} % (a leak?)"
    if not pressure_pa <= cfg.safety.max_internal_pressure_pa:
        return (
            f"hull pressure {pressure_pa:.0f} Pa above {cfg.safety.max_internal_pressure_pa:.0f}"
            " Pa (a leak, or not pumped down?)"
        )
    return ""


def water_problem(temperature_c: float) -> str:
    """Why a water temperature cannot be true ('' when it can). Pure."""
    low, high = WATER_RANGE_C
    if not low <= temperature_c <= high:
        return f"{temperature_c:.2f} degC is no natural water ({low:g}..{high:g} degC)"
    return ""


def battery_problem(volts: Sequence[float], cfg: Config) -> str:
    """The packs below `[safety] min_pack_v` ('' when none is). Pure."""
    low = [f"pack {i} {v:.2f} V" for i, v in enumerate(volts) if not v >= cfg.safety.min_pack_v]
    if low:
        return ", ".join(low) + f" below {cfg.safety.min_pack_v:g} V"
    return ""


def format_rows(rows: Sequence[ProbeRow]) -> str:
    lines = [f"{'device':18} {'bus':8} {'address':14} found  {'identity':30} reading  -> verdict"]
    for r in rows:
        verdict = "ok" if r.ok else "FAIL"
        lines.append(
            f"{r.device:18} {r.bus:8} {r.address:14} {'yes' if r.found else 'no':5}  "
            f"{r.identity:30} {r.reading or '-'}  -> {verdict}"
        )
    lines += [r.problem for r in rows if r.problem]
    return "\n".join(lines)


async def _probe(cfg: Config, simulated: bool) -> list[ProbeRow]:
    if simulated:
        from seabotd.sim.hardware import sim_hardware

        hardware, _ = sim_hardware(cfg, None, asyncio.get_running_loop())
    else:
        from seabotd.hardware import float_hardware

        hardware = float_hardware(cfg)
    return await probe_devices(cfg, hardware)


def probe_main(argv: list[str]) -> int:
    """`seabotd probe [--config FILE] [--sim] [--json]`."""
    parser = OneLineParser(
        prog="seabotd probe", description="Check each of the float's devices once."
    )
    parser.add_argument("--config", type=Path, metavar="FILE", help="float configuration")
    parser.add_argument("--sim", action="store_true", help="probe the simulated float")
    parser.add_argument("--json", action="store_true", help="print a JSON list of objects")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return EXIT_USAGE if exc.code else EXIT_OK
    try:
        cfg = load_config(args.config)
    except SeabotError as exc:
        print(f"seabotd: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        if args.sim:
            from seabotd.clock import VirtualTimeLoop

            # A real device is probed in real time; the emulated float on virtual time.
            speed = 1.0 if hardware_devices(cfg) else None
            with asyncio.Runner(loop_factory=lambda: VirtualTimeLoop(speed=speed)) as runner:
                rows = runner.run(_probe(cfg, simulated=True))
        else:
            rows = asyncio.run(_probe(cfg, simulated=False))
    except KeyboardInterrupt:
        print("seabotd: interrupted", file=sys.stderr)
        return 130
    except SeabotError as exc:
        print(f"seabotd: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    if not args.sim and not Path(cfg.i2c.device).exists():
        print(f"seabotd: no I2C bus {cfg.i2c.device} here; on a laptop use --sim", file=sys.stderr)
    if args.json:
        out: list[dict[str, Any]] = [asdict(r) for r in rows]
        print(json.dumps(out, indent=2, allow_nan=False))
    else:
        print(format_rows(rows))
    return EXIT_OK if all(r.ok for r in rows) else EXIT_FAILED
