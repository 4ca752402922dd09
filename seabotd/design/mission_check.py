"""`seabotd mission check`: a mission against the float's envelope and its battery.

Pure: the same function serves the command line and the daemon, which runs it before
accepting a mission from any source. Waypoints are numbered from 0 in file order, as in
`seabotd.mission.model`. The float starts at the surface (z = 0); each waypoint is a leg
from the previous depth. After the last waypoint the float surfaces with the piston
fully out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from seabotd.config import Config
from seabotd.design.rules import (
    ascent_time_s,
    dive_energy,
    field_for,
    max_depth,
    piston_limited_velocity,
    terminal_velocities,
)
from seabotd.mission.model import Mission


@dataclass(frozen=True)
class MissionCheck:
    """The verdict on one mission: empty `violations` means it fits."""

    violations: tuple[str, ...]
    predicted_duration_s: float
    predicted_energy_wh: float
    piston_energy_wh: float
    electronics_energy_wh: float
    battery_capacity_wh: float
    depth_limit_m: float

    @property
    def ok(self) -> bool:
        return not self.violations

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
        }


COARSE_REL_TOL = 0.2
"""Tolerance of the first, cheap enclosure of a leg's control rate."""


def _limit(cfg: Config) -> tuple[float, str]:
    """The deepest a waypoint may be, and which limit that is."""
    fl = cfg.float
    physical = max_depth(fl.chi_m2, fl.piston_volume_min_m3, fl.piston_volume_max_m3)
    limits = [
        (cfg.mission.max_depth_m, "mission.max_depth_m"),
        (fl.max_depth_m, "float.max_depth_m"),
        (physical, "the depth where the piston can no longer compensate compressibility"),
    ]
    return min(limits, key=lambda limit: limit[0])


def check_mission(mission: Mission, cfg: Config) -> MissionCheck:
    """Check every waypoint of `mission` against `cfg`; never raises for a bad mission.

    Per waypoint (the leg from the previous depth): the depth within the limit; the limit
    velocity within mission.max_limit_velocity_m_s, within the piston-limited speed
    (section 6) and within the terminal speed of eq. 19 in the direction of travel at
    both ends of the leg (it is monotonic in depth); the vector-field rate enclosure of
    section 6 over the leg within the piston rate. Duration: the waypoints' durations
    (which include the transit) plus the final ascent at the terminal ascent velocity.
    Energy: eq. 20 per depth change, the final stroke to V_p^+ at the surface, and the
    electronics over the whole duration, against the battery's capacity.
    """
    fl, ctl = cfg.float, cfg.control
    a, b, chi = fl.a, fl.b, fl.chi_m2
    v_lo, v_hi, rate = fl.piston_volume_min_m3, fl.piston_volume_max_m3, fl.piston_rate_max_m3_s
    depth_limit, limit_name = _limit(cfg)
    limited = piston_limited_velocity(rate, chi)
    capacity = fl.battery_capacity_wh

    max_speed = cfg.mission.max_limit_velocity_m_s
    electronics_w = fl.electronics_power_w
    # A leg's verdict and energy depend only on its two depths and its velocity, and a
    # mission repeats a few legs many times (the Guerledan mission is 8 cycles of 7):
    # each distinct leg is checked once (its interval enclosure is the costly part).
    legs: dict[tuple[float, ...], tuple[tuple[str, ...], float]] = {}
    violations: list[str] = []
    piston_wh = electronics_wh = duration_s = 0.0
    exhausted = False
    previous = 0.0
    label = "start"
    for i, wp in enumerate(mission.waypoint):
        depth = wp.depth_m
        label = f"waypoint {i} ({depth:g} m)"
        speed = ctl.limit_velocity_m_s if wp.limit_velocity_m_s is None else wp.limit_velocity_m_s
        if depth > depth_limit:
            violations.append(
                f"{label}: depth {depth:g} m is beyond the limit of {depth_limit:.4g} m "
                f"({limit_name})"
            )
        if speed > max_speed:
            violations.append(
                f"{label}: limit velocity {speed:g} m/s is beyond "
                f"mission.max_limit_velocity_m_s {max_speed:g} m/s"
            )
        if depth != previous:
            # The signs keep -0.0 apart from 0.0: messages print the depths with :g.
            key = (previous, depth, speed, math.copysign(1.0, previous), math.copysign(1.0, depth))
            leg = legs.get(key)
            if leg is None:
                leg = legs[key] = _leg(cfg, previous, depth, speed, limited)
            violations.extend(f"{label}: {v}" for v in leg[0])
            piston_wh += leg[1]
        duration_s += wp.duration_s
        electronics_wh += electronics_w * wp.duration_s / 3600.0
        if not exhausted and piston_wh + electronics_wh > capacity:
            exhausted = True
            violations.append(
                f"{label}: battery exhausted: {piston_wh + electronics_wh:.4g} Wh needed by "
                f"the end of this stop, capacity {capacity:g} Wh"
            )
        previous = depth

    ascent_s = ascent_time_s(a, b, chi, v_hi, previous)
    if not math.isfinite(ascent_s):
        violations.append(
            f"{label}: the float cannot surface from {previous:g} m: no buoyancy left with "
            "the piston fully out (eq. 19)"
        )
    duration_s += ascent_s
    electronics_wh += fl.electronics_power_w * ascent_s / 3600.0
    # Surfacing: from neutral at the last depth (V_p = chi z) to the piston fully out.
    stroke_m3 = min(max(0.0, v_hi - chi * previous), v_hi - v_lo)
    piston_wh += stroke_m3 / rate * fl.motor_power_w / 3600.0
    total_wh = piston_wh + electronics_wh
    if not exhausted and total_wh > capacity:
        violations.append(
            f"{label}: battery exhausted during the final ascent: {total_wh:.4g} Wh needed, "
            f"capacity {capacity:g} Wh"
        )
    return MissionCheck(
        violations=tuple(violations),
        predicted_duration_s=duration_s,
        predicted_energy_wh=total_wh,
        piston_energy_wh=piston_wh,
        electronics_energy_wh=electronics_wh,
        battery_capacity_wh=capacity,
        depth_limit_m=depth_limit,
    )


def _leg(
    cfg: Config, start_m: float, end_m: float, speed_m_s: float, limited_m_s: float
) -> tuple[tuple[str, ...], float]:
    """The violations of the leg start_m -> end_m at speed_m_s, and its energy (eq. 20)."""
    fl = cfg.float
    energy = dive_energy(
        fl.a, fl.b, fl.chi_m2, end_m - start_m, speed_m_s, fl.piston_rate_max_m3_s, fl.motor_power_w
    )
    return tuple(_leg_violations(cfg, start_m, end_m, speed_m_s, limited_m_s)), energy.energy_wh


def _leg_violations(
    cfg: Config, start_m: float, end_m: float, speed_m_s: float, limited_m_s: float
) -> list[str]:
    """What the float cannot do on the leg start_m -> end_m at speed_m_s."""
    fl = cfg.float
    a, b, chi = fl.a, fl.b, fl.chi_m2
    v_lo, v_hi, rate = fl.piston_volume_min_m3, fl.piston_volume_max_m3, fl.piston_rate_max_m3_s
    out: list[str] = []
    if speed_m_s > limited_m_s:
        out.append(
            f"limit velocity {speed_m_s:g} m/s is beyond {limited_m_s:.4g} m/s, the speed the "
            "piston rate can compensate (section 6: dV_p max / chi)"
        )
    ends = [terminal_velocities(a, b, chi, v_lo, v_hi, z) for z in (start_m, end_m)]
    if end_m > start_m:
        worst = min(ends, key=lambda t: t.descent_m_s)
        if not worst.can_descend_at(speed_m_s):
            out.append(
                f"limit velocity {speed_m_s:g} m/s is beyond the terminal descent velocity "
                f"{worst.descent_m_s:.4g} m/s at {worst.depth_m:g} m (eq. 19)"
            )
    else:
        worst = max(ends, key=lambda t: t.ascent_m_s)
        if worst.ascent_m_s >= 0.0:
            out.append(
                f"the float cannot ascend from {worst.depth_m:g} m: no buoyancy left with "
                "the piston fully out (eq. 19)"
            )
        elif not worst.can_ascend_at(speed_m_s):
            out.append(
                f"limit velocity {speed_m_s:g} m/s is beyond the terminal ascent speed "
                f"{-worst.ascent_m_s:.4g} m/s at {worst.depth_m:g} m (eq. 19)"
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
            f"following the vector field needs u in [{bound.lo:.4g}, {bound.hi:.4g}] m3/s, "
            f"beyond the piston rate +-{rate:.4g} m3/s (section 6)"
        )
    return out
