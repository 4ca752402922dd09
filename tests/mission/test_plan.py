"""The mission plan: the active target as a pure function of elapsed mission time."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import pytest

from seabotd.mission.model import Mission, load_mission, parse_mission
from seabotd.mission.plan import MissionPlan, Target, approach, late_reach, late_start
from tests.conftest import RunVirtual

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "config" / "missions"

DEFAULT_V = 0.04
Z_F = 0.3


def mission(*stops: tuple[float, float, float | None]) -> Mission:
    waypoints = []
    for depth, duration, velocity in stops:
        wp: dict[str, object] = {"depth_m": depth, "duration_s": duration}
        if velocity is not None:
            wp["limit_velocity_m_s"] = velocity
        waypoints.append(wp)
    return parse_mission({"version": 1, "waypoint": waypoints})


@pytest.fixture
def plan() -> MissionPlan:
    # 10 m for 100 s, a surface stop (0.2 m < z_f) for 50 s, 5 m for 200 s at 0.02 m/s.
    return MissionPlan(
        mission((10.0, 100.0, None), (0.2, 50.0, 0.1), (5.0, 200.0, 0.02)), 0.04, Z_F
    )


def test_duration_and_waypoint_starts(plan: MissionPlan) -> None:
    assert plan.duration_s == 350.0
    assert plan.mission.duration_s == 350.0
    assert [plan.waypoint_start_s(i) for i in range(3)] == [0.0, 100.0, 150.0]


def test_waiting_before_the_start(plan: MissionPlan) -> None:
    assert plan.target(-3600.0) == Target("waiting", -1, 0.0, DEFAULT_V)
    assert plan.target(-1e-6) == Target("waiting", -1, 0.0, DEFAULT_V)


def test_first_waypoint_window(plan: MissionPlan) -> None:
    assert plan.target(0.0) == Target("dive", 0, 10.0, DEFAULT_V)
    assert plan.target(50.0) == Target("dive", 0, 10.0, DEFAULT_V)
    assert plan.target(99.999) == Target("dive", 0, 10.0, DEFAULT_V)


def test_shallow_waypoint_is_a_surface_stop(plan: MissionPlan) -> None:
    assert plan.target(100.0) == Target("surface", 1, 0.2, 0.1)
    assert plan.target(149.999) == Target("surface", 1, 0.2, 0.1)


def test_waypoint_velocity_overrides_the_default(plan: MissionPlan) -> None:
    assert plan.target(150.0) == Target("dive", 2, 5.0, 0.02)
    assert plan.target(349.999) == Target("dive", 2, 5.0, 0.02)


def test_surfacing_after_the_end(plan: MissionPlan) -> None:
    assert plan.target(350.0) == Target("surfacing", -1, 0.0, DEFAULT_V)
    assert plan.target(1e9) == Target("surfacing", -1, 0.0, DEFAULT_V)


def test_waypoint_at_exactly_z_f_is_a_dive() -> None:
    plan = MissionPlan(mission((Z_F, 10.0, None), (Z_F - 1e-9, 10.0, None)), DEFAULT_V, Z_F)
    assert plan.target(0.0).phase == "dive"
    assert plan.target(10.0).phase == "surface"


def test_z_f_is_taken_from_the_plan() -> None:
    m = mission((1.0, 10.0, None))
    assert MissionPlan(m, DEFAULT_V, 0.3).target(0.0).phase == "dive"
    assert MissionPlan(m, DEFAULT_V, 1.5).target(0.0).phase == "surface"


def test_default_velocity_is_taken_from_the_plan() -> None:
    m = mission((5.0, 10.0, None))
    assert MissionPlan(m, 0.07, Z_F).target(5.0).limit_velocity_m_s == 0.07
    assert MissionPlan(m, 0.07, Z_F).target(-5.0).limit_velocity_m_s == 0.07
    assert MissionPlan(m, 0.07, Z_F).target(50.0).limit_velocity_m_s == 0.07


def test_next_boundary(plan: MissionPlan) -> None:
    assert plan.next_boundary_s(-10.0) == 0.0
    assert plan.next_boundary_s(0.0) == 100.0
    assert plan.next_boundary_s(99.0) == 100.0
    assert plan.next_boundary_s(100.0) == 150.0
    assert plan.next_boundary_s(150.0) == 350.0
    assert plan.next_boundary_s(349.9) == 350.0
    assert plan.next_boundary_s(350.0) == math.inf
    assert plan.next_boundary_s(1e6) == math.inf


def test_target_is_constant_between_boundaries(plan: MissionPlan) -> None:
    t = -5.0
    while math.isfinite(t):
        nxt = plan.next_boundary_s(t)
        assert nxt > t
        if math.isfinite(nxt):
            assert plan.target(t) == plan.target(nxt - 1e-6)
            assert plan.target(nxt) != plan.target(t)
        t = nxt


def test_guerledan_plan() -> None:
    plan = MissionPlan(load_mission(MISSIONS / "guerledan.toml"), DEFAULT_V, Z_F)
    assert plan.duration_s == 61200.0
    cycle_s = 6 * 1200 + 450
    # Second cycle, third stop: 25 m.
    assert plan.target(cycle_s + 2 * 1200 + 1.0) == Target("dive", 9, 25.0, DEFAULT_V)
    # End of each cycle: 7.5 min at the surface.
    for k in range(8):
        start = k * cycle_s + 6 * 1200
        assert plan.target(start) == Target("surface", 7 * k + 6, 0.0, DEFAULT_V)
        assert plan.next_boundary_s(start) == (k + 1) * cycle_s
    assert plan.target(61200.0).phase == "surfacing"


def test_basin_plan() -> None:
    m = load_mission(MISSIONS / "basin.toml")
    plan = MissionPlan(m, 0.1, Z_F)
    starts = [plan.waypoint_start_s(i) for i in range(5)]
    targets = [plan.target(s) for s in starts]
    assert [t.depth_m for t in targets] == [1.0, 5.0, 10.0, 15.0, 18.0]
    assert {t.phase for t in targets} == {"dive"}
    assert {t.limit_velocity_m_s for t in targets} == {0.04}
    assert plan.target(plan.duration_s).phase == "surfacing"


def test_a_fixed_start_waits_for_a_synchronised_clock(run_virtual: RunVirtual) -> None:
    """The runner never starts a mission scheduled in UTC on a clock that does not know UTC."""
    import asyncio
    from datetime import UTC, datetime, timedelta

    from seabotd.bus import Bus
    from seabotd.messages import DepthSetpoint
    from seabotd.mission.model import parse_mission
    from seabotd.mission.plan import MissionPlan
    from seabotd.mission.runner import run_mission

    start = datetime(2026, 12, 15, 12, 0, tzinfo=UTC)

    class Clock:
        synchronised = False

        def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
            self.loop = loop

        def now(self) -> datetime:
            return start + timedelta(seconds=self.loop.time())  # "right" time, untrusted

        def utc_ns(self, loop_time_s: float) -> int:
            return 0

    async def scenario() -> list[DepthSetpoint]:
        loop = asyncio.get_running_loop()
        bus = Bus()
        sub = bus.subscribe(DepthSetpoint, maxsize=100)
        mission = parse_mission(
            {
                "version": 1,
                "start": "2026-12-15T12:00:10Z",
                "waypoint": [{"depth_m": 2.0, "duration_s": 60}],
            }
        )
        clock = Clock(loop)
        plan = MissionPlan(mission, 0.04, 0.3)
        task = asyncio.ensure_future(run_mission(bus, plan, mission.start, clock, 0.1))  # type: ignore[arg-type]
        await asyncio.sleep(30.0)
        clock.synchronised = True
        await asyncio.sleep(5.0)
        task.cancel()
        return sub.drain()

    setpoints = run_virtual(scenario())
    assert [s.phase for s in setpoints] == ["waiting", "dive"]
    assert 30.0 <= setpoints[1].time_s <= 31.0  # at sync, not at 10 s


@pytest.mark.parametrize(
    ("depth", "approach_v", "expected"),
    [
        (None, 0.01, 0.04),  # depth unknown: no cap
        (1.5, 0.01, 0.04),  # 1.5 m from the stop, alpha 1 m: far
        (2.0, 0.01, 0.01),  # within alpha of 3 m
        (4.0, 0.01, 0.01),  # below it too
        (3.0, None, 0.04),  # no approach velocity
        (3.0, 0.05, 0.04),  # faster than the limit: the limit holds
    ],
)
def test_approach_velocity_caps_the_limit_within_alpha(
    depth: float | None, approach_v: float | None, expected: float
) -> None:
    target = Target("dive", 1, 3.0, 0.04)
    capped = approach(target, approach_v, depth, alpha_m=1.0)
    assert capped.limit_velocity_m_s == expected
    assert (capped.phase, capped.waypoint, capped.depth_m) == ("dive", 1, 3.0)


def test_approach_velocity_leaves_surface_targets_alone() -> None:
    target = Target("surface", 0, 0.0, 0.04)
    assert approach(target, 0.01, 0.0, alpha_m=1.0) is target


def test_a_fixed_start_taken_up_late_is_described() -> None:
    """Late by less than a minute: on time. Later: which waypoint the float joins. After
    the end: nothing left (the runner refuses it, accept_mission too)."""
    scheduled = parse_mission(
        {
            "version": 1,
            "start": "2026-12-17T10:00:00Z",
            "waypoint": [{"depth_m": 5.0, "duration_s": 600}, {"depth_m": 8.0, "duration_s": 600}],
        }
    )
    plan = MissionPlan(scheduled, DEFAULT_V, Z_F)
    assert late_start(plan, -100.0) == late_start(plan, 59.9) == ""
    assert late_start(plan, 700.0) == (
        "the mission starting 2026-12-17T10:00:00Z is taken up 700 s late: the float joins "
        "it at waypoint 1 (8 m), the stops before it are missed"
    )
    assert late_start(plan, 1300.0) == (
        "the mission starting 2026-12-17T10:00:00Z ended 100 s ago (it lasts 1200 s): "
        "nothing of it is left to run"
    )


def test_a_late_start_says_when_the_stop_it_joins_is_left_too_little_time() -> None:
    """Joined 700 s late, waypoint 1 (8 m) has 500 s left: enough for a float that
    needs 400 s from the surface, not for one that needs 600 s. A surface stop, and a
    stop whose depth follows the water (isotherm), have nothing to say."""
    from seabotd.config import Config
    from seabotd.design.arrival import Predictor

    scheduled = parse_mission(
        {
            "version": 1,
            "start": "2026-12-17T10:00:00Z",
            "waypoint": [
                {"depth_m": 5.0, "duration_s": 600},
                {"depth_m": 8.0, "duration_s": 600, "limit_velocity_m_s": 0.05},
                {"depth_m": 0.0, "duration_s": 300},
            ],
        }
    )
    plan = MissionPlan(scheduled, DEFAULT_V, Z_F)
    asked = []

    def needs(seconds: float) -> Callable[[float, float, float | None], float]:
        def reach_s(depth_m: float, v: float, approach_m_s: float | None) -> float:
            asked.append((depth_m, v, approach_m_s))
            return seconds

        return reach_s

    assert late_reach(plan, 700.0, needs(400.0)) == ""
    assert asked == [(8.0, 0.05, None)]
    assert late_reach(plan, 700.0, needs(600.0)) == (
        "waypoint 1 (8 m) has 500 s left: the float needs about 600 s to get there from "
        "the surface, and will miss it"
    )
    assert late_reach(plan, 1250.0, needs(1e9)) == ""  # the surface stop
    real = Predictor(Config()).from_surface_s
    assert 150.0 < real(8.0, 0.05, None) < 500.0  # sinking, then the field at 5 cm/s
    assert late_reach(plan, 1100.0, real).startswith("waypoint 1 (8 m) has 100 s left")
