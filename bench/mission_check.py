"""Benchmark: `seabotd mission check` (check_mission) on long missions.

Prints, all measured in this one run (the best of `--repeat` runs; wall time, and CPU
time in brackets, steadier on a shared machine):
- the check of a 1000- and a 10 000-waypoint mission and their ratio (about 10: linear),
  the missions being Guerledan-like cycles (paper 5.2: stops of minutes between 0 and
  25 m) in four variants of depths and limit velocities, so about 30 distinct legs;
- the parse (validation) of the 10 000-waypoint mission from its TOML-like dict;
- the cost of one distinct leg (a mission of `--distinct` legs that are all different:
  each needs its own interval enclosure, docs/design.md), and from it the worst case at
  the limits of seabotd.mission.model (every leg distinct).

    python bench/mission_check.py [--config FILE] [--repeat N] [--distinct N]
"""

from __future__ import annotations

import argparse
import random
import time
from collections.abc import Callable
from pathlib import Path

from seabotd.config import Config, load_config
from seabotd.design.mission_check import check_mission
from seabotd.mission.model import MAX_LEGS, MAX_WAYPOINTS, Mission, parse_mission

# Guerledan's cycle (10, 17.5, 25, 17, 9.5, 2 m, then the surface) and three variants.
VARIANTS: tuple[tuple[tuple[float, float, float | None], ...], ...] = tuple(
    tuple(
        (depth * scale, 450.0 if depth == 0.0 else 600.0 + 120.0 * k, speed)
        for k, depth in enumerate((10.0, 17.5, 25.0, 17.0, 9.5, 2.0, 0.0))
    )
    for scale, speed in ((1.0, None), (1.2, 0.03), (0.8, 0.05), (1.6, None))
)


def waypoints(n: int) -> list[dict[str, object]]:
    """`n` waypoints of cycles, each cycle one of VARIANTS in turn."""
    out: list[dict[str, object]] = []
    while len(out) < n:
        for depth, duration, speed in VARIANTS[(len(out) // 7) % len(VARIANTS)]:
            wp: dict[str, object] = {"depth_m": depth, "duration_s": duration}
            if speed is not None:
                wp["limit_velocity_m_s"] = speed
            out.append(wp)
    return out[:n]


def distinct(n: int, seed: int = 1) -> list[dict[str, object]]:
    """`n` waypoints whose legs are all different (random depths in 0-50 m)."""
    rng = random.Random(seed)
    return [{"depth_m": round(rng.uniform(0.0, 50.0), 3), "duration_s": 600.0} for _ in range(n)]


def mission(wps: list[dict[str, object]]) -> Mission:
    return parse_mission({"version": 1, "start": "now", "waypoint": wps}, "bench")


def best(repeat: int, run: Callable[[], object]) -> tuple[float, float]:
    """The shortest wall time and the shortest CPU time of `repeat` runs."""
    walls, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        run()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


def fmt(t: tuple[float, float]) -> str:
    return f"{t[0]:.3f} s (cpu {t[1]:.3f} s)"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, help="float configuration (default: reference)")
    p.add_argument("--repeat", type=int, default=3, help="runs per figure; the best is kept")
    p.add_argument("--distinct", type=int, default=100, help="legs of the all-distinct mission")
    args = p.parse_args()
    cfg: Config = load_config(args.config)

    small, large = mission(waypoints(1000)), mission(waypoints(10_000))
    t_small = best(args.repeat, lambda: check_mission(small, cfg))
    t_large = best(args.repeat, lambda: check_mission(large, cfg))
    print(f"check,  1000 waypoints ({small.legs} distinct legs): {fmt(t_small)}")
    print(f"check, 10000 waypoints ({large.legs} distinct legs): {fmt(t_large)}")
    print(f"ratio 10000 / 1000: {t_large[0] / t_small[0]:.2f} (cpu {t_large[1] / t_small[1]:.2f})")

    data = {"version": 1, "start": "now", "waypoint": waypoints(10_000)}
    t_parse = best(args.repeat, lambda: parse_mission(data, "bench"))
    print(f"parse, 10000 waypoints: {fmt(t_parse)}")

    every = mission(distinct(args.distinct))
    t_every = best(args.repeat, lambda: check_mission(every, cfg))
    per_leg = t_every[0] / every.legs
    print(
        f"check, {every.legs} all-distinct legs: {fmt(t_every)}, "
        f"{per_leg * 1e3:.1f} ms per distinct leg"
    )
    print(
        f"worst case at the limits ({MAX_WAYPOINTS} waypoints, {MAX_LEGS} distinct legs): "
        f"about {MAX_LEGS * per_leg + t_large[0]:.0f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
