"""A short mission slice: `python bench/slice.py daemon|bare|cpu SECONDS [RUNS]`.

`daemon` and `bare` run one slice (a stop at 2 m for SECONDS) for instruction counting:
bench/instructions.sh runs them under valgrind, differences two durations to cancel the
start-up (imports) and prints the daemon / bare-loop instruction ratio, a figure a noisy
shared machine cannot move, unlike timings.

`cpu` times both, alternately, RUNS times (default 3), and prints the best CPU time per
simulated second of each, their ratio and the daemon's speed-up over real time: the
quick figure to compare two commits by (run them alternately too; a shared machine's
load drifts).
"""

from __future__ import annotations

import asyncio
import sys
import tempfile
import time
from pathlib import Path

from seabotd.clock import VirtualTimeLoop
from seabotd.config import Config
from seabotd.daemon import run_daemon
from seabotd.mission.model import Mission, parse_mission
from seabotd.sim.bare import run_bare


def daemon(mission: Mission) -> None:
    with tempfile.TemporaryDirectory() as tmp, asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        r.run(run_daemon(Config(), mission, log_path=Path(tmp) / "slice.mcap"))


def cpu(mission: Mission, seconds: float, runs: int) -> None:
    best = {"daemon": float("inf"), "bare": float("inf")}
    for _ in range(runs):
        for name, run in (
            ("bare", lambda: run_bare(Config(), mission)),
            ("daemon", lambda: daemon(mission)),
        ):
            t0 = time.process_time()
            run()
            best[name] = min(best[name], time.process_time() - t0)
    d, b = (best[k] / seconds * 1e6 for k in ("daemon", "bare"))
    print(
        f"CPU per simulated second, best of {runs}: daemon {d:.0f} us, bare loop {b:.0f} us;"
        f" ratio {d / b:.2f}; daemon {1e6 / d:.0f}x real time"
    )


def main() -> None:
    which, seconds = sys.argv[1], float(sys.argv[2])
    mission = parse_mission({"version": 1, "waypoint": [{"depth_m": 2.0, "duration_s": seconds}]})
    if which == "bare":
        run_bare(Config(), mission)
    elif which == "daemon":
        daemon(mission)
    elif which == "cpu":
        cpu(mission, seconds, int(sys.argv[3]) if len(sys.argv) > 3 else 3)
    else:
        raise SystemExit(f"unknown slice {which!r}: daemon, bare or cpu")


if __name__ == "__main__":
    main()
