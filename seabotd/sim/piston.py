"""Byte-exact emulator of the piston board (firmware 0x08), moved by the physics sub-steps.

The physical piston position `position_exact` is in ticks from the "out" end stop, which
is what buoyancy depends on. The board's count is relative to where it was at power-up
(the PIC starts counting at 0 wherever the piston is) until a reset runs the piston out
to the end stop and zeroes it. The emulator follows the firmware's I2C handling: a write
is a register byte and values for consecutive registers, a bare register byte is ignored
(and does not feed the watchdog), and unknown registers read as 0.

Faults happen where they would on a float: "nack" (the board does not acknowledge),
"garbage" (noise on the bus: every read returns random bytes; writes still land),
"stuck" (the firmware keeps answering the state block of when the fault began while the
motor keeps obeying writes underneath), "jam" (the mechanism is blocked: the motor is
driven but the piston does not move, which the state block reports truthfully) and
"intermittent" (each transfer NACKed with its probability: a flaky connector).
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import replace

from seabotd.drivers.piston import (
    FIRMWARE_VERSION,
    REG_DEAD_BAND,
    REG_EMERGENCY,
    REG_LED,
    REG_MAX_SPEED,
    REG_MOTOR,
    REG_RAMP,
    REG_RESET,
    REG_RESET_SPEED,
    REG_SETPOINT,
    REG_STATE,
    REG_TORQUE,
    REG_TORQUE_RELEASE_DELAY,
    REG_VERSION,
    REG_ZERO_SHIFT_TIMEOUT,
    PistonBoardState,
    PistonMode,
    encode_state,
)
from seabotd.sim.faults import FaultGate, FaultKind, FaultSchedule
from seabotd.sim.i2c import I2CDevice, sized_reply

_SETTINGS = frozenset(
    (
        REG_TORQUE,
        REG_LED,
        REG_DEAD_BAND,
        REG_ZERO_SHIFT_TIMEOUT,
        REG_MAX_SPEED,
        REG_RESET_SPEED,
        REG_RAMP,
        REG_TORQUE_RELEASE_DELAY,
    )
)
_SWITCH_MARGIN_TICKS = 0.5
DEFAULT_RNG_SEED = 0x38
"""Seed of the garbage generator when no `rng` is given (the board's address)."""

WRONG_FIRMWARE = FIRMWARE_VERSION - 1
"""What the version register answers under an "identity" fault (an older board)."""


class PistonBoardEmulator(I2CDevice):
    """The piston board on an `EmulatedI2CBus`; call `advance(dt)` from the physics.

    After power-up the board regulates at its count, unreferenced. 0x01 enters reset: drive
    out at speed to the out switch, zero the count, regulate to set point 0. 0xB0 drives
    out until the next reset. With no write for more than `watchdog_s` the board drives
    out in emergency mode too, and the next set point write returns it to regulation.

    Faults, checked at every transfer (and, for "jam", at every `advance`): "nack" NACKs
    every transfer, "intermittent" each one with its probability (drawn from `rng`);
    "garbage" makes every read return bytes from `rng` (seeded with
    `DEFAULT_RNG_SEED` when None); "stuck" makes 0x00 return the block of the fault's first
    transfer, taken before that transfer acts, while writes are still obeyed; "jam" keeps
    the piston where it is although the firmware drives the motor (H-bridge enabled, speed
    byte as when moving, and `motor_time_s` runs: a stalled motor draws current).
    """

    __slots__ = (
        "_faults",
        "_frozen",
        "_gate",
        "_mode",
        "_motor_on",
        "_moving",
        "_now",
        "_offset",
        "_rng",
        "_setpoint",
        "_since_write_s",
        "_speed",
        "_stroke",
        "_watchdog_emergency",
        "_watchdog_s",
        "motor_time_s",
        "position_exact",
        "settings",
    )

    def __init__(
        self,
        now: Callable[[], float],
        faults: FaultSchedule,
        speed_ticks_s: float,
        stroke_ticks: int = 2400,
        watchdog_s: float = 60.0,
        start_ticks: float | None = None,
        rng: random.Random | None = None,
    ) -> None:
        if speed_ticks_s <= 0:
            raise ValueError("speed_ticks_s must be positive")
        if stroke_ticks <= 0:
            raise ValueError("stroke_ticks must be positive")
        self._now = now
        self._faults = faults
        self._speed = float(speed_ticks_s)
        self._stroke = float(stroke_ticks)
        self._watchdog_s = watchdog_s
        self._rng = random.Random(DEFAULT_RNG_SEED) if rng is None else rng
        self._frozen: bytes | None = None
        self._gate: FaultGate[bytes] = FaultGate(
            faults, "piston board", lambda: encode_state(self.state()), self._rng
        )
        start = min(max(0.0 if start_ticks is None else float(start_ticks), 0.0), self._stroke)
        self.position_exact = start
        self.motor_time_s = 0.0
        self.settings: dict[int, int] = {}
        self._offset = start
        self._mode: PistonMode = "regulation"
        self._setpoint = 0
        self._motor_on = True
        self._moving = False
        self._since_write_s = 0.0
        self._watchdog_emergency = False

    def checkpoint(self) -> dict[str, float]:
        """What the board keeps through a restart of the Pi (it runs on its own)."""
        return {
            "position_ticks": self.position_exact,
            "offset_ticks": self._offset,
            "setpoint_ticks": float(self._setpoint),
            "motor_time_s": self.motor_time_s,
        }

    def restore(self, saved: dict[str, float]) -> None:
        self.position_exact = min(max(float(saved["position_ticks"]), 0.0), self._stroke)
        self._offset = float(saved["offset_ticks"])
        self._setpoint = int(saved["setpoint_ticks"])
        self.motor_time_s = float(saved["motor_time_s"])

    # ------------------------------------------------------------ observation

    @property
    def mode(self) -> PistonMode:
        return self._mode

    @property
    def setpoint_ticks(self) -> int:
        return self._setpoint

    @property
    def motor_on(self) -> bool:
        return self._motor_on

    @property
    def referenced(self) -> bool:
        """True once a reset zeroed the count at the out switch."""
        return self._offset == 0.0

    def state(self) -> PistonBoardState:
        """What the 0x00 block reports now."""
        pos = self.position_exact
        moving = self._moving
        return PistonBoardState(
            position_ticks=round(pos - self._offset),
            switch_out=pos <= _SWITCH_MARGIN_TICKS,
            switch_in=pos >= self._stroke - _SWITCH_MARGIN_TICKS,
            mode=self._mode,
            motor_on=self._motor_on,
            enabled=moving,
            setpoint_ticks=self._setpoint,
            speed=min(255, round(self._speed)) if moving else 0,
        )

    # ------------------------------------------------------------ physics

    def advance(self, dt: float) -> None:
        """Let `dt` seconds pass: watchdog, then motion at speed toward the target."""
        if dt <= 0.0:
            return
        jammed = bool(self._faults) and self._faults.active(self._now()) == "jam"
        self._since_write_s += dt
        mode = self._mode
        if self._since_write_s > self._watchdog_s:
            # Like the firmware's, the watchdog restarts when it fires; it only matters
            # while regulating (a reset or an emergency already drives out).
            self._since_write_s = 0.0
            if mode == "regulation":
                mode = self._mode = "emergency"
                self._watchdog_emergency = True
        pos = self.position_exact
        if mode == "regulation":
            target = min(max(self._setpoint + self._offset, 0.0), self._stroke)
        else:
            target = 0.0
        moving = False
        if self._motor_on and pos != target and jammed:
            # Driven, blocked: the firmware does not know, the count does not change.
            self.motor_time_s += dt
            moving = True
        elif self._motor_on and pos != target:
            speed = self._speed
            gap = target - pos
            step = speed * dt
            if abs(gap) <= step:
                pos = target
                self.motor_time_s += abs(gap) / speed
            else:
                pos += step if gap > 0.0 else -step
                self.motor_time_s += dt
            self.position_exact = pos
            moving = True
        self._moving = moving
        if mode == "reset" and pos <= 0.0:
            self._offset = 0.0
            self._setpoint = 0
            self._mode = "regulation"

    # ------------------------------------------------------------ I2C

    def _fault(self) -> FaultKind | None:
        """The fault of this transfer; NACKs it, or freezes the state block at a "stuck"."""
        if not self._faults:
            return None
        fault = self._gate.check(self._now())
        self._frozen = self._gate.frozen
        return fault

    def write(self, register: int, data: bytes) -> None:
        self._fault()
        if not data:
            return
        n = len(data)
        i = 0
        while i < n:
            reg = register + i
            value = data[i]
            if reg == REG_SETPOINT:
                if i + 1 < n:
                    self._setpoint = value | (data[i + 1] << 8)
                    i += 1
                    if self._watchdog_emergency:
                        self._watchdog_emergency = False
                        self._mode = "regulation"
            elif reg == REG_RESET:
                self._mode = "reset"
                self._watchdog_emergency = False
            elif reg == REG_MOTOR:
                self._motor_on = value != 0
            elif reg == REG_EMERGENCY:
                self._mode = "emergency"
                self._watchdog_emergency = False
            elif reg in _SETTINGS:
                self.settings[reg] = value
            i += 1
        self._since_write_s = 0.0

    def read(self, register: int, length: int) -> bytes:
        fault = self._fault()
        if fault == "garbage":
            return self._rng.randbytes(length)
        if register == REG_STATE:
            if self._frozen is not None:
                return sized_reply(self._frozen, length)
            state = self.state()
            if fault == "switch_in":  # the in reed switch stuck closed (a magnet, a short)
                state = replace(state, switch_in=True)
            return sized_reply(encode_state(state), length)
        if register == REG_VERSION:
            # 0xC1 is the firmware's "initialising" flag, 0 once it runs.
            version = WRONG_FIRMWARE if fault == "identity" else FIRMWARE_VERSION
            return sized_reply(bytes((version, 0)), length)
        return bytes(length)
