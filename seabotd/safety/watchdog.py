"""The safety task: applies `rules.evaluate` at 1 Hz and latches an emergency."""

from __future__ import annotations

import asyncio
import logging

from seabotd.bus import Bus
from seabotd.messages import DepthEstimate, SafetyStatus
from seabotd.safety.rules import SafetyInputs, SafetyLimits, evaluate

_log = logging.getLogger("seabotd.safety")
PERIOD_S = 1.0


async def run_safety(bus: Bus, limits: SafetyLimits) -> None:
    loop = asyncio.get_running_loop()
    last_valid = loop.time()
    reason: str | None = None
    while True:
        now = loop.time()
        est = bus.latest(DepthEstimate)
        if est is not None and est.valid:
            last_valid = est.time_s
        if reason is None:
            reason = evaluate(
                SafetyInputs(
                    depth_m=est.depth_m if est is not None and est.valid else None,
                    estimate_outage_s=now - last_valid,
                ),
                limits,
            )
            if reason is not None:
                _log.error("emergency ascent: %s", reason)
        bus.publish(SafetyStatus(time_s=now, emergency=reason is not None, reason=reason or ""))
        await asyncio.sleep(PERIOD_S)
