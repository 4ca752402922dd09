"""The navigation task on virtual time: a fake feed publishes GnssFix, Attitude,
DepthEstimate and SafetyStatus from a `Drift` plant driven by the newest ThrusterCommand
on the bus (as `run_thrusters` follows it). It reaches the target; an emergency, a float
under water, missing data and a cancellation all leave the thrusters stopped."""

from __future__ import annotations

import asyncio
import itertools
import math
from dataclasses import dataclass, field

import pytest

from seabotd.bus import Bus
from seabotd.messages import Attitude, DepthEstimate, GnssFix, SafetyStatus, ThrusterCommand
from seabotd.navigation.law import NavigationSettings, NavTarget, distance_bearing, offset
from seabotd.navigation.task import NavResult, at_surface, run_navigation
from seabotd.sim.drift import Drift
from tests.conftest import RunVirtual

LAT0, LON0 = 48.35, -4.5
SURFACE_DEPTH_M = 0.1
DT = 0.1
S = NavigationSettings()


@dataclass
class Feed:
    """What the fake sensors publish, and when things go wrong."""

    plant: Drift
    depth_m: float = 0.0
    emergency_at_s: float = math.inf
    imu: bool = True
    heading_lost_at_s: float = math.inf
    """From then on the magnetometer gives no heading (NaN); the gyro still works."""
    gnss: bool = True
    depth: bool = True
    commands: list[ThrusterCommand] = field(default_factory=list)


def depth_estimate(time_s: float, depth_m: float, valid: bool = True) -> DepthEstimate:
    return DepthEstimate(
        time_s, depth_m, 0.0, 1.5e-4, 2e-6, valid, 1e-4, 1e-6, 1e-12, 1e-14, 0.0, 0
    )


async def feed(bus: Bus, f: Feed) -> None:
    """The plant at 10 Hz: attitude every step, depth every 0.2 s, GNSS and safety every 1 s."""
    loop = asyncio.get_running_loop()
    commands = bus.subscribe(ThrusterCommand, maxsize=1000)
    try:
        k = 0
        while True:
            f.commands.extend(commands.drain())
            newest = bus.latest(ThrusterCommand)
            left, right = (0.0, 0.0) if newest is None else (newest.left, newest.right)
            now = loop.time()
            p = f.plant
            if f.imu:
                heading = math.nan if now >= f.heading_lost_at_s else p.heading_deg
                bus.publish(Attitude(now, 1.0, -2.0, heading, 0.0, 0.0, p.yaw_rate_deg_s))
            if f.depth and k % 2 == 0:
                bus.publish(depth_estimate(now, f.depth_m))
            if k % 10 == 0:
                if f.gnss:
                    bus.publish(
                        GnssFix(now, "", p.lat_deg, p.lon_deg, 1, 9, 0.9, p.speed_m_s, p.course_deg)
                    )
                emergency = now >= f.emergency_at_s
                bus.publish(SafetyStatus(now, emergency, "leak" if emergency else ""))
            p.step(DT, left, right)
            k += 1
            await asyncio.sleep(DT)
    finally:
        f.commands.extend(commands.drain())
        bus.unsubscribe(commands)


def plant(current_to_deg: float = 180.0, current_m_s: float = 0.1) -> Drift:
    c = math.radians(current_to_deg)
    return Drift(LAT0, LON0, current_m_s * math.sin(c), current_m_s * math.cos(c), heading_deg=90.0)


def target(distance_m: float = 50.0, **kw: float) -> NavTarget:
    lat, lon = offset(LAT0, LON0, 0.0, distance_m)
    return NavTarget(lat, lon, **kw)


async def navigate(f: Feed, goal: NavTarget, settings: NavigationSettings = S) -> NavResult:
    bus = Bus()
    feeding = asyncio.create_task(feed(bus, f))
    try:
        await asyncio.sleep(0.05)  # the first readings are on the bus
        return await run_navigation(bus, settings, goal, surface_depth_m=SURFACE_DEPTH_M)
    finally:
        await asyncio.sleep(0.2)  # the feed sees the final stop
        feeding.cancel()
        with pytest.raises(asyncio.CancelledError):
            await feeding


def true_distance(f: Feed, goal: NavTarget) -> float:
    return distance_bearing(f.plant.lat_deg, f.plant.lon_deg, goal.lat_deg, goal.lon_deg)[0]


def moving(commands: list[ThrusterCommand]) -> list[ThrusterCommand]:
    return [c for c in commands if (c.left, c.right) != (0.0, 0.0)]


def test_at_surface() -> None:
    assert at_surface(depth_estimate(10.0, 0.05), 11.0, SURFACE_DEPTH_M, S)
    assert at_surface(depth_estimate(10.0, -0.2), 11.0, SURFACE_DEPTH_M, S)
    assert not at_surface(depth_estimate(10.0, 0.1), 11.0, SURFACE_DEPTH_M, S)
    assert not at_surface(depth_estimate(10.0, 0.05, valid=False), 11.0, SURFACE_DEPTH_M, S)
    assert not at_surface(depth_estimate(10.0, 0.05), 12.5, SURFACE_DEPTH_M, S)  # stale
    assert not at_surface(depth_estimate(10.0, math.nan), 11.0, SURFACE_DEPTH_M, S)
    assert not at_surface(None, 11.0, SURFACE_DEPTH_M, S)


def test_reaches_a_target_against_the_current(run_virtual: RunVirtual) -> None:
    f = Feed(plant(current_to_deg=180.0))
    goal = target(50.0, radius_m=5.0, time_limit_s=300.0)
    result = run_virtual(navigate(f, goal))
    assert result.reached and result.end == "arrived" and result.last_status == "arrived"
    assert 100.0 < result.time_to_reach_s < 200.0
    assert result.elapsed_s == pytest.approx(result.time_to_reach_s)
    assert result.distance_m <= 5.0
    assert true_distance(f, goal) <= 5.0 + 1.0  # the lag coasts it a little after the fix
    # At 2 Hz, steering first, stopped last (the exit's stop comes with the last decision).
    times = [c.time_s for c in f.commands]
    assert len(f.commands) >= 2 * 100
    assert all(b - a == pytest.approx(0.5) for a, b in itertools.pairwise(times[:-1]))
    assert times[-1] == times[-2]
    assert len(moving(f.commands)) > 150
    assert (f.commands[-1].left, f.commands[-1].right) == (0.0, 0.0)


def test_keeps_station_for_the_hold(run_virtual: RunVirtual) -> None:
    f = Feed(plant(current_to_deg=90.0))
    goal = target(30.0, radius_m=5.0, time_limit_s=300.0, hold_s=300.0)
    result = run_virtual(navigate(f, goal))
    assert result.reached and result.end == "arrived"
    assert result.elapsed_s == pytest.approx(result.time_to_reach_s + 300.0, abs=0.6)
    assert true_distance(f, goal) <= 7.5 + 1.0
    # The current carried it out and it steered back: thrust after the arrival.
    after = [c for c in moving(f.commands) if c.time_s > result.time_to_reach_s + 1.0]
    assert after
    assert (f.commands[-1].left, f.commands[-1].right) == (0.0, 0.0)


def test_an_emergency_stops_the_thrusters_for_good(run_virtual: RunVirtual) -> None:
    f = Feed(plant(), emergency_at_s=40.0)
    goal = target(100.0, time_limit_s=600.0)
    result = run_virtual(navigate(f, goal))
    assert not result.reached and result.end == "emergency"
    assert result.last_status == "inhibited"
    assert 40.0 <= result.elapsed_s <= 41.5
    assert 40.0 < result.distance_m < 100.0  # it was on its way
    assert moving(f.commands)  # thrusting before
    after = [c for c in f.commands if c.time_s >= 40.0]
    assert after and all((c.left, c.right) == (0.0, 0.0) for c in after)
    assert (f.commands[-1].left, f.commands[-1].right) == (0.0, 0.0)


def test_an_emergency_before_the_start_never_runs_the_thrusters(run_virtual: RunVirtual) -> None:
    f = Feed(plant(), emergency_at_s=0.0)
    result = run_virtual(navigate(f, target(100.0)))
    assert result.end == "emergency" and result.elapsed_s == 0.0
    assert f.commands and not moving(f.commands)


@pytest.mark.parametrize(
    "trouble",
    [
        {"depth_m": 2.0},  # under water
        {"depth": False},  # no depth estimate: not known at the surface
    ],
)
def test_off_the_surface_the_thrusters_stay_stopped(
    run_virtual: RunVirtual, trouble: dict[str, object]
) -> None:
    f = Feed(plant(), **trouble)  # type: ignore[arg-type]
    result = run_virtual(navigate(f, target(50.0, time_limit_s=30.0)))
    assert not result.reached and result.end == "timeout"
    assert result.elapsed_s == pytest.approx(30.0)
    assert result.distance_m == pytest.approx(50.0 + 3.0, abs=0.5)  # drifted 0.1 m/s for 30 s
    assert len(f.commands) >= 60 and not moving(f.commands)


def test_missing_data_is_no_error(run_virtual: RunVirtual) -> None:
    f = Feed(plant(), imu=False, gnss=False)
    result = run_virtual(navigate(f, target(50.0, time_limit_s=20.0)))
    assert result.end == "timeout" and not result.reached
    assert math.isnan(result.distance_m)
    assert not moving(f.commands)


def test_without_imu_no_motion_means_no_heading(run_virtual: RunVirtual) -> None:
    # The current (0.1 m/s) is below the course's speed threshold: the float stays put.
    f = Feed(plant(), imu=False)
    result = run_virtual(navigate(f, target(50.0, time_limit_s=20.0)))
    assert result.end == "timeout"
    assert not moving(f.commands)


@pytest.mark.parametrize("current_to", [0.0, 90.0, 180.0, 270.0])
def test_a_lost_heading_steers_on_by_the_course_over_ground(
    run_virtual: RunVirtual, current_to: float
) -> None:
    # The magnetometer fails once the float is under way: the course stands in for it.
    f = Feed(plant(current_to_deg=current_to), heading_lost_at_s=30.0)
    goal = target(100.0, time_limit_s=600.0)
    result = run_virtual(navigate(f, goal))
    assert result.reached, result
    assert true_distance(f, goal) <= 6.0


def test_cancellation_publishes_a_stop(run_virtual: RunVirtual) -> None:
    f = Feed(plant())
    bus = Bus()

    async def scenario() -> None:
        feeding = asyncio.create_task(feed(bus, f))
        await asyncio.sleep(0.05)
        nav = asyncio.create_task(
            run_navigation(bus, S, target(200.0), surface_depth_m=SURFACE_DEPTH_M)
        )
        await asyncio.sleep(30.0)
        newest = bus.latest(ThrusterCommand)
        assert newest is not None and (newest.left, newest.right) != (0.0, 0.0)
        nav.cancel()
        with pytest.raises(asyncio.CancelledError):
            await nav
        await asyncio.sleep(0.3)
        feeding.cancel()
        with pytest.raises(asyncio.CancelledError):
            await feeding

    run_virtual(scenario())
    assert len(moving(f.commands)) > 40
    last = f.commands[-1]
    assert (last.left, last.right) == (0.0, 0.0)
    assert last.time_s == pytest.approx(30.05)
