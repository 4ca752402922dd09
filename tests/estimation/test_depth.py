"""Depth from pressure, and the surface pressure reference it is measured against."""

from __future__ import annotations

import random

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


def feed(ref: SurfaceReference, t0: float, pressures: list[float]) -> list[bool]:
    return [ref.add(t0 + 0.2 * i, p) for i, p in enumerate(pressures)]


def test_reference_starts_at_the_standard_atmosphere() -> None:
    ref = SurfaceReference(samples=10)
    assert ref.pressure_pa == 101325.0
    assert not ref.measured
    assert SurfaceReference(samples=10, initial_pa=99000.0).pressure_pa == 99000.0


def test_a_still_window_is_adopted_as_its_mean() -> None:
    rng = random.Random(2)
    ref = SurfaceReference(samples=10)
    readings = [100_500.0 + rng.gauss(0.0, 10.0) for _ in range(10)]
    assert feed(ref, 0.0, readings) == [False] * 9 + [True]
    assert ref.measured and ref.settled
    assert ref.pressure_pa == pytest.approx(sum(readings) / 10)
    # Once adopted, later readings (the float diving) do not move it.
    feed(ref, 2.0, [150_000.0, 200_000.0])
    assert ref.pressure_pa == pytest.approx(sum(readings) / 10)


def test_a_moving_float_is_not_at_rest() -> None:
    """A float that sinks from the start (ballasted heavy) must not lend its first
    readings to the reference: that bias would follow every depth of the dive."""
    ref = SurfaceReference(samples=10, still_pa_s=50.0)
    sinking = [101_325.0 + RHO_G * 0.5 * 0.01 * (0.2 * i) ** 2 for i in range(60)]
    assert not any(feed(ref, 0.0, sinking))
    assert not ref.measured
    assert ref.pressure_pa == 101325.0
    steady = [101_325.0 + RHO_G * 0.004 * 0.2 * i for i in range(10)]  # 4 mm/s: still enough
    assert feed(ref, 20.0, steady)[-1]


def test_restart_keeps_the_old_reference_until_a_new_one_is_adopted() -> None:
    ref = SurfaceReference(samples=3)
    feed(ref, 0.0, [100_000.0] * 3)
    ref.restart()
    assert ref.measured and not ref.settled
    assert ref.pressure_pa == pytest.approx(100_000.0)
    feed(ref, 10.0, [102_000.0, 102_010.0])
    assert ref.pressure_pa == pytest.approx(100_000.0)
    assert feed(ref, 10.4, [102_020.0]) == [True]
    assert ref.pressure_pa == pytest.approx(102_010.0)


def test_depth_from_the_measured_reference() -> None:
    ref = SurfaceReference(samples=2)
    feed(ref, 0.0, [101_000.0, 101_000.0])
    assert depth_m(101000.0 + RHO_G * 17.5, ref.pressure_pa, RHO_G) == pytest.approx(17.5)


def test_the_surface_reference_rolls_while_the_float_rests() -> None:
    """Every trend-free window is adopted, not only the first after a restart: the
    reference follows the weather, and an offset taken at the surface, during a wait."""
    ref = SurfaceReference(samples=5)
    t = 0.0
    for _ in range(5):
        ref.add(t, 101_000.0)
        t += 0.2
    assert ref.measured and ref.settled and ref.pressure_pa == 101_000.0
    for _ in range(4):  # a step: the windows across it have a trend, none adopted
        ref.add(t, 100_500.0)
        t += 0.2
    assert ref.pressure_pa == 101_000.0
    assert ref.add(t, 100_500.0)  # five readings at the new level
    assert ref.pressure_pa == 100_500.0
