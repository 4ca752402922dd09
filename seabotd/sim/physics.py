"""The true float: paper eq. 7 with a quadratic compressibility law.

    ddz = -A (V_p - chi z - chi2 z^2) - B |dz| dz          (fully immersed, z >= 0)

z is the depth of the top of the hull (and of the pressure sensor) below the free
surface. Above it (z < 0) part of the hull emerges: the displaced volume drops by
`waterline_area * (-z)` and the sensor reads the air, so a buoyant float rests at
z = -V_p / waterline_area. The estimator's linear chi z is the model mismatch the
paper observed (section 5.1: the loss of volume is roughly quadratic in depth).

Below, the float cannot sink past `floor`: the seafloor (`[sim] seafloor_depth_m`), else
`DEEPEST_M`. On contact its velocity becomes 0 and it rests there (the sensor reads the
bottom's depth) while its net buoyancy pushes it down; it lifts off at the first step
whose net force is upward.
"""

from __future__ import annotations

from seabotd.config import FloatConfig, SimConfig

DEEPEST_M = 11_000.0
"""The deepest a simulated float can sink (the Challenger Deep)."""


class FloatPhysics:
    __slots__ = ("a", "b", "chi", "chi2", "damping", "dz", "floor", "rho_g", "wl", "z")

    def __init__(self, flt: FloatConfig, sim: SimConfig, z: float = 0.0, dz: float = 0.0) -> None:
        m_v = flt.mass_kg + flt.added_mass_kg
        self.a = sim.water_density_kg_m3 * flt.gravity_m_s2 / m_v
        self.b = sim.drag_coefficient * flt.cross_section_m2 * sim.water_density_kg_m3 / (2 * m_v)
        self.rho_g = sim.water_density_kg_m3 * flt.gravity_m_s2
        self.chi = sim.chi_m2
        self.chi2 = sim.chi2_m
        self.wl = sim.waterline_area_m2
        self.damping = sim.surface_damping_s_inv
        seafloor = sim.seafloor_depth_m
        self.floor = DEEPEST_M if seafloor is None else min(seafloor, DEEPEST_M)
        """The deepest the hull can go: the seafloor, else `DEEPEST_M`."""
        self.z = z
        self.dz = dz

    def acceleration(self, z: float, dz: float, v_p: float) -> float:
        if z >= 0.0:
            return -self.a * (v_p - self.chi * z - self.chi2 * z * z) - self.b * abs(dz) * dz
        return -self.a * (v_p + self.wl * z) - self.b * abs(dz) * dz - self.damping * dz

    def step(self, dt: float, v_p: float) -> None:
        """Semi-implicit Euler step of `dt` seconds with piston volume `v_p` (m3).

        The float stops on `floor` (the seafloor, else `DEEPEST_M`: a float lost to the
        deep must not overflow the quadratic compressibility into NaN), its velocity 0;
        resting there, each step's downward push is taken by the bottom, and an upward
        one lifts it off."""
        self.dz += self.acceleration(self.z, self.dz, v_p) * dt
        self.z += self.dz * dt
        if not self.z < self.floor:  # NaN too
            self.z, self.dz = self.floor, 0.0

    def surface_rest_depth(self, v_p: float) -> float:
        """Where a buoyant float floats (z < 0), or 0 when it would sink."""
        return min(0.0, -v_p / self.wl)

    def gauge_pressure_pa(self, ahead_s: float = 0.0) -> float:
        """rho g z at the sensor (0 in the air, at most the floor's), `ahead_s` seconds
        after the last step."""
        z = self.z + self.dz * ahead_s
        if z > self.floor:
            z = self.floor
        return self.rho_g * z if z > 0.0 else 0.0

    def equilibrium_volume(self, z: float) -> float:
        """V_p that holds the float still at depth z >= 0 (eq. 7 with ddz = dz = 0)."""
        return self.chi * z + self.chi2 * z * z
