"""The shore tools' bad input, unreachable endpoints, and the watch table's rows."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from seabotd.keys import write_new_key
from seabotd.shore import CONFLICT, float_row, format_table, is_answer, shore_main, survey


def one_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.fixture
def key(tmp_path: Path) -> Path:
    path = tmp_path / "k.key"
    write_new_key(path)
    return path


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["command", "f1", "set", "piston.mode=1"], "'piston.mode' cannot be set"),
        (["command", "f1", "set", "safety.min_pack_v=nan"], "not a finite number"),
        (["command", "f1", "set", "safety.min_pack_v=ten"], "not a number"),
        (["command", "f1", "set"], "set needs KEY=VALUE"),
        (["command", "f1", "ping", "extra"], "ping takes no argument"),
        (["command", "f1", "sleep", "9999-12-31T23:59:59-01:00"], "out of range in UTC"),
        (["command", "f1", "sleep", "0001-01-01T00:00:00+01:00"], "out of range in UTC"),
    ],
)
def test_bad_commands_are_one_line_and_exit_2(
    argv: list[str], message: str, key: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert shore_main([*argv, "--key-file", str(key)]) == 2
    assert message in one_error(capsys)


def test_a_missing_key_file_and_a_bad_mission_are_exit_2(
    tmp_path: Path, key: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert shore_main(["command", "f1", "ping", "--key-file", str(tmp_path / "nope")]) == 2
    assert "no such file" in one_error(capsys)
    bad = tmp_path / "m.toml"
    bad.write_text("version = 1\n[[waypoint]]\ndepth_m = -3\nduration_s = 60\n")
    assert shore_main(["mission", "upload", str(bad), "--float", "f1", "--key-file", str(key)]) == 2
    assert "depth_m" in one_error(capsys)


def test_keygen_never_overwrites(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "new.key"
    assert shore_main(["keygen", str(path)]) == 0
    first = path.read_text()
    capsys.readouterr()
    assert shore_main(["keygen", str(path)]) == 2
    assert "exists already" in one_error(capsys)
    assert path.read_text() == first


def test_an_unreachable_router_is_exit_1(key: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["command", "f1", "ping", "--key-file", str(key), "--connect", "tcp/127.0.0.1:1"]
    assert shore_main(argv) == 1
    line = one_error(capsys)
    assert line.startswith("seabotd: error: cannot reach tcp/127.0.0.1:1")
    assert ".rs:" not in line  # zenoh's source location is left out


def test_a_row_from_a_state_and_from_nothing() -> None:
    state = {
        "float_id": "f1",
        "time_s": 100.0,
        "utc": "2026-12-17T06:00:00Z",
        "topics": {
            "depth_estimate": {"depth_m": 4.2},
            "depth_setpoint": {"depth_m": 5.0, "phase": "dive", "waypoint": 1},
            "safety_status": {"emergency": True, "reason": "leak: humidity 80 %"},
            "battery_state": {"lowest_v": 11.9, "remaining_wh": 100.0},
            "gnss_fix": {"time_s": 40.0, "fix_quality": 1, "lat_deg": 48.2, "lon_deg": -3.0},
        },
    }
    row = float_row(state)
    assert row["depth_m"] == 4.2 and row["phase"] == "dive" and row["waypoint"] == 1
    assert row["safety"] == "EMERGENCY: leak: humidity 80 %"
    assert row["fix_age_s"] == 60.0 and row["lat_deg"] == 48.2
    empty = float_row({"float_id": "f2"})
    assert empty["depth_m"] is None and empty["safety"] is None
    nan = float_row({"float_id": "f3", "topics": {"depth_estimate": {"depth_m": math.nan}}})
    assert nan["depth_m"] is None
    table = format_table([row, empty]).splitlines()
    assert table[0].startswith("float") and table[1].startswith("f1") and "4.20" in table[1]
    assert format_table([]).endswith("(no float seen yet)")


def test_a_row_under_water_shows_the_last_position_and_its_age() -> None:
    """Under water the latest fix has no position: the row showed no position and that
    fix's age (0.25 s). It shows the last position the float had, and how old it is."""
    under = {"time_s": 99.75, "fix_quality": 0, "lat_deg": None, "lon_deg": None}
    last = {"time_s": 40.0, "fix_quality": 1, "lat_deg": 48.2, "lon_deg": -3.0}
    state = {"float_id": "f1", "time_s": 100.0, "topics": {"gnss_fix": under}}
    row = float_row({**state, "last_position": last})
    assert row["lat_deg"] == 48.2 and row["fix_age_s"] == 60.0
    row = float_row(state)  # an older float, without last_position
    assert row["lat_deg"] is None and row["fix_age_s"] is None


def test_a_row_from_garbage_is_a_row_of_nothing() -> None:
    """What one misbehaving node answers must not break the watch of every float."""
    for state in (
        {"float_id": "f1", "topics": [1]},
        {"float_id": "f1", "topics": "x", "time_s": 10**400},
        {"float_id": "f1", "topics": {"depth_estimate": {"depth_m": 10**400}}},
        {"float_id": "f1", "topics": {"depth_estimate": {"depth_m": True}}},
        {"float_id": "f1", "topics": {"gnss_fix": {"fix_quality": 1, "lat_deg": "north"}}},
    ):
        row = float_row(state)
        assert row["float_id"] == "f1"
        assert row["depth_m"] is None and row["lat_deg"] is None and row["fix_age_s"] is None
        format_table([row])


def _reply(key: str, payload: bytes) -> Any:
    sample = SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: payload))
    return SimpleNamespace(ok=sample)


class _Session:
    """What `survey` asks of a Zenoh session: liveliness tokens, then the state replies
    (each reply advancing a fake clock by `step_s`)."""

    def __init__(self, alive: list[str], replies: list[Any], clock: list[float], step_s: float):
        self._alive, self._replies, self._clock, self._step = alive, replies, clock, step_s

    def liveliness(self) -> Any:
        tokens = [_reply(f"seabot/{fid}/alive", b"") for fid in self._alive]
        return SimpleNamespace(get=lambda key, timeout: iter(tokens))

    def get(self, key: str, **kwargs: Any) -> Any:
        for reply in self._replies:
            self._clock[0] += self._step
            yield reply


def _state(fid: str, depth: float) -> bytes:
    return json.dumps({"float_id": fid, "topics": {"depth_estimate": {"depth_m": depth}}}).encode()


def test_the_watch_trusts_no_answer_for_another_float_and_says_when_two_disagree() -> None:
    """A node answering on `seabot/*/state`: a state naming another float than its key,
    an oversized one, a flood of replies past the wait; and a second, different state for
    f1. The watch keeps its rows, marks f1's conflict and stops reading at the wait."""
    clock = [0.0]
    replies = [
        _reply("seabot/f1/state", _state("f1", 5.0)),
        _reply("seabot/f2/state", _state("f1", 40.0)),  # on f2's key, naming f1
        _reply("seabot/f2/state", _state("f2", 3.0)),
        _reply("seabot/f2/state", b" " * (2 << 20)),  # 2 MiB: no float's state
        _reply("seabot/f1/state", _state("f1", 45.0)),  # a second node answering for f1
        *(_reply("seabot/f3/state", _state("f3", 1.0)) for _ in range(100)),
    ]
    session = _Session(["f1", "f2", "f3"], replies, clock, step_s=0.1)
    rows = {r["float_id"]: r for r in survey(session, 2.0, clock=lambda: clock[0])}
    assert rows["f1"]["safety"] == CONFLICT
    assert rows["f1"]["depth_m"] is None and rows["f1"]["phase"] is None  # neither answer
    assert rows["f2"]["depth_m"] == 3.0 and rows["f2"]["safety"] is None
    assert clock[0] <= 2.2  # stopped reading the flood at the wait
    same = [_reply("seabot/f1/state", _state("f1", 5.0))] * 2  # one float heard twice
    rows = {r["float_id"]: r for r in survey(_Session(["f1"], same, [0.0], 0.0), 2.0)}
    assert rows["f1"]["safety"] is None


def test_only_the_floats_answer_to_this_counter_is_its_answer() -> None:
    good = {"float_id": "f1", "command": "ping", "counter": 7, "accepted": True, "reason": ""}
    assert is_answer(good, "f1", 7)
    refusal = {**good, "counter": None, "accepted": False, "reason": "malformed"}
    assert is_answer(refusal, "f1", 7)
    for bad in (
        {"accepted": True},
        {**good, "float_id": "f2"},
        {**good, "counter": 6},
        {**good, "counter": None},  # an acceptance always names the counter it took
        {**good, "counter": True},
        {**good, "accepted": "yes"},
        {**good, "accepted": None},
        [good],
        None,
    ):
        assert not is_answer(bad, "f1", 7), bad


@pytest.mark.parametrize("float_id", ["", "f1/", "a#b", "*", "x" * 65])
def test_a_float_id_that_is_no_key_expression_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], float_id: str
) -> None:
    key = tmp_path / "key"
    write_new_key(key)
    mission = tmp_path / "m.toml"
    mission.write_text("version = 1\n[[waypoint]]\ndepth_m = 2.0\nduration_s = 600\n")
    for argv in (
        ["command", float_id, "ping", "--key-file", str(key)],
        ["mission", "upload", str(mission), "--float", float_id, "--key-file", str(key)],
    ):
        with pytest.raises(SystemExit) as usage:  # argparse's usage error
            shore_main(argv)
        assert usage.value.code == 2
    err = capsys.readouterr().err
    assert "is not a float id" in err and "Traceback" not in err


def test_a_key_file_that_is_a_fifo_is_refused_not_waited_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import os

    fifo = tmp_path / "key"
    os.mkfifo(fifo)
    assert shore_main(["command", "f1", "ping", "--key-file", str(fifo)]) == 2
    assert "not a regular file, not a key file" in capsys.readouterr().err


def test_a_sleep_out_of_the_power_boards_range_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    key = tmp_path / "key"
    write_new_key(key)
    for until in ("2020-01-01T00:00:00Z", "2099-01-01T00:00:00Z"):
        argv = ["command", "f1", "sleep", until, "--key-file", str(key)]
        assert shore_main([*argv, "--connect", "tcp/127.0.0.1:9"]) == 2
        assert "the power board's wake-up countdown" in capsys.readouterr().err


def test_record_names_a_directory_it_cannot_use_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    afile = tmp_path / "afile"
    afile.write_text("")
    for where in (afile, afile / "sub"):
        assert shore_main(["record", str(where), "--connect", "tcp/127.0.0.1:9"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"seabotd: error: {where}: cannot record there: ")
        assert "Traceback" not in err


def test_two_recorders_in_the_same_second_never_share_a_file(tmp_path: Path) -> None:
    from seabotd.shore import _new_record_file

    first, f1 = _new_record_file(tmp_path)
    second, f2 = _new_record_file(tmp_path)
    f1.close()
    f2.close()
    assert first != second and first.exists() and second.exists()


def test_only_an_answer_signed_with_the_key_is_the_floats() -> None:
    """Any node on the network can answer a query: the float signs its answers (a last
    field `hmac`), and the shore tools take no other (a spoofed 'accepted' or 'refused'
    was printed as the float's)."""
    from types import SimpleNamespace

    from seabotd.net.commands import answer, verify_answer
    from seabotd.shore import send

    key, other = bytes(range(32)), bytes(32)
    genuine = answer("f1", "abort", True, "", 7, key=key, time_s=1.5)
    assert verify_answer(genuine, key) and not verify_answer(genuine, other)
    assert not verify_answer(answer("f1", "abort", True, "", 7), key)
    assert not verify_answer(genuine.replace(b'"accepted":true', b'"accepted":false'), key)

    def reply(raw: bytes) -> SimpleNamespace:
        return SimpleNamespace(ok=SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: raw)))

    spoofed = [
        answer("f1", "abort", False, "SPOOFED", 7),
        answer("f1", "abort", True, "", 7, key=other),
    ]
    session = SimpleNamespace(get=lambda *a, **k: [reply(r) for r in (*spoofed, genuine)])
    data, ignored = send(session, "f1", "command", b"{}", 7, 1.0, key)
    assert ignored == 2 and data is not None and data["accepted"] is True
    session = SimpleNamespace(get=lambda *a, **k: [reply(r) for r in spoofed])
    assert send(session, "f1", "command", b"{}", 7, 1.0, key) == (None, 2)


def test_record_with_nothing_to_reach_leaves_no_empty_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert shore_main(["record", str(tmp_path), "--connect", "tcp/127.0.0.1:9"]) == 1
    assert "cannot reach tcp/127.0.0.1:9" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("endpoint", "message"),
    [
        ("foo/bar", "unknown protocol 'foo'"),
        ("tcp/127.0.0.1:99999", "port '99999' is not a number 0..65535"),
        ("udp/127.0.0.1:-1", "port '-1' is not a number 0..65535"),
        ("tcp/127.0.0.1", "no host:port"),
        ("tcp/:7447", "no host:port"),
        ("tcp/[::1:7447", "IPv6 address goes in [brackets]"),
        ("tcp127.0.0.1:7447", "is not a Zenoh endpoint"),
        ("tcp/127.0.0.1:17456?", "an empty address, ?metadata or #config part"),
        ("tcp/127.0.0.1:17447#", "an empty address, ?metadata or #config part"),
    ],
)
def test_an_endpoint_that_is_none_is_a_usage_error_for_the_tools_and_the_daemon(
    endpoint: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Static bad input, said at once in one line, exit 2: the shore tools tried to
    connect and said 'cannot reach', exit 1; the daemon took it, and warned 10 s later
    (`foo/bar`) or never (port 99999)."""
    from seabotd.cli import main
    from seabotd.config import Config, endpoint_problem

    with pytest.raises(SystemExit) as exited:  # argparse's usage error
        shore_main(["watch", "--once", "--json", "--connect", endpoint])
    assert exited.value.code == 2
    assert message in one_error(capsys)
    assert main(["--sim", "--speed", "max", "--no-log", "--connect", endpoint]) == 2
    assert message in one_error(capsys)
    with pytest.raises(Exception, match="zenoh"):
        Config.model_validate({"zenoh": {"listen": [endpoint]}})
    for good in (
        "tcp/127.0.0.1:7447",
        "tcp/[::1]:0",
        "udp/localhost:7447#iface=eth0",
        "serial//dev/ttyUSB0",
    ):
        assert endpoint_problem(good) is None, good


def test_record_on_a_full_disk_says_what_may_be_lost_and_exits_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The disk filled mid-recording: a 'cannot write' line per failed flush, then
    'mcap: ... (N messages)', exit 0, with what came meanwhile lost and not counted."""
    import contextlib
    import errno
    import io
    import time as time_module
    from types import SimpleNamespace

    import seabotd.shore as shore

    class FullAfter(io.FileIO):
        """A file on a disk that is full once it holds `limit` bytes."""

        limit = 3000

        def write(self, data: Any) -> int:
            if self.tell() + len(data) > self.limit:
                raise OSError(errno.ENOSPC, "No space left on device")
            return super().write(data)

    path = tmp_path / "shore-x.mcap"
    monkeypatch.setattr(shore, "_new_record_file", lambda d: (path, FullAfter(path, "xb")))
    monkeypatch.setattr(shore, "RECORD_FLUSH_S", 0.01)
    callbacks: list[Any] = []

    @contextlib.contextmanager
    def session(connect: Any) -> Any:
        def subscribe(key: str, cb: Any) -> Any:
            callbacks.append(cb)
            return SimpleNamespace(undeclare=lambda: None)

        yield SimpleNamespace(declare_subscriber=subscribe)

    def wait(*cleanups: Any) -> None:
        for i in range(400):
            payload = SimpleNamespace(to_bytes=lambda i=i: b'{"time_s": %d}' % i)
            callbacks[0](SimpleNamespace(key_expr="seabot/f1/depth_estimate", payload=payload))
            if i % 50 == 0:
                time_module.sleep(0.05)  # a flush between bursts
        for cleanup in cleanups:
            cleanup()

    monkeypatch.setattr(shore, "open_session", session)
    monkeypatch.setattr(shore, "_wait_for_stop", wait)
    code = shore_main(["record", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 1, (out, err)
    assert err.count("cannot write") == 1 and "No space left on device" in err  # said once
    assert "Traceback" not in err
    (line,) = out.splitlines()
    assert line.startswith(f"mcap: {path} (400 messages received, ") and "may be lost" in line
    on_disk = int(line.split(", ")[1].split(" of them")[0])
    assert 0 < on_disk < 400
    # What it says is on the disk is: the file reads that many up to its last chunk.
    from seabotd.logread import load

    assert sum(load(path, report=lambda _: None).topics.values()) >= on_disk
