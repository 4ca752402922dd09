"""The simulated float's horizontal position: carried by a uniform current.

Pure. Positions are WGS84 degrees; a step moves the float by (east, north) metres on a
sphere of the Earth's mean radius, which over the metres a float drifts between two
steps is far below a GNSS receiver's noise.
"""

from __future__ import annotations

import math

EARTH_RADIUS_M = 6_371_008.8


class Drift:
    __slots__ = ("east_m_s", "lat_deg", "lon_deg", "north_m_s")

    def __init__(self, lat_deg: float, lon_deg: float, east_m_s: float, north_m_s: float) -> None:
        self.lat_deg = lat_deg
        self.lon_deg = lon_deg
        self.east_m_s = east_m_s
        self.north_m_s = north_m_s

    @property
    def speed_m_s(self) -> float:
        return math.hypot(self.east_m_s, self.north_m_s)

    @property
    def course_deg(self) -> float:
        """Direction of travel, degrees clockwise from true north."""
        return math.degrees(math.atan2(self.east_m_s, self.north_m_s)) % 360.0

    def step(self, dt: float) -> None:
        if dt <= 0.0 or (self.east_m_s == 0.0 and self.north_m_s == 0.0):
            return
        lat = math.radians(self.lat_deg)
        self.lat_deg += math.degrees(self.north_m_s * dt / EARTH_RADIUS_M)
        cos_lat = max(math.cos(lat), 1e-9)
        self.lon_deg += math.degrees(self.east_m_s * dt / (EARTH_RADIUS_M * cos_lat))
        self.lon_deg = (self.lon_deg + 180.0) % 360.0 - 180.0
        self.lat_deg = max(-90.0, min(90.0, self.lat_deg))
