"""Bosch BME280 inside the hull (leak detection): codec, backend driver, frontend task.

The pure part (calibration layout, the datasheet's compensation formulas and their exact
inverses) does no I/O. `Bme280` turns transfers on an `I2CBus` into readings;
`run_internal_sensor` owns the schedule, health and plausibility, and publishes
`InternalSample`.

Registers (BME280 datasheet, section 5): chip id 0xD0 (0x60; a BMP280 answers 0x58, its
samples 0x56/0x57); soft reset 0xE0 <- 0xB6; calibration 0x88..0xA1 (dig_T1..T3,
dig_P1..P9, 0xA0 unused, dig_H1 at 0xA1) and 0xE1..0xE7 (dig_H2..H6, H4 and H5 sharing
0xE5 by nibbles); ctrl_hum 0xF2 (takes effect only at the next write of ctrl_meas),
status 0xF3 (bit 3 measuring, bit 0 NVM copy), ctrl_meas 0xF4, config 0xF5; data
0xF7..0xFE: pressure and temperature 20 bits (msb, lsb, xlsb[7:4]), humidity 16 bits.
A skipped measurement reads 0x80000 (0x8000 for humidity), the reset value.

The compensation is the datasheet's double-precision version (appendix 8.1), with t_fine
truncated to an integer as there. This driver runs forced mode at oversampling x1 for
the three channels, filter off: one measurement per period, 9.3 ms at most.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import fields

from seabotd.bus import Bus
from seabotd.config import InternalSensorConfig
from seabotd.drivers.frontend import SensorFrontend
from seabotd.drivers.i2c import I2CBus, read_exact
from seabotd.errors import DeviceError, ProtocolError
from seabotd.immutable import immutable
from seabotd.messages import InternalSample

REG_CALIB_TP = 0x88
CALIB_TP_LENGTH = 26  # 0x88..0xA1
REG_CHIP_ID = 0xD0
REG_RESET = 0xE0
REG_CALIB_H = 0xE1
CALIB_H_LENGTH = 7  # 0xE1..0xE7
REG_CTRL_HUM = 0xF2
REG_STATUS = 0xF3
REG_CTRL_MEAS = 0xF4
REG_CONFIG = 0xF5
REG_DATA = 0xF7
DATA_LENGTH = 8  # 0xF7..0xFE

CHIP_ID_BME280 = 0x60
CHIP_IDS_BMP280 = (0x56, 0x57, 0x58)
RESET_VALUE = 0xB6
STATUS_MEASURING = 0x08
STATUS_IM_UPDATE = 0x01
MODE_SLEEP = 0b00
MODE_FORCED = 0b01
MODE_NORMAL = 0b11
MODE_MASK = 0b11
OSRS_X1 = 0b001
CTRL_HUM_X1 = OSRS_X1
CTRL_MEAS_X1 = (OSRS_X1 << 5) | (OSRS_X1 << 2)  # osrs_t x1, osrs_p x1, mode bits zero
CONFIG_VALUE = 0x00  # t_sb 0.5 ms (unused in forced mode), filter off, no 3-wire SPI
SKIPPED_20 = 0x80000
SKIPPED_16 = 0x8000
ADC20_MAX = (1 << 20) - 1
ADC16_MAX = (1 << 16) - 1

RESET_WAIT_S = 0.002
"""Start-up time after a soft reset (datasheet t_startup), before the NVM copy is polled."""
NVM_POLL_S = 0.001


def measurement_time_s(osrs_t: int, osrs_p: int, osrs_h: int) -> float:
    """Datasheet appendix 9.1, maximum: 1.25 + 2.3 t + (2.3 p + 0.575) + (2.3 h + 0.575) ms.

    Arguments are oversampling factors (1, 2, 4, 8, 16), 0 for a skipped channel.
    """
    ms = 1.25 + 2.3 * osrs_t
    if osrs_p:
        ms += 2.3 * osrs_p + 0.575
    if osrs_h:
        ms += 2.3 * osrs_h + 0.575
    return ms / 1000.0


MEASURE_WAIT_S = 0.010
"""After starting a forced measurement: x1 on the three channels takes 9.3 ms at most."""

PRESSURE_RANGE_PA = (30e3, 200e3)
TEMPERATURE_RANGE_C = (-40.0, 85.0)
HUMIDITY_RANGE_PCT = (0.0, 100.0)
STUCK_SAMPLES = 5
"""The three raw ADC values identical this many times in a row mean a frozen chip: at x1
the pressure noise alone (3.3 Pa RMS, about 1.3 LSB) makes that practically impossible."""

_log = logging.getLogger("seabotd.internal_sensor")


# ---------------------------------------------------------------- pure codec


@immutable
class Bme280Calibration:
    """The trimming parameters, named and typed as in the datasheet (table 16)."""

    dig_T1: int  # unsigned short
    dig_T2: int  # signed short
    dig_T3: int
    dig_P1: int  # unsigned short
    dig_P2: int  # signed short ...
    dig_P3: int
    dig_P4: int
    dig_P5: int
    dig_P6: int
    dig_P7: int
    dig_P8: int
    dig_P9: int
    dig_H1: int  # unsigned char
    dig_H2: int  # signed short
    dig_H3: int  # unsigned char
    dig_H4: int  # signed 12 bits
    dig_H5: int  # signed 12 bits
    dig_H6: int  # signed char


EXAMPLE_CALIBRATION = Bme280Calibration(
    dig_T1=27504,
    dig_T2=26435,
    dig_T3=-1000,
    dig_P1=36477,
    dig_P2=-10685,
    dig_P3=3024,
    dig_P4=2855,
    dig_P5=140,
    dig_P6=-7,
    dig_P7=15500,
    dig_P8=-14600,
    dig_P9=6000,
    dig_H1=75,
    dig_H2=362,
    dig_H3=0,
    dig_H4=313,
    dig_H5=50,
    dig_H6=30,
)
"""Bosch's published example trimming (BMP280 datasheet, section 3.12: adc_T = 519888 is
25.08 degC, adc_P = 415148 is 100653.27 Pa) with humidity coefficients typical of real
BME280 parts (Bosch publishes no humidity example)."""

_SIGNED_16 = {"dig_T2", "dig_T3", "dig_P2", "dig_P3", "dig_P4", "dig_P5", "dig_P6"}
_SIGNED_16 |= {"dig_P7", "dig_P8", "dig_P9", "dig_H2"}
_TP_FIELDS = (
    "dig_T1", "dig_T2", "dig_T3",
    "dig_P1", "dig_P2", "dig_P3", "dig_P4", "dig_P5", "dig_P6", "dig_P7", "dig_P8", "dig_P9",
)  # fmt: skip


def _s8(byte: int) -> int:
    return byte - 256 if byte & 0x80 else byte


def decode_calibration(tp: bytes, h: bytes) -> Bme280Calibration:
    """The trimming parameters from the 26 bytes at 0x88 and the 7 bytes at 0xE1.

    0x88..0x9F: 12 little-endian words (T1, P1 unsigned); 0xA0 unused; 0xA1 dig_H1.
    0xE1/0xE2 dig_H2 (signed LE); 0xE3 dig_H3; dig_H4 = 0xE4 (signed) << 4 | 0xE5[3:0];
    dig_H5 = 0xE6 (signed) << 4 | 0xE5[7:4]; 0xE7 dig_H6 (signed).
    """
    if len(tp) != CALIB_TP_LENGTH or len(h) != CALIB_H_LENGTH:
        raise ValueError(
            f"BME280 calibration is {CALIB_TP_LENGTH} + {CALIB_H_LENGTH} bytes, "
            f"got {len(tp)} + {len(h)}"
        )
    values: dict[str, int] = {}
    for i, name in enumerate(_TP_FIELDS):
        values[name] = int.from_bytes(tp[2 * i : 2 * i + 2], "little", signed=name in _SIGNED_16)
    values["dig_H1"] = tp[25]
    values["dig_H2"] = int.from_bytes(h[0:2], "little", signed=True)
    values["dig_H3"] = h[2]
    values["dig_H4"] = (_s8(h[3]) << 4) | (h[4] & 0x0F)
    values["dig_H5"] = (_s8(h[5]) << 4) | (h[4] >> 4)
    values["dig_H6"] = _s8(h[6])
    return Bme280Calibration(**values)


def encode_calibration(cal: Bme280Calibration) -> tuple[bytes, bytes]:
    """Inverse of `decode_calibration` (0xA0 zero). Raises ValueError if a field overflows."""
    limits = {name: (-(1 << 15), (1 << 15) - 1) for name in _SIGNED_16}
    limits |= {"dig_T1": (0, 0xFFFF), "dig_P1": (0, 0xFFFF), "dig_H1": (0, 0xFF)}
    limits |= {"dig_H3": (0, 0xFF), "dig_H4": (-2048, 2047), "dig_H5": (-2048, 2047)}
    limits |= {"dig_H6": (-128, 127)}
    for f in fields(cal):
        value = getattr(cal, f.name)
        low, high = limits[f.name]
        if not low <= value <= high:
            raise ValueError(f"{f.name} = {value} is outside {low}..{high}")
    tp = bytearray()
    for name in _TP_FIELDS:
        tp += getattr(cal, name).to_bytes(2, "little", signed=name in _SIGNED_16)
    tp += bytes((0, cal.dig_H1))
    h4, h5 = cal.dig_H4 & 0xFFF, cal.dig_H5 & 0xFFF
    h = cal.dig_H2.to_bytes(2, "little", signed=True) + bytes(
        (cal.dig_H3, h4 >> 4, ((h5 & 0x0F) << 4) | (h4 & 0x0F), h5 >> 4, cal.dig_H6 & 0xFF)
    )
    return bytes(tp), h


def decode_data(data: bytes) -> tuple[int, int, int]:
    """(adc_P, adc_T, adc_H) from the 8 bytes at 0xF7 (20, 20 and 16 bits)."""
    if len(data) != DATA_LENGTH:
        raise ValueError(f"BME280 data is {DATA_LENGTH} bytes, got {len(data)}")
    adc_p = (data[0] << 12) | (data[1] << 4) | (data[2] >> 4)
    adc_t = (data[3] << 12) | (data[4] << 4) | (data[5] >> 4)
    adc_h = (data[6] << 8) | data[7]
    return adc_p, adc_t, adc_h


def encode_data(adc_p: int, adc_t: int, adc_h: int) -> bytes:
    """Inverse of `decode_data` (the xlsb low nibbles zero, as on the chip)."""
    return bytes(
        (
            (adc_p >> 12) & 0xFF,
            (adc_p >> 4) & 0xFF,
            (adc_p & 0x0F) << 4,
            (adc_t >> 12) & 0xFF,
            (adc_t >> 4) & 0xFF,
            (adc_t & 0x0F) << 4,
            (adc_h >> 8) & 0xFF,
            adc_h & 0xFF,
        )
    )


def compensate_temperature(adc_t: int, cal: Bme280Calibration) -> tuple[int, float]:
    """(t_fine, degC): datasheet `BME280_compensate_T_double`."""
    var1 = (adc_t / 16384.0 - cal.dig_T1 / 1024.0) * cal.dig_T2
    u = adc_t / 131072.0 - cal.dig_T1 / 8192.0
    var2 = u * u * cal.dig_T3
    return int(var1 + var2), (var1 + var2) / 5120.0


def _pressure_terms(t_fine: int, cal: Bme280Calibration) -> tuple[float, float]:
    """(var1, var2) of `BME280_compensate_P_double` before adc_P enters."""
    var1 = t_fine / 2.0 - 64000.0
    var2 = var1 * var1 * cal.dig_P6 / 32768.0
    var2 = var2 + var1 * cal.dig_P5 * 2.0
    var2 = var2 / 4.0 + cal.dig_P4 * 65536.0
    var1 = (cal.dig_P3 * var1 * var1 / 524288.0 + cal.dig_P2 * var1) / 524288.0
    var1 = (1.0 + var1 / 32768.0) * cal.dig_P1
    return var1, var2


def compensate_pressure(adc_p: int, t_fine: int, cal: Bme280Calibration) -> float:
    """Pa: datasheet `BME280_compensate_P_double` (0 when dig_P1 makes it divide by 0)."""
    var1, var2 = _pressure_terms(t_fine, cal)
    if var1 == 0.0:
        return 0.0
    p = 1048576.0 - adc_p
    p = (p - var2 / 4096.0) * 6250.0 / var1
    var1 = cal.dig_P9 * p * p / 2147483648.0
    var2 = p * cal.dig_P8 / 32768.0
    return p + (var1 + var2 + cal.dig_P7) / 16.0


def _humidity_terms(t_fine: int, cal: Bme280Calibration) -> tuple[float, float]:
    """(offset, gain) of `BME280_compensate_H_double`: v = (adc_H - offset) * gain."""
    x = t_fine - 76800.0
    offset = cal.dig_H4 * 64.0 + cal.dig_H5 / 16384.0 * x
    h3 = 1.0 + cal.dig_H3 / 67108864.0 * x
    gain = cal.dig_H2 / 65536.0 * (1.0 + cal.dig_H6 / 67108864.0 * x * h3)
    return offset, gain


def compensate_humidity(adc_h: int, t_fine: int, cal: Bme280Calibration) -> float:
    """%RH clamped to 0..100: datasheet `BME280_compensate_H_double`."""
    offset, gain = _humidity_terms(t_fine, cal)
    v = (adc_h - offset) * gain
    v = v * (1.0 - cal.dig_H1 * v / 524288.0)
    return min(100.0, max(0.0, v))


def _quadratic_root(a: float, b: float, c: float) -> float:
    """The root of a x^2 + b x + c = 0 that tends to -c/b as a -> 0 (stable form);
    the extremum -b/(2a) when there is no real root."""
    if a == 0.0:
        return -c / b if b != 0.0 else 0.0
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return -b / (2.0 * a)
    q = b + math.copysign(math.sqrt(disc), b)
    return -2.0 * c / q if q != 0.0 else 0.0


def _clamp(value: float, high: int) -> int:
    if not value > 0.0:  # also NaN
        return 0
    return high if value >= high else round(value)


def adc_t_for_temperature(t_c: float, cal: Bme280Calibration) -> int:
    """The adc_T that `compensate_temperature` maps nearest to `t_c` (clamped to 20 bits).

    With u = adc_T/2^17 - T1/2^13, var1 + var2 = 8 T2 u + T3 u^2 = 5120 t_c.
    """
    u = _quadratic_root(float(cal.dig_T3), 8.0 * cal.dig_T2, -5120.0 * t_c)
    return _clamp((u + cal.dig_T1 / 8192.0) * 131072.0, ADC20_MAX)


def adc_p_for_pressure(p_pa: float, t_fine: int, cal: Bme280Calibration) -> int:
    """The adc_P that `compensate_pressure` maps nearest to `p_pa` at this t_fine.

    The final step is quadratic in p: P9/2^35 p^2 + (1 + P8/2^19) p + P7/16 - p_pa = 0;
    the step before is linear in adc_P. Clamped to 20 bits, as the chip's ADC saturates.
    """
    var1, var2 = _pressure_terms(t_fine, cal)
    p = _quadratic_root(cal.dig_P9 / 2.0**35, 1.0 + cal.dig_P8 / 2.0**19, cal.dig_P7 / 16.0 - p_pa)
    return _clamp(1048576.0 - var2 / 4096.0 - p * var1 / 6250.0, ADC20_MAX)


def adc_h_for_humidity(h_pct: float, t_fine: int, cal: Bme280Calibration) -> int:
    """The adc_H that `compensate_humidity` maps nearest to `h_pct` at this t_fine.

    h = v - H1/2^19 v^2 (the root on the rising branch), then adc_H = v / gain + offset.
    """
    offset, gain = _humidity_terms(t_fine, cal)
    v = _quadratic_root(-cal.dig_H1 / 524288.0, 1.0, -h_pct)
    return _clamp(v / gain + offset if gain != 0.0 else 0.0, ADC16_MAX)


# ---------------------------------------------------------------- backend


@immutable
class Bme280Reading:
    pressure_pa: float
    temperature_c: float
    humidity_pct: float
    adc_p: int
    adc_t: int
    adc_h: int


def chip_id_error(address: int, chip_id: int) -> str | None:
    """Why the chip at `address` answering `chip_id` is not a BME280, or None if it is."""
    if chip_id == CHIP_ID_BME280:
        return None
    if chip_id in CHIP_IDS_BMP280:
        return (
            f"BME280 at 0x{address:02x}: chip id 0x{chip_id:02x} is a BMP280 "
            "(no humidity sensor): not a leak detector"
        )
    return f"BME280 at 0x{address:02x}: chip id 0x{chip_id:02x}, expected 0x{CHIP_ID_BME280:02x}"


class Bme280:
    """The chip on an `I2CBus`: `init()`, then `measure()` per period.

    Any failed measurement clears `ready`: the chip may have reset itself (a brown-out
    leaves its configuration at zero), so the frontend runs `init()` again first. The
    caller bounds each call (`SensorFrontend`, `probe`).
    """

    def __init__(self, i2c: I2CBus, cfg: InternalSensorConfig) -> None:
        self._i2c = i2c
        self._cfg = cfg
        self._address = cfg.address
        self._calibration: Bme280Calibration | None = None
        self.ready = False

    @property
    def calibration(self) -> Bme280Calibration | None:
        return self._calibration

    async def init(self) -> Bme280Calibration:
        """Check the chip id, soft reset, read the calibration, configure x1 sleep mode."""
        self.ready = False
        cal = await self._init()
        self._calibration = cal
        self.ready = True
        return cal

    async def _init(self) -> Bme280Calibration:
        chip_id = (await self._read(REG_CHIP_ID, 1))[0]
        error = chip_id_error(self._address, chip_id)
        if error:
            raise ProtocolError(error)
        await self._i2c.write(self._address, REG_RESET, bytes((RESET_VALUE,)))
        await asyncio.sleep(RESET_WAIT_S)
        while (await self._read(REG_STATUS, 1))[0] & STATUS_IM_UPDATE:
            await asyncio.sleep(NVM_POLL_S)  # the NVM copy is still running
        tp = await self._read(REG_CALIB_TP, CALIB_TP_LENGTH)
        h = await self._read(REG_CALIB_H, CALIB_H_LENGTH)
        if all(b == tp[0] for b in tp[:24]) and tp[0] in (0x00, 0xFF):
            raise ProtocolError(
                f"BME280 at 0x{self._address:02x}: calibration reads all 0x{tp[0]:02x}"
            )
        cal = decode_calibration(tp, h)
        if cal.dig_T1 == 0 or cal.dig_P1 == 0:
            raise ProtocolError(
                f"BME280 at 0x{self._address:02x}: calibration has dig_T1 = {cal.dig_T1}, "
                f"dig_P1 = {cal.dig_P1}"
            )
        # ctrl_hum only takes effect at the next write of ctrl_meas: write it first.
        await self._i2c.write(self._address, REG_CTRL_HUM, bytes((CTRL_HUM_X1,)))
        await self._i2c.write(self._address, REG_CONFIG, bytes((CONFIG_VALUE,)))
        await self._i2c.write(self._address, REG_CTRL_MEAS, bytes((CTRL_MEAS_X1 | MODE_SLEEP,)))
        return cal

    async def measure(self) -> Bme280Reading:
        """One forced measurement, compensated. Raises DeviceError, never returns junk."""
        cal = self._calibration
        if cal is None or not self.ready:
            raise RuntimeError("Bme280.measure() before init()")
        try:
            adc_p, adc_t, adc_h = await self._measure()
        except DeviceError:
            self.ready = False
            raise
        t_fine, t_c = compensate_temperature(adc_t, cal)
        return Bme280Reading(
            pressure_pa=compensate_pressure(adc_p, t_fine, cal),
            temperature_c=t_c,
            humidity_pct=compensate_humidity(adc_h, t_fine, cal),
            adc_p=adc_p,
            adc_t=adc_t,
            adc_h=adc_h,
        )

    async def _measure(self) -> tuple[int, int, int]:
        await self._i2c.write(self._address, REG_CTRL_MEAS, bytes((CTRL_MEAS_X1 | MODE_FORCED,)))
        await asyncio.sleep(MEASURE_WAIT_S)
        ctrl_hum, status, ctrl_meas, config = await self._read(REG_CTRL_HUM, 4)
        if status & STATUS_MEASURING:
            raise ProtocolError(f"BME280 at 0x{self._address:02x}: still measuring")
        # What was written must read back: a chip that reset itself, or a corrupted bus,
        # does not (ArduPilot's checked registers do the same).
        if (
            ctrl_hum & 0x07 != CTRL_HUM_X1
            or ctrl_meas & ~MODE_MASK & 0xFF != CTRL_MEAS_X1
            or config != CONFIG_VALUE
        ):
            raise ProtocolError(
                f"BME280 at 0x{self._address:02x}: configuration reads back ctrl_hum "
                f"0x{ctrl_hum:02x}, ctrl_meas 0x{ctrl_meas:02x}, config 0x{config:02x} "
                f"(expected 0x{CTRL_HUM_X1:02x}, 0x{CTRL_MEAS_X1:02x}, 0x{CONFIG_VALUE:02x})"
            )
        adc_p, adc_t, adc_h = decode_data(await self._read(REG_DATA, DATA_LENGTH))
        if adc_p == SKIPPED_20 or adc_t == SKIPPED_20 or adc_h == SKIPPED_16:
            raise ProtocolError(
                f"BME280 at 0x{self._address:02x}: measurement skipped "
                f"(adc_P 0x{adc_p:05x}, adc_T 0x{adc_t:05x}, adc_H 0x{adc_h:04x})"
            )
        return adc_p, adc_t, adc_h

    async def _read(self, register: int, length: int) -> bytes:
        return await read_exact(self._i2c, self._address, register, length, "BME280")


# ---------------------------------------------------------------- frontend


def implausible(reading: Bme280Reading) -> str:
    """Why this reading cannot be the inside of a hull ('' when it can)."""
    low, high = PRESSURE_RANGE_PA
    if not low <= reading.pressure_pa <= high:
        return f"implausible pressure {reading.pressure_pa:.0f} Pa"
    low, high = TEMPERATURE_RANGE_C
    if not low <= reading.temperature_c <= high:
        return f"implausible temperature {reading.temperature_c:.2f} degC"
    low, high = HUMIDITY_RANGE_PCT
    if not low <= reading.humidity_pct <= high:
        return f"implausible humidity {reading.humidity_pct:.1f} %RH"
    return ""


async def run_internal_sensor(bus: Bus, i2c: I2CBus, cfg: InternalSensorConfig) -> None:
    """Measure every `cfg.period_s` forever and publish `InternalSample`, on the shared
    `SensorFrontend` (init retried, timeout, health on change, raw values frozen for
    `STUCK_SAMPLES` periods).

    A physically implausible measurement publishes nothing and puts the device down
    with the reason; after a failed measurement the next period starts with a new init
    (the chip may have reset itself). `time_s` is the loop time at the start of the
    measurement's period.
    """
    sensor = Bme280(i2c, cfg)
    frontend: SensorFrontend[Bme280Reading] = SensorFrontend(
        bus,
        "internal_sensor",
        init=sensor.init,
        measure=sensor.measure,
        period_s=cfg.period_s,
        timeout_s=cfg.timeout_s * 2,
        log=_log,
        raw=lambda r: (r.adc_p, r.adc_t, r.adc_h),
        accept=lambda t, r: implausible(r),
        publish=lambda t, r: bus.publish(
            InternalSample(
                time_s=t,
                pressure_pa=r.pressure_pa,
                temperature_c=r.temperature_c,
                humidity_pct=r.humidity_pct,
            )
        ),
        stuck_samples=STUCK_SAMPLES,
        reinit_after=1,
    )
    await frontend.run()
