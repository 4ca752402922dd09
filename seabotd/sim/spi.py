"""The simulated SPI device: one emulator behind the drivers' `SpiDevice` seam.

An emulator answers each transfer byte for byte, synchronously. One that raises
`NackError` is unpowered or absent: SPI has no acknowledge, so the master reads what MISO
floats to, here all zeros (a pull-down), and the driver must notice. Like
`EmulatedI2CBus` it never sleeps and costs one call per transfer: it is on the IMU's
10 Hz path in a simulation running 1000 times faster than real time; only a `latency`
(a "slow" fault) makes a transfer wait, before the chip answers.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Protocol

from seabotd.sim.i2c import NackError


class SpiEmulatorDevice(Protocol):
    """An emulated SPI chip: `transfer` answers exactly `len(data)` bytes."""

    def transfer(self, data: bytes) -> bytes: ...


class EmulatedSpiDevice:
    """`SpiDevice` over an emulator. `before_transfer` lets the simulator catch physics up;
    `latency()`, when given, is how long (s) a transfer takes now (waited out first)."""

    __slots__ = ("_before", "_device", "_latency", "floating", "transfers")

    def __init__(
        self,
        device: SpiEmulatorDevice,
        before_transfer: Callable[[], None] | None = None,
        latency: Callable[[], float] | None = None,
    ) -> None:
        self._device = device
        self._before = before_transfer
        self._latency = latency
        self.transfers = 0
        self.floating = 0
        """Transfers answered by a floating MISO (the emulator was off)."""

    async def transfer(self, data: bytes) -> bytes:
        self.transfers += 1
        if self._latency is not None:
            delay = self._latency()
            if delay > 0.0:
                await asyncio.sleep(delay)
        if self._before is not None:
            self._before()
        try:
            reply = self._device.transfer(data)
        except NackError:
            self.floating += 1
            return bytes(len(data))
        if len(reply) != len(data):
            raise AssertionError(f"SPI emulator answered {len(reply)} bytes for {len(data)}")
        return reply
