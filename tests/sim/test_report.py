"""The per-stop table of a simulated run, fed samples by hand."""

from __future__ import annotations

import pytest

from seabotd.config import Config
from seabotd.mission.model import parse_mission
from seabotd.mission.plan import MissionPlan
from seabotd.sim.report import MissionReport, format_summary

MISSION = parse_mission(
    {
        "version": 1,
        "waypoint": [
            {"depth_m": 10.0, "duration_s": 600},
            {"depth_m": 5.0, "duration_s": 600},
            {"depth_m": 3.0, "duration_s": 600},
        ],
    }
)


def _report(first_t: float, reached: frozenset[int] = frozenset()) -> MissionReport:
    """Fed a descent from the surface to 5 m that holds it, from `first_t` on."""
    cfg = Config()
    plan = MissionPlan(MISSION, cfg.control.limit_velocity_m_s, cfg.control.transition_depth_m)
    report = MissionReport(plan, cfg.float, start_s=0.0, reached_before=reached)
    t = first_t
    while t < 1200.0:
        depth = min(5.0, 0.05 * (t - first_t))
        report.add_truth(t, depth, 0.0, 0.0)
        t += 1.0
    return report


def test_stops_over_before_the_first_sample_are_skipped() -> None:
    summary = _report(700.0).summary()
    first, joined, last = summary.stops
    assert first.skipped and not joined.skipped and not last.skipped
    # Measured from the join, downward: reached, no overshoot (not the 5 m descent
    # read as an overshoot of an ascent from 10 m).
    assert joined.overshoot_m == 0.0
    assert joined.settle_s == pytest.approx(100.0, abs=1.0)
    assert "   0     10.00  (skipped: over when the float joined)" in format_summary(summary)


def test_a_run_from_the_start_skips_nothing() -> None:
    """The first sample 0.2 s into the first stop is no late join: every stop is measured
    on its own schedule (the 5 m stop, held since before it began, settled at once)."""
    summary = _report(0.2).summary()
    assert not any(s.skipped for s in summary.stops)
    assert summary.stops[0].settle_s == pytest.approx(599.0, abs=1.0)  # 10 m never reached
    assert summary.stops[1].settle_s == 0.0


def test_a_stop_reached_before_a_restart_says_so() -> None:
    """A restart during stop 1 listed stop 0, reached in the first run (the state says
    so), as "skipped: over when the float joined"."""
    table = format_summary(_report(700.0, reached=frozenset({0})).summary())
    assert "   0     10.00  (reached before the restart)" in table


def test_a_stop_never_measured_says_so_not_nan() -> None:
    """A mission that never dived printed `0  2.00  0  0.00  nan  nan`."""
    cfg = Config()
    plan = MissionPlan(MISSION, cfg.control.limit_velocity_m_s, cfg.control.transition_depth_m)
    report = MissionReport(plan, cfg.float, start_s=0.0)
    report.add_truth(0.0, 0.0, 0.0, 0.0)
    table = format_summary(report.summary())
    assert "nan" not in table
    assert "   0     10.00  (not measured: the run did not reach its second half" in table
