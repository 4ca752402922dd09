"""`seabotd calibrate imu [--config F] [--sim] [--duration S] [--out F] [--force]`: measure
the hull's hard and soft iron from magnetometer samples taken while the float is turned
through every orientation (docs/imu.md).

Progress once per second on stderr (``12 s, 118 samples, directions covered: 64 %``);
the result (offsets, matrix, residual, field) and the `[imu]` TOML fragment on stdout;
``--out F`` also writes the fragment to F (never over an existing file without
``--force``). Exit 0 on success; 1 when the calibration cannot be made (the fit is
refused, with one line saying why, or the IMU does not answer); 2 for bad usage or a bad
configuration.

With ``--sim`` the IMU is the emulator on virtual time (unless ``[imu] backend =
"hardware"``), its truth an operator turning the float by hand (`hand_turning`), its
hull distortion ``[sim] imu_hard_iron_ut`` / ``imu_soft_iron``: the fit recovers them.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import random
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

import numpy as np
from pydantic import ValidationError

from seabotd.clock import VirtualTimeLoop
from seabotd.config import Config, ImuConfig, load_config
from seabotd.drivers.i2c import Ticker
from seabotd.drivers.icm20948 import Icm20948
from seabotd.drivers.spi import SpidevDevice, SpiDevice
from seabotd.errors import DeviceError, SeabotError
from seabotd.estimation.attitude import (
    MIN_FIT_SAMPLES,
    FloatArray,
    direction_coverage,
    fit_ellipsoid,
    rough_centre,
)
from seabotd.immutable import immutable
from seabotd.sim.icm20948 import Icm20948Emulator, ImuTruth
from seabotd.sim.spi import EmulatedSpiDevice
from seabotd.usage import OneLineParser

EXIT_OK, EXIT_REFUSED, EXIT_USAGE = 0, 1, 2
SAMPLE_PERIOD_S = 0.05
"""20 Hz: the magnetometer's new measurements reach the driver at 51 Hz."""
MIN_COVERAGE = 0.5
"""Directions (of the 200 cells of `direction_coverage`) the field must have pointed to."""
GOOD_RESIDUAL_UT = 1.0
FAIR_RESIDUAL_UT = 3.0
MAX_CONSECUTIVE_ERRORS = 20
"""One second of failed reads in a row ends the calibration (a glitch is skipped)."""
DURATION_RANGE_S = (5.0, 3600.0)


# ---------------------------------------------------------------- the simulated operator


def hand_turning(t: float, start_heading_deg: float = 0.0) -> ImuTruth:
    """An operator turning the float by hand: a full turn in heading every 20 s while
    pitching it +-80 deg (7 s period) and rolling it through +-170 deg (11 s period), so
    that in a minute the field has pointed to 85 % of the directions of the hull (at an
    inclination of 64 deg), upside down included."""
    w_yaw = 360.0 / 20.0
    a_pitch, w_pitch = 80.0, 2.0 * math.pi / 7.0
    a_roll, w_roll = 170.0, 2.0 * math.pi / 11.0
    psi = start_heading_deg + w_yaw * t
    theta = a_pitch * math.sin(w_pitch * t)
    phi = a_roll * math.sin(w_roll * t)
    d_psi = w_yaw
    d_theta = a_pitch * w_pitch * math.cos(w_pitch * t)
    d_phi = a_roll * w_roll * math.cos(w_roll * t)
    sf, cf = math.sin(math.radians(phi)), math.cos(math.radians(phi))
    st, ct = math.sin(math.radians(theta)), math.cos(math.radians(theta))
    return ImuTruth(
        roll_deg=phi,
        pitch_deg=theta,
        heading_true_deg=psi % 360.0,
        roll_rate_deg_s=d_phi - d_psi * st,
        pitch_rate_deg_s=d_theta * cf + d_psi * sf * ct,
        yaw_rate_deg_s=-d_theta * sf + d_psi * cf * ct,
    )


def simulated_imu(cfg: Config, now: Callable[[], float]) -> EmulatedSpiDevice:
    """The emulated IMU of `[sim]`, turned by `hand_turning`."""
    sim = cfg.sim
    emulator = Icm20948Emulator(
        lambda: hand_turning(now(), sim.start_heading_deg),
        now,
        None,
        random.Random(sim.seed),
        field_ut=sim.magnetic_field_ut,
        inclination_deg=sim.magnetic_inclination_deg,
        declination_deg=sim.magnetic_declination_deg,
        hard_iron_ut=sim.imu_hard_iron_ut,
        soft_iron=sim.imu_soft_iron,
    )
    return EmulatedSpiDevice(emulator)


# ---------------------------------------------------------------- collection and fit


Progress = Callable[[float, int, float], None]
"""(seconds elapsed, samples so far, fraction of directions covered)."""


def coverage_of(samples: Sequence[Sequence[float]]) -> float:
    """Directions covered so far, seen from the midpoint of each axis' extremes."""
    if len(samples) < 2:
        return 0.0
    points = np.asarray(samples, dtype=np.float64)
    return direction_coverage(points, rough_centre(points))


async def collect(
    spi: SpiDevice, cfg: ImuConfig, duration_s: float, progress: Progress | None = None
) -> FloatArray:
    """Uncorrected magnetometer samples (N x 3, uT, body axes) for `duration_s`."""
    imu = Icm20948(spi, cfg)
    await imu.init()
    loop = asyncio.get_running_loop()
    ticker = Ticker(SAMPLE_PERIOD_S, loop)
    start = loop.time()
    next_report = start + 1.0
    samples: list[tuple[float, float, float]] = []
    errors = 0
    while True:
        now = loop.time()
        if now >= next_report - 1e-9:
            if progress is not None:
                progress(now - start, len(samples), coverage_of(samples))
            next_report += 1.0
        if now - start >= duration_s - 1e-9:
            break
        try:
            reading = await imu.measure()
        except DeviceError:
            errors += 1
            if errors >= MAX_CONSECUTIVE_ERRORS:
                raise
        else:
            errors = 0
            if reading.mag_ut is not None:
                samples.append(reading.mag_ut)
        await ticker.wait_next()
    return np.asarray(samples, dtype=np.float64).reshape(-1, 3)


@immutable
class Calibration:
    hard_iron_ut: tuple[float, float, float]
    soft_iron: tuple[float, ...]
    """9 numbers, row by row."""
    residual_ut: float
    field_ut: float
    samples: int
    coverage: float


class Refused(Exception):
    """The samples cannot give a calibration; the message says why, for the operator."""


def calibrate(samples: FloatArray) -> Calibration:
    """Fit the samples, or raise `Refused` with the reason."""
    n = samples.shape[0]
    if n < MIN_FIT_SAMPLES:
        raise Refused(
            f"only {n} magnetometer samples (at least {MIN_FIT_SAMPLES} needed): is the "
            "magnetometer answering, and did the calibration run long enough?"
        )
    coverage = direction_coverage(samples, rough_centre(samples))
    if coverage < MIN_COVERAGE:
        raise Refused(
            f"turn the float through every orientation: only {coverage * 100:.0f} % of "
            f"directions covered ({MIN_COVERAGE * 100:.0f} % needed)"
        )
    try:
        hard, soft, residual = fit_ellipsoid(samples)
    except ValueError as exc:
        raise Refused(str(exc)) from None
    field = float(np.mean(np.linalg.norm((samples - hard) @ soft.T, axis=1)))
    hard_t = (float(hard[0]), float(hard[1]), float(hard[2]))
    soft_t = tuple(float(v) for v in soft.ravel())
    try:
        ImuConfig.model_validate({"hard_iron_ut": hard_t, "soft_iron": soft_t})
    except ValidationError as exc:
        reason = "; ".join(e["msg"] for e in exc.errors())
        raise Refused(f"the fit gives a calibration [imu] cannot take: {reason}") from None
    coverage = direction_coverage(samples, hard)
    return Calibration(hard_t, soft_t, residual, field, n, coverage)


def quality(cal: Calibration) -> str:
    if cal.residual_ut <= GOOD_RESIDUAL_UT:
        return "good"
    if cal.residual_ut <= FAIR_RESIDUAL_UT:
        return "fair: calibrate again away from steel and electronics on deck"
    return "poor: something magnetic moved, or the float is near steel; calibrate again"


def toml_fragment(cal: Calibration) -> str:
    """The `[imu]` keys of the calibration, as TOML."""
    hard = ", ".join(f"{v:.3f}" for v in cal.hard_iron_ut)
    rows = [", ".join(f"{v:.6f}" for v in cal.soft_iron[i : i + 3]) for i in (0, 3, 6)]
    soft = ",\n    ".join(rows)
    return f"[imu]\nhard_iron_ut = [{hard}]\nsoft_iron = [\n    {soft},\n]\n"


def report(cal: Calibration, duration_s: float, out: TextIO) -> None:
    s = cal.soft_iron
    print(
        f"IMU calibration: {cal.samples} samples in {duration_s:g} s, "
        f"directions covered: {cal.coverage * 100:.0f} %",
        file=out,
    )
    print("hard iron (uT): " + "  ".join(f"{v:+.2f}" for v in cal.hard_iron_ut), file=out)
    print("soft iron:", file=out)
    for i in (0, 3, 6):
        print("    " + "  ".join(f"{v:+.4f}" for v in s[i : i + 3]), file=out)
    print(f"residual: {cal.residual_ut:.2f} uT RMS ({quality(cal)})", file=out)
    print(f"field: {cal.field_ut:.1f} uT", file=out)


# ---------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="seabotd calibrate imu",
        description="Measure the hull's hard and soft iron for the IMU's magnetometer: turn "
        "the float through every orientation while it runs.",
    )
    p.add_argument("--config", type=Path, help="float configuration (TOML); default: bundled")
    p.add_argument("--sim", action="store_true", help="calibrate the simulated float")
    p.add_argument(
        "--duration", type=float, default=60.0, metavar="S", help="seconds of samples (60)"
    )
    p.add_argument("--out", type=Path, metavar="FILE", help="write the [imu] TOML fragment")
    p.add_argument("--force", action="store_true", help="let --out replace an existing file")
    return p


def _fail(message: str, code: int) -> int:
    print(f"seabotd: calibrate imu: {message}", file=sys.stderr)
    return code


def _print_progress(elapsed_s: float, samples: int, coverage: float) -> None:
    print(
        f"{elapsed_s:.0f} s, {samples} samples, directions covered: {coverage * 100:.0f} %",
        file=sys.stderr,
        flush=True,
    )


def calibrate_imu_main(argv: list[str]) -> int:
    """`seabotd calibrate imu ARGS`: the exit status (see the module docstring)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or bad usage (2), already printed
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    duration: float = args.duration
    low, high = DURATION_RANGE_S
    if not (math.isfinite(duration) and low <= duration <= high):
        return _fail(f"--duration {duration:g}: must be within {low:g}..{high:g} s", EXIT_USAGE)
    out: Path | None = args.out
    if out is not None:
        if out.exists() and not args.force:
            return _fail(f"--out {out}: exists (use --force to replace it)", EXIT_USAGE)
        if not out.parent.is_dir():
            return _fail(f"--out {out}: no directory {out.parent}", EXIT_USAGE)
    try:
        cfg = load_config(args.config)
    except SeabotError as exc:
        return _fail(str(exc), EXIT_USAGE)

    try:
        samples = _run(cfg, args.sim, duration)
    except (DeviceError, OSError) as exc:
        return _fail(f"the IMU does not answer: {exc}", EXIT_REFUSED)
    try:
        cal = calibrate(samples)
    except Refused as exc:
        return _fail(str(exc), EXIT_REFUSED)

    report(cal, duration, sys.stdout)
    fragment = toml_fragment(cal)
    print(fragment, end="")
    if out is not None:
        try:
            with out.open("w" if args.force else "x", encoding="utf-8") as f:
                f.write(fragment)
        except OSError as exc:
            return _fail(f"--out {out}: cannot write: {exc.strerror or exc}", EXIT_REFUSED)
        print(f"written to {out}: copy its keys into [imu] of the float's configuration")
    return EXIT_OK


def _run(cfg: Config, sim: bool, duration_s: float) -> FloatArray:
    if sim and cfg.imu.backend == "sim":
        with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:

            async def simulated() -> FloatArray:
                loop = asyncio.get_running_loop()
                spi = simulated_imu(cfg, loop.time)
                return await collect(spi, cfg.imu, duration_s, _print_progress)

            return runner.run(simulated())
    imu = cfg.imu
    device = SpidevDevice(imu.spi_bus, imu.spi_chip_select, imu.spi_speed_hz)
    try:
        return asyncio.run(collect(device, imu, duration_s, _print_progress))
    finally:
        device.close()
