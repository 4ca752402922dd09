"""Convert a SeaBot XML mission to a seabotd mission (docs/mission.md, "Importing SeaBot
XML missions").

Two dialects share the root `<mission>` with `<offset>` (start time, position offset) and
`<paths>` (the steps, in order, and `<loop number= depth_increment=>`):

- ``seabot1``: the first SeaBot's ROS 1 software (`seabot_mission`): `<waypoint>` steps
  with `duration` or `duration_since_start`, `depth`, `limit_velocity`,
  `approach_velocity`, `seafloor_landing`, and a Lambert-93 GNSS target `east`/`north`
  (`enable_thrusters`) for the surface legs;
- ``seabot2``: its ROS 2 successor (`seabot2_mission`): `<description>`, and steps
  `<waypoint_depth>` (or `<waypoint>`), `<seafloor_landing>`, `<temperature_keeping>`,
  `<temperature_profile>` and `<gnss_profile>`.

`convert` is pure (no I/O): text in, a validated `Mission` and the warnings out. A seabot2
`<temperature_profile>` becomes a waypoint with `yoyo` (version 2). What the TOML format
cannot express yet (positions, `<temperature_keeping>`, which gives no depth window,
thrusters, offsets) is named in one `ConversionWarning` each, with its line, and left
out; a position is given in WGS84 too (pyproj, EPSG:2154 -> EPSG:4326). Every refusal is
one `XmlImportError` of one line, ``FILE:LINE: reason``.

The SeaBot parsers' bugs are not carried over: `start_time_utc` is UTC (the ROS 1 parser
read it with mktime, as local time), east is read from `<east>` (it read it from
`<north>`), booleans are "true"/"false"/"1"/"0" in any case (the QGIS plugin's
`bool("False")` is True), and `approach_velocity` is read whenever it is given (the
parser read it only along with `limit_velocity`).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from functools import cache
from typing import Any, Literal, NoReturn
from xml.parsers import expat

from pydantic import ValidationError

from seabotd.errors import MissionError
from seabotd.mission.model import MAX_LOOP_DEPTH, Mission, format_mission, parse_mission

Dialect = Literal["seabot1", "seabot2"]
DIALECTS: tuple[Dialect, ...] = ("seabot1", "seabot2")
DIALECT_NAMES: dict[Dialect, str] = {
    "seabot1": "the first SeaBot's ROS 1 software",
    "seabot2": "the SeaBot 2 ROS 2 software",
}

MAX_XML_BYTES = 1024 * 1024
"""An XML mission larger than this (1 MiB) is refused unread."""

MAX_XML_DEPTH = 64
"""Elements nested deeper than this are refused while parsing (loops: MAX_LOOP_DEPTH)."""

# Where a TOML key path is written in the XML: ("step", 0, "step", 2) -> line.
Loc = tuple[str | int, ...]


class XmlImportError(MissionError):
    """An XML mission that cannot be converted: one line, ``FILE:LINE: reason``."""


@dataclass(frozen=True)
class ConversionWarning:
    """Something in the XML that the TOML mission does not have: named, not converted."""

    source: str
    line: int
    message: str

    def __str__(self) -> str:
        return f"{self.source}:{self.line}: {self.message}"


@dataclass(frozen=True)
class Conversion:
    """What `convert` gives: the mission, and everything it could not keep."""

    source: str
    dialect: Dialect
    mission: Mission
    warnings: tuple[ConversionWarning, ...]
    description: str | None = None
    utc_offset: timedelta = timedelta(0)
    """What was subtracted from `start_time_utc` (0: read as UTC)."""


# -- the XML tree, with line numbers -------------------------------------------------------


class _Element(ET.Element):
    """An ElementTree element that knows the line it starts on."""

    line: int = 0


_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f]")


def _one_line(text: str) -> str:
    """`text` with every control character but tab shown as an escape: a message stays one
    line, and a TOML comment stays valid."""
    return _CONTROL.sub(lambda m: repr(m.group())[1:-1], text)


def _shown(text: str | None, limit: int = 40) -> str:
    """A value as quoted in a message."""
    text = (text or "").strip()
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return '"' + _one_line(text) + '"'


def _refuse_dtd(text: str, source: str) -> None:
    """No DTD, no entity declarations: refused before parsing (no entity expansion)."""
    found = [m.start() for m in re.finditer(r"<!\s*(DOCTYPE|ENTITY)", text, flags=re.IGNORECASE)]
    if found:
        line = text.count("\n", 0, found[0]) + 1
        raise XmlImportError(
            f"{source}:{line}: a DTD (<!DOCTYPE> or <!ENTITY>) is not accepted in a mission"
        )


def _parse_xml(text: str, source: str) -> _Element:
    """The element tree of `text`; a malformed document is one XmlImportError with its
    line and column."""
    _refuse_dtd(text, source)
    parser = expat.ParserCreate()
    builder = ET.TreeBuilder(element_factory=_Element)
    depth = 0

    def start(tag: str, attrs: dict[str, str]) -> None:
        nonlocal depth
        depth += 1
        if depth > MAX_XML_DEPTH:
            raise XmlImportError(
                f"{source}:{parser.CurrentLineNumber}: elements nested more than "
                f"{MAX_XML_DEPTH} deep: not a SeaBot mission"
            )
        element = builder.start(tag, attrs)
        assert isinstance(element, _Element)
        element.line = parser.CurrentLineNumber

    def end(tag: str) -> None:
        nonlocal depth
        depth -= 1
        builder.end(tag)

    def refuse(*_: object) -> NoReturn:
        raise XmlImportError(
            f"{source}:{parser.CurrentLineNumber}: a DTD (<!DOCTYPE> or <!ENTITY>) is not "
            "accepted in a mission"
        )

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = builder.data
    parser.StartDoctypeDeclHandler = refuse
    parser.EntityDeclHandler = refuse
    try:
        parser.Parse(text, True)
    except expat.ExpatError as exc:
        raise XmlImportError(
            f"{source}:{exc.lineno}: malformed XML: {expat.ErrorString(exc.code)} "
            f"(column {exc.offset + 1})"
        ) from None
    root = builder.close()
    assert isinstance(root, _Element)
    return root


# -- Lambert-93 --------------------------------------------------------------------------


@cache
def _lambert93() -> tuple[Callable[[float, float], tuple[float, float]], tuple[float, ...]]:
    """EPSG:2154 -> EPSG:4326 (east, north -> lon, lat) and EPSG:2154's area of use
    (west, south, east, north in degrees). Lazy: pyproj loads its database."""
    from pyproj import CRS, Transformer

    transformer = Transformer.from_crs("EPSG:2154", "EPSG:4326", always_xy=True)
    area = CRS.from_epsg(2154).area_of_use
    bounds = area.bounds if area is not None else (-180.0, -90.0, 180.0, 90.0)

    def transform(east: float, north: float) -> tuple[float, float]:
        lon, lat = transformer.transform(east, north)
        return float(lon), float(lat)

    return transform, tuple(bounds)


def lambert93_to_wgs84(east: float, north: float) -> tuple[float, float]:
    """(latitude, longitude) in degrees, WGS84 (EPSG:4326), of a Lambert-93 (EPSG:2154)
    position in metres."""
    transform, _ = _lambert93()
    lon, lat = transform(east, north)
    return lat, lon


def _position(east: float, north: float) -> str:
    """`east=..., north=... (lat ..., lon ...)`, or why there is no lat/lon."""
    where = f"east={_metres(east)}, north={_metres(north)}"
    try:
        transform, (west, south, east_bound, north_bound) = _lambert93()
    except ImportError:  # pyproj has no wheel for 32-bit ARM: the float may lack it
        return f"{where} (Lambert-93; no lat/lon: pyproj is not installed)"
    lon, lat = transform(east, north)
    if not (math.isfinite(lat) and math.isfinite(lon)):
        return f"{where} (Lambert-93: no position on Earth)"
    if not (west <= lon <= east_bound and south <= lat <= north_bound):
        return (
            f"{where} (lat {lat:.6f}, lon {lon:.6f}: outside Lambert-93's area of use, "
            "France; a local or swapped position?)"
        )
    return f"{where} (lat {lat:.6f}, lon {lon:.6f})"


def _metres(value: float) -> str:
    return f"{value:.12g}"


# -- values -------------------------------------------------------------------------------

_NUMBER = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?")
_INTEGER = re.compile(r"[+-]?[0-9]{1,18}")
_TRUE = frozenset({"true", "1"})
_FALSE = frozenset({"false", "0"})


@dataclass
class _Pending:
    """A warning whose TOML location is known only once the version is chosen."""

    line: int
    message: str
    loc: Loc | None = None


class _Converter:
    def __init__(self, source: str, dialect: Dialect, utc_offset: timedelta) -> None:
        self.source = source
        self.dialect = dialect
        self.utc_offset = utc_offset
        self.pending: list[_Pending] = []
        self.lines: dict[Loc, int] = {}
        self.version_2 = False

    # messages

    def fail(self, line: int, message: str) -> NoReturn:
        raise XmlImportError(f"{self.source}:{line}: {_one_line(message)}")

    def warn(self, line: int, message: str, loc: Loc | None = None) -> None:
        self.pending.append(_Pending(line, _one_line(message), loc))

    # elements

    def children(
        self, parent: _Element, known: frozenset[str], loc: Loc | None = None
    ) -> dict[str, _Element]:
        """The known children of `parent`, by tag: the first of each (as the SeaBot
        software read them); an unknown one, a second one, and stray text are warned."""
        seen: dict[str, _Element] = {}
        if (parent.text or "").strip():
            self.warn(parent.line, f"text {_shown(parent.text)} in <{parent.tag}> ignored", loc)
        for child in parent:
            assert isinstance(child, _Element)
            if (child.tail or "").strip():
                self.warn(child.line, f"text {_shown(child.tail)} in <{parent.tag}> ignored", loc)
            if child.tag not in known:
                self.warn(child.line, self.unknown(child, parent), loc)
            elif child.tag in seen:
                first = seen[child.tag]
                self.warn(
                    child.line,
                    f"<{child.tag}> given twice in <{parent.tag}> (line {parent.line}): the "
                    f"first (line {first.line}, {_shown(first.text)}) is used, as the SeaBot "
                    f"software did; this one ({_shown(child.text)}) is ignored",
                    loc,
                )
            else:
                seen[child.tag] = child
        return seen

    def unknown(self, element: _Element, parent: _Element) -> str:
        return (
            f"<{element.tag}> in <{parent.tag}> is not read by {DIALECT_NAMES[self.dialect]} "
            f"({self.dialect}): ignored"
        )

    def attributes(self, element: _Element, known: frozenset[str] = frozenset()) -> None:
        for name, value in element.attrib.items():
            if name not in known:
                self.warn(
                    element.line,
                    f'attribute {name}="{_one_line(value)}" of <{element.tag}> is not read '
                    f"by {DIALECT_NAMES[self.dialect]}: ignored",
                )

    def text(self, element: _Element) -> str:
        """A value element's text; its attributes (`unit="min"`) are not read: warned."""
        if len(element):
            self.fail(element.line, f"<{element.tag}> has elements in it: a value was expected")
        self.attributes(element)
        return (element.text or "").strip()

    def number(self, element: _Element, unit: str, *, minimum: float | None = None) -> float:
        text = self.text(element)
        value = float(text) if _NUMBER.fullmatch(text) else math.nan
        if not math.isfinite(value):
            self.fail(element.line, f"<{element.tag}> {_shown(text)} is not a number ({unit})")
        if minimum is not None and value < minimum:
            what = "negative" if value < 0 else f"less than {minimum:g} {unit}"
            self.fail(element.line, f"<{element.tag}> {text} is {what}")
        return value + 0.0

    def positive(self, element: _Element, unit: str) -> float:
        value = self.number(element, unit, minimum=0.0)
        if value == 0:
            self.fail(element.line, f"<{element.tag}> must be more than 0 {unit}")
        return value

    def integer(self, element: _Element, text: str, what: str) -> int:
        if not _INTEGER.fullmatch(text.strip()):
            self.fail(
                element.line, f"{what} {_shown(text)} is not an integer (of 18 digits at most)"
            )
        return int(text)

    def boolean(self, element: _Element) -> bool:
        text = self.text(element)
        if text.lower() in _TRUE:
            return True
        if text.lower() in _FALSE:
            return False
        self.fail(
            element.line,
            f'<{element.tag}> {_shown(text)} is not a boolean ("true", "false", "1" or "0")',
        )

    # the mission

    def convert(self, root: _Element) -> tuple[dict[str, Any], str | None]:
        self.attributes(root)
        top = self.children(root, frozenset({"offset", "paths", "description"}))
        description = None
        if "description" in top:
            description = self.text(top["description"]) or None
        start: str | datetime = "now"
        if "offset" in top:
            start = self.offset(top["offset"])
        paths = top["paths"]
        self.attributes(paths)
        self.lines[("step",)] = self.lines[("waypoint",)] = paths.line
        steps = self.steps(paths, (), 0)
        start_text = start if isinstance(start, str) else start.isoformat().replace("+00:00", "Z")
        data: dict[str, Any]
        if self.version_2:
            data = {"version": 2, "start": start_text, "step": steps}
        else:
            data = {"version": 1, "start": start_text, "waypoint": steps}
        return data, description

    def offset(self, offset: _Element) -> str | datetime:
        self.attributes(offset)
        kids = self.children(offset, frozenset({"start_time_utc", "east", "north"}))
        east = self.number(kids["east"], "m") if "east" in kids else None
        north = self.number(kids["north"], "m") if "north" in kids else None
        if east is not None or north is not None:
            line = min(kids[k].line for k in ("east", "north") if k in kids)
            given = ", ".join(
                f"{k}={_metres(v)}" for k, v in (("east", east), ("north", north)) if v is not None
            )
            self.warn(
                line,
                f"<offset> {given} (a Lambert-93 offset of the positions, m) cannot be "
                "expressed yet: not converted",
            )
        if "start_time_utc" not in kids:
            return "now"
        return self.start_time(kids["start_time_utc"])

    def start_time(self, element: _Element) -> datetime:
        fields = ("year", "month", "day", "hour", "min")
        self.attributes(element)
        kids = self.children(element, frozenset(fields))
        missing = [f"<{f}>" for f in fields if f not in kids]
        if missing:
            self.fail(element.line, f"<start_time_utc> lacks {', '.join(missing)}")
        year, month, day, hour, minute = (
            self.integer(kids[f], self.text(kids[f]), f"<{f}>") for f in fields
        )
        self.lines[("start",)] = element.line
        try:
            naive = datetime(year, month, day, hour, minute)
        except (ValueError, OverflowError) as exc:
            self.fail(element.line, f"<start_time_utc> is not a date and time ({exc})")
        try:
            return (naive - self.utc_offset).replace(tzinfo=UTC)
        except OverflowError:
            self.fail(element.line, "<start_time_utc> minus the UTC offset is out of range")

    def steps(self, parent: _Element, loc: Loc, loops: int) -> list[dict[str, Any]]:
        """The TOML steps of the `<paths>` or `<loop>` element `parent`, in order."""
        out: list[dict[str, Any]] = []
        if (parent.text or "").strip():
            self.warn(parent.line, f"text {_shown(parent.text)} in <{parent.tag}> ignored")
        for child in parent:
            assert isinstance(child, _Element)
            if (child.tail or "").strip():
                self.warn(child.line, f"text {_shown(child.tail)} in <{parent.tag}> ignored")
            here: Loc = (*loc, "step", len(out))
            step: dict[str, Any] | None
            if child.tag == "waypoint" or (
                child.tag == "waypoint_depth" and self.dialect == "seabot2"
            ):
                step = self.waypoint(child, here, loops > 0)
            elif child.tag == "loop":
                step = self.loop(child, here, loops)
            elif child.tag == "temperature_profile" and self.dialect == "seabot2":
                step = self.temperature_profile(child, here, loops > 0)
            elif child.tag in _SEABOT2_UNMAPPED and self.dialect == "seabot2":
                self.unmapped_step(child, loops > 0)
                step = None
            else:
                self.warn(child.line, self.unknown(child, parent))
                step = None
            if step is not None:
                self.lines[here] = child.line
                if not loc:
                    self.lines[("waypoint", len(out))] = child.line
                out.append(step)
        return out

    def end(
        self, element: _Element, kids: dict[str, _Element], in_loop: bool, loc: Loc | None
    ) -> dict[str, float]:
        """`duration_s` or `since_start_s` of a step."""
        if "duration_since_start" in kids:
            since = kids["duration_since_start"]
            value = self.positive(since, "s")
            if "duration" in kids:
                self.number(kids["duration"], "s", minimum=0.0)
                self.warn(
                    kids["duration"].line,
                    f"<{element.tag}> has both <duration> and <duration_since_start>: "
                    "<duration_since_start> is used, as the SeaBot software did; <duration> "
                    "is ignored",
                    loc,
                )
            if in_loop:
                self.fail(
                    since.line,
                    "<duration_since_start> in a <loop>: every repetition would end at the "
                    "same time; give <duration> (docs/mission.md)",
                )
            return {"since_start_s": value}
        if "duration" in kids:
            return {"duration_s": self.positive(kids["duration"], "s")}
        self.fail(
            element.line, f"<{element.tag}> has neither <duration> nor <duration_since_start>"
        )

    def waypoint(self, element: _Element, loc: Loc, in_loop: bool) -> dict[str, Any]:
        self.attributes(element)
        known = _WAYPOINT_KEYS[self.dialect]
        kids = self.children(element, known | _SEABOT1_ONLY, loc)
        for tag in sorted(set(kids) - known, key=lambda t: kids[t].line):
            if tag not in ("east", "north"):
                self.warn(kids[tag].line, self.unknown(kids[tag], element), loc)
        step: dict[str, Any] = {}
        if "depth" in kids:
            step["depth_m"] = self.number(kids["depth"], "m", minimum=0.0)
        else:
            step["depth_m"] = 0.0
            self.warn(
                element.line,
                f"<{element.tag}> has no <depth>: depth_m = 0 (a surface stop), as the SeaBot "
                "software read it",
                loc,
            )
        step |= self.end(element, kids, in_loop, loc)
        if "limit_velocity" in kids:
            step["limit_velocity_m_s"] = self.positive(kids["limit_velocity"], "m/s")
        if "approach_velocity" in kids and "approach_velocity" in known:
            step["approach_velocity_m_s"] = self.positive(kids["approach_velocity"], "m/s")
        landing = kids.get("seafloor_landing") if "seafloor_landing" in known else None
        if landing is not None and self.boolean(landing):
            step["seafloor"] = True
        thrusters: bool | None = None
        if "enable_thrusters" in kids and "enable_thrusters" in known:
            thrusters = self.boolean(kids["enable_thrusters"])
        goto = self.goto(element, kids, step["depth_m"], thrusters)
        if goto is not None:
            step["goto"] = goto
        else:
            if thrusters:  # false is what a waypoint without `goto` does anyway
                self.warn(
                    kids["enable_thrusters"].line,
                    "<enable_thrusters> true (the surface thrusters) without a GNSS target "
                    "on a surface waypoint: not converted",
                    loc,
                )
            self.target(element, kids, loc, reader=self.dialect == "seabot1")
        if "since_start_s" in step or "approach_velocity_m_s" in step or "seafloor" in step:
            self.version_2 = True
        return step

    def goto(
        self,
        element: _Element,
        kids: dict[str, _Element],
        depth_m: float,
        thrusters: bool | None,
    ) -> dict[str, float] | None:
        """The first SeaBot's GNSS target of a surface waypoint (thrusters not switched
        off) as a `goto` (docs/navigation.md), in WGS84; None when it is not one (then
        `target` warns what is lost)."""
        if self.dialect != "seabot1" or thrusters is False or depth_m != 0.0:
            return None
        if "east" not in kids or "north" not in kids:
            return None
        east = self.number(kids["east"], "m")
        north = self.number(kids["north"], "m")
        try:
            transform, (west, south, east_bound, north_bound) = _lambert93()
        except ImportError:  # no pyproj on this machine (32-bit ARM): warned by `target`
            return None
        lon, lat = transform(east, north)
        inside = west <= lon <= east_bound and south <= lat <= north_bound
        if not (math.isfinite(lat) and math.isfinite(lon) and inside):
            return None  # `target` says why
        return {"lat_deg": round(lat, 7), "lon_deg": round(lon, 7)}

    def target(
        self, element: _Element, kids: dict[str, _Element], loc: Loc | None, *, reader: bool
    ) -> None:
        """Warn the GNSS target `<east>`/`<north>` (Lambert-93, m), with its lat/lon."""
        if "east" not in kids and "north" not in kids:
            return
        east = self.number(kids["east"], "m") if "east" in kids else None
        north = self.number(kids["north"], "m") if "north" in kids else None
        line = min(kids[k].line for k in ("east", "north") if k in kids)
        if east is None or north is None:
            given = "<east>" if east is not None else "<north>"
            lacking = "<north>" if east is not None else "<east>"
            self.warn(
                line,
                f"<{element.tag}> has {given} without {lacking}: no GNSS target (the SeaBot "
                "software ignored it too): not converted",
                loc,
            )
            return
        note = "" if reader else f" (not read by {DIALECT_NAMES[self.dialect]} either)"
        self.warn(
            line,
            f"<{element.tag}> GNSS target {_position(east, north)} cannot be expressed yet"
            f"{note}: not converted",
            loc,
        )

    def loop(self, element: _Element, loc: Loc, loops: int) -> dict[str, Any] | None:
        self.attributes(element, frozenset({"number", "depth_increment"}))
        if loops + 1 > MAX_LOOP_DEPTH:
            self.fail(
                element.line,
                f"<loop> nested {loops + 1} deep, more than the limit of {MAX_LOOP_DEPTH} "
                "(docs/mission.md)",
            )
        number = 1
        if "number" in element.attrib:
            number = self.integer(element, element.attrib["number"], "<loop> number")
            if number < 0:
                self.fail(element.line, f"<loop> number {number} is negative")
        increment = 0.0
        if "depth_increment" in element.attrib:
            text = element.attrib["depth_increment"].strip()
            increment = float(text) if _NUMBER.fullmatch(text) else math.nan
            if not math.isfinite(increment):
                self.fail(
                    element.line, f"<loop> depth_increment {_shown(text)} is not a number (m)"
                )
        steps = self.steps(element, loc, loops + 1)
        if number == 0:
            self.warn(element.line, "<loop> number 0 runs nothing: not converted")
            return None
        if not steps:
            self.warn(element.line, "<loop> has no step left to convert: not converted")
            return None
        self.version_2 = True
        loop: dict[str, Any] = {"repeat": number}
        if increment != 0.0:
            loop["depth_increment_m"] = increment + 0.0
        loop["step"] = steps
        return loop

    def temperature_profile(
        self, element: _Element, loc: Loc, in_loop: bool
    ) -> dict[str, Any] | None:
        """A seabot2 `<temperature_profile>` as a waypoint with `yoyo` (docs/mission.md):
        warm_c = `<temperature_high>`, cold_c = `<temperature_low>`, the window
        `<depth_min>`-`<depth_max>`, and depth_m = `<depth_min>` (the float goes to the
        window's top first, then down, as the seabot2 software went down first). Without
        all four it is left out and warned, as before (the seabot2 software filled in
        meaningless defaults: 20 degC and 0 m). `<max_delay>` (seabot2 also turned after
        that long on a leg) is warned: the yo-yo turns on temperature and depth only."""
        needed = ("temperature_high", "temperature_low", "depth_min", "depth_max")
        given = {child.tag for child in element}
        missing = [f"<{tag}>" for tag in needed if tag not in given]
        if missing:
            self.unmapped_step(
                element,
                in_loop,
                f"cannot be converted without {', '.join(missing)} (the yoyo window and "
                "temperatures)",
            )
            return None
        self.attributes(element)
        kids = self.children(element, _SEABOT2_UNMAPPED["temperature_profile"] | _TIMING, loc)
        top = self.number(kids["depth_min"], "m", minimum=0.0)
        step: dict[str, Any] = {"depth_m": top}
        step |= self.end(element, kids, in_loop, loc)
        if "limit_velocity" in kids:
            step["limit_velocity_m_s"] = self.positive(kids["limit_velocity"], "m/s")
        step["yoyo"] = {
            "warm_c": self.number(kids["temperature_high"], "degC"),
            "cold_c": self.number(kids["temperature_low"], "degC"),
            "min_depth_m": top,
            "max_depth_m": self.number(kids["depth_max"], "m", minimum=0.0),
        }
        if "max_delay" in kids:
            delay = self.positive(kids["max_delay"], "s")
            self.warn(
                kids["max_delay"].line,
                f"<max_delay> {delay:g} s (the seabot2 software also turned after that long "
                "on a leg) cannot be expressed yet: not converted; the yoyo turns on "
                "temperature or at the window's ends only",
                loc,
            )
        self.version_2 = True
        return step

    def unmapped_step(
        self, element: _Element, in_loop: bool, reason: str = "cannot be expressed yet"
    ) -> None:
        """A seabot2 step the TOML format has no place for: warned, with what it asked
        and `reason`."""
        self.attributes(element)
        params = _SEABOT2_UNMAPPED[element.tag]
        kids = self.children(element, params | _TIMING)
        if element.tag == "seafloor_landing":
            self.warn(
                element.line,
                "<seafloor_landing> step cannot be expressed yet: not converted (the seabot2 "
                "software skipped it too: it took no time)",
            )
            return
        end = self.end(element, kids, in_loop, None)
        asked = [
            f"{tag} {_shown(kids[tag].text)}"
            for tag in sorted(kids, key=lambda t: kids[t].line)
            if tag in params - {"east", "north"} or tag == "limit_velocity"
        ]
        if "east" in kids and "north" in kids:
            east = self.number(kids["east"], "m")
            north = self.number(kids["north"], "m")
            asked.append(f"GNSS target {_position(east, north)}")
        else:
            self.target(element, kids, None, reader=True)  # the lone <east> or <north>
        if "duration_s" in end:
            shift = f"the steps after it begin {end['duration_s']:g} s earlier"
        else:
            shift = (
                f"it ended {end['since_start_s']:g} s after the start: the steps after it "
                "begin earlier"
            )
        what = f" ({', '.join(asked)})" if asked else ""
        if element.tag == "temperature_keeping" and reason == "cannot be expressed yet":
            reason = (
                "cannot be converted: it gives no depth window (an isotherm needs "
                "min_depth_m, max_depth_m and a first depth_m)"
            )
        self.warn(element.line, f"<{element.tag}> step{what} {reason}: not converted; {shift}")

    # results

    def warnings(self, version: int) -> tuple[ConversionWarning, ...]:
        out = []
        for p in sorted(self.pending, key=lambda p: p.line):
            message = p.message
            if p.loc is not None:
                message = f"{_toml_path(p.loc, version)}: {message}"
            out.append(ConversionWarning(self.source, p.line, message))
        return tuple(out)

    def line_of(self, loc: tuple[str | int, ...]) -> int | None:
        for n in range(len(loc), 0, -1):
            if loc[:n] in self.lines:
                return self.lines[loc[:n]]
        return None


_TIMING = frozenset({"duration", "duration_since_start", "limit_velocity"})
_SEABOT1_ONLY = frozenset(
    {"approach_velocity", "seafloor_landing", "enable_thrusters", "east", "north"}
)
_WAYPOINT_KEYS: dict[Dialect, frozenset[str]] = {
    "seabot1": _TIMING | {"depth"} | _SEABOT1_ONLY,
    "seabot2": _TIMING | {"depth"},
}
_SEABOT2_UNMAPPED: dict[str, frozenset[str]] = {
    "seafloor_landing": frozenset(),
    "temperature_keeping": frozenset({"temperature"}),
    "temperature_profile": frozenset(
        {"temperature_high", "temperature_low", "depth_min", "depth_max", "max_delay"}
    ),
    "gnss_profile": frozenset({"east", "north"}),
}
_SEABOT2_STEPS = frozenset({"waypoint_depth", *_SEABOT2_UNMAPPED})


def _toml_path(loc: Loc, version: int) -> str:
    """("step", 0, "step", 2) as written in the TOML file: `step.0.step.2` (version 2) or
    `waypoint.0` (version 1)."""
    if version == 1 and len(loc) == 2:
        return f"waypoint.{loc[1]}"
    return ".".join(str(p) for p in loc)


def detect_dialect(root: ET.Element) -> Dialect:
    """seabot2 if the file has a `<description>` or a step only seabot2 knows (the
    successor reads seabot1's `<waypoint>` too), else seabot1."""
    if root.find("description") is not None:
        return "seabot2"
    todo = [p for p in root.findall("paths")[:1]]
    while todo:
        parent = todo.pop()
        for child in parent:
            if child.tag in _SEABOT2_STEPS:
                return "seabot2"
            if child.tag == "loop":
                todo.append(child)
    return "seabot1"


def _check_shape(root: _Element, source: str) -> None:
    """A SeaBot mission is `<mission>` with `<paths>` of steps, or it is no dialect known."""
    if root.tag != "mission":
        raise XmlImportError(
            f"{source}:{root.line}: unknown dialect: the root element is <{root.tag}>, not "
            "<mission> (neither SeaBot dialect)"
        )
    paths = root.find("paths")
    if paths is None:
        raise XmlImportError(
            f"{source}:{root.line}: unknown dialect: <mission> has no <paths> (neither "
            "SeaBot dialect)"
        )
    steps = {"waypoint", "loop"} | _SEABOT2_STEPS
    if len(paths) and not any(child.tag in steps for child in paths.iter()):
        assert isinstance(paths, _Element)
        raise XmlImportError(
            f"{source}:{paths.line}: unknown dialect: <paths> has no <waypoint>, <loop> or "
            "seabot2 step (neither SeaBot dialect)"
        )


def convert(
    xml_text: str,
    source: str,
    *,
    dialect: Dialect | None = None,
    utc_offset: timedelta = timedelta(0),
) -> Conversion:
    """Convert a SeaBot XML mission (`dialect`, or the one detected) to a validated
    version-1 or version-2 `Mission` (version 2 when it has loops or version-2 keys).

    `start_time_utc` is read as UTC; give `utc_offset` (e.g. +2 h) for a file written in
    a local time at that offset from UTC: it is subtracted. No start time gives "now".

    Raises XmlImportError (one line, ``source:LINE: reason``) for a file larger than
    1 MiB, malformed XML, a DTD, an unknown dialect, a bad value, or a mission that the
    TOML model refuses (its message, located in the XML where it can be).
    """
    if len(xml_text) > MAX_XML_BYTES:
        raise XmlImportError(f"{source}: larger than {MAX_XML_BYTES // 1024} KiB: refused")
    if dialect is not None and dialect not in DIALECTS:
        raise XmlImportError(f"{source}: unknown dialect {dialect!r} (seabot1 or seabot2)")
    root = _parse_xml(xml_text, source)
    _check_shape(root, source)
    chosen = dialect or detect_dialect(root)
    converter = _Converter(source, chosen, utc_offset)
    data, description = converter.convert(root)
    try:
        mission = parse_mission(data, source)
    except MissionError as exc:
        raise XmlImportError(_located(str(exc), source, data, converter)) from None
    return Conversion(
        source=source,
        dialect=chosen,
        mission=mission,
        warnings=converter.warnings(mission.version),
        description=description,
        utc_offset=utc_offset,
    )


def _located(message: str, source: str, data: dict[str, Any], converter: _Converter) -> str:
    """parse_mission's message with the XML line of its first problem after the source."""
    try:
        Mission.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        line = converter.line_of(tuple(errors[0]["loc"])) if errors else None
        if line is not None and message.startswith(f"{source}: "):
            return f"{source}:{line}: {message[len(source) + 2 :]}"
    return message


def format_conversion(conversion: Conversion) -> str:
    """The TOML mission file: a comment header (source, dialect, description, start time
    convention, every warning), then `format_mission`."""
    c = conversion
    lines = [
        f"# Converted by `seabotd mission import` from {_one_line(c.source)}",
        f"# ({c.dialect}: SeaBot XML of {DIALECT_NAMES[c.dialect]}).",
    ]
    if c.description:
        lines += [f"# description: {_one_line(part)}" for part in c.description.splitlines()]
    if c.mission.start != "now":
        if c.utc_offset:
            lines.append(f"# start_time_utc read at UTC{_offset_text(c.utc_offset)}, here in UTC.")
        else:
            lines.append("# start_time_utc read as UTC.")
    lines += [f"# warning: line {w.line}: {w.message}" for w in c.warnings]
    return "\n".join(lines) + "\n\n" + format_mission(c.mission)


def _offset_text(offset: timedelta) -> str:
    minutes = round(offset.total_seconds() / 60)
    sign = "+" if minutes >= 0 else "-"
    return f"{sign}{abs(minutes) // 60:02d}:{abs(minutes) % 60:02d}"


def parse_utc_offset(text: str) -> timedelta:
    """``+02:00``, ``-0130``, ``Z`` or ``0`` as a timedelta; ValueError otherwise."""
    text = text.strip()
    if text in ("Z", "z", "0"):
        return timedelta(0)
    m = re.fullmatch(r"([+-])(\d{2}):?(\d{2})", text)
    if m is None:
        raise ValueError(f"{text!r} is not a UTC offset (+HH:MM or -HH:MM)")
    hours, minutes = int(m.group(2)), int(m.group(3))
    if hours > 14 or minutes > 59 or (hours == 14 and minutes):
        raise ValueError(f"{text!r} is not a UTC offset (from -14:00 to +14:00)")
    value = timedelta(hours=hours, minutes=minutes)
    return value if m.group(1) == "+" else -value
