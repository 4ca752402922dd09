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
from collections import deque
from collections.abc import Coroutine
from typing import Any, Literal, TypeVar

from seabotd.bus import Bus, Subscription
from seabotd.config import PistonConfig
from seabotd.drivers.deadline import within
from seabotd.drivers.i2c import (
    HealthReporter,
    I2CBus,
    RecoveredReport,
    RetryingI2C,
    read_exact,
)
from seabotd.errors import DeviceError, DeviceTimeout, ProtocolError
from seabotd.immutable import immutable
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
_T = TypeVar("_T")

STATUS_SWITCH_OUT = 0x01
STATUS_SWITCH_IN = 0x02
STATUS_MODE_SHIFT = 2
STATUS_MOTOR_ON = 0x10
STATUS_ENABLED = 0x20


# ---------------------------------------------------------------- pure codec


@immutable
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


TRANSFER_ATTEMPTS = 3
"""A transfer of the exchange (the set point written, the state block read) or of the
emergency command that fails (NACK, bus error) is tried again at once, up to this many
times in all (`RetryingI2C`): each can be repeated, and a report lost is a piston the
estimator no longer knows. Not the reset (a second one would start its run out again)."""


class PistonBoard:
    """The board on an `I2CBus`.

    `exchange` (the 5 Hz set point write and state read) runs under one
    `asyncio.timeout(cfg.timeout_s)`; the one-off calls of the start sequence are bounded
    by its overall deadline (`cfg.reset_timeout_s`).
    """

    def __init__(self, i2c: I2CBus, cfg: PistonConfig) -> None:
        self._i2c = i2c
        self._retrying = RetryingI2C(i2c, TRANSFER_ATTEMPTS)
        self._address = cfg.address
        self._timeout_s = cfg.timeout_s

    @property
    def recovered(self) -> int:
        """Transfers of the exchange (or the emergency) that failed, then went through on
        a retry, since the start."""
        return self._retrying.recovered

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
        await self._retrying.write(self._address, REG_SETPOINT, ticks.to_bytes(2, "little"))

    async def emergency(self) -> None:
        """Drive out; the firmware leaves this mode only on a reset."""
        await self._retrying.write(self._address, REG_EMERGENCY, b"\x01")

    async def read_block(self) -> bytes:
        """The raw 6-byte state block (see `decode_state`)."""
        return await read_exact(
            self._retrying, self._address, REG_STATE, STATE_LENGTH, "piston board"
        )

    async def read_state(self) -> PistonBoardState:
        return decode_state(await self.read_block())

    async def exchange(self, setpoint: int | None) -> bytes:
        """Write `setpoint` (unless None), then read the raw state block, under one timeout."""
        return await self._timed(self._exchange(setpoint))

    async def command_emergency(self) -> None:
        """`emergency` under the exchange's timeout."""
        await self._timed(self.emergency())

    async def _exchange(self, setpoint: int | None) -> bytes:
        if setpoint is not None:
            await self.set_setpoint(setpoint)
        return await self.read_block()

    async def _timed(self, transfer: Coroutine[Any, Any, _T]) -> _T:
        try:
            return await within(transfer, self._timeout_s)
        except TimeoutError:
            raise DeviceTimeout(
                f"piston board at 0x{self._address:02x}: no answer within {self._timeout_s} s"
            ) from None

    async def _write(self, register: int, data: bytes) -> None:
        await self._i2c.write(self._address, register, data)

    async def _read(self, register: int, length: int) -> bytes:
        return await read_exact(self._i2c, self._address, register, length, "piston board")


# ---------------------------------------------------------------- frontend


MOTOR_SPEED_TICKS_S = 20.0
"""The piston's speed: `FloatConfig.piston_rate_max_m3_s` over the tick volume (a full
2400-tick stroke in two minutes)."""
JUMP_FACTOR = 4.0
"""Between two reads the count may not move more than this times `MOTOR_SPEED_TICKS_S`
(the mechanical limit, `piston_rate_mechanical_max_m3_s`, is 3.7 times it)."""
JUMP_SLACK_TICKS = 4
"""Added to the jump bound: rounding of the count, and reads not exactly on their slot."""
POSITION_MARGIN_TICKS = 50
SWITCHES = "switches: "
"""The start of a fault the end switches disagree with each other or with the count
(safety's `piston_switches` rule acts on it sooner than on other outages)."""
"""How far outside 0..stroke a count may read (switch travel, a few missed ticks)."""
SETTLED_TICKS = 5
"""Within this of its target the piston has arrived: the firmware no longer drives it."""
STUCK_TIMEOUT_S = 1.0
"""How long a frozen state block may go on contradicting the writes before it is stuck."""
RECENT_SETPOINTS = 8
"""Set points remembered to recognise a block from before the last writes."""
EMERGENCY_COMMAND = "emergency"
"""`PistonCommand.mode` of an emergency ascent: the board's emergency is commanded too."""


@immutable
class Verdict:
    """What to do with one state block.

    `state` is published (None: it is not); `fault` is the reason to report the board
    down, else `ok` reports it up, and neither leaves the health as it is (a suspicion
    still within its bound). `probe`: write a set point one tick off at the next
    exchange, to see whether the board still follows writes (a jam does, a stuck board
    does not).
    """

    state: PistonBoardState | None
    fault: str | None = None
    ok: bool = False
    probe: bool = False


class PistonMonitor:
    """Judges each state block read once the board is referenced. No I/O, no clock.

    Tell it every set point written (`wrote`), then `judge` the blocks read after:

    - garbage: a block that does not decode, a count outside the stroke (with
      `POSITION_MARGIN_TICKS`), both end switches at once or one closed mid-stroke
      (reported as `SWITCHES`), the reset mode, a set point
      echo that was never written, or a count that moved faster than `JUMP_FACTOR` times
      the motor's speed since the last accepted block. Not published.
    - stuck: the block still shows a set point from before the last write (the very
      same bytes, or the first block after a write) for more than `STUCK_TIMEOUT_S`,
      counted from when the piston should have been moving if it was. A board that
      should move but repeats itself for `STUCK_TIMEOUT_S` with nothing written is
      probed (`Verdict.probe`) to tell stuck from jammed. Not published until the bytes
      change.
    - jam: the count has not changed for more than `jam_timeout_s` while the piston is
      more than `SETTLED_TICKS` from its target (regulating) or off the out switch
      (emergency), motor on, and the board has echoed a write since the count froze.
      Published (the count is true); down until the count moves.
    """

    def __init__(
        self,
        stroke_ticks: int,
        jam_timeout_s: float,
        speed_ticks_s: float = MOTOR_SPEED_TICKS_S,
    ) -> None:
        self._stroke = stroke_ticks
        self._jam_timeout_s = jam_timeout_s
        self._speed = speed_ticks_s
        self._written: deque[int] = deque([0], maxlen=RECENT_SETPOINTS)  # a reset leaves 0
        self._block: bytes | None = None
        self._echo: int | None = None
        self._ref_t = -math.inf
        self._ref_pos: int | None = None
        self._trusted = True  # the reset's last block was
        self._candidate: tuple[float, int] | None = None
        self._pos: int | None = None
        self._pos_since = -math.inf
        self._move_since: float | None = None
        self._echo_at = -math.inf
        self._probed_for = math.nan
        self._stale_since: float | None = None
        self._stuck: str | None = None
        self._jam: tuple[int, str] | None = None

    def probe_value(self) -> int:
        """One tick off the set point, toward out."""
        setpoint = self._written[-1]
        return setpoint - 1 if setpoint > 0 else setpoint + 1

    def wrote(self, setpoint: int) -> None:
        if setpoint != self._written[-1]:
            self._written.append(setpoint)

    def judge(self, time_s: float, block: bytes) -> Verdict:
        identical = block == self._block
        self._block = block
        if self._stuck is not None:
            if identical:
                return Verdict(None, self._stuck)
            self._stuck = None
        try:
            state = decode_state(block)
        except ProtocolError as exc:
            return self._rejected(f"garbage: {exc}")
        wrong = self._implausible(time_s, state)
        if wrong:
            return self._rejected(wrong if wrong.startswith(SWITCHES) else f"implausible: {wrong}")
        expected = self._written[-1]
        echo = state.setpoint_ticks
        if echo != expected and not identical and echo not in self._written:
            return self._rejected(f"implausible: set point {echo} read, {expected} written")
        pos = state.position_ticks
        if not self._trusted:
            # After garbage, believe a block once the next one agrees with it.
            candidate, self._candidate = self._candidate, (time_s, pos)
            if candidate is None or not _agrees(*candidate, time_s, pos, self._speed):
                return Verdict(None)
            self._trusted = True
        previous_echo, self._echo = self._echo, echo
        still = self._still_since(time_s, state)
        if echo != expected:
            # A block from before the last write: the board is frozen, or late.
            if self._stale_since is None:
                self._stale_since = time_s
            since = self._stale_since if still is None else min(self._stale_since, still)
            if time_s - since > STUCK_TIMEOUT_S:
                self._stuck = (
                    f"stuck: the same state block for {time_s - since:.1f} s "
                    f"(set point {echo} read, {expected} written)"
                )
                self._stale_since = None
                return Verdict(None, self._stuck)
            return Verdict(None)
        self._stale_since = None
        if not identical and previous_echo != echo:
            self._echo_at = time_s  # it follows writes: what it says is fresh
        self._ref_t, self._ref_pos = time_s, pos
        if self._jam is not None and self._jam[0] != pos:
            self._jam = None
        if still is not None and self._jam is None:
            live = self._echo_at > self._pos_since
            if live and time_s - still > self._jam_timeout_s:
                self._jam = (
                    pos,
                    f"jam: position {pos} for {time_s - still:.1f} s, set point {echo}, "
                    f"mode {state.mode}",
                )
            elif not live and time_s - still > STUCK_TIMEOUT_S and self._probed_for != still:
                self._probed_for = still
                return Verdict(state, ok=True, probe=True)
        if self._jam is not None:
            return Verdict(state, self._jam[1])
        return Verdict(state, ok=True)

    def _implausible(self, time_s: float, state: PistonBoardState) -> str:
        pos = state.position_ticks
        lo, hi = -POSITION_MARGIN_TICKS, self._stroke + POSITION_MARGIN_TICKS
        if not lo <= pos <= hi:
            return f"position {pos} outside {lo}..{hi}"
        if state.switch_out and state.switch_in:
            return f"{SWITCHES}both end switches closed at {pos} ticks"
        if state.switch_in and pos < self._stroke - POSITION_MARGIN_TICKS:
            return f"{SWITCHES}the in switch closed at {pos} ticks, mid-stroke"
        if state.switch_out and pos > POSITION_MARGIN_TICKS:
            return f"{SWITCHES}the out switch closed at {pos} ticks, mid-stroke"
        if state.mode == "reset":
            return "reset mode, none was commanded"
        ref = self._ref_pos
        if ref is not None and not _agrees(self._ref_t, ref, time_s, pos, self._speed):
            return f"position {ref} then {pos} {time_s - self._ref_t:.1f} s later"
        return ""

    def _rejected(self, reason: str) -> Verdict:
        self._trusted = False
        self._candidate = None
        return Verdict(None, reason)

    def _should_move(self, state: PistonBoardState) -> bool:
        if not state.motor_on:
            return False
        if state.mode != "regulation":
            return not state.switch_out  # driving out to the switch
        gap = min(max(state.setpoint_ticks, 0), self._stroke) - state.position_ticks
        if gap > SETTLED_TICKS:
            return not state.switch_in
        if gap < -SETTLED_TICKS:
            return not state.switch_out
        return False

    def _still_since(self, time_s: float, state: PistonBoardState) -> float | None:
        """Since when the piston should be moving but its count has not changed."""
        pos = state.position_ticks
        if pos != self._pos:
            self._pos = pos
            self._pos_since = time_s
        if not self._should_move(state):
            self._move_since = None
            return None
        if self._move_since is None:
            self._move_since = time_s
        return max(self._pos_since, self._move_since)


def _agrees(
    t0: float, pos0: int, t: float, pos: int, speed_ticks_s: float = MOTOR_SPEED_TICKS_S
) -> bool:
    """Whether the motor can have moved the count from `pos0` at `t0` to `pos` at `t`."""
    return abs(pos - pos0) <= JUMP_FACTOR * speed_ticks_s * max(0.0, t - t0) + JUMP_SLACK_TICKS


def _clamp_setpoint(wanted: int) -> int:
    setpoint = min(max(wanted, 0), SETPOINT_MAX)
    if setpoint != wanted:
        _log.warning("piston: set point %d clamped to %d", wanted, setpoint)
    return setpoint


def _referenced(state: PistonBoardState) -> bool:
    return (
        state.mode == "regulation"
        and state.position_ticks == 0
        and state.switch_out
        and not state.switch_in
        and state.setpoint_ticks == 0
    )


def _implausible_unreferenced(state: PistonBoardState, stroke_ticks: int) -> str:
    """Before the reset ends the count starts wherever the piston was at power-up."""
    reach = stroke_ticks + POSITION_MARGIN_TICKS
    if not -reach <= state.position_ticks <= reach:
        return f"position {state.position_ticks} outside -{reach}..{reach}"
    if state.switch_out and state.switch_in:
        return "both end switches closed"
    if state.mode == "emergency":
        return "emergency mode, none was commanded"
    return ""


KEEP_REFERENCE = -1
"""`resume_ticks` for a board this daemon referenced itself (a mission after another)."""
RESUME_TOLERANCE_TICKS = 20
"""A board whose count is this close to the one saved before a restart kept its reference."""


async def _kept_reference(board: PistonBoard, resume_ticks: int) -> bool:
    """After a restart of the daemon under water: the board (which runs on its own) still
    counts from the reference of its last reset, where the state saved it. A board that
    was itself power-cycled counts from wherever it woke up and must be reset.
    `resume_ticks` < 0 (`KEEP_REFERENCE`): the daemon referenced the board itself and
    never stopped (a next mission): only its mode is checked (it moved meanwhile)."""
    try:
        state = await board.read_state()
    except DeviceError as exc:
        _log.warning("piston: cannot read the board to resume (%s): reset", exc)
        return False
    kept = (
        state.mode == "regulation"
        and not (state.switch_in and state.switch_out)
        and (resume_ticks < 0 or abs(state.position_ticks - resume_ticks) <= RESUME_TOLERANCE_TICKS)
    )
    if kept:
        _log.log(
            logging.INFO if resume_ticks < 0 else logging.WARNING,
            "piston: the board kept its reference (%d ticks): no reset",
            state.position_ticks,
        )
    else:
        _log.warning(
            "piston: the board counts %d ticks (mode %s), %d were saved: reset",
            state.position_ticks,
            state.mode,
            resume_ticks,
        )
    return kept


async def _start(
    board: PistonBoard,
    health: HealthReporter,
    cfg: PistonConfig,
    stroke_ticks: int,
    resume_ticks: int | None = None,
) -> None:
    """Version check, motor on, reset, and wait for the board to be referenced at tick 0.

    DeviceErrors are retried. The board is up again after implausible blocks once a
    plausible one agrees with the one read before it (garbage does not), or once it is
    referenced (mode, count, switches and set point: garbage never looks like it); the
    whole start is bounded by `cfg.reset_timeout_s`. The watchdog is fed with set point 0
    during the wait (a reset of the whole stroke takes about two minutes).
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
                    if resume_ticks is not None and await _kept_reference(board, resume_ticks):
                        health.up(loop.time())
                        return
                    resume_ticks = None
                    await board.reset()
                    health.up(loop.time())
                    break
                except DeviceError as exc:
                    health.down(loop.time(), f"start: {exc}")
                await asyncio.sleep(STARTUP_RETRY_S)
            fed_at = loop.time()
            last: tuple[float, int] | None = None
            while True:
                await asyncio.sleep(cfg.period_s)
                previous, last = last, None
                try:
                    if loop.time() - fed_at >= cfg.refresh_s:
                        # A full-stroke reset outlasts the watchdog; 0 is what it would set.
                        await board.set_setpoint(0)
                        fed_at = loop.time()
                    time_s = loop.time()
                    state = await board.read_state()
                except ProtocolError as exc:
                    health.down(loop.time(), f"garbage during the reset: {exc}")
                    continue
                except DeviceError as exc:
                    health.down(loop.time(), f"reset: {exc}")
                    continue
                wrong = _implausible_unreferenced(state, stroke_ticks)
                if wrong:
                    health.down(time_s, f"implausible during the reset: {wrong}")
                    continue
                last = (time_s, state.position_ticks)
                if _referenced(state):
                    # Garbage is too unlikely to look like it (the count is zeroed here,
                    # so it need not agree with the block before).
                    health.up(time_s)
                    return
                if previous is not None and _agrees(*previous, *last):
                    health.up(time_s)
    except TimeoutError:
        raise PistonNotReady(
            f"piston board did not finish its reset within {cfg.reset_timeout_s} s"
        ) from None


class PistonNotReady(DeviceTimeout):
    """The board did not start (version, motor, reset) within `reset_timeout_s`: the
    float cannot be driven, and the run ends as a failed mission."""


SAFE_STATE: list[str] = []
"""What the last piston task's end did: ["sent out"], or ["not sent out (why)"]; empty
when no piston task ended. The command line's last line says it, not assumes it."""


async def _safe_state(board: PistonBoard) -> None:
    """Piston out (set point 0) so the float surfaces; best effort, never raises DeviceError."""
    try:
        async with asyncio.timeout(SAFE_STATE_TIMEOUT_S):
            await board.set_setpoint(0)
    except (DeviceError, TimeoutError) as exc:
        _log.warning("piston: could not command the safe set point 0: %s", exc)
        SAFE_STATE[:] = [f"not sent out ({exc or type(exc).__name__})"]
        return
    except asyncio.CancelledError:
        SAFE_STATE[:] = ["not sent out (a second stop signal cut it short)"]
        raise
    SAFE_STATE[:] = ["sent out"]
    _log.info("piston: set point 0 sent at the end of the run (out: the float surfaces)")


async def _wait_command(commands: Subscription[PistonCommand], period_s: float) -> None:
    """Wake on the next command (control runs at 5 Hz), or after 1.5 periods without one
    (so that a command arriving on time is never raced by the timeout)."""
    await commands.wait_message(1.5 * period_s)


async def run_piston(
    bus: Bus,
    i2c: I2CBus,
    cfg: PistonConfig,
    tick_volume_m3: float,
    *,
    stroke_ticks: int = 2400,
    resume_ticks: int | None = None,
) -> None:
    """Drive the piston from the newest `PistonCommand` and publish `PistonState` forever.

    The set point is written when it changes and at least every `cfg.refresh_s`, which
    feeds the firmware watchdog, but only while commands keep coming (within
    `cfg.command_stale_s`): if the control loop stalls, the board's own watchdog
    drives the piston out, as it would if the whole Pi hung. A command of mode
    "emergency" also commands the board's emergency (it drives out until a reset) once,
    and set point 0. `volume_m3` is V_m of the paper (eq. 18): tick 0 is the piston
    fully out, so V_m = -ticks * tick volume.
    Each block is judged by a `PistonMonitor` (`stroke_ticks`: `FloatConfig`'s): garbage
    and stuck blocks are not published, a jam is; each fault is reported through
    `DeviceHealth` once down and once back. On exit the piston is sent out.
    `resume_ticks` (a restart under water, `seabotd.state`): the count saved before it;
    a board that still counts there is not reset (a reset drives the piston out).
    """
    loop = asyncio.get_running_loop()
    board = PistonBoard(i2c, cfg)
    health = HealthReporter(bus, "piston", _log)
    retries = RecoveredReport(_log, "piston board")
    commands = bus.subscribe(PistonCommand, maxsize=8)
    try:
        await _start(board, health, cfg, stroke_ticks, resume_ticks)
        # Commands sent during the reset are not lost: the newest one is on the bus.
        latest = bus.latest(PistonCommand)
        commanded_at = loop.time() if latest is None else latest.time_s
        stale_logged = False
        wanted = 0 if latest is None else latest.setpoint_ticks
        emergency = latest is not None and latest.mode == EMERGENCY_COMMAND
        setpoint = _clamp_setpoint(wanted)
        monitor = PistonMonitor(stroke_ticks, cfg.jam_timeout_s)
        written: int | None = None
        written_at = -math.inf
        emergency_sent = False
        probe = False
        while True:
            pending = commands.drain()
            if pending:
                commanded_at = pending[-1].time_s
                emergency = pending[-1].mode == EMERGENCY_COMMAND
                if pending[-1].setpoint_ticks != wanted:
                    wanted = pending[-1].setpoint_ticks
                    setpoint = _clamp_setpoint(wanted)
            if not emergency:
                emergency_sent = False
            if probe:  # one exchange one tick off: does the board still follow writes?
                value = monitor.probe_value()
                probe = False
            else:
                value = 0 if emergency else setpoint
            now = loop.time()
            try:
                if emergency and not emergency_sent:
                    await board.command_emergency()
                    emergency_sent = True
                    _log.warning("piston: emergency commanded, the board drives out")
                # The set point is refreshed only while control keeps commanding: a
                # stalled control loop must let the firmware watchdog surface the float.
                alive = now - commanded_at <= cfg.command_stale_s
                write = alive and (value != written or now - written_at >= cfg.refresh_s)
                if not alive and not stale_logged:
                    _log.error(
                        "piston: no command for %.0f s: the set point is no longer refreshed, "
                        "the board's watchdog will drive the piston out",
                        now - commanded_at,
                    )
                stale_logged = not alive
                block = await board.exchange(value if write else None)
                # The block is the board's state when it was read, the exchange's last
                # transfer: stamp it then (at --speed F the loop clock runs F times
                # faster than the code, and a stamp taken before the write drifts).
                time_s = loop.time()
                if write:
                    written = value
                    written_at = now
                    monitor.wrote(value)
            except ProtocolError as exc:
                health.down(now, f"garbage: {exc}")
            except DeviceError as exc:
                health.down(now, str(exc))
            else:
                retries.update(time_s, board.recovered)
                verdict = monitor.judge(time_s, block)
                probe = verdict.probe
                if verdict.fault is not None:
                    health.down(time_s, verdict.fault)
                elif verdict.ok:
                    health.up(time_s)
                state = verdict.state
                if state is not None:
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
