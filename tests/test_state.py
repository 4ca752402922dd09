"""The persisted state: its file format, its atomic rewrite, what it takes from the bus."""

from __future__ import annotations

import dataclasses
import json
import math
from datetime import UTC, datetime
from pathlib import Path

import pytest

from seabotd.messages import (
    DepthEstimate,
    DepthSetpoint,
    PistonState,
    PressureSample,
    SafetyStatus,
)
from seabotd.state import FloatState, StateError, StateFile, StateKeeper, decode, encode


def same(a: FloatState | None, b: FloatState) -> bool:
    """Equal as kept on disk. Not `==`: a dataclass compares field by field from Python
    3.13 (a tuple before, where the one `math.nan` equals itself), and NaN never does."""
    return a is not None and encode(a) == encode(b)


def test_a_state_survives_its_file(tmp_path: Path) -> None:
    state = FloatState(
        mission_sha256="ab" * 32,
        mission_toml='version = 1\nstart = "2026-12-17T06:00:00Z"\n',
        start_utc="2026-12-17T06:00:00Z",
        waypoint=3,
        phase="dive",
        v0_m3=1.5e-4,
        chi_m2=2e-6,
        v0_var_m6=1e-12,
        chi_var_m4=1e-14,
        emergency="leak: humidity 81 % above 70 %",
        piston_ticks=2042,
        surface_pa=101_300.0,
        world={"z_m": 4.0, "piston": {"position_ticks": 2042.0}},
    )
    file = StateFile(tmp_path)
    file.save(state)
    assert same(file.load(), state)
    assert [p.name for p in tmp_path.iterdir()] == ["state.json"]  # no temporary left
    assert state.warm and not FloatState().warm


def test_unknown_numbers_are_null_and_come_back_as_nan() -> None:
    raw = encode(FloatState())
    assert json.loads(raw)["v0_m3"] is None
    assert math.isnan(decode(raw, "s").v0_m3)


@pytest.mark.parametrize(
    ("raw", "match"),
    [
        (b"{not json", "not JSON"),
        (b"[]", "not a state file"),
        (b'{"version": 99}', "not a state file of version 1"),
        (b'{"version": 1, "done": "yes"}', "done is not a bool"),
        (b'{"version": 1, "v0_m3": "x"}', "v0_m3 is not a number"),
        (b'{"version": 1, "waypoint": 1.5}', "waypoint is not a int"),
    ],
)
def test_a_damaged_state_is_refused_by_name(tmp_path: Path, raw: bytes, match: str) -> None:
    (tmp_path / "state.json").write_bytes(raw)
    with pytest.raises(StateError, match=match):
        StateFile(tmp_path).load()


def test_a_state_directory_that_cannot_be_one_is_named(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    assert "not a directory" in (StateFile(tmp_path / "file").problem() or "")
    assert StateFile(tmp_path / "new" / "dir").problem() is None


def test_the_keeper_takes_the_estimates_the_emergency_and_the_surface_pressure(
    tmp_path: Path,
) -> None:
    keeper = StateKeeper(StateFile(tmp_path), FloatState(), datetime.now, None, rho_g=10_000.0)
    est = DepthEstimate(
        time_s=10.0,
        depth_m=2.0,
        velocity_m_s=0.0,
        v0_m3=1.5e-4,
        chi_m2=2e-6,
        valid=True,
        depth_var_m2=1e-6,
        velocity_var_m2_s2=1e-6,
        v0_var_m6=1e-12,
        chi_var_m4=1e-14,
        innovation_m=0.0,
        rejected=0,
    )
    sample = PressureSample(time_s=10.0, pressure_pa=121_300.0, temperature_c=15.0)
    safety = SafetyStatus(time_s=10.0, emergency=True, reason="operator abort")
    sp = DepthSetpoint(time_s=1.0, depth_m=2.0, limit_velocity_m_s=0.03, waypoint=1, phase="dive")
    piston = PistonState(10.0, 2042, -1e-4, 2042, False, False, "regulation", True)
    changes = keeper.observe(est, safety, sp, sample, piston)
    assert changes["surface_pa"] == pytest.approx(101_300.0)
    assert changes["emergency"] == "operator abort"
    assert (changes["waypoint"], changes["piston_ticks"]) == (1, 2042)
    cleared = keeper.observe(None, SafetyStatus(11.0, emergency=False, reason=""), None)
    assert cleared == {"emergency": ""}
    invalid = dataclasses.replace(est, valid=False)
    assert keeper.observe(invalid, None, None, sample) == {}


def test_an_abort_is_kept_for_the_mission_it_ended_and_only_for_it(tmp_path: Path) -> None:
    """Safety aborted the mission: a restart resumes it aborted (it surfaces at once);
    the next mission starts without it."""
    file = StateFile(tmp_path)
    keeper = StateKeeper(file, FloatState(), datetime.now, None)
    start = datetime(2026, 12, 17, 9, 0, tzinfo=UTC)
    keeper.begin("abc", 'version = 1\nstart = "now"\n', start)
    abort = SafetyStatus(5.0, False, "seafloor: ...", action="abort", rule="seafloor")
    keeper.save(**keeper.observe(None, abort, None))
    saved = file.load()
    assert saved is not None and saved.aborted == "seafloor: ..." and not saved.done
    resumed = StateKeeper(file, saved, datetime.now, None)
    assert resumed.resume_aborted() == "seafloor: ..."
    resumed.begin("abc", saved.mission_toml, start)
    assert resumed.state.aborted == "seafloor: ..."
    resumed.resumed()
    assert resumed.resume_aborted() == ""
    resumed.finish()
    fresh = StateKeeper(file, resumed.state, datetime.now, None)
    fresh.begin("def", 'version = 1\nstart = "now"\n', start)
    assert fresh.state.aborted == "" and fresh.resume_aborted() == ""


def test_a_new_mission_begins_before_its_first_waypoint(tmp_path: Path) -> None:
    """A kill just after a queued mission began, before its first checkpoint: the
    restart said 'resuming ... (waypoint -1, surfacing ...)', the last mission's."""
    file = StateFile(tmp_path)
    last = FloatState(done=True, waypoint=2, phase="surfacing", mission_toml="x")
    keeper = StateKeeper(file, last, datetime.now, None)
    keeper.begin("def", 'version = 1\nstart = "now"\n', datetime(2026, 12, 17, tzinfo=UTC))
    saved = file.load()
    assert saved is not None and (saved.waypoint, saved.phase) == (-1, "")


def test_nan_and_infinity_are_not_json_numbers_in_a_state() -> None:
    """A NaN written as a number once let `surface_pa = Infinity` through its range
    check (the state itself writes null for a number it does not know)."""
    for word in ("Infinity", "-Infinity", "NaN"):
        with pytest.raises(StateError, match="not JSON"):
            decode(b'{"version": 1, "surface_pa": ' + word.encode() + b"}", "s")
    assert math.isnan(decode(b'{"version": 1, "surface_pa": null}', "s").surface_pa)


def test_a_fifo_as_the_state_file_is_refused_without_waiting(tmp_path: Path) -> None:
    import os
    import threading

    os.mkfifo(tmp_path / "state.json")
    failures: list[str] = []

    def load() -> None:
        with pytest.raises(StateError) as info:
            StateFile(tmp_path).load()
        failures.append(str(info.value))

    reader = threading.Thread(target=load, daemon=True)
    reader.start()
    reader.join(timeout=10.0)
    assert not reader.is_alive(), "loading the state blocked on a FIFO"
    assert failures and "not a regular file" in failures[0]


def test_a_state_that_cannot_be_written_never_stops_the_float(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A full disk, a read-only or vanished state directory: every save (the stop
    reached, the mission's start and end) is logged once and never raised. It stopped
    the daemon mid-dive, and every restart after it."""
    import shutil

    directory = tmp_path / "state"
    directory.mkdir()
    keeper = StateKeeper(StateFile(directory), FloatState(), lambda: datetime.now(UTC))
    keeper.begin("a" * 64, "version = 1\n", datetime(2026, 12, 17, tzinfo=UTC))
    assert keeper.saves == 1 and not keeper.write_error
    shutil.rmtree(directory)
    keeper.reached_stop(0)
    keeper.reached_stop(1)
    keeper.finish()
    assert keeper.write_error.endswith("cannot write: No such file or directory")
    assert keeper.state.reached == [0, 1] and keeper.state.done  # kept in memory
    assert caplog.text.count("cannot write") == 1  # once per run of failures
    directory.mkdir()
    keeper.save()
    assert not keeper.write_error and same(StateFile(directory).load(), keeper.state)


def test_a_second_daemon_on_the_same_state_is_refused(tmp_path: Path) -> None:
    """Two daemons on one state would command one piston board: the directory is
    locked (flock) while a process holds it, and the refusal names the holder."""
    import os

    first = StateFile(tmp_path)
    assert first.lock() is None
    second = StateFile(tmp_path).lock()
    assert second == f"--state-dir {tmp_path}: another seabotd runs on it (pid {os.getpid()})"
