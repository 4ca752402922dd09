"""The paper's design rules (sections 3.1, 6 and 7) as pure functions.

No I/O, no clock: every rule takes numbers and returns numbers, and `design_report`
applies them all to one `seabotd.config.Config`. Conventions, as in the rest of seabotd:
SI units, z positive downward, velocities positive when descending, piston volume V_p
relative to neutral buoyancy at the surface (positive = more buoyant), and the paper's
symbols with the paper's meaning: A = rho g / m_v and B = C_d S rho / (2 m_v) (eq. 7),
chi the volume lost per metre of depth (eq. 6), alpha, beta, gamma = beta / alpha,
e = (zbar - z) / alpha and D = 1 + e^2 of the vector field (eqs. 13-14), s the pole of
the state feedback (eq. 17).

The vector-field bound is a guaranteed enclosure computed with `mpmath.iv` (interval
arithmetic with outward rounding) by branch and bound over a paving of the depth range
(and of the velocity disturbance), refined until the enclosure is within a relative
tolerance of the true range (docs/design.md).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from mpmath import iv
from mpmath.libmp import finf, fninf, from_float, mpf_lt, to_float

from seabotd.config import Config
from seabotd.control import law

Bounds = tuple[float, float]
"""A closed interval [lo, hi] of floats."""

_IvFunction = Callable[[Sequence[Any]], Any]


# --- section 6: maximum depth, eq. 19, piston velocity limitation --------------------


def max_depth(chi_m2: float, piston_volume_min_m3: float, piston_volume_max_m3: float) -> float:
    """Depth beyond which the piston cannot compensate the volume lost (section 6).

    At equilibrium eq. 7 gives V_p - chi z = 0, so z_max = max(V_p / chi) over the piston
    range [V_p^-, V_p^+]. A float with chi = 0 loses no volume: the limit is infinite.
    """
    if chi_m2 == 0.0:
        return math.inf
    return max(piston_volume_min_m3 / chi_m2, piston_volume_max_m3 / chi_m2)


def terminal_velocity(
    a: float, b: float, chi_m2: float, piston_volume_m3: float, depth_m: float
) -> float:
    """Stabilised velocity at `depth_m` with the piston at `piston_volume_m3` (eq. 19).

    The signed root of -A (V_p - chi z) - B |dz| dz = 0: positive (descending) when the
    float is heavier than water there, negative (ascending) when it is lighter.
    """
    buoyancy_m3 = piston_volume_m3 - chi_m2 * depth_m
    return -math.copysign(math.sqrt(a / b * abs(buoyancy_m3)), buoyancy_m3)


@dataclass(frozen=True)
class TerminalVelocity:
    """Eq. 19 at one depth with the piston at each end of its range.

    `descent` uses V_p^- and `ascent` V_p^+. Normally descent > 0 and ascent < 0; an
    ascent >= 0 means the float cannot come back up from that depth.
    """

    depth_m: float
    descent_m_s: float
    ascent_m_s: float

    def can_descend_at(self, speed_m_s: float) -> bool:
        return self.descent_m_s >= speed_m_s

    def can_ascend_at(self, speed_m_s: float) -> bool:
        return -self.ascent_m_s >= speed_m_s


def terminal_velocities(
    a: float,
    b: float,
    chi_m2: float,
    piston_volume_min_m3: float,
    piston_volume_max_m3: float,
    depth_m: float,
) -> TerminalVelocity:
    """Eq. 19 at `depth_m` for V_p in {V_p^-, V_p^+}."""
    return TerminalVelocity(
        depth_m=depth_m,
        descent_m_s=terminal_velocity(a, b, chi_m2, piston_volume_min_m3, depth_m),
        ascent_m_s=terminal_velocity(a, b, chi_m2, piston_volume_max_m3, depth_m),
    )


def ascent_time_s(
    a: float, b: float, chi_m2: float, piston_volume_max_m3: float, depth_m: float
) -> float:
    """Time to rise from `depth_m` to the surface at the terminal ascent velocity (eq. 19).

    Integrates dt = dz / sqrt(A/B (V_p^+ - chi z)) in closed form. Infinite when the float
    has no positive buoyancy left somewhere on the way.
    """
    if depth_m <= 0.0:
        return 0.0
    k = a / b
    top = piston_volume_max_m3
    bottom = piston_volume_max_m3 - chi_m2 * depth_m
    if top <= 0.0 or bottom <= 0.0:
        return math.inf
    if chi_m2 == 0.0:
        return depth_m / math.sqrt(k * top)
    return 2.0 * (math.sqrt(top) - math.sqrt(bottom)) / (chi_m2 * math.sqrt(k))


def piston_limited_velocity(piston_rate_max_m3_s: float, chi_m2: float) -> float:
    """Speed beyond which the piston cannot keep up with the volume lost (section 6).

    dz_max = dV_p max / chi: faster than this the piston cannot compensate chi dz.
    """
    if chi_m2 == 0.0:
        return math.inf
    return piston_rate_max_m3_s / abs(chi_m2)


# --- section 6: vector field following (interval enclosure) --------------------------


@dataclass(frozen=True)
class Enclosure:
    """A guaranteed enclosure [lo, hi] of a function's range over a box.

    `tight` says the paving reached the tolerance (the true range is within `tolerance`
    of each bound); otherwise the evaluation budget ran out and the bounds are still
    guaranteed but may be pessimistic.
    """

    lo: float
    hi: float
    tight: bool
    tolerance: float
    boxes: int

    @property
    def bounds(self) -> Bounds:
        return (self.lo, self.hi)


def _down(x: Any) -> float:
    """A float <= the lower end of interval `x` (exact at the default 53-bit precision)."""
    a = x._mpi_[0]
    v: float = to_float(a)
    if mpf_lt(a, from_float(v)):
        v = math.nextafter(v, -math.inf)
    return v


def _up(x: Any) -> float:
    """A float >= the upper end of interval `x`."""
    b = x._mpi_[1]
    v: float = to_float(b)
    if mpf_lt(from_float(v), b):
        v = math.nextafter(v, math.inf)
    return v


_IV = iv.mpf
_ZERO = iv.mpf(0)
_ONE = iv.mpf(1)
_TWO = iv.mpf(2)
_PLUS_MINUS_ONE = iv.mpf([-1, 1])


@functools.lru_cache(maxsize=4096)
def _point(x: float) -> Any:
    """The exact point interval of a float or int constant, converted once."""
    return iv.mpf(x)


def _as_iv(x: Any) -> Any:
    """`x` as an interval: what mpmath would convert it to (exactly) in an operation."""
    return x if isinstance(x, _IV) else _point(x)


def _finite(x: Any) -> bool:
    a, b = x._mpi_
    return bool(a != fninf and b != finf)


class _Grad:
    """An interval value with the interval enclosure of its gradient (forward mode).

    Just enough arithmetic for the rules' formulas; constants are floats or intervals.
    With a constant operand the product and quotient rules lose their zero terms: adding
    an exact zero, or subtracting it, changes no bound, so the results are those of the
    full rules (whenever the value is finite; otherwise the full rules are applied).
    Constants are converted to intervals once (`_point`), as mpmath would convert them.
    """

    __slots__ = ("d", "v")

    def __init__(self, v: Any, d: tuple[Any, ...]) -> None:
        self.v = v
        self.d = d

    @staticmethod
    def _lift(x: object, n: int) -> _Grad:
        if isinstance(x, _Grad):
            return x
        return _Grad(x, (0,) * n)

    def __add__(self, o: Any) -> _Grad:
        if isinstance(o, _Grad):
            return _Grad(self.v + o.v, tuple(p + q for p, q in zip(self.d, o.d, strict=True)))
        return _Grad(self.v + _as_iv(o), self.d)

    __radd__ = __add__

    def __neg__(self) -> _Grad:
        return _Grad(-self.v, tuple(-p for p in self.d))

    def __sub__(self, o: Any) -> _Grad:
        return self.__add__(-o)

    def __rsub__(self, o: Any) -> _Grad:
        return (-self).__add__(o)

    def __mul__(self, o: Any) -> _Grad:
        if isinstance(o, _Grad) or not _finite(self.v):
            g = _Grad._lift(o, len(self.d))
            return _Grad(
                self.v * g.v,
                tuple(p * g.v + self.v * q for p, q in zip(self.d, g.d, strict=True)),
            )
        c = _as_iv(o)
        return _Grad(
            self.v * c, tuple(p * c if isinstance(p, _IV) else _as_iv(p * o) for p in self.d)
        )

    __rmul__ = __mul__

    def __truediv__(self, o: Any) -> _Grad:
        if isinstance(o, _Grad):
            r = self.v / o.v
            return _Grad(r, tuple((p - r * q) / o.v for p, q in zip(self.d, o.d, strict=True)))
        c = _as_iv(o)
        r = self.v / c
        if not _finite(r):
            return _Grad(r, tuple((p - r * 0) / c for p in self.d))
        return _Grad(r, tuple(_as_iv(p) / c for p in self.d))

    def __rtruediv__(self, o: Any) -> _Grad:
        return _Grad._lift(o, len(self.d)) / self

    def __pow__(self, n: int) -> _Grad:
        if n != 2:
            raise NotImplementedError("only squares are needed")
        return _Grad(self.v**_TWO, tuple(_TWO * self.v * p for p in self.d))

    def __abs__(self) -> _Grad:
        if not self.d:
            return _Grad(abs(self.v), ())
        if self.v.a >= _ZERO:
            return _Grad(abs(self.v), self.d)
        if self.v.b <= _ZERO:
            return _Grad(abs(self.v), tuple(-p for p in self.d))
        return _Grad(abs(self.v), tuple(_PLUS_MINUS_ONE * p for p in self.d))


def _atan(x: Any) -> Any:
    """atan of an interval (mpmath.iv has atan2 but no atan), or of a _Grad."""
    if isinstance(x, _Grad):
        if not x.d:
            return _Grad(iv.atan2(x.v, _ONE), ())
        den = _ONE + x.v**_TWO
        return _Grad(iv.atan2(x.v, _ONE), tuple(p / den for p in x.d))
    return iv.atan2(x, _ONE)


def _sign(slope: Any) -> int:
    """+1 or -1 when an interval slope has a definite sign, else 0."""
    if isinstance(slope, int):
        return 0
    if slope.a > _ZERO:
        return 1
    if slope.b < _ZERO:
        return -1
    return 0


def _with(box: Sequence[Bounds], k: int, side: Bounds) -> list[Bounds]:
    out = list(box)
    out[k] = side
    return out


@dataclass(frozen=True)
class _Box:
    """A box of the paving, its enclosure, and per side the slope's sign and magnitude."""

    sides: list[Bounds]
    lo: float
    hi: float
    signs: tuple[int, ...]
    slopes: tuple[float, ...]

    def children(self, scale: Sequence[float]) -> list[list[Bounds]]:
        """Where f is monotonic along a side, its extremes lie on the two faces across
        that side, so the faces replace the box; otherwise bisect the side along which f
        varies most (largest |df/dx| * width, then widest relative to `scale`). [] when
        the box cannot be refined."""
        widths = [hi - lo for lo, hi in self.sides]
        for k, sign in enumerate(self.signs):
            if sign and widths[k] > 0:
                lo, hi = self.sides[k]
                return [_with(self.sides, k, (lo, lo)), _with(self.sides, k, (hi, hi))]
        k = max(
            range(len(widths)),
            key=lambda i: (widths[i] * self.slopes[i], widths[i] / scale[i] if scale[i] else 0),
        )
        lo, hi = self.sides[k]
        mid = lo + (hi - lo) / 2.0
        if not lo < mid < hi:
            return []
        return [_with(self.sides, k, (lo, mid)), _with(self.sides, k, (mid, hi))]


def enclose(
    f: _IvFunction,
    box: Sequence[Bounds],
    *,
    rel_tol: float = 1e-3,
    abs_tol: float = 1e-18,
    max_boxes: int = 20_000,
) -> Enclosure:
    """Guaranteed enclosure of the range of `f` over `box`, by branch and bound.

    `f` maps one interval per dimension to an interval containing every value of the
    real function on that box; it must use only +, -, *, /, ** 2, abs and `_atan`, so
    that it also runs on `_Grad` values. Each box is enclosed by the intersection of the
    natural interval extension and the mean-value form f(c) + f'(X)(X - c); a box on
    which f is monotonic along a side is replaced by its two faces across that side, any
    other box is bisected, while its enclosure sticks out by more than the tolerance
    beyond the best value found at a point (itself evaluated in interval arithmetic).
    The result contains the true range; when `tight`, each bound is within
    max(abs_tol, rel_tol * max|range|) of it.
    """
    n = len(box)
    scale = [hi - lo for lo, hi in box]

    def evaluate(b: list[Bounds]) -> tuple[_Box, float, float]:
        xs = [iv.mpf([lo, hi]) for lo, hi in b]
        cs = [lo + (hi - lo) / 2.0 for lo, hi in b]
        g = f([_Grad(x, tuple(int(i == j) for j in range(n))) for i, x in enumerate(xs)])
        # The point value without a gradient: a _Grad too, so that constants are
        # converted once (the same bounds as f on the bare intervals: every operation
        # is the correctly rounded one).
        fc = f([_Grad(iv.mpf(c), ()) for c in cs])
        if isinstance(fc, _Grad):
            fc = fc.v
        mv = fc + sum(p * (x - c) for p, x, c in zip(g.d, xs, cs, strict=True))
        signs = tuple(_sign(p) for p in g.d)
        slopes = tuple(0.0 if isinstance(p, int) else _up(abs(p)) for p in g.d)
        # fc encloses a value f takes: an inner bound on both ends of the range.
        return (
            _Box(b, max(_down(g.v), _down(mv)), min(_up(g.v), _up(mv)), signs, slopes),
            _up(fc),
            _down(fc),
        )

    first, inner_lo, inner_hi = evaluate(list(box))
    boxes = 1
    active = [first]
    done_lo, done_hi = math.inf, -math.inf
    tight = True
    while active:
        tol = max(abs_tol, rel_tol * max(abs(inner_lo), abs(inner_hi)))
        pending: list[_Box] = []
        for bx in active:
            if bx.lo >= inner_lo - tol and bx.hi <= inner_hi + tol:
                done_lo, done_hi = min(done_lo, bx.lo), max(done_hi, bx.hi)
                continue
            children = bx.children(scale) if boxes < max_boxes else []
            if not children:
                # Out of budget (or a point that cannot be refined): keep its bounds.
                tight = tight and all(lo == hi for lo, hi in bx.sides)
                done_lo, done_hi = min(done_lo, bx.lo), max(done_hi, bx.hi)
                continue
            for sides in children:
                child, m_lo, m_hi = evaluate(sides)
                boxes += 1
                inner_lo, inner_hi = min(inner_lo, m_lo), max(inner_hi, m_hi)
                pending.append(child)
        active = pending
    tol = max(abs_tol, rel_tol * max(abs(inner_lo), abs(inner_hi)))
    return Enclosure(lo=done_lo, hi=done_hi, tight=tight, tolerance=tol, boxes=boxes)


@dataclass(frozen=True)
class VectorField:
    """The set-point field dz = beta atan((zbar - z) / alpha) of eq. 13 and its float.

    `a`, `b`, `chi_m2` are the model of eq. 7; `pole_s` is s of eq. 17 (used only with a
    velocity disturbance: on the field y = 0 and the pole drops out).
    """

    a: float
    b: float
    chi_m2: float
    alpha_m: float
    beta_m_s: float
    target_depth_m: float
    pole_s: float = -1.0

    beta_for = staticmethod(law.beta_for)

    @property
    def gamma(self) -> float:
        """gamma = beta / alpha (eq. 14)."""
        return self.beta_m_s / self.alpha_m

    def u_on_field(self, z: Any) -> Any:
        """u = dV_p/dt for a float that stays on the field, as an interval in z.

        On the field dy/dt = 0 (eq. 14) gives ddz = -gamma dz / D, hence from eq. 7
        V_p = (1/A)(gamma dz / D - B |dz| dz) + chi z, and u = dV_p/dz * dz; equal to
        eq. 17 with y = dy/dt = 0:
        u = (1/A)(gamma (-gamma dz + 2 e dz^2 / alpha) / D^2 + 2 B gamma |dz| dz / D) + chi dz.
        """
        e = (self.target_depth_m - z) / self.alpha_m
        d = 1 + e**2
        dz = self.beta_m_s * _atan(e)
        g = self.gamma
        return (
            g * (2 * e * dz**2 / self.alpha_m - g * dz) / d**2 + 2 * self.b * g * abs(dz) * dz / d
        ) / self.a + self.chi_m2 * dz

    def u_disturbed(self, z: Any, w: Any) -> Any:
        """Eq. 17 for a float whose velocity is off the field by w, as an interval.

        The piston volume is the on-field one (as in u_on_field) while the velocity is
        dz = beta atan(e) + w, so y = w and, from eqs. 7 and 14,
        ddz = -gamma f / D + B(|f| f - |dz| dz) with f = beta atan(e),
        dy = gamma w / D + B(|f| f - |dz| dz), and
        u = (1/A)(-2 s dy + s^2 y + gamma (ddz D + 2 e dz^2 / alpha) / D^2 - 2 B |dz| ddz)
            + chi dz.
        """
        e = (self.target_depth_m - z) / self.alpha_m
        d = 1 + e**2
        f = self.beta_m_s * _atan(e)
        dz = f + w
        g, b, s = self.gamma, self.b, self.pole_s
        drag = b * (abs(f) * f - abs(dz) * dz)
        ddz = drag - g * f / d
        dy = g * w / d + drag
        return (
            -2 * s * dy
            + s**2 * w
            + g * ddz / d
            + 2 * g * e * dz**2 / (self.alpha_m * d**2)
            - 2 * b * abs(dz) * ddz
        ) / self.a + self.chi_m2 * dz

    def rate_bound(self, depth_range_m: Bounds, *, rel_tol: float = 1e-3) -> Enclosure:
        """Enclosure of u on the field over the depths `depth_range_m` (section 6)."""
        return enclose(lambda x: self.u_on_field(x[0]), [depth_range_m], rel_tol=rel_tol)

    def disturbed_rate_bound(
        self, depth_range_m: Bounds, disturbance_m_s: float, *, rel_tol: float = 1e-3
    ) -> Enclosure:
        """Enclosure of eq. 17's u over the depths and w in +-disturbance (section 6)."""
        return enclose(
            lambda x: self.u_disturbed(x[0], x[1]),
            [depth_range_m, (-disturbance_m_s, disturbance_m_s)],
            rel_tol=rel_tol,
        )


@dataclass(frozen=True)
class ControlRateBound:
    """Vector-field following (section 6): what u the controller needs, against [dV_p]."""

    nominal: Enclosure
    with_velocity_noise: Enclosure
    piston_rate_max_m3_s: float
    depth_range_m: Bounds
    disturbance_m_s: float

    @property
    def within_piston_rate(self) -> bool:
        """The on-field u stays inside [-dV_p max, dV_p max]: the paper's criterion."""
        return _within(self.nominal, self.piston_rate_max_m3_s)

    @property
    def noise_within_piston_rate(self) -> bool:
        """With the velocity disturbance too: False means the feedback saturates."""
        return _within(self.with_velocity_noise, self.piston_rate_max_m3_s)


def _within(enc: Enclosure, rate_m3_s: float) -> bool:
    return -rate_m3_s <= enc.lo and enc.hi <= rate_m3_s


def control_rate_bound(
    field: VectorField,
    depth_range_m: Bounds,
    disturbance_m_s: float,
    piston_rate_max_m3_s: float,
) -> ControlRateBound:
    """Both enclosures of section 6 for one field and depth range."""
    return ControlRateBound(
        nominal=field.rate_bound(depth_range_m),
        with_velocity_noise=field.disturbed_rate_bound(depth_range_m, disturbance_m_s),
        piston_rate_max_m3_s=piston_rate_max_m3_s,
        depth_range_m=depth_range_m,
        disturbance_m_s=disturbance_m_s,
    )


# --- section 6: minimum piston volume increment, energy (eq. 20) ----------------------


@dataclass(frozen=True)
class PistonIncrement:
    required_max_m3: float
    codewheel_step_m3: float

    @property
    def ok(self) -> bool:
        return self.codewheel_step_m3 <= self.required_max_m3


def piston_increment(
    a: float, b: float, velocity_tolerance_m_s: float, codewheel_step_m3: float
) -> PistonIncrement:
    """Largest piston step keeping the velocity error under the tolerance (from eq. 19).

    Near neutral buoyancy a volume error dV gives, by eq. 19, a stabilised velocity
    sqrt(A/B |dV|); keeping it under d(dz) needs dV <= (B/A) d(dz)^2.
    """
    return PistonIncrement(
        required_max_m3=b / a * velocity_tolerance_m_s**2, codewheel_step_m3=codewheel_step_m3
    )


@dataclass(frozen=True)
class Energy:
    delta_z_m: float
    max_velocity_m_s: float
    piston_volume_m3: float
    motor_time_s: float
    energy_wh: float


def dive_energy(
    a: float,
    b: float,
    chi_m2: float,
    delta_z_m: float,
    max_velocity_m_s: float,
    piston_rate_max_m3_s: float,
    motor_power_w: float,
) -> Energy:
    """Piston energy for one depth change from rest to rest (eq. 20).

    dV_p = 2 (B/A) dz_m^2 + |chi dz|: reach dz_m and stop again, plus the volume lost;
    the motor runs dV_p / dV_p max at P_m. An under-approximation, as the paper says.
    """
    volume = 2.0 * (b / a) * max_velocity_m_s**2 + abs(chi_m2 * delta_z_m)
    time_s = volume / piston_rate_max_m3_s
    return Energy(
        delta_z_m=delta_z_m,
        max_velocity_m_s=max_velocity_m_s,
        piston_volume_m3=volume,
        motor_time_s=time_s,
        energy_wh=time_s * motor_power_w / 3600.0,
    )


# --- section 3.1: hull ------------------------------------------------------------------


def tube_min_thickness(pressure_pa: float, diameter_m: float, elastic_limit_pa: float) -> float:
    """e_pipe > P d_pipe / (2 sigma_e) (section 3.1.1)."""
    return pressure_pa * diameter_m / (2.0 * elastic_limit_pa)


def cap_min_thickness(pressure_pa: float, radius_m: float, elastic_limit_pa: float) -> float:
    """e_caps > r_caps sqrt(2/3 P / sigma_e) (section 3.1.1)."""
    return radius_m * math.sqrt(2.0 / 3.0 * pressure_pa / elastic_limit_pa)


def tube_radial_travel(
    young_modulus_pa: float,
    poisson_ratio: float,
    inner_radius_m: float,
    outer_radius_m: float,
    external_pressure_pa: float,
    internal_pressure_pa: float,
) -> float:
    """Radial travel u of the outer radius of a thick-walled tube (eq. 8); < 0 inwards."""
    e, nu, a, b = young_modulus_pa, poisson_ratio, inner_radius_m, outer_radius_m
    p_i, p_e = internal_pressure_pa, external_pressure_pa
    return (1 - nu) / e * (a**2 * p_i - b**2 * p_e) / (b**2 - a**2) * b + (1 + nu) / e * (
        a**2 * b**2 * (p_i - p_e)
    ) / ((b**2 - a**2) * b)


def float_compressibility(
    young_modulus_pa: float,
    poisson_ratio: float,
    outer_radius_m: float,
    thickness_m: float,
    length_m: float,
    float_volume_m3: float,
    external_pressure_pa: float,
    internal_pressure_pa: float,
) -> float:
    """K_f = -V_lost / (V_f P_E) with V_lost = pi (b^2 - (b - u)^2) L (eqs. 8-10).

    The sign of eq. 9 is read so that an inward travel (u < 0) is a positive volume
    lost: V_lost = pi (b^2 - (b + u)^2) L, and K_f = V_lost / (V_f P_E) > 0.
    """
    b = outer_radius_m
    u = tube_radial_travel(
        young_modulus_pa,
        poisson_ratio,
        b - thickness_m,
        b,
        external_pressure_pa,
        internal_pressure_pa,
    )
    lost = math.pi * (b**2 - (b + u) ** 2) * length_m
    return lost / (float_volume_m3 * external_pressure_pa)


def chi_from_compressibility(
    mass_kg: float,
    float_compressibility_pa_inv: float,
    water_compressibility_pa_inv: float,
    gravity_m_s2: float,
) -> float:
    """chi = m_f (K_f - K_w) g (eq. 6)."""
    return mass_kg * (float_compressibility_pa_inv - water_compressibility_pa_inv) * gravity_m_s2


@dataclass(frozen=True)
class Hull:
    pressure_pa: float
    tube_min_thickness_m: float
    tube_thickness_m: float
    cap_min_thickness_m: float
    cap_thickness_m: float
    cap_radius_m: float
    compressibility_pa_inv: float
    chi_theory_m2: float

    @property
    def passively_stable(self) -> bool:
        """A float is stable for chi < 0: less compressible than water (section 2)."""
        return self.chi_theory_m2 < 0.0

    @property
    def tube_ok(self) -> bool:
        return self.tube_thickness_m > self.tube_min_thickness_m

    @property
    def caps_ok(self) -> bool:
        return self.cap_thickness_m > self.cap_min_thickness_m


def hull_rules(cfg: Config, *, cap_radius_m: float | None = None) -> Hull:
    """Section 3.1 for the configured hull, at the pressure of the practical max depth.

    P = rho g z_max (gauge, as the paper's P(z) = rho g z) for the thickness rules and
    as P_E of eqs. 8-10. `cap_radius_m` (argument, else `[hull] cap_radius_m`) defaults
    to the tube's outer radius.
    """
    fl, hull = cfg.float, cfg.hull
    pressure = fl.water_density_kg_m3 * fl.gravity_m_s2 * fl.max_depth_m
    radius = hull.tube_outer_diameter_m / 2.0
    if cap_radius_m is None:
        cap_radius_m = cfg.hull.cap_radius_m
    caps_r = radius if cap_radius_m is None else cap_radius_m
    k_f = float_compressibility(
        hull.tube.young_modulus_pa,
        hull.tube.poisson_ratio,
        radius,
        hull.tube_thickness_m,
        hull.tube_length_m,
        hull.float_volume_m3,
        pressure,
        hull.internal_pressure_pa,
    )
    return Hull(
        pressure_pa=pressure,
        tube_min_thickness_m=tube_min_thickness(
            pressure, hull.tube_outer_diameter_m, hull.tube.elastic_limit_pa
        ),
        tube_thickness_m=hull.tube_thickness_m,
        cap_min_thickness_m=cap_min_thickness(pressure, caps_r, hull.caps.elastic_limit_pa),
        cap_thickness_m=hull.cap_thickness_m,
        cap_radius_m=caps_r,
        compressibility_pa_inv=k_f,
        chi_theory_m2=chi_from_compressibility(
            fl.mass_kg, k_f, hull.water_compressibility_pa_inv, fl.gravity_m_s2
        ),
    )


# --- the report ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Check:
    """One rule's verdict. `equation` and `inputs` are for the readable report only."""

    name: str
    ok: bool
    detail: str
    equation: str
    inputs: tuple[tuple[str, str], ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "ok": self.ok, "detail": self.detail}


@dataclass(frozen=True)
class Note:
    """A computed figure that is not a pass/fail rule (readable report only)."""

    name: str
    detail: str
    equation: str
    inputs: tuple[tuple[str, str], ...] = ()


def _json_float(x: float) -> float | None:
    """JSON has no infinity: an unbounded value is null."""
    return x if math.isfinite(x) else None


def _g(x: float, unit: str = "") -> str:
    text = f"{x:.4g}" if math.isfinite(x) else "unbounded"
    return f"{text} {unit}".rstrip()


@dataclass(frozen=True)
class DesignReport:
    """Every rule applied to one float; `to_json` gives the keys of issue 3 exactly."""

    max_depth_m: float
    practical_max_depth_m: float
    terminal_surface: TerminalVelocity
    terminal_at_depth: TerminalVelocity
    piston_limited_velocity_m_s: float
    control_rate: ControlRateBound
    piston_increment: PistonIncrement
    energy: Energy
    hull: Hull
    checks: tuple[Check, ...]
    notes: tuple[Note, ...] = ()

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    def to_json(self) -> dict[str, Any]:
        cr = self.control_rate
        return {
            "max_depth_m": _json_float(self.max_depth_m),
            "terminal_velocity_m_s": {
                "surface": {
                    "descent": self.terminal_surface.descent_m_s,
                    "ascent": self.terminal_surface.ascent_m_s,
                },
                "at_depth": {
                    "depth_m": self.terminal_at_depth.depth_m,
                    "descent": self.terminal_at_depth.descent_m_s,
                    "ascent": self.terminal_at_depth.ascent_m_s,
                },
            },
            "piston_limited_velocity_m_s": _json_float(self.piston_limited_velocity_m_s),
            "control_rate_bound_m3_s": {
                "nominal": [cr.nominal.lo, cr.nominal.hi],
                "with_velocity_noise": [cr.with_velocity_noise.lo, cr.with_velocity_noise.hi],
                "within_piston_rate": cr.within_piston_rate,
            },
            "piston_increment": {
                "required_max_m3": self.piston_increment.required_max_m3,
                "codewheel_step_m3": self.piston_increment.codewheel_step_m3,
                "ok": self.piston_increment.ok,
            },
            "energy": {
                "delta_z_m": self.energy.delta_z_m,
                "max_velocity_m_s": self.energy.max_velocity_m_s,
                "motor_time_s": self.energy.motor_time_s,
                "energy_wh": self.energy.energy_wh,
            },
            "hull": {
                "tube_min_thickness_m": self.hull.tube_min_thickness_m,
                "cap_min_thickness_m": self.hull.cap_min_thickness_m,
                "compressibility_pa_inv": self.hull.compressibility_pa_inv,
                "chi_theory_m2": self.hull.chi_theory_m2,
                "passively_stable": self.hull.passively_stable,
            },
            "checks": [c.to_json() for c in self.checks],
        }


def energy_needed_wh(cfg: Config, seconds: float) -> float:
    """What `seconds` more of a mission need from the batteries, as the float judges it
    before the dive and during it: the electronics' power over that time, times
    `[safety] energy_factor`, plus `energy_reserve_wh`."""
    sf = cfg.safety
    return cfg.float.electronics_power_w * seconds / 3600.0 * sf.energy_factor + (
        sf.energy_reserve_wh
    )


def field_for(cfg: Config, target_depth_m: float, limit_velocity_m_s: float) -> VectorField:
    """The controller's vector field (eq. 13) for one target and limit velocity."""
    fl, ctl = cfg.float, cfg.control
    return VectorField(
        a=fl.a,
        b=fl.b,
        chi_m2=fl.chi_m2,
        alpha_m=ctl.alpha_m,
        beta_m_s=VectorField.beta_for(limit_velocity_m_s),
        target_depth_m=target_depth_m,
        pole_s=ctl.pole_s,
    )


def design_report(cfg: Config, *, cap_radius_m: float | None = None) -> DesignReport:
    """Apply every rule of sections 3.1 and 6 to the configured float."""
    fl, ctl, des = cfg.float, cfg.control, cfg.design
    a, b, chi = fl.a, fl.b, fl.chi_m2
    v_lo, v_hi = fl.piston_volume_min_m3, fl.piston_volume_max_m3
    rate = fl.piston_rate_max_m3_s
    limit_v = ctl.limit_velocity_m_s
    volumes = (("V_p", f"[{v_lo:.4g}, {v_hi:.4g}] m3"), ("chi", _g(chi, "m2")))
    model = (("A", _g(a, "1/(m2 s2)")), ("B", _g(b, "1/m")), *volumes)

    z_max = max_depth(chi, v_lo, v_hi)
    surface = terminal_velocities(a, b, chi, v_lo, v_hi, 0.0)
    deep = terminal_velocities(a, b, chi, v_lo, v_hi, fl.max_depth_m)
    limited = piston_limited_velocity(rate, chi)
    control = control_rate_bound(
        field_for(cfg, des.target_depth_m, limit_v),
        (0.0, fl.max_depth_m),
        des.velocity_disturbance_m_s,
        rate,
    )
    increment = piston_increment(a, b, des.velocity_tolerance_m_s, fl.piston_tick_volume_m3)
    energy = dive_energy(
        a, b, chi, des.energy_delta_z_m, des.energy_velocity_m_s, rate, fl.motor_power_w
    )
    hull = hull_rules(cfg, cap_radius_m=cap_radius_m)

    stroke = v_hi - v_lo
    noise = control.with_velocity_noise
    field_inputs = (
        *model,
        ("alpha", _g(ctl.alpha_m, "m")),
        ("beta", _g(VectorField.beta_for(limit_v), "m/s")),
        ("zbar", _g(des.target_depth_m, "m")),
        ("z", f"[0, {_g(fl.max_depth_m)}] m"),
    )
    checks = (
        Check(
            "max_depth",
            z_max >= fl.max_depth_m,
            f"the piston compensates compressibility down to {_g(z_max, 'm')}; "
            f"practical maximum {_g(fl.max_depth_m, 'm')}",
            "section 6 (eq. 7 at equilibrium): z_max = max(V_p / chi)",
            volumes,
        ),
        Check(
            "terminal_velocity",
            surface.can_descend_at(limit_v)
            and surface.can_ascend_at(limit_v)
            and deep.can_descend_at(limit_v)
            and deep.can_ascend_at(limit_v),
            f"at 0 m descent {_g(surface.descent_m_s, 'm/s')}, ascent "
            f"{_g(surface.ascent_m_s, 'm/s')}; at {_g(fl.max_depth_m, 'm')} descent "
            f"{_g(deep.descent_m_s, 'm/s')}, ascent {_g(deep.ascent_m_s, 'm/s')}; "
            f"limit velocity {_g(limit_v, 'm/s')} must be reachable both ways",
            "eq. 19: -A (V_p - chi z) - B |dz| dz = 0, V_p in {V_p^-, V_p^+}",
            (*model, ("limit velocity", _g(limit_v, "m/s"))),
        ),
        Check(
            "piston_limited_velocity",
            limit_v <= limited,
            f"the piston keeps up with the volume lost up to {_g(limited, 'm/s')}; "
            f"limit velocity {_g(limit_v, 'm/s')}",
            "section 6: dz_max = dV_p max / chi",
            (("dV_p max", _g(rate, "m3/s")), ("chi", _g(chi, "m2"))),
        ),
        Check(
            "control_rate",
            control.within_piston_rate,
            f"on the vector field u in [{control.nominal.lo:.4g}, {control.nominal.hi:.4g}] "
            f"m3/s, piston rate +-{rate:.4g} m3/s",
            "section 6, vector field following (eqs. 13, 14, 17): interval enclosure",
            field_inputs,
        ),
        Check(
            "piston_increment",
            increment.ok,
            f"a {_g(des.velocity_tolerance_m_s, 'm/s')} velocity error at the surface allows "
            f"steps up to {_g(increment.required_max_m3, 'm3')}; the codewheel step is "
            f"{_g(increment.codewheel_step_m3, 'm3')}",
            "section 6 (from eq. 19): dV_max = (B/A) d(dz)^2",
            (
                ("A", _g(a, "1/(m2 s2)")),
                ("B", _g(b, "1/m")),
                ("tolerance", _g(des.velocity_tolerance_m_s, "m/s")),
            ),
        ),
        Check(
            "energy",
            energy.piston_volume_m3 <= stroke and energy.energy_wh <= fl.battery_capacity_wh,
            f"{_g(energy.delta_z_m, 'm')} at {_g(energy.max_velocity_m_s, 'm/s')}: piston "
            f"moves {_g(energy.piston_volume_m3, 'm3')} (stroke {_g(stroke, 'm3')}) in "
            f"{_g(energy.motor_time_s, 's')}, {_g(energy.energy_wh, 'Wh')} "
            f"(battery {_g(fl.battery_capacity_wh, 'Wh')})",
            "eq. 20: E = (2 (B/A) dz_m^2 + |chi dz|) / dV_p max * P_m",
            (
                *model[:2],
                ("chi", _g(chi, "m2")),
                ("dV_p max", _g(rate, "m3/s")),
                ("P_m", _g(fl.motor_power_w, "W")),
            ),
        ),
        Check(
            "hull_tube",
            hull.tube_ok,
            f"tube {_g(hull.tube_thickness_m * 1e3, 'mm')} thick, needs more than "
            f"{_g(hull.tube_min_thickness_m * 1e3, 'mm')} at {_g(hull.pressure_pa, 'Pa')}",
            "section 3.1.1: e_pipe > P d_pipe / (2 sigma_e)",
            (
                ("P", _g(hull.pressure_pa, "Pa")),
                ("d_pipe", _g(cfg.hull.tube_outer_diameter_m, "m")),
                ("sigma_e", _g(cfg.hull.tube.elastic_limit_pa, "Pa")),
            ),
        ),
        Check(
            "hull_caps",
            hull.caps_ok,
            f"caps {_g(hull.cap_thickness_m * 1e3, 'mm')} thick, need more than "
            f"{_g(hull.cap_min_thickness_m * 1e3, 'mm')} at {_g(hull.pressure_pa, 'Pa')}",
            "section 3.1.1: e_caps > r_caps sqrt(2/3 P / sigma_e)",
            (
                ("P", _g(hull.pressure_pa, "Pa")),
                ("r_caps", _g(hull.cap_radius_m, "m")),
                ("sigma_e", _g(cfg.hull.caps.elastic_limit_pa, "Pa")),
            ),
        ),
    )
    notes = (
        Note(
            "control_rate_with_velocity_noise",
            f"with w in +-{_g(des.velocity_disturbance_m_s, 'm/s')} added to the velocity, "
            f"u in [{noise.lo:.4g}, {noise.hi:.4g}] m3/s: "
            + (
                "within the piston rate"
                if control.noise_within_piston_rate
                else "beyond the piston rate, so the feedback saturates until the "
                "disturbance passes"
            ),
            "section 6, eq. 17 with y = w: interval enclosure",
            (
                *field_inputs,
                ("s", _g(ctl.pole_s, "1/s")),
                ("w", f"+-{_g(des.velocity_disturbance_m_s)} m/s"),
            ),
        ),
        Note(
            "hull_compressibility",
            f"K_f {_g(hull.compressibility_pa_inv, '1/Pa')}, chi_theory "
            f"{_g(hull.chi_theory_m2, 'm2')} (configured chi {_g(chi, 'm2')}): passively "
            f"{'stable' if hull.passively_stable else 'unstable'}",
            "section 3.1.2, eqs. 8-10; chi = m_f (K_f - K_w) g (eq. 6)",
            (
                ("E", _g(cfg.hull.tube.young_modulus_pa, "Pa")),
                ("nu", _g(cfg.hull.tube.poisson_ratio)),
                ("b", _g(cfg.hull.tube_outer_diameter_m / 2.0, "m")),
                ("e", _g(cfg.hull.tube_thickness_m, "m")),
                ("L", _g(cfg.hull.tube_length_m, "m")),
                ("V_f", _g(cfg.hull.float_volume_m3, "m3")),
                ("P_E", _g(hull.pressure_pa, "Pa")),
                ("P_I", _g(cfg.hull.internal_pressure_pa, "Pa")),
                ("K_w", _g(cfg.hull.water_compressibility_pa_inv, "1/Pa")),
            ),
        ),
    )
    return DesignReport(
        max_depth_m=z_max,
        practical_max_depth_m=fl.max_depth_m,
        terminal_surface=surface,
        terminal_at_depth=deep,
        piston_limited_velocity_m_s=limited,
        control_rate=control,
        piston_increment=increment,
        energy=energy,
        hull=hull,
        checks=checks,
        notes=notes,
    )
