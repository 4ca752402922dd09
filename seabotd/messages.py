"""Messages of the in-process bus: frozen, slotted dataclasses, SI units in field names.

The topic of a message is its type; ``TOPIC`` names its channel on MCAP and Zenoh as
``seabot/<float_id>/<TOPIC>``. ``time_s`` is the event loop's clock (monotonic, virtual
in simulation); the recorder turns it into UTC.
"""

from __future__ import annotations

import math
from typing import ClassVar

from seabotd.immutable import immutable


@immutable
class PressureSample:
    """One 89BSD reading (pressure in Pa absolute).

    `valid` is False for a reading that must not be trusted (no answer, stuck, out of
    range, an impossible jump, or not yet confirmed after a gap); `reason` says why.
    """

    TOPIC: ClassVar[str] = "pressure_sample"
    time_s: float
    pressure_pa: float
    temperature_c: float
    valid: bool = True
    over_range: bool = False
    reason: str = ""


@immutable
class PistonState:
    """Piston board state. volume_m3 is V_m of the paper (eq. 18): positive = more buoyant."""

    TOPIC: ClassVar[str] = "piston_state"
    time_s: float
    position_ticks: int
    volume_m3: float
    setpoint_ticks: int
    switch_out: bool
    switch_in: bool
    mode: str
    motor_on: bool


@immutable
class PistonCommand:
    """What the piston is commanded (by the arbiter, from control's request or safety's
    verdict): a set point in ticks."""

    TOPIC: ClassVar[str] = "piston_command"
    time_s: float
    setpoint_ticks: int
    volume_m3: float
    rate_m3_s: float
    mode: str


@immutable
class DepthEstimate:
    """EKF output (eq. 18): state (dz, z, V0, chi), its variances, and trust."""

    TOPIC: ClassVar[str] = "depth_estimate"
    time_s: float
    depth_m: float
    velocity_m_s: float
    v0_m3: float
    chi_m2: float
    valid: bool
    depth_var_m2: float
    velocity_var_m2_s2: float
    v0_var_m6: float
    chi_var_m4: float
    innovation_m: float
    rejected: int
    grounded: bool = False
    """The float rests on the bottom (the pilot holds the EKF to the readings there)."""
    contradicted_m: float = math.nan
    """The depth the reading said while a fresh GNSS fix said the float is up, when that
    is `DEEP_M` (0.5 m) or deeper: a sensor gone wrong, on which no estimate is built
    (NaN otherwise, null in JSON). Safety names the sensor on it."""


@immutable
class DepthSetpoint:
    """The mission's current target. waypoint is -1 before the first and while surfacing."""

    TOPIC: ClassVar[str] = "depth_setpoint"
    time_s: float
    depth_m: float
    limit_velocity_m_s: float
    waypoint: int
    phase: str


@immutable
class SafetyStatus:
    """Safety verdict (docs/safety.md): `action` is "" (nominal), "warn", "abort" or
    "emergency", raised by `rule` for `reason`; an emergency (`emergency`) is latched
    once raised, an abort for the rest of the mission. `warnings` lists the causes of
    the warnings that hold now ("; " between them).

    `surfaced` says the float is known to be at the surface by physics (the piston out
    long enough to rise from the deepest it may be), `confirmed_by` how it is known.
    """

    TOPIC: ClassVar[str] = "safety_status"
    time_s: float
    emergency: bool
    reason: str
    surfaced: bool = False
    confirmed_by: str = ""
    action: str = ""
    rule: str = ""
    warnings: str = ""
    pressure_untrusted: bool = False
    """The pressure readings jumped to where no float can have gone: from then on they
    say nothing of the depth (the estimate stops using them). Also while one reading
    after a gap disagrees with the estimate and the next valid one, which judges it, is
    awaited."""


@immutable
class DeviceHealth:
    """A device went down or came back (published on each change only)."""

    TOPIC: ClassVar[str] = "device_health"
    time_s: float
    device: str
    healthy: bool
    reason: str


@immutable
class GnssFix:
    """A GNSS position (WGS84). `fix_quality` 0 means no fix: then lat/lon are NaN."""

    TOPIC: ClassVar[str] = "gnss_fix"
    time_s: float
    utc: str
    """RFC 3339 UTC time of the fix as the receiver gave it ('' when it gave none)."""
    lat_deg: float
    lon_deg: float
    fix_quality: int
    satellites: int
    hdop: float
    speed_m_s: float
    course_deg: float

    FRESH_S: ClassVar[float] = 2.0
    """A fix with a position at most this old says the antenna is out of the water now
    (it is on top of the hull, and no fix comes through water)."""

    @property
    def positioned(self) -> bool:
        """A fix, with a position."""
        return self.fix_quality > 0 and math.isfinite(self.lat_deg)


@immutable
class InternalSample:
    """The hull's inside (BME280): a leak raises humidity and pressure."""

    TOPIC: ClassVar[str] = "internal_sample"
    time_s: float
    pressure_pa: float
    temperature_c: float
    humidity_pct: float


@immutable
class WaterTemperature:
    """Water temperature at the float (TSYS01)."""

    TOPIC: ClassVar[str] = "water_temperature"
    time_s: float
    temperature_c: float


@immutable
class BatteryState:
    """The four battery packs (power board)."""

    TOPIC: ClassVar[str] = "battery_state"
    time_s: float
    pack1_v: float
    pack2_v: float
    pack3_v: float
    pack4_v: float
    lowest_v: float
    remaining_wh: float

    @property
    def highest_v(self) -> float:
        """The best pack's voltage (the battery alarm fires when even it is low)."""
        return max(self.pack1_v, self.pack2_v, self.pack3_v, self.pack4_v)


@immutable
class ThrusterCommand:
    """Efforts for the two surface thrusters, each in [-1, 1] (0 = stop)."""

    TOPIC: ClassVar[str] = "thruster_command"
    time_s: float
    left: float
    right: float


@immutable
class Attitude:
    """The hull's attitude (ICM-20948): roll and pitch from gravity, the heading from the
    tilt-compensated magnetometer, true north (declination applied), and body rates.

    `heading_deg` is NaN when the magnetometer gave no usable field this period.
    """

    TOPIC: ClassVar[str] = "attitude"
    time_s: float
    roll_deg: float
    pitch_deg: float
    heading_deg: float
    roll_rate_deg_s: float
    pitch_rate_deg_s: float
    yaw_rate_deg_s: float


@immutable
class OperatorCommand:
    """A signed command that was accepted (docs/zenoh.md), for the tasks it concerns.

    `command` is surface, abort, clear-emergency or set (`key`, `value`); `source` the
    link it came by (zenoh); `counter` its signed counter.
    """

    TOPIC: ClassVar[str] = "operator_command"
    time_s: float
    command: str
    key: str
    value: float
    counter: int
    source: str


@immutable
class IridiumSession:
    """One Iridium SBD session (docs/iridium.md): why it opened, the MO (its bytes in
    hex) and whether it got through (`momsn` -1: not), the SBDIX attempts with all their
    codes and the last MO status (-1: none answered), the last signal (0-5, -1: none
    read), the MT messages read, how it ended."""

    TOPIC: ClassVar[str] = "iridium_session"
    time_s: float
    why: str
    mo_bytes: int
    mo_hex: str
    mo_sent: bool
    momsn: int
    attempts: int
    mo_status: int
    sbdix: str
    """Every SBDIX's six codes, `mo,momsn,mt,mtmsn,mt_length,mt_queued` separated by
    `;` (`-` for one the modem did not answer)."""
    signal: int
    mt_received: int
    duration_s: float
    end: str
    detail: str


@immutable
class NavigationResult:
    """How a surface waypoint's `goto` ended (docs/navigation.md): `end` arrived,
    timeout (a miss: the mission goes on), emergency or waypoint_end; `distance_m` left
    (NaN: never a fix); `time_to_reach_s` (NaN: not reached)."""

    TOPIC: ClassVar[str] = "navigation"
    time_s: float
    waypoint: int
    reached: bool
    end: str
    distance_m: float
    elapsed_s: float
    time_to_reach_s: float


@immutable
class SimTruth:
    """Ground truth of the simulated float (simulation only)."""

    TOPIC: ClassVar[str] = "sim/truth"
    time_s: float
    depth_m: float
    velocity_m_s: float
    piston_volume_m3: float
    motor_time_s: float


Message = (
    PressureSample
    | PistonState
    | PistonCommand
    | DepthEstimate
    | DepthSetpoint
    | SafetyStatus
    | DeviceHealth
    | GnssFix
    | InternalSample
    | WaterTemperature
    | BatteryState
    | ThrusterCommand
    | Attitude
    | OperatorCommand
    | IridiumSession
    | NavigationResult
    | SimTruth
)

ALL_MESSAGES: tuple[type, ...] = (
    PressureSample,
    PistonState,
    PistonCommand,
    DepthEstimate,
    DepthSetpoint,
    SafetyStatus,
    DeviceHealth,
    GnssFix,
    InternalSample,
    WaterTemperature,
    BatteryState,
    ThrusterCommand,
    SimTruth,
)
