"""A device call bounded by a timeout whose timer is armed only if the call waits.

`within(coro, timeout_s)` is ``async with asyncio.timeout(timeout_s): return await
coro`` with the same deadline (taken when it is called) and the same TimeoutError, but
the timer is scheduled only once `coro` first suspends: an I2C transfer to an emulator,
or to a kernel driver that answers on the loop's thread, completes without ever waiting,
and costs no timer. Every wait of `coro` stays bounded exactly as before: a timeout can
only ever expire while its coroutine waits.
"""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine, Generator
from typing import Any, Generic, TypeVar

T = TypeVar("T")


class _Within(Generic[T]):
    __slots__ = ("_coro", "_deadline")

    def __init__(self, coro: Coroutine[Any, Any, T], deadline: float) -> None:
        self._coro = coro
        self._deadline = deadline

    def __await__(self) -> Generator[Any, Any, T]:
        coro = self._coro
        try:
            waiting = coro.send(None)
        except StopIteration as done:
            value: T = done.value  # answered without waiting: no timer
            return value
        # It waits: from here on under the deadline, as under asyncio.timeout.
        value = yield from _bounded(coro, waiting, self._deadline).__await__()
        return value


async def _bounded(coro: Coroutine[Any, Any, Any], waiting: Any, deadline: float) -> Any:
    async with asyncio.timeout_at(deadline):
        return await _Resumed(coro, waiting)


class _Resumed:
    """Awaits the rest of a coroutine that has already yielded `waiting` once."""

    __slots__ = ("_coro", "_waiting")

    def __init__(self, coro: Coroutine[Any, Any, Any], waiting: Any) -> None:
        self._coro = coro
        self._waiting = waiting

    def __await__(self) -> Generator[Any, Any, Any]:
        coro, waiting = self._coro, self._waiting
        self._waiting = None
        while True:
            try:
                sent = yield waiting
            except GeneratorExit:
                coro.close()
                raise
            except BaseException as exc:  # thrown in by the task: a cancellation
                try:
                    waiting = coro.throw(exc)
                except StopIteration as done:
                    return done.value
            else:
                try:
                    waiting = coro.send(sent)
                except StopIteration as done:
                    return done.value


def within(coro: Coroutine[Any, Any, T], timeout_s: float) -> _Within[T]:
    """`coro` under ``asyncio.timeout(timeout_s)`` from now, to await at once; its timer
    armed on the first wait (see the module docstring). Awaiting it raises TimeoutError
    when the deadline passes while `coro` waits."""
    return _Within(coro, asyncio.get_running_loop().time() + timeout_s)
