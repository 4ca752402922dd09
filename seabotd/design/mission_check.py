"""`seabotd mission check`: a mission against the float's envelope and its battery.

Pure: the same function serves the command line and the daemon, which runs it before
accepting a mission from any source. Waypoints are numbered from 0 in file order, as in
`seabotd.mission.model`. The float starts at the surface (z = 0); each waypoint is a leg
from the previous depth. After the last waypoint the float surfaces with the piston
fully out.

Besides the envelope and the battery, each stop's predicted arrival
(`seabotd.design.arrival`): a stop that ends before the float gets there is a violation
(`unreachable`), one it reaches but where it does not settle a warning (`unsettled`).
Every finding names its waypoint and a short stable rule id (`RULES`).

A waypoint with a temperature mode (`isotherm`, `yoyo`) may command any depth of its
window: the depth limit applies to the window's bottom (`Waypoint.deepest_m`), the legs
across the window are checked like any leg, its arrival is predicted to its `depth_m`
(where the float goes first) and the next leg from the window's end farthest from the
next target. A warning says that the depth held depends on the water; a yo-yo's piston
energy is estimated for traverses of the whole window at the limit velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from seabotd.config import Config
from seabotd.design.arrival import (
    ARRIVAL_TOLERANCE_M,
    SETTLE_TOLERANCE_M,
    Predictor,
    WaypointArrival,
    stopping_distance_m,
)
from seabotd.design.rules import (
    ascent_time_s,
    dive_energy,
    energy_needed_wh,
    field_for,
    max_depth,
    piston_limited_velocity,
    terminal_velocities,
)
from seabotd.immutable import immutable
from seabotd.mission.model import Mission, Waypoint

Severity = Literal["violation", "warning"]

RULES = {
    "depth_limit": "the depth is beyond the deepest the float may go",
    "max_limit_velocity": "the limit velocity is beyond mission.max_limit_velocity_m_s",
    "piston_limited_velocity": "the limit velocity is beyond what the piston rate compensates",
    "terminal_velocity": "the limit velocity is beyond the terminal velocity (eq. 19)",
    "no_buoyancy": "the float cannot ascend: no buoyancy left with the piston fully out",
    "piston_rate": "following the vector field needs more than the piston rate",
    "battery": "the battery is exhausted",
    "unreachable": "the stop ends before the float arrives",
    "shallow_stop": "a stop from the surface too near below the transition depth to stop at",
    "unsettled": "the float arrives but does not settle before the stop ends (warning)",
    "temperature_window": "a temperature mode's window reaches above the transition depth",
    "temperature_mode": "the depth of a temperature mode depends on the water (warning)",
    "goto_time": "a goto's target is farther than its time limit at the cruise speed (warning)",
    "wait": "a surface wait at its longest leaves the next waypoint no time",
    "surface_only": "a wait or a goto on a waypoint below the transition depth",
    "goto_time_limit": "a goto's time limit is longer than its waypoint",
}
"""The rule ids of `Finding.rule`: stable, for scripts reading `--json`."""


@immutable
class Finding:
    """One line of the verdict: `message` starts with `waypoint <i> (<depth> m): `."""

    waypoint: int | None
    rule: str
    message: str
    severity: Severity = "violation"

    def to_json(self) -> dict[str, Any]:
        return {
            "waypoint": self.waypoint,
            "rule": self.rule,
            "severity": self.severity,
            "message": self.message,
        }


@dataclass(frozen=True)
class MissionCheck:
    """The verdict on one mission: no violation means it fits (warnings allowed)."""

    findings: tuple[Finding, ...]
    predicted_duration_s: float
    predicted_energy_wh: float
    piston_energy_wh: float
    electronics_energy_wh: float
    battery_capacity_wh: float
    depth_limit_m: float
    waypoints: tuple[WaypointArrival, ...] = ()
    iridium_sessions: int = 0
    """Sessions the mission opens: one per surface waypoint long enough, one at the end."""
    iridium_credits: int = 0
    """What their MO messages cost (50-byte credits), when each gets through once;
    MT messages received cost more (one credit per 50 bytes)."""
    thruster_energy_wh: float = 0.0
    gotos: tuple[GotoLeg, ...] = ()

    @property
    def battery_left_wh(self) -> float:
        """What the battery should hold at the end (of a full charge)."""
        return self.battery_capacity_wh - self.predicted_energy_wh

    @property
    def violations(self) -> tuple[str, ...]:
        """The violations' lines, in mission order."""
        return tuple(f.message for f in self.findings if f.severity == "violation")

    @property
    def warnings(self) -> tuple[str, ...]:
        return tuple(f.message for f in self.findings if f.severity == "warning")

    @property
    def ok(self) -> bool:
        return not any(f.severity == "violation" for f in self.findings)

    def to_json(self) -> dict[str, Any]:
        def num(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "ok": self.ok,
            "predicted_duration_s": num(self.predicted_duration_s),
            "predicted_energy_wh": num(self.predicted_energy_wh),
            "piston_energy_wh": num(self.piston_energy_wh),
            "electronics_energy_wh": num(self.electronics_energy_wh),
            "battery_capacity_wh": self.battery_capacity_wh,
            "depth_limit_m": num(self.depth_limit_m),
            "violations": list(self.violations),
            "warnings": list(self.warnings),
            "findings": [f.to_json() for f in self.findings],
            "waypoints": [
                {k: num(v) if isinstance(v, float) else v for k, v in w.to_json().items()}
                for w in self.waypoints
            ],
            "iridium_sessions": self.iridium_sessions,
            "iridium_credits": self.iridium_credits,
            "thruster_energy_wh": self.thruster_energy_wh,
            "battery_left_wh": num(self.battery_left_wh),
            "gotos": [
                {
                    "waypoint": g.waypoint,
                    "distance_m": num(g.distance_m),
                    "drive_s": g.drive_s,
                    "energy_wh": g.energy_wh,
                }
                for g in self.gotos
            ],
        }


@immutable
class GotoLeg:
    """A surface waypoint's drive to its GNSS target, as `mission check` counts it."""

    waypoint: int
    distance_m: float
    """From the previous target (NaN for the first: where the float surfaces is not
    known before the dive)."""
    drive_s: float
    """The thrusters' time: the distance at `[thrusters] cruise_speed_m_s`, at most the
    time limit (all of it when the distance is unknown)."""
    energy_wh: float


def goto_legs(mission: Mission, cfg: Config) -> tuple[tuple[GotoLeg, ...], list[Finding]]:
    """Each goto's distance (WGS84 geodesic from the previous target), thruster time and
    energy (both thrusters at `[navigation] forward_effort`), and a warning when the
    target cannot be reached within its time limit at the cruise speed."""
    from geographiclib.geodesic import Geodesic

    th, effort = cfg.thrusters, cfg.navigation.forward_effort
    legs: list[GotoLeg] = []
    findings: list[Finding] = []
    previous: tuple[float, float] | None = None
    for i, wp in enumerate(mission.waypoint):
        goto = wp.goto
        if goto is None:
            continue
        limit = min(goto.time_limit_s or wp.duration_s, wp.duration_s)
        if previous is None:
            distance, drive = math.nan, limit
        else:
            line = Geodesic.WGS84.Inverse(previous[0], previous[1], goto.lat_deg, goto.lon_deg)
            distance = float(line["s12"])
            need = max(0.0, distance - goto.radius_m) / th.cruise_speed_m_s
            drive = min(need, limit)
            if need > limit:
                findings.append(
                    Finding(
                        i,
                        "goto_time",
                        f"waypoint {i} ({wp.depth_m:g} m): its target is {distance:.0f} m from "
                        f"the previous one: {need:.0f} s at {th.cruise_speed_m_s:g} m/s, more "
                        f"than its {limit:.0f} s (without current)",
                        "warning",
                    )
                )
        energy = 2.0 * th.power_w * effort * drive / 3600.0
        legs.append(GotoLeg(i, distance, drive, energy))
        previous = (goto.lat_deg, goto.lon_deg)
    return tuple(legs), findings


COARSE_REL_TOL = 0.2
"""Tolerance of the first, cheap enclosure of a leg's control rate."""


SURFACE_PRESSURE_MAX_PA = 105_000.0
"""The highest atmospheric pressure a float may surface in (a strong anticyclone)."""


def _limit(cfg: Config) -> tuple[float, str]:
    """The deepest a waypoint may be, and which limit that is: the configured ones, the
    depth where the piston can no longer compensate compressibility (section 6, with
    `[mission] chi_margin`), and the deepest the pressure sensor reads, less
    `[safety] depth_margin_m` (beyond its full scale the float is blind)."""
    fl = cfg.float
    margin = cfg.mission.chi_margin
    physical = max_depth(fl.chi_m2 * margin, fl.piston_volume_min_m3, fl.piston_volume_max_m3)
    rho_g = fl.water_density_kg_m3 * fl.gravity_m_s2
    sensor = (cfg.pressure_sensor.full_scale_pa - SURFACE_PRESSURE_MAX_PA) / rho_g
    limits = [
        (cfg.mission.max_depth_m, "mission.max_depth_m"),
        (fl.max_depth_m, "float.max_depth_m"),
        (
            physical,
            "the depth where the piston can no longer compensate compressibility "
            f"(chi x {margin:g}, [mission] chi_margin)",
        ),
        (
            sensor - cfg.safety.depth_margin_m,
            "the deepest the pressure sensor reads, less [safety] depth_margin_m",
        ),
    ]
    return min(limits, key=lambda limit: limit[0])


def _mode_name(wp: Waypoint) -> str:
    return "isotherm" if wp.isotherm is not None else "yoyo"


def _leaves(mission: Mission) -> dict[int, float]:
    """Where each temperature-mode waypoint may leave the float: the end of its window
    farthest from the next target (the surface after the last waypoint)."""
    out: dict[int, float] = {}
    waypoints = mission.waypoint
    for i, wp in enumerate(waypoints):
        mode = wp.temperature_mode
        if mode is None:
            continue
        following = waypoints[i + 1].depth_m if i + 1 < len(waypoints) else 0.0
        top, bottom = mode.min_depth_m, mode.max_depth_m
        out[i] = bottom if abs(following - bottom) >= abs(following - top) else top
    return out


def iridium_sessions(mission: Mission, cfg: Config) -> tuple[int, int]:
    """The Iridium sessions a mission opens (seabotd.iridium.task: each surface waypoint
    with at least `MIN_BUDGET_S`, and the end of the mission) and the credits of their
    MO messages; (0, 0) with `[iridium] enabled = false`."""
    from seabotd.iridium.codec import MO_CREDIT_BYTES, TELEMETRY_BYTES
    from seabotd.iridium.task import MIN_BUDGET_S

    if not cfg.iridium.enabled:
        return 0, 0
    z_f = cfg.control.transition_depth_m
    legs = sum(1 for w in mission.waypoint if w.depth_m < z_f and w.duration_s >= MIN_BUDGET_S)
    sessions = legs + 1
    return sessions, sessions * -(-TELEMETRY_BYTES // MO_CREDIT_BYTES)


def _longest_waits(mission: Mission, session_budget_s: float) -> tuple[Mission, list[Finding]]:
    """`mission` as it runs when every surface `wait` lasts its longest: each waiting
    waypoint longer, the next one shorter by as much (it still ends on schedule); and a
    `wait` finding for each wait that would leave the next waypoint no time."""
    waypoints = list(mission.waypoint)
    findings: list[Finding] = []
    changed = False
    for i, wp in enumerate(mission.waypoint):
        extra = wp.wait_limit_s(session_budget_s)
        if extra <= 0.0 or i + 1 >= len(waypoints):
            continue
        nxt = waypoints[i + 1]
        if nxt.duration_s <= extra:
            findings.append(
                Finding(
                    i,
                    "wait",
                    f"waypoint {i} ({wp.depth_m:g} m): its wait (up to {extra:g} s) is taken "
                    f"from waypoint {i + 1}, which lasts only {nxt.duration_s:g} s",
                )
            )
            continue
        waypoints[i] = waypoints[i].model_copy(update={"duration_s": wp.duration_s + extra})
        waypoints[i + 1] = nxt.model_copy(update={"duration_s": nxt.duration_s - extra})
        changed = True
    if not changed:
        return mission, findings
    return mission.model_copy(update={"waypoint": tuple(waypoints)}), findings


def _surface_only(mission: Mission, z_f: float) -> list[Finding]:
    """A `wait` and a `goto` belong to surface waypoints (shallower than [control]
    transition_depth_m, `z_f`: the thrusters and the antenna work only there), and a
    goto's time limit within its waypoint."""
    out: list[Finding] = []
    for i, w in enumerate(mission.waypoint):
        label = f"waypoint {i} ({w.depth_m:g} m)"
        if w.wait is not None and w.depth_m >= z_f:
            out.append(
                Finding(
                    i,
                    "surface_only",
                    f"{label}: wait at {w.depth_m:g} m: only a surface waypoint (shallower "
                    f"than [control] transition_depth_m, {z_f:g} m) waits",
                )
            )
        if w.goto is None:
            continue
        if w.depth_m >= z_f:
            out.append(
                Finding(
                    i,
                    "surface_only",
                    f"{label}: goto at {w.depth_m:g} m: the thrusters work only at the surface "
                    f"(a waypoint shallower than [control] transition_depth_m, {z_f:g} m)",
                )
            )
        limit = w.goto.time_limit_s
        if limit is not None and limit > w.duration_s:
            out.append(
                Finding(
                    i,
                    "goto_time_limit",
                    f"{label}: goto.time_limit_s = {limit:g} s is longer than the waypoint "
                    f"({w.duration_s:g} s)",
                )
            )
    return out


def check_mission(mission: Mission, cfg: Config) -> MissionCheck:
    """Check every waypoint of `mission` against `cfg`; never raises for a bad mission.

    Per waypoint (the leg from the previous depth): the depth within the limit; the limit
    velocity within mission.max_limit_velocity_m_s, within the piston-limited speed
    (section 6) and within the terminal speed of eq. 19 in the direction of travel at
    both ends of the leg (it is monotonic in depth); the vector-field rate enclosure of
    section 6 over the leg within the piston rate; the predicted arrival within the stop
    (`seabotd.design.arrival`), and the settling as a warning. Duration: the waypoints'
    durations (which include the transit) plus the final ascent at the terminal ascent
    velocity. Energy: eq. 20 per depth change between dives; leaving the surface, the
    sinking state machine's stroke from where the piston is (fully out at the start) to
    neutral as well; to a surface stop, the stroke from neutral at the depth left
    towards V_p^+, as far as the stop's duration allows, and at the end all of it
    (eq. 20 alone, the paper's under-approximation, saw a third to a half of what the
    simulated float's piston runs); the electronics over the whole duration, against
    the battery's capacity. A surface `wait` is checked at its longest (taken from the
    next waypoint).
    """
    surface_findings = _surface_only(mission, cfg.control.transition_depth_m)
    mission, wait_findings = _longest_waits(mission, cfg.iridium.session_budget_s)
    fl, ctl = cfg.float, cfg.control
    a, b, chi = fl.a, fl.b, fl.chi_m2
    v_lo, v_hi, rate = fl.piston_volume_min_m3, fl.piston_volume_max_m3, fl.piston_rate_max_m3_s
    depth_limit, limit_name = _limit(cfg)
    limited = piston_limited_velocity(rate, chi)
    capacity = fl.battery_capacity_wh

    max_speed = cfg.mission.max_limit_velocity_m_s
    electronics_w = fl.electronics_power_w
    default_speed = ctl.limit_velocity_m_s
    predictor = Predictor(cfg)
    leaves = _leaves(mission)
    arrivals = predictor.waypoints(
        (
            (wp.depth_m, wp.duration_s, default_speed if v is None else v, wp.approach_velocity_m_s)
            for wp in mission.waypoint
            for v in (wp.limit_velocity_m_s,)
        ),
        leaves,
    )
    # A leg's verdict and energy depend only on its two depths and its velocity, and a
    # mission repeats a few legs many times (the Guerledan mission is 8 cycles of 7):
    # each distinct leg is checked once (its interval enclosure is the costly part).
    legs: dict[tuple[float, ...], tuple[tuple[tuple[str, str], ...], float]] = {}
    advice: dict[tuple[Any, ...], str] = {}
    stopping: dict[float, float] = {}
    findings: list[Finding] = [*surface_findings, *wait_findings]
    piston_wh = electronics_wh = duration_s = 0.0
    exhausted = False
    previous = 0.0
    label = "start"
    last = -1

    piston_vp = v_hi  # V_p, 0 neutral at the surface: fully out at the start
    z_f = ctl.transition_depth_m

    def stroke_wh(volume_m3: float) -> float:
        return volume_m3 / rate * fl.motor_power_w / 3600.0

    for i, wp in enumerate(mission.waypoint):
        depth = wp.depth_m
        label = f"waypoint {i} ({depth:g} m)"
        last = i
        speed = default_speed if wp.limit_velocity_m_s is None else wp.limit_velocity_m_s
        mode = wp.temperature_mode
        if wp.deepest_m > depth_limit:
            what = (
                f"depth {depth:g} m"
                if mode is None or depth > depth_limit
                else f"{_mode_name(wp)}.max_depth_m {mode.max_depth_m:g} m"
            )
            findings.append(
                Finding(
                    i,
                    "depth_limit",
                    f"{label}: {what} is beyond the limit of {depth_limit:.4g} m ({limit_name})",
                )
            )
        if speed > max_speed:
            findings.append(
                Finding(
                    i,
                    "max_limit_velocity",
                    f"{label}: limit velocity {speed:g} m/s is beyond "
                    f"mission.max_limit_velocity_m_s {max_speed:g} m/s",
                )
            )
        if depth != previous:
            # The signs keep -0.0 apart from 0.0: messages print the depths with :g.
            key = (previous, depth, speed, math.copysign(1.0, previous), math.copysign(1.0, depth))
            leg = legs.get(key)
            if leg is None:
                leg = legs[key] = _leg(cfg, previous, depth, speed, limited)
            findings.extend(Finding(i, rule, f"{label}: {v}") for rule, v in leg[0])
            if depth < z_f <= previous:
                # Up to a surface stop: from neutral at `previous` towards the piston out,
                # for as long as the stop lasts (a short one never gets it all out).
                out = min(max(0.0, v_hi - chi * previous), rate * wp.duration_s)
                piston_wh += stroke_wh(out)
                piston_vp = chi * previous + out
            else:
                piston_wh += leg[1]
                if depth >= z_f and (i == 0 or previous < z_f):
                    # Leaving the surface: the piston in from where it is to neutral first.
                    piston_wh += stroke_wh(max(0.0, piston_vp))
        if mode is not None:
            found, wh = _temperature_mode(cfg, wp, i, label, speed, limited, leaves[i], legs)
            findings.extend(found)
            piston_wh += wh
        if (i == 0 or previous < z_f) and z_f <= depth and mode is None:
            stop_m = stopping.get(speed)
            if stop_m is None:
                stop_m = stopping[speed] = stopping_distance_m(predictor.model, speed)
            if depth < z_f + stop_m:
                findings.append(
                    Finding(
                        i,
                        "shallow_stop",
                        f"{label}: from the surface the float reaches the transition depth "
                        f"({z_f:g} m, [control] transition_depth_m) too fast to stop within "
                        f"{depth - z_f:.2g} m: it needs {stop_m:.2g} m (a stop at "
                        f"{z_f + stop_m:.2f} m or deeper, or a lower limit velocity)",
                    )
                )
        arrival = arrivals[i]
        # A temperature mode moves the set point: only reaching depth_m in time matters.
        if not arrival.settles and (mode is None or not arrival.reachable):
            akey = (previous, depth, speed, wp.duration_s, i == 0, wp.approach_velocity_m_s)
            text = advice.get(akey)
            if text is None:
                # Leaving the surface, the leg starts at 0 m whatever the stop's depth.
                start_m = 0.0 if i == 0 or previous < ctl.transition_depth_m else previous
                v_max = _fastest(cfg, start_m, depth, limited)
                text = advice[akey] = _advice(predictor, arrival, v_max)
            findings.append(_arrival_finding(label, arrival, text))
        duration_s += wp.duration_s
        electronics_wh += electronics_w * wp.duration_s / 3600.0
        if not exhausted and piston_wh + electronics_wh > capacity:
            exhausted = True
            findings.append(
                Finding(
                    i,
                    "battery",
                    f"{label}: battery exhausted: {piston_wh + electronics_wh:.4g} Wh needed "
                    f"by the end of this stop, capacity {capacity:g} Wh",
                )
            )
        previous = leaves.get(i, depth)

    ascent_s = ascent_time_s(a, b, chi, v_hi, previous)
    if not math.isfinite(ascent_s):
        findings.append(
            Finding(
                last,
                "no_buoyancy",
                f"{label}: the float cannot surface from {previous:g} m: no buoyancy left "
                "with the piston fully out (eq. 19)",
            )
        )
    duration_s += ascent_s
    electronics_wh += fl.electronics_power_w * ascent_s / 3600.0
    # Surfacing: from neutral at the last depth (V_p = chi z) to the piston fully out.
    piston_wh += stroke_wh(min(max(0.0, v_hi - chi * previous), v_hi - v_lo))
    total_wh = piston_wh + electronics_wh
    if not exhausted and total_wh > capacity:
        findings.append(
            Finding(
                last,
                "battery",
                f"{label}: battery exhausted during the final ascent: {total_wh:.4g} Wh "
                f"needed, capacity {capacity:g} Wh",
            )
        )
    # The pre-dive check's own rule (`energy_needed_wh`) against a full battery: a
    # mission that fails it passes every prediction and is still refused at the
    # surface: say so here.
    sf = cfg.safety
    margin_wh = energy_needed_wh(cfg, duration_s)
    if margin_wh > capacity and not any(f.rule == "battery" for f in findings):
        findings.append(
            Finding(
                None,
                "battery",
                f"the float refuses this mission before its dive: it needs {margin_wh:.4g} Wh "
                f"with the pre-dive margin (the electronics for {duration_s / 3600.0:.3g} h "
                f"times [safety] energy_factor {sf.energy_factor:g}, plus energy_reserve_wh "
                f"{sf.energy_reserve_wh:g}), the battery holds {capacity:g} Wh",
            )
        )
    sessions, credits = iridium_sessions(mission, cfg)
    gotos, goto_findings = goto_legs(mission, cfg)
    thruster_wh = sum(g.energy_wh for g in gotos)
    if thruster_wh > 0.0 and not exhausted and total_wh <= capacity < total_wh + thruster_wh:
        findings.append(
            Finding(
                None,
                "battery",
                f"battery exhausted by the thrusters: {total_wh + thruster_wh:.4g} Wh needed, "
                f"capacity {capacity:g} Wh",
            )
        )
    findings.extend(goto_findings)
    total_wh += thruster_wh
    return MissionCheck(
        iridium_sessions=sessions,
        iridium_credits=credits,
        thruster_energy_wh=thruster_wh,
        gotos=gotos,
        findings=tuple(findings),
        predicted_duration_s=duration_s,
        predicted_energy_wh=total_wh,
        piston_energy_wh=piston_wh,
        electronics_energy_wh=electronics_wh,
        battery_capacity_wh=capacity,
        depth_limit_m=depth_limit,
        waypoints=arrivals,
    )


def _temperature_mode(
    cfg: Config,
    wp: Waypoint,
    index: int,
    label: str,
    speed_m_s: float,
    limited_m_s: float,
    leaves_m: float,
    legs: dict[tuple[float, ...], tuple[tuple[tuple[str, str], ...], float]],
) -> tuple[list[Finding], float]:
    """The findings of a temperature-mode waypoint (its window above z_f, the legs across
    it, the warning that the depth depends on the water) and its piston energy beyond
    the leg to depth_m: a yo-yo's traverses of the whole window at the limit velocity
    for the whole stop, an isotherm's one leg from depth_m to the window's far end."""
    mode = wp.temperature_mode
    assert mode is not None
    name = _mode_name(wp)
    top, bottom = mode.min_depth_m, mode.max_depth_m
    z_f = cfg.control.transition_depth_m
    out: list[Finding] = []
    if top < z_f:
        out.append(
            Finding(
                index,
                "temperature_window",
                f"{label}: {name}.min_depth_m {top:g} m is shallower than the transition depth "
                f"z_f ({z_f:g} m, [control] transition_depth_m): the float cannot hold a depth "
                "there",
            )
        )
    seen: set[str] = set()
    for start_m, end_m in ((top, bottom), (bottom, top)):
        key = (start_m, end_m, speed_m_s, 1.0, 1.0)
        leg = legs.get(key)
        if leg is None:
            leg = legs[key] = _leg(cfg, start_m, end_m, speed_m_s, limited_m_s)
        for rule, text in leg[0]:
            if text not in seen:
                seen.add(text)
                out.append(Finding(index, rule, f"{label}: across the {name} window: {text}"))
    fl = cfg.float
    if wp.yoyo is not None:
        what = f"yo-yo between {wp.yoyo.warm_c:g} and {wp.yoyo.cold_c:g} °C"
        traverses = math.ceil(wp.duration_s * speed_m_s / (bottom - top))
        how = f"piston energy estimated for {traverses} traverses of the whole window"
        dz = bottom - top
    else:
        assert wp.isotherm is not None
        what = f"isotherm {wp.isotherm.temperature_c:g} °C"
        traverses = 1
        how = "piston energy estimated for one leg from depth_m to the window's far end"
        dz = max(bottom - wp.depth_m, wp.depth_m - top)
    energy = dive_energy(
        fl.a, fl.b, fl.chi_m2, dz, speed_m_s, fl.piston_rate_max_m3_s, fl.motor_power_w
    )
    out.append(
        Finding(
            index,
            "temperature_mode",
            f"{label}: {what}: the depth held depends on the water, anywhere in "
            f"{top:g}-{bottom:g} m; the arrival is predicted to depth_m {wp.depth_m:g} m and "
            f"the next leg from {leaves_m:g} m; {how}",
            "warning",
        )
    )
    return out, traverses * energy.energy_wh if dz > 0.0 else 0.0


def _fastest(cfg: Config, start_m: float, end_m: float, limited_m_s: float) -> float:
    """The fastest limit velocity the other rules allow on the leg start_m -> end_m:
    within mission.max_limit_velocity_m_s, the piston-limited speed and the terminal
    speed of eq. 19 in the direction of travel at both ends."""
    fl = cfg.float
    ends = [
        terminal_velocities(
            fl.a, fl.b, fl.chi_m2, fl.piston_volume_min_m3, fl.piston_volume_max_m3, z
        )
        for z in (start_m, end_m)
    ]
    if end_m >= start_m:
        terminal = min(t.descent_m_s for t in ends)
    else:
        terminal = min(-t.ascent_m_s for t in ends)
    return min(cfg.mission.max_limit_velocity_m_s, limited_m_s, terminal)


def _advice(predictor: Predictor, arrival: WaypointArrival, v_max_m_s: float) -> str:
    """What would let the float settle at `arrival`'s stop: a longer stop, or (for a
    depth stop) a faster limit velocity that the other rules allow."""
    settle = arrival.settle_s - arrival.start_s
    if not math.isfinite(settle):
        return "no stop is long enough"
    needed = math.ceil(settle / 10.0 - 1e-9) * 10.0
    longer = f"give it at least {needed:.0f} s"
    if arrival.surface:
        return longer
    v = predictor.velocity_for(arrival, v_max_m_s)
    approach = arrival.approach_velocity_m_s
    slow = (
        f", or an approach_velocity_m_s above {approach:g} m/s"
        if approach is not None and approach < arrival.limit_velocity_m_s
        else ""
    )
    if v is None:
        if not v_max_m_s > 0.0:
            return f"{longer} (no limit velocity is enough){slow}"
        return f"{longer} (no limit velocity up to {v_max_m_s:.3g} m/s is enough){slow}"
    return f"{longer} or a limit velocity of at least {v:g} m/s{slow}"


def _arrival_finding(label: str, arrival: WaypointArrival, advice: str) -> Finding:
    """The `unreachable` violation or the `unsettled` warning of a stop."""
    after = arrival.arrival_s - arrival.start_s
    settle = arrival.settle_s - arrival.start_s
    window = (
        f"the stop ends at {arrival.duration_s:.0f} s "
        f"({arrival.start_s:.0f}-{arrival.end_s:.0f} s into the mission)"
    )
    sinking = (
        f" ({arrival.sinking_s:.0f} s of them to leave the surface)"
        if 0.0 < arrival.sinking_s < math.inf
        else ""
    )
    if not arrival.reachable:
        arrives = (
            f"arrives (within {ARRIVAL_TOLERANCE_M * 100:g} cm) after {after:.0f} s{sinking}"
            if math.isfinite(after)
            else "never arrives"
        )
        return Finding(
            arrival.index, "unreachable", f"{label}: the float {arrives}, {window}: {advice}"
        )
    return Finding(
        arrival.index,
        "unsettled",
        f"{label}: the float arrives (within {ARRIVAL_TOLERANCE_M * 100:g} cm) after "
        f"{after:.0f} s{sinking} but settles (within {SETTLE_TOLERANCE_M * 100:g} cm) only after "
        f"{settle:.0f} s, {window}: {advice}",
        "warning",
    )


def _leg(
    cfg: Config, start_m: float, end_m: float, speed_m_s: float, limited_m_s: float
) -> tuple[tuple[tuple[str, str], ...], float]:
    """The violations (rule, text) of the leg start_m -> end_m at speed_m_s, and its
    energy (eq. 20)."""
    fl = cfg.float
    energy = dive_energy(
        fl.a, fl.b, fl.chi_m2, end_m - start_m, speed_m_s, fl.piston_rate_max_m3_s, fl.motor_power_w
    )
    return tuple(_leg_violations(cfg, start_m, end_m, speed_m_s, limited_m_s)), energy.energy_wh


def _leg_violations(
    cfg: Config, start_m: float, end_m: float, speed_m_s: float, limited_m_s: float
) -> list[tuple[str, str]]:
    """What the float cannot do on the leg start_m -> end_m at speed_m_s: (rule, text)."""
    fl = cfg.float
    a, b, chi = fl.a, fl.b, fl.chi_m2
    v_lo, v_hi, rate = fl.piston_volume_min_m3, fl.piston_volume_max_m3, fl.piston_rate_max_m3_s
    out: list[tuple[str, str]] = []
    if speed_m_s > limited_m_s:
        out.append(
            (
                "piston_limited_velocity",
                f"limit velocity {speed_m_s:g} m/s is beyond {limited_m_s:.4g} m/s, the speed the "
                "piston rate can compensate (section 6: dV_p max / chi)",
            )
        )
    ends = [terminal_velocities(a, b, chi, v_lo, v_hi, z) for z in (start_m, end_m)]
    if end_m > start_m:
        worst = min(ends, key=lambda t: t.descent_m_s)
        if not worst.can_descend_at(speed_m_s):
            out.append(
                (
                    "terminal_velocity",
                    f"limit velocity {speed_m_s:g} m/s is beyond the terminal descent "
                    f"velocity {worst.descent_m_s:.4g} m/s at {worst.depth_m:g} m (eq. 19)",
                )
            )
    else:
        worst = max(ends, key=lambda t: t.ascent_m_s)
        if worst.ascent_m_s >= 0.0:
            out.append(
                (
                    "no_buoyancy",
                    f"the float cannot ascend from {worst.depth_m:g} m: no buoyancy left "
                    "with the piston fully out (eq. 19)",
                )
            )
        elif not worst.can_ascend_at(speed_m_s):
            out.append(
                (
                    "terminal_velocity",
                    f"limit velocity {speed_m_s:g} m/s is beyond the terminal ascent speed "
                    f"{-worst.ascent_m_s:.4g} m/s at {worst.depth_m:g} m (eq. 19)",
                )
            )
    field = field_for(cfg, end_m, speed_m_s)
    depths = (min(start_m, end_m), max(start_m, end_m))
    # A coarse enclosure is as guaranteed as a tight one: when it fits the piston rate,
    # so does the tight one inside it. Only a leg it cannot clear pays for the tight one
    # (whose bounds the violation prints), so verdicts and lines are the same, 3x sooner.
    coarse = field.rate_bound(depths, rel_tol=COARSE_REL_TOL)
    if -rate <= coarse.lo and coarse.hi <= rate:
        return out
    bound = field.rate_bound(depths)
    if bound.lo < -rate or bound.hi > rate:
        out.append(
            (
                "piston_rate",
                f"following the vector field needs u in [{bound.lo:.4g}, {bound.hi:.4g}] "
                f"m3/s, beyond the piston rate +-{rate:.4g} m3/s (section 6)",
            )
        )
    return out
