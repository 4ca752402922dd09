"""DepthPilot at the surface: the surface pressure it measures depths against."""

from __future__ import annotations

import math

import pytest

from seabotd.config import Config
from seabotd.control.pilot import DepthPilot
from seabotd.messages import DepthEstimate
from seabotd.mission.plan import Target

WAITING = Target("waiting", -1, 0.0, 0.0)
AIR = 101_325.0


def _pilot() -> tuple[DepthPilot, float]:
    cfg = Config()
    pilot = DepthPilot(cfg.float, cfg.estimation, cfg.control)
    return pilot, pilot.rho_g


def _rest(pilot: DepthPilot, t0: float, seconds: float, pa: float, afloat: bool) -> DepthEstimate:
    """Readings of `pa` every 0.2 s at the surface; returns the last estimate."""
    for k in range(round(seconds / 0.2)):
        est, _ = pilot.step(t0 + 0.2 * k, pa, 0.0, WAITING, afloat)
    return est


@pytest.mark.parametrize("offset_m", [0.3, -0.3])
def test_an_offset_taken_at_the_surface_is_measured_away_while_a_fix_says_up(
    offset_m: float,
) -> None:
    """The sensor takes an offset while the float rests at the surface, with fixes all
    along: the surface pressure is measured again there, and the dive starts from 0 m
    (without the fix a +0.3 m offset stood: the 3 m stop was held at 2.7 m)."""
    pilot, rho_g = _pilot()
    _rest(pilot, 0.0, 60.0, AIR, afloat=True)
    assert pilot.surface_ref.pressure_pa == pytest.approx(AIR)
    est = _rest(pilot, 60.0, 60.0, AIR + offset_m * rho_g, afloat=True)
    assert pilot.surface_ref.pressure_pa == pytest.approx(AIR + offset_m * rho_g)
    assert est.valid and abs(est.depth_m) < 0.01


def test_without_a_fix_a_deeper_offset_at_the_surface_stands() -> None:
    pilot, rho_g = _pilot()
    _rest(pilot, 0.0, 60.0, AIR, afloat=False)
    est = _rest(pilot, 60.0, 60.0, AIR + 0.3 * rho_g, afloat=False)
    assert pilot.surface_ref.pressure_pa == pytest.approx(AIR)
    assert est.valid and est.depth_m == pytest.approx(0.3, abs=0.01)


def test_an_offset_beyond_half_a_metre_is_not_measured_away() -> None:
    """0.6 m at the surface with a fix is a sensor gone wrong, not one to dive on: the
    reference stands, and beyond the surface gate no estimate is made of it (the float
    does not dive blind)."""
    pilot, rho_g = _pilot()
    _rest(pilot, 0.0, 60.0, AIR, afloat=True)
    est = _rest(pilot, 60.0, 60.0, AIR + 0.6 * rho_g, afloat=True)
    assert pilot.surface_ref.pressure_pa == pytest.approx(AIR)
    assert not est.valid


SURFACING = Target("surfacing", -1, 0.0, 0.04)


def test_the_way_up_is_estimated_as_under_water_then_held_at_the_top() -> None:
    """Sent up from a stop at 5 m (readings rising 0.1 m/s): the estimate follows the
    rise, predicting and gated as at depth, not pinned still to each reading; from the
    first reading near the surface it is held there."""
    pilot, rho_g = _pilot()
    _rest(pilot, 0.0, 60.0, AIR, afloat=True)
    z0 = pilot.resume(60.0, AIR, AIR + 5.0 * rho_g, 0.0)
    assert z0 == pytest.approx(5.0) and pilot.controller.mode == "control"
    t, z = 60.0, 5.0
    rising = []
    while z > 0.05:
        t, z = t + 0.2, max(0.05, z - 0.1 * 0.2)
        est, cmd = pilot.step(t, AIR + z * rho_g, 0.0, SURFACING)
        assert cmd.mode == "surface"
        rising.append(est)
    late = [e for e in rising if 2.0 >= e.depth_m >= 0.5]
    assert late and all(e.valid for e in late)
    assert all(e.velocity_m_s == pytest.approx(-0.1, abs=0.02) for e in late)
    top = [pilot.step(t + 0.2 * k, AIR + 0.05 * rho_g, 0.0, SURFACING)[0] for k in (1, 2)]
    assert all(e.velocity_m_s == 0.0 and e.depth_m == pytest.approx(0.05) for e in top)


def test_a_jump_on_the_way_up_is_refused_by_the_gate() -> None:
    pilot, rho_g = _pilot()
    _rest(pilot, 0.0, 60.0, AIR, afloat=True)
    pilot.resume(60.0, AIR, AIR + 5.0 * rho_g, 0.0)
    t, z = 60.0, 5.0
    for _ in range(50):
        t, z = t + 0.2, z - 0.02
        est, _ = pilot.step(t, AIR + z * rho_g, 0.0, SURFACING)
    rejected = est.rejected
    est, _ = pilot.step(t + 0.2, AIR + (z - 0.02 + 1.0) * rho_g, 0.0, SURFACING)
    assert est.rejected == rejected + 1
    assert est.depth_m == pytest.approx(z - 0.02, abs=0.02)


DIVE_5M = Target("dive", 1, 5.0, 0.04)


def _turn(pilot: DepthPilot, rho_g: float, z0: float, sign: float) -> list[DepthEstimate]:
    """Readings of a float that moves 1 cm/s (up for `sign` -1, down for +1), slows,
    stays within 2 cm for 12 s and moves on the other way, its piston going 1 mL/s in."""
    pilot.resume(0.0, AIR, AIR + z0 * rho_g, -1.5e-4)
    out = []
    for k in range(1, 151):
        t = 0.2 * k
        z = z0 + sign * (0.01 * t - 0.0005 * t * t)
        est, _ = pilot.step(t, AIR + z * rho_g, -1.5e-4 - 1e-6 * t, DIVE_5M)
        out.append(est)
    return out


def test_a_float_that_turns_from_a_rise_to_sink_on_is_not_found_resting() -> None:
    """Braking a rise at 2.6 m and sinking on (the piston going in, readings within
    2 cm for 12 s) is no landing: it was found resting there, and its estimate held
    still while it sank on."""
    pilot, rho_g = _pilot()
    _rest(pilot, -60.0, 60.0, AIR, afloat=True)
    estimates = _turn(pilot, rho_g, 2.7, -1.0)
    assert not any(e.grounded for e in estimates)


def test_a_float_that_stops_on_its_way_down_with_its_piston_going_in_is_resting() -> None:
    """The same stillness reached on the way down is a landing (the detector is not
    simply off)."""
    pilot, rho_g = _pilot()
    _rest(pilot, -60.0, 60.0, AIR, afloat=True)
    pilot.resume(0.0, AIR, AIR + 2.6 * rho_g, -1.5e-4)
    found = False
    for k in range(1, 151):
        t = 0.2 * k
        z = 2.6 + min(0.01 * t, 0.1)  # down at 1 cm/s, then still on the bottom at 2.7 m
        est, _ = pilot.step(t, AIR + z * rho_g, -1.5e-4 - 1e-6 * t, DIVE_5M)
        found = found or est.grounded
    assert found


def test_readings_deep_while_a_fix_says_up_are_handed_to_safety_not_built_on() -> None:
    """At the surface with fixes, the sensor takes a 1 m offset: once its readings agreed
    the estimate was held to them, 1 m deep and valid, until safety named the sensor 5 s
    later. They are refused (`contradicted_m` says them), a second without a fix too."""
    import random

    pilot, rho_g = _pilot()
    _rest(pilot, 0.0, 60.0, AIR, afloat=True)
    noise = random.Random(1)
    estimates = []
    for k in range(50):
        pa = AIR + (1.0 + noise.gauss(0.0, 0.002)) * rho_g
        fix = not 20 <= k < 27  # a fix missed for over a second
        est, _ = pilot.step(60.0 + 0.2 * k, pa, 0.0, WAITING, fix)
        estimates.append(est)
    assert not any(e.valid and e.depth_m > 0.5 for e in estimates)
    assert all(e.contradicted_m == pytest.approx(1.0, abs=0.01) for e in estimates)
    est, _ = pilot.step(70.2, AIR, 0.0, WAITING, True)  # the readings come back
    assert math.isnan(est.contradicted_m)
