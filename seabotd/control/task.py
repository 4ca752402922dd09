"""The 5 Hz depth-control task: one EKF + control step per pressure reading."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

from seabotd.bus import Bus
from seabotd.config import Config
from seabotd.control.pilot import DepthPilot
from seabotd.messages import (
    DepthSetpoint,
    GnssFix,
    PistonCommand,
    PistonState,
    PressureSample,
    SafetyStatus,
)
from seabotd.mission.plan import Target

_WAITING = Target("waiting", -1, 0.0, 0.0)


_log = logging.getLogger("seabotd.control")
MOVED_M = 0.1
"""A surface pressure measured again this far (in metres of water) from the last is
logged: the sensor's offset changed, or the weather did."""


def afloat(fix: GnssFix | None, time_s: float) -> bool:
    """A fresh fix says the float is at the surface (`GnssFix.FRESH_S`)."""
    return fix is not None and fix.positioned and time_s - fix.time_s <= GnssFix.FRESH_S


def target_of(sp: DepthSetpoint | None) -> Target:
    if sp is None:
        return _WAITING
    return Target(sp.phase, sp.waypoint, sp.depth_m, sp.limit_velocity_m_s)  # type: ignore[arg-type]


async def run_depth_control(
    bus: Bus,
    cfg: Config,
    resume_surface_pa: float = math.nan,
    actuate: Callable[[PistonCommand], None] | None = None,
) -> None:
    """Feed each pressure reading to the pilot; publish its estimate, and hand its piston
    command to `actuate` (the arbiter, `seabotd.safety.arbiter`, which issues the final
    command; without one it is published as it is).

    The pressure task publishes a sample every period, an invalid one when the sensor
    did not answer, on which the EKF predicts alone. After an emergency the pilot
    steers for the surface (the arbiter sends the piston fully out whatever it asks).
    `resume_surface_pa` (a restart mid-dive, `seabotd.state`): the surface pressure
    measured before it; the pilot takes up the dive from the first reading and piston
    state.
    """
    request = bus.publish if actuate is None else actuate
    pilot = DepthPilot(cfg.float, cfg.estimation, cfg.control)
    samples = bus.subscribe(PressureSample, maxsize=16)
    surfacing = Target("surfacing", -1, 0.0, cfg.control.limit_velocity_m_s)
    try:
        while True:
            sample = await samples.get()
            pressure = sample.pressure_pa if sample.valid else None
            piston = bus.latest(PistonState)
            if math.isfinite(resume_surface_pa) and pressure is not None and piston is not None:
                z = pilot.resume(sample.time_s, resume_surface_pa, pressure, piston.volume_m3)
                _log.log(
                    logging.WARNING if z >= cfg.control.surface_depth_m else logging.INFO,
                    "resumed at %.2f m (surface pressure %.0f Pa)",
                    z,
                    resume_surface_pa,
                )
                resume_surface_pa = math.nan
            v_m = piston.volume_m3 if piston is not None else 0.0
            safety = bus.latest(SafetyStatus)
            if safety is not None and safety.pressure_untrusted:
                pressure = None  # no estimate built on readings that jumped
            if safety is not None and safety.emergency:
                target = surfacing
            else:
                target = target_of(bus.latest(DepthSetpoint))
            ref = pilot.surface_ref
            before = ref.pressure_pa if ref.measured else math.nan
            up = afloat(bus.latest(GnssFix), sample.time_s)
            estimate, command = pilot.step(
                sample.time_s,
                pressure,
                v_m,
                target,
                up,
                piston_age_s=math.inf if piston is None else sample.time_s - piston.time_s,
                emergency=safety is not None and safety.emergency,
            )
            if abs(ref.pressure_pa - before) > MOVED_M * pilot.rho_g:  # (NaN: first)
                _log.warning(
                    "surface pressure measured again: %.0f Pa, %+.2f m from the last (the "
                    "pressure sensor's offset changed, or the weather)",
                    ref.pressure_pa,
                    (ref.pressure_pa - before) / pilot.rho_g,
                )
            bus.publish(estimate)
            request(command)
    finally:
        bus.unsubscribe(samples)
