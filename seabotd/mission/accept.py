"""The gate every mission passes before the float dives, whatever its source
(a file on the command line today; Iridium and Zenoh uploads later)."""

from __future__ import annotations

from seabotd.config import Config
from seabotd.errors import MissionError
from seabotd.mission.model import Mission, Waypoint, check_limits


def wait_limit_s(waypoint: Waypoint, session_budget_s: float) -> float:
    """The longest a surface waypoint's `wait` may keep it beyond its duration."""
    w = waypoint.wait
    if w is None:
        return 0.0
    return max(w.gnss_fix_s or 0.0, session_budget_s if w.iridium else 0.0)


def with_waits(mission: Mission, session_budget_s: float, source: str) -> Mission:
    """`mission` as it runs when every surface wait lasts its longest: each waiting
    waypoint longer, the next one shorter by as much (it still ends on schedule). Raise
    MissionError when a wait leaves the next waypoint no time."""
    waypoints = list(mission.waypoint)
    for i, wp in enumerate(mission.waypoint):
        extra = wait_limit_s(wp, session_budget_s)
        if extra <= 0.0 or i + 1 >= len(waypoints):
            continue
        nxt = waypoints[i + 1]
        if nxt.duration_s <= extra:
            raise MissionError(
                f"{source}: waypoint {i}: its wait (up to {extra:g} s) is taken from waypoint "
                f"{i + 1}, which lasts only {nxt.duration_s:g} s"
            )
        waypoints[i] = waypoints[i].model_copy(update={"duration_s": wp.duration_s + extra})
        waypoints[i + 1] = nxt.model_copy(update={"duration_s": nxt.duration_s - extra})
    return mission.model_copy(update={"waypoint": tuple(waypoints)})


def accept_mission(mission: Mission, cfg: Config, source: str) -> list[str]:
    """Raise MissionError unless `mission` fits the configured limits and the float's
    envelope (the rules of `seabotd mission check`, docs/design.md); return its
    warnings (a stop reached but not settled), for the caller to show."""
    from seabotd.design.mission_check import check_mission

    check_limits(mission, cfg.mission, source)
    z_f = cfg.control.transition_depth_m
    for i, w in enumerate(mission.waypoint):
        if w.wait is not None and w.depth_m >= z_f:
            raise MissionError(
                f"{source}: waypoint {i}: wait at {w.depth_m:g} m: only a surface waypoint "
                f"(shallower than [control] transition_depth_m, {z_f:g} m) waits"
            )
        if w.goto is None:
            continue
        if w.depth_m >= z_f:
            raise MissionError(
                f"{source}: waypoint {i}: goto at {w.depth_m:g} m: the thrusters work only at "
                f"the surface (a waypoint shallower than [control] transition_depth_m, "
                f"{z_f:g} m)"
            )
        limit = w.goto.time_limit_s
        if limit is not None and limit > w.duration_s:
            raise MissionError(
                f"{source}: waypoint {i}: goto.time_limit_s = {limit:g} s is longer than the "
                f"waypoint ({w.duration_s:g} s)"
            )
    # Checked as it runs when every wait lasts its longest.
    result = check_mission(with_waits(mission, cfg.iridium.session_budget_s, source), cfg)
    if not result.ok:
        raise MissionError(f"{source}: " + "; ".join(result.violations))
    return [f"{source}: {w}" for w in result.warnings]
