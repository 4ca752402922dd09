"""TE 89BSD external pressure sensor (0-6 bar absolute): codec, backend driver, frontend task.

The pure part (PROM layout, compensation formula and its exact inverses, stuck detection)
does no I/O. `Bsd89` turns transfers on an `I2CBus` into readings; `run_pressure_sensor`
owns the schedule, health and plausibility, and publishes `PressureSample`.

Protocol (docs/hardware.md): reset 0x1E; PROM words at 0xA2..0xAE; convert D1 (pressure) 0x48
and D2 (temperature) 0x58 at OSR 4096; ADC read 0x00 gives 3 bytes MSB first, or 0 when
read before the conversion ended.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import astuple
from typing import Protocol

from seabotd.bus import Bus
from seabotd.config import PressureSensorConfig
from seabotd.drivers.frontend import HOLD, SensorFrontend
from seabotd.drivers.i2c import I2CBus, read_exact
from seabotd.drivers.plausibility import PlausibilityLimits, PressurePlausibility
from seabotd.errors import DeviceError, ProtocolError
from seabotd.immutable import immutable
from seabotd.messages import PressureSample

CMD_RESET = 0x1E
CMD_CONVERT_D1 = 0x48
CMD_CONVERT_D2 = 0x58
CMD_ADC_READ = 0x00
PROM_FIRST = 0xA2
PROM_WORDS = 7
PROM_ADDRESSES = tuple(PROM_FIRST + 2 * i for i in range(PROM_WORDS))
ADC_MAX = (1 << 24) - 1
PA_PER_BAR = 1e5

_FIELD_BITS = (14, 14, 10, 10, 10, 10, 10, 10, 10, 10)
_PROM_BITS = 16 * PROM_WORDS
_X_SCALE = float(1 << 24)
_log = logging.getLogger("seabotd.pressure")


# ---------------------------------------------------------------- pure codec


@immutable
class Bsd89Calibration:
    """The ten signed PROM coefficients, named as in the datasheet."""

    C0: int
    C1: int
    C2: int
    C3: int
    C4: int
    C5: int
    C6: int
    A0: int
    A1: int
    A2: int


REFERENCE_CALIBRATION = Bsd89Calibration(
    C0=-1200, C1=7800, C2=20, C3=12, C4=-6, C5=4, C6=-2, A0=-60, A1=40, A2=-5
)
"""A plausible sensor, for the emulator and tests (no real part's values are published).

C1 = 7800 makes the denominator C1 2^11 about 0.95 * 2^24, so D1 spans about 2.1e6..15.0e6
counts over 0..6 bar (0.047 Pa per count); C0 = -1200 shifts zero pressure up by 614400
counts, leaving headroom to report over-range up to about 6.85 bar before D1 saturates.
C2 gives a 6e-4 quadratic term; C3..C6 a few percent of temperature drift of offset and
span. T = -20 + 80 x - 10 x^2 degC: -5..40 degC is x = 0.19..0.84, inside the D2 range.
"""


def decode_prom(words: Sequence[int]) -> Bsd89Calibration:
    """The 7 PROM words (0xA2..0xAE, each big-endian on the wire) as coefficients.

    Fields are packed MSB first across the 112 bits: C0 and C1 14 bits each, then C2..C6
    and A0..A2 10 bits each, all two's complement; the last 4 bits are unused.
    """
    if len(words) != PROM_WORDS:
        raise ValueError(f"89BSD PROM has {PROM_WORDS} words, got {len(words)}")
    bits = 0
    for word in words:
        if not 0 <= word <= 0xFFFF:
            raise ValueError(f"PROM word {word} is not 16-bit")
        bits = (bits << 16) | word
    values = []
    shift = _PROM_BITS
    for width in _FIELD_BITS:
        shift -= width
        raw = (bits >> shift) & ((1 << width) - 1)
        if raw >> (width - 1):
            raw -= 1 << width
        values.append(raw)
    return Bsd89Calibration(*values)


def encode_prom(cal: Bsd89Calibration) -> list[int]:
    """Inverse of `decode_prom` (unused bits zero). Raises ValueError if a field overflows."""
    bits = 0
    for name, value, width in zip(
        ("C0", "C1", "C2", "C3", "C4", "C5", "C6", "A0", "A1", "A2"),
        astuple(cal),
        _FIELD_BITS,
        strict=True,
    ):
        half = 1 << (width - 1)
        if not -half <= value < half:
            raise ValueError(f"{name} = {value} does not fit {width} signed bits")
        bits = (bits << width) | (value & ((1 << width) - 1))
    bits <<= _PROM_BITS - sum(_FIELD_BITS)
    return [(bits >> (16 * (PROM_WORDS - 1 - i))) & 0xFFFF for i in range(PROM_WORDS)]


def convert(
    d1: int, d2: int, cal: Bsd89Calibration, full_scale_bar: float = 6.0
) -> tuple[float, float]:
    """(pressure_bar, temperature_c) from raw D1, D2: the datasheet formula, unclipped.

    x = D2/2^24; T = A0/3 + 2 A1 x + 2 A2 x^2;
    y = (D1 + C0 2^9 + C3 2^15 x + C4 2^15 x^2) / (C1 2^11 + C5 2^16 x + C6 2^16 x^2);
    p = (1 - C2 2^9/2^24) y + (C2 2^9/2^24) y^2; P = (p - 0.1) / 0.8 * full scale.
    """
    x = d2 / _X_SCALE
    xx = x * x
    temperature_c = cal.A0 / 3.0 + 2.0 * cal.A1 * x + 2.0 * cal.A2 * xx
    top = d1 + cal.C0 * 512 + cal.C3 * 32768 * x + cal.C4 * 32768 * xx
    bottom = cal.C1 * 2048 + cal.C5 * 65536 * x + cal.C6 * 65536 * xx
    y = top / bottom
    k = cal.C2 * 512 / _X_SCALE
    p = (1.0 - k) * y + k * y * y
    return (p - 0.1) / 0.8 * full_scale_bar, temperature_c


def _quadratic_root(a: float, b: float, c: float) -> float:
    """The root of a x^2 + b x + c = 0 that tends to -c/b as a -> 0 (stable form).

    With no real root, the extremum -b/(2a) is the closest the polynomial gets.
    """
    if a == 0.0:
        return -c / b if b != 0.0 else 0.0
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return -b / (2.0 * a)
    q = b + math.copysign(math.sqrt(disc), b)
    return -2.0 * c / q if q != 0.0 else 0.0


def _clamp_adc(value: float) -> int:
    if value <= 0.0:
        return 0
    if value >= ADC_MAX:
        return ADC_MAX
    return round(value)


def d2_for_temperature(t_c: float, cal: Bsd89Calibration) -> int:
    """The D2 that `convert` maps to `t_c` (nearest count, clamped to 24 bits)."""
    x = _quadratic_root(2.0 * cal.A2, 2.0 * cal.A1, cal.A0 / 3.0 - t_c)
    return _clamp_adc(x * _X_SCALE)


def d1_for_pressure(
    p_bar: float, d2: int, cal: Bsd89Calibration, full_scale_bar: float = 6.0
) -> int:
    """The D1 that `convert` maps to `p_bar` at this D2 (nearest count, clamped to 24 bits).

    Beyond the ADC range D1 saturates at 0 or 2^24 - 1, as the chip's does.
    """
    p = 0.1 + 0.8 * p_bar / full_scale_bar
    k = cal.C2 * 512 / _X_SCALE
    y = _quadratic_root(k, 1.0 - k, -p)
    x = d2 / _X_SCALE
    xx = x * x
    bottom = cal.C1 * 2048 + cal.C5 * 65536 * x + cal.C6 * 65536 * xx
    d1 = y * bottom - cal.C0 * 512 - cal.C3 * 32768 * x - cal.C4 * 32768 * xx
    return _clamp_adc(d1)


# ---------------------------------------------------------------- backend


@immutable
class Bsd89Reading:
    """One compensated reading. `over_range` is set above full scale, never dropped."""

    pressure_pa: float
    temperature_c: float
    d1: int
    d2: int
    over_range: bool
    temperature_trusted: bool = True
    sampled_s: float = math.nan
    """Loop time when the D1 conversion began (its command written: the sensor samples
    then), NaN when not known. Later than when the read was asked on a slow bus."""


TEMPERATURE_RANGE_C = (-10.0, 60.0)
TEMPERATURE_AGREE_C = 0.2
"""Two temperature conversions in a row this close confirm each other (water changes
far more slowly between two conversions, a second apart)."""


class TemperatureConfirmation:
    """Which temperature conversion (D2) to compensate pressure with. Pure.

    A D2 is adopted when its temperature is plausible and agrees within
    `TEMPERATURE_AGREE_C` with the conversion before it, or with the adopted one; one
    that does not is ignored and `trusted` stays False until two agree again. Random
    D2s that land near each other now and then cannot walk the compensation away and
    lock the true temperature out. The first D2 is adopted, untrusted, if plausible.
    """

    __slots__ = ("_adopted_c", "_last_c", "_since", "d2", "trusted")

    def __init__(self) -> None:
        self.d2: int | None = None
        self.trusted = False
        self._last_c = math.nan  # the last temperature read, adopted or not
        self._adopted_c = math.nan
        self._since = 0  # samples since the last conversion offered

    def due(self, every: int) -> bool:
        """Whether this sample converts D2: the first, then one in `every` (counted)."""
        if self.d2 is None or self._since >= every - 1:
            return True
        self._since += 1
        return False

    def failed(self, every: int) -> bool:
        """A due conversion failed: True when the adopted D2 may still compensate this
        sample (it is at most `2 * every` samples old), else the sample fails too.

        A failed D2 used to fail its sample, D1 and all, and the next sample tried the
        D2 again: on a bus losing 30 % of its transfers, three readings in five were
        lost where one in two need be, in runs of up to 28 (5.6 s at 5 Hz)."""
        self._since += 1
        return self.d2 is not None and self._since < 2 * every

    def offer(self, d2: int, temperature_c: float) -> bool:
        """Take one conversion; False only when the first one is implausible."""
        self._since = 0
        plausible = TEMPERATURE_RANGE_C[0] <= temperature_c <= TEMPERATURE_RANGE_C[1]
        last_c, self._last_c = self._last_c, temperature_c if plausible else math.nan
        if self.d2 is None:
            if plausible:
                self.d2, self._adopted_c = d2, temperature_c
            return plausible
        if plausible and (
            abs(temperature_c - last_c) <= TEMPERATURE_AGREE_C
            or abs(temperature_c - self._adopted_c) <= TEMPERATURE_AGREE_C
        ):
            self.d2, self._adopted_c = d2, temperature_c
            self.trusted = True
        else:
            self.trusted = False
        return True


async def refresh_d2(
    temperature: TemperatureConfirmation,
    every: int,
    conversion: Callable[[], Awaitable[int]],
    accept: Callable[[int], None],
) -> int:
    """The D2 to compensate a sample with, for the 89BSD and the MS5837: a conversion
    when one is due (handed to `accept`), else the adopted one; a due conversion that
    fails leaves the adopted one, up to twice `every` samples old
    (`TemperatureConfirmation.failed`), then raises its DeviceError."""
    if temperature.due(every):
        try:
            fresh = await conversion()
        except DeviceError:
            if not temperature.failed(every):
                raise
        else:
            accept(fresh)
    d2 = temperature.d2
    assert d2 is not None
    return d2


class Bsd89:
    """The chip on an `I2CBus`: `init()` once, then `sample()`.

    Its calls are not bounded here: the caller bounds each one (`SensorFrontend`, or
    `probe`), so there is one timer per sample, not one per transfer or per layer.
    """

    def __init__(self, i2c: I2CBus, cfg: PressureSensorConfig) -> None:
        self._i2c = i2c
        self._cfg = cfg
        self._address = cfg.address
        self._calibration: Bsd89Calibration | None = None
        self._temperature = TemperatureConfirmation()
        self._began_s = math.nan

    @property
    def calibration(self) -> Bsd89Calibration | None:
        """The PROM coefficients, None before `init()`."""
        return self._calibration

    async def init(self) -> Bsd89Calibration:
        """Reset, then read and check the PROM."""
        await self._write(CMD_RESET)
        await asyncio.sleep(self._cfg.reset_wait_s)
        words = []
        for register in PROM_ADDRESSES:
            raw = await self._read(register, 2)
            words.append((raw[0] << 8) | raw[1])
        if all(w == 0 for w in words) or all(w == 0xFFFF for w in words):
            raise ProtocolError(
                f"89BSD at 0x{self._address:02x}: PROM reads all 0x{words[0]:04x} (no sensor?)"
            )
        cal = decode_prom(words)
        if cal.C1 <= 0:
            raise ProtocolError(f"89BSD at 0x{self._address:02x}: PROM C1 = {cal.C1} <= 0")
        self._calibration = cal
        return cal

    async def sample(self) -> Bsd89Reading:
        """Convert D1 (and D2 every `temperature_every` samples) and compensate.

        Water temperature changes slowly, so, as ArduPilot's drivers for this sensor
        family do, the temperature conversion is refreshed every few pressure samples
        instead of every one. A D2 is adopted only when it is plausible and agrees
        within 0.2 degC with the conversion before it (or with the adopted one); one
        that does not is ignored, and until two agree again the readings say
        `temperature_trusted=False`: the compensation may be off. A D2 that fails
        leaves its sample to the adopted one, up to twice `temperature_every` samples
        old (`TemperatureConfirmation.failed`). Raises DeviceError (never returns junk
        zeros).
        """
        cal = self._calibration
        if cal is None:
            raise RuntimeError("Bsd89.sample() before init()")
        d1 = await self._conversion(CMD_CONVERT_D1)
        sampled_s = self._began_s
        d2 = await refresh_d2(
            self._temperature,
            self._cfg.temperature_every,
            lambda: self._conversion(CMD_CONVERT_D2),
            lambda raw: self._accept_d2(raw, cal),
        )
        full_scale = self._cfg.full_scale_bar
        p_bar, t_c = convert(d1, d2, cal, full_scale)
        return Bsd89Reading(
            pressure_pa=p_bar * PA_PER_BAR,
            temperature_c=t_c,
            d1=d1,
            d2=d2,
            over_range=p_bar > full_scale or d1 >= ADC_MAX,
            temperature_trusted=self._temperature.trusted,
            sampled_s=sampled_s,
        )

    def _accept_d2(self, d2: int, cal: Bsd89Calibration) -> None:
        t_c = convert(0, d2, cal)[1]
        if not self._temperature.offer(d2, t_c):
            raise ProtocolError(
                f"89BSD at 0x{self._address:02x}: temperature {t_c:.1f} degC is implausible"
            )

    async def _conversion(self, command: int) -> int:
        await self._write(command)
        self._began_s = asyncio.get_running_loop().time()
        await asyncio.sleep(self._cfg.conversion_wait_s)
        raw = await self._read(CMD_ADC_READ, 3)
        value = (raw[0] << 16) | (raw[1] << 8) | raw[2]
        if value == 0:
            raise ProtocolError(
                f"89BSD at 0x{self._address:02x}: ADC read 0 after 0x{command:02x} "
                "(conversion not finished)"
            )
        return value

    async def _write(self, register: int) -> None:
        await self._i2c.write(self._address, register)

    async def _read(self, register: int, length: int) -> bytes:
        return await read_exact(self._i2c, self._address, register, length, "89BSD")


# ---------------------------------------------------------------- frontend


class PressureBackend(Protocol):
    """What the pressure frontend needs of a sensor: the 89BSD's or the MS5837's class."""

    async def init(self) -> object: ...

    async def sample(self) -> Bsd89Reading: ...


def pressure_backend(i2c: I2CBus, cfg: PressureSensorConfig) -> PressureBackend:
    """The driver of `[pressure_sensor] model`."""
    if cfg.model == "ms5837":
        from seabotd.drivers.ms5837 import Ms5837

        return Ms5837(i2c, cfg)
    return Bsd89(i2c, cfg)


def plausibility_limits(cfg: PressureSensorConfig) -> PlausibilityLimits:
    return PlausibilityLimits(
        min_pa=cfg.min_pressure_pa,
        max_pa=cfg.full_scale_pa,
        max_rate_pa_s=cfg.max_rate_pa_s,
        jump_noise_pa=cfg.jump_noise_pa,
        confirm_samples=cfg.confirm_samples,
        confirm_gap_s=cfg.confirm_gap_s,
    )


STALE_S = 2.0
"""No plausible reading for this long (only readings still earning trust): down, stale."""
UNCONFIRMED = "temperature unconfirmed (compensation may be off)"


async def run_pressure_sensor(bus: Bus, i2c: I2CBus, cfg: PressureSensorConfig) -> None:
    """Sample every `cfg.period_s` forever and publish `PressureSample`, on the shared
    `SensorFrontend` (health, timeout, stuck D1).

    Every period publishes a sample, so the estimator keeps its 5 Hz rhythm (it
    predicts through a gap): while the sensor fails to start or to answer, an invalid
    sample with NaN pressure. A D1 repeated `cfg.stuck_samples` times, or a reading that
    is not physically plausible (`plausibility.PressurePlausibility`), is published with
    `valid=False` and its reason, never as truth, and puts the sensor down until a good
    reading; a reading whose D2 temperature is not yet confirmed is published invalid
    without a fault. `time_s` is when the D1 conversion began (`Bsd89Reading.sampled_s`).
    """
    sensor = pressure_backend(i2c, cfg)
    plausible = PressurePlausibility(plausibility_limits(cfg))

    def sample(time_s: float, r: Bsd89Reading, reason: str) -> PressureSample:
        return PressureSample(
            time_s=stamp(time_s, r),
            pressure_pa=r.pressure_pa,
            temperature_c=r.temperature_c,
            valid=not reason,
            over_range=r.over_range,
            reason=reason,
        )

    def stamp(time_s: float, r: Bsd89Reading) -> float:
        # When the sensor sampled: on a slow bus, after the read was asked (`time_s`).
        return r.sampled_s if r.sampled_s >= time_s else time_s

    def accept(time_s: float, r: Bsd89Reading) -> str | None:
        reason = plausible.check(stamp(time_s, r), r.pressure_pa)
        if plausible.confirming:
            # Earning trust after a gap: published invalid, neither good nor a fault.
            bus.publish(sample(time_s, r, reason))
            return HOLD
        return reason

    def publish(time_s: float, r: Bsd89Reading) -> None:
        unconfirmed = "" if r.temperature_trusted else UNCONFIRMED
        bus.publish(sample(time_s, r, unconfirmed))

    def reject(time_s: float, r: Bsd89Reading, reason: str) -> None:
        bus.publish(sample(time_s, r, reason))

    def miss(time_s: float, reason: str) -> None:
        plausible.miss()
        why = "init" if reason == "init" else "no answer"
        bus.publish(PressureSample(time_s, math.nan, math.nan, valid=False, reason=why))

    frontend: SensorFrontend[Bsd89Reading] = SensorFrontend(
        bus,
        "pressure",
        init=sensor.init,
        measure=sensor.sample,
        period_s=cfg.period_s,
        timeout_s=cfg.timeout_s + cfg.reset_wait_s + 2 * cfg.conversion_wait_s,
        log=_log,
        raw=lambda r: r.d1,
        accept=accept,
        publish=publish,
        stuck_samples=cfg.stuck_samples,
        stale_s=STALE_S,
        reject=reject,
        miss=miss,
    )
    await frontend.run()
