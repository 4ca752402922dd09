"""The simulated float's `Hardware`: emulated devices, on the loop's (virtual) clock.

Each device's `backend` in its section picks its emulator ("sim", the default) or the
real device ("hardware"): an I2C device on `[i2c] device` (the other addresses stay
emulated), a serial device on its `port`, the IMU on its SPI device. A simulation with
any real device must run in real time (`Hardware.real_devices` says which).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from datetime import datetime, timedelta

from seabotd.clock import SimulatedUtcClock, SystemUtcClock, parse_utc
from seabotd.config import Config
from seabotd.devices import DEVICES
from seabotd.drivers.gpio import GpioLine
from seabotd.drivers.i2c import I2CBus, I2CRouter
from seabotd.drivers.serial import ByteStream
from seabotd.drivers.spi import SpiDevice
from seabotd.hardware import (
    Hardware,
    SpiOpener,
    StreamOpener,
    device_locations,
    hardware_devices,
    serial_opener,
    spidev_opener,
)
from seabotd.messages import SimTruth
from seabotd.mission.model import Mission
from seabotd.sim.faults import FaultSchedule
from seabotd.sim.gpio import EmulatedGpioLine
from seabotd.sim.iridium import IridiumEmulator, IridiumSimConfig
from seabotd.sim.world import SimWorld


def sim_epoch(cfg: Config, mission: Mission | None = None) -> datetime:
    """Simulated UTC at start: `[sim] start_utc`, else a minute before a mission with a
    fixed start, else now."""
    if cfg.sim.start_utc is not None:
        return parse_utc(cfg.sim.start_utc)
    if mission is not None and isinstance(mission.start, datetime):
        return mission.start - timedelta(seconds=60)
    return SystemUtcClock(time.monotonic).now()


def _i2c(cfg: Config, world: SimWorld, real: tuple[str, ...]) -> I2CBus:
    """The emulated bus, with the addresses of real I2C devices routed to the Pi's bus."""
    real_i2c = [d for d in DEVICES if d.bus == "i2c" and d.id in real]
    if not real_i2c:
        return world.i2c
    from seabotd.drivers.i2c import LateI2CBus

    bus = LateI2CBus(cfg.i2c.device)
    routes: dict[int, I2CBus] = {getattr(cfg, d.section).address: bus for d in real_i2c}
    return I2CRouter(routes, world.i2c)


def _modem(
    cfg: Config, world: SimWorld, power: EmulatedGpioLine, now: Callable[[], float]
) -> IridiumEmulator:
    """The emulated Iridium modem, its sky (no service under water) and its gateway."""
    sky = cfg.sim.iridium
    outages = ((0.0, math.inf),) if sky.no_service else ()
    config = IridiumSimConfig(
        sbdix_s=sky.sbdix_s,
        failure_probability=sky.failure_probability,
        corrupt_mt_probability=sky.corrupt_mt_probability,
        ring_in_reply=sky.ring_in_reply,
        csq=sky.csq,
        outages=outages,
        seed=cfg.sim.seed + 11,
    )
    return IridiumEmulator(
        now,
        config=config,
        above_water=world.antenna_out_of_water,
        power=power,
        faults=FaultSchedule(cfg.sim.faults, "modem"),
    )


def sim_hardware(
    cfg: Config,
    mission: Mission | None,
    loop: asyncio.AbstractEventLoop,
    publish: Callable[[SimTruth], None] | None = None,
) -> tuple[Hardware, SimWorld]:
    """The simulated float and its world. Raises DeviceError when a device configured
    with `backend = "hardware"` needs a bus that cannot be opened (the I2C bus)."""
    utc = SimulatedUtcClock(loop.time, sim_epoch(cfg, mission), loop.time())
    world = SimWorld(cfg, loop.time, publish, cfg.pressure_sensor.period_s, utc.now)
    real = hardware_devices(cfg)

    async def emulated_gnss() -> ByteStream:
        world.gnss.reopen()  # a later mission opens the port its predecessor closed
        return world.gnss

    gnss: StreamOpener = (
        serial_opener(cfg.gnss.port, cfg.gnss.baud, "GNSS") if "gnss" in real else emulated_gnss
    )

    def emulated_imu() -> SpiDevice:
        return world.imu_spi

    imu = cfg.imu
    spi: SpiOpener = (
        spidev_opener(imu.spi_bus, imu.spi_chip_select, imu.spi_speed_hz)
        if "imu" in real
        else emulated_imu
    )
    modem_power = EmulatedGpioLine(loop.time)
    emulator = world.modem = _modem(cfg, world, modem_power, loop.time)

    async def emulated_modem() -> ByteStream:
        return emulator

    modem: StreamOpener = (
        serial_opener(cfg.modem.port, cfg.modem.baud, "Iridium modem")
        if "modem" in real
        else emulated_modem
    )

    def power_line() -> GpioLine:
        return modem_power

    where = device_locations(cfg, "sim-i2c")
    real_where = device_locations(cfg, cfg.i2c.name)
    for device in DEVICES:
        if device.id in real:
            where[device.id] = real_where[device.id]
        elif device.bus != "i2c":
            where[device.id] = (where[device.id][0], "emulated")
    hardware = Hardware(
        i2c=_i2c(cfg, world, real),
        utc=utc,
        serial={"gnss": gnss, "modem": modem},
        spi={"imu": spi},
        gpio={"modem_power": power_line},
        where=where,
        simulated=True,
        real_devices=real,
    )
    return hardware, world
