"""The mission task: turns the pure plan and the UTC clock into `DepthSetpoint`s."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from datetime import datetime

from seabotd.bus import Bus
from seabotd.clock import UtcClock
from seabotd.messages import DepthEstimate, DepthSetpoint, OperatorCommand, SafetyStatus
from seabotd.mission.plan import MissionPlan, Target

PERIOD_S = 1.0
SURFACED_S = 10.0
RECALLED = "surfaced on operator command"
REPLACED = "replaced at the surface by a new mission"
REACHED_M = 0.1
"""A stop is reached once a valid estimate comes within this of its depth."""


def _missed(plan: MissionPlan, reached: set[int]) -> str | None:
    missed = [
        f"{i} ({w.depth_m:g} m)"
        for i, w in enumerate(plan.mission.waypoint)
        if w.depth_m >= plan.transition_depth_m and i not in reached
    ]
    return f"stops never reached: {', '.join(missed)}" if missed else None


def setpoint_message(time_s: float, target: Target) -> DepthSetpoint:
    return DepthSetpoint(
        time_s=time_s,
        depth_m=target.depth_m,
        limit_velocity_m_s=target.limit_velocity_m_s,
        waypoint=target.waypoint,
        phase=target.phase,
    )


async def run_mission(
    bus: Bus,
    plan: MissionPlan,
    start: datetime,
    utc: UtcClock,
    surface_depth_m: float,
    progress: Callable[[float], None] | None = None,
    emergency_surfaced_s: float = 60.0,
    replacement: Callable[[], bool] | None = None,
) -> str | None:
    """Publish the active target until the run is over; return None when the mission ran
    as planned, else why it ended (an emergency).

    As planned: after the last waypoint, once the float has been at the surface for
    `SURFACED_S` (a valid estimate near the surface, or the piston out long enough to
    have risen, `SafetyStatus.surfaced`). After an emergency: once safety has known the
    float to be at the surface for `emergency_surfaced_s`. Replaced (`REPLACED`): when
    `replacement()` says a new mission waits and the float is at a safe point (before
    the start, on a surface waypoint, or back at the surface at the end).
    """
    loop = asyncio.get_running_loop()
    last: Target | None = None
    surfaced_s = 0.0
    emergency_up_s = 0.0
    reached: set[int] = set()
    fixed_start = plan.mission.start != "now"
    orders = bus.subscribe(OperatorCommand, maxsize=16)
    recalled = False
    try:
        while True:
            for order in orders.drain():
                if order.command == "surface":
                    recalled = True
            elapsed = (utc.now() - start).total_seconds()
            target = plan.target(elapsed)
            if recalled:
                # An operator's `surface`: the rest of the mission is given up.
                target = plan.target(plan.duration_s + 1.0)
            elif fixed_start and not utc.synchronised:
                # Never start a mission scheduled in UTC on a clock that does not know UTC.
                target = plan.target(-1.0)
            if target != last:
                bus.publish(setpoint_message(loop.time(), target))
                last = target
            if progress is not None:
                progress(min(max(elapsed, 0.0), plan.duration_s))
            safety = bus.latest(SafetyStatus)
            if (
                replacement is not None
                and target.phase in ("waiting", "surface")
                and not (safety is not None and safety.emergency)
                and replacement()
            ):
                return REPLACED
            if target.phase == "dive" and target.waypoint not in reached:
                est = bus.latest(DepthEstimate)
                if (
                    est is not None
                    and est.valid
                    and abs(est.depth_m - target.depth_m) < REACHED_M
                ):
                    reached.add(target.waypoint)
            if safety is not None and safety.emergency:
                emergency_up_s = emergency_up_s + PERIOD_S if safety.surfaced else 0.0
                if emergency_up_s >= emergency_surfaced_s:
                    if safety.confirmed_by == "deadline":
                        return f"{safety.reason} (surfacing not confirmed before the deadline)"
                    return safety.reason
            elif target.phase == "surfacing":
                est = bus.latest(DepthEstimate)
                at_surface = (
                    est is not None and est.valid and est.depth_m < surface_depth_m
                ) or (safety is not None and safety.surfaced)
                surfaced_s = surfaced_s + PERIOD_S if at_surface else 0.0
                if surfaced_s >= SURFACED_S:
                    if replacement is not None and replacement():
                        return REPLACED
                    return RECALLED if recalled else _missed(plan, reached)
            # Wake on the next waypoint boundary if it comes before the next period.
            boundary = plan.next_boundary_s(elapsed)
            await asyncio.sleep(min(PERIOD_S, max(1e-3, boundary - elapsed)))
    finally:
        bus.unsubscribe(orders)
