"""The seafloor (`[sim] seafloor_depth_m`): the float rests on it while it is heavy and
lifts off as soon as it is buoyant; its pressure sensor reads the bottom's depth."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from seabotd.config import Config, FloatConfig, SimConfig
from seabotd.sim.physics import DEEPEST_M, FloatPhysics
from seabotd.sim.world import SimWorld

FLT = FloatConfig()
DT = 0.05
BOTTOM_M = 3.0
OFFSET = SimConfig().piston_offset_m3
PISTON_IN = OFFSET - FLT.piston_stroke_ticks * FLT.piston_tick_volume_m3
"""V_p with the piston fully in: heavy at every depth (the float would sink for good)."""
PISTON_OUT = OFFSET


def physics(seafloor_m: float | None = BOTTOM_M) -> FloatPhysics:
    return FloatPhysics(FLT, SimConfig(seafloor_depth_m=seafloor_m))


def test_the_float_rests_on_a_bottom_shallower_than_its_equilibrium() -> None:
    phys = physics()
    assert PISTON_IN < 0.0 and phys.acceleration(BOTTOM_M, 0.0, PISTON_IN) > 0.0
    depths = []
    for _ in range(round(300.0 / DT)):
        phys.step(DT, PISTON_IN)
        depths.append(phys.z)
    assert max(depths) == BOTTOM_M
    landed = depths.index(BOTTOM_M)
    assert 10.0 < landed * DT < 100.0  # a sink of 3 m at a few cm/s
    # On the bottom from then on, still, pushed down by its weight the whole time.
    assert depths[landed:] == [BOTTOM_M] * (len(depths) - landed)
    assert phys.dz == 0.0
    assert phys.acceleration(phys.z, phys.dz, PISTON_IN) > 0.0
    # The sensor reads the bottom's depth, even extrapolated ahead of the last step.
    assert phys.gauge_pressure_pa() == pytest.approx(phys.rho_g * BOTTOM_M)
    assert phys.gauge_pressure_pa(ahead_s=1.0) == pytest.approx(phys.rho_g * BOTTOM_M)


def test_contact_stops_the_float() -> None:
    phys = physics()
    phys.z, phys.dz = BOTTOM_M - 0.001, 0.05
    phys.step(DT, PISTON_IN)
    assert (phys.z, phys.dz) == (BOTTOM_M, 0.0)


def test_it_lifts_off_as_soon_as_the_piston_goes_out() -> None:
    phys = physics()
    phys.z, phys.dz = BOTTOM_M, 0.0
    for _ in range(100):
        phys.step(DT, PISTON_IN)
    assert (phys.z, phys.dz) == (BOTTOM_M, 0.0)
    phys.step(DT, PISTON_OUT)
    assert phys.z < BOTTOM_M and phys.dz < 0.0  # off at the first step
    for _ in range(round(120.0 / DT)):
        phys.step(DT, PISTON_OUT)
    assert phys.z < 0.0  # back at the surface


def test_it_lifts_off_exactly_when_the_net_force_turns_upward() -> None:
    phys = physics()
    neutral = phys.equilibrium_volume(BOTTOM_M)
    phys.z, phys.dz = BOTTOM_M, 0.0
    phys.step(DT, neutral - 1e-9)  # still a little heavy: stays
    assert (phys.z, phys.dz) == (BOTTOM_M, 0.0)
    phys.step(DT, neutral + 1e-9)  # a little buoyant: leaves
    assert phys.z < BOTTOM_M and phys.dz < 0.0


def test_without_a_seafloor_the_float_sinks_on() -> None:
    phys = physics(None)
    assert phys.floor == DEEPEST_M
    for _ in range(round(300.0 / DT)):
        phys.step(DT, PISTON_IN)
    assert phys.z > 2 * BOTTOM_M and phys.dz > 0.0
    # A seafloor beyond the deepest ocean is not deeper than it.
    assert physics(11_000.0).floor == DEEPEST_M


def test_the_world_on_the_bottom_reads_the_bottoms_pressure() -> None:
    cfg = Config.model_validate({"sim": {"seafloor_depth_m": 4.0, "piston_offset_m3": -5e-5}})
    clock = [0.0]
    world = SimWorld(cfg, lambda: clock[0])
    clock[0] = 300.0
    world.advance()
    assert (world.physics.z, world.physics.dz) == (4.0, 0.0)
    truth = world.truth_now()
    assert (truth.depth_m, truth.velocity_m_s) == (4.0, 0.0)
    pressure_pa, _ = world._pressure()
    sim = cfg.sim
    assert pressure_pa == pytest.approx(
        sim.atmospheric_pressure_pa + sim.water_density_kg_m3 * FLT.gravity_m_s2 * 4.0
    )
    # A restart on the bottom resumes there (nothing new in the snapshot).
    saved = world.snapshot()
    again = SimWorld(cfg, lambda: clock[0])
    again.restore(saved)
    assert (again.physics.z, again.physics.dz) == (4.0, 0.0)


@pytest.mark.parametrize("depth", [0.0, -1.0, 11_000.5])
def test_a_seafloor_out_of_range_is_refused(depth: float) -> None:
    with pytest.raises(ValidationError, match="seafloor_depth_m"):
        Config.model_validate({"sim": {"seafloor_depth_m": depth}})


def test_the_seafloor_is_unset_by_default() -> None:
    assert SimConfig().seafloor_depth_m is None
    assert SimConfig(seafloor_depth_m=25).seafloor_depth_m == 25.0
