"""The gate every mission passes before the float dives, whatever its source
(a file on the command line today; Iridium and Zenoh uploads later)."""

from __future__ import annotations

from seabotd.config import Config
from seabotd.errors import MissionError
from seabotd.mission.model import Mission, check_limits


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
    result = check_mission(mission, cfg)
    if not result.ok:
        raise MissionError(f"{source}: " + "; ".join(result.violations))
    return [f"{source}: {w}" for w in result.warnings]
