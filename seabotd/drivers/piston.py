"""Piston board (PIC, firmware 0x08, address 0x38): codec, backend driver, frontend task.

The board regulates the piston to a set point counted in codewheel ticks from the "out"
end stop (tick 0: piston fully out, most buoyant). Every write is a register byte and a
value; the firmware ignores a bare register byte. With no write for 60 s its watchdog
drives the piston out, so the frontend rewrites the set point every `refresh_s`.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass
from typing import Literal

from seabotd.bus import Bus, Subscription
from seabotd.config import PistonConfig
from seabotd.drivers.i2c import HealthReporter, I2CBus, read_exact
from seabotd.errors import DeviceError, DeviceTimeout, ProtocolError
from seabotd.messages import PistonCommand, PistonState

# Writes: (register, value).
REG_RESET = 0x01
REG_MOTOR = 0x02
REG_TORQUE = 0x03
REG_LED = 0x04
REG_DEAD_BAND = 0x05
REG_ZERO_SHIFT_TIMEOUT = 0x07
REG_SETPOINT = 0x10
REG_MAX_SPEED = 0x12
REG_RESET_SPEED = 0x14
REG_RAMP = 0x15
REG_TORQUE_RELEASE_DELAY = 0xA0
REG_EMERGENCY = 0xB0
# Reads.
REG_STATE = 0x00
REG_VERSION = 0xC0

STATE_LENGTH = 6
FIRMWARE_VERSION = 0x08
SETPOINT_MAX = 0xFFFF
SAFE_STATE_TIMEOUT_S = 2.0
STARTUP_RETRY_S = 1.0

PistonMode = Literal["reset", "regulation", "emergency"]
_MODES: tuple[PistonMode, ...] = ("reset", "regulation", "emergency")
_MODE_BITS = {mode: i for i, mode in enumerate(_MODES)}
_log = logging.getLogger("seabotd.piston")

STATUS_SWITCH_OUT = 0x01
STATUS_SWITCH_IN = 0x02
STATUS_MODE_SHIFT = 2
STATUS_MOTOR_ON = 0x10
STATUS_ENABLED = 0x20


# ---------------------------------------------------------------- pure codec


@dataclass(frozen=True, slots=True)
class PistonBoardState:
    """The 6-byte block at 0x00.

    `motor_on` is the host's motor on/off flag (register 0x02); `enabled` is the H-bridge
    enable, set while the firmware drives or holds the motor. `speed` is the raw byte.
    """

    position_ticks: int
    switch_out: bool
    switch_in: bool
    mode: PistonMode
    motor_on: bool
    enabled: bool
    setpoint_ticks: int
    speed: int


def decode_state(block: bytes) -> PistonBoardState:
    """Position (int16 LE: the count goes below 0 past an unreferenced out stop), status,
    set point (uint16 LE), speed. Raises ProtocolError on a bad length or mode 3.
    """
    if len(block) != STATE_LENGTH:
        raise ProtocolError(f"piston state block is {len(block)} bytes, expected {STATE_LENGTH}")
    status = block[2]
    mode_bits = (status >> STATUS_MODE_SHIFT) & 0b11
    if mode_bits == 3:
        raise ProtocolError(f"piston status 0x{status:02x}: state 3 does not exist")
    position = block[0] | (block[1] << 8)
    if position & 0x8000:
        position -= 0x10000
    return PistonBoardState(
        position_ticks=position,
        switch_out=bool(status & STATUS_SWITCH_OUT),
        switch_in=bool(status & STATUS_SWITCH_IN),
        mode=_MODES[mode_bits],
        motor_on=bool(status & STATUS_MOTOR_ON),
        enabled=bool(status & STATUS_ENABLED),
        setpoint_ticks=block[3] | (block[4] << 8),
        speed=block[5],
    )


def encode_state(state: PistonBoardState) -> bytes:
    """Inverse of `decode_state`. Raises ValueError on a field out of its range."""
    if not -0x8000 <= state.position_ticks <= 0x7FFF:
        raise ValueError(f"position {state.position_ticks} does not fit int16")
    if not 0 <= state.setpoint_ticks <= SETPOINT_MAX:
        raise ValueError(f"set point {state.setpoint_ticks} does not fit uint16")
    if not 0 <= state.speed <= 0xFF:
        raise ValueError(f"speed {state.speed} does not fit a byte")
    status = (
        (STATUS_SWITCH_OUT if state.switch_out else 0)
        | (STATUS_SWITCH_IN if state.switch_in else 0)
        | (_MODE_BITS[state.mode] << STATUS_MODE_SHIFT)
        | (STATUS_MOTOR_ON if state.motor_on else 0)
        | (STATUS_ENABLED if state.enabled else 0)
    )
    position = state.position_ticks & 0xFFFF
    setpoint = state.setpoint_ticks
    return bytes(
        (position & 0xFF, position >> 8, status, setpoint & 0xFF, setpoint >> 8, state.speed)
    )


# ---------------------------------------------------------------- backend


class PistonBoard:
    """The board on an `I2CBus`.

    `exchange` (the 5 Hz set point write and state read) runs under one
    `asyncio.timeout(cfg.timeout_s)`; the one-off calls of the start sequence are bounded
    by its overall deadline (`cfg.reset_timeout_s`).
    """

    def __init__(self, i2c: I2CBus, cfg: PistonConfig) -> None:
        self._i2c = i2c
        self._address = cfg.address
        self._timeout_s = cfg.timeout_s

    async def version(self) -> int:
        return (await self._read(REG_VERSION, 1))[0]

    async def reset(self) -> None:
        """Run out to the end stop and zero the count; the board then regulates to 0."""
        await self._write(REG_RESET, b"\x01")

    async def motor(self, on: bool) -> None:
        await self._write(REG_MOTOR, b"\x01" if on else b"\x00")

    async def set_setpoint(self, ticks: int) -> None:
        if not 0 <= ticks <= SETPOINT_MAX:
            raise ValueError(f"piston set point {ticks} outside 0..{SETPOINT_MAX}")
        await self._write(REG_SETPOINT, ticks.to_bytes(2, "little"))

    async def emergency(self) -> None:
        """Drive out; the firmware leaves this mode only on a reset."""
        await self._write(REG_EMERGENCY, b"\x01")

    async def read_state(self) -> PistonBoardState:
        return decode_state(await self._read(REG_STATE, STATE_LENGTH))

    async def exchange(self, setpoint: int | None) -> PistonBoardState:
        """Write `setpoint` (unless None), then read the state, under one timeout."""
        try:
            async with asyncio.timeout(self._timeout_s):
                if setpoint is not None:
                    await self.set_setpoint(setpoint)
                return await self.read_state()
        except TimeoutError:
            raise DeviceTimeout(
                f"piston board at 0x{self._address:02x}: no answer within {self._timeout_s} s"
            ) from None

    async def _write(self, register: int, data: bytes) -> None:
        await self._i2c.write(self._address, register, data)

    async def _read(self, register: int, length: int) -> bytes:
        return await read_exact(self._i2c, self._address, register, length, "piston board")


# ---------------------------------------------------------------- frontend


def _clamp_setpoint(wanted: int) -> int:
    setpoint = min(max(wanted, 0), SETPOINT_MAX)
    if setpoint != wanted:
        _log.warning("piston: set point %d clamped to %d", wanted, setpoint)
    return setpoint


def _referenced(state: PistonBoardState) -> bool:
    return state.mode == "regulation" and state.position_ticks == 0 and state.switch_out


async def _start(board: PistonBoard, health: HealthReporter, cfg: PistonConfig) -> None:
    """Version check, motor on, reset, and wait for the board to be referenced at tick 0.

    DeviceErrors are retried; the whole start is bounded by `cfg.reset_timeout_s`. The
    watchdog is fed with set point 0 during the wait (a reset of the whole stroke takes
    about two minutes).
    """
    loop = asyncio.get_running_loop()
    deadline = loop.time() + cfg.reset_timeout_s
    try:
        async with asyncio.timeout_at(deadline):
            while True:
                try:
                    version = await board.version()
                    if version != FIRMWARE_VERSION:
                        _log.warning(
                            "piston board firmware 0x%02x, this driver knows 0x%02x",
                            version,
                            FIRMWARE_VERSION,
                        )
                    await board.motor(True)
                    await board.reset()
                    health.up(loop.time())
                    break
                except DeviceError as exc:
                    health.down(loop.time(), f"start: {exc}")
                await asyncio.sleep(STARTUP_RETRY_S)
            fed_at = loop.time()
            while True:
                await asyncio.sleep(cfg.period_s)
                try:
                    if loop.time() - fed_at >= cfg.refresh_s:
                        # A full-stroke reset outlasts the watchdog; 0 is what it would set.
                        await board.set_setpoint(0)
                        fed_at = loop.time()
                    state = await board.read_state()
                except DeviceError as exc:
                    health.down(loop.time(), f"reset: {exc}")
                    continue
                health.up(loop.time())
                if _referenced(state):
                    return
    except TimeoutError:
        raise DeviceTimeout(
            f"piston board did not finish its reset within {cfg.reset_timeout_s} s"
        ) from None


async def _safe_state(board: PistonBoard) -> None:
    """Piston out (set point 0) so the float surfaces; best effort, never raises DeviceError."""
    try:
        async with asyncio.timeout(SAFE_STATE_TIMEOUT_S):
            await board.set_setpoint(0)
    except (DeviceError, TimeoutError) as exc:
        _log.warning("piston: could not command the safe set point 0: %s", exc)


async def _wait_command(commands: Subscription[PistonCommand], period_s: float) -> None:
    """Wake on the next command (control runs at 5 Hz), or after 1.5 periods without one
    (so that a command arriving on time is never raced by the timeout)."""
    await commands.wait_message(1.5 * period_s)


async def run_piston(bus: Bus, i2c: I2CBus, cfg: PistonConfig, tick_volume_m3: float) -> None:
    """Drive the piston from the newest `PistonCommand` and publish `PistonState` forever.

    The set point is written when it changes and at least every `cfg.refresh_s`, which
    feeds the firmware watchdog. `volume_m3` is V_m of the paper (eq. 18): tick 0 is the
    piston fully out, so V_m = -ticks * tick volume. On exit the piston is sent out.
    """
    loop = asyncio.get_running_loop()
    board = PistonBoard(i2c, cfg)
    health = HealthReporter(bus, "piston", _log)
    commands = bus.subscribe(PistonCommand, maxsize=8)
    try:
        await _start(board, health, cfg)
        # Commands sent during the reset are not lost: the newest one is on the bus.
        latest = bus.latest(PistonCommand)
        wanted = 0 if latest is None else latest.setpoint_ticks
        setpoint = _clamp_setpoint(wanted)
        written: int | None = None
        written_at = -math.inf
        while True:
            pending = commands.drain()
            if pending and pending[-1].setpoint_ticks != wanted:
                wanted = pending[-1].setpoint_ticks
                setpoint = _clamp_setpoint(wanted)
            now = loop.time()
            try:
                write = setpoint != written or now - written_at >= cfg.refresh_s
                time_s = loop.time()
                state = await board.exchange(setpoint if write else None)
                if write:
                    written = setpoint
                    written_at = now
            except DeviceError as exc:
                health.down(now, str(exc))
            else:
                health.up(time_s)
                bus.publish(
                    PistonState(
                        time_s=time_s,
                        position_ticks=state.position_ticks,
                        volume_m3=-state.position_ticks * tick_volume_m3,
                        setpoint_ticks=state.setpoint_ticks,
                        switch_out=state.switch_out,
                        switch_in=state.switch_in,
                        mode=state.mode,
                        motor_on=state.motor_on,
                    )
                )
            await _wait_command(commands, cfg.period_s)
    finally:
        bus.unsubscribe(commands)
        await _safe_state(board)
