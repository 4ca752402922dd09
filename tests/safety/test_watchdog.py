"""The safety task on virtual time: what it feeds the rules, how it latches, and the
verdicts it hands to the arbiter."""

from __future__ import annotations

import asyncio
import itertools
import logging
import math
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import pytest

from seabotd.bus import Bus
from seabotd.messages import (
    BatteryState,
    DepthEstimate,
    DeviceHealth,
    GnssFix,
    InternalSample,
    PistonCommand,
    PressureSample,
    SafetyStatus,
)
from seabotd.safety.arbiter import Arbiter
from seabotd.safety.rules import SafetyLimits, SurfacingMonitor
from seabotd.safety.watchdog import SafetyContext, run_safety
from tests.conftest import RunVirtual

LIMITS = SafetyLimits(
    max_depth_m=30.0,
    max_estimate_outage_s=30.0,
    max_humidity_pct=70.0,
    max_hull_pressure_rise_pa=2000.0,
    seafloor_s=20.0,
    max_control_silence_s=5.0,
    max_overrun_s=60.0,
    max_no_fix_s=100.0,
)
Step = Callable[[Bus, float], None]


def _estimate(t: float, depth: float, velocity: float = 0.0) -> DepthEstimate:
    return DepthEstimate(t, depth, velocity, 1e-4, 2e-6, True, 1e-6, 1e-8, 1e-12, 1e-14, 0.0, 0)


def _control(t: float) -> PistonCommand:
    return PistonCommand(t, 1200, -6e-5, 0.0, "control")


def _run(
    run_virtual: RunVirtual,
    seconds: int,
    step: Step,
    context: SafetyContext | None = None,
    limits: SafetyLimits = LIMITS,
    abortable: bool = True,
) -> list[SafetyStatus]:
    """Run the safety task for `seconds`, calling `step(bus, t)` every second first."""

    async def scenario() -> list[SafetyStatus]:
        loop = asyncio.get_running_loop()
        bus = Bus()
        statuses = bus.subscribe(SafetyStatus, maxsize=100_000)
        ctx = context or SafetyContext()
        task = asyncio.create_task(
            run_safety(bus, limits, SurfacingMonitor(30.0, 300.0), context=ctx, abortable=abortable)
        )
        for _ in range(seconds):
            step(bus, loop.time())
            await asyncio.sleep(1.0)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        return statuses.drain()

    return run_virtual(scenario())


def first(statuses: list[SafetyStatus], action: str) -> SafetyStatus | None:
    return next((s for s in statuses if s.action == action), None)


def diving(bus: Bus, t: float, depth: float = 10.0) -> None:
    bus.publish(_control(t))
    bus.publish(_estimate(t, depth))


def test_the_gas_law_tells_a_warming_hull_from_a_leak(run_virtual: RunVirtual) -> None:
    """The hull warms 10 K over 100 s (its pressure follows P0 T / T0: no alarm), then
    water takes the air's room: 25 mbar more is a leak."""

    def step(bus: Bus, t: float) -> None:
        diving(bus, t)
        temp_c = 20.0 + min(t, 100.0) * 0.1
        p = 80_000.0 * (temp_c + 273.15) / 293.15 + (2500.0 if t >= 150.0 else 0.0)
        bus.publish(InternalSample(t, p, temp_c, 30.0))

    got = _run(run_virtual, 200, step)
    assert all(not s.emergency for s in got if s.time_s < 150.0)
    hit = first(got, "emergency")
    assert hit is not None and 150.0 <= hit.time_s <= 154.0
    assert hit.rule == "leak_gas_law" and "25.0 mbar above" in hit.reason


def test_too_little_energy_aborts_and_stays_aborted(run_virtual: RunVirtual) -> None:
    def step(bus: Bus, t: float) -> None:
        diving(bus, t)
        left = 80.0 if t < 50.0 or t > 100.0 else 30.0
        bus.publish(BatteryState(t, 12.0, 12.0, 12.0, 12.0, 12.0, left))

    context = SafetyContext(energy_needed_wh=lambda now: 50.0)
    got = _run(run_virtual, 130, step, context)
    hit = first(got, "abort")
    assert hit is not None and 50.0 <= hit.time_s <= 54.0
    assert hit.rule == "energy" and "30 Wh left" in hit.reason and not hit.emergency
    assert all(s.action == "abort" for s in got if s.time_s >= hit.time_s)  # latched


def test_an_emergency_outranks_an_abort(run_virtual: RunVirtual) -> None:
    def step(bus: Bus, t: float) -> None:
        diving(bus, t)
        bus.publish(BatteryState(t, 12.0, 12.0, 12.0, 12.0, 12.0, 10.0))
        bus.publish(InternalSample(t, 80_000.0, 20.0, 90.0 if t >= 20.0 else 30.0))

    got = _run(run_virtual, 40, step, SafetyContext(energy_needed_wh=lambda now: 50.0))
    assert got[5].action == "abort"
    assert got[-1].action == "emergency" and got[-1].rule == "leak_humidity"


def test_a_float_resting_on_the_bottom_aborts_unless_landing_is_allowed(
    run_virtual: RunVirtual,
) -> None:
    def step(bus: Bus, t: float) -> None:
        bus.publish(_control(t))
        landed = t >= 30.0  # the pilot finds the float resting on the bottom
        estimate = _estimate(t, 12.0 if landed else t * 0.4, 0.0 if landed else 0.4)
        bus.publish(replace(estimate, grounded=landed))

    got = _run(run_virtual, 70, step)
    hit = first(got, "abort")
    assert hit is not None and 50.0 <= hit.time_s <= 53.0 and hit.rule == "seafloor"
    landed = _run(run_virtual, 70, step, SafetyContext(landing_allowed=lambda: True))
    assert all(s.action == "" for s in landed)


def test_still_at_the_surface_is_not_the_bottom(run_virtual: RunVirtual) -> None:
    """A pilot that takes the float for grounded while it floats (a model gone wrong):
    resting at the surface is not resting on the seafloor."""

    def step(bus: Bus, t: float) -> None:
        bus.publish(_control(t))
        bus.publish(replace(_estimate(t, 0.01), grounded=True))

    assert all(s.rule != "seafloor" for s in _run(run_virtual, 60, step))


def test_a_diverged_estimator_is_an_emergency(run_virtual: RunVirtual) -> None:
    """chi beyond its plausible range for longer than `estimator_diverged_s`."""
    limits = replace(
        LIMITS, v0_range_m3=(-1.7e-4, 3.4e-4), max_abs_chi_m2=2e-5, estimator_diverged_s=3.0
    )

    def step(bus: Bus, t: float) -> None:
        bus.publish(_control(t))
        bus.publish(replace(_estimate(t, 5.0), chi_m2=2e-6 if t < 20.0 else 5e-5))

    got = _run(run_virtual, 40, step, limits=limits)
    hit = first(got, "emergency")
    assert hit is not None and hit.rule == "estimator_diverged" and 23.0 <= hit.time_s <= 25.0
    assert "chi 5.00e-05 m2" in hit.reason


def test_a_stalled_control_loop_is_an_emergency_the_arbiter_issues(
    run_virtual: RunVirtual,
) -> None:
    out: list[object] = []
    arbiter = Arbiter(out.append, at_surface=lambda: False)

    def step(bus: Bus, t: float) -> None:
        if t < 20.0:  # control requests through the arbiter, then stalls
            arbiter.piston(_control(t))
        bus.publish(_estimate(t, 10.0))

    got = _run(run_virtual, 40, step, SafetyContext(arbiter=arbiter))
    hit = first(got, "emergency")
    assert hit is not None and 25.0 <= hit.time_s <= 27.0 and hit.rule == "control_stalled"
    emergencies = [c for c in out if isinstance(c, PistonCommand) and c.mode == "emergency"]
    assert emergencies and emergencies[0].time_s == hit.time_s
    assert len(emergencies) >= 12  # again at every verdict, with nobody else commanding


def test_a_silent_optional_sensor_is_a_warning_that_clears(run_virtual: RunVirtual) -> None:
    def step(bus: Bus, t: float) -> None:
        diving(bus, t)
        if not 20.0 <= t < 40.0:
            bus.publish(InternalSample(t, 80_000.0, 20.0, 30.0))

    got = _run(run_virtual, 60, step, SafetyContext(silence_s={"internal_sensor": 3.0}))
    warned = [s for s in got if s.action == "warn"]
    assert warned and 22.0 <= warned[0].time_s <= 24.0
    assert "internal_sensor silent" in warned[0].warnings
    assert warned[-1].time_s < 41.0 and got[-1].action == ""


def test_a_silent_power_board_aborts(run_virtual: RunVirtual) -> None:
    def step(bus: Bus, t: float) -> None:
        diving(bus, t)
        if t < 10.0:
            bus.publish(BatteryState(t, 12.0, 12.0, 12.0, 12.0, 12.0, 200.0))

    got = _run(run_virtual, 60, step, SafetyContext(silence_s={"power": 30.0}))
    hit = first(got, "abort")
    assert hit is not None and 39.0 <= hit.time_s <= 42.0 and hit.rule == "power_silent"


def test_a_mission_overrun_under_water_is_an_emergency(run_virtual: RunVirtual) -> None:
    got = _run(run_virtual, 120, diving, SafetyContext(mission_end_s=30.0))
    hit = first(got, "emergency")
    assert hit is not None and 90.0 <= hit.time_s <= 93.0 and hit.rule == "mission_overrun"


def test_no_gnss_fix_at_the_surface_warns_until_one_comes(run_virtual: RunVirtual) -> None:
    def step(bus: Bus, t: float) -> None:
        bus.publish(PistonCommand(t, 0, 0.0, 0.0, "surface"))
        bus.publish(_estimate(t, 0.1))
        if t >= 150.0:
            bus.publish(GnssFix(t, "", 48.2, -3.0, 1, 8, 0.9, 0.0, 0.0))
        else:
            bus.publish(GnssFix(t, "", math.nan, math.nan, 0, 0, 99.0, 0.0, 0.0))

    got = _run(run_virtual, 170, step)
    warned = [s for s in got if "no GNSS fix" in s.warnings]
    assert warned and 100.0 <= warned[0].time_s <= 103.0
    assert warned[-1].time_s <= 151.0 and got[-1].warnings == ""


def test_a_fresh_fix_confirms_the_float_up_without_the_piston(run_virtual: RunVirtual) -> None:
    """The piston is sent out but its board is silent (no state at all): a fix with a
    position confirms the float up at once; a fix without one, or one older than
    FIX_FRESH_S, does not (before: only the deadline, 300 s later)."""

    def step(bus: Bus, t: float) -> None:
        bus.publish(PistonCommand(t, 0, 0.0, 0.0, "surface"))
        bus.publish(_estimate(t, 0.1))
        if t == 20.0:  # a fix that stops: stale from 23 s on, before it is ever judged
            bus.publish(GnssFix(t - 3.0, "", 48.2, -3.0, 1, 8, 0.9, 0.0, 0.0))
        elif t >= 40.0:
            bus.publish(GnssFix(t, "", 48.2, -3.0, 1, 8, 0.9, 0.0, 0.0))
        else:
            bus.publish(GnssFix(t, "", math.nan, math.nan, 0, 0, 99.0, 0.0, 0.0))

    got = _run(run_virtual, 60, step)
    assert not any(s.surfaced for s in got if s.time_s < 40.0)
    up = next(s for s in got if s.surfaced)
    assert 40.0 <= up.time_s <= 42.0 and up.confirmed_by == "gnss fix"


@pytest.mark.parametrize("deep_s", [4, 7])
def test_fixes_that_go_on_while_the_pressure_says_deep_condemn_the_sensor(
    run_virtual: RunVirtual, deep_s: int
) -> None:
    """No fix comes through water: fixes for FIX_CONTRADICTS_S (5 s) while every
    reading says 1 m deep are a pressure sensor gone wrong, an emergency that names it,
    and from then on its readings are not believed (the fix confirms the float up).
    Before, the piston out and the readings deep said "too heavy to surface"."""

    def step(bus: Bus, t: float) -> None:
        bus.publish(PistonCommand(t, 0, 0.0, 0.0, "surface"))
        deep = 20.0 <= t < 20.0 + deep_s
        bus.publish(_estimate(t, 1.0 if deep else 0.05))
        bus.publish(PressureSample(t, 101_325.0 + (1.0 if deep else 0.05) * 10_000.0, 10.0))
        bus.publish(GnssFix(t, "", 48.2, -3.0, 1, 8, 0.9, 0.0, 0.0))

    got = _run(run_virtual, 40, step)
    hit = first(got, "emergency")
    if deep_s < 5:
        assert hit is None and got[-1].surfaced and got[-1].confirmed_by == "gnss fix"
        return
    assert hit is not None and 24.0 <= hit.time_s <= 27.0
    assert hit.rule == "pressure_contradicted" and "1.00 m deep" in hit.reason
    assert got[-1].pressure_untrusted and got[-1].surfaced
    assert got[-1].confirmed_by == "gnss fix"


def test_readings_deep_without_a_fresh_fix_are_no_contradiction(run_virtual: RunVirtual) -> None:
    def step(bus: Bus, t: float) -> None:
        bus.publish(PistonCommand(t, 0, 0.0, 0.0, "surface"))
        bus.publish(_estimate(t, 1.0 if t >= 12.0 else 0.05))
        if t < 10.0:  # fixes until 10 s (the float at the surface), then none
            bus.publish(GnssFix(t, "", 48.2, -3.0, 1, 8, 0.9, 0.0, 0.0))

    got = _run(run_virtual, 40, step)
    assert first(got, "emergency") is None


def test_a_recorder_that_cannot_write_is_a_warning(run_virtual: RunVirtual) -> None:
    def step(bus: Bus, t: float) -> None:
        diving(bus, t)
        if t == 10.0:
            bus.publish(DeviceHealth(t, "recorder", False, "write error: No space left"))

    got = _run(run_virtual, 20, step)
    assert got[-1].action == "warn" and "No space left" in got[-1].warnings
    assert not any(s.emergency for s in got)


def test_a_switched_off_rule_does_not_fire(run_virtual: RunVirtual) -> None:
    limits = replace(LIMITS, disabled=frozenset({"mission_overrun"}))
    got = _run(run_virtual, 120, diving, SafetyContext(mission_end_s=30.0), limits)
    assert all(s.action == "" for s in got)


def test_idle_at_the_surface_an_abort_is_only_a_warning(run_virtual: RunVirtual) -> None:
    """A serving float between missions has nothing to give up: a low battery is
    reported, and the idle period is not cut short (which would open a session each
    time)."""

    def step(bus: Bus, t: float) -> None:
        bus.publish(PistonCommand(t, 0, 0.0, 0.0, "surface"))
        bus.publish(_estimate(t, 0.1))
        bus.publish(BatteryState(t, 12.0, 12.0, 12.0, 12.0, 12.0, 5.0))

    got = _run(
        run_virtual, 20, step, SafetyContext(energy_needed_wh=lambda now: 50.0), abortable=False
    )
    assert all(s.action in ("", "warn") for s in got)
    assert "energy: 5 Wh left" in got[-1].warnings


def test_a_flickering_warning_is_logged_once(
    run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    """The internal sensor drops out 3 s in every 5 for a minute: the status says so
    each time, the log once when it begins and once when it has been over for 30 s."""

    def step(bus: Bus, t: float) -> None:
        diving(bus, t)
        if t >= 60.0 or t % 5.0 < 1.0:
            bus.publish(InternalSample(t, 80_000.0, 20.0, 30.0))

    with caplog.at_level(logging.INFO, logger="seabotd.safety"):
        got = _run(run_virtual, 120, step, SafetyContext(silence_s={"internal_sensor": 2.0}))
    flickers = sum(1 for a, b in itertools.pairwise(got) if not a.warnings and b.warnings)
    assert flickers >= 5
    assert caplog.text.count("safety warning: internal_sensor silent") == 1
    assert caplog.text.count("safety warning over: internal_sensor silent") == 1


RHO_G = SafetyContext().rho_g


@pytest.mark.parametrize(
    ("speed_m_s", "offset_m", "jumps"),
    [
        (0.09, 0.0, False),  # sank on blind at 9 cm/s, as the estimate predicted
        (0.0, 2.0, True),  # still, and the readings come back 2 m deeper
        (0.09, -2.0, True),  # sinking, and the readings come back 2 m shallower
        (0.09, 0.5, False),  # half a metre deeper than predicted after 25 s: within reach
    ],
    ids=["sank on through the gap", "a jump down", "a jump up while sinking", "within reach"],
)
def test_a_gap_in_the_readings_is_judged_against_where_the_estimate_went(
    run_virtual: RunVirtual, speed_m_s: float, offset_m: float, jumps: bool
) -> None:
    """Readings lost from 10 s to 35 s, the estimate invalid meanwhile but predicting: the
    reading after the gap must be where the prediction went, within 5 cm/s of the gap
    (1.25 m). Judged as still, a float sinking on at 9 cm/s "jumped" (a false
    emergency); judged by its speed alone, readings 2 m shallower after a gap while it
    sank were "within reach", and the float sank on 2.3 m past its stop."""

    def predicted(t: float) -> float:
        return 10.0 + speed_m_s * (t - min(t, 10.0))

    def step(bus: Bus, t: float) -> None:
        blind = 10.0 <= t < 35.0
        bus.publish(_control(t))
        bus.publish(replace(_estimate(t, predicted(t), speed_m_s), valid=not blind))
        true_m = predicted(t) + (offset_m if t >= 35.0 else 0.0)
        p = 101_325.0 + RHO_G * true_m
        bus.publish(PressureSample(t, math.nan if blind else p, 10.0, valid=not blind))

    statuses = _run(run_virtual, 40, step)
    hit = first(statuses, "emergency")
    if jumps:
        assert hit is not None and hit.rule == "pressure_jump", hit
    else:
        assert hit is None, hit


def test_a_gap_is_judged_at_the_readings_times_not_the_estimates() -> None:
    """The estimate before a reading is brought to the reading's time by its velocity:
    read at the estimate's own time, a float sinking at 9 cm/s through a 0.6 s gap
    "jumped" by 13 cm (the bound there is 6 cm): half the 50 % loss runs surfaced."""
    from seabotd.safety.watchdog import _Watch

    def depth(t: float) -> float:
        return 10.0 + 0.09 * t

    def reading(t: float, valid: bool = True) -> PressureSample:
        return PressureSample(t, 101_325.0 + RHO_G * depth(t), 10.0, valid=valid)

    bus = Bus()
    watch = _Watch(bus, LIMITS, SafetyContext(), 3, 0.0)
    watch.submerged = True
    watch.take(_estimate(8.0, depth(8.0), 0.09))
    watch.take(reading(9.0))
    watch.take(reading(9.2, valid=False))
    watch.take(reading(9.6))
    assert not watch.jumped
    watch.take(reading(9.8, valid=False))
    watch.take(_estimate(9.8, depth(9.8) - 2.0, 0.09))  # the readings 2 m deeper than it
    watch.take(reading(10.2))
    assert not watch.jumped  # one reading is a suspect ...
    watch.take(reading(10.4))
    assert watch.jumped  # ... and the next one at its level confirms it


def test_a_gap_is_judged_on_the_estimate_before_the_reading() -> None:
    """The safety task takes a second of messages at a time: the latest estimate on the
    bus may have re-locked onto the readings that followed (a landing, the estimate
    pinned on the bottom). Each reading is judged on the estimate published before
    it, in the order of the stream: judged on the latest, a landing 'jumped'."""
    from seabotd.safety.watchdog import _Watch

    bus = Bus()
    ctx = SafetyContext(landing_allowed=lambda: True)
    watch = _Watch(bus, LIMITS, ctx, 3, 0.0)
    watch.submerged = True
    bottom = 101_325.0 + RHO_G * 28.0
    watch.take(_estimate(453.6, 28.065, 0.076))
    watch.take(PressureSample(453.8, bottom, 10.0, valid=True))  # landed in the gap
    watch.take(_estimate(453.8, 28.08, 0.076))
    watch.take(PressureSample(454.0, math.nan, 10.0, valid=False))
    watch.take(_estimate(454.0, 28.11, 0.076))
    watch.take(PressureSample(454.2, bottom, 10.0, valid=True))
    bus.publish(_estimate(454.8, 28.0, 0.0))  # re-locked since: not what judges 454.2
    watch.take(PressureSample(454.4, bottom, 10.0, valid=True))
    assert not watch.jumped


def _after_a_gap(*later: float, spacing_s: float = 0.2, relock: bool = False) -> bool:
    """A float sinking at 9 cm/s, its estimate right: a reading, a missed one, then
    readings `later` metres off the truth (0: right), `spacing_s` apart. `relock`: the
    estimate follows the first of them before the next is judged. Did they jump?"""
    from seabotd.safety.watchdog import _Watch

    def depth(t: float) -> float:
        return 10.0 + 0.09 * t

    bus = Bus()
    watch = _Watch(bus, LIMITS, SafetyContext(), 3, 0.0)
    watch.submerged = True
    watch.take(_estimate(9.8, depth(9.8), 0.09))
    watch.take(PressureSample(9.8, 101_325.0 + RHO_G * depth(9.8), 10.0, valid=True))
    watch.take(PressureSample(10.0, math.nan, 10.0, valid=False))
    for k, off in enumerate(later):
        t = 10.2 + spacing_s * k
        if relock and k == 1:
            watch.take(_estimate(t, depth(t) + later[0], 0.09))
        watch.take(PressureSample(t, 101_325.0 + RHO_G * (depth(t) + off), 10.0, valid=True))
    return watch.jumped


@pytest.mark.parametrize(
    ("later", "jumps"),
    [
        ((0.0, 0.0), False),
        ((0.12, 0.0, 0.0), False),  # one plausible reading of garbage, 12 cm off
        ((0.12, -0.3, 0.0), False),  # two, far from each other
        ((0.12, 0.12), True),  # a new level: the second reading agrees with the first
        ((-0.5, -0.5), True),
        ((0.12, -0.3, -0.3), True),
        ((0.0, 0.12, 0.12), False),  # the gap was over: the plausibility check's to judge
    ],
)
def test_one_reading_after_a_gap_is_not_a_jump(later: tuple[float, ...], jumps: bool) -> None:
    """A reading that disagrees with the estimate after a gap is a suspect: the readings
    jumped only when the next valid one agrees with it, not with the estimate. Judged
    alone, one plausible reading of garbage amid a spell of garbage surfaced the float
    (1 s of garbage every 26 s: two 46 m dives in three)."""
    assert _after_a_gap(*later) is jumps


def test_the_next_reading_goes_to_the_nearer_level() -> None:
    """1.8 s after a suspect 12 cm off, 5 cm/s of the gap allow 12 cm either way: the
    next reading, on the estimate's level, is no confirmation of the suspect's (judged
    by the bound alone, a spell of garbage surfaced the float)."""
    assert not _after_a_gap(0.12, 0.0, spacing_s=1.8)
    assert _after_a_gap(0.12, 0.12, spacing_s=1.8)


def test_an_estimate_that_relocked_onto_the_new_level_does_not_hide_it() -> None:
    """The estimate may follow the new level before the next reading is judged (the
    safety task takes a second of readings at a time): the levels are carried by the
    estimated velocity, not its depth. Judged on its depth, a 2 m bias was trusted."""
    assert _after_a_gap(2.0, 2.0, relock=True)
    assert not _after_a_gap(0.12, 0.0, relock=True)


def _landing(landing: bool, stop_at_s: float, offset_m: float = 0.0) -> Iterator[tuple[float, Any]]:
    """A float sinking at 9 cm/s (its estimate too) loses its readings from 10 s to 13 s
    and stops at `stop_at_s` (on the bottom), or sinks on with its readings `offset_m`
    off from 13 s. Readings every 0.2 s from 13 s to 16 s; the watch after each."""
    from seabotd.safety.watchdog import _Watch

    def depth(t: float) -> float:
        return 10.0 + 0.09 * min(t, stop_at_s)

    bus = Bus()
    watch = _Watch(bus, LIMITS, SafetyContext(landing_allowed=lambda: landing), 3, 0.0)
    watch.submerged = True
    watch.take(_estimate(9.8, 10.0 + 0.09 * 9.8, 0.09))  # the estimate sinks on
    watch.take(PressureSample(9.8, 101_325.0 + RHO_G * depth(9.8), 10.0, valid=True))
    for k in range(1, 16):
        watch.take(PressureSample(9.8 + 0.2 * k, math.nan, 10.0, valid=False))
    for k in range(16):
        t = 13.0 + 0.2 * k
        pa = 101_325.0 + RHO_G * (depth(t) + offset_m)
        watch.take(PressureSample(t, pa, 10.0, valid=True))
        yield t, watch


@pytest.mark.parametrize("stop_at_s", [10.5, 9.9])
def test_a_landing_in_a_gap_is_not_a_jump(stop_at_s: float) -> None:
    """The float lands in the gap: the readings come back still, up to 27 cm shallower
    than the estimate. Where landing is allowed that is no jump once they have stayed
    still for 2 s (until then no estimate is built on them)."""
    for t, watch in _landing(True, stop_at_s):
        assert not watch.jumped
        assert watch.untrusted is (t < 15.0 - 1e-9)


def test_a_landing_where_it_is_not_allowed_is_judged_as_any_reading() -> None:
    assert any(watch.jumped for _, watch in _landing(False, 10.5))


@pytest.mark.parametrize("offset_m", [-0.22, -0.27])
def test_an_offset_that_looks_like_a_landing_but_moves_on_is_a_jump(offset_m: float) -> None:
    """Readings shallower than the estimate by less than the gap's sinking (29 cm) but
    more than 5 cm/s of it (16 cm), where a landing would put the float, but moving on
    at its speed: an offset, not a landing
    (accepted at once, an offset up to a gap's sinking was trusted, and the float sank
    that much past its stops, exit 0)."""
    jumped = [t for t, watch in _landing(True, math.inf, offset_m) if watch.jumped]
    assert jumped and jumped[0] <= 13.6 + 1e-9


def test_a_landed_reading_after_the_gap_moving_away_is_judged_again() -> None:
    """A reading where a landing would put the float, then readings back where the
    estimate is: one reading of garbage, no jump."""
    from seabotd.safety.watchdog import _Watch

    bus = Bus()
    watch = _Watch(bus, LIMITS, SafetyContext(landing_allowed=lambda: True), 3, 0.0)
    watch.submerged = True

    def at(t: float, off: float = 0.0) -> PressureSample:
        return PressureSample(t, 101_325.0 + RHO_G * (10.0 + 0.09 * t + off), 10.0, valid=True)

    watch.take(_estimate(9.8, 10.0 + 0.09 * 9.8, 0.09))
    watch.take(at(9.8))
    watch.take(PressureSample(10.0, math.nan, 10.0, valid=False))
    watch.take(at(13.0, off=-0.25))  # where a landing at 10.2 s would put it
    assert watch.untrusted and watch.landing
    watch.take(at(13.2))
    watch.take(at(13.4))
    assert not watch.jumped and not watch.untrusted


def test_a_float_still_resting_after_its_landing_waypoint_did_not_jump() -> None:
    """The landing waypoint ends and the next one lifts the float off: until the piston
    has, the readings stay where it rested, whatever the estimate predicts through a
    gap. Judged against the estimate, a 6.6 s gap at 45 % lost 'jumped' 48 cm."""
    from seabotd.safety.watchdog import _Watch

    landing = [True]
    bus = Bus()
    watch = _Watch(bus, LIMITS, SafetyContext(landing_allowed=lambda: landing[0]), 3, 0.0)
    watch.submerged = True
    bottom = 101_325.0 + RHO_G * 28.0
    watch.take(_estimate(1198.2, 28.0, 0.0))
    watch.take(PressureSample(1198.4, bottom, 10.0, valid=True))
    watch.rest_pa = bottom  # what `inputs` keeps while landing is allowed
    landing[0] = False
    watch.take(PressureSample(1198.6, math.nan, 10.0, valid=False))
    watch.take(_estimate(1204.8, 28.45, 0.12))  # predicted sinking on
    watch.take(PressureSample(1205.0, bottom + 20.0, 10.0, valid=True))
    watch.take(PressureSample(1205.2, bottom - 20.0, 10.0, valid=True))
    assert not watch.jumped
    watch.take(PressureSample(1205.4, math.nan, 10.0, valid=False))
    watch.take(_estimate(1206.0, 28.5, 0.12))
    off = bottom - RHO_G * 0.3  # 30 cm shallower than where it rested: no longer
    watch.take(PressureSample(1206.2, off, 10.0, valid=True))
    watch.take(PressureSample(1206.4, off, 10.0, valid=True))
    assert watch.jumped


def test_a_suspect_pending_as_the_ascent_begins_is_still_judged() -> None:
    """A 1 m offset's first reading became a suspect in the second before the ascent
    began; judged only under water, the next reading was then trusted unjudged, and
    the float rose on an estimate 1 m off."""
    from seabotd.safety.watchdog import _Watch

    bus = Bus()
    watch = _Watch(bus, LIMITS, SafetyContext(), 3, 0.0)
    watch.submerged = True
    at_stop = 101_325.0 + RHO_G * 20.0
    watch.take(_estimate(9.8, 20.0))
    watch.take(PressureSample(9.8, at_stop, 10.0, valid=True))
    watch.take(PressureSample(10.0, math.nan, 10.0, valid=False))
    watch.take(PressureSample(10.2, at_stop - RHO_G, 10.0, valid=True))
    assert watch.untrusted and not watch.jumped
    watch.submerged = False  # told to surface
    watch.take(PressureSample(10.4, at_stop - RHO_G, 10.0, valid=True))
    assert watch.jumped


def test_the_rest_level_is_forgotten_once_the_float_lifts_off() -> None:
    """Where the float rested stays an explanation of readings after a gap only until
    it is seen to lift off: kept for good, a reading at the old bottom level 400 s into
    the next stop (an offset of 18 m) was trusted."""
    from seabotd.safety.rules import SurfacingMonitor
    from seabotd.safety.watchdog import _Watch

    landing = [True]
    bus = Bus()
    watch = _Watch(bus, LIMITS, SafetyContext(landing_allowed=lambda: landing[0]), 3, 0.0)
    monitor = SurfacingMonitor(30.0, 300.0)
    bottom = 101_325.0 + RHO_G * 28.0
    bus.publish(replace(_estimate(0.0, 27.0, 0.09), valid=True))
    bus.publish(PressureSample(0.0, bottom - RHO_G, 10.0, valid=True))
    watch.inputs(0.0, monitor, False, 0.0)
    # Sinking where it may land is not resting: a level 1 s old explained an offset
    # after a gap as "where it rests", and the float sank 30 cm past its stop.
    assert math.isnan(watch.rest_pa)
    for k in range(1, 3):
        bus.publish(replace(_estimate(float(k), 28.0), grounded=True))
        bus.publish(PressureSample(float(k), bottom, 10.0, valid=True))
        watch.inputs(float(k), monitor, False, 0.0)
    assert watch.rest_pa == bottom
    landing[0] = False
    bus.publish(PressureSample(3.0, bottom + 50.0, 10.0, valid=True))  # still resting
    watch.inputs(3.0, monitor, False, 0.0)
    assert watch.rest_pa == bottom
    bus.publish(PressureSample(4.0, bottom - RHO_G * 0.05, 10.0, valid=True))  # it rises
    watch.inputs(4.0, monitor, False, 0.0)
    assert math.isnan(watch.rest_pa)
