"""Time: the event loop's clock, virtual in simulation, and one injectable UTC clock.

`VirtualTimeLoop` is a stock selector event loop whose `time()` is virtual: the clock
moves only when every task waits, and then jumps to the next timer, so the time code
takes to run costs no simulated time and `asyncio.sleep` and `asyncio.timeout` keep
their meaning at any speed. With ``speed=None`` ("max") it jumps at once: a 17 h
mission runs in seconds. With a finite speed each jump is paced to take 1/speed of its
length in real time; a machine that cannot keep up simply runs slower than asked,
never with device timeouts that expire because the clock ran ahead of the code. Real
file descriptors (signals, `call_soon_threadsafe`) still work: they are polled at every
step, and one that wakes a paced wait advances the clock only by the real time waited.
"""

from __future__ import annotations

import asyncio
import selectors
import time
from datetime import UTC, datetime, timedelta
from typing import Any, Protocol


class _VirtualSelector(selectors.BaseSelector):
    """Wraps a real selector; turns waits into clock jumps (max) or scaled waits."""

    def __init__(self, loop: VirtualTimeLoop) -> None:
        self._real = selectors.DefaultSelector()
        self._loop = loop
        # The real selector's own poll (epoll, poll): asked first whether anything is
        # ready at all, the cheap answer at almost every jump of the clock.
        self._poll: Any = getattr(getattr(self._real, "_selector", None), "poll", None)

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.modify(fileobj, events, data)

    def get_key(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.get_key(fileobj)

    def get_map(self) -> Any:
        return self._real.get_map()

    def close(self) -> None:
        self._real.close()

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        loop = self._loop
        if timeout is None:
            # Nothing scheduled: only another thread or a signal can wake us.
            return self._real.select(None)
        if timeout <= 0:
            # Callbacks are ready: they run first. Real events are polled below,
            # before the clock moves, so none waits longer than a busy stretch.
            return []
        if loop.speed is None:
            if self._poll is not None and not self._poll(0):
                loop._advance(timeout)
                return []
            events = self._real.select(0)
            if not events:
                loop._advance(timeout)
            return events
        return self._paced(loop, timeout, loop.speed)

    def _paced(
        self, loop: VirtualTimeLoop, timeout: float, speed: float
    ) -> list[tuple[selectors.SelectorKey, int]]:
        target = loop._virtual + timeout
        now = time.monotonic()
        due = loop._real_anchor + (target - loop._virtual_anchor) / speed
        if due < now - _MAX_LAG_S:
            # Behind (a slow machine): accept the lag instead of racing to catch up.
            loop._real_anchor = now - (target - loop._virtual_anchor) / speed
            due = now
        events = self._real.select(max(0.0, due - now))
        if events:
            waited = time.monotonic() - now
            loop._advance(min(timeout, waited * speed))
        else:
            loop._advance(timeout)
        return events


_MAX_LAG_S = 0.1
"""Real seconds a paced loop may fall behind before it re-anchors (no catch-up burst)."""


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An asyncio loop on virtual time: `speed=None` runs as fast as possible, a finite
    speed paces the clock's jumps to that factor of real time."""

    def __init__(self, speed: float | None = None, start: float = 0.0) -> None:
        if speed is not None and not speed > 0:
            self._closed = True  # let the half-built loop be collected quietly
            raise ValueError("speed must be positive")
        self.speed = speed
        self._virtual = start
        self._virtual_anchor = start
        self._real_anchor = time.monotonic()
        super().__init__(_VirtualSelector(self))

    def time(self) -> float:
        return self._virtual

    def _advance(self, dt: float) -> None:
        self._virtual += dt


class UtcClock(Protocol):
    """Maps the loop clock to UTC: the only way seabotd reads wall-clock time.

    `synchronised` says whether the UTC can be trusted to schedule a mission.
    """

    @property
    def synchronised(self) -> bool: ...

    def now(self) -> datetime: ...

    def utc_ns(self, loop_time_s: float) -> int: ...


class SystemUtcClock:
    """UTC from the system clock, trusted as it is (a laptop, a Pi kept on time by chrony)."""

    synchronised = True

    def __init__(self, loop_time: Any) -> None:
        self._loop_time = loop_time

    def now(self) -> datetime:
        return datetime.now(UTC)

    def utc_ns(self, loop_time_s: float) -> int:
        return time.time_ns() - int((self._loop_time() - loop_time_s) * 1e9)


class SimulatedUtcClock:
    """UTC derived from the (virtual) loop clock: `epoch` is UTC at loop time `loop_epoch_s`."""

    synchronised = True

    def __init__(self, loop_time: Any, epoch: datetime, loop_epoch_s: float = 0.0) -> None:
        if epoch.tzinfo is None:
            raise ValueError("epoch must be timezone-aware")
        self._loop_time = loop_time
        self._epoch = epoch.astimezone(UTC)
        self._epoch_ns = (
            int(self._epoch.timestamp()) * 1_000_000_000 + self._epoch.microsecond * 1000
        )
        self._loop_epoch = loop_epoch_s

    def now(self) -> datetime:
        return self._epoch + timedelta(seconds=self._loop_time() - self._loop_epoch)

    def utc_ns(self, loop_time_s: float) -> int:
        return self._epoch_ns + round((loop_time_s - self._loop_epoch) * 1e9)


class GnssUtcClock:
    """UTC learnt from GNSS: the Pi has no real-time clock and at sea no network time.

    Each fix with a date and time (`learn`) sets the offset from the loop clock; until
    the first one the clock is not `synchronised` and falls back on the system clock,
    which a mission with a fixed start must not trust. The receiver's output latency
    (a fraction of a second) is the error.
    """

    def __init__(self, loop_time: Any) -> None:
        self._loop_time = loop_time
        self._fallback = SystemUtcClock(loop_time)
        self._offset_ns: int | None = None

    @property
    def synchronised(self) -> bool:
        return self._offset_ns is not None

    def learn(self, loop_time_s: float, utc: datetime) -> None:
        """A fix said it was `utc` at loop time `loop_time_s`."""
        if utc.tzinfo is None:
            raise ValueError("utc must be timezone-aware")
        utc_ns = int(utc.timestamp()) * 1_000_000_000 + utc.microsecond * 1000
        self._offset_ns = utc_ns - round(loop_time_s * 1e9)

    def utc_ns(self, loop_time_s: float) -> int:
        if self._offset_ns is None:
            return self._fallback.utc_ns(loop_time_s)
        return self._offset_ns + round(loop_time_s * 1e9)

    def now(self) -> datetime:
        if self._offset_ns is None:
            return self._fallback.now()
        ns = self.utc_ns(self._loop_time())
        return datetime.fromtimestamp(ns // 1_000_000_000, UTC) + timedelta(
            microseconds=(ns % 1_000_000_000) // 1000
        )


def parse_utc(text: str) -> datetime:
    """Parse an RFC 3339 UTC time such as 2019-10-10T15:06:00Z."""
    if not isinstance(text, str):
        raise ValueError(f"{text!r} is not a time")
    value = datetime.fromisoformat(text.replace("Z", "+00:00").replace("z", "+00:00"))
    if value.tzinfo is None:
        raise ValueError(f"{text!r} has no time zone (write it in UTC, ending in Z)")
    return value.astimezone(UTC)
