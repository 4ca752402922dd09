"""The safety rules' actions, precedence and switches (pure)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

from seabotd.safety.rules import (
    RULES,
    Action,
    SafetyInputs,
    SafetyLimits,
    Since,
    evaluate,
    verdict,
)

LIMITS = SafetyLimits(
    max_depth_m=6.0,
    max_estimate_outage_s=30.0,
    max_piston_outage_s=10.0,
    max_surface_wait_s=600.0,
    max_humidity_pct=70.0,
    max_internal_pressure_pa=85_000.0,
    min_pack_v=10.0,
    depth_limit_s=3.0,
    piston_switches_s=3.0,
    max_hull_pressure_rise_pa=2000.0,
    seafloor_s=20.0,
    max_control_silence_s=5.0,
    max_overrun_s=600.0,
    min_free_disk_bytes=100e6,
    max_no_fix_s=900.0,
    max_loop_lag_s=1.0,
    v0_range_m3=(-1.7e-4, 3.4e-4),
    max_abs_chi_m2=2e-5,
    estimator_diverged_s=3.0,
)
QUIET = SafetyInputs(depth_m=3.0, estimate_outage_s=0.0)

# One input that fires each rule, and nothing else.
FIRES: dict[str, dict[str, Any]] = {
    "depth_limit": {"depth_m": 6.5, "depth_over_s": 3.0},
    "sinking": {"sinking": True},
    "over_range": {"over_range_s": 6.0},
    "leak_humidity": {"humidity_pct": 71.0},
    "leak_pressure": {"internal_pressure_pa": 86_000.0},
    "leak_gas_law": {"hull_pressure_excess_pa": 2100.0},
    "battery_low": {"highest_pack_v": 9.9},
    "piston_jam": {"piston_fault": "jam: position 1139 for 3.0 s"},
    "piston_switches": {
        "piston_fault": "switches: in switch closed at 800 ticks",
        "piston_outage_s": 3.0,
    },
    "piston_outage": {"piston_outage_s": 11.0},
    "control_stalled": {"control_silence_s": 6.0},
    "estimate_outage": {"estimate_outage_s": 31.0},
    "pressure_jump": {"jumped": True},
    "pressure_contradicted": {"contradicted_m": 1.0},
    "mission_overrun": {"overrun_s": 601.0},
    "surface_wait": {"surface_wait_s": 601.0},
    "energy": {"energy_wh": 40.0, "energy_needed_wh": 41.0},
    "seafloor": {"seafloor_s": 20.0},
    "power_silent": {"required_silent": (("power", 31.0, 30.0, ""),)},
    "sensor_silent": {"silent": (("internal_sensor", 3.5, 3.0, "I2C 0x76: NACK"),)},
    "disk": {"free_disk_bytes": 50e6},
    "no_gnss_fix": {"no_fix_s": 901.0},
    "loop_lag": {"loop_lag_s": 1.5},
    "estimator_diverged": {"diverged_s": 3.5, "v0_m3": 1.5e-4, "chi_m2": 3e-5},
}


def _with(**changes: Any) -> SafetyInputs:
    return dataclasses.replace(QUIET, **changes)


def test_nothing_fires_inside_the_limits() -> None:
    assert evaluate(QUIET, LIMITS) == ()
    assert verdict(QUIET, LIMITS) is None


def test_every_rule_has_an_input_that_fires_it() -> None:
    assert set(FIRES) == set(RULES)


@pytest.mark.parametrize("rule", list(RULES))
def test_each_rule_fires_alone_with_its_action(rule: str) -> None:
    found = evaluate(_with(**FIRES[rule]), LIMITS)
    assert [f.rule for f in found] == [rule]
    assert found[0].action == RULES[rule]
    assert found[0].cause


@pytest.mark.parametrize("rule", list(RULES))
def test_each_rule_can_be_switched_off(rule: str) -> None:
    limits = dataclasses.replace(LIMITS, disabled=frozenset({rule}))
    assert evaluate(_with(**FIRES[rule]), limits) == ()


def test_just_below_each_threshold_nothing_fires() -> None:
    below = {
        "depth_limit": {"depth_m": 6.5, "depth_over_s": 2.9},
        "leak_gas_law": {"hull_pressure_excess_pa": 1900.0},
        "piston_switches": {"piston_fault": "switches: both closed", "piston_outage_s": 2.0},
        "energy": {"energy_wh": 42.0, "energy_needed_wh": 41.0},
        "seafloor": {"seafloor_s": 19.0},
        "no_gnss_fix": {"no_fix_s": 899.0},
        "loop_lag": {"loop_lag_s": 0.9},
        "disk": {"free_disk_bytes": 150e6},
    }
    for rule, changes in below.items():
        assert evaluate(_with(**changes), LIMITS) == (), rule


def test_landing_allowed_silences_the_seafloor_rule() -> None:
    assert evaluate(_with(seafloor_s=100.0, landing_allowed=True), LIMITS) == ()


def test_unknown_energy_or_need_never_aborts() -> None:
    assert evaluate(_with(energy_wh=None, energy_needed_wh=100.0), LIMITS) == ()
    assert evaluate(_with(energy_wh=1.0, energy_needed_wh=None), LIMITS) == ()


def test_a_recorder_fault_is_a_warning_whatever_the_free_space() -> None:
    found = evaluate(_with(recorder_fault="write error: No space left"), LIMITS)
    assert [(f.rule, f.action) for f in found] == [("disk", Action.WARN)]
    assert "No space left" in found[0].cause


def test_emergency_outranks_abort_outranks_warn() -> None:
    everything = _with(
        loop_lag_s=5.0, energy_wh=1.0, energy_needed_wh=5.0, humidity_pct=90.0, seafloor_s=30.0
    )
    found = evaluate(everything, LIMITS)
    assert [f.rule for f in found] == ["leak_humidity", "energy", "seafloor", "loop_lag"]
    assert [f.action for f in found] == sorted((f.action for f in found), reverse=True)
    first = verdict(everything, LIMITS)
    assert first is not None and first.action == Action.EMERGENCY


def test_the_actions_are_ordered() -> None:
    assert Action.WARN < Action.ABORT < Action.EMERGENCY
    assert Action.ABORT.word == "abort"


def test_since_counts_how_long_a_condition_holds() -> None:
    since = Since()
    assert since.update(0.0, False) == 0.0
    assert since.update(1.0, True) == 0.0
    assert since.update(4.5, True) == 3.5
    assert since.update(5.0, False) == 0.0
    assert since.update(6.0, True) == 0.0
    assert math.isclose(since.update(26.0, True), 20.0)


def test_a_silent_device_is_said_silent_with_its_drivers_reason() -> None:
    """A pressure sensor that answers garbage is 'silent' to safety (no valid reading):
    the cause says why its driver put it down, not only for how long."""
    (found,) = evaluate(_with(**FIRES["sensor_silent"]), LIMITS)
    assert found.cause == "internal_sensor silent for 4 s (limit 3 s): I2C 0x76: NACK"
    (found,) = evaluate(_with(**FIRES["power_silent"]), LIMITS)
    assert found.cause == "power silent for 31 s (limit 30 s)"
