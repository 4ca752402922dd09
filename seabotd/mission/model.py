"""The mission file, version 1 (docs/mission.md).

```toml
version = 1
start = "now"                      # or an RFC 3339 UTC time, "2019-10-10T15:06:00Z"
[[waypoint]]
depth_m = 10.0
duration_s = 1200
limit_velocity_m_s = 0.04          # optional: the control default applies otherwise
```

After the last waypoint the float surfaces. Size limits (docs/mission.md): at most
`MAX_WAYPOINTS` waypoints and `MAX_LEGS` distinct legs, stops of at most
`MAX_WAYPOINT_DURATION_S`, a start in [`START_MIN`, `START_MAX`).
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError, field_validator

from seabotd.clock import parse_utc
from seabotd.config import MissionLimits, Section, format_validation_error, read_toml
from seabotd.errors import MissionError

MISSION_VERSION = 1

MAX_WAYPOINTS = 10_000
"""The most waypoints a mission may have: more than the battery allows (226 Wh at 2.5 W
last 90 h, 5400 stops of a minute); the check's per-waypoint work for 10 000 is ~10 ms."""

MAX_LEGS = 500
"""The most distinct legs (from depth, to depth, limit velocity) a mission may have.
`seabotd mission check` computes one interval enclosure per distinct leg (10-40 ms each
on a PC), so this, not the number of waypoints, bounds how long the check takes."""

MAX_WAYPOINT_DURATION_S = 30 * 86_400.0
"""The longest stop: 30 days, eight times what the reference battery lasts (90 h)."""

START_MIN = datetime(2000, 1, 1, tzinfo=UTC)
START_MAX = datetime(2100, 1, 1, tzinfo=UTC)
"""A fixed start must be in [START_MIN, START_MAX): year 1 or 9999 is a typo, and would
overflow date arithmetic (the simulator starts its clock a minute before) or make a run
wait for millennia."""


class Waypoint(Section):
    """One depth stop: reach `depth_m`, hold it until `duration_s` after the stop began."""

    depth_m: float = Field(ge=0, allow_inf_nan=False)
    duration_s: float = Field(gt=0, allow_inf_nan=False)
    limit_velocity_m_s: float | None = Field(None, gt=0, allow_inf_nan=False)

    @field_validator("depth_m")
    @classmethod
    def _no_negative_zero(cls, value: float) -> float:
        return value + 0.0  # -0.0 is 0.0: one leg, printed "0 m"

    @field_validator("duration_s")
    @classmethod
    def _duration(cls, value: float) -> float:
        if value > MAX_WAYPOINT_DURATION_S:
            raise ValueError(
                f"{value:.10g} s is longer than 30 days ({MAX_WAYPOINT_DURATION_S:.10g} s), "
                "the longest stop"
            )
        return value


class Mission(Section):
    version: Literal[1]
    start: Literal["now"] | datetime = "now"
    waypoint: tuple[Waypoint, ...]

    @field_validator("waypoint", mode="before")
    @classmethod
    def _size(cls, value: object) -> object:
        # Before the waypoints are validated: a huge mission is refused at once, and an
        # invalid waypoint is not also reported as a missing one.
        if isinstance(value, list | tuple) and not value:
            raise ValueError("at least one waypoint is required")
        if isinstance(value, list | tuple) and len(value) > MAX_WAYPOINTS:
            raise ValueError(
                f"{len(value)} waypoints, more than the limit of {MAX_WAYPOINTS} (docs/mission.md)"
            )
        return value

    @field_validator("waypoint")
    @classmethod
    def _not_too_many_legs(cls, value: tuple[Waypoint, ...]) -> tuple[Waypoint, ...]:
        legs = distinct_legs(value)
        if legs > MAX_LEGS:
            raise ValueError(
                f"{legs} distinct legs (from depth, to depth, limit velocity), more than "
                f"the limit of {MAX_LEGS} (docs/mission.md)"
            )
        return value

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

    @field_validator("start")
    @classmethod
    def _start_bounds(cls, value: Literal["now"] | datetime) -> Literal["now"] | datetime:
        if isinstance(value, datetime) and not START_MIN <= value < START_MAX:
            raise ValueError(
                f"{value.isoformat()} is not between 2000-01-01 and 2100-01-01 UTC "
                "(docs/mission.md)"
            )
        return value

    @property
    def duration_s(self) -> float:
        return sum(w.duration_s for w in self.waypoint)

    @property
    def legs(self) -> int:
        """The number of distinct legs: see `distinct_legs`."""
        return distinct_legs(self.waypoint)


def distinct_legs(waypoints: tuple[Waypoint, ...]) -> int:
    """Distinct (from depth, to depth, limit velocity) over the depth changes, from the
    surface; an unset limit velocity counts as a value of its own. An upper bound on the
    legs `seabotd mission check` computes an enclosure for."""
    legs = set()
    previous = 0.0
    for wp in waypoints:
        if wp.depth_m != previous:
            legs.add((previous, wp.depth_m, wp.limit_velocity_m_s))
        previous = wp.depth_m
    return len(legs)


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
