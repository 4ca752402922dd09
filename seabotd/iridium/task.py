"""The float's Iridium task (docs/iridium.md): when to open a session, what to send,
what to do with what comes back.

A session opens at the surface (a valid estimate above `[control] surface_depth_m`, or
safety knowing the float up):
- at the start of each surface waypoint (phase ``surface``), within what is left of it;
- at the end of a mission, before the daemon moves on (`final_session`);
- after an emergency, at once and then every `[iridium] idle_period_s`.

Each one sends the MO telemetry of the moment (`telemetry`, pure) and reads every MT
waiting. An MT is decoded and authenticated (`seabotd.iridium.codec.decode_mt`); a
refused one is named in the next MO (`last_mt_refusal`), never executed; an accepted one
acts through the same paths as a Zenoh command: a mission queued on the `MissionDesk`
(it replaces the current one at the next surface), `surface`, `abort` and
`clear-emergency` as `OperatorCommand`s, parameters set at once where a task takes them
and otherwise from the next mission.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime

from seabotd.bus import Bus
from seabotd.config import Config
from seabotd.drivers.gpio import GpioLine
from seabotd.drivers.iridium import IridiumModem
from seabotd.drivers.power import sleep_problem
from seabotd.errors import DeviceError, MissionError
from seabotd.hardware import Hardware
from seabotd.iridium.codec import (
    Abort,
    ClearEmergency,
    EmergencyCause,
    MtRefusal,
    MtRefused,
    NewMission,
    NewStart,
    Phase,
    SafetyState,
    SetParameters,
    SleepUntil,
    Surface,
    Telemetry,
    decode_mt,
    encode_telemetry,
)
from seabotd.iridium.link import run_session
from seabotd.iridium.session import SessionRecord, SessionSettings
from seabotd.messages import (
    BatteryState,
    DepthEstimate,
    DepthSetpoint,
    GnssFix,
    InternalSample,
    IridiumSession,
    OperatorCommand,
    SafetyStatus,
)
from seabotd.mission.model import with_start
from seabotd.net.link import CounterStore, MissionDesk, contradicted_now

_log = logging.getLogger("seabotd.iridium")
PERIOD_S = 1.0
FRESH_FIX_S = GnssFix.FRESH_S
MIN_BUDGET_S = 30.0
"""A surface waypoint with less than this left gets no session."""
SAFETY_SETTABLE = frozenset(
    ("safety.max_humidity_pct", "safety.min_pack_v", "safety.max_internal_pressure_pa")
)
"""Parameters the safety task takes at once (`OperatorCommand` set)."""


@dataclass
class DiveLog:
    """What the MO reports of the dives since the last one that got through."""

    max_depth_m: float = math.nan
    stops_done: int = 0
    last_mt_counter: int = 0
    last_refusal: MtRefusal = MtRefusal.NONE


def telemetry(
    utc: datetime,
    fix: GnssFix | None,
    safety: SafetyStatus | None,
    battery: BatteryState | None,
    inside: InternalSample | None,
    estimate: DepthEstimate | None,
    setpoint: DepthSetpoint | None,
    log: DiveLog,
) -> Telemetry:
    """The MO telemetry of the latest messages (pure)."""
    fixed = fix is not None and fix.positioned
    emergency = safety is not None and safety.emergency
    if emergency:
        phase = Phase.EMERGENCY
        surfaced = safety is not None and safety.surfaced
        state = SafetyState.EMERGENCY_SURFACED if surfaced else SafetyState.EMERGENCY
    else:
        phase = Phase.from_name(setpoint.phase) if setpoint is not None else Phase.IDLE
        aborted = safety is not None and safety.action == "abort"
        state = SafetyState.ABORTED if aborted else SafetyState.NOMINAL
    return Telemetry(
        time=utc,
        lat_deg=fix.lat_deg if fixed and fix else math.nan,
        lon_deg=fix.lon_deg if fixed and fix else math.nan,
        fix_quality=min(fix.fix_quality, 255) if fix is not None else 0,
        phase=phase,
        waypoint=setpoint.waypoint if setpoint is not None and setpoint.waypoint >= 0 else -1,
        safety=state,
        emergency_cause=(
            EmergencyCause.from_status(safety.rule, safety.reason)
            if safety is not None and safety.action in ("abort", "emergency")
            else EmergencyCause.NONE
        ),
        pack_v=(
            (battery.pack1_v, battery.pack2_v, battery.pack3_v, battery.pack4_v)
            if battery is not None
            else (math.nan,) * 4
        ),
        internal_pressure_pa=inside.pressure_pa if inside is not None else math.nan,
        internal_temperature_c=inside.temperature_c if inside is not None else math.nan,
        humidity_pct=inside.humidity_pct if inside is not None else math.nan,
        depth_m=estimate.depth_m if estimate is not None and estimate.valid else math.nan,
        max_depth_m=log.max_depth_m,
        stops_done=log.stops_done,
        last_mt_counter=log.last_mt_counter,
        last_mt_refusal=log.last_refusal,
    )


class IridiumTask:
    """The modem's sessions for the whole life of the daemon (across missions)."""

    def __init__(
        self,
        cfg: Config,
        bus: Bus,
        hardware: Hardware,
        desk: MissionDesk,
        key: bytes | None,
        counters: CounterStore,
    ) -> None:
        self.cfg = cfg
        self.bus = bus
        self.hardware = hardware
        self.desk = desk
        self.key = key
        self.counters = counters
        self.log = DiveLog(last_mt_counter=counters.last)
        self.idle_period_s = float(cfg.iridium.idle_period_s)
        self.records: list[SessionRecord] = []
        self._lock = asyncio.Lock()
        self._last_emergency_session = -math.inf
        """Kept across missions: a serving float in an emergency calls once a period."""
        self._line: GpioLine | None = None
        self._modem: IridiumModem | None = None
        ic = cfg.iridium
        self.settings = SessionSettings(
            min_signal=ic.min_signal,
            signal_wait_s=ic.signal_wait_s,
            backoff_initial_s=ic.backoff_initial_s,
            backoff_max_s=max(ic.backoff_max_s, ic.backoff_initial_s),
            command_timeout_s=cfg.modem.timeout_s,
            sbdix_timeout_s=ic.sbdix_timeout_s,
        )

    # -- when ----------------------------------------------------------------------------

    @property
    def busy(self) -> bool:
        """A session is under way."""
        return self._lock.locked()

    def at_surface(self) -> bool:
        est = self.bus.latest(DepthEstimate)
        safety = self.bus.latest(SafetyStatus)
        up = est is not None and est.valid and est.depth_m < self.cfg.control.surface_depth_m
        # Surfaced by the deadline alone is a guess: no session is opened on it.
        known = safety is not None and safety.surfaced and safety.confirmed_by != "deadline"
        return up or known

    async def run(
        self,
        surface_left_s: Callable[[int], float],
        start_left_s: Callable[[], float] | None = None,
    ) -> None:
        """Watch the mission for surface waypoints and emergencies; open the sessions.
        `surface_left_s(waypoint)` is how long the surface waypoint has left;
        `start_left_s()` how long until the mission starts: while the float waits for it
        at the surface, a session every `idle_period_s` (a correction can reach it), each
        ending before the start."""
        done_waypoints: set[int] = set()
        dived: set[int] = set()
        loop = asyncio.get_running_loop()
        waited_session_s = -math.inf
        while True:
            await asyncio.sleep(PERIOD_S)
            est = self.bus.latest(DepthEstimate)
            sp = self.bus.latest(DepthSetpoint)
            deepest = self.log.max_depth_m
            if est is not None and est.valid and not est.depth_m <= deepest:
                self.log.max_depth_m = est.depth_m
            if sp is not None and sp.phase == "dive" and sp.waypoint not in dived:
                dived.add(sp.waypoint)
                self.log.stops_done += 1
            safety = self.bus.latest(SafetyStatus)
            if not self.at_surface():
                continue
            if safety is not None and safety.emergency:
                await self.emergency_session()
                continue
            if (
                start_left_s is not None
                and sp is not None
                and sp.phase == "waiting"
                and sp.waypoint == -1
                and loop.time() - waited_session_s >= self.idle_period_s
            ):
                left = min(self.cfg.iridium.session_budget_s, start_left_s())
                if left >= MIN_BUDGET_S:
                    waited_session_s = loop.time()
                    await self.session(left, "waiting for the start")
                continue
            if sp is not None and sp.phase == "surface" and sp.waypoint not in done_waypoints:
                done_waypoints.add(sp.waypoint)
                left = min(self.cfg.iridium.session_budget_s, surface_left_s(sp.waypoint))
                if left >= MIN_BUDGET_S:
                    await self.session(left, f"surface waypoint {sp.waypoint}")

    async def final_session(self) -> None:
        """The session at the end of a mission (the float at the surface)."""
        await self.session(self.cfg.iridium.session_budget_s, "end of mission")

    async def emergency_session(self) -> None:
        """A session for the emergency latched now, unless one took place within
        `idle_period_s` (checked once the modem is free: two callers make one session)."""
        loop = asyncio.get_running_loop()
        async with self._lock:
            if loop.time() - self._last_emergency_session < self.idle_period_s:
                return
            self._last_emergency_session = loop.time()
            await self._session(self.cfg.iridium.session_budget_s, "emergency")

    # -- a session -----------------------------------------------------------------------

    async def session(self, budget_s: float, why: str) -> SessionRecord | None:
        async with self._lock:
            return await self._session(budget_s, why)

    async def _fresh_fix(self, wait_s: float) -> None:
        """Wait (at most `wait_s`) for a GNSS fix taken now, not before the dive."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + wait_s
        while loop.time() < deadline:
            fix = self.bus.latest(GnssFix)
            if fix is not None and fix.fix_quality > 0 and loop.time() - fix.time_s < FRESH_FIX_S:
                return
            await asyncio.sleep(min(PERIOD_S, deadline - loop.time()))

    async def _session(self, budget_s: float, why: str) -> SessionRecord | None:
        bus = self.bus
        loop = asyncio.get_running_loop()
        started = loop.time()
        await self._fresh_fix(min(self.cfg.iridium.fix_wait_s, budget_s / 2))
        budget_s -= loop.time() - started
        mo = encode_telemetry(
            telemetry(
                self.hardware.utc.now(),
                bus.latest(GnssFix),
                bus.latest(SafetyStatus),
                bus.latest(BatteryState),
                bus.latest(InternalSample),
                bus.latest(DepthEstimate),
                bus.latest(DepthSetpoint),
                self.log,
            )
        )
        try:
            if self._line is None:
                self._line = self.hardware.gpio["modem_power"]()
            if self._modem is None:
                # The port stays open between sessions (the modem is powered off).
                stream = await self.hardware.serial["modem"]()
                self._modem = IridiumModem(
                    stream,
                    timeout_s=self.cfg.modem.timeout_s,
                    sbdix_timeout_s=self.settings.sbdix_timeout_s,
                )
        except DeviceError as exc:
            _log.warning("Iridium session (%s) not opened: %s", why, exc)
            return None
        record = await run_session(self._modem, self._line, mo, budget_s, settings=self.settings)
        if any("end of stream" in e or "I/O" in e for e in record.errors):
            # The port itself failed (a USB adapter gone): opened again next time.
            modem, self._modem = self._modem, None
            await modem.close()
        self.records.append(record)
        if record.mo_sent:
            self.log.max_depth_m = math.nan
            self.log.stops_done = 0
            self.log.last_refusal = MtRefusal.NONE
        for payload in record.mt:
            await self._take(payload)
        last = next((a.result for a in reversed(record.attempts) if a.result is not None), None)
        bus.publish(
            IridiumSession(
                time_s=asyncio.get_running_loop().time(),
                why=why,
                mo_bytes=len(mo),
                mo_hex=mo.hex(),
                mo_sent=record.mo_sent,
                momsn=record.momsn if record.momsn is not None else -1,
                attempts=len(record.attempts),
                mo_status=last.mo_status if last is not None else -1,
                sbdix=";".join(
                    "-"
                    if a.result is None
                    else ",".join(
                        str(c)
                        for c in (
                            a.result.mo_status,
                            a.result.momsn,
                            a.result.mt_status,
                            a.result.mtmsn,
                            a.result.mt_length,
                            a.result.mt_queued,
                        )
                    )
                    for a in record.attempts
                ),
                signal=record.signal[-1] if record.signal else -1,
                mt_received=len(record.mt),
                duration_s=record.duration_s,
                end=record.end.name.lower(),
                detail=record.detail,
            )
        )
        # A session that sent is news for the log file, one that did not for the operator.
        _log.log(
            logging.INFO if record.mo_sent else logging.WARNING,
            "Iridium session (%s): %s, %d attempts, %d MT, %.0f s: %s",
            why,
            "MO sent" if record.mo_sent else "MO not sent",
            len(record.attempts),
            len(record.mt),
            record.duration_s,
            record.detail,
        )
        return record

    # -- what comes back -----------------------------------------------------------------

    def _refuse(self, cause: MtRefusal, detail: str) -> None:
        _log.warning("MT refused (%s): %s", cause.name.lower(), detail)
        self.log.last_refusal = cause

    async def _take(self, payload: bytes) -> None:
        if self.key is None:
            self._refuse(MtRefusal.NO_KEY, "no [iridium] key_file")
            return
        try:
            mt = decode_mt(payload, self.key, self.counters.last)
        except MtRefused as refused:
            self._refuse(refused.cause, str(refused))
            return
        command = mt.command
        mission = None
        if isinstance(command, NewMission | NewStart):
            current = self.desk.current
            source = f"MT {mt.counter}"
            if isinstance(command, NewStart) and current is None:
                self._refuse(MtRefusal.UNSUPPORTED, "a new start, but no mission to keep")
                return
            from seabotd.mission.accept import accept_mission, unchecked

            try:
                if isinstance(command, NewMission):
                    mission = command.mission
                else:
                    # Checked as a file with that start would be (a copy with the new
                    # start skipped the start's bounds: 2136 was accepted).
                    assert current is not None
                    mission = with_start(current, command.start, source)
                utc = self.hardware.utc
                now = utc.now() if utc.synchronised else None
                for warning in await asyncio.to_thread(
                    accept_mission, mission, self.cfg, source, now
                ):
                    _log.warning("%s", warning)
            except MissionError as exc:
                self._refuse(MtRefusal.MISSION_REFUSED, str(exc))
                return
            except Exception as exc:  # refused with its reason, never a dead Iridium task
                self._refuse(MtRefusal.MISSION_REFUSED, unchecked(source, exc))
                return
        elif isinstance(command, SleepUntil):
            problem = sleep_problem(
                command.until, self.hardware.utc.now(), self.bus.latest(SafetyStatus)
            )
            if problem is not None:
                cause = MtRefusal.UNSUPPORTED if "emergency" in problem else MtRefusal.OUT_OF_BOUNDS
                self._refuse(cause, f"sleep until {command.until.isoformat()}: {problem}")
                return
        elif isinstance(command, SetParameters):
            for name, value in command.values:
                problem = contradicted_now(self.bus, name, value)
                if problem is not None:
                    self._refuse(MtRefusal.OUT_OF_BOUNDS, f"MT {mt.counter}: {problem}")
                    return
        try:
            await asyncio.to_thread(self.counters.save, mt.counter)
        except OSError as exc:
            # Not remembered, it could be replayed: not executed (the shore hears why).
            self._refuse(
                MtRefusal.OTHER,
                f"MT {mt.counter}: cannot keep its counter ({exc.strerror or exc}): not executed",
            )
            return
        self.log.last_mt_counter = mt.counter
        loop_time = asyncio.get_running_loop().time()
        _log.warning("MT %d accepted: %s", mt.counter, type(command).__name__)
        if mission is not None:
            await self.desk.queue_upload(mission, f"iridium-{mt.counter}")
            return
        if isinstance(command, SleepUntil):
            self.desk.sleep_until = command.until
            return

        def order(name: str, key: str = "", value: float = math.nan) -> None:
            self.bus.publish(
                OperatorCommand(
                    time_s=loop_time,
                    command=name,
                    key=key,
                    value=value,
                    counter=mt.counter,
                    source="iridium",
                )
            )

        if isinstance(command, Surface):
            order("surface")
        elif isinstance(command, Abort):
            order("abort")
        elif isinstance(command, ClearEmergency):
            order("clear-emergency")
        elif isinstance(command, SetParameters):
            for name, value in command.values:
                if name in SAFETY_SETTABLE:
                    order("set", name, value)
                elif name == "iridium.idle_period_s":
                    self.idle_period_s = value
                self.desk.overrides[name] = value
