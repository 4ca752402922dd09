"""The float's Zenoh edge (docs/zenoh.md): telemetry out, queries and signed commands in.

Zenoh's Python API is synchronous and calls back on its own threads. Here nothing of it
runs on the event loop but cheap, non-blocking calls (``put`` with congestion control
DROP, ``reply``): the session is opened in a thread (retried every `[zenoh] reopen_s`
while it cannot be, e.g. in client mode without a router), the queryables' callbacks
hand their query to the loop with ``call_soon_threadsafe``, and the session is closed
explicitly at exit (it would hang the interpreter's exit otherwise). In peer mode the
session reconnects by itself when the router or the Wi-Fi comes back.

Telemetry: every bus message is published at ``seabot/<float_id>/<TOPIC>`` as JSON
(the codec of `seabotd.topics`, the MCAP channel names), each topic at most
`[zenoh] rate_hz` times a second of wall-clock time (the newest message wins), events
(device health, set points, accepted commands, a change of the safety verdict) always.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import orjson

from seabotd.bus import Bus, Subscription
from seabotd.clock import UtcClock
from seabotd.config import Config, ZenohConfig, loads_toml
from seabotd.errors import MissionError, SeabotError
from seabotd.files import read_capped, write_atomic
from seabotd.messages import (
    BatteryState,
    DepthSetpoint,
    DeviceHealth,
    GnssFix,
    InternalSample,
    OperatorCommand,
    SafetyStatus,
)
from seabotd.mission.model import Mission, mission_data, parse_mission
from seabotd.net.commands import Command, CommandRefused, answer, limit_contradicted, verify
from seabotd.topics import encode

_log = logging.getLogger("seabotd.zenoh")

EVENTS: tuple[type, ...] = (DeviceHealth, DepthSetpoint, OperatorCommand)
"""Sent whatever the rate limit: each one says something changed."""

QUERYABLES = ("state", "config", "mission", "command", "mission/put")
CLOSE_TIMEOUT_S = 5.0
MAX_QUEUED_MISSIONS = 8
TIMESTAMP_COUNTER_MIN = 10**15
"""Counters from here on are read as microseconds since 1970 (2001 onwards)."""
COUNTER_AHEAD_MAX_US = 86_400 * 10**6
"""How far ahead of the float's UTC such a counter may be (a shore clock a day fast)."""
MAX_PENDING_QUERIES = 16
"""Queries waiting for their answer at once; more are turned away on Zenoh's thread (a
command refused as busy), so that a flood costs the control loop nothing."""
MAX_COMMANDS_PER_S = 8
"""Commands accepted within one second at most (more are refused as busy): the tasks
take their orders about once a second from bounded queues, and what the float says it
accepted it must carry out."""


class _RateLimitedLog:
    """A warning at most once a second (loop time), with how many were left unsaid: a
    flood of refused commands must not flood the log and the MCAP."""

    def __init__(self, logger: logging.Logger, fmt: str) -> None:
        self._logger = logger
        self._fmt = fmt
        self._last = -math.inf
        self._unsaid = 0

    def warning(self, now_s: float, text: str) -> None:
        if now_s - self._last < 1.0:
            self._unsaid += 1
            return
        if self._unsaid:
            text = f"{text} ({self._unsaid} more refused in the last second, not logged)"
        self._logger.warning(self._fmt, text)
        self._last, self._unsaid = now_s, 0


"""Missions waiting to run, beyond which an upload is refused (nobody plans more
ahead; a flood of signed uploads must not grow the float's memory without bound)."""


def zenoh_config(
    mode: str,
    listen: Sequence[str],
    connect: Sequence[str],
    multicast_scouting: bool,
    *,
    retry: bool = False,
) -> Any:
    """A zenoh.Config: `mode`, the endpoints, multicast scouting on or off; with `retry`
    a peer or client that never gives up on a router that is not there yet (a float
    boots before its Wi-Fi)."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
    if retry:
        conf.insert_json5("connect/exit_on_failure", "{peer: false, client: false}")
        conf.insert_json5(
            "connect/retry",
            '{"period_init_ms": 500, "period_max_ms": 5000, "period_increase_factor": 2}',
        )
    return conf


def session_config(zc: ZenohConfig) -> Any:
    """The zenoh.Config of `[zenoh]`."""
    return zenoh_config(zc.mode, zc.listen, zc.connect, zc.multicast_scouting, retry=True)


def _in_thread(loop: asyncio.AbstractEventLoop, fn: Callable[[], Any]) -> asyncio.Future[Any]:
    """Run a blocking call in a daemon thread (never joined at exit: a hung zenoh.open
    cannot hang the daemon's exit), its result on a loop future."""
    future: asyncio.Future[Any] = loop.create_future()

    def settle(ok: bool, value: Any) -> None:
        if future.done():
            return
        if ok:
            future.set_result(value)
        else:
            future.set_exception(value)

    def work() -> None:
        try:
            result = fn()
        except BaseException as exc:  # handed to the loop, which decides
            ok, value = False, exc
        else:
            ok, value = True, result
        try:
            loop.call_soon_threadsafe(settle, ok, value)
        except RuntimeError:  # the loop is closed: nobody waits any more
            if ok and hasattr(value, "close"):
                value.close()

    thread = threading.Thread(target=work, name="zenoh-open", daemon=True)
    _OPENING.append(thread)
    thread.start()
    return future


_OPENING: list[threading.Thread] = []
"""Threads opening a session: waited for (bounded) when the link stops, so that none
is still inside Zenoh, or closing what it opened, while the interpreter shuts down
(that aborted the process: SIGABRT, "exception not rethrown")."""


def _join_opening(timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    for thread in list(_OPENING):
        thread.join(max(0.0, deadline - time.monotonic()))
        if not thread.is_alive():
            _OPENING.remove(thread)


MAX_COUNTER_FILE_BYTES = 64
"""A counter file holds one decimal number and a newline."""


class CounterStore:
    """The last accepted command counter, kept in a file when one is configured.

    Read once at start, as the state file is (a FIFO or a device is refused without
    waiting for it); a number outside 0..`max_counter` is refused then, not when the
    first message that carries it is encoded, mid-mission."""

    def __init__(self, path: Path | None, max_counter: int = 2**63 - 1) -> None:
        self.path = path
        self.last = 0
        if path is not None:
            if not path.exists() and not path.is_symlink():
                return  # none yet: the first command makes it
            raw = read_capped(
                path, MAX_COUNTER_FILE_BYTES, "a command counter file", SeabotError, True
            )
            try:
                self.last = int(raw.decode("ascii").strip() or 0)
            except (UnicodeDecodeError, ValueError):
                raise SeabotError(f"{path}: not a command counter (one decimal number)") from None
            if not 0 <= self.last <= max_counter:
                raise SeabotError(
                    f"{path}: command counter {self.last} is outside 0..{max_counter}"
                )

    def save(self, counter: int) -> None:
        """Remember `counter`: on disk (atomically, synced) before the command runs."""
        if self.path is not None:
            write_atomic(self.path, f"{counter}\n")
        self.last = counter


@dataclass
class MissionDesk:
    """What the link knows of missions: the one running, and those accepted to come."""

    current: Mission | None = None
    start: datetime | None = None
    pending: list[Mission] = field(default_factory=list)
    overrides: dict[str, float] = field(default_factory=dict)
    """Parameters set by command that take effect from the next mission."""
    sleep_until: datetime | None = None
    """A sleep through the power board asked by command: taken at the next safe point
    (the surface), instead of the next mission."""
    keep: Callable[[Mission, str], object] | None = None
    """Where an uploaded mission is kept across a restart (the spool's `keep_upload`,
    blocking: call it in a thread), None without a spool."""

    arrived: int = 0
    """Missions queued so far (`add`)."""
    arrived_at_start: int = 0
    """`arrived` when the current run began (`begin`): the missions queued since
    replace it; those queued before wait their turn."""

    def add(self, mission: Mission) -> None:
        self.pending.append(mission)
        self.arrived += 1

    def take(self) -> Mission | None:
        return self.pending.pop(0) if self.pending else None

    def begin(self, current: Mission | None) -> None:
        """A run begins (`current`, None for an idle period)."""
        self.current = current
        self.arrived_at_start = self.arrived

    def replaces(self, idle: bool) -> bool:
        """A mission waits to replace the current run: any while idle, else one queued
        since the run began (queued before it, it runs after it, in its turn)."""
        return bool(self.pending) and (idle or self.arrived > self.arrived_at_start)

    async def queue_upload(self, mission: Mission, source: str) -> None:
        """Queue a mission accepted from Zenoh or Iridium, kept in the spool first (when
        there is one), so that a restart does not lose it."""
        if self.keep is not None:
            try:
                await asyncio.to_thread(self.keep, mission, source)
            except OSError as exc:
                _log.error(
                    "%s: mission not kept in the spool (a restart loses it): %s", source, exc
                )
        self.add(mission)


def contradicted_now(bus: Bus, key: str, value: float) -> str | None:
    """`limit_contradicted` on the latest readings on the bus."""
    inside, battery = bus.latest(InternalSample), bus.latest(BatteryState)
    return limit_contradicted(
        key,
        value,
        inside.pressure_pa if inside is not None else math.nan,
        inside.humidity_pct if inside is not None else math.nan,
        battery.highest_v if battery is not None else math.nan,
    )


def _hidden(data: dict[str, Any]) -> dict[str, Any]:
    """The configuration without what leads to secrets: the key and counter files of
    `[commands]` and `[iridium]` (anyone on the network may ask for it)."""
    out = dict(data)
    if "commands" in out:
        out["commands"] = {
            k: ("<hidden>" if v is not None else None) for k, v in out["commands"].items()
        }
    if "iridium" in out:
        out["iridium"] = {
            k: ("<hidden>" if v is not None and k in ("key_file", "counter_file") else v)
            for k, v in out["iridium"].items()
        }
    return out


class FloatLink:
    """The float's Zenoh session and everything it serves. `run()` is its task."""

    def __init__(
        self,
        cfg: Config,
        bus: Bus,
        utc: UtcClock,
        key: bytes | None,
        counters: CounterStore,
        desk: MissionDesk | None = None,
        opener: Callable[[Any], Any] | None = None,
    ) -> None:
        self.cfg = cfg
        self.bus = bus
        self.utc = utc
        self.key = key
        self.counters = counters
        self.desk = MissionDesk() if desk is None else desk
        self.prefix = f"seabot/{cfg.float_id}"
        self.rate_hz = cfg.zenoh.rate_hz
        self.session: Any = None
        self.published = 0
        self.connected = asyncio.Event()
        self._opened = threading.Event()
        self._opener = opener
        self._publishers: dict[str, Any] = {}
        self._declared: list[Any] = []
        self._answering: set[asyncio.Task[None]] = set()
        self._sent_at: dict[type, float] = {}
        self._last_position: GnssFix | None = None
        """The last fix with a position (under water the latest fix has none)."""
        self._last_safety: tuple[bool, str, str, str, bool] | None = None
        self._one_command = asyncio.Lock()
        self._pending = 0
        self._pending_lock = threading.Lock()
        self.turned_away = 0
        """Queries turned away because MAX_PENDING_QUERIES were waiting."""
        self._accepted_at: deque[float] = deque(maxlen=MAX_COMMANDS_PER_S)
        self.wall: Callable[[], float] = time.monotonic
        """The wall clock commands are counted on (the float's real second)."""
        self._refusals = _RateLimitedLog(_log, "command refused: %s")

    # -- the session ---------------------------------------------------------------------

    def _open_blocking(self) -> Any:
        if self._opener is not None:
            return self._opener(self.cfg.zenoh)
        import zenoh

        return zenoh.open(session_config(self.cfg.zenoh))

    async def _open(self) -> None:
        loop = asyncio.get_running_loop()
        warned = False
        while self.session is None:
            try:
                session = await _in_thread(loop, self._open_blocking)
            except Exception as exc:  # zenoh.ZError and friends: a network condition
                if not warned:
                    _log.warning(
                        "zenoh session not open (%s): retrying every %g s",
                        " ".join(str(exc).split()).split(" at /", 1)[0][:200],
                        self.cfg.zenoh.reopen_s,
                    )
                    warned = True
                await asyncio.sleep(self.cfg.zenoh.reopen_s)
                continue
            self.session = session
        self._declare(loop)
        self.connected.set()
        self._opened.set()
        _log.info("zenoh session open as %s", self.prefix)

    def _declare(self, loop: asyncio.AbstractEventLoop) -> None:
        session = self.session
        self._declared.append(session.liveliness().declare_token(f"{self.prefix}/alive"))
        for name in QUERYABLES:
            callback = functools.partial(self._queried, loop, name)
            self._declared.append(session.declare_queryable(f"{self.prefix}/{name}", callback))

    def wait_open(self, timeout_s: float) -> bool:
        """Block (in a thread) until the session has opened once, for at most
        `timeout_s` of real time; whether it did."""
        return self._opened.wait(timeout_s) and self.session is not None

    def close(self) -> None:
        """Undeclare everything and close the session (bounded: a stuck close is left)."""
        session, self.session = self.session, None
        self.connected.clear()
        self._opened.set()  # a waiter (READY) is not kept waiting by a link that stops
        if session is None:
            return
        for entity in self._declared:
            with contextlib.suppress(Exception):  # already gone with the session
                entity.undeclare()
        self._declared.clear()
        self._publishers.clear()
        done = threading.Event()

        def work() -> None:
            try:
                session.close()
            finally:
                done.set()

        threading.Thread(target=work, name="zenoh-close", daemon=True).start()
        if not done.wait(CLOSE_TIMEOUT_S):
            _log.warning("zenoh session did not close within %g s", CLOSE_TIMEOUT_S)

    # -- telemetry -----------------------------------------------------------------------

    def put(self, topic: str, payload: bytes) -> None:
        """Publish at ``seabot/<float_id>/<topic>``; dropped while the session is not open."""
        session = self.session
        if session is None:
            return
        pub = self._publishers.get(topic)
        if pub is None:
            import zenoh

            pub = session.declare_publisher(
                f"{self.prefix}/{topic}",
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.DROP,
            )
            self._publishers[topic] = pub
        try:
            pub.put(payload)
        except Exception as exc:  # a closed session at exit
            _log.debug("zenoh put on %s failed: %s", topic, exc)
            return
        self.published += 1

    def _due(self, kind: type, msg: object, now: float) -> bool:
        if kind in EVENTS or self.rate_hz <= 0:
            return True
        if isinstance(msg, SafetyStatus):
            verdict = (msg.emergency, msg.action, msg.reason, msg.warnings, msg.surfaced)
            if verdict != self._last_safety:
                self._last_safety = verdict
                return True
        last = self._sent_at.get(kind)
        return last is None or now - last >= 1.0 / self.rate_hz

    def publish_batch(self, msgs: list[object], now: float) -> None:
        """Publish what is due of a batch of bus messages (`now`: wall-clock seconds)."""
        newest: dict[type, object] = {}
        for msg in msgs:
            kind = type(msg)
            if kind is GnssFix and msg.positioned:  # type: ignore[attr-defined]
                self._last_position = msg  # type: ignore[assignment]
            if kind in EVENTS or self.rate_hz <= 0:
                self.put(msg.TOPIC, encode(msg))  # type: ignore[attr-defined]
                continue
            newest[kind] = msg
        for kind, msg in newest.items():
            if self._due(kind, msg, now):
                self._sent_at[kind] = now
                self.put(kind.TOPIC, encode(msg))  # type: ignore[attr-defined]

    async def run(self) -> None:
        """The link's task: open (in the background), then publish every flush period."""
        sub: Subscription[object] = self.bus.subscribe(maxsize=100_000)
        opener = asyncio.create_task(self._open(), name="zenoh-open")
        try:
            caught_up = False
            while True:
                await asyncio.sleep(self.cfg.zenoh.flush_period_s)
                msgs = sub.drain()
                if self.session is None:
                    caught_up = False
                    continue
                if not caught_up:
                    # What happened before the session opened: the latest of each topic.
                    msgs = [*self.bus.latest_all(), *msgs]
                    caught_up = True
                if msgs:
                    self.publish_batch(msgs, time.monotonic())
        finally:
            opener.cancel()
            self.bus.unsubscribe(sub)
            for task in list(self._answering):
                task.cancel()
            self.close()
            _join_opening(CLOSE_TIMEOUT_S)

    # -- queries -------------------------------------------------------------------------

    def _queried(self, loop: asyncio.AbstractEventLoop, name: str, query: Any) -> None:
        """A query arrived (on Zenoh's thread). A flood of them (signed or not) is turned
        away here, before it costs the loop anything: at most MAX_PENDING_QUERIES wait
        for an answer at once."""
        with self._pending_lock:
            busy = self._pending >= MAX_PENDING_QUERIES
            if not busy:
                self._pending += 1
        if busy:
            self._turn_away(name, query)
            return
        try:
            loop.call_soon_threadsafe(self._on_query, name, query)
        except RuntimeError:  # the loop is gone: stopping
            self._query_done()

    def _on_query(self, name: str, query: Any) -> None:
        task = asyncio.get_running_loop().create_task(self._answer(name, query))
        self._answering.add(task)
        task.add_done_callback(self._answering.discard)
        task.add_done_callback(lambda _task: self._query_done())

    def _query_done(self) -> None:
        with self._pending_lock:
            self._pending -= 1

    def _turn_away(self, name: str, query: Any) -> None:
        """Answer a query the float has no room for (on Zenoh's thread): a command is
        refused as busy, never executed; the others get nothing."""
        self.turned_away += 1
        try:
            if name in ("command", "mission/put"):
                what = "mission" if name == "mission/put" else "command"
                reason = f"busy: {MAX_PENDING_QUERIES} queries are waiting already, try again"
                data = answer(self.cfg.float_id, what, False, reason, None, key=self.key)
                query.reply(f"{self.prefix}/{name}", data)
        except Exception:  # a broken query: nothing to answer
            pass
        finally:
            with contextlib.suppress(Exception):
                query.drop()

    async def _answer(self, name: str, query: Any) -> None:
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply = await self._reply_for(name, payload)
            # On the float's own key, not the query's: replies to `seabot/*/state` all
            # came back on the wildcard, and no reader could tell whose each one was.
            query.reply(f"{self.prefix}/{name}", reply)
        except Exception as exc:  # a broken query must never reach the task group
            _log.warning("zenoh query %s failed: %s", name, exc)
        finally:
            with contextlib.suppress(Exception):
                query.drop()

    async def _reply_for(self, name: str, payload: bytes) -> bytes:
        if name == "state":
            return self.state()
        if name == "config":
            return orjson.dumps(_hidden(self.cfg.model_dump(mode="json")))
        if name == "mission":
            return self.mission_status()
        return await self.command(payload, upload=name == "mission/put")

    def state(self) -> bytes:
        """The latest message of every topic, with the float's clocks."""
        loop_time = asyncio.get_running_loop().time()
        topics = {type(m).TOPIC: m for m in self.bus.latest_all()}  # type: ignore[attr-defined]
        return orjson.dumps(
            {
                "float_id": self.cfg.float_id,
                "time_s": loop_time,
                "utc": self.utc.now().isoformat().replace("+00:00", "Z"),
                "topics": topics,
                "last_position": self._last_position,
            }
        )

    def mission_status(self) -> bytes:
        desk = self.desk
        sp = self.bus.latest(DepthSetpoint)
        return orjson.dumps(
            {
                "float_id": self.cfg.float_id,
                "mission": mission_data(desk.current) if desk.current is not None else None,
                "start_utc": (
                    desk.start.isoformat().replace("+00:00", "Z") if desk.start else None
                ),
                "waypoint": sp.waypoint if sp is not None else None,
                "phase": sp.phase if sp is not None else None,
                "pending": len(desk.pending),
            }
        )

    # -- commands ------------------------------------------------------------------------

    async def command(self, payload: bytes, upload: bool = False) -> bytes:
        """Check, then execute or refuse, a signed command; the answer to send back."""
        fid = self.cfg.float_id
        async with self._one_command:  # one at a time: the counter check must not race
            return await self._command(fid, payload, upload)

    async def _command(self, fid: str, payload: bytes, upload: bool) -> bytes:
        # Until the envelope is read and verified, the command is named by where it came.
        what = "mission" if upload else "command"
        try:
            cmd = verify(payload, self.key, fid, self.counters.last)
            what = cmd.command
            if upload != (cmd.command == "mission"):
                where = "mission/put" if cmd.command == "mission" else "command"
                raise CommandRefused(f"{cmd.command!r} goes to {self.prefix}/{where}", cmd.counter)
            detail = await self._execute(cmd)
        except CommandRefused as refused:
            self._refusals.warning(asyncio.get_running_loop().time(), refused.reason)
            command = refused.command or what
            return answer(fid, command, False, refused.reason, refused.counter, key=self.key)
        return answer(fid, cmd.command, True, "", cmd.counter, key=self.key, **detail)

    def _precondition(self, cmd: Command) -> str | None:
        if cmd.counter >= TIMESTAMP_COUNTER_MIN and self.utc.synchronised:
            # A counter read as microseconds since 1970 (the shore tools' default) far
            # ahead of the float's clock would refuse every command after it, for good.
            now_us = self.utc.utc_ns(asyncio.get_running_loop().time()) // 1000
            if cmd.counter > now_us + COUNTER_AHEAD_MAX_US:
                return (
                    f"counter {cmd.counter} is more than a day ahead of the float's clock "
                    f"({now_us} us since 1970): it would lock out the commands after it"
                )
        safety = self.bus.latest(SafetyStatus)
        if cmd.command == "clear-emergency":
            if safety is None or not safety.emergency:
                return "no emergency to clear"
            if not safety.surfaced:
                return "the float is not known to be at the surface yet"
        if cmd.command == "sleep" and cmd.until is not None:
            from seabotd.drivers.power import sleep_problem

            return sleep_problem(cmd.until, self.utc.now(), safety)
        if cmd.command == "set":
            problem = contradicted_now(self.bus, cmd.key, cmd.value)
            if problem is not None:
                return problem
        if cmd.command == "mission" and len(self.desk.pending) >= MAX_QUEUED_MISSIONS:
            queued = len(self.desk.pending)
            return f"{queued} missions are queued already (at most {MAX_QUEUED_MISSIONS})"
        accepted = self._accepted_at
        if len(accepted) == accepted.maxlen and self.wall() - accepted[0] < 1.0:
            # What is accepted must be carried out: the tasks drain their orders about
            # once a second from bounded queues, so a burst is refused, never dropped.
            return f"busy: {MAX_COMMANDS_PER_S} commands accepted within the last second"
        return None

    async def _execute(self, cmd: Command) -> dict[str, Any]:
        problem = self._precondition(cmd)
        if problem is not None:
            raise CommandRefused(problem, cmd.counter)
        mission: Mission | None = None
        warnings: list[str] = []
        if cmd.command == "mission":
            mission, warnings = await asyncio.to_thread(self._accept, cmd)
        # Remembered before it runs: a crash now cannot let it be replayed (and what
        # cannot be remembered is not run).
        try:
            await asyncio.to_thread(self.counters.save, cmd.counter)
        except OSError as exc:
            why = f"cannot keep its counter ({exc.strerror or exc}): not executed"
            raise CommandRefused(why, cmd.counter) from None
        loop_time = asyncio.get_running_loop().time()
        self._accepted_at.append(self.wall())
        _log.warning("command %d accepted: %s %s", cmd.counter, cmd.command, cmd.key)
        if cmd.command == "ping":
            sp = self.bus.latest(DepthSetpoint)
            return {"time_s": loop_time, "phase": sp.phase if sp is not None else None}
        if mission is not None:
            await self.desk.queue_upload(mission, f"zenoh-{cmd.counter}")
            return {"warnings": warnings, "waypoints": len(mission.waypoint), "queued": True}
        if cmd.command == "set" and cmd.key == "zenoh.rate_hz":
            self.rate_hz = cmd.value
        if cmd.command == "set" and cmd.key is not None:
            # For the missions that follow too, as an Iridium `set` (each run builds its
            # limits from the configuration and these).
            self.desk.overrides[cmd.key] = cmd.value
        if cmd.command == "sleep" and cmd.until is not None:
            # Taken at the next safe point (the surface), as an Iridium `sleep until`.
            self.desk.sleep_until = cmd.until
            return {"until": cmd.until.isoformat().replace("+00:00", "Z"), "queued": True}
        self.bus.publish(
            OperatorCommand(
                time_s=loop_time,
                command=cmd.command,
                key=cmd.key,
                value=cmd.value if cmd.command == "set" else math.nan,
                counter=cmd.counter,
                source="zenoh",
            )
        )
        return {}

    def _accept(self, cmd: Command) -> tuple[Mission, list[str]]:
        """The uploaded mission through the same gate as a file (in a thread: the
        envelope checks can take a second)."""
        from seabotd.mission.accept import accept_mission, unchecked

        source = f"mission upload {cmd.counter}"
        try:
            mission = parse_mission(loads_toml(cmd.mission, source, MissionError), source)
            now = self.utc.now() if self.utc.synchronised else None
            warnings = accept_mission(mission, self.cfg, source, now)
        except MissionError as exc:
            raise CommandRefused(str(exc), cmd.counter) from None
        except Exception as exc:  # refused with its reason, never unanswered
            raise CommandRefused(unchecked(source, exc), cmd.counter) from None
        return mission, warnings
