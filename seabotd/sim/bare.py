"""The bare loop: the same physics, EKF and control math, without asyncio, drivers or
logging. The benchmark's yardstick for the cost of the whole daemon, and a quick way to
evaluate a tuning.

"The same physics" is the daemon's: `FloatPhysics` for the float and the piston board
emulator's motor model (`PistonBoardEmulator.advance`, set point written to its
register each step), in the same sub-steps; the pressure is the true pressure plus
the sensor's noise, without the 89BSD's conversions.
"""

from __future__ import annotations

import random

from seabotd.config import Config
from seabotd.control.pilot import DepthPilot
from seabotd.drivers.piston import REG_SETPOINT
from seabotd.immutable import immutable
from seabotd.mission.model import Mission
from seabotd.mission.plan import MissionPlan
from seabotd.sim.faults import FaultSchedule
from seabotd.sim.physics import FloatPhysics
from seabotd.sim.piston import PistonBoardEmulator
from seabotd.sim.report import MissionReport, MissionSummary


@immutable
class BareResult:
    summary: MissionSummary
    sim_time_s: float
    steps: int


def run_bare(
    cfg: Config, mission: Mission, trace: list[tuple[float, ...]] | None = None
) -> BareResult:
    flt, sim = cfg.float, cfg.sim
    period = cfg.pressure_sensor.period_s
    sub = max(1, round(period / sim.physics_step_s))
    h = period / sub
    tick = flt.piston_tick_volume_m3
    offset = sim.piston_offset_m3
    physics = FloatPhysics(flt, sim)
    physics.z = physics.surface_rest_depth(sim.piston_offset_m3)
    rng = random.Random(sim.seed)
    plan = MissionPlan(mission, cfg.control.limit_velocity_m_s, cfg.control.transition_depth_m)
    pilot = DepthPilot(flt, cfg.estimation, cfg.control)
    report = MissionReport(plan, flt, start_s=0.0)
    faults = FaultSchedule(sim.faults, "pressure")
    t = 0.0
    piston = PistonBoardEmulator(
        lambda: t,
        FaultSchedule.none(),
        speed_ticks_s=sim.piston_speed_ticks_s,
        stroke_ticks=flt.piston_stroke_ticks,
    )
    steps = 0
    surfaced_s = 0.0
    horizon = plan.duration_s + 3600.0
    while t < horizon:
        for _ in range(sub):
            piston.advance(h)
            physics.step(h, offset - piston.position_exact * tick)
        t += period
        steps += 1
        pressure: float | None = (
            sim.atmospheric_pressure_pa
            + physics.gauge_pressure_pa()
            + rng.gauss(0.0, sim.pressure_noise_pa)
        )
        fault = faults.active(t)
        if fault == "garbage":
            pressure = rng.uniform(0.0, 7e5)
        elif fault == "nack":
            pressure = None
        v_m = -round(piston.position_exact) * tick
        target = plan.target(t)
        est, cmd = pilot.step(t, pressure, v_m, target)
        piston.write(REG_SETPOINT, cmd.setpoint_ticks.to_bytes(2, "little"))
        report.add_truth(t, physics.z, offset - piston.position_exact * tick, piston.motor_time_s)
        true_eq = physics.equilibrium_volume(max(physics.z, 0.0)) - sim.piston_offset_m3
        report.add_estimate(
            t,
            (est.depth_m, est.velocity_m_s, est.v0_m3, est.chi_m2),
            pilot.ekf.equilibrium_volume(max(physics.z, 0.0)) - true_eq,
        )
        if trace is not None:
            trace.append(
                (
                    t,
                    physics.z,
                    physics.dz,
                    est.depth_m,
                    est.velocity_m_s,
                    est.v0_m3,
                    est.chi_m2,
                    piston.position_exact,
                    cmd.setpoint_ticks,
                    target.depth_m,
                    float(est.valid),
                )
            )
        if target.phase == "surfacing":
            surfaced_s = surfaced_s + period if physics.z < cfg.control.surface_depth_m else 0.0
            if surfaced_s >= 10.0:
                break
    return BareResult(report.summary(), t, steps)
