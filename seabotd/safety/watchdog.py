"""The safety task: applies the pure rules at 1 Hz, latches an emergency, and tells
when the float is known to be at the surface (`SafetyStatus.surfaced`)."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
from collections import deque
from collections.abc import Callable, Iterable

from seabotd.bus import Bus, Subscription
from seabotd.messages import (
    BatteryState,
    DepthEstimate,
    DeviceHealth,
    InternalSample,
    OperatorCommand,
    PistonCommand,
    PistonState,
    PressureSample,
    SafetyStatus,
)
from seabotd.safety.rules import SafetyInputs, SafetyLimits, SurfacingMonitor, evaluate

_log = logging.getLogger("seabotd.safety")
PERIOD_S = 1.0
SUBMERGED_MODES = frozenset(("sink", "descend", "control", "hold"))
STATE_FRESH_S = 1.0
DEEP_M = 0.5
"""A valid estimate deeper than this (or readings over range for a while) say: not up."""
SURFACE_MAX_PA = 110_000.0
"""No weather gives this at sea level (the record is 108.4 kPa): the sensor is under water."""


def _confirmed(values: deque[float], worst: Callable[[Iterable[float]], float]) -> float | None:
    """The least alarming of the last samples: a rule fires only when all of them agree."""
    return worst(values) if len(values) == values.maxlen else None


OPERATOR_ABORT = "operator abort"
_SETTABLE_LIMITS = {
    "safety.max_humidity_pct": "max_humidity_pct",
    "safety.min_pack_v": "min_pack_v",
    "safety.max_internal_pressure_pa": "max_internal_pressure_pa",
}


def _obey(
    order: OperatorCommand, limits: SafetyLimits, reason: str | None
) -> tuple[SafetyLimits, str | None]:
    """An accepted operator command's effect on the limits and the latched emergency.

    `abort` latches an emergency (the piston goes fully out); `clear-emergency` unlatches
    it (the command handler accepts it only once the float is known to be at the
    surface); `set` changes a whitelisted limit.
    """
    if order.command == "abort" and reason is None:
        _log.error("emergency ascent: %s (command %d)", OPERATOR_ABORT, order.counter)
        return limits, OPERATOR_ABORT
    if order.command == "clear-emergency" and reason is not None:
        _log.warning("emergency cleared by command %d: was %s", order.counter, reason)
        return limits, None
    if order.command == "set" and order.key in _SETTABLE_LIMITS:
        field = _SETTABLE_LIMITS[order.key]
        _log.warning("%s set to %g by command %d", order.key, order.value, order.counter)
        return dataclasses.replace(limits, **{field: order.value}), reason
    return limits, reason


async def run_safety(
    bus: Bus,
    limits: SafetyLimits,
    surfacing: SurfacingMonitor,
    confirm_samples: int = 3,
    latched: str = "",
) -> None:
    """`latched`: an emergency raised before a restart (the state), latched from the
    start until a command clears it."""
    loop = asyncio.get_running_loop()
    health = bus.subscribe(DeviceHealth, maxsize=64)
    inside: Subscription[InternalSample | BatteryState] = bus.subscribe(
        InternalSample, BatteryState, maxsize=256
    )
    orders = bus.subscribe(OperatorCommand, maxsize=64)
    humidity: deque[float] = deque(maxlen=confirm_samples)
    hull_pa: deque[float] = deque(maxlen=confirm_samples)
    best_pack: deque[float] = deque(maxlen=confirm_samples)
    now = loop.time()
    outage_since = now
    wait_since = now
    in_range_since = now
    piston_fault = ""
    piston_bad_since = now
    reason: str | None = latched or None
    if reason is not None:
        _log.error("emergency still latched from before the restart: %s", reason)
    try:
        while True:
            now = loop.time()
            for m in inside.drain():
                if isinstance(m, InternalSample):
                    humidity.append(m.humidity_pct)
                    hull_pa.append(m.pressure_pa)
                else:
                    best_pack.append(max(m.pack1_v, m.pack2_v, m.pack3_v, m.pack4_v))
            for order in orders.drain():
                limits, reason = _obey(order, limits, reason)
            for h in health.drain():
                if h.device == "piston":
                    if h.healthy:
                        piston_fault = ""
                    elif not piston_fault:
                        piston_fault = h.reason or "unhealthy"
                        piston_bad_since = h.time_s
            est = bus.latest(DepthEstimate)
            cmd = bus.latest(PistonCommand)
            state = bus.latest(PistonState)
            mode = cmd.mode if cmd is not None else "surface"
            valid = est is not None and est.valid
            if valid or mode not in SUBMERGED_MODES:
                outage_since = now
            if mode != "wait":
                wait_since = now
            fresh = state is not None and now - state.time_s <= STATE_FRESH_S
            if not piston_fault and (fresh or state is None):
                piston_bad_since = now
            sample = bus.latest(PressureSample)
            if sample is None or not sample.over_range:
                in_range_since = now
            piston_out = (
                state.position_ticks <= 0 and state.switch_out
                if fresh and state is not None and not piston_fault
                else None
            )
            commanded_out = reason is not None or (cmd is not None and cmd.setpoint_ticks == 0)
            # Deep, whatever the surface reference: a valid estimate, readings over range
            # for a while, or a trustworthy absolute pressure no weather gives at the surface.
            deep = (
                (valid and est is not None and est.depth_m > DEEP_M)
                or now - in_range_since > limits.max_over_range_s
                or (sample is not None and sample.valid and sample.pressure_pa > SURFACE_MAX_PA)
            )
            up = surfacing.update(now, commanded_out, piston_out, deep)
            if reason is None:
                reason = evaluate(
                    SafetyInputs(
                        depth_m=est.depth_m if est is not None and valid else None,
                        estimate_outage_s=now - outage_since,
                        piston_fault=piston_fault,
                        piston_outage_s=now - piston_bad_since,
                        surface_wait_s=now - wait_since,
                        over_range_s=now - in_range_since,
                        sinking=up.sinking,
                        humidity_pct=_confirmed(humidity, min),
                        internal_pressure_pa=_confirmed(hull_pa, min),
                        highest_pack_v=_confirmed(best_pack, max),
                    ),
                    limits,
                )
                if reason is not None:
                    _log.error("emergency ascent: %s", reason)
            bus.publish(
                SafetyStatus(
                    time_s=now,
                    emergency=reason is not None,
                    reason=reason or "",
                    surfaced=up.surfaced,
                    confirmed_by=up.confirmed_by,
                )
            )
            await asyncio.sleep(PERIOD_S)
    finally:
        bus.unsubscribe(health)
        bus.unsubscribe(inside)
        bus.unsubscribe(orders)
