"""Benchmark: the 17 h Guerledan lake mission (paper 5.2) at --speed max, recording on.

Prints, all measured in this one run:
- the daemon's speed-up over real time (target >= 1000x on a 2-core machine),
- its peak RSS,
- the ratio of its CPU time to a bare loop of the same physics + EKF + control math
  (`seabotd.sim.bare`, no asyncio, drivers or logging; target <= 5), per simulated
  second; CPU time (not wall time) and the median of `--bare-runs` bare runs, because
  a shared machine's load swings single wall-clock timings by 20 %,
- the per-stop bounds met by the daemon's run.

    python bench/guerledan.py [--mission FILE] [--config FILE] [--garbage-at S]
                              [--bare-runs N] [--table] [--zenoh]

`--zenoh` runs the daemon with its Zenoh link on (default rates, a peer on 127.0.0.1,
multicast scouting off, nobody listening).
"""

from __future__ import annotations

import argparse
import asyncio
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

from seabotd.clock import VirtualTimeLoop
from seabotd.config import Config, FaultConfig, load_config
from seabotd.daemon import run_missions
from seabotd.mission.model import load_mission
from seabotd.sim.bare import run_bare
from seabotd.sim.report import MissionSummary, format_summary

ROOT = Path(__file__).resolve().parent.parent


def bounds(summary: MissionSummary) -> str:
    stops = [s for s in summary.stops if not s.surface]
    return (
        f"worst over {len(stops)} stops: overshoot {max(s.overshoot_m for s in stops) * 100:.2f} cm"
        f" (<= 1), RMS {max(s.rms_error_m for s in stops) * 1000:.2f} mm (<= 5),"
        f" max {max(s.max_error_m for s in stops) * 100:.2f} cm (<= 2),"
        f" piston moving {max(s.piston_moving_fraction for s in stops) * 100:.2f} % (<= 5),"
        f" equilibrium volume error {max(s.equilibrium_error_m3 for s in stops):.2e} m3"
        f" (<= 1e-6), estimates finite: {summary.all_finite}"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mission", type=Path, default=ROOT / "config/missions/guerledan.toml")
    p.add_argument("--config", type=Path)
    p.add_argument("--garbage-at", type=float, help="inject 10 s of garbage pressure at S")
    p.add_argument("--table", action="store_true", help="print the per-stop table")
    p.add_argument("--bare-runs", type=int, default=3, help="bare-loop repeats (median)")
    p.add_argument("--zenoh", action="store_true", help="publish over Zenoh too")
    args = p.parse_args()
    cfg: Config = load_config(args.config)
    if args.garbage_at is not None:
        fault = FaultConfig(
            device="pressure", kind="garbage", start_s=args.garbage_at, duration_s=10.0
        )
        cfg = cfg.model_copy(update={"sim": cfg.sim.model_copy(update={"faults": (fault,)})})
    mission = load_mission(args.mission)
    if args.zenoh:
        zenoh = cfg.zenoh.model_copy(
            update={"enabled": True, "multicast_scouting": False, "listen": ("tcp/127.0.0.1:0",)}
        )
        cfg = cfg.model_copy(update={"zenoh": zenoh})

    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "bench.mcap"
        with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
            t0, c0 = time.perf_counter(), time.process_time()
            (result,) = runner.run(run_missions(cfg, mission, log_path_for=lambda _: log))
            daemon_s = time.perf_counter() - t0
            daemon_cpu = time.process_time() - c0
        mcap_mb = log.stat().st_size / 1e6
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    bare_cpu = []
    for _ in range(max(1, args.bare_runs)):
        t0, c0 = time.perf_counter(), time.process_time()
        bare = run_bare(cfg, mission)
        bare_s = time.perf_counter() - t0
        bare_cpu.append(time.process_time() - c0)
    bare_cpu_median = statistics.median(bare_cpu)

    assert result.summary is not None
    if args.table:
        print(format_summary(result.summary))
    print(f"mission: {args.mission.name}, {result.sim_time_s / 3600:.2f} h simulated")
    print(
        f"daemon (recording on{', zenoh on' if args.zenoh else ''}): {daemon_s:.1f} s wall "
        f"({daemon_cpu:.1f} s CPU) -> "
        f"{result.sim_time_s / daemon_s:.0f}x real time; MCAP {mcap_mb:.1f} MB"
    )
    print(f"peak RSS: {rss_mb:.0f} MB")
    print(
        f"bare loop (physics + EKF + control): CPU {', '.join(f'{c:.1f}' for c in bare_cpu)} s"
        f" (median {bare_cpu_median:.1f} s) -> {bare.sim_time_s / bare_s:.0f}x real time"
    )
    ratio = (daemon_cpu / result.sim_time_s) / (bare_cpu_median / bare.sim_time_s)
    print(f"daemon / bare loop CPU cost ratio (per simulated second): {ratio:.2f}")
    print("daemon " + bounds(result.summary))
    print(f"run ended: {result.failure or 'as planned'}")
    return 0 if result.failure is None else 1


if __name__ == "__main__":
    sys.exit(main())
