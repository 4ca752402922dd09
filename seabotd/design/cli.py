"""Command lines: `seabotd design` and `seabotd mission check`.

Exit status: 0 when every rule passes (the mission fits), 1 when one fails (it does
not), 2 when a file cannot be read or is malformed, with `seabotd: error: <message>` on
stderr and no traceback. `--json` prints strict JSON: an unbounded figure is null.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, TextIO

from seabotd.config import Config, load_config
from seabotd.design.arrival import ARRIVAL_TOLERANCE_M, SETTLE_TOLERANCE_M
from seabotd.design.mission_check import MissionCheck, check_mission
from seabotd.design.rules import DesignReport, design_report
from seabotd.errors import SeabotError
from seabotd.mission.model import check_limits, load_mission
from seabotd.usage import OneLineParser

EXIT_OK = 0
EXIT_FAILS = 1
EXIT_ERROR = 2


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace | int:
    """Parse, turning argparse's exits (--help, usage errors) into a status."""
    try:
        return parser.parse_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR


def _config_source(path: Path | None) -> str:
    return "the built-in reference float" if path is None else str(path)


def format_design_report(report: DesignReport, cfg: Config, source: str) -> str:
    """The readable report: per rule its verdict, equation, inputs and value."""
    lines = [f"seabotd design: float {cfg.float_id} ({source})", ""]
    for check in report.checks:
        lines.append(f"{'PASS' if check.ok else 'FAIL'}  {check.name}  [{check.equation}]")
        if check.inputs:
            lines.append("      inputs: " + ", ".join(f"{k} = {v}" for k, v in check.inputs))
        lines.append(f"      value:  {check.detail}")
    for note in report.notes:
        lines.append(f"INFO  {note.name}  [{note.equation}]")
        if note.inputs:
            lines.append("      inputs: " + ", ".join(f"{k} = {v}" for k, v in note.inputs))
        lines.append(f"      value:  {note.detail}")
    failed = [c.name for c in report.checks if not c.ok]
    lines.append("")
    if failed:
        lines.append(f"{len(failed)} of {len(report.checks)} rules fail: {', '.join(failed)}")
    else:
        lines.append(f"all {len(report.checks)} rules pass")
    return "\n".join(lines)


def format_mission_check(check: MissionCheck, mission_path: Path, source: str) -> str:
    duration = check.predicted_duration_s
    lines = [
        f"seabotd mission check: {mission_path} (float: {source})",
        (
            f"predicted duration: {duration:.0f} s ({duration / 3600:.2f} h)"
            if math.isfinite(duration)
            else "predicted duration: unbounded (the float cannot surface)"
        ),
        f"predicted energy: {check.predicted_energy_wh:.3f} Wh (piston "
        f"{check.piston_energy_wh:.3f} Wh, electronics {check.electronics_energy_wh:.3f} Wh"
        + (f", thrusters {check.thruster_energy_wh:.3f} Wh" if check.gotos else "")
        + f") of {check.battery_capacity_wh:g} Wh, {check.battery_left_wh:.1f} Wh left at the end",
    ]
    for g in check.gotos:
        where = (
            "from where the float surfaces (not known before the dive)"
            if math.isnan(g.distance_m)
            else f"{g.distance_m:.0f} m from the previous target"
        )
        lines.append(
            f"goto of waypoint {g.waypoint}: {where}, up to {g.drive_s:.0f} s of thrusters, "
            f"{g.energy_wh:.3f} Wh"
        )
    lines.append(_arrivals_line(check))
    if check.iridium_sessions:
        lines.append(
            f"Iridium: {check.iridium_sessions} sessions (each surface waypoint and the end), "
            f"{check.iridium_credits} credits of MO telemetry (MT messages received cost more)"
        )
    lines.extend(check.violations)
    lines.extend(f"warning: {w}" for w in check.warnings)
    n, w = len(check.violations), len(check.warnings)
    verdict = "the mission fits" if check.ok else f"the mission does not fit: {n} violations"
    if w:
        verdict += f" ({w} warning{'s' if w > 1 else ''})"
    lines.append(verdict)
    return "\n".join(lines)


def _arrivals_line(check: MissionCheck) -> str:
    """One line on the predicted arrivals (seabotd.design.arrival)."""
    stops = len(check.waypoints)
    late = sum(not w.reachable for w in check.waypoints)
    unsettled = sum(w.reachable and not w.settles for w in check.waypoints)
    tolerances = (
        f"within {ARRIVAL_TOLERANCE_M * 100:g} cm, settled within {SETTLE_TOLERANCE_M * 100:g} cm"
    )
    if not late and not unsettled:
        return f"predicted arrivals: all {stops} stops reached and settled in time ({tolerances})"
    return (
        f"predicted arrivals: {late} of {stops} stops unreachable, {unsettled} reached but not "
        f"settled ({tolerances})"
    )


def _error(message: object, err: TextIO) -> int:
    print(f"seabotd: error: {message}", file=err)
    return EXIT_ERROR


def _finite(value: Any) -> Any:
    """`value` with every non-finite float (an unbounded figure) replaced by None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def to_json_text(data: Any) -> str:
    """Strict JSON (RFC 8259: no NaN or Infinity tokens); non-finite numbers are null."""
    return json.dumps(_finite(data), indent=2, allow_nan=False)


def _arithmetic(exc: ArithmeticError, source: str) -> str:
    return f"{source}: the design rules cannot be computed for this float ({exc})"


def _common_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, metavar="FILE", help="float configuration")
    parser.add_argument("--json", action="store_true", help="print a JSON object")


def design_main(argv: list[str]) -> int:
    """`seabotd design [--config FILE] [--json]`."""
    parser = OneLineParser(
        prog="seabotd design",
        description="Check the float against the design rules of the SeaBot paper "
        "(sections 3.1 and 6).",
    )
    _common_options(parser)
    args = _parse(parser, argv)
    if isinstance(args, int):
        return args
    try:
        cfg = load_config(args.config)
    except SeabotError as exc:
        return _error(exc, sys.stderr)
    try:
        report = design_report(cfg)
    except ArithmeticError as exc:  # overflow at extreme (yet accepted) values
        return _error(_arithmetic(exc, _config_source(args.config)), sys.stderr)
    if args.json:
        print(to_json_text(report.to_json()))
    else:
        print(format_design_report(report, cfg, _config_source(args.config)))
    return EXIT_OK if report.ok else EXIT_FAILS


def mission_check_main(argv: list[str]) -> int:
    """`seabotd mission check MISSION.toml [--config FILE] [--json]`."""
    parser = OneLineParser(
        prog="seabotd mission check",
        description="Check a mission against the float's envelope and battery.",
    )
    parser.add_argument("mission", type=Path, metavar="MISSION.toml", help="mission file")
    _common_options(parser)
    args = _parse(parser, argv)
    if isinstance(args, int):
        return args
    try:
        cfg = load_config(args.config)
        mission = load_mission(args.mission)
    except SeabotError as exc:
        return _error(exc, sys.stderr)
    try:
        check = check_mission(mission, cfg)
    except ArithmeticError as exc:  # overflow at extreme (yet accepted) values
        try:  # the mission's own extreme values first, named as the float names them
            check_limits(mission, cfg.mission, str(args.mission))
        except SeabotError as limit:
            return _error(limit, sys.stderr)
        return _error(
            f"{args.mission} on {_config_source(args.config)}: the mission check cannot be "
            f"computed ({exc})",
            sys.stderr,
        )
    if args.json:
        print(to_json_text(check.to_json()))
    else:
        print(format_mission_check(check, args.mission, _config_source(args.config)))
    return EXIT_OK if check.ok else EXIT_FAILS
