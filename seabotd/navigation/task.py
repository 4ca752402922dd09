"""The surface navigation task: steer the thrusters to a target, at the surface only.

Every `settings.period_s` (2 Hz) it reads the newest `GnssFix`, `Attitude`,
`DepthEstimate` and `SafetyStatus` on the bus, steps a `Navigator` and publishes the
`ThrusterCommand` of its decision (`run_thrusters` follows it). The thrusters run only
at the surface (the newest depth estimate valid, fresh and shallower than
`surface_depth_m`) and never during an emergency. It ends when the target is reached
(and held `hold_s`), at the time limit (a miss: the thrusters stop, the caller goes on),
or at an emergency (latched: the thrusters stop for good), and returns a `NavResult`.
Every exit, cancellation and errors included, publishes a stop command. Missing or
stale data is never an error: the thrusters stop until it comes back.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable
from typing import Literal

from seabotd.bus import Bus
from seabotd.immutable import immutable
from seabotd.messages import Attitude, DepthEstimate, GnssFix, SafetyStatus, ThrusterCommand
from seabotd.navigation.law import (
    NavDecision,
    NavigationSettings,
    Navigator,
    NavStatus,
    NavTarget,
    position_of,
    select_heading,
)

_log = logging.getLogger("seabotd.navigation")

NavEnd = Literal["arrived", "timeout", "emergency"]


@immutable
class NavResult:
    """How a navigation ended.

    `reached`: the float came within the capture radius; `end`: why the task returned
    ("arrived" after the hold, "timeout": a miss, "emergency": safety inhibited the
    thrusters for good); `elapsed_s` from the start to the end; `time_to_reach_s` from
    the start to the first arrival (NaN when not reached); `distance_m` to the target
    at the end (from the last known position; NaN if there never was a fix);
    `last_status` the navigator's last verdict.
    """

    reached: bool
    end: NavEnd
    elapsed_s: float
    time_to_reach_s: float
    distance_m: float
    last_status: NavStatus


def at_surface(
    estimate: DepthEstimate | None,
    now_s: float,
    surface_depth_m: float,
    settings: NavigationSettings,
) -> bool:
    """The newest depth estimate is valid, fresh and shallower than `surface_depth_m`."""
    return (
        estimate is not None
        and estimate.valid
        and math.isfinite(estimate.depth_m)
        and estimate.depth_m < surface_depth_m
        and math.isfinite(estimate.time_s)
        and now_s - estimate.time_s <= settings.depth_timeout_s
    )


def _publish_stop(actuate: Callable[[ThrusterCommand], None], time_s: float) -> None:
    actuate(ThrusterCommand(time_s, 0.0, 0.0))


async def run_navigation(
    bus: Bus,
    settings: NavigationSettings,
    target: NavTarget,
    *,
    surface_depth_m: float,
    actuate: Callable[[ThrusterCommand], None] | None = None,
) -> NavResult:
    """Navigate to `target` (module docstring); the time limit starts now. The
    thruster commands go to `actuate` (the arbiter, `seabotd.safety.arbiter`, which
    issues the final ones), else straight onto the bus."""
    loop = asyncio.get_running_loop()
    command = bus.publish if actuate is None else actuate
    start_s = loop.time()
    nav = Navigator(target, settings, start_s)
    status: NavStatus | None = None
    decision: NavDecision | None = None
    _log.info(
        "navigation to %.6f, %.6f (radius %g m, limit %g s, law %s)",
        target.lat_deg,
        target.lon_deg,
        target.radius_m,
        target.time_limit_s,
        settings.law,
    )

    def result(end: NavEnd, now: float) -> NavResult:
        reached_at = nav.arrived_s
        return NavResult(
            reached=reached_at is not None,
            end=end,
            elapsed_s=now - start_s,
            time_to_reach_s=math.nan if reached_at is None else reached_at - start_s,
            distance_m=nav.distance_m,
            last_status="no_fix" if decision is None else decision.status,
        )

    try:
        tick = start_s
        while True:
            now = loop.time()
            safety = bus.latest(SafetyStatus)
            emergency = safety is not None and safety.emergency
            fix = bus.latest(GnssFix)
            heading = select_heading(bus.latest(Attitude), fix, now, settings)
            surface = at_surface(bus.latest(DepthEstimate), now, surface_depth_m, settings)
            decision = nav.step(
                now,
                position_of(fix, now, settings),
                heading.heading_deg,
                heading.yaw_rate_deg_s,
                heading_is_course=heading.source == "gnss",
                inhibited=emergency or not surface,
            )
            command(ThrusterCommand(now, decision.left, decision.right))
            if decision.status != status:
                status = decision.status
                _log.info(
                    "navigation: %s, %.1f m to go, heading from %s",
                    status,
                    decision.distance_m,
                    heading.source,
                )
            if emergency:
                _log.warning("navigation: emergency, thrusters stopped for good")
                return result("emergency", now)
            if decision.status == "timeout":
                _log.warning(
                    "navigation: target missed after %.0f s, %.1f m left",
                    decision.elapsed_s,
                    decision.distance_m,
                )
                return result("timeout", now)
            if nav.arrived_s is not None and now >= nav.arrived_s + target.hold_s:
                return result("arrived", now)
            tick += settings.period_s
            now = loop.time()
            if tick < now:  # a late loop skips the ticks it missed, keeping its phase
                tick += math.ceil((now - tick) / settings.period_s) * settings.period_s
            await asyncio.sleep(tick - now)
    finally:
        _publish_stop(command, loop.time())
