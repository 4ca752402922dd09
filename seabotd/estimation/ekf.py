"""The EKF of paper eq. 18 on x = (dz, z, V0, chi), hardened against bad readings.

Model (eq. 12/18), with the measured piston volume V_m as input and V_p = V_m + V0:

    ddz = -A (V_m + V0 - chi z) - B |dz| dz,   dz' = ddz,  z' = dz,  V0' = 0,  chi' = 0

discretised by Euler (the paper's scheme). Beyond the paper:

* innovation gating: a reading whose normalised innovation exceeds `gate_sigmas` is
  rejected, so a burst of garbage does not drag the state away;
* re-acquisition: rejected readings are kept; when `reacquire_samples` of them agree
  with each other (a straight line within `reacquire_tolerance_m`), the depth and
  velocity are re-initialised from them. Garbage never agrees with itself, while a
  state that drifted during a long outage is pulled back by the good readings;
* Joseph-form update, symmetrisation and a reset to the prior if anything turns
  non-finite, so the covariance stays symmetric positive definite;
* `valid` is False before the first reading, while only predicting for longer than
  `max_prediction_s`, and after a reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from seabotd.config import EstimationConfig

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]

_H = np.array([0.0, 1.0, 0.0, 0.0])


def transition(x: Vector, v_m: float, dt: float, a: float, b: float) -> Vector:
    """f(x, u): one Euler step of eq. 18."""
    dz, z, v0, chi = x
    ddz = -a * (v_m + v0 - chi * z) - b * abs(dz) * dz
    return np.array([dz + dt * ddz, z + dt * dz, v0, chi])


def jacobian(x: Vector, v_m: float, dt: float, a: float, b: float) -> Matrix:
    """A_k = I + dt * df_c/dx (paper section 4.2)."""
    dz, z, _v0, chi = x
    return np.array(
        [
            [1.0 - dt * 2.0 * b * abs(dz), dt * a * chi, -dt * a, dt * a * z],
            [dt, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


@dataclass(frozen=True, slots=True)
class EkfStatistics:
    accepted: int
    rejected: int
    reacquired: int
    resets: int


class DepthEkf:
    """EKF of eq. 18. Call `predict` every step, then `update` with a depth reading."""

    def __init__(self, a: float, b: float, cfg: EstimationConfig) -> None:
        self.a = a
        self.b = b
        self.cfg = cfg
        self._r = cfg.depth_noise_m**2
        self._gate2 = cfg.gate_sigmas**2
        self._candidates: list[tuple[float, float]] = []
        self.accepted = 0
        self.rejected = 0
        self.reacquired = 0
        self.resets = 0
        self.consecutive_rejects = 0
        self.last_innovation = 0.0
        self._since_update_s = math.inf
        self.x = np.zeros(4)
        self.p = np.zeros((4, 4))
        self._reset_prior(z=0.0)

    # -- state -------------------------------------------------------------------
    def _reset_prior(self, z: float) -> None:
        c = self.cfg
        self.x = np.array([0.0, z, c.v0_prior_m3, c.chi_prior_m2])
        self.p = np.diag([1e-4, self._r, c.v0_sigma_m3**2, c.chi_sigma_m2**2])
        self._since_update_s = math.inf
        self._candidates.clear()

    @property
    def valid(self) -> bool:
        return self._since_update_s <= self.cfg.max_prediction_s

    def hold(self, time_s: float, z: float) -> bool:
        """At the surface, where eq. 18 does not hold: pin (z, dz) to a reading, keep V0, chi.

        A reading more than `surface_gate_m` from the held depth is rejected unless
        `reacquire_samples` rejected readings agree with each other.
        """
        if abs(z - self.x[1]) > self.cfg.surface_gate_m and math.isfinite(self._since_update_s):
            self.rejected += 1
            self.consecutive_rejects += 1
            self._candidates.append((time_s, z))
            if len(self._candidates) >= self.cfg.reacquire_samples:
                self._try_reacquire()
            if self._candidates:
                return False
        self.x[0] = 0.0
        self.x[1] = z
        self.p[0:2, :] = 0.0
        self.p[:, 0:2] = 0.0
        self.p[0, 0] = 1e-6
        self.p[1, 1] = self._r
        self._since_update_s = 0.0
        self._candidates.clear()
        self.consecutive_rejects = 0
        return True

    def observe_v0(self, v0_m3: float, sigma_m3: float) -> None:
        """Fuse a direct observation of V0 (e.g. where the float left the surface)."""
        h = np.array([0.0, 0.0, 1.0, 0.0])
        self._fuse(h, v0_m3 - self.x[2], sigma_m3**2)

    def equilibrium_volume(self, z: float) -> float:
        """V_m that the estimate says holds the float still at depth z (eq. 7, dz = 0)."""
        return float(self.x[3] * z - self.x[2])

    # -- filter ------------------------------------------------------------------
    def predict(self, v_m: float, dt: float) -> None:
        f = jacobian(self.x, v_m, dt, self.a, self.b)
        self.x = transition(self.x, v_m, dt, self.a, self.b)
        c = self.cfg
        qa = c.acceleration_noise_m_s2**2
        q = np.zeros((4, 4))
        q[0, 0] = qa * dt
        q[0, 1] = q[1, 0] = qa * dt * dt / 2.0
        q[1, 1] = qa * dt**3 / 3.0
        q[2, 2] = c.v0_drift_m3_per_sqrt_s**2 * dt
        q[3, 3] = c.chi_drift_m2_per_sqrt_s**2 * dt
        self.p = f @ self.p @ f.T + q
        self._since_update_s += dt
        self._check()

    def update(self, time_s: float, z_meas: float) -> bool:
        """Correct with a depth reading; returns False when the gate rejected it."""
        innovation = z_meas - self.x[1]
        s = self.p[1, 1] + self._r
        self.last_innovation = float(innovation)
        if innovation * innovation > self._gate2 * s:
            self.rejected += 1
            self.consecutive_rejects += 1
            self._candidates.append((time_s, z_meas))
            if len(self._candidates) >= self.cfg.reacquire_samples:
                self._try_reacquire()
            return False
        self._candidates.clear()
        self.consecutive_rejects = 0
        self._fuse(_H, innovation, self._r)
        self.accepted += 1
        self._since_update_s = 0.0
        return True

    def _fuse(self, h: Vector, innovation: float, r: float) -> None:
        ph = self.p @ h
        s = float(h @ ph) + r
        k = ph / s
        self.x = self.x + k * innovation
        ikh = np.eye(4) - np.outer(k, h)
        self.p = ikh @ self.p @ ikh.T + np.outer(k, k) * r
        self._check()

    def _try_reacquire(self) -> None:
        pts = self._candidates[-self.cfg.reacquire_samples :]
        t = np.array([p[0] for p in pts])
        z = np.array([p[1] for p in pts])
        tc = t - t.mean()
        denom = float(tc @ tc)
        if denom <= 0.0:
            return
        slope = float(tc @ (z - z.mean())) / denom
        fit = z.mean() + slope * tc
        spread = float(np.max(np.abs(z - fit)))
        # Readings that agree too well (no noise at all) come from a stuck sensor.
        if spread > self.cfg.reacquire_tolerance_m or spread == 0.0 or abs(slope) > 1.0:
            del self._candidates[0]
            return
        self.x[0] = slope
        self.x[1] = fit[-1]
        self.p[0:2, :] = 0.0
        self.p[:, 0:2] = 0.0
        self.p[0, 0] = max(self._r / denom, 1e-8)
        self.p[1, 1] = self._r
        self.reacquired += 1
        self._candidates.clear()
        self.consecutive_rejects = 0
        self._since_update_s = 0.0

    def _check(self) -> None:
        self.p = 0.5 * (self.p + self.p.T)
        # One sum is non-finite as soon as any element is.
        if not math.isfinite(float(self.x.sum()) + float(self.p.sum())):
            self.resets += 1
            z = self.x[1] if math.isfinite(self.x[1]) else 0.0
            self._reset_prior(z=float(z))

    def statistics(self) -> EkfStatistics:
        return EkfStatistics(self.accepted, self.rejected, self.reacquired, self.resets)
