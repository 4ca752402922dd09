"""A u-blox GNSS receiver (M8 class, NMEA 4.0 defaults) as a `ByteStream`.

Once per second of loop time the emulator produces what the receiver sends after a
navigation epoch: GNRMC, GNVTG, GNGGA, GNGSA (talker GN: GPS + GLONASS), each with its
checksum and CR LF, plus, at random (seeded), a UBX NAV-PVT frame with a valid Fletcher
checksum (as on a receiver with both protocols enabled on the port) and a sentence with
one character changed (a bit error on the line). With the antenna under water the
receiver has no fix: GGA quality 0 with empty position fields, RMC and VTG status V/N,
GSA fix type 1.

Faults (like `sim/faults.py`'s `FaultSchedule`, `faults.active(t)`): 'nack' makes the
receiver silent, 'garbage' sends random bytes in place of a burst, 'stuck' repeats the
last burst byte for byte, 'no_fix' keeps it talking without a fix (a broken antenna
cable: no satellite heard), 'intermittent' drops each sentence (and UBX frame) of a
burst with its `drop_probability` (seeded), 'slow' delivers every read `latency_s` late
(the receiver's output latency: each `receive()` takes that much longer, so the
sentences arrive late, and not at all within a reader's timeout shorter than it).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import struct
from collections.abc import Callable
from datetime import datetime

from seabotd.drivers.nmea import KNOT_M_S, nmea_checksum, ubx_checksum
from seabotd.sim.faults import FaultSource, fault_config, latency_now

GnssState = tuple[datetime, float, float, bool, float, float]
"""(utc, lat_deg, lon_deg, antenna_out_of_water, speed_m_s, course_deg)."""

PERIOD_S = 1.0
UBX_NAV_PVT = (0x01, 0x07)
_NAV_PVT = struct.Struct("<IHBBBBBBIiBBBBiiiiIIiiiiiIIH6xihH")  # 92 bytes
_CORRUPT_WITH = "0123456789ABCDEFGHJKLMNPQRSTUVWXYZ"


def _expire(wake: asyncio.Future[None]) -> None:
    if not wake.done():
        wake.set_result(None)


def sentence(body: str) -> bytes:
    """`$body*hh\\r\\n` as bytes."""
    return f"${body}*{nmea_checksum(body):02X}\r\n".encode("ascii")


def ubx_frame(msg_class: int, msg_id: int, payload: bytes) -> bytes:
    body = bytes((msg_class, msg_id)) + len(payload).to_bytes(2, "little") + payload
    return b"\xb5b" + body + ubx_checksum(body)


def _dm(value: float, degree_digits: int) -> tuple[str, bool]:
    """NMEA ddmm.mmmmm (5 decimals, as u-blox) of |value|, and whether it is negative."""
    total = round(abs(value) * 60 * 100_000)  # in 1e-5 minutes: no 60.00000 minutes
    degrees, minutes = divmod(total, 60 * 100_000)
    whole, frac = divmod(minutes, 100_000)
    return f"{degrees:0{degree_digits}d}{whole:02d}.{frac:05d}", value < 0


class GnssEmulator:
    """What a u-blox receiver sends, paced on `now()` (the loop clock).

    `state()` is read once per burst. `receive()` sleeps until the next burst is due (a
    jump of the clock on a virtual-time loop) and returns it in chunks of at most
    `max_bytes`; `send()` ignores what it is given (the receiver's configuration is
    fixed); `close()` makes `receive()` return b''.
    """

    def __init__(
        self,
        now: Callable[[], float],
        state: Callable[[], GnssState],
        rng: random.Random,
        faults: FaultSource | None = None,
        *,
        ubx_probability: float = 0.1,
        corrupt_probability: float = 0.02,
        satellites: int = 12,
    ) -> None:
        self._now = now
        self._state = state
        self._rng = rng
        self._faults = faults
        self._latency = latency_now(faults, now)
        self._ubx_p = ubx_probability
        self._corrupt_p = corrupt_probability
        self._satellites = satellites
        self._next = float(math.ceil(now()))
        self._pending = b""
        self._last_burst = b""
        self._closed = asyncio.Event()
        self._wake: asyncio.Future[None] | None = None
        self.bursts = 0
        self.ubx_frames = 0
        self.corrupted = 0
        self.dropped = 0
        """Sentences and frames an "intermittent" fault dropped."""
        self.sent: list[bytes] = []

    async def receive(self, max_bytes: int = 4096) -> bytes:
        if max_bytes < 1:
            raise ValueError("max_bytes must be positive")
        while not self._pending:
            if self._closed.is_set():
                return b""
            delay = self._next - self._now()
            if delay > 0:
                await self._until_due(delay)
                continue
            due = self._next
            self._next = due + PERIOD_S
            if self._next <= self._now():  # the reader was away: skip missed epochs
                self._next = math.floor(self._now()) + PERIOD_S
            self._pending = self._produce(due)
        if self._latency is not None:
            await self._late(self._latency)
            if self._closed.is_set():
                return b""
        out, self._pending = self._pending[:max_bytes], self._pending[max_bytes:]
        return out

    async def _until_due(self, delay: float) -> None:
        """Sleep `delay` s, or until `close()`: one timer on a future (the cheapest wait
        that a close can cut short; this emulator waits once a simulated second)."""
        loop = asyncio.get_running_loop()
        wake: asyncio.Future[None] = loop.create_future()
        self._wake = wake
        timer = loop.call_later(delay, _expire, wake)
        try:
            await wake
        finally:
            self._wake = None
            timer.cancel()

    async def _late(self, latency: Callable[[], float]) -> None:
        """Wait out a "slow" fault's latency now (a close cuts it short)."""
        delay = latency()
        if delay > 0.0:
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(delay):
                    await self._closed.wait()

    async def send(self, data: bytes) -> None:
        if self._latency is not None:
            await self._late(self._latency)
        self.sent.append(bytes(data))

    async def close(self) -> None:
        self._closed.set()
        self._pending = b""
        wake = self._wake
        if wake is not None and not wake.done():
            wake.set_result(None)

    def reopen(self) -> None:
        """The port opened again (by the next mission): the receiver never stopped."""
        if self._closed.is_set():
            self._closed = asyncio.Event()
            self._next = max(self._next, self._now())

    def _produce(self, t: float) -> bytes:
        kind = self._faults.active(t) if self._faults is not None else None
        if kind == "nack":
            return b""
        if kind == "stuck" and self._last_burst:
            return self._last_burst
        if kind == "garbage":
            return self._rng.randbytes(len(self._last_burst) or 300)
        drop = 0.0
        if kind == "intermittent":
            fault = fault_config(self._faults, t)
            if fault is None or fault.drop_probability is None:
                raise TypeError("GNSS: an 'intermittent' fault needs a FaultSchedule")
            drop = fault.drop_probability
        burst = self.burst(no_fix=kind == "no_fix", drop_probability=drop)
        self._last_burst = burst
        return burst

    def burst(self, no_fix: bool = False, drop_probability: float = 0.0) -> bytes:
        """One epoch's bytes from `state()` now (random draws from the seeded rng);
        `no_fix`: the receiver hears no satellite (a broken antenna cable);
        `drop_probability`: each sentence or frame is lost with it (a flaky line)."""
        utc, lat, lon, antenna_out, speed_m_s, course_deg = self._state()
        antenna_out = antenna_out and not no_fix
        self.bursts += 1
        rng = self._rng
        fix = antenna_out and math.isfinite(lat) and math.isfinite(lon)
        hms = f"{utc.hour:02d}{utc.minute:02d}{utc.second:02d}.{utc.microsecond // 10_000:02d}"
        date = f"{utc.day:02d}{utc.month:02d}{utc.year % 100:02d}"
        sats = max(4, self._satellites + rng.randint(-2, 2)) if fix else 0
        hdop = round(rng.uniform(0.7, 1.3), 2) if fix else 99.99
        if fix:
            lat_t, south = _dm(lat, 2)
            lon_t, west = _dm(lon, 3)
            pos = f"{lat_t},{'S' if south else 'N'},{lon_t},{'W' if west else 'E'}"
            knots = speed_m_s / KNOT_M_S
            course = f"{course_deg % 360.0:.2f}" if speed_m_s > 0.05 else ""
            bodies = [
                f"GNRMC,{hms},A,{pos},{knots:.3f},{course},{date},,,A",
                f"GNVTG,{course},T,,M,{knots:.3f},N,{speed_m_s * 3.6:.3f},K,A",
                f"GNGGA,{hms},{pos},1,{sats:02d},{hdop:.2f},{rng.uniform(-1, 1):.1f},M,47.3,M,,",
                "GNGSA,A,3,"
                + ",".join(f"{n:02d}" for n in range(2, 2 + min(sats, 12)))
                + "," * (12 - min(sats, 12))
                + f",{hdop * 1.6:.2f},{hdop:.2f},{hdop * 1.3:.2f}",
            ]
        else:
            bodies = [
                f"GNRMC,{hms},V,,,,,,,{date},,,N",
                "GNVTG,,,,,,,,,N",
                f"GNGGA,{hms},,,,,0,00,99.99,,,,,,",
                "GNGSA,A,1,,,,,,,,,,,,,99.99,99.99,99.99",
            ]
        lines = [sentence(b) for b in bodies]
        if rng.random() < self._corrupt_p:
            i = rng.randrange(len(lines))
            lines[i] = self._corrupt(lines[i])
            self.corrupted += 1
        if rng.random() < self._ubx_p:
            pvt = self._nav_pvt(utc, lat, lon, fix, sats, speed_m_s)
            lines.insert(rng.randrange(len(lines) + 1), pvt)
            self.ubx_frames += 1
        if drop_probability:
            kept = [line for line in lines if rng.random() >= drop_probability]
            self.dropped += len(lines) - len(kept)
            lines = kept
        return b"".join(lines)

    def _corrupt(self, line: bytes) -> bytes:
        """`line` with one character between `$` and `*` changed: its checksum is wrong."""
        j = self._rng.randrange(1, line.index(b"*"))
        old = chr(line[j])
        new = self._rng.choice([c for c in _CORRUPT_WITH if c != old])
        return line[:j] + new.encode("ascii") + line[j + 1 :]

    def _nav_pvt(
        self, utc: datetime, lat: float, lon: float, fix: bool, sats: int, speed_m_s: float
    ) -> bytes:
        ms_of_week = (utc.weekday() + 1) % 7 * 86400 + utc.hour * 3600 + utc.minute * 60
        ms_of_week = (ms_of_week + utc.second) * 1000 + utc.microsecond // 1000
        payload = _NAV_PVT.pack(
            ms_of_week,
            utc.year,
            utc.month,
            utc.day,
            utc.hour,
            utc.minute,
            utc.second,
            0x07,  # valid date, time, fully resolved
            50,
            utc.microsecond * 1000,
            3 if fix else 0,
            0x01 if fix else 0x00,
            0,
            sats,
            round(lon * 1e7) if fix else 0,
            round(lat * 1e7) if fix else 0,
            0,
            0,
            2500 if fix else 0xFFFFFFFF,
            4000 if fix else 0xFFFFFFFF,
            0,
            0,
            0,
            round(speed_m_s * 1000) if fix else 0,
            0,
            500,
            1800000,
            150 if fix else 9999,
            0,
            0,
            0,
        )
        return ubx_frame(*UBX_NAV_PVT, payload)
