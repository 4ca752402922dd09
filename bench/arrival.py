"""How well `mission check` predicts arrival and settling, against the simulated float.

    python bench/arrival.py [--stops N] [--seed S] [--fast] [--config FILE]

Random missions (depth stops at 0.5-35 m, 0.02-0.08 m/s, `--fast`: 30-48 m at
0.09-0.14 m/s; a surface stop between some of them), each run in the bare loop of
`seabotd.sim.bare` (the daemon's physics, estimator and controller, whose true
compressibility is quadratic where the configuration's is linear). Per stop, the
predicted arrival (within 5 cm) and settle (within 2 cm for good) of
`seabotd.design.arrival` against the simulated ones, measured on the true depth; and the
overshoot past the stop. Prints the median errors, how many are within 10 % or 20 s
and 5 % or 15 s, the worst cases, and the worst overshoot.
"""

from __future__ import annotations

import argparse
import random
import statistics
from pathlib import Path

from seabotd.config import load_config
from seabotd.design.arrival import ARRIVAL_TOLERANCE_M, SETTLE_TOLERANCE_M, Predictor
from seabotd.mission.model import parse_mission
from seabotd.sim.bare import run_bare


def random_mission(rng: random.Random, stops: int, fast: bool) -> list[tuple[float, float, float]]:
    """(depth, duration, velocity) per waypoint, long enough for every stop to settle."""
    out: list[tuple[float, float, float]] = []
    previous = 0.0
    for _ in range(stops):
        if rng.random() < 0.25 and previous > 0.0:
            out.append((0.0, 300.0, 0.04))
            previous = 0.0
        depth = rng.uniform(30.0, 48.0) if fast else rng.uniform(0.5, 35.0)
        v = rng.uniform(0.09, 0.14) if fast else rng.uniform(0.02, 0.08)
        duration = abs(depth - previous) / v * 1.6 + 600.0
        out.append((round(depth, 2), round(duration), round(v, 3)))
        previous = depth
    return out


def simulated(
    trace: list[tuple[float, ...]], start: float, end: float, depth: float, previous: float
) -> tuple[float, float, float]:
    """(arrival, settle, overshoot) over the stop [start, end) from the true depth."""
    arrival = settle = end
    overshoot = 0.0
    direction = 1.0 if depth >= previous else -1.0
    for t, z, *_ in trace:
        if t < start or t >= end:
            continue
        err = z - depth
        if arrival == end and abs(err) <= ARRIVAL_TOLERANCE_M:
            arrival = t
        if abs(err) > SETTLE_TOLERANCE_M:
            settle = t
        overshoot = max(overshoot, err * direction)
    return arrival, settle, overshoot


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stops", type=int, default=128, help="depth stops in all (128)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--fast", action="store_true", help="fast deep legs (30-48 m, 0.09-0.14 m/s)")
    p.add_argument("--config", type=Path, help="float configuration (default: the reference)")
    args = p.parse_args()
    cfg = load_config(args.config)
    predictor = Predictor(cfg)
    rng = random.Random(args.seed)
    rows = []  # (name, predicted arrival, simulated, predicted settle, simulated, overshoot)
    done = 0
    while done < args.stops:
        plan = random_mission(rng, min(8, args.stops - done), args.fast)
        mission = parse_mission(
            {
                "version": 1,
                "waypoint": [
                    {"depth_m": d, "duration_s": s, "limit_velocity_m_s": v} for d, s, v in plan
                ],
            }
        )
        trace: list[tuple[float, ...]] = []
        run_bare(cfg, mission, trace)
        previous = 0.0
        for w in predictor.waypoints(plan):
            if not w.surface:
                arrival, settle, over = simulated(trace, w.start_s, w.end_s, w.depth_m, previous)
                name = f"{previous:.1f} -> {w.depth_m:.1f} m at {w.limit_velocity_m_s:.3f} m/s"
                rows.append(
                    (
                        name,
                        w.arrival_s - w.start_s,
                        arrival - w.start_s,
                        w.settle_s - w.start_s,
                        settle - w.start_s,
                        over,
                    )
                )
                done += 1
            previous = w.depth_m
        print(f"\r{done}/{args.stops} stops", end="", flush=True)
    print()

    def judge(what: str, pairs: list[tuple[str, float, float]]) -> None:
        errors = [abs(p - s) for _, p, s in pairs]
        within = sum(abs(p - s) <= max(0.10 * p, 20.0) for _, p, s in pairs)
        tight = sum(abs(p - s) <= max(0.05 * p, 15.0) for _, p, s in pairs)
        print(
            f"{what}: median error {statistics.median(errors):.1f} s; within 10 % or 20 s: "
            f"{within}/{len(pairs)}; within 5 % or 15 s: {tight}/{len(pairs)}"
        )
        for name, pred, sim in sorted(pairs, key=lambda r: -abs(r[1] - r[2]))[:3]:
            print(f"  worst: {name}: predicted {pred:.0f} s, simulated {sim:.0f} s")

    judge("arrival", [(r[0], r[1], r[2]) for r in rows])
    judge("settle", [(r[0], r[3], r[4]) for r in rows])
    worst = max(rows, key=lambda r: r[5])
    print(f"worst overshoot: {worst[5] * 100:.2f} cm ({worst[0]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
