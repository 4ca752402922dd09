"""The I2C seam between drivers and the world, and what every I2C device frontend shares.

`I2CBus` is the whole contract a driver sees: a write of a register (command) byte plus
data, and a register write followed by a block read (smbus2 `read_i2c_block_data`
semantics). `Smbus2Bus` is the Linux backend; `seabotd.sim.i2c.EmulatedI2CBus` is the
simulated one. Both raise `DeviceIOError` on NACK or bus error; drivers put every
transfer under a timeout (`asyncio.timeout`, or `drivers.deadline.within`, whose timer
is armed only if the transfer waits) and turn its expiry into `DeviceTimeout`.

`HealthReporter` and `Ticker` are the frontend side (ArduPilot AP_Baro style): availability
published on each change only, and a drift-free period on the loop clock.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Awaitable, Callable
from typing import Any, Protocol, TypeVar

from seabotd.bus import Bus
from seabotd.errors import DeviceError, DeviceIOError, ProtocolError
from seabotd.messages import DeviceHealth


class I2CBus(Protocol):
    """Transfers to 7-bit addresses. Raises `DeviceIOError` on NACK or bus error."""

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        """Write the register (command) byte, then `data`; `write(a, 0x1E)` is a bare command."""
        ...

    async def read(self, address: int, register: int, length: int) -> bytes:
        """Write the register byte, then read exactly `length` bytes (repeated start)."""
        ...


async def read_exact(i2c: I2CBus, address: int, register: int, length: int, name: str) -> bytes:
    """Read `length` bytes at `register`; a short or long answer is a ProtocolError."""
    data = await i2c.read(address, register, length)
    if len(data) != length:
        raise ProtocolError(
            f"{name} at 0x{address:02x}: read 0x{register:02x} gave {len(data)} bytes, "
            f"expected {length}"
        )
    return data


class Smbus2Bus:
    """Linux i2c-dev backend over smbus2, imported here so the simulator runs without it.

    Transfers are made directly on the event loop's thread: at 100 kHz a transfer of a few
    bytes takes well under a millisecond, and the kernel adapter's own timeout bounds a
    stuck bus, which a thread hop would not improve.
    """

    def __init__(self, bus: int | str = 1) -> None:
        import smbus2

        try:
            self._smbus: Any = smbus2.SMBus(bus)
        except OSError as exc:
            raise DeviceIOError(f"cannot open I2C bus {bus!r}: {exc.strerror or exc}") from exc
        self._name = bus

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        try:
            if data:
                self._smbus.write_i2c_block_data(address, register, list(data))
            else:
                self._smbus.write_byte(address, register)
        except OSError as exc:
            raise DeviceIOError(
                f"I2C {self._name} 0x{address:02x}: write 0x{register:02x} failed: "
                f"{exc.strerror or exc}"
            ) from exc

    async def read(self, address: int, register: int, length: int) -> bytes:
        try:
            return bytes(self._smbus.read_i2c_block_data(address, register, length))
        except OSError as exc:
            raise DeviceIOError(
                f"I2C {self._name} 0x{address:02x}: read 0x{register:02x} failed: "
                f"{exc.strerror or exc}"
            ) from exc

    def close(self) -> None:
        self._smbus.close()


I2C_REOPEN_S = 1.0
"""How often a transfer on a bus that could not be opened tries to open it again."""


class LateI2CBus:
    """The Pi's bus opened at its first transfer, and tried again at most every
    `I2C_REOPEN_S` while it cannot be (no /dev/i2c-1: the kernel module not loaded yet,
    a wrong `[i2c] device`): until then every transfer fails with why, so each device on
    it is reported down by name, bus and address (`probe`, the preflight), not the
    whole daemon stopped."""

    def __init__(self, device: str) -> None:
        self._device = device
        self._bus: Smbus2Bus | None = None
        self._why = ""
        self._tried_s = -math.inf

    def _open(self) -> Smbus2Bus:
        if self._bus is not None:
            return self._bus
        now = asyncio.get_running_loop().time()
        if now - self._tried_s >= I2C_REOPEN_S:
            self._tried_s = now
            try:
                self._bus = Smbus2Bus(self._device)
                return self._bus
            except DeviceError as exc:
                self._why = str(exc)
        raise DeviceIOError(self._why)

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        await self._open().write(address, register, data)

    async def read(self, address: int, register: int, length: int) -> bytes:
        return await self._open().read(address, register, length)

    def close(self) -> None:
        if self._bus is not None:
            self._bus.close()
            self._bus = None


class I2CRouter:
    """One `I2CBus` over several: each address to its own bus (a bench with one real
    sensor on the Pi's bus and the rest of the float emulated)."""

    __slots__ = ("_default", "_routes")

    def __init__(self, routes: dict[int, I2CBus], default: I2CBus) -> None:
        self._routes = routes
        self._default = default

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        await self._routes.get(address, self._default).write(address, register, data)

    async def read(self, address: int, register: int, length: int) -> bytes:
        return await self._routes.get(address, self._default).read(address, register, length)


class RetryingI2C:
    """An `I2CBus` that tries a transfer again, at once, when it fails with
    `DeviceIOError` (a NACK, a bus error), up to `attempts` times in all, as the Linux
    adapter's I2C_RETRIES does: a loose connector or a noisy line NACKs one transfer in
    a few, and one lost transfer must not cost a device its whole period. Only for
    devices whose transfers can be repeated (register reads and register writes); a
    timeout, or a reply that breaks the protocol, is not retried. `recovered` counts the
    transfers that failed, then went through on a retry (a device that fails every
    attempt is down, which its frontend reports)."""

    __slots__ = ("_attempts", "_bus", "recovered")

    def __init__(self, bus: I2CBus, attempts: int) -> None:
        if attempts < 1:
            raise ValueError(f"attempts must be at least 1, got {attempts}")
        self._bus = bus
        self._attempts = attempts
        self.recovered = 0

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        for attempt in range(self._attempts):
            try:
                await self._bus.write(address, register, data)
            except DeviceIOError:
                if attempt == self._attempts - 1:
                    raise
                continue
            self.recovered += attempt > 0
            return

    async def read(self, address: int, register: int, length: int) -> bytes:
        for attempt in range(self._attempts):
            try:
                data = await self._bus.read(address, register, length)
            except DeviceIOError:
                if attempt == self._attempts - 1:
                    raise
                continue
            self.recovered += attempt > 0
            return data
        raise AssertionError("unreachable: attempts >= 1")


RETRY_REPORT_S = 600.0
"""Transfers saved by a retry are logged at the first, then at most this often."""


class RecoveredReport:
    """Logs how many transfers a `RetryingI2C` saved (`update` with its `recovered`):
    at the first, then at most every `RETRY_REPORT_S` with how many since the last."""

    __slots__ = ("_log", "_name", "_reported", "_reported_s")

    def __init__(self, log: logging.Logger, name: str) -> None:
        self._log = log
        self._name = name
        self._reported = 0
        self._reported_s = -math.inf

    def update(self, now: float, recovered: int) -> None:
        if recovered <= self._reported or now - self._reported_s < RETRY_REPORT_S:
            return
        self._log.warning(
            "%s: %d transfer(s) failed, then went through when retried, %s (a loose I2C "
            "connector or a noisy line?); reported at most every %.0f min",
            self._name,
            recovered - self._reported,
            "since the start"
            if self._reported == 0
            else f"in the last {now - self._reported_s:.0f} s",
            RETRY_REPORT_S / 60,
        )
        self._reported, self._reported_s = recovered, now


T = TypeVar("T")
INIT_RETRY_S = 1.0
"""How often a device that failed its start (identity, calibration) is tried again."""


async def init_until_ready(
    init: Callable[[], Awaitable[T]],
    health: HealthReporter,
    on_failure: Callable[[float], None] | None = None,
    retry_s: float = INIT_RETRY_S,
    prefix: str = "init: ",
) -> T:
    """`init()` until it succeeds: each failure puts the device down once (with
    `prefix` and the reason) and calls `on_failure(time)`, then waits `retry_s`. A float
    whose sensor is slow to boot, or whose port is missing, must not crash the daemon;
    safety decides what its absence means."""
    loop = asyncio.get_running_loop()
    while True:
        try:
            return await init()
        except DeviceError as exc:
            health.down(loop.time(), f"{prefix}{exc}")
            if on_failure is not None:
                on_failure(loop.time())
        await asyncio.sleep(retry_s)


FLAP_WINDOW_S = 60.0
"""A device that goes down again within this long of its last logged outage is not logged
again until the window has passed; that line then counts the outages in between."""


class HealthReporter:
    """Availability of one device (Home Assistant style): published and logged on change only.

    The state starts unknown, so the first outcome is published too: `healthy=True` when
    the device first answers, `healthy=False` if it never did. Every change is published
    (`DeviceHealth`); a device that flaps (a loose connector: down, up, down...) logs its
    outages at most once per `FLAP_WINDOW_S`, the count of those in between in the next
    line (it logged a warning per failed read: 1236 lines in 15 minutes).
    """

    __slots__ = ("_bus", "_device", "_healthy", "_log", "_logged_s", "_unlogged")

    def __init__(self, bus: Bus, device: str, log: logging.Logger) -> None:
        self._bus = bus
        self._device = device
        self._log = log
        self._healthy: bool | None = None
        self._logged_s = -math.inf  # when the last outage was logged
        self._unlogged = 0  # outages since, not logged

    @property
    def healthy(self) -> bool | None:
        """None until the first outcome."""
        return self._healthy

    def up(self, time_s: float) -> None:
        if self._healthy is True:
            return
        came_back = self._healthy is False
        self._healthy = True
        self._bus.publish(DeviceHealth(time_s, self._device, True, "ok"))
        if not came_back:
            self._log.info("%s available", self._device)
        elif self._unlogged and time_s - self._logged_s >= FLAP_WINDOW_S:
            self._log.warning(
                "%s back; it went down %d more times in %.0f s",
                self._device,
                self._unlogged,
                time_s - self._logged_s,
            )
            self._logged_s, self._unlogged = time_s, 0
        else:
            self._log.info("%s back", self._device)

    def down(self, time_s: float, reason: str) -> None:
        if self._healthy is False:
            if self._unlogged and time_s - self._logged_s >= FLAP_WINDOW_S:
                # Down for good after flapping: said once the window has passed.
                self._log.warning(
                    "%s still unavailable: %s (down %d more times in the last %.0f s)",
                    self._device,
                    reason,
                    self._unlogged,
                    time_s - self._logged_s,
                )
                self._logged_s, self._unlogged = time_s, 0
            return
        self._healthy = False
        self._bus.publish(DeviceHealth(time_s, self._device, False, reason))
        since = time_s - self._logged_s
        if since < FLAP_WINDOW_S:
            self._unlogged += 1
            return
        if self._unlogged:
            self._log.warning(
                "%s unavailable: %s (down %d more times in the last %.0f s)",
                self._device,
                reason,
                self._unlogged,
                since,
            )
        else:
            self._log.warning("%s unavailable: %s", self._device, reason)
        self._logged_s, self._unlogged = time_s, 0


class Ticker:
    """A drift-free period on the loop clock: slot k is at start + k * period.

    When a cycle overruns, the missed slots are skipped rather than run back to back, so a
    slow bus never makes a burst of samples.
    """

    __slots__ = ("_loop", "_next", "_period")

    def __init__(self, period_s: float, loop: asyncio.AbstractEventLoop | None = None) -> None:
        if period_s <= 0:
            raise ValueError("period_s must be positive")
        self._loop = loop if loop is not None else asyncio.get_running_loop()
        self._period = period_s
        self._next = self._loop.time()

    async def wait_next(self) -> float:
        """Sleep until the next slot; return its scheduled time."""
        period = self._period
        self._next += period
        delay = self._next - self._loop.time()
        if delay < 0:
            self._next += math.ceil(-delay / period) * period
            delay = self._next - self._loop.time()
        await asyncio.sleep(delay)
        return self._next
