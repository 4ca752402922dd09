"""The typed in-process bus.

`publish` never blocks: each subscriber owns a bounded queue that drops its oldest
message when full and counts the drop. `latest(T)` gives the newest message of a type.
"""

from __future__ import annotations

import asyncio
from collections import deque
from typing import Any, Generic, TypeVar

from seabotd.immutable import immutable

T = TypeVar("T")


@immutable
class BusStatistics:
    published: int
    dropped: int
    subscribers: int


def _expire(waiter: asyncio.Future[None]) -> None:
    if not waiter.done():
        waiter.set_result(None)


class Subscription(Generic[T]):
    """A subscriber's bounded queue. Use `get()` to wait, `drain()` to take everything."""

    __slots__ = ("_queue", "_waiter", "dropped", "maxsize", "types")

    def __init__(self, types: tuple[type, ...], maxsize: int) -> None:
        self.types = types
        self.maxsize = maxsize
        self.dropped = 0
        self._queue: deque[T] = deque()
        self._waiter: asyncio.Future[None] | None = None

    def _push(self, msg: T) -> None:
        queue = self._queue
        if len(queue) >= self.maxsize:
            queue.popleft()
            self.dropped += 1
        queue.append(msg)
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    def __len__(self) -> int:
        return len(self._queue)

    def get_nowait(self) -> T | None:
        return self._queue.popleft() if self._queue else None

    def drain(self) -> list[T]:
        items = list(self._queue)
        self._queue.clear()
        return items

    async def wait_message(self, timeout_s: float | None = None) -> bool:
        """Wait until a message is queued, without taking it; False after `timeout_s`.

        The timeout is one timer on the waiter (cheaper than `asyncio.timeout`, which
        this 5 Hz path would otherwise pay twice per cycle).
        """
        if self._queue:
            return True
        loop = asyncio.get_running_loop()
        waiter: asyncio.Future[None] = loop.create_future()
        self._waiter = waiter
        timer = None if timeout_s is None else loop.call_later(timeout_s, _expire, waiter)
        try:
            await waiter
        finally:
            self._waiter = None
            if timer is not None:
                timer.cancel()
        return bool(self._queue)

    async def get(self) -> T:
        while not await self.wait_message():
            pass
        return self._queue.popleft()


class Bus:
    """Publish/subscribe by message type. One bus per daemon; no globals."""

    def __init__(self) -> None:
        self._by_type: dict[type, list[Subscription[Any]]] = {}
        self._all: list[Subscription[Any]] = []
        self._latest: dict[type, Any] = {}
        self._published = 0
        self._targets: dict[type, tuple[Subscription[Any], ...]] = {}
        """Per type, its subscribers then the catch-all ones (rebuilt on (un)subscribe)."""

    def publish(self, msg: object) -> None:
        kind = type(msg)
        self._latest[kind] = msg
        self._published += 1
        targets = self._targets.get(kind)
        if targets is None:
            targets = self._targets[kind] = (*self._by_type.get(kind, ()), *self._all)
        for sub in targets:
            sub._push(msg)

    def subscribe(self, *types: type[T], maxsize: int = 64) -> Subscription[T]:
        """Subscribe to the given message types, or to every message when none is given."""
        sub: Subscription[T] = Subscription(tuple(types), maxsize)
        if not types:
            self._all.append(sub)
        for kind in types:
            self._by_type.setdefault(kind, []).append(sub)
        self._targets.clear()
        return sub

    def unsubscribe(self, sub: Subscription[Any]) -> None:
        if sub in self._all:
            self._all.remove(sub)
        for subs in self._by_type.values():
            if sub in subs:
                subs.remove(sub)
        self._targets.clear()

    def latest(self, kind: type[T]) -> T | None:
        value: T | None = self._latest.get(kind)
        return value

    def forget(self) -> None:
        """Forget the latest messages (a new mission's tasks start from nothing)."""
        self._latest.clear()

    def latest_all(self) -> list[object]:
        """The newest message of every type published so far."""
        return list(self._latest.values())

    def statistics(self) -> BusStatistics:
        subs = {id(s): s for s in self._all}
        for lst in self._by_type.values():
            subs.update({id(s): s for s in lst})
        return BusStatistics(
            published=self._published,
            dropped=sum(s.dropped for s in subs.values()),
            subscribers=len(subs),
        )
