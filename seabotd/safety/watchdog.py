"""The safety task: feeds the pure rules at 1 Hz from the bus, latches an emergency (and
an abort for the rest of the mission), hands every verdict to the arbiter, and tells
when the float is known to be at the surface (`SafetyStatus.surfaced`)."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import shutil
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import field
from pathlib import Path
from typing import Any

from seabotd.bus import Bus, Subscription
from seabotd.estimation.depth import DEEP_M, SURFACE_MAX_PA
from seabotd.immutable import immutable
from seabotd.messages import (
    Attitude,
    BatteryState,
    DepthEstimate,
    DeviceHealth,
    GnssFix,
    InternalSample,
    OperatorCommand,
    PistonCommand,
    PistonState,
    PressureSample,
    SafetyStatus,
    WaterTemperature,
)
from seabotd.safety.arbiter import Arbiter
from seabotd.safety.rules import (
    OPERATOR_RULE,
    Action,
    Finding,
    SafetyInputs,
    SafetyLimits,
    Since,
    SurfacingMonitor,
    evaluate,
)

_log = logging.getLogger("seabotd.safety")
PERIOD_S = 1.0
SUBMERGED_MODES = frozenset(("sink", "descend", "control", "hold"))
STATE_FRESH_S = 1.0
HELD_IN_TICKS = 100
"""A fresh piston report this far from the out-stop (about 5 % of the stroke) says the
piston is not out: the float is not taken to be up by the surfacing deadline."""
ESTIMATE_FRESH_S = 2.0
FIX_CONTRADICTS_S = 5.0
"""Fresh fixes while the pressure says deep for this long: the pressure sensor is wrong."""


def _confirmed(values: deque[float], worst: Callable[[Iterable[float]], float]) -> float | None:
    """The least alarming of the last samples: a rule fires only when all of them agree."""
    return worst(values) if len(values) == values.maxlen else None


OPERATOR_ABORT = "operator abort"
_SETTABLE_LIMITS = {
    "safety.max_humidity_pct": "max_humidity_pct",
    "safety.min_pack_v": "min_pack_v",
    "safety.max_internal_pressure_pa": "max_internal_pressure_pa",
}


def _obey(
    order: OperatorCommand, limits: SafetyLimits, reason: str | None
) -> tuple[SafetyLimits, str | None]:
    """An accepted operator command's effect on the limits and the latched emergency.

    `abort` latches an emergency (the piston goes fully out); `clear-emergency` unlatches
    it (the command handler accepts it only once the float is known to be at the
    surface); `set` changes a whitelisted limit.
    """
    if order.command == "abort" and reason is None:
        _log.error("emergency ascent: %s (command %d)", OPERATOR_ABORT, order.counter)
        return limits, OPERATOR_ABORT
    if order.command == "clear-emergency" and reason is not None:
        _log.warning("emergency cleared by command %d: was %s", order.counter, reason)
        return limits, None
    if order.command == "set" and order.key in _SETTABLE_LIMITS:
        field = _SETTABLE_LIMITS[order.key]
        _log.warning("%s set to %g by command %d", order.key, order.value, order.counter)
        changes: dict[str, Any] = {field: order.value}
        return dataclasses.replace(limits, **changes), reason
    return limits, reason


DISK_CHECK_S = 30.0
SILENCE_TOPICS: Mapping[str, type] = {
    "pressure": PressureSample,
    "internal_sensor": InternalSample,
    "water_temperature": WaterTemperature,
    "imu": Attitude,
    "power": BatteryState,
}
"""The message each watched device publishes (a pressure sample only when valid)."""
REQUIRED_SILENT = frozenset({"power"})
"""Silent devices the mission cannot go on without (an abort, not a warning)."""
KELVIN = 273.15
WARN_QUIET_S = 30.0
"""A warning is logged as over once it has not held for this long."""
NEAR_FULL_SCALE_M = 3.0
"""A trusted reading this close to the sensor's full scale, then readings over range:
the float sank past the full scale (it sinks at most about 1 m/s)."""
LANDED_STILL_M = 0.02
LANDED_STILL_S = 2.0
"""A reading after a gap where a landing in it would put the float is one when the
readings stay within `LANDED_STILL_M` of it for `LANDED_STILL_S` (a float sinking on
at 9 cm/s moves 18 cm meanwhile)."""
LANDED_GAP_S = 10.0
"""A landing is no explanation of readings after a longer gap (a jump: surface)."""
JUMP_SPEED_M_S = 0.05
"""How far, per second of a gap in the valid readings, the float may be from where the
estimate predicted it (a jump is judged against that)."""


@immutable
class SafetyContext:
    """What the rules need to know of the mission and the float beyond the bus."""

    mission_end_s: float = math.inf
    """Loop time by which the float should be back up (the planned end and its ascent)."""
    energy_needed_wh: Callable[[float], float] | None = None
    """Loop time -> the energy the rest of the mission needs, margin and reserve included."""
    landing_allowed: Callable[[], bool] = lambda: False
    """The current waypoint allows resting on the bottom."""
    disk_path: Path | None = None
    """Where the logs are written (its file system's free space is watched)."""
    silence_s: Mapping[str, float] = field(default_factory=dict)
    """Device id -> how long it may stay silent (`SILENCE_TOPICS`' devices only)."""
    jump_noise_pa: float = 300.0
    max_rate_pa_s: float = 5000.0
    """The pressure sensor's plausibility bounds (`[pressure_sensor]`)."""
    full_scale_pa: float = math.inf
    """The pressure sensor's full scale: readings over range right after a trusted one
    near it say the float sank past it."""
    rho_g: float = 1025.0 * 9.81
    """Water density times gravity (Pa per metre)."""
    arbiter: Arbiter | None = None
    hull_reference: tuple[float, float] | None = None
    """The hull's gas-law reference (P0 Pa, T0 K) taken before (an earlier run, or the
    state before a restart); None: taken from this run's first reading."""
    keep_hull_reference: Callable[[tuple[float, float]], None] | None = None
    """Called with the reference once this run takes it."""


def _free_bytes(path: Path) -> float | None:
    try:
        return float(shutil.disk_usage(path).free)
    except OSError:
        return None


class _Watch:
    """The bus as the rules see it: durations, confirmed readings, references."""

    def __init__(
        self, bus: Bus, limits: SafetyLimits, context: SafetyContext, confirm: int, now: float
    ) -> None:
        self.bus = bus
        self.context = context
        self.limits = limits
        self.humidity: deque[float] = deque(maxlen=confirm)
        self.hull_pa: deque[float] = deque(maxlen=confirm)
        self.hull_excess: deque[float] = deque(maxlen=confirm)
        self.best_pack: deque[float] = deque(maxlen=confirm)
        self.energy: deque[float] = deque(maxlen=confirm)
        self.reference: tuple[float, float] | None = context.hull_reference
        """(P0 Pa, T0 K) inside the hull, the first sample's (or the one kept before)."""
        self.started = now
        self.outage_since = now
        self.wait_since = now
        self.in_range_since = now
        self.piston_fault = ""
        self.piston_bad_since = now
        self.recorder_fault = ""
        self.depth_over = Since()
        self.seafloor = Since()
        self.diverged = Since()
        self.overrun = Since()
        self.no_fix_s = 0.0
        self.fixed = False
        self.fix_s = -math.inf
        """When the last fix with a position was received."""
        self.free_bytes: float | None = None
        self.disk_checked = -math.inf
        self.last_seen: dict[str, float] = {}
        self.submerged = False
        """The readings are judged as under water: a submerged mode, or rising from one."""
        self.rising = False
        """Sent up from under water, and not yet known up (nor shallower than `DEEP_M`)."""
        self.trusted: tuple[float, float, float] | None = None
        """(time, Pa, estimated depth) of the last valid pressure sample."""
        self.rest_pa = math.nan
        """The last trustworthy reading while landing was allowed (where the float may
        still rest once the waypoint that allowed it ended)."""
        self.landing = False
        """The suspect may be a landing in the gap: judged on the readings' stillness."""
        self.estimate: DepthEstimate | None = None
        """The last estimate taken, in the order the messages were published."""
        self.gap = False
        self.suspect: tuple[float, float, float] | None = None
        """(time, Pa, estimated depth) of a reading after a gap that disagreed with the
        estimate: a jump once the next valid reading agrees with it, not with the estimate."""
        self.jumped = False
        self.contradiction = Since()
        self.contradicted_m: float | None = None
        """The depth the readings said while fixes said the float was up (the sensor is
        wrong: from then on its readings are not believed), or None."""
        self.last_trusted_pa = math.nan
        """The last trustworthy pressure reading (a valid sample, not after a jump)."""
        self.said_deep: tuple[float, float] | None = None
        """(time, depth) of the last reading the pilot refused as contradicted by a fix
        (`DepthEstimate.contradicted_m`): evidence of 'deep' the estimate no longer
        carries."""
        self.down: dict[str, str] = {}
        """Device id -> why its driver last said it is down ('' once it is up again)."""

    def take(
        self,
        m: InternalSample | BatteryState | DeviceHealth | GnssFix | PressureSample | DepthEstimate,
    ) -> None:
        if isinstance(m, PressureSample):
            self._pressure(m)
        elif isinstance(m, DepthEstimate):
            self.estimate = m
            if m.contradicted_m >= DEEP_M:
                self.said_deep = (m.time_s, m.contradicted_m)
            trusted = self.trusted
            if trusted is not None and trusted[0] == m.time_s:
                # The estimate goes on from what it made of the trusted reading (it may
                # have re-locked onto it): judged from where it was before, the next
                # gap after a landing "jumped" 20 cm.
                self.trusted = (trusted[0], trusted[1], m.depth_m)
        elif isinstance(m, InternalSample):
            self.humidity.append(m.humidity_pct)
            self.hull_pa.append(m.pressure_pa)
            t_k = m.temperature_c + KELVIN
            if self.reference is None:
                if math.isfinite(m.pressure_pa) and t_k > 0:
                    self.reference = (m.pressure_pa, t_k)
                    if self.context.keep_hull_reference is not None:
                        self.context.keep_hull_reference(self.reference)
            else:
                p0, t0 = self.reference
                self.hull_excess.append(m.pressure_pa - p0 * t_k / t0)
        elif isinstance(m, BatteryState):
            self.best_pack.append(m.highest_v)
            self.energy.append(m.remaining_wh)
        elif isinstance(m, GnssFix):
            if m.positioned:
                self.fixed = True
                self.fix_s = m.time_s
        else:
            self.down[m.device] = "" if m.healthy else m.reason
            if m.device == "piston":
                if m.healthy:
                    self.piston_fault = ""
                elif not self.piston_fault:
                    self.piston_fault = m.reason or "unhealthy"
                    self.piston_bad_since = m.time_s
            elif m.device == "recorder":
                self.recorder_fault = "" if m.healthy else (m.reason or "unhealthy")

    def _pressure(self, m: PressureSample) -> None:
        """A valid reading after invalid ones must be where the estimate, which predicts
        through the gap (valid or not), says the float went meanwhile, within
        `JUMP_SPEED_M_S` per second of the gap: else the readings jumped, and were
        trusted again at a new level (the plausibility check bounds a jump by any speed
        a float may have, 0.5 m/s, and lets an offset of a few kPa through after one
        rejected reading).

        Judged on the displacement, direction included: a float that sank on at 9 cm/s
        through a 49 s gap did not jump (judged as still, it did: a false emergency),
        and one whose readings came back 2 m shallower than before a 15 s gap while it
        was braking on its way down did (judged by its speed alone, it did not: it sank
        on 2.3 m past its stop on an estimate 2 m off, exit 0).

        One reading is not a jump: a reading that disagrees is a suspect, and the
        readings jumped only when the next valid one agrees with it (by the same rule,
        from the suspect's time) and not with the estimate. A new level says so within a
        reading; one plausible reading of garbage, amid the invalid ones of a spell of
        garbage, does not (judged alone, one in a few hundred spells surfaced the float:
        on a 46 m dive with 1 s of garbage every 26 s, two runs in three)."""
        if not m.valid:
            self.gap = self.trusted is not None
            return
        # Where the estimate puts the float at the reading's time: the last estimate
        # before the reading in the stream (the one after it has fused it), carried to
        # its time. Not the latest on the bus: the safety task takes a second of
        # messages at a time, and the latest may have re-locked onto later readings
        # since (a landing in a gap, with the estimate re-locked on the bottom
        # meanwhile, "jumped" 9 cm, and every such landing surfaced the float).
        est = self.estimate
        z = math.nan if est is None else est.depth_m + est.velocity_m_s * (m.time_s - est.time_s)
        trusted = self.trusted
        # A suspect is judged whatever the mode: pending as the ascent began, it was
        # trusted unjudged, and a 1 m offset with it.
        if self.gap and trusted is not None and (self.submerged or self.suspect is not None):
            suspect = self.suspect
            landed = False
            if suspect is not None and self.landing:
                ts, ps, _ = suspect
                if abs(m.pressure_pa - ps) <= self.context.rho_g * LANDED_STILL_M:
                    if m.time_s - ts < LANDED_STILL_S:
                        return  # still, not yet for long enough
                    landed = True  # still where it stopped: trusted from here
                else:
                    self.landing = False  # it moves: no landing, an ordinary suspect
            if suspect is not None and not landed:
                # Both levels carried to this reading by the estimated velocity alone:
                # the estimate may have re-locked onto the suspect's level since.
                ts, _, zs = suspect
                z = zs + (0.0 if est is None else est.velocity_m_s) * (m.time_s - ts)
                off_new, bound_new = self._residual(suspect, m.time_s, m.pressure_pa, z)
                off_old, _ = self._residual(trusted, m.time_s, m.pressure_pa, z)
                if off_new <= bound_new and off_new < off_old:
                    self.jumped = True  # at the suspect's level, not the estimate's
            if not (
                landed
                or self.jumped
                or self._within(trusted, m.time_s, m.pressure_pa, z)
                or self._still_resting(m.pressure_pa)
            ):
                self.landing = self._may_have_landed(trusted, m.time_s, m.pressure_pa, z)
                self.suspect = (m.time_s, m.pressure_pa, z)
                return  # the gap goes on: judged again at the next valid reading
        self.gap = False
        self.suspect = None
        self.landing = False
        self.trusted = (m.time_s, m.pressure_pa, z)

    @property
    def untrusted(self) -> bool:
        """The readings jumped, or one after a gap disagreed and the next is awaited:
        until it comes, no estimate is built on them (the estimate would re-lock onto
        a new level before it is judged)."""
        return self.jumped or self.suspect is not None or self.contradicted_m is not None

    def _residual(
        self, ref: tuple[float, float, float], t: float, pa: float, z: float
    ) -> tuple[float, float]:
        """How far reading `pa` at `t` (the estimate at `z`) is from where the estimate
        says the float went since `ref`, and how far it may be (Pa)."""
        t0, p0, z0 = ref
        ctx = self.context
        moved = z - z0
        expected = ctx.rho_g * moved if math.isfinite(moved) else 0.0
        dt = t - t0
        bound = ctx.jump_noise_pa + min(ctx.rho_g * JUMP_SPEED_M_S * dt, ctx.max_rate_pa_s * dt)
        return abs(pa - p0 - expected), bound

    def _within(self, ref: tuple[float, float, float], t: float, pa: float, z: float) -> bool:
        off, bound = self._residual(ref, t, pa, z)
        return off <= bound

    def _may_have_landed(
        self, ref: tuple[float, float, float], t: float, pa: float, z: float
    ) -> bool:
        """Where a waypoint allows landing, a float that sank through the gap may have
        stopped on the bottom at any moment of it: a reading between where it was and
        where the estimate says it went may be a landing. It is one if the readings
        then stay still (`LANDED_STILL_M`) for `LANDED_STILL_S`; a float that moves on
        at that level is an offset, judged as any suspect (accepted at once, an offset
        up to a gap's sinking shallower was taken for a landing, and the float sank
        that much past its stops, exit 0). Not after a gap longer than `LANDED_GAP_S`:
        an offset on a float that rests is as still as a landing, and the window grows
        with the gap (2.7 m after 30 s)."""
        if not self.context.landing_allowed():
            return False
        t0, p0, z0 = ref
        moved = z - z0
        if not moved > 0.0 or t - t0 > LANDED_GAP_S:  # NaN too
            return False
        noise = self.context.jump_noise_pa
        return -noise <= pa - p0 <= self.context.rho_g * moved + noise

    def _still_resting(self, pa: float) -> bool:
        """Once a landing waypoint ended, a reading where the float last rested, until
        it is seen to lift off (the piston has yet to, and the estimate, told the float
        wants to go up, predicts it moving: a 6.6 s gap 'jumped' 48 cm)."""
        if self.context.landing_allowed():
            return False  # (while it may land, the landing rules judge)
        return abs(pa - self.rest_pa) <= self.context.jump_noise_pa

    def silent(self, now: float) -> tuple[list[tuple[str, float, float, str]], ...]:
        optional: list[tuple[str, float, float, str]] = []
        required: list[tuple[str, float, float, str]] = []
        for device, limit in self.context.silence_s.items():
            msg = self.bus.latest(SILENCE_TOPICS[device])
            t = getattr(msg, "time_s", -math.inf)
            if isinstance(msg, PressureSample) and not msg.valid:
                t = self.last_seen.get(device, -math.inf)
            self.last_seen[device] = t
            silent_s = now - max(t, self.started)
            if silent_s > limit:
                (required if device in REQUIRED_SILENT else optional).append(
                    (device, silent_s, limit, self.down.get(device, ""))
                )
        return optional, required

    def inputs(
        self, now: float, surfacing: SurfacingMonitor, commanded_out: bool, lag_s: float
    ) -> tuple[SafetyInputs, bool, str]:
        """The rules' inputs now, whether the float is known to be up, and how."""
        bus, ctx, limits = self.bus, self.context, self.limits
        est = bus.latest(DepthEstimate)
        cmd = bus.latest(PistonCommand)
        state = bus.latest(PistonState)
        mode = cmd.mode if cmd is not None else "surface"
        # On the way up (the piston sent out after a dive) the readings are judged as
        # under water until the float is known up: an offset that appeared as the ascent
        # began was trusted unjudged, and the estimate followed it, 1 m off, to the top.
        self.submerged = mode in SUBMERGED_MODES or (mode == "surface" and self.rising)
        # An estimate is trusted while fresh: a stalled control task (the EKF runs in
        # it) leaves its last one on the bus.
        valid = est is not None and est.valid and now - est.time_s <= ESTIMATE_FRESH_S
        if valid or mode not in SUBMERGED_MODES:
            self.outage_since = now
        if mode != "wait":
            self.wait_since = now
        fresh = state is not None and now - state.time_s <= STATE_FRESH_S
        if not self.piston_fault and (fresh or state is None):
            self.piston_bad_since = now
        sample = bus.latest(PressureSample)
        over_range = sample is not None and sample.over_range
        if not over_range:
            self.in_range_since = now
        piston_out = (
            state.position_ticks <= 0 and state.switch_out
            if fresh and state is not None and not self.piston_fault
            else None
        )
        depth = est.depth_m if est is not None and valid else None
        # After readings that jumped to where no float can have gone, neither they nor
        # an estimate built on them say where the float is: the piston does.
        untrusted = self.untrusted
        believed = None if untrusted else depth
        trusted_pa = (
            sample.pressure_pa
            if sample is not None and sample.valid and not untrusted
            else math.nan
        )
        if math.isfinite(trusted_pa):
            self.last_trusted_pa = trusted_pa
        bound = (
            (sample.pressure_pa - SURFACE_MAX_PA) / ctx.rho_g
            if sample is not None and sample.valid and math.isfinite(sample.pressure_pa)
            else None
        )
        # Deep, whatever the surface reference: a valid estimate, readings over range
        # for a while (at once when the last trustworthy reading was within
        # `NEAR_FULL_SCALE_M` of the sensor's full scale: the float sank past it; a
        # garbage reading over range elsewhere is not evidence), or a trustworthy
        # absolute pressure no weather gives at the surface.
        near_full_scale = self.last_trusted_pa > ctx.full_scale_pa - NEAR_FULL_SCALE_M * ctx.rho_g
        said = self.said_deep
        said_deep_m = said[1] if said is not None and now - said[0] <= PERIOD_S else None
        deep = (
            (believed is not None and believed > DEEP_M)
            or said_deep_m is not None
            or now - self.in_range_since > limits.max_over_range_s
            or (over_range and near_full_scale)
            or trusted_pa > SURFACE_MAX_PA
        )
        # A board that answers, fresh, with its piston not out says the float is not up,
        # fault or not (jammed in: its position is true): the deadline cannot outvote it.
        held_in = (
            fresh
            and state is not None
            and state.position_ticks > HELD_IN_TICKS
            and not state.switch_out
        )
        # A fix says the antenna is out of the water: up, whatever the piston says (a
        # board jammed part way in, a float light enough to float all the same). No fix
        # comes through water: fixes that go on while the pressure says deep say the
        # pressure sensor is wrong (an offset that appeared on the way up said "too
        # heavy to surface" of a float afloat).
        fresh_fix = now - self.fix_s <= GnssFix.FRESH_S
        contradicted_s = self.contradiction.update(now, fresh_fix and deep)
        if contradicted_s >= FIX_CONTRADICTS_S and self.contradicted_m is None:
            self.contradicted_m = max(depth or 0.0, bound or 0.0, said_deep_m or 0.0)
        up = surfacing.update(
            now, commanded_out, piston_out, deep or (held_in and not fresh_fix), fresh_fix
        )
        at_surface = up.surfaced or (depth is not None and depth < DEEP_M)
        self.rising = self.submerged and not at_surface
        if at_surface and not self.fixed:
            self.no_fix_s += PERIOD_S
        # Resting on the bottom: the pilot found the float still although it wants to go
        # deeper and its piston went in (it pins the EKF there, so the piston need not
        # reach its in-stop).
        resting = (
            valid
            and est is not None
            and est.grounded
            and abs(est.velocity_m_s) < limits.seafloor_velocity_m_s
            and not at_surface  # still at the surface is not the bottom
        )
        lo, hi = limits.v0_range_m3
        diverged = est is not None and not (
            lo <= est.v0_m3 <= hi and abs(est.chi_m2) <= limits.max_abs_chi_m2
        )
        if ctx.disk_path is not None and now - self.disk_checked >= DISK_CHECK_S:
            self.disk_checked = now
            self.free_bytes = _free_bytes(ctx.disk_path)
        arbiter = ctx.arbiter
        request_s = (
            arbiter.last_request_s
            if arbiter is not None
            else (cmd.time_s if cmd is not None else -math.inf)
        )
        optional, required = self.silent(now)
        landing = ctx.landing_allowed()
        if landing:
            if est is not None and est.grounded:
                self.rest_pa = self.last_trusted_pa  # where it rests (not merely was)
        elif abs(self.last_trusted_pa - self.rest_pa) > ctx.jump_noise_pa:
            self.rest_pa = math.nan  # seen to lift off (a NaN compares False: kept)
        energy = _confirmed(self.energy, max)
        inputs = SafetyInputs(
            depth_m=depth,
            estimate_outage_s=now - self.outage_since,
            piston_fault=self.piston_fault,
            piston_outage_s=now - self.piston_bad_since,
            surface_wait_s=now - self.wait_since,
            over_range_s=now - self.in_range_since,
            sinking=up.sinking,
            humidity_pct=_confirmed(self.humidity, min),
            internal_pressure_pa=_confirmed(self.hull_pa, min),
            highest_pack_v=_confirmed(self.best_pack, max),
            depth_over_s=self.depth_over.update(
                now, max(depth or 0.0, bound or 0.0) > limits.max_depth_m
            ),
            depth_lower_bound_m=bound,
            hull_pressure_excess_pa=_confirmed(self.hull_excess, min),
            energy_wh=energy,
            energy_needed_wh=(
                ctx.energy_needed_wh(now)
                if ctx.energy_needed_wh is not None and energy is not None
                else None
            ),
            # Only the time resting where landing is not allowed counts.
            seafloor_s=self.seafloor.update(now, resting and not landing),
            landing_allowed=landing,
            control_silence_s=now - max(request_s, self.started),
            overrun_s=self.overrun.update(now, now > ctx.mission_end_s and not at_surface),
            free_disk_bytes=self.free_bytes,
            recorder_fault=self.recorder_fault,
            no_fix_s=0.0 if self.fixed else self.no_fix_s,
            loop_lag_s=lag_s,
            diverged_s=self.diverged.update(now, diverged),
            v0_m3=est.v0_m3 if est is not None else math.nan,
            chi_m2=est.chi_m2 if est is not None else math.nan,
            jumped=self.jumped,
            contradicted_m=self.contradicted_m,
            silent=tuple(optional),
            required_silent=tuple(required),
        )
        return inputs, up.surfaced, up.confirmed_by


async def run_safety(
    bus: Bus,
    limits: SafetyLimits,
    surfacing: SurfacingMonitor,
    confirm_samples: int = 3,
    latched: str = "",
    context: SafetyContext | None = None,
    aborted_before: str = "",
    abortable: bool = True,
) -> None:
    """`latched`: an emergency raised before a restart (the state), latched from the
    start until a command clears it; `aborted_before`: why this mission was aborted
    before a restart (it stays aborted). `context`: the mission and float the rules
    need beyond the bus, and the arbiter every verdict goes to. Not `abortable` (an idle
    period at the surface: there is no mission to give up), an abort is a warning."""
    loop = asyncio.get_running_loop()
    ctx = context or SafetyContext()
    watched: Subscription[
        InternalSample | BatteryState | DeviceHealth | GnssFix | PressureSample | DepthEstimate
    ] = bus.subscribe(
        InternalSample,
        BatteryState,
        DeviceHealth,
        GnssFix,
        PressureSample,
        DepthEstimate,
        maxsize=256,
    )
    orders = bus.subscribe(OperatorCommand, maxsize=64)
    now = loop.time()
    watch = _Watch(bus, limits, ctx, confirm_samples, now)
    reason: str | None = latched or None
    rule = OPERATOR_RULE if latched == OPERATOR_ABORT else ("latched" if latched else "")
    aborted: Finding | None = (
        Finding("latched", Action.ABORT, aborted_before) if aborted_before else None
    )
    warned: dict[str, tuple[str, float]] = {}
    """Rule -> (its cause, when it last held), while its warning is logged as on."""
    if reason is not None:
        _log.error("emergency still latched from before the restart: %s", reason)
    if limits.disabled:
        _log.warning("safety rules switched off: %s", ", ".join(sorted(limits.disabled)))
    expected = now
    try:
        while True:
            now = loop.time()
            lag_s = max(0.0, now - expected)
            for m in watched.drain():
                watch.take(m)
            for order in orders.drain():
                was = reason
                limits, reason = _obey(order, limits, reason)
                watch.limits = limits
                if reason != was:
                    rule = OPERATOR_RULE if reason is not None else ""
            cmd = bus.latest(PistonCommand)
            commanded_out = (
                reason is not None
                or aborted is not None
                or (cmd is not None and cmd.setpoint_ticks == 0)
            )
            inputs, surfaced, confirmed_by = watch.inputs(now, surfacing, commanded_out, lag_s)
            findings = evaluate(inputs, limits)
            if reason is None:
                first = next((f for f in findings if f.action == Action.EMERGENCY), None)
                if first is not None:
                    reason, rule = first.cause, first.rule
                    _log.error("emergency ascent: %s", reason)
            if reason is None and aborted is None and abortable:
                aborted = next((f for f in findings if f.action == Action.ABORT), None)
                if aborted is not None:
                    _log.error("mission aborted, surfacing: %s", aborted.cause)
            warned_as = (Action.WARN,) if abortable else (Action.WARN, Action.ABORT)
            warnings = {f.rule: f.cause for f in findings if f.action in warned_as}
            # Logged once when a warning begins and once when it has been over for
            # WARN_QUIET_S: one that flickers does not flood the log.
            for key, cause in warnings.items():
                if key not in warned:
                    _log.warning("safety warning: %s", cause)
                warned[key] = (cause, now)
            for key, (cause, seen) in list(warned.items()):
                if key not in warnings and now - seen >= WARN_QUIET_S:
                    _log.info("safety warning over: %s", cause)
                    del warned[key]
            if reason is not None:
                action, why, by = Action.EMERGENCY.word, reason, rule
            elif aborted is not None:
                action, why, by = Action.ABORT.word, aborted.cause, aborted.rule
            elif warnings:
                action, why, by = Action.WARN.word, "", ""
            else:
                action, why, by = "", "", ""
            status = SafetyStatus(
                time_s=now,
                emergency=reason is not None,
                reason=why,
                surfaced=surfaced,
                confirmed_by=confirmed_by,
                action=action,
                rule=by,
                warnings="; ".join(warnings.values()),
                pressure_untrusted=watch.untrusted,
            )
            bus.publish(status)
            if ctx.arbiter is not None:
                ctx.arbiter.safety(status)
            expected = now + PERIOD_S
            await asyncio.sleep(PERIOD_S)
    finally:
        bus.unsubscribe(watched)
        bus.unsubscribe(orders)
