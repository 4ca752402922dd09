"""The fault matrix, continued: the rules of the safety supervisor and its arbiter, each
at the moment it hurts most, end to end through the command line (docs/safety.md's
table). Same checks as test_fault_matrix.py: the action and its deadline, the exit code
and its cause, the depth, no lying estimate."""

from __future__ import annotations

import asyncio
import errno
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import seabotd.daemon
import seabotd.recorder
from seabotd.cli import main
from seabotd.config import Config
from tests.faults.harness import TWO_STOPS, Run, fault, to_toml
from tests.faults.test_fault_matrix import check_common, check_failed, faults

pytestmark = pytest.mark.timeout(240)

Simulate = Callable[[dict[str, Any], dict[str, Any]], Run]


def first(run: Run, action: str, rule: str | None = None) -> dict[str, Any] | None:
    return next(
        (
            s
            for s in run.topic("safety_status")
            if s["action"] == action and (rule is None or s["rule"] == rule)
        ),
        None,
    )


def test_a_float_sinking_before_any_estimate_hits_the_depth_limit(simulate: Simulate) -> None:
    """10 mL too heavy, the sinking rule switched off: no estimate is ever valid (the
    surface reference is never taken), yet the depth limit holds on the pressure alone."""
    cfg = {"safety": {"disabled_rules": ["sinking"]}, "sim": {"piston_offset_m3": -1e-5}}
    run = simulate(cfg, TWO_STOPS)
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "depth_limit"
    # The limit is 6 m; the bound reads the pressure against 110 kPa at the surface.
    assert 6.0 < run.true_depth_at(hit["time_s"]) < 8.0
    check_failed(run, "depth ")
    assert "beyond the limit of 6 m" in run.failure_line


@pytest.mark.parametrize(
    ("disabled", "rule", "cause"),
    [
        (["leak_humidity"], "leak_gas_law", "above what its temperature explains"),
        (["leak_humidity", "leak_gas_law"], "leak_pressure", "mbar in the hull"),
    ],
    ids=["gas law", "absolute pressure"],
)
def test_a_leak_is_seen_by_the_hull_pressure_too(
    simulate: Simulate, disabled: list[str], rule: str, cause: str
) -> None:
    """2 mL/s from 400 s with the humidity rule off: the hull pressure still tells."""
    cfg = {
        "safety": {"disabled_rules": disabled},
        "sim": {"leak_m3_s": 2e-6, "leak_start_s": 400.0},
    }
    run = simulate(cfg, TWO_STOPS)
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == rule and 400.0 < hit["time_s"] < 1000.0
    check_failed(run, cause)
    assert run.truth[-1]["depth_m"] < 0.05
    check_common(run, 5.0)


def test_the_gas_law_sees_a_leak_before_the_absolute_limits(simulate: Simulate) -> None:
    run = simulate({"sim": {"leak_m3_s": 2e-6, "leak_start_s": 400.0}}, TWO_STOPS)
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "leak_gas_law"
    inside = [s for s in run.topic("internal_sample") if s["time_s"] <= hit["time_s"]]
    assert inside[-1]["humidity_pct"] < 70.0 and inside[-1]["pressure_pa"] < 85_000.0


def test_too_little_energy_for_the_mission_is_refused_before_the_dive(
    simulate: Simulate,
) -> None:
    """4 % charge: the packs are above 10 V, but 9 Wh cannot last the 20 min mission with
    its margin and reserve: the pre-dive checks refuse it (no emergency), the float
    stays up, exit 1."""
    run = simulate(faults(battery_soc=0.04), TWO_STOPS)
    assert not any(s["emergency"] for s in run.topic("safety_status"))
    assert all(t["depth_m"] < 0.1 for t in run.truth)
    assert not any(s["phase"] == "dive" for s in run.topic("depth_setpoint"))
    check_failed(run, "refused before the dive: the batteries hold 9 Wh, the mission needs ")
    assert run.mcap_complete


def test_energy_running_short_mid_mission_aborts_it(simulate: Simulate) -> None:
    """A 1 kW drain from 100 s empties the batteries' estimate faster than the mission
    can end: safety's energy rule aborts the mission first (an abort, no emergency yet)
    and the float comes back up, exit 1. The drain goes on: the packs then fall below
    10 V, an emergency, on the way up or at the surface."""
    run = simulate(faults(battery_drain_w=1000.0, battery_drain_start_s=100.0), TWO_STOPS)
    hit = first(run, "abort")
    assert hit is not None and hit["rule"] == "energy" and 100.0 < hit["time_s"] < 1200.0, hit
    emergency = run.emergency_at()
    assert emergency is None or emergency > hit["time_s"]
    check_failed(run, "mission failed: ")
    assert run.truth[-1]["depth_m"] < 0.1
    check_common(run, 5.0)


def test_a_diverging_estimator_is_an_emergency(
    simulate: Simulate, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The paper's failure: from 700 s (descending to 5 m) the EKF's compressibility
    estimate runs away (1 % more at every update, for good). Within seconds of leaving
    its plausible range, safety raises `estimator_diverged`: the piston goes out through
    the arbiter, not by the control law built on the diverged model."""
    from seabotd.estimation.ekf import DepthEkf

    real = DepthEkf.update

    def update(self: DepthEkf, time_s: float, z_meas: float) -> bool:
        accepted = real(self, time_s, z_meas)
        if time_s >= 700.0:
            self.x[3] *= 1.01
        return accepted

    monkeypatch.setattr(DepthEkf, "update", update)
    run = simulate({}, TWO_STOPS)
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "estimator_diverged", hit
    limit = Config().safety.max_abs_chi_m2
    crossed = next(e["time_s"] for e in run.estimates if abs(e["chi_m2"]) > limit)
    assert crossed < hit["time_s"] <= crossed + Config().safety.estimator_diverged_s + 2.0
    after = [c for c in run.topic("piston_command") if c["time_s"] > hit["time_s"]]
    assert after and all(c["mode"] == "emergency" for c in after)
    check_failed(run, "the estimator diverged: ")
    assert run.truth[-1]["depth_m"] < 0.05
    assert run.mcap_complete and run.max_true_depth_m <= 6.0
    # The corrupted model is the fault: the depth estimate is off only after it.
    assert all(t > 700.0 for t, _, _ in run.lying_estimates())


def stall_control_at(monkeypatch: pytest.MonkeyPatch, stall_s: float) -> None:
    """From `stall_s` of loop time the control task hangs (alive, doing nothing)."""
    real = seabotd.daemon.run_depth_control

    async def stalling(*args: Any, **kwargs: Any) -> None:
        task = asyncio.create_task(real(*args, **kwargs))
        loop = asyncio.get_running_loop()
        await asyncio.sleep(stall_s - loop.time())
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await asyncio.Event().wait()

    monkeypatch.setattr(seabotd.daemon, "run_depth_control", stalling)


def test_a_stalled_control_loop_is_surfaced_by_the_arbiter(
    simulate: Simulate, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Control hangs at 700 s (descending to 5 m): within its 5 s the safety task raises
    the emergency, and the arbiter, not control, sends the piston out."""
    stall_control_at(monkeypatch, 700.0)
    run = simulate({}, TWO_STOPS)
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "control_stalled"
    assert 705.0 <= hit["time_s"] <= 708.0
    after = [c for c in run.topic("piston_command") if c["time_s"] > hit["time_s"]]
    assert after and all(c["mode"] == "emergency" for c in after)
    check_failed(run, "control stalled")
    assert run.truth[-1]["depth_m"] < 0.05
    check_common(run, 5.0)


def test_a_stalled_control_loop_lets_the_piston_board_surface_the_float(
    simulate: Simulate, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The same stall with its rule switched off: nothing commands the piston, the piston
    task stops refreshing it, and the board's own 60 s watchdog drives it out; the stale
    estimate is not trusted (then safety's outage rule fires too)."""
    stall_control_at(monkeypatch, 700.0)
    run = simulate({"safety": {"disabled_rules": ["control_stalled"]}}, TWO_STOPS)
    commands = run.topic("piston_command")
    assert not [c for c in commands if 701.0 < c["time_s"] < 730.0]
    states = run.topic("piston_state")
    out = next(s for s in states if s["time_s"] > 700.0 and s["position_ticks"] == 0)
    assert 700.0 + 60.0 <= out["time_s"] <= 700.0 + 60.0 + 130.0  # watchdog, then the stroke
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "estimate_outage"
    assert run.truth[-1]["depth_m"] < 0.05
    assert run.code == 1


def test_a_full_disk_never_stops_the_float(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """From 300 s every write of the log fails (ENOSPC): the recorder says it is
    unhealthy, safety warns, and the mission runs to its end, exit 0."""
    real = seabotd.recorder.McapRecorder.flush

    def flush(self: seabotd.recorder.McapRecorder) -> None:
        if asyncio.get_running_loop().time() >= 300.0 and self.failure is None:
            self._failure = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            raise self._failure
        real(self)

    monkeypatch.setattr(seabotd.recorder.McapRecorder, "flush", flush)
    mission = tmp_path / "m.toml"
    mission.write_text(to_toml(TWO_STOPS))
    args = ["--sim", "--speed", "max", "--no-progress", "--log-dir", str(tmp_path / "logs")]
    code = main([*args, "--mission", str(mission)])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "recording stopped, the mission goes on" in caplog.text
    assert "safety warning: recorder: write error: No space left on device" in caplog.text
    table = out.out.splitlines()
    stops = [line.split() for line in table if line.strip().startswith(("0 ", "1 "))]
    assert [row[1] for row in stops] == ["2.00", "5.00"]  # both stops held, reported


def test_a_silent_power_board_aborts_the_mission(simulate: Simulate) -> None:
    """The power board stops answering at 300 s: the batteries are unknown 30 s later,
    the mission is given up through the control law (an abort), exit 1."""
    run = simulate(faults(fault("power", "off", 300.0)), TWO_STOPS)
    hit = first(run, "abort")
    assert hit is not None and hit["rule"] == "power_silent"
    # 30 s after the last answer, which came up to one 5 s period before the fault.
    assert 300.0 - 5.0 + 30.0 <= hit["time_s"] <= 300.0 + 30.0 + 2.0
    assert not any(s["emergency"] for s in run.topic("safety_status"))
    check_failed(run, "mission aborted: power silent for")
    assert run.truth[-1]["depth_m"] < 0.05
    check_common(run, 5.0)


def test_no_gnss_fix_at_the_surface_is_a_warning(
    simulate: Simulate, caplog: pytest.LogCaptureFixture
) -> None:
    """The receiver never gets a fix: warned after `max_no_fix_s` at the surface, the
    mission goes on, exit 0."""
    mission = {
        "version": 1,
        "start": "now",
        "waypoint": [
            {"depth_m": 0.0, "duration_s": 300.0},
            {"depth_m": 2.0, "duration_s": 300.0},
        ],
    }
    cfg = {"safety": {"max_no_fix_s": 60.0}, **faults(fault("gnss", "no_fix", 0.0))}
    run = simulate(cfg, mission)
    warned = [s for s in run.topic("safety_status") if "no GNSS fix" in s["warnings"]]
    assert warned and 60.0 <= warned[0]["time_s"] <= 75.0
    assert run.code == 0, run.stderr
    assert "safety warning: no GNSS fix after" in caplog.text
    check_common(run, 2.0)


def test_a_mission_past_its_planned_end_is_an_emergency(simulate: Simulate) -> None:
    """Without margins (no overrun allowed, eq. 19's ascent counted once) the surfacing
    at the limit velocity is slower than the ascent with the piston fully out: the float
    is still under water past the planned end, and the piston is sent out."""
    cfg = {"safety": {"max_overrun_s": 0.0, "ascent_time_factor": 1.0}}
    run = simulate(cfg, TWO_STOPS)
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "mission_overrun" and hit["time_s"] > 1200.0
    check_failed(run, "mission overrun")
    assert run.truth[-1]["depth_m"] < 0.05


def landing_mission(allowed: bool) -> dict[str, Any]:
    """2 m, then 5 m over a 4 m bottom (landing allowed or not), then 2 m again."""
    second: dict[str, Any] = {"depth_m": 5.0, "duration_s": 600, "limit_velocity_m_s": 0.04}
    if allowed:
        second["seafloor"] = True
    return {
        "version": 2,
        "start": "now",
        "step": [
            {"depth_m": 2.0, "duration_s": 600, "limit_velocity_m_s": 0.04},
            second,
            {"depth_m": 2.0, "duration_s": 600, "limit_velocity_m_s": 0.04},
        ],
    }


def worst_valid_error_m(run: Run) -> float:
    return max(
        abs(e["depth_m"] - max(0.0, run.true_depth_at(e["time_s"])))
        for e in run.estimates
        if e["valid"]
    )


def test_hitting_the_seafloor_where_landing_is_not_allowed_aborts(simulate: Simulate) -> None:
    """The bottom at 4 m under a 5 m stop: the pilot finds the float resting (it stopped
    abruptly while descending, and its piston went in), safety aborts 20 s later, and
    the float surfaces through the control law."""
    run = simulate({"sim": {"seafloor_depth_m": 4.0}}, landing_mission(allowed=False))
    touchdown = next(t["time_s"] for t in run.truth if t["depth_m"] >= 3.999)
    grounded = next(e["time_s"] for e in run.estimates if e["grounded"])
    assert touchdown < grounded <= touchdown + 10.0
    hit = first(run, "abort")
    assert hit is not None and hit["rule"] == "seafloor"
    assert grounded + 20.0 <= hit["time_s"] <= grounded + 22.0
    check_failed(run, "mission aborted: seafloor: resting on the bottom")
    assert run.truth[-1]["depth_m"] < 0.05
    assert run.max_true_depth_m <= 4.0 + 1e-6
    # The bottom is not in the model: at the impact the estimate lags the truth by up to
    # 1.5 cm for about a second (beyond its own 3 sigma), never more.
    assert worst_valid_error_m(run) < 0.02


def test_landing_where_it_is_allowed_rests_and_teaches_the_estimator_nothing_false(
    simulate: Simulate,
) -> None:
    """The same bottom with seafloor = true: the float rests until the waypoint ends,
    then lifts off to the 2 m stop and holds it as well as before the landing (the EKF
    kept V0 and chi while it rested); exit 0."""
    run = simulate({"sim": {"seafloor_depth_m": 4.0}}, landing_mission(allowed=True))
    assert run.code == 0, run.stderr
    assert not any(s["action"] for s in run.topic("safety_status"))
    on_bottom = [t for t in run.truth if 700.0 <= t["time_s"] < 1200.0]
    assert all(t["depth_m"] >= 3.99 for t in on_bottom)
    grounded = [e for e in run.estimates if 700.0 <= e["time_s"] < 1200.0]
    assert grounded and all(e["grounded"] and e["valid"] for e in grounded)
    v0 = [e["v0_m3"] for e in grounded]
    assert max(v0) - min(v0) < 1e-7  # held, not learnt from a float that cannot move
    # The last stop after lift-off, measured on the truth over its second half.
    last = [t["depth_m"] for t in run.truth if 1500.0 <= t["time_s"] < 1800.0]
    assert max(abs(z - 2.0) for z in last) < 0.01
    overshoot = min(t["depth_m"] for t in run.truth if 1200.0 <= t["time_s"] < 1800.0)
    assert overshoot > 2.0 - 0.01  # rising to 2 m it did not shoot above it
    assert worst_valid_error_m(run) < 0.02


@pytest.mark.parametrize("drop", [0.3, 0.45])
def test_a_landing_with_readings_lost_rests_still(simulate: Simulate, drop: float) -> None:
    """The same landing with 30 % or 45 % of the pressure transfers lost from 300 s.
    In each gap the estimate sank on through the bottom, the readings refuted it, and
    the piston went out and in again: never found resting, the float moved its piston
    on the bottom 44-76 % of the time, and a reading after a gap, judged against that
    estimate (or against one that had re-locked since), 'jumped': every such landing
    surfaced the float. Now it rests still, and the mission ends, exit 0."""
    lost = {**fault("pressure", "intermittent", 300.0), "drop_probability": drop}
    run = simulate(faults(lost, seafloor_depth_m=4.0), landing_mission(True))
    assert run.code == 0, run.stderr
    assert not any(s["emergency"] for s in run.topic("safety_status"))
    resting = [e for e in run.estimates if 800.0 <= e["time_s"] < 1200.0]
    assert sum(e["grounded"] for e in resting) > 0.9 * len(resting)
    motor = [t["motor_time_s"] for t in run.truth if 800.0 <= t["time_s"] < 1200.0]
    assert (motor[-1] - motor[0]) / 400.0 < 0.05
    last = [t["depth_m"] for t in run.truth if 1500.0 <= t["time_s"] < 1800.0]
    assert max(abs(z - 2.0) for z in last) < 0.05


@pytest.mark.parametrize(("gap_s", "bias_pa"), [(10.0, -6_035.0), (15.0, -10_055.0)])
def test_an_offset_after_a_gap_where_landing_is_allowed_is_no_landing(
    simulate: Simulate, gap_s: float, bias_pa: float
) -> None:
    """Sinking at 9 cm/s to a 20 m stop that allows landing, no bottom: a 10 or 15 s
    outage, then readings 0.6 or 1 m shallow (beyond 5 cm/s of the gap). Where a
    landing in the gap would put the float, but moving on: taken for a landing, they
    kept the float 0.6-1 m deeper than it knew for the rest of the mission, exit 0."""
    mission = {
        "version": 2,
        "start": "now",
        "step": [
            {"depth_m": 20.0, "duration_s": 600, "limit_velocity_m_s": 0.09, "seafloor": True}
        ],
    }
    wrong = {**fault("pressure", "wrong", 150.0 + gap_s), "bias": bias_pa}
    run = simulate(faults(fault("pressure", "nack", 150.0, gap_s), wrong), mission)
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "pressure_jump", run.stderr
    assert hit["time_s"] <= 155.0 + gap_s
    assert run.max_true_depth_m <= 20.0


def wrong_pressure(start_s: float, bias_pa: float) -> dict[str, Any]:
    return {**fault("pressure", "wrong", start_s), "bias": bias_pa}


@pytest.mark.parametrize("bias_pa", [2_000.0, -2_000.0, 20_000.0], ids=["+20 cm", "-20 cm", "+2 m"])
def test_a_pressure_offset_appearing_mid_dive_surfaces_the_float(
    simulate: Simulate, bias_pa: float
) -> None:
    """At 700 s (descending to 5 m) the sensor starts reading `bias_pa` off, plausibly.
    Its first reading is refused as a jump, the next ones agree with each other and are
    trusted again: the readings came back where no float can have gone, an emergency."""
    run = simulate(faults(wrong_pressure(700.0, bias_pa)), TWO_STOPS)
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "pressure_jump"
    assert 700.0 < hit["time_s"] <= 703.0
    check_failed(run, "the pressure readings jumped under water")
    assert run.max_true_depth_m <= 5.0 + 0.05  # a reading 20 cm shallow never took it deeper
    assert run.truth[-1]["depth_m"] < 0.05


@pytest.mark.parametrize("air_pa", [97_000.0, 104_000.0], ids=["970 hPa", "1040 hPa"])
def test_the_weather_does_not_keep_the_float_from_diving(simulate: Simulate, air_pa: float) -> None:
    """Before the fix a 1040 hPa day (readings 0.27 m 'deep' against the standard
    atmosphere) kept the float from ever measuring its surface pressure: dive abandoned."""
    run = simulate({"sim": {"atmospheric_pressure_pa": air_pa}}, TWO_STOPS)
    assert run.code == 0, run.stderr
    held = [t["depth_m"] for t in run.truth if 1000.0 <= t["time_s"] < 1200.0]
    assert max(abs(z - 5.0) for z in held) < 0.01
    check_common(run, 5.0)


SURFACE_THEN_10_M = {
    "version": 1,
    "waypoint": [{"depth_m": 0.0, "duration_s": 300}, {"depth_m": 10.0, "duration_s": 900}],
}


@pytest.mark.parametrize("bias_pa", [-10_000.0, -3_000.0], ids=["-1 m", "-30 cm"])
def test_a_pressure_offset_appearing_at_the_surface_is_measured_before_the_dive(
    simulate: Simulate, bias_pa: float
) -> None:
    """At 200 s, resting at the surface after its reference was taken, the sensor
    starts reading `bias_pa` off (the float seems above the water). The reference keeps
    rolling while the float rests, so the offset is measured before the dive: the 10 m
    stop is held at 10 m. Before, the reference was taken once per surfacing and the
    float held a true 10.99 m (-1 m), exit 0. (An offset the other way, the float
    seemingly 30 cm deep while it floats, is not taken for the surface: the mission
    fails at the surface, never deeper.)"""
    run = simulate(faults(wrong_pressure(200.0, bias_pa)), SURFACE_THEN_10_M)
    held = [t["depth_m"] for t in run.truth if 1000.0 <= t["time_s"] < 1200.0]
    assert held and max(abs(z - 10.0) for z in held) < 0.01, (min(held), max(held))
    assert run.code == 0, run.stderr


@pytest.mark.parametrize("air_step_pa", [-500.0, 500.0])
def test_a_long_wait_at_the_surface_follows_the_weather(
    simulate: Simulate, air_step_pa: float
) -> None:
    """The air pressure changes by 5 hPa (5 cm of water) during an hour at the surface
    (seen as an offset of the readings from 2000 s): the stop is still held at 10 m."""
    mission = {
        "version": 1,
        "waypoint": [{"depth_m": 0.0, "duration_s": 3600}, {"depth_m": 10.0, "duration_s": 900}],
    }
    run = simulate(faults(wrong_pressure(2000.0, air_step_pa)), mission)
    held = [t["depth_m"] for t in run.truth if 4300.0 <= t["time_s"] < 4500.0]
    assert held and max(abs(z - 10.0) for z in held) < 0.01, (min(held), max(held))
    assert run.code == 0, run.stderr


def test_a_jammed_piston_then_no_pressure_is_never_reported_up(simulate: Simulate) -> None:
    """A double fault: the piston jams in while the float is heavy (500 s), then the
    pressure sensor goes silent (520 s). Nothing measures the depth, but the board still
    answers that its piston is in: the surfacing deadline no longer reports the float up
    (it did, for 60 s, while it sank through 33-45 m)."""
    mission = {
        "version": 1,
        "waypoint": [
            {"depth_m": 0.0, "duration_s": 300},
            {"depth_m": 10.0, "duration_s": 900},
            {"depth_m": 3.0, "duration_s": 400},
        ],
    }
    run = simulate(faults(fault("piston", "jam", 500.0), fault("pressure", "off", 520.0)), mission)
    assert run.surfaced_while_deep() == []
    assert run.code != 0
    assert run.failure_line.endswith("(still deep at the surfacing deadline)"), run.failure_line


@pytest.mark.parametrize(("drop", "most_moving"), [(0.05, 0.05), (0.3, 0.3)], ids=["5 %", "30 %"])
def test_a_sensor_dropping_readings_is_ridden_out(
    simulate: Simulate, drop: float, most_moving: float
) -> None:
    """5 % or 30 % of the pressure sensor's transfers fail from 300 s (at 30 %, more
    than half the readings are lost): the estimate bridges them, the stops are held,
    no emergency, exit 0. At 30 % a lost reading used to restart the plausibility
    check's confirmation, so almost no reading was trusted again: the estimate went
    invalid, and the float sank on until safety surfaced it."""
    cfg = faults({**fault("pressure", "intermittent", 300.0), "drop_probability": drop})
    run = simulate(cfg, TWO_STOPS)
    assert run.code == 0, run.stderr
    assert not any(s["emergency"] for s in run.topic("safety_status"))
    assert sum(not p["valid"] for p in run.topic("pressure_sample")) > 50
    held = [t["depth_m"] for t in run.truth if 1000.0 <= t["time_s"] < 1200.0]
    assert held and max(abs(z - 5.0) for z in held) < 0.05, (min(held), max(held))
    # Nor at the piston's expense: the velocity stays tied across gaps under 1 s. It
    # used to jump at each reading after one, and eq. 17 moved the piston 23 % (5 %
    # lost) and 40 % (30 %) of the time at this stop, against 2 % with every reading;
    # now 2 % and 20 % (the longer gaps are widened whole: an honest sigma).
    motor = [t["motor_time_s"] for t in run.truth if 1000.0 <= t["time_s"] < 1200.0]
    moving = (motor[-1] - motor[0]) / 200.0
    assert moving < most_moving, moving
    check_common(run, 5.0)


@pytest.mark.parametrize(
    "row",
    [
        {**fault("pressure", "intermittent", 300.0), "drop_probability": 0.7},
        {**fault("pressure", "slow", 300.0), "latency_s": 1.0},
    ],
    ids=["70 % of transfers lost", "1 s late (beyond its timeout)"],
)
def test_a_pressure_sensor_mostly_lost_surfaces_the_float(
    simulate: Simulate, row: dict[str, Any]
) -> None:
    """Too few readings get through (a reading takes several transfers, or each times
    out): the estimate is lost under water and the float ascends, exit 1."""
    run = simulate(faults(row), TWO_STOPS)
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "estimate_outage"
    assert 300.0 < hit["time_s"] < 300.0 + 200.0
    check_failed(run, "no trustworthy depth estimate")
    assert run.truth[-1]["depth_m"] < 0.05
    check_common(run, 5.0)


DEEP_FAST = {
    "version": 1,
    "waypoint": [{"depth_m": 45.0, "duration_s": 1800.0, "limit_velocity_m_s": 0.09}],
}


@pytest.mark.parametrize("start_s", [450.0, 580.0, 610.0])
def test_a_pressure_sensor_lost_while_braking_deep_stops_short_of_the_stop(
    simulate: Simulate, start_s: float
) -> None:
    """70 % of the transfers lost on the way to 45 m at 0.09 m/s (from 32 m, or while
    braking from 39 m or 42 m). Blind, the piston goes out, never in, and an estimate
    is valid again only after 3 s of readings: the float stops short of its stop and
    ascends. It used to hold its piston, grow heavier with every metre it sank on
    (chi), and went 1.1, 1.3 and 1.4 m past the stop before safety surfaced it; with
    the new hold alone, an estimate valid again on one reading, its velocity 2.6 cm/s
    off, still took it 1.9 m past from 32 m."""
    run = simulate(
        faults({**fault("pressure", "intermittent", start_s), "drop_probability": 0.7}),
        DEEP_FAST,
    )
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "estimate_outage"
    assert "hold" in run.modes(start_s)
    assert run.max_true_depth_m < 45.0, run.max_true_depth_m
    check_failed(run, "no trustworthy depth estimate")
    assert run.truth[-1]["depth_m"] < 0.05
    check_common(run, 45.0)


@pytest.mark.parametrize("bias_pa", [-20_000.0, 20_000.0])
def test_readings_that_come_back_offset_after_a_gap_while_braking_are_a_jump(
    simulate: Simulate, bias_pa: float
) -> None:
    """No answer from the pressure sensor for 15 s while braking for 45 m, and its readings
    offset by 2 m (up, or down) from 5 s into the gap: the first reading after it is not
    where the estimate predicted the float, a jump, and the float ascends. Judged by the
    float's speed alone (a sinking float may have gone 1.8 m either way in 15 s), the
    readings 2 m shallower were trusted: exit 0 with the float 2.3 m past its stop."""
    run = simulate(
        {
            "sim": {
                "faults": [
                    fault("pressure", "nack", 640.0, 15.0),
                    {**fault("pressure", "wrong", 645.0), "bias": bias_pa},
                ]
            }
        },
        DEEP_FAST,
    )
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "pressure_jump", hit
    assert 655.0 <= hit["time_s"] <= 660.0
    assert run.max_true_depth_m < 45.5, run.max_true_depth_m
    assert run.code == 1
    assert run.truth[-1]["depth_m"] < 0.05


def test_an_in_switch_closed_mid_stroke_is_an_emergency(simulate: Simulate) -> None:
    """At 700 s the piston board reports its in switch closed while the count says
    mid-stroke: the piston's position is not known, the float ascends within 3 s."""
    run = simulate(faults(fault("piston", "switch_in", 700.0)), TWO_STOPS)
    hit = first(run, "emergency")
    assert hit is not None and hit["rule"] == "piston_switches"
    assert 700.0 + 3.0 <= hit["time_s"] <= 700.0 + 6.0
    check_failed(run, "piston switches: the in switch closed at")
    assert run.truth[-1]["depth_m"] < 0.05
