"""The float side of a command: every input gets an answer, and a refusal runs nothing."""

from __future__ import annotations

import asyncio
import json
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest

from seabotd.bus import Bus
from seabotd.clock import SimulatedUtcClock
from seabotd.config import Config
from seabotd.messages import OperatorCommand
from seabotd.mission.spool import Spool
from seabotd.net.commands import make_body, sign
from seabotd.net.link import MAX_QUEUED_MISSIONS, CounterStore, FloatLink, MissionDesk

KEY = bytes(range(32))
MISSION = "version = 1\n[[waypoint]]\ndepth_m = 2.0\nduration_s = 600\n"


def link() -> FloatLink:
    loop = asyncio.get_running_loop()
    utc = SimulatedUtcClock(loop.time, datetime(2026, 12, 17, tzinfo=UTC))
    return FloatLink(Config(), Bus(), utc, KEY, CounterStore(None))


async def ask(fl: FloatLink, payload: bytes, upload: bool = False) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(await fl.command(payload, upload=upload))
    return data


def signed(counter: int, command: str, **fields: Any) -> bytes:
    return sign(KEY, make_body(Config().float_id, counter, command, **fields))


@pytest.mark.parametrize(
    "payload",
    [
        b"[" * 100_000,
        b'{"body": "{}", "hmac": "\\u00e9"}',
        b'{"body": "\\ud800", "hmac": "00"}',
        b'{"body": "{}", "body": "{}", "hmac": "00"}',
    ],
    ids=["deep", "non-ascii-hmac", "lone-surrogate", "repeated-key"],
)
async def test_an_unreadable_envelope_is_answered_refused(payload: bytes) -> None:
    fl = link()
    sub = fl.bus.subscribe(OperatorCommand)
    data = await ask(fl, payload)
    assert data["accepted"] is False and data["reason"]
    assert fl.counters.last == 0 and len(sub) == 0


@pytest.mark.parametrize(
    ("mission", "reason"),
    [
        ("x = " + "[" * 5000 + "]" * 5000, "nested too deeply"),
        ("x = " + "{a = " * 3000 + "1" + "}" * 3000, "nested too deeply"),
        ("version = ", "malformed TOML"),
        # An integer Python will not convert: it escaped the reader, and the upload
        # got no answer at all.
        (MISSION.replace("duration_s = 600", "duration_s = 1" + "0" * 4300), "Exceeds the limit"),
    ],
    ids=["deep-array", "deep-table", "bad", "4301-digit-integer"],
)
async def test_an_unreadable_mission_upload_is_answered_refused(mission: str, reason: str) -> None:
    fl = link()
    data = await ask(fl, signed(1, "mission", mission=mission), upload=True)
    assert data["accepted"] is False and reason in data["reason"]
    assert fl.desk.pending == [] and fl.counters.last == 0


async def test_the_queue_of_uploaded_missions_is_bounded() -> None:
    fl = link()
    for n in range(1, MAX_QUEUED_MISSIONS + 1):
        assert (await ask(fl, signed(n, "mission", mission=MISSION), upload=True))["accepted"]
    full = await ask(fl, signed(100, "mission", mission=MISSION), upload=True)
    assert full["accepted"] is False and "queued already" in full["reason"]
    assert len(fl.desk.pending) == MAX_QUEUED_MISSIONS
    assert fl.counters.last == MAX_QUEUED_MISSIONS  # the refused one used up no counter
    fl.desk.take()
    later = time.monotonic() + 1.5  # past the second in which 8 commands were accepted
    fl.wall = lambda: later
    assert (await ask(fl, signed(101, "mission", mission=MISSION), upload=True))["accepted"]


async def test_a_signed_command_is_still_executed() -> None:
    fl = link()
    sub = fl.bus.subscribe(OperatorCommand)
    data = await ask(fl, signed(5, "surface"))
    assert data["accepted"] is True and data["counter"] == 5
    msg = sub.get_nowait()
    assert msg is not None and msg.command == "surface" and fl.counters.last == 5


async def test_an_uploaded_mission_is_kept_in_the_spool_and_survives_a_restart(
    tmp_path: Path,
) -> None:
    """Queued in memory only, an upload was lost when the float restarted (a crash, the
    power board's watchdog) before it ran: with a spool it is kept there first."""
    loop = asyncio.get_running_loop()
    utc = SimulatedUtcClock(loop.time, datetime(2026, 12, 17, tzinfo=UTC))
    spool = Spool(tmp_path, Config(), MissionDesk())
    assert spool.problem() is None
    fl = FloatLink(Config(), Bus(), utc, KEY, CounterStore(None), spool.desk)
    assert (await ask(fl, signed(7, "mission", mission=MISSION), upload=True))["accepted"]
    (kept,) = tmp_path.glob("upload-*.toml")
    assert kept.name == "upload-000001-zenoh-7.toml"
    assert json.loads((tmp_path / (kept.name + ".result.json")).read_text())["accepted"]
    spool.scan()
    spool.scan()  # a file is read once unchanged between two scans
    assert len(fl.desk.pending) == 1  # not queued twice

    after_restart = Spool(tmp_path, Config(), MissionDesk())
    after_restart.scan()
    after_restart.scan()
    assert after_restart.desk.pending == fl.desk.pending


async def test_a_refusal_names_the_command_it_read() -> None:
    """A verified command sent to the wrong key is refused under its own name; an
    unreadable payload is named by the key it came on."""
    fl = link()
    misrouted = await ask(fl, signed(1, "surface"), upload=True)
    assert misrouted["accepted"] is False and misrouted["command"] == "surface"
    assert misrouted["counter"] == 1 and "goes to" in misrouted["reason"]
    assert (await ask(fl, b"garbage", upload=True))["command"] == "mission"
    assert (await ask(fl, b"garbage"))["command"] == "command"


async def test_a_command_whose_counter_cannot_be_kept_is_refused_not_run(tmp_path: Path) -> None:
    """It could be replayed after a restart: not executed, and the answer says why (the
    OSError once escaped the command handler)."""
    loop = asyncio.get_running_loop()
    utc = SimulatedUtcClock(loop.time, datetime(2026, 12, 17, tzinfo=UTC))
    store = CounterStore(tmp_path / "gone" / "counter")
    fl = FloatLink(Config(), Bus(), utc, KEY, store)
    sub = fl.bus.subscribe(OperatorCommand)
    data = await ask(fl, signed(4, "surface"))
    assert data["accepted"] is False and "cannot keep its counter" in data["reason"]
    assert len(sub) == 0 and store.last == 0


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b"-5\n", "command counter -5 is outside 0..4294967295"),
        (b"4294967296\n", "command counter 4294967296 is outside 0..4294967295"),
        (b"twelve\n", "not a command counter"),
        (b"7" * 100, "larger than"),
    ],
)
def test_a_counter_file_that_cannot_be_right_is_refused_at_start(
    tmp_path: Path, content: bytes, why: str
) -> None:
    """-5 was accepted, and the daemon died at its first surface session encoding it."""
    from seabotd.errors import SeabotError

    path = tmp_path / "mt-counter"
    path.write_bytes(content)
    with pytest.raises(SeabotError, match=why):
        CounterStore(path, 2**32 - 1)


def test_a_counter_file_that_is_a_fifo_is_refused_without_waiting(tmp_path: Path) -> None:
    """A FIFO hung the start for ever (systemd would time it out, and again)."""
    import os

    from seabotd.errors import SeabotError

    path = tmp_path / "mt-counter"
    os.mkfifo(path)
    with pytest.raises(SeabotError, match="not a regular file"):
        CounterStore(path)
    assert CounterStore(tmp_path / "none-yet").last == 0


async def test_a_huge_envelope_with_a_repeated_key_is_refused_unread() -> None:
    """30 000 keys, the last repeated, under the size cap: refused as malformed, nothing
    interpreted (the repeated-key search is linear; it was quadratic: 12 s on the loop)."""
    fl = link()
    keys = ",".join(f'"{k:x}":0' for k in range(25_000))
    payload = ("{" + keys + ',"61a7":0}').encode()
    assert len(payload) < 256 * 1024
    data = await ask(fl, payload)
    assert data["accepted"] is False
    assert data["reason"] == "malformed: not a JSON envelope (key '61a7' is repeated)"


class _Query:
    def __init__(self) -> None:
        self.key_expr = "seabot/seabot1/command"
        self.payload = None
        self.replies: list[bytes] = []
        self.dropped = False

    def reply(self, key: str, payload: bytes) -> None:
        self.replies.append(payload)

    def drop(self) -> None:
        self.dropped = True


async def test_a_flood_of_queries_is_turned_away_before_it_reaches_the_loop() -> None:
    """Queries arrive on Zenoh's thread: beyond MAX_PENDING_QUERIES waiting at once, a
    command is answered busy there and then (never executed), the others dropped; the
    loop sees no more than the bound, and room comes back as answers go out."""
    from seabotd.net.link import MAX_PENDING_QUERIES

    fl = link()
    loop = asyncio.get_running_loop()
    queries = [_Query() for _ in range(MAX_PENDING_QUERIES + 5)]
    # All at once, before the loop takes any (as from Zenoh's thread while it is busy).
    for q in queries:
        fl._queried(loop, "command", q)
    state = _Query()
    fl._queried(loop, "state", state)
    turned = [q for q in queries if q.replies]
    assert len(turned) == 5 and fl.turned_away == 6
    for q in turned:
        data = json.loads(q.replies[0])
        assert data["accepted"] is False and data["reason"].startswith("busy: ")
        assert q.dropped
    assert state.replies == [] and state.dropped
    while fl._pending:
        await asyncio.sleep(0)
    # Every one let in was answered (refused: no payload), and the room is back.
    assert all(len(q.replies) == 1 for q in queries)
    late = _Query()
    fl._queried(loop, "command", late)
    while fl._pending:
        await asyncio.sleep(0)
    assert "busy" not in json.loads(late.replies[0])["reason"]


async def test_a_burst_of_commands_is_refused_beyond_what_is_carried_out() -> None:
    """Accepted means carried out: the tasks take their orders from bounded queues about
    once a second, so beyond MAX_COMMANDS_PER_S accepted in a second the float answers
    busy (an `abort` among 400 `set`s was answered accepted, then dropped)."""
    from seabotd.net.link import MAX_COMMANDS_PER_S

    fl = link()
    sub = fl.bus.subscribe(OperatorCommand, maxsize=64)
    now = [1000.0]
    fl.wall = lambda: now[0]
    answers = [
        await ask(fl, signed(n, "set", key="safety.max_humidity_pct", value=80.0))
        for n in range(1, MAX_COMMANDS_PER_S + 3)
    ]
    assert [a["accepted"] for a in answers] == [True] * MAX_COMMANDS_PER_S + [False, False]
    assert all(a["reason"].startswith("busy: ") for a in answers[MAX_COMMANDS_PER_S:])
    assert len(sub.drain()) == MAX_COMMANDS_PER_S
    assert fl.counters.last == MAX_COMMANDS_PER_S  # the refused ones used up no counter
    now[0] += 1.01
    abort = await ask(fl, signed(100, "abort"))
    assert abort["accepted"] and [c.command for c in sub.drain()] == ["abort"]


async def test_a_set_over_zenoh_holds_for_the_missions_that_follow() -> None:
    fl = link()
    assert (await ask(fl, signed(1, "set", key="safety.max_humidity_pct", value=90.0)))["accepted"]
    assert fl.desk.overrides == {"safety.max_humidity_pct": 90.0}


@pytest.mark.parametrize(
    ("key", "value", "reading"),
    [
        ("safety.max_internal_pressure_pa", 10_000.0, "the hull reads 70000 Pa now"),
        ("safety.max_humidity_pct", 20.0, "the hull reads 31.0 % humidity now"),
        ("safety.min_pack_v", 12.6, "the highest pack reads 12.50 V now"),
    ],
)
async def test_a_limit_the_live_reading_already_passes_is_refused(
    key: str, value: float, reading: str
) -> None:
    """Within its bounds, a hull pressure limit of 10 000 Pa over a hull at 70 000
    latched a false leak at once, and the mission failed, 'leak'."""
    from seabotd.messages import BatteryState, InternalSample

    fl = link()
    fl.bus.publish(InternalSample(1.0, 70_000.0, 20.0, 31.0))
    fl.bus.publish(BatteryState(1.0, 12.4, 12.3, 11.2, 12.5, 11.2, 200.0))
    sub = fl.bus.subscribe(OperatorCommand)
    out = await ask(fl, signed(1, "set", key=key, value=value))
    assert out["accepted"] is False and reading in out["reason"], out
    assert "would go off at once" in out["reason"]
    assert fl.desk.overrides == {} and len(sub) == 0 and fl.counters.last == 0
    # Judged as the alarms are: strictly, and the battery's on its highest pack (a
    # limit above the lowest pack but below the highest never trips it).
    kept = {"safety.max_internal_pressure_pa": 70_000.0, "safety.max_humidity_pct": 31.0}
    ok = await ask(fl, signed(2, "set", key=key, value=kept.get(key, 12.0)))
    assert ok["accepted"], ok


async def test_a_refusal_of_a_signed_command_names_the_command() -> None:
    """Once the envelope is verified, a refusal says which command it refuses (it said
    "command" for a replayed or out-of-bounds one)."""
    fl = link()
    assert (await ask(fl, signed(5, "ping")))["accepted"]
    replayed = await ask(fl, signed(5, "abort"))
    assert replayed["accepted"] is False and replayed["command"] == "abort"
    out = await ask(fl, signed(6, "set", key="safety.max_humidity_pct", value=500.0))
    assert out["accepted"] is False and out["command"] == "set"


async def test_a_timestamp_counter_far_ahead_of_the_float_is_refused() -> None:
    """A counter of microseconds since 1970 a day ahead of the float's (synchronised)
    clock would refuse every command after it, for good: it is refused itself. Small
    counters (set by hand) and timestamps near the float's time are taken."""
    fl = link()
    now_us = fl.utc.utc_ns(asyncio.get_running_loop().time()) // 1000
    ahead = await ask(fl, signed(now_us + 2 * 86_400 * 10**6, "ping"))
    assert ahead["accepted"] is False and "more than a day ahead" in ahead["reason"]
    assert fl.counters.last == 0
    assert (await ask(fl, signed(17, "ping")))["accepted"]
    assert (await ask(fl, signed(now_us + 3600 * 10**6, "ping")))["accepted"]


def test_the_config_queryable_hides_every_key_and_counter_file() -> None:
    """Anyone on the network may ask for the configuration: the paths of the command and
    Iridium keys and counters are hidden (those of [iridium] were shown)."""
    from seabotd.net.link import _hidden

    cfg = Config.model_validate(
        {
            "commands": {"key_file": "/etc/seabotd/k", "counter_file": "/var/lib/c"},
            "iridium": {"key_file": "/etc/seabotd/mt.key", "counter_file": "/var/lib/mt"},
        }
    )
    shown = _hidden(cfg.model_dump(mode="json"))
    assert shown["commands"]["key_file"] == shown["commands"]["counter_file"] == "<hidden>"
    assert shown["iridium"]["key_file"] == shown["iridium"]["counter_file"] == "<hidden>"
    assert shown["iridium"]["enabled"] == cfg.iridium.enabled
    assert "/etc/seabotd" not in json.dumps(shown)


async def test_the_state_keeps_the_last_position_under_water() -> None:
    from seabotd.messages import GnssFix

    fl = link()
    up = GnssFix(40.0, "", 48.2, -3.0, 1, 9, 0.9, 0.1, 90.0)
    down = GnssFix(99.0, "", float("nan"), float("nan"), 0, 0, float("nan"), 0.0, 0.0)
    fl.publish_batch([up], 0.0)
    fl.publish_batch([down], 1.0)
    state = json.loads(fl.state())
    assert state["last_position"]["lat_deg"] == 48.2
    assert state["last_position"]["time_s"] == 40.0
