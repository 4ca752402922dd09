"""TE TSYS01 water temperature sensor behind its bridge microcontroller: codec, driver, task.

Protocol (TSYS01 datasheet, as the bridge relays it at 0x45): reset 0x1E; PROM words
0xA2..0xAA hold k4, k3, k2, k1, k0 (16-bit big-endian each); convert 0x48, then after
the conversion (60 ms through the bridge) read 3 bytes at 0x00: the 24-bit ADC, MSB
first, or 0 when read before the conversion ended.

T = -2 k4 1e-21 ADC16^4 + 4 k3 1e-16 ADC16^3 - 2 k2 1e-11 ADC16^2 + k1 1e-6 ADC16
    - 1.5 k0 1e-2, with ADC16 = ADC24 / 256 (kept fractional: the datasheet's own
example has ADC24 = 9378708, ADC16 = 36635.58 -> 10.58 degC).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Sequence

from seabotd.bus import Bus
from seabotd.config import WaterTemperatureConfig
from seabotd.drivers.frontend import HOLD, SensorFrontend
from seabotd.drivers.i2c import I2CBus, read_exact
from seabotd.errors import ProtocolError
from seabotd.immutable import immutable
from seabotd.messages import WaterTemperature

CMD_RESET = 0x1E
CMD_CONVERT = 0x48
CMD_ADC_READ = 0x00
PROM_FIRST = 0xA2
PROM_WORDS = 5
PROM_ADDRESSES = tuple(PROM_FIRST + 2 * i for i in range(PROM_WORDS))  # k4, k3, k2, k1, k0
ADC_MAX = (1 << 24) - 1
RESET_WAIT_S = 0.01
"""After reset: the chip reloads its PROM in 2.8 ms; the bridge is given margin."""
TEMPERATURE_RANGE_C = (-5.0, 40.0)
STUCK_SAMPLES = 5
"""A 24-bit count repeated this many times in a row is a frozen sensor or bridge: the
ADC's own noise is several counts."""
MAX_RATE_C_S = 1.0
"""The fastest the water temperature at the float can change: 0.5 m/s through a sharp
thermocline of 2 degC/m."""
JUMP_NOISE_C = 0.1
STALE_PERIODS = 10
"""No accepted reading for this many periods (each one held or rejected): down, stale."""

_log = logging.getLogger("seabotd.water_temperature")


# ---------------------------------------------------------------- pure codec


@immutable
class Tsys01Calibration:
    k4: int
    k3: int
    k2: int
    k1: int
    k0: int


EXAMPLE_CALIBRATION = Tsys01Calibration(k4=28446, k3=24926, k2=36016, k1=32791, k0=40781)
"""The TSYS01 datasheet's example coefficients."""


def decode_prom(words: Sequence[int]) -> Tsys01Calibration:
    """The 5 PROM words read at 0xA2, 0xA4, 0xA6, 0xA8, 0xAA: k4, k3, k2, k1, k0."""
    if len(words) != PROM_WORDS:
        raise ValueError(f"TSYS01 PROM has {PROM_WORDS} words, got {len(words)}")
    for word in words:
        if not 0 <= word <= 0xFFFF:
            raise ValueError(f"PROM word {word} is not 16-bit")
    return Tsys01Calibration(*words)


def encode_prom(cal: Tsys01Calibration) -> list[int]:
    """Inverse of `decode_prom`."""
    words = [cal.k4, cal.k3, cal.k2, cal.k1, cal.k0]
    for word in words:
        if not 0 <= word <= 0xFFFF:
            raise ValueError(f"coefficient {word} is not 16-bit")
    return words


def temperature_c(adc24: int, cal: Tsys01Calibration) -> float:
    """The datasheet polynomial at ADC16 = ADC24 / 256."""
    x = adc24 / 256.0
    return (
        ((-2e-21 * cal.k4 * x + 4e-16 * cal.k3) * x - 2e-11 * cal.k2) * x + 1e-6 * cal.k1
    ) * x - 1.5e-2 * cal.k0


def adc_for_temperature(t_c: float, cal: Tsys01Calibration) -> int:
    """The 24-bit count `temperature_c` maps nearest to `t_c`, clamped to 1..2^24 - 1.

    The polynomial rises over the whole ADC range for real coefficients, so the answer
    is one of the two counts around `t_c`: Newton's method on the polynomial finds the
    neighbourhood (a few steps), then single counts find the pair, and the nearer wins
    (the lower on a tie). 0 is excluded: it means "conversion not finished". The
    emulator calls this once a conversion: a bisection over 2^24 counts cost 24
    polynomials each time.
    """
    low, high = 1, ADC_MAX
    if temperature_c(low, cal) >= t_c:
        return low
    if temperature_c(high, cal) <= t_c:
        return high
    a, b = -2e-21 * cal.k4, 4e-16 * cal.k3
    c, d, e = -2e-11 * cal.k2, 1e-6 * cal.k1, -1.5e-2 * cal.k0
    x = 32768.0  # ADC16 mid-range
    for _ in range(_NEWTON_STEPS):
        slope = ((4.0 * a * x + 3.0 * b) * x + 2.0 * c) * x + d
        if not slope > 0.0:
            break
        step = ((((a * x + b) * x + c) * x + d) * x + e - t_c) / slope
        x = min(max(x - step, 0.0), 65536.0)
        if abs(step) < 1e-4:  # well under a count (1/256 of ADC16)
            break
    count = min(max(round(x * 256.0), low + 1), high)
    # The smallest count at or above t_c: `high` of the pair (low, high) around it.
    while count < high and temperature_c(count, cal) < t_c:
        count += 1
    while count > low + 1 and temperature_c(count - 1, cal) >= t_c:
        count -= 1
    below = count - 1
    if t_c - temperature_c(below, cal) <= temperature_c(count, cal) - t_c:
        return below
    return count


_NEWTON_STEPS = 8
"""More than Newton needs from mid-range on the datasheet's polynomials (3 or 4)."""


# ---------------------------------------------------------------- backend


@immutable
class Tsys01Reading:
    temperature_c: float
    adc24: int


class Tsys01:
    """The sensor (through its bridge) on an `I2CBus`: `init()` once, then `measure()`.
    The caller bounds each call (`SensorFrontend`, `probe`)."""

    def __init__(self, i2c: I2CBus, cfg: WaterTemperatureConfig) -> None:
        self._i2c = i2c
        self._cfg = cfg
        self._address = cfg.address
        self._calibration: Tsys01Calibration | None = None

    @property
    def calibration(self) -> Tsys01Calibration | None:
        return self._calibration

    async def init(self) -> Tsys01Calibration:
        """Reset, then read and check the PROM."""
        await self._i2c.write(self._address, CMD_RESET)
        await asyncio.sleep(RESET_WAIT_S)
        words = []
        for register in PROM_ADDRESSES:
            raw = await self._read(register, 2)
            words.append((raw[0] << 8) | raw[1])
        if all(w == 0 for w in words) or all(w == 0xFFFF for w in words):
            raise ProtocolError(
                f"TSYS01 at 0x{self._address:02x}: PROM reads all 0x{words[0]:04x} (no sensor?)"
            )
        cal = decode_prom(words)
        self._calibration = cal
        return cal

    async def measure(self) -> Tsys01Reading:
        """One conversion. Raises DeviceError (a read of 0: conversion not finished)."""
        cal = self._calibration
        if cal is None:
            raise RuntimeError("Tsys01.measure() before init()")
        await self._i2c.write(self._address, CMD_CONVERT)
        await asyncio.sleep(self._cfg.conversion_wait_s)
        raw = await self._read(CMD_ADC_READ, 3)
        adc24 = (raw[0] << 16) | (raw[1] << 8) | raw[2]
        if adc24 == 0:
            raise ProtocolError(
                f"TSYS01 at 0x{self._address:02x}: ADC read 0 (conversion not finished)"
            )
        return Tsys01Reading(temperature_c(adc24, cal), adc24)

    async def _read(self, register: int, length: int) -> bytes:
        return await read_exact(self._i2c, self._address, register, length, "TSYS01")


# ---------------------------------------------------------------- frontend


def confirms(previous: tuple[float, float] | None, time_s: float, t_c: float) -> bool:
    """Does this reading agree with the one before it (`(time_s, degC)`, None if none)?"""
    if previous is None:
        return False
    return abs(t_c - previous[1]) <= JUMP_NOISE_C + MAX_RATE_C_S * (time_s - previous[0])


async def run_water_temperature(bus: Bus, i2c: I2CBus, cfg: WaterTemperatureConfig) -> None:
    """Measure every `cfg.period_s` forever and publish `WaterTemperature`, on the shared
    `SensorFrontend` (init retried, timeout, health on change, a count frozen for
    `STUCK_SAMPLES` periods).

    A temperature outside -5..40 degC or a jump from the reading before it faster than
    the water can change (`MAX_RATE_C_S`) publishes nothing and puts the device down
    with the reason. A reading is published only when it agrees with the one before it:
    a garbage count lands inside -5..40 degC 8 % of the time (so a 10 s burst would pass
    one in two times), next to the reading before it about 0.4 % of the time. The first
    reading (after the start, or after a failure) only waits for the next. `time_s` is
    the loop time at the start of the conversion's period.
    """
    sensor = Tsys01(i2c, cfg)
    low, high = TEMPERATURE_RANGE_C
    previous: tuple[float, float] | None = None

    def accept(time_s: float, r: Tsys01Reading) -> str | None:
        nonlocal previous
        t_c = r.temperature_c
        if not low <= t_c <= high:
            previous = None
            return f"implausible temperature {t_c:.2f} degC"
        before, previous = previous, (time_s, t_c)
        if before is None:
            return HOLD
        if not confirms(before, time_s, t_c):
            return f"jump of {t_c - before[1]:+.2f} degC in {time_s - before[0]:.1f} s"
        return ""

    def miss(time_s: float, reason: str) -> None:
        nonlocal previous
        previous = None

    frontend: SensorFrontend[Tsys01Reading] = SensorFrontend(
        bus,
        "water_temperature",
        init=sensor.init,
        measure=sensor.measure,
        period_s=cfg.period_s,
        timeout_s=cfg.timeout_s + cfg.conversion_wait_s + RESET_WAIT_S,
        log=_log,
        raw=lambda r: r.adc24,
        accept=accept,
        publish=lambda t, r: bus.publish(WaterTemperature(t, r.temperature_c)),
        stuck_samples=STUCK_SAMPLES,
        stale_s=STALE_PERIODS * cfg.period_s,
        miss=miss,
    )
    await frontend.run()
