"""The simulated float's `Hardware`: emulated devices, on the loop's (virtual) clock."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from datetime import datetime, timedelta

from seabotd.clock import SimulatedUtcClock, SystemUtcClock, parse_utc
from seabotd.config import Config
from seabotd.drivers.serial import ByteStream
from seabotd.hardware import Hardware, serial_opener
from seabotd.messages import SimTruth
from seabotd.mission.model import Mission
from seabotd.sim.world import SimWorld


def sim_epoch(cfg: Config, mission: Mission | None = None) -> datetime:
    """Simulated UTC at start: `[sim] start_utc`, else a minute before a mission with a
    fixed start, else now."""
    if cfg.sim.start_utc is not None:
        return parse_utc(cfg.sim.start_utc)
    if mission is not None and isinstance(mission.start, datetime):
        return mission.start - timedelta(seconds=60)
    return SystemUtcClock(time.monotonic).now()


def sim_hardware(
    cfg: Config,
    mission: Mission | None,
    loop: asyncio.AbstractEventLoop,
    publish: Callable[[SimTruth], None] | None = None,
) -> tuple[Hardware, SimWorld]:
    """The simulated float and its world. With `[gnss] backend = "hardware"` a real
    receiver on its serial port stands in for the emulated one."""
    utc = SimulatedUtcClock(loop.time, sim_epoch(cfg, mission), loop.time())
    world = SimWorld(cfg, loop.time, publish, cfg.pressure_sensor.period_s, utc.now)

    async def emulated() -> ByteStream:
        return world.gnss

    open_gnss = (
        emulated
        if cfg.gnss.backend == "sim"
        else serial_opener(cfg.gnss.port, cfg.gnss.baud, "GNSS")
    )
    return Hardware(world.i2c, utc, open_gnss, simulated=True), world
