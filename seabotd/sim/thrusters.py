"""Byte-exact emulator of the thruster board (firmware 0x05).

A write at 0x00 sets the PWM of the ESCs from that register on (consecutive registers,
three ESCs); a bare register byte is ignored and does not feed the watchdog. With no
PWM write for `watchdog_s` (3 s) the firmware stops every ESC (150). The driver never
reads this board; for completeness 0xC0 answers the version, like the other PIC
boards (an assumption, not a documented register), and other registers read as 0.

Faults, from any object with `active(t)` (see `seabotd.sim.faults.FaultSource`):
"nack" NACKs every transfer (the write does not land, the watchdog is not fed);
"garbage" makes reads return seeded random bytes and "stuck" makes them repeat the last
read block. Writes land under garbage and stuck: with no read-back register, neither
is visible to the write-only driver. "intermittent" NACKs each transfer with its
probability (a NACKed write does not land).
"""

from __future__ import annotations

import random
from collections.abc import Callable

from seabotd.drivers.thrusters import (
    BOARD_WATCHDOG_S,
    ESCS,
    FIRMWARE_VERSION,
    PWM_STOP,
    REG_PWM,
    pwm_to_effort,
)
from seabotd.sim.faults import FaultGate, FaultSource
from seabotd.sim.i2c import I2CDevice, sized_reply

DEFAULT_RNG_SEED = 0x20
REG_VERSION = 0xC0


class ThrusterBoardEmulator(I2CDevice):
    """The thruster board on an `EmulatedI2CBus`; time comes from `now` (the loop clock).

    `writes` records every landed PWM write as (time, register, data).
    """

    __slots__ = (
        "_frozen",
        "_gate",
        "_last_block",
        "_now",
        "_pwm",
        "_rng",
        "_stops",
        "_written_at",
        "watchdog_s",
        "writes",
    )

    def __init__(
        self,
        now: Callable[[], float],
        faults: FaultSource | None = None,
        rng: random.Random | None = None,
        watchdog_s: float = BOARD_WATCHDOG_S,
    ) -> None:
        self._now = now
        self._rng = random.Random(DEFAULT_RNG_SEED) if rng is None else rng
        self._pwm = [PWM_STOP] * ESCS
        self._written_at: float | None = None
        self._frozen: bytes | None = None
        self._gate: FaultGate[bytes] = FaultGate(
            faults,
            "thruster board",
            lambda: b"" if self._last_block is None else self._last_block,
            self._rng,
        )
        self._last_block: bytes | None = None
        self.watchdog_s = watchdog_s
        self._stops = 0
        self.writes: list[tuple[float, int, bytes]] = []

    # ------------------------------------------------------------ observation

    @property
    def pwm(self) -> tuple[int, ...]:
        """The PWM each ESC receives now."""
        self._update()
        return tuple(self._pwm)

    @property
    def efforts(self) -> tuple[float, float]:
        """(left, right) efforts in [-1, 1] the two thrusters run at, for the world."""
        pwm = self.pwm
        return pwm_to_effort(pwm[0]), pwm_to_effort(pwm[1])

    @property
    def watchdog_stops(self) -> int:
        """How many times the firmware's watchdog stopped running motors, up to now."""
        self._update()
        return self._stops

    @property
    def running(self) -> bool:
        return any(p != PWM_STOP for p in self.pwm)

    def _update(self) -> None:
        written_at = self._written_at
        if written_at is None or self._now() - written_at < self.watchdog_s:
            return
        self._written_at = None
        if any(p != PWM_STOP for p in self._pwm):
            self._stops += 1
        self._pwm = [PWM_STOP] * ESCS

    # ------------------------------------------------------------ I2C

    def _fault(self) -> str | None:
        fault = self._gate.check(self._now())
        self._frozen = self._gate.frozen
        return fault

    def write(self, register: int, data: bytes) -> None:
        self._fault()
        self._update()
        landed = False
        for i, value in enumerate(data):
            esc = register + i - REG_PWM
            if 0 <= esc < ESCS:
                self._pwm[esc] = value
                landed = True
        if landed:
            self._written_at = self._now()
            self.writes.append((self._written_at, register, bytes(data)))

    def read(self, register: int, length: int) -> bytes:
        fault = self._fault()
        true = (
            sized_reply(bytes((FIRMWARE_VERSION,)), length)
            if register == REG_VERSION
            else bytes(length)
        )
        if fault == "stuck" and self._frozen is not None:
            return sized_reply(self._frozen, length)
        self._last_block = true
        if fault == "garbage":
            return self._rng.randbytes(length)
        return true
