"""The mission file, versions 1 and 2 (docs/mission.md).

Version 1, a flat list of stops:

```toml
version = 1
start = "now"                      # or an RFC 3339 UTC time, "2019-10-10T15:06:00Z"
[[waypoint]]
depth_m = 10.0
duration_s = 1200
limit_velocity_m_s = 0.04          # optional: the control default applies otherwise
```

Version 2, one ordered list of steps, each a waypoint or a loop of steps (nestable):

```toml
version = 2
[[step]]                           # a loop: it has `repeat` (and `step`)
repeat = 8
depth_increment_m = 0.5            # optional: repetition k adds k * 0.5 m to every depth
[[step.step]]                      # the loop's steps, in order
depth_m = 10.0
duration_s = 1200
[[step]]                           # after the loop: a waypoint ending on a fixed schedule
depth_m = 0.0
since_start_s = 61_200             # instead of duration_s: seconds from the mission start
```

A version-2 waypoint may follow the water temperature within a depth window instead of
holding its depth (`seabotd.mission.temperature`; one of them, its `depth_m` inside the
window, where the float goes first; a loop's increment moves the window too):

```toml
isotherm = { temperature_c = 12.5, min_depth_m = 5.0, max_depth_m = 25.0 }
yoyo = { warm_c = 14.0, cold_c = 11.0, min_depth_m = 3.0, max_depth_m = 25.0 }
```

Whatever the version, `Mission.waypoint` is the flat, expanded tuple of `Waypoint`, each
with its `duration_s`: the daemon, the plan and `seabotd mission check` read only that.
`Waypoint.deepest_m` is the deepest it may command: what every depth limit uses.
`Mission.step` keeps a version-2 program as written (None for version 1), and
`mission_data` / `format_mission` give it back as a file.

After the last waypoint the float surfaces. Size limits (docs/mission.md): at most
`MAX_WAYPOINTS` waypoints and `MAX_LEGS` distinct legs once expanded, loops nested at most
`MAX_LOOP_DEPTH` deep, stops of at most `MAX_WAYPOINT_DURATION_S`, a start in
[`START_MIN`, `START_MAX`).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from pydantic import (
    AfterValidator,
    BeforeValidator,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

from seabotd.clock import parse_utc
from seabotd.config import MissionLimits, Section, format_validation_error, read_toml
from seabotd.errors import MissionError

MISSION_VERSION = 2
"""The newest mission file version this seabotd reads; it reads every older one too."""

MAX_WAYPOINTS = 10_000
"""The most waypoints a mission may have, once its loops are expanded: more than the
battery allows (226 Wh at 2.5 W last 90 h, 5400 stops of a minute); the check's
per-waypoint work for 10 000 (arrival predictions included) is about 50 ms."""

MAX_LEGS = 500
"""The most distinct legs (from depth, to depth, limit velocity) a mission may have.
`seabotd mission check` computes one interval enclosure per distinct leg (10-40 ms each
on a PC), so this, not the number of waypoints, bounds how long the check takes."""

MAX_WAYPOINT_DURATION_S = 30 * 86_400.0
"""The longest stop: 30 days, eight times what the reference battery lasts (90 h)."""

MAX_LOOP_DEPTH = 8
"""The deepest loops may nest (a loop in a loop is 2 deep). Refused before validation, so
a file of thousands of nested tables costs nothing."""

MAX_DEPTH_INCREMENT_M = 11_000.0
"""The largest |depth_increment_m|: the deepest ocean. It keeps every expanded depth
finite (at most MAX_WAYPOINTS repetitions of it); the configured depth limit refuses far
less anyway."""

DEPTH_RESOLUTION_DIGITS = 6
"""A depth that a loop changes is rounded to 10**-6 m (a micrometre), so that 0.3 m with
three increments of -0.1 m is 0 m, not -5.6e-17 m, and equal depths make one leg."""

MIN_WINDOW_M = 1.0
"""The thinnest depth window of a temperature mode (`isotherm`, `yoyo`): min_depth_m is
at least this above max_depth_m."""

TEMPERATURE_RANGE_C = (-5.0, 40.0)
"""The temperatures a temperature mode may name: what the water-temperature driver
accepts (`seabotd.drivers.tsys01.TEMPERATURE_RANGE_C`)."""

START_MIN = datetime(2000, 1, 1, tzinfo=UTC)
START_MAX = datetime(2100, 1, 1, tzinfo=UTC)
"""A fixed start must be in [START_MIN, START_MAX): year 1 or 9999 is a typo, and would
overflow date arithmetic (the simulator starts its clock a minute before) or make a run
wait for millennia."""

Loc = tuple[int | str, ...]

_LOOP_KEYS = frozenset({"repeat", "depth_increment_m", "step"})
"""A step with any of these keys is a loop; any other table is a waypoint."""

_VERSION_2_WAYPOINT_KEYS = (
    "since_start_s",
    "approach_velocity_m_s",
    "seafloor",
    "wait",
    "isotherm",
    "yoyo",
)
"""Waypoint keys that version 1 does not have."""

_WAYPOINT_TAG = "<waypoint>"
_LOOP_TAG = "<loop>"
"""Pydantic puts the union member's tag in an error's location; `_untagged` drops it, so
that a message names the key path as written (`step.0.repeat`)."""


def _bad(reason: str) -> PydanticCustomError:
    """A refusal whose message is `reason` as is (no "Value error, " in front)."""
    return PydanticCustomError("mission", "{reason}", {"reason": reason})


def _refusal(loc: Loc, reason: str, value: object = None) -> ValidationError:
    """A refusal at `loc`, relative to where it is raised: pydantic merges a
    ValidationError raised in a validator into the one it reports, prefixing the
    validator's own location."""
    detail: InitErrorDetails = {"type": _bad(reason), "loc": loc, "input": value}
    return ValidationError.from_exception_data("Mission", [detail])


def _untagged(exc: ValidationError) -> ValidationError:
    """`exc` without the union tags in its locations (types and messages kept)."""
    details: list[InitErrorDetails] = [
        {
            "type": PydanticCustomError(e["type"], "{reason}", {"reason": e["msg"]}),
            "loc": tuple(p for p in e["loc"] if p not in (_WAYPOINT_TAG, _LOOP_TAG)),
            "input": e["input"],
        }
        for e in exc.errors()
    ]
    return ValidationError.from_exception_data(exc.title, details)


def _dotted(loc: Loc) -> str:
    return ".".join(str(p) for p in loc)


# -- field types shared by the models ------------------------------------------------------


def _no_negative_zero(value: float) -> float:
    return value + 0.0  # -0.0 is 0.0: one leg, printed "0 m"


MIN_WAYPOINT_DURATION_S = 1e-3
"""The shortest waypoint: shorter, its end is its start in floating point (5e-324 s:
a run of no length, whose stop table divided by it)."""


def _not_too_long(value: float) -> float:
    if value < MIN_WAYPOINT_DURATION_S:
        raise ValueError(f"{value:.10g} s is shorter than 1 ms, the shortest waypoint")
    if value > MAX_WAYPOINT_DURATION_S:
        raise ValueError(
            f"{value:.10g} s is longer than 30 days ({MAX_WAYPOINT_DURATION_S:.10g} s), "
            "the longest stop"
        )
    return value


def _start_before(value: object) -> object:
    if isinstance(value, str) and value != "now":
        try:
            return parse_utc(value)
        except ValueError as exc:
            raise ValueError(f"start must be 'now' or an RFC 3339 UTC time ({exc})") from None
    if isinstance(value, datetime):
        if value.tzinfo is None:
            raise ValueError("start has no time zone (write it in UTC, ending in Z)")
        try:  # in UTC, as a string start is: the file written back reads the same
            return value.astimezone(UTC)
        except OverflowError:
            raise ValueError(f"start {value.isoformat()} is out of range in UTC") from None
    elif value != "now":
        raise ValueError("start must be 'now' or an RFC 3339 UTC time")
    return value


def _start_bounds(value: Literal["now"] | datetime) -> Literal["now"] | datetime:
    if isinstance(value, datetime) and not START_MIN <= value < START_MAX:
        raise ValueError(
            f"{value.isoformat()} is not between 2000-01-01 and 2100-01-01 UTC (docs/mission.md)"
        )
    return value


Depth = Annotated[float, Field(ge=0, allow_inf_nan=False), AfterValidator(_no_negative_zero)]
Duration = Annotated[float, Field(gt=0, allow_inf_nan=False), AfterValidator(_not_too_long)]
MIN_VELOCITY_M_S = 1e-4
"""The slowest limit velocity: 0.1 mm/s, 50 m in six days (1e-300 passed, and `mission
check` printed arrival times of 300 digits)."""


def _not_too_slow(value: float) -> float:
    if value < MIN_VELOCITY_M_S:
        raise ValueError(f"{value:.10g} m/s is slower than {MIN_VELOCITY_M_S:g} m/s, the slowest")
    return value


Velocity = Annotated[float, Field(gt=0, allow_inf_nan=False), AfterValidator(_not_too_slow)]
Start = Annotated[
    Literal["now"] | datetime, BeforeValidator(_start_before), AfterValidator(_start_bounds)
]


# -- the expanded waypoint and the version-2 steps -----------------------------------------


class Goto(Section):
    """A GNSS target for a surface waypoint: the thrusters drive the float there
    (docs/navigation.md) within `time_limit_s` (default: the waypoint's duration), it is
    reached within `radius_m`, and the float keeps station there for `hold_s`."""

    lat_deg: float = Field(ge=-90, le=90, allow_inf_nan=False)
    lon_deg: float = Field(ge=-180, le=180, allow_inf_nan=False)
    radius_m: float = Field(5.0, ge=1, le=10_000, allow_inf_nan=False)
    time_limit_s: float | None = Field(None, gt=0, le=MAX_WAYPOINT_DURATION_S)
    hold_s: float = Field(0.0, ge=0, le=MAX_WAYPOINT_DURATION_S)


class SurfaceWait(Section):
    """A surface waypoint that does not end at its `duration_s` until the float had a
    GNSS fix during it (for at most `gnss_fix_s` more), and, with `iridium`, while an
    Iridium session is under way (for at most `[iridium] session_budget_s` more). The
    wait is taken from the next waypoint, which still ends on schedule."""

    gnss_fix_s: float | None = Field(None, gt=0, le=MAX_WAYPOINT_DURATION_S, allow_inf_nan=False)
    iridium: bool = False

    @model_validator(mode="after")
    def _something(self) -> SurfaceWait:
        if self.gnss_fix_s is None and not self.iridium:
            raise _bad("wait needs gnss_fix_s or iridium = true")
        return self


Temperature = Annotated[
    float, Field(ge=TEMPERATURE_RANGE_C[0], le=TEMPERATURE_RANGE_C[1], allow_inf_nan=False)
]


def _window_rule(min_depth_m: float, max_depth_m: float) -> None:
    """A temperature mode's depth window is at least MIN_WINDOW_M thick."""
    # A micrometre of slack: a loop's increment rounds both ends to 1e-6 m.
    if max_depth_m - min_depth_m < MIN_WINDOW_M - 10.0**-DEPTH_RESOLUTION_DIGITS:
        raise _refusal(
            ("max_depth_m",),
            f"max_depth_m {max_depth_m:g} m must be at least {MIN_WINDOW_M:g} m below "
            f"min_depth_m {min_depth_m:g} m (docs/mission.md)",
            max_depth_m,
        )


class Isotherm(Section):
    """Keep the depth where the water is `temperature_c`, within the window
    [`min_depth_m`, `max_depth_m`] (docs/mission.md, `seabotd.mission.temperature`)."""

    temperature_c: Temperature
    min_depth_m: Depth
    max_depth_m: Depth

    @model_validator(mode="after")
    def _window(self) -> Isotherm:
        _window_rule(self.min_depth_m, self.max_depth_m)
        return self


class Yoyo(Section):
    """Profile up and down within the window [`min_depth_m`, `max_depth_m`]: down until
    the water is at or below `cold_c` (or the window's bottom), up until it is at or
    above `warm_c` (or the window's top), and again (docs/mission.md,
    `seabotd.mission.temperature`)."""

    warm_c: Temperature
    cold_c: Temperature
    min_depth_m: Depth
    max_depth_m: Depth

    @model_validator(mode="after")
    def _window(self) -> Yoyo:
        if not self.warm_c > self.cold_c:
            raise _refusal(
                ("warm_c",),
                f"warm_c {self.warm_c:g} °C must be above cold_c {self.cold_c:g} °C",
                self.warm_c,
            )
        _window_rule(self.min_depth_m, self.max_depth_m)
        return self


TemperatureMode = Isotherm | Yoyo


_Mode = TypeVar("_Mode", Isotherm, Yoyo)


def _shifted(mode: _Mode, offset_m: float) -> _Mode:
    """`mode` with its window moved down by `offset_m` (a loop's increments), each end
    rounded as a depth a loop changes is; an end may come out negative (the caller
    refuses it)."""
    return mode.model_copy(
        update={
            "min_depth_m": round(mode.min_depth_m + offset_m, DEPTH_RESOLUTION_DIGITS) + 0.0,
            "max_depth_m": round(mode.max_depth_m + offset_m, DEPTH_RESOLUTION_DIGITS) + 0.0,
        }
    )


def _temperature_mode_rules(
    depth_m: float,
    seafloor: bool,
    goto: Goto | None,
    isotherm: Isotherm | None,
    yoyo: Yoyo | None,
) -> None:
    """A waypoint's temperature mode: at most one, not with goto or seafloor, its
    depth_m (where the float goes first) inside the window."""
    if isotherm is not None and yoyo is not None:
        raise _refusal(("yoyo",), "give isotherm or yoyo, not both: a waypoint has one mode")
    mode = isotherm or yoyo
    if mode is None:
        return
    name = "isotherm" if isotherm is not None else "yoyo"
    if goto is not None:
        raise _refusal(
            ("goto",),
            f"goto (a GNSS target, at the surface) cannot be combined with {name} (a depth window)",
        )
    if seafloor:
        raise _refusal(
            ("seafloor",), f"seafloor = true cannot be combined with {name} (a depth window)"
        )
    if not mode.min_depth_m <= depth_m <= mode.max_depth_m:
        raise _refusal(
            ("depth_m",),
            f"depth_m {depth_m:g} m (where the float goes first) is outside the {name} window "
            f"{mode.min_depth_m:g}-{mode.max_depth_m:g} m",
            depth_m,
        )


class Waypoint(Section):
    """One depth stop: reach `depth_m`, hold it until `duration_s` after the stop began.

    With a temperature mode (`isotherm` or `yoyo`, version 2) the float goes to `depth_m`
    first, then the mode moves its depth set point within the mode's window
    (`seabotd.mission.temperature`); `deepest_m` is the deepest it may command.

    `approach_velocity_m_s` (version 2) caps the limit velocity within `[control]
    alpha_m` of the stop (`seabotd.mission.plan.approach`); `seafloor` allows landing
    (docs/mission.md)."""

    depth_m: Depth
    duration_s: Duration
    limit_velocity_m_s: Velocity | None = None
    approach_velocity_m_s: Velocity | None = None
    seafloor: bool = False
    goto: Goto | None = None
    """At a surface waypoint only: where the thrusters take the float."""
    isotherm: Isotherm | None = None
    yoyo: Yoyo | None = None
    wait: SurfaceWait | None = None
    """At a surface waypoint only (version 2): what it waits for beyond its duration."""

    @model_validator(mode="after")
    def _temperature_mode(self) -> Waypoint:
        _temperature_mode_rules(self.depth_m, self.seafloor, self.goto, self.isotherm, self.yoyo)
        return self

    def wait_limit_s(self, session_budget_s: float) -> float:
        """The longest its `wait` may keep this surface waypoint beyond its duration
        (`session_budget_s`: `[iridium] session_budget_s`)."""
        w = self.wait
        if w is None:
            return 0.0
        return max(w.gnss_fix_s or 0.0, session_budget_s if w.iridium else 0.0)

    @property
    def temperature_mode(self) -> TemperatureMode | None:
        """The waypoint's isotherm or yo-yo, None for a plain depth stop."""
        return self.isotherm if self.isotherm is not None else self.yoyo

    @property
    def deepest_m(self) -> float:
        """The deepest depth this waypoint may command: `depth_m`, or with a temperature
        mode the window's `max_depth_m`."""
        mode = self.temperature_mode
        return self.depth_m if mode is None else max(self.depth_m, mode.max_depth_m)


class WaypointStep(Section):
    """A waypoint as written in a version-2 file: its end given either as `duration_s`
    (after the stop began) or as `since_start_s` (after the mission start; not in a loop)."""

    depth_m: Depth
    duration_s: Duration | None = None
    since_start_s: float | None = Field(None, gt=0, allow_inf_nan=False)
    limit_velocity_m_s: Velocity | None = None
    approach_velocity_m_s: Velocity | None = None
    seafloor: bool = False
    goto: Goto | None = None
    isotherm: Isotherm | None = None
    yoyo: Yoyo | None = None
    wait: SurfaceWait | None = None

    @model_validator(mode="after")
    def _temperature_mode(self) -> WaypointStep:
        _temperature_mode_rules(self.depth_m, self.seafloor, self.goto, self.isotherm, self.yoyo)
        return self

    @model_validator(mode="after")
    def _one_end(self) -> WaypointStep:
        if self.duration_s is None and self.since_start_s is None:
            raise _bad("a waypoint needs duration_s or since_start_s")
        if self.duration_s is not None and self.since_start_s is not None:
            raise _bad("give duration_s or since_start_s, not both")
        return self


class Loop(Section):
    """`step` repeated `repeat` times; repetition k (from 0) adds k * `depth_increment_m`
    to the depth of every waypoint in it, nested loops included."""

    repeat: int = Field(ge=1)
    depth_increment_m: float = Field(
        0.0, ge=-MAX_DEPTH_INCREMENT_M, le=MAX_DEPTH_INCREMENT_M, allow_inf_nan=False
    )
    step: tuple[Step, ...]

    @model_validator(mode="before")
    @classmethod
    def _not_a_waypoint(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for key in WaypointStep.model_fields:
                if key in data:
                    raise _refusal(
                        (key,),
                        f"{key} belongs to a waypoint, and this step is a loop (it has "
                        f"{'/'.join(sorted(_LOOP_KEYS & data.keys()))}): write the loop's "
                        "waypoints as its own steps (docs/mission.md)",
                        data[key],
                    )
        return data

    @field_validator("step")
    @classmethod
    def _not_empty(cls, value: tuple[Step, ...]) -> tuple[Step, ...]:
        if not value:
            raise _bad("a loop needs at least one step")
        return value

    @model_validator(mode="after")
    def _repeatable(self) -> Loop:
        for i, s in enumerate(self.step):
            if isinstance(s, WaypointStep) and s.since_start_s is not None:
                raise _refusal(
                    ("step", i, "since_start_s"),
                    "since_start_s is not allowed in a loop (every repetition would end at "
                    "the same time): give duration_s (docs/mission.md)",
                    s.since_start_s,
                )
        inner = count_waypoints(self.step)
        total = self.repeat * inner
        if total > MAX_WAYPOINTS:
            raise _bad(
                f"repeat {self.repeat} of {inner} waypoint{'s' if inner != 1 else ''} makes "
                f"{total} waypoints, more than the limit of {MAX_WAYPOINTS} (docs/mission.md)"
            )
        return self


def _step_kind(value: Any) -> str | None:
    if isinstance(value, Loop) or (isinstance(value, dict) and _LOOP_KEYS & value.keys()):
        return _LOOP_TAG
    if isinstance(value, WaypointStep | dict):
        return _WAYPOINT_TAG
    return None


Step = Annotated[
    Annotated[WaypointStep, Tag(_WAYPOINT_TAG)] | Annotated[Loop, Tag(_LOOP_TAG)],
    Discriminator(
        _step_kind,
        custom_error_type="mission",
        custom_error_message=(
            "a step is a table: a waypoint (depth_m and duration_s or since_start_s) or a "
            "loop (repeat and step)"
        ),
    ),
]
"""A version-2 step: a waypoint, or a loop (a table with repeat, depth_increment_m or step)."""

Loop.model_rebuild()


def count_waypoints(steps: tuple[Step, ...]) -> int:
    """How many waypoints `steps` expand to, without expanding them: the sum over the
    steps of 1 for a waypoint and repeat * count_waypoints(step) for a loop."""
    return sum(s.repeat * count_waypoints(s.step) if isinstance(s, Loop) else 1 for s in steps)


def _check_shape(steps: object) -> None:
    """Before validation, on the steps as read: refuse loops nested deeper than
    MAX_LOOP_DEPTH and more than MAX_WAYPOINTS waypoints written, at once (no recursion:
    a file may nest thousands of tables)."""
    written = 0
    todo: list[tuple[object, Loc, int]] = [(steps, (), 0)]
    while todo:
        entries, loc, depth = todo.pop()
        if not isinstance(entries, list | tuple):
            continue  # validation says what is wrong with it
        for i in reversed(range(len(entries))):
            entry = entries[i]
            if _step_kind(entry) == _LOOP_TAG:
                if depth + 1 > MAX_LOOP_DEPTH:
                    raise _refusal(
                        (*loc, i),
                        f"a loop nested {depth + 1} deep, more than the limit of "
                        f"{MAX_LOOP_DEPTH} (docs/mission.md)",
                    )
                inner = entry.step if isinstance(entry, Loop) else entry.get("step")
                todo.append((inner, (*loc, i, "step"), depth + 1))
            else:
                written += 1
    if written > MAX_WAYPOINTS:
        raise _refusal(
            (),
            f"{written} waypoints written, more than the limit of {MAX_WAYPOINTS} "
            "(docs/mission.md)",
        )


# -- expansion -----------------------------------------------------------------------------

Repetition = tuple[Loc, int, float]
"""Where a waypoint comes from in a loop: the loop's location, the repetition (from 0)
and the loop's depth increment."""


def _walk(
    steps: tuple[Step, ...], loc: Loc, reps: tuple[Repetition, ...], offset: float
) -> Iterator[tuple[WaypointStep, Loc, tuple[Repetition, ...], float]]:
    """The waypoint steps in mission order, each with its location, its repetitions and
    the depth its loops add."""
    for i, s in enumerate(steps):
        here = (*loc, i)
        if isinstance(s, Loop):
            for k in range(s.repeat):
                yield from _walk(
                    s.step,
                    (*here, "step"),
                    (*reps, (here, k, s.depth_increment_m)),
                    offset + k * s.depth_increment_m,
                )
        else:
            yield s, here, reps, offset


def _repetitions(reps: tuple[Repetition, ...]) -> str:
    return ", ".join(f"repetition {k} of {_dotted(loop)}" for loop, k, _ in reps)


def expand_steps(steps: tuple[Step, ...]) -> tuple[Waypoint, ...]:
    """The flat waypoints of a version-2 program, each with its `duration_s`.

    Raises ValidationError located from `step`, before expanding anything if there would
    be more than MAX_WAYPOINTS; then for a negative depth (naming the loops and
    repetitions), a since_start_s not after the previous waypoint's end, a stop longer
    than 30 days, and more than MAX_LEGS distinct legs.
    """
    total = count_waypoints(steps)
    if total > MAX_WAYPOINTS:
        raise _refusal(
            ("step",),
            f"{total} waypoints once the loops are expanded, more than the limit of "
            f"{MAX_WAYPOINTS} (docs/mission.md)",
        )
    waypoints: list[Waypoint] = []
    made: dict[tuple[object, ...], Waypoint] = {}
    end = 0.0  # as MissionPlan adds up the durations
    for s, loc, reps, offset in _walk(steps, ("step",), (), 0.0):
        depth = s.depth_m
        isotherm, yoyo = s.isotherm, s.yoyo
        if offset != 0.0:
            added = " + ".join(f"{k} × {inc:g} m" for _, k, inc in reps if k and inc)
            depth = round(depth + offset, DEPTH_RESOLUTION_DIGITS) + 0.0
            if depth < 0:
                raise _refusal(
                    (*loc, "depth_m"),
                    f"{s.depth_m:g} m + {added} is {depth:g} m, above the surface, in "
                    f"{_repetitions(reps)} (repetitions count from 0; docs/mission.md)",
                    s.depth_m,
                )
            # A loop's increments move a temperature mode's window with its depth_m.
            isotherm = _shifted(isotherm, offset) if isotherm is not None else None
            yoyo = _shifted(yoyo, offset) if yoyo is not None else None
            window: TemperatureMode | None = isotherm if isotherm is not None else yoyo
            if window is not None and window.min_depth_m < 0:
                name = "isotherm" if isotherm is not None else "yoyo"
                written = s.isotherm if s.isotherm is not None else s.yoyo
                assert written is not None
                raise _refusal(
                    (*loc, name, "min_depth_m"),
                    f"{written.min_depth_m:g} m + {added} is {window.min_depth_m:g} m, above "
                    f"the surface, in {_repetitions(reps)} (repetitions count from 0; "
                    "docs/mission.md)",
                    written.min_depth_m,
                )
        n = len(waypoints)
        if s.since_start_s is not None:
            if s.since_start_s <= end:
                raise _refusal(
                    (*loc, "since_start_s"),
                    f"waypoint {n} would end {s.since_start_s:g} s after the start, not after "
                    f"the end of the one before ({end:g} s): since_start_s must increase",
                    s.since_start_s,
                )
            duration = s.since_start_s - end
            if duration > MAX_WAYPOINT_DURATION_S:
                raise _refusal(
                    (*loc, "since_start_s"),
                    f"waypoint {n} would last {duration:.10g} s, longer than 30 days "
                    f"({MAX_WAYPOINT_DURATION_S:.10g} s), the longest stop",
                    s.since_start_s,
                )
        else:
            assert s.duration_s is not None  # WaypointStep._one_end
            duration = s.duration_s
        end += duration
        key = (
            depth,
            duration,
            s.limit_velocity_m_s,
            s.approach_velocity_m_s,
            s.seafloor,
            s.goto,
            isotherm,
            yoyo,
            s.wait,
        )
        wp = made.get(key)
        if wp is None:
            wp = made[key] = Waypoint(
                depth_m=depth,
                duration_s=duration,
                limit_velocity_m_s=s.limit_velocity_m_s,
                approach_velocity_m_s=s.approach_velocity_m_s,
                seafloor=s.seafloor,
                goto=s.goto,
                isotherm=isotherm,
                yoyo=yoyo,
                wait=s.wait,
            )
        waypoints.append(wp)
    legs = distinct_legs(tuple(waypoints))
    if legs > MAX_LEGS:
        raise _refusal(
            ("step",),
            f"{legs} distinct legs (from depth, to depth, limit velocity) once the loops are "
            f"expanded, more than the limit of {MAX_LEGS} (docs/mission.md)",
        )
    return tuple(waypoints)


class _Program(Section):
    """A version-2 file as written; `Mission` validates one through this, then expands it."""

    version: Literal[2]
    start: Start = "now"
    step: tuple[Step, ...]

    @model_validator(mode="before")
    @classmethod
    def _no_waypoint_list(cls, data: Any) -> Any:
        if isinstance(data, dict) and "waypoint" in data:
            raise _refusal(
                ("waypoint",),
                "version 2 lists its waypoints and loops as [[step]], in order (docs/mission.md)",
            )
        return data

    @field_validator("step", mode="before")
    @classmethod
    def _shape(cls, value: object) -> object:
        _check_shape(value)
        return value

    @field_validator("step")
    @classmethod
    def _not_empty(cls, value: tuple[Step, ...]) -> tuple[Step, ...]:
        if not value:
            raise _bad("at least one step is required")
        return value


# -- the mission ---------------------------------------------------------------------------


class Mission(Section):
    """A mission: `waypoint` is what the float runs, flat, whatever the file's version;
    `step` is a version-2 program as written (None for version 1)."""

    version: Literal[1, 2]
    start: Start = "now"
    waypoint: tuple[Waypoint, ...]
    step: tuple[Step, ...] | None = None

    @model_validator(mode="before")
    @classmethod
    def _expand(cls, data: Any) -> Any:
        # A version-2 file: validate the program as written, then give the fields its
        # expansion. Errors are located in the file (`step.0.step.3.depth_m`).
        if not (isinstance(data, dict) and type(data.get("version")) is int):
            return data
        if data["version"] != 2:
            return data
        try:
            program = _Program.model_validate(data)
        except ValidationError as exc:
            raise _untagged(exc) from None
        return {
            "version": 2,
            "start": program.start,
            "waypoint": expand_steps(program.step),
            "step": program.step,
        }

    @field_validator("version", mode="before")
    @classmethod
    def _integer_version(cls, value: object) -> object:
        # A float or a string that looks like one is a typo, refused as the config's is.
        if type(value) is not int:
            raise ValueError(f"must be the integer 1 or 2, not {value!r}")
        return value

    @field_validator("waypoint", mode="before")
    @classmethod
    def _size(cls, value: object, info: ValidationInfo) -> object:
        # Before the waypoints are validated: a huge mission is refused at once, and an
        # invalid waypoint is not also reported as a missing one.
        if isinstance(value, list | tuple) and not value:
            raise ValueError("at least one waypoint is required")
        if isinstance(value, list | tuple) and len(value) > MAX_WAYPOINTS:
            raise ValueError(
                f"{len(value)} waypoints, more than the limit of {MAX_WAYPOINTS} (docs/mission.md)"
            )
        if info.data.get("version") == 1 and isinstance(value, list | tuple):
            _version_1_keys(value)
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

    @field_validator("step", mode="before")
    @classmethod
    def _version_2_only(cls, value: object, info: ValidationInfo) -> object:
        if value is not None and info.data.get("version") != 2:
            raise _bad("[[step]] (loops, since_start_s) needs version = 2 (docs/mission.md)")
        return value

    @field_validator("version", mode="before")
    @classmethod
    def _version(cls, value: object) -> object:
        if isinstance(value, bool):
            raise ValueError("version must be the integer 1 or 2")
        return value

    @property
    def duration_s(self) -> float:
        return sum(w.duration_s for w in self.waypoint)

    @property
    def legs(self) -> int:
        """The number of distinct legs: see `distinct_legs`."""
        return distinct_legs(self.waypoint)


def _version_1_keys(waypoints: list[object] | tuple[object, ...]) -> None:
    """Refuse the version-2 waypoint keys in a version-1 file: version 1 means what it
    always meant, and a file using them is refused by an older seabotd anyway."""
    for i, wp in enumerate(waypoints):
        values: dict[str, object]
        if isinstance(wp, Waypoint):
            values = {
                "approach_velocity_m_s": wp.approach_velocity_m_s,
                "seafloor": wp.seafloor,
                "isotherm": wp.isotherm,
                "yoyo": wp.yoyo,
                "wait": wp.wait,
            }
        elif isinstance(wp, dict):
            values = wp
        else:
            continue
        for key in _VERSION_2_WAYPOINT_KEYS:
            if key in values and values[key] is not None and values[key] is not False:
                raise _refusal(
                    (i, key),
                    f"{key} needs version = 2, where the waypoints are [[step]] (docs/mission.md)",
                    values[key],
                )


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


def waypoint_origin(mission: Mission, index: int) -> str:
    """Where expanded waypoint `index` is written: `waypoint.3` (version 1), or
    `step.0.step.2, repetition 5 of step.0` (version 2). IndexError if there is none."""
    if not 0 <= index < len(mission.waypoint):
        raise IndexError(f"no waypoint {index}")
    if mission.step is None:
        return f"waypoint.{index}"
    walk = _walk(mission.step, ("step",), (), 0.0)
    _, loc, reps, _ = next(itertools.islice(walk, index, None))
    where = _dotted(loc)
    return f"{where}, {_repetitions(reps)}" if reps else where


# -- reading and writing -------------------------------------------------------------------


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
        # A wrong version makes the rest read against the wrong format: say that alone.
        bad_version = any(e["loc"][:1] == ("version",) for e in exc.errors())
        only = ("version",) if bad_version else None
        raise MissionError(format_validation_error(source, exc, only)) from None


def load_mission(path: Path) -> Mission:
    """Read and validate a mission file; raises MissionError with a one-line message."""
    return parse_mission(read_toml(path, MissionError), str(path))


def _step_data(step: Step) -> dict[str, Any]:
    if isinstance(step, Loop):
        data: dict[str, Any] = {"repeat": step.repeat}
        if step.depth_increment_m != 0.0:
            data["depth_increment_m"] = step.depth_increment_m
        data["step"] = [_step_data(s) for s in step.step]
        return data
    return step.model_dump(exclude_defaults=True)


def mission_data(mission: Mission) -> dict[str, Any]:
    """The mission as a file's data, as written (loops kept, defaults left out):
    `parse_mission(mission_data(m)) == m`."""
    start = mission.start
    data: dict[str, Any] = {
        "version": mission.version,
        "start": start if start == "now" else start.isoformat().replace("+00:00", "Z"),
    }
    if mission.step is None:
        data["waypoint"] = [w.model_dump(exclude_defaults=True) for w in mission.waypoint]
    else:
        data["step"] = [_step_data(s) for s in mission.step]
    return data


def with_start(
    mission: Mission, start: datetime | Literal["now"], source: str = "mission"
) -> Mission:
    """`mission` starting at `start` instead, checked as a file saying so would be (a
    start out of bounds is a MissionError, as in a file)."""
    return parse_mission({**mission_data(mission), "start": start}, source)


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)  # finite: shortest round trip, valid TOML ("1e-05", "1200.0")
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, dict):  # an inline table: `goto = { lat_deg = 48.2, ... }`
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {value!r} in a mission file")


def _toml_tables(key: str, tables: list[dict[str, Any]], lines: list[str]) -> None:
    for table in tables:
        lines += ["", f"[[{key}]]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items() if not isinstance(v, list)]
        for k, v in table.items():
            if isinstance(v, list):
                _toml_tables(f"{key}.{k}", v, lines)


def format_mission(mission: Mission) -> str:
    """The mission as a TOML file, as written (loops kept): reading it back gives an
    equal Mission."""
    data = mission_data(mission)
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, list)]
    for k, v in data.items():
        if isinstance(v, list):
            _toml_tables(k, v, lines)
    return "\n".join(lines) + "\n"


def check_limits(mission: Mission, limits: MissionLimits, source: str = "mission") -> None:
    """Refuse waypoints beyond the configured depth or velocity limit. A waypoint is named
    by its index in `mission.waypoint` and, for a version-2 file, where it is written."""

    def name(i: int) -> str:
        return (
            f"waypoint {i}"
            if mission.step is None
            else f"waypoint {i} ({waypoint_origin(mission, i)})"
        )

    for i, wp in enumerate(mission.waypoint):
        if wp.deepest_m > limits.max_depth_m:
            mode = wp.temperature_mode
            what = (
                f"depth_m {wp.depth_m:g}"
                if mode is None or wp.depth_m > limits.max_depth_m
                else f"{'isotherm' if wp.isotherm is not None else 'yoyo'}.max_depth_m "
                f"{mode.max_depth_m:g}"
            )
            raise MissionError(
                f"{source}: {name(i)}: {what} is beyond the configured "
                f"limit of {limits.max_depth_m:g} m"
            )
        v = wp.limit_velocity_m_s
        if v is not None and v > limits.max_limit_velocity_m_s:
            raise MissionError(
                f"{source}: {name(i)}: limit_velocity_m_s {v:g} is beyond the configured "
                f"limit of {limits.max_limit_velocity_m_s:g} m/s"
            )
