"""kill -9 mid-stop and a restart with the same --state-dir: the same waypoint on its UTC
schedule, the simulated float where it was, the stops still held; a finished mission
is not dived again; a latched emergency survives the restart."""

from __future__ import annotations

import contextlib
import json
import re
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from seabotd.logfiles import run_files
from seabotd.recorder import read_messages

MISSION = """version = 1
start = "now"
[[waypoint]]
depth_m = 2.0
duration_s = 600
[[waypoint]]
depth_m = 4.0
duration_s = 600
"""
SEABOTD = [sys.executable, "-m", "seabotd.cli", "--sim", "--no-progress"]


def seabotd(speed: str, state_dir: Path, *more: str | Path) -> list[str]:
    """The simulated daemon's command line at `speed` on `state_dir`, then `more`."""
    return [*SEABOTD, "--speed", speed, "--state-dir", str(state_dir), *map(str, more)]


def runs(log_dir: Path) -> list[list[tuple[int, float]]]:
    """(UTC ns, true depth) of each run in `log_dir` (its files in order), run by run."""
    out = []
    for first in sorted(log_dir.glob("*-0001.mcap")):
        run: list[tuple[int, float]] = []
        for path in run_files(first):
            for topic, t_ns, msg in read_messages(path):
                if topic.endswith("/sim/truth"):
                    run.append((t_ns, msg["depth_m"]))
        out.append(sorted(run))
    return out


def truth(log_dir: Path) -> list[tuple[int, float]]:
    return sorted(p for run in runs(log_dir) for p in run)


def test_kill_9_mid_stop_resumes_the_same_waypoint(tmp_path: Path) -> None:
    mission, state_dir, logs = tmp_path / "m.toml", tmp_path / "state", tmp_path / "logs"
    mission.write_text(MISSION)
    argv = seabotd("20", state_dir, "--mission", mission, "--log-dir", logs)
    first = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    state: dict[str, object] = {}
    while time.monotonic() < deadline:  # until it holds the first stop for a while
        time.sleep(0.5)
        path = state_dir / "state.json"
        if path.exists():
            state = json.loads(path.read_text())
            world = state.get("world") or {}
            if state.get("waypoint") == 0 and abs(float(world.get("z_m", 0.0)) - 2.0) < 0.05:
                break
    time.sleep(3.0)
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=10)
    # Say why when the first run never held its stop (it ended, or it was too slow).
    assert (state_dir / "state.json").exists(), (first.returncode, first.stderr.read())
    killed = json.loads((state_dir / "state.json").read_text())
    assert killed["done"] is False and killed["waypoint"] == 0
    assert abs(killed["world"]["z_m"] - 2.0) < 0.05

    second = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stderr
    assert "resuming the unfinished mission" in second.stderr
    assert "the board kept its reference" in second.stderr
    assert re.search(r"resumed at (1\.9\d|2\.0\d) m", second.stderr), second.stderr
    # Continuous across the restart: the killed run's last recorded depth (its log is
    # recovered at the second start) and the resumed run's first, and no dip in between.
    killed_run, resumed_run = runs(logs)
    (t_last, z_last), (t_first, z_first) = killed_run[-1], resumed_run[0]
    # The simulated world goes on from its last checkpoint (written every second of
    # simulated time, at most every 0.2 s of wall time: 4 s at --speed 20), which may be
    # a little older than the last message the killed run's log kept.
    assert -5e9 < t_first - t_last < 60e9
    assert abs(z_first - z_last) < 0.5
    assert min(d for _, d in resumed_run[:100]) > 1.5
    # The stop the restart cut is still held; every later stop as well as ever
    # (overshoot and RMS in cm, over the second half of each stop).
    rows = [line.split() for line in second.stdout.splitlines() if re.match(r"\s+\d+\s+\d", line)]
    assert [r[1] for r in rows] == ["2.00", "4.00"]
    cut, later = rows[0], rows[1:]
    assert float(cut[3]) <= 1.0 and float(cut[4]) <= 2.0, cut
    for row in later:
        assert float(row[3]) <= 1.0 and float(row[4]) <= 0.5, row
    done = json.loads((state_dir / "state.json").read_text())
    assert done["done"] is True

    third = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert third.returncode == 0
    assert "run to its end already" in third.stderr and "mcap:" not in third.stdout


def test_a_latched_emergency_survives_a_restart(tmp_path: Path) -> None:
    state_dir, logs = tmp_path / "state", tmp_path / "logs"
    state_dir.mkdir()
    (state_dir / "state.json").write_text(
        json.dumps({"version": 1, "done": True, "emergency": "leak: humidity 81 % above 70 %"})
    )
    mission = tmp_path / "m.toml"
    mission.write_text(MISSION)
    out = subprocess.run(
        seabotd("max", state_dir, "--mission", mission, "--log-dir", logs),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 1
    assert "emergency still latched from before the restart" in out.stderr
    # The pre-dive checks refuse the mission: it never dives.
    assert (
        "mission failed: refused before the dive: an emergency is latched "
        "(leak: humidity 81 % above 70 %)" in out.stderr
    )
    phases = [
        msg["phase"]
        for first in sorted(logs.glob("*-0001.mcap"))
        for path in run_files(first)
        for topic, _, msg in read_messages(path)
        if topic.endswith("/depth_setpoint")
    ]
    assert "dive" not in phases, phases  # refused at once: maybe no setpoint at all
    assert "no stop table: the mission never dived" in out.stdout
    assert "overshoot" not in out.stdout
    assert all(d < 0.3 for _, d in truth(logs))
    assert json.loads((state_dir / "state.json").read_text())["emergency"].startswith("leak")
    # A refused mission never began: asked again, it is checked again (and refused again),
    # neither resumed without its checks nor taken for one "run to its end already".
    again = subprocess.run(
        seabotd("max", state_dir, "--mission", mission, "--no-log"),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert again.returncode == 1, again.stderr
    assert "refused before the dive: an emergency is latched" in again.stderr
    assert "run to its end already" not in again.stderr and "resuming" not in again.stderr


@pytest.mark.parametrize(
    "damage",
    [
        b"{half a state",
        b"",
        b"{}",
        b'{"version": 1, "mission_toml": "x", "mission_sha256": "0", "done": false}',
    ],
)
def test_a_damaged_state_is_set_aside_and_the_float_stays_up_latched(
    tmp_path: Path, damage: bytes
) -> None:
    """A state that cannot be taken up made every start exit 2: on the float, systemd
    restarted it into the same refusal for ever (only the piston board's watchdog would
    bring it up; no report, no serving). It starts, says so in one line, keeps the file
    aside, and dives nothing until a signed clear-emergency: the latch is kept in the
    new state, so the next start stays up too."""
    (tmp_path / "state.json").write_bytes(damage)
    argv = [*SEABOTD, "--speed", "max", "--no-log", "--no-progress", "--state-dir", str(tmp_path)]
    for attempt in range(2):
        out = subprocess.run(argv, capture_output=True, text=True, timeout=60)
        assert out.returncode == 1, out.stderr
        assert "Traceback" not in out.stderr
        assert "refused before the dive: an emergency is latched" in out.stderr
        assert "the float's state cannot be taken up" in out.stderr
        if attempt == 0:
            warning = out.stderr.splitlines()[0]
            assert warning.startswith("seabotd: warning: the float's state cannot be taken up")
            assert "set aside as" in warning and "no dive until a signed clear-emergency" in warning
    assert (tmp_path / "state.json.damaged").read_bytes() == damage
    assert json.loads((tmp_path / "state.json").read_text())["emergency"]


def test_a_failed_mission_asked_again_is_not_dived_and_exits_1(tmp_path: Path) -> None:
    """A mission that ended in an emergency, asked again with the same state: "run to
    its end already", exit 0, as if it had gone as planned (and, serving, the latch
    was dropped)."""
    cfg = tmp_path / "jam.toml"
    cfg.write_text('[sim]\nfaults = [{device = "piston", kind = "jam", start_s = 200.0}]\n')
    state = tmp_path / "state"
    argv = [*SEABOTD, "--speed", "max", "--no-log", "--no-progress", "--state-dir", str(state)]
    first = subprocess.run(
        [*argv, "--config", str(cfg)], capture_output=True, text=True, timeout=120
    )
    assert first.returncode == 1 and "piston jam" in first.stderr, first.stderr
    again = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert again.returncode == 1, again.stderr
    (line,) = [x for x in again.stderr.splitlines() if "run to its end already" in x]
    assert "and failed: piston jam" in line


def test_a_spooled_mission_killed_mid_dive_is_resumed_once_then_done(tmp_path: Path) -> None:
    state_dir, logs = tmp_path / "state", tmp_path / "logs"
    spool = state_dir / "spool"
    argv = seabotd("50", state_dir, "--serve", "--log-dir", logs)
    first = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not spool.is_dir() and time.monotonic() < deadline:
            time.sleep(0.2)
        staged = tmp_path / "m1.toml"
        staged.write_text(MISSION)
        staged.rename(spool / "m1.toml")  # moved in atomically
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            time.sleep(0.5)
            path = state_dir / "state.json"
            if (spool / "running" / "m1.toml").exists() and path.exists():
                state = json.loads(path.read_text())
                if state.get("phase") == "dive" and float(state["world"]["z_m"]) > 1.0:
                    break
        else:
            raise AssertionError("the spooled mission never dived")
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
    second = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (spool / "done" / "m1.toml").exists():
            assert time.monotonic() < deadline, "the resumed mission never ended"
            time.sleep(0.5)
    finally:
        second.send_signal(signal.SIGTERM)
        _, err = second.communicate(timeout=30)
    assert "resuming the unfinished mission" in err
    assert second.returncode == 143
    assert not (spool / "running" / "m1.toml").exists()
    assert json.loads((spool / "done" / "m1.toml.result.json").read_text())["accepted"]
    # Taken up where it was (one run starts deep: the resumed one) and never dived
    # again: every run after it stays at the surface.
    logged = [r for r in runs(logs) if r]
    starts = [r[0][1] for r in logged]
    assert sum(z > 1.0 for z in starts) == 1, starts
    resumed = next(i for i, z in enumerate(starts) if z > 1.0)
    assert all(max(z for _, z in r) < 0.5 for r in logged[resumed + 1 :])


def _state_with(tmp_path: Path, text: str, **fields: object) -> Path:
    """A state directory holding an unfinished mission (as a kill -9 leaves it)."""
    from dataclasses import replace

    from seabotd.state import FloatState, encode, mission_digest

    state = FloatState(
        mission_sha256=mission_digest(text),
        mission_toml=text,
        start_utc="2026-12-17T06:00:00Z",
        waypoint=0,
        phase="dive",
        surface_pa=101_325.0,
    )
    state_dir = tmp_path / "state"
    state_dir.mkdir()
    (state_dir / "state.json").write_bytes(encode(replace(state, **fields)))
    return state_dir


@pytest.mark.parametrize(
    ("mission_toml", "fields", "message"),
    [
        (MISSION, {"mission_toml": MISSION.replace("4.0", "40.0")}, "does not match its digest"),
        (MISSION.replace("4.0", "300.0"), {}, "beyond the configured limit of 50 m"),
        ("garbage = [", {}, "malformed TOML"),
        (MISSION, {"surface_pa": -5.0}, "surface_pa -5 Pa is no surface pressure"),
        (MISSION, {"waypoint": 7}, "waypoint 7 is not one of the mission's 2"),
        (MISSION, {"reached": [0, 7]}, "a reached stop is not the mission's"),
        (MISSION, {"reached": [-1]}, "reached is not a list of waypoint indices"),
    ],
    ids=[
        "tampered",
        "beyond-the-limits",
        "not-toml",
        "surface-pressure",
        "waypoint",
        "reached",
        "reached-negative",
    ],
)
def test_a_damaged_unfinished_mission_is_refused_never_dived(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    mission_toml: str,
    fields: dict[str, object],
    message: str,
) -> None:
    from seabotd.cli import main

    state_dir = _state_with(tmp_path, mission_toml, **fields)
    code = main(["--sim", "--speed", "max", "--no-log", "--state-dir", str(state_dir)])
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    # Started, to stay at the surface latched (exit 2 kept a float restarted by
    # systemd from ever coming back): refused before any dive.
    assert code == 1, err
    assert err[0].startswith("seabotd: warning: the float's state cannot be taken up"), err
    assert message in err[0], err
    assert "refused before the dive: an emergency is latched" in captured.err
    assert "the mission never dived" in captured.out + captured.err
    assert (state_dir / "state.json.damaged").exists()


def test_kill_9_on_the_final_ascent_then_a_restart_ends_as_planned(tmp_path: Path) -> None:
    """The state keeps the stops reached: a restart on the way up once said "stops
    never reached" (exit 1, and systemd would restart it again)."""
    mission, state_dir = tmp_path / "m.toml", tmp_path / "state"
    mission.write_text(MISSION)
    argv = ["--mission", str(mission), "--no-log"]
    first = subprocess.Popen(seabotd("50", state_dir, *argv), stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    state: dict[str, object] = {}
    try:
        while time.monotonic() < deadline and first.poll() is None:
            time.sleep(0.2)
            path = state_dir / "state.json"
            if path.exists():
                try:
                    state = json.loads(path.read_text())
                except ValueError:
                    continue
                if state.get("phase") == "surfacing":
                    break
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
    finally:
        first.kill()
    assert state.get("phase") == "surfacing", state
    assert state.get("done") is False and state.get("reached") == [0, 1]
    second = subprocess.run(
        seabotd("max", state_dir, *argv), capture_output=True, text=True, timeout=120
    )
    assert "resuming the unfinished mission" in second.stderr
    assert second.returncode == 0, second.stderr
    assert "stops never reached" not in second.stderr


def test_a_mission_to_resume_is_resumed_even_when_its_log_cannot_be_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    """A log directory that cannot be written (a full disk, here a file in its place)
    refused the restart (exit 2), every time systemd tried, while the float may be
    under water: a mission to take up runs unrecorded, and says so."""
    from seabotd.cli import main

    state_dir = _state_with(tmp_path, MISSION)
    not_a_dir = tmp_path / "logs"
    not_a_dir.write_text("a file where the log directory should be")
    args = ["--sim", "--speed", "max", "--no-progress", "--state-dir", str(state_dir)]
    code = main([*args, "--log-dir", str(not_a_dir)])
    err = capsys.readouterr().err
    assert code == 0, err
    assert f"seabotd: warning: --log-dir {not_a_dir}: exists and is not a directory" in err
    assert "running without a log" in caplog.text
    assert "safety warning: recorder: cannot start the log" in caplog.text
    assert json.loads((state_dir / "state.json").read_text())["done"] is True


def test_a_mission_joined_late_then_restarted_still_skips_what_it_skipped(
    tmp_path: Path,
) -> None:
    """Taken up 600 s late (its first stop over), stopped mid-way, resumed: the resumed
    run knew nothing of the late start and failed the mission on the stop skipped
    ("stops never reached: 0 (2 m)", exit 1). The state keeps how many were skipped."""
    mission, state_dir = tmp_path / "m.toml", tmp_path / "state"
    mission.write_text(
        'version = 1\nstart = "2026-01-01T00:00:00Z"\n'
        "[[waypoint]]\ndepth_m = 2.0\nduration_s = 600\n"
        "[[waypoint]]\ndepth_m = 5.0\nduration_s = 600\n"
        "[[waypoint]]\ndepth_m = 3.0\nduration_s = 600\n"
    )
    config = tmp_path / "c.toml"
    config.write_text('[sim]\nstart_utc = "2026-01-01T00:10:00Z"\n')
    argv = seabotd("50", state_dir, "--mission", mission, "--config", config, "--no-log")
    first = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    state: dict[str, object] = {}
    while time.monotonic() < deadline and state.get("skipped") != 1:
        time.sleep(0.3)
        path = state_dir / "state.json"
        if path.exists():
            with contextlib.suppress(ValueError):
                state = json.loads(path.read_text())
    time.sleep(1.0)
    first.send_signal(signal.SIGTERM)
    _, err = first.communicate(timeout=60)
    assert state.get("skipped") == 1, (first.returncode, err)
    second = subprocess.run(
        [
            *SEABOTD,
            "--speed",
            "max",
            "--state-dir",
            str(state_dir),
            "--mission",
            str(mission),
            "--config",
            str(config),
            "--no-log",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert "resuming the unfinished mission" in second.stderr
    assert second.returncode == 0, second.stderr
    assert "(skipped: over when the float joined)" in second.stdout


def _args(state_dir: Path, sim: bool = True) -> object:
    import argparse

    return argparse.Namespace(state_dir=state_dir, sim=sim)


def _done(tmp_path: Path, **fields: object) -> tuple[Path, object]:
    """A state directory whose state says MISSION ran to its end (with `fields`), and
    the mission."""
    import tomllib

    from seabotd.mission.model import format_mission, parse_mission
    from seabotd.state import FloatState, StateFile, mission_digest

    mission = parse_mission(tomllib.loads(MISSION))
    state_dir = tmp_path / "state"
    state_dir.mkdir()
    text = format_mission(mission)
    digest = mission_digest(text)
    state = FloatState(origin_sha256=digest, mission_sha256=digest, mission_toml=text, done=True)
    StateFile(state_dir).save(replace(state, **fields))  # type: ignore[arg-type]
    return state_dir, mission


def test_a_mission_done_with_an_emergency_keeps_it_latched_when_asked_again(
    tmp_path: Path,
) -> None:
    """Serving, the same mission asked again after it ended in an emergency: the latch
    was dropped (only an unfinished or another mission carried it)."""
    from seabotd.cli import _state
    from seabotd.config import Config

    state_dir, mission = _done(
        tmp_path,
        emergency="piston jam",
        failure="piston jam (still deep at the surfacing deadline)",
    )
    kept = _state(_args(state_dir), Config(), mission, tmp_path / "m.toml")  # type: ignore[arg-type]
    assert kept.already_done and kept.latched == "piston jam"
    assert kept.failed == "piston jam (still deep at the surfacing deadline)"


def test_a_read_only_state_directory_still_takes_up_its_mission(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The card remounted read-only after a crash mid-dive: the restart said "not
    writable", exit 2, and the dive was never taken up. Now it is, with a warning (the
    state's writes then fail, logged, and the float goes on); a fresh simulation with
    nothing to take up is still refused."""
    import os
    import tomllib

    import seabotd.state
    from seabotd.cli import _state
    from seabotd.config import Config
    from seabotd.errors import ConfigError
    from seabotd.mission.model import parse_mission

    state_dir = _state_with(tmp_path, MISSION)
    real = os.access

    def access(path: object, mode: int) -> bool:
        if Path(str(path)) == state_dir and mode & os.W_OK:
            return False
        return real(path, mode)  # type: ignore[arg-type]

    monkeypatch.setattr(seabotd.state.os, "access", access)
    mission = parse_mission(tomllib.loads(MISSION))
    kept = _state(_args(state_dir), Config(), mission, tmp_path / "m.toml")  # type: ignore[arg-type]
    assert kept.resume is not None and kept.resume.waypoint == 0
    assert "not writable: the float's progress is not kept" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setattr(
        seabotd.state.os,
        "access",
        lambda p, m: False if Path(str(p)) == empty and m & os.W_OK else real(p, m),
    )
    with pytest.raises(ConfigError, match="not writable"):
        _state(_args(empty), Config(), mission, tmp_path / "m.toml")  # type: ignore[arg-type]
    kept = _state(_args(empty, sim=False), Config(), mission, tmp_path / "m.toml")  # type: ignore[arg-type]
    assert kept.resume is None  # on the float: it goes on, unkept


def test_a_latch_from_a_damaged_state_holds_when_the_start_stops_early(tmp_path: Path) -> None:
    """The damaged state set aside, then a bad --log-dir ended the start (exit 2) before
    any state was written: the next start was a fresh one, and dived."""
    state = tmp_path / "state"
    state.mkdir()
    (state / "state.json").write_text("{half")
    (tmp_path / "afile").write_text("")
    argv = [*SEABOTD, "--speed", "max", "--no-progress", "--state-dir", str(state)]
    bad = subprocess.run(
        [*argv, "--log-dir", str(tmp_path / "afile" / "x")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2, bad.stderr
    assert json.loads((state / "state.json").read_text())["emergency"]
    again = subprocess.run([*argv, "--no-log"], capture_output=True, text=True, timeout=60)
    assert again.returncode == 1 and "an emergency is latched" in again.stderr, again.stderr


def test_an_emergency_latched_after_a_mission_ran_as_planned_is_no_failure_of_it(
    tmp_path: Path,
) -> None:
    """An operator's abort while idle after the mission: asked again, the mission was
    said to have 'failed: operator abort', exit 1."""
    from seabotd.cli import _state
    from seabotd.config import Config

    state_dir, mission = _done(tmp_path, emergency="operator abort")
    kept = _state(_args(state_dir), Config(), mission, tmp_path / "m.toml")  # type: ignore[arg-type]
    assert kept.already_done and kept.failed == "" and kept.latched == "operator abort"


def test_a_float_woken_from_a_sleep_says_so(tmp_path: Path) -> None:
    """Woken by the power board (a restart with `asleep_until` in the state, its mission
    ended): no 'awake' line, and the state was replaced by a fresh one unsaid."""
    state, _ = _done(tmp_path, asleep_until="2026-12-18T20:00:00Z")
    other = tmp_path / "other.toml"
    other.write_text(MISSION.replace("2.0", "3.0"))
    argv = [*SEABOTD, "--speed", "max", "--no-log", "--state-dir", str(state)]
    out = subprocess.run(
        [*argv, "--mission", str(other)], capture_output=True, text=True, timeout=60
    )
    assert "awake (it was asked to sleep until 2026-12-18T20:00:00Z)" in out.stderr, out.stderr
    assert json.loads((state / "state.json").read_text())["asleep_until"] == ""
