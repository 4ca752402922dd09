"""The spool: missions dropped in a directory run once, refused ones are answered."""

from __future__ import annotations

import asyncio
import contextlib
import json
from pathlib import Path
from typing import Any

import pytest

from seabotd.bus import Bus
from seabotd.config import Config
from seabotd.daemon import RunResult, run_missions
from seabotd.mission.spool import Spool
from seabotd.net.link import MissionDesk
from seabotd.sim.hardware import sim_hardware
from tests.conftest import RunVirtual

GOOD = 'version = 1\nstart = "now"\n[[waypoint]]\ndepth_m = 2.0\nduration_s = 600\n'
BAD = 'version = 1\nstart = "now"\n[[waypoint]]\ndepth_m = 900.0\nduration_s = 600\n'


def serve(run_virtual: RunVirtual, spool_dir: Path, until: str) -> list[RunResult]:
    """Serve (starting idle) until `until` is in done/, then stop the daemon."""
    cfg = Config.model_validate({"iridium": {"idle_period_s": 600}})

    async def scenario() -> list[RunResult]:
        bus = Bus()
        hardware, _ = sim_hardware(cfg, None, asyncio.get_running_loop(), bus.publish)
        spool = Spool(spool_dir, cfg, MissionDesk())
        assert spool.problem() is None
        results: list[RunResult] = []

        async def daemon() -> None:
            results.extend(
                await run_missions(cfg, None, hardware=hardware, bus=bus, spool=spool, serve=True)
            )

        task = asyncio.create_task(daemon())
        for _ in range(2000):
            await asyncio.sleep(5.0)
            if (spool_dir / "done" / until).exists():
                break
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        return results

    return run_virtual(scenario())


def test_a_dropped_mission_runs_once_and_a_refused_one_is_answered(
    run_virtual: RunVirtual, tmp_path: Path
) -> None:
    spool = tmp_path / "spool"
    spool.mkdir()
    (spool / "m1.toml").write_text(GOOD)
    (spool / "bad.toml").write_text(BAD)
    (spool / ".half-written.toml").write_text("version = ")  # not moved in yet: ignored
    serve(run_virtual, spool, until="m1.toml")
    done = json.loads((spool / "done" / "m1.toml.result.json").read_text())
    assert done["accepted"] is True and done["waypoints"] == 1
    refused = json.loads((spool / "bad.toml.result.json").read_text())
    assert refused["accepted"] is False
    assert "beyond the configured limit" in refused["errors"][0]
    assert (spool / "bad.toml").exists() and not (spool / "m1.toml").exists()
    assert not (spool / ".half-written.toml.result.json").exists()

    # A restart of the daemon over the same spool dives nothing again.
    desk = MissionDesk()
    again = Spool(spool, Config(), desk)
    again.scan()
    again.scan()  # a file is read once unchanged between two scans
    assert desk.pending == []


def test_a_mission_left_running_by_a_crash_is_done_unless_resumed(tmp_path: Path) -> None:
    spool = Spool(tmp_path, Config(), MissionDesk())
    assert spool.problem() is None
    (tmp_path / "running" / "m.toml").write_text(GOOD)
    spool.finish_interrupted(resumed=True)
    assert (tmp_path / "running" / "m.toml").exists()
    spool.finish_interrupted(resumed=False)
    assert (tmp_path / "done" / "m.toml").exists()


def test_a_mission_left_running_says_how_it_ended(tmp_path: Path) -> None:
    """Its result says it: interrupted by a restart that did not resume it, or, once a
    resumed run of it is over, how that run ended (it said nothing)."""
    spool = Spool(tmp_path, Config(), MissionDesk())
    assert spool.problem() is None
    for name, failure, ended in (
        (
            "a.toml",
            False,
            {
                "ok": False,
                "failure": (
                    "interrupted by a restart (not resumed: it had ended, or not begun, "
                    "or the state could not be taken up)"
                ),
            },
        ),
        ("b.toml", None, {"ok": True, "failure": None}),
        (
            "c.toml",
            "stops never reached: 0 (2 m)",
            {"ok": False, "failure": "stops never reached: 0 (2 m)"},
        ),
    ):
        (tmp_path / "running" / name).write_text(GOOD)
        (tmp_path / "running" / f"{name}.result.json").write_text('{"accepted": true}')
        spool.finish_interrupted(resumed=False, failure=failure)
        result = json.loads((tmp_path / "done" / f"{name}.result.json").read_text())
        assert result == {"accepted": True, "ended": ended}


def test_a_file_no_check_foresaw_is_refused_and_the_spool_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A 4301-digit integer (a ValueError from inside tomllib) ended the spool's task
    for good, silently, at every restart; and any check that raises the unforeseen
    must refuse that file only, with its reason."""
    import seabotd.mission.spool as spool_module

    spool_dir = tmp_path / "spool"
    desk = MissionDesk()
    spool = Spool(spool_dir, Config(), desk)
    assert spool.problem() is None  # the directories made
    big = "version = 1\n[[waypoint]]\ndepth_m = 2.0\nduration_s = 600\nlimit_velocity_m_s = 1"
    (spool_dir / "a.toml").write_text(big + "0" * 4300 + "\n")
    (spool_dir / "b.toml").write_text(GOOD)
    spool.scan()
    spool.scan()
    a = json.loads((spool_dir / "a.toml.result.json").read_text())
    assert a["accepted"] is False and "Exceeds the limit" in a["errors"][0], a
    assert json.loads((spool_dir / "b.toml.result.json").read_text())["accepted"] is True

    def surprise(*args: object, **kwargs: object) -> None:
        raise KeyError("a check that did not foresee this")

    monkeypatch.setattr(spool_module, "parse_mission", surprise)
    (spool_dir / "c.toml").write_text(GOOD)
    spool.scan()
    spool.scan()
    c = json.loads((spool_dir / "c.toml.result.json").read_text())
    assert c["accepted"] is False and "KeyError" in c["errors"][0], c
    assert len(desk.pending) == 1  # b only


def test_a_fifo_or_a_device_in_the_spool_is_refused_and_never_blocks(tmp_path: Path) -> None:
    """A FIFO nobody writes once froze the daemon (the scan's thread blocked in open, and
    SIGTERM could not stop it); a FIFO named as a result file too."""
    import os
    import threading

    spool_dir = tmp_path / "spool"
    desk = MissionDesk()
    spool = Spool(spool_dir, Config(), desk)
    assert spool.problem() is None
    os.mkfifo(spool_dir / "a-fifo.toml")
    (spool_dir / "dev.toml").symlink_to("/dev/zero")
    (spool_dir / "m.toml").write_text(GOOD)
    os.mkfifo(spool_dir / "n.toml")
    os.mkfifo(spool_dir / "n.toml.result.json")

    def scan_twice() -> None:  # a new file is read once unchanged between two scans
        spool.scan()
        spool.scan()

    scan = threading.Thread(target=scan_twice, daemon=True)
    scan.start()
    scan.join(timeout=10.0)
    assert not scan.is_alive(), "the spool scan blocked"
    for name in ("a-fifo.toml", "dev.toml"):
        result = json.loads((spool_dir / f"{name}.result.json").read_text())
        assert result["accepted"] is False
        assert "not a regular file" in result["errors"][0], result
    assert json.loads((spool_dir / "m.toml.result.json").read_text())["accepted"] is True
    assert len(desk.pending) == 1


def test_uploads_kept_in_the_spool_keep_their_order_and_run_once(tmp_path: Path) -> None:
    """Missions from Zenoh or Iridium kept as spool files: after a restart they are queued
    again in the order they came; once started and ended they are in done/, never again."""
    import tomllib

    from seabotd.mission.model import parse_mission

    desk = MissionDesk()
    spool = Spool(tmp_path, Config(), desk)
    assert spool.problem() is None
    first = parse_mission(tomllib.loads(GOOD))
    second = parse_mission(tomllib.loads(GOOD.replace("2.0", "3.0")))
    asyncio.run(desk.queue_upload(first, "zenoh-1"))
    asyncio.run(desk.queue_upload(second, "iridium-4"))
    assert desk.pending == [first, second]
    names = sorted(p.name for p in tmp_path.glob("upload-*.toml"))
    assert names == ["upload-000001-zenoh-1.toml", "upload-000002-iridium-4.toml"]

    again = Spool(tmp_path, Config(), MissionDesk())
    again.scan()
    again.scan()  # a file is read once unchanged between two scans
    assert again.desk.pending == [first, second]

    spool.started(first)
    spool.ended(first, None)
    done = json.loads((tmp_path / "done" / (names[0] + ".result.json")).read_text())
    assert done["ended"] == {"ok": True, "failure": None}
    restarted = Spool(tmp_path, Config(), MissionDesk())
    restarted.scan()
    restarted.scan()  # a file is read once unchanged between two scans
    assert restarted.desk.pending == [second]
    asyncio.run(restarted.desk.queue_upload(first, "zenoh-2"))  # numbered after done/ too
    assert (tmp_path / "upload-000003-zenoh-2.toml").exists()


def test_a_file_still_being_written_is_read_once_whole(tmp_path: Path) -> None:
    """A mission copied straight into the spool (cp, scp: not moved in whole) was read
    half written, refused, and never read again."""
    desk = MissionDesk()
    spool = Spool(tmp_path, Config(), desk)
    assert spool.problem() is None
    path = tmp_path / "m.toml"
    path.write_text(GOOD[:20])  # the copy has begun
    spool.scan()
    assert not (tmp_path / "m.toml.result.json").exists()
    with path.open("a") as f:
        f.write(GOOD[20:])  # and goes on
    spool.scan()  # changed since the last scan: still not read
    assert not (tmp_path / "m.toml.result.json").exists()
    spool.scan()
    assert json.loads((tmp_path / "m.toml.result.json").read_text())["accepted"] is True
    assert len(desk.pending) == 1


def test_missions_queued_together_each_dive_in_turn_and_say_they_ran_as_planned(
    run_virtual: RunVirtual, tmp_path: Path
) -> None:
    """Three missions dropped in at once: each dives, in file-name order. Each queued
    mission replaced the one just begun before its start (only the last dived, the
    others "replaced" after a second at the surface), and one that ran to its end was
    recorded `"ok": false`, "replaced", when another waited."""
    spool = tmp_path / "spool"
    spool.mkdir()
    for name, depth in (("a.toml", "2.0"), ("b.toml", "2.5"), ("c.toml", "3.0")):
        (spool / name).write_text(GOOD.replace("2.0", depth))
    serve(run_virtual, spool, until="c.toml")
    for name in ("a.toml", "b.toml", "c.toml"):
        # As planned: its stop reached (else "stops never reached"), so it dived.
        result = json.loads((spool / "done" / f"{name}.result.json").read_text())
        assert result["ended"] == {"ok": True, "failure": None}, (name, result)


def _one_queued(tmp_path: Path) -> tuple[Spool, MissionDesk, Any]:
    """A spool in `tmp_path` with `a.toml` (GOOD) read and queued."""
    desk = MissionDesk()
    spool = Spool(tmp_path, Config(), desk)
    assert spool.problem() is None
    (tmp_path / "a.toml").write_text(GOOD)
    spool.scan()
    spool.scan()  # a file is read once unchanged between two scans
    (first,) = desk.pending
    return spool, desk, first


def test_a_mission_dropped_again_under_a_name_already_run_is_a_new_one(tmp_path: Path) -> None:
    """`a.toml` run, then a new `a.toml` dropped in: it was never read nor answered
    (its name stayed taken), and moving it to done/ would overwrite the first's record."""
    import tomllib

    spool, desk, first = _one_queued(tmp_path)
    spool.started(desk.take() or first)
    spool.ended(first, None)
    (tmp_path / "a.toml").write_text(GOOD.replace("2.0", "3.0"))
    spool.scan()
    spool.scan()
    assert json.loads((tmp_path / "a.toml.result.json").read_text())["accepted"] is True
    (second,) = desk.pending
    assert second == parse_mission_text(GOOD.replace("2.0", "3.0"), tomllib)
    spool.started(desk.take() or second)
    spool.ended(second, "stops never reached: 0 (3 m)")
    done = tmp_path / "done"
    assert json.loads((done / "a.toml.result.json").read_text())["ended"]["ok"] is True
    again = json.loads((done / "a-2.toml.result.json").read_text())
    assert again["ended"] == {"ok": False, "failure": "stops never reached: 0 (3 m)"}
    assert "3.0" in (done / "a-2.toml").read_text()


def parse_mission_text(text: str, tomllib: object) -> object:
    from seabotd.mission.model import parse_mission

    return parse_mission(tomllib.loads(text))  # type: ignore[attr-defined]


def test_a_symbolic_link_in_the_spool_is_refused(tmp_path: Path) -> None:
    """Only the spool's own files: a link to a mission elsewhere was run (the link
    moved to done/, the file left), and one to /etc/passwd read and quoted back."""
    outside = tmp_path / "elsewhere.toml"
    outside.write_text(GOOD)
    spool_dir = tmp_path / "spool"
    desk = MissionDesk()
    spool = Spool(spool_dir, Config(), desk)
    assert spool.problem() is None
    (spool_dir / "link.toml").symlink_to(outside)
    (spool_dir / "passwd.toml").symlink_to("/etc/passwd")
    spool.scan()
    spool.scan()
    assert desk.pending == []
    for name in ("link.toml", "passwd.toml"):
        result = json.loads((spool_dir / f"{name}.result.json").read_text())
        assert result["accepted"] is False
        assert "symbolic link" in result["errors"][0], result
        assert "root:" not in json.dumps(result)  # nothing of /etc/passwd quoted


def test_a_mission_waiting_on_a_latch_dives_once_the_latch_is_cleared(
    run_virtual: RunVirtual, tmp_path: Path
) -> None:
    """Latched (a damaged state), serving, a mission waiting in the spool; a signed
    clear-emergency: the next run took its latch from the state's last checkpoint, from
    before the clear, and refused the mission, 'an emergency is latched'."""
    from seabotd.messages import OperatorCommand, SafetyStatus
    from seabotd.state import FloatState, StateFile

    cfg = Config.model_validate({"iridium": {"idle_period_s": 600}})
    spool_dir, state_dir = tmp_path / "spool", tmp_path / "state"
    state_dir.mkdir()
    cause = "the float's state cannot be taken up (test)"
    file = StateFile(state_dir)
    file.save(FloatState(emergency=cause))

    async def scenario() -> None:
        bus = Bus()
        hardware, _ = sim_hardware(cfg, None, asyncio.get_running_loop(), bus.publish)
        spool = Spool(spool_dir, cfg, MissionDesk())
        assert spool.problem() is None
        (spool_dir / "m1.toml").write_text(GOOD)
        task = asyncio.create_task(
            run_missions(
                cfg,
                None,
                hardware=hardware,
                bus=bus,
                spool=spool,
                serve=True,
                state=file,
                latched=cause,
            )
        )
        for _ in range(100):
            await asyncio.sleep(5.0)
            status = bus.latest(SafetyStatus)
            if status is not None and status.emergency and status.surfaced:
                break
        bus.publish(
            OperatorCommand(
                asyncio.get_running_loop().time(), "clear-emergency", "", float("nan"), 1, "zenoh"
            )
        )
        for _ in range(2000):
            await asyncio.sleep(5.0)
            if (spool_dir / "done" / "m1.toml").exists():
                break
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    run_virtual(scenario())
    result = json.loads((spool_dir / "done" / "m1.toml.result.json").read_text())
    assert result["ended"] == {"ok": True, "failure": None}, result


def test_a_long_check_in_the_scan_never_holds_the_loops_calls(tmp_path: Path) -> None:
    """`started` (called on the loop at each mission's start) waited for the scan's lock
    while the scan checked missions in its thread: 14 s of a stalled daemon behind eight
    long missions. And a stop waited for the whole scan."""
    import threading
    import tomllib

    from seabotd.mission.model import parse_mission

    spool, desk, first = _one_queued(tmp_path)
    for name in ("b.toml", "c.toml"):
        (tmp_path / name).write_text(GOOD.replace("2.0", "3.0"))
    spool.scan()  # seen once: checked at the next scan
    inside, release = threading.Event(), threading.Event()
    check = spool._check

    def slow_check(path: Path) -> Any:
        inside.set()
        release.wait(30.0)
        return check(path)

    spool._check = slow_check  # type: ignore[method-assign]
    scan = threading.Thread(target=spool.scan, daemon=True)
    scan.start()
    assert inside.wait(10.0)
    loop_call = threading.Thread(target=spool.started, args=(first,), daemon=True)
    loop_call.start()
    loop_call.join(5.0)
    assert not loop_call.is_alive(), "started() waited for the scan's check"
    assert (tmp_path / "running" / "a.toml").exists()
    spool.stop()
    release.set()
    scan.join(10.0)
    assert not scan.is_alive()
    assert len(desk.pending) == 2  # a, and b (its check was under way); not c: stopped
    assert parse_mission(tomllib.loads(GOOD)) == first


def test_a_mission_in_running_is_judged_by_the_state_the_last_process_left(
    tmp_path: Path,
) -> None:
    """kill -9 right after b moved to running/, before its state was written: b was put
    in done/ 'interrupted', never dived. kill -9 just after a ended as planned, its
    state saying so: a was recorded `"ok": false`, 'interrupted'."""
    import tomllib

    from seabotd.mission.model import format_mission, parse_mission
    from seabotd.state import FloatState, mission_digest

    spool = Spool(tmp_path, Config(), MissionDesk())
    assert spool.problem() is None
    a_text, b_text = GOOD, GOOD.replace("2.0", "3.0")
    for name, text in (("a.toml", a_text), ("b.toml", b_text)):
        (tmp_path / "running" / name).write_text(text)
        (tmp_path / "running" / f"{name}.result.json").write_text('{"accepted": true}')
    a_digest = mission_digest(format_mission(parse_mission(tomllib.loads(a_text))))
    spool.finish_interrupted(
        resumed=False, state=FloatState(origin_sha256=a_digest, done=True, failure="")
    )
    done = json.loads((tmp_path / "done" / "a.toml.result.json").read_text())
    assert done["ended"] == {"ok": True, "failure": None}
    assert (tmp_path / "b.toml").read_text() == b_text  # back in the spool
    assert not (tmp_path / "done" / "b.toml").exists()
    spool.scan()
    spool.scan()
    assert [w.depth_m for m in spool.desk.pending for w in m.waypoint] == [3.0]
