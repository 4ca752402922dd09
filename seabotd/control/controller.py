"""The depth controller: sinking FSM, state feedback (eq. 17), piston limits.

Modes:

* ``surface``: piston fully out (tick 0); the float rests at the surface.
* ``sink``: retract the piston at `sink_rate_m3_s` until the float leaves the surface.
  At that moment it is close to neutral: V_p = -r t with t = (6 d / (A r))^(1/3) the
  time a float taking on volume at rate r needs to sink by d (eq. 7 near z = 0), so
  V0 = -V_m - r t is observed directly instead of trusting the prior. The piston then
  goes back to just below neutral to sink slowly to the transition depth z_f.
  A float back at the surface while descending (two estimates in a row at or above
  the departure depth: it left early, on a bob or a reading's noise, and V0 was seen
  too light) sinks on from there and is observed again.
* ``control``: eq. 17 below z_f, on the economical choice of section 5.1, integrated
  into a piston volume bounded by the piston's volume and rate limits.
* ``hold``: the estimate cannot be trusted under water. The piston never goes in (the
  float never gets heavier blind); it goes out, at the rate limit, until the float is
  `hold_buoyancy_m3` lighter than neutral at the deepest depth estimated (predicted)
  since it went blind, a margin that grows by `hold_creep_m3_s` each second blind (the
  longer the estimate only predicts, the further the model it predicts with may be
  off). Only holding the piston would not do: a compressible float that sinks on grows
  heavier with every metre (chi), so one that lost its readings while braking for a
  deep stop went on accelerating past it.
* ``wait``: a dive is asked for but the pressure stream cannot be trusted (or the
  surface pressure is unknown): piston fully out, the float stays at the surface and
  sinks once the readings are trustworthy again. Never sink blind.

Optional integral effect (`integral_gain` k_i > 0, paper section 5.1 suggests it for the
biases seen in the basin): within alpha of the target, the depth error is integrated
into an offset of the vector field's target, zbar' = zbar + k_i * integral(zbar - z) dt,
bounded to +-`integral_limit_m` and reset at each new target. It removes a steady bias
left by a model the estimator cannot correct (off by default: with V0 and chi
estimated online the stops show none).
"""

from __future__ import annotations

import math
from typing import Literal

from seabotd.config import ControlConfig, FloatConfig
from seabotd.control.law import beta_for, economical_rate
from seabotd.immutable import immutable

Mode = Literal["surface", "wait", "sink", "descend", "control", "hold"]


@immutable
class Command:
    mode: Mode
    setpoint_ticks: int
    volume_m3: float
    rate_m3_s: float


@immutable
class Departure:
    """Where the float left the surface: an observation of V0."""

    v0_m3: float
    sigma_m3: float


class DepthController:
    def __init__(self, flt: FloatConfig, cfg: ControlConfig) -> None:
        self.flt = flt
        self.cfg = cfg
        self.a = flt.a
        self.b = flt.b
        self.tick = flt.piston_tick_volume_m3
        self.v_min = -flt.piston_stroke_ticks * self.tick
        self.mode: Mode = "surface"
        self.volume_m3 = 0.0  # commanded V_m
        self.setpoint_ticks = 0
        self._above = 0
        self._back = 0  # descending, steps back at the surface in a row
        self._v_sink = 0.0  # descending at this speed (half the limit velocity)
        self._blind_s = 0.0
        self._blind_z = 0.0
        self._integral_m = 0.0
        self._integral_target = math.nan
        # Interval of admissible limit velocities for the economical choice (5.1).
        self._fractions = (1.0 - cfg.velocity_interval_fraction, 1.0)

    def _set_volume(self, v_m: float) -> None:
        v_m = min(0.0, max(self.v_min, v_m))
        self.volume_m3 = v_m
        desired = -v_m / self.tick
        if abs(desired - self.setpoint_ticks) > self.cfg.deadband_ticks:
            self.setpoint_ticks = round(desired)

    def _hold(self, dt: float, v_m: float, v0: float, chi: float) -> Command:
        """Blind: never heavier than the piston is now, and, by the margin (which grows
        with the time blind), lighter than neutral (V_m = chi z - V0) at the deepest
        depth estimated since the readings went. With V0 or chi not finite, only the
        first."""
        floor = max(self.volume_m3, v_m)
        cfg = self.cfg
        # The deepest the float was estimated at since it went blind: a prediction that
        # turns back up may be the model's error, and deeper is heavier.
        lighter = (
            chi * self._blind_z - v0 + cfg.hold_buoyancy_m3 + cfg.hold_creep_m3_s * self._blind_s
        )
        if not math.isfinite(lighter) or lighter <= floor:
            if floor > self.volume_m3:
                self._set_volume(floor)
            return self._command(0.0)
        rate = self.flt.piston_rate_max_m3_s
        self._set_volume(min(lighter, floor + rate * dt))
        return self._command(rate)

    def _command(self, rate: float) -> Command:
        return Command(self.mode, self.setpoint_ticks, self.volume_m3, rate)

    def _integral_effect(self, dt: float, z: float, zbar: float) -> float:
        """The target shifted by the integral effect (unchanged when k_i = 0)."""
        cfg = self.cfg
        if cfg.integral_gain <= 0.0:
            return zbar
        if zbar != self._integral_target:
            self._integral_target = zbar
            self._integral_m = 0.0
        error = zbar - z
        if abs(error) < cfg.alpha_m:
            limit = cfg.integral_limit_m
            self._integral_m += cfg.integral_gain * error * dt
            self._integral_m = min(limit, max(-limit, self._integral_m))
        return zbar + self._integral_m

    def descend_from(self, v0: float) -> Command:
        """Set the descent's volume: just below neutral for V0 `v0`, sinking at half the
        limit velocity (the pilot calls it again with V0 once the departure's
        observation is fused with what the last dives taught); its command."""
        v_sink = self._v_sink
        self._set_volume(-v0 - self.b / self.a * v_sink * v_sink)
        return self._command(0.0)

    def surface(self, mode: Mode = "surface") -> Command:
        self.mode = mode
        self.volume_m3 = 0.0
        self.setpoint_ticks = 0
        return self._command(0.0)

    def step(
        self,
        dt: float,
        dive: bool,
        dz: float,
        z: float,
        v_m_measured: float,
        v0: float,
        chi: float,
        valid: bool,
        zbar: float,
        limit_velocity: float,
    ) -> tuple[Command, Departure | None]:
        cfg = self.cfg
        if not dive:
            return self.surface(), None
        departure = None
        if self.mode in ("surface", "wait"):
            self.mode = "sink"
            self.volume_m3 = v_m_measured
            self._above = 0
        if self.mode == "sink":
            self._above = self._above + 1 if z > cfg.departure_depth_m else 0
            if self._above >= 2:
                r = cfg.sink_rate_m3_s
                t = (6.0 * max(z, 1e-4) / (self.a * r)) ** (1.0 / 3.0)
                v0_obs = -v_m_measured - r * t
                departure = Departure(v0_obs, sigma_m3=max(r * t * 0.25, 2 * self.tick))
                self.mode = "descend"
                self._back = 0
                self._v_sink = 0.5 * limit_velocity
                return self.descend_from(v0_obs), departure
            self._set_volume(self.volume_m3 - cfg.sink_rate_m3_s * dt)
            return self._command(-cfg.sink_rate_m3_s), None
        if self.mode == "descend":
            if z < cfg.transition_depth_m:
                self._back = self._back + 1 if z <= cfg.departure_depth_m else 0
                if self._back < 2:
                    return self._command(0.0), None
                # Back at the surface: the departure was seen early (V0 observed too
                # light), and the volume it set floats. Sink on from here, and observe
                # V0 again when the float leaves (held, it floated until safety gave up).
                self.mode = "sink"
                self._above = 0
                self.volume_m3 = v_m_measured
                self._set_volume(self.volume_m3 - cfg.sink_rate_m3_s * dt)
                return self._command(-cfg.sink_rate_m3_s), None
            self.mode = "control"
        if not valid:
            if self.mode != "hold":
                self._blind_s, self._blind_z = 0.0, z
            else:
                self._blind_s += dt
                self._blind_z = max(self._blind_z, z)
            self.mode = "hold"
            return self._hold(dt, v_m_measured, v0, chi), None
        self.mode = "control"
        zbar = self._integral_effect(dt, z, zbar)
        # Keep the integrated command within reach of the real piston (no wind-up).
        lag = 8 * self.tick
        v_cmd = min(v_m_measured + lag, max(v_m_measured - lag, self.volume_m3))
        beta = beta_for(limit_velocity)
        betas = (beta * self._fractions[0], beta * self._fractions[1])
        u = economical_rate(
            dz, z, v_cmd + v0, chi, zbar, cfg.alpha_m, betas, cfg.pole_s, self.a, self.b
        )
        if not math.isfinite(u):
            self.mode = "hold"
            return self._command(0.0), departure
        rate_max = self.flt.piston_rate_max_m3_s
        u = min(rate_max, max(-rate_max, u))
        self._set_volume(v_cmd + u * dt)
        return self._command(u), departure
