"""`within`: asyncio.timeout's deadline and errors, with the timer armed only on a wait."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine
from typing import Any

import pytest

from seabotd.clock import VirtualTimeLoop
from seabotd.drivers.deadline import within

LOOPS: dict[str, Callable[[], asyncio.AbstractEventLoop]] = {
    "virtual": VirtualTimeLoop,
    "stock": asyncio.new_event_loop,
}


@pytest.fixture(params=sorted(LOOPS))
def run(request: pytest.FixtureRequest) -> Callable[[Coroutine[Any, Any, Any]], Any]:
    def run(coro: Coroutine[Any, Any, Any]) -> Any:
        with asyncio.Runner(loop_factory=LOOPS[request.param]) as runner:
            return runner.run(coro)

    return run


def _timers_armed(loop: asyncio.AbstractEventLoop) -> list[int]:
    """Counts every call_at (call_later goes through it on both loops)."""
    armed = [0]
    original = loop.call_at

    def call_at(when: float, callback: Any, *args: Any, **kwargs: Any) -> asyncio.TimerHandle:
        armed[0] += 1
        return original(when, callback, *args, **kwargs)

    loop.call_at = call_at  # type: ignore[method-assign]
    return armed


async def _answer(value: int) -> int:
    return value


async def _fail() -> int:
    raise OSError("NACK")


async def _hangs(cleaned: list[bool]) -> int:
    """Sleeps far past any deadline; notes that it was cancelled (or closed)."""
    try:
        await asyncio.sleep(10.0)
    finally:
        cleaned.append(True)
    return 1


def test_a_call_that_never_waits_returns_its_value_and_arms_no_timer(run: Any) -> None:
    async def main() -> tuple[int, int]:
        armed = _timers_armed(asyncio.get_running_loop())
        value = await within(_answer(7), 0.5)
        return value, armed[0]

    assert run(main()) == (7, 0)


def test_its_errors_come_through_unchanged_before_and_after_a_wait(run: Any) -> None:
    async def late_fail() -> int:
        await asyncio.sleep(0.01)
        raise OSError("late NACK")

    async def main() -> list[str]:
        seen = []
        for coro in (_fail(), late_fail()):
            try:
                await within(coro, 0.5)
            except OSError as exc:
                seen.append(str(exc))
        return seen

    assert run(main()) == ["NACK", "late NACK"]


def test_a_call_that_waits_is_bounded_from_the_moment_within_was_called(run: Any) -> None:
    cleaned: list[bool] = []

    async def main() -> tuple[float, float]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        with pytest.raises(TimeoutError):
            await within(_hangs(cleaned), 0.2)
        return t0, loop.time()

    t0, t1 = run(main())
    assert cleaned == [True]
    assert t1 - t0 == pytest.approx(0.2, abs=0.05)


def test_a_wait_that_ends_in_time_returns_and_leaves_no_timer_to_fire(run: Any) -> None:
    async def slow(value: int) -> int:
        await asyncio.sleep(0.05)
        await asyncio.sleep(0)  # a bare yield too
        return value

    async def main() -> int:
        value = await within(slow(3), 0.5)
        await asyncio.sleep(1.0)  # past the deadline: a stray expiry would cancel this
        return value

    assert run(main()) == 3


def test_the_deadline_counts_time_spent_before_the_first_wait() -> None:
    # On the virtual clock nothing but a wait moves time; on a stock loop a busy
    # stretch would. Simulated: the clock is moved by hand before the first wait.
    async def main() -> None:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualTimeLoop)

        async def busy_then_wait() -> int:
            loop._advance(0.3)  # 0.3 s spent before the first wait
            await asyncio.sleep(0.1)
            return 1

        t0 = loop.time()
        with pytest.raises(TimeoutError):
            await within(busy_then_wait(), 0.2)
        assert loop.time() - t0 == pytest.approx(0.3)  # expired at its first wait

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        runner.run(main())


def test_a_cancellation_from_outside_is_a_cancellation_not_a_timeout(run: Any) -> None:
    cleaned: list[bool] = []

    async def main() -> str:
        task = asyncio.ensure_future(within(_hangs(cleaned), 5.0))
        await asyncio.sleep(0.1)
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            return "cancelled"
        except TimeoutError:
            return "timeout"
        return "done"

    assert run(main()) == "cancelled"
    assert cleaned == [True]


def test_a_call_that_catches_the_cancellation_keeps_its_answer(run: Any) -> None:
    async def stubborn() -> str:
        try:
            await asyncio.sleep(10.0)
        except asyncio.CancelledError:
            return "caught"
        return "slept"

    async def main() -> str:
        return await within(stubborn(), 0.1)

    # As under asyncio.timeout: the inner call swallowed the cancellation and answered.
    assert run(main()) == "caught"


def test_an_abandoned_call_is_closed() -> None:
    closed: list[bool] = []

    async def main() -> None:
        awaitable = within(_hangs(closed), 5.0).__await__()
        next(awaitable)  # suspended in its first wait
        awaitable.close()

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        runner.run(main())
    assert closed == [True]
