"""Byte-exact emulator of the ICM-20948 on SPI and the AK09916 behind its I2C master.

What is emulated (registers in `seabotd.drivers.icm20948`):

* the four register banks and REG_BANK_SEL; DEVICE_RESET (every bank back to its reset
  values: PWR_MGMT_1 0x41, asleep; GYRO_CONFIG_1 and ACCEL_CONFIG 0x01); SLEEP and
  TEMP_DIS in PWR_MGMT_1 and the axis disables of PWR_MGMT_2 (the data registers then hold
  their last values); WHO_AM_I; burst reads and writes with auto-increment; the full
  scales of GYRO_CONFIG_1 and ACCEL_CONFIG;
* the I2C master, when USER_CTRL enables it and the chip is awake: SLV0 reads (address
  with bit 7 set, register, length) into EXT_SLV_SENS_DATA once per sample, at the gyro
  ODR 1125 Hz / (1 + GYRO_SMPLRT_DIV) (or, duty-cycled by LP_CONFIG I2C_MST_CYCLE as
  after a reset, at 1125 Hz / 2^I2C_MST_ODR_CONFIG), counted from the last change to the
  master's settings; SLV4 single reads and writes, done at once when I2C_SLV4_CTRL is
  written with EN (the chip does it at its next cycle: within a millisecond), setting
  SLV4_DONE (and SLV4_NACK for another address) in I2C_MST_STATUS, which reading clears.
  SLV0 writes,
  BYTE_SW/REG_DIS/GRP and SLV1-3 are not emulated;
* the AK09916: WIA1/WIA2, CNTL2 modes (power-down, single, continuous 10/20/50/100 Hz),
  CNTL3 soft reset, ST1 DRDY/DOR (a measurement is complete every period after the mode was
  set; reading any of HXL..ST2 ends it), ST2 HOFL when |x| + |y| + |z| >= 4912 uT.

The physics: the Earth field F (inclination I, declination D) in north-east-down is
F (cos I cos D, cos I sin D, sin I); it and the specific force (0, 0, -g) are rotated into
the body by the truth's roll, pitch and heading (aerospace order, forward-right-down),
then into the chip's axes (x forward, y left, z up: y and z reversed), the same
convention as `seabotd.estimation.attitude`. The hull distorts the field: measured =
soft_iron @ B + hard_iron, in the chip's axes; the AK09916 sees it with its y and z
reversed. Gyro = body rates (p, -q, -r). With an `rng`, gaussian noise is added (accel
0.002 g, gyro 0.05 deg/s, mag 0.3 uT), then everything is quantised as the chip does
(rounded, saturated). Samples are taken at the time of the SPI read that fetches them.

Faults, checked at every transfer (`FaultGate`): "nack"/"off" raise NackError (the SPI
wrapper turns that into a floating MISO: zeros), and so does "intermittent" for each
transfer with its probability, "garbage" makes reads of the data
registers random, "stuck" serves the data registers frozen as they were when it began,
"identity" answers WHO_AM_I 0x71 (an MPU-9250), at 0x00 and at the MPU's 0x75.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable, Sequence

from seabotd.drivers.icm20948 import (
    ACCEL_CONFIG,
    ACCEL_CONFIG_RESET_VALUE,
    ACCEL_LSB_PER_G,
    ACCEL_XOUT_H,
    AK09916_ADDRESS,
    AK09916_ID,
    AK_CNTL2,
    AK_CNTL3,
    AK_CNTL3_SRST,
    AK_CONTINUOUS_PERIODS_S,
    AK_HXL,
    AK_MAX_COUNT,
    AK_MODE_POWER_DOWN,
    AK_MODE_SINGLE,
    AK_ST1,
    AK_ST1_DOR,
    AK_ST1_DRDY,
    AK_ST2,
    AK_ST2_HOFL,
    AK_WIA1,
    AK_WIA1_VALUE,
    AK_WIA2,
    EXT_SLV_SENS_DATA_00,
    EXT_SLV_SENS_DATA_COUNT,
    GYRO_CONFIG_1,
    GYRO_CONFIG_1_RESET_VALUE,
    GYRO_LSB_PER_DPS,
    GYRO_ODR_BASE_HZ,
    GYRO_SMPLRT_DIV,
    I2C_MST_CTRL,
    I2C_MST_ODR_CONFIG,
    I2C_MST_STATUS,
    I2C_SLV0_ADDR,
    I2C_SLV0_CTRL,
    I2C_SLV0_NACK,
    I2C_SLV0_REG,
    I2C_SLV4_ADDR,
    I2C_SLV4_CTRL,
    I2C_SLV4_DI,
    I2C_SLV4_DO,
    I2C_SLV4_DONE,
    I2C_SLV4_NACK,
    I2C_SLV4_REG,
    I2C_SLV_EN,
    I2C_SLV_LENGTH_MASK,
    I2C_SLV_READ,
    ICM20948_ID,
    LP_CONFIG,
    LP_CONFIG_I2C_MST_CYCLE,
    LP_CONFIG_RESET_VALUE,
    MAG_UT_PER_LSB,
    MPU_WHO_AM_I,
    PWR_MGMT_1,
    PWR_MGMT_1_DEVICE_RESET,
    PWR_MGMT_1_RESET_VALUE,
    PWR_MGMT_1_SLEEP,
    PWR_MGMT_1_TEMP_DIS,
    PWR_MGMT_2,
    REG_BANK_SEL,
    SPI_READ,
    TEMP_LSB_PER_C,
    TEMP_OFFSET_C,
    USER_CTRL,
    USER_CTRL_I2C_MST_EN,
    USER_CTRL_I2C_MST_RST,
    WHO_AM_I,
)
from seabotd.estimation.attitude import STANDARD_GRAVITY
from seabotd.immutable import immutable
from seabotd.sim.faults import FaultGate, FaultSource
from seabotd.sim.i2c import NackError

MPU9250_ID = 0x71
ACCEL_NOISE_G = 0.002
GYRO_NOISE_DPS = 0.05
MAG_NOISE_UT = 0.3
AK_SINGLE_MEASUREMENT_S = 0.008
AK_OVERFLOW_UT = 4912.0
"""HOFL is set when |x| + |y| + |z| reaches this (AKM's rule for its 16-bit compasses)."""

DATA_FIRST = ACCEL_XOUT_H
DATA_END = EXT_SLV_SENS_DATA_00 + EXT_SLV_SENS_DATA_COUNT
"""Bank 0 0x2D..0x52: what the chip samples (faults "garbage" and "stuck" act here)."""
_MAIN = struct.Struct(">7h")
_AK_DATA = struct.Struct("<3h")
_CLOCK_EPS = 1e-9
_MASTER_SETTINGS = frozenset(
    (I2C_MST_ODR_CONFIG, I2C_MST_CTRL, I2C_SLV0_ADDR, I2C_SLV0_REG, I2C_SLV0_CTRL)
)
"""Bank 3 registers whose change restarts the master's schedule."""


@immutable
class ImuTruth:
    """The hull's true attitude (degrees, aerospace angles of forward-right-down, heading
    from true north) and body rates (deg/s: p roll, q pitch, r yaw, what a gyro measures)."""

    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    heading_true_deg: float = 0.0
    roll_rate_deg_s: float = 0.0
    pitch_rate_deg_s: float = 0.0
    yaw_rate_deg_s: float = 0.0
    temperature_c: float = 20.0


def earth_field_ned(
    field_ut: float, inclination_deg: float, declination_deg: float
) -> tuple[float, float, float]:
    """The geomagnetic field in north-east-down (uT): inclination down positive."""
    inc = math.radians(inclination_deg)
    dec = math.radians(declination_deg)
    horizontal = field_ut * math.cos(inc)
    return (horizontal * math.cos(dec), horizontal * math.sin(dec), field_ut * math.sin(inc))


def ned_to_chip(
    roll_deg: float, pitch_deg: float, heading_deg: float, v: Sequence[float]
) -> tuple[float, float, float]:
    """A north-east-down vector in the chip's axes (x forward, y left, z up)."""
    phi, theta, psi = math.radians(roll_deg), math.radians(pitch_deg), math.radians(heading_deg)
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    n, e, d = v
    # forward-right-down = Rx(phi)^T Ry(theta)^T Rz(psi)^T ned
    x = ct * cp * n + ct * sp * e - st * d
    y = (sf * st * cp - cf * sp) * n + (sf * st * sp + cf * cp) * e + sf * ct * d
    z = (cf * st * cp + sf * sp) * n + (cf * st * sp - sf * cp) * e + cf * ct * d
    return (x, -y, -z)


def _reset_banks(who_am_i: int) -> list[bytearray]:
    banks = [bytearray(128) for _ in range(4)]
    banks[0][WHO_AM_I] = who_am_i
    banks[0][PWR_MGMT_1] = PWR_MGMT_1_RESET_VALUE
    banks[0][LP_CONFIG] = LP_CONFIG_RESET_VALUE
    banks[2][GYRO_CONFIG_1] = GYRO_CONFIG_1_RESET_VALUE
    banks[2][ACCEL_CONFIG] = ACCEL_CONFIG_RESET_VALUE
    return banks


class Icm20948Emulator:
    """The ICM-20948 and its AK09916 as an SPI emulator (`seabotd.sim.spi`).

    `truth()` gives the true attitude now, `now()` the sim time. Without an `rng` the
    emulator is noiseless, for exact round trips. `hard_iron_ut` / `soft_iron` (9 numbers
    row by row, or 3x3) are the hull's true distortion in the chip's axes.
    """

    __slots__ = (
        "_ak_consumed",
        "_ak_mode",
        "_ak_regs",
        "_ak_t0",
        "_bank",
        "_banks",
        "_field_ned",
        "_garbage",
        "_gate",
        "_hard",
        "_mst_done",
        "_mst_epoch",
        "_now",
        "_rng",
        "_soft",
        "_truth",
        "_who",
        "samples",
    )

    def __init__(
        self,
        truth: Callable[[], ImuTruth],
        now: Callable[[], float],
        faults: FaultSource | None = None,
        rng: random.Random | None = None,
        *,
        field_ut: float,
        inclination_deg: float,
        declination_deg: float,
        hard_iron_ut: Sequence[float] = (0.0, 0.0, 0.0),
        soft_iron: Sequence[float] | Sequence[Sequence[float]] = (1, 0, 0, 0, 1, 0, 0, 0, 1),
        who_am_i: int = ICM20948_ID,
    ) -> None:
        self._truth = truth
        self._now = now
        self._rng = rng
        self._garbage = rng if rng is not None else random.Random(0x20948)
        self._field_ned = earth_field_ned(field_ut, inclination_deg, declination_deg)
        if len(hard_iron_ut) != 3:
            raise ValueError("hard_iron_ut must have 3 components")
        self._hard = tuple(float(v) for v in hard_iron_ut)
        flat: list[float] = []
        for row in soft_iron:
            if isinstance(row, (int, float)):
                flat.append(float(row))
            else:
                flat.extend(float(v) for v in row)
        if len(flat) != 9:
            raise ValueError("soft_iron must be 3x3 or 9 numbers row by row")
        self._soft = tuple(flat)
        self._who = who_am_i
        self._banks = _reset_banks(who_am_i)
        self._bank = 0
        self._mst_epoch: float | None = None
        self._mst_done = 0
        self._ak_regs = bytearray(AK_ST2 - AK_ST1 + 1)  # ST1..ST2
        self._ak_mode = AK_MODE_POWER_DOWN
        self._ak_t0 = 0.0
        self._ak_consumed = 0
        self._gate: FaultGate[bytes] = FaultGate(
            faults,
            "ICM-20948",
            lambda: bytes(self._banks[0][DATA_FIRST:DATA_END]),
            self._garbage,
        )
        self.samples = 0
        """How many times the chip sampled its sensors for a read."""

    @property
    def bank(self) -> int:
        """The register bank REG_BANK_SEL selects."""
        return self._bank

    @property
    def ak_mode(self) -> int:
        """The AK09916's CNTL2 mode."""
        return self._ak_mode

    # ------------------------------------------------------------ SPI

    def transfer(self, data: bytes) -> bytes:
        now = self._now()
        fault = self._gate.check(now)
        if fault == "off":
            raise NackError("ICM-20948: off")
        first = data[0]
        register = first & 0x7F
        length = len(data) - 1
        if first & SPI_READ:
            return b"\x00" + self._read(register, length, now, fault)
        bank = self._bank
        for i, value in enumerate(data[1:]):
            if register + i > 0x7F:
                break
            bank = self._write(bank, register + i, value, now)
        return bytes(len(data))

    def _read(self, register: int, length: int, now: float, fault: str | None) -> bytes:
        bank = self._bank
        regs = self._banks[bank]
        end = register + length
        in_data = bank == 0 and register < DATA_END and end > DATA_FIRST
        if in_data:
            if fault == "stuck" and self._gate.frozen is not None:
                regs[DATA_FIRST:DATA_END] = self._gate.frozen
            elif fault != "garbage":
                self._sample(now)
        out = bytes(regs[register:end])
        if len(out) < length:
            out += bytes(length - len(out))
        if bank == 0:
            if register <= I2C_MST_STATUS < end:
                regs[I2C_MST_STATUS] = 0  # cleared by reading
            if fault == "identity":
                out = self._patch(out, register, WHO_AM_I, MPU9250_ID)
                out = self._patch(out, register, MPU_WHO_AM_I, MPU9250_ID)
            elif self._who != ICM20948_ID:
                out = self._patch(out, register, MPU_WHO_AM_I, self._who)
            if in_data and fault == "garbage":
                lo = max(register, DATA_FIRST) - register
                hi = min(end, DATA_END) - register
                out = out[:lo] + self._garbage.randbytes(hi - lo) + out[hi:]
        return out

    @staticmethod
    def _patch(out: bytes, first: int, register: int, value: int) -> bytes:
        i = register - first
        if 0 <= i < len(out):
            return out[:i] + bytes((value,)) + out[i + 1 :]
        return out

    def _write(self, bank: int, register: int, value: int, now: float) -> int:
        """Write one register of `bank`; return the bank in force afterwards."""
        banks = self._banks
        if register == REG_BANK_SEL:
            self._bank = (value >> 4) & 0x03
            for regs in banks:
                regs[REG_BANK_SEL] = value & 0x30
            return self._bank
        regs = banks[bank]
        if bank == 0:
            if register == PWR_MGMT_1:
                if value & PWR_MGMT_1_DEVICE_RESET:
                    self._reset()
                    return 0
                regs[PWR_MGMT_1] = value
                self._mst_restart(now)
            elif register == USER_CTRL:
                if value & USER_CTRL_I2C_MST_RST:
                    self._mst_epoch = None
                regs[USER_CTRL] = value & 0xF0  # the reset bits clear themselves
                self._mst_restart(now)
            elif register in (WHO_AM_I, I2C_MST_STATUS) or DATA_FIRST <= register < DATA_END:
                pass  # read-only
            else:
                regs[register] = value
                if register == LP_CONFIG:
                    self._mst_restart(now)
        elif bank == 2:
            regs[register] = value
            if register == GYRO_SMPLRT_DIV:
                self._mst_restart(now)
        elif bank == 3:
            if register == I2C_SLV4_DI:
                return bank  # read-only
            regs[register] = value
            if register == I2C_SLV4_CTRL and value & I2C_SLV_EN:
                self._slv4(now)
            elif register in _MASTER_SETTINGS:
                self._mst_restart(now)
        else:
            regs[register] = value
        return bank

    def _reset(self) -> None:
        self._banks = _reset_banks(self._who)
        self._bank = 0
        self._mst_epoch = None
        self._mst_done = 0

    # ------------------------------------------------------------ sampling

    def _awake(self) -> bool:
        return not self._banks[0][PWR_MGMT_1] & PWR_MGMT_1_SLEEP

    def _sample(self, now: float) -> None:
        """Update the data registers as the chip's latest sample would have them."""
        banks = self._banks
        bank0 = banks[0]
        power = bank0[PWR_MGMT_1]
        if power & PWR_MGMT_1_SLEEP:
            return
        self.samples += 1
        truth = self._truth()
        phi = math.radians(truth.roll_deg)
        theta = math.radians(truth.pitch_deg)
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        # the specific force (0, 0, -g) in north-east-down, in the chip's axes
        ax, ay, az = STANDARD_GRAVITY * st, STANDARD_GRAVITY * sf * ct, STANDARD_GRAVITY * cf * ct
        gx, gy, gz = truth.roll_rate_deg_s, -truth.pitch_rate_deg_s, -truth.yaw_rate_deg_s
        rng = self._rng
        if rng is not None:
            gauss = rng.gauss
            sa = ACCEL_NOISE_G * STANDARD_GRAVITY
            ax, ay, az = ax + gauss(0.0, sa), ay + gauss(0.0, sa), az + gauss(0.0, sa)
            sg = GYRO_NOISE_DPS
            gx, gy, gz = gx + gauss(0.0, sg), gy + gauss(0.0, sg), gz + gauss(0.0, sg)
        bank2 = banks[2]
        ka = ACCEL_LSB_PER_G[(bank2[ACCEL_CONFIG] >> 1) & 0x03] / STANDARD_GRAVITY
        kg = GYRO_LSB_PER_DPS[(bank2[GYRO_CONFIG_1] >> 1) & 0x03]
        counts = [
            _sat16(round(ax * ka)),
            _sat16(round(ay * ka)),
            _sat16(round(az * ka)),
            _sat16(round(gx * kg)),
            _sat16(round(gy * kg)),
            _sat16(round(gz * kg)),
            _sat16(round((truth.temperature_c - TEMP_OFFSET_C) * TEMP_LSB_PER_C)),
        ]
        disabled = bank0[PWR_MGMT_2] & 0x3F
        if disabled or power & PWR_MGMT_1_TEMP_DIS:
            # disabled axes (and a disabled thermometer) hold their last values
            held = _MAIN.unpack_from(bank0, DATA_FIRST)
            for axis in range(3):
                if disabled & (0x20 >> axis):
                    counts[axis] = held[axis]
                if disabled & (0x04 >> axis):
                    counts[3 + axis] = held[3 + axis]
            if power & PWR_MGMT_1_TEMP_DIS:
                counts[6] = held[6]
        _MAIN.pack_into(bank0, DATA_FIRST, *counts)
        self._mst_run(now, truth)

    def _mst_restart(self, now: float) -> None:
        self._mst_epoch = now
        self._mst_done = 0

    def _mst_run(self, now: float, truth: ImuTruth) -> None:
        """SLV0's reads of the samples since the last time: the last one lands in
        EXT_SLV_SENS_DATA; the one before it only ends the AK09916 measurement it saw."""
        banks = self._banks
        if not banks[0][USER_CTRL] & USER_CTRL_I2C_MST_EN or self._mst_epoch is None:
            return
        bank3 = banks[3]
        ctrl = bank3[I2C_SLV0_CTRL]
        if not ctrl & I2C_SLV_EN or not bank3[I2C_SLV0_ADDR] & I2C_SLV_READ:
            return
        if banks[0][LP_CONFIG] & LP_CONFIG_I2C_MST_CYCLE:
            period = (1 << (bank3[I2C_MST_ODR_CONFIG] & 0x0F)) / GYRO_ODR_BASE_HZ
        else:
            period = (1 + banks[2][GYRO_SMPLRT_DIV]) / GYRO_ODR_BASE_HZ
        cycle = math.floor((now - self._mst_epoch) / period + _CLOCK_EPS)
        if cycle <= self._mst_done:
            return
        epoch = self._mst_epoch
        if bank3[I2C_SLV0_ADDR] & 0x7F != AK09916_ADDRESS:
            banks[0][I2C_MST_STATUS] |= I2C_SLV0_NACK
            self._mst_done = cycle
            return
        register = bank3[I2C_SLV0_REG]
        length = ctrl & I2C_SLV_LENGTH_MASK
        t_last = epoch + cycle * period
        if cycle - 1 > self._mst_done and register + length > AK_HXL and register <= AK_ST2:
            t_before = t_last - period
            seen = self._ak_conversions(t_before)
            if seen > self._ak_consumed:
                if self._ak_conversions(t_last) > seen:
                    self._ak_end(seen)  # a newer one lands in the last read: no need to measure
                else:
                    self._ak_read(register, length, t_before, truth)
        data = self._ak_read(register, length, t_last, truth)
        self._mst_done = cycle
        banks[0][EXT_SLV_SENS_DATA_00 : EXT_SLV_SENS_DATA_00 + length] = data

    def _slv4(self, now: float) -> None:
        banks = self._banks
        if not banks[0][USER_CTRL] & USER_CTRL_I2C_MST_EN or not self._awake():
            return  # the master is off: the transfer never happens
        bank3 = banks[3]
        address = bank3[I2C_SLV4_ADDR]
        register = bank3[I2C_SLV4_REG]
        status = I2C_SLV4_DONE
        if address & 0x7F != AK09916_ADDRESS:
            status |= I2C_SLV4_NACK
        elif address & I2C_SLV_READ:
            bank3[I2C_SLV4_DI] = self._ak_read(register, 1, now, None)[0]
        else:
            self._ak_write(register, bank3[I2C_SLV4_DO], now)
        bank3[I2C_SLV4_CTRL] &= ~I2C_SLV_EN & 0xFF
        banks[0][I2C_MST_STATUS] |= status

    # ------------------------------------------------------------ AK09916

    def _ak_write(self, register: int, value: int, now: float) -> None:
        if register == AK_CNTL2:
            self._ak_mode = value & 0x1F
            self._ak_t0 = now
            self._ak_consumed = 0
        elif register == AK_CNTL3 and value & AK_CNTL3_SRST:
            self._ak_mode = AK_MODE_POWER_DOWN
            self._ak_regs[:] = bytes(len(self._ak_regs))
            self._ak_consumed = 0

    def _ak_conversions(self, t: float) -> int:
        mode = self._ak_mode
        period = AK_CONTINUOUS_PERIODS_S.get(mode)
        if period is not None:
            return math.floor((t - self._ak_t0) / period + _CLOCK_EPS)
        if mode in (AK_MODE_SINGLE, 0x10):  # single and self-test: one, then power-down
            return 1 if t - self._ak_t0 >= AK_SINGLE_MEASUREMENT_S - _CLOCK_EPS else 0
        return self._ak_consumed

    def _ak_end(self, conversions: int) -> None:
        """The measurements up to `conversions` have been latched (single mode ends)."""
        self._ak_consumed = conversions
        if self._ak_mode in (AK_MODE_SINGLE, 0x10):
            self._ak_mode = AK_MODE_POWER_DOWN

    def _ak_read(self, register: int, length: int, t: float, truth: ImuTruth | None) -> bytes:
        """Read AK09916 registers at time `t`; a read of HXL..ST2 ends the measurement."""
        done = self._ak_conversions(t)
        regs = self._ak_regs
        if done > self._ak_consumed:
            self._ak_measure(truth if truth is not None else self._truth())
            regs[0] = AK_ST1_DRDY | (AK_ST1_DOR if done > self._ak_consumed + 1 else 0)
            self._ak_end(done)
        if register == AK_ST1 and length == len(regs):
            out = bytes(regs)  # SLV0's read at every sample
        else:
            values = bytearray()
            for r in range(register, register + length):
                if r == AK_WIA1:
                    values.append(AK_WIA1_VALUE)
                elif r == AK_WIA2:
                    values.append(AK09916_ID)
                elif AK_ST1 <= r <= AK_ST2:
                    values.append(regs[r - AK_ST1])
                elif r == AK_CNTL2:
                    values.append(self._ak_mode)
                else:
                    values.append(0)
            out = bytes(values)
        if register + length > AK_HXL and register <= AK_ST2:
            regs[0] = 0  # DRDY and DOR clear once the data (or ST2) was read
        return out

    def _ak_measure(self, truth: ImuTruth) -> None:
        bx, by, bz = ned_to_chip(
            truth.roll_deg, truth.pitch_deg, truth.heading_true_deg, self._field_ned
        )
        s, h = self._soft, self._hard
        mx = s[0] * bx + s[1] * by + s[2] * bz + h[0]
        my = s[3] * bx + s[4] * by + s[5] * bz + h[1]
        mz = s[6] * bx + s[7] * by + s[8] * bz + h[2]
        if self._rng is not None:
            gauss = self._rng.gauss
            mx, my, mz = (
                mx + gauss(0.0, MAG_NOISE_UT),
                my + gauss(0.0, MAG_NOISE_UT),
                mz + gauss(0.0, MAG_NOISE_UT),
            )
        regs = self._ak_regs
        # the AK09916's y and z point the other way
        _AK_DATA.pack_into(
            regs,
            AK_HXL - AK_ST1,
            _mag_count(mx),
            _mag_count(-my),
            _mag_count(-mz),
        )
        overflow = abs(mx) + abs(my) + abs(mz) >= AK_OVERFLOW_UT
        regs[AK_ST2 - AK_ST1] = AK_ST2_HOFL if overflow else 0


def _mag_count(field_ut: float) -> int:
    count = round(field_ut / MAG_UT_PER_LSB)
    return (
        -AK_MAX_COUNT if count < -AK_MAX_COUNT else AK_MAX_COUNT if count > AK_MAX_COUNT else count
    )


def _sat16(count: int) -> int:
    return -32768 if count < -32768 else 32767 if count > 32767 else count
