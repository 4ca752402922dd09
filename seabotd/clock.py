"""Time: the event loop's clock, virtual in simulation, and one injectable UTC clock.

`VirtualTimeLoop` is a stock selector event loop whose `time()` is virtual. With
``speed=None`` ("max") the selector never sleeps: when every task waits, the clock
jumps to the next timer, so `asyncio.sleep` and `asyncio.timeout` keep their meaning
while a 17 h mission runs in seconds. With a finite speed the clock runs at
``speed`` times real time. Real file descriptors (and `call_soon_threadsafe`) still
work: they are polled at every step.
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
        if loop.speed is None:
            if timeout is None:
                # Nothing scheduled: only another thread can wake us.
                return self._real.select(None)
            if timeout <= 0:
                # Callbacks are ready: they run first. Real events are polled below,
                # before the clock moves, so none waits longer than a busy stretch.
                return []
            events = self._real.select(0)
            if not events:
                loop._advance(timeout)
            return events
        return self._real.select(None if timeout is None else timeout / loop.speed)


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An asyncio loop on virtual time: `speed=None` runs as fast as possible."""

    def __init__(self, speed: float | None = None, start: float = 0.0) -> None:
        if speed is not None and not speed > 0:
            self._closed = True  # let the half-built loop be collected quietly
            raise ValueError("speed must be positive")
        self.speed = speed
        self._virtual = start
        self._real0 = time.monotonic()
        super().__init__(_VirtualSelector(self))

    def time(self) -> float:
        if self.speed is None:
            return self._virtual
        return self._virtual + (time.monotonic() - self._real0) * self.speed

    def _advance(self, dt: float) -> None:
        self._virtual += dt


class UtcClock(Protocol):
    """Maps the loop clock to UTC: the only way seabotd reads wall-clock time."""

    def now(self) -> datetime: ...

    def utc_ns(self, loop_time_s: float) -> int: ...


class SystemUtcClock:
    """UTC from the system clock (set from GNSS on the float)."""

    def __init__(self, loop_time: Any) -> None:
        self._loop_time = loop_time

    def now(self) -> datetime:
        return datetime.now(UTC)

    def utc_ns(self, loop_time_s: float) -> int:
        return time.time_ns() - int((self._loop_time() - loop_time_s) * 1e9)


class SimulatedUtcClock:
    """UTC derived from the (virtual) loop clock: `epoch` is UTC at loop time `loop_epoch_s`."""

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


def parse_utc(text: str) -> datetime:
    """Parse an RFC 3339 UTC time such as 2019-10-10T15:06:00Z."""
    if not isinstance(text, str):
        raise ValueError(f"{text!r} is not a time")
    value = datetime.fromisoformat(text.replace("Z", "+00:00").replace("z", "+00:00"))
    if value.tzinfo is None:
        raise ValueError(f"{text!r} has no time zone (write it in UTC, ending in Z)")
    return value.astimezone(UTC)
