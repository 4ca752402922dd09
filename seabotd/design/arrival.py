"""When the float reaches each waypoint: a pure predictor (no I/O, no clock).

For each waypoint, from the previous target (the surface at the start), the time after
the stop begins at which the float is within `ARRIVAL_TOLERANCE_M` of the target
(arrival) and within `SETTLE_TOLERANCE_M` of it (settled; the simulator's settle band,
`seabotd.sim.report`). docs/design.md, "Arrival", gives the model; in short:

* **Dive to dive** (both depths at or below z_f): the float follows the vector field
  of eq. 13, dz/dt = beta atan((zbar - z)/alpha), with beta = limit velocity x 2/pi.
  That is the assumption: the paper's controller (eq. 17) keeps the output
  y = dz - dz* on a double pole and shows no overshoot, so the float is on the field
  but for the start. Integrated exactly: t = (alpha/beta) int de / atan(e) from the
  tolerance to the distance (in units of alpha), which depends on the velocity only
  through 1/beta; the integral is computed once per distinct leg.
  Plus the start: from rest the piston ramps at its rate limit, the float accelerates
  as ddz = A r t and reaches the field's speed v_f after t1 = sqrt(2 v_f / (A r)),
  having covered a third of what the field would have: a lag of 2/3 t1 (at least the
  feedback's own 2/|s|).
* **From the surface** (the start, or after a surface stop): the sinking state machine
  (`seabotd.control.controller`) first. At the very start, the surface pressure
  (`estimation.surface_samples` readings). The piston, fully out, retracts at
  `control.sink_rate_m3_s` until the float is neutral: V_p^+ / r (V_p^+, the volume
  with the piston fully out, is by definition the float's buoyancy at the surface).
  Then it sinks by d = `control.departure_depth_m` in (6 d / (A r))^(1/3) (eq. 7 near
  z = 0), confirmed by two readings, at a speed A r t^2 / 2. The piston then goes back
  at the piston rate to just below neutral, -(B/A) (v/2)^2, while the float, still
  heavy, gains speed; from there to z_f its speed relaxes under quadratic drag toward
  the terminal speed sqrt((v/2)^2 + (A/B) chi z) (chi z at mid-way), in closed form.
  Below z_f the field takes over, from z_f, with the start lag computed from the speed
  the float has there (a float faster than its field there is braked by the law).
* **To a surface stop** (depth shallower than z_f): the piston goes fully out at
  `float.piston_rate_max_m3_s` from neutral at the previous depth; eq. 7 with that
  piston ramp is integrated (implicit drag, coarse steps) until the piston is out,
  then the terminal ascent speed of eq. 19 in closed form, to within the tolerance of
  the surface. A float at the surface has nothing to settle: settle = arrival.

Each waypoint is predicted from its previous target as if the float had reached it:
a late arrival does not delay the next prediction. A waypoint with a temperature mode is
predicted to its `depth_m` (where the float goes first); the one after it from where the
mode may have left the float (`leaves`: `seabotd.design.mission_check` gives the
window's end farthest from the next target).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from seabotd.config import Config
from seabotd.immutable import immutable

ARRIVAL_TOLERANCE_M = 0.05
"""Arrival: the float is within this of the target depth."""

SETTLE_TOLERANCE_M = 0.02
"""Settled: within this of the target (the simulator's settle band, sim/report.py)."""

_SIMPSON_STEP = 0.05
"""Step of the composite Simpson rule in ln(e): relative error ~1e-8."""

_ASCENT_STEP_S = 0.25
_ASCENT_MAX_STEPS = 4000


@immutable
class FloatModel:
    """What the predictor needs from a configuration (`FloatModel.of(cfg)`)."""

    a: float
    b: float
    chi_m2: float
    piston_volume_max_m3: float
    piston_rate_m3_s: float
    sink_rate_m3_s: float
    departure_depth_m: float
    transition_depth_m: float
    alpha_m: float
    pole_s: float
    reading_period_s: float
    surface_samples: int

    @classmethod
    def of(cls, cfg: Config) -> FloatModel:
        fl, ctl = cfg.float, cfg.control
        return cls(
            a=fl.a,
            b=fl.b,
            chi_m2=fl.chi_m2,
            piston_volume_max_m3=fl.piston_volume_max_m3,
            piston_rate_m3_s=fl.piston_rate_max_m3_s,
            sink_rate_m3_s=ctl.sink_rate_m3_s,
            departure_depth_m=ctl.departure_depth_m,
            transition_depth_m=ctl.transition_depth_m,
            alpha_m=ctl.alpha_m,
            pole_s=ctl.pole_s,
            reading_period_s=cfg.pressure_sensor.period_s,
            surface_samples=cfg.estimation.surface_samples,
        )


# --- the vector field -------------------------------------------------------------------


def field_integral(e_from: float, e_to: float) -> float:
    """int_{e_to}^{e_from} de / atan(e), for 0 < e_to (0 when e_from <= e_to).

    With e = exp(u) the integrand e / atan(e) is smooth in u (it tends to 1 as e -> 0
    and grows like 2e/pi): composite Simpson in u, step at most `_SIMPSON_STEP`.
    """
    if not e_from > e_to:
        return 0.0
    u0, u1 = math.log(e_to), math.log(e_from)
    n = max(8, 2 * math.ceil((u1 - u0) / (2.0 * _SIMPSON_STEP)))
    h = (u1 - u0) / n
    total = 0.0
    for k in range(n + 1):
        e = math.exp(u0 + k * h)
        weight = 1.0 if k in (0, n) else 4.0 if k % 2 else 2.0
        total += weight * e / math.atan(e)
    return total * h / 3.0


def field_time_s(distance_m: float, tolerance_m: float, alpha_m: float, v_m_s: float) -> float:
    """Time for a float on the field (limit velocity v) to come from `distance_m` to
    `tolerance_m` of its target: (alpha / beta) int de / atan(e)."""
    beta = v_m_s * 2.0 / math.pi
    return alpha_m / beta * field_integral(distance_m / alpha_m, tolerance_m / alpha_m)


def field_speed(distance_m: float, alpha_m: float, v_m_s: float) -> float:
    """The speed eq. 13 asks for at `distance_m` from the target."""
    return v_m_s * 2.0 / math.pi * math.atan(distance_m / alpha_m)


def start_lag_s(model: FloatModel, speed_m_s: float, field_m_s: float) -> float:
    """Time lost (or, negative, gained) against the field by a float starting at
    `speed_m_s` where the field asks for `field_m_s`: the piston ramps at its rate
    limit, the speed changes as A r t, and the float reaches the field's speed after
    t1 = sqrt(2 |dv| / (A r)), having covered 2/3 t1 |dv| less (more) than the field.
    At least the linear feedback's own lag, 2/|s| when starting from rest."""
    if field_m_s <= 0.0:
        return 0.0
    dv = field_m_s - speed_m_s
    t1 = math.sqrt(2.0 * abs(dv) / (model.a * model.piston_rate_m3_s))
    lag = math.copysign(2.0 / 3.0 * t1 * abs(dv) / field_m_s, dv)
    return max(lag, 2.0 / abs(model.pole_s) * dv / field_m_s) if dv > 0.0 else lag


# --- the sinking state machine ----------------------------------------------------------


@immutable
class Sinking:
    """The phases from the surface to z_f (seconds), and the speed at z_f."""

    reference_s: float
    retract_s: float
    departure_s: float
    descent_s: float
    speed_m_s: float

    @property
    def total_s(self) -> float:
        return self.reference_s + self.retract_s + self.departure_s + self.descent_s


def sinking(model: FloatModel, v_m_s: float, *, first: bool) -> Sinking:
    """From the surface, piston fully out, to z_f, for a stop at limit velocity v.

    `first`: the mission's start, when the surface pressure is not yet measured."""
    a, b, r = model.a, model.b, model.sink_rate_m3_s
    reference = model.surface_samples * model.reading_period_s if first else 0.0
    retract = max(0.0, model.piston_volume_max_m3) / r
    d = model.departure_depth_m
    t_d = (6.0 * d / (a * r)) ** (1.0 / 3.0)
    departure = t_d + 2.0 * model.reading_period_s
    speed = a * r * t_d * t_d / 2.0
    vt = v_m_s / 2.0
    # The piston goes back to -(B/A) vt^2 at the piston rate; the excess weight, falling
    # linearly to zero, adds A dV^2 / (2 rate) to the speed meanwhile.
    excess = r * t_d - b / a * vt * vt
    if excess > 0.0:
        # At most the terminal speed of the heaviest the float was, V_p = -r t_d.
        gained = a * excess * excess / (2.0 * model.piston_rate_m3_s)
        speed = min(speed + gained, math.sqrt(a / b * r * t_d))
    length = model.transition_depth_m - d
    if length <= 0.0:
        return Sinking(reference, retract, departure, 0.0, speed)
    terminal2 = vt * vt + a / b * model.chi_m2 * (d + model.transition_depth_m) / 2.0
    if terminal2 <= 0.0:  # lighter than water below the surface: it never reaches z_f
        return Sinking(reference, retract, departure, math.inf, 0.0)
    descent, speed = _drag_relaxation(b, math.sqrt(terminal2), speed, length)
    return Sinking(reference, retract, departure, descent, speed)


def stopping_distance_m(model: FloatModel, v_m_s: float) -> float:
    """How far below z_f a float leaving the surface for a stop at limit velocity v
    needs to stop: it reaches z_f at the sinking's speed u and the law, the piston at
    its rate limit, takes u off in t1 = sqrt(2 u / (A r)), the float covering 2/3 u t1
    meanwhile. A dive stop from the surface nearer than this below z_f is overshot
    (measured for the reference float at 0.04 m/s: 8.7 cm predicted; 3.6, 1.6, 0.65 and
    0.0 cm of overshoot at 0.35, 0.37, 0.38 and 0.39 m)."""
    u = sinking(model, v_m_s, first=False).speed_m_s
    if not u > 0.0:
        return 0.0
    return 2.0 / 3.0 * u * math.sqrt(2.0 * u / (model.a * model.piston_rate_m3_s))


def _drag_relaxation(b: float, vt: float, v0: float, length_m: float) -> tuple[float, float]:
    """Time to cover `length_m` (and the speed then) for ddz = B (vt^2 - dz^2) from
    dz = v0 > 0: dz = vt tanh(B vt t + c) below vt, vt coth(B vt t + c) above it."""
    k = b * vt
    growth = b * length_m
    if abs(v0 - vt) <= 1e-9 * vt:
        return length_m / vt, vt
    if v0 < vt:
        c = math.atanh(v0 / vt)
        # ln cosh(x) - ln cosh(c) = B L, with cosh written to avoid its overflow.
        x = _acosh_of_cosh_times(c, growth)
        return (x - c) / k, vt * math.tanh(x)
    c = math.atanh(vt / v0)  # acoth(v0 / vt)
    x = math.asinh(math.sinh(c) * math.exp(growth)) if growth < 700.0 else c + growth
    return (x - c) / k, vt / math.tanh(x)


def _acosh_of_cosh_times(c: float, growth: float) -> float:
    """acosh(cosh(c) exp(growth)), for c >= 0, growth >= 0, without overflow."""
    log_y = math.log(math.cosh(c)) + growth
    if log_y > 300.0:
        return log_y + math.log(2.0)
    return math.acosh(math.exp(log_y))


# --- to a surface stop ------------------------------------------------------------------


def surfacing_s(model: FloatModel, from_m: float, tolerance_m: float) -> float:
    """From neutral at `from_m`, the piston going fully out at the piston rate, until the
    float is within `tolerance_m` of the surface. Infinite when it cannot come up."""
    if from_m <= tolerance_m:
        return 0.0
    a, b, chi, top = model.a, model.b, model.chi_m2, model.piston_volume_max_m3
    rate = model.piston_rate_m3_s
    v0 = chi * from_m
    stroke_s = max(0.0, top - v0) / rate
    if not math.isfinite(stroke_s):
        return math.inf
    # While the piston moves: eq. 7, drag implicit (stable at any step).
    steps = min(_ASCENT_MAX_STEPS, max(1, math.ceil(stroke_s / _ASCENT_STEP_S)))
    h = stroke_s / steps
    z, dz, t = from_m, 0.0, 0.0
    for k in range(1, steps + 1):
        volume = v0 + rate * k * h
        c = dz - h * a * (volume - chi * z)
        dz = 2.0 * c / (1.0 + math.sqrt(1.0 + 4.0 * h * b * abs(c)))
        z_next = z + h * dz
        if z_next <= tolerance_m:
            return t + h * (z - tolerance_m) / (z - z_next)
        z, t = z_next, t + h
    # Piston out: the terminal ascent speed of eq. 19, integrated in closed form.
    return t + _terminal_ascent_s(a, b, chi, top, z, tolerance_m)


def _terminal_ascent_s(
    a: float, b: float, chi: float, top: float, from_m: float, to_m: float
) -> float:
    """int dz / sqrt(A/B (V_p^+ - chi z)) from `to_m` to `from_m` (cf. rules.ascent_time_s)."""
    k = a / b
    upper, lower = top - chi * to_m, top - chi * from_m
    if upper <= 0.0 or lower <= 0.0:
        return math.inf
    if chi == 0.0:
        return (from_m - to_m) / math.sqrt(k * top)
    return 2.0 * (math.sqrt(upper) - math.sqrt(lower)) / (chi * math.sqrt(k))


# --- one leg ----------------------------------------------------------------------------


@immutable
class Leg:
    """The velocity-independent shape of a leg: what `time_s` scales by the velocity."""

    model: FloatModel
    from_m: float
    to_m: float
    from_surface: bool
    first: bool
    surface: bool
    surfacing_arrival_s: float
    surfacing_settle_s: float
    field_start_m: float
    arrival_integral: float
    settle_integral: float
    near_arrival_integral: float
    near_settle_integral: float
    """The parts of the two integrals within alpha of the target, where a waypoint's
    `approach_velocity_m_s` caps the limit velocity (`mission.plan.approach`)."""

    def times_s(
        self, v_m_s: float, approach_m_s: float | None = None
    ) -> tuple[float, float, float]:
        """(arrival, settle, sinking): seconds after the stop begins, at limit velocity v
        (capped at `approach_m_s` within alpha of the target, when that is lower)."""
        if self.surface:
            return self.surfacing_arrival_s, self.surfacing_settle_s, 0.0
        model = self.model
        alpha = model.alpha_m
        near_v = v_m_s if approach_m_s is None else min(v_m_s, approach_m_s)
        sink_s = speed = 0.0
        if self.from_surface:
            # The cap holds from the surface when the target is within alpha of it.
            v_sink = near_v if self.to_m <= alpha else v_m_s
            sink = sinking(model, v_sink, first=self.first)
            sink_s, speed = sink.total_s, sink.speed_m_s
        far_scale = alpha * math.pi / (2.0 * v_m_s)  # alpha / beta
        near_scale = alpha * math.pi / (2.0 * near_v)
        distance = abs(self.to_m - self.field_start_m)
        v_start = v_m_s if distance > alpha else near_v
        near_arrival = self.near_arrival_integral
        on_field = far_scale * (self.arrival_integral - near_arrival) + near_scale * near_arrival
        # Already within the arrival tolerance (a target at z_f): no start to lose.
        lag = 0.0
        if distance > ARRIVAL_TOLERANCE_M:
            lag = start_lag_s(model, speed, field_speed(distance, alpha, v_start))
            # A float faster than the field gains, but never covers the distance faster
            # than at the larger of its speed and the limit velocity.
            fastest = (distance - ARRIVAL_TOLERANCE_M) / max(speed, v_start)
            lag = max(lag, fastest - on_field)
        arrival = sink_s + lag + on_field
        # The settling, from the arrival tolerance to the settle band, within alpha.
        far_settle = (self.settle_integral - self.near_settle_integral) - (
            self.arrival_integral - near_arrival
        )
        near_settle = self.near_settle_integral - near_arrival
        settle = arrival + far_scale * far_settle + near_scale * near_settle
        if speed > field_speed(distance, alpha, v_start):
            # Faster than its field at z_f (a shallow stop): the law brakes it,
            # and a target this near is reached before the field's slow approach.
            braked = _braked_s(model, speed, distance, v_start)
            settle = max(arrival, min(settle, sink_s + braked))
        return arrival, settle, sink_s


def _braked_s(model: FloatModel, speed_m_s: float, distance_m: float, v_m_s: float) -> float:
    """From z_f at `speed_m_s`, faster than the field, `distance_m` from the
    target, until settled: the piston at its rate limit takes the excess speed off in
    t1 = sqrt(2 dv / (A r)), the float covering u t1 - A r t1^3 / 6 meanwhile; then the
    field for what is left (or, settled while braking, the distance at about u)."""
    ar = model.a * model.piston_rate_m3_s
    excess = speed_m_s - field_speed(distance_m, model.alpha_m, v_m_s)
    t1 = math.sqrt(2.0 * excess / ar)
    left = distance_m - (speed_m_s * t1 - ar * t1**3 / 6.0)
    if left <= SETTLE_TOLERANCE_M:
        return max(0.0, distance_m - SETTLE_TOLERANCE_M) / speed_m_s
    return t1 + field_time_s(left, SETTLE_TOLERANCE_M, model.alpha_m, v_m_s)


def leg(model: FloatModel, from_m: float, to_m: float, *, first: bool) -> Leg:
    """The leg from the previous target `from_m` (0 at the start) to `to_m`.

    A depth shallower than z_f is a surface stop; leaving one (or the start) goes
    through the sinking state machine; `first` is the mission's first waypoint."""
    z_f = model.transition_depth_m
    surface = to_m < z_f
    from_surface = first or from_m < z_f
    arrival_s = settle_s = 0.0
    if surface and not from_surface:
        arrival_s = surfacing_s(model, from_m, ARRIVAL_TOLERANCE_M)
        settle_s = arrival_s
    start = z_f if from_surface else from_m
    distance = abs(to_m - start)
    alpha = model.alpha_m
    arrival_integral = settle_integral = near_arrival = near_settle = 0.0
    if not surface:
        arrival_integral = field_integral(distance / alpha, ARRIVAL_TOLERANCE_M / alpha)
        settle_integral = field_integral(distance / alpha, SETTLE_TOLERANCE_M / alpha)
        near = min(distance, alpha) / alpha
        near_arrival = field_integral(near, ARRIVAL_TOLERANCE_M / alpha)
        near_settle = field_integral(near, SETTLE_TOLERANCE_M / alpha)
    return Leg(
        model=model,
        from_m=from_m,
        to_m=to_m,
        from_surface=from_surface,
        first=first,
        surface=surface,
        surfacing_arrival_s=arrival_s,
        surfacing_settle_s=settle_s,
        field_start_m=start,
        arrival_integral=arrival_integral,
        settle_integral=settle_integral,
        near_arrival_integral=near_arrival,
        near_settle_integral=near_settle,
    )


def velocity_for(
    leg: Leg,
    duration_s: float,
    v_m_s: float,
    v_max_m_s: float,
    approach_m_s: float | None = None,
) -> float | None:
    """The smallest limit velocity in [v, v_max] at which the float settles within
    `duration_s`, rounded up to two significant digits; None when none does (or the
    stop is a surface stop, where the velocity plays no part).

    The field's time is K / v; the rest (the sinking phases, the start lag, the part
    within alpha at an approach velocity) varies slowly with v, so
    v = K / (duration - rest(v)) converges in a few steps."""
    if leg.surface or not v_max_m_s > 0.0:
        return None
    model = leg.model
    scaled = leg.settle_integral
    if approach_m_s is not None:
        scaled -= leg.near_settle_integral
    k = scaled * model.alpha_m * math.pi / 2.0  # the field's settle time x v

    def room(v: float) -> float:
        """What the stop leaves the field once the rest (sinking, lag) is taken."""
        return duration_s - (leg.times_s(v, approach_m_s)[1] - k / v)

    v = v_m_s
    if not room(v) > 0.0:  # the rest shrinks as v grows (the sinking's descent): try v_max
        v = v_max_m_s
    for _ in range(8):
        left = room(v)
        if not left > 0.0 or k <= 0.0:
            break
        v = min(max(k / left, v_m_s), v_max_m_s)
    candidate = _round_up(v, 2)
    for _ in range(20):
        if candidate > v_max_m_s:
            return None
        if leg.times_s(candidate, approach_m_s)[1] <= duration_s:
            return candidate
        candidate = _round_up(candidate * 1.02, 2)
    return None


def _round_up(x: float, digits: int) -> float:
    """`x` rounded up to `digits` significant digits."""
    if x <= 0.0 or not math.isfinite(x):
        return x
    scale = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    return float(f"{math.ceil(x / scale - 1e-9) * scale:.{digits}g}")


# --- a whole mission --------------------------------------------------------------------


@immutable
class WaypointArrival:
    """One waypoint's window and predicted times, in seconds since the mission start."""

    index: int
    depth_m: float
    from_depth_m: float
    limit_velocity_m_s: float
    approach_velocity_m_s: float | None
    surface: bool
    start_s: float
    duration_s: float
    end_s: float
    arrival_s: float
    settle_s: float
    sinking_s: float

    @property
    def reachable(self) -> bool:
        """The float gets within ARRIVAL_TOLERANCE_M before the stop ends."""
        return self.arrival_s <= self.end_s

    @property
    def settles(self) -> bool:
        """It gets within SETTLE_TOLERANCE_M before the stop ends."""
        return self.settle_s <= self.end_s

    def to_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "depth_m": self.depth_m,
            "from_depth_m": self.from_depth_m,
            "limit_velocity_m_s": self.limit_velocity_m_s,
            "approach_velocity_m_s": self.approach_velocity_m_s,
            "surface": self.surface,
            "start_s": self.start_s,
            "duration_s": self.duration_s,
            "end_s": self.end_s,
            "arrival_s": self.arrival_s,
            "settle_s": self.settle_s,
            "sinking_s": self.sinking_s,
            "reachable": self.reachable,
            "settles": self.settles,
        }


class Predictor:
    """Arrival predictions for one configuration, with the per-leg work cached: a leg's
    shape per (from, to, first), its times per limit velocity as well. A mission repeats
    a few legs many times, so 10 000 waypoints cost a few ms (docs/design.md)."""

    def __init__(self, cfg: Config) -> None:
        self.model = FloatModel.of(cfg)
        self._legs: dict[tuple[float, float, bool], Leg] = {}
        self._times: dict[tuple[Any, ...], tuple[float, float, float]] = {}

    def leg(self, from_m: float, to_m: float, *, first: bool) -> Leg:
        key = (from_m, to_m, first)
        shape = self._legs.get(key)
        if shape is None:
            shape = self._legs[key] = leg(self.model, from_m, to_m, first=first)
        return shape

    def waypoints(
        self,
        waypoints: Iterable[tuple[float, float, float] | tuple[float, float, float, float | None]],
        leaves: Mapping[int, float] | None = None,
    ) -> tuple[WaypointArrival, ...]:
        """Per waypoint (depth_m, duration_s, limit velocity[, approach velocity]), in
        order, from the surface; waypoint i begins at the sum of the durations before it.
        The leg to waypoint i + 1 starts from `leaves[i]` when given (where a temperature
        mode may have taken the float), else from waypoint i's depth."""
        times = self._times
        out = []
        previous = 0.0
        start = 0.0
        for i, (depth, duration, v, *rest) in enumerate(waypoints):
            approach = rest[0] if rest else None
            first = i == 0
            key = (previous, depth, first, v, approach)
            t = times.get(key)
            if t is None:
                t = times[key] = self.leg(previous, depth, first=first).times_s(v, approach)
            out.append(
                WaypointArrival(
                    index=i,
                    depth_m=depth,
                    from_depth_m=previous,
                    limit_velocity_m_s=v,
                    approach_velocity_m_s=approach,
                    surface=depth < self.model.transition_depth_m,
                    start_s=start,
                    duration_s=duration,
                    end_s=start + duration,
                    arrival_s=start + t[0],
                    settle_s=start + t[1],
                    sinking_s=t[2],
                )
            )
            start += duration
            previous = depth if leaves is None else leaves.get(i, depth)
        return tuple(out)

    def from_surface_s(self, depth_m: float, v_m_s: float, approach_m_s: float | None) -> float:
        """Seconds a float at rest at the surface needs to arrive at `depth_m` (a late
        start joining a stop: `seabotd.mission.plan.late_reach`)."""
        return self.leg(0.0, depth_m, first=True).times_s(v_m_s, approach_m_s)[0]

    def velocity_for(self, arrival: WaypointArrival, v_max_m_s: float) -> float | None:
        """The smallest limit velocity up to `v_max_m_s` at which `arrival`'s float
        settles before its stop ends (see `velocity_for`)."""
        shape = self.leg(arrival.from_depth_m, arrival.depth_m, first=arrival.index == 0)
        return velocity_for(
            shape,
            arrival.duration_s,
            arrival.limit_velocity_m_s,
            v_max_m_s,
            arrival.approach_velocity_m_s,
        )


def predict_arrivals(
    waypoints: Iterable[tuple[float, float, float] | tuple[float, float, float, float | None]],
    cfg: Config,
    leaves: Mapping[int, float] | None = None,
) -> tuple[WaypointArrival, ...]:
    """`Predictor(cfg).waypoints(waypoints, leaves)`."""
    return Predictor(cfg).waypoints(waypoints, leaves)
