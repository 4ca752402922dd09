"""The float's life through `run_missions` on the simulated float: the pre-dive checks
before a new mission, a clock that must learn UTC first, a refused mission while serving,
and a waypoint's approach velocity."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from seabotd.bus import Bus
from seabotd.clock import GnssUtcClock
from seabotd.config import Config, FaultConfig
from seabotd.daemon import RunResult, run_missions
from seabotd.messages import BatteryState, DepthSetpoint, IridiumSession, SimTruth
from seabotd.mission.model import Mission, parse_mission
from seabotd.mission.spool import Spool
from seabotd.net.link import MissionDesk
from seabotd.sim.hardware import sim_hardware
from tests.conftest import RunVirtual

ONE_STOP = parse_mission(
    {"version": 1, "start": "now", "waypoint": [{"depth_m": 2.0, "duration_s": 300}]}
)


def with_sim(cfg: Config, **sim: Any) -> Config:
    return cfg.model_copy(update={"sim": cfg.sim.model_copy(update=sim)})


class Watched:
    """Every setpoint and truth the run published, by loop time."""

    def __init__(self, bus: Bus) -> None:
        self.setpoints: list[DepthSetpoint] = []
        self.truth: list[SimTruth] = []
        real = bus.publish

        def publish(msg: Any) -> None:
            if isinstance(msg, DepthSetpoint):
                self.setpoints.append(msg)
            elif isinstance(msg, SimTruth):
                self.truth.append(msg)
            real(msg)

        bus.publish = publish  # type: ignore[method-assign]

    def first_dive_s(self) -> float | None:
        return next((s.time_s for s in self.setpoints if s.phase == "dive"), None)


async def _gnss_clock_run(
    cfg: Config, mission: Mission, synced: list[float]
) -> tuple[list[RunResult], Watched]:
    """`mission` on the simulated float whose UTC clock learns UTC from the simulated
    GNSS, as on the float (before its first fix it is the system clock, which runs on
    wall time while the loop runs virtual time at max speed)."""
    loop = asyncio.get_running_loop()
    bus = Bus()
    watched = Watched(bus)
    hardware, _ = sim_hardware(cfg, mission, loop, bus.publish)
    clock = GnssUtcClock(loop.time)
    learn = clock.learn

    def learnt(loop_time_s: float, utc: datetime) -> None:
        if not synced:
            synced.append(loop.time())
        learn(loop_time_s, utc)

    clock.learn = learnt  # type: ignore[method-assign]
    hardware = dataclasses.replace(hardware, utc=clock)
    results = await run_missions(cfg, mission, hardware=hardware, bus=bus)
    return results, watched


def test_a_mission_starting_now_waits_for_utc_then_dives(
    run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    """A "now" start on a clock that does not know UTC is not taken: the float waits at
    the surface until GNSS gives UTC, then the mission starts and runs its full stop."""
    synced: list[float] = []
    with caplog.at_level(logging.INFO, logger="seabotd"):
        results, watched = run_virtual(_gnss_clock_run(Config(), ONE_STOP, synced))
    assert "pre-dive: waiting up to 600 s at the surface for UTC from GNSS" in caplog.text
    (result,) = results
    assert result.failure is None, result.failure
    dive = watched.first_dive_s()
    assert synced and dive is not None and dive > synced[0]
    # The stop is held for its whole 300 s after the start (not cut by a clock jump).
    dives = [s for s in watched.setpoints if s.phase == "dive"]
    surfacing = next(s.time_s for s in watched.setpoints if s.phase == "surfacing")
    assert surfacing - dives[0].time_s == pytest.approx(300.0, abs=1.5)
    assert max(t.depth_m for t in watched.truth) > 1.9


def test_no_utc_ever_refuses_the_mission_at_the_surface(run_virtual: RunVirtual) -> None:
    """GNSS silent for good: after `[mission] max_surface_wait_s` the mission is refused
    before its dive, saying why; the float never left the surface."""
    cfg = with_sim(Config(), faults=(FaultConfig(device="gnss", kind="off", start_s=0.0),))
    cfg = cfg.model_copy(
        update={"mission": cfg.mission.model_copy(update={"max_surface_wait_s": 60.0})}
    )
    synced: list[float] = []
    results, watched = run_virtual(_gnss_clock_run(cfg, ONE_STOP, synced))
    assert not synced
    (result,) = results
    assert result.failure == (
        "refused before the dive: after 60 s at the surface, the clock has not learnt UTC from GNSS"
    )
    assert watched.first_dive_s() is None
    assert max(t.depth_m for t in watched.truth) < 0.1
    assert 59.0 <= watched.truth[-1].time_s < 75.0


def test_a_leak_at_the_surface_refuses_the_dive(run_virtual: RunVirtual) -> None:
    """A hull already wet (humidity read 30 % too high) before the first dive: the
    pre-dive checks refuse the mission; safety latches its leak emergency as well."""
    fault = FaultConfig(device="internal_sensor", kind="wrong", start_s=0.0, bias=45.0)
    cfg = with_sim(Config(), faults=(fault,))
    bus = Bus()

    async def scenario() -> tuple[list[RunResult], Watched]:
        watched = Watched(bus)
        return await run_missions(cfg, ONE_STOP, bus=bus), watched

    results, watched = run_virtual(scenario())
    (result,) = results
    assert result.failure is not None and result.failure.startswith("refused before the dive: ")
    assert "leak: humidity" in result.failure
    assert watched.first_dive_s() is None


def test_serving_a_refused_mission_idles_then_the_next_one_runs(
    tmp_path: Path, run_virtual: RunVirtual
) -> None:
    """Serving from a spool, 30 % charge (68 Wh): a mission the batteries cannot carry
    (a 20 h stop needs 85 Wh with its margin and reserve; `mission check` counts a full
    battery and accepts it) is refused before its dive and answered in done/; the float
    idles at the surface; the next mission dropped in runs; the life goes on (here until
    the test stops it)."""
    cfg = with_sim(Config(), battery_soc=0.3)
    cfg = cfg.model_copy(update={"iridium": cfg.iridium.model_copy(update={"idle_period_s": 120})})
    spool_dir = tmp_path / "spool"
    spool_dir.mkdir()
    too_long = 'version = 1\nstart = "now"\n[[waypoint]]\ndepth_m = 2.0\nduration_s = 72000\n'
    short = 'version = 1\nstart = "now"\n[[waypoint]]\ndepth_m = 2.0\nduration_s = 600\n'
    bus = Bus()
    desk = MissionDesk()
    spool = Spool(
        spool_dir,
        cfg.model_copy(update={"mission": cfg.mission.model_copy(update={"max_depth_m": 50.0})}),
        desk,
    )
    assert spool.problem() is None

    async def scenario() -> tuple[list[RunResult], Watched]:
        watched = Watched(bus)
        loop = asyncio.get_running_loop()
        (spool_dir / "a-too-long.toml").write_text(too_long)
        task = asyncio.create_task(run_missions(cfg, None, bus=bus, spool=spool, serve=True))
        while not (spool_dir / "done" / "a-too-long.toml.result.json").exists():
            await asyncio.sleep(1.0)
            assert loop.time() < 600, "the first mission never ended"
        (spool_dir / "b-short.toml").write_text(short)
        while not (spool_dir / "done" / "b-short.toml.result.json").exists():
            await asyncio.sleep(1.0)
            assert loop.time() < 2000, "the second mission never ended"
        await asyncio.sleep(30.0)  # idle again
        assert not task.done()
        task.cancel()
        try:
            return await task, watched
        except asyncio.CancelledError:
            return [], watched

    _, watched = run_virtual(scenario())
    first = json.loads((spool_dir / "done" / "a-too-long.toml.result.json").read_text())
    assert first["accepted"] is True
    assert first["ended"]["ok"] is False
    assert first["ended"]["failure"].startswith(
        "refused before the dive: the batteries hold 68 Wh, the mission needs 85 Wh"
    )
    second = json.loads((spool_dir / "done" / "b-short.toml.result.json").read_text())
    assert second["ended"] == {"ok": True, "failure": None}
    dives = [s for s in watched.setpoints if s.phase == "dive"]
    assert dives and all(s.depth_m == 2.0 for s in dives)
    assert max(t.depth_m for t in watched.truth) > 1.9


def test_the_approach_velocity_slows_the_float_near_its_stop(run_virtual: RunVirtual) -> None:
    """A 4 m stop approached at 0.005 m/s: once within alpha (1 m) of it, the published
    limit is 0.005 m/s to the end of the stop and the float comes in slower than without."""

    def mission(approach: float | None) -> Mission:
        step: dict[str, Any] = {"depth_m": 4.0, "duration_s": 900, "limit_velocity_m_s": 0.04}
        if approach is not None:
            step["approach_velocity_m_s"] = approach
        return parse_mission({"version": 2, "start": "now", "step": [step]})

    async def scenario(m: Mission) -> Watched:
        bus = Bus()
        watched = Watched(bus)
        await run_missions(Config(), m, bus=bus)
        return watched

    slow, plain = run_virtual(scenario(mission(0.005))), run_virtual(scenario(mission(None)))

    def speed_in_last_metre(w: Watched) -> float:
        """The mean descent speed from 3.2 m to 3.8 m."""
        a = next(t for t in w.truth if t.depth_m >= 3.2)
        b = next(t for t in w.truth if t.depth_m >= 3.8)
        return (b.depth_m - a.depth_m) / (b.time_s - a.time_s)

    limits = [s.limit_velocity_m_s for s in slow.setpoints if s.phase == "dive"]
    assert limits[0] == 0.04 and limits[-1] == 0.005
    assert all(s.limit_velocity_m_s == 0.04 for s in plain.setpoints if s.phase == "dive")
    assert speed_in_last_metre(slow) < 0.6 * speed_in_last_metre(plain)
    assert max(t.depth_m for t in slow.truth) < 4.01  # no overshoot either


def test_a_clock_that_knows_utc_dives_at_once(run_virtual: RunVirtual) -> None:
    """The simulated clock knows UTC: the pre-dive checks pass within a fraction of a
    second (the first readings of the batteries and the hull) and the mission dives."""
    bus = Bus()

    async def scenario() -> tuple[list[RunResult], Watched]:
        watched = Watched(bus)
        return await run_missions(Config(), ONE_STOP, bus=bus), watched

    (result,), watched = run_virtual(scenario())
    assert result.failure is None
    dive = watched.first_dive_s()
    assert dive is not None and dive < 0.5


def test_a_simulated_float_sleeps_then_wakes_and_serves_again(
    tmp_path: Path, run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    """Serving, asked to sleep 2 h: at its safe point the power board cuts the Pi, the
    simulated float sleeps (drawing the board's 0.05 W, not the Pi's 2.5 W), wakes at
    the time asked, goes through its self-test again, idles, and runs the next mission."""
    cfg = Config()
    cfg = cfg.model_copy(update={"iridium": cfg.iridium.model_copy(update={"idle_period_s": 300})})
    spool_dir = tmp_path / "spool"
    desk = MissionDesk()
    spool = Spool(spool_dir, cfg, desk)
    assert spool.problem() is None
    bus = Bus()
    energy: list[tuple[float, float]] = []
    woke: list[float] = []

    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        hardware, world = sim_hardware(cfg, None, loop, bus.publish)
        real = bus.publish

        def publish(msg: Any) -> None:
            if isinstance(msg, BatteryState):
                energy.append((loop.time(), msg.remaining_wh))
            real(msg)

        bus.publish = publish  # type: ignore[method-assign]
        task = asyncio.create_task(
            run_missions(cfg, None, hardware=hardware, bus=bus, spool=spool, serve=True)
        )
        await asyncio.sleep(60.0)
        until = hardware.utc.now() + timedelta(hours=2)
        desk.sleep_until = until
        while world.power.wakeups == 0:
            await asyncio.sleep(10.0)
            assert loop.time() < 3 * 3600, "never woke"
        woke.append(loop.time())
        assert abs((hardware.utc.now() - until).total_seconds()) < 15.0
        (spool_dir / "after.toml").write_text(
            'version = 1\nstart = "now"\n[[waypoint]]\ndepth_m = 2.0\nduration_s = 600\n'
        )
        while not (spool_dir / "done" / "after.toml.result.json").exists():
            await asyncio.sleep(5.0)
            assert loop.time() < 4 * 3600, "the mission after the sleep never ended"
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    with caplog.at_level(logging.INFO, logger="seabotd"):
        run_virtual(scenario())
    assert "life: end_of_mission -> sleep" in caplog.text or "life: idle -> sleep" in caplog.text
    assert "life: sleep -> self_test: woke up" in caplog.text
    done = json.loads((spool_dir / "done" / "after.toml.result.json").read_text())
    assert done["ended"] == {"ok": True, "failure": None}
    before = max(e for t, e in energy if t < 60.0)
    after = min(e for t, e in energy if woke[0] <= t < woke[0] + 60.0)
    # Two hours at 0.05 W is 0.1 Wh; awake they would have cost 5 Wh.
    assert 0.0 <= before - after < 1.0, (before, after)


def _state_with_hull_reference(state_dir: Path, done: bool, **fields: Any) -> None:
    """A state whose hull reference (600 hPa at 20 C) is far below the simulated hull
    (about 700 hPa): as if a leak had raised the hull's pressure before the restart;
    `fields` override its other keys."""
    from seabotd.mission.model import format_mission
    from seabotd.state import STATE_VERSION, mission_digest

    start = datetime.fromisoformat("2026-12-17T10:00:00+00:00")
    mission = ONE_STOP.model_copy(update={"start": start})
    text = format_mission(mission)
    state_dir.mkdir()
    (state_dir / "state.json").write_text(
        json.dumps(
            {
                "version": STATE_VERSION,
                "origin_sha256": mission_digest(format_mission(ONE_STOP)),
                "mission_sha256": mission_digest(text),
                "mission_toml": text,
                "start_utc": "2026-12-17T10:00:00Z",
                "done": done,
                "hull_p0_pa": 60_000.0,
                "hull_t0_k": 293.15,
                **fields,
            }
        )
    )


@pytest.mark.parametrize("resumed", [True, False], ids=["resumed", "fresh start"])
def test_the_hull_reference_survives_a_restart_that_resumes(
    tmp_path: Path, resumed: bool, capsys: pytest.CaptureFixture[str]
) -> None:
    """A restart resuming its mission measures the hull against the reference kept in
    the state (a leak before the restart is not absorbed): the gas-law rule fires. A
    fresh start (the mission done, the hull perhaps sealed again) takes a new one."""
    state_dir = tmp_path / "state"
    _state_with_hull_reference(state_dir, done=not resumed)
    code = _restart(tmp_path, state_dir, _sim_start(tmp_path))
    err = capsys.readouterr().err
    if resumed:
        assert code == 1, err
        assert "resuming the unfinished mission" in err
        assert "above what its temperature explains" in err
    else:
        assert code == 0, err
        assert "above what its temperature explains" not in err
        kept = json.loads((state_dir / "state.json").read_text())
        assert kept["hull_p0_pa"] > 65_000.0  # the new reference, this hull's


def _restart(tmp_path: Path, state_dir: Path, config: Path) -> int:
    """`seabotd --sim` restarted with `state_dir`, asked a mission that is not the
    state's (a fresh start would take that one for run already); its exit code."""
    from seabotd.cli import main

    mission = tmp_path / "m.toml"
    mission.write_text(
        'version = 1\nstart = "now"\n[[waypoint]]\ndepth_m = 2.0\nduration_s = 360\n'
    )
    argv = ["--sim", "--speed", "max", "--no-progress", "--no-log", "--mission", str(mission)]
    return main([*argv, "--state-dir", str(state_dir), "--config", str(config)])


def _sim_start(tmp_path: Path) -> Path:
    """A config whose simulated UTC starts 100 s into the state's mission."""
    path = tmp_path / "sim.toml"
    path.write_text('[sim]\nstart_utc = "2026-12-17T10:01:40Z"\n')
    return path


def _waiting_mission(wait: dict[str, Any], surface_s: float = 60.0) -> Mission:
    return parse_mission(
        {
            "version": 2,
            "start": "now",
            "step": [
                {"depth_m": 0.0, "duration_s": surface_s, "wait": wait},
                {"depth_m": 2.0, "duration_s": 600},
            ],
        }
    )


@pytest.mark.parametrize(
    ("gnss_back_s", "dive_s"),
    [(None, 60.0), (100.0, 100.0), (1e6, 180.0)],
    ids=["a fix during the leg", "a fix after its end", "no fix at all"],
)
def test_a_surface_leg_waits_for_a_gnss_fix(
    run_virtual: RunVirtual, gnss_back_s: float | None, dive_s: float
) -> None:
    """A 60 s surface leg with `wait.gnss_fix_s = 120`: it ends on time after a fix, goes
    on until the first fix when GNSS comes back late, and gives up 120 s after its end;
    the next waypoint still ends on schedule (660 s)."""
    faults = (
        ()
        if gnss_back_s is None
        else (FaultConfig(device="gnss", kind="off", start_s=0.0, duration_s=gnss_back_s),)
    )
    cfg = with_sim(Config(), faults=faults)
    bus = Bus()

    async def scenario() -> tuple[list[RunResult], Watched]:
        watched = Watched(bus)
        return await run_missions(cfg, _waiting_mission({"gnss_fix_s": 120}), bus=bus), watched

    (result,), watched = run_virtual(scenario())
    assert result.failure is None, result.failure
    dive = watched.first_dive_s()
    assert dive is not None and dive_s <= dive <= dive_s + 3.0, dive
    surfacing = next(s.time_s for s in watched.setpoints if s.phase == "surfacing")
    assert surfacing == pytest.approx(660.0, abs=1.5)


def test_a_surface_leg_waits_for_its_iridium_session(run_virtual: RunVirtual) -> None:
    """A 5 s surface leg with `wait.iridium`: the float stays up until the session that
    opened on it is over (about 10 s of it), then dives."""
    bus = Bus()
    sessions: list[Any] = []

    async def scenario() -> tuple[list[RunResult], Watched]:
        watched = Watched(bus)
        sub = bus.subscribe(IridiumSession, maxsize=100)
        results = await run_missions(
            Config(), _waiting_mission({"iridium": True}, 5.0), bus=bus, iridium_key=bytes(32)
        )
        sessions.extend(sub.drain())
        return results, watched

    (result,), watched = run_virtual(scenario())
    assert result.failure is None, result.failure
    first = next(s for s in sessions if s.why.startswith("surface waypoint 0"))
    dive = watched.first_dive_s()
    assert dive is not None and first.time_s <= dive <= first.time_s + 2.0, (dive, first)
    assert dive > 5.0 + 2.0


@pytest.mark.parametrize("leak_rules_off", [False, True], ids=["leak rules on", "leak rules off"])
def test_a_dead_hull_sensor_holds_the_dive_unless_its_rules_are_off(
    run_virtual: RunVirtual, leak_rules_off: bool
) -> None:
    """The BME280 silent from the start: no hull reading, no leak detection: the mission
    is refused after `max_surface_wait_s` (30 s here); with both leak rules switched off
    the operator chose to dive without it, and it dives."""
    cfg = with_sim(
        Config(), faults=(FaultConfig(device="internal_sensor", kind="off", start_s=0.0),)
    )
    off = ("leak_humidity", "leak_pressure", "leak_gas_law") if leak_rules_off else ()
    cfg = cfg.model_copy(
        update={
            "mission": cfg.mission.model_copy(update={"max_surface_wait_s": 30.0}),
            "safety": cfg.safety.model_copy(update={"disabled_rules": off}),
        }
    )
    bus = Bus()

    async def scenario() -> tuple[list[RunResult], Watched]:
        watched = Watched(bus)
        return await run_missions(cfg, ONE_STOP, bus=bus), watched

    (result,), watched = run_virtual(scenario())
    if leak_rules_off:
        assert result.failure is None, result.failure
        assert watched.first_dive_s() is not None
    else:
        assert result.failure == (
            "refused before the dive: after 30 s at the surface, no reading of the hull's inside"
        )
        assert watched.first_dive_s() is None


@pytest.mark.parametrize("passed", [False, True], ids=["stopped in its pre-dive", "had dived"])
def test_a_restart_before_the_pre_dive_passed_checks_again(
    tmp_path: Path, passed: bool, capsys: pytest.CaptureFixture[str]
) -> None:
    """The batteries flat at the restart. A mission stopped while its pre-dive checks
    were still pending never dived: it is taken up on its schedule but checked first,
    and refused. One that had passed them (the float may be under water) is resumed at
    once, and safety's battery rule surfaces it."""
    state_dir = tmp_path / "state"
    _state_with_hull_reference(state_dir, done=False, pre_dive_passed=passed, hull_p0_pa=None)
    config = _sim_start(tmp_path)
    config.write_text(config.read_text() + "battery_soc = 0.0\n")
    code = _restart(tmp_path, state_dir, config)
    err = capsys.readouterr().err
    assert code == 1, err
    assert "resuming the unfinished mission" in err
    if passed:
        assert "battery: every pack below 10 V" in err
        assert "refused before the dive" not in err
    else:
        assert "refused before the dive: the batteries hold 0 Wh" in err


def test_a_sleep_refused_at_its_safe_point_says_why(
    tmp_path: Path, run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    """Asked to sleep until a time the float reaches its safe point too late for (less
    than the board's 120 s by then): 'sleep until ... refused:' and nothing after."""
    cfg = Config()
    cfg = cfg.model_copy(update={"iridium": cfg.iridium.model_copy(update={"idle_period_s": 300})})
    desk = MissionDesk()
    spool = Spool(tmp_path / "spool", cfg, desk)
    assert spool.problem() is None
    bus = Bus()

    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        hardware, _ = sim_hardware(cfg, None, loop, bus.publish)
        task = asyncio.create_task(
            run_missions(cfg, None, hardware=hardware, bus=bus, spool=spool, serve=True)
        )
        await asyncio.sleep(30.0)
        desk.sleep_until = hardware.utc.now() + timedelta(seconds=30)  # too near by then
        await asyncio.sleep(60.0)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    with caplog.at_level(logging.INFO, logger="seabotd"):
        run_virtual(scenario())
    (line,) = [r.getMessage() for r in caplog.records if "refused:" in r.getMessage()]
    assert line.split("refused:", 1)[1].strip(), line
