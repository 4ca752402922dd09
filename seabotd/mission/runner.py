"""The mission task: turns the pure plan and the UTC clock into `DepthSetpoint`s."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from datetime import datetime

from seabotd.bus import Bus
from seabotd.clock import UtcClock
from seabotd.messages import (
    DepthEstimate,
    DepthSetpoint,
    GnssFix,
    OperatorCommand,
    SafetyStatus,
)
from seabotd.mission.life import PreDive
from seabotd.mission.plan import MissionPlan, Target, approach, late_reach, late_start
from seabotd.mission.temperature_feed import DEFAULT_ALPHA_M, TemperatureModes

PERIOD_S = 1.0
SURFACED_S = 10.0
RECALLED = "surfaced on operator command"
REPLACED = "replaced at the surface by a new mission"
ABORTED = "mission aborted"
"""How a mission safety gave up ends (`SafetyStatus.action` "abort"), before its cause."""
REFUSED = "refused before the dive"
_log = logging.getLogger("seabotd.mission")
"""How a mission its pre-dive checks refused ends, before the reasons."""
PRE_DIVE_POLL_S = 0.1
"""How often the pre-dive checks look again while a fact is not known yet."""
REACHED_M = 0.1
"""A stop is reached once a valid estimate comes within this of its depth."""


def _missed(plan: MissionPlan, reached: set[int], skipped: int = 0) -> str | None:
    """The stops never reached; a landing stop (`seafloor`) ends at its depth or on the
    bottom, whichever comes first, and is not counted, nor are the `skipped` first
    stops, over before a mission taken up late began (its warning said so)."""
    missed = [
        f"{i} ({w.depth_m:g} m)"
        for i, w in enumerate(plan.mission.waypoint)
        if i >= skipped
        and w.depth_m >= plan.transition_depth_m
        and i not in reached
        and not w.seafloor
    ]
    return f"stops never reached: {', '.join(missed)}" if missed else None


def _surface_wait(
    plan: MissionPlan,
    target: Target,
    elapsed: float,
    now_s: float,
    bus: Bus,
    leg_start: dict[int, float],
    fixed: set[int],
    released: set[int],
    iridium_busy: Callable[[], bool] | None,
    iridium_wait_s: float,
) -> Target:
    """`target`, or the surface waypoint before it while that one's `wait` holds."""
    waypoints = plan.mission.waypoint
    if target.phase == "surface":
        leg_start.setdefault(target.waypoint, now_s)
    if target.phase == "surfacing":
        before = len(waypoints) - 1
    elif target.phase in ("dive", "surface") and target.waypoint > 0:
        before = target.waypoint - 1
    else:
        before = -1
    for i in (target.waypoint, before):
        if i in leg_start and i not in fixed:
            fix = bus.latest(GnssFix)
            if fix is not None and fix.fix_quality > 0 and fix.time_s >= leg_start[i]:
                fixed.add(i)
    if before < 0 or before in released or before not in leg_start:
        return target
    wait = waypoints[before].wait
    if wait is None:
        return target
    over = elapsed - plan.waypoint_start_s(before) - waypoints[before].duration_s
    for_fix = wait.gnss_fix_s is not None and before not in fixed and over < wait.gnss_fix_s
    for_iridium = (
        wait.iridium and iridium_busy is not None and iridium_busy() and over < iridium_wait_s
    )
    if for_fix or for_iridium:
        return plan.target(plan.waypoint_start_s(before))  # the waiting waypoint's own
    released.add(before)
    return target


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
    alpha_m: float = DEFAULT_ALPHA_M,
    pre_dive: Callable[[], PreDive] | None = None,
    pre_dive_wait_s: float = 600.0,
    resumed: bool = False,
    iridium_busy: Callable[[], bool] | None = None,
    iridium_wait_s: float = 0.0,
    reached: set[int] | None = None,
    on_reached: Callable[[int], None] | None = None,
    skipped: int = 0,
    on_skipped: Callable[[int], None] | None = None,
    reach_s: Callable[[float, float, float | None], float] | None = None,
) -> str | None:
    """Publish the active target until the run is over; return None when the mission ran
    as planned, else why it ended (an emergency).

    As planned: after the last waypoint, once the float has been at the surface for
    `SURFACED_S` (a valid estimate near the surface, or the piston out long enough to
    have risen, `SafetyStatus.surfaced`). After an emergency: once safety has known the
    float to be at the surface for `emergency_surfaced_s`. Replaced (`REPLACED`): when
    `replacement()` says a new mission waits and the float is at a safe point (before
    the start, or on a surface waypoint; back at the surface at the end the mission
    ended as it did, and the waiting one runs next). Aborted by
    safety (`ABORTED`: its cause): like an operator's `surface`, once back up.

    A dive waypoint with a temperature mode (`isotherm`, `yoyo`) has its depth moved by
    its law (`seabotd.mission.temperature_feed`, gain from `alpha_m`, `[control]
    alpha_m`); it is reached once the float is inside the mode's window.

    With `pre_dive` (a mission not begun yet), the float stays at the surface when the
    first waypoint begins until `pre_dive()` is clear (`seabotd.mission.life`): a refusal
    ends the run (`REFUSED`: the reasons) before any dive, and so does a fact still
    unknown after `pre_dive_wait_s`. A waypoint's `approach_velocity_m_s` caps the
    published limit velocity once the float is within `alpha_m` of its stop. `resumed`:
    taken up after a restart (a temperature mode goes on from where the float is);
    `reached`: the stops it had reached before (`on_reached(waypoint)` is told of each
    new one, for the state to keep); `skipped`: the first stops it skipped, taken up
    late before (`on_skipped(count)` is told when a late start skips some); `reach_s`,
    when given, tells how long the float needs to reach a depth from the surface, so
    that a late start warns when the stop it joins is left too little time.

    A surface waypoint with a `wait` goes on beyond its end, taken from the next
    waypoint, until the float has had a GNSS fix during it (at most `wait.gnss_fix_s`
    more) and, with `wait.iridium`, while `iridium_busy()` (at most `iridium_wait_s`).
    """
    loop = asyncio.get_running_loop()
    last: Target | None = None
    surfaced_s = 0.0
    emergency_up_s = 0.0
    reached = set() if reached is None else set(reached)
    fixed_start = plan.mission.start != "now"
    orders = bus.subscribe(OperatorCommand, maxsize=16)
    recalled = False
    aborted = ""
    modes = TemperatureModes(bus, plan, alpha_m, resumed)
    checked = pre_dive is None
    approached: set[int] = set()
    leg_start: dict[int, float] = {}  # loop time each surface waypoint began
    fixed: set[int] = set()  # surface waypoints during which a GNSS fix came
    released: set[int] = set()  # surface waypoints whose wait is over
    waited_s = 0.0
    late_checked = False
    try:
        while True:
            for order in orders.drain():
                if order.command == "surface":
                    recalled = True
            safety = bus.latest(SafetyStatus)
            if not aborted and safety is not None and safety.action == "abort":
                aborted = f"{ABORTED}: {safety.reason}"
            elapsed = (utc.now() - start).total_seconds()
            target = plan.target(elapsed)
            held = False  # at the surface for the pre-dive checks
            if not (recalled or aborted):
                target = _surface_wait(
                    plan,
                    target,
                    elapsed,
                    loop.time(),
                    bus,
                    leg_start,
                    fixed,
                    released,
                    iridium_busy,
                    iridium_wait_s,
                )
            if fixed_start and utc.synchronised and not resumed and not late_checked:
                # Judged once, on a clock that knows UTC; then the checks below as ever.
                late_checked = True
                late = late_start(plan, elapsed)
                if late and elapsed >= plan.duration_s:
                    return f"{REFUSED}: {late}"
                if late:
                    _log.warning("%s", late)
                    short = "" if reach_s is None else late_reach(plan, elapsed, reach_s)
                    if short:
                        _log.warning("%s", short)
                    skipped = plan.target(elapsed).waypoint
                    if on_skipped is not None:
                        on_skipped(skipped)
            if recalled or aborted:
                # An operator's `surface`, or safety's abort: the rest of the mission is
                # given up, the float surfaces through the control law.
                target = plan.target(plan.duration_s + 1.0)
            elif fixed_start and not utc.synchronised:
                # Never start a mission scheduled in UTC on a clock that does not know UTC.
                target = plan.target(-1.0)
            elif pre_dive is not None and not checked and target.phase != "waiting":
                verdict = pre_dive()
                if verdict.refused:
                    return f"{REFUSED}: " + "; ".join(verdict.refused)
                if verdict.waiting:
                    if waited_s >= pre_dive_wait_s:
                        return f"{REFUSED}: after {waited_s:.0f} s at the surface, " + "; ".join(
                            verdict.waiting
                        )
                    target, held = plan.target(-1.0), True
                else:
                    checked = True
            target = modes.target(target, loop.time())  # a temperature mode's depth
            if target.phase == "dive":
                # Once within alpha of the stop, its approach velocity holds to its end.
                est = bus.latest(DepthEstimate)
                depth = est.depth_m if est is not None and est.valid else None
                if target.waypoint in approached:
                    depth = target.depth_m
                capped = approach(
                    target,
                    plan.mission.waypoint[target.waypoint].approach_velocity_m_s,
                    depth,
                    alpha_m,
                )
                if capped != target:
                    approached.add(target.waypoint)
                    target = capped
            if target != last:
                bus.publish(setpoint_message(loop.time(), target))
                last = target
            if progress is not None:
                progress(min(max(elapsed, 0.0), plan.duration_s))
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
                    and (
                        abs(est.depth_m - target.depth_m) < REACHED_M
                        or modes.inside_window(target.waypoint, est.depth_m)
                    )
                ):
                    reached.add(target.waypoint)
                    if on_reached is not None:
                        on_reached(target.waypoint)
            if safety is not None and safety.emergency:
                # Up, or past the surfacing deadline (deep or not: nothing more to wait for).
                ended = safety.surfaced or safety.confirmed_by == "deadline"
                emergency_up_s = emergency_up_s + PERIOD_S if ended else 0.0
                if emergency_up_s >= emergency_surfaced_s:
                    if safety.confirmed_by == "deadline" and not safety.surfaced:
                        return f"{safety.reason} (still deep at the surfacing deadline)"
                    if safety.confirmed_by == "deadline":
                        return f"{safety.reason} (surfacing not confirmed before the deadline)"
                    return safety.reason
            elif target.phase == "surfacing":
                est = bus.latest(DepthEstimate)
                at_surface = (est is not None and est.valid and est.depth_m < surface_depth_m) or (
                    safety is not None and safety.surfaced
                )
                surfaced_s = surfaced_s + PERIOD_S if at_surface else 0.0
                if surfaced_s >= SURFACED_S:
                    # Over: it ended as it did (a mission waiting runs next, and does not
                    # make this one "replaced", which it said of one that ran as planned).
                    if aborted:
                        return aborted
                    if recalled:
                        return RECALLED
                    missed = _missed(plan, reached, skipped)
                    if missed is not None and safety is not None and safety.warnings:
                        # Why, as far as safety saw it (a sensor that never became
                        # trustworthy keeps the float at the surface, waiting).
                        missed += f" (warnings: {safety.warnings})"
                    return missed
            # Wake on the next waypoint boundary if it comes before the next period.
            boundary = plan.next_boundary_s(elapsed)
            period = PRE_DIVE_POLL_S if held else PERIOD_S
            waited_s += period if held else 0.0
            await asyncio.sleep(min(period, max(1e-3, boundary - elapsed)))
    finally:
        bus.unsubscribe(orders)
