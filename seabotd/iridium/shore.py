"""`seabotd iridium`: the shore's tools for the float's Iridium SBD link (docs/iridium.md).

    seabotd iridium encode-mission MISSION.toml --key-file K --counter N [--out F.sbd]
                                   [--config FILE]
    seabotd iridium encode-command surface|abort|clear-emergency --key-file K --counter N
                                   [--out F.sbd]
    seabotd iridium encode-command start UTC|now | sleep UTC | set KEY=VALUE... (same options)
    seabotd iridium decode HEX | FILE.sbd | --webhook FILE.json | --email FILE.eml
                           [--json] [--track FILE.geojson]

The encoders print the MT message as hex on stdout (what the RockBLOCK web and HTTP MT
interfaces take) and write it raw to `--out`. `decode` reads an MO telemetry message.
Exit status: 0 done, 2 bad input (one `seabotd: error: ...` line on stderr, never a
traceback).
"""

from __future__ import annotations

import argparse
import email
import email.policy
import json
import math
import os
import re
import sys
from datetime import UTC, datetime
from email.message import Message
from pathlib import Path
from typing import Any, Literal, NoReturn

from seabotd.clock import parse_utc
from seabotd.config import load_config
from seabotd.errors import SeabotError
from seabotd.files import read_capped, write_atomic
from seabotd.iridium.codec import (
    COUNTER_MAX,
    MO_MAX_BYTES,
    MT_MAX_BYTES,
    PARAMETER_BY_NAME,
    Abort,
    ClearEmergency,
    Command,
    IridiumError,
    NewMission,
    NewStart,
    SetParameters,
    SleepUntil,
    Surface,
    Telemetry,
    decode_telemetry,
    encode_mt,
)
from seabotd.keys import load_key
from seabotd.mission.accept import accept_mission
from seabotd.mission.model import load_mission

EXIT_OK, EXIT_USAGE = 0, 2

KEY_FILE_MAX_BYTES = 4096
"""A key file larger than this is refused unread (a key is at most 128 hex digits)."""
INPUT_MAX_BYTES = 1024 * 1024
"""A webhook, e-mail or track file larger than this (1 MiB) is refused."""
TRACK_MAX_BYTES = 64 * 1024 * 1024
"""A track file larger than this (64 MiB, about 100 000 fixes) is refused."""


class _Usage(Exception):
    """A command-line error argparse found: one line, exit 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise _Usage(f"{self.prog.removeprefix('seabotd ')}: {message}")


# -- files -----------------------------------------------------------------------------------


def _read(path: Path, limit: int, what: str) -> bytes:
    """At most `limit` bytes of `path`; IridiumError (one line) when it cannot be read or
    is larger."""
    return read_capped(path, limit, what, IridiumError)


def _write_atomically(path: Path, data: bytes) -> None:
    """Replace `path` by `data` at once (`files.write_atomic`)."""
    try:
        write_atomic(path, data)
    except OSError as exc:
        raise IridiumError(f"{path}: cannot write: {exc.strerror or exc}") from None


# -- argument types --------------------------------------------------------------------------


def _counter(text: str) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 1 <= value <= COUNTER_MAX:
        raise argparse.ArgumentTypeError(
            f"{value} is not in 1..{COUNTER_MAX} (a uint32 above the last counter the float "
            "accepted)"
        )
    return value


def _utc(text: str) -> datetime:
    try:
        return parse_utc(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an RFC 3339 UTC time such as 2024-06-01T08:00:00Z"
        ) from None


def _start(text: str) -> datetime | Literal["now"]:
    return "now" if text == "now" else _utc(text)


def _assignment(text: str) -> tuple[str, float]:
    name, equals, value = text.partition("=")
    if not equals or not name:
        raise argparse.ArgumentTypeError(f"{text!r} is not KEY=VALUE")
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: {value!r} is not a number") from None
    return name.strip(), number


# -- the parser ------------------------------------------------------------------------------


def _mt_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--key-file", type=Path, required=True, metavar="K", help="the float's key (hex text)"
    )
    parser.add_argument(
        "--counter",
        type=_counter,
        required=True,
        metavar="N",
        help=f"the message's counter, 1..{COUNTER_MAX}, above every one sent before",
    )
    parser.add_argument("--out", type=Path, metavar="F.sbd", help="also write the raw message")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="seabotd iridium",
        description="The shore side of the Iridium SBD link: encode MT messages for the "
        "float, decode its MO telemetry (docs/iridium.md).",
    )
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")

    mission = actions.add_parser(
        "encode-mission",
        help="an MT message carrying a new mission",
        description="Check a mission as the float will, then encode it as an MT message.",
    )
    mission.add_argument("mission", type=Path, metavar="MISSION.toml", help="mission file")
    mission.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="the float's configuration to check the mission against (default: the "
        "built-in reference float)",
    )
    _mt_options(mission)

    command = actions.add_parser(
        "encode-command",
        help="an MT message carrying a command",
        description="Encode a command for the float as an MT message.",
    )
    commands = command.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, what in (
        ("surface", "surface now and hold there (the mission is kept)"),
        ("abort", "end the mission and surface"),
        ("clear-emergency", "clear a latched emergency"),
    ):
        _mt_options(commands.add_parser(name, help=what, description=what))
    start = commands.add_parser("start", help="keep the mission, with a new start")
    start.add_argument("time", type=_start, metavar="UTC|now", help="the new start")
    _mt_options(start)
    sleep = commands.add_parser("sleep", help="sleep at the surface until a time")
    sleep.add_argument("time", type=_utc, metavar="UTC", help="when to wake up")
    _mt_options(sleep)
    assign = commands.add_parser(
        "set",
        help="set whitelisted parameters",
        description="Set parameters; they are: "
        + ", ".join(
            f"{p.name} ({p.low:g}..{p.high:g} {p.unit})" for p in PARAMETER_BY_NAME.values()
        ),
    )
    assign.add_argument("assignments", type=_assignment, nargs="+", metavar="KEY=VALUE")
    _mt_options(assign)

    decode = actions.add_parser(
        "decode",
        help="decode an MO telemetry message",
        description="Decode an MO telemetry message: hex, a raw .sbd file, a RockBLOCK "
        "webhook's JSON or an Iridium SBD e-mail.",
    )
    decode.add_argument("message", nargs="?", metavar="HEX|FILE.sbd", help="the message")
    decode.add_argument("--webhook", type=Path, metavar="FILE.json", help="a RockBLOCK webhook")
    decode.add_argument("--email", type=Path, metavar="FILE.eml", help="an Iridium SBD e-mail")
    decode.add_argument("--json", action="store_true", help="print a JSON object")
    decode.add_argument(
        "--track", type=Path, metavar="FILE.geojson", help="append the fix to a GeoJSON track"
    )
    return p


# -- encoding --------------------------------------------------------------------------------


def _command(args: argparse.Namespace) -> Command:
    name = args.command
    if name == "surface":
        return Surface()
    if name == "abort":
        return Abort()
    if name == "clear-emergency":
        return ClearEmergency()
    if name == "start":
        return NewStart(args.time)
    if name == "sleep":
        return SleepUntil(args.time)
    return SetParameters(tuple(args.assignments))


def _encode(args: argparse.Namespace) -> int:
    if args.action == "encode-mission":
        mission = load_mission(args.mission)
        cfg = load_config(args.config)
        try:
            warnings = accept_mission(mission, cfg, str(args.mission))
        except ArithmeticError as exc:  # the envelope's rules overflow at extreme values
            raise IridiumError(
                f"{args.mission}: the mission check cannot be computed ({exc})"
            ) from None
        for warning in warnings:
            print(f"seabotd: warning: {warning}", file=sys.stderr)
        command: Command = NewMission(mission)
        what = f"new mission {args.mission}"
    else:
        command = _command(args)
        what = args.command
    key = load_key(args.key_file)
    try:
        message = encode_mt(command, key, args.counter)
    except IridiumError as exc:
        if isinstance(command, NewMission):
            raise IridiumError(f"{args.mission}: {exc}") from None
        raise
    if args.out is not None:
        _write_atomically(args.out, message)
    print(message.hex())
    print(
        f"seabotd iridium: MT {what}, counter {args.counter}: {len(message)} of "
        f"{MT_MAX_BYTES} bytes",
        file=sys.stderr,
    )
    return EXIT_OK


# -- decoding: the inputs --------------------------------------------------------------------

_HEX_DIGITS = frozenset("0123456789abcdefABCDEF")


def _from_hex(text: str, what: str) -> bytes:
    digits = text.strip()
    if digits[:2] in ("0x", "0X"):
        digits = digits[2:]
    if not digits:
        raise IridiumError(f"{what}: empty (hex digits expected)")
    bad = next((c for c in digits if c not in _HEX_DIGITS), None)
    if bad is not None:
        raise IridiumError(f"{what}: {bad!r} is not a hex digit")
    if len(digits) % 2:
        raise IridiumError(f"{what}: an odd number of hex digits ({len(digits)})")
    return bytes.fromhex(digits)


def _message_argument(text: str) -> bytes:
    """HEX, or the path of a raw .sbd file (an existing file, or a name with a slash or
    ending in .sbd)."""
    path = Path(text)
    try:
        exists = path.is_file()
    except OSError:  # a long hex string is too long a name
        exists = False
    if exists or text.lower().endswith(".sbd") or "/" in text or os.sep in text:
        data = _read(path, MO_MAX_BYTES, "an SBD message (at most 340 bytes)")
        if not data:
            raise IridiumError(f"{path}: empty")
        return data
    return _from_hex(text, "the message")


_ROCKBLOCK_TIME = re.compile(r"^(\d\d)-(\d\d)-(\d\d) (\d\d):(\d\d):(\d\d)$")


def _number(value: object, where: str) -> float:
    if isinstance(value, bool):
        raise IridiumError(f"{where}: {value!r} is not a number")
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise IridiumError(f"{where}: {value!r} is not a number") from None
    if not math.isfinite(number):
        raise IridiumError(f"{where}: {value!r} is not a number")
    return number


def _rockblock_time(text: str) -> str:
    """RockBLOCK's `YY-MM-DD HH:MM:SS` (UTC) as RFC 3339; another text is kept as it is."""
    match = _ROCKBLOCK_TIME.match(text.strip())
    if match is None:
        return text
    y, mo, d, h, mi, s = (int(g) for g in match.groups())
    try:
        return datetime(2000 + y, mo, d, h, mi, s, tzinfo=UTC).isoformat().replace("+00:00", "Z")
    except ValueError:
        return text


def _refuse_constant(name: str) -> NoReturn:
    raise ValueError(f"{name} is not JSON")


def _webhook(path: Path) -> tuple[bytes, dict[str, Any]]:
    """The payload and metadata of a RockBLOCK webhook's JSON body."""
    raw = _read(path, INPUT_MAX_BYTES, "a webhook's JSON")
    try:
        body = json.loads(raw.decode("utf-8"), parse_constant=_refuse_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise IridiumError(f"{path}: not a JSON object ({exc})") from None
    if not isinstance(body, dict):
        raise IridiumError(f"{path}: not a JSON object")
    data = body.get("data")
    if not isinstance(data, str):
        raise IridiumError(f"{path}: no `data` (the message in hex)")
    meta: dict[str, Any] = {}
    if body.get("imei") is not None:
        meta["imei"] = str(body["imei"])
    if body.get("momsn") is not None:
        meta["momsn"] = int(_number(body["momsn"], f"{path}: momsn"))
    if body.get("transmit_time") is not None:
        meta["transmit_time"] = _rockblock_time(str(body["transmit_time"]))
    for key in ("iridium_latitude", "iridium_longitude", "iridium_cep"):
        if body.get(key) is not None:
            meta[key] = _number(body[key], f"{path}: {key}")
    return _from_hex(data, f"{path}: data"), meta


_SESSION_TIME = re.compile(r"Time of Session \(UTC\):\s*(.+)")
_LOCATION = re.compile(r"Unit Location:\s*Lat\s*=\s*(-?[\d.]+)\s*Long\s*=\s*(-?[\d.]+)")
_CEP = re.compile(r"CEPradius\s*=\s*([\d.]+)")
_MOMSN = re.compile(r"MOMSN:\s*(\d+)")
_IMEI = re.compile(r"\b(\d{15})\b")
_ATTACHMENT = re.compile(r"^(\d{15})_(\d+)\.sbd$", re.IGNORECASE)


def _email_text(message: Message) -> str:
    """The subject and every text/plain part (the body Iridium writes)."""
    texts = [str(message.get("Subject", ""))]
    for part in message.walk():
        if part.get_content_type() == "text/plain" and part.get_filename() is None:
            payload = part.get_payload(decode=True)
            if isinstance(payload, bytes):
                charset = part.get_content_charset() or "ascii"
                texts.append(payload.decode(charset, errors="replace"))
    return "\n".join(texts)


def _email(path: Path) -> tuple[bytes, dict[str, Any]]:
    """The payload and metadata of an Iridium SBD e-mail: the `.sbd` attachment, the IMEI
    and MOMSN from the subject, body or attachment name, the session time and the
    Iridium position from the body."""
    raw = _read(path, INPUT_MAX_BYTES, "an e-mail")
    message = email.message_from_bytes(raw, policy=email.policy.compat32)
    attachments = [
        part for part in message.walk() if (part.get_filename() or "").lower().endswith(".sbd")
    ]
    if not attachments:
        raise IridiumError(f"{path}: no .sbd attachment (an e-mail without MO data?)")
    if len(attachments) > 1:
        raise IridiumError(f"{path}: {len(attachments)} .sbd attachments, one expected")
    attachment = attachments[0]
    payload = attachment.get_payload(decode=True)
    if not isinstance(payload, bytes) or not payload:
        raise IridiumError(f"{path}: the .sbd attachment is empty")
    text = _email_text(message)
    meta: dict[str, Any] = {}
    name = _ATTACHMENT.match(attachment.get_filename() or "")
    imei = _IMEI.search(str(message.get("Subject", "")))
    if imei is not None:
        meta["imei"] = imei.group(1)
    elif name is not None:
        meta["imei"] = name.group(1)
    momsn = _MOMSN.search(text)
    if momsn is not None:
        meta["momsn"] = int(momsn.group(1))
    elif name is not None:
        meta["momsn"] = int(name.group(2))
    session = _SESSION_TIME.search(text)
    if session is not None:
        meta["transmit_time"] = _session_time(session.group(1).strip())
    location = _LOCATION.search(text)
    if location is not None:
        meta["iridium_latitude"] = float(location.group(1))
        meta["iridium_longitude"] = float(location.group(2))
    cep = _CEP.search(text)
    if cep is not None:
        meta["iridium_cep"] = float(cep.group(1))
    return payload, meta


def _session_time(text: str) -> str:
    """Iridium's `Thu Oct 10 15:06:00 2019` (UTC) as RFC 3339; another text as it is."""
    try:
        when = datetime.strptime(text, "%a %b %d %H:%M:%S %Y").replace(tzinfo=UTC)
    except ValueError:
        return text
    return when.isoformat().replace("+00:00", "Z")


# -- decoding: the outputs -------------------------------------------------------------------


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _name(code: Any) -> str:
    return str(code.name).lower()


def telemetry_json(t: Telemetry) -> dict[str, Any]:
    """`t` as strict JSON data: unknown values (NaN, no time, no waypoint) are null,
    enumerations their lower-case names."""
    return {
        "time": None if t.time is None else t.time.isoformat().replace("+00:00", "Z"),
        "lat_deg": _finite(t.lat_deg),
        "lon_deg": _finite(t.lon_deg),
        "fix_quality": t.fix_quality,
        "phase": _name(t.phase),
        "waypoint": None if t.waypoint < 0 else t.waypoint,
        "safety": _name(t.safety),
        "emergency_cause": _name(t.emergency_cause),
        "pack_v": [_finite(v) for v in t.pack_v],
        "internal_pressure_pa": _finite(t.internal_pressure_pa),
        "internal_temperature_c": _finite(t.internal_temperature_c),
        "humidity_pct": _finite(t.humidity_pct),
        "depth_m": _finite(t.depth_m),
        "max_depth_m": _finite(t.max_depth_m),
        "stops_done": t.stops_done,
        "last_mt_counter": t.last_mt_counter,
        "last_mt_refusal": _name(t.last_mt_refusal),
    }


def _figure(value: float, spec: str, unit: str = "") -> str:
    return "unknown" if math.isnan(value) else f"{value:{spec}}{unit}"


def format_telemetry(t: Telemetry, size: int, meta: dict[str, Any]) -> str:
    """The readable report of a decoded message."""
    lines = [f"MO telemetry, {size} bytes"]
    if meta:
        parts = [f"{k} {v}" for k, v in meta.items()]
        lines.append("iridium:   " + ", ".join(parts))
    lines.append(
        "time:      " + ("unknown" if t.time is None else t.time.isoformat().replace("+00:00", "Z"))
    )
    if math.isnan(t.lat_deg):
        lines.append(f"position:  no fix (fix quality {t.fix_quality})")
    else:
        lines.append(f"position:  {t.lat_deg:.7f}, {t.lon_deg:.7f} (fix quality {t.fix_quality})")
    waypoint = "no waypoint" if t.waypoint < 0 else f"waypoint {t.waypoint}"
    lines.append(f"phase:     {_name(t.phase)}, {waypoint}, {t.stops_done} stops done")
    safety = _name(t.safety).replace("_", " ")
    if t.emergency_cause:
        safety += f" ({_name(t.emergency_cause).replace('_', ' ')})"
    lines.append(f"safety:    {safety}")
    lines.append(
        f"depth:     {_figure(t.depth_m, '.2f', ' m')}, deepest since the last message "
        f"{_figure(t.max_depth_m, '.2f', ' m')}"
    )
    lines.append("batteries: " + " ".join(_figure(v, ".3f", " V") for v in t.pack_v))
    lines.append(
        f"hull:      {_figure(t.internal_pressure_pa, '.0f', ' Pa')}, "
        f"{_figure(t.internal_temperature_c, '.2f', ' °C')}, "
        f"humidity {_figure(t.humidity_pct, '.2f', ' %')}"
    )
    refusal = _name(t.last_mt_refusal).replace("_", " ")
    lines.append(f"MT:        last accepted counter {t.last_mt_counter}, last refusal {refusal}")
    return "\n".join(lines)


def _track_position(t: Telemetry, meta: dict[str, Any]) -> tuple[float, float, str] | None:
    """(lon, lat, source): the GNSS fix, else the Iridium network's estimate, else None."""
    if not math.isnan(t.lat_deg):
        return t.lon_deg, t.lat_deg, "gnss"
    lat, lon = meta.get("iridium_latitude"), meta.get("iridium_longitude")
    if isinstance(lat, float) and isinstance(lon, float):
        return lon, lat, "iridium"
    return None


def append_track(path: Path, t: Telemetry, meta: dict[str, Any]) -> bool:
    """Append the message's position to the GeoJSON FeatureCollection `path` (created when
    missing, replaced atomically); False, the file untouched, when it has no position."""
    position = _track_position(t, meta)
    if position is None:
        return False
    collection: dict[str, Any] = {"type": "FeatureCollection", "features": []}
    if path.exists():
        raw = _read(path, TRACK_MAX_BYTES, "a GeoJSON track")
        try:
            collection = json.loads(raw.decode("utf-8"), parse_constant=_refuse_constant)
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise IridiumError(f"{path}: not a GeoJSON FeatureCollection ({exc})") from None
        if not (
            isinstance(collection, dict)
            and collection.get("type") == "FeatureCollection"
            and isinstance(collection.get("features"), list)
        ):
            raise IridiumError(f"{path}: not a GeoJSON FeatureCollection")
    lon, lat, source = position
    properties = {**telemetry_json(t), "position_source": source}
    if meta:
        properties["iridium"] = meta
    collection["features"].append(
        {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [lon, lat]},
            "properties": properties,
        }
    )
    text = json.dumps(collection, indent=1, allow_nan=False, ensure_ascii=False) + "\n"
    _write_atomically(path, text.encode("utf-8"))
    return True


def _decode(args: argparse.Namespace) -> int:
    given = [x for x in (args.message, args.webhook, args.email) if x is not None]
    if len(given) != 1:
        raise _Usage("iridium decode: give one of HEX, FILE.sbd, --webhook or --email")
    meta: dict[str, Any] = {}
    if args.webhook is not None:
        payload, meta = _webhook(args.webhook)
    elif args.email is not None:
        payload, meta = _email(args.email)
    else:
        payload = _message_argument(args.message)
    t = decode_telemetry(payload)
    if args.track is not None and not append_track(args.track, t, meta):
        print(f"seabotd: note: no position in the message: {args.track} unchanged", file=sys.stderr)
    if args.json:
        data = {"size_bytes": len(payload), **telemetry_json(t)}
        if meta:
            data["iridium"] = meta
        print(json.dumps(data, indent=2, allow_nan=False, ensure_ascii=False))
    else:
        print(format_telemetry(t, len(payload), meta))
    return EXIT_OK


def iridium_main(argv: list[str]) -> int:
    """`seabotd iridium ...`: see the module's docstring."""
    try:
        args = build_parser().parse_args(argv)
        if args.action == "decode":
            return _decode(args)
        return _encode(args)
    except SystemExit as exc:  # --help
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    except (_Usage, SeabotError) as exc:
        print(f"seabotd: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE
