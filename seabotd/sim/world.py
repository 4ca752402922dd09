"""The simulated float: physics, device emulators on an emulated I2C bus, and the truth.

The physics advances lazily, in fixed sub-steps, up to the loop time of each I2C
transfer, so the emulators always answer from the state of the float at the moment
they are asked. The truth (`SimTruth`) is published from the same sub-steps, every
`truth_period_s` of simulated time, without a task of its own.
"""

from __future__ import annotations

import random
from collections.abc import Callable

from seabotd.config import Config
from seabotd.messages import SimTruth
from seabotd.sim.bsd89 import Bsd89Emulator
from seabotd.sim.faults import FaultSchedule
from seabotd.sim.i2c import EmulatedI2CBus
from seabotd.sim.physics import FloatPhysics
from seabotd.sim.piston import PistonBoardEmulator


class SimWorld:
    def __init__(
        self,
        cfg: Config,
        now: Callable[[], float],
        publish: Callable[[SimTruth], None] | None = None,
        truth_period_s: float = 0.2,
    ) -> None:
        sim, flt = cfg.sim, cfg.float
        self._now = now
        self._offset = sim.piston_offset_m3
        self._tick = flt.piston_tick_volume_m3
        self._h = sim.physics_step_s
        self._atm = sim.atmospheric_pressure_pa
        self._temp = sim.water_temperature_c
        self.physics = FloatPhysics(flt, sim)
        self.physics.z = self.physics.surface_rest_depth(sim.piston_offset_m3)
        self.piston = PistonBoardEmulator(
            now,
            FaultSchedule(sim.faults, "piston"),
            speed_ticks_s=sim.piston_speed_ticks_s,
            stroke_ticks=flt.piston_stroke_ticks,
            rng=random.Random(sim.seed + 1),
        )
        self.pressure = Bsd89Emulator(
            source=self._pressure,
            now=now,
            faults=FaultSchedule(sim.faults, "pressure"),
            rng=random.Random(sim.seed),
            noise_pa=sim.pressure_noise_pa,
            full_scale_bar=cfg.pressure_sensor.full_scale_bar,
        )
        self.i2c = EmulatedI2CBus(
            {cfg.pressure_sensor.address: self.pressure, cfg.piston.address: self.piston},
            before_transfer=self.advance,
        )
        self.time_s = now()
        self._publish = publish
        self._truth_period = truth_period_s
        self._next_truth = self.time_s

    def piston_volume_m3(self) -> float:
        """True V_p: the piston's offset from neutral at tick 0, minus its travel in."""
        return self._offset - self.piston.position_exact * self._tick

    def _pressure(self) -> tuple[float, float]:
        # The physics runs in whole sub-steps, up to one behind the loop clock: the
        # sensor sees the float where it is now, extrapolated over that remainder.
        return self._atm + self.physics.gauge_pressure_pa(self._now() - self.time_s), self._temp

    def advance(self) -> None:
        """Integrate up to the loop's current time, in whole physics sub-steps."""
        t = self._now()
        h = self._h
        physics = self.physics
        piston = self.piston
        while self.time_s + h <= t:
            if self._publish is not None and self.time_s >= self._next_truth - 1e-9:
                self._publish(self.truth_now())
                self._next_truth += self._truth_period
            piston.advance(h)
            physics.step(h, self._offset - piston.position_exact * self._tick)
            self.time_s += h

    def truth_now(self) -> SimTruth:
        """The truth at the physics' own time (no advance)."""
        return SimTruth(
            time_s=self.time_s,
            depth_m=self.physics.z,
            velocity_m_s=self.physics.dz,
            piston_volume_m3=self.piston_volume_m3(),
            motor_time_s=self.piston.motor_time_s,
        )
