"""The seam between the daemon and the world: what its drivers talk to.

`Hardware` holds the I2C bus, how to open each serial port and SPI device, the GPIO
lines, and the UTC clock; the daemon never asks whether they are the float's or the
simulator's. `float_hardware` builds the float's (smbus2 on `[i2c] device`,
pyserial-asyncio-fast for serial ports, spidev for SPI, libgpiod for GPIO, UTC learnt
from the GNSS receiver: the Pi has no real-time clock); `seabotd.sim.hardware.
sim_hardware` builds the simulated float's, where each device's `backend` in its
section chooses its emulator (default) or the real device, so a bench can run a real
GNSS receiver, or a real sensor, with the simulated float. Production code never
imports `seabotd.sim`.

Serial ports, SPI devices and GPIO lines are opened when their task starts (and
reopened after a failure), never at import or construction: a missing port is a
device down, not a daemon that cannot start.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field

from seabotd.clock import GnssUtcClock, UtcClock
from seabotd.config import Config
from seabotd.devices import DEVICES
from seabotd.drivers.gpio import GpioLine
from seabotd.drivers.i2c import I2CBus
from seabotd.drivers.serial import ByteStream, open_serial
from seabotd.drivers.spi import SpiDevice

StreamOpener = Callable[[], Awaitable[ByteStream]]
"""Opens a serial device's byte stream; raises DeviceError when it cannot."""
SpiOpener = Callable[[], SpiDevice]
GpioOpener = Callable[[], GpioLine]


@dataclass(frozen=True)
class Hardware:
    i2c: I2CBus
    utc: UtcClock
    serial: Mapping[str, StreamOpener]
    """Per serial device id (`gnss`, and `modem` for the Iridium issue)."""
    spi: Mapping[str, SpiOpener] = field(default_factory=dict)
    """Per SPI device id (`imu`)."""
    gpio: Mapping[str, GpioOpener] = field(default_factory=dict)
    """Per GPIO line name (`modem_power`)."""
    where: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    """Per device id: (bus, address or port), as `probe` and log lines name them."""
    simulated: bool = False
    """A simulated float: no fsync of the log, a per-stop report against the truth."""
    real_devices: tuple[str, ...] = ()
    """In a simulation, the devices on their real backend: the loop must run in real time."""


def serial_opener(port: str, baud: int, label: str) -> StreamOpener:
    async def open_port() -> ByteStream:
        return await open_serial(port, baud, label)

    return open_port


def spidev_opener(bus: int, chip_select: int, speed_hz: int) -> SpiOpener:
    def open_spi() -> SpiDevice:
        from seabotd.drivers.spi import SpidevDevice

        return SpidevDevice(bus, chip_select, speed_hz)

    return open_spi


def gpiod_opener(chip: str, line: int) -> GpioOpener:
    def open_line() -> GpioLine:
        from seabotd.drivers.gpio import GpiodLine

        return GpiodLine(chip, line)

    return open_line


def device_locations(cfg: Config, i2c_name: str) -> dict[str, tuple[str, str]]:
    """(bus, address or port) of every device of the registry, from the configuration."""
    where: dict[str, tuple[str, str]] = {}
    for spec in DEVICES:
        section = getattr(cfg, spec.section)
        if spec.bus == "i2c":
            where[spec.id] = (i2c_name, f"0x{section.address:02x}")
        elif spec.bus == "serial":
            where[spec.id] = ("serial", section.port)
        else:
            where[spec.id] = ("spi", f"spidev{section.spi_bus}.{section.spi_chip_select}")
    return where


def hardware_devices(cfg: Config) -> tuple[str, ...]:
    """The devices whose section says `backend = "hardware"` (meaningful under --sim)."""
    return tuple(d.id for d in DEVICES if getattr(cfg, d.section).backend == "hardware")


def float_hardware(cfg: Config) -> Hardware:
    """The float's devices; the I2C bus is opened at its first transfer (`LateI2CBus`)."""
    from seabotd.drivers.i2c import LateI2CBus

    imu, modem = cfg.imu, cfg.modem
    # The default event loop's clock is time.monotonic; UTC is learnt from GNSS fixes.
    return Hardware(
        i2c=LateI2CBus(cfg.i2c.device),
        utc=GnssUtcClock(time.monotonic),
        serial={
            "gnss": serial_opener(cfg.gnss.port, cfg.gnss.baud, "GNSS"),
            "modem": serial_opener(modem.port, modem.baud, "Iridium modem"),
        },
        spi={"imu": spidev_opener(imu.spi_bus, imu.spi_chip_select, imu.spi_speed_hz)},
        gpio={"modem_power": gpiod_opener(modem.power_gpio_chip, modem.power_gpio_line)},
        where=device_locations(cfg, cfg.i2c.name),
    )
