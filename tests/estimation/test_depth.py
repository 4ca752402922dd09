"""Depth from pressure, and the surface pressure reference it is measured against."""

from __future__ import annotations

import pytest

from seabotd.estimation.depth import SurfaceReference, depth_m

RHO_G = 1025.0 * 9.81


def test_depth_is_hydrostatic() -> None:
    assert depth_m(101325.0, 101325.0, RHO_G) == 0.0
    assert depth_m(101325.0 + RHO_G * 10.0, 101325.0, RHO_G) == pytest.approx(10.0)
    assert depth_m(101325.0 + 100552.5, 101325.0, RHO_G) == pytest.approx(10.0)
    assert depth_m(200000.0, 100000.0, 9810.0) == pytest.approx(100000.0 / 9810.0)


def test_depth_is_negative_above_the_reference() -> None:
    assert depth_m(101000.0, 101325.0, RHO_G) == pytest.approx(-325.0 / RHO_G)


def test_depth_follows_the_surface_reference() -> None:
    p = 150000.0
    assert depth_m(p, 100000.0, RHO_G) - depth_m(p, 102000.0, RHO_G) == pytest.approx(
        2000.0 / RHO_G
    )


def test_reference_starts_at_the_standard_atmosphere() -> None:
    ref = SurfaceReference(samples=10)
    assert ref.pressure_pa == 101325.0
    assert not ref.measured
    assert SurfaceReference(samples=10, initial_pa=99000.0).pressure_pa == 99000.0


def test_reference_is_the_running_mean_of_its_samples() -> None:
    ref = SurfaceReference(samples=10)
    ref.add(100000.0)
    assert ref.measured
    assert ref.pressure_pa == 100000.0
    ref.add(100200.0)
    assert ref.pressure_pa == pytest.approx(100100.0)
    ref.add(100400.0)
    assert ref.pressure_pa == pytest.approx(100200.0)


def test_reference_stops_after_its_sample_count() -> None:
    ref = SurfaceReference(samples=3)
    for p in (100000.0, 100100.0, 100200.0):
        ref.add(p)
    assert ref.pressure_pa == pytest.approx(100100.0)
    # Once the float dives the readings are not surface readings any more.
    ref.add(150000.0)
    ref.add(200000.0)
    assert ref.pressure_pa == pytest.approx(100100.0)


def test_restart_forgets_the_old_samples() -> None:
    ref = SurfaceReference(samples=3)
    for p in (100000.0, 100000.0, 100000.0):
        ref.add(p)
    ref.restart()
    assert not ref.measured
    # Until the first new sample the previous reference is kept.
    assert ref.pressure_pa == pytest.approx(100000.0)
    ref.add(102000.0)
    assert ref.measured
    assert ref.pressure_pa == pytest.approx(102000.0)
    ref.add(102200.0)
    assert ref.pressure_pa == pytest.approx(102100.0)


def test_restart_allows_a_full_new_set_of_samples() -> None:
    ref = SurfaceReference(samples=2)
    ref.add(100000.0)
    ref.add(100000.0)
    ref.restart()
    for p in (101000.0, 101200.0, 190000.0):
        ref.add(p)
    assert ref.pressure_pa == pytest.approx(101100.0)


def test_depth_from_the_measured_reference() -> None:
    ref = SurfaceReference(samples=5)
    for p in (100990.0, 101010.0):
        ref.add(p)
    assert depth_m(101000.0 + RHO_G * 17.5, ref.pressure_pa, RHO_G) == pytest.approx(17.5)
