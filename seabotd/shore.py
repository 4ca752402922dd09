"""The shore's tools on Zenoh (docs/zenoh.md): ``seabotd shore ...``.

    seabotd shore router [--listen ENDPOINT]...
    seabotd shore watch [--connect ENDPOINT]... [--once] [--json] [--wait S]
    seabotd shore record DIR [--connect ENDPOINT]...
    seabotd shore command FLOAT surface|abort|clear-emergency|ping|set KEY=VALUE --key-file K
    seabotd shore mission upload FILE --float FLOAT --key-file K
    seabotd shore foxglove [--connect ENDPOINT]... [--port 8765]
    seabotd shore keygen FILE

With `--connect` the tool is a Zenoh client of that router or float; without, a peer that
finds floats by multicast scouting on the local network. Exit status: 0 done (for a
command: the float accepted it); 1 refused, or no float answered; 2 bad input; 130 on
Ctrl-C for the tools that run until stopped.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from seabotd.errors import SeabotError
from seabotd.net.commands import load_json
from seabotd.usage import OneLineParser

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
DEFAULT_ROUTER = "tcp/0.0.0.0:7447"


class ShoreError(SeabotError):
    """A shore tool cannot do what it was asked (bad input): exit 2."""


class Unreachable(ShoreError):
    """No session could be opened with the given endpoints: exit 1."""


def _zenoh_reason(exc: BaseException) -> str:
    """Zenoh's message, without the Rust source location it appends."""
    text = " ".join(str(exc).split())
    return text.split(" at /", 1)[0][:200]


def _fail(message: str, code: int = EXIT_USAGE) -> int:
    print(f"seabotd: error: {message}", file=sys.stderr)
    return code


def _endpoint(text: str) -> str:
    from seabotd.config import endpoint_problem

    problem = endpoint_problem(text)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


def session_config(mode: str, connect: Sequence[str], listen: Sequence[str] = ()) -> Any:
    """With endpoints given, nothing else is looked for; without, floats on this network."""
    from seabotd.net.link import zenoh_config

    return zenoh_config(mode, listen, connect, multicast_scouting=not connect and not listen)


@contextlib.contextmanager
def open_session(connect: Sequence[str]) -> Iterator[Any]:
    """A client session of the given endpoints (a peer with multicast scouting
    without), closed on the way out."""
    import zenoh

    mode = "client" if connect else "peer"
    try:
        session = zenoh.open(session_config(mode, connect))
    except Exception as exc:  # zenoh.ZError: nothing to connect to
        where = ", ".join(connect)
        raise Unreachable(f"cannot reach {where}: {_zenoh_reason(exc)}") from None
    try:
        yield session
    finally:
        session.close()  # type: ignore[no-untyped-call]


def _wait_for_stop(*cleanups: Callable[[], Any]) -> None:
    """Block until Ctrl-C or SIGTERM (either ends the wait normally), then run
    `cleanups` in order, whatever happened."""
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        for cleanup in cleanups:
            cleanup()


# -- watch ---------------------------------------------------------------------------------


def _number(value: Any) -> float | None:
    """A finite number from a reply, else None (never raises: an integer of hundreds of
    digits is no number a float sends)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _safety_cell(emergency: Any, action: Any, get: Callable[[str, str], Any]) -> str | None:
    """The safety column: ok, WARN (the warnings), ABORT or EMERGENCY (the reason)."""
    if emergency is None:
        return None
    if emergency:
        return f"EMERGENCY: {get('safety_status', 'reason')}"
    if action == "abort":
        return f"ABORT: {get('safety_status', 'reason')}"
    if action == "warn":
        return f"warn: {get('safety_status', 'warnings')}"
    return "ok"


def float_row(state: dict[str, Any]) -> dict[str, Any]:
    """One row of `watch` from a float's `state` answer (missing topics give None)."""
    topics = state.get("topics")
    if not isinstance(topics, dict):
        topics = {}

    def get(topic: str, name: str) -> Any:
        msg = topics.get(topic)
        return msg.get(name) if isinstance(msg, dict) else None

    now = _number(state.get("time_s"))
    # The last fix with a position (under water the latest fix has none: its age said
    # 0.25 s beside no position).
    last: dict[str, Any] = {}
    for candidate in (state.get("last_position"), topics.get("gnss_fix")):
        if isinstance(candidate, dict):
            last = candidate
            break
    quality = last.get("fix_quality")
    fix_time = _number(last.get("time_s")) if quality else None
    emergency = get("safety_status", "emergency")
    return {
        "float_id": state.get("float_id"),
        "utc": state.get("utc"),
        "phase": get("depth_setpoint", "phase"),
        "waypoint": get("depth_setpoint", "waypoint"),
        "depth_m": _number(get("depth_estimate", "depth_m")),
        "setpoint_m": _number(get("depth_setpoint", "depth_m")),
        "safety": _safety_cell(emergency, get("safety_status", "action"), get),
        "battery_v": _number(get("battery_state", "lowest_v")),
        "remaining_wh": _number(get("battery_state", "remaining_wh")),
        "lat_deg": _number(last.get("lat_deg")) if quality else None,
        "lon_deg": _number(last.get("lon_deg")) if quality else None,
        "fix_age_s": (now - fix_time) if now is not None and fix_time is not None else None,
    }


MAX_STATE_BYTES = 1 << 20
"""A float's state is a few kB; an answer larger than this is no float's (and would take
seconds to read)."""
CONFLICT = "CONFLICT: several nodes answer for this float"


def survey(
    session: Any, timeout_s: float, clock: Callable[[], float] = time.monotonic
) -> list[dict[str, Any]]:
    """Every float alive (liveliness), each with its row (None fields when its state
    did not answer in time), sorted by float id.

    A state counts only when it names the float of the key it answers on, and is under
    `MAX_STATE_BYTES`; the answers are read for `timeout_s` at most (a node that floods
    them cannot hold the watch). Two different states for one float (a node answering
    for it) make its row say so in the safety column, `CONFLICT`, with no values (which
    answer is the float's is not known)."""
    alive: set[str] = set()
    for reply in session.liveliness().get("seabot/*/alive", timeout=timeout_s):
        if reply.ok is not None:
            alive.add(str(reply.ok.key_expr).split("/")[1])
    import zenoh

    rows: dict[str, dict[str, Any]] = {}
    conflicts: set[str] = set()
    deadline = clock() + timeout_s
    replies = session.get(
        "seabot/*/state",
        target=zenoh.QueryTarget.ALL,  # every float's queryable, not the best match
        consolidation=zenoh.ConsolidationMode.NONE,
        timeout=timeout_s,
    )
    for reply in replies:
        if clock() > deadline:
            break
        if reply.ok is None:
            continue
        raw = reply.ok.payload.to_bytes()
        if len(raw) > MAX_STATE_BYTES:
            continue
        try:
            state = load_json(raw)
        except ValueError:
            continue  # not a float's answer: one bad node must not blind the watch
        parts = str(reply.ok.key_expr).split("/")
        if not isinstance(state, dict) or len(parts) != 3 or state.get("float_id") != parts[1]:
            continue
        row = float_row(state)
        fid = parts[1]
        if fid in rows and rows[fid] != row:
            conflicts.add(fid)
        rows.setdefault(fid, row)
    for fid in conflicts:
        # Which answer is the float's is not known: none is shown as its values.
        rows[fid] = {**float_row({"float_id": fid}), "safety": CONFLICT}
    for fid in alive - set(rows):
        rows[fid] = float_row({"float_id": fid})
    return [rows[k] for k in sorted(rows)]


def _cell(value: Any, fmt: str) -> str:
    if value is None:
        return "-"
    return format(value, fmt) if fmt else str(value)


COLUMNS = (
    ("float_id", "float", "", 12),
    ("phase", "phase", "", 10),
    ("waypoint", "wp", "", 4),
    ("depth_m", "depth m", ".2f", 8),
    ("setpoint_m", "set m", ".2f", 7),
    ("battery_v", "batt V", ".2f", 7),
    ("lat_deg", "lat", ".5f", 10),
    ("lon_deg", "lon", ".5f", 10),
    ("fix_age_s", "fix age s", ".0f", 9),
    ("safety", "safety", "", 0),
)


def format_table(rows: list[dict[str, Any]]) -> str:
    def line(cells: list[str]) -> str:
        widths = [w for _, _, _, w in COLUMNS]
        return " ".join(c.ljust(w) if w else c for c, w in zip(cells, widths, strict=True))

    out = [line([title for _, title, _, _ in COLUMNS])]
    for row in rows:
        out.append(line([_cell(row.get(key), fmt) for key, _, fmt, _ in COLUMNS]))
    if not rows:
        out.append("(no float seen yet)")
    return "\n".join(out)


def watch_main(args: argparse.Namespace) -> int:
    with open_session(args.connect) as session:
        if args.once:
            rows = survey(session, args.wait)
            print(json.dumps(rows) if args.json else format_table(rows))
            return EXIT_OK
        tty = sys.stdout.isatty()
        try:
            while True:
                rows = survey(session, min(args.wait, 1.0))
                text = json.dumps(rows) if args.json else format_table(rows)
                if tty and not args.json:
                    sys.stdout.write("\x1b[H\x1b[J")  # refreshed in place
                print(text, flush=True)
                time.sleep(1.0)
        except KeyboardInterrupt:
            return EXIT_INTERRUPTED


# -- commands ------------------------------------------------------------------------------


def _counter(args: argparse.Namespace) -> int:
    """The command counter: `--counter`, else microseconds since 1970 (which only grow)."""
    return int(args.counter) if args.counter is not None else time.time_ns() // 1000


def is_answer(data: Any, float_id: str, counter: int) -> bool:
    """Whether a reply is `float_id`'s answer to the command signed with `counter`: an
    object with that float id, a boolean `accepted`, and the counter (a refusal of an
    envelope the float could not read carries none)."""
    if not isinstance(data, dict) or data.get("float_id") != float_id:
        return False
    accepted, answered = data.get("accepted"), data.get("counter")
    if type(accepted) is not bool:
        return False
    return (type(answered) is int and answered == counter) or (answered is None and not accepted)


def send(
    session: Any,
    float_id: str,
    where: str,
    payload: bytes,
    counter: int,
    timeout_s: float,
    key: bytes | None = None,
) -> tuple[dict[str, Any] | None, int]:
    """Send a signed envelope to a float's `command` or `mission/put`: its answer (None
    without one), and how many replies were ignored as not being that answer. With
    `key`, only an answer signed with it counts: any node could send an unsigned one."""
    from seabotd.net.commands import verify_answer

    ignored = 0
    for reply in session.get(f"seabot/{float_id}/{where}", payload=payload, timeout=timeout_s):
        if reply.ok is None:
            continue
        raw = reply.ok.payload.to_bytes()
        try:
            data = load_json(raw)
        except ValueError:
            data = None
        if is_answer(data, float_id, counter) and (key is None or verify_answer(raw, key)):
            return data, ignored
        ignored += 1
    return None, ignored


def _print_answer(sent: tuple[dict[str, Any] | None, int], float_id: str, timeout_s: float) -> int:
    answer, ignored = sent
    if answer is None:
        why = f"no answer from float {float_id!r} (waited at most {timeout_s:g} s)"
        if ignored:
            why += f" ({ignored} replies that are not its signed answer ignored)"
        return _fail(why, EXIT_REFUSED)
    print(json.dumps(answer))
    if not answer.get("accepted"):
        print(f"seabotd: refused by {float_id}: {answer.get('reason')}", file=sys.stderr)
        return EXIT_REFUSED
    return EXIT_OK


def _load_key(path: Path) -> bytes:
    from seabotd.keys import load_key

    return load_key(path)


def command_main(args: argparse.Namespace) -> int:
    from seabotd.net.commands import SETTABLE, make_body, sign

    key = _load_key(args.key_file)
    fields: dict[str, Any] = {}
    if args.verb == "set":
        if args.assignment is None or "=" not in args.assignment:
            return _fail("set needs KEY=VALUE, e.g. set safety.min_pack_v=10.5")
        name, _, text = args.assignment.partition("=")
        if name not in SETTABLE:
            return _fail(f"{name!r} cannot be set (settable: {', '.join(SETTABLE)})")
        try:
            value = float(text)
        except ValueError:
            return _fail(f"{text!r} is not a number")
        if not math.isfinite(value):
            return _fail(f"{text!r} is not a finite number")
        fields = {"key": name, "value": value}
    elif args.verb == "sleep":
        from seabotd.net.commands import CommandRefused, parse_utc

        if args.assignment is None:
            return _fail("sleep needs the UTC wake-up time, e.g. sleep 2026-12-18T06:00:00Z")
        try:
            until = parse_utc(args.assignment)
        except CommandRefused as exc:
            return _fail(exc.reason.removeprefix("malformed: "))
        from seabotd.drivers.power import sleep_problem

        # Against this computer's clock: the float judges again on its own.
        problem = sleep_problem(until, datetime.now(UTC), None)
        if problem is not None:
            return _fail(f"sleep until {args.assignment}: {problem}")
        fields = {"until": until.isoformat().replace("+00:00", "Z")}
    elif args.assignment is not None:
        return _fail(f"{args.verb} takes no argument (got {args.assignment!r})")
    counter = _counter(args)
    body = make_body(args.float, counter, args.verb, **fields)
    with open_session(args.connect) as session:
        sent = send(session, args.float, "command", sign(key, body), counter, args.timeout, key)
    return _print_answer(sent, args.float, args.timeout)


def upload_main(args: argparse.Namespace) -> int:
    from seabotd.mission.model import load_mission
    from seabotd.net.commands import MAX_COMMAND_BYTES, make_body, sign

    load_mission(args.file)  # refuse locally what the float would refuse as malformed
    text = args.file.read_text()
    key = _load_key(args.key_file)
    counter = _counter(args)
    payload = sign(key, make_body(args.float, counter, "mission", mission=text))
    if len(payload) > MAX_COMMAND_BYTES:
        return _fail(f"{args.file}: over {MAX_COMMAND_BYTES} bytes once signed")
    with open_session(args.connect) as session:
        sent = send(session, args.float, "mission/put", payload, counter, args.timeout, key)
    return _print_answer(sent, args.float, args.timeout)


# -- router, record, foxglove, keygen ------------------------------------------------------


def router_main(args: argparse.Namespace) -> int:
    import zenoh

    listen = args.listen or [DEFAULT_ROUTER]
    try:
        session = zenoh.open(session_config("router", args.connect, listen))
    except Exception as exc:
        return _fail(f"cannot listen on {', '.join(listen)}: {_zenoh_reason(exc)}")
    print(f"seabotd shore: router listening on {', '.join(listen)}", file=sys.stderr, flush=True)
    _wait_for_stop(session.close)
    return EXIT_OK


def _message_types() -> dict[str, type]:
    import dataclasses

    from seabotd import messages

    kinds: dict[str, type] = {}
    for value in vars(messages).values():
        if isinstance(value, type) and dataclasses.is_dataclass(value):
            topic = getattr(value, "TOPIC", None)
            if isinstance(topic, str):
                kinds[topic] = value
    return kinds


RECORD_FLUSH_S = 1.0
"""`shore record` ends its MCAP chunk and syncs the file this often (when it got any)."""


def _new_record_file(directory: Path) -> tuple[Path, Any]:
    """A new file `shore-<UTC>.mcap` in `directory` (made when missing), opened for
    writing; never an existing one (a second recorder in the same second gets
    `shore-<UTC>-2.mcap`). ShoreError with one line when it cannot be made."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    try:
        directory.mkdir(parents=True, exist_ok=True)
        for n in range(1, 1000):
            path = directory / (f"shore-{stamp}.mcap" if n == 1 else f"shore-{stamp}-{n}.mcap")
            try:
                return path, path.open("xb")
            except FileExistsError:
                continue
    except OSError as exc:
        raise ShoreError(f"{directory}: cannot record there: {exc.strerror or exc}") from None
    raise ShoreError(f"{directory}: cannot record there: too many recordings this second")


def record_main(args: argparse.Namespace) -> int:
    """Everything received under ``seabot/**`` into one MCAP file in DIR."""
    from mcap.writer import CompressionType, Writer

    from seabotd.topics import schema_bytes

    path, f = _new_record_file(args.dir)
    kinds = _message_types()
    lock = threading.Lock()
    channels: dict[str, int] = {}
    counts = [0]
    safe = [0]
    """Messages in chunks that reached the disk (synced): what came after may be lost."""
    failed: list[str] = []
    """The first write error (a full disk), said once at once and at the end."""

    def write_failed(what: str, exc: OSError) -> None:
        if not failed:
            failed.append(f"cannot {what} {path}: {exc.strerror or exc}")
            print(f"seabotd shore: {failed[0]}", file=sys.stderr)

    writer = Writer(f, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
    try:
        writer.start(profile="", library="seabotd shore record")
    except OSError as exc:
        write_failed("write", exc)

    def on_sample(sample: Any) -> None:
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        now = time.time_ns()
        with lock:
            counts[0] += 1
            if failed:
                return  # the file is no longer written: counted, said at the end
            try:
                channel = channels.get(key)
                if channel is None:
                    kind = kinds.get(key.split("/", 2)[2]) if key.count("/") >= 2 else None
                    schema = 0
                    if kind is not None:
                        name = f"{kind.__module__}.{kind.__qualname__}"
                        schema = writer.register_schema(name, "jsonschema", schema_bytes(kind))
                    channel = writer.register_channel(key, "json", schema)
                    channels[key] = channel
                writer.add_message(channel, now, data, now)  # may write a chunk
            except OSError as exc:
                write_failed("write", exc)

    stop = threading.Event()

    def sync() -> None:
        writer.flush()  # type: ignore[no-untyped-call]
        f.flush()
        os.fsync(f.fileno())

    def flush_every_second() -> None:
        """End the chunk and sync the file about once a second: a crash or a power cut
        of the shore laptop loses about a second, as on the float."""
        while not stop.wait(RECORD_FLUSH_S):
            with lock:
                if failed or counts[0] == safe[0]:
                    continue
                try:
                    sync()
                    safe[0] = counts[0]
                except OSError as exc:
                    write_failed("write", exc)

    flusher = threading.Thread(target=flush_every_second, name="record-flush", daemon=True)
    flusher.start()
    try:
        with open_session(args.connect) as session:
            sub = session.declare_subscriber("seabot/**", on_sample)
            print(f"seabotd shore: recording seabot/** into {path}", file=sys.stderr, flush=True)
            _wait_for_stop(sub.undeclare)
    except Unreachable:
        # Nothing was recorded: no empty, unfinished file is left behind.
        stop.set()
        flusher.join()
        with contextlib.suppress(OSError):
            f.close()
        path.unlink(missing_ok=True)
        raise
    stop.set()
    flusher.join()
    with lock:
        try:
            if not failed:
                writer.finish()  # type: ignore[no-untyped-call]
                f.flush()
                os.fsync(f.fileno())
                safe[0] = counts[0]
        except OSError as exc:
            write_failed("finish", exc)
        try:
            f.close()
        except OSError as exc:
            write_failed("close", exc)
    if failed:
        print(
            f"mcap: {path} ({counts[0]} messages received, {safe[0]} of them on the disk; "
            f"{failed[0]}: the others may be lost; the file is readable up to its last "
            "whole chunk)"
        )
        return EXIT_REFUSED  # 1: not all was recorded
    print(f"mcap: {path} ({counts[0]} messages)")
    return EXIT_OK


def foxglove_main(args: argparse.Namespace) -> int:
    """A Foxglove WebSocket server fed from Zenoh: every float's topics, live."""
    try:
        import foxglove
        from foxglove.channels import LocationFixChannel
        from foxglove.messages import LocationFix
    except ImportError:
        return _fail("foxglove-sdk is not installed here (pip install foxglove-sdk)")
    from seabotd.topics import json_schema

    kinds = _message_types()
    lock = threading.Lock()
    channels: dict[str, Any] = {}
    server = foxglove.start_server(name="seabotd shore", host=args.host, port=args.port)

    def channel_for(key: str) -> Any:
        channel = channels.get(key)
        if channel is None:
            kind = kinds.get(key.split("/", 2)[2]) if key.count("/") >= 2 else None
            schema = json_schema(kind) if kind is not None else None
            channel = foxglove.Channel(key, schema=schema, message_encoding="json")
            channels[key] = channel
        return channel

    def on_sample(sample: Any) -> None:
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        with lock:
            channel_for(key).log(data)
            if key.endswith("/gnss_fix"):
                try:
                    fix = load_json(data)
                except ValueError:
                    return
                if not isinstance(fix, dict) or not fix.get("fix_quality"):
                    return
                lat, lon = _number(fix.get("lat_deg")), _number(fix.get("lon_deg"))
                if lat is not None and lon is not None:
                    where = key.rsplit("/", 1)[0] + "/location"
                    loc = channels.get(where)
                    if loc is None:
                        loc = channels[where] = LocationFixChannel(where)
                    loc.log(LocationFix(latitude=lat, longitude=lon))

    with open_session(args.connect) as session:
        sub = session.declare_subscriber("seabot/**", on_sample)
        print(
            f"seabotd shore: Foxglove WebSocket on ws://{args.host}:{server.port}",
            file=sys.stderr,
            flush=True,
        )
        _wait_for_stop(sub.undeclare, server.stop)
    return EXIT_OK


def keygen_main(args: argparse.Namespace) -> int:
    from seabotd.keys import write_new_key

    write_new_key(args.file)
    print(
        f"seabotd shore: new key in {args.file} (mode 0600): copy it to the float's "
        "[commands] key_file",
        file=sys.stderr,
    )
    return EXIT_OK


# -- the command line ----------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="seabotd shore", description="Shore tools over Zenoh.")
    sub = p.add_subparsers(dest="tool", required=True)

    def connectable(q: argparse.ArgumentParser) -> None:
        q.add_argument(
            "--connect",
            action="append",
            default=[],
            type=_endpoint,
            metavar="ENDPOINT",
            help="a router or float, e.g. tcp/192.168.1.10:7447 (repeatable); "
            "default: find floats by multicast scouting",
        )

    def signing(q: argparse.ArgumentParser) -> None:
        q.add_argument("--key-file", type=Path, required=True, help="the float's key file")
        q.add_argument("--counter", type=_positive_int, help="default: microseconds since 1970")
        q.add_argument("--timeout", type=_seconds, default=10.0, help="answer wait (10 s)")

    q = sub.add_parser("router", help="a Zenoh router in this process")
    q.add_argument(
        "--listen",
        action="append",
        default=[],
        type=_endpoint,
        metavar="ENDPOINT",
        help=f"default {DEFAULT_ROUTER}",
    )
    q.add_argument("--connect", action="append", default=[], type=_endpoint, metavar="ENDPOINT")
    q.set_defaults(main=router_main)

    q = sub.add_parser("watch", help="a live table of every float")
    connectable(q)
    q.add_argument("--once", action="store_true", help="print once and exit")
    q.add_argument("--json", action="store_true", help="a JSON list of rows")
    q.add_argument("--wait", type=_seconds, default=2.0, help="answer wait per survey (2 s)")
    q.set_defaults(main=watch_main)

    q = sub.add_parser("record", help="everything received, into MCAP")
    q.add_argument("dir", type=Path)
    connectable(q)
    q.set_defaults(main=record_main)

    q = sub.add_parser("command", help="a signed command to one float")
    q.add_argument("float", type=_float_id, help="the float's id")
    q.add_argument("verb", choices=("surface", "abort", "clear-emergency", "ping", "set", "sleep"))
    q.add_argument(
        "assignment", nargs="?", help="for set: KEY=VALUE; for sleep: the UTC wake-up time"
    )
    connectable(q)
    signing(q)
    q.set_defaults(main=command_main)

    q = sub.add_parser("mission", help="mission upload FILE --float ID")
    msub = q.add_subparsers(dest="action", required=True)
    u = msub.add_parser("upload", help="upload a mission file to a float (signed)")
    u.add_argument("file", type=Path)
    u.add_argument("--float", required=True, type=_float_id, help="the float's id")
    connectable(u)
    signing(u)
    u.set_defaults(main=upload_main)

    q = sub.add_parser("foxglove", help="a live Foxglove WebSocket server fed from Zenoh")
    connectable(q)
    q.add_argument("--host", default="127.0.0.1")
    q.add_argument("--port", type=int, default=8765)
    q.set_defaults(main=foxglove_main)

    q = sub.add_parser("keygen", help="write a new random key file (mode 0600)")
    q.add_argument("file", type=Path)
    q.set_defaults(main=keygen_main)
    return p


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 0 < value < 2**63:
        raise argparse.ArgumentTypeError(f"{text!r} is not within 1..2^63-1")
    return value


def _float_id(text: str) -> str:
    """A float id as the float's configuration allows it (`float_id`): it goes into key
    expressions, where '/', '*', '#' or an empty id would mean something else."""
    if not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", text):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a float id (1 to 64 letters, digits, '_' or '-')"
        )
    return text


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and 0 < value <= 3600):
        raise argparse.ArgumentTypeError(f"{text!r}: seconds must be within 0..3600")
    return value


def shore_main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    try:
        code: int = args.main(args)
    except Unreachable as exc:
        return _fail(str(exc), EXIT_REFUSED)
    except SeabotError as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    return code
