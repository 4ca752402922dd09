"""`seabotd log`: read a float's MCAP logs on shore.

    seabotd log summary FILE... [--json]      the per-stop table
    seabotd log plot FILE... [-o OUT.png]     depth, set point and piston volume over time
    seabotd log export FILE... --topic T      one topic as CSV on standard output
    seabotd log track FILE...                 the GNSS track as GeoJSON on standard output

FILE... are the files of one run, in any order (`seabotd.logfiles.run_files` lists
them); messages are merged in log-time order. A file a crash left unfinished is read
up to its first torn record (a note on standard error says so). Bad input (a missing
file, not an MCAP file, an unknown topic) is one line ``seabotd: error: ...`` and exit
status 2. `plot` needs matplotlib (``pip install 'seabotd[plot]'``), imported only there.
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import csv
import json
import math
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import orjson

from seabotd.errors import SeabotError
from seabotd.immutable import immutable
from seabotd.logfiles import run_of
from seabotd.logread import LogFileError, load
from seabotd.usage import OneLineParser

__all__ = ["StopRow", "log_main", "stop_rows"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

REACHED_M = 0.1
"""A stop is reached once a valid estimate comes within this of its depth (as the
mission runner judges it, `seabotd.mission.runner.REACHED_M`)."""
LAST_PART = 0.5
"""The metrics of a stop are taken over its last half (as `seabotd.sim.report`)."""
SURFACING_GAP_S = 60.0
"""GNSS fixes further apart than this start a new surfacing (a Point of the track)."""

SETPOINT, ESTIMATE, TRUTH, PISTON, GNSS = (
    "depth_setpoint",
    "depth_estimate",
    "sim/truth",
    "piston_state",
    "gnss_fix",
)


class _Refused(SeabotError):
    """Bad input found after parsing: one line, exit 2."""


def _suffix(topic: str) -> str:
    """``seabot/<float_id>/<TOPIC>`` -> ``<TOPIC>``."""
    parts = topic.split("/", 2)
    return parts[2] if len(parts) == 3 and parts[0] == "seabot" else topic


def _norm(name: str) -> str:
    return name.replace("/", "_")


def _could_be(topic: str, wanted: str) -> bool:
    """`topic` is `wanted` written as a full channel name, its ``TOPIC`` suffix, or that
    suffix with ``/`` for ``_`` (``depth/estimate`` for ``depth_estimate``)."""
    return (
        topic == wanted
        or topic.endswith("/" + wanted)
        or _norm(_suffix(topic)) == _norm(wanted.strip("/"))
    )


def _resolve(topics: Iterable[str], wanted: str) -> list[str]:
    """The channels `wanted` names: exactly, else by suffix, else loosely."""
    topics = sorted(set(topics))
    for match in (
        lambda t: t == wanted,
        lambda t: t.endswith("/" + wanted),
        lambda t: _could_be(t, wanted),
    ):
        found = [t for t in topics if match(t)]
        if found:
            return found
    return []


@dataclass
class _Log:
    files: list[Path]
    messages: list[tuple[str, int, dict[str, Any]]] = field(default_factory=list)
    topics: dict[str, int] = field(default_factory=dict)
    unfinished: list[Path] = field(default_factory=list)


def _note(message: str) -> None:
    print(f"seabotd: note: {message}", file=sys.stderr)


def _read(files: Sequence[Path], accept: Callable[[str], bool]) -> _Log:
    # A file named twice (`run-*.mcap run-0001.mcap`) is read once: no row twice.
    named: dict[str, Path] = {}
    for path in files:
        named.setdefault(os.path.realpath(path), Path(path))
    unique = list(named.values())
    runs = sorted({run_of(p) for p in unique})
    if len(runs) > 1:
        # Read together all the same (a restart's run goes on from the one it took up),
        # but said: two runs merged without a word made one wrong table.
        _note(f"the files are of {len(runs)} runs ({', '.join(runs)}): read as one")
    log = _Log(unique)
    raw: list[tuple[str, int, bytes]] = []
    for path in unique:
        contents = load(path, accept, report=_note)
        raw.extend(contents.messages)
        for topic, n in contents.topics.items():
            log.topics[topic] = log.topics.get(topic, 0) + n
        if not contents.finished:
            log.unfinished.append(path)
    raw.sort(key=lambda m: m[1])
    bad = 0
    for topic, t, data in raw:
        try:
            log.messages.append((topic, t, orjson.loads(data)))
        except orjson.JSONDecodeError:
            bad += 1  # a damaged message (its chunk's CRC may still have been right)
    if bad:
        _note(f"{bad} messages are not JSON (damaged): left out")
    return log


def _one_float(log: _Log, names: Iterable[str]) -> dict[str, str]:
    """For each of `names` (``TOPIC`` suffixes), the channel of it in the log; refused
    when the log holds them for several floats."""
    chosen: dict[str, str] = {}
    floats: set[str] = set()
    for name in names:
        found = [t for t in log.topics if _suffix(t) == name]
        floats.update(t[: -len(name) - 1] for t in found)
        if found:
            chosen[name] = found[0]
    if len(floats) > 1:
        raise _Refused(
            f"{', '.join(map(str, log.files))}: holds several floats ({', '.join(sorted(floats))})"
            ": give the files of one"
        )
    return chosen


def _series(log: _Log, topic: str | None) -> list[tuple[int, dict[str, Any]]]:
    if topic is None:
        return []
    return [(t, m) for tp, t, m in log.messages if tp == topic]


def _num(value: Any) -> float:
    return (
        float(value) if isinstance(value, int | float) and not isinstance(value, bool) else math.nan
    )


# -- summary ---------------------------------------------------------------------------


@immutable
class StopRow:
    """One stop of the mission as the log shows it (times in s from the log's start).

    `mean_abs_error_m` and `max_overshoot_m` are the estimate's over the stop's last
    half (valid estimates only); the ``true_`` ones the simulated truth's (NaN without
    `SimTruth`). Overshoot is past the target in the direction of travel, >= 0.
    """

    waypoint: int
    phase: str
    target_depth_m: float
    start_s: float
    duration_s: float
    reached: bool
    mean_abs_error_m: float
    max_overshoot_m: float
    true_mean_abs_error_m: float
    true_max_overshoot_m: float
    estimates: int
    start_utc: str


def _utc(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns / 1e9, UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def _window_stats(
    times: list[int], depths: list[float], start: int, end: int, target: float, direction: float
) -> tuple[float, float, int]:
    """Mean |error| and max overshoot of the samples in [start, end)."""
    lo, hi = bisect.bisect_left(times, start), bisect.bisect_left(times, end)
    errors = [depths[i] - target for i in range(lo, hi) if math.isfinite(depths[i])]
    if not errors:
        return math.nan, math.nan, 0
    mean = sum(abs(e) for e in errors) / len(errors)
    overshoot = max(0.0, max(e * direction for e in errors))
    return mean, overshoot, len(errors)


def stop_rows(
    setpoints: Sequence[tuple[int, dict[str, Any]]],
    estimates: Sequence[tuple[int, dict[str, Any]]],
    truth: Sequence[tuple[int, dict[str, Any]]],
    log_start_ns: int,
    log_end_ns: int,
) -> list[StopRow]:
    """The per-stop table from the set points (each run of the same waypoint, depth and
    phase is a stop; waypoint -1, before the first and while surfacing, is none), the
    depth estimates and the truth, all (log_time_ns, fields) in time order."""
    est_t = [t for t, m in estimates if m.get("valid")]
    est_z = [_num(m.get("depth_m")) for _, m in estimates if m.get("valid")]
    true_t = [t for t, _ in truth]
    true_z = [_num(m.get("depth_m")) for _, m in truth]
    segments: list[tuple[tuple[int, float, str], int, int]] = []
    for t, m in setpoints:
        key = (int(m.get("waypoint", -1)), _num(m.get("depth_m")), str(m.get("phase", "")))
        if segments and segments[-1][0] == key:
            continue
        if segments:
            segments[-1] = (segments[-1][0], segments[-1][1], t)
        segments.append((key, t, log_end_ns))
    rows = []
    previous = 0.0
    for (waypoint, target, phase), start, end in segments:
        if waypoint < 0:
            continue
        direction = 1.0 if target >= previous else -1.0
        previous = target
        lo, hi = bisect.bisect_left(est_t, start), bisect.bisect_left(est_t, end)
        reached = any(abs(est_z[i] - target) <= REACHED_M for i in range(lo, hi))
        last = start + round((end - start) * (1.0 - LAST_PART))
        mean, over, n = _window_stats(est_t, est_z, last, end, target, direction)
        true_mean, true_over, _ = _window_stats(true_t, true_z, last, end, target, direction)
        rows.append(
            StopRow(
                waypoint=waypoint,
                phase=phase,
                target_depth_m=target,
                start_s=(start - log_start_ns) / 1e9,
                duration_s=(end - start) / 1e9,
                reached=reached,
                mean_abs_error_m=mean,
                max_overshoot_m=over,
                true_mean_abs_error_m=true_mean,
                true_max_overshoot_m=true_over,
                estimates=n,
                start_utc=_utc(start),
            )
        )
    return rows


def _cm(value: float, width: int) -> str:
    return f"{value * 100:>{width}.2f}" if math.isfinite(value) else f"{'-':>{width}}"


def _format_rows(rows: Sequence[StopRow]) -> str:
    lines = [
        "stop  phase    target_m  start_s  duration_s  reached  mean_err_cm  overshoot_cm"
        "  true_err_cm  true_overshoot_cm"
    ]
    for r in rows:
        lines.append(
            f"{r.waypoint:>4}  {r.phase:<7}  {r.target_depth_m:>8.2f}  {r.start_s:>7.0f}"
            f"  {r.duration_s:>10.0f}  {'yes' if r.reached else 'no':>7}"
            f"  {_cm(r.mean_abs_error_m, 11)}  {_cm(r.max_overshoot_m, 12)}"
            f"  {_cm(r.true_mean_abs_error_m, 11)}  {_cm(r.true_max_overshoot_m, 17)}"
        )
    if not rows:
        lines.append("(no stop: no depth_setpoint message with a waypoint)")
    return "\n".join(lines)


def _finite_or_none(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def _summary(args: argparse.Namespace) -> int:
    names = (SETPOINT, ESTIMATE, TRUTH)
    log = _read(args.files, lambda t: _suffix(t) in names)
    channels = _one_float(log, names)
    setpoints = _series(log, channels.get(SETPOINT))
    estimates = _series(log, channels.get(ESTIMATE))
    truth = _series(log, channels.get(TRUTH))
    times = [t for _, t, _ in log.messages]
    start, end = (times[0], times[-1]) if times else (0, 0)
    rows = stop_rows(setpoints, estimates, truth, start, end)
    if args.json:
        out = {
            "files": [str(p) for p in log.files],
            "unfinished": [str(p) for p in log.unfinished],
            "start_utc": _utc(start) if times else None,
            "duration_s": (end - start) / 1e9,
            "truth": bool(truth),
            "stops": [{k: _finite_or_none(v) for k, v in asdict(r).items()} for r in rows],
        }
        print(json.dumps(out, indent=2, allow_nan=False))
    else:
        what = ", ".join(str(p) for p in log.files)
        span = f"{(end - start) / 1e9:.0f} s from {_utc(start)}" if times else "no message"
        print(f"{what}: {span}{'' if truth else ' (no sim/truth: no true depth error)'}")
        print(_format_rows(rows))
    return EXIT_OK


# -- plot ------------------------------------------------------------------------------


def _plot_path(args: argparse.Namespace) -> Path:
    """Where the image goes, refused before anything is read when that is a directory or
    one of the logs themselves (`log plot run.png`, an MCAP so named, was overwritten by
    its own plot)."""
    out: Path = args.output or Path(args.files[0]).with_suffix(".png")
    if out.is_dir():
        raise _Refused(f"cannot write {out}: it is a directory (-o names the image file)")
    if not out.suffix:
        out = out.with_name(out.name + ".png")  # as matplotlib would: say the real name
    for name in args.files:
        with contextlib.suppress(OSError):
            if out.exists() and os.path.samefile(out, name):
                hint = "" if args.output else " (name the image with -o)"
                raise _Refused(f"cannot write {out}: it is one of the logs read{hint}")
    return out


def _plot(args: argparse.Namespace) -> int:
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise _Refused("seabotd log plot needs matplotlib: pip install 'seabotd[plot]'") from None
    out = _plot_path(args)
    names = (SETPOINT, ESTIMATE, TRUTH, PISTON)
    log = _read(args.files, lambda t: _suffix(t) in names)
    channels = _one_float(log, names)
    series = {name: _series(log, channels.get(name)) for name in names}
    if not series[ESTIMATE] and not series[TRUTH] and not series[SETPOINT]:
        raise _Refused(
            f"{', '.join(map(str, log.files))}: no depth_estimate, depth_setpoint or "
            "sim/truth message: nothing to plot"
        )
    t0 = min(s[0][0] for s in series.values() if s)
    t1 = max(s[-1][0] for s in series.values() if s)
    minutes = (t1 - t0) / 1e9 > 600
    scale = 60e9 if minutes else 1e9

    def xs(name: str) -> list[float]:
        return [(t - t0) / scale for t, _ in series[name]]

    def ys(name: str, key: str, factor: float = 1.0) -> list[float]:
        return [_num(m.get(key)) * factor for _, m in series[name]]

    fig = Figure(figsize=(10, 6.5), layout="constrained")
    ax_z, ax_v = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    if series[SETPOINT]:
        ax_z.step(
            xs(SETPOINT),
            ys(SETPOINT, "depth_m"),
            where="post",
            color="0.4",
            linewidth=1.0,
            label="set point",
        )
    if series[ESTIMATE]:
        ax_z.plot(
            xs(ESTIMATE),
            ys(ESTIMATE, "depth_m"),
            color="C0",
            linewidth=1.0,
            label="depth (estimate)",
        )
    if series[TRUTH]:
        ax_z.plot(
            xs(TRUTH),
            ys(TRUTH, "depth_m"),
            color="C3",
            linestyle="--",
            linewidth=0.8,
            label="true depth",
        )
    ax_z.invert_yaxis()  # z positive down: the float dives down the page
    ax_z.set_ylabel("depth (m)")
    ax_z.grid(True, alpha=0.3)
    ax_z.legend(loc="best")
    ax_z.set_title(", ".join(p.name for p in log.files))
    if series[PISTON]:
        ax_v.plot(
            xs(PISTON),
            ys(PISTON, "volume_m3", 1e6),
            color="C2",
            linewidth=1.0,
            label="piston volume V_m",
        )
        ax_v.set_ylabel("piston volume V_m (cm³)")
    elif series[TRUTH]:
        ax_v.plot(
            xs(TRUTH),
            ys(TRUTH, "piston_volume_m3", 1e6),
            color="C2",
            linewidth=1.0,
            label="true piston volume V_p",
        )
        ax_v.set_ylabel("piston volume V_p (cm³)")
    ax_v.grid(True, alpha=0.3)
    ax_v.set_xlabel(f"time since {_utc(t0)} ({'min' if minutes else 's'})")
    try:
        fig.savefig(out, dpi=120)
    except (OSError, ValueError) as exc:
        raise _Refused(f"cannot write {out}: {getattr(exc, 'strerror', None) or exc}") from None
    print(f"plot: {out}")
    return EXIT_OK


# -- export ----------------------------------------------------------------------------


def _flatten(fields: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in fields.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | dict):
        return json.dumps(value, separators=(",", ":"))
    return str(value)


def _export(args: argparse.Namespace) -> int:
    wanted: str = args.topic
    log = _read(args.files, lambda t: _could_be(t, wanted))
    matches = _resolve(log.topics, wanted)
    what = ", ".join(map(str, log.files))
    if not matches:
        known = ", ".join(sorted(log.topics)) or "none"
        shown = wanted if len(wanted) <= 200 else wanted[:200] + "..."
        raise _Refused(f"{what}: no topic {shown!r}; its topics: {known}")
    if len(matches) > 1:
        raise _Refused(f"{what}: {wanted!r} names several topics: {', '.join(matches)}")
    topic = matches[0]
    rows = [(t, _flatten(m)) for tp, t, m in log.messages if tp == topic]
    header: dict[str, None] = {"log_time": None}
    for _, flat in rows:
        header.update(dict.fromkeys(flat))
    columns = list(header)
    writer = csv.writer(sys.stdout, lineterminator="\n")
    writer.writerow(columns)
    for t, flat in rows:
        flat["log_time"] = t
        writer.writerow([_cell(flat.get(c)) for c in columns])
    return EXIT_OK


# -- track -----------------------------------------------------------------------------


def _track(args: argparse.Namespace) -> int:
    log = _read(args.files, lambda t: _suffix(t) == GNSS)
    by_float: dict[str, list[tuple[int, float, float]]] = {}
    for topic, t, m in log.messages:
        lat, lon = _num(m.get("lat_deg")), _num(m.get("lon_deg"))
        if int(m.get("fix_quality") or 0) > 0 and abs(lat) <= 90 and abs(lon) <= 180:
            by_float.setdefault(topic.split("/")[1], []).append((t, lat, lon))
    features: list[dict[str, Any]] = []
    for float_id, fixes in sorted(by_float.items()):
        if len(fixes) >= 2:
            features.append(
                {
                    "type": "Feature",
                    "geometry": {
                        "type": "LineString",
                        "coordinates": [[lon, lat] for _, lat, lon in fixes],
                    },
                    "properties": {
                        "float_id": float_id,
                        "fixes": len(fixes),
                        "start": _utc(fixes[0][0]),
                        "end": _utc(fixes[-1][0]),
                    },
                }
            )
        surfacing = 0
        for i, (t, lat, lon) in enumerate(fixes):
            first = i == 0 or (t - fixes[i - 1][0]) / 1e9 > SURFACING_GAP_S
            last = i == len(fixes) - 1
            if not (first or last):
                continue
            props: dict[str, Any] = {"float_id": float_id, "time": _utc(t)}
            if first:
                surfacing += 1
                props["surfacing"] = surfacing
            if last:
                props["last"] = True
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Point", "coordinates": [lon, lat]},
                    "properties": props,
                }
            )
    if not by_float:
        _note(f"{', '.join(map(str, log.files))}: no GNSS fix with a position")
    print(json.dumps({"type": "FeatureCollection", "features": features}, allow_nan=False))
    return EXIT_OK


# -- the command line ------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="seabotd log",
        description="Read MCAP logs of the float (finished, or left unfinished by a crash).",
    )
    sub = p.add_subparsers(dest="tool", required=True, metavar="{summary,plot,export,track}")

    def files(parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "files", nargs="+", type=Path, metavar="FILE", help="MCAP files of one run"
        )

    s = sub.add_parser("summary", help="the per-stop table")
    files(s)
    s.add_argument("--json", action="store_true", help="print a JSON object")
    pl = sub.add_parser("plot", help="depth, set point and piston volume over time")
    files(pl)
    pl.add_argument("-o", "--output", type=Path, metavar="OUT", help="image (default FILE.png)")
    e = sub.add_parser("export", help="one topic as CSV on standard output")
    files(e)
    e.add_argument("--topic", required=True, help="e.g. depth_estimate or seabot/ID/gnss_fix")
    t = sub.add_parser("track", help="the GNSS track as GeoJSON on standard output")
    files(t)
    return p


_TOOLS: dict[str, Callable[[argparse.Namespace], int]] = {
    "summary": _summary,
    "plot": _plot,
    "export": _export,
    "track": _track,
}


def log_main(argv: list[str]) -> int:
    """`seabotd log summary|plot|export|track FILE...`: 0 done, 2 bad input."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return EXIT_USAGE if exc.code else EXIT_OK
    if sys.stdout is None and args.tool != "plot":
        print("seabotd: error: standard output is closed: nowhere to write", file=sys.stderr)
        return EXIT_USAGE
    try:
        code = _TOOLS[args.tool](args)
        if sys.stdout is not None:
            sys.stdout.flush()  # a full disk says so here, not after the exit status
        return code
    except (LogFileError, _Refused) as exc:
        print(f"seabotd: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        raise  # the reader went away: `seabotd.cli.main` ends quietly
    except OSError as exc:  # writing the output: a full disk, /dev/full
        print(f"seabotd: error: cannot write the output: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAILED
