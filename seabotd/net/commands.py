"""Signed commands to a float (docs/zenoh.md): the envelope, its check, and the answer.

Pure: no I/O, no clock. A command travels as UTF-8 JSON ``{"body": B, "hmac": H}``
where ``B`` is a string holding the command's own JSON and ``H`` the hex HMAC-SHA256 of
B's UTF-8 bytes under the float's key. Signing the body's exact bytes (not a re-encoding
of it) lets a shore tool in any language produce it. The body:

    {"float_id": "seabot1", "counter": 1765980000123456, "command": "surface"}
    {"float_id": ..., "counter": ..., "command": "set", "key": "safety.min_pack_v",
     "value": 10.5}
    {"float_id": ..., "counter": ..., "command": "mission", "mission": "<TOML text>"}

`counter` must be greater than the last one the float accepted (a replay is refused);
``seabotd shore`` uses microseconds since 1970, which only grow. `float_id` must be the
receiving float's, so a command signed for one float cannot be replayed to another that
shares its key.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import json
import math
from datetime import UTC, datetime
from typing import Any, Final

from seabotd.immutable import immutable

COMMANDS: Final = ("ping", "surface", "abort", "clear-emergency", "set", "mission", "sleep")
"""What a float can be told: see docs/zenoh.md for what each does."""

MAX_COMMAND_BYTES = 256 * 1024
"""The largest envelope a float reads (a mission file is at most 1 MiB on disk, but one
that fits a float's limits is a few kilobytes)."""

MAX_COUNTER = 2**63 - 1


@immutable
class Settable:
    """A parameter an operator may change while the float runs, and its bounds."""

    name: str
    minimum: float
    maximum: float
    unit: str
    what: str


SETTABLE: Final[dict[str, Settable]] = {
    s.name: s
    for s in (
        Settable("safety.max_humidity_pct", 1.0, 100.0, "%", "leak alarm threshold"),
        Settable("safety.min_pack_v", 0.0, 60.0, "V", "lowest battery pack voltage"),
        Settable(
            "safety.max_internal_pressure_pa", 10_000.0, 200_000.0, "Pa", "hull pressure alarm"
        ),
        Settable("zenoh.rate_hz", 0.0, 100.0, "Hz", "telemetry rate of every topic (0: full rate)"),
    )
}
"""The whitelist of ``set``: anything else is refused."""


def limit_contradicted(
    key: str, value: float, hull_pa: float, humidity_pct: float, highest_pack_v: float
) -> str | None:
    """Why setting safety limit `key` to `value` now would raise its alarm at once on the
    float's own live readings (NaN: none), or None. Within its bounds, a hull pressure
    limit of 10 000 Pa over a hull at 70 000 latched a false leak, and the mission
    failed, 'leak'; a typo must not end a dive. Judged as the alarms are (strictly; the
    battery alarm when every pack, the highest too, is below its limit). Without a
    reading (the sensor down) nothing is refused."""
    now = {
        "safety.max_internal_pressure_pa": (hull_pa, "the hull reads {:.0f} Pa", True),
        "safety.max_humidity_pct": (humidity_pct, "the hull reads {:.1f} % humidity", True),
        "safety.min_pack_v": (highest_pack_v, "the highest pack reads {:.2f} V", False),
    }.get(key)
    if now is None or not math.isfinite(now[0]):
        return None
    reading, what, is_max = now
    if (is_max and reading > value) or (not is_max and reading < value):
        return f"{key} = {value:g}: {what.format(reading)} now: its alarm would go off at once"
    return None


@immutable
class Command:
    """A command whose signature, float id and counter were checked."""

    counter: int
    command: str
    key: str = ""
    value: float = math.nan
    mission: str = ""
    until: datetime | None = None
    """For `sleep`: the UTC wake-up time."""


class CommandRefused(Exception):
    """Why a command is not executed; `counter` is the body's when it could be read."""

    def __init__(self, reason: str, counter: int | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.counter = counter
        self.command: str | None = None
        """The command as read from a verified envelope (a known one), else None."""


def body_bytes(body: dict[str, Any]) -> bytes:
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode()


def sign(key: bytes, body: dict[str, Any]) -> bytes:
    """The envelope of `body` signed with `key`."""
    text = body_bytes(body).decode()
    mac = hmac.new(key, text.encode(), hashlib.sha256).hexdigest()
    return json.dumps({"body": text, "hmac": mac}, separators=(",", ":")).encode()


def make_body(float_id: str, counter: int, command: str, **fields: Any) -> dict[str, Any]:
    if command not in COMMANDS:
        raise ValueError(f"unknown command {command!r} (one of {', '.join(COMMANDS)})")
    return {"float_id": float_id, "counter": counter, "command": command, **fields}


def _field(body: dict[str, Any], name: str, kind: type, counter: int | None) -> Any:
    value = body.get(name)
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise CommandRefused(f"malformed: {name!r} must be a {kind.__name__}", counter)
    return value


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    data = dict(pairs)
    if len(data) != len(pairs):
        # Linear: an object of 30 000 keys, one repeated, is read in milliseconds (a
        # quadratic search held the loop for 12 s, before any signature was checked).
        seen: set[str] = set()
        for k, _ in pairs:
            if k in seen:
                raise ValueError(f"key {k!r} is repeated")
            seen.add(k)
    return data


def load_json(data: bytes | str) -> Any:
    """JSON that came over a link, read strictly: ValueError (with the reason) for what
    is not JSON or not UTF-8, for nesting too deep for the parser, and for an object
    with a repeated key (two readers may take different values from it: which one
    would the float obey?)."""
    if not isinstance(data, str):
        # Strictly UTF-8, without a byte order mark: `json.loads` of bytes guesses the
        # encoding, and took a signed command sent as UTF-16 (another reader, another
        # text).
        try:
            data = bytes(data).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"not UTF-8 ({exc.reason} at byte {exc.start})") from None
        if data.startswith("\ufeff"):
            raise ValueError("not UTF-8 JSON: it begins with a byte order mark")
    try:
        return json.loads(data, object_pairs_hook=_unique_keys)
    except RecursionError:
        raise ValueError("nested too deeply") from None


def verify(payload: bytes, key: bytes | None, float_id: str, last_counter: int) -> Command:
    """The command in `payload`, checked; raises CommandRefused with the reason.

    Checked in this order, so that nothing unauthenticated is interpreted: size,
    envelope, signature, then the body (float id, counter, command and its fields).
    Any input a check did not foresee is refused as malformed, never raised otherwise:
    the sender gets an answer, and nothing runs.
    """
    try:
        return _verify(payload, key, float_id, last_counter)
    except CommandRefused:
        raise
    except Exception as exc:
        raise CommandRefused(f"malformed: {type(exc).__name__}: {exc}"[:200]) from None


def _verify(payload: bytes, key: bytes | None, float_id: str, last_counter: int) -> Command:
    if key is None:
        raise CommandRefused("this float has no command key ([commands] key_file)")
    if len(payload) > MAX_COMMAND_BYTES:
        raise CommandRefused(f"malformed: over {MAX_COMMAND_BYTES} bytes")
    try:
        envelope = load_json(payload)
    except ValueError as exc:
        raise CommandRefused(f"malformed: not a JSON envelope ({exc})"[:200]) from None
    if not isinstance(envelope, dict) or set(envelope) != {"body", "hmac"}:
        raise CommandRefused('unsigned: expected {"body": ..., "hmac": ...}')
    text, mac = envelope["body"], envelope["hmac"]
    if not isinstance(text, str) or not isinstance(mac, str):
        raise CommandRefused("malformed: body and hmac must be strings")
    try:
        signed = text.encode()
    except UnicodeEncodeError:  # a lone surrogate (a JSON \ud800): no UTF-8 bytes to sign
        raise CommandRefused("malformed: the body is not valid Unicode text") from None
    expected = hmac.new(key, signed, hashlib.sha256).hexdigest()
    if not (mac.isascii() and hmac.compare_digest(expected, mac.lower())):
        raise CommandRefused("bad signature")
    try:
        body = load_json(text)
    except ValueError as exc:
        raise CommandRefused(f"malformed: the body is not JSON ({exc})"[:200]) from None
    if not isinstance(body, dict):
        raise CommandRefused("malformed: the body is not an object")
    named = body.get("command")
    try:
        return _verify_body(body, float_id, last_counter)
    except CommandRefused as refused:
        # Signed: a refusal names the command it refuses (when the float knows it).
        refused.command = named if isinstance(named, str) and named in COMMANDS else None
        raise


def _verify_body(body: dict[str, Any], float_id: str, last_counter: int) -> Command:
    raw_counter = body.get("counter")
    counter = raw_counter if type(raw_counter) is int else None
    if body.get("float_id") != float_id:
        raise CommandRefused(f"signed for float {body.get('float_id')!r}, not {float_id!r}")
    if counter is None or not 0 < counter <= MAX_COUNTER:
        raise CommandRefused("malformed: counter must be a positive integer")
    if counter <= last_counter:
        raise CommandRefused(
            f"replayed: counter {counter} is not above the last accepted ({last_counter})",
            counter,
        )
    command = body.get("command")
    if command not in COMMANDS:
        raise CommandRefused(f"unknown command {command!r}", counter)
    if command == "set":
        name = _field(body, "key", str, counter)
        raw = body.get("value")
        value = math.nan
        if isinstance(raw, int | float) and not isinstance(raw, bool):
            with contextlib.suppress(OverflowError):  # an integer of hundreds of digits
                value = float(raw)
        if not math.isfinite(value):
            raise CommandRefused("malformed: 'value' must be a finite number", counter)
        settable = SETTABLE.get(name)
        if settable is None:
            raise CommandRefused(
                f"{name!r} cannot be set (settable: {', '.join(SETTABLE)})", counter
            )
        if not settable.minimum <= value <= settable.maximum:
            raise CommandRefused(
                f"{name} = {value:g} outside {settable.minimum:g}..{settable.maximum:g} "
                f"{settable.unit}",
                counter,
            )
        return Command(counter, command, key=name, value=value)
    if command == "mission":
        return Command(counter, command, mission=_field(body, "mission", str, counter))
    if command == "sleep":
        return Command(
            counter, command, until=parse_utc(_field(body, "until", str, counter), counter)
        )
    return Command(counter, command)


def parse_utc(text: str, counter: int | None = None) -> datetime:
    """An ISO 8601 UTC time with its offset (`2026-12-18T06:00:00Z`); CommandRefused
    otherwise (a time without its zone would be read in some local time)."""
    try:
        when = datetime.fromisoformat(text)
    except ValueError:
        raise CommandRefused(
            f"malformed: 'until' {text[:40]!r} is not an ISO 8601 time", counter
        ) from None
    if when.tzinfo is None:
        raise CommandRefused(f"malformed: 'until' {text[:40]!r} has no UTC offset (add Z)", counter)
    try:
        return when.astimezone(UTC)
    except OverflowError:  # 9999-12-31T23:59:59-01:00 is in the year 10000
        raise CommandRefused(
            f"malformed: 'until' {text[:40]!r} is out of range in UTC", counter
        ) from None


def answer(
    float_id: str,
    command: str,
    accepted: bool,
    reason: str = "",
    counter: int | None = None,
    key: bytes | None = None,
    **detail: Any,
) -> bytes:
    """The float's answer to a command, as compact JSON (non-finite numbers as null),
    signed with `key` when given: a last field `hmac`, HMAC-SHA256 of the answer's bytes
    without it (`verify_answer`), so that no node without the key can answer for the
    float."""
    clean = {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in detail.items()
    }
    text = json.dumps(
        {
            "float_id": float_id,
            "command": command,
            "counter": counter,
            "accepted": accepted,
            "reason": reason,
            **clean,
        },
        separators=(",", ":"),
        allow_nan=False,
    ).encode()
    if key is None:
        return text
    mac = hmac.new(key, text, hashlib.sha256).hexdigest()
    return text[:-1] + f',"{ANSWER_MAC}":"{mac}"}}'.encode()


ANSWER_MAC = "hmac"


def verify_answer(raw: bytes, key: bytes) -> bool:
    """Whether `raw` is an answer signed with `key` (`answer(..., key=key)`)."""
    marker = f',"{ANSWER_MAC}":"'.encode()
    head, sep, tail = raw.rpartition(marker)
    if not sep or not tail.endswith(b'"}') or len(tail) != 64 + 2:
        return False
    expected = hmac.new(key, head + b"}", hashlib.sha256).hexdigest().encode()
    return hmac.compare_digest(expected, tail[:-2])
