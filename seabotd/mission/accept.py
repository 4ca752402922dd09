"""The gate every mission passes before the float dives, whatever its source
(a file on the command line, the spool, an Iridium or Zenoh upload)."""

from __future__ import annotations

import logging
from datetime import datetime

from seabotd.config import Config
from seabotd.errors import MissionError
from seabotd.mission.model import Mission, check_limits
from seabotd.mission.plan import MissionPlan, late_reach, late_start

_log = logging.getLogger("seabotd.mission")


def unchecked(source: str, exc: Exception) -> str:
    """Why a mission is refused whose reading or checking raised `exc`, not a
    MissionError: one line. Extreme values the rules overflow on are expected; anything
    else is a check that did not foresee this mission, logged with its traceback."""
    if isinstance(exc, ArithmeticError | RecursionError):
        return f"{source}: cannot be checked ({exc})"
    _log.error("%s could not be checked", source, exc_info=exc)
    return f"{source}: cannot be checked ({type(exc).__name__}: {exc})"[:300]


def accept_mission(
    mission: Mission, cfg: Config, source: str, now: datetime | None = None
) -> list[str]:
    """Raise MissionError unless `mission` fits the configured limits and the float's
    envelope (the rules of `seabotd mission check`, docs/design.md); return its
    warnings (a stop reached but not settled), for the caller to show.

    `now`: UTC, when the float's clock knows it (an upload): a mission with a fixed
    start that is over already is refused, one under way is warned of (the float would
    join it where its schedule is)."""
    from seabotd.design.mission_check import check_mission

    check_limits(mission, cfg.mission, source)
    late = ""
    if now is not None and isinstance(mission.start, datetime):
        plan = MissionPlan(mission, cfg.control.limit_velocity_m_s, cfg.control.transition_depth_m)
        elapsed = (now - mission.start).total_seconds()
        late = late_start(plan, elapsed)
        if late and elapsed >= plan.duration_s:
            raise MissionError(f"{source}: {late}")
        if late:
            from seabotd.design.arrival import Predictor

            short = late_reach(plan, elapsed, Predictor(cfg).from_surface_s)
            late += f"; {short}" if short else ""
    result = check_mission(mission, cfg)
    if not result.ok:
        raise MissionError(f"{source}: " + "; ".join(result.violations))
    return [f"{source}: {w}" for w in result.warnings] + ([f"{source}: {late}"] if late else [])
