"""A short mission slice for instruction counting: `python bench/slice.py daemon|bare SECONDS`.

Run under callgrind by bench/instructions.sh, which differences two durations to cancel
the start-up (imports) and prints the daemon / bare-loop instruction ratio: a figure a
noisy shared machine cannot move, unlike wall-clock timings.
"""

from __future__ import annotations

import asyncio
import sys
import tempfile
from pathlib import Path

from seabotd.clock import VirtualTimeLoop
from seabotd.config import Config
from seabotd.daemon import run_daemon
from seabotd.mission.model import parse_mission
from seabotd.sim.bare import run_bare


def main() -> None:
    which, seconds = sys.argv[1], float(sys.argv[2])
    mission = parse_mission({"version": 1, "waypoint": [{"depth_m": 2.0, "duration_s": seconds}]})
    if which == "bare":
        run_bare(Config(), mission)
        return
    with tempfile.TemporaryDirectory() as tmp, asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        r.run(run_daemon(Config(), mission, log_path=Path(tmp) / "slice.mcap"))


if __name__ == "__main__":
    main()
