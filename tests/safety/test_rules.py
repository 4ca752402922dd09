"""Safety rules (pure) and the watchdog task that latches an emergency."""

from __future__ import annotations

import asyncio
import dataclasses

from seabotd.bus import Bus
from seabotd.messages import DepthEstimate, PistonCommand, SafetyStatus
from seabotd.safety.rules import SafetyInputs, SafetyLimits, SurfacingMonitor, verdict
from seabotd.safety.watchdog import run_safety
from tests.conftest import RunVirtual

LIMITS = SafetyLimits(max_depth_m=52.0, max_estimate_outage_s=60.0)


def _reason(inputs: SafetyInputs, limits: SafetyLimits) -> str | None:
    found = verdict(inputs, limits)
    return None if found is None else found.cause


def test_no_reason_inside_the_limits() -> None:
    assert _reason(SafetyInputs(depth_m=30.0, estimate_outage_s=5.0), LIMITS) is None
    assert _reason(SafetyInputs(depth_m=None, estimate_outage_s=59.9), LIMITS) is None


def test_depth_beyond_the_limit() -> None:
    reason = _reason(SafetyInputs(depth_m=52.5, estimate_outage_s=0.0), LIMITS)
    assert reason is not None and "52.50 m" in reason


def test_estimate_outage() -> None:
    reason = _reason(SafetyInputs(depth_m=None, estimate_outage_s=61.0), LIMITS)
    assert reason is not None and "61 s" in reason


def test_depth_outranks_outage() -> None:
    reason = _reason(SafetyInputs(depth_m=60.0, estimate_outage_s=100.0), LIMITS)
    assert reason is not None and reason.startswith("depth")


def _estimate(t: float, depth: float, valid: bool) -> DepthEstimate:
    return DepthEstimate(t, depth, 0.0, 1e-4, 2e-6, valid, 1e-6, 1e-8, 1e-12, 1e-14, 0.0, 0)


def test_watchdog_latches_an_emergency(run_virtual: RunVirtual) -> None:
    async def scenario() -> list[SafetyStatus]:
        loop = asyncio.get_running_loop()
        bus = Bus()
        statuses = bus.subscribe(SafetyStatus, maxsize=1000)
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(run_safety(bus, LIMITS, SurfacingMonitor(30.0, 300.0)))
            # Under water, holding a stop: the outage rule applies (not at the surface).
            bus.publish(PistonCommand(loop.time(), 1000, -7e-5, 0.0, "control"))
            for _ in range(20):  # 20 s of good estimates
                bus.publish(_estimate(loop.time(), 10.0, True))
                await asyncio.sleep(1.0)
            for _ in range(70):  # then 70 s without a trustworthy one
                bus.publish(_estimate(loop.time(), 10.0, False))
                await asyncio.sleep(1.0)
            for _ in range(10):  # good again: the emergency stays latched
                bus.publish(_estimate(loop.time(), 10.0, True))
                await asyncio.sleep(1.0)
            task.cancel()
        return statuses.drain()

    got = run_virtual(scenario())
    first = next(i for i, s in enumerate(got) if s.emergency)
    assert 78 <= got[first].time_s <= 82  # 20 s good + 60 s outage
    assert all(not s.emergency for s in got[:first])
    assert all(s.emergency for s in got[first:])
    assert "no trustworthy depth estimate" in got[-1].reason


def test_no_outage_is_counted_while_the_float_rests_at_the_surface(run_virtual: RunVirtual) -> None:
    async def scenario() -> list[SafetyStatus]:
        loop = asyncio.get_running_loop()
        bus = Bus()
        statuses = bus.subscribe(SafetyStatus, maxsize=1000)
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(run_safety(bus, LIMITS, SurfacingMonitor(30.0, 300.0)))
            bus.publish(PistonCommand(loop.time(), 0, 0.0, 0.0, "surface"))
            for _ in range(100):
                bus.publish(_estimate(loop.time(), 0.0, False))
                await asyncio.sleep(1.0)
            task.cancel()
        return statuses.drain()

    got = run_virtual(scenario())
    assert not any(s.emergency for s in got)


def test_rules_in_order_of_precedence() -> None:
    limits = SafetyLimits(
        max_depth_m=6.0,
        max_estimate_outage_s=30.0,
        max_piston_outage_s=10.0,
        max_surface_wait_s=600.0,
    )
    everything = SafetyInputs(
        depth_m=7.0,
        estimate_outage_s=31.0,
        piston_fault="jam: no motion",
        piston_outage_s=11.0,
        surface_wait_s=601.0,
        over_range_s=6.0,
    )
    order = []
    inputs = everything
    for cleared in (
        {"depth_m": None},
        {"over_range_s": 0.0},
        {"piston_fault": ""},
        {"piston_outage_s": 0.0},
        {"estimate_outage_s": 0.0},
        {"surface_wait_s": 0.0},
    ):
        reason = _reason(inputs, limits)
        assert reason is not None
        order.append(reason.split(" ")[0:2])
        inputs = dataclasses.replace(inputs, **cleared)
    assert _reason(inputs, limits) is None
    assert order == [
        ["depth", "7.00"],
        ["pressure", "beyond"],
        ["piston", "jam:"],
        ["piston", "unusable"],
        ["no", "trustworthy"],
        ["no", "trustworthy"],
    ]


def test_sinking_with_the_piston_out_is_an_emergency() -> None:
    reason = _reason(SafetyInputs(depth_m=None, estimate_outage_s=0.0, sinking=True), LIMITS)
    assert reason is not None and "too heavy to surface" in reason
