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


def waiting_drain(cfg: Config, wait_s: float, duration_s: float) -> str:
    """Why a float that waits `wait_s` awake for a fixed start would refuse the dive
    then, even from a full battery (its electronics drain it meanwhile, and the
    pre-dive check wants the mission's energy with its margin), or ""."""
    if wait_s <= 0.0:
        return ""
    from seabotd.design.rules import energy_needed_wh

    fl = cfg.float
    wait_wh = fl.electronics_power_w * wait_s / 3600.0
    needed_wh = energy_needed_wh(cfg, duration_s)
    left_wh = fl.battery_capacity_wh - wait_wh
    if needed_wh <= left_wh:
        return ""
    return (
        f"the float waits {wait_s / 3600.0:.3g} h awake for the start, which costs "
        f"{wait_wh:.4g} Wh at {fl.electronics_power_w:g} W: even from a full battery "
        f"({fl.battery_capacity_wh:g} Wh) it has {max(0.0, left_wh):.4g} Wh left then, and refuses "
        f"the dive, which needs {needed_wh:.4g} Wh with the pre-dive margin; put it to "
        "sleep until shortly before the start"
    )


def accept_mission(
    mission: Mission, cfg: Config, source: str, now: datetime | None = None
) -> list[str]:
    """Raise MissionError unless `mission` fits the configured limits and the float's
    envelope (the rules of `seabotd mission check`, docs/design.md); return its
    warnings (a stop reached but not settled), for the caller to show.

    `now`: UTC, when the float's clock knows it (an upload): a mission with a fixed
    start that is over already is refused, one under way is warned of (the float would
    join it where its schedule is), and so is one so far off that waiting awake for it
    would leave too little energy for the dive (`waiting_drain`)."""
    from seabotd.design.mission_check import check_mission

    check_limits(mission, cfg.mission, source)
    late = ""
    if now is not None and isinstance(mission.start, datetime):
        plan = MissionPlan(mission, cfg.control.limit_velocity_m_s, cfg.control.transition_depth_m)
        elapsed = (now - mission.start).total_seconds()
        late = late_start(plan, elapsed) or waiting_drain(cfg, -elapsed, plan.duration_s)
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
