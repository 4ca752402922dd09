"""The simulated drift: a current carries the float by the right distance and course."""

from __future__ import annotations

import math

import pytest

from seabotd.sim.drift import EARTH_RADIUS_M, Drift


def test_no_current_no_motion() -> None:
    d = Drift(48.2, -3.0, 0.0, 0.0)
    d.step(3600.0)
    assert (d.lat_deg, d.lon_deg) == (48.2, -3.0)


def test_an_hour_at_a_tenth_of_a_metre_per_second_east() -> None:
    d = Drift(48.2, -3.0, 0.1, 0.0)
    for _ in range(3600):
        d.step(1.0)
    metres = math.radians(d.lon_deg + 3.0) * EARTH_RADIUS_M * math.cos(math.radians(48.2))
    assert metres == pytest.approx(360.0, rel=1e-6)
    assert d.lat_deg == 48.2
    assert d.course_deg == pytest.approx(90.0)
    assert d.speed_m_s == pytest.approx(0.1)


def test_north_moves_latitude_and_the_antimeridian_wraps() -> None:
    d = Drift(0.0, 179.9999, 1.0, 1.0)
    d.step(100.0)
    assert d.lat_deg == pytest.approx(math.degrees(100.0 / EARTH_RADIUS_M))
    assert -180.0 <= d.lon_deg < -179.99
    assert d.course_deg == pytest.approx(45.0)
