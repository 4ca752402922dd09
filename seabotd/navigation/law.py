"""Surface navigation laws, pure (no I/O, no clock): drive the two thrusters to a target.

Geometry (WGS84 geodesic, geographiclib): from the float's position to the target, the
distance d (m) and the bearing psi_b (deg clockwise from true north, at the float).
The float's heading psi (deg) comes from the IMU, or from the GNSS course over ground
when the IMU has none and the float moves fast enough (`select_heading`); r is the yaw
rate (deg/s, positive = heading increasing, clockwise).

    saw(x) = ((x + 180) mod 360) - 180          in [-180, 180)
    e      = saw(psi_b - psi)                   bearing error, deg (> 0: turn to starboard)
    sat(x) = min(max(x, -1), 1)

Law "heading_pd" (the first SeaBot's): constant forward effort, angular effort from the
heading error with gyro damping:

    u_f = sat(F)
    u_t = sat(k_psi * e - k_r * r)

Law "tanh_sawtooth" (its successor's): forward effort fading near the target, angular
effort from the sawtooth of the bearing error:

    u_f = sat(F * tanh(d / d0))
    u_t = sat(K * e / 180 - k_r * r)

Mixing, the turn first: the forward effort is cut to the room the turn leaves,

    u_f' = sat_{1 - |u_t|}(u_f),   left = u_f' + u_t,   right = u_f' - u_t

so neither exceeds 1 in magnitude and a large error turns the float on the spot.

Steering by the GNSS course instead of the heading (no IMU heading), the course exists
only while the float moves: u_f >= F_c and |u_t| <= 1 - F_c, so it never stops to turn.

`Navigator` adds the decisions around the law: capture with hysteresis (arrived within
`radius_m`, away again only beyond `radius_m * hysteresis_factor`; stopped while
arrived), the time limit (a target not reached within `time_limit_s` is a miss: stop,
report "timeout" with the distance left), no fix / no heading / inhibited: stop.
"""

from __future__ import annotations

import math
from typing import Literal, get_args

from geographiclib.geodesic import Geodesic

from seabotd.immutable import immutable
from seabotd.messages import Attitude, GnssFix

LawName = Literal["heading_pd", "tanh_sawtooth"]
NavStatus = Literal["steering", "arrived", "timeout", "no_fix", "no_heading", "inhibited"]
HeadingSource = Literal["imu", "gnss", "none"]

_GEODESIC = Geodesic.WGS84
_INVERSE_MASK = Geodesic.DISTANCE | Geodesic.AZIMUTH


# ---------------------------------------------------------------- settings and target


def _check(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


def _in(value: float, low: float, high: float) -> bool:
    return math.isfinite(value) and low <= value <= high


@immutable
class NavigationSettings:
    """Tuning of surface navigation (the proposed ``[navigation]`` section).

    Raises ValueError on a value out of its bounds (each is checked, NaN and infinities
    refused), as the configuration would.
    """

    law: LawName = "tanh_sawtooth"
    period_s: float = 0.5
    """Loop time of the navigation task (2 Hz)."""
    forward_effort: float = 1.0
    """F: the forward effort of "heading_pd", the largest of "tanh_sawtooth"."""
    heading_gain_per_deg: float = 0.02
    """k_psi ("heading_pd"): turn effort per degree of error; saturates at 50 deg."""
    sawtooth_gain: float = 3.6
    """K ("tanh_sawtooth"): turn effort per unit of saw(e)/180; 3.6 saturates at 50 deg."""
    rate_gain_s_per_deg: float = 0.04
    """k_r (both laws): gyro damping, turn effort per deg/s of yaw rate."""
    approach_distance_m: float = 10.0
    """d0 ("tanh_sawtooth"): the forward effort is F tanh(d / d0)."""
    hysteresis_factor: float = 1.5
    """Arrived within radius_m; away again only beyond radius_m * hysteresis_factor."""
    station_keeping: bool = True
    """After arrival, steer back when the float drifts beyond the hysteresis radius."""
    fix_timeout_s: float = 3.0
    """A GNSS fix older than this is no position (nor course)."""
    heading_timeout_s: float = 1.0
    """An attitude older than this gives no heading (nor yaw rate)."""
    course_min_speed_m_s: float = 0.2
    """The GNSS course over ground stands in for the heading only above this speed."""
    course_forward_effort: float = 0.6
    """F_c: steering by the course, the forward effort is at least F_c and the turn at
    most 1 - F_c, so the float keeps the speed that gives it a course (turning on the
    spot would leave the course where it is)."""
    depth_timeout_s: float = 2.0
    """A depth estimate older than this does not say the float is at the surface."""

    def __post_init__(self) -> None:
        _check(self.law in get_args(LawName), f"law must be one of {get_args(LawName)}")
        _check(isinstance(self.station_keeping, bool), "station_keeping must be a bool")
        bounds = {
            "period_s": (0.05, 10.0),
            "forward_effort": (0.0, 1.0),
            "heading_gain_per_deg": (0.0, 1.0),
            "sawtooth_gain": (0.0, 180.0),
            "rate_gain_s_per_deg": (0.0, 1.0),
            "approach_distance_m": (0.1, 10_000.0),
            "hysteresis_factor": (1.0, 10.0),
            "fix_timeout_s": (0.1, 60.0),
            "heading_timeout_s": (0.05, 60.0),
            "course_min_speed_m_s": (0.0, 10.0),
            "course_forward_effort": (0.0, 1.0),
            "depth_timeout_s": (0.1, 60.0),
        }
        for name, (low, high) in bounds.items():
            value = getattr(self, name)
            _check(
                isinstance(value, int | float) and not isinstance(value, bool),
                f"{name} must be a number",
            )
            _check(_in(float(value), low, high), f"{name} must be within [{low}, {high}]")


@immutable
class NavTarget:
    """Where to go (WGS84 degrees), the capture radius, the time allowed to get there,
    and how long to keep station once there (0: done at arrival)."""

    lat_deg: float
    lon_deg: float
    radius_m: float = 5.0
    time_limit_s: float = 600.0
    hold_s: float = 0.0

    def __post_init__(self) -> None:
        _check(_in(self.lat_deg, -90.0, 90.0), "lat_deg must be within [-90, 90]")
        _check(_in(self.lon_deg, -180.0, 180.0), "lon_deg must be within [-180, 180]")
        _check(_in(self.radius_m, 0.5, 10_000.0), "radius_m must be within [0.5, 10000]")
        _check(_in(self.time_limit_s, 1.0, 86_400.0), "time_limit_s must be within [1, 86400]")
        _check(_in(self.hold_s, 0.0, 86_400.0), "hold_s must be within [0, 86400]")


# ---------------------------------------------------------------- geometry and mixing


def sawtooth(angle_deg: float) -> float:
    """The angle wrapped to [-180, 180)."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def saturate(value: float, limit: float = 1.0) -> float:
    """`value` clamped to [-limit, limit]; NaN gives 0 (stop)."""
    if math.isnan(value):
        return 0.0
    return min(max(value, -limit), limit)


def distance_bearing(
    lat_deg: float, lon_deg: float, target_lat_deg: float, target_lon_deg: float
) -> tuple[float, float]:
    """WGS84 geodesic from the float to the target: distance (m), initial bearing at the
    float (deg in [0, 360), clockwise from true north)."""
    g = _GEODESIC.Inverse(lat_deg, lon_deg, target_lat_deg, target_lon_deg, _INVERSE_MASK)
    return float(g["s12"]), float(g["azi1"]) % 360.0


def offset(
    lat_deg: float, lon_deg: float, bearing_deg: float, distance_m: float
) -> tuple[float, float]:
    """The point `distance_m` away along the geodesic leaving at `bearing_deg`."""
    g = _GEODESIC.Direct(lat_deg, lon_deg, bearing_deg, distance_m)
    return float(g["lat2"]), sawtooth(float(g["lon2"]))


def mix(forward: float, turn: float) -> tuple[float, float]:
    """(left, right) from the forward and turn efforts, the turn first: the forward
    effort is cut to the 1 - |turn| the turn leaves. More left turns to starboard."""
    turn = saturate(turn)
    forward = saturate(forward, 1.0 - abs(turn))
    return saturate(forward + turn), saturate(forward - turn)


def law_efforts(
    settings: NavigationSettings,
    distance_m: float,
    bearing_error_deg: float,
    yaw_rate_deg_s: float,
) -> tuple[float, float]:
    """(forward, turn) efforts of the selected law, each saturated to [-1, 1]."""
    e = sawtooth(bearing_error_deg)
    r = yaw_rate_deg_s if math.isfinite(yaw_rate_deg_s) else 0.0
    damping = settings.rate_gain_s_per_deg * r
    if settings.law == "heading_pd":
        forward = settings.forward_effort
        turn = settings.heading_gain_per_deg * e - damping
    else:
        forward = settings.forward_effort * math.tanh(distance_m / settings.approach_distance_m)
        turn = settings.sawtooth_gain * e / 180.0 - damping
    return saturate(forward), saturate(turn)


# ---------------------------------------------------------------- inputs from the bus


@immutable
class HeadingEstimate:
    """The heading to steer by (None: none known), the yaw rate (0 when unknown)."""

    heading_deg: float | None
    yaw_rate_deg_s: float
    source: HeadingSource


def _fresh(time_s: float, now_s: float, timeout_s: float) -> bool:
    return math.isfinite(time_s) and now_s - time_s <= timeout_s


def position_of(
    fix: GnssFix | None, now_s: float, settings: NavigationSettings
) -> tuple[float, float] | None:
    """(lat, lon) of a fresh, valid fix; None otherwise."""
    if fix is None or fix.fix_quality <= 0 or not _fresh(fix.time_s, now_s, settings.fix_timeout_s):
        return None
    if not (_in(fix.lat_deg, -90.0, 90.0) and _in(fix.lon_deg, -180.0, 180.0)):
        return None
    return fix.lat_deg, fix.lon_deg


def select_heading(
    attitude: Attitude | None,
    fix: GnssFix | None,
    now_s: float,
    settings: NavigationSettings,
) -> HeadingEstimate:
    """The IMU heading when fresh and finite; else the GNSS course over ground when the
    fix is fresh and the float moves faster than `course_min_speed_m_s`; else none.
    The yaw rate is the gyro's whenever the attitude is fresh (even without a heading)."""
    yaw_rate = 0.0
    if attitude is not None and _fresh(attitude.time_s, now_s, settings.heading_timeout_s):
        if math.isfinite(attitude.yaw_rate_deg_s):
            yaw_rate = attitude.yaw_rate_deg_s
        if math.isfinite(attitude.heading_deg):
            return HeadingEstimate(attitude.heading_deg % 360.0, yaw_rate, "imu")
    if (
        position_of(fix, now_s, settings) is not None
        and fix is not None
        and math.isfinite(fix.speed_m_s)
        and math.isfinite(fix.course_deg)
        and fix.speed_m_s > settings.course_min_speed_m_s
    ):
        return HeadingEstimate(fix.course_deg % 360.0, yaw_rate, "gnss")
    return HeadingEstimate(None, yaw_rate, "none")


# ---------------------------------------------------------------- the navigator


@immutable
class NavDecision:
    """One step's verdict: the thruster efforts and why. NaN where unknown.

    `forward` and `turn` are the efforts after mixing: (left + right) / 2, (left - right) / 2.
    """

    time_s: float
    status: NavStatus
    left: float
    right: float
    forward: float
    turn: float
    distance_m: float
    """To the target from the position of this step (the last known one without a fix)."""
    bearing_deg: float
    heading_deg: float
    bearing_error_deg: float
    elapsed_s: float


class Navigator:
    """The navigation of one target, with its state: fed (time, position, heading, yaw
    rate) every period, returns a `NavDecision`.

    Order of the verdicts: "timeout" once `time_limit_s` has passed since `start_s`
    without an arrival (latched: stopped from then on); "inhibited" when the caller
    says the thrusters may not run; "no_fix" without a position; "arrived" inside the
    capture (entered within `radius_m`, left beyond `radius_m * hysteresis_factor`;
    without station keeping it is latched); "no_heading" without a heading; else
    "steering" by the law. Every verdict but "steering" stops the thrusters.
    The time limit bounds the reaching only: after the first arrival the navigator
    keeps station (if enabled) for as long as it is stepped.
    """

    def __init__(self, target: NavTarget, settings: NavigationSettings, start_s: float) -> None:
        self.target = target
        self.settings = settings
        self.start_s = start_s
        self.inside = False
        """Within the capture (with hysteresis)."""
        self.arrived_s: float | None = None
        """When the float first arrived (None: not yet)."""
        self.timed_out = False
        self.distance_m = math.nan
        """The last known distance to the target."""

    @property
    def reached(self) -> bool:
        return self.arrived_s is not None

    def _decision(
        self,
        time_s: float,
        status: NavStatus,
        *,
        bearing_deg: float = math.nan,
        heading_deg: float = math.nan,
        bearing_error_deg: float = math.nan,
        forward: float = 0.0,
        turn: float = 0.0,
    ) -> NavDecision:
        left, right = mix(forward, turn)
        return NavDecision(
            time_s=time_s,
            status=status,
            left=left,
            right=right,
            forward=0.5 * (left + right),
            turn=0.5 * (left - right),
            distance_m=self.distance_m,
            bearing_deg=bearing_deg,
            heading_deg=heading_deg,
            bearing_error_deg=bearing_error_deg,
            elapsed_s=time_s - self.start_s,
        )

    def step(
        self,
        time_s: float,
        position: tuple[float, float] | None,
        heading_deg: float | None,
        yaw_rate_deg_s: float = 0.0,
        *,
        heading_is_course: bool = False,
        inhibited: bool = False,
    ) -> NavDecision:
        """`heading_is_course`: the heading is the GNSS course over ground (see
        `NavigationSettings.course_forward_effort`); `inhibited`: the thrusters may not
        run (not at the surface, an emergency)."""
        bearing = math.nan
        if position is not None and all(math.isfinite(v) for v in position):
            self.distance_m, bearing = distance_bearing(
                position[0], position[1], self.target.lat_deg, self.target.lon_deg
            )
        else:
            position = None
        if not self.reached and time_s - self.start_s >= self.target.time_limit_s:
            self.timed_out = True
        if self.timed_out:
            return self._decision(time_s, "timeout", bearing_deg=bearing)
        if inhibited:
            return self._decision(time_s, "inhibited", bearing_deg=bearing)
        if position is None:
            return self._decision(time_s, "no_fix")
        radius = self.target.radius_m
        if not self.inside and self.distance_m <= radius:
            self.inside = True
            if self.arrived_s is None:
                self.arrived_s = time_s
        elif (
            self.inside
            and self.settings.station_keeping
            and self.distance_m > radius * self.settings.hysteresis_factor
        ):
            self.inside = False
        if self.inside:
            return self._decision(time_s, "arrived", bearing_deg=bearing)
        if heading_deg is None or not math.isfinite(heading_deg):
            return self._decision(time_s, "no_heading", bearing_deg=bearing)
        error = sawtooth(bearing - heading_deg)
        forward, turn = law_efforts(self.settings, self.distance_m, error, yaw_rate_deg_s)
        if heading_is_course:
            forward = max(forward, self.settings.course_forward_effort)
            turn = saturate(turn, 1.0 - self.settings.course_forward_effort)
        return self._decision(
            time_s,
            "steering",
            bearing_deg=bearing,
            heading_deg=heading_deg % 360.0,
            bearing_error_deg=error,
            forward=forward,
            turn=turn,
        )
