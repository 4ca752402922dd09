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
        # It waits: from here on under the deadline, as in ``async with
        # asyncio.timeout_at(deadline)``, the protocol spelt out in this one frame.
        timeout = asyncio.timeout_at(self._deadline)
        yield from timeout.__aenter__().__await__()
        try:
            while True:
                try:
                    sent = yield waiting
                except GeneratorExit:  # abandoned: no timer left behind
                    timeout.reschedule(None)
                    coro.close()
                    raise
                except BaseException as exc:  # thrown in by the task: a cancellation
                    try:
                        waiting = coro.throw(exc)
                    except StopIteration as done:
                        value = done.value
                        break
                    continue
                if sent is None:
                    # Resumed as a task resumes: from here on the interpreter delegates
                    # (`yield from` sends None first, as the task just did).
                    value = yield from coro.__await__()
                    break
                try:
                    waiting = coro.send(sent)
                except StopIteration as done:
                    value = done.value
                    break
        except GeneratorExit:
            raise
        except BaseException as exc:
            # The timeout's own cancellation becomes TimeoutError here; never suppressed.
            yield from timeout.__aexit__(type(exc), exc, exc.__traceback__).__await__()
            raise
        yield from timeout.__aexit__(None, None, None).__await__()
        return value


def within(coro: Coroutine[Any, Any, T], timeout_s: float) -> _Within[T]:
    """`coro` under ``asyncio.timeout(timeout_s)`` from now, to await at once; its timer
    armed on the first wait (see the module docstring). Awaiting it raises TimeoutError
    when the deadline passes while `coro` waits."""
    return _Within(coro, asyncio.get_running_loop().time() + timeout_s)
