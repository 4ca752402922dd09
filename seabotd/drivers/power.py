"""Power board (PIC, firmware 0x09, address 0x39): codec, backend driver, frontend task.

Reads: the four battery pack voltages at 0x00..0x07 (10-bit counts, little-endian pairs,
`VOLTAGE_LSB_V` volts per count), 0x08 the LED flash state, 0x09 the power state, 0xC0
the firmware version. Writes are a register byte and a value (consecutive registers for
more bytes): 0x00 power state (1 on, 2 sleep after the delay), 0x01 LED flash on/off,
0x02 flash count, 0x03..0x05 wake-up countdown hours/minutes/seconds, 0x06 seconds
before the power cut, 0x07 watchdog minutes.

The board's watchdog power-cycles the Pi when nothing has read it for its set time
(default 60 min). Reading the board is what feeds it, so the frontend reads only while
the daemon's caller says the control and safety loops are alive: a hung daemon gets
power-cycled.
"""

from __future__ import annotations

import asyncio
import bisect
import logging
import math
from collections.abc import Awaitable, Callable, Sequence
from datetime import datetime
from typing import TypeVar

from seabotd.bus import Bus
from seabotd.config import PowerConfig
from seabotd.drivers.frontend import SensorFrontend
from seabotd.drivers.i2c import I2CBus, RecoveredReport, RetryingI2C, read_exact
from seabotd.errors import DeviceTimeout, ProtocolError
from seabotd.messages import BatteryState, SafetyStatus

# Reads.
REG_VOLTAGES = 0x00
REG_FLASH_STATE = 0x08
REG_STATE = 0x09
REG_VERSION = 0xC0
# Writes: (register, value).
REG_POWER = 0x00
REG_FLASH_LED = 0x01
REG_FLASH_COUNT = 0x02
REG_WAKEUP_HOURS = 0x03
REG_WAKEUP_MINUTES = 0x04
REG_WAKEUP_SECONDS = 0x05
REG_CUT_DELAY = 0x06
REG_WATCHDOG = 0x07

POWER_ON = 1
POWER_SLEEP = 2

FIRMWARE_VERSION = 0x09
PACKS = 4
VOLTAGES_LENGTH = 2 * PACKS
VOLTAGE_LSB_V = 0.015625
"""Volts per count of the board's 10-bit voltage readings (1/64 V)."""
RAW_MAX = 0x3FF
WAKEUP_HOURS_MAX = 0xFF
WAKEUP_MAX_S = WAKEUP_HOURS_MAX * 3600 + 59 * 60 + 59
CUT_DELAY_MAX_S = 0xFF
WATCHDOG_MIN_MAX = 0xFF
FLASH_COUNT_MAX = 0xFF

PACK_MAX_PER_CELL_V = 13.0 / 3
"""Above this per cell (13.0 V for a 3-cell pack) a reading is not a LiPo pack."""
PACK_MIN_PER_CELL_V = 6.0 / 3
"""Below this per cell (6 V for 3 cells) a reading is not a pack that still powers us."""

_log = logging.getLogger("seabotd.power")
_T = TypeVar("_T")

# ---------------------------------------------------------------- pure codec

LIPO_OCV_CURVE: tuple[tuple[float, float], ...] = (
    (3.30, 0.00),
    (3.50, 0.10),
    (3.60, 0.25),
    (3.70, 0.50),
    (3.80, 0.65),
    (3.90, 0.75),
    (4.00, 0.85),
    (4.10, 0.95),
    (4.20, 1.00),
)
"""LiPo open-circuit voltage per cell (V) -> state of charge (0..1), interpolated linearly.

Anchored on the project's figures: 4.2 V full, 3.7 V nominal at about 50 %, 3.3 V empty;
the points in between are a smooth, monotonic guess (steep below 3.6 V, flat around the
nominal), not a calibration of our packs. It is valid for a pack at rest: under load the
voltage sags and the estimate reads low (the safe side).
"""
_CURVE_V = tuple(v for v, _ in LIPO_OCV_CURVE)
_CURVE_SOC = tuple(s for _, s in LIPO_OCV_CURVE)


def decode_voltages(block: bytes) -> tuple[float, float, float, float]:
    """The 8-byte block at 0x00: four 10-bit little-endian counts -> volts.

    Raises ProtocolError on a bad length or a count above 10 bits (bus noise).
    """
    if len(block) != VOLTAGES_LENGTH:
        raise ProtocolError(
            f"power voltage block is {len(block)} bytes, expected {VOLTAGES_LENGTH}"
        )
    raws = [block[2 * i] | (block[2 * i + 1] << 8) for i in range(PACKS)]
    for i, raw in enumerate(raws):
        if raw > RAW_MAX:
            raise ProtocolError(f"power pack {i + 1} count 0x{raw:04x} exceeds 10 bits")
    return (
        raws[0] * VOLTAGE_LSB_V,
        raws[1] * VOLTAGE_LSB_V,
        raws[2] * VOLTAGE_LSB_V,
        raws[3] * VOLTAGE_LSB_V,
    )


def encode_voltages(volts: Sequence[float]) -> bytes:
    """Inverse of `decode_voltages` (rounded to the nearest count, clamped to 0..1023)."""
    if len(volts) != PACKS:
        raise ValueError(f"{len(volts)} voltages, expected {PACKS}")
    out = bytearray()
    for v in volts:
        raw = 0 if not math.isfinite(v) else min(max(round(v / VOLTAGE_LSB_V), 0), RAW_MAX)
        out += raw.to_bytes(2, "little")
    return bytes(out)


def encode_wakeup(seconds: int) -> bytes:
    """The wake-up countdown for 0x03..0x05: (hours, minutes, seconds) bytes.

    Raises ValueError unless 0 <= seconds <= 255 h 59 min 59 s (hours fit a byte).
    """
    if isinstance(seconds, bool) or not isinstance(seconds, int):
        raise ValueError(f"wake-up countdown must be whole seconds, got {seconds!r}")
    if not 0 <= seconds <= WAKEUP_MAX_S:
        raise ValueError(f"wake-up countdown {seconds} s outside 0..{WAKEUP_MAX_S} s")
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return bytes((hours, minutes, secs))


def decode_wakeup(data: bytes) -> int:
    """Inverse of `encode_wakeup`. Raises ValueError on minutes or seconds above 59."""
    if len(data) != 3:
        raise ValueError(f"wake-up countdown is 3 bytes, got {len(data)}")
    hours, minutes, secs = data
    if minutes > 59 or secs > 59:
        raise ValueError(f"wake-up countdown {hours}:{minutes}:{secs} is not h:m:s")
    return hours * 3600 + minutes * 60 + secs


def soc_from_cell_voltage(cell_v: float) -> float:
    """State of charge 0..1 of a LiPo cell at rest (`LIPO_OCV_CURVE`), clamped at the ends."""
    if not math.isfinite(cell_v):
        raise ValueError(f"cell voltage {cell_v} is not finite")
    if cell_v <= _CURVE_V[0]:
        return 0.0
    if cell_v >= _CURVE_V[-1]:
        return 1.0
    i = bisect.bisect_right(_CURVE_V, cell_v)
    v0, v1 = _CURVE_V[i - 1], _CURVE_V[i]
    s0, s1 = _CURVE_SOC[i - 1], _CURVE_SOC[i]
    return s0 + (s1 - s0) * (cell_v - v0) / (v1 - v0)


def cell_voltage_from_soc(soc: float) -> float:
    """Inverse of `soc_from_cell_voltage` (soc clamped to 0..1)."""
    if not math.isfinite(soc):
        raise ValueError(f"state of charge {soc} is not finite")
    soc = min(max(soc, 0.0), 1.0)
    i = bisect.bisect_left(_CURVE_SOC, soc)
    if i == 0:
        return _CURVE_V[0]
    v0, v1 = _CURVE_V[i - 1], _CURVE_V[i]
    s0, s1 = _CURVE_SOC[i - 1], _CURVE_SOC[i]
    return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)


def remaining_energy_wh(lowest_pack_v: float, cells: int, capacity_wh: float) -> float:
    """Energy left, from the lowest pack's voltage: its state of charge times the capacity.

    Judging every pack by the weakest is the conservative estimate. Raises ValueError on
    `cells` < 1, a negative capacity, or a non-finite voltage.
    """
    if cells < 1:
        raise ValueError(f"cells must be at least 1, got {cells}")
    if not capacity_wh >= 0.0:
        raise ValueError(f"capacity {capacity_wh} Wh must be >= 0")
    return capacity_wh * soc_from_cell_voltage(lowest_pack_v / cells)


def implausible_voltages(volts: Sequence[float], cells: int) -> str | None:
    """Why these pack voltages cannot be true (`PACK_MIN/MAX_PER_CELL_V`), or None."""
    low = PACK_MIN_PER_CELL_V * cells
    high = PACK_MAX_PER_CELL_V * cells
    for i, v in enumerate(volts):
        if not low <= v <= high:
            return f"pack {i + 1} reads {v:.2f} V, outside {low:.2f}..{high:.2f} V"
    return None


# ---------------------------------------------------------------- backend


TRANSFER_ATTEMPTS = 3
"""A transfer to the board that fails (NACK, bus error) is tried again at once, up to
this many times in all (`RetryingI2C`): its register reads and writes can be repeated,
and the board is the one device whose silence aborts a mission (30 s of it), so a
loose connector that loses one transfer in three must not cost it whole periods."""


class PowerBoard:
    """The board on an `I2CBus`. Every call is bounded by `asyncio.timeout(cfg.timeout_s)`;
    a transfer that fails is retried (`TRANSFER_ATTEMPTS`)."""

    def __init__(self, i2c: I2CBus, cfg: PowerConfig) -> None:
        self._i2c = RetryingI2C(i2c, TRANSFER_ATTEMPTS)
        self._address = cfg.address
        self._timeout_s = cfg.timeout_s

    @property
    def recovered(self) -> int:
        """Transfers that failed, then went through on a retry, since the start."""
        return self._i2c.recovered

    async def version(self) -> int:
        return (await self._timed(self._read(REG_VERSION, 1)))[0]

    async def check_version(self) -> int:
        """Read the version twice (bus noise does not repeat itself); warn on a mismatch.

        Raises ProtocolError when the two reads disagree.
        """
        first = await self.version()
        second = await self.version()
        if first != second:
            raise ProtocolError(
                f"power board version reads disagree: 0x{first:02x}, 0x{second:02x}"
            )
        if first != FIRMWARE_VERSION:
            _log.warning(
                "power board firmware 0x%02x, this driver knows 0x%02x", first, FIRMWARE_VERSION
            )
        return first

    async def read_block(self) -> bytes:
        """The raw 8-byte voltage block (see `decode_voltages`)."""
        return await self._timed(self._read(REG_VOLTAGES, VOLTAGES_LENGTH))

    async def read_voltages(self) -> tuple[float, float, float, float]:
        return decode_voltages(await self.read_block())

    async def sample(self) -> tuple[bytes, int]:
        """The voltage block, then the version byte (a liveness check), under one timeout."""
        return await self._timed(self._sample())

    async def state(self) -> int:
        return (await self._timed(self._read(REG_STATE, 1)))[0]

    async def set_watchdog(self, minutes: int) -> None:
        if not 1 <= minutes <= WATCHDOG_MIN_MAX:
            raise ValueError(f"watchdog {minutes} min outside 1..{WATCHDOG_MIN_MAX}")
        await self._timed(self._write(REG_WATCHDOG, bytes((minutes,))))

    async def request_sleep(self, wake_after_s: int, cut_delay_s: int) -> None:
        """Cut the power `cut_delay_s` after this call, and wake up `wake_after_s` later."""
        wakeup = encode_wakeup(wake_after_s)
        if not 0 <= cut_delay_s <= CUT_DELAY_MAX_S:
            raise ValueError(f"power cut delay {cut_delay_s} s outside 0..{CUT_DELAY_MAX_S}")
        await self._timed(self._request_sleep(wakeup, cut_delay_s))

    async def flash(self, count: int) -> None:
        """Flash the LED `count` times (the pattern), then leave it flashing."""
        if not 0 <= count <= FLASH_COUNT_MAX:
            raise ValueError(f"flash count {count} outside 0..{FLASH_COUNT_MAX}")
        await self._timed(self._flash(count))

    async def led(self, on: bool) -> None:
        await self._timed(self._write(REG_FLASH_LED, b"\x01" if on else b"\x00"))

    async def _sample(self) -> tuple[bytes, int]:
        block = await self._read(REG_VOLTAGES, VOLTAGES_LENGTH)
        version = (await self._read(REG_VERSION, 1))[0]
        return block, version

    async def _request_sleep(self, wakeup: bytes, cut_delay_s: int) -> None:
        await self._write(REG_WAKEUP_HOURS, wakeup)
        await self._write(REG_CUT_DELAY, bytes((cut_delay_s,)))
        await self._write(REG_POWER, bytes((POWER_SLEEP,)))

    async def _flash(self, count: int) -> None:
        await self._write(REG_FLASH_COUNT, bytes((count,)))
        await self._write(REG_FLASH_LED, b"\x01")

    async def _timed(self, transfer: Awaitable[_T]) -> _T:
        try:
            async with asyncio.timeout(self._timeout_s):
                return await transfer
        except TimeoutError:
            raise DeviceTimeout(
                f"power board at 0x{self._address:02x}: no answer within {self._timeout_s} s"
            ) from None

    async def _write(self, register: int, data: bytes) -> None:
        await self._i2c.write(self._address, register, data)

    async def _read(self, register: int, length: int) -> bytes:
        return await read_exact(self._i2c, self._address, register, length, "power board")


# ---------------------------------------------------------------- frontend


MIN_SLEEP_S = 120.0
"""A sleep shorter than this is not worth the power cut (and the restart after it)."""


def sleep_problem(until: datetime, now: datetime, safety: SafetyStatus | None) -> str | None:
    """Why the float cannot sleep until `until` (UTC), or None: not with an emergency
    latched (it stays up, found and reporting), and within what the power board's
    wake-up countdown can count."""
    if safety is not None and safety.emergency:
        return "an emergency is latched: the float stays awake at the surface"
    left_s = (until - now).total_seconds()
    if not MIN_SLEEP_S <= left_s <= WAKEUP_MAX_S:
        return (
            f"it is {left_s:.0f} s away, outside {MIN_SLEEP_S:.0f} s..{WAKEUP_MAX_S} s "
            "(the power board's wake-up countdown)"
        )
    return None


EMERGENCY_FLASHES = 5
"""The LED's pattern after an emergency (at the surface or not: it is seen once up)."""
SURFACE_FLASHES = 2
"""The LED's pattern at the surface: a boat can find the float at night."""


def led_pattern(emergency: bool, at_surface: bool) -> int:
    """The LED flash count the float shows: 0 (off, under water: it saves power and
    nobody sees it), `SURFACE_FLASHES` at the surface, `EMERGENCY_FLASHES` after an
    emergency."""
    if emergency:
        return EMERGENCY_FLASHES
    return SURFACE_FLASHES if at_surface else 0


async def run_power(
    bus: Bus,
    i2c: I2CBus,
    cfg: PowerConfig,
    capacity_wh: float,
    alive: Callable[[], bool] = lambda: True,
    led: Callable[[], int] | None = None,
) -> None:
    """Publish `BatteryState` every `cfg.period_s` on the shared `SensorFrontend`,
    feeding the board's watchdog.

    At start (and until it succeeds) the version is checked and the watchdog set to
    `cfg.watchdog_min`. Each period the voltage block and the version are read under
    one timeout; a block that does not decode, a version that changed (a board stuck
    on an old answer) or an implausible voltage (`implausible_voltages`) is not
    published and reports the board down. `remaining_wh` is `remaining_energy_wh` of
    the lowest pack with `capacity_wh`.

    Every read feeds the board's watchdog, so nothing is read while `alive()` is False:
    the board then power-cycles the Pi after `cfg.watchdog_min` minutes. This is logged
    once when it starts and once when `alive()` comes back.

    `led()` gives the LED's flash count (`led_pattern`); each period the board is told
    when it changed (0: the LED off).
    """
    board = PowerBoard(i2c, cfg)
    cells = cfg.cells_per_pack
    version: int | None = None
    starving = False
    shown: int | None = None

    async def init() -> None:
        nonlocal version
        version = await board.check_version()
        await board.set_watchdog(cfg.watchdog_min)

    retries = RecoveredReport(_log, "power board")

    async def measure() -> tuple[float, float, float, float]:
        nonlocal shown
        try:
            block, read_version = await board.sample()
        finally:
            retries.update(asyncio.get_running_loop().time(), board.recovered)
        want = led() if led is not None else None
        if want is not None and want != shown:
            await (board.flash(want) if want > 0 else board.led(False))
            shown = want
        try:
            if read_version != version:
                raise ProtocolError(
                    f"version register reads 0x{read_version:02x}, not 0x{version or 0:02x}"
                )
            return decode_voltages(block)
        except ProtocolError as exc:
            raise ProtocolError(f"garbage: {exc}") from exc

    def paused() -> bool:
        nonlocal starving
        if not alive():
            if not starving:
                starving = True
                _log.error(
                    "power: the control or safety loop is not alive: no longer feeding the "
                    "power board's watchdog, which power-cycles the Pi after %d min",
                    cfg.watchdog_min,
                )
            return True
        if starving:
            starving = False
            _log.warning("power: the loops are alive again: feeding the watchdog")
        return False

    def accept(time_s: float, volts: tuple[float, float, float, float]) -> str:
        wrong = implausible_voltages(volts, cells)
        return "" if wrong is None else f"implausible: {wrong}"

    def publish(time_s: float, volts: tuple[float, float, float, float]) -> None:
        lowest = min(volts)
        bus.publish(
            BatteryState(
                time_s=time_s,
                pack1_v=volts[0],
                pack2_v=volts[1],
                pack3_v=volts[2],
                pack4_v=volts[3],
                lowest_v=lowest,
                remaining_wh=remaining_energy_wh(lowest, cells, capacity_wh),
            )
        )

    frontend: SensorFrontend[tuple[float, float, float, float]] = SensorFrontend(
        bus,
        "power",
        init=init,
        measure=measure,
        period_s=cfg.period_s,
        timeout_s=cfg.timeout_s * 2,
        log=_log,
        raw=lambda volts: volts,
        accept=accept,
        publish=publish,
        # A 10-bit battery voltage at rest legitimately repeats for minutes: a frozen
        # board is caught by its version register instead (read with every block).
        stuck_samples=None,
        paused=paused,
    )
    await frontend.run()
