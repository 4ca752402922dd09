"""A deep stop with the pressure sensor mostly lost: how far past its stop the float goes.

    python bench/blind.py [--drops 0.7,0.5] [--starts 450,520,580,610] [--seeds 1,2,3]
                          [--depth 45] [--velocity 0.09]

Runs `seabotd --sim --speed max` on one stop (`--depth` m at `--velocity` m/s, 1800 s)
with an "intermittent" pressure fault (a fraction `drop` of the sensor's transfers
lost) from each start time, for each seed, and prints per run the exit code, the
deepest true depth and how far past the stop that is (negative: short of it), and
when safety sent the float up; then, per drop, how many runs went past the stop and
the worst. The figures in docs/control.md ("hold") come from the defaults.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
from pathlib import Path

from seabotd.cli import main as seabotd
from seabotd.recorder import read_messages


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x]


def run(
    folder: Path, drop: float, start_s: float, seed: int, depth: float, v: float
) -> tuple[str, float]:
    folder.mkdir()
    cfg, mission = folder / "config.toml", folder / "mission.toml"
    cfg.write_text(
        f'[sim]\nseed = {seed}\nfaults = [{{ device = "pressure", kind = "intermittent",'
        f" start_s = {start_s}, drop_probability = {drop} }}]\n"
    )
    mission.write_text(
        f"version = 1\n[[waypoint]]\ndepth_m = {depth}\nduration_s = 1800\n"
        f"limit_velocity_m_s = {v}\n"
    )
    args = ["--sim", "--speed", "max", "--no-progress", "--config", str(cfg)]
    args += ["--mission", str(mission), "--log-dir", str(folder / "logs")]
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = seabotd(args)
    deepest, emergency = -1.0, None
    for log in sorted((folder / "logs").glob("*.mcap")):
        for topic, _, fields in read_messages(log):
            if topic.endswith("/sim/truth"):
                deepest = max(deepest, fields["depth_m"])
            elif topic.endswith("/safety_status") and fields["emergency"] and emergency is None:
                emergency = f"{fields['rule']} at {fields['time_s']:.0f} s"
    past = (deepest - depth) * 100
    return f"exit {code}, deepest {deepest:.2f} m ({past:+.0f} cm), up: {emergency or 'no'}", past


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--drops", type=floats, default=[0.7, 0.5])
    p.add_argument("--starts", type=floats, default=[450.0, 520.0, 580.0, 610.0])
    p.add_argument("--seeds", type=lambda s: [int(x) for x in s.split(",")], default=[1, 2, 3])
    p.add_argument("--depth", type=float, default=45.0)
    p.add_argument("--velocity", type=float, default=0.09)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for drop in a.drops:
            past = []
            for start in a.starts:
                for seed in a.seeds:
                    folder = Path(tmp) / f"{drop}-{start}-{seed}"
                    line, cm = run(folder, drop, start, seed, a.depth, a.velocity)
                    print(f"drop {drop:.0%} from {start:.0f} s, seed {seed}: {line}", flush=True)
                    past.append(cm)
            over = [x for x in past if x > 0]
            print(
                f"drop {drop:.0%}: {len(over)} of {len(past)} runs past the stop"
                + (f", by {max(over):.0f} cm at worst" if over else "")
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
