"""The true float (paper eq. 7 plus a quadratic compressibility term) and its surface."""

from __future__ import annotations

import itertools
import math

import pytest

from seabotd.config import FloatConfig, SimConfig
from seabotd.sim.physics import FloatPhysics

FLT = FloatConfig()
DT = 0.05
Z0 = 5.0


def linear_float(chi: float, z: float, dz: float = 0.0) -> FloatPhysics:
    return FloatPhysics(FLT, SimConfig(chi_m2=chi, chi2_m=0.0), z=z, dz=dz)


def run(phys: FloatPhysics, v_p: float, duration_s: float) -> tuple[list[float], list[float]]:
    zs, dzs = [], []
    for _ in range(round(duration_s / DT)):
        phys.step(DT, v_p)
        zs.append(phys.z)
        dzs.append(phys.dz)
    return zs, dzs


# -- coefficients --------------------------------------------------------------------------


def test_coefficients_match_eq_7_for_the_reference_float() -> None:
    phys = FloatPhysics(FLT, SimConfig())
    assert phys.a == pytest.approx(FLT.a)
    assert phys.b == pytest.approx(FLT.b)
    assert phys.rho_g == pytest.approx(1025.0 * 9.81)
    assert phys.chi == SimConfig().chi_m2
    assert phys.chi2 == SimConfig().chi2_m


def test_coefficients_use_the_true_water_and_drag() -> None:
    phys = FloatPhysics(FLT, SimConfig(water_density_kg_m3=1000.0, drag_coefficient=2.0))
    assert phys.a == pytest.approx(1000.0 * 9.81 / 18.0)
    assert phys.b == pytest.approx(2.0 * 0.045 * 1000.0 / 36.0)
    assert phys.rho_g == pytest.approx(9810.0)


def test_acceleration_immersed_follows_the_model() -> None:
    sim = SimConfig(chi_m2=2e-6, chi2_m=2e-8)
    phys = FloatPhysics(FLT, sim)
    z, dz, v_p = 10.0, 0.05, 1e-5
    expected = -phys.a * (v_p - 2e-6 * z - 2e-8 * z * z) - phys.b * abs(dz) * dz
    assert phys.acceleration(z, dz, v_p) == pytest.approx(expected, rel=1e-12)
    # Buoyant (V_p > 0) pushes up (z decreases), heavy pushes down.
    assert phys.acceleration(1.0, 0.0, 1e-4) < 0
    assert phys.acceleration(1.0, 0.0, -1e-4) > 0
    # Drag opposes the motion.
    assert phys.acceleration(1.0, 0.1, 0.0) == pytest.approx(
        -phys.b * 0.01 + phys.a * (2e-6 + 2e-8)
    )
    assert phys.acceleration(1.0, -0.1, 2e-6 + 2e-8) == pytest.approx(phys.b * 0.01)


# -- equilibrium ---------------------------------------------------------------------------


def test_equilibrium_volume_includes_the_quadratic_term() -> None:
    phys = FloatPhysics(FLT, SimConfig(chi_m2=2e-6, chi2_m=2e-8))
    assert phys.equilibrium_volume(0.0) == 0.0
    assert phys.equilibrium_volume(10.0) == pytest.approx(2e-5 + 2e-6)
    assert phys.equilibrium_volume(25.0) == pytest.approx(5e-5 + 1.25e-5)


@pytest.mark.parametrize("z", [0.5, 5.0, 17.5, 40.0])
def test_equilibrium_volume_holds_the_float_still(z: float) -> None:
    phys = FloatPhysics(FLT, SimConfig(), z=z)
    v_p = phys.equilibrium_volume(z)
    assert phys.acceleration(z, 0.0, v_p) == pytest.approx(0.0, abs=1e-12)
    run(phys, v_p, 100.0)
    assert phys.z == pytest.approx(z, abs=1e-6)
    assert phys.dz == pytest.approx(0.0, abs=1e-8)


# -- stability (paper Fig. 2) --------------------------------------------------------------


def test_negative_chi_is_stable_damped_oscillation() -> None:
    chi = -2e-6
    phys = linear_float(chi, z=Z0 + 0.1)
    v_p = chi * Z0
    assert phys.equilibrium_volume(Z0) == pytest.approx(v_p)
    zs, _ = run(phys, v_p, 3000.0)
    errors = [z - Z0 for z in zs]
    # Drag only removes energy: never beyond the initial displacement.
    assert max(abs(e) for e in errors) <= 0.1 + 1e-6
    # It oscillates around z0 (period 2 pi / sqrt(A |chi|) ~ 190 s).
    crossings = sum(1 for e0, e1 in itertools.pairwise(errors) if e0 * e1 < 0)
    assert crossings >= 20
    # And the oscillation is damped: the last 200 s stay close to z0.
    tail = errors[-round(200.0 / DT) :]
    assert max(abs(e) for e in tail) < 0.03
    first_period = errors[: round(200.0 / DT)]
    assert max(abs(e) for e in tail) < 0.3 * max(abs(e) for e in first_period)


def test_negative_chi_oscillation_period() -> None:
    chi = -2e-6
    phys = linear_float(chi, z=Z0 + 0.01)
    zs, _ = run(phys, chi * Z0, 1000.0)
    # Upward crossings of z0 are one period apart; small amplitude: drag negligible.
    ups = [i * DT for i, (a, b) in enumerate(itertools.pairwise(zs)) if a > Z0 >= b]
    periods = [t1 - t0 for t0, t1 in itertools.pairwise(ups)]
    assert len(periods) >= 3
    expected = 2 * math.pi / math.sqrt(phys.a * abs(chi))
    assert periods[0] == pytest.approx(expected, rel=0.02)


def test_positive_chi_runs_away_downward() -> None:
    chi = 2e-6
    phys = linear_float(chi, z=Z0 + 0.1)
    zs, dzs = run(phys, chi * Z0, 200.0)
    # Leaves the equilibrium by more than a metre, always going down.
    assert zs[-1] - Z0 > 1.0
    assert min(dzs) >= 0.0
    assert all(b >= a for a, b in itertools.pairwise(zs))
    # Drag-limited: the velocity settles on the terminal velocity of the current
    # buoyancy excess, sqrt(A chi dz / B), instead of growing exponentially.
    terminal = math.sqrt(phys.a * chi * (zs[-1] - Z0) / phys.b)
    assert dzs[-1] > 0.01
    assert dzs[-1] == pytest.approx(terminal, rel=0.1)
    # Buoyancy and drag nearly balance: the net acceleration is a small part of the drag.
    drag = phys.b * phys.dz**2
    assert abs(phys.acceleration(phys.z, phys.dz, chi * Z0)) < 0.1 * drag


def test_positive_chi_runs_away_upward_to_the_surface() -> None:
    chi = 2e-6
    phys = linear_float(chi, z=Z0 - 0.1)
    v_p = chi * Z0
    zs, dzs = run(phys, v_p, 600.0)
    assert min(zs) < Z0 - 1.0
    # Always rising while immersed.
    immersed = next(i for i, z in enumerate(zs) if z < 0.0)
    assert immersed * DT < 600.0 - 100.0
    assert max(dzs[:immersed]) < 0.0
    # It ends floating at the surface.
    assert phys.z == pytest.approx(phys.surface_rest_depth(v_p), abs=1e-5)
    assert phys.z < 0


def test_zero_displacement_stays_put_even_when_unstable() -> None:
    phys = linear_float(2e-6, z=Z0)
    run(phys, 2e-6 * Z0, 100.0)
    assert phys.z == pytest.approx(Z0, abs=1e-9)


# -- surface -------------------------------------------------------------------------------


def test_surface_rest_depth() -> None:
    phys = FloatPhysics(FLT, SimConfig(waterline_area_m2=5e-3))
    assert phys.surface_rest_depth(1e-4) == pytest.approx(-0.02)
    assert phys.surface_rest_depth(1.503e-4) == pytest.approx(-1.503e-4 / 5e-3)
    assert phys.surface_rest_depth(0.0) == 0.0
    assert phys.surface_rest_depth(-1e-5) == 0.0


@pytest.mark.parametrize("v_p", [2e-5, 1e-4])
def test_buoyant_float_rests_at_the_waterline(v_p: float) -> None:
    sim = SimConfig(waterline_area_m2=5e-3)
    phys = FloatPhysics(FLT, sim, z=0.5)
    run(phys, v_p, 120.0)
    assert phys.z == pytest.approx(-v_p / 5e-3, abs=1e-5)
    assert phys.dz == pytest.approx(0.0, abs=1e-5)
    assert phys.gauge_pressure_pa() == 0.0


def test_heavy_float_sinks_from_the_surface() -> None:
    phys = FloatPhysics(FLT, SimConfig(), z=-0.01)
    zs, _ = run(phys, -2e-5, 60.0)
    assert zs[-1] > 0.5
    assert phys.dz > 0


def test_gauge_pressure_is_hydrostatic_below_and_zero_above() -> None:
    phys = FloatPhysics(FLT, SimConfig(water_density_kg_m3=1000.0))
    for z, expected in [(-0.02, 0.0), (0.0, 0.0), (1.0, 9810.0), (10.0, 98100.0)]:
        phys.z = z
        assert phys.gauge_pressure_pa() == pytest.approx(expected)
    ref = FloatPhysics(FLT, SimConfig(), z=25.0)
    assert ref.gauge_pressure_pa() == pytest.approx(1025.0 * 9.81 * 25.0)
