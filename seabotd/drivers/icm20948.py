"""TDK InvenSense ICM-20948 IMU on SPI, its AK09916 magnetometer behind the chip's own I2C
master: codec, driver, task.

Registers (ICM-20948 datasheet DS-000189 rev 1.3, section 7-13). Four banks of 128
registers, the bank chosen by REG_BANK_SEL (0x7F in every bank, bank in bits 5:4):

* bank 0: WHO_AM_I 0x00 (0xEA), USER_CTRL 0x03 (I2C_MST_EN bit 5, I2C_IF_DIS bit 4: SPI
  only), PWR_MGMT_1 0x06 (DEVICE_RESET bit 7, SLEEP bit 6, CLKSEL 2:0; 0x41 after reset),
  PWR_MGMT_2 0x07 (accel and gyro axis disables), I2C_MST_STATUS 0x17 (I2C_SLV4_DONE bit 6,
  I2C_SLV4_NACK bit 4, cleared by reading), ACCEL_XOUT_H 0x2D .. GYRO_ZOUT_L 0x38 and
  TEMP_OUT 0x39-0x3A (big-endian signed 16-bit), EXT_SLV_SENS_DATA_00 0x3B.. (what the
  I2C master read from its slaves);
* bank 2: GYRO_SMPLRT_DIV 0x00 (gyro ODR 1125 Hz / (1 + div)), GYRO_CONFIG_1 0x01
  (DLPFCFG 5:3, FS_SEL 2:1, FCHOICE 0), ACCEL_SMPLRT_DIV 0x10-0x11, ACCEL_CONFIG 0x14 (the
  same layout);
* bank 3: I2C_MST_CTRL 0x01 (P_NSR bit 4, clock 3:0), I2C_SLV0_ADDR 0x03 (read bit 7,
  address 6:0), I2C_SLV0_REG 0x04, I2C_SLV0_CTRL 0x05 (EN bit 7, length 3:0), I2C_SLV0_DO
  0x06, and SLV4 for single transfers: ADDR 0x13, REG 0x14, CTRL 0x15 (EN bit 7), DO 0x16,
  DI 0x17.

SPI framing: the first byte is the register, with bit 7 set for a read; registers
auto-increment over a burst. The I2C master reads its slaves once per gyro sample.

AK09916 (datasheet section 13) at I2C address 0x0C: WIA2 0x01 = 0x09, ST1 0x10 (DRDY
bit 0, DOR bit 1, bits 7:2 always 0), HXL 0x11 .. HZH 0x16 (little-endian signed 16-bit,
0.15 uT/LSB, +-32752), TMPS 0x17 (dummy), ST2 0x18 (HOFL bit 3: overflow; reading ST2 ends a
measurement), CNTL2 0x31 (mode: 0x08 continuous 100 Hz), CNTL3 0x32 (SRST bit 0).

Axes. The magnetometer die is not aligned with the accelerometer: its x is the chip's x,
its y and z point the other way (the datasheet's axes figure; InvenSense's compass mount
matrix diag(1, -1, -1), as used by the SparkFun DMP code). The driver reports the field in
the chip's (body) axes: (hx, -hy, -hz) x 0.15 uT. Body axes: see
`seabotd.estimation.attitude` (x forward, y left, z up; +1 g on z upright at rest).

Sequence (`Icm20948.init`): bank 0; WHO_AM_I checked (refusing an MPU-9250/6500 by name);
DEVICE_RESET, wait; PWR_MGMT_1 = CLKSEL 1 (awake, best clock), wait; USER_CTRL = I2C_IF_DIS;
WHO_AM_I and PWR_MGMT_1 read back; PWR_MGMT_2 = 0 (all axes on); LP_CONFIG = 0 (the I2C
master not duty-cycled); USER_CTRL |= I2C_MST_EN; I2C_MST_ODR_CONFIG = 4 (68.75 Hz, used if
duty-cycled) and I2C_MST_CTRL = 0x17 (stop between reads, 345.6 kHz) in one burst; through
SLV4: AK09916 CNTL3 = SRST,
wait, WIA2 checked, CNTL2 = 0x08; SLV0 = read 9 bytes from ST1 at every sample; then the
sample rates (51.1 Hz, `GYRO_SMPLRT_DIV`) and +-250 dps / +-2 g with 12 Hz low-pass filters.

The I2C master runs at the gyro's sample rate (LP_CONFIG I2C_MST_CYCLE clear; set, it would
run at the I2C_MST_ODR_CONFIG rate), slower (51.1 Hz) than the AK09916 converts (100 Hz) on
purpose: every read of ST1..ST2 then finds a fresh measurement (DRDY set). At
the default 1125 Hz, nine reads in ten would find DRDY clear, since each read of ST2 ends
the measurement. `measure()` is one burst of 23 bytes, 0x2D..0x43: accel, gyro,
temperature and the 9 bytes of ST1..ST2.
"""

from __future__ import annotations

import asyncio
import logging
import math
import struct
from collections.abc import Callable

from seabotd.bus import Bus
from seabotd.config import ImuConfig
from seabotd.drivers.frontend import SensorFrontend
from seabotd.drivers.spi import SpiDevice
from seabotd.errors import DeviceError, DeviceTimeout, ProtocolError
from seabotd.estimation.attitude import (
    STANDARD_GRAVITY,
    MagnetometerCorrection,
    Vec3,
    body_rates_deg_s,
    roll_pitch_deg,
    tilt_compensated_heading_deg,
    true_heading_deg,
)
from seabotd.immutable import immutable
from seabotd.messages import Attitude

# ---------------------------------------------------------------- registers

SPI_READ = 0x80
REG_BANK_SEL = 0x7F

# bank 0
WHO_AM_I = 0x00
ICM20948_ID = 0xEA
USER_CTRL = 0x03
USER_CTRL_I2C_MST_EN = 0x20
USER_CTRL_I2C_IF_DIS = 0x10
USER_CTRL_I2C_MST_RST = 0x02
LP_CONFIG = 0x05
LP_CONFIG_I2C_MST_CYCLE = 0x40
"""Duty-cycled I2C master at the I2C_MST_ODR_CONFIG rate (set at reset: 0x40)."""
LP_CONFIG_RESET_VALUE = 0x40
PWR_MGMT_1 = 0x06
PWR_MGMT_1_DEVICE_RESET = 0x80
PWR_MGMT_1_SLEEP = 0x40
PWR_MGMT_1_TEMP_DIS = 0x08
PWR_MGMT_1_CLKSEL_AUTO = 0x01
PWR_MGMT_1_RESET_VALUE = 0x41
PWR_MGMT_2 = 0x07
I2C_MST_STATUS = 0x17
I2C_SLV4_DONE = 0x40
I2C_SLV4_NACK = 0x10
I2C_SLV0_NACK = 0x01
ACCEL_XOUT_H = 0x2D
GYRO_XOUT_H = 0x33
GYRO_ZOUT_L = 0x38
TEMP_OUT_H = 0x39
TEMP_OUT_L = 0x3A
EXT_SLV_SENS_DATA_00 = 0x3B
EXT_SLV_SENS_DATA_COUNT = 24
MPU_WHO_AM_I = 0x75
"""Where the MPU-6500 family keeps its WHO_AM_I (reserved on the ICM-20948)."""

# bank 2
GYRO_SMPLRT_DIV = 0x00
GYRO_CONFIG_1 = 0x01
ACCEL_SMPLRT_DIV_1 = 0x10
ACCEL_SMPLRT_DIV_2 = 0x11
ACCEL_CONFIG = 0x14
GYRO_CONFIG_1_RESET_VALUE = 0x01
ACCEL_CONFIG_RESET_VALUE = 0x01

# bank 3
I2C_MST_ODR_CONFIG = 0x00
I2C_MST_CTRL = 0x01
I2C_SLV0_ADDR = 0x03
I2C_SLV0_REG = 0x04
I2C_SLV0_CTRL = 0x05
I2C_SLV0_DO = 0x06
I2C_SLV4_ADDR = 0x13
I2C_SLV4_REG = 0x14
I2C_SLV4_CTRL = 0x15
I2C_SLV4_DO = 0x16
I2C_SLV4_DI = 0x17
I2C_SLV_READ = 0x80
"""Bit 7 of I2C_SLVx_ADDR: read from the slave (else write)."""
I2C_SLV_EN = 0x80
"""Bit 7 of I2C_SLVx_CTRL."""
I2C_SLV_LENGTH_MASK = 0x0F

# AK09916
AK09916_ADDRESS = 0x0C
AK_WIA1 = 0x00
AK_WIA1_VALUE = 0x48
AK_WIA2 = 0x01
AK09916_ID = 0x09
AK_ST1 = 0x10
AK_ST1_DRDY = 0x01
AK_ST1_DOR = 0x02
AK_HXL = 0x11
AK_TMPS = 0x17
AK_ST2 = 0x18
AK_ST2_HOFL = 0x08
AK_CNTL2 = 0x31
AK_CNTL3 = 0x32
AK_CNTL3_SRST = 0x01
AK_MODE_POWER_DOWN = 0x00
AK_MODE_SINGLE = 0x01
AK_MODE_CONTINUOUS_100HZ = 0x08
AK_CONTINUOUS_PERIODS_S = {0x02: 0.1, 0x04: 0.05, 0x06: 0.02, 0x08: 0.01}
"""Continuous measurement modes 1..4: 10, 20, 50, 100 Hz."""
AK_READ_LENGTH = AK_ST2 - AK_ST1 + 1
"""ST1, HXL..HZH, TMPS, ST2: 9 bytes, read by SLV0 at every sample."""
AK_MAX_COUNT = 32752

# ---------------------------------------------------------------- settings and scales

GYRO_ODR_BASE_HZ = 1125.0
SAMPLE_RATE_DIV = 21
"""Gyro and accel ODR = 1125 / 22 = 51.1 Hz: the I2C master reads the AK09916 (100 Hz) at
that rate, so each read finds a new measurement."""
DLPF_CFG = 5
"""Gyro 11.6 Hz, accel 11.5 Hz 3 dB bandwidth: waves are below 1 Hz, aliasing is not."""
GYRO_CONFIG_1_VALUE = (DLPF_CFG << 3) | (0 << 1) | 1  # +-250 dps, filter on
ACCEL_CONFIG_VALUE = (DLPF_CFG << 3) | (0 << 1) | 1  # +-2 g, filter on
I2C_MST_CTRL_VALUE = 0x10 | 0x07
"""I2C_MST_P_NSR (a stop between reads) and clock 7 (345.6 kHz, the datasheet's choice)."""
I2C_MST_ODR_CONFIG_VALUE = 0x04
"""1125 / 2^4 = 68.75 Hz, should the master run duty-cycled after all: below 100 Hz too."""

ACCEL_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)
"""By ACCEL_FS_SEL: +-2, 4, 8, 16 g."""
GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)
"""By GYRO_FS_SEL: +-250, 500, 1000, 2000 dps."""
ACCEL_SCALE = STANDARD_GRAVITY / ACCEL_LSB_PER_G[0]
"""m/s2 per count at +-2 g."""
GYRO_SCALE = 1.0 / GYRO_LSB_PER_DPS[0]
"""deg/s per count at +-250 dps."""
TEMP_LSB_PER_C = 333.87
TEMP_OFFSET_C = 21.0
MAG_UT_PER_LSB = 0.15

BURST_FIRST = ACCEL_XOUT_H
BURST_LENGTH = EXT_SLV_SENS_DATA_00 + AK_READ_LENGTH - ACCEL_XOUT_H
"""23 bytes: accel (6), gyro (6), temperature (2), ST1..ST2 (9)."""

KNOWN_IDENTITIES = {
    0x71: "an MPU-9250 (SeaBot v1)",
    0x73: "an MPU-9255",
    0x70: "an MPU-6500",
    0x68: "an MPU-6050/MPU-9150",
}
"""WHO_AM_I of the InvenSense chips a SeaBot may carry instead (at 0x00 or 0x75)."""

RESET_WAIT_S = 0.02
"""After DEVICE_RESET (the datasheet's register start-up time is 11 ms)."""
WAKE_WAIT_S = 0.04
"""After leaving sleep: the gyro starts in 35 ms."""
AK_RESET_WAIT_S = 0.05
SLV4_POLL_S = 0.002
SLV4_POLLS = 25
"""An SLV4 transfer happens at the master's next cycle, within 1 ms at the default rate
set by the reset; 50 ms is far beyond it."""
FIRST_SAMPLE_WAIT_S = 0.05
"""After the configuration: two samples at 51 Hz, so the master has read the AK09916."""
INIT_WAITS_S = (
    RESET_WAIT_S
    + WAKE_WAIT_S
    + AK_RESET_WAIT_S
    + 3 * SLV4_POLL_S * SLV4_POLLS
    + FIRST_SAMPLE_WAIT_S
)

ACCEL_NORM_RANGE_G = (0.5, 1.5)
STUCK_SAMPLES = 5
"""Raw data repeated this many times in a row is a frozen chip or bus: the accelerometer's
noise changes its counts at every sample."""
REINIT_AFTER_S = 1.0
"""After this long without a good sample the chip is initialised again (once per that
long): a brown-out resets it to sleep."""

_log = logging.getLogger("seabotd.imu")


# ---------------------------------------------------------------- pure codec


def read_frame(register: int, length: int) -> bytes:
    """What the master clocks out to read `length` registers from `register`."""
    if not 0 <= register <= 0x7F:
        raise ValueError(f"register 0x{register:x} is not 7-bit")
    return bytes((register | SPI_READ,)) + bytes(length)


def write_frame(register: int, *values: int) -> bytes:
    """What the master clocks out to write `values` to `register` and the ones after it."""
    if not 0 <= register <= 0x7F:
        raise ValueError(f"register 0x{register:x} is not 7-bit")
    return bytes((register, *values))


def bank_select_frame(bank: int) -> bytes:
    if not 0 <= bank <= 3:
        raise ValueError(f"no register bank {bank}")
    return write_frame(REG_BANK_SEL, bank << 4)


def identify(who_am_i: int) -> str | None:
    """The name of a known InvenSense chip that answers `who_am_i`, else None."""
    if who_am_i == ICM20948_ID:
        return "an ICM-20948"
    return KNOWN_IDENTITIES.get(who_am_i)


def mag_body_from_ak(hx: float, hy: float, hz: float) -> Vec3:
    """AK09916 axes to the chip's (body) axes: x kept, y and z reversed. Its own inverse."""
    return (hx, -hy, -hz)


def accel_count(a_m_s2: float, fs_sel: int = 0) -> int:
    """The count the chip gives for `a_m_s2` at ACCEL_FS_SEL `fs_sel` (rounded, saturated)."""
    return _saturate(round(a_m_s2 / STANDARD_GRAVITY * ACCEL_LSB_PER_G[fs_sel]))


def gyro_count(rate_dps: float, fs_sel: int = 0) -> int:
    return _saturate(round(rate_dps * GYRO_LSB_PER_DPS[fs_sel]))


def temperature_count(t_c: float) -> int:
    return _saturate(round((t_c - TEMP_OFFSET_C) * TEMP_LSB_PER_C))


def mag_count(field_ut: float) -> int:
    """The AK09916 count for one axis, saturated at +-32752."""
    return max(-AK_MAX_COUNT, min(AK_MAX_COUNT, round(field_ut / MAG_UT_PER_LSB)))


def _saturate(count: int) -> int:
    return max(-32768, min(32767, count))


def temperature_c(count: int) -> float:
    return count / TEMP_LSB_PER_C + TEMP_OFFSET_C


@immutable
class ImuReading:
    """One sample in SI units, body axes. `mag_ut` is None when the AK09916 had no new
    measurement (ST1 DRDY clear) or overflowed (ST2 HOFL). `raw` holds the counts (accel xyz,
    gyro xyz, temperature, AK hx hy hz, ST1, ST2) for stuck detection."""

    accel_m_s2: Vec3
    gyro_dps: Vec3
    mag_ut: Vec3 | None
    temperature_c: float
    raw: tuple[int, ...]


_MAIN = struct.Struct(">7h")
_AK = struct.Struct("<B3hBB")
_AK_OFFSET = EXT_SLV_SENS_DATA_00 - BURST_FIRST


def burst_problem(data: bytes, offset: int = 0) -> str:
    """Why the burst at `data[offset:]` (`BURST_LENGTH` bytes) is not a sample, or ''.

    Beyond a bus that reads all 0x00 or all 0xFF, the AK09916's bytes have bits the
    datasheet fixes at 0 (ST1 7:2, TMPS, ST2 7 and 2:0): random bytes pass all of them
    once in 16384 times.
    """
    if data.count(0, offset) == BURST_LENGTH:
        return "data reads all 0x00 (no device, or unpowered: MISO floating low?)"
    if data.count(0xFF, offset) == BURST_LENGTH:
        return "data reads all 0xFF (no device: MISO floating high?)"
    st1 = data[offset + _AK_OFFSET]
    tmps = data[offset + _AK_OFFSET + 7]
    st2 = data[offset + _AK_OFFSET + 8]
    if st1 & 0xFC or tmps or st2 & 0x87:
        return (
            f"AK09916 ST1 0x{st1:02x} TMPS 0x{tmps:02x} ST2 0x{st2:02x}: bits that are always 0 "
            "are set (garbage on the bus?)"
        )
    return ""


def decode_burst(data: bytes, offset: int = 0) -> ImuReading:
    """The `BURST_LENGTH` bytes from ACCEL_XOUT_H at `data[offset:]`, at +-2 g / +-250 dps."""
    ax, ay, az, gx, gy, gz, t = _MAIN.unpack_from(data, offset)
    st1, hx, hy, hz, _tmps, st2 = _AK.unpack_from(data, offset + _AK_OFFSET)
    mag: Vec3 | None = None
    if st1 & AK_ST1_DRDY and not st2 & AK_ST2_HOFL:
        mag = (hx * MAG_UT_PER_LSB, -hy * MAG_UT_PER_LSB, -hz * MAG_UT_PER_LSB)
    return ImuReading(
        (ax * ACCEL_SCALE, ay * ACCEL_SCALE, az * ACCEL_SCALE),
        (gx * GYRO_SCALE, gy * GYRO_SCALE, gz * GYRO_SCALE),
        mag,
        t / TEMP_LSB_PER_C + TEMP_OFFSET_C,
        (ax, ay, az, gx, gy, gz, t, hx, hy, hz, st1, st2),
    )


def encode_burst(
    accel: tuple[int, int, int],
    gyro: tuple[int, int, int],
    temperature: int,
    ak: tuple[int, int, int],
    st1: int = AK_ST1_DRDY,
    st2: int = 0,
) -> bytes:
    """Inverse of `decode_burst`, from counts (for tests and emulators)."""
    return _MAIN.pack(*accel, *gyro, temperature) + _AK.pack(st1, *ak, 0, st2)


# ---------------------------------------------------------------- backend


class Icm20948:
    """The IMU on a `SpiDevice`: `init()` once (again after a failure), then `measure()`."""

    def __init__(self, spi: SpiDevice, cfg: ImuConfig) -> None:
        self._spi = spi
        self._cfg = cfg
        self._where = f"IMU on SPI {cfg.spi_bus}.{cfg.spi_chip_select}"
        self._bank: int | None = None
        self._ready = False
        self._burst = read_frame(BURST_FIRST, BURST_LENGTH)

    @property
    def where(self) -> str:
        return self._where

    @property
    def ready(self) -> bool:
        """The last `init()` succeeded."""
        return self._ready

    async def init(self) -> None:
        """Identify, reset and configure the ICM-20948 and its AK09916 (module docstring)."""
        self._ready = False
        self._bank = None
        try:
            async with asyncio.timeout(self._cfg.timeout_s + INIT_WAITS_S):
                await self._configure()
        except TimeoutError:
            raise DeviceTimeout(f"{self._where}: init timed out") from None
        except DeviceError:
            self._bank = None
            raise
        self._ready = True

    async def _configure(self) -> None:
        await self._check_identity()
        await self._write(0, PWR_MGMT_1, PWR_MGMT_1_DEVICE_RESET)
        self._bank = None  # the reset selects bank 0; say so explicitly after it
        await asyncio.sleep(RESET_WAIT_S)
        await self._write(0, PWR_MGMT_1, PWR_MGMT_1_CLKSEL_AUTO)
        await asyncio.sleep(WAKE_WAIT_S)
        await self._write(0, USER_CTRL, USER_CTRL_I2C_IF_DIS)
        await self._check_identity()
        power = (await self._read(0, PWR_MGMT_1, 1))[0]
        if power != PWR_MGMT_1_CLKSEL_AUTO:
            raise ProtocolError(
                f"{self._where}: PWR_MGMT_1 reads 0x{power:02x} after writing "
                f"0x{PWR_MGMT_1_CLKSEL_AUTO:02x} (writes not reaching the chip: MOSI?)"
            )
        await self._write(0, PWR_MGMT_2, 0x00)
        await self._write(0, LP_CONFIG, 0x00)  # the I2C master at the gyro's sample rate
        await self._write(0, USER_CTRL, USER_CTRL_I2C_IF_DIS | USER_CTRL_I2C_MST_EN)
        await self._write(3, I2C_MST_ODR_CONFIG, I2C_MST_ODR_CONFIG_VALUE, I2C_MST_CTRL_VALUE)

        await self._ak_write(AK_CNTL3, AK_CNTL3_SRST)
        await asyncio.sleep(AK_RESET_WAIT_S)
        wia2 = await self._ak_read(AK_WIA2)
        if wia2 != AK09916_ID:
            raise ProtocolError(
                f"{self._where}: the magnetometer behind the I2C master answers WIA2 "
                f"0x{wia2:02X}, expected 0x{AK09916_ID:02X} (AK09916)"
            )
        await self._ak_write(AK_CNTL2, AK_MODE_CONTINUOUS_100HZ)
        await self._write(
            3, I2C_SLV0_ADDR, I2C_SLV_READ | AK09916_ADDRESS, AK_ST1, I2C_SLV_EN | AK_READ_LENGTH
        )

        await self._write(2, GYRO_SMPLRT_DIV, SAMPLE_RATE_DIV, GYRO_CONFIG_1_VALUE)
        await self._write(2, ACCEL_SMPLRT_DIV_1, SAMPLE_RATE_DIV >> 8, SAMPLE_RATE_DIV & 0xFF)
        await self._write(2, ACCEL_CONFIG, ACCEL_CONFIG_VALUE)
        await self._select_bank(0)
        await asyncio.sleep(FIRST_SAMPLE_WAIT_S)

    async def _check_identity(self) -> None:
        who = (await self._read(0, WHO_AM_I, 1))[0]
        if who == ICM20948_ID:
            return
        expected = f"expected 0x{ICM20948_ID:02X} (ICM-20948)"
        name = KNOWN_IDENTITIES.get(who)
        if name is not None:
            raise ProtocolError(f"{self._where}: WHO_AM_I 0x{who:02X} is {name}, {expected}")
        if who in (0x00, 0xFF):
            raise ProtocolError(
                f"{self._where}: WHO_AM_I reads 0x{who:02X}, {expected}: no device answers "
                "(wiring, chip select, power?)"
            )
        other = (await self._read(0, MPU_WHO_AM_I, 1))[0]
        name = KNOWN_IDENTITIES.get(other)
        if name is not None:
            raise ProtocolError(
                f"{self._where}: WHO_AM_I 0x{other:02X} (register 0x{MPU_WHO_AM_I:02X}) is "
                f"{name}, {expected} at 0x{WHO_AM_I:02X}"
            )
        raise ProtocolError(f"{self._where}: WHO_AM_I 0x{who:02X} is an unknown chip, {expected}")

    async def measure(self) -> ImuReading:
        """One burst read of the latest sample. Raises DeviceError."""
        if not self._ready:
            raise RuntimeError("Icm20948.measure() before init()")
        # Bounded by the caller (`SensorFrontend`): one timer per sample, at 10 Hz.
        # Until the burst has been answered the bank is unknown (a cancelled select).
        bank, self._bank = self._bank, None
        try:
            if bank != 0:
                await self._select_bank(0)
            reply = await self._spi.transfer(self._burst)
        except DeviceError:
            self._bank = None
            raise
        self._bank = 0
        if len(reply) != BURST_LENGTH + 1:
            raise ProtocolError(f"{self._where}: {len(reply)} bytes for a {BURST_LENGTH + 1} burst")
        problem = burst_problem(reply, 1)
        if problem:
            raise ProtocolError(f"{self._where}: {problem}")
        return decode_burst(reply, 1)

    # -- transfers

    async def _transfer(self, frame: bytes) -> bytes:
        reply = await self._spi.transfer(frame)
        if len(reply) != len(frame):
            raise ProtocolError(f"{self._where}: {len(reply)} bytes for a {len(frame)} transfer")
        return reply

    async def _select_bank(self, bank: int) -> None:
        await self._transfer(bank_select_frame(bank))
        self._bank = bank

    async def _write(self, bank: int, register: int, *values: int) -> None:
        if self._bank != bank:
            await self._select_bank(bank)
        await self._transfer(write_frame(register, *values))

    async def _read(self, bank: int, register: int, length: int) -> bytes:
        if self._bank != bank:
            await self._select_bank(bank)
        return (await self._transfer(read_frame(register, length)))[1:]

    async def _slv4(self, address: int, register: int) -> None:
        """Start one SLV4 transfer (DO already set for a write) and wait for it."""
        await self._write(3, I2C_SLV4_ADDR, address, register, I2C_SLV_EN)
        for _ in range(SLV4_POLLS):
            await asyncio.sleep(SLV4_POLL_S)
            status = (await self._read(0, I2C_MST_STATUS, 1))[0]
            if status & I2C_SLV4_NACK:
                raise ProtocolError(
                    f"{self._where}: the AK09916 at 0x{AK09916_ADDRESS:02x} does not acknowledge "
                    f"on the auxiliary I2C bus (register 0x{register:02x})"
                )
            if status & I2C_SLV4_DONE:
                return
        raise ProtocolError(
            f"{self._where}: the I2C master never completed a transfer to the AK09916 "
            f"(register 0x{register:02x}): I2C master not running?"
        )

    async def _ak_write(self, register: int, value: int) -> None:
        await self._write(3, I2C_SLV4_DO, value)
        await self._slv4(AK09916_ADDRESS, register)

    async def _ak_read(self, register: int) -> int:
        await self._slv4(I2C_SLV_READ | AK09916_ADDRESS, register)
        return (await self._read(3, I2C_SLV4_DI, 1))[0]


# ---------------------------------------------------------------- frontend


def reading_problem(reading: ImuReading) -> str:
    """Why a decoded sample is not the float's attitude, or ''."""
    ax, ay, az = reading.accel_m_s2
    norm_g = math.sqrt(ax * ax + ay * ay + az * az) / STANDARD_GRAVITY
    low, high = ACCEL_NORM_RANGE_G
    if not low <= norm_g <= high:  # False for NaN too
        return f"implausible acceleration {norm_g:.2f} g (expected {low:g}..{high:g} g)"
    if not all(math.isfinite(v) for v in reading.gyro_dps):
        return "gyro reads NaN"
    return ""


def attitude_of(
    time_s: float, reading: ImuReading, correct: MagnetometerCorrection, declination_deg: float
) -> Attitude:
    """The `Attitude` of one sample: heading NaN without a magnetometer measurement."""
    roll, pitch = roll_pitch_deg(reading.accel_m_s2)
    mag = reading.mag_ut
    heading = math.nan
    if mag is not None:
        heading = true_heading_deg(
            tilt_compensated_heading_deg(correct(mag), roll, pitch), declination_deg
        )
    p, q, r = body_rates_deg_s(reading.gyro_dps)
    return Attitude(time_s, roll, pitch, heading, p, q, r)


async def run_imu(
    bus: Bus,
    spi: SpiDevice,
    cfg: ImuConfig,
    submerged: Callable[[], bool] = lambda: False,
) -> None:
    """Measure forever and publish `Attitude`, on the shared `SensorFrontend`: every
    `cfg.period_s` at the surface (the heading steers the thrusters), every
    `cfg.submerged_period_s` while `submerged()` (the float cannot steer down there; its
    attitude is logged).

    Init is retried every second until it succeeds, and again after
    `REINIT_AFTER_S / cfg.period_s` failed reads in a row (a brown-out resets the chip:
    1 s at the surface, 10 reads under water). A failed read, an
    accelerometer norm outside 0.5..1.5 g (or NaN), or raw data frozen for
    `STUCK_SAMPLES` periods publish nothing and put the device down with the reason. The
    heading uses `cfg.hard_iron_ut` / `cfg.soft_iron` and `cfg.declination_deg`; it is
    NaN in the periods the AK09916 gave no measurement. `time_s` is the loop time at the
    start of the read.
    """
    sensor = Icm20948(spi, cfg)
    correct = MagnetometerCorrection(cfg.hard_iron_ut, cfg.soft_iron)
    declination = cfg.declination_deg
    surface_s, deep_s = cfg.period_s, cfg.submerged_period_s
    frontend: SensorFrontend[ImuReading] = SensorFrontend(
        bus,
        "imu",
        init=sensor.init,
        measure=sensor.measure,
        period_s=surface_s,
        period=lambda: deep_s if submerged() else surface_s,
        timeout_s=cfg.timeout_s,
        init_timeout_s=cfg.timeout_s + INIT_WAITS_S + 0.1,
        log=_log,
        raw=lambda r: r.raw,
        accept=lambda t, r: reading_problem(r),
        publish=lambda t, r: bus.publish(attitude_of(t, r, correct, declination)),
        stuck_samples=STUCK_SAMPLES,
        reinit_after=max(1, round(REINIT_AFTER_S / cfg.period_s)),
    )
    await frontend.run()
