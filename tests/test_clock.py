"""Virtual time: a loop whose clock jumps (or runs scaled), and the UTC clocks."""

from __future__ import annotations

import asyncio
import contextlib
import gc
import os
import signal
import socket
import sys
import threading
import time
import warnings
from collections.abc import Callable, Coroutine
from datetime import UTC, datetime, timedelta, timezone
from typing import Any

import pytest

from seabotd.clock import SimulatedUtcClock, SystemUtcClock, VirtualTimeLoop, parse_utc

EPOCH = datetime(2019, 10, 10, 15, 6, 0, tzinfo=UTC)
EPOCH_NS = 1_570_719_960 * 1_000_000_000


def run_virtual(
    main: Callable[[], Coroutine[Any, Any, Any]],
    factory: Callable[[], asyncio.AbstractEventLoop] = VirtualTimeLoop,
) -> Any:
    with asyncio.Runner(loop_factory=factory) as runner:
        return runner.run(main())


# -- the loop at maximum speed ---------------------------------------------------------


def test_default_loop_runs_at_maximum_speed() -> None:
    loop = VirtualTimeLoop()
    try:
        assert loop.speed is None
        assert loop.time() == 0.0
        time.sleep(0.01)
        assert loop.time() == 0.0  # the clock does not follow wall time
    finally:
        loop.close()


def test_start_sets_the_initial_clock() -> None:
    loop = VirtualTimeLoop(start=1000.0)
    try:
        assert loop.time() == 1000.0
    finally:
        loop.close()


@pytest.mark.parametrize("speed", [0.0, -1.0])
def test_speed_must_be_positive(speed: float) -> None:
    with pytest.raises(ValueError, match="speed"):
        VirtualTimeLoop(speed=speed)


def test_refused_speed_leaves_no_half_built_loop() -> None:
    """A refused loop must not raise from its finaliser ("Exception ignored in __del__")."""
    seen: list[BaseException | None] = []
    previous = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: seen.append(unraisable.exc_value)
    try:
        with contextlib.suppress(ValueError):
            VirtualTimeLoop(speed=0.0)
        gc.collect()
    finally:
        sys.unraisablehook = previous
    assert seen == []


def test_many_sleeps_advance_virtual_time_quickly() -> None:
    async def main() -> tuple[float, float]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualTimeLoop)
        t0 = loop.time()
        for _ in range(1000):
            await asyncio.sleep(0.2)
        return t0, loop.time()

    wall0 = time.perf_counter()
    t0, t1 = run_virtual(main)
    wall = time.perf_counter() - wall0
    assert t1 - t0 == pytest.approx(200.0, abs=1e-6)
    assert wall < 0.9


def test_a_long_sleep_is_a_single_jump() -> None:
    async def main() -> float:
        await asyncio.sleep(17 * 3600.0)
        return asyncio.get_running_loop().time()

    wall0 = time.perf_counter()
    assert run_virtual(main) == pytest.approx(61200.0, abs=1e-6)
    assert time.perf_counter() - wall0 < 0.5


def test_timeout_fires_at_the_right_virtual_time() -> None:
    async def main() -> tuple[float, float]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(5.0):
                await asyncio.sleep(100.0)
        return t0, loop.time()

    t0, t1 = run_virtual(main)
    assert t1 - t0 == pytest.approx(5.0, abs=1e-6)


def test_timeout_does_not_fire_early() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        async with asyncio.timeout(5.0):
            await asyncio.sleep(4.9)
        return loop.time()

    assert run_virtual(main) == pytest.approx(4.9, abs=1e-6)


def test_wait_for_times_out_in_virtual_time() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        never: asyncio.Future[None] = loop.create_future()
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(never, timeout=30.0)
        return loop.time()

    assert run_virtual(main) == pytest.approx(30.0, abs=1e-6)


def test_sleeping_tasks_interleave_in_timestamp_order() -> None:
    log: list[tuple[str, float]] = []

    async def ticker(name: str, period: float, count: int) -> None:
        loop = asyncio.get_running_loop()
        for _ in range(count):
            await asyncio.sleep(period)
            log.append((name, round(loop.time(), 6)))

    async def main() -> None:
        await asyncio.gather(ticker("a", 0.3, 5), ticker("b", 0.7, 2))

    run_virtual(main)
    assert log == [
        ("a", 0.3),
        ("a", 0.6),
        ("b", 0.7),
        ("a", 0.9),
        ("a", 1.2),
        ("b", 1.4),
        ("a", 1.5),
    ]


def test_call_later_runs_at_its_virtual_time() -> None:
    async def main() -> list[float]:
        loop = asyncio.get_running_loop()
        fired: list[float] = []
        done = loop.create_future()
        loop.call_later(3.0, lambda: fired.append(loop.time()))
        loop.call_later(7.5, lambda: (fired.append(loop.time()), done.set_result(None)))
        await done
        return fired

    fired = run_virtual(main)
    assert fired == [pytest.approx(3.0, abs=1e-6), pytest.approx(7.5, abs=1e-6)]


def test_call_soon_threadsafe_wakes_an_idle_loop() -> None:
    """Nothing scheduled: the loop must block on the real selector, not spin or hang."""
    result: dict[str, Any] = {}

    async def main() -> None:
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[int] = loop.create_future()
        t0 = loop.time()
        timer = threading.Timer(0.05, lambda: loop.call_soon_threadsafe(fut.set_result, 42))
        timer.start()
        try:
            result["value"] = await fut
        finally:
            timer.cancel()
        result["advance"] = loop.time() - t0

    def target() -> None:
        try:
            run_virtual(main)
        except BaseException as exc:  # reported by the main thread
            result["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout=5.0)
    assert not thread.is_alive(), "the virtual loop was not woken by call_soon_threadsafe"
    assert "error" not in result, result.get("error")
    assert result["value"] == 42
    assert result["advance"] == 0.0


def test_to_thread_result_arrives_on_an_idle_loop() -> None:
    async def main() -> int:
        return await asyncio.to_thread(lambda: (time.sleep(0.02), 7)[1])

    box: dict[str, Any] = {}
    thread = threading.Thread(target=lambda: box.setdefault("v", run_virtual(main)), daemon=True)
    thread.start()
    thread.join(timeout=5.0)
    assert not thread.is_alive()
    assert box["v"] == 7


class _Ticks:
    """A task counting 10 ms sleeps on the running loop: how often the clock jumped."""

    def __init__(self) -> None:
        self.count = 0
        self._task = asyncio.create_task(self._run())

    async def _run(self) -> None:
        while True:
            await asyncio.sleep(0.01)
            self.count += 1

    def stop(self) -> None:
        self._task.cancel()


def test_a_signal_is_handled_within_milliseconds_while_the_clock_jumps() -> None:
    """With only its wake-up pipe registered the loop polls it every few ms of real
    time, not at every jump: a signal must still be handled, at once in real terms."""

    async def main() -> tuple[float, int]:
        loop = asyncio.get_running_loop()
        handled = loop.create_future()
        loop.add_signal_handler(signal.SIGUSR1, lambda: handled.set_result(time.monotonic()))
        try:
            jumps = _Ticks()
            await asyncio.sleep(1.0)
            sent = time.monotonic()
            os.kill(os.getpid(), signal.SIGUSR1)
            # 100 s of clock is 10 000 jumps: far more real time than a poll period
            at = await asyncio.wait_for(handled, 100.0)
            jumps.stop()
            return at - sent, jumps.count
        finally:
            loop.remove_signal_handler(signal.SIGUSR1)

    delay, jumps = run_virtual(main)
    assert jumps >= 100  # the clock was jumping all along
    assert delay < 0.5  # QUIET_POLL_S is 2 ms; generous for a loaded machine


def test_a_file_of_its_own_is_polled_before_every_jump() -> None:
    """Data waiting on a registered socket is read before the clock moves at all."""

    async def main() -> float:
        loop = asyncio.get_running_loop()
        a, b = socket.socketpair()
        got = loop.create_future()
        try:
            loop.add_reader(a.fileno(), lambda: got.done() or got.set_result(loop.time()))
            b.send(b"x")
            sleeper = asyncio.ensure_future(asyncio.sleep(100.0))
            at = await got
            sleeper.cancel()
            return at
        finally:
            loop.remove_reader(a.fileno())
            a.close()
            b.close()

    assert run_virtual(main) == 0.0


def test_the_clock_stands_still_while_a_thread_works_for_a_task() -> None:
    """`asyncio.to_thread` work is code running: it costs no simulated time, however
    long the thread takes, and no timer fires meanwhile."""

    async def main() -> tuple[float, int, int]:
        loop = asyncio.get_running_loop()
        ticks = _Ticks()
        await asyncio.sleep(0.1)
        t0, before = loop.time(), ticks.count
        await asyncio.to_thread(time.sleep, 0.2)
        elapsed, during = loop.time() - t0, ticks.count - before
        await asyncio.sleep(0.1)  # and the clock runs on afterwards
        after = ticks.count
        ticks.stop()
        return elapsed, during, after

    elapsed, during, after = run_virtual(main)
    assert elapsed < 0.011 and during <= 1  # at most the tick due as the job began
    assert after >= 18


# -- the loop at a finite speed ----------------------------------------------------------


def test_finite_speed_scales_wall_time() -> None:
    async def main() -> tuple[float, float]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await asyncio.sleep(1.0)
        return t0, loop.time()

    wall0 = time.perf_counter()
    t0, t1 = run_virtual(main, lambda: VirtualTimeLoop(speed=50.0))
    wall = time.perf_counter() - wall0
    assert 0.005 < wall < 0.5  # nominally 1 s / 50 = 20 ms
    assert t1 - t0 >= 1.0 - 1e-6
    assert t1 - t0 < 1.0 + 0.5 * 50.0


def test_finite_speed_paces_many_waits_to_real_time() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        for _ in range(50):
            await asyncio.sleep(0.2)  # 10 s of simulated time in 5 Hz steps
        return loop.time()

    wall0 = time.perf_counter()
    end = run_virtual(main, lambda: VirtualTimeLoop(speed=100.0))
    wall = time.perf_counter() - wall0
    assert end == pytest.approx(10.0)
    assert 0.09 < wall < 1.0  # nominally 10 s / 100 = 0.1 s


def test_busy_code_costs_no_simulated_time_at_a_finite_speed() -> None:
    """At --speed F the code does not run F times faster: a device timeout must not
    expire because the clock ran ahead of a busy stretch of code."""

    async def main() -> tuple[float, bool]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        expired = False
        try:
            async with asyncio.timeout(0.5):
                time.sleep(0.05)  # 5 s of wall time at 100x, inside a 0.5 s timeout
                await asyncio.sleep(0)
        except TimeoutError:
            expired = True
        return loop.time() - t0, expired

    elapsed, expired = run_virtual(main, lambda: VirtualTimeLoop(speed=100.0))
    assert not expired
    assert elapsed < 0.01


# -- UTC ----------------------------------------------------------------------------------


class FakeLoopTime:
    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_simulated_clock_maps_loop_time_to_utc() -> None:
    loop_time = FakeLoopTime()
    clock = SimulatedUtcClock(loop_time, EPOCH)
    assert clock.now() == EPOCH
    assert clock.now().tzinfo is not None
    loop_time.t = 61200.0
    assert clock.now() == datetime(2019, 10, 11, 8, 6, 0, tzinfo=UTC)
    loop_time.t = 0.25
    assert clock.now() == EPOCH + timedelta(milliseconds=250)


def test_simulated_clock_honours_the_loop_epoch() -> None:
    loop_time = FakeLoopTime(100.0)
    clock = SimulatedUtcClock(loop_time, EPOCH, loop_epoch_s=100.0)
    assert clock.now() == EPOCH
    loop_time.t = 160.0
    assert clock.now() == EPOCH + timedelta(minutes=1)
    assert clock.utc_ns(100.0) == EPOCH_NS
    assert clock.utc_ns(40.0) == EPOCH_NS - 60 * 1_000_000_000


def test_simulated_utc_ns_is_exact() -> None:
    clock = SimulatedUtcClock(FakeLoopTime(), EPOCH)
    assert clock.utc_ns(0.0) == EPOCH_NS
    assert clock.utc_ns(1e-9) == EPOCH_NS + 1
    assert clock.utc_ns(0.2) == EPOCH_NS + 200_000_000
    assert clock.utc_ns(12.25) == EPOCH_NS + 12_250_000_000
    assert clock.utc_ns(61200.1) == EPOCH_NS + 61_200_100_000_000
    assert isinstance(clock.utc_ns(0.2), int)


def test_simulated_utc_ns_keeps_the_epoch_microseconds() -> None:
    epoch = EPOCH.replace(microsecond=123_456)
    clock = SimulatedUtcClock(FakeLoopTime(), epoch)
    assert clock.utc_ns(0.0) == EPOCH_NS + 123_456_000
    assert clock.utc_ns(0.5) == EPOCH_NS + 623_456_000


def test_simulated_clock_converts_an_offset_epoch_to_utc() -> None:
    paris = timezone(timedelta(hours=2))
    clock = SimulatedUtcClock(FakeLoopTime(), datetime(2019, 10, 10, 17, 6, tzinfo=paris))
    assert clock.now() == EPOCH
    assert clock.now().utcoffset() == timedelta(0)
    assert clock.utc_ns(0.0) == EPOCH_NS


def test_simulated_clock_refuses_a_naive_epoch() -> None:
    with pytest.raises(ValueError, match="timezone"):
        SimulatedUtcClock(FakeLoopTime(), datetime(2019, 10, 10, 15, 6))


def test_system_clock_is_close_to_the_system_time() -> None:
    loop_time = FakeLoopTime(500.0)
    clock = SystemUtcClock(loop_time)
    assert abs((clock.now() - datetime.now(UTC)).total_seconds()) < 1.0
    assert abs(clock.utc_ns(500.0) - time.time_ns()) < 1_000_000_000
    # A reading stamped 10 s of loop time ago maps to 10 s before now.
    assert abs(clock.utc_ns(490.0) - (time.time_ns() - 10_000_000_000)) < 1_000_000_000


def test_parse_utc_accepts_rfc3339_z() -> None:
    value = parse_utc("2019-10-10T15:06:00Z")
    assert value == EPOCH
    assert value.utcoffset() == timedelta(0)


def test_parse_utc_converts_offsets_to_utc() -> None:
    value = parse_utc("2019-10-10T17:06:00+02:00")
    assert value == EPOCH
    assert value.tzinfo == UTC


def test_parse_utc_refuses_a_naive_time() -> None:
    with pytest.raises(ValueError, match="time zone"):
        parse_utc("2019-10-10T15:06:00")


def test_parse_utc_refuses_garbage() -> None:
    with pytest.raises(ValueError):
        parse_utc("yesterday")


# -- UTC from GNSS ------------------------------------------------------------------------


def test_gnss_clock_is_not_synchronised_before_a_fix() -> None:
    from seabotd.clock import GnssUtcClock

    loop_time = FakeLoopTime(100.0)
    clock = GnssUtcClock(loop_time)
    assert not clock.synchronised
    # It falls back on the system clock, which a fixed-start mission must not trust.
    assert abs((clock.now() - datetime.now(UTC)).total_seconds()) < 5.0


def test_gnss_clock_follows_the_loop_from_the_last_fix() -> None:
    from seabotd.clock import GnssUtcClock

    loop_time = FakeLoopTime(100.0)
    clock = GnssUtcClock(loop_time)
    clock.learn(100.0, datetime(2026, 8, 5, 5, 52, 34, 500_000, tzinfo=UTC))
    assert clock.synchronised
    loop_time.t = 161.25
    assert clock.now() == datetime(2026, 8, 5, 5, 53, 35, 750_000, tzinfo=UTC)
    assert clock.utc_ns(100.0) == 1785909154_500_000_000
    with pytest.raises(ValueError, match="timezone"):
        clock.learn(1.0, datetime(2026, 1, 1))


JOIN_TIMEOUT = (300.0,) if sys.version_info >= (3, 12) else ()
"""What `asyncio.Runner` passes to `shutdown_default_executor` from Python 3.12."""


def test_the_clock_stands_still_while_the_executor_shuts_down() -> None:
    """The runner's last step joins the executor's threads. From Python 3.12 the stock
    loop does it under a 300 s timeout, which a clock that jumps let pass at once: a
    RuntimeWarning at the end of every simulation and the threads left unjoined. Here
    the clock waits, as for any thread's work, with a timer pending far off."""

    async def main() -> float:
        loop = asyncio.get_running_loop()
        far = loop.call_later(1000.0, lambda: None)
        await asyncio.to_thread(time.sleep, 0.01)
        t0 = loop.time()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            await loop.shutdown_default_executor(*JOIN_TIMEOUT)
        far.cancel()
        return loop.time() - t0

    assert run_virtual(main) == 0.0
