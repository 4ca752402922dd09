"""The seam between the daemon and the world: what its drivers talk to.

`Hardware` holds the I2C bus, how to open the serial devices, and the UTC clock; the
daemon never asks whether they are the float's or the simulator's. `float_hardware`
builds the float's (smbus2 on /dev/i2c-1, pyserial-asyncio-fast, UTC learnt from the
GNSS receiver: the Pi has no real-time clock); `seabotd.sim.hardware.sim_hardware`
builds the simulated float's (the emulated bus, the emulated receiver, a UTC clock on
the loop's virtual time). Production
code never imports `seabotd.sim`.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from seabotd.clock import GnssUtcClock, UtcClock
from seabotd.config import Config
from seabotd.drivers.i2c import I2CBus
from seabotd.drivers.serial import ByteStream, open_serial


@dataclass(frozen=True)
class Hardware:
    i2c: I2CBus
    utc: UtcClock
    open_gnss: Callable[[], Awaitable[ByteStream]]
    """Opens the GNSS receiver's byte stream (raises DeviceError when it cannot)."""
    simulated: bool = False
    """A simulated float: no fsync of the log, a per-stop report against the truth."""


def serial_opener(port: str, baud: int, label: str) -> Callable[[], Awaitable[ByteStream]]:
    async def open_port() -> ByteStream:
        return await open_serial(port, baud, label)

    return open_port


def float_hardware(cfg: Config, i2c_bus: int | str = 1) -> Hardware:
    """The float's devices. Raises DeviceError when the I2C bus cannot be opened."""
    from seabotd.drivers.i2c import Smbus2Bus

    # The default event loop's clock is time.monotonic; UTC is learnt from GNSS fixes.
    return Hardware(
        i2c=Smbus2Bus(i2c_bus),
        utc=GnssUtcClock(time.monotonic),
        open_gnss=serial_opener(cfg.gnss.port, cfg.gnss.baud, "GNSS"),
    )
