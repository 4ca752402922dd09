"""Depth from pressure, referenced to the surface pressure measured at the surface."""

from __future__ import annotations

from collections import deque

SURFACE_MAX_PA = 110_000.0
"""No weather gives this at sea level (the record is 108.4 kPa): a trustworthy absolute
pressure above it is under water."""
DEEP_M = 0.5
"""Deeper than this (on the surface reference) a float is not at the surface, swell or
not: safety does not take it to be up, and a GNSS fix does not make its reading a
surface one to measure the surface pressure again on (the sensor is wrong)."""


class SurfaceReference:
    """The surface pressure: the mean of `samples` readings taken while the float rests
    at the surface.

    A window of readings is adopted only when it shows no trend (the least-squares slope
    within `still_pa_s`, 50 Pa/s is 5 mm/s): a float that is still sinking or rising
    is not at rest, and averaging it would bias every depth of the dive. Until the first
    window is adopted the standard atmosphere stands in and `measured` is False. The
    window rolls: while the float rests, every trend-free window is adopted, so that a
    long wait at the surface follows the weather (5 hPa is 5 cm) and an offset the sensor
    takes at the surface is measured before the dive, not dived with. Each surfacing
    `restart()`s the window; the previous reference stays in force until a new one is
    adopted.
    """

    __slots__ = ("_max", "_still", "_window", "measured", "pressure_pa", "settled")

    def __init__(
        self, samples: int, still_pa_s: float = 50.0, initial_pa: float = 101325.0
    ) -> None:
        self._max = samples
        self._still = still_pa_s
        self._window: deque[tuple[float, float]] = deque(maxlen=samples)
        self.pressure_pa = initial_pa
        self.measured = False
        self.settled = False  # a window was adopted since the last restart

    def restart(self) -> None:
        self._window.clear()
        self.settled = False

    def add(self, time_s: float, pressure_pa: float) -> bool:
        """Feed a reading taken at rest at the surface; True when it completed a window
        that was adopted (`settled`: one was, since the last restart)."""
        window = self._window
        window.append((time_s, pressure_pa))
        if len(window) < self._max:
            return False
        n = len(window)
        t_mean = sum(t for t, _ in window) / n
        p_mean = sum(p for _, p in window) / n
        denom = sum((t - t_mean) ** 2 for t, _ in window)
        slope = 0.0 if denom <= 0.0 else sum((t - t_mean) * (p - p_mean) for t, p in window) / denom
        if abs(slope) > self._still:
            return False
        self.pressure_pa = p_mean
        self.measured = True
        self.settled = True
        return True


def depth_m(pressure_pa: float, surface_pa: float, rho_g: float) -> float:
    """Hydrostatic depth P = P_surface + rho g z (paper section 2)."""
    return (pressure_pa - surface_pa) / rho_g


def surface_pressure_pa(pressure_pa: float, depth_m_: float, rho_g: float) -> float:
    """The surface pressure a reading at a known depth was measured from (`depth_m`'s
    inverse): what a later start needs to measure depths again without surfacing."""
    return pressure_pa - rho_g * depth_m_
