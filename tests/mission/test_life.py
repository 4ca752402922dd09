"""The float's life as a pure state machine, and its pre-dive checks."""

from __future__ import annotations

import pytest

from seabotd.mission.life import (
    Ending,
    Life,
    Phase,
    PreDiveFacts,
    PreDiveLimits,
    pre_dive_problems,
)

LIMITS = PreDiveLimits(max_humidity_pct=70.0, max_internal_pressure_pa=85_000.0)
GOOD = PreDiveFacts(
    clock_synchronised=True,
    energy_wh=200.0,
    energy_needed_wh=40.0,
    humidity_pct=30.0,
    internal_pressure_pa=70_000.0,
)


def after_self_test(serve: bool, *, mission: bool = True, resuming: bool = False) -> Life:
    return Life(serve=serve).booted().self_tested(None, resuming=resuming, mission=mission)


def test_boot_self_test_then_pre_dive_for_a_new_mission() -> None:
    life = Life(serve=False)
    assert life.phase is Phase.BOOT
    life = life.booted()
    assert life.phase is Phase.SELF_TEST
    life = life.self_tested(None, resuming=False, mission=True)
    assert life.phase is Phase.PRE_DIVE
    assert life.pre_dived().phase is Phase.MISSION


def test_a_resumed_mission_skips_the_pre_dive() -> None:
    """A restart may find the float under water: the mission goes on at once."""
    assert after_self_test(False, resuming=True).phase is Phase.MISSION


def test_a_failed_self_test_is_recovery_with_its_cause() -> None:
    life = (
        Life(serve=True)
        .booted()
        .self_tested("refusing to dive: piston board missing", resuming=True, mission=True)
    )
    assert life.phase is Phase.RECOVERY
    assert life.cause == "refusing to dive: piston board missing"


@pytest.mark.parametrize(("serve", "phase"), [(True, Phase.IDLE), (False, Phase.RECOVERY)])
def test_nothing_to_run(serve: bool, phase: Phase) -> None:
    assert after_self_test(serve, mission=False).phase is phase


def test_a_mission_done_then_the_next_or_idle_or_recovery() -> None:
    for serve in (True, False):
        life = after_self_test(serve).pre_dived().ran(Ending.DONE, idle=False)
        assert life.phase is Phase.END_OF_MISSION
        assert life.next(True).phase is Phase.PRE_DIVE
        assert life.next(False).phase is (Phase.IDLE if serve else Phase.RECOVERY)


@pytest.mark.parametrize("ending", [Ending.REFUSED, Ending.FAILED])
def test_refused_or_failed_idles_when_serving_else_stops(ending: Ending) -> None:
    mission = after_self_test(True).pre_dived()
    idle = mission.ran(ending, "refused before the dive: leak", idle=False)
    assert idle.phase is Phase.IDLE and idle.cause == "refused before the dive: leak"
    stopped = after_self_test(False).pre_dived().ran(ending, "emergency", idle=False)
    assert stopped.phase is Phase.RECOVERY and stopped.cause == "emergency"


def test_a_device_lost_ends_the_life_even_when_serving() -> None:
    life = after_self_test(True).pre_dived().ran(Ending.DEVICES, "piston board missing", idle=False)
    assert life.phase is Phase.RECOVERY
    idle = after_self_test(True, mission=False)
    assert idle.ran(Ending.DEVICES, "gone", idle=True).phase is Phase.RECOVERY


def test_an_idle_period_that_ran_out_stays_idle_until_a_mission() -> None:
    idle = after_self_test(True, mission=False).ran(Ending.DONE, idle=True)
    assert idle.phase is Phase.IDLE
    assert idle.next(False).phase is Phase.IDLE
    assert idle.next(True).phase is Phase.PRE_DIVE


def test_sleep_accepted_is_final_refused_goes_on() -> None:
    done = after_self_test(True).pre_dived().ran(Ending.DONE, idle=False)
    asleep = done.asleep(True, "2026-12-18T06:00:00+00:00")
    assert asleep.phase is Phase.SLEEP and "2026-12-18T06:00" in asleep.cause
    awake = done.asleep(False, "2026-12-18T06:00:00+00:00", "battery low")
    assert awake.phase is Phase.END_OF_MISSION and "refused: battery low" in awake.cause
    with pytest.raises(ValueError, match="sleep asked in phase sleep"):
        asleep.asleep(True, "later")


def test_transitions_out_of_order_are_refused() -> None:
    with pytest.raises(ValueError, match="expected phase self_test"):
        Life().self_tested(None, resuming=False, mission=True)
    with pytest.raises(ValueError, match="expected phase mission"):
        after_self_test(False).ran(Ending.DONE, idle=False)  # still in pre_dive
    with pytest.raises(ValueError, match="no next run from phase pre_dive"):
        after_self_test(False).next(True)


def test_pre_dive_clear() -> None:
    verdict = pre_dive_problems(GOOD, LIMITS)
    assert verdict.clear and verdict.refused == () and verdict.waiting == ()


def test_pre_dive_refuses_each_unsafe_fact_with_its_figures() -> None:
    facts = PreDiveFacts(
        clock_synchronised=True,
        energy_wh=30.4,
        energy_needed_wh=41.6,
        humidity_pct=81.0,
        internal_pressure_pa=90_000.0,
        emergency="leak: humidity 81 % above 70 %",
    )
    verdict = pre_dive_problems(facts, LIMITS)
    assert not verdict.clear and verdict.waiting == ()
    assert verdict.refused == (
        "an emergency is latched (leak: humidity 81 % above 70 %)",
        "the batteries hold 30 Wh, the mission needs 42 Wh",
        "leak: humidity 81 % inside the hull (limit 70 %)",
        "leak: 900 mbar inside the hull (limit 850 mbar)",
    )


def test_pre_dive_waits_for_what_it_does_not_know() -> None:
    facts = PreDiveFacts(
        clock_synchronised=False,
        energy_wh=None,
        energy_needed_wh=40.0,
        humidity_pct=None,
        internal_pressure_pa=None,
        emergency=None,
    )
    verdict = pre_dive_problems(facts, LIMITS)
    assert verdict.refused == ()
    assert verdict.waiting == (
        "safety has not reported yet",
        "the clock has not learnt UTC from GNSS",
        "no battery reading",
        "no reading of the hull's inside",
    )


def test_pre_dive_a_nan_energy_is_unknown_not_enough() -> None:
    facts = PreDiveFacts(True, float("nan"), 40.0, 30.0, 70_000.0)
    assert pre_dive_problems(facts, LIMITS).waiting == ("no battery reading",)


@pytest.mark.parametrize(
    ("humidity", "pressure", "refused"),
    [(70.0, 85_000.0, False), (70.1, 70_000.0, True), (30.0, 85_001.0, True)],
)
def test_pre_dive_leak_limits_are_strict(humidity: float, pressure: float, refused: bool) -> None:
    facts = PreDiveFacts(True, 200.0, 40.0, humidity, pressure)
    assert bool(pre_dive_problems(facts, LIMITS).refused) is refused


def test_a_switched_off_rule_switches_its_pre_dive_check_off() -> None:
    """`[safety] disabled_rules`: an operator who dives without the leak sensor (or the
    energy account) is not held at the surface waiting for it."""
    facts = PreDiveFacts(True, None, 40.0, None, None)
    off = PreDiveLimits(70.0, 85_000.0, frozenset({"leak_humidity", "leak_pressure", "energy"}))
    assert pre_dive_problems(facts, off).clear
    wet = PreDiveFacts(True, 200.0, 40.0, 90.0, 90_000.0)
    only_pressure = PreDiveLimits(70.0, 85_000.0, frozenset({"leak_humidity"}))
    assert pre_dive_problems(wet, only_pressure).refused == (
        "leak: 900 mbar inside the hull (limit 850 mbar)",
    )
