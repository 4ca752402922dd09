"""Thruster board (PIC, firmware 0x05, address 0x20): codec, backend driver, frontend task.

One write of 3 bytes at register 0x00 sets the PWM of the three ESCs, in 10 us steps:
110..190, 150 = stop. We drive two thrusters (left, right; differential steering) and
always write 150 to the third. The firmware stops the motors after 3 s without a
command, so the frontend rewrites an active command every `refresh_s`. The thrusters are
used at the surface only, and every exit of the frontend commands them stopped.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Awaitable

from seabotd.bus import Bus
from seabotd.config import ThrustersConfig
from seabotd.drivers.i2c import HealthReporter, I2CBus
from seabotd.errors import DeviceError, DeviceTimeout
from seabotd.messages import ThrusterCommand

REG_PWM = 0x00
ESCS = 3
PWM_STOP = 150
PWM_MIN = 110
PWM_MAX = 190
PWM_SPAN = 40
"""PWM steps from stop to full effort."""
FIRMWARE_VERSION = 0x05
BOARD_WATCHDOG_S = 3.0
"""The firmware stops the motors after this long without a command."""
STOP = bytes((PWM_STOP,) * ESCS)
SAFE_STATE_TIMEOUT_S = 0.5
RETRY_S = 0.2
"""After a failed write, the next attempt comes this soon (well inside the watchdog)."""
_SLACK_S = 1e-3
"""A refresh this close to due is due: the wake-up timer and the loop clock may differ by
a rounding error, and a wait of a few ulps would never move a virtual clock."""

_log = logging.getLogger("seabotd.thrusters")


# ---------------------------------------------------------------- pure codec


def effort_to_pwm(effort: float) -> int:
    """Effort in [-1, 1] -> PWM byte: 150 + round(40 * effort), clamped to 110..190.

    A non-finite effort (NaN, +-inf) is a bug upstream: it gives 150 (stop).
    """
    if not math.isfinite(effort):
        return PWM_STOP
    effort = min(max(effort, -1.0), 1.0)
    return min(max(PWM_STOP + round(PWM_SPAN * effort), PWM_MIN), PWM_MAX)


def pwm_to_effort(pwm: int) -> float:
    """Inverse of `effort_to_pwm`, clamped to [-1, 1]."""
    return min(max((pwm - PWM_STOP) / PWM_SPAN, -1.0), 1.0)


def encode_command(left: float, right: float) -> bytes:
    """The 3 bytes at 0x00: left ESC, right ESC, 150 for the unused third."""
    return bytes((effort_to_pwm(left), effort_to_pwm(right), PWM_STOP))


# ---------------------------------------------------------------- backend


class ThrusterBoard:
    """The board on an `I2CBus`; each write is bounded by `asyncio.timeout(timeout_s)`."""

    def __init__(self, i2c: I2CBus, cfg: ThrustersConfig) -> None:
        self._i2c = i2c
        self._address = cfg.address
        self._timeout_s = cfg.timeout_s

    async def write_pwm(self, block: bytes, timeout_s: float | None = None) -> None:
        """Write the raw 3-byte PWM block. Raises ValueError on a bad length or value."""
        if len(block) != ESCS or not all(PWM_MIN <= b <= PWM_MAX for b in block):
            raise ValueError(f"thruster PWM block {block.hex()} is not 3 bytes in 110..190")
        await self._timed(
            self._i2c.write(self._address, REG_PWM, block),
            self._timeout_s if timeout_s is None else timeout_s,
        )

    async def command(self, left: float, right: float) -> None:
        await self.write_pwm(encode_command(left, right))

    async def stop(self, timeout_s: float | None = None) -> None:
        await self.write_pwm(STOP, timeout_s)

    async def _timed(self, transfer: Awaitable[None], timeout_s: float) -> None:
        try:
            async with asyncio.timeout(timeout_s):
                await transfer
        except TimeoutError:
            raise DeviceTimeout(
                f"thruster board at 0x{self._address:02x}: no answer within {timeout_s} s"
            ) from None


# ---------------------------------------------------------------- frontend


async def _safe_stop(board: ThrusterBoard) -> None:
    """Stop every ESC; best effort under a short timeout, never raises an Exception."""
    try:
        await board.stop(SAFE_STATE_TIMEOUT_S)
    except Exception as exc:  # the exit path must not raise over the original error
        _log.warning("thrusters: could not command stop on exit: %s", exc)


async def run_thrusters(bus: Bus, i2c: I2CBus, cfg: ThrustersConfig) -> None:
    """Follow the newest `ThrusterCommand` forever; stop the thrusters on every exit.

    Starts by writing stop (or the newest command already on the bus). A command is
    written when it changes; a non-zero one is rewritten every `cfg.refresh_s` (the
    board stops after 3 s without a write) while commands keep coming (within
    `cfg.command_stale_s`; then stop is written), a zero one (stop) is written once. A failed
    write reports the board down and is retried after `RETRY_S`; the next success
    reports it up. On exit (cancellation or error) stop is written, best effort.
    """
    loop = asyncio.get_running_loop()
    board = ThrusterBoard(i2c, cfg)
    health = HealthReporter(bus, "thrusters", _log)
    commands = bus.subscribe(ThrusterCommand, maxsize=8)
    try:
        latest = bus.latest(ThrusterCommand)
        wanted = STOP if latest is None else encode_command(latest.left, latest.right)
        commanded_at = loop.time() if latest is None else latest.time_s
        written: bytes | None = None
        written_at = -math.inf
        while True:
            pending = commands.drain()
            if pending:
                wanted = encode_command(pending[-1].left, pending[-1].right)
                commanded_at = pending[-1].time_s
            now = loop.time()
            if wanted != STOP and now - commanded_at > cfg.command_stale_s:
                # Whoever commanded them stopped: the board is no longer fed, stop it.
                _log.error("thrusters: no command for %.1f s: stopped", now - commanded_at)
                wanted = STOP
            due = written_at + cfg.refresh_s - _SLACK_S
            if wanted != written or (wanted != STOP and now >= due):
                try:
                    await board.write_pwm(wanted)
                except DeviceError as exc:
                    health.down(now, str(exc))
                    written = None
                else:
                    health.up(now)
                    written = wanted
                    written_at = now
            if written is None:
                timeout_s: float | None = RETRY_S
            elif written != STOP:
                timeout_s = max(_SLACK_S, written_at + cfg.refresh_s - loop.time())
            else:
                timeout_s = None
            await commands.wait_message(timeout_s)
    finally:
        bus.unsubscribe(commands)
        await _safe_stop(board)
