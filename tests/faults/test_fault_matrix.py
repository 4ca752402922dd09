"""The fault matrix: each fault at the moment it hurts most, end to end through the CLI.

Every row asserts the action taken and its deadline, the exit code and its one-line
cause, that the float never went deeper than its deepest target plus one metre, that
every estimate published as valid was within 3 sigma (and 0.2 m) of the truth, and that
the MCAP log was closed with its summary.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from seabotd.cli import main
from seabotd.config import Config
from tests.faults.harness import SHORT, TWO_STOPS, Run, fault

pytestmark = pytest.mark.timeout(240)

Simulate = Callable[[dict[str, Any], dict[str, Any]], Run]

# Defaults these deadlines follow: [estimation] max_prediction_s 20, [safety]
# max_estimate_outage_s 30 and max_piston_outage_s 10, the safety task's 1 s period.
BLIND_UNDER_WATER_S = 20.0 + 30.0 + 2.0
PISTON_SILENT_S = 10.0 + 2.0


def faults(*rows: dict[str, Any], **sim: Any) -> dict[str, Any]:
    return {"sim": {**sim, "faults": list(rows)}}


def check_common(run: Run, deepest_m: float) -> None:
    assert run.mcap_complete, "the MCAP log was not finished"
    assert run.max_true_depth_m <= deepest_m + 1.0
    lies = run.lying_estimates()
    assert not lies, f"{len(lies)} valid estimates off the truth, first {lies[:3]}"
    wrong = run.surfaced_while_deep()
    assert not wrong, f"reported up while deep: {wrong[:3]}"


def check_failed(run: Run, cause: str) -> None:
    assert run.code == 1, run.stderr
    assert cause in run.failure_line, run.stderr
    assert "Traceback" not in run.stderr


def test_pressure_lost_at_the_surface_never_sinks_the_float(simulate: Simulate) -> None:
    """Row 1: nack 5 s -> 255 s on a one-stop mission (2 m for 300 s)."""
    run = simulate(faults(fault("pressure", "nack", 5.0, 250.0)), SHORT)
    during = [t for t in run.truth if 6.0 <= t["time_s"] < 255.0]
    assert max(t["depth_m"] for t in during) < 0.05  # it waited at the surface
    assert "wait" in run.modes(6.0, 255.0)
    assert run.modes(6.0, 255.0) <= {"wait", "surface"}
    assert "sink" in run.modes(255.0, 300.0)  # and tried again once the sensor was back
    assert not any(e["valid"] for e in run.estimates if 30.0 <= e["time_s"] < 255.0), (
        "an estimate without readings was published as valid"
    )
    # 45 s are not enough to leave the surface: the stop was missed, and it says so.
    check_failed(run, "stops never reached: 0 (2 m)")
    assert run.emergency_at() is None
    check_common(run, 2.0)


def test_a_stop_missed_for_a_sensor_never_trusted_says_why(simulate: Simulate) -> None:
    """Garbage from the start: the float waits at the surface, and the exit line says the
    stop was missed while the pressure sensor was down, and why its driver said so."""
    run = simulate(faults(fault("pressure", "garbage", 0.0)), SHORT)
    assert max(t["depth_m"] for t in run.truth) < 0.05
    check_failed(run, "stops never reached: 0 (2 m) (warnings: pressure silent for ")
    assert ": 89BSD at 0x77: " in run.failure_line, run.failure_line
    check_common(run, 2.0)


def test_pressure_lost_at_the_surface_gives_up_after_the_configured_wait(
    simulate: Simulate,
) -> None:
    cfg = faults(fault("pressure", "nack", 5.0))
    cfg["mission"] = {"max_surface_wait_s": 120.0}
    run = simulate(cfg, TWO_STOPS)
    emergency = run.emergency_at()
    assert emergency is not None and 120.0 <= emergency <= 5.0 + 120.0 + 3.0
    check_failed(run, "no trustworthy pressure at the surface for")
    assert run.max_true_depth_m < 0.05
    check_common(run, 2.0)


def test_a_heavy_float_with_a_blind_sensor_is_not_reported_at_the_surface(
    simulate: Simulate,
) -> None:
    """Row 1, second half: the float sinks with its piston out; the estimate must not say 0 m."""
    cfg = faults(fault("pressure", "nack", 5.0, 250.0), piston_offset_m3=-0.05)
    run = simulate(cfg, SHORT)
    assert run.code == 1, run.stderr
    assert "Traceback" not in run.stderr
    assert run.mcap_complete
    # Sinking from the start, it is never at rest at the surface: no surface pressure
    # is adopted, so no estimate claims a depth it cannot know.
    lies = run.lying_estimates()
    assert not lies, lies[:3]


def test_garbage_before_the_first_dive_delays_it(simulate: Simulate) -> None:
    """Row 2: garbage 0 -> 10 s: no implausible sample is valid; the mission then runs."""
    run = simulate(faults(fault("pressure", "garbage", 0.0, 10.0)), TWO_STOPS)
    samples = [s for s in run.topic("pressure_sample") if s["pressure_pa"] is not None]
    assert all(85_000.0 <= s["pressure_pa"] <= 600_000.0 for s in samples if s["valid"]), (
        "an implausible pressure was published as valid"
    )
    garbage = [s for s in samples if s["time_s"] < 10.0 and abs(s["pressure_pa"] - 101_325.0) > 2e3]
    assert len(garbage) > 30 and not any(s["valid"] for s in garbage)
    assert run.code == 0, run.stderr
    assert run.max_true_depth_m > 4.9  # both stops were dived
    check_common(run, 5.0)


@pytest.mark.parametrize(
    ("name", "rows", "start_s"),
    [
        ("garbage 300-900 s (row 3)", [fault("pressure", "garbage", 300.0, 600.0)], 300.0),
        (
            "stuck 850-950 s then garbage 900-1000 s (row 4)",
            [fault("pressure", "stuck", 850.0, 100.0), fault("pressure", "garbage", 900.0, 100.0)],
            850.0,
        ),
        ("nack for good from 300 s (row 5)", [fault("pressure", "nack", 300.0)], 300.0),
        ("stuck for good from 300 s (row 5)", [fault("pressure", "stuck", 300.0)], 300.0),
        ("garbage for good mid-sink", [fault("pressure", "garbage", 60.0)], 60.0),
        ("nack mid-descent to 5 m", [fault("pressure", "nack", 630.0, 120.0)], 630.0),
    ],
)
def test_a_blind_float_under_water_ascends_and_the_run_ends(
    simulate: Simulate, name: str, rows: list[dict[str, Any]], start_s: float
) -> None:
    run = simulate(faults(*rows), TWO_STOPS)
    emergency = run.emergency_at()
    if start_s > 100.0:  # already under water when the fault began
        assert emergency is not None, name
        # The stuck sensor is caught after 10 identical readings (2 s).
        assert start_s < emergency <= start_s + 2.0 + BLIND_UNDER_WATER_S, name
        check_failed(run, "no trustworthy depth estimate")
    else:  # sinking: the float goes back up and waits, then gives up (600 s)
        check_failed(run, "no trustworthy pressure at the surface")
    # Surfaced: confirmed (by a fix or the piston), the float at the surface by the end.
    assert run.truth[-1]["depth_m"] < 0.05
    statuses = run.topic("safety_status")
    assert statuses[-1]["surfaced"] and statuses[-1]["confirmed_by"] in ("gnss fix", "piston out")
    assert run.end_s < 2 * 3600.0
    check_common(run, 5.0)


def test_the_estimator_reacquires_after_a_long_burst(simulate: Simulate) -> None:
    """Rows 3 and 4: after the fault the estimate is valid again, at the surface (the
    run ends 60 s after the GNSS fix confirmed the float up, which the garbage
    outlasted: ended before, this test saw nothing)."""
    run = simulate(faults(fault("pressure", "garbage", 300.0, 120.0)), TWO_STOPS)
    after = [e for e in run.estimates if e["time_s"] > 425.0]
    assert after and all(e["valid"] for e in after)
    assert abs(after[-1]["depth_m"]) < 0.05
    check_common(run, 5.0)


def test_a_short_burst_at_a_stop_is_ridden_out(simulate: Simulate) -> None:
    """The paper's event: 10 s of garbage at a stop; prediction bridges it, no emergency."""
    run = simulate(faults(fault("pressure", "garbage", 500.0, 10.0)), TWO_STOPS)
    assert run.emergency_at() is None
    assert run.code == 0, run.stderr
    check_common(run, 5.0)


@pytest.mark.parametrize(
    "cfg",
    [
        pytest.param(faults(piston_offset_m3=-2e-4), id="float too heavy"),
        pytest.param(faults(piston_offset_m3=-1e-5), id="float 10 mL too heavy"),
    ],
)
def test_every_emergency_ends_the_run_with_exit_1(simulate: Simulate, cfg: dict[str, Any]) -> None:
    """Row 5: whatever raised it, an emergency ends the run, exit 1, cause on one line."""
    run = simulate(cfg, TWO_STOPS)
    assert run.code == 1, run.stderr
    assert run.failure_line.startswith("seabotd: mission failed: ")
    assert run.mcap_complete
    assert "Traceback" not in run.stderr
    lies = run.lying_estimates()
    assert not lies, lies[:3]
    # Too heavy, it sinks with its piston out: never reported up, by the deadline either.
    wrong = run.surfaced_while_deep()
    assert not wrong, wrong[:3]
    assert run.failure_line.endswith("(still deep at the surfacing deadline)")


def test_an_emergency_during_the_end_of_mission_session_fails_the_run(simulate: Simulate) -> None:
    """The mission ended well; a leak latches while the float waits at the surface for
    Iridium (no service: the session lasts its whole budget). The run must not exit 0,
    and the shore must hear of the emergency: the end-of-mission message said nominal."""
    cfg = faults(leak_m3_s=1e-5, leak_start_s=400.0, iridium={"no_service": True})
    run = simulate(cfg, SHORT)
    check_failed(run, "leak")
    assert run.failure_line.endswith("(after the mission's end)")
    assert [s["why"] for s in run.topic("iridium_session")] == ["end of mission", "emergency"]
    assert run.mcap_complete


@pytest.mark.parametrize("start_s", [290.0, 298.0, 299.5, 300.0])
def test_pressure_lost_as_the_ascent_begins_gives_no_stale_valid_depth(
    simulate: Simulate, start_s: float
) -> None:
    """The last stop ends at 300 s: a sensor lost in its last seconds once left a valid,
    frozen estimate for 20 s of the ascent, up to 0.78 m off. The float still surfaces
    (the piston confirms it)."""
    run = simulate(faults(fault("pressure", "nack", start_s)), SHORT)
    assert run.mcap_complete and "Traceback" not in run.stderr
    lies = run.lying_estimates()
    assert not lies, f"{len(lies)} valid estimates off the truth, first {lies[:3]}"
    assert run.truth[-1]["depth_m"] < 0.05


def test_garbage_over_range_on_the_ascent_is_no_evidence_of_depth(simulate: Simulate) -> None:
    """Garbage from the last second of the stop, for good: a garbage reading over the
    sensor's range, far from its full scale, once counted as 'deep at once' and gave a
    false 'too heavy' emergency to a float at the surface."""
    run = simulate(faults(fault("pressure", "garbage", 299.0)), SHORT)
    assert run.code == 0, run.stderr
    assert run.emergency_at() is None
    assert run.truth[-1]["depth_m"] < 0.05
    check_common(run, 2.0)


@pytest.mark.parametrize("bias_pa", [20_000.0, -20_000.0])
def test_readings_that_jump_are_no_longer_believed(simulate: Simulate, bias_pa: float) -> None:
    """A sensor that jumps by 2 m at a stop (a bias, readings otherwise plausible): the
    emergency is raised, and from then on no estimate built on those readings is
    valid (1397 were, 2 m off), nor do they keep the float 'deep' at the surface."""
    row = {**fault("pressure", "wrong", 200.0), "bias": bias_pa}
    run = simulate(faults(row), TWO_STOPS)
    check_failed(run, "jumped")
    assert "deadline" not in run.failure_line  # confirmed up by the piston
    statuses = run.topic("safety_status")
    assert statuses[-1]["pressure_untrusted"] and statuses[-1]["surfaced"]
    check_common(run, 5.0)


@pytest.mark.parametrize("start_s", [1201.0, 1230.0])
def test_an_offset_that_appears_on_the_way_up_is_judged_under_water(
    simulate: Simulate, start_s: float
) -> None:
    """+1 m on every reading from the start of the last ascent (1201 s), or from its
    middle (1230 s, 3 m): a jump, named within 3 s, and no estimate follows it. Before,
    the estimate was pinned to the readings from the moment the piston was sent out,
    the readings were not judged in that mode, and 257 estimates were valid 1 m off
    until GNSS fixes named the sensor wrong at the surface, 53 s later."""
    row = {**fault("pressure", "wrong", start_s), "bias": 10_000.0}
    run = simulate(faults(row), TWO_STOPS)
    check_failed(run, "jumped under water")
    emergency = run.emergency_at()
    assert emergency is not None and start_s < emergency <= start_s + 3.0
    last = run.topic("safety_status")[-1]
    assert last["surfaced"] and last["confirmed_by"] == "gnss fix"
    assert run.truth[-1]["depth_m"] < 0.05
    check_common(run, 5.0)


def test_the_ascent_is_estimated_as_under_water(simulate: Simulate) -> None:
    """On the way up, the piston out, the estimate follows the float's rise (eq. 18
    holds under water), not a still float pinned to each reading."""
    run = simulate({}, TWO_STOPS)
    assert run.code == 0, run.failure_line
    rising = [e for e in run.estimates if 1215.0 <= e["time_s"] <= 1240.0]
    assert rising and all(e["valid"] for e in rising)
    for e in rising:
        t = e["time_s"]
        true_velocity = (run.true_depth_at(t + 0.5) - run.true_depth_at(t - 0.5)) / 1.0
        assert true_velocity < -0.05  # (rising at 5-15 cm/s)
        assert abs(e["velocity_m_s"] - true_velocity) < 0.01, (e, true_velocity)
    check_common(run, 5.0)


def test_an_offset_that_appears_at_the_top_is_named_at_the_surface(
    simulate: Simulate,
) -> None:
    """+1 m from 1249 s, as the float reaches the surface (shallower than safety's
    0.5 m, where the readings are no longer judged as under water): the float reaches
    the surface reading 1 m. The GNSS fixes say it is up, so the pressure sensor is
    named wrong within seconds (before: "the float stays deep with its piston fully
    out: too heavy to surface", then "still deep at the surfacing deadline", of a float
    afloat)."""
    row = {**fault("pressure", "wrong", 1249.0), "bias": 10_000.0}
    run = simulate(faults(row), TWO_STOPS)
    check_failed(run, "GNSS fixes say the float is at the surface")
    assert "too heavy" not in run.failure_line and "deadline" not in run.failure_line
    up = next(t["time_s"] for t in run.truth if t["time_s"] > 1201.0 and t["depth_m"] < 0.0)
    emergency = run.emergency_at()
    assert emergency is not None and up < emergency <= up + 8.0
    last = run.topic("safety_status")[-1]
    assert last["surfaced"] and last["confirmed_by"] == "gnss fix"
    assert run.truth[-1]["depth_m"] < 0.05
    # And no estimate was built on the readings meanwhile: held to them once they
    # agreed, the estimate said 1 m deep, valid, for 5 s (22 estimates).
    lies = run.lying_estimates()
    assert not lies, f"{len(lies)} valid estimates off the truth, first {lies[:3]}"
    assert "0.99 m deep" in run.failure_line


def test_a_piston_jammed_deep_is_never_reported_at_the_surface(simulate: Simulate) -> None:
    """The piston jams at a stop: the float sinks, the board still answers, the pressure
    says deep. The surfacing deadline must not claim it is up."""
    run = simulate(faults(fault("piston", "jam", 200.0)), TWO_STOPS)
    check_failed(run, "piston jam")
    wrong = run.surfaced_while_deep()
    assert not wrong, wrong[:3]
    assert run.failure_line.endswith("(still deep at the surfacing deadline)")


def test_a_silent_piston_board_is_an_emergency(simulate: Simulate) -> None:
    """Row 6: piston nack from 300 s for good."""
    run = simulate(faults(fault("piston", "nack", 300.0)), TWO_STOPS)
    emergency = run.emergency_at()
    assert emergency is not None and 300.0 < emergency <= 300.0 + PISTON_SILENT_S
    check_failed(run, "piston unusable")
    # The board cannot say it is out; its firmware watchdog drives it out, and the GNSS
    # fix confirms the float up once it is (it used to wait for the deadline).
    assert "deadline" not in run.failure_line
    up = next(s for s in run.topic("safety_status") if s["time_s"] > emergency and s["surfaced"])
    assert up["confirmed_by"] == "gnss fix"
    assert run.true_depth_at(up["time_s"]) < 0.0  # its antenna was out
    assert run.truth[-1]["depth_m"] < 0.05  # its watchdog did drive it out
    check_common(run, 5.0)


@pytest.mark.parametrize("kind", ["nack", "switch_in", "stuck"])
def test_a_piston_board_failing_at_the_surface_is_known_up_at_once(
    simulate: Simulate, kind: str
) -> None:
    """The board fails at the surface, for good: the float never leaves it, and the
    GNSS fix says so within seconds of the emergency. Before, it was taken up only by
    the deadline, 300 s later: no emergency could be cleared meanwhile, and the exit
    line said the surfacing was not confirmed."""
    run = simulate(faults(fault("piston", kind, 2.0)), TWO_STOPS)
    emergency = run.emergency_at()
    assert emergency is not None and emergency <= 2.0 + PISTON_SILENT_S + 1.0
    check_failed(run, "piston")
    assert "deadline" not in run.failure_line
    up = next(s for s in run.topic("safety_status") if s["time_s"] >= emergency and s["surfaced"])
    assert up["time_s"] <= emergency + 2.0 and up["confirmed_by"] == "gnss fix"
    assert run.max_true_depth_m < 0.05
    check_common(run, 0.0)


@pytest.mark.parametrize(
    ("kind", "cause"),
    [("garbage", "piston unusable"), ("stuck", "piston unusable"), ("jam", "piston jam")],
)
@pytest.mark.parametrize("start_s", [60.0, 700.0], ids=["mid-sink", "mid-descent"])
def test_every_piston_fault_is_detected(
    simulate: Simulate, kind: str, cause: str, start_s: float
) -> None:
    """Row 7: piston garbage, stuck and jam are real, detected, and end in an ascent.

    At both moments the piston is moving, so a frozen state block shows at once (a
    board frozen while the piston rests at its set point looks like a resting piston
    until the next set point is written).
    """
    run = simulate(faults(fault("piston", kind, start_s)), TWO_STOPS)
    emergency = run.emergency_at()
    assert emergency is not None and start_s < emergency <= start_s + PISTON_SILENT_S + 5.0
    check_failed(run, cause)
    assert run.mcap_complete
    states = run.topic("piston_state")
    if kind == "garbage":  # junk is never published as the piston's state
        assert all(0 <= s["position_ticks"] <= 2400 for s in states)
    lies = run.lying_estimates()
    assert not lies, f"{len(lies)} valid estimates off the truth, first {lies[:3]}"
    if kind == "jam" and start_s > 100.0:
        # Jammed in below neutral, nothing can bring the float up (it has no drop
        # weight): it says so, and the run ends; it is never reported up.
        assert "still deep at the surfacing deadline" in run.failure_line
    else:
        assert run.max_true_depth_m <= 6.0
        assert run.truth[-1]["depth_m"] < 0.05


def test_a_leak_mid_dive_is_an_emergency(simulate: Simulate) -> None:
    """Water comes in at 2 mL/s from 400 s (at the 2 m stop): the humidity and the hull's
    pressure rise; the float ascends on the first confirmed sign, exit 1."""
    run = simulate(faults(leak_m3_s=2e-6, leak_start_s=400.0), TWO_STOPS)
    emergency = run.emergency_at()
    assert emergency is not None and 400.0 < emergency < 400.0 + 600.0
    check_failed(run, "leak: ")
    assert run.truth[-1]["depth_m"] < 0.05
    inside = [s for s in run.topic("internal_sample") if s["time_s"] <= emergency]
    assert inside[0]["humidity_pct"] < 70.0 and inside[0]["pressure_pa"] < 85_000.0
    check_common(run, 5.0)


def test_a_flat_battery_at_the_start_is_refused_before_the_dive(simulate: Simulate) -> None:
    """Every pack empty at the start (3.3 V a cell): the pre-dive checks refuse the
    mission, which never dives, and say why (a battery dropping mid-dive is below)."""
    run = simulate(faults(battery_soc=0.0), TWO_STOPS)
    check_failed(run, "refused before the dive: the batteries hold 0 Wh, the mission needs ")
    assert all(t["depth_m"] < 0.1 for t in run.truth)
    assert not any(s["phase"] == "dive" for s in run.topic("depth_setpoint"))
    assert run.mcap_complete


def test_a_device_fault_without_a_rule_does_not_end_the_mission(simulate: Simulate) -> None:
    """The GNSS and the water temperature lost under water: reported, the dive goes on."""
    cfg = faults(fault("gnss", "nack", 100.0), fault("water_temperature", "garbage", 200.0, 60.0))
    run = simulate(cfg, TWO_STOPS)
    assert run.code == 0, run.stderr
    down = {h["device"] for h in run.topic("device_health") if not h["healthy"]}
    assert {"gnss", "water_temperature"} <= down
    check_common(run, 5.0)


def test_a_battery_dropping_mid_dive_is_an_emergency(simulate: Simulate) -> None:
    """At 400 s (the 2 m stop) every pack loses a cell: 2/3 of 12.6 V is below 10 V;
    the float surfaces on the confirmed readings and says why, exit 1."""
    run = simulate(faults(fault("power", "drop", 400.0)), TWO_STOPS)
    emergency = run.emergency_at()
    packs = Config().safety.confirm_samples * Config().power.period_s
    assert emergency is not None and 400.0 < emergency <= 400.0 + packs + 6.0
    check_failed(run, "battery: every pack below 10 V")
    assert run.truth[-1]["depth_m"] < 0.05
    check_common(run, 5.0)


def test_a_piston_board_losing_half_its_transfers_is_ridden_out_truthfully(
    simulate: Simulate, caplog: pytest.LogCaptureFixture
) -> None:
    """Half the piston board's transfers lost from 300 s, for good. Before, each lost
    exchange left the estimator the piston's last report while it moved: 35 estimates
    were valid 6-10 mm off, with a sigma of 0.4 mm, on the way down to 5 m. Retried at
    once (`TRANSFER_ATTEMPTS`), no estimate is off, and the stop is held."""
    row = {**fault("piston", "intermittent", 300.0), "drop_probability": 0.5}
    run = simulate(faults(row), TWO_STOPS)
    assert run.code == 0, run.failure_line
    stop = [t["depth_m"] for t in run.truth if 900.0 <= t["time_s"] <= 1190.0]
    assert stop and all(abs(z - 5.0) < 0.02 for z in stop)
    saved = [r.getMessage() for r in caplog.records if "when retried" in r.getMessage()]
    assert saved and saved[0].startswith("piston board: ")
    check_common(run, 5.0)


def test_a_flaky_power_board_does_not_abort_the_mission(
    simulate: Simulate, caplog: pytest.LogCaptureFixture
) -> None:
    """The power board loses 30 % of its transfers from 100 s to the end. Each reading
    is two transfers: before, every other one failed, six in a row came within
    minutes, and the mission aborted on 30 s of power silence. Retried at once
    (`TRANSFER_ATTEMPTS`), the mission runs to its end and the retries are reported."""
    row = {**fault("power", "intermittent", 100.0), "drop_probability": 0.3}
    run = simulate(faults(row), TWO_STOPS)
    assert run.code == 0, run.failure_line
    batteries = [b["time_s"] for b in run.topic("battery_state") if b["time_s"] >= 100.0]
    gaps = [b - a for a, b in itertools.pairwise(batteries)]
    assert batteries and max(gaps) < Config().safety.max_battery_silence_s
    retried = [r.getMessage() for r in caplog.records if "when retried" in r.getMessage()]
    assert retried and "since the start" in retried[0]
    check_common(run, 5.0)


@pytest.mark.parametrize("device", ["imu", "internal_sensor", "water_temperature", "gnss"])
def test_an_optional_device_off_for_good_does_not_stop_the_mission(
    simulate: Simulate, device: str
) -> None:
    """Not required to dive: reported down, the mission runs to its end, exit 0. (The
    internal sensor's loss is a lost leak detector: reported, not an emergency.)"""
    run = simulate(faults(fault(device, "off", 100.0)), TWO_STOPS)
    assert run.code == 0, run.stderr
    down = [h for h in run.topic("device_health") if h["device"] == device and not h["healthy"]]
    assert down and 100.0 <= down[0]["time_s"] < 112.0
    check_common(run, 5.0)


def test_a_wrong_piston_board_refuses_the_dive(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An identity fault from the start: no dive, one line naming the board."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "[safety]\npreflight_s = 4.0\n[sim]\n"
        'faults = [{ device = "piston", kind = "identity", start_s = 0.0 }]\n'
    )
    code = main(["--sim", "--speed", "max", "--no-log", "--no-progress", "--config", str(cfg)])
    err = capsys.readouterr().err
    assert code == 1
    assert (
        "seabotd: mission failed: refusing to dive: piston on sim-i2c at 0x38: "
        "firmware 0x07, expected 0x08"
    ) in err
    assert "Traceback" not in err


def test_a_leak_detector_lost_for_good_is_said_at_the_end(simulate: Simulate) -> None:
    """The internal sensor (the leak detector, optional) stops answering at a stop, for
    good: the mission runs as planned, exit 0, and its last line says what is still
    wrong (before: one warning, 900 s of run earlier, and nothing at the end)."""
    run = simulate(faults(fault("internal_sensor", "nack", 300.0)), TWO_STOPS)
    assert run.code == 0, run.stderr
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("seabotd: mission ran as planned; warnings at the end: ")
    assert "internal_sensor silent for" in last
    check_common(run, 5.0)
    quiet = simulate({}, TWO_STOPS)
    assert quiet.code == 0 and "warnings at the end" not in quiet.stderr


SURFACE_LEG: dict[str, Any] = {  # 2 m, a surface leg driving 40 m north, then 3 m
    "version": 2,
    "start": "now",
    "step": [
        {"depth_m": 2.0, "duration_s": 300},
        {
            "depth_m": 0.0,
            "duration_s": 400,
            "goto": {"lat_deg": 48.19857, "lon_deg": -3.0168, "radius_m": 5.0},
            "wait": {"gnss_fix_s": 120, "iridium": True},
        },
        {"depth_m": 3.0, "duration_s": 1200},
    ],
}


def test_an_offset_taken_at_the_surface_is_measured_before_the_next_dive(
    simulate: Simulate, caplog: pytest.LogCaptureFixture
) -> None:
    """+0.3 m on every reading from 380 s, as the float drives on the surface with fixes
    all along: the surface pressure is measured again there, and the 3 m stop is held at
    3 m. Before, the float dived with the offset: 7555 estimates 0.3 m off, the stop held
    at 2.70 m, exit 0."""
    row = {**fault("pressure", "wrong", 380.0), "bias": 3_000.0}
    run = simulate(faults(row), SURFACE_LEG)
    assert run.code == 0, run.stderr
    said = [r.getMessage() for r in caplog.records if "measured again" in r.getMessage()]
    assert len(said) == 1 and "+0.30 m from the last" in said[0], said
    lies = run.lying_estimates()
    assert all(t < 385.0 for t, _, _ in lies), lies[-3:]
    stop = [t["depth_m"] for t in run.truth if 1500.0 <= t["time_s"] <= 1800.0]
    assert stop and all(abs(z - 3.0) < 0.02 for z in stop)
    # (check_common but the lies: the 2 s the offset stood at the surface, above)
    assert run.mcap_complete and run.max_true_depth_m <= 3.05
    assert not run.surfaced_while_deep()


def test_a_flaky_piston_board_at_the_surface_still_dives_again(simulate: Simulate) -> None:
    """The piston board loses 30 % of its transfers from 700 s, as the float leaves the
    surface leg: it dives again and holds its 3 m stop. Before, each departure's V0,
    observed with the piston behind its reports, set a descent that floated: 1200 s of
    sink and descend within 0.3 m of the surface, "stops never reached: 2 (3 m)"."""
    row = {**fault("piston", "intermittent", 700.0), "drop_probability": 0.3}
    run = simulate(faults(row), SURFACE_LEG)
    assert run.code == 0, run.failure_line
    stop = [t["depth_m"] for t in run.truth if 1500.0 <= t["time_s"] <= 1800.0]
    assert stop and all(abs(z - 3.0) < 0.05 for z in stop)
    check_common(run, 3.0)


def test_late_readings_at_the_waypoint_change_leave_no_false_landing(simulate: Simulate) -> None:
    """Pressure readings 0.5 s late for 30 s from the change to the 5 m stop (605 s):
    the float brakes at 2.6 m and sinks on. It was found resting there (on a bottom
    40 m deeper) and its estimate held still while it sank: 3 estimates 1.5 cm off."""
    row = {**fault("pressure", "slow", 605.0, 30.0), "latency_s": 0.5}
    run = simulate(faults(row), TWO_STOPS)
    assert run.code == 0, run.stderr
    assert not any(e["grounded"] for e in run.estimates)
    check_common(run, 5.0)
