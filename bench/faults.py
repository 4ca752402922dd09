"""The fault matrix as a table: what the float did for each fault, measured end to end.

Runs each row of `tests/faults/` through `seabotd --sim --speed max` (the same harness
as the tests) and prints, per fault: the exit code, the emergency time, how the run
ended, the deepest true depth, and how many valid estimates were off the truth by more
than 3 sigma or 0.2 m (must be 0).

    python bench/faults.py
"""

from __future__ import annotations

import io
import logging
import sys
import tempfile
import time
import types
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the project root

from tests.faults.harness import SHORT, TWO_STOPS, fault, simulator


def faults(*rows: dict[str, Any], **sim: Any) -> dict[str, Any]:
    return {"sim": {**sim, "faults": list(rows)}}


DEEP = {
    "version": 1,
    "start": "now",
    "waypoint": [
        {"depth_m": 20.0, "duration_s": 900, "limit_velocity_m_s": 0.09},
        {"depth_m": 46.0, "duration_s": 900, "limit_velocity_m_s": 0.14},
    ],
}
"""20 m, then 46 m at 0.14 m/s: where a flaky sensor costs the most."""
LANDING = {
    "version": 2,
    "start": "now",
    "step": [
        {"depth_m": 32.0, "duration_s": 1200, "limit_velocity_m_s": 0.09, "seafloor": True},
        {"depth_m": 10.0, "duration_s": 600, "limit_velocity_m_s": 0.09},
    ],
}
"""A 32 m stop that allows landing (the bench's bottom is at 28 m), then 10 m."""


def lossy(drop: float, start_s: float = 100.0, duration_s: float | None = None) -> dict[str, Any]:
    return {**fault("pressure", "intermittent", start_s, duration_s), "drop_probability": drop}


def garbage_spells() -> list[dict[str, Any]]:
    """From 100 s: 25 s with 30 % of the transfers lost, then 1 s of garbage, again."""
    rows: list[dict[str, Any]] = []
    for k in range(73):
        t = 100.0 + 26.0 * k
        rows += [lossy(0.3, t, 25.0), fault("pressure", "garbage", t + 25.0, 1.0)]
    return rows


ROWS: list[tuple[str, dict[str, Any], dict[str, Any]]] = [
    (
        "pressure 30 % lost + 1 s garbage every 26 s, 46 m",
        faults(*garbage_spells(), seed=2),
        DEEP,
    ),
    (
        "pressure every 0.5 s, 30 % lost, 46 m",
        {**faults(lossy(0.3), seed=1), "pressure_sensor": {"period_s": 0.5}},
        DEEP,
    ),
    (
        "landing on a 28 m bottom, 45 % lost",
        faults(lossy(0.45), seed=2, seafloor_depth_m=28.0),
        LANDING,
    ),
    ("pressure nack 5-255 s, one 2 m stop", faults(fault("pressure", "nack", 5, 250)), SHORT),
    ("pressure garbage 0-10 s", faults(fault("pressure", "garbage", 0, 10)), TWO_STOPS),
    ("pressure garbage 300-900 s", faults(fault("pressure", "garbage", 300, 600)), TWO_STOPS),
    (
        "pressure stuck 850-950 s + garbage 900-1000 s",
        faults(fault("pressure", "stuck", 850, 100), fault("pressure", "garbage", 900, 100)),
        TWO_STOPS,
    ),
    ("pressure nack for good from 300 s", faults(fault("pressure", "nack", 300)), TWO_STOPS),
    ("pressure stuck for good from 300 s", faults(fault("pressure", "stuck", 300)), TWO_STOPS),
    (
        "pressure garbage 10 s at a stop (500 s)",
        faults(fault("pressure", "garbage", 500, 10)),
        TWO_STOPS,
    ),
    ("float 0.2 L too heavy", faults(piston_offset_m3=-2e-4), TWO_STOPS),
    ("piston nack for good from 300 s", faults(fault("piston", "nack", 300)), TWO_STOPS),
    ("piston garbage for good from 700 s", faults(fault("piston", "garbage", 700)), TWO_STOPS),
    ("piston stuck for good from 700 s", faults(fault("piston", "stuck", 700)), TWO_STOPS),
    ("piston jam for good from 60 s (sinking)", faults(fault("piston", "jam", 60)), TWO_STOPS),
    ("a leak of 2 mL/s from 400 s", faults(leak_m3_s=2e-6, leak_start_s=400.0), TWO_STOPS),
    ("every battery pack empty", faults(battery_soc=0.0), TWO_STOPS),
    ("no fault", {}, TWO_STOPS),
]


class _Capture:
    """Stands in for pytest's capsys: each `readouterr` returns what was written since the
    previous one, and keeps capturing (the harness calls it before and after a run)."""

    def __init__(self) -> None:
        self._out = io.StringIO()
        self._err = io.StringIO()
        sys.stdout, sys.stderr = self._out, self._err

    def readouterr(self) -> Any:
        out, err = self._out.getvalue(), self._err.getvalue()
        self._out.seek(0), self._out.truncate(), self._err.seek(0), self._err.truncate()
        return types.SimpleNamespace(out=out, err=err)


def main() -> int:
    terminal = sys.stdout
    logging.disable(logging.WARNING)  # the runs' own warnings; the table says what happened
    simulate = simulator(Path(tempfile.mkdtemp()), _Capture())

    def print(*args: Any, **kw: Any) -> None:
        __builtins__.print(*args, file=terminal, **kw)  # type: ignore[attr-defined]

    print(f"{'fault':48} exit  emergency_s  end_s  max_depth_m  lies  wall_s  how it ended")
    for name, cfg, mission in ROWS:
        t0 = time.perf_counter()
        run = simulate(cfg, mission)
        wall = time.perf_counter() - t0
        emergency = run.emergency_at()
        how = run.failure_line.removeprefix("seabotd: mission failed: ") or "as planned"
        print(
            f"{name:48} {run.code:>4}  {'-' if emergency is None else f'{emergency:.0f}':>11}"
            f"  {run.end_s:>5.0f}  {run.max_true_depth_m:>11.2f}  {len(run.lying_estimates()):>4}"
            f"  {wall:>6.1f}  {how}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
