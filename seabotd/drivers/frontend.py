"""The one frontend every sensor runs on (ArduPilot's AP_Baro shape: many backends, one
frontend that owns timing, timeouts and health).

A backend knows its chip: `init` (identity, calibration) and `measure` (one
reading), handed to the frontend as coroutine functions. `SensorFrontend` does the
rest, the same way for every device:

- `init()` until it succeeds (`init_until_ready`), again after `reinit_after` failed
  measurements in a row;
- one `measure()` per period on a drift-free `Ticker`, bounded by `timeout_s`: its
  expiry becomes a `DeviceTimeout` naming the device, once, here;
- stuck data: the same raw value `stuck_samples` periods in a row is a frozen device;
- staleness: no accepted reading for `stale_s` puts the device down even when each
  reading was only "held" (not yet confirmed);
- health: one `DeviceHealth` when the device goes down (with the reason) and one when
  it comes back (`HealthReporter`).

What a reading means stays with the device: `accept(time_s, reading)` returns "" to
publish it, a reason to reject it (the device goes down), or `HOLD` to wait for the
next one without a verdict (a reading waiting for confirmation).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Coroutine, Hashable
from typing import Any, Generic, NoReturn, TypeVar

from seabotd.bus import Bus
from seabotd.drivers.deadline import within
from seabotd.drivers.i2c import HealthReporter, Ticker, init_until_ready
from seabotd.errors import DeviceError, DeviceTimeout

R = TypeVar("R")

HOLD: None = None
"""`accept` verdict: neither published nor a fault (wait for the next reading)."""


class StuckDetector:
    """True once the same raw value has been seen `limit` times in a row.

    A real ADC's noise changes its raw count between conversions; a frozen count is a
    bus or device fault that would otherwise look like a float holding depth perfectly.
    """

    __slots__ = ("_count", "_last", "_limit")

    def __init__(self, limit: int) -> None:
        if limit < 2:
            raise ValueError("limit must be at least 2")
        self._limit = limit
        self._last: Hashable = None
        self._count = 0

    def update(self, value: Hashable) -> bool:
        if value == self._last:
            self._count += 1
        else:
            self._last = value
            self._count = 1
        return self._count >= self._limit


class SensorFrontend(Generic[R]):
    """Runs one sensor backend forever (see the module docstring)."""

    def __init__(
        self,
        bus: Bus,
        device: str,
        *,
        init: Callable[[], Coroutine[Any, Any, object]],
        measure: Callable[[], Coroutine[Any, Any, R]],
        period_s: float,
        timeout_s: float,
        log: logging.Logger,
        raw: Callable[[R], Hashable],
        accept: Callable[[float, R], str | None],
        publish: Callable[[float, R], None],
        stuck_samples: int | None = 5,
        stale_s: float | None = None,
        reinit_after: int | None = None,
        reject: Callable[[float, R, str], None] | None = None,
        miss: Callable[[float, str], None] | None = None,
        paused: Callable[[], bool] | None = None,
        period: Callable[[], float] | None = None,
        init_timeout_s: float | None = None,
    ) -> None:
        """`reject(time_s, reading, reason)` and `miss(time_s, reason)` are told of a
        rejected reading and of a failed measurement (or init); `paused()` True skips a
        period without touching the device (the power board's watchdog goes unfed).
        `stuck_samples=None` turns stuck detection off, for data that may repeat.
        `period()`, when given, is asked each cycle for the period to keep (a device that
        samples faster at the surface); `init_timeout_s` bounds `init` (default
        `timeout_s`)."""
        self.health = HealthReporter(bus, device, log)
        self._device = device
        self._init_device = init
        self._measure_device = measure
        self._period = period_s
        self._timeout = timeout_s
        self._raw = raw
        self._accept = accept
        self._publish = publish
        self._stuck = None if stuck_samples is None else StuckDetector(stuck_samples)
        self._stuck_samples = stuck_samples
        self._stale = stale_s
        self._reinit_after = reinit_after
        self._reject = reject
        self._miss = miss
        self._paused = paused
        self._period_of = period
        self._init_timeout = timeout_s if init_timeout_s is None else init_timeout_s

    async def _init(self) -> object:
        try:
            return await within(self._init_device(), self._init_timeout)
        except TimeoutError:
            raise DeviceTimeout(
                f"{self._device}: no answer to init within {self._init_timeout:g} s"
            ) from None

    async def _measure(self) -> R:
        try:
            return await within(self._measure_device(), self._timeout)
        except TimeoutError:
            raise DeviceTimeout(f"{self._device}: no answer within {self._timeout:g} s") from None

    async def run(self) -> NoReturn:
        loop = asyncio.get_running_loop()
        health = self.health
        miss = self._miss
        while self._paused is not None and self._paused():
            await asyncio.sleep(self._period)
        await init_until_ready(
            self._init,
            health,
            None if miss is None else (lambda t: miss(t, "init")),
        )
        period = self._period if self._period_of is None else self._period_of()
        ticker = Ticker(period, loop)
        last_good = loop.time()
        failures = 0
        while True:
            if self._period_of is not None:
                wanted = self._period_of()
                if wanted != period:
                    period = wanted
                    ticker = Ticker(period, loop)
            if self._paused is not None and self._paused():
                await ticker.wait_next()
                last_good = loop.time()
                continue
            time_s = loop.time()
            try:
                # A failed re-init counts as one more failure: it is retried next period,
                # and the device is never measured before one succeeds.
                if self._reinit_after is not None and failures >= self._reinit_after:
                    await self._init()
                    failures = 0
                reading = await self._measure()
            except DeviceError as exc:
                failures += 1
                health.down(time_s, str(exc))
                if miss is not None:
                    miss(time_s, str(exc))
            else:
                failures = 0
                # A frozen device is not asked what its reading means.
                if self._stuck is not None and self._stuck.update(self._raw(reading)):
                    reason: str | None = (
                        f"stuck: raw data unchanged for {self._stuck_samples} samples"
                    )
                else:
                    reason = self._accept(time_s, reading)
                if reason == "":
                    last_good = time_s
                    health.up(time_s)
                    self._publish(time_s, reading)
                elif reason is not None:
                    health.down(time_s, reason)
                    if self._reject is not None:
                        self._reject(time_s, reading, reason)
            if self._stale is not None and time_s - last_good > self._stale:
                health.down(time_s, f"stale: no valid reading for {time_s - last_good:.0f} s")
            await ticker.wait_next()
