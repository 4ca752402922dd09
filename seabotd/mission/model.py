"""The mission file, version 1 (docs/mission.md).

```toml
version = 1
start = "now"                      # or an RFC 3339 UTC time, "2019-10-10T15:06:00Z"
[[waypoint]]
depth_m = 10.0
duration_s = 1200
limit_velocity_m_s = 0.04          # optional: the control default applies otherwise
```

After the last waypoint the float surfaces.
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError, field_validator

from seabotd.clock import parse_utc
from seabotd.config import MissionLimits, Section, format_validation_error, read_toml
from seabotd.errors import MissionError

MISSION_VERSION = 1


class Waypoint(Section):
    """One depth stop: reach `depth_m`, hold it until `duration_s` after the stop began."""

    depth_m: float = Field(ge=0)
    duration_s: float = Field(gt=0)
    limit_velocity_m_s: float | None = Field(None, gt=0)


class Mission(Section):
    version: Literal[1]
    start: Literal["now"] | datetime = "now"
    waypoint: tuple[Waypoint, ...] = Field(min_length=1)

    @field_validator("version", mode="before")
    @classmethod
    def _version(cls, value: object) -> object:
        if isinstance(value, bool):
            raise ValueError("version must be the integer 1")
        return value

    @field_validator("start", mode="before")
    @classmethod
    def _start(cls, value: object) -> object:
        if isinstance(value, str) and value != "now":
            try:
                return parse_utc(value)
            except ValueError as exc:
                raise ValueError(f"start must be 'now' or an RFC 3339 UTC time ({exc})") from None
        if isinstance(value, datetime):
            if value.tzinfo is None:
                raise ValueError("start has no time zone (write it in UTC, ending in Z)")
        elif value != "now":
            raise ValueError("start must be 'now' or an RFC 3339 UTC time")
        return value

    @property
    def duration_s(self) -> float:
        return sum(w.duration_s for w in self.waypoint)


def parse_mission(data: dict[str, object], source: str = "mission") -> Mission:
    """Validate a mission's structure (not the float's envelope)."""
    version = data.get("version")
    if isinstance(version, int) and version > MISSION_VERSION:
        raise MissionError(
            f"{source}: version {version} is from a newer seabotd (this one reads "
            f"{MISSION_VERSION})"
        )
    try:
        return Mission.model_validate(data)
    except ValidationError as exc:
        raise MissionError(format_validation_error(source, exc)) from None


def load_mission(path: Path) -> Mission:
    """Read and validate a mission file; raises MissionError with a one-line message."""
    return parse_mission(read_toml(path, MissionError), str(path))


def check_limits(mission: Mission, limits: MissionLimits, source: str = "mission") -> None:
    """Refuse waypoints beyond the configured depth or velocity limit."""
    for i, wp in enumerate(mission.waypoint):
        if wp.depth_m > limits.max_depth_m:
            raise MissionError(
                f"{source}: waypoint {i}: depth_m {wp.depth_m:g} is beyond the configured "
                f"limit of {limits.max_depth_m:g} m"
            )
        v = wp.limit_velocity_m_s
        if v is not None and v > limits.max_limit_velocity_m_s:
            raise MissionError(
                f"{source}: waypoint {i}: limit_velocity_m_s {v:g} is beyond the configured "
                f"limit of {limits.max_limit_velocity_m_s:g} m/s"
            )
