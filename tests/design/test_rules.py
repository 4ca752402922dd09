"""The design rules against the paper's reference values, and floats that fail each rule.

Paper values (sections 3.1 and 6) are for its float; where our Table 1 float gives a
slightly different figure, the test asserts ours and says why (docs/design.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from mpmath import iv

from seabotd.config import Config, load_config
from seabotd.design import (
    VectorField,
    ascent_time_s,
    cap_min_thickness,
    chi_from_compressibility,
    design_report,
    dive_energy,
    enclose,
    float_compressibility,
    max_depth,
    piston_increment,
    piston_limited_velocity,
    terminal_velocities,
    terminal_velocity,
    tube_min_thickness,
    tube_radial_travel,
)
from seabotd.design.rules import _atan, _Grad

REF = load_config(None)
FL = REF.float
A, B, CHI = FL.a, FL.b, FL.chi_m2


def cfg(**sections: dict[str, Any]) -> Config:
    return Config.model_validate(sections)


def failed(c: Config) -> set[str]:
    return {ch.name for ch in design_report(c).checks if not ch.ok}


# --- the paper's reference float ---------------------------------------------------------


def test_max_depth_is_about_70_m() -> None:
    z = max_depth(CHI, FL.piston_volume_min_m3, FL.piston_volume_max_m3)
    assert z == pytest.approx(1.503e-4 / 2.15e-6)
    assert z == pytest.approx(70.0, abs=0.5)  # paper: "around 70 m"


def test_terminal_velocities_match_the_paper_with_our_sign_convention() -> None:
    surface = terminal_velocities(A, B, CHI, FL.piston_volume_min_m3, FL.piston_volume_max_m3, 0)
    deep = terminal_velocities(A, B, CHI, FL.piston_volume_min_m3, FL.piston_volume_max_m3, 50)
    # Paper: z=0 {-0.255, 0.097}, z=50 {-0.136, 0.236}; descent positive, ascent negative.
    assert surface.descent_m_s == pytest.approx(0.0968, abs=5e-4)
    assert surface.ascent_m_s == pytest.approx(-0.2560, abs=5e-4)
    assert deep.descent_m_s == pytest.approx(0.2371, abs=5e-4)
    assert deep.ascent_m_s == pytest.approx(-0.1366, abs=5e-4)
    for ours, paper in [
        (surface.descent_m_s, 0.097),
        (surface.ascent_m_s, -0.255),
        (deep.descent_m_s, 0.236),
        (deep.ascent_m_s, -0.136),
    ]:
        assert ours == pytest.approx(paper, abs=2e-3)


def test_terminal_velocity_solves_the_equilibrium_of_eq_7() -> None:
    for vp, z in [(1.503e-4, 0.0), (-2.148e-5, 30.0), (1e-5, 60.0)]:
        v = terminal_velocity(A, B, CHI, vp, z)
        assert -A * (vp - CHI * z) - B * abs(v) * v == pytest.approx(0.0, abs=1e-12)


def test_piston_limited_velocity_is_0_66() -> None:
    assert piston_limited_velocity(FL.piston_rate_max_m3_s, CHI) == pytest.approx(0.66, abs=0.01)
    assert piston_limited_velocity(1e-6, -2e-6) == pytest.approx(0.5)
    assert piston_limited_velocity(1e-6, 0.0) == math.inf


def test_energy_of_a_50_m_dive_is_83_s_and_0_457_wh() -> None:
    e = dive_energy(A, B, CHI, 50.0, 0.05, FL.piston_rate_max_m3_s, FL.motor_power_w)
    assert e.motor_time_s == pytest.approx(83.0, abs=0.5)
    assert e.energy_wh == pytest.approx(0.457, abs=1e-3)
    up = dive_energy(A, B, CHI, -50.0, 0.05, FL.piston_rate_max_m3_s, FL.motor_power_w)
    assert up.energy_wh == e.energy_wh  # |chi dz|: the same cost up or down


def test_piston_increment() -> None:
    inc = piston_increment(A, B, 0.01, FL.piston_tick_volume_m3)
    # B/A = C_d S / (2 g): with Table 1's S = 4.5e-2 m2 this is 2.294e-7 m3 ...
    assert inc.required_max_m3 == pytest.approx(2.294e-7, rel=1e-3)
    assert inc.ok
    # ... and the paper's 2.306e-7 with S = pi (0.12 m)^2 (its code's diameter 0.24 m).
    paper = cfg(float={"cross_section_m2": math.pi * 0.12**2}).float
    assert piston_increment(paper.a, paper.b, 0.01, 7.16e-8).required_max_m3 == pytest.approx(
        2.306e-7, rel=5e-4
    )
    # The codewheel step: 1.75 mm thread / 48 counts over a 5 cm piston.
    assert FL.piston_tick_volume_m3 == pytest.approx(1.75e-3 / 48 * math.pi * 0.025**2, rel=1e-3)
    assert not piston_increment(A, B, 0.01, 3e-7).ok


def test_hull_thickness_rules() -> None:
    p = FL.water_density_kg_m3 * FL.gravity_m_s2 * 50.0
    e_pipe = tube_min_thickness(p, 0.12, 65e6)
    assert 0.4e-3 < e_pipe < 0.5e-3  # paper: e_pipe > 0.4 mm
    # Paper: e_caps > 8 mm, which the formula gives with r_caps = 0.12 m; the tube's
    # outer radius (our default) gives half of it.
    assert cap_min_thickness(p, 0.12, 67e6) == pytest.approx(8.49e-3, abs=0.01e-3)
    assert cap_min_thickness(p, 0.06, 67e6) == pytest.approx(4.24e-3, abs=0.01e-3)
    hull = design_report(REF).hull
    assert hull.tube_min_thickness_m == pytest.approx(e_pipe)
    assert hull.cap_min_thickness_m == pytest.approx(4.24e-3, abs=0.01e-3)
    assert design_report(REF, cap_radius_m=0.12).hull.cap_min_thickness_m == pytest.approx(
        8.49e-3, abs=0.01e-3
    )


def test_thick_tube_tends_to_the_thin_wall_hoop_strain() -> None:
    # Thin wall, P_I = 0: u = -P b^2 / (E e) to first order in e / b (plane stress).
    b, e, p, young = 0.06, 0.06e-3, 1e5, 2.3e9
    u = tube_radial_travel(young, 0.37, b - e, b, p, 0.0)
    assert u == pytest.approx(-p * b**2 / (young * e), rel=0.01)
    assert tube_radial_travel(young, 0.37, b - e, b, 0.0, p) > 0  # inside pressure pushes out


def test_compressibility_of_eqs_8_10() -> None:
    k_f = float_compressibility(2.3e9, 0.37, 0.06, 5e-3, 0.6, 8.8e-3, 5e5, 0.6e5)
    # The paper quotes K_f = 4.30e-9 and chi = 7.22e-7 for these inputs; eqs. 8-10 as
    # printed give 6.63e-9, and chi = m_f (K_f - K_w) g of its own 4.30e-9 would be
    # 3.42e-7, not 7.22e-7: the paper's two figures do not follow from its equations.
    assert k_f == pytest.approx(6.63e-9, rel=2e-3)
    assert chi_from_compressibility(9.0, k_f, 4.27e-10, 9.81) == pytest.approx(5.47e-7, rel=2e-3)
    assert chi_from_compressibility(9.0, 4.30e-9, 4.27e-10, 9.81) == pytest.approx(
        3.42e-7, rel=2e-3
    )
    hull = design_report(REF).hull
    assert hull.compressibility_pa_inv == pytest.approx(6.63e-9, rel=5e-3)  # at 5.03 bar
    assert hull.chi_theory_m2 > 0 and not hull.passively_stable  # paper: passively unstable


def test_a_stiff_hull_is_passively_stable() -> None:
    steel = {
        "young_modulus_pa": 190e9,
        "elastic_limit_pa": 170e6,
        "poisson_ratio": 0.3,
        "density_kg_m3": 8000,
    }
    report = design_report(cfg(hull={"tube": steel}))
    assert report.hull.chi_theory_m2 < 0
    assert report.hull.passively_stable
    assert report.to_json()["hull"]["passively_stable"] is True


def test_ascent_time_integrates_eq_19() -> None:
    v_hi = FL.piston_volume_max_m3
    z = np.linspace(0.0, 40.0, 400_001)
    speed = np.sqrt(A / B * (v_hi - CHI * z))
    numeric = float(np.sum((1 / speed[1:] + 1 / speed[:-1]) / 2 * np.diff(z)))
    assert ascent_time_s(A, B, CHI, v_hi, 40.0) == pytest.approx(numeric, rel=1e-6)
    assert ascent_time_s(A, B, 0.0, v_hi, 40.0) == pytest.approx(40.0 / math.sqrt(A / B * v_hi))
    assert ascent_time_s(A, B, CHI, v_hi, 80.0) == math.inf
    assert ascent_time_s(A, B, CHI, v_hi, 0.0) == 0.0


# --- the interval enclosure --------------------------------------------------------------


def test_enclose_simple_functions() -> None:
    e = enclose(lambda x: x[0] ** 2 - x[0], [(-1.0, 2.0)])
    assert e.tight
    assert e.lo <= -0.25 <= e.lo + 1e-3 * 2
    assert e.hi == pytest.approx(2.0, abs=1e-12)
    e = enclose(lambda x: x[0] * x[1] + _atan(x[0]), [(-1.0, 1.0), (2.0, 3.0)])
    assert e.lo <= -3 - math.pi / 4 and e.hi >= 3 + math.pi / 4
    assert e.lo == pytest.approx(-3 - math.pi / 4, abs=5e-3)
    assert e.hi == pytest.approx(3 + math.pi / 4, abs=5e-3)
    e = enclose(lambda x: abs(x[0]) - x[0] ** 2 / (1 + x[0] ** 2), [(-2.0, 1.0)])
    # min 0 at 0, max 2 - 4/5 at -2
    assert e.lo <= 0.0 and e.hi >= 1.2
    assert e.lo == pytest.approx(0.0, abs=2e-3) and e.hi == pytest.approx(1.2, abs=2e-3)


def test_enclose_out_of_budget_is_still_sound() -> None:
    e = enclose(lambda x: x[0] ** 2 - x[0], [(-1.0, 2.0)], rel_tol=1e-12, max_boxes=4)
    assert not e.tight
    assert e.lo <= -0.25 and e.hi >= 2.0


# Enclosures of the reference float's on-field u (eq. 17 with y = 0) and of the disturbed
# u (w in +-5 mm/s) over a few legs, bit for bit as the enclosure computed them before it
# was made faster (constants converted once, the zero terms of the product rule dropped,
# the point values evaluated as gradient-free _Grad values): every interval operation is
# correctly rounded, so the bounds and the number of boxes must not change at all.
_A_REF = 1025.0 * 9.81 / 18.0
_B_REF = 1.0 * 4.5e-2 * 1025.0 / (2.0 * 18.0)
EXACT_NOMINAL = [
    ((0.0, 10.0, 0.04), ("0x0.0p+0", "0x1.67a6b60a7605bp-24", 67)),
    ((25.0, 17.0, 0.04), ("-0x1.67c23818c505dp-24", "0x0.0p+0", 61)),
    ((2.0, 30.0, 0.15), ("-0x1.a14b9b803edafp-24", "0x1.c9a0a09250fdfp-20", 81)),
    ((60.0, 5.0, 0.16), ("-0x1.11d2c5b789746p-19", "0x1.05d5f0b64b7e6p-23", 87)),
    ((17.5, 17.6, 0.3), ("-0x1.c2637df54300ep-21", "0x0.0p+0", 3)),
    ((45.0, 12.25, 0.02), ("-0x1.6a5f9380b8706p-25", "0x0.0p+0", 19)),
]
EXACT_DISTURBED = [
    ((0.0, 10.0, 0.04), ("-0x1.3a076f32c158fp-17", "0x1.381d59edd57cdp-17", 57)),
    ((30.0, 2.0, 0.07), ("-0x1.438cb88171631p-17", "0x1.4594050aaec5ap-17", 81)),
]


def _leg_field(start: float, end: float, speed: float) -> VectorField:
    return VectorField(_A_REF, _B_REF, 2.15e-6, 1.0, VectorField.beta_for(speed), end, -1.0)


@pytest.mark.parametrize(("leg", "expected"), EXACT_NOMINAL)
def test_leg_enclosure_is_bit_exact(
    leg: tuple[float, float, float], expected: tuple[str, str, int]
) -> None:
    start, end, speed = leg
    e = _leg_field(start, end, speed).rate_bound((min(start, end), max(start, end)))
    assert (e.lo.hex(), e.hi.hex(), e.boxes) == expected
    assert e.tight


@pytest.mark.parametrize(("leg", "expected"), EXACT_DISTURBED)
def test_disturbed_leg_enclosure_is_bit_exact(
    leg: tuple[float, float, float], expected: tuple[str, str, int]
) -> None:
    start, end, speed = leg
    depths = (min(start, end), max(start, end))
    e = _leg_field(start, end, speed).disturbed_rate_bound(depths, 5e-3)
    assert (e.lo.hex(), e.hi.hex(), e.boxes) == expected


def test_gradient_values_equal_the_plain_interval_evaluation() -> None:
    """The enclosure evaluates f on _Grad values, with and without a gradient, where the
    formulas were written for intervals: the value must be the same interval exactly."""
    vf = _leg_field(3.0, 21.5, 0.07)
    for lo, hi in [(3.0, 21.5), (3.0, 3.0), (10.1, 10.2), (21.5, 21.5), (0.0, 50.0)]:
        x = iv.mpf([lo, hi])
        plain = vf.u_on_field(x)
        with_gradient = vf.u_on_field(_Grad(x, (1,)))
        without = vf.u_on_field(_Grad(x, ()))
        assert plain._mpi_ == with_gradient.v._mpi_ == without.v._mpi_
        w = iv.mpf([-5e-3, 2e-3])
        plain = vf.u_disturbed(x, w)
        grad = vf.u_disturbed(_Grad(x, (1, 0)), _Grad(w, (0, 1)))
        assert plain._mpi_ == grad.v._mpi_


def _u_nominal(z: np.ndarray, vf: VectorField) -> np.ndarray:
    """Independent: V_p(z) of the on-field float, differentiated numerically, times dz."""

    def vp(z: np.ndarray) -> np.ndarray:
        e = (vf.target_depth_m - z) / vf.alpha_m
        d = 1 + e**2
        f = vf.beta_m_s * np.arctan(e)
        out: np.ndarray = (vf.gamma * f / d - vf.b * np.abs(f) * f) / vf.a + vf.chi_m2 * z
        return out

    h = 1e-5
    dz = vf.beta_m_s * np.arctan((vf.target_depth_m - z) / vf.alpha_m)
    out: np.ndarray = (vp(z + h) - vp(z - h)) / (2 * h) * dz
    return out


def _u_eq17(z: np.ndarray, w: np.ndarray, vf: VectorField) -> np.ndarray:
    """Independent: eq. 17 evaluated literally on the state (dz + w, z, V_p on-field)."""
    a, b, chi, g, s = vf.a, vf.b, vf.chi_m2, vf.gamma, vf.pole_s
    e = (vf.target_depth_m - z) / vf.alpha_m
    d = 1 + e**2
    field = vf.beta_m_s * np.arctan(e)
    vp = (g * field / d - b * np.abs(field) * field) / a + chi * z
    x1 = field + w
    ddz = -a * (vp - chi * z) - b * np.abs(x1) * x1  # eq. 7
    y = x1 - vf.beta_m_s * np.arctan(e)
    dy = ddz + g * x1 / d  # eq. 14
    out: np.ndarray = (
        -2 * s * dy
        + s**2 * y
        + g * (ddz * d + 2 * e * x1**2 / vf.alpha_m) / d**2
        - 2 * b * np.abs(x1) * ddz
    ) / a + chi * x1  # eq. 17
    return out


FIELDS = [
    # (alpha, limit velocity, target, depth range, pole)
    (1.0, 0.05, 0.0, (-10.0, 10.0), -1.0),
    (1.0, 0.04, 0.0, (0.0, 50.0), -1.0),
    (2.5, 0.04, 20.0, (0.0, 50.0), -1.0),
    (0.5, 0.1, 7.0, (0.0, 30.0), -0.3),
]


@pytest.mark.parametrize(("alpha", "speed", "target", "depths", "pole"), FIELDS)
def test_control_enclosures_are_sound_and_tight(
    alpha: float, speed: float, target: float, depths: tuple[float, float], pole: float
) -> None:
    vf = VectorField(A, B, CHI, alpha, VectorField.beta_for(speed), target, pole)
    nominal = vf.rate_bound(depths)
    u = _u_nominal(np.linspace(*depths, 100_001), vf)
    scale = max(abs(u.min()), abs(u.max()))
    slack = 1e-9 * scale  # the finite difference's own error
    assert nominal.tight
    assert nominal.lo <= u.min() + slack and u.max() - slack <= nominal.hi
    assert u.min() - nominal.lo <= 2e-3 * scale and nominal.hi - u.max() <= 2e-3 * scale

    noisy = vf.disturbed_rate_bound(depths, 5e-3)
    zz, ww = np.meshgrid(np.linspace(*depths, 4001), np.linspace(-5e-3, 5e-3, 41))
    un = _u_eq17(zz, ww, vf)
    scale = max(abs(un.min()), abs(un.max()))
    assert noisy.tight
    assert noisy.lo <= un.min() and un.max() <= noisy.hi
    assert un.min() - noisy.lo <= 2e-3 * scale and noisy.hi - un.max() <= 2e-3 * scale


def test_control_bound_against_the_paper() -> None:
    """Section 6: s = -1, beta = 0.05 * 2 / pi, alpha = 1, zbar = 0.

    The paper's published computation paves z in [-10, 10]; u depends on z only through
    zbar - z, so that is a target at 10 m seen from both sides. Our tight enclosure lies
    inside the paper's outer approximations.
    """
    vf = VectorField(A, B, CHI, 1.0, VectorField.beta_for(0.05), 0.0, -1.0)
    nominal = vf.rate_bound((-10.0, 10.0))
    assert nominal.lo == pytest.approx(-1.2224e-7, rel=2e-3)
    assert nominal.hi == pytest.approx(1.2224e-7, rel=2e-3)
    assert nominal.lo > -1.383e-7 and nominal.hi < 1.383e-7
    # The paper's 5.62e-7 with noise is reproduced by its code with s = -0.1 (the text
    # says s = -1) and is an outer bound: the tight enclosure is 1.65e-7 ...
    slow = VectorField(A, B, CHI, 1.0, VectorField.beta_for(0.05), 0.0, -0.1)
    noisy = slow.disturbed_rate_bound((-10.0, 10.0), 5e-3)
    assert noisy.hi == pytest.approx(1.651e-7, rel=3e-3)
    assert noisy.lo == pytest.approx(-1.651e-7, rel=3e-3)
    assert noisy.lo > -5.62e-7 and noisy.hi < 5.62e-7
    # ... while with s = -1, s^2 w / A alone is 9e-6 m3/s: beyond the piston rate.
    assert vf.disturbed_rate_bound((-10.0, 10.0), 5e-3).hi == pytest.approx(9.47e-6, rel=3e-3)


def test_reference_float_passes_every_rule() -> None:
    report = design_report(REF)
    assert report.ok, [c for c in report.checks if not c.ok]
    assert {c.name for c in report.checks} == {
        "max_depth",
        "terminal_velocity",
        "piston_limited_velocity",
        "control_rate",
        "piston_increment",
        "energy",
        "hull_tube",
        "hull_caps",
    }
    cr = report.control_rate
    assert cr.within_piston_rate and not cr.noise_within_piston_rate
    assert cr.nominal.lo == pytest.approx(-8.498e-8, rel=2e-3)


# --- a float that fails each rule --------------------------------------------------------


@pytest.mark.parametrize(
    ("sections", "rules"),
    [
        # 50 m of a 5e-6 m2 chi is more than the whole stroke: eq. 20's move too.
        ({"float": {"chi_m2": 5e-6}}, {"max_depth", "terminal_velocity", "energy"}),
        ({"float": {"piston_volume_min_m3": -1e-7}}, {"terminal_velocity"}),
        ({"control": {"limit_velocity_m_s": 0.1}}, {"terminal_velocity"}),
        # Far from the target u -> chi dz: a piston too slow for chi fails both rules ...
        ({"float": {"piston_rate_max_m3_s": 8e-8}}, {"piston_limited_velocity", "control_rate"}),
        # ... and a sharp deceleration (alpha = 5 cm) needs more than the piston can.
        ({"control": {"alpha_m": 0.05}}, {"control_rate"}),
        (  # a blind float needs a margin of two ticks, coarse ones too
            {"float": {"piston_tick_volume_m3": 5e-7}, "control": {"hold_buoyancy_m3": 1e-6}},
            {"piston_increment"},
        ),
        ({"float": {"battery_capacity_wh": 0.2}}, {"energy"}),
        ({"design": {"energy_velocity_m_s": 0.3}}, {"energy"}),
        ({"hull": {"tube_thickness_m": 0.3e-3}}, {"hull_tube"}),
        ({"hull": {"cap_thickness_m": 3e-3}}, {"hull_caps"}),
    ],
)
def test_a_float_that_breaks_a_rule_fails_it(
    sections: dict[str, dict[str, Any]], rules: set[str]
) -> None:
    report = design_report(cfg(**sections))
    assert failed(cfg(**sections)) == rules
    assert not report.ok
    assert all(c.ok == (c.name not in rules) for c in report.checks)


def test_a_deep_practical_limit_fails_max_depth_and_reports_ascent_impossible() -> None:
    report = design_report(cfg(float={"max_depth_m": 80.0}, mission={"max_depth_m": 80.0}))
    assert "max_depth" in failed(cfg(float={"max_depth_m": 80.0}))
    assert report.terminal_at_depth.ascent_m_s > 0  # cannot come back up from 80 m


def test_stable_float_max_depth_uses_the_lower_piston_end() -> None:
    assert max_depth(-1e-6, -2e-5, 1.5e-4) == pytest.approx(20.0)
    assert max_depth(0.0, -2e-5, 1.5e-4) == math.inf


def test_cap_radius_from_the_config_reproduces_the_papers_8_mm() -> None:
    from seabotd.config import Config, HullConfig
    from seabotd.design import design_report

    cfg = Config(hull=HullConfig(cap_radius_m=0.12))
    caps = design_report(cfg).to_json()["hull"]["cap_min_thickness_m"]
    assert caps == pytest.approx(8.49e-3, rel=1e-3)
    assert design_report(Config()).to_json()["hull"]["cap_min_thickness_m"] == pytest.approx(
        4.24e-3, rel=1e-3
    )
