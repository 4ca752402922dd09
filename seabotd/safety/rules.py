"""Safety rules as pure decisions (PX4 failsafe style): inputs in, findings out.

Without a clock or I/O (time comes in as an argument):

* `evaluate`: every rule that fires now, as a `Finding` (rule id, action, cause), in
  order of precedence; `verdict` the first. Actions by precedence: `WARN` (logged and
  published, nothing changes) < `ABORT` (the mission is given up, the float surfaces
  through the control law) < `EMERGENCY` (the piston fully out through the board's
  emergency register; latched and persisted until an authenticated command clears it).
  Each rule can be switched off by its id (`SafetyLimits.disabled`).
* `Since`: how long a condition has held (the rules compare durations with limits).
* `SurfacingMonitor`: has the float surfaced? Confirmed by physics the float can
  trust, not by a pressure sensor that may be the very thing that failed: a fresh GNSS
  fix (its antenna is on top of the hull: no fix under water), or the piston
  reported fully out for long enough to rise from the deepest the float may have
  reached (`ascent_s`). When the piston cannot be read at all, the board's own
  firmware watchdog drives it out once the host stops writing; after `blind_s`
  (watchdog, full stroke and ascent) the float is taken to be up, unconfirmed. A
  trustworthy reading that the float is still deep outvotes the piston.
"""

from __future__ import annotations

import math
from dataclasses import field
from enum import IntEnum

from seabotd.immutable import immutable


class Action(IntEnum):
    """What a rule asks for; a higher value outranks a lower one."""

    WARN = 1
    ABORT = 2
    EMERGENCY = 3

    @property
    def word(self) -> str:
        return self.name.lower()


@immutable
class Finding:
    rule: str
    """The rule's id (docs/safety.md), as `[safety] disabled_rules` names it."""
    action: Action
    cause: str
    """One line for the operator: what was seen, against which limit."""


RULES: dict[str, Action] = {
    "depth_limit": Action.EMERGENCY,
    "sinking": Action.EMERGENCY,
    "over_range": Action.EMERGENCY,
    "leak_humidity": Action.EMERGENCY,
    "leak_pressure": Action.EMERGENCY,
    "leak_gas_law": Action.EMERGENCY,
    "battery_low": Action.EMERGENCY,
    "piston_jam": Action.EMERGENCY,
    "piston_switches": Action.EMERGENCY,
    "piston_outage": Action.EMERGENCY,
    "control_stalled": Action.EMERGENCY,
    "estimate_outage": Action.EMERGENCY,
    "estimator_diverged": Action.EMERGENCY,
    "pressure_jump": Action.EMERGENCY,
    "pressure_contradicted": Action.EMERGENCY,
    "mission_overrun": Action.EMERGENCY,
    "surface_wait": Action.EMERGENCY,
    "energy": Action.ABORT,
    "seafloor": Action.ABORT,
    "power_silent": Action.ABORT,
    "sensor_silent": Action.WARN,
    "disk": Action.WARN,
    "no_gnss_fix": Action.WARN,
    "loop_lag": Action.WARN,
}
"""Every rule, in order of precedence, with its action (docs/safety.md's table)."""
OPERATOR_RULE = "operator"
"""The rule id of an emergency an operator's signed `abort` raised."""


@immutable
class SafetyLimits:
    max_depth_m: float
    max_estimate_outage_s: float
    max_piston_outage_s: float = math.inf
    max_surface_wait_s: float = math.inf
    max_over_range_s: float = 5.0
    max_humidity_pct: float = math.inf
    max_internal_pressure_pa: float = math.inf
    min_pack_v: float = -math.inf
    depth_limit_s: float = 0.0
    """The estimate beyond the depth limit this long (0: at once)."""
    piston_switches_s: float = 3.0
    max_hull_pressure_rise_pa: float = math.inf
    """The hull pressure above what the gas law gives from the reference at start."""
    seafloor_s: float = 20.0
    seafloor_velocity_m_s: float = 0.1
    max_control_silence_s: float = math.inf
    max_overrun_s: float = math.inf
    min_free_disk_bytes: float = 0.0
    max_no_fix_s: float = math.inf
    max_loop_lag_s: float = math.inf
    v0_range_m3: tuple[float, float] = (-math.inf, math.inf)
    """Where the EKF's V0 estimate may be (the piston's reach: beyond, diverged)."""
    max_abs_chi_m2: float = math.inf
    estimator_diverged_s: float = 0.0
    disabled: frozenset[str] = field(default_factory=frozenset)
    """Rule ids switched off."""


@immutable
class SafetyInputs:
    depth_m: float | None
    """The depth estimate while it is valid, else None."""
    estimate_outage_s: float
    """How long the float has been submerged without a valid estimate."""
    piston_fault: str = ""
    """Why the piston board is unhealthy ('' while it is healthy)."""
    piston_outage_s: float = 0.0
    """How long the piston has been unhealthy or silent."""
    surface_wait_s: float = 0.0
    """How long the float has waited at the surface for a trustworthy pressure stream."""
    over_range_s: float = 0.0
    """How long the pressure sensor has read beyond its full scale (deeper than it sees)."""
    sinking: bool = False
    """The piston has been out for the ascent time and the float is still deep."""
    humidity_pct: float | None = None
    """Inside the hull, confirmed over a few samples (None: no trustworthy reading)."""
    internal_pressure_pa: float | None = None
    highest_pack_v: float | None = None
    """The best of the four battery packs (every pack is below it)."""
    depth_over_s: float = math.inf
    """How long the depth (the valid estimate, or the pressure's lower bound) has been
    beyond the depth limit."""
    depth_lower_bound_m: float | None = None
    """The least depth a trustworthy absolute pressure can mean (read against the highest
    surface pressure any weather gives): a limit that holds without an estimate (a float
    sinking before its surface reference was taken)."""
    hull_pressure_excess_pa: float | None = None
    """The hull pressure minus what the gas law gives from the reference taken at start
    (P0 * T / T0), confirmed over a few samples."""
    energy_wh: float | None = None
    """The batteries' remaining energy (the power board's estimate)."""
    energy_needed_wh: float | None = None
    """What the rest of the mission needs, with its margin and reserve."""
    seafloor_s: float = 0.0
    """How long the float has been under water, its piston at the in-stop, not moving."""
    landing_allowed: bool = False
    """The current waypoint allows the float to rest on the bottom (`seafloor = true`)."""
    control_silence_s: float = 0.0
    """How long control has sent no piston request (while the mission runs)."""
    overrun_s: float = 0.0
    """How long past the mission's planned end (with its ascent) the float is not up."""
    free_disk_bytes: float | None = None
    recorder_fault: str = ""
    """Why the recorder is unhealthy ('' while it writes)."""
    no_fix_s: float = 0.0
    """Time at the surface without any GNSS fix since the start (0 once one came)."""
    loop_lag_s: float = 0.0
    """How late the safety loop woke up last."""
    diverged_s: float = 0.0
    """How long the EKF's V0 or chi estimate has been outside `v0_range_m3` /
    `max_abs_chi_m2`."""
    v0_m3: float = math.nan
    chi_m2: float = math.nan
    """The EKF's latest V0 and chi estimates (for the cause)."""
    jumped: bool = False
    """Under water the pressure readings, trusted again after invalid ones, came back
    where no float can have gone meanwhile (a sensor offset that appeared)."""
    contradicted_m: float | None = None
    """The depth the pressure readings said while GNSS fixes kept saying the float was
    up, for long enough: the pressure sensor is wrong (None: no such contradiction)."""
    silent: tuple[tuple[str, float, float, str], ...] = ()
    """(device, silent for s, its limit s, why: its driver's last reason for being down,
    or '') of each device that has said nothing too long."""
    required_silent: tuple[tuple[str, float, float, str], ...] = ()
    """The same for the devices a dive needs (the power board)."""


def _silence(device: str, silent_s: float, limit_s: float, why: str) -> str:
    said = f"{device} silent for {silent_s:.0f} s (limit {limit_s:g} s)"
    return f"{said}: {why}" if why else said


def _causes(i: SafetyInputs, lim: SafetyLimits) -> list[tuple[str, str]]:
    """(rule id, cause) of every rule that fires, in `RULES` order."""
    out: list[tuple[str, str]] = []
    deepest = max((d for d in (i.depth_m, i.depth_lower_bound_m) if d is not None), default=None)
    if deepest is not None and deepest > lim.max_depth_m and i.depth_over_s >= lim.depth_limit_s:
        out.append(
            ("depth_limit", f"depth {deepest:.2f} m beyond the limit of {lim.max_depth_m:g} m")
        )
    if i.sinking:
        out.append(
            ("sinking", "the float stays deep with its piston fully out: too heavy to surface")
        )
    if i.over_range_s > lim.max_over_range_s:
        out.append(
            (
                "over_range",
                f"pressure beyond the sensor's full scale for {i.over_range_s:.0f} s: "
                "deeper than the sensor can measure",
            )
        )
    if i.humidity_pct is not None and i.humidity_pct > lim.max_humidity_pct:
        out.append(
            (
                "leak_humidity",
                f"leak: humidity {i.humidity_pct:.0f} % in the hull "
                f"(limit {lim.max_humidity_pct:g} %)",
            )
        )
    if i.internal_pressure_pa is not None and i.internal_pressure_pa > lim.max_internal_pressure_pa:
        out.append(
            (
                "leak_pressure",
                f"leak: {i.internal_pressure_pa / 100:.0f} mbar in the hull "
                f"(limit {lim.max_internal_pressure_pa / 100:.0f} mbar)",
            )
        )
    excess = i.hull_pressure_excess_pa
    if excess is not None and excess > lim.max_hull_pressure_rise_pa:
        out.append(
            (
                "leak_gas_law",
                f"leak: the hull pressure is {excess / 100:.1f} mbar above what its "
                f"temperature explains (limit {lim.max_hull_pressure_rise_pa / 100:g} mbar)",
            )
        )
    if i.highest_pack_v is not None and i.highest_pack_v < lim.min_pack_v:
        out.append(
            (
                "battery_low",
                f"battery: every pack below {lim.min_pack_v:g} V ({i.highest_pack_v:.2f} V)",
            )
        )
    if i.piston_fault.startswith("jam"):
        out.append(("piston_jam", f"piston {i.piston_fault}"))
    if i.piston_fault.startswith("switches") and i.piston_outage_s >= lim.piston_switches_s:
        out.append(("piston_switches", f"piston {i.piston_fault}"))
    if i.piston_outage_s > lim.max_piston_outage_s:
        what = i.piston_fault or "no state from the board"
        out.append(("piston_outage", f"piston unusable for {i.piston_outage_s:.0f} s ({what})"))
    if i.control_silence_s > lim.max_control_silence_s:
        out.append(
            (
                "control_stalled",
                f"control stalled: no piston command for {i.control_silence_s:.0f} s",
            )
        )
    if i.estimate_outage_s > lim.max_estimate_outage_s:
        out.append(
            (
                "estimate_outage",
                f"no trustworthy depth estimate for {i.estimate_outage_s:.0f} s under water",
            )
        )
    if i.diverged_s > lim.estimator_diverged_s:
        lo, hi = lim.v0_range_m3
        out.append(
            (
                "estimator_diverged",
                f"the estimator diverged: V0 {i.v0_m3 * 1e6:.0f} mL (plausible "
                f"{lo * 1e6:.0f}..{hi * 1e6:.0f}), chi {i.chi_m2:.2e} m2 (plausible "
                f"+/-{lim.max_abs_chi_m2:.1e}) for {i.diverged_s:.0f} s",
            )
        )
    if i.jumped:
        out.append(
            (
                "pressure_jump",
                "the pressure readings jumped under water to where no float can have gone: "
                "the depth is no longer known",
            )
        )
    if i.contradicted_m is not None:
        out.append(
            (
                "pressure_contradicted",
                f"the pressure readings say {i.contradicted_m:.2f} m deep while GNSS fixes "
                "say the float is at the surface: the pressure sensor is wrong",
            )
        )
    if i.overrun_s > lim.max_overrun_s:
        out.append(
            (
                "mission_overrun",
                f"mission overrun: not at the surface {i.overrun_s:.0f} s after its planned end",
            )
        )
    if i.surface_wait_s > lim.max_surface_wait_s:
        out.append(
            (
                "surface_wait",
                f"no trustworthy pressure at the surface for {i.surface_wait_s:.0f} s: "
                "dive abandoned",
            )
        )
    if (
        i.energy_wh is not None
        and i.energy_needed_wh is not None
        and i.energy_wh < i.energy_needed_wh
    ):
        out.append(
            (
                "energy",
                f"energy: {i.energy_wh:.0f} Wh left, the rest of the mission needs "
                f"{i.energy_needed_wh:.0f} Wh",
            )
        )
    if i.seafloor_s >= lim.seafloor_s and not i.landing_allowed:
        out.append(
            (
                "seafloor",
                f"seafloor: resting on the bottom for {i.seafloor_s:.0f} s where this "
                "waypoint does not allow landing",
            )
        )
    for device, silent_s, limit_s, why in i.required_silent:
        out.append(("power_silent", _silence(device, silent_s, limit_s, why)))
    for device, silent_s, limit_s, why in i.silent:
        out.append(("sensor_silent", _silence(device, silent_s, limit_s, why)))
    if i.recorder_fault:
        out.append(("disk", f"recorder: {i.recorder_fault}"))
    elif i.free_disk_bytes is not None and i.free_disk_bytes < lim.min_free_disk_bytes:
        out.append(
            (
                "disk",
                f"disk: {i.free_disk_bytes / 1e6:.0f} MB free "
                f"(limit {lim.min_free_disk_bytes / 1e6:g} MB)",
            )
        )
    if i.no_fix_s > lim.max_no_fix_s:
        out.append(("no_gnss_fix", f"no GNSS fix after {i.no_fix_s:.0f} s at the surface"))
    if i.loop_lag_s > lim.max_loop_lag_s:
        out.append(
            (
                "loop_lag",
                f"event loop lag: the safety loop woke {i.loop_lag_s:.1f} s late "
                f"(limit {lim.max_loop_lag_s:g} s)",
            )
        )
    return out


def evaluate(inputs: SafetyInputs, limits: SafetyLimits) -> tuple[Finding, ...]:
    """Every rule that fires and is not switched off, most urgent first (by action, then
    in `RULES` order)."""
    found = [
        Finding(rule, RULES[rule], cause)
        for rule, cause in _causes(inputs, limits)
        if rule not in limits.disabled
    ]
    found.sort(key=lambda f: -f.action)  # stable: keeps RULES order within an action
    return tuple(found)


def verdict(inputs: SafetyInputs, limits: SafetyLimits) -> Finding | None:
    """The most urgent finding, or None."""
    found = evaluate(inputs, limits)
    return found[0] if found else None


class Since:
    """How long a condition has held, fed at any rate: `update(t, holds)` -> seconds
    (0 while it does not hold)."""

    __slots__ = ("_since",)

    def __init__(self) -> None:
        self._since = math.nan

    def update(self, time_s: float, holds: bool) -> float:
        if not holds:
            self._since = math.nan
            return 0.0
        if math.isnan(self._since):
            self._since = time_s
        return time_s - self._since


@immutable
class Surfacing:
    surfaced: bool
    confirmed_by: str
    """'gnss fix' or 'piston out' (confirmed), 'deadline' (the deadline passed without
    either: `surfaced` unless a reading says the float is deep), or ''."""
    sinking: bool = False
    """The piston has been out for the ascent time, yet a reading says the float is deep."""


class SurfacingMonitor:
    """Feed `update` with the time and what the piston board says, at any rate."""

    __slots__ = ("_ascent_s", "_blind_s", "_commanded_since", "_fixed", "_out_since")

    def __init__(self, ascent_s: float, blind_s: float) -> None:
        self._ascent_s = ascent_s
        self._blind_s = blind_s
        self._fixed = False
        self._out_since = math.nan
        self._commanded_since = math.nan

    @property
    def ascent_s(self) -> float:
        """How long the piston must be out for the float to have risen."""
        return self._ascent_s

    def update(
        self,
        time_s: float,
        commanded_out: bool,
        piston_out: bool | None,
        deep: bool = False,
        fixed: bool = False,
    ) -> Surfacing:
        """`commanded_out`: the piston is being sent fully out; `piston_out`: the board
        reports it fully out (None: no trustworthy report); `deep`: a trustworthy reading
        says the float is still under water (a heavy float sinks with its piston out),
        which neither the piston nor a fix outvotes; `fixed`: a fresh GNSS fix, which
        confirms the float up at once, whatever the piston (a float whose piston board
        failed at the surface was taken up only at the deadline, minutes later), and for
        as long as the piston is sent out and no reading says deep (a float awash in the
        swell loses its fix now and then)."""
        if not commanded_out:
            self._commanded_since = math.nan
            self._out_since = math.nan
            self._fixed = False
            return Surfacing(False, "")
        if math.isnan(self._commanded_since):
            self._commanded_since = time_s
        self._fixed = (fixed or self._fixed) and not deep
        if self._fixed:
            return Surfacing(True, "gnss fix")
        sinking = False
        if piston_out:
            if math.isnan(self._out_since):
                self._out_since = time_s
            if time_s - self._out_since >= self._ascent_s:
                if not deep:
                    return Surfacing(True, "piston out")
                sinking = True
        else:
            self._out_since = math.nan
        if time_s - self._commanded_since >= self._blind_s:
            # The deadline takes the float to be up only when nothing says otherwise: a
            # trustworthy deep reading outvotes it as it outvotes the piston.
            return Surfacing(not deep, "deadline", sinking)
        return Surfacing(False, "", sinking)
