"""The signed command envelope: what is executed, and everything that is refused."""

from __future__ import annotations

import hashlib
import hmac
import json

import pytest

from seabotd.net.commands import (
    MAX_COMMAND_BYTES,
    SETTABLE,
    CommandRefused,
    answer,
    make_body,
    sign,
    verify,
)

KEY = bytes(range(32))
FID = "seabot-7"


def refused(payload: bytes, last: int = 0, key: bytes | None = KEY) -> str:
    with pytest.raises(CommandRefused) as info:
        verify(payload, key, FID, last)
    return info.value.reason


def test_a_signed_command_is_accepted_with_its_counter() -> None:
    cmd = verify(sign(KEY, make_body(FID, 42, "surface")), KEY, FID, 41)
    assert (cmd.command, cmd.counter) == ("surface", 42)


def test_the_signature_is_hmac_sha256_of_the_body_text() -> None:
    """What docs/zenoh.md tells a shore tool in another language to compute."""
    text = '{"float_id":"seabot-7","counter":7,"command":"ping"}'
    mac = hmac.new(KEY, text.encode(), hashlib.sha256).hexdigest()
    payload = json.dumps({"body": text, "hmac": mac}).encode()
    assert verify(payload, KEY, FID, 0).command == "ping"


def test_replayed_and_older_counters_are_refused() -> None:
    payload = sign(KEY, make_body(FID, 10, "abort"))
    assert refused(payload, last=10).startswith("replayed: counter 10")
    assert refused(payload, last=11).startswith("replayed")


def test_unsigned_wrongly_signed_and_malformed_are_refused() -> None:
    body = make_body(FID, 5, "surface")
    assert refused(b"surface").startswith("malformed: not a JSON envelope")
    assert refused(json.dumps(body).encode()).startswith("unsigned")
    assert refused(sign(b"x" * 32, body)) == "bad signature"
    assert refused(b"\xff\xfe").startswith("malformed: not a JSON envelope")
    assert refused(b"[]").startswith("unsigned")
    assert refused(b'{"body": 1, "hmac": 2}').startswith("malformed")
    assert refused(b"{" * 10 + b"}" * 10).startswith("malformed")
    assert refused(b" " * (MAX_COMMAND_BYTES + 1)).startswith("malformed: over")


def test_without_a_key_every_command_is_refused() -> None:
    assert "no command key" in refused(sign(KEY, make_body(FID, 1, "ping")), key=None)


def test_one_flipped_bit_anywhere_is_refused() -> None:
    payload = bytearray(sign(KEY, make_body(FID, 3, "abort")))
    for i in range(len(payload)):
        for bit in (0x01, 0x20):
            mangled = bytearray(payload)
            mangled[i] ^= bit
            try:
                cmd = verify(bytes(mangled), KEY, FID, 0)
            except CommandRefused:
                continue
            # A flip the JSON parser cannot see (the case of a hex digit) changes nothing.
            assert (cmd.command, cmd.counter) == ("abort", 3)


def test_a_command_for_another_float_is_refused() -> None:
    reason = refused(sign(KEY, make_body("seabot-8", 3, "surface")))
    assert reason == "signed for float 'seabot-8', not 'seabot-7'"


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        ({"counter": 0}, "malformed: counter"),
        ({"counter": -4}, "malformed: counter"),
        ({"counter": 1.5}, "malformed: counter"),
        ({"counter": True}, "malformed: counter"),
        ({"counter": 2**63}, "malformed: counter"),
        ({"command": "sink"}, "unknown command 'sink'"),
        ({"command": "set", "key": "piston.mode", "value": 1}, "'piston.mode' cannot be set"),
        ({"command": "set", "key": "safety.min_pack_v", "value": 99}, "outside 0..60 V"),
        ({"command": "set", "key": "safety.min_pack_v", "value": "10"}, "finite number"),
        ({"command": "set", "key": "safety.min_pack_v", "value": True}, "finite number"),
        ({"command": "set", "key": 3, "value": 1}, "'key' must be a str"),
        ({"command": "mission", "mission": 5}, "'mission' must be a str"),
        ({"command": "sleep"}, "'until' must be a str"),
        ({"command": "sleep", "until": "tomorrow"}, "is not an ISO 8601 time"),
        ({"command": "sleep", "until": "2026-12-18T06:00:00"}, "has no UTC offset"),
        ({"command": "sleep", "until": "9999-12-31T23:59:59-01:00"}, "out of range in UTC"),
        ({"command": "sleep", "until": "0001-01-01T00:00:00+01:00"}, "out of range in UTC"),
        ({"command": "set", "key": "safety.min_pack_v", "value": 10**400}, "finite number"),
        ({"command": "set", "key": "safety.min_pack_v", "value": {"x": [1]}}, "finite number"),
    ],
)
def test_bad_bodies_are_refused(fields: dict[str, object], reason: str) -> None:
    body = {"float_id": FID, "counter": 9, "command": "ping", **fields}
    assert reason in refused(sign(KEY, body))


def test_every_settable_parameter_within_its_bounds_is_accepted() -> None:
    for n, s in enumerate(SETTABLE.values(), start=1):
        for value in (s.minimum, s.maximum):
            cmd = verify(sign(KEY, make_body(FID, n, "set", key=s.name, value=value)), KEY, FID, 0)
            assert (cmd.key, cmd.value) == (s.name, value)


def test_the_answer_is_strict_json() -> None:
    data = json.loads(answer(FID, "ping", True, "", 4, time_s=float("nan"), phase="dive"))
    assert data == {
        "float_id": FID,
        "command": "ping",
        "counter": 4,
        "accepted": True,
        "reason": "",
        "time_s": None,
        "phase": "dive",
    }


def test_a_sleep_carries_its_wake_up_time_in_utc() -> None:
    body = make_body(FID, 5, "sleep", until="2026-12-18T07:00:00+01:00")
    cmd = verify(sign(KEY, body), KEY, FID, 4)
    assert cmd.command == "sleep"
    assert cmd.until is not None and cmd.until.isoformat() == "2026-12-18T06:00:00+00:00"


def test_what_breaks_a_parser_is_refused_never_raised() -> None:
    """Inputs that once escaped `verify` as TypeError, UnicodeEncodeError, RecursionError."""
    assert refused(b"[" * 100_000).startswith("malformed: not a JSON envelope (nested")
    assert refused(json.dumps({"body": "{}", "hmac": "\u00e9"}).encode()) == "bad signature"
    assert "not valid Unicode" in refused(b'{"body": "\\ud800", "hmac": "00"}')
    deep = "[" * 100_000
    mac = hmac.new(KEY, deep.encode(), hashlib.sha256).hexdigest()
    reason = refused(json.dumps({"body": deep, "hmac": mac}).encode())
    assert reason.startswith("malformed: the body is not JSON (nested")


def test_a_repeated_key_is_refused_in_the_envelope_and_the_body() -> None:
    """Two readers may take either value of a repeated key: the float takes neither."""
    text = '{"float_id":"seabot-7","counter":7,"command":"ping","command":"abort"}'
    mac = hmac.new(KEY, text.encode(), hashlib.sha256).hexdigest()
    reason = refused(json.dumps({"body": text, "hmac": mac}).encode())
    assert reason == "malformed: the body is not JSON (key 'command' is repeated)"
    good = sign(KEY, make_body(FID, 8, "ping")).decode()
    twice = good[:-1] + ',"hmac":"00"}'
    assert "key 'hmac' is repeated" in refused(twice.encode())


def test_a_check_that_breaks_unforeseen_is_a_refusal(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(*args: object) -> None:
        raise KeyError("surprise")

    monkeypatch.setattr("seabotd.net.commands._verify", broken)
    assert refused(sign(KEY, make_body(FID, 1, "ping"))) == "malformed: KeyError: 'surprise'"


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-32", "utf-8-sig"])
def test_a_signed_command_in_another_encoding_than_utf8_is_refused(encoding: str) -> None:
    """The payload is UTF-8 JSON: `json.loads` of bytes guessed the encoding, and a
    signed ping sent as UTF-16 or with a UTF-8 byte order mark was obeyed."""
    good = sign(KEY, make_body(FID, 9, "ping"))
    assert verify(good, KEY, FID, 8).command == "ping"
    reason = refused(good.decode().encode(encoding), last=8)
    assert reason.startswith("malformed: not a JSON envelope ("), reason
