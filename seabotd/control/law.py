"""The depth-control law of paper section 4.1, as pure functions.

Vector field (eq. 13):  dz* = beta * atan((zbar - z) / alpha)
Output:                 y = dz - dz*,  e = (zbar - z)/alpha,  D = 1 + e^2,  gamma = beta/alpha
State feedback (eq. 17), placing a double pole s (< 0) on y:

    u = (1/A) (-2 s y' + s^2 y + gamma (ddz D + 2 e dz^2 / alpha^2) / D^2 - 2 B |dz| ddz)
        + chi dz,      with y' = ddz + gamma dz / D

u is the piston volume rate (m3/s), V_p = V_m + V0 the piston volume, and
ddz = -A (V_p - chi z) - B |dz| dz the model's acceleration (eq. 7).
"""

from __future__ import annotations

import math


def beta_for(limit_velocity_m_s: float) -> float:
    """beta such that the field's largest velocity beta*pi/2 is the limit velocity."""
    return limit_velocity_m_s * 2.0 / math.pi


def vector_field(z: float, zbar: float, alpha: float, beta: float) -> float:
    """Eq. 13: the velocity the float should have at depth z."""
    return beta * math.atan((zbar - z) / alpha)


def acceleration(dz: float, z: float, v_p: float, chi: float, a: float, b: float) -> float:
    """Eq. 7."""
    return -a * (v_p - chi * z) - b * abs(dz) * dz


def output(dz: float, z: float, zbar: float, alpha: float, beta: float) -> float:
    """y of section 4.1: zero on the vector field."""
    return dz - vector_field(z, zbar, alpha, beta)


def control_rate(
    dz: float,
    z: float,
    v_p: float,
    chi: float,
    zbar: float,
    alpha: float,
    beta: float,
    s: float,
    a: float,
    b: float,
) -> float:
    """Eq. 17: the piston rate u that keeps y on the double pole s."""
    e = (zbar - z) / alpha
    d = 1.0 + e * e
    gamma = beta / alpha
    ddz = -a * (v_p - chi * z) - b * abs(dz) * dz
    y = dz - beta * math.atan(e)
    dy = ddz + gamma * dz / d
    curvature = gamma * (ddz * d + 2.0 * e * dz * dz / (alpha * alpha)) / (d * d)
    return (-2.0 * s * dy + s * s * y + curvature - 2.0 * b * abs(dz) * ddz) / a + chi * dz


def economical_rate(
    dz: float,
    z: float,
    v_p: float,
    chi: float,
    zbar: float,
    alpha: float,
    betas: tuple[float, ...],
    s: float,
    a: float,
    b: float,
) -> float:
    """Section 5.1: over an interval of admissible betas, the u of smallest |u|.

    u is continuous in beta, so when its sign changes across the interval zero is
    admissible: the piston may stay still. NaN when the state is not finite.
    """
    best = math.inf
    sign = 0.0
    for beta in betas:
        u = control_rate(dz, z, v_p, chi, zbar, alpha, beta, s, a, b)
        if not math.isfinite(u):
            return math.nan
        if sign and u * sign < 0.0:
            return 0.0
        sign = 1.0 if u > 0 else -1.0 if u < 0 else 0.0
        if abs(u) < abs(best):
            best = u
    return best
