"""Time: the event loop's clock, virtual in simulation, and one injectable UTC clock.

`VirtualTimeLoop` is a stock selector event loop whose `time()` is virtual: the clock
moves only when every task waits, and then jumps to the next timer, so the time code
takes to run costs no simulated time and `asyncio.sleep` and `asyncio.timeout` keep
their meaning at any speed. With ``speed=None`` ("max") it jumps at once: a 17 h
mission runs in seconds. With a finite speed each jump is paced to take 1/speed of its
length in real time; a machine that cannot keep up simply runs slower than asked,
never with device timeouts that expire because the clock ran ahead of the code. Real
file descriptors still work: a file of the program's own (socket, pipe, pty) is polled
at every step, the loop's wake-up pipe alone (signals) every few milliseconds of real
time, and an event that wakes a paced wait advances the clock only by the real time
waited.
"""

from __future__ import annotations

import asyncio
import contextvars
import selectors
import time
from asyncio import events
from asyncio.base_events import _format_handle  # type: ignore[attr-defined]
from asyncio.log import logger as _asyncio_logger
from datetime import UTC, datetime, timedelta
from heapq import heapify, heappop, heappush
from typing import Any, Protocol


class _VirtualSelector(selectors.BaseSelector):
    """Wraps a real selector; turns waits into clock jumps (max) or scaled waits."""

    def __init__(self, loop: VirtualTimeLoop) -> None:
        self._real = selectors.DefaultSelector()
        self._loop = loop
        # The real selector's own poll (epoll, poll): asked first whether anything is
        # ready at all, the cheap answer at almost every jump of the clock.
        self._poll: Any = getattr(getattr(self._real, "_selector", None), "poll", None)
        self._files = 0
        self._next_poll = 0.0

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        key = self._real.register(fileobj, events, data)
        self._files += 1
        return key

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        key = self._real.unregister(fileobj)
        self._files -= 1
        return key

    def quiet(self) -> bool:
        """True when the clock may jump without waiting for a real event.

        With a file of its own registered (a socket, a pipe, a pty) the kernel is
        asked at every jump. With only the loop's wake-up pipe (signals, and
        `call_soon_threadsafe`, whose callback is queued directly anyway) it is asked
        at most every `QUIET_POLL_S` of real time: a jump costs no system call, and a
        signal waits no longer than that.
        """
        if self._poll is None:
            return False
        if self._files <= 1:
            now = time.monotonic()
            if now < self._next_poll:
                return True
            self._next_poll = now + QUIET_POLL_S
        return not self._poll(0)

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
            if loop._working:
                # A thread works for a task: wait for it in real time, the clock still.
                return self._real.select(min(timeout, _WORK_POLL_S))
            if self.quiet():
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

QUIET_POLL_S = 0.002
"""Real seconds between two polls of the wake-up pipe alone on a loop at full speed."""

_WORK_POLL_S = 0.05
"""Longest real wait for an executor job's end before the loop looks again."""

_MIN_SCHEDULED_TIMER_HANDLES = 100
_MIN_CANCELLED_TIMER_HANDLES_FRACTION = 0.5
_MAXIMUM_SELECT_TIMEOUT = 24 * 3600
"""The stock loop's constants (asyncio.base_events)."""
_NAN = float("nan")


def _tie() -> float:
    """A NaN object of its own: in a heap entry it makes equal deadlines compare as
    TimerHandles do (neither less nor equal), in C."""
    return _NAN * 1.0


def _fill(handle: Any, callback: Any, args: Any, loop: Any, context: Any) -> None:
    """What the stock `Handle.__init__` sets, without its debug checks."""
    handle._context = contextvars.copy_context() if context is None else context
    handle._loop = loop
    handle._callback = callback
    handle._args = args
    handle._cancelled = False
    handle._repr = None
    handle._source_traceback = None


class _Handle(asyncio.Handle):
    """`asyncio.Handle` built without the stock constructor's debug checks (a loop in
    debug mode uses the stock one)."""

    __slots__ = ()

    def __init__(
        self, callback: Any, args: Any, loop: Any, context: contextvars.Context | None
    ) -> None:
        _fill(self, callback, args, loop, context)


class _Timer(asyncio.TimerHandle):
    """`asyncio.TimerHandle` built as `_Handle` is."""

    __slots__ = ()

    def __init__(
        self,
        when: float,
        callback: Any,
        args: Any,
        loop: Any,
        context: contextvars.Context | None,
    ) -> None:
        _fill(self, callback, args, loop, context)
        self._when = when
        self._scheduled = False


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An asyncio loop on virtual time: `speed=None` runs as fast as possible, a finite
    speed paces the clock's jumps to that factor of real time."""

    def __init__(self, speed: float | None = None, start: float = 0.0) -> None:
        if speed is not None and not speed > 0:
            self._closed = True  # let the half-built loop be collected quietly
            raise ValueError("speed must be positive")
        self.speed = speed
        self._virtual = start
        self._working = 0
        """Executor jobs in flight (`run_in_executor`): the clock waits for them."""
        self._virtual_anchor = start
        self._real_anchor = time.monotonic()
        super().__init__(_VirtualSelector(self))

    def time(self) -> float:
        return self._virtual

    def _advance(self, dt: float) -> None:
        self._virtual += dt

    def run_in_executor(  # type: ignore[override]
        self, executor: Any, func: Any, *args: Any
    ) -> asyncio.Future[Any]:
        """As the stock loop's, and the clock stands still until the job is done.

        A thread's work for a task (`asyncio.to_thread`: a mission checked, a file
        scanned) is code running, which costs no simulated time: at full speed the
        clock would otherwise jump on through every timer while the thread works, and
        a mission accepted over Iridium would arrive thousands of simulated seconds
        late, after the surfacing it was meant for.
        """
        future = super().run_in_executor(executor, func, *args)
        self._working += 1
        future.add_done_callback(self._work_done)
        return future

    def _work_done(self, _future: asyncio.Future[Any]) -> None:
        self._working -= 1

    async def shutdown_default_executor(self, *args: Any) -> None:
        """As the stock loop's, the clock still while its threads are joined: from
        Python 3.12 the stock loop joins them under a 300 s timeout, which a clock that
        jumps let pass at once (a RuntimeWarning at the end of every simulation, and
        the threads left unjoined)."""
        self._working += 1
        try:
            await super().shutdown_default_executor(*args)
        finally:
            self._working -= 1

    # -- the timer heap and one iteration, made cheap for a clock that jumps -----------
    #
    # The stock loop keeps TimerHandles in its heap and compares them with a Python
    # `__lt__`; a simulation schedules tens of timers per simulated second, so those
    # comparisons, and the stock handles' constructors, are a good part of its cost.
    # Here the heap holds ``(when, key, handle)`` tuples compared in C. `key` is a NaN
    # of its own (`_tie`): two entries with the same `when` compare neither less nor
    # equal, exactly as two TimerHandles do, so the heap takes the same shape and pops
    # timers of equal deadlines in the same order as the stock loop.

    def call_at(  # type: ignore[override]
        self, when: float, callback: Any, *args: Any, context: contextvars.Context | None = None
    ) -> asyncio.TimerHandle:
        st: Any = self  # the stock loop's private state, untyped
        if when is None:
            raise TypeError("when cannot be None")
        if st._closed:
            raise RuntimeError("Event loop is closed")
        timer: Any
        if st._debug:
            st._check_thread()
            st._check_callback(callback, "call_at")
            timer = events.TimerHandle(when, callback, args, self, context)
            if timer._source_traceback:
                del timer._source_traceback[-1]
        else:
            timer = _Timer(when, callback, args, self, context)
        heappush(st._scheduled, (when, _tie(), timer))
        timer._scheduled = True
        return timer  # type: ignore[no-any-return]

    def call_later(  # type: ignore[override]
        self, delay: float, callback: Any, *args: Any, context: contextvars.Context | None = None
    ) -> asyncio.TimerHandle:
        if delay is None:
            raise TypeError("delay must not be None")
        if self._debug:  # type: ignore[attr-defined]
            return super().call_later(delay, callback, *args, context=context)
        return self.call_at(self._virtual + delay, callback, *args, context=context)

    def call_soon(  # type: ignore[override]
        self, callback: Any, *args: Any, context: contextvars.Context | None = None
    ) -> asyncio.Handle:
        st: Any = self
        if st._closed:
            raise RuntimeError("Event loop is closed")
        if st._debug:
            return super().call_soon(callback, *args, context=context)
        handle = _Handle(callback, args, self, context)
        st._ready.append(handle)
        return handle

    def _run_once(self) -> None:
        """The stock iteration (cancelled timers dropped, one poll, due timers made
        ready, the ready callbacks run) on the tuple heap."""
        st: Any = self
        scheduled = st._scheduled
        count = len(scheduled)
        if (
            count > _MIN_SCHEDULED_TIMER_HANDLES
            and st._timer_cancelled_count / count > _MIN_CANCELLED_TIMER_HANDLES_FRACTION
        ):
            kept = []
            for entry in scheduled:
                if entry[2]._cancelled:
                    entry[2]._scheduled = False
                else:
                    kept.append(entry)
            heapify(kept)
            st._scheduled = scheduled = kept
            st._timer_cancelled_count = 0
        else:
            while scheduled and scheduled[0][2]._cancelled:
                st._timer_cancelled_count -= 1
                heappop(scheduled)[2]._scheduled = False

        ready = st._ready
        timeout: float | None = None
        if ready or st._stopping:
            timeout = 0
        elif scheduled:
            timeout = min(max(0.0, scheduled[0][0] - self._virtual), _MAXIMUM_SELECT_TIMEOUT)
        event_list = st._selector.select(timeout)  # the clock's jump, or real events
        if event_list:
            st._process_events(event_list)
        event_list = None

        end_time = self._virtual + st._clock_resolution
        while scheduled and scheduled[0][0] < end_time:
            handle = heappop(scheduled)[2]
            handle._scheduled = False
            ready.append(handle)

        if st._debug:
            self._run_ready_debug(len(ready))
            return
        popleft = ready.popleft
        for _ in range(len(ready)):
            handle = popleft()
            if not handle._cancelled:
                handle._run()
        handle = None  # breaks cycles when an exception occurs

    def _run_ready_debug(self, ntodo: int) -> None:
        """The stock loop's debug mode: each callback timed, the slow ones logged."""
        st: Any = self
        ready = st._ready
        for _ in range(ntodo):
            handle = ready.popleft()
            if handle._cancelled:
                continue
            try:
                st._current_handle = handle
                t0 = self.time()
                handle._run()
                dt = self.time() - t0
                if dt >= self.slow_callback_duration:
                    _asyncio_logger.warning(
                        "Executing %s took %.3f seconds", _format_handle(handle), dt
                    )
            finally:
                st._current_handle = None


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
    try:
        return value.astimezone(UTC)
    except OverflowError:  # 9999-12-31T23:59:59-01:00 is in the year 10000
        raise ValueError(f"{text!r} is out of range in UTC") from None
