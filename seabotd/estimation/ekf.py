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
* the compressibility's slope follows the depth: a random walk of chi about the current
  depth (`chi_drift_m2_per_sqrt_m` per square root of the metres travelled, V0 moving
  with it so that the equilibrium volume there is kept), since the true loss of volume
  is roughly quadratic in depth; still, no noise is added where the float is still;
* Joseph-form update, symmetrisation and a reset to the prior if anything turns
  non-finite, so the covariance stays symmetric positive definite;
* honest uncertainty without readings: a step with no accepted reading (`unobserved`)
  widens the covariance by an unmodelled acceleration (`prediction_noise_m_s2`: the
  compressibility mismatch, a stale piston reading), so that the stated sigma covers
  what pure prediction can drift;
* `valid` is False before the first reading, while only predicting for longer than
  `max_prediction_s` or with a depth sigma above `max_prediction_sigma_m` (and after
  that until readings have come for `regain_s`, none `REGAIN_GAP_S` apart), after
  `max_rejects` readings in a row disagreed with the state (it is not confident), at
  the surface more than `max_hold_s` after the last reading, and after a reset.

The algebra is written out on Python floats: the matrices are 4x4 with a known
structure, and at 5 Hz (300 000 steps in a 17 h simulation) numpy's per-call overhead
would dominate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from seabotd.config import EstimationConfig
from seabotd.immutable import immutable

Matrix = list[list[float]]

REGAIN_GAP_S = 1.0
"""Readings no further apart than this (or than 2.5 prediction steps, for a sensor
sampled slower than every 0.4 s) make one run (`regain_s`)."""


def transition(x: Sequence[float], v_m: float, dt: float, a: float, b: float) -> list[float]:
    """f(x, u): one Euler step of eq. 18."""
    dz, z, v0, chi = x
    ddz = -a * (v_m + v0 - chi * z) - b * abs(dz) * dz
    return [dz + dt * ddz, z + dt * dz, v0, chi]


def jacobian(x: Sequence[float], v_m: float, dt: float, a: float, b: float) -> Matrix:
    """A_k = I + dt * df_c/dx (paper section 4.2)."""
    dz, z, _v0, chi = x
    return [
        [1.0 - dt * 2.0 * b * abs(dz), dt * a * chi, -dt * a, dt * a * z],
        [dt, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]


def _diag(values: Sequence[float]) -> Matrix:
    return [[values[i] if i == j else 0.0 for j in range(4)] for i in range(4)]


@immutable
class EkfStatistics:
    accepted: int
    rejected: int
    reacquired: int
    resets: int


class DepthEkf:
    """EKF of eq. 18. Call `predict` every step, then `update` with a depth reading.

    `x` is (dz, z, V0, chi); `p` its covariance (lists of floats).
    """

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
        self._held = False  # (z, dz) pinned at the surface, not predicted
        self._hold_max_s = cfg.max_hold_s  # how long a held estimate stays valid
        self._lost = False  # invalid for want of readings: valid after `regain_s` of them
        self._run_s = 0.0  # how long readings have come, none REGAIN_GAP_S apart
        self._run_t = -math.inf  # time of the last reading of the run
        self._max_var = cfg.max_prediction_sigma_m**2
        self._q_unobserved = cfg.prediction_noise_m_s2**2
        self._q_chi_per_m = cfg.chi_drift_m2_per_sqrt_m**2
        self._last_z = 0.0  # the last depth a reading confirmed: where a reset restarts
        self.x: list[float] = [0.0] * 4
        self.p: Matrix = _diag([0.0] * 4)
        self._q_dt = math.nan
        self._q: Matrix = _diag([0.0] * 4)
        self._reset_prior(z=0.0)

    # -- state -------------------------------------------------------------------
    def _reset_prior(self, z: float) -> None:
        c = self.cfg
        self.x = [0.0, z, c.v0_prior_m3, c.chi_prior_m2]
        self.p = _diag([1e-4, self._r, c.v0_sigma_m3**2, c.chi_sigma_m2**2])
        self._since_update_s = math.inf
        self._candidates.clear()

    def start_at(self, z: float, dz: float = 0.0, var_dz: float = 1e-4) -> None:
        """Start from a known depth (a restart under water), keeping V0 and chi."""
        self._pin(dz, z, var_dz)
        self._last_z = z

    @property
    def valid(self) -> bool:
        c = self.cfg
        if self.consecutive_rejects >= c.max_rejects:
            return False
        if self._held:
            return self._since_update_s <= self._hold_max_s
        return not self._lost and not self._predicted_too_long()

    def _predicted_too_long(self) -> bool:
        return self._since_update_s > self.cfg.max_prediction_s or self.p[1][1] > self._max_var

    def _pin(self, dz: float, z: float, var_dz: float) -> None:
        """Set (dz, z) with fresh variances, uncorrelated with (V0, chi)."""
        self.x[0] = dz
        self.x[1] = z
        p = self.p
        for i in (0, 1):
            for j in range(4):
                p[i][j] = 0.0
                p[j][i] = 0.0
        p[0][0] = var_dz
        p[1][1] = self._r
        self._since_update_s = 0.0
        self._held = False
        self._lost = False
        self._last_z = z
        self._candidates.clear()
        self.consecutive_rejects = 0

    def hold(self, time_s: float, z: float, max_s: float | None = None) -> bool:
        """At the surface, where eq. 18 does not hold: pin (z, dz) to a reading, keep V0, chi.

        A reading more than `surface_gate_m` from the held depth is rejected unless
        `reacquire_samples` rejected readings agree with each other. The held estimate
        stays valid `max_s` without a reading (default `max_hold_s`; resting on the
        bottom, longer: the float cannot sink through it).
        """
        self._hold_max_s = self.cfg.max_hold_s if max_s is None else max_s
        if not math.isfinite(z):
            self.rejected += 1
            return False
        self._held = True
        if abs(z - self.x[1]) > self.cfg.surface_gate_m and math.isfinite(self._since_update_s):
            self.rejected += 1
            self.consecutive_rejects += 1
            self._candidates.append((time_s, z))
            if len(self._candidates) >= self.cfg.reacquire_samples:
                self._try_reacquire()
            if self._candidates:
                return False
        self._pin(0.0, z, 1e-6)
        self._held = True
        return True

    def coast(self, dt: float) -> None:
        """Time passes at the surface, or on the way up to it, without a reading: the
        depth is neither predicted nor pinned, so it ages out of `valid` as a held one
        does, after `max_hold_s` (an estimate last updated under water, frozen while
        the float rises, would otherwise stay valid `max_prediction_s` long)."""
        self._held = True
        self._hold_max_s = self.cfg.max_hold_s
        self._since_update_s += dt

    def rest(self, dt: float) -> None:
        """Time passes resting on the bottom without a reading: the held depth stands,
        valid as long as the hold said (`hold(max_s=...)`)."""
        self._held = True
        self._since_update_s += dt

    def unobserved(self, dt: float) -> None:
        """A predicted step that no reading confirmed: widen (dz, z) by the unmodelled
        acceleration (white, spectral density prediction_noise_m_s2^2), once the last
        accepted reading is more than `REGAIN_GAP_S` old (a sensor sampled once a second
        or slower is widened at every missed step), or at once after a reading the gate
        rejected (a disagreement is evidence of drift).

        Readings that close together tie the velocity, as between any two readings
        (they make one run for `regain_s`): widened from the first missed step, a
        sensor that lost every other reading left a velocity sigma of 2 mm/s (0.08
        mm/s with every reading), each reading then moved the velocity by up to a
        millimetre per second, and eq. 17 answered at the piston's rate limit, 42 % of
        the time at a stop instead of 2 %. A gap that outlasts the grace is then
        widened over its whole length at once: the stated sigma of a long gap is the
        same as if it had been widened from its first step."""
        q = self._q_unobserved
        if q <= 0.0 or dt <= 0.0:
            return
        if not self.consecutive_rejects:
            since, grace = self._since_update_s, REGAIN_GAP_S - 1e-9  # (a second is not less)
            if since < grace:
                return
            if since - dt < grace:
                dt = since  # the first step beyond: the whole gap's widening
        p = self.p
        p[0][0] += q * dt
        cross = q * dt * dt / 2.0
        p[0][1] += cross
        p[1][0] += cross
        p[1][1] += q * dt * dt * dt / 3.0

    def observe_v0(self, v0_m3: float, sigma_m3: float) -> None:
        """Fuse a direct observation of V0 (e.g. where the float left the surface)."""
        self._fuse(2, v0_m3 - self.x[2], sigma_m3**2)

    def equilibrium_volume(self, z: float) -> float:
        """V_m that the estimate says holds the float still at depth z (eq. 7, dz = 0)."""
        return self.x[3] * z - self.x[2]

    # -- filter ------------------------------------------------------------------
    def predict(self, v_m: float, dt: float) -> None:
        """x = f(x, u); P = A P A^T + Gamma_alpha, with A = jacobian() written out:
        rows 2 and 3 of A are the identity and row 1 is (dt, 1, 0, 0)."""
        dz0, z0 = self.x[0], self.x[1]
        f0 = jacobian(self.x, v_m, dt, self.a, self.b)[0]
        self.x = transition(self.x, v_m, dt, self.a, self.b)
        self._held = False
        if dt != self._q_dt:
            self._q = self._process_noise(dt)
            self._q_dt = dt
        p = self.p
        # M = A P (row 0: f0 . P; row 1: dt P0 + P1; rows 2, 3 unchanged)
        m0 = [
            f0[0] * p[0][j] + f0[1] * p[1][j] + f0[2] * p[2][j] + f0[3] * p[3][j] for j in range(4)
        ]
        m1 = [dt * p[0][j] + p[1][j] for j in range(4)]
        rows = (m0, m1, p[2], p[3])
        # P' = M A^T: column 0 is M f0, column 1 is dt M0 + M1, columns 2, 3 unchanged.
        q = self._q
        self.p = [
            [
                r[0] * f0[0] + r[1] * f0[1] + r[2] * f0[2] + r[3] * f0[3] + q[i][0],
                dt * r[0] + r[1] + q[i][1],
                r[2] + q[i][2],
                r[3] + q[i][3],
            ]
            for i, r in enumerate(rows)
        ]
        # chi's random walk about z0 over the |dz| dt travelled: dchi = w, dV0 = z0 w.
        qc = self._q_chi_per_m * abs(dz0) * dt
        if qc > 0.0:
            p = self.p
            p[3][3] += qc
            p[2][3] += z0 * qc
            p[3][2] += z0 * qc
            p[2][2] += z0 * z0 * qc
        self._since_update_s += dt
        self._check()

    def _process_noise(self, dt: float) -> Matrix:
        """Gamma_alpha: white acceleration noise on (dz, z), random walks on V0 and chi."""
        c = self.cfg
        qa = c.acceleration_noise_m_s2**2
        q = _diag(
            [
                qa * dt,
                qa * dt * dt * dt / 3.0,
                c.v0_drift_m3_per_sqrt_s**2 * dt,
                c.chi_drift_m2_per_sqrt_s**2 * dt,
            ]
        )
        q[0][1] = q[1][0] = qa * dt * dt / 2.0
        return q

    def update(self, time_s: float, z_meas: float) -> bool:
        """Correct with a depth reading; returns False when the gate rejected it."""
        if not math.isfinite(z_meas):
            self.rejected += 1
            return False
        innovation = z_meas - self.x[1]
        s = self.p[1][1] + self._r
        self.last_innovation = innovation
        if innovation * innovation > self._gate2 * s:
            self.rejected += 1
            self.consecutive_rejects += 1
            self._candidates.append((time_s, z_meas))
            if len(self._candidates) >= self.cfg.reacquire_samples:
                self._try_reacquire()
            return False
        self._candidates.clear()
        self.consecutive_rejects = 0
        if not self._held and self._predicted_too_long():
            # Invalid for want of readings: this one fixes the depth, but the velocity
            # predicted meanwhile (with a model off by tens of ticks at depth) can stay
            # off by centimetres per second; valid again after `regain_s` of readings.
            self._lost = True
            self._run_s, self._run_t = 0.0, time_s
        resets = self.resets
        self._fuse(1, innovation, self._r)
        if self.resets != resets:
            return False
        self.accepted += 1
        self._since_update_s = 0.0
        self._last_z = self.x[1]
        if self._lost:
            gap = time_s - self._run_t
            joined = gap <= max(REGAIN_GAP_S, 2.5 * self._q_dt)  # (max keeps 1 s over a NaN)
            self._run_s = self._run_s + gap if joined else 0.0
            self._run_t = time_s
            self._lost = self._run_s < self.cfg.regain_s - 1e-9  # 15 x 0.2 s is 3 s
        return True

    def _fuse(self, i: int, innovation: float, r: float) -> None:
        """Scalar update on state component i (H = e_i).

        With the optimal gain K = P H^T / S, the Joseph form (I-KH) P (I-KH)^T + K R K^T
        reduces exactly to P - P H^T H P / S; `_check` then restores symmetry and
        refuses a covariance that lost its positive diagonal.
        """
        ph = [row[i] for row in self.p]
        s = ph[i] + r
        g = innovation / s
        self.x = [xk + pk * g for xk, pk in zip(self.x, ph, strict=True)]
        self.p = [
            [pij - ph_i * phj / s for pij, phj in zip(row, ph, strict=True)]
            for row, ph_i in zip(self.p, ph, strict=True)
        ]
        self._check()

    def _try_reacquire(self) -> None:
        pts = self._candidates[-self.cfg.reacquire_samples :]
        n = len(pts)
        t_mean = sum(p[0] for p in pts) / n
        z_mean = sum(p[1] for p in pts) / n
        denom = sum((p[0] - t_mean) ** 2 for p in pts)
        if denom <= 0.0:
            return
        slope = sum((p[0] - t_mean) * (p[1] - z_mean) for p in pts) / denom
        spread = max(abs(p[1] - (z_mean + slope * (p[0] - t_mean))) for p in pts)
        # Readings that agree too well (no noise at all) come from a stuck sensor.
        stuck = spread < 1e-9 or all(p[1] == pts[0][1] for p in pts)
        if spread > self.cfg.reacquire_tolerance_m or stuck or abs(slope) > 1.0:
            del self._candidates[0]
            return
        self._pin(slope, z_mean + slope * (pts[-1][0] - t_mean), max(self._r / denom, 1e-8))
        self.reacquired += 1

    def _check(self) -> None:
        p = self.p
        for i in range(4):
            for j in range(i + 1, 4):
                p[i][j] = p[j][i] = 0.5 * (p[i][j] + p[j][i])
        # One sum is non-finite as soon as any element is.
        total = sum(self.x) + sum(map(sum, p))
        if not math.isfinite(total) or min(p[0][0], p[1][1], p[2][2], p[3][3]) <= 0.0:
            self.resets += 1
            self._reset_prior(z=self._last_z)

    def statistics(self) -> EkfStatistics:
        return EkfStatistics(self.accepted, self.rejected, self.reacquired, self.resets)
