"""Every fault of every device at five moments of the demo's two stops, 30 s and for good.

Each run is `seabotd --sim --speed max` on the two-stop mission of `tests/faults/` (2 m,
then 5 m), through the same harness as the tests, with one fault starting at the
surface (2 s), mid-sink (25 s), at the 2 m stop (300 s), at the waypoint change (605 s)
or as the last ascent starts (1201 s), lasting 30 s or for good. Every kind a device's
emulator knows, except "off" (the same as "nack"), with fixed parameters (`PARAMS`).

    python bench/sweep.py [--devices pressure,piston] [--out FILE] [--compare FILE]

One JSON line per run goes to `--out` (default sweep.jsonl; the rows already in it are
skipped, so a stopped sweep resumes), one line per run to stdout, then the summary:
crashes, tracebacks, MCAP logs left unfinished, exit codes, valid estimates off the
truth by more than 3 sigma or 0.2 m (`Run.lying_estimates`) and reports of a float up
while it was more than 1 m deep. `--compare` prints the rows whose outcome (exit code,
how it ended, estimates off) differs from another sweep's file. The 580 runs take about
30 min on one core.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the project root
sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/

from faults import _Capture

from seabotd.devices import DEVICES
from tests.faults.harness import TWO_STOPS, fault, simulator

PARAMS: dict[str, dict[str, Any]] = {
    "slow": {"latency_s": 0.5},
    "intermittent": {"drop_probability": 0.3},
}
WRONG: dict[str, dict[str, float]] = {
    "pressure": {"bias": 5000.0},
    "internal_sensor": {"bias": 40.0},
    "water_temperature": {"bias": 5.0},
    "power": {"bias": -3.0},
}
"""A "wrong" fault's bias per device (Pa, %, degC, V)."""
MOMENTS = {"surface": 2.0, "sinking": 25.0, "stop": 300.0, "change": 605.0, "ascent": 1201.0}
DURATIONS: tuple[float | None, ...] = (30.0, None)
Key = tuple[str, str, str, "float | None"]


def key(rec: dict[str, Any]) -> Key:
    return (rec["device"], rec["kind"], rec["moment"], rec["duration"])


def rows(devices: set[str] | None) -> list[tuple[Key, dict[str, Any]]]:
    out = []
    for spec in DEVICES:
        if devices is not None and spec.id not in devices:
            continue
        for kind in sorted(spec.faults - {"off"}):
            params = WRONG.get(spec.id, {}) if kind == "wrong" else PARAMS.get(kind, {})
            for moment, start in MOMENTS.items():
                for duration in DURATIONS:
                    row = {**fault(spec.id, kind, start, duration), **params}
                    out.append(((spec.id, kind, moment, duration), row))
    return out


def run_one(simulate: Any, k: Key, row: dict[str, Any]) -> dict[str, Any]:
    device, kind, moment, duration = k
    rec: dict[str, Any] = {"device": device, "kind": kind, "moment": moment, "duration": duration}
    t0 = time.perf_counter()
    try:
        run = simulate({"sim": {"faults": [row], "seed": 1}}, TWO_STOPS)
        rec.update(
            code=run.code,
            how=run.failure_line.removeprefix("seabotd: mission failed: ") or "as planned",
            emergency_s=run.emergency_at(),
            end_s=run.end_s,
            max_depth_m=run.max_true_depth_m,
            final_depth_m=run.truth[-1]["depth_m"],
            lies=len(run.lying_estimates()),
            up_while_deep=len(run.surfaced_while_deep()),
            mcap_complete=run.mcap_complete,
            traceback="Traceback" in run.stderr,
        )
    except Exception:
        rec["crash"] = traceback.format_exc()[-2000:]
    rec["wall_s"] = round(time.perf_counter() - t0, 1)
    return rec


def summary(recs: list[dict[str, Any]]) -> str:
    done = [r for r in recs if "crash" not in r]
    return (
        f"{len(recs)} runs: {len(recs) - len(done)} crashed,"
        f" {sum(r['traceback'] for r in done)} with a traceback,"
        f" {sum(not r['mcap_complete'] for r in done)} MCAP logs unfinished;"
        f" exit 0: {sum(r['code'] == 0 for r in done)},"
        f" exit 1: {sum(r['code'] == 1 for r in done)},"
        f" other: {sum(r['code'] not in (0, 1) for r in done)};"
        f" runs with estimates off the truth: {sum(r['lies'] > 0 for r in done)}"
        f" ({sum(r['lies'] for r in done)} estimates);"
        f" runs reporting the float up while deep: {sum(r['up_while_deep'] > 0 for r in done)}"
    )


def outcome(rec: dict[str, Any]) -> tuple[Any, ...]:
    return (rec.get("code"), (rec.get("how") or "")[:60], rec.get("lies"), "crash" in rec)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--devices", help="comma-separated device ids (default: every device)")
    p.add_argument("--out", type=Path, default=Path("sweep.jsonl"))
    p.add_argument("--compare", type=Path, help="another sweep's JSON lines")
    args = p.parse_args()
    known = {spec.id for spec in DEVICES}
    devices = None if args.devices is None else set(args.devices.split(","))
    if devices is not None and not devices <= known:
        p.error(f"unknown device(s) {sorted(devices - known)}; known: {sorted(known)}")
    previous: dict[Key, dict[str, Any]] = {}
    if args.out.exists():
        for line in args.out.read_text().splitlines():
            rec = json.loads(line)
            previous[key(rec)] = rec
    terminal = sys.stdout
    logging.disable(logging.WARNING)  # the runs' own warnings; each line says what happened
    simulate = simulator(Path(tempfile.mkdtemp()), _Capture())
    plan = rows(devices)
    recs: list[dict[str, Any]] = []
    with args.out.open("a") as out:
        for i, (k, row) in enumerate(plan, 1):
            rec = previous.get(k)
            if rec is None:
                rec = run_one(simulate, k, row)
                out.write(json.dumps(rec) + "\n")
                out.flush()
            recs.append(rec)
            crash = rec.get("crash", "").strip().splitlines()
            what = rec["how"] if "how" in rec else "CRASH " + (crash[-1] if crash else "")
            print(
                f"[{i}/{len(plan)}] {' '.join(str(x) for x in k)}: exit {rec.get('code')},"
                f" {rec.get('lies', '-')} off: {what[-100:]}",
                file=terminal,
                flush=True,
            )
    print(summary(recs), file=terminal)
    if args.compare is not None:
        other = {key(r): r for r in map(json.loads, args.compare.read_text().splitlines())}
        changed = [r for r in recs if key(r) in other and outcome(other[key(r)]) != outcome(r)]
        print(f"{len(changed)} rows differ from {args.compare}:", file=terminal)
        for r in changed:
            o = other[key(r)]
            print(
                f"  {' '.join(str(x) for x in key(r))}: exit {o.get('code')}, {o.get('lies')} off,"
                f" {(o.get('how') or '')[-70:]} -> exit {r.get('code')}, {r.get('lies')} off,"
                f" {(r.get('how') or '')[-70:]}",
                file=terminal,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
