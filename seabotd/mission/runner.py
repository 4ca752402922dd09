"""The mission task: turns the pure plan and the UTC clock into `DepthSetpoint`s."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from datetime import datetime

from seabotd.bus import Bus
from seabotd.clock import UtcClock
from seabotd.messages import DepthEstimate, DepthSetpoint
from seabotd.mission.plan import MissionPlan, Target

PERIOD_S = 1.0
SURFACED_S = 10.0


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
) -> None:
    """Publish the active target; return once the mission is over and the float has been
    at the surface for `SURFACED_S`."""
    loop = asyncio.get_running_loop()
    last: Target | None = None
    surfaced_s = 0.0
    while True:
        elapsed = (utc.now() - start).total_seconds()
        target = plan.target(elapsed)
        if target != last:
            bus.publish(setpoint_message(loop.time(), target))
            last = target
        if progress is not None:
            progress(min(max(elapsed, 0.0), plan.duration_s))
        if target.phase == "surfacing":
            est = bus.latest(DepthEstimate)
            at_surface = est is not None and est.valid and est.depth_m < surface_depth_m
            surfaced_s = surfaced_s + PERIOD_S if at_surface else 0.0
            if surfaced_s >= SURFACED_S:
                return
        # Wake on the next waypoint boundary if it comes before the next period.
        boundary = plan.next_boundary_s(elapsed)
        await asyncio.sleep(min(PERIOD_S, max(1e-3, boundary - elapsed)))
