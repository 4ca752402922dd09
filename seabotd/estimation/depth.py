"""Depth from pressure, referenced to the surface pressure measured at the surface."""

from __future__ import annotations


class SurfaceReference:
    """Running mean of the pressure read while the float is at the surface.

    The mean restarts whenever the float comes back to the surface, so a long mission
    follows the weather. Until the first sample the standard atmosphere is assumed.
    """

    __slots__ = ("_count", "_max", "_sum", "pressure_pa")

    def __init__(self, samples: int, initial_pa: float = 101325.0) -> None:
        self._max = samples
        self._sum = 0.0
        self._count = 0
        self.pressure_pa = initial_pa

    def restart(self) -> None:
        self._sum = 0.0
        self._count = 0

    def add(self, pressure_pa: float) -> None:
        if self._count >= self._max:
            return
        self._sum += pressure_pa
        self._count += 1
        self.pressure_pa = self._sum / self._count

    @property
    def measured(self) -> bool:
        return self._count > 0


def depth_m(pressure_pa: float, surface_pa: float, rho_g: float) -> float:
    """Hydrostatic depth P = P_surface + rho g z (paper section 2)."""
    return (pressure_pa - surface_pa) / rho_g
