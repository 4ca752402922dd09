"""The simulated float: physics, device emulators on an emulated I2C bus, and the truth.

The physics advances lazily, in fixed sub-steps, up to the loop time of each I2C
transfer, so the emulators always answer from the state of the float at the moment
they are asked. The truth (`SimTruth`) is published from the same sub-steps, every
`truth_period_s` of simulated time, without a task of its own. The slow parts of the
world (the air in the hull, the batteries, the drift) step once per simulated second.

Every device of the float has its emulator: the 89BSD, the piston board, the BME280 in
the hull, the TSYS01 water temperature, the power board and its batteries, the
thruster board on the I2C bus, the GNSS receiver as a byte stream (`gnss`), and the
ICM-20948 IMU on SPI (`imu_spi`), which sees the hull rock in the waves and turn with
its thrusters through the configured hard and soft iron.

Faults (`[[sim.faults]]`) are the emulators' (`seabotd.sim.faults`); a "slow" one is
the bus's, SPI device's or stream's, which make each transfer to the device wait. The
world's own events: a leak into the hull, an extra electrical load on the batteries
(`battery_drain_w`), the seafloor (`seafloor_depth_m`, in the physics).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

from seabotd.config import Config
from seabotd.devices import DEVICES
from seabotd.messages import SimTruth
from seabotd.sim.bme280 import Bme280Emulator, InternalAir
from seabotd.sim.bsd89 import Bsd89Emulator
from seabotd.sim.drift import Drift
from seabotd.sim.faults import FaultSchedule, latency_now
from seabotd.sim.gnss import GnssEmulator, GnssState
from seabotd.sim.i2c import EmulatedI2CBus, I2CDevice
from seabotd.sim.icm20948 import Icm20948Emulator, ImuTruth
from seabotd.sim.ms5837 import Ms5837Emulator
from seabotd.sim.physics import FloatPhysics
from seabotd.sim.piston import PistonBoardEmulator
from seabotd.sim.power import BatteryModel, PowerBoardEmulator
from seabotd.sim.spi import EmulatedSpiDevice
from seabotd.sim.thrusters import ThrusterBoardEmulator
from seabotd.sim.tsys01 import Tsys01Emulator, water_temperature_profile

if TYPE_CHECKING:
    from seabotd.sim.iridium import IridiumEmulator

SLOW_STEP_S = 1.0
SLEEP_POWER_W = 0.05
"""What the float draws while the power board keeps the Pi off (its own PIC)."""
"""Simulated seconds between steps of the slow models (hull air, batteries, drift)."""
WAVE_ROLL_S = 4.0
WAVE_PITCH_S = 5.3
"""Periods of the hull's roll and pitch in the waves at the surface."""
WAVE_DEPTH_M = 1.0
"""The waves' rocking fades with depth over this scale."""
THRUSTERS_WET_M = 0.5
"""The hull is at the surface (its thrusters can move it) above this depth."""
THRUSTER_POWER_W = 30.0
"""Electrical power of one thruster at full effort (a small ESC and motor at 12 V)."""


class SimWorld:
    def __init__(
        self,
        cfg: Config,
        now: Callable[[], float],
        publish: Callable[[SimTruth], None] | None = None,
        truth_period_s: float = 0.2,
        utc: Callable[[], datetime] | None = None,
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
        faults = {d.id: FaultSchedule(sim.faults, d.id) for d in DEVICES}
        self.faults = faults
        """Each device's fault schedule, by device id."""
        self.piston = PistonBoardEmulator(
            now,
            faults["piston"],
            speed_ticks_s=sim.piston_speed_ticks_s,
            stroke_ticks=flt.piston_stroke_ticks,
            rng=random.Random(sim.seed + 1),
        )
        self.pressure: I2CDevice
        if cfg.pressure_sensor.model == "ms5837":
            self.pressure = Ms5837Emulator(
                self._pressure,
                now,
                faults["pressure"],
                random.Random(sim.seed),
                sim.pressure_noise_pa,
            )
        else:
            self.pressure = Bsd89Emulator(
                source=self._pressure,
                now=now,
                faults=faults["pressure"],
                rng=random.Random(sim.seed),
                noise_pa=sim.pressure_noise_pa,
                full_scale_bar=cfg.pressure_sensor.full_scale_bar,
            )
        self.air = InternalAir()
        self.battery = BatteryModel(
            flt.battery_capacity_wh, cfg.power.cells_per_pack, soc=sim.battery_soc
        )
        self.drift = Drift(
            sim.start_lat_deg,
            sim.start_lon_deg,
            sim.current_east_m_s,
            sim.current_north_m_s,
            heading_deg=sim.start_heading_deg,
            speed_max_m_s=sim.thruster_speed_m_s,
            turn_rate_max_deg_s=sim.thruster_turn_rate_deg_s,
        )
        self._sim = sim
        self._motor_w = flt.motor_power_w
        self._electronics_w = flt.electronics_power_w
        self._utc: Callable[[], datetime] = utc or (lambda: datetime.now(UTC))
        air = self.air
        self.internal = Bme280Emulator(
            lambda: (air.pressure_pa, air.temperature_c, air.humidity_pct),
            now,
            faults["internal_sensor"],
            rng=random.Random(sim.seed + 3),
        )
        self.water = Tsys01Emulator(
            self._water_temperature,
            now,
            faults["water_temperature"],
            rng=random.Random(sim.seed + 4),
        )
        self.power = PowerBoardEmulator(
            now, self.battery, faults["power"], rng=random.Random(sim.seed + 5)
        )
        self.thrusters = ThrusterBoardEmulator(
            now, faults["thrusters"], rng=random.Random(sim.seed + 6)
        )
        self.modem: IridiumEmulator | None = None
        """The Iridium modem and its gateway, set by `sim_hardware`."""
        self.gnss = GnssEmulator(now, self._gnss_state, random.Random(sim.seed + 7), faults["gnss"])
        self.imu = Icm20948Emulator(
            self._imu_truth,
            now,
            faults["imu"],
            random.Random(sim.seed + 8),
            field_ut=sim.magnetic_field_ut,
            inclination_deg=sim.magnetic_inclination_deg,
            declination_deg=sim.magnetic_declination_deg,
            hard_iron_ut=sim.imu_hard_iron_ut,
            soft_iron=sim.imu_soft_iron,
        )
        self.imu_spi = EmulatedSpiDevice(
            self.imu, before_transfer=self.advance, latency=latency_now(faults["imu"], now)
        )
        devices: dict[int, I2CDevice] = {
            cfg.pressure_sensor.address: self.pressure,
            cfg.piston.address: self.piston,
            cfg.internal_sensor.address: self.internal,
            cfg.water_temperature.address: self.water,
            cfg.power.address: self.power,
            cfg.thrusters.address: self.thrusters,
        }
        latency: dict[int, Callable[[], float]] = {}
        for spec in DEVICES:
            late = latency_now(faults[spec.id], now) if spec.bus == "i2c" else None
            if late is not None:
                latency[getattr(cfg, spec.section).address] = late
        self.i2c = EmulatedI2CBus(devices, before_transfer=self.advance, latency=latency)
        self.time_s = now()
        self._publish = publish
        self._truth_period = truth_period_s
        self._next_truth = self.time_s
        self._next_slow = self.time_s + SLOW_STEP_S
        self._drift_time_s = self.time_s
        self._motor_s = 0.0

    def _water_temperature(self) -> float:
        sim = self._sim
        return water_temperature_profile(
            max(self.physics.z, 0.0),
            sim.water_temperature_c,
            sim.deep_water_temperature_c,
            sim.thermocline_depth_m,
            sim.thermocline_width_m,
        )

    def _imu_truth(self) -> ImuTruth:
        """The hull's attitude now: upright, rolled and pitched by the waves near the
        surface (fading with depth), turned by the thrusters (`Drift`)."""
        t = self._now()
        d = self.drift
        heading = (d.heading_deg + d.yaw_rate_deg_s * (t - self._drift_time_s)) % 360.0
        amplitude = self._sim.wave_tilt_deg * math.exp(-max(self.physics.z, 0.0) / WAVE_DEPTH_M)
        w_roll, w_pitch = 2.0 * math.pi / WAVE_ROLL_S, 2.0 * math.pi / WAVE_PITCH_S
        return ImuTruth(
            roll_deg=amplitude * math.sin(w_roll * t),
            pitch_deg=amplitude * math.sin(w_pitch * t + 1.0),
            heading_true_deg=heading,
            roll_rate_deg_s=amplitude * w_roll * math.cos(w_roll * t),
            pitch_rate_deg_s=amplitude * w_pitch * math.cos(w_pitch * t + 1.0),
            yaw_rate_deg_s=d.yaw_rate_deg_s,
            temperature_c=self.air.temperature_c,
        )

    def snapshot(self) -> dict[str, object]:
        """The world's state now (`restore` takes it back): the float's depth, velocity,
        piston, position, heading and batteries."""
        self.advance()
        d = self.drift
        return {
            "time_s": self.time_s,
            "z_m": self.physics.z,
            "dz_m_s": self.physics.dz,
            "piston": self.piston.checkpoint(),
            "lat_deg": d.lat_deg,
            "lon_deg": d.lon_deg,
            "heading_deg": d.heading_deg,
            "battery_wh": list(self.battery.pack_energy_wh),
        }

    def restore(self, saved: dict[str, Any]) -> None:
        """Put the float back where `snapshot` saw it (the world's clock is the loop's)."""
        self.physics.z = float(saved["z_m"])
        self.physics.dz = float(saved["dz_m_s"])
        self.piston.restore(saved["piston"])
        d = self.drift
        d.lat_deg, d.lon_deg = float(saved["lat_deg"]), float(saved["lon_deg"])
        d.heading_deg = float(saved["heading_deg"]) % 360.0
        self.battery.restore(saved["battery_wh"])

    def antenna_out_of_water(self) -> bool:
        """The GNSS and Iridium antennas are on top of the hull: out of the water while
        the hull floats up."""
        self.advance()
        return self.physics.z < 0.0

    def _gnss_state(self) -> GnssState:
        antenna_out = self.antenna_out_of_water()
        d = self.drift
        return (self._utc(), d.lat_deg, d.lon_deg, antenna_out, d.speed_m_s, d.course_deg)

    def _slow_step(self, dt: float) -> None:
        sim = self._sim
        if sim.leak_m3_s > 0.0 and self.air.leak_m3_s == 0.0 and self.time_s >= sim.leak_start_s:
            self.air.set_leak(sim.leak_m3_s)
        self.air.step(dt)
        # The thrusters push the hull only while it floats (they are above the piston).
        left, right = self.thrusters.efforts if self.physics.z < THRUSTERS_WET_M else (0.0, 0.0)
        self.drift.step(dt, left, right)
        self._drift_time_s = self.time_s
        motor = self.piston.motor_time_s
        thrust_w = THRUSTER_POWER_W * (abs(left) + abs(right))
        # Asleep (the power board cut the Pi's power), only the board itself draws.
        awake = self.power.pi_powered_at(self.time_s)
        electronics_w = self._electronics_w if awake else SLEEP_POWER_W
        energy_j = (electronics_w + thrust_w) * dt + self._motor_w * (motor - self._motor_s)
        if sim.battery_drain_w:
            # The extra load, over the part of this step after it began.
            drained_s = min(dt, self.time_s - sim.battery_drain_start_s)
            if drained_s > 0.0:
                energy_j += sim.battery_drain_w * drained_s
        self._motor_s = motor
        self.battery.drain(energy_j / 3600.0)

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
        time_s = self.time_s
        if time_s + h > t:
            return  # already there: most transfers come within a sub-step of the last
        physics = self.physics
        piston = self.piston
        publish = self._publish
        offset, tick = self._offset, self._tick
        while time_s + h <= t:
            if publish is not None and time_s >= self._next_truth - 1e-9:
                publish(self.truth_now())
                self._next_truth += self._truth_period
            piston.advance(h)
            physics.step(h, offset - piston.position_exact * tick)
            time_s += h
            self.time_s = time_s
            if time_s >= self._next_slow:
                self._slow_step(SLOW_STEP_S)
                self._next_slow += SLOW_STEP_S

    def truth_now(self) -> SimTruth:
        """The truth at the physics' own time (no advance)."""
        return SimTruth(
            time_s=self.time_s,
            depth_m=self.physics.z,
            velocity_m_s=self.physics.dz,
            piston_volume_m3=self.piston_volume_m3(),
            motor_time_s=self.piston.motor_time_s,
        )
