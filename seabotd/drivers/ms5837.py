"""TE MS5837-30BA external pressure sensor (0-30 bar absolute): codec and backend driver.

The successor float's alternative to the 89BSD (`seabotd.drivers.bsd89`), at 0x76. The
pure part (PROM words and their CRC-4, the datasheet's integer compensation with its
second order, and its inverses for the emulator) does no I/O; `Ms5837` has the same
interface as `Bsd89` and returns the same `Bsd89Reading`.

Protocol: reset 0x1E (wait ~10 ms); PROM words at 0xA0..0xAC, big-endian, word 0's top
nibble a CRC-4 over the PROM (TE AN520), words 1..6 C1..C6; convert D1 (pressure) 0x40..0x4A
and D2 (temperature) 0x50..0x5A for OSR 256..8192 (this driver uses 8192: 0x4A, 0x5A, up to
18.08 ms); ADC read 0x00 gives 3 bytes MSB first, or 0 when read before the conversion ended.

The compensation is the datasheet's int64 arithmetic: C divisions truncate toward zero,
which Python's // does not (it floors), so every division goes through `cdiv`.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence

from seabotd.config import MS5837_FULL_SCALE_BAR, PressureSensorConfig
from seabotd.drivers.bsd89 import Bsd89Reading, TemperatureConfirmation, refresh_d2
from seabotd.drivers.i2c import I2CBus, read_exact
from seabotd.errors import ProtocolError
from seabotd.immutable import immutable

CMD_RESET = 0x1E
CMD_ADC_READ = 0x00
OSR_VALUES = (256, 512, 1024, 2048, 4096, 8192)
CMD_CONVERT_D1_BY_OSR = {osr: 0x40 + 2 * i for i, osr in enumerate(OSR_VALUES)}
CMD_CONVERT_D2_BY_OSR = {osr: 0x50 + 2 * i for i, osr in enumerate(OSR_VALUES)}
CONVERSION_TIME_BY_OSR_S = {
    256: 0.00060,
    512: 0.00117,
    1024: 0.00228,
    2048: 0.00454,
    4096: 0.00904,
    8192: 0.01808,
}
"""Datasheet maximum conversion times."""
CMD_CONVERT_D1 = CMD_CONVERT_D1_BY_OSR[8192]  # 0x4A
CMD_CONVERT_D2 = CMD_CONVERT_D2_BY_OSR[8192]  # 0x5A
CONVERSION_TIME_S = CONVERSION_TIME_BY_OSR_S[8192]
RESET_TIME_S = 0.01
PROM_FIRST = 0xA0
PROM_WORDS = 7
PROM_ADDRESSES = tuple(PROM_FIRST + 2 * i for i in range(PROM_WORDS))
ADC_MAX = (1 << 24) - 1
FULL_SCALE_BAR = MS5837_FULL_SCALE_BAR
"""The 30BA's range: `PressureSensorConfig.full_scale_bar` (the 89BSD's 6 bar) is ignored."""
PA_PER_BAR = 1e5
PA_PER_COUNT = 10.0
"""The 30BA's P is in 0.1 mbar: one count of the compensated output is 10 Pa."""
NAME = "MS5837"


# ---------------------------------------------------------------- pure codec


def cdiv(a: int, b: int) -> int:
    """a / b as C computes it on integers: truncated toward zero (Python's // floors)."""
    q = abs(a) // abs(b)
    return q if (a < 0) == (b < 0) else -q


@immutable
class Ms5837Calibration:
    """C1..C6 (unsigned 16-bit, named as in the datasheet) and word 0's low 12 bits."""

    C1: int
    C2: int
    C3: int
    C4: int
    C5: int
    C6: int
    factory: int = 0

    @property
    def version(self) -> int:
        """The product version in word 0 bits 11..5 (0x1A for the 30BA26)."""
        return (self.factory >> 5) & 0x7F


REFERENCE_CALIBRATION = Ms5837Calibration(
    C1=34982, C2=36352, C3=20328, C4=22354, C5=26646, C6=26146, factory=0x1A << 5
)
"""The datasheet's example coefficients, with the 30BA26 version in word 0."""


def crc4(words: Sequence[int]) -> int:
    """TE AN520's CRC-4 for the MS5837: over the 7 PROM words, word 0's CRC nibble zeroed,
    with an 8th zero word appended, polynomial 0x3000 on a 16-bit remainder."""
    if len(words) != PROM_WORDS:
        raise ValueError(f"{NAME} PROM has {PROM_WORDS} words, got {len(words)}")
    prom = [words[0] & 0x0FFF, *words[1:], 0]
    rem = 0
    for i in range(16):
        word = prom[i >> 1]
        rem ^= word & 0x00FF if i % 2 else word >> 8
        for _ in range(8):
            rem = ((rem << 1) ^ 0x3000 if rem & 0x8000 else rem << 1) & 0xFFFF
    return (rem >> 12) & 0x000F


def decode_prom(words: Sequence[int]) -> Ms5837Calibration:
    """The 7 PROM words (0xA0..0xAC) as coefficients. Raises ValueError on a bad CRC."""
    if len(words) != PROM_WORDS:
        raise ValueError(f"{NAME} PROM has {PROM_WORDS} words, got {len(words)}")
    for word in words:
        if not 0 <= word <= 0xFFFF:
            raise ValueError(f"PROM word {word} is not 16-bit")
    stored, computed = words[0] >> 12, crc4(words)
    if stored != computed:
        raise ValueError(f"PROM CRC is 0x{stored:x}, the words give 0x{computed:x}")
    c1, c2, c3, c4, c5, c6 = words[1:]
    return Ms5837Calibration(c1, c2, c3, c4, c5, c6, factory=words[0] & 0x0FFF)


def encode_prom(cal: Ms5837Calibration) -> list[int]:
    """Inverse of `decode_prom`, CRC included. Raises ValueError if a field overflows."""
    if not 0 <= cal.factory <= 0x0FFF:
        raise ValueError(f"factory bits {cal.factory} do not fit 12 bits")
    coefficients = [cal.C1, cal.C2, cal.C3, cal.C4, cal.C5, cal.C6]
    for i, value in enumerate(coefficients, start=1):
        if not 0 <= value <= 0xFFFF:
            raise ValueError(f"C{i} = {value} does not fit 16 unsigned bits")
    words = [cal.factory, *coefficients]
    words[0] |= crc4(words) << 12
    return words


def compensate(
    d1: int, d2: int, cal: Ms5837Calibration, second_order: bool = True
) -> tuple[int, int]:
    """(P in 0.1 mbar, TEMP in 0.01 degC) from raw D1, D2: the 30BA datasheet's integers."""
    dt = d2 - cal.C5 * 256
    temp = 2000 + cdiv(dt * cal.C6, 1 << 23)
    off = cal.C2 * 65536 + cdiv(cal.C4 * dt, 128)
    sens = cal.C1 * 32768 + cdiv(cal.C3 * dt, 256)
    if second_order:
        ti, offi, sensi = _second_order(dt, temp)
        temp -= ti
        off -= offi
        sens -= sensi
    return cdiv(cdiv(d1 * sens, 1 << 21) - off, 8192), temp


def _second_order(dt: int, temp: int) -> tuple[int, int, int]:
    """(Ti, OFFi, SENSi) of the 30BA's second-order compensation."""
    if temp < 2000:
        low = (temp - 2000) ** 2
        ti = cdiv(3 * dt * dt, 1 << 33)
        offi = cdiv(3 * low, 2)
        sensi = cdiv(5 * low, 8)
        if temp < -1500:
            very_low = (temp + 1500) ** 2
            offi += 7 * very_low
            sensi += 4 * very_low
        return ti, offi, sensi
    return cdiv(2 * dt * dt, 1 << 37), cdiv((temp - 2000) ** 2, 16), 0


def temperature_counts(d2: int, cal: Ms5837Calibration) -> int:
    """TEMP2 in 0.01 degC (second order): the temperature depends on D2 alone."""
    dt = d2 - cal.C5 * 256
    temp = 2000 + cdiv(dt * cal.C6, 1 << 23)
    return temp - _second_order(dt, temp)[0]


def convert(d1: int, d2: int, cal: Ms5837Calibration) -> tuple[float, float]:
    """(pressure Pa, temperature degC) from raw D1, D2, second order included, unclipped."""
    p, temp = compensate(d1, d2, cal)
    return p * PA_PER_COUNT, temp / 100.0


def _invert(f: Callable[[int], int], guess: int, target: int, lo: int, hi: int) -> int:
    """The x in [lo, hi] nearest `guess` with f(x) == target, f nondecreasing (steps of
    +-1 where it is only nearly so); saturates at lo or hi when target is out of reach."""
    x = min(max(guess, lo), hi)
    value = f(x)
    if value == target:
        return x
    if value < target:
        if f(hi) < target:
            return hi
        a, b = x, hi  # f(a) < target <= f(b)
        while b - a > 1:
            m = (a + b) // 2
            if f(m) >= target:
                b = m
            else:
                a = m
        return b
    if f(lo) > target:
        return lo
    a, b = lo, x  # f(a) <= target < f(b)
    while b - a > 1:
        m = (a + b) // 2
        if f(m) <= target:
            a = m
        else:
            b = m
    return a


def d2_for_temperature(t_c: float, cal: Ms5837Calibration) -> int:
    """A D2 that the second-order compensation maps to `t_c` to the nearest 0.01 degC: the
    one nearest the real-valued inverse. Clamped to 1..2^24 - 1 (0 means "not finished")."""
    target = round(t_c * 100.0)
    c5 = cal.C5 * 256
    slope = cal.C6 / float(1 << 23)
    dt = (target - 2000) / slope
    for _ in range(6):  # fixed point on Ti, which contracts by about 5x per step
        first = 2000 + dt * slope
        ti = 3.0 * dt * dt / 2.0**33 if first < 2000 else 2.0 * dt * dt / 2.0**37
        dt = (target + ti - 2000) / slope
    return _invert(lambda d2: temperature_counts(d2, cal), round(c5 + dt), target, 1, ADC_MAX)


def d1_for_pressure(p_pa: float, d2: int, cal: Ms5837Calibration) -> int:
    """A D1 that the compensation at this D2 maps to `p_pa` to the nearest count (10 Pa):
    the one nearest the real-valued inverse. Beyond the ADC range it saturates at 1 or
    2^24 - 1."""
    target = round(p_pa / PA_PER_COUNT)
    dt = d2 - cal.C5 * 256
    temp = 2000 + cdiv(dt * cal.C6, 1 << 23)
    _, offi, sensi = _second_order(dt, temp)
    off = cal.C2 * 65536 + cdiv(cal.C4 * dt, 128) - offi
    sens = cal.C1 * 32768 + cdiv(cal.C3 * dt, 256) - sensi
    if sens <= 0:
        return ADC_MAX
    guess = round((p_pa / PA_PER_COUNT * 8192.0 + off) * float(1 << 21) / sens)

    def pressure(d1: int) -> int:
        return cdiv(cdiv(d1 * sens, 1 << 21) - off, 8192)

    return _invert(pressure, guess, target, 1, ADC_MAX)


# ---------------------------------------------------------------- backend


class Ms5837:
    """The chip on an `I2CBus`: `init()` once, then `sample()`; the interface of `Bsd89`.

    Its calls are bounded by the caller (`SensorFrontend`, `probe`). `cfg.full_scale_bar`
    is ignored (the 30BA's is `FULL_SCALE_BAR`); the conversion wait is at least
    `CONVERSION_TIME_S` and the reset wait at least `RESET_TIME_S`, whatever the
    configuration says.
    """

    def __init__(self, i2c: I2CBus, cfg: PressureSensorConfig) -> None:
        self._i2c = i2c
        self._cfg = cfg
        self._address = cfg.address
        self._reset_wait_s = max(cfg.reset_wait_s, RESET_TIME_S)
        self._conversion_wait_s = max(cfg.conversion_wait_s, CONVERSION_TIME_S)
        self._calibration: Ms5837Calibration | None = None
        self._temperature = TemperatureConfirmation()
        self._since_d2 = 0
        self._began_s = math.nan

    @property
    def calibration(self) -> Ms5837Calibration | None:
        """The PROM coefficients, None before `init()`."""
        return self._calibration

    def _where(self) -> str:
        return f"{NAME} at 0x{self._address:02x}"

    async def init(self) -> Ms5837Calibration:
        """Reset, then read the PROM and check its CRC."""
        await self._i2c.write(self._address, CMD_RESET)
        await asyncio.sleep(self._reset_wait_s)
        words = []
        for register in PROM_ADDRESSES:
            raw = await read_exact(self._i2c, self._address, register, 2, NAME)
            words.append((raw[0] << 8) | raw[1])
        if all(w == 0 for w in words) or all(w == 0xFFFF for w in words):
            raise ProtocolError(f"{self._where()}: PROM reads all 0x{words[0]:04x} (no sensor?)")
        try:
            cal = decode_prom(words)
        except ValueError as exc:
            raise ProtocolError(f"{self._where()}: {exc}") from None
        self._calibration = cal
        return cal

    async def sample(self) -> Bsd89Reading:
        """Convert D1 (and D2 every `temperature_every` samples) and compensate.

        The D2 agreement rule is the 89BSD's (`TemperatureConfirmation`); until two
        conversions agree again the readings say `temperature_trusted=False`; a D2 that
        fails leaves its sample to the adopted one, as the 89BSD's does. Raises
        DeviceError.
        """
        cal = self._calibration
        if cal is None:
            raise RuntimeError("Ms5837.sample() before init()")
        d1 = await self._conversion(CMD_CONVERT_D1)
        sampled_s = self._began_s
        d2 = await refresh_d2(
            self._temperature,
            self._cfg.temperature_every,
            lambda: self._conversion(CMD_CONVERT_D2),
            lambda raw: self._accept_d2(raw, cal),
        )
        pressure_pa, t_c = convert(d1, d2, cal)
        return Bsd89Reading(
            pressure_pa=pressure_pa,
            temperature_c=t_c,
            d1=d1,
            d2=d2,
            over_range=pressure_pa > FULL_SCALE_BAR * PA_PER_BAR or d1 >= ADC_MAX,
            temperature_trusted=self._temperature.trusted,
            sampled_s=sampled_s,
        )

    def _accept_d2(self, d2: int, cal: Ms5837Calibration) -> None:
        t_c = temperature_counts(d2, cal) / 100.0
        if not self._temperature.offer(d2, t_c):
            raise ProtocolError(f"{self._where()}: temperature {t_c:.1f} degC is implausible")

    async def _conversion(self, command: int) -> int:
        await self._i2c.write(self._address, command)
        self._began_s = asyncio.get_running_loop().time()
        await asyncio.sleep(self._conversion_wait_s)
        raw = await read_exact(self._i2c, self._address, CMD_ADC_READ, 3, NAME)
        value = (raw[0] << 16) | (raw[1] << 8) | raw[2]
        if value == 0:
            raise ProtocolError(
                f"{self._where()}: ADC read 0 after 0x{command:02x} (conversion not finished)"
            )
        return value
