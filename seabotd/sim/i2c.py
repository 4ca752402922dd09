"""The simulated I2C bus: emulated devices at addresses, behind the drivers' `I2CBus` seam.

An emulator answers byte for byte and NACKs by raising `NackError` (the errno Linux
i2c-dev gives for a NACK). The bus never sleeps: it sits on the hot path of a simulation
running far faster than real time, so a transfer costs a dict lookup and one call.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

from seabotd.errors import DeviceIOError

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


@dataclass(frozen=True, slots=True)
class I2CStatistics:
    transfers: int
    writes: int
    reads: int
    nacks: int


class EmulatedI2CBus:
    """`I2CBus` over emulators. `before_transfer` lets the simulator catch physics up first."""

    __slots__ = ("_before", "_devices", "_nacks", "_reads", "_writes")

    def __init__(
        self,
        devices: Mapping[int, I2CDevice],
        before_transfer: Callable[[], None] | None = None,
    ) -> None:
        self._devices = dict(devices)
        self._before = before_transfer
        self._writes = 0
        self._reads = 0
        self._nacks = 0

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
        device = self._device(address)
        try:
            device.write(register, data)
        except NackError as exc:
            raise self._nack(address, "write", register, exc) from exc

    async def read(self, address: int, register: int, length: int) -> bytes:
        self._reads += 1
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
