"""The simulated I2C bus: emulated devices at addresses, behind the drivers' `I2CBus` seam.

An emulator answers byte for byte and NACKs by raising `NackError` (the errno Linux
i2c-dev gives for a NACK). The bus never sleeps: it sits on the hot path of a simulation
running far faster than real time, so a transfer costs a dict lookup and one call. The
one exception is a device given a `latency` (a "slow" fault, `seabotd.sim.faults`): its
transfers wait that long on the loop clock before the device answers, which a driver's
`asyncio.timeout` sees as a device that answers late (or, beyond it, not at all).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Mapping
from typing import Protocol

from seabotd.errors import DeviceIOError
from seabotd.immutable import immutable

NACK_ERRNO = 121
"""EREMOTEIO on Linux: what i2c-dev reports when a device does not acknowledge."""


class NackError(OSError):
    """Raised by an emulator to NACK a transfer."""

    def __init__(self, message: str = "NACK") -> None:
        super().__init__(NACK_ERRNO, message)


class I2CDevice(Protocol):
    """An emulated device. Both methods are sync: an emulator answers instantly."""

    def write(self, register: int, data: bytes) -> None:
        """The master wrote the register (command) byte, then `data` (maybe empty)."""
        ...

    def read(self, register: int, length: int) -> bytes:
        """The master wrote the register byte, then reads exactly `length` bytes."""
        ...


def sized_reply(data: bytes, length: int) -> bytes:
    """What a master reading `length` bytes clocks out: the device's bytes, then zeros."""
    if len(data) == length:
        return data
    return (data + bytes(length))[:length]


@immutable
class I2CStatistics:
    transfers: int
    writes: int
    reads: int
    nacks: int


class EmulatedI2CBus:
    """`I2CBus` over emulators. `before_transfer` lets the simulator catch physics up first.

    `latency[address]()`, when given, is how long (s) a transfer to that address takes
    now: the transfer waits it out before the device is asked (so an expired timeout
    leaves the device untouched, as an aborted transfer). Without it, nothing waits.
    """

    __slots__ = ("_before", "_devices", "_latency", "_nacks", "_reads", "_writes", "delayed")

    def __init__(
        self,
        devices: Mapping[int, I2CDevice],
        before_transfer: Callable[[], None] | None = None,
        latency: Mapping[int, Callable[[], float]] | None = None,
    ) -> None:
        self._devices = dict(devices)
        self._before = before_transfer
        self._latency = dict(latency) if latency else None
        self._writes = 0
        self._reads = 0
        self._nacks = 0
        self.delayed = 0
        """Transfers that waited for a latency."""

    async def _wait(self, address: int) -> None:
        latency = self._latency.get(address) if self._latency is not None else None
        if latency is not None:
            delay = latency()
            if delay > 0.0:
                self.delayed += 1
                await asyncio.sleep(delay)

    def _device(self, address: int) -> I2CDevice:
        if self._before is not None:
            self._before()
        device = self._devices.get(address)
        if device is None:
            self._nacks += 1
            raise DeviceIOError(f"I2C 0x{address:02x}: no device (NACK)")
        return device

    def _nack(self, address: int, what: str, register: int, exc: NackError) -> DeviceIOError:
        self._nacks += 1
        return DeviceIOError(f"I2C 0x{address:02x}: {what} 0x{register:02x} failed: {exc.strerror}")

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        self._writes += 1
        if self._latency is not None:
            await self._wait(address)
        device = self._device(address)
        try:
            device.write(register, data)
        except NackError as exc:
            raise self._nack(address, "write", register, exc) from exc

    async def read(self, address: int, register: int, length: int) -> bytes:
        self._reads += 1
        if self._latency is not None:
            await self._wait(address)
        device = self._device(address)
        try:
            data = device.read(register, length)
        except NackError as exc:
            raise self._nack(address, "read", register, exc) from exc
        if len(data) != length:
            raise AssertionError(
                f"emulator at 0x{address:02x} answered {len(data)} bytes, {length} were read"
            )
        return data

    def statistics(self) -> I2CStatistics:
        return I2CStatistics(
            transfers=self._writes + self._reads,
            writes=self._writes,
            reads=self._reads,
            nacks=self._nacks,
        )
