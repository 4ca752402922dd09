"""The daemon: every task of the float in one `asyncio.TaskGroup`.

The float or its simulation differ only in the `Hardware` handed to it
(`seabotd.hardware`): the I2C bus, the serial ports, the SPI devices, the GPIO lines and
the UTC clock.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import replace
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from seabotd.bus import Bus
from seabotd.clock import GnssUtcClock, parse_utc
from seabotd.config import Config
from seabotd.control.task import run_depth_control
from seabotd.design.arrival import Predictor
from seabotd.design.rules import ascent_time_s, energy_needed_wh
from seabotd.devices import DEVICES
from seabotd.drivers.bme280 import run_internal_sensor
from seabotd.drivers.bsd89 import run_pressure_sensor
from seabotd.drivers.gnss import run_gnss
from seabotd.drivers.i2c import HealthReporter, init_until_ready
from seabotd.drivers.icm20948 import run_imu
from seabotd.drivers.piston import KEEP_REFERENCE, PistonNotReady, run_piston
from seabotd.drivers.power import led_pattern, run_power
from seabotd.drivers.serial import ByteStream
from seabotd.drivers.spi import SpiDevice
from seabotd.drivers.thrusters import run_thrusters
from seabotd.drivers.tsys01 import run_water_temperature
from seabotd.estimation.depth import surface_pressure_pa
from seabotd.hardware import Hardware, SpiOpener
from seabotd.immutable import immutable
from seabotd.messages import (
    BatteryState,
    DepthEstimate,
    DepthSetpoint,
    DeviceHealth,
    GnssFix,
    InternalSample,
    NavigationResult,
    PistonState,
    PressureSample,
    SafetyStatus,
    SimTruth,
    ThrusterCommand,
)
from seabotd.mission.life import (
    FINAL,
    Ending,
    Life,
    Phase,
    PreDive,
    PreDiveFacts,
    PreDiveLimits,
    pre_dive_problems,
)
from seabotd.mission.model import Mission, format_mission
from seabotd.mission.plan import MissionPlan
from seabotd.mission.runner import RECALLED, REFUSED, REPLACED, run_mission
from seabotd.net.link import CounterStore, FloatLink, MissionDesk
from seabotd.notify import SystemdNotifier

if TYPE_CHECKING:
    from seabotd.iridium.task import IridiumTask
    from seabotd.mission.spool import Spool
from seabotd.recorder import open_recorder, run_recorder
from seabotd.safety.arbiter import Arbiter
from seabotd.safety.rules import SafetyLimits, SurfacingMonitor
from seabotd.safety.watchdog import SafetyContext, run_safety
from seabotd.sim.report import MissionReport, MissionSummary
from seabotd.state import FloatState, StateError, StateFile, StateKeeper, mission_digest


@immutable
class RunResult:
    mcap_path: Path | None
    summary: MissionSummary | None
    sim_time_s: float
    wall_time_s: float
    failure: str | None = None
    """Why the mission did not run as planned (an emergency, a device, a rule): exit 1."""
    failure_is_preflight: bool = False
    """The float refused to dive (the preflight checks): the mission never started."""
    sleeping_until: datetime | None = None
    """The float asked the power board to cut its power and wake it then (UTC)."""
    warnings: str = ""
    """Safety's warnings still standing when the run ended (a leak detector lost for
    good is one: the mission may still have run as planned)."""


_log = logging.getLogger("seabotd.daemon")

ZENOH_READY_WAIT_S = 10.0
"""Longest the serving daemon waits for its Zenoh session before its first run (and
READY=1): a session normally opens in well under a second."""
_gnss_log = logging.getLogger("seabotd.gnss")
_imu_log = logging.getLogger("seabotd.imu")
LOOPS_ALIVE_S = 5.0
"""Control and safety silent this long: stop feeding the power board's watchdog."""
GNSS_REOPEN_S = 5.0
SPI_REOPEN_S = 5.0
MAX_ASCENT_S = 3600.0
"""Ascent time assumed when eq. 19 says the float cannot rise from its depth limit."""


PREFLIGHT_RETRY_S = 2.0
RECORDER_DOWN_AFTER_S = 1.0


async def preflight(cfg: Config, hardware: Hardware) -> str | None:
    """Check that the devices the float cannot dive without (`seabotd.devices`,
    required) answer with the right identity, as `probe` does, every
    `PREFLIGHT_RETRY_S` for up to `[safety] preflight_s`: None when they all answer as
    expected, else why not (one line per device)."""
    from seabotd.probe import probe_devices

    required = {d.id for d in DEVICES if d.required}
    loop = asyncio.get_running_loop()
    deadline = loop.time() + cfg.safety.preflight_s
    while True:
        rows = await probe_devices(cfg, hardware, only=required, readings=False)
        bad = [r.problem for r in rows if not r.ok]
        if not bad:
            return None
        now = loop.time()
        if now >= deadline:
            return "refusing to dive: " + "; ".join(bad)
        await asyncio.sleep(min(PREFLIGHT_RETRY_S, deadline - now))


class HullReference:
    """The hull's gas-law reference (P0 Pa, T0 K inside), taken once and kept from run
    to run (and in the state, across restarts): a slow leak is measured against the
    hull as it was sealed, not as each mission found it."""

    def __init__(
        self,
        value: tuple[float, float] | None = None,
        save: Callable[[tuple[float, float]], None] | None = None,
    ) -> None:
        self.value = value
        self._save = save

    def keep(self, value: tuple[float, float]) -> None:
        self.value = value
        if self._save is not None:
            self._save(value)


class _MissionOver(Exception):
    """Raised inside the task group to stop every task once the mission is over."""


def silence_limits(cfg: Config) -> dict[str, float]:
    """How long each watched device may stay silent: `[safety] max_silence_s` (the
    batteries `max_battery_silence_s`), or three of its periods when that is longer
    (the IMU samples at 1 Hz under water)."""
    sf = cfg.safety
    sensor = sf.max_silence_s
    return {
        "pressure": max(sensor, 3.0 * cfg.pressure_sensor.period_s),
        "internal_sensor": max(sensor, 3.0 * cfg.internal_sensor.period_s),
        "water_temperature": max(sensor, 3.0 * cfg.water_temperature.period_s),
        "imu": max(sensor, 3.0 * cfg.imu.submerged_period_s),
        "power": max(sf.max_battery_silence_s, 3.0 * cfg.power.period_s),
    }


def safety_rules(cfg: Config, mission: Mission) -> tuple[SafetyLimits, SurfacingMonitor]:
    """The safety limits of this mission, and how its surfacing is confirmed.

    The depth limit is the mission's deepest stop (a temperature mode's window bottom)
    plus `[safety] depth_margin_m`. The
    ascent time is eq. 19's, from that limit plus one more margin (the deepest the float
    may be when the sensor lied), with the piston fully out, times
    `ascent_time_factor`; without a readable piston the board's firmware watchdog and a
    full stroke come first.
    """
    sf, flt = cfg.safety, cfg.float
    deepest = max(w.deepest_m for w in mission.waypoint)
    max_depth = min(deepest, cfg.mission.max_depth_m) + sf.depth_margin_m
    ascent = ascent_time_s(
        flt.a, flt.b, flt.chi_m2, flt.piston_volume_max_m3, max_depth + sf.depth_margin_m
    )
    ascent_s = sf.ascent_time_factor * ascent if math.isfinite(ascent) else MAX_ASCENT_S
    stroke_m3 = flt.piston_stroke_ticks * flt.piston_tick_volume_m3
    stroke_s = stroke_m3 / flt.piston_rate_max_m3_s
    limits = SafetyLimits(
        max_depth_m=max_depth,
        max_estimate_outage_s=sf.max_estimate_outage_s,
        max_piston_outage_s=sf.max_piston_outage_s,
        max_surface_wait_s=cfg.mission.max_surface_wait_s,
        max_humidity_pct=sf.max_humidity_pct,
        max_internal_pressure_pa=sf.max_internal_pressure_pa,
        min_pack_v=sf.min_pack_v,
        depth_limit_s=sf.depth_limit_s,
        piston_switches_s=sf.piston_switches_s,
        max_hull_pressure_rise_pa=sf.max_hull_pressure_rise_mbar * 100.0,
        seafloor_s=sf.seafloor_s,
        seafloor_velocity_m_s=sf.seafloor_velocity_m_s,
        max_control_silence_s=sf.max_control_silence_s,
        max_overrun_s=sf.max_overrun_s,
        min_free_disk_bytes=sf.min_free_disk_mb * 1e6,
        max_no_fix_s=sf.max_no_fix_s,
        max_loop_lag_s=sf.max_loop_lag_s,
        # The piston's reach, as the priors are checked (seabotd.config).
        v0_range_m3=(-stroke_m3, 2.0 * stroke_m3),
        max_abs_chi_m2=sf.max_abs_chi_m2,
        estimator_diverged_s=sf.estimator_diverged_s,
        disabled=frozenset(sf.disabled_rules),
    )
    blind_s = cfg.piston.firmware_watchdog_s + stroke_s + ascent_s
    return limits, SurfacingMonitor(ascent_s, blind_s)


def energy_need(cfg: Config, end_s: float) -> Callable[[float], float]:
    """Loop time -> what the rest of the mission (until `end_s`) needs from the
    batteries (`seabotd.design.rules.energy_needed_wh` over the time left)."""

    def need(now: float) -> float:
        return energy_needed_wh(cfg, max(0.0, end_s - now))

    return need


async def _gnss(bus: Bus, cfg: Config, open_gnss: Callable[[], Awaitable[ByteStream]]) -> None:
    """The GNSS task on the receiver's stream, opened (and reopened after a failure: a
    port at end of stream or in error, which `run_gnss` returns on) every
    `GNSS_REOPEN_S` until it opens: no fix is needed to dive."""
    health = HealthReporter(bus, "gnss", _gnss_log)
    while True:
        stream = await init_until_ready(open_gnss, health, retry_s=GNSS_REOPEN_S, prefix="")
        try:
            await run_gnss(bus, stream, cfg.gnss, health)
        finally:
            await stream.close()


async def _imu(bus: Bus, cfg: Config, open_spi: SpiOpener, submerged: Callable[[], bool]) -> None:
    """The IMU task on its SPI device, whose opening is tried every `SPI_REOPEN_S`
    until it succeeds: the float dives without a heading. `run_imu` never returns."""

    async def open_device() -> SpiDevice:
        return open_spi()

    health = HealthReporter(bus, "imu", _imu_log)
    spi = await init_until_ready(open_device, health, retry_s=SPI_REOPEN_S, prefix="")
    await run_imu(bus, spi, cfg.imu, submerged)


async def _feed_systemd(notifier: SystemdNotifier, alive: Callable[[], bool]) -> None:
    """WATCHDOG=1 at half systemd's `WatchdogSec=`, only while the control and safety
    loops are alive (not merely the event loop): a stalled loop gets the daemon killed
    and restarted, while the piston board's own watchdog surfaces the float."""
    period = notifier.watchdog_period_s()
    if period is None:
        return
    while True:
        if alive():
            notifier.watchdog()
        await asyncio.sleep(period / 2.0)


async def _navigate(
    bus: Bus,
    cfg: Config,
    mission: Mission,
    left_s: Callable[[int], float],
    actuate: Callable[[ThrusterCommand], None],
) -> None:
    """At each surface waypoint with a `goto`: drive the thrusters there
    (`seabotd.navigation`) until it is reached, the time limit, or the waypoint's end,
    and publish how it ended (`NavigationResult`)."""
    from seabotd.navigation.law import NavigationSettings, NavTarget
    from seabotd.navigation.task import run_navigation

    settings = NavigationSettings(**cfg.navigation.model_dump())
    setpoints = bus.subscribe(DepthSetpoint, maxsize=16)
    loop = asyncio.get_running_loop()
    # The mission may have published its first set point before this task ran.
    first = bus.latest(DepthSetpoint)
    try:
        while True:
            sp = first if first is not None else await setpoints.get()
            first = None
            if sp.phase != "surface" or not 0 <= sp.waypoint < len(mission.waypoint):
                continue
            goto = mission.waypoint[sp.waypoint].goto
            if goto is None:
                continue
            left = left_s(sp.waypoint)
            limit = min(goto.time_limit_s or left, left)
            if limit <= 0:
                continue
            target = NavTarget(goto.lat_deg, goto.lon_deg, goto.radius_m, limit, goto.hold_s)
            started = loop.time()
            nav = asyncio.create_task(
                run_navigation(
                    bus,
                    settings,
                    target,
                    surface_depth_m=cfg.control.surface_depth_m,
                    actuate=actuate,
                )
            )
            try:
                # The waypoint's end cuts it short (the thrusters are stopped on the way out).
                result = await asyncio.wait_for(asyncio.shield(nav), timeout=left)
            except TimeoutError:
                nav.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await nav
                bus.publish(
                    NavigationResult(
                        loop.time(),
                        sp.waypoint,
                        False,
                        "waypoint_end",
                        math.nan,
                        loop.time() - started,
                        math.nan,
                    )
                )
                continue
            _log.warning(
                "goto of waypoint %d: %s, %.1f m from the target after %.0f s",
                sp.waypoint,
                result.end,
                result.distance_m,
                result.elapsed_s,
            )
            bus.publish(
                NavigationResult(
                    loop.time(),
                    sp.waypoint,
                    result.reached,
                    result.end,
                    result.distance_m,
                    result.elapsed_s,
                    result.time_to_reach_s,
                )
            )
    finally:
        bus.unsubscribe(setpoints)


async def _learn_utc(bus: Bus, clock: GnssUtcClock) -> None:
    """Set the UTC clock from every GNSS fix that carries a date and time."""
    fixes = bus.subscribe(GnssFix, maxsize=16)
    try:
        while True:
            fix = await fixes.get()
            if not fix.utc:
                continue
            try:
                utc = parse_utc(fix.utc)
            except ValueError:
                continue
            first = not clock.synchronised
            clock.learn(fix.time_s, utc)
            if first:
                _gnss_log.warning("UTC synchronised from GNSS: %s", fix.utc)
    finally:
        bus.unsubscribe(fixes)


async def _feed_report(bus: Bus, report: MissionReport, cfg: Config) -> None:
    """Feed the truth and the estimates to the per-stop report, once a second."""
    sub = bus.subscribe(SimTruth, DepthEstimate, maxsize=1_000_000)
    sim = cfg.sim

    def drain() -> None:
        for msg in sub.drain():
            if isinstance(msg, SimTruth):
                report.add_truth(msg.time_s, msg.depth_m, msg.piston_volume_m3, msg.motor_time_s)
            elif isinstance(msg, DepthEstimate):
                z = max(msg.depth_m, 0.0)
                true_eq = sim.chi_m2 * z + sim.chi2_m * z * z - sim.piston_offset_m3
                est_eq = msg.chi_m2 * z - msg.v0_m3
                report.add_estimate(
                    msg.time_s,
                    (msg.depth_m, msg.velocity_m_s, msg.v0_m3, msg.chi_m2),
                    est_eq - true_eq,
                )

    try:
        while True:
            await asyncio.sleep(1.0)
            drain()
    finally:
        drain()
        bus.unsubscribe(sub)


async def run_daemon(
    cfg: Config,
    mission: Mission,
    *,
    hardware: Hardware | None = None,
    log_path: Path | None = None,
    progress: Callable[[float], None] | None = None,
    bus: Bus | None = None,
    notifier: SystemdNotifier | None = None,
    desk: MissionDesk | None = None,
    iridium: IridiumTask | None = None,
    keeper: StateKeeper | None = None,
    idle: bool = False,
    piston_ticks: int | None = None,
    surface_pa: float = math.nan,
    say_stopping: bool = True,
    pre_dive: bool = False,
    until: Callable[[], bool] | None = None,
    self_test: bool = True,
    hull: HullReference | None = None,
    latched: str = "",
) -> RunResult:
    """Run `mission` to its end on `hardware`: the simulated float when None (on the
    running loop's clock, virtual when it is a `VirtualTimeLoop`). `notifier` tells
    systemd when the float is ready (its required devices answered) and feeds its
    watchdog while the control and safety loops are alive. With `pre_dive` (a mission
    not begun yet) its first dive waits at the surface for the pre-dive checks
    (`seabotd.mission.life`); `until()` true ends the run at its next safe point, as a
    new mission would. Without `self_test` the required devices are not probed first
    (the caller just did). `hull` carries the hull's gas-law reference from run to run;
    `latched` an emergency latched before this run, when there is no `keeper` (whose
    state holds it otherwise)."""
    loop = asyncio.get_running_loop()
    wall0 = time.perf_counter()
    t0 = loop.time()
    bus = Bus() if bus is None else bus
    if hardware is None:
        from seabotd.sim.hardware import sim_hardware

        hardware, _ = sim_hardware(cfg, mission, loop, bus.publish)
    i2c, utc = hardware.i2c, hardware.utc
    simulated = hardware.simulated

    arbiter = Arbiter(bus.publish, at_surface=lambda: not submerged())

    def loops_alive() -> bool:
        """Control (its own requests, not the arbiter's emergency commands) and safety
        are still publishing: the power board's and systemd's watchdogs may be fed."""
        now = loop.time()
        request_s, status = arbiter.last_request_s, bus.latest(SafetyStatus)
        # Before their first message of this run they are starting (each start is
        # bounded); a message of the mission before says nothing of these loops.
        return (request_s < t0 or now - request_s <= LOOPS_ALIVE_S) and (
            status is None or status.time_s < t0 or now - status.time_s <= LOOPS_ALIVE_S
        )

    notifier = SystemdNotifier({}) if notifier is None else notifier
    notifier.status("preflight: checking the pressure sensor, piston and power boards")
    refused = await preflight(cfg, hardware) if self_test else None
    if refused is not None:
        _log.error("%s", refused)
        notifier.status(refused)
        return RunResult(
            mcap_path=None,
            summary=None,
            sim_time_s=loop.time() - t0,
            wall_time_s=time.perf_counter() - wall0,
            failure=refused,
            failure_is_preflight=True,
        )

    def submerged() -> bool:
        """Below the surface band by the latest estimate (the IMU samples slower there)."""
        est = bus.latest(DepthEstimate)
        return est is not None and est.depth_m > cfg.control.surface_depth_m

    start = utc.now() if mission.start == "now" else mission.start
    assert isinstance(start, datetime)
    plan = MissionPlan(mission, cfg.control.limit_velocity_m_s, cfg.control.transition_depth_m)
    start_loop = loop.time() + (start - utc.now()).total_seconds()
    report = (
        MissionReport(
            plan,
            cfg.float,
            start_s=start_loop,
            reached_before=frozenset(keeper.resume_reached() if keeper is not None else ()),
        )
        if simulated
        else None
    )
    recorder = None
    no_log = ""  # why the run has no log, when it should have one
    if log_path is not None and cfg.recorder.enabled:
        try:
            # In a thread: recovering a crashed run's log can take the whole
            # `recover_s`, during which signals must still be heard. A dive taken up
            # after a restart (`surface_pa` given) is not kept waiting for it: the next
            # run recovers the log.
            stop_recovery = threading.Event()
            try:
                recorder = await asyncio.to_thread(
                    open_recorder,
                    log_path,
                    cfg.float_id,
                    cfg.recorder,
                    utc.utc_ns,
                    durable=not simulated,
                    clock=loop.time,
                    recover=math.isnan(surface_pa),
                    stop=stop_recovery,
                )
            except asyncio.CancelledError:
                stop_recovery.set()  # the thread ends at its next record, makes no file
                raise
        except OSError as exc:
            # A full or broken log disk never stops the float: it runs unrecorded, the
            # recorder down, and safety decides (its disk rule warns).
            no_log = f"cannot start the log {log_path}: {exc.strerror or exc}"
            _log.error("recorder: %s: running without a log", no_log)
    limits, surfacing = safety_rules(cfg, mission)
    mission_end_s = start_loop + plan.duration_s + surfacing.ascent_s

    def landing_allowed() -> bool:
        sp = bus.latest(DepthSetpoint)
        return (
            sp is not None
            and sp.phase == "dive"
            and 0 <= sp.waypoint < len(mission.waypoint)
            and mission.waypoint[sp.waypoint].seafloor
        )

    def led() -> int:
        status = bus.latest(SafetyStatus)
        return led_pattern(status is not None and status.emergency, not submerged())

    need_wh = energy_need(cfg, mission_end_s)
    safety_context = SafetyContext(
        mission_end_s=mission_end_s,
        energy_needed_wh=need_wh,
        landing_allowed=landing_allowed,
        disk_path=log_path.parent if log_path is not None and recorder is not None else None,
        silence_s=silence_limits(cfg),
        jump_noise_pa=cfg.pressure_sensor.jump_noise_pa,
        full_scale_pa=cfg.pressure_sensor.full_scale_pa,
        max_rate_pa_s=cfg.pressure_sensor.max_rate_pa_s,
        rho_g=cfg.float.water_density_kg_m3 * cfg.float.gravity_m_s2,
        arbiter=arbiter,
        hull_reference=hull.value if hull is not None else None,
        keep_hull_reference=hull.keep if hull is not None else None,
    )
    outcome: list[str | None] = []
    resumed_run = keeper is not None and keeper.resuming
    reached_before = keeper.resume_reached() if keeper is not None else set()
    skipped_before = keeper.resume_skipped() if keeper is not None else 0
    pre_dive_limits = PreDiveLimits(
        cfg.safety.max_humidity_pct,
        cfg.safety.max_internal_pressure_pa,
        frozenset(cfg.safety.disabled_rules),
    )

    def pre_dive_check() -> PreDive:
        battery, inside = bus.latest(BatteryState), bus.latest(InternalSample)
        status = bus.latest(SafetyStatus)
        facts = PreDiveFacts(
            clock_synchronised=utc.synchronised,
            energy_wh=battery.remaining_wh if battery is not None else None,
            energy_needed_wh=need_wh(loop.time()),
            humidity_pct=inside.humidity_pct if inside is not None else None,
            internal_pressure_pa=inside.pressure_pa if inside is not None else None,
            emergency=None if status is None else status.reason if status.emergency else "",
        )
        verdict = pre_dive_problems(facts, pre_dive_limits)
        if verdict.clear and keeper is not None:
            keeper.save(pre_dive_passed=True)
        if verdict.clear:
            _log.info(
                "pre-dive checks passed: clock synchronised, %.0f Wh for %.0f Wh needed, hull dry",
                facts.energy_wh,
                facts.energy_needed_wh,
            )
        return verdict

    def replacement() -> bool:
        return (until is not None and until()) or (
            desk is not None and (desk.replaces(idle) or desk.sleep_until is not None)
        )

    async def mission_task() -> None:
        outcome.append(
            await run_mission(
                bus,
                plan,
                start,
                utc,
                cfg.control.surface_depth_m,
                progress,
                # Idle, an emergency does not end the period: the float stays up, latched.
                emergency_surfaced_s=math.inf if idle else cfg.safety.surfaced_s,
                replacement=replacement if desk is not None or until is not None else None,
                alpha_m=cfg.control.alpha_m,
                pre_dive=pre_dive_check if pre_dive else None,
                pre_dive_wait_s=cfg.mission.max_surface_wait_s,
                resumed=resumed_run,
                iridium_busy=(lambda: iridium.busy) if iridium is not None else None,
                iridium_wait_s=cfg.iridium.session_budget_s,
                reached=reached_before,
                on_reached=keeper.reached_stop if keeper is not None else None,
                skipped=skipped_before,
                on_skipped=keeper.skipped_stops if keeper is not None else None,
                reach_s=Predictor(cfg).from_surface_s,
            )
        )
        if iridium is not None and not idle and outcome[0] != REPLACED and iridium.at_surface():
            # The end of mission's session, while every task still runs (control keeps
            # the piston out, safety watches, systemd's watchdog is fed). After a
            # replacement the surface waypoint's session just took place.
            latched_before = _emergency(bus)
            await iridium.final_session()
            if _emergency(bus) and not latched_before:
                # Latched during the session, whose message said all was well: the
                # shore hears of it in a session of its own.
                await iridium.emergency_session()
        status = bus.latest(SafetyStatus)
        if outcome[0] is None and status is not None and status.emergency:
            # The mission had ended well, but an emergency latched before the run did:
            # the run failed, and says why.
            outcome[0] = f"{status.reason} (after the mission's end)"
        raise _MissionOver

    not_ready: list[str] = []
    # Taken now: `keeper.resumed()`, once the tasks are made, forgets what it resumes.
    resume_ticks = (
        keeper.resume_ticks()
        if keeper is not None and keeper.resume_ticks() is not None
        else piston_ticks
    )

    async def piston_task() -> None:
        try:
            await run_piston(
                bus,
                i2c,
                cfg.piston,
                cfg.float.piston_tick_volume_m3,
                stroke_ticks=cfg.float.piston_stroke_ticks,
                resume_ticks=resume_ticks,
            )
        except PistonNotReady as exc:
            # The float cannot be driven: a device problem, as a failed preflight is
            # (its reset drives the piston out, so the float is up or on its way).
            not_ready.append(f"refusing to dive: {exc}")
            _log.error("%s", not_ready[0])
            notifier.status(not_ready[0])
            raise _MissionOver from None

    notifier.ready(f"running mission: {len(mission.waypoint)} waypoints")
    try:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(_feed_systemd(notifier, loops_alive), name="systemd")
            if recorder is not None:
                tg.create_task(run_recorder(bus, recorder, cfg.recorder), name="recorder")
            elif no_log:
                tg.create_task(_recorder_down(bus, no_log), name="recorder")
            if report is not None:
                tg.create_task(_feed_report(bus, report, cfg), name="report")
            tg.create_task(run_pressure_sensor(bus, i2c, cfg.pressure_sensor), name="pressure")
            tg.create_task(piston_task(), name="piston")
            tg.create_task(
                run_internal_sensor(bus, i2c, cfg.internal_sensor), name="internal_sensor"
            )
            tg.create_task(
                run_water_temperature(bus, i2c, cfg.water_temperature), name="water_temperature"
            )
            tg.create_task(
                run_power(bus, i2c, cfg.power, cfg.float.battery_capacity_wh, loops_alive, led=led),
                name="power",
            )
            tg.create_task(run_thrusters(bus, i2c, cfg.thrusters), name="thrusters")
            tg.create_task(_gnss(bus, cfg, hardware.serial["gnss"]), name="gnss")
            tg.create_task(_imu(bus, cfg, hardware.spi["imu"], submerged), name="imu")
            if isinstance(utc, GnssUtcClock):
                tg.create_task(_learn_utc(bus, utc), name="utc")
            resume_pa = surface_pa
            if keeper is not None and math.isfinite(keeper.resume_surface_pa()):
                resume_pa = keeper.resume_surface_pa()
            tg.create_task(
                run_depth_control(bus, cfg, resume_pa, arbiter.piston), name="depth_control"
            )
            if keeper is not None:
                latched = keeper.state.emergency
            # A resumed mission that safety had aborted stays aborted.
            aborted = keeper.resume_aborted() if keeper is not None else ""
            tg.create_task(
                run_safety(
                    bus,
                    limits,
                    surfacing,
                    cfg.safety.confirm_samples,
                    latched,
                    safety_context,
                    aborted,
                    # Idle at the surface there is no mission to give up: aborts warn.
                    abortable=not idle,
                ),
                name="safety",
            )
            if keeper is not None:
                keeper.resumed()
                tg.create_task(keeper.run(bus), name="state")
            tg.create_task(mission_task(), name="mission")

            def surface_left_s(waypoint: int) -> float:
                """How long the surface waypoint has left (its duration)."""
                end = plan.waypoint_start_s(waypoint) + mission.waypoint[waypoint].duration_s
                return end - (utc.now() - start).total_seconds()

            def session_left_s(waypoint: int) -> float:
                """The same, with its wait for an Iridium session (`wait.iridium`)."""
                wait = mission.waypoint[waypoint].wait
                extra = cfg.iridium.session_budget_s if wait is not None and wait.iridium else 0
                return surface_left_s(waypoint) + extra

            def start_left_s() -> float:
                return (start - utc.now()).total_seconds()

            if iridium is not None:
                tg.create_task(iridium.run(session_left_s, start_left_s), name="iridium")
            if any(w.goto is not None for w in mission.waypoint):
                tg.create_task(
                    _navigate(bus, cfg, mission, surface_left_s, arbiter.thrusters),
                    name="navigation",
                )
    except* _MissionOver:
        pass
    finally:
        if say_stopping:
            notifier.stopping()
        if recorder is not None and not recorder.closed:
            recorder.close()
    # A piston that never got ready is a device problem, as a failed preflight: no stops.
    last_safety = bus.latest(SafetyStatus)
    return RunResult(
        mcap_path=log_path if recorder is not None else None,
        summary=report.summary() if report is not None and not not_ready else None,
        sim_time_s=loop.time() - t0,
        wall_time_s=time.perf_counter() - wall0,
        failure=not_ready[0] if not_ready else outcome[0] if outcome else None,
        failure_is_preflight=bool(not_ready),
        warnings=last_safety.warnings if last_safety is not None else "",
    )


async def _distress(
    cfg: Config,
    hardware: Hardware,
    bus: Bus,
    iridium: IridiumTask,
    notifier: SystemdNotifier | None,
    problem: str,
    serve: bool,
) -> None:
    """A float whose required devices failed at the surface: an Iridium session with its
    position and the cause (`preflight`, code 21), and, serving, one every idle period
    while the preflight keeps failing (the watchdog fed by this loop, the only one)."""
    loop = asyncio.get_running_loop()
    notifier = SystemdNotifier({}) if notifier is None else notifier
    notifier.ready(f"recovery: {problem}; calling home over Iridium")
    status = SafetyStatus(loop.time(), True, problem, True, "", "emergency", "preflight")
    bus.publish(status)
    gnss = asyncio.create_task(_gnss(bus, cfg, hardware.serial["gnss"]), name="gnss")
    utc = hardware.utc
    learn = (
        asyncio.create_task(_learn_utc(bus, utc), name="utc")
        if isinstance(utc, GnssUtcClock)
        else None
    )
    period = notifier.watchdog_period_s()
    try:
        while True:
            bus.publish(replace(status, time_s=loop.time()))
            await iridium.session(cfg.iridium.session_budget_s, "devices missing")
            if not serve:
                return
            until = loop.time() + cfg.iridium.idle_period_s
            while loop.time() < until:
                notifier.watchdog()
                await asyncio.sleep(min(period / 2.0 if period else 5.0, until - loop.time()))
            if await preflight(cfg, hardware) is None:
                _log.warning(
                    "recovery: the required devices answer again: ending for a fresh start"
                )
                return
    finally:
        for task in (gnss, learn):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task


async def _recorder_down(bus: Bus, reason: str) -> None:
    """Say once, after every task subscribed, that the run has no recorder."""
    await asyncio.sleep(RECORDER_DOWN_AFTER_S)
    bus.publish(DeviceHealth(asyncio.get_running_loop().time(), "recorder", False, reason))


def _emergency(bus: Bus) -> bool:
    status = bus.latest(SafetyStatus)
    return status is not None and status.emergency


def _surface_pressure(bus: Bus, cfg: Config) -> float:
    """The surface pressure the last mission measured depth from (NaN: unknown), for the
    next one to start from instead of waiting at the surface to measure it again."""
    est, sample = bus.latest(DepthEstimate), bus.latest(PressureSample)
    if est is None or sample is None or not (est.valid and sample.valid):
        return math.nan
    rho_g = cfg.float.water_density_kg_m3 * cfg.float.gravity_m_s2
    return surface_pressure_pa(sample.pressure_pa, est.depth_m, rho_g)


def _hand_over(bus: Bus, cfg: Config, first: bool) -> tuple[int | None, float]:
    """What a run takes over from the run before on the same bus (none for the first):
    the piston board's count (it is not reset again) and the surface pressure; then the
    bus forgets that run's latest messages, which the new tasks must not take for their
    own (a stale piston state is an outage, a stale estimate a lie)."""
    if first:
        return None, math.nan
    ticks = KEEP_REFERENCE if bus.latest(PistonState) is not None else None
    surface_pa = _surface_pressure(bus, cfg)
    bus.forget()
    return ticks, surface_pa


def idle_mission(cfg: Config, duration_s: float | None = None) -> Mission:
    """What a serving float does between missions: stay at the surface one idle period
    (or `duration_s`)."""
    from seabotd.mission.model import parse_mission

    data = {"version": 1, "start": "now", "waypoint": [{"depth_m": 0.0, "duration_s": 0.0}]}
    seconds = float(cfg.iridium.idle_period_s if duration_s is None else duration_s)
    data["waypoint"][0]["duration_s"] = seconds  # type: ignore[index]
    return parse_mission(data, "idle")


async def _wait_for_utc(
    cfg: Config,
    hardware: Hardware,
    bus: Bus,
    notifier: SystemdNotifier | None,
    log_path: Path | None,
    *,
    first: bool,
    self_test: bool,
    hull: HullReference,
) -> RunResult | None:
    """Before a mission that starts "now" on a clock that does not know UTC yet: wait
    at the surface (a run of its own, every task on, as idle) until the clock learns it
    from GNSS, up to `[mission] max_surface_wait_s`. None once it knows UTC, else the
    result that ends the mission before its dive (or the failed device check)."""
    wait_s = cfg.mission.max_surface_wait_s
    _log.warning("pre-dive: waiting up to %g s at the surface for UTC from GNSS", wait_s)
    # Counted on the loop's clock: the UTC clock's fallback is the system clock, which
    # need not run at the loop's pace (a simulation at max speed).
    loop = asyncio.get_running_loop()
    deadline = loop.time() + wait_s
    piston_ticks, surface_pa = _hand_over(bus, cfg, first)
    result = await run_daemon(
        cfg,
        idle_mission(cfg, 2.0 * wait_s),
        hardware=hardware,
        log_path=log_path,
        bus=bus,
        notifier=notifier,
        idle=True,
        piston_ticks=piston_ticks,
        surface_pa=surface_pa,
        say_stopping=False,
        until=lambda: hardware.utc.synchronised or loop.time() >= deadline,
        self_test=self_test,
        hull=hull,
    )
    if result.failure_is_preflight:
        return result
    if hardware.utc.synchronised:
        return None
    return replace(
        result,
        failure=f"{REFUSED}: after {wait_s:g} s at the surface, the clock has not learnt "
        "UTC from GNSS",
    )


def _warm(cfg: Config, resume: FloatState | None) -> Config:
    """`cfg` with the EKF's priors taken from the estimates saved before a restart."""
    if resume is None or not resume.warm:
        return cfg
    estimation = cfg.estimation.model_copy(
        update={
            "v0_prior_m3": resume.v0_m3,
            "chi_prior_m2": resume.chi_m2,
            "v0_sigma_m3": math.sqrt(resume.v0_var_m6),
            "chi_sigma_m2": math.sqrt(resume.chi_var_m4),
        }
    )
    return cfg.model_copy(update={"estimation": estimation})


def _with_overrides(cfg: Config, overrides: dict[str, float]) -> Config:
    """`cfg` with the parameters set by command (`section.key`: value), validated."""
    if not overrides:
        return cfg
    data = cfg.model_dump()
    for name, value in overrides.items():
        section, key = name.split(".", 1)
        current = data[section][key]
        data[section][key] = round(value) if isinstance(current, int) else value
    try:
        return Config.model_validate(data)
    except ValueError as exc:
        _log.error("parameters set by command refused for the next mission: %s", exc)
        return cfg


def _ending(result: RunResult) -> Ending:
    """How a run ended, for the float's life (`seabotd.mission.life`)."""
    if result.failure_is_preflight:
        return Ending.DEVICES
    if result.failure in (None, RECALLED, REPLACED):
        return Ending.DONE
    if result.failure.startswith(REFUSED):
        return Ending.REFUSED
    return Ending.FAILED


def _enter(old: Life, new: Life, notifier: SystemdNotifier | None) -> Life:
    """Log a change of the float's phase (and tell systemd); return `new`."""
    if new.phase is not old.phase or (new.cause and new.cause != old.cause):
        cause = f": {new.cause}" if new.cause else ""
        _log.info("life: %s -> %s%s", old.phase, new.phase, cause)
        if notifier is not None and new.phase is not old.phase:
            notifier.status(f"{new.phase}{cause}")
    return new


SLEEP_CUT_DELAY_S = 30
"""The power board cuts the power this long after the sleep request (the daemon stops
meanwhile: its log closed, its state written)."""


async def _go_to_sleep(
    cfg: Config, hardware: Hardware, bus: Bus, until: datetime, keeper: StateKeeper | None
) -> str:
    """Ask the power board to cut the power and wake the float at `until`; "" when it
    took it, else why not (logged): the float then goes on serving."""
    from seabotd.drivers.power import WAKEUP_MAX_S, PowerBoard, sleep_problem
    from seabotd.errors import DeviceError

    problem = sleep_problem(until, hardware.utc.now(), bus.latest(SafetyStatus))
    if problem is not None:
        _log.error("not sleeping until %s: %s", until.isoformat(), problem)
        return problem
    wake_s = int((until - hardware.utc.now()).total_seconds()) - SLEEP_CUT_DELAY_S
    if keeper is not None:
        keeper.save(asleep_until=until.isoformat().replace("+00:00", "Z"))
    try:
        await PowerBoard(hardware.i2c, cfg.power).request_sleep(
            min(max(wake_s, 0), WAKEUP_MAX_S), SLEEP_CUT_DELAY_S
        )
    except (DeviceError, TimeoutError) as exc:
        _log.error("not sleeping until %s: the power board did not take it: %s", until, exc)
        if keeper is not None:
            keeper.save(asleep_until="")
        return f"the power board did not take it: {exc}"
    _log.warning(
        "sleeping until %s: the power board cuts the power in %d s and wakes the float then",
        until.isoformat(),
        SLEEP_CUT_DELAY_S,
    )
    return ""


async def _sleep_in_simulation(
    hardware: Hardware, until: datetime, keeper: StateKeeper | None
) -> None:
    """The simulated float asleep until `until`: nothing runs but the world (the power
    board's emulator has cut the Pi's power and wakes it then)."""
    seconds = max(0.0, (until - hardware.utc.now()).total_seconds())
    _log.warning("simulation: asleep for %.0f s, until %s", seconds, until.isoformat())
    await asyncio.sleep(seconds)
    if keeper is not None:
        keeper.save(asleep_until="")
    _log.warning("simulation: awake at %s", hardware.utc.now().isoformat())


async def run_missions(
    cfg: Config,
    mission: Mission | None,
    *,
    hardware: Hardware | None = None,
    log_path_for: Callable[[Mission], Path | None] | None = None,
    progress: Callable[[float], None] | None = None,
    notifier: SystemdNotifier | None = None,
    key: bytes | None = None,
    counters: CounterStore | None = None,
    iridium_key: bytes | None = None,
    iridium_counters: CounterStore | None = None,
    link_ready: Callable[[FloatLink], None] | None = None,
    bus: Bus | None = None,
    state: StateFile | None = None,
    resume: FloatState | None = None,
    latched: str = "",
    spool: Spool | None = None,
    serve: bool = False,
) -> list[RunResult]:
    """Run `mission`, then every mission accepted (over Zenoh or Iridium) while it ran,
    each one once the last was at a safe point (the surface), on one bus and one float
    (one simulated world). With `[zenoh] enabled` the float's link runs for the whole
    time, whatever mission runs; with `[iridium] enabled` a session closes each mission
    that ends at the surface. `bus` and `hardware` (when given, built on that bus) let a
    caller watch the float and its simulated world. With `state`, progress is kept in
    it (`seabotd.state`); `resume` is the state of an unfinished run of `mission` to take
    up again: its UTC start, its warm EKF, its latched emergency, its simulated world;
    `latched` an emergency latched before a restart, when a new mission is asked.
    `spool` queues the missions dropped in its directory; with `serve` the float stays
    alive at the surface after its missions, waiting for the next (`mission` may then
    be None: it starts idle)."""
    loop = asyncio.get_running_loop()
    bus = Bus() if bus is None else bus
    if hardware is None:
        from seabotd.sim.hardware import sim_hardware

        hardware, world = sim_hardware(cfg, mission, loop, bus.publish)
        if resume is not None and resume.world:
            world.restore(resume.world)
        snapshot: Callable[[], dict[str, Any]] | None = world.snapshot
    else:
        snapshot = None
    keeper = None
    before: FloatState | None = None
    """The state as the last process left it (how its last mission ended)."""
    if state is not None:
        with contextlib.suppress(StateError):
            before = state.load()
        kept = resume or FloatState(emergency=latched)
        rho_g = cfg.float.water_density_kg_m3 * cfg.float.gravity_m_s2
        keeper = StateKeeper(state, kept, hardware.utc.now, snapshot, rho_g)
        asleep = keeper.state.asleep_until or (before.asleep_until if before else "")
        if asleep:
            # Never put back to sleep at start: the clock may not know UTC yet, and a
            # float that sleeps on a wrong clock may never wake. (Read from the state as
            # it was: after a mission that had ended, the keeper starts afresh.)
            _log.warning("awake (it was asked to sleep until %s)", asleep)
            keeper.save(asleep_until="")
    desk = MissionDesk() if spool is None else spool.desk
    spool_task = None
    if spool is not None:
        spool.finish_interrupted(
            resumed=resume is not None and bool(resume.mission_toml), state=before
        )
        spool_task = asyncio.create_task(spool.run(), name="spool")
    link: FloatLink | None = None
    link_task: asyncio.Task[None] | None = None
    if cfg.zenoh.enabled:
        link = FloatLink(cfg, bus, hardware.utc, key, counters or CounterStore(None), desk)
        link_task = asyncio.create_task(link.run(), name="zenoh")
        if link_ready is not None:
            link_ready(link)
        # READY=1 (sent once the devices answer) means Zenoh is up too: its session is
        # opened first, but a network hop never holds the float back for long. Waited
        # for in real time, in an executor: on the simulator's virtual clock a timeout
        # would pass at once while Zenoh's thread still works.
        opened = await loop.run_in_executor(None, link.wait_open, ZENOH_READY_WAIT_S)
        if not opened:
            _log.warning(
                "zenoh session not open after %g s: going on without it (it is retried)",
                ZENOH_READY_WAIT_S,
            )
    iridium = None
    if cfg.iridium.enabled:
        from seabotd.iridium.task import IridiumTask

        iridium = IridiumTask(
            cfg, bus, hardware, desk, iridium_key, iridium_counters or CounterStore(None)
        )
    results: list[RunResult] = []
    resuming = resume is not None and bool(resume.mission_toml)
    # A mission stopped before it passed its pre-dive checks has not dived: it is taken
    # up with its schedule, but checked first.
    checked = resume is not None and resume.pre_dive_passed
    # The hull's gas-law reference: kept from mission to mission, and across a restart
    # that resumes a mission; a fresh start (the hull perhaps opened and sealed again)
    # takes a new one.
    hull = HullReference(
        keeper.hull_reference() if keeper is not None and resuming else None,
        keeper.keep_hull_reference if keeper is not None else None,
    )
    life = _enter(Life(serve=serve), Life(serve=serve).booted(), notifier)
    in_memory_latched = latched if keeper is None else ""
    try:
        t0, wall0 = loop.time(), time.perf_counter()
        refused = await preflight(cfg, hardware)
        life = _enter(
            life,
            life.self_tested(refused, resuming=resuming and checked, mission=mission is not None),
            notifier,
        )
        if refused is not None:
            _log.error("%s", refused)
            results.append(
                RunResult(
                    mcap_path=None,
                    summary=None,
                    sim_time_s=loop.time() - t0,
                    wall_time_s=time.perf_counter() - wall0,
                    failure=refused,
                    failure_is_preflight=True,
                )
            )
        current: Mission | None = mission
        run_cfg = _warm(cfg, resume)
        tested = True  # the boot's self-test stands for the first run's device check
        runs = 0
        while life.phase not in FINAL:
            idle = life.phase is Phase.IDLE
            if idle:
                # Idle at the surface: one waypoint of `idle_period_s`, an Iridium session
                # at its start, replaced as soon as a mission arrives.
                current = idle_mission(cfg)
            assert current is not None
            pre_dive = life.phase is Phase.PRE_DIVE
            if pre_dive:
                life = _enter(life, life.pre_dived(), notifier)
            original = current
            result: RunResult | None = None
            if pre_dive and current.start == "now" and not hardware.utc.synchronised:
                # "Now" is once the clock knows UTC: a start read from a clock that does
                # not would put the schedule, and a restart's resume, off by its error.
                result = await _wait_for_utc(
                    run_cfg,
                    hardware,
                    bus,
                    notifier,
                    log_path_for(current) if log_path_for is not None else None,
                    first=runs == 0,
                    self_test=not tested,
                    hull=hull,
                )
                tested = False
                runs += 1
            first = runs == 0
            if result is None:
                desk.begin(None if idle else current)
                origin = (
                    resume.origin_sha256
                    if resume is not None and resuming and first
                    else mission_digest(format_mission(current))
                )
                start = hardware.utc.now() if current.start == "now" else current.start
                assert isinstance(start, datetime)
                desk.start = start
                current = current.model_copy(update={"start": start})
                # The spool first: killed between the two, the restart finds the mission
                # in running/ but not in the state, and never dives it (the other way
                # round it resumed it from the state and took it from the spool again).
                if spool is not None:
                    spool.started(original)
                if keeper is not None and not idle:
                    keeper.begin(origin, format_mission(current), start)
                piston_ticks, surface_pa = _hand_over(bus, cfg, first)
                result = await run_daemon(
                    run_cfg,
                    current,
                    hardware=hardware,
                    log_path=log_path_for(current) if log_path_for is not None else None,
                    progress=progress if first else None,
                    bus=bus,
                    notifier=notifier,
                    desk=desk,
                    iridium=iridium,
                    keeper=keeper,
                    idle=idle,
                    piston_ticks=piston_ticks,
                    surface_pa=surface_pa,
                    say_stopping=False,
                    pre_dive=pre_dive,
                    self_test=not tested,
                    hull=hull,
                    # Without a state, the emergency the last run latched (held in memory).
                    latched=in_memory_latched,
                )
                status = bus.latest(SafetyStatus)
                if keeper is None and status is not None:
                    in_memory_latched = status.reason if status.emergency else ""
                elif keeper is not None and status is not None:
                    # The latch as the run left it: a clear-emergency less than a
                    # checkpoint before its end was undone by the next run, which takes
                    # its latch from the state.
                    live = status.reason if status.emergency else ""
                    if keeper.state.emergency != live:
                        keeper.save(emergency=live)
            tested = False
            runs += 1
            ending = _ending(result)
            if not idle or ending is Ending.DEVICES:
                results.append(result)
            if keeper is not None and not idle and ending is Ending.REFUSED:
                keeper.refused()
            elif keeper is not None and not idle and ending is not Ending.DEVICES:
                keeper.finish(None if ending is Ending.DONE else result.failure)
            if spool is not None and ending is not Ending.DEVICES:
                spool.ended(original, result.failure)
                if resuming and first:
                    # The resumed mission came from the state: if it was a spooled one,
                    # it waits in running/, and is over now.
                    spool.finish_interrupted(resumed=False, failure=result.failure)
            life = _enter(life, life.ran(ending, result.failure or "", idle=idle), notifier)
            current = None
            if desk.sleep_until is not None and life.phase not in FINAL:
                until, desk.sleep_until = desk.sleep_until, None
                refused = await _go_to_sleep(cfg, hardware, bus, until, keeper)
                slept = not refused
                life = _enter(life, life.asleep(slept, until.isoformat(), refused), notifier)
                if slept and hardware.simulated and serve:
                    # The simulated float sleeps and wakes, as the real one is powered
                    # off and on again by its power board; its life starts over.
                    await _sleep_in_simulation(hardware, until, keeper)
                    life = _enter(life, life.woke(), notifier)
                    problem = await preflight(cfg, hardware)
                    if problem is not None:
                        _log.error("%s", problem)
                        results.append(replace(result, failure=problem, failure_is_preflight=True))
                    current = desk.take() if problem is None else None
                    run_cfg = _with_overrides(cfg, desk.overrides)
                    life = _enter(
                        life,
                        life.self_tested(problem, resuming=False, mission=current is not None),
                        notifier,
                    )
                    tested = True
                    continue
                if slept:
                    results.append(
                        RunResult(
                            mcap_path=result.mcap_path,
                            summary=None,
                            sim_time_s=0.0,
                            wall_time_s=0.0,
                            sleeping_until=until,
                        )
                    )
                    break
            if ending is Ending.DONE:
                current = desk.take()
                run_cfg = _with_overrides(cfg, desk.overrides)
                life = _enter(life, life.next(current is not None), notifier)
            # Else refused or failed: serving, the float idles at the surface (after an
            # emergency latched: an idle period does not end on it, and no mission
            # replaces it until a signed clear-emergency; Iridium sessions go on every
            # idle period); otherwise its life is over.
        if (
            iridium is not None
            and life.phase is Phase.RECOVERY
            and results
            and results[-1].failure_is_preflight
            and results[-1].failure
        ):
            # The float cannot dive, but it is at the surface with a modem: it says so
            # and where it is (serving: every idle period, until the devices answer
            # again, when the daemon ends for a fresh start).
            await _distress(cfg, hardware, bus, iridium, notifier, results[-1].failure, serve)
    finally:
        if notifier is not None:
            notifier.stopping()
        for task in (link_task, spool_task):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
    return results
