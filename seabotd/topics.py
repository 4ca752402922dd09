"""The one codec of bus messages, shared by the MCAP recorder and the Zenoh publisher.

A bus message (a dataclass of `seabotd.messages` with a ``TOPIC``) is published under
``seabot/<float_id>/<TOPIC>`` (the MCAP channel and the Zenoh key expression), as
compact JSON of its fields (non-finite floats as ``null``), described by a JSON Schema
derived from the dataclass. Pure: no I/O.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import types
import typing
from collections.abc import Callable
from typing import Any, Protocol

import orjson

from seabotd.messages import GnssFix

__all__ = [
    "LOCATION_TOPIC",
    "LOG_TOPIC",
    "ChannelSpec",
    "LogLine",
    "Recordable",
    "channel_specs",
    "encode",
    "encode_location_fix",
    "encode_log",
    "field_names",
    "foxglove_level",
    "json_schema",
    "schema_bytes",
    "topic_name",
]

_JSON_TYPES: dict[type, str] = {bool: "boolean", int: "integer", float: "number", str: "string"}


class Recordable(Protocol):
    """What the recorder needs of a message: a bus message dataclass (seabotd.messages)."""

    @property
    def time_s(self) -> float: ...


def topic_name(float_id: str, message_type: type) -> str:
    """The channel / key expression of a message type: ``seabot/<float_id>/<TOPIC>``."""
    topic = getattr(message_type, "TOPIC", None)
    if not isinstance(topic, str):
        raise TypeError(f"{message_type.__name__} has no TOPIC: not a bus message")
    return f"seabot/{float_id}/{topic}"


@functools.cache
def field_names(message_type: type) -> tuple[str, ...]:
    if not dataclasses.is_dataclass(message_type):
        raise TypeError(f"{message_type.__name__} is not a message dataclass")
    return tuple(f.name for f in dataclasses.fields(message_type))


def _property_schema(owner: type, name: str, annotation: Any) -> dict[str, Any]:
    nullable = False
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        nullable = len(args) < len(typing.get_args(annotation))
        if len(args) != 1:
            raise TypeError(f"{owner.__name__}.{name}: union {annotation} has no JSON type")
        annotation = args[0]
    json_type = _JSON_TYPES.get(annotation)
    if json_type is None:
        raise TypeError(f"{owner.__name__}.{name}: type {annotation!r} has no JSON type")
    prop: dict[str, Any] = {"type": json_type}
    # A plain "type" (not ["number", "null"]) keeps the schema readable by Foxglove, whose
    # JSON Schema parser takes one type per field; null is documented instead.
    if json_type == "number":
        prop["description"] = "null when the value is not finite (NaN or infinite)"
    if nullable:
        prop["description"] = "null when unknown"
    return prop


@functools.cache
def _schema(message_type: type) -> dict[str, Any]:
    hints = typing.get_type_hints(message_type)
    properties: dict[str, Any] = {}
    for f in dataclasses.fields(message_type):
        prop = _property_schema(message_type, f.name, hints[f.name])
        if f.default is not dataclasses.MISSING:
            prop["default"] = f.default
        properties[f.name] = prop
    schema: dict[str, Any] = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "type": "object",
        "title": message_type.__name__,
        "properties": properties,
        # Every field is written, defaulted or not.
        "required": list(field_names(message_type)),
        "additionalProperties": False,
    }
    doc = message_type.__doc__
    if doc and not doc.startswith(f"{message_type.__name__}("):  # dataclass's generated doc
        schema["description"] = " ".join(doc.split())
    return schema


def json_schema(message_type: type) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a message dataclass; derived once, then cached.

    bool -> boolean, int -> integer, float -> number, str -> string; ``T | None`` is
    written as T with null allowed by convention. Every field is required. Raises
    TypeError for a field type that has no JSON counterpart.
    """
    return copy.deepcopy(_schema(message_type))


@functools.cache
def schema_bytes(message_type: type) -> bytes:
    return json.dumps(_schema(message_type), separators=(",", ":")).encode()


def encode(msg: object) -> bytes:
    """Compact JSON of a message's fields; NaN and infinities become null.

    orjson serialises dataclasses natively, about 4x faster than the standard library
    (the recorder encodes every bus message: ~30 per second on the float, ~30 000 per
    second in a simulation at 1000x real time), and maps non-finite floats to null.
    """
    if not dataclasses.is_dataclass(msg):
        raise TypeError(f"{type(msg).__name__} is not a message dataclass")
    return orjson.dumps(msg)


# -- Foxglove's well-known schemas ---------------------------------------------------------
#
# Besides its own channel, a message may be written on a channel with a schema Foxglove
# recognises (its Map panel plots foxglove.LocationFix, its Log panel lists foxglove.Log),
# JSON-encoded like every other channel. Sent on Zenoh, the same bytes.

LOCATION_TOPIC = "gnss/location"
"""``seabot/<float_id>/gnss/location``: the GNSS fixes as foxglove.LocationFix."""
LOG_TOPIC = "log"
"""``seabot/<float_id>/log``: the daemon's log lines as foxglove.Log."""
GNSS_UERE_M = 3.0
"""The user equivalent range error assumed for the receiver: horizontal sigma = HDOP
times this (a typical single-frequency receiver with a clear sky)."""

_TIME_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}

LOCATION_FIX_SCHEMA: dict[str, Any] = {
    "title": "foxglove.LocationFix",
    "description": "A navigation satellite fix for any Global Navigation Satellite System",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME_SCHEMA, "description": "Timestamp of the message"},
        "frame_id": {"type": "string", "description": "Frame for the sensor"},
        "latitude": {"type": "number", "description": "Latitude in degrees"},
        "longitude": {"type": "number", "description": "Longitude in degrees"},
        "altitude": {
            "type": "number",
            "description": "Altitude in meters (0: the float is at the sea surface)",
        },
        "position_covariance": {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 9,
            "maxItems": 9,
            "description": "Position covariance (m^2), East, North, Up, row-major",
        },
        "position_covariance_type": {
            "title": "foxglove.PositionCovarianceType",
            "description": "0 unknown, 1 approximated, 2 diagonal known, 3 known",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "APPROXIMATED", "const": 1},
                {"title": "DIAGONAL_KNOWN", "const": 2},
                {"title": "KNOWN", "const": 3},
            ],
        },
    },
    "required": [
        "timestamp",
        "frame_id",
        "latitude",
        "longitude",
        "altitude",
        "position_covariance",
        "position_covariance_type",
    ],
}

LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME_SCHEMA, "description": "Timestamp of log message"},
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level: 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5},
            ],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name (the logger)"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}


@dataclasses.dataclass(frozen=True, slots=True)
class LogLine:
    """One record of Python `logging`, as recorded on ``seabot/<float_id>/log``
    (foxglove.Log). `level` is Foxglove's (`foxglove_level`); `time_s` the loop clock
    when it was logged, like every bus message's."""

    TOPIC: typing.ClassVar[str] = LOG_TOPIC
    time_s: float
    level: int
    message: str
    name: str
    file: str
    line: int


def foxglove_level(levelno: int) -> int:
    """A `logging` level as foxglove.LogLevel: DEBUG 1, INFO 2, WARNING 3, ERROR 4,
    CRITICAL (FATAL) 5; a level in between as the one below it."""
    return min(5, max(1, levelno // 10))


def _timestamp(t_ns: int) -> dict[str, int]:
    sec, nsec = divmod(max(t_ns, 0), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def encode_log(line: LogLine, t_ns: int) -> bytes:
    """A log line as foxglove.Log JSON, stamped `t_ns` (ns of UTC)."""
    return orjson.dumps(
        {
            "timestamp": _timestamp(t_ns),
            "level": line.level,
            "message": line.message,
            "name": line.name,
            "file": line.file,
            "line": max(line.line, 0),
        }
    )


def encode_location_fix(fix: GnssFix, t_ns: int) -> bytes | None:
    """A `GnssFix` as foxglove.LocationFix JSON stamped `t_ns`, or None without a
    position (no fix: nothing to put on a map).

    The receiver gives no covariance: it is approximated (type 1) from the HDOP,
    sigma = HDOP x `GNSS_UERE_M` east and north, twice that up; unknown (type 0, zeros)
    without an HDOP. The altitude is 0: the float is at the surface when it has a fix.
    """
    lat, lon = fix.lat_deg, fix.lon_deg
    if fix.fix_quality <= 0 or not (math.isfinite(lat) and math.isfinite(lon)):
        return None
    hdop = fix.hdop
    if math.isfinite(hdop) and hdop > 0:
        var = (hdop * GNSS_UERE_M) ** 2
        covariance = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, 4.0 * var]
        kind = 1
    else:
        covariance, kind = [0.0] * 9, 0
    return orjson.dumps(
        {
            "timestamp": _timestamp(t_ns),
            "frame_id": "gnss",
            "latitude": lat,
            "longitude": lon,
            "altitude": 0.0,
            "position_covariance": covariance,
            "position_covariance_type": kind,
        }
    )


@dataclasses.dataclass(frozen=True, slots=True)
class ChannelSpec:
    """One channel a message type is written on: ``seabot/<float_id>/<topic>``, its
    schema (JSON Schema, by name and bytes) and its encoder ``(msg, log_time_ns) ->
    JSON`` (None: `encode`, the message's own fields; returning None: not this one)."""

    topic: str
    schema_name: str
    schema: bytes
    encoder: Callable[[Any, int], bytes | None] | None = None


@functools.cache
def channel_specs(message_type: type) -> tuple[ChannelSpec, ...]:
    """Every channel a message of `message_type` goes on, its own first.

    A bus message: its own (``TOPIC``, the schema of its dataclass, `encode`), then any
    Foxglove channel derived from it (a `GnssFix` also on `LOCATION_TOPIC` as
    foxglove.LocationFix). A `LogLine`: foxglove.Log on `LOG_TOPIC` only.
    """
    if message_type is LogLine:
        return (ChannelSpec(LOG_TOPIC, "foxglove.Log", _compact(LOG_SCHEMA), encode_log),)
    topic = getattr(message_type, "TOPIC", None)
    if not isinstance(topic, str):
        raise TypeError(f"{message_type.__name__} has no TOPIC: not a bus message")
    own = ChannelSpec(
        topic, f"{message_type.__module__}.{message_type.__qualname__}", schema_bytes(message_type)
    )
    if message_type is GnssFix:
        location = ChannelSpec(
            LOCATION_TOPIC,
            "foxglove.LocationFix",
            _compact(LOCATION_FIX_SCHEMA),
            encode_location_fix,
        )
        return (own, location)
    return (own,)


def _compact(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, separators=(",", ":")).encode()
