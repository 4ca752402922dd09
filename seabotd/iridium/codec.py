"""The Iridium SBD messages as bytes (docs/iridium.md is the reference of every layout).

Pure: no I/O, no clock, no logging; the float's daemon and the shore tools share it.

* MO (float → shore, at most 340 bytes, billed per 50 bytes): `encode_telemetry` /
  `decode_telemetry`, a fixed layout of `TELEMETRY_BYTES` (44) bytes.
* MT (shore → float, at most 270 bytes): `encode_mt` / `decode_mt`, a counter and a
  truncated HMAC-SHA256 around one command: a new mission (its version-2 loops kept,
  `encode_mission`), a new start, whitelisted parameters (`PARAMETERS`), sleep until,
  surface, abort, clear the emergency. `decode_mt` raises `MtRefused` with the
  `MtRefusal` cause the float reports back in its telemetry.

The first byte of every message is its format: the family in the high nibble (1 MO
telemetry, 2 MT command), the layout version in the low one. Integers are big-endian.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from datetime import UTC, datetime, timedelta
from enum import IntEnum
from typing import Final, Literal

from seabotd.errors import MissionError, SeabotError
from seabotd.immutable import immutable
from seabotd.keys import MAX_KEY_BYTES, MIN_KEY_BYTES
from seabotd.mission.model import (
    MAX_LOOP_DEPTH,
    Loop,
    Mission,
    Step,
    Waypoint,
    WaypointStep,
    parse_mission,
)


class IridiumError(SeabotError):
    """An Iridium message cannot be encoded or decoded, or a key cannot be used."""


# -- sizes and formats ---------------------------------------------------------------------

MO_MAX_BYTES: Final = 340
"""The most an MO message (float → shore) carries."""
MO_CREDIT_BYTES: Final = 50
"""MO messages are billed per started 50 bytes: the telemetry fits in one credit."""
MT_MAX_BYTES: Final = 270
"""The most an MT message (shore → float) carries."""

TELEMETRY_FORMAT: Final = 0x11
"""Byte 0 of an MO telemetry message: family 1 (MO telemetry), layout 1."""
MT_FORMAT: Final = 0x21
"""Byte 0 of an MT command: family 2 (MT command), layout 1."""
_FAMILY_TELEMETRY, _FAMILY_MT = 0x1, 0x2

TAG_BYTES: Final = 8
"""The HMAC-SHA256 of an MT message, truncated to its first 8 bytes."""
MT_OVERHEAD_BYTES: Final = 1 + 4 + 1 + TAG_BYTES
"""Format, counter, command kind and tag: what an MT message adds around its body."""
MT_BODY_MAX_BYTES: Final = MT_MAX_BYTES - MT_OVERHEAD_BYTES
"""The largest body (a compact mission: 256 bytes) an MT message can carry."""

COUNTER_MAX: Final = 0xFFFF_FFFF
"""MT counters are uint32: from 1 (0 means "none accepted yet") to this."""

KEY_MIN_BYTES: Final = MIN_KEY_BYTES
KEY_MAX_BYTES: Final = MAX_KEY_BYTES
"""A per-float key is 16 to 64 bytes (HMAC-SHA256 hashes a longer one first anyway)."""

# -- time ------------------------------------------------------------------------------------

EPOCH: Final = datetime(2000, 1, 1, tzinfo=UTC)
"""Times are uint32 seconds since 2000-01-01T00:00:00Z (POSIX seconds: no leap seconds;
Unix time minus 946 684 800)."""
_NO_TIME: Final = 0xFFFF_FFFF
"""uint32 time sentinel: unknown time (telemetry), "now" (a start)."""
TIME_MAX: Final = EPOCH + timedelta(seconds=_NO_TIME - 1)
"""The last representable time, 2136-02-07T06:28:14Z (0xFFFFFFFF is the sentinel)."""
_SECOND = timedelta(seconds=1)


def _utc_seconds(value: datetime, what: str, *, exact: bool) -> int:
    """Seconds since EPOCH; `exact`: refuse a fraction of a second (else dropped)."""
    if value.tzinfo is None:
        raise IridiumError(f"{what} {value.isoformat()} has no time zone (give it in UTC)")
    delta = value - EPOCH
    if exact and delta % _SECOND:
        raise IridiumError(
            f"{what} {_iso(value)} is not a whole second: the Iridium messages carry whole "
            "seconds and do not round a time (drop the fraction)"
        )
    seconds = delta // _SECOND
    if not 0 <= seconds < _NO_TIME:
        raise IridiumError(
            f"{what} {_iso(value)} is outside 2000-01-01T00:00:00Z..{_iso(TIME_MAX)}, "
            "the times an Iridium message carries"
        )
    return seconds


def _from_seconds(seconds: int) -> datetime:
    return EPOCH + timedelta(seconds=seconds)


def _iso(value: datetime) -> str:
    return value.astimezone(UTC).isoformat().replace("+00:00", "Z")


# -- enumerations ----------------------------------------------------------------------------


class Phase(IntEnum):
    """What the float is doing (telemetry byte 14)."""

    IDLE = 0
    """No mission."""
    WAITING = 1
    """A mission accepted, before its start (pre-dive)."""
    DIVE = 2
    """Reaching or holding a stop below the transition depth."""
    SURFACE = 3
    """A surface stop of the mission."""
    SURFACING = 4
    """The mission is over: rising, or at the surface after its last stop."""
    EMERGENCY = 5
    """An emergency ascent (see the safety state and cause)."""
    SLEEP = 6
    """Sleeping until a time an MT command gave."""
    OTHER = 255
    """Anything else (and any code this seabotd does not know)."""

    @classmethod
    def from_name(cls, name: str) -> Phase:
        """The code of a phase name (the mission plan's `waiting`, `dive`, `surface`,
        `surfacing`, or `idle`, `emergency`, `sleep`, `pre-dive`); OTHER for any other."""
        key = name.strip().lower().replace("-", "_")
        if key == "pre_dive":
            return cls.WAITING
        member = cls.__members__.get(key.upper())
        return member if member is not None else cls.OTHER

    @classmethod
    def decode(cls, code: int) -> Phase:
        """The member of `code`; OTHER for a code this seabotd does not know."""
        try:
            return cls(code)
        except ValueError:
            return cls.OTHER


class SafetyState(IntEnum):
    """The safety supervisor's verdict (telemetry byte 17)."""

    NOMINAL = 0
    """No emergency."""
    EMERGENCY = 1
    """An emergency is latched; the float is not yet known to be at the surface."""
    EMERGENCY_SURFACED = 2
    """An emergency is latched and the float is known to be at the surface."""
    ABORTED = 3
    """Safety gave the mission up: the float surfaces (or is up) through the control law."""
    OTHER = 255

    @classmethod
    def decode(cls, code: int) -> SafetyState:
        """The member of `code`; OTHER for a code this seabotd does not know."""
        try:
            return cls(code)
        except ValueError:
            return cls.OTHER


class EmergencyCause(IntEnum):
    """Why the float ascends: the rules of docs/safety.md (telemetry byte 18)."""

    NONE = 0
    DEPTH_LIMIT = 1
    """Deeper than the mission's deepest stop plus the margin."""
    SINKING = 2
    """Still deep with the piston fully out: too heavy to surface."""
    OVER_RANGE = 3
    """Pressure beyond the sensor's full scale."""
    LEAK_HUMIDITY = 4
    LEAK_PRESSURE = 5
    BATTERY = 6
    """Every pack below the minimum voltage."""
    PISTON_JAM = 7
    PISTON_OUTAGE = 8
    """The piston board unusable (no answer, implausible, frozen)."""
    NO_ESTIMATE = 9
    """Under water without a trustworthy depth estimate."""
    SURFACE_WAIT = 10
    """At the surface without a trustworthy pressure: the dive abandoned."""
    LEAK_GAS_LAW = 11
    """Leak: the hull pressure above what its temperature explains."""
    PISTON_SWITCHES = 12
    """The piston's end switches disagree with each other or with its count."""
    CONTROL_STALLED = 13
    MISSION_OVERRUN = 14
    """Not at the surface long after the mission's planned end."""
    OPERATOR = 15
    """An operator's signed abort."""
    ENERGY = 16
    """Abort: less energy left than the rest of the mission needs."""
    SEAFLOOR = 17
    """Abort: resting on the bottom where the waypoint does not allow landing."""
    POWER_SILENT = 18
    """Abort: the power board silent (the batteries unknown)."""
    PRESSURE_JUMP = 19
    """The depth readings jumped under water (the estimator had to re-lock onto them)."""
    ESTIMATOR_DIVERGED = 20
    """The EKF's V0 or chi out of its plausible range: the control law not trusted."""
    DEVICES = 21
    """A device the float cannot dive without is missing or wrong (the preflight): it
    stays at the surface and calls home."""
    PRESSURE_CONTRADICTED = 22
    """The pressure readings say deep while GNSS fixes say the float is at the surface."""
    OTHER = 255

    @classmethod
    def from_status(cls, rule: str, reason: str) -> EmergencyCause:
        """The code of safety's `rule` (`SafetyStatus.rule`), else of its `reason`."""
        if rule in _RULE_CAUSES:
            return _RULE_CAUSES[rule]
        return cls.from_reason(reason)

    @classmethod
    def from_reason(cls, reason: str) -> EmergencyCause:
        """The code of a reason as `seabotd.safety.rules.evaluate` words it ('' is NONE);
        OTHER for a reason it does not know."""
        if not reason:
            return cls.NONE
        for prefix, cause in _REASON_PREFIXES:
            if reason.startswith(prefix):
                return cause
        return cls.OTHER

    @classmethod
    def decode(cls, code: int) -> EmergencyCause:
        """The member of `code`; OTHER for a code this seabotd does not know."""
        try:
            return cls(code)
        except ValueError:
            return cls.OTHER


_REASON_PREFIXES: Final = (
    ("depth ", EmergencyCause.DEPTH_LIMIT),
    ("the float stays deep", EmergencyCause.SINKING),
    ("pressure beyond the sensor's full scale", EmergencyCause.OVER_RANGE),
    ("leak: humidity", EmergencyCause.LEAK_HUMIDITY),
    ("leak: ", EmergencyCause.LEAK_PRESSURE),
    ("battery: ", EmergencyCause.BATTERY),
    ("piston jam", EmergencyCause.PISTON_JAM),
    ("piston unusable", EmergencyCause.PISTON_OUTAGE),
    ("no trustworthy depth estimate", EmergencyCause.NO_ESTIMATE),
    ("no trustworthy pressure at the surface", EmergencyCause.SURFACE_WAIT),
)
_RULE_CAUSES: Final = {
    "depth_limit": EmergencyCause.DEPTH_LIMIT,
    "sinking": EmergencyCause.SINKING,
    "over_range": EmergencyCause.OVER_RANGE,
    "leak_humidity": EmergencyCause.LEAK_HUMIDITY,
    "leak_pressure": EmergencyCause.LEAK_PRESSURE,
    "leak_gas_law": EmergencyCause.LEAK_GAS_LAW,
    "battery_low": EmergencyCause.BATTERY,
    "piston_jam": EmergencyCause.PISTON_JAM,
    "piston_switches": EmergencyCause.PISTON_SWITCHES,
    "piston_outage": EmergencyCause.PISTON_OUTAGE,
    "control_stalled": EmergencyCause.CONTROL_STALLED,
    "estimate_outage": EmergencyCause.NO_ESTIMATE,
    "mission_overrun": EmergencyCause.MISSION_OVERRUN,
    "surface_wait": EmergencyCause.SURFACE_WAIT,
    "operator": EmergencyCause.OPERATOR,
    "energy": EmergencyCause.ENERGY,
    "seafloor": EmergencyCause.SEAFLOOR,
    "power_silent": EmergencyCause.POWER_SILENT,
    "pressure_jump": EmergencyCause.PRESSURE_JUMP,
    "pressure_contradicted": EmergencyCause.PRESSURE_CONTRADICTED,
    "estimator_diverged": EmergencyCause.ESTIMATOR_DIVERGED,
    "preflight": EmergencyCause.DEVICES,
}


class MtRefusal(IntEnum):
    """Why an MT message was refused (`MtRefused.cause`, telemetry byte 43)."""

    NONE = 0
    BAD_SIGNATURE = 1
    """The tag does not match: another key, or the message was altered."""
    REPLAYED = 2
    """Authentic, but its counter is not above the last one accepted."""
    MALFORMED = 3
    """Truncated, trailing bytes, or a field that breaks the layout."""
    UNKNOWN_VERSION = 4
    """Byte 0 is not an MT layout this seabotd reads."""
    MISSION_REFUSED = 5
    """The mission is invalid, or the float's checks refused it."""
    TOO_LARGE = 6
    """More than 270 bytes."""
    UNKNOWN_COMMAND = 7
    UNKNOWN_PARAMETER = 8
    OUT_OF_BOUNDS = 9
    """A parameter value outside its bounds (or not an integer where one is needed)."""
    NO_KEY = 10
    """The float has no MT key (`[iridium] key_file`): it can authenticate nothing."""
    UNSUPPORTED = 11
    """Authentic and well formed, but this float cannot do it (yet)."""
    OTHER = 255

    @classmethod
    def decode(cls, code: int) -> MtRefusal:
        """The member of `code`; OTHER for a code this seabotd does not know."""
        try:
            return cls(code)
        except ValueError:
            return cls.OTHER


class MtRefused(IridiumError):
    """`decode_mt` refused a message: `cause` says why, `counter` is the message's counter
    when the message is authentic (a refused message does not consume it), else None."""

    def __init__(self, cause: MtRefusal, detail: str, counter: int | None = None) -> None:
        super().__init__(f"MT refused ({cause.name.lower().replace('_', ' ')}): {detail}")
        self.cause = cause
        self.detail = detail
        self.counter = counter


# -- MO telemetry ----------------------------------------------------------------------------

_TELEMETRY: Final = struct.Struct(">BIiiBBHBB4HHhHHHHIB")
TELEMETRY_BYTES: Final = _TELEMETRY.size
"""44: one 50-byte credit."""

_U16_UNKNOWN: Final = 0xFFFF
_I16_UNKNOWN: Final = -0x8000
_I32_NO_FIX: Final = -0x8000_0000
_NO_WAYPOINT: Final = 0xFFFF
_DEG_PER_UNIT: Final = 10**7
"""Latitude and longitude in int32 of 1e-7 degree (about 1 cm)."""


@immutable
class _Measure:
    """A measurement as an integer n: value = n * num / den, n in [low, high], `unknown`
    for NaN (a sensor that is down). Out of range values saturate at low or high."""

    num: int
    den: int
    low: int
    high: int
    unknown: int

    def encode(self, value: float) -> int:
        if math.isnan(value):
            return self.unknown
        scaled = value * self.den / self.num
        if scaled >= self.high:
            return self.high
        if scaled <= self.low:
            return self.low
        return min(max(round(scaled), self.low), self.high)

    def decode(self, n: int) -> float:
        return math.nan if n == self.unknown else n * self.num / self.den


_VOLTS = _Measure(1, 1000, 0, 0xFFFE, _U16_UNKNOWN)  # uint16 mV, 0..65.534 V
_HULL_PA = _Measure(10, 1, 0, 0xFFFE, _U16_UNKNOWN)  # uint16 of 10 Pa, 0..655 340 Pa
_CELSIUS = _Measure(1, 100, -0x7FFF, 0x7FFF, _I16_UNKNOWN)  # int16 of 0.01 °C, ±327.67
_HUMIDITY = _Measure(1, 100, 0, 10_000, _U16_UNKNOWN)  # uint16 of 0.01 %, 0..100 %
_DEPTH = _Measure(1, 100, 0, 0xFFFE, _U16_UNKNOWN)  # uint16 cm, 0..655.34 m


@immutable
class Telemetry:
    """One MO telemetry message. NaN is "unknown" (a sensor down, no fix); the defaults
    make the message that knows nothing.

    Measurements saturate at the ends of their range (docs/iridium.md); the time, the
    position and the counts are refused when out of range (`encode_telemetry`)."""

    time: datetime | None = None
    """UTC of the message, to the second (a fraction is dropped); None: the float's clock
    is not set."""
    lat_deg: float = math.nan
    """WGS84, at 1e-7 degree; NaN with `lon_deg`: no fix."""
    lon_deg: float = math.nan
    fix_quality: int = 0
    """The NMEA GGA fix quality of the position (0 no fix, 1 GPS, 2 DGPS...), 0..255."""
    phase: Phase = Phase.IDLE
    waypoint: int = -1
    """The mission's expanded waypoint index, -1 for none; 0..65534."""
    safety: SafetyState = SafetyState.NOMINAL
    emergency_cause: EmergencyCause = EmergencyCause.NONE
    pack_v: tuple[float, float, float, float] = (math.nan, math.nan, math.nan, math.nan)
    """The four battery packs, at 1 mV, 0..65.534 V."""
    internal_pressure_pa: float = math.nan
    """In the hull, at 10 Pa, 0..655 340 Pa."""
    internal_temperature_c: float = math.nan
    """In the hull, at 0.01 °C, -327.67..327.67 °C."""
    humidity_pct: float = math.nan
    """In the hull, at 0.01 %, 0..100 %."""
    depth_m: float = math.nan
    """The last depth, at 1 cm, 0..655.34 m (a depth above the surface reads 0)."""
    max_depth_m: float = math.nan
    """The deepest since the last MO message, at 1 cm, 0..655.34 m."""
    stops_done: int = 0
    """Mission stops reached so far, 0..65535."""
    last_mt_counter: int = 0
    """The counter of the last MT message accepted (0: none yet)."""
    last_mt_refusal: MtRefusal = MtRefusal.NONE
    """Why the last MT message refused was refused (NONE: none refused since the last
    MO message)."""


def _int_in(value: int, low: int, high: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise IridiumError(f"{what} = {value!r} is not an integer in {low}..{high}")
    return value


def _code(kind: type[IntEnum], value: int, what: str) -> int:
    """The code of an enumeration member (or of an int that is one)."""
    try:
        return int(kind(value))
    except ValueError:
        raise IridiumError(f"{what} = {value!r} is not a {kind.__name__} code") from None


def _position(lat: float, lon: float) -> tuple[int, int]:
    if math.isnan(lat) and math.isnan(lon):
        return _I32_NO_FIX, _I32_NO_FIX
    if math.isnan(lat) or math.isnan(lon):
        raise IridiumError(
            f"position ({lat}, {lon}): lat_deg and lon_deg are both NaN (no fix) or both numbers"
        )
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise IridiumError(f"position ({lat}, {lon}) is not a WGS84 latitude and longitude")
    return round(lat * _DEG_PER_UNIT), round(lon * _DEG_PER_UNIT)


def encode_telemetry(t: Telemetry) -> bytes:
    """The 44 bytes of `t`. Raises IridiumError for a time outside 2000..2136 or without a
    time zone, a latitude or longitude out of range (or only one of them NaN), a count or
    code out of range; measurements saturate, NaN encodes as "unknown"."""
    time = _NO_TIME if t.time is None else _utc_seconds(t.time, "time", exact=False)
    lat, lon = _position(t.lat_deg, t.lon_deg)
    waypoint = _int_in(t.waypoint, -1, _NO_WAYPOINT - 1, "waypoint")
    if len(t.pack_v) != 4:
        raise IridiumError(f"pack_v has {len(t.pack_v)} voltages, not 4")
    return _TELEMETRY.pack(
        TELEMETRY_FORMAT,
        time,
        lat,
        lon,
        _int_in(t.fix_quality, 0, 0xFF, "fix_quality"),
        _code(Phase, t.phase, "phase"),
        _NO_WAYPOINT if waypoint == -1 else waypoint,
        _code(SafetyState, t.safety, "safety"),
        _code(EmergencyCause, t.emergency_cause, "emergency_cause"),
        *(_VOLTS.encode(v) for v in t.pack_v),
        _HULL_PA.encode(t.internal_pressure_pa),
        _CELSIUS.encode(t.internal_temperature_c),
        _HUMIDITY.encode(t.humidity_pct),
        _DEPTH.encode(t.depth_m),
        _DEPTH.encode(t.max_depth_m),
        _int_in(t.stops_done, 0, 0xFFFF, "stops_done"),
        _int_in(t.last_mt_counter, 0, COUNTER_MAX, "last_mt_counter"),
        _code(MtRefusal, t.last_mt_refusal, "last_mt_refusal"),
    )


def _check_format(data: bytes, family: int, what: str) -> None:
    if not data:
        raise IridiumError(f"{what}: an empty message")
    fmt = data[0]
    if fmt >> 4 != family:
        known = {_FAMILY_TELEMETRY: "MO telemetry", _FAMILY_MT: "an MT command"}
        kind = known.get(fmt >> 4)
        raise IridiumError(
            f"{what}: format byte 0x{fmt:02x} is "
            + (f"{kind}, not {what}" if kind else "not a SeaBot Iridium message")
        )


def decode_telemetry(data: bytes) -> Telemetry:
    """The telemetry in `data`; IridiumError for anything but a whole 44-byte message of
    layout 1. An enumeration code this seabotd does not know decodes as OTHER."""
    what = "MO telemetry"
    _check_format(data, _FAMILY_TELEMETRY, what)
    if data[0] != TELEMETRY_FORMAT:
        raise IridiumError(
            f"{what}: layout {data[0] & 0xF} is unknown to this seabotd (it reads layout "
            f"{TELEMETRY_FORMAT & 0xF}, format byte 0x{TELEMETRY_FORMAT:02x})"
        )
    if len(data) != TELEMETRY_BYTES:
        how = "truncated" if len(data) < TELEMETRY_BYTES else "trailing bytes"
        raise IridiumError(f"{what}: {len(data)} bytes, layout 1 has {TELEMETRY_BYTES} ({how})")
    (_, time, lat, lon, fix, phase, waypoint, safety, cause, *rest) = _TELEMETRY.unpack(data)
    p1, p2, p3, p4, hull_pa, temp, humidity, depth, max_depth, stops, counter, refusal = rest
    no_fix = lat == _I32_NO_FIX or lon == _I32_NO_FIX
    return Telemetry(
        time=None if time == _NO_TIME else _from_seconds(time),
        lat_deg=math.nan if no_fix else lat / _DEG_PER_UNIT,
        lon_deg=math.nan if no_fix else lon / _DEG_PER_UNIT,
        fix_quality=fix,
        phase=Phase.decode(phase),
        waypoint=-1 if waypoint == _NO_WAYPOINT else waypoint,
        safety=SafetyState.decode(safety),
        emergency_cause=EmergencyCause.decode(cause),
        pack_v=(_VOLTS.decode(p1), _VOLTS.decode(p2), _VOLTS.decode(p3), _VOLTS.decode(p4)),
        internal_pressure_pa=_HULL_PA.decode(hull_pa),
        internal_temperature_c=_CELSIUS.decode(temp),
        humidity_pct=_HUMIDITY.decode(humidity),
        depth_m=_DEPTH.decode(depth),
        max_depth_m=_DEPTH.decode(max_depth),
        stops_done=stops,
        last_mt_counter=counter,
        last_mt_refusal=MtRefusal.decode(refusal),
    )


# -- varints ---------------------------------------------------------------------------------

_VARINT_MAX: Final = 0xFFFF_FFFF
"""Varints carry at most uint32 (5 bytes)."""


def _put_varint(out: bytearray, n: int) -> None:
    """Unsigned LEB128: 7 bits a byte, least significant first, the high bit set on every
    byte but the last."""
    assert 0 <= n <= _VARINT_MAX
    while n >= 0x80:
        out.append(0x80 | (n & 0x7F))
        n >>= 7
    out.append(n)


def _zigzag(n: int) -> int:
    return 2 * n if n >= 0 else -2 * n - 1


def _unzigzag(z: int) -> int:
    return z >> 1 if z % 2 == 0 else -((z + 1) >> 1)


class _Reader:
    """Reads `data` front to back; every problem is an IridiumError naming `what`."""

    __slots__ = ("_data", "_pos", "_what")

    def __init__(self, data: bytes, what: str) -> None:
        self._data = data
        self._pos = 0
        self._what = what

    def _bad(self, problem: str) -> IridiumError:
        return IridiumError(f"{self._what}: {problem} (at byte {self._pos})")

    def take(self, n: int) -> bytes:
        if self._pos + n > len(self._data):
            raise self._bad("truncated")
        chunk = self._data[self._pos : self._pos + n]
        self._pos += n
        return chunk

    def u8(self) -> int:
        return self.take(1)[0]

    def u32(self) -> int:
        value: int = struct.unpack(">I", self.take(4))[0]
        return value

    def f64(self) -> float:
        value: float = struct.unpack(">d", self.take(8))[0]
        return value

    def varint(self) -> int:
        n = 0
        for i in range(5):
            byte = self.u8()
            n |= (byte & 0x7F) << (7 * i)
            if not byte & 0x80:
                if byte == 0 and i > 0:
                    raise self._bad("a varint with a needless zero byte")
                if n > _VARINT_MAX:
                    raise self._bad("a varint beyond uint32")
                return n
        raise self._bad("a varint longer than 5 bytes")

    def end(self) -> None:
        if self._pos != len(self._data):
            raise self._bad(f"{len(self._data) - self._pos} trailing bytes")


# -- the compact mission -----------------------------------------------------------------------

_CM: Final = 100
"""Depths and depth increments in centimetres."""
_MM_S: Final = 1000
"""Velocities in mm/s."""

_WP_LIMIT, _WP_APPROACH, _WP_SEAFLOOR, _WP_SINCE_START = 0x01, 0x02, 0x04, 0x08
_LOOP, _LOOP_INCREMENT = 0x80, 0x01


def _fixed(value: float, per_unit: int, where: str, unit: str, *, signed: bool = False) -> int:
    """`value` as an exact integer count of 1/`per_unit` of its unit; refuses a value the
    encoding would round, rather than change the mission."""
    if not (math.isfinite(value) and abs(value) * per_unit <= _VARINT_MAX):
        raise IridiumError(f"{where} = {value!r} is beyond what the Iridium encoding carries")
    n = round(value * per_unit)
    if n / per_unit != value:
        step = f"{1 / per_unit:g} {unit}"
        raise IridiumError(
            f"{where} = {value!r} is not a whole number of {step}: the Iridium mission "
            f"encoding carries it at {step} and does not round a mission (write it at that "
            "resolution in the mission file)"
        )
    magnitude = _zigzag(n) if signed else n
    if not 0 <= magnitude <= _VARINT_MAX:  # a negative unsigned value, or a zigzag overflow
        raise IridiumError(f"{where} = {value!r} is beyond what the Iridium encoding carries")
    return magnitude


def _put_start(out: bytearray, start: datetime | Literal["now"], where: str) -> None:
    seconds = _NO_TIME if start == "now" else _utc_seconds(start, where, exact=True)
    out += struct.pack(">I", seconds)


def _read_start(r: _Reader) -> str:
    seconds = r.u32()
    return "now" if seconds == _NO_TIME else _iso(_from_seconds(seconds))


def _put_waypoint(out: bytearray, w: Waypoint | WaypointStep, where: str) -> None:
    if w.goto is not None:
        raise IridiumError(
            f"{where}.goto: a GNSS target cannot be sent over Iridium yet (layout 1 has no "
            "field for it): upload that mission over Zenoh"
        )
    if w.wait is not None:
        raise IridiumError(
            f"{where}.wait: a surface wait is not in the compact MT format (layout 1 has no "
            "field for it): upload that mission over Zenoh"
        )
    for key in ("isotherm", "yoyo"):
        if getattr(w, key) is not None:
            raise IridiumError(
                f"{where}.{key}: temperature modes are not in the compact MT format (layout 1 "
                "has no field for them): upload that mission over Zenoh"
            )
    flags = 0
    if w.limit_velocity_m_s is not None:
        flags |= _WP_LIMIT
    if w.approach_velocity_m_s is not None:
        flags |= _WP_APPROACH
    if w.seafloor:
        flags |= _WP_SEAFLOOR
    if w.duration_s is None:
        assert isinstance(w, WaypointStep) and w.since_start_s is not None
        flags |= _WP_SINCE_START
        end, end_key = w.since_start_s, "since_start_s"
    else:
        end, end_key = w.duration_s, "duration_s"
    out.append(flags)
    _put_varint(out, _fixed(w.depth_m, _CM, f"{where}.depth_m", "m"))
    _put_varint(out, _fixed(end, 1, f"{where}.{end_key}", "s"))
    for key, v in (
        ("limit_velocity_m_s", w.limit_velocity_m_s),
        ("approach_velocity_m_s", w.approach_velocity_m_s),
    ):
        if v is not None:
            _put_varint(out, _fixed(v, _MM_S, f"{where}.{key}", "m/s"))


def _read_waypoint(r: _Reader, flags: int, version: int) -> dict[str, object]:
    allowed = _WP_LIMIT | _WP_APPROACH | _WP_SEAFLOOR | (_WP_SINCE_START if version == 2 else 0)
    if flags & ~allowed:
        raise r._bad(f"waypoint flags 0x{flags:02x} have unknown bits")
    data: dict[str, object] = {"depth_m": r.varint() / _CM}
    data["since_start_s" if flags & _WP_SINCE_START else "duration_s"] = float(r.varint())
    if flags & _WP_LIMIT:
        data["limit_velocity_m_s"] = r.varint() / _MM_S
    if flags & _WP_APPROACH:
        data["approach_velocity_m_s"] = r.varint() / _MM_S
    if flags & _WP_SEAFLOOR:
        data["seafloor"] = True
    return data


def _put_steps(out: bytearray, steps: tuple[Step, ...], where: str) -> None:
    _put_varint(out, len(steps))
    for i, s in enumerate(steps):
        here = f"{where}.{i}"
        if isinstance(s, Loop):
            increment = s.depth_increment_m
            out.append(_LOOP | (_LOOP_INCREMENT if increment != 0.0 else 0))
            _put_varint(out, s.repeat)
            if increment != 0.0:
                inc = _fixed(increment, _CM, f"{here}.depth_increment_m", "m", signed=True)
                _put_varint(out, inc)
            _put_steps(out, s.step, f"{here}.step")
        else:
            _put_waypoint(out, s, here)


def _read_steps(r: _Reader, depth: int) -> list[dict[str, object]]:
    steps: list[dict[str, object]] = []
    for _ in range(r.varint()):  # a false count runs into the end of the data
        header = r.u8()
        if not header & _LOOP:
            steps.append(_read_waypoint(r, header, 2))
            continue
        if header & ~(_LOOP | _LOOP_INCREMENT):
            raise r._bad(f"loop header 0x{header:02x} has unknown bits")
        if depth + 1 > MAX_LOOP_DEPTH:
            raise r._bad(f"loops nested more than {MAX_LOOP_DEPTH} deep")
        loop: dict[str, object] = {"repeat": r.varint()}
        if header & _LOOP_INCREMENT:
            increment = _unzigzag(r.varint())
            if increment == 0:
                raise r._bad("a loop flagged with a depth increment of 0")
            loop["depth_increment_m"] = increment / _CM
        loop["step"] = _read_steps(r, depth + 1)
        steps.append(loop)
    return steps


def encode_mission(mission: Mission) -> bytes:
    """The compact encoding of `mission` (docs/iridium.md): a version-2 mission as its
    program (loops kept, not expanded), a version-1 one as its waypoints. Raises
    IridiumError naming the key when a value is not exact at the encoding's resolution
    (depths and increments 1 cm, durations and since_start_s 1 s, velocities 1 mm/s, the
    start 1 s)."""
    out = bytearray([mission.version])
    _put_start(out, mission.start, "start")
    if mission.step is None:
        _put_varint(out, len(mission.waypoint))
        for i, w in enumerate(mission.waypoint):
            _put_waypoint(out, w, f"waypoint.{i}")
    else:
        _put_steps(out, mission.step, "step")
    return bytes(out)


def decode_mission(data: bytes, source: str = "MT mission") -> Mission:
    """The mission `encode_mission` encoded, validated by `parse_mission`: IridiumError
    when the bytes break the layout, MissionError when they make an invalid mission."""
    r = _Reader(data, source)
    version = r.u8()
    if version not in (1, 2):
        raise r._bad(f"mission version {version} (1 or 2 expected)")
    mission: dict[str, object] = {"version": version, "start": _read_start(r)}
    if version == 1:
        waypoints = []
        for _ in range(r.varint()):
            waypoints.append(_read_waypoint(r, r.u8(), 1))
        mission["waypoint"] = waypoints
    else:
        mission["step"] = _read_steps(r, 0)
    r.end()
    return parse_mission(mission, source)


# -- parameters ------------------------------------------------------------------------------


@immutable
class Parameter:
    """A parameter an MT command may set: its id on the wire (never reused), its name
    (`section.key` of the configuration), its bounds (inclusive), its unit."""

    id: int
    name: str
    low: float
    high: float
    unit: str
    integer: bool = False
    """Only whole numbers are accepted."""

    def problem(self, value: float) -> str | None:
        """Why `value` is refused, or None."""
        if not math.isfinite(value) or not self.low <= value <= self.high:
            return f"{self.name} = {value!r} is outside {self.low:g}..{self.high:g} {self.unit}"
        if self.integer and not value.is_integer():
            return f"{self.name} = {value!r} is not a whole number of {self.unit}"
        return None


PARAMETERS: Final = (
    Parameter(1, "safety.max_humidity_pct", 10.0, 100.0, "%"),
    Parameter(2, "safety.max_internal_pressure_pa", 10_000.0, 200_000.0, "Pa"),
    Parameter(3, "safety.min_pack_v", 0.0, 60.0, "V"),
    Parameter(4, "safety.depth_margin_m", 0.1, 50.0, "m"),
    Parameter(5, "safety.max_estimate_outage_s", 5.0, 600.0, "s"),
    Parameter(6, "control.limit_velocity_m_s", 0.005, 0.3, "m/s"),
    Parameter(7, "mission.max_surface_wait_s", 10.0, 86_400.0, "s"),
    Parameter(8, "iridium.idle_period_s", 60.0, 86_400.0, "s", integer=True),
)
"""The whitelist: nothing else can be set from the shore."""
PARAMETER_BY_NAME: Final = {p.name: p for p in PARAMETERS}
PARAMETER_BY_ID: Final = {p.id: p for p in PARAMETERS}


# -- MT commands -----------------------------------------------------------------------------


class CommandKind(IntEnum):
    """Byte 5 of an MT message: which command its body is."""

    NEW_MISSION = 1
    NEW_START = 2
    SET_PARAMETERS = 3
    SLEEP_UNTIL = 4
    SURFACE = 5
    ABORT = 6
    CLEAR_EMERGENCY = 7


@immutable
class NewMission:
    """Replace the mission (the float checks it as it checks any mission)."""

    mission: Mission


@immutable
class NewStart:
    """Keep the mission, start it again at `start` (a UTC time, or "now")."""

    start: datetime | Literal["now"]


@immutable
class SetParameters:
    """Set whitelisted parameters (`PARAMETERS`): (name, value) pairs, each name once."""

    values: tuple[tuple[str, float], ...]


@immutable
class SleepUntil:
    """Sleep at the surface until `until` (UTC)."""

    until: datetime


@immutable
class Surface:
    """Surface now and hold there; the mission is kept (a NewStart resumes it)."""


@immutable
class Abort:
    """End the mission: surface and drop it."""


@immutable
class ClearEmergency:
    """Clear a latched emergency (the float is at the surface), so a mission may run."""


Command = NewMission | NewStart | SetParameters | SleepUntil | Surface | Abort | ClearEmergency


@immutable
class MtCommand:
    """An MT message accepted by `decode_mt`: its counter (for the float to keep as its
    new last counter) and its command."""

    counter: int
    command: Command


def _check_key(key: bytes) -> None:
    if not isinstance(key, bytes | bytearray) or not (KEY_MIN_BYTES <= len(key) <= KEY_MAX_BYTES):
        size = len(key) if isinstance(key, bytes | bytearray) else "no"
        raise IridiumError(
            f"an Iridium key is {KEY_MIN_BYTES} to {KEY_MAX_BYTES} bytes, not {size}"
        )


def _tag(key: bytes, signed: bytes) -> bytes:
    return hmac.new(key, signed, hashlib.sha256).digest()[:TAG_BYTES]


def _body(command: Command) -> tuple[CommandKind, bytes]:
    if isinstance(command, NewMission):
        return CommandKind.NEW_MISSION, encode_mission(command.mission)
    if isinstance(command, NewStart):
        out = bytearray()
        _put_start(out, command.start, "start")
        return CommandKind.NEW_START, bytes(out)
    if isinstance(command, SleepUntil):
        seconds = _utc_seconds(command.until, "sleep until", exact=True)
        return CommandKind.SLEEP_UNTIL, struct.pack(">I", seconds)
    if isinstance(command, SetParameters):
        return CommandKind.SET_PARAMETERS, _parameters_body(command)
    if isinstance(command, Surface):
        return CommandKind.SURFACE, b""
    if isinstance(command, Abort):
        return CommandKind.ABORT, b""
    if isinstance(command, ClearEmergency):
        return CommandKind.CLEAR_EMERGENCY, b""
    raise IridiumError(f"not an MT command: {command!r}")


def _parameters_body(command: SetParameters) -> bytes:
    if not command.values:
        raise IridiumError("set: no parameter given")
    names = [name for name, _ in command.values]
    if len(set(names)) != len(names):
        raise IridiumError("set: a parameter is given twice")
    out = bytearray([len(command.values)])
    for name, value in command.values:
        parameter = PARAMETER_BY_NAME.get(name)
        if parameter is None:
            raise IridiumError(
                f"set: {name} is not a parameter the shore may set (they are: "
                f"{', '.join(PARAMETER_BY_NAME)})"
            )
        problem = parameter.problem(value)
        if problem is not None:
            raise IridiumError(f"set: {problem}")
        out.append(parameter.id)
        out += struct.pack(">d", value)
    return bytes(out)


def encode_mt(command: Command, key: bytes, counter: int) -> bytes:
    """The MT message of `command`, numbered `counter` (1..2**32-1, above every counter
    the float accepted before) and signed with the float's `key`. Raises IridiumError for
    a bad key or counter, a command that does not encode (see `encode_mission`), or a
    message larger than 270 bytes."""
    _check_key(key)
    if isinstance(counter, bool) or not isinstance(counter, int) or not 1 <= counter <= COUNTER_MAX:
        raise IridiumError(f"counter {counter!r} is not an integer in 1..{COUNTER_MAX}")
    kind, body = _body(command)
    signed = struct.pack(">BIB", MT_FORMAT, counter, kind) + body
    message = signed + _tag(key, signed)
    if len(message) > MT_MAX_BYTES:
        hint = (
            " (write its repeated stops as version-2 loops)"
            if isinstance(command, NewMission)
            else ""
        )
        raise IridiumError(
            f"the MT message would be {len(message)} bytes, more than the {MT_MAX_BYTES} an "
            f"Iridium MT message carries: its {kind.name.lower().replace('_', ' ')} body is "
            f"{len(body)} bytes, at most {MT_BODY_MAX_BYTES} fit{hint}"
        )
    return message


def decode_mt(data: bytes, key: bytes, last_counter: int) -> MtCommand:
    """The command in the MT message `data`, checked in this order: its size, its format
    byte, its tag (HMAC-SHA256 with `key`, compared in constant time), its counter
    (strictly above `last_counter`), then its body. Raises MtRefused with the cause.
    A bad `key` or `last_counter` (the float's own configuration) is an IridiumError."""
    _check_key(key)
    _int_in(last_counter, 0, COUNTER_MAX, "last_counter")
    if len(data) > MT_MAX_BYTES:
        raise MtRefused(MtRefusal.TOO_LARGE, f"{len(data)} bytes, more than {MT_MAX_BYTES}")
    if data and data[0] != MT_FORMAT:
        raise MtRefused(
            MtRefusal.UNKNOWN_VERSION,
            f"format byte 0x{data[0]:02x} (this seabotd reads MT format 0x{MT_FORMAT:02x})",
        )
    if len(data) < MT_OVERHEAD_BYTES:
        raise MtRefused(
            MtRefusal.MALFORMED,
            f"{len(data)} bytes, shorter than the {MT_OVERHEAD_BYTES} of the smallest MT "
            "message (truncated)",
        )
    signed, tag = bytes(data[:-TAG_BYTES]), bytes(data[-TAG_BYTES:])
    if not hmac.compare_digest(_tag(key, signed), tag):
        raise MtRefused(
            MtRefusal.BAD_SIGNATURE,
            "the tag does not match this float's key (another key, or the message was "
            "altered or truncated)",
        )
    _, counter, kind = struct.unpack(">BIB", signed[:6])
    if counter <= last_counter:
        raise MtRefused(
            MtRefusal.REPLAYED,
            f"counter {counter} is not above {last_counter}, the last one accepted",
            counter,
        )
    return MtCommand(counter, _decode_body(kind, signed[6:], counter))


def _decode_body(kind: int, body: bytes, counter: int) -> Command:
    try:
        command_kind = CommandKind(kind)
    except ValueError:
        raise MtRefused(MtRefusal.UNKNOWN_COMMAND, f"command kind {kind}", counter) from None
    what = f"MT {command_kind.name.lower().replace('_', ' ')}"
    if command_kind is CommandKind.NEW_MISSION:
        try:
            return NewMission(decode_mission(body, what))
        except MissionError as exc:
            raise MtRefused(MtRefusal.MISSION_REFUSED, str(exc), counter) from None
        except IridiumError as exc:
            raise MtRefused(MtRefusal.MALFORMED, str(exc), counter) from None
    if command_kind is CommandKind.SET_PARAMETERS:
        return _decode_parameters(body, what, counter)
    r = _Reader(body, what)
    try:
        command: Command
        if command_kind is CommandKind.NEW_START:
            seconds = r.u32()
            command = NewStart("now" if seconds == _NO_TIME else _from_seconds(seconds))
        elif command_kind is CommandKind.SLEEP_UNTIL:
            seconds = r.u32()
            if seconds == _NO_TIME:
                raise r._bad("sleep until has no time")
            command = SleepUntil(_from_seconds(seconds))
        elif command_kind is CommandKind.SURFACE:
            command = Surface()
        elif command_kind is CommandKind.ABORT:
            command = Abort()
        else:
            command = ClearEmergency()
        r.end()
    except IridiumError as exc:
        raise MtRefused(MtRefusal.MALFORMED, str(exc), counter) from None
    return command


def _decode_parameters(body: bytes, what: str, counter: int) -> SetParameters:
    r = _Reader(body, what)
    values: list[tuple[str, float]] = []
    try:
        count = r.u8()
        if count == 0:
            raise r._bad("no parameter")
        for _ in range(count):
            pid, value = r.u8(), r.f64()
            parameter = PARAMETER_BY_ID.get(pid)
            if parameter is None:
                raise MtRefused(MtRefusal.UNKNOWN_PARAMETER, f"parameter id {pid}", counter)
            if any(name == parameter.name for name, _ in values):
                raise r._bad(f"{parameter.name} given twice")
            problem = parameter.problem(value)
            if problem is not None:
                raise MtRefused(MtRefusal.OUT_OF_BOUNDS, problem, counter)
            values.append((parameter.name, value))
        r.end()
    except MtRefused:
        raise
    except IridiumError as exc:
        raise MtRefused(MtRefusal.MALFORMED, str(exc), counter) from None
    return SetParameters(tuple(values))
