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
    result = check_mission(mission, cfg)
    if not result.ok:
        raise MissionError(f"{source}: " + "; ".join(result.violations))
    return [f"{source}: {w}" for w in result.warnings]
