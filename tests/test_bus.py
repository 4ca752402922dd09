"""The typed bus: latest value, subscriptions by type, bounded queues that drop the oldest."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import pytest

from seabotd.bus import Bus, BusStatistics


@dataclass(frozen=True)
class Depth:
    z: float


@dataclass(frozen=True)
class Piston:
    ticks: int


@dataclass(frozen=True)
class Other:
    text: str


def test_latest_is_none_before_any_publish() -> None:
    bus = Bus()
    assert bus.latest(Depth) is None


def test_latest_gives_the_newest_message_of_each_type() -> None:
    bus = Bus()
    bus.publish(Depth(1.0))
    bus.publish(Piston(3))
    bus.publish(Depth(2.0))
    assert bus.latest(Depth) == Depth(2.0)
    assert bus.latest(Piston) == Piston(3)
    assert bus.latest(Other) is None


def test_latest_works_without_subscribers() -> None:
    bus = Bus()
    bus.publish(Other("x"))
    assert bus.latest(Other) == Other("x")
    assert bus.statistics() == BusStatistics(published=1, dropped=0, subscribers=0)


def test_typed_subscription_receives_only_its_types_in_order() -> None:
    bus = Bus()
    depth = bus.subscribe(Depth)
    bus.publish(Depth(1.0))
    bus.publish(Piston(1))
    bus.publish(Depth(2.0))
    assert len(depth) == 2
    assert depth.get_nowait() == Depth(1.0)
    assert depth.get_nowait() == Depth(2.0)
    assert depth.get_nowait() is None


def test_subscription_to_several_types() -> None:
    bus = Bus()
    sub = bus.subscribe(Depth, Piston)
    assert sub.types == (Depth, Piston)
    bus.publish(Depth(1.0))
    bus.publish(Other("ignored"))
    bus.publish(Piston(5))
    assert sub.drain() == [Depth(1.0), Piston(5)]


def test_subscription_without_types_receives_everything() -> None:
    bus = Bus()
    everything = bus.subscribe()
    assert everything.types == ()
    msgs = [Depth(1.0), Piston(2), Other("three")]
    for msg in msgs:
        bus.publish(msg)
    assert everything.drain() == msgs


def test_subscriptions_are_independent() -> None:
    bus = Bus()
    first = bus.subscribe(Depth)
    second = bus.subscribe(Depth)
    bus.publish(Depth(1.0))
    assert first.get_nowait() == Depth(1.0)
    assert first.get_nowait() is None
    assert second.get_nowait() == Depth(1.0)


def test_subclass_is_not_delivered_to_the_base_type() -> None:
    @dataclass(frozen=True)
    class DeepDepth(Depth):
        pass

    bus = Bus()
    sub = bus.subscribe(Depth)
    bus.publish(DeepDepth(3.0))
    assert len(sub) == 0
    assert bus.latest(Depth) is None
    assert bus.latest(DeepDepth) == DeepDepth(3.0)


def test_full_queue_drops_the_oldest_and_counts() -> None:
    bus = Bus()
    sub = bus.subscribe(Depth, maxsize=3)
    assert sub.maxsize == 3
    for i in range(5):
        bus.publish(Depth(float(i)))
    assert sub.dropped == 2
    assert len(sub) == 3
    assert sub.drain() == [Depth(2.0), Depth(3.0), Depth(4.0)]
    bus.publish(Depth(5.0))
    assert sub.dropped == 2
    assert sub.drain() == [Depth(5.0)]


def test_publish_never_blocks_on_a_slow_subscriber() -> None:
    bus = Bus()
    slow = bus.subscribe(maxsize=1)
    fast = bus.subscribe(maxsize=1000)
    for i in range(500):
        bus.publish(Piston(i))
    assert slow.drain() == [Piston(499)]
    assert slow.dropped == 499
    assert len(fast) == 500
    assert fast.dropped == 0


def test_drain_empties_the_queue() -> None:
    bus = Bus()
    sub = bus.subscribe(Depth)
    assert sub.drain() == []
    bus.publish(Depth(1.0))
    bus.publish(Depth(2.0))
    assert sub.drain() == [Depth(1.0), Depth(2.0)]
    assert len(sub) == 0
    assert sub.drain() == []


def test_unsubscribe_stops_delivery() -> None:
    bus = Bus()
    typed = bus.subscribe(Depth, Piston)
    everything = bus.subscribe()
    bus.publish(Depth(1.0))
    bus.unsubscribe(typed)
    bus.unsubscribe(everything)
    bus.publish(Depth(2.0))
    bus.publish(Piston(1))
    assert typed.drain() == [Depth(1.0)]
    assert everything.drain() == [Depth(1.0)]
    assert bus.statistics().subscribers == 0
    # Still recorded as the latest value.
    assert bus.latest(Depth) == Depth(2.0)


def test_unsubscribe_twice_is_harmless() -> None:
    bus = Bus()
    sub = bus.subscribe(Depth)
    keep = bus.subscribe(Depth)
    bus.unsubscribe(sub)
    bus.unsubscribe(sub)
    bus.publish(Depth(1.0))
    assert keep.drain() == [Depth(1.0)]
    assert bus.statistics().subscribers == 1


def test_statistics_count_published_drops_and_distinct_subscribers() -> None:
    bus = Bus()
    assert bus.statistics() == BusStatistics(published=0, dropped=0, subscribers=0)
    multi = bus.subscribe(Depth, Piston, maxsize=2)
    bus.subscribe(maxsize=1)
    bus.subscribe(Other)
    for i in range(4):
        bus.publish(Depth(float(i)))
    bus.publish(Piston(1))
    # multi: 5 messages in a queue of 2 -> 3 drops; the catch-all: 5 in 1 -> 4 drops.
    stats = bus.statistics()
    assert stats == BusStatistics(published=5, dropped=7, subscribers=3)
    assert multi.dropped == 3


async def test_get_returns_a_queued_message_at_once() -> None:
    bus = Bus()
    sub = bus.subscribe(Depth)
    bus.publish(Depth(1.0))
    assert await asyncio.wait_for(sub.get(), timeout=1.0) == Depth(1.0)


async def test_get_waits_until_a_publish() -> None:
    bus = Bus()
    sub = bus.subscribe(Depth)
    task = asyncio.create_task(sub.get())
    for _ in range(5):
        await asyncio.sleep(0)
    assert not task.done()
    bus.publish(Piston(1))  # another type does not wake it
    for _ in range(5):
        await asyncio.sleep(0)
    assert not task.done()
    bus.publish(Depth(4.0))
    assert await asyncio.wait_for(task, timeout=1.0) == Depth(4.0)
    assert len(sub) == 0


async def test_get_can_be_cancelled_and_called_again() -> None:
    bus = Bus()
    sub = bus.subscribe(Depth)
    with pytest.raises(TimeoutError):
        await asyncio.wait_for(sub.get(), timeout=0.01)
    bus.publish(Depth(2.0))
    assert await asyncio.wait_for(sub.get(), timeout=1.0) == Depth(2.0)


async def test_consumer_sees_every_message_in_order() -> None:
    bus = Bus()
    sub = bus.subscribe(Depth, maxsize=100)
    received: list[Depth] = []

    async def consume() -> None:
        for _ in range(10):
            received.append(await sub.get())

    task = asyncio.create_task(consume())
    for i in range(10):
        bus.publish(Depth(float(i)))
        await asyncio.sleep(0)
    await asyncio.wait_for(task, timeout=1.0)
    assert received == [Depth(float(i)) for i in range(10)]
