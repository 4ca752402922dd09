"""GNSS receiver frontend: NMEA 0183 over a `ByteStream`, published as `GnssFix`.

The codec is `drivers/nmea.py` (pure); the stream is given (`drivers/serial.py`'s
`SerialStream` on the float, `sim/gnss.py`'s `GnssEmulator` in simulation), and this
task never reopens it.
"""

from __future__ import annotations

import asyncio
import logging

from seabotd.bus import Bus
from seabotd.config import GnssConfig
from seabotd.drivers.i2c import HealthReporter
from seabotd.drivers.nmea import FixAssembler, NmeaReader
from seabotd.drivers.serial import ByteStream
from seabotd.errors import DeviceError

RETRY_S = 1.0
"""Wait after end of stream or an I/O error before reading again."""

_log = logging.getLogger("seabotd.gnss")


async def run_gnss(
    bus: Bus, stream: ByteStream, cfg: GnssConfig, health: HealthReporter | None = None
) -> None:
    """Read the receiver forever and publish one `GnssFix` per epoch.

    Health (`DeviceHealth(device="gnss")`, on change only) goes down when no valid
    sentence arrived for `cfg.timeout_s` (silence, or only garbage), at end of stream and
    on a `DeviceError`, and back up with the next valid sentence. After end of stream or
    an error it waits `RETRY_S` and returns: a port that failed once (a USB receiver
    unplugged) stays at end of stream, and the caller reopens it. `health`: the caller's
    reporter, kept across reopenings (a new one otherwise). An epoch still waiting for
    its second sentence when the receiver falls silent is published then. A fix's
    `time_s` is the loop time at which the first sentence of its epoch was received.
    """
    loop = asyncio.get_running_loop()
    reader = NmeaReader()
    assembler = FixAssembler()
    health = HealthReporter(bus, "gnss", _log) if health is None else health
    deadline = loop.time() + cfg.timeout_s  # no valid sentence by then: down
    while True:
        try:
            async with asyncio.timeout_at(deadline):
                data = await stream.receive()
        except TimeoutError:
            now = loop.time()
            for fix in assembler.flush():
                bus.publish(fix)
            health.down(now, f"no valid NMEA for {cfg.timeout_s:g} s")
            deadline = now + cfg.timeout_s
            continue
        except (DeviceError, OSError) as exc:
            await _lost(bus, assembler, health, loop.time(), str(exc) or type(exc).__name__)
            return
        now = loop.time()
        if not data:
            await _lost(bus, assembler, health, now, "end of stream")
            return
        sentences = reader.feed(data)
        if sentences:
            health.up(now)
            deadline = now + cfg.timeout_s
        for sentence in sentences:
            for fix in assembler.add(sentence, now):
                bus.publish(fix)


async def _lost(
    bus: Bus, assembler: FixAssembler, health: HealthReporter, now: float, reason: str
) -> None:
    for fix in assembler.flush():
        bus.publish(fix)
    health.down(now, reason)
    await asyncio.sleep(RETRY_S)
