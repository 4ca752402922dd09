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
import types
import typing
from typing import Any, Protocol

import orjson

__all__ = ["Recordable", "encode", "field_names", "json_schema", "schema_bytes", "topic_name"]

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
