"""Byte-exact emulator of the Bosch BME280, and a model of the air inside the hull.

A forced measurement samples the source (plus, with an rng, gaussian noise of the
datasheet's RMS at x1) when it is commanded and turns it into raw counts with the exact
inverse of the compensation, so the real driver gives the truth back to within a count.
The results are 20-bit as with the IIR filter on (at x1 without it a real chip leaves
the xlsb nibble zero: 2.6 Pa steps); the driver does not depend on which.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

from seabotd.drivers.bme280 import (
    CALIB_H_LENGTH,
    CALIB_TP_LENGTH,
    CHIP_ID_BME280,
    CHIP_IDS_BMP280,
    EXAMPLE_CALIBRATION,
    MODE_FORCED,
    MODE_MASK,
    MODE_NORMAL,
    MODE_SLEEP,
    REG_CALIB_H,
    REG_CALIB_TP,
    REG_CHIP_ID,
    REG_CONFIG,
    REG_CTRL_HUM,
    REG_CTRL_MEAS,
    REG_DATA,
    REG_RESET,
    REG_STATUS,
    RESET_VALUE,
    SKIPPED_16,
    SKIPPED_20,
    STATUS_IM_UPDATE,
    STATUS_MEASURING,
    Bme280Calibration,
    adc_h_for_humidity,
    adc_p_for_pressure,
    adc_t_for_temperature,
    compensate_temperature,
    encode_calibration,
    encode_data,
    measurement_time_s,
)
from seabotd.sim.faults import FaultGate, FaultSource
from seabotd.sim.i2c import I2CDevice, sized_reply

_OVERSAMPLING = (0, 1, 2, 4, 8, 16, 16, 16)  # register code -> factor (0: skipped)
NVM_COPY_S = 0.0015
"""How long status.im_update stays set after a reset (the NVM copy)."""
_RESET_DATA = encode_data(SKIPPED_20, SKIPPED_20, SKIPPED_16)

NOISE_PA = 3.3
NOISE_C = 0.005
NOISE_PCT = 0.02
"""Datasheet RMS noise at x1, filter off (pressure 3.3 Pa, temperature 0.005 degC,
humidity 0.02 %RH)."""


class Bme280Emulator(I2CDevice):
    """The BME280 (or, with `chip_id` 0x56..0x58, a BMP280's id) on an `EmulatedI2CBus`.

    `source()` gives the true (pressure Pa, temperature degC, humidity %RH) now; `now()`
    the sim time. Registers follow the chip: burst reads auto-increment, unmapped
    registers read 0, a write is (register, value) pairs, ctrl_hum takes effect at the
    next write of ctrl_meas, a soft reset clears the control registers and the data.
    Normal mode is modeled as a fresh result at every data read.

    Faults, checked at every transfer: "nack" NACKs everything, "intermittent" NACKs
    each transfer with its probability, "garbage" makes every read return random bytes (a
    corrupted bus), "stuck" freezes the data registers at the results of when it began,
    "wrong" measures the relative humidity (%RH, noise included) as humidity * scale +
    bias, the humidity only (the leak detector's quantity; pressure and temperature stay
    right; the chip's compensation clamps the result to 0..100 %).
    """

    __slots__ = (
        "_cal",
        "_calib_h",
        "_calib_tp",
        "_chip_id",
        "_config",
        "_ctrl_hum",
        "_ctrl_meas",
        "_data",
        "_done_s",
        "_garbage",
        "_gate",
        "_noise",
        "_now",
        "_osrs_h",
        "_pending",
        "_reset_s",
        "_rng",
        "_source",
        "_stuck",
        "measurements",
    )

    def __init__(
        self,
        source: Callable[[], tuple[float, float, float]],
        now: Callable[[], float],
        faults: FaultSource | None = None,
        calibration: Bme280Calibration = EXAMPLE_CALIBRATION,
        chip_id: int = CHIP_ID_BME280,
        rng: random.Random | None = None,
        noise: tuple[float, float, float] = (NOISE_PA, NOISE_C, NOISE_PCT),
    ) -> None:
        """Without an `rng` the emulator is noiseless (for exact round trips)."""
        self._source = source
        self._now = now
        self._cal = calibration
        self._calib_tp, self._calib_h = encode_calibration(calibration)
        self._chip_id = chip_id
        self._rng = rng
        self._garbage = rng if rng is not None else random.Random(0x280)
        self._gate: FaultGate[bytes] = FaultGate(faults, "BME280", self._snapshot, self._garbage)
        self._noise = noise
        self._stuck: bytes | None = None
        self.measurements = 0
        self._power_on()
        self._reset_s = -math.inf

    def _power_on(self) -> None:
        self._ctrl_hum = 0
        self._osrs_h = 0  # the latched humidity oversampling
        self._ctrl_meas = 0
        self._config = 0
        self._data = _RESET_DATA
        self._pending: bytes | None = None
        self._done_s = -math.inf
        self._reset_s = self._now()

    # ------------------------------------------------------------ faults

    def _snapshot(self) -> bytes:
        """The data registers now (what a "stuck" fault freezes)."""
        self._update()
        return self._data

    def _fault(self) -> str | None:
        fault = self._gate.check(self._now())
        self._stuck = self._gate.frozen
        return fault

    # ------------------------------------------------------------ measurement

    def raw_for(self, pressure_pa: float, t_c: float, h_pct: float) -> tuple[int, int, int]:
        """(adc_P, adc_T, adc_H) the chip would give for these true values."""
        cal = self._cal
        adc_t = adc_t_for_temperature(t_c, cal)
        t_fine, _ = compensate_temperature(adc_t, cal)
        return (
            adc_p_for_pressure(pressure_pa, t_fine, cal),
            adc_t,
            adc_h_for_humidity(h_pct, t_fine, cal),
        )

    def _convert(self) -> bytes:
        pressure_pa, t_c, h_pct = self._source()
        if self._rng is not None:
            noise_pa, noise_c, noise_pct = self._noise
            pressure_pa += self._rng.gauss(0.0, noise_pa)
            t_c += self._rng.gauss(0.0, noise_c)
            h_pct += self._rng.gauss(0.0, noise_pct)
        if self._gate.wrong is not None:
            h_pct = self._gate.distort(h_pct)
        adc_p, adc_t, adc_h = self.raw_for(pressure_pa, t_c, h_pct)
        osrs_t = _OVERSAMPLING[self._ctrl_meas >> 5]
        osrs_p = _OVERSAMPLING[(self._ctrl_meas >> 2) & 0b111]
        if not osrs_t:  # without temperature there is no t_fine either
            adc_p, adc_t, adc_h = SKIPPED_20, SKIPPED_20, SKIPPED_16
        if not osrs_p:
            adc_p = SKIPPED_20
        if not _OVERSAMPLING[self._osrs_h]:
            adc_h = SKIPPED_16
        self.measurements += 1
        return encode_data(adc_p, adc_t, adc_h)

    def _duration_s(self) -> float:
        return measurement_time_s(
            _OVERSAMPLING[self._ctrl_meas >> 5],
            _OVERSAMPLING[(self._ctrl_meas >> 2) & 0b111],
            _OVERSAMPLING[self._osrs_h],
        )

    def _update(self) -> None:
        """Publish a finished forced measurement to the data registers (and go to sleep)."""
        if self._pending is not None and self._now() >= self._done_s:
            self._data = self._pending
            self._pending = None
            self._ctrl_meas &= ~MODE_MASK & 0xFF

    # ------------------------------------------------------------ I2C

    def write(self, register: int, data: bytes) -> None:
        self._fault()
        if not data:
            return  # the register-address phase of a read, sent alone
        pairs = [(register, data[0])]
        rest = data[1:]
        pairs += [(rest[i], rest[i + 1]) for i in range(0, len(rest) - 1, 2)]
        for reg, value in pairs:
            self._write_register(reg, value)

    def _write_register(self, register: int, value: int) -> None:
        self._update()
        if register == REG_RESET:
            if value == RESET_VALUE:
                self._power_on()
        elif register == REG_CTRL_HUM:
            self._ctrl_hum = value & 0x07
        elif register == REG_CONFIG:
            self._config = value & 0xFD  # bit 1 is reserved
        elif register == REG_CTRL_MEAS:
            self._ctrl_meas = value
            self._osrs_h = self._ctrl_hum  # the ctrl_hum latch
            mode = value & MODE_MASK
            if mode == MODE_FORCED or mode == 0b10:
                self._pending = self._convert()
                self._done_s = self._now() + self._duration_s()
            elif mode == MODE_SLEEP:
                self._pending = None
        # writes to read-only or unmapped registers are ignored, as on the chip

    def _status(self) -> int:
        status = 0
        if self._pending is not None:
            status |= STATUS_MEASURING
        if self._now() - self._reset_s < NVM_COPY_S:
            status |= STATUS_IM_UPDATE
        return status

    def _register_file(self, with_data: bool) -> bytearray:
        image = bytearray(256)
        image[REG_CALIB_TP : REG_CALIB_TP + CALIB_TP_LENGTH] = self._calib_tp
        image[REG_CHIP_ID] = self._chip_id
        image[REG_CALIB_H : REG_CALIB_H + CALIB_H_LENGTH] = self._calib_h
        image[REG_CTRL_HUM] = self._ctrl_hum
        image[REG_STATUS] = self._status()
        image[REG_CTRL_MEAS] = self._ctrl_meas
        image[REG_CONFIG] = self._config
        if with_data:
            if self._stuck is not None:
                data = self._stuck
            elif self._ctrl_meas & MODE_MASK == MODE_NORMAL:
                data = self._data = self._convert()
            else:
                data = self._data
            image[REG_DATA : REG_DATA + len(data)] = data
        return image

    def read(self, register: int, length: int) -> bytes:
        fault = self._fault()
        if fault == "garbage":
            return self._garbage.randbytes(length)
        self._update()
        end = register + length
        image = self._register_file(register < REG_DATA + 8 and end > REG_DATA)
        if fault == "identity":
            image[REG_CHIP_ID] = CHIP_IDS_BMP280[-1]  # a BMP280 fitted by mistake: no humidity
        return sized_reply(bytes(image[register:end]), length)


# ---------------------------------------------------------------- the hull's air


class InternalAir:
    """The air inside the hull, stepped with time (pure: no clock, no I/O).

    Sealed, it keeps its pressure (the hull was closed at `pressure_pa`, below one
    atmosphere so the caps stay pressed), temperature and humidity. With a leak of
    `leak_m3_s` of water, the water takes volume from the `air_volume_m3` of air (whose
    pressure rises as p V = const at constant temperature) and evaporates: the relative
    humidity rises toward 100 % with the time constant `evaporation_s`.
    """

    __slots__ = (
        "_air_m3",
        "_p0_v0",
        "evaporation_s",
        "humidity_pct",
        "leak_m3_s",
        "temperature_c",
        "time_s",
        "water_m3",
    )

    def __init__(
        self,
        pressure_pa: float = 70e3,
        temperature_c: float = 20.0,
        humidity_pct: float = 30.0,
        air_volume_m3: float = 5e-3,
        leak_m3_s: float = 0.0,
        evaporation_s: float = 600.0,
        time_s: float = 0.0,
    ) -> None:
        if air_volume_m3 <= 0 or pressure_pa <= 0:
            raise ValueError("air_volume_m3 and pressure_pa must be positive")
        if leak_m3_s < 0 or evaporation_s <= 0:
            raise ValueError("leak_m3_s must be >= 0 and evaporation_s > 0")
        self._air_m3 = air_volume_m3
        self._p0_v0 = pressure_pa * air_volume_m3
        self.temperature_c = temperature_c
        self.humidity_pct = humidity_pct
        self.leak_m3_s = leak_m3_s
        self.evaporation_s = evaporation_s
        self.water_m3 = 0.0
        self.time_s = time_s

    @property
    def pressure_pa(self) -> float:
        return self._p0_v0 / (self._air_m3 - self.water_m3)

    def set_leak(self, leak_m3_s: float) -> None:
        if leak_m3_s < 0:
            raise ValueError("leak_m3_s must be >= 0")
        self.leak_m3_s = leak_m3_s

    def step(self, dt_s: float) -> None:
        """Advance by `dt_s` seconds."""
        if dt_s < 0:
            raise ValueError("dt_s must be >= 0")
        self.time_s += dt_s
        if self.leak_m3_s:
            # The air is never squeezed to nothing: the hull floods to 99 %.
            self.water_m3 = min(self.water_m3 + self.leak_m3_s * dt_s, 0.99 * self._air_m3)
        if self.water_m3 > 0.0:
            self.humidity_pct += (100.0 - self.humidity_pct) * -math.expm1(
                -dt_s / self.evaporation_s
            )

    def advance_to(self, time_s: float) -> None:
        """Step to `time_s` (no-op if it is not later)."""
        if time_s > self.time_s:
            self.step(time_s - self.time_s)

    def reading(self) -> tuple[float, float, float]:
        """(pressure Pa, temperature degC, humidity %RH): a `Bme280Emulator` source."""
        return self.pressure_pa, self.temperature_c, self.humidity_pct
