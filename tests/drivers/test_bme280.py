"""Pure part of the BME280 driver: calibration layout, compensation and its inverses."""

from __future__ import annotations

import dataclasses
import itertools

import pytest

from seabotd.drivers.bme280 import (
    ADC16_MAX,
    ADC20_MAX,
    EXAMPLE_CALIBRATION,
    Bme280Calibration,
    Bme280Reading,
    adc_h_for_humidity,
    adc_p_for_pressure,
    adc_t_for_temperature,
    chip_id_error,
    compensate_humidity,
    compensate_pressure,
    compensate_temperature,
    decode_calibration,
    decode_data,
    encode_calibration,
    encode_data,
    implausible,
    measurement_time_s,
)

CAL = EXAMPLE_CALIBRATION

# The example trimming written out by hand, byte by byte (little-endian words).
HAND_TP = bytes.fromhex(
    "706b"  # 0x88 dig_T1 = 27504 = 0x6B70
    "4367"  # 0x8A dig_T2 = 26435 = 0x6743
    "18fc"  # 0x8C dig_T3 = -1000 = 0xFC18
    "7d8e"  # 0x8E dig_P1 = 36477 = 0x8E7D
    "43d6"  # 0x90 dig_P2 = -10685 = 0xD643
    "d00b"  # 0x92 dig_P3 = 3024
    "270b"  # 0x94 dig_P4 = 2855
    "8c00"  # 0x96 dig_P5 = 140
    "f9ff"  # 0x98 dig_P6 = -7
    "8c3c"  # 0x9A dig_P7 = 15500
    "f8c6"  # 0x9C dig_P8 = -14600 = 0xC6F8
    "7017"  # 0x9E dig_P9 = 6000
    "00"  # 0xA0 unused
    "4b"  # 0xA1 dig_H1 = 75
)
HAND_H = bytes.fromhex(
    "6a01"  # 0xE1 dig_H2 = 362
    "00"  # 0xE3 dig_H3 = 0
    "13"  # 0xE4 dig_H4[11:4] (313 = 0x139)
    "29"  # 0xE5 dig_H5[3:0] = 2 | dig_H4[3:0] = 9 (50 = 0x032)
    "03"  # 0xE6 dig_H5[11:4]
    "1e"  # 0xE7 dig_H6 = 30
)


# ---------------------------------------------------------------- Bosch's own integer code


def _cdiv(a: int, b: int) -> int:
    """C integer division (truncates toward zero)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def t_int32(adc_t: int, c: Bme280Calibration) -> tuple[int, int]:
    """Datasheet `BME280_compensate_T_int32`: (t_fine, 0.01 degC)."""
    var1 = (((adc_t >> 3) - (c.dig_T1 << 1)) * c.dig_T2) >> 11
    d = (adc_t >> 4) - c.dig_T1
    var2 = (((d * d) >> 12) * c.dig_T3) >> 14
    t_fine = var1 + var2
    return t_fine, (t_fine * 5 + 128) >> 8


def p_int64(adc_p: int, t_fine: int, c: Bme280Calibration) -> int:
    """Datasheet `BME280_compensate_P_int64`: Pa in Q24.8."""
    var1 = t_fine - 128000
    var2 = var1 * var1 * c.dig_P6
    var2 = var2 + ((var1 * c.dig_P5) << 17)
    var2 = var2 + (c.dig_P4 << 35)
    var1 = ((var1 * var1 * c.dig_P3) >> 8) + ((var1 * c.dig_P2) << 12)
    var1 = (((1 << 47) + var1) * c.dig_P1) >> 33
    p = 1048576 - adc_p
    p = _cdiv(((p << 31) - var2) * 3125, var1)
    var1 = (c.dig_P9 * (p >> 13) * (p >> 13)) >> 25
    var2 = (c.dig_P8 * p) >> 19
    return ((p + var1 + var2) >> 8) + (c.dig_P7 << 4)


def h_int32(adc_h: int, t_fine: int, c: Bme280Calibration) -> int:
    """Datasheet `bme280_compensate_H_int32`: %RH in Q22.10."""
    v = t_fine - 76800
    v = ((((adc_h << 14) - (c.dig_H4 << 20) - (c.dig_H5 * v)) + 16384) >> 15) * (
        (((((v * c.dig_H6) >> 10) * (((v * c.dig_H3) >> 11) + 32768)) >> 10) + 2097152) * c.dig_H2
        + 8192
    ) >> 14
    v = v - (((((v >> 15) * (v >> 15)) >> 7) * c.dig_H1) >> 4)
    v = min(max(v, 0), 419430400)
    return v >> 12


# ---------------------------------------------------------------- compensation


def test_datasheet_example_temperature() -> None:
    t_fine, t_c = compensate_temperature(519888, CAL)
    assert t_fine == 128422  # Bosch's example: var1 + var2 = 128422.27
    assert t_c == pytest.approx(25.0825, abs=1e-4)
    assert round(t_c, 2) == 25.08
    assert t_int32(519888, CAL) == (128422, 2508)


def test_datasheet_example_pressure() -> None:
    t_fine, _ = compensate_temperature(519888, CAL)
    p = compensate_pressure(415148, t_fine, CAL)
    assert p == pytest.approx(100653.27, abs=0.05)
    assert p_int64(415148, t_fine, CAL) / 256 == pytest.approx(p, abs=0.05)


@pytest.mark.parametrize("adc_t", [380_000, 470_000, 519_888, 560_000, 640_000])
@pytest.mark.parametrize("adc_p", [250_000, 330_000, 415_148, 520_000, 650_000])
def test_double_and_integer_versions_agree(adc_t: int, adc_p: int) -> None:
    t_fine, t_c = compensate_temperature(adc_t, CAL)
    fine_int, centi_c = t_int32(adc_t, CAL)
    assert abs(t_fine - fine_int) <= 1
    assert t_c == pytest.approx(centi_c / 100, abs=0.006)
    assert compensate_pressure(adc_p, t_fine, CAL) == pytest.approx(
        p_int64(adc_p, t_fine, CAL) / 256, abs=0.05
    )


HUMID_CAL = dataclasses.replace(CAL, dig_H3=25, dig_H4=-3, dig_H5=-300, dig_H6=-20)
"""Exercises every sign (its low humidities need adc_H < 0: not for round trips)."""
OTHER_CAL = dataclasses.replace(CAL, dig_H1=0, dig_H2=380, dig_H3=25, dig_H5=-30, dig_H6=-20)


@pytest.mark.parametrize("cal", [CAL, HUMID_CAL], ids=["typical", "signed"])
@pytest.mark.parametrize("t_c", [-10.0, 5.0, 20.0, 35.0])
def test_humidity_against_bosch_integer_code(cal: Bme280Calibration, t_c: float) -> None:
    t_fine, _ = compensate_temperature(adc_t_for_temperature(t_c, cal), cal)
    checked = 0
    for adc_h in range(0, 60_001, 250):
        h = compensate_humidity(adc_h, t_fine, cal)
        assert 0.0 <= h <= 100.0
        assert h == pytest.approx(h_int32(adc_h, t_fine, cal) / 1024, abs=0.01), adc_h
        checked += 0.0 < h < 100.0
    assert checked > 50  # the comparison is not only over the clamps


def test_humidity_hand_computation() -> None:
    # At t_fine = 102400 (20 degC), x = 25600: offset = 313 * 64 + 50 / 16384 * 25600,
    # gain = 362 / 65536 * (1 + 30 / 2^26 * 25600), then h = v (1 - 75 v / 2^19).
    offset = 20032 + 78.125
    gain = 362 / 65536 * (1 + 30 * 25600 / 67108864)
    v = (25_500 - offset) * gain
    expected = v * (1 - 75 * v / 524288)
    assert expected == pytest.approx(30.0, abs=0.5)  # a plausible hull
    assert compensate_humidity(25_500, 102400, CAL) == pytest.approx(expected, rel=1e-12)


def test_humidity_is_clamped() -> None:
    assert compensate_humidity(0, 102400, CAL) == 0.0
    assert compensate_humidity(ADC16_MAX, 102400, CAL) == 100.0


def test_pressure_division_by_zero_is_guarded() -> None:
    assert compensate_pressure(415148, 128422, dataclasses.replace(CAL, dig_P1=0)) == 0.0


# ---------------------------------------------------------------- inverses


@pytest.mark.parametrize("cal", [CAL, OTHER_CAL], ids=["typical", "other"])
def test_inverses_round_trip(cal: Bme280Calibration) -> None:
    for t_c, p_pa, h_pct in itertools.product(
        (-40.0, -5.0, 0.0, 20.0, 25.08, 60.0, 85.0),
        (30e3, 70e3, 100653.27, 110e3, 150e3),
        (0.5, 30.0, 75.0, 99.5),
    ):
        adc_t = adc_t_for_temperature(t_c, cal)
        t_fine, t_out = compensate_temperature(adc_t, cal)
        assert t_out == pytest.approx(t_c, abs=0.001)
        p_out = compensate_pressure(adc_p_for_pressure(p_pa, t_fine, cal), t_fine, cal)
        assert p_out == pytest.approx(p_pa, abs=0.2)
        h_out = compensate_humidity(adc_h_for_humidity(h_pct, t_fine, cal), t_fine, cal)
        assert h_out == pytest.approx(h_pct, abs=0.01)


def test_inverses_find_the_example_counts() -> None:
    assert abs(adc_t_for_temperature(25.08247793, CAL) - 519888) <= 1
    assert abs(adc_p_for_pressure(100653.258, 128422, CAL) - 415148) <= 1


def test_inverses_saturate_like_the_adc() -> None:
    assert adc_t_for_temperature(500.0, CAL) == ADC20_MAX
    assert adc_t_for_temperature(-500.0, CAL) == 0
    assert adc_p_for_pressure(1e6, 128422, CAL) == 0  # high pressure is a low count
    assert adc_p_for_pressure(-1e5, 128422, CAL) == ADC20_MAX
    assert adc_h_for_humidity(200.0, 128422, CAL) in (0, ADC16_MAX) or (
        compensate_humidity(adc_h_for_humidity(200.0, 128422, CAL), 128422, CAL) == 100.0
    )
    assert compensate_humidity(adc_h_for_humidity(-5.0, 128422, CAL), 128422, CAL) == 0.0


# ---------------------------------------------------------------- calibration layout


def test_calibration_from_hand_packed_bytes() -> None:
    assert len(HAND_TP) == 26 and len(HAND_H) == 7
    assert decode_calibration(HAND_TP, HAND_H) == CAL
    assert encode_calibration(CAL) == (HAND_TP, HAND_H)


def test_dig_h1_is_at_0xa1_not_0xa0() -> None:
    tp = bytearray(HAND_TP)
    tp[24] = 0xEE  # 0xA0: unused
    assert decode_calibration(bytes(tp), HAND_H).dig_H1 == 75


def test_signed_nibble_packing_of_h4_and_h5() -> None:
    # dig_H4 = -3 = 0xFFD, dig_H5 = -300 = 0xED4: E4 = 0xFF, E5 = 0x4D, E6 = 0xED.
    h = bytes.fromhex("6a0119ff4dedec")
    cal = decode_calibration(HAND_TP, h)
    assert (cal.dig_H3, cal.dig_H4, cal.dig_H5, cal.dig_H6) == (25, -3, -300, -20)
    assert cal == HUMID_CAL
    assert encode_calibration(HUMID_CAL)[1] == h
    # the largest positive 12-bit values
    h = bytes.fromhex("6a01007fff7f7f")
    cal = decode_calibration(HAND_TP, h)
    assert (cal.dig_H4, cal.dig_H5, cal.dig_H6) == (2047, 2047, 127)


def test_calibration_refuses_overflow_and_bad_lengths() -> None:
    with pytest.raises(ValueError, match="dig_H4"):
        encode_calibration(dataclasses.replace(CAL, dig_H4=2048))
    with pytest.raises(ValueError, match="dig_T1"):
        encode_calibration(dataclasses.replace(CAL, dig_T1=-1))
    with pytest.raises(ValueError):
        decode_calibration(HAND_TP[:25], HAND_H)


def test_data_layout() -> None:
    data = bytes.fromhex("655ac07eed006380")
    assert decode_data(data) == (0x655AC, 0x7EED0, 0x6380)
    assert decode_data(data) == (415148, 519888, 25472)
    assert encode_data(415148, 519888, 25472) == data
    # the xlsb's low nibble is not data
    assert decode_data(bytes.fromhex("655acf7eed0f6380")) == (415148, 519888, 25472)


# ---------------------------------------------------------------- identity, timing, limits


def test_chip_ids() -> None:
    assert chip_id_error(0x76, 0x60) is None
    assert chip_id_error(0x76, 0x58) == (
        "BME280 at 0x76: chip id 0x58 is a BMP280 (no humidity sensor): not a leak detector"
    )
    for sample in (0x56, 0x57):
        assert "is a BMP280" in (chip_id_error(0x76, sample) or "")
    other = chip_id_error(0x77, 0x61) or ""
    assert "0x61" in other and "BMP280" not in other


def test_measurement_time() -> None:
    assert measurement_time_s(1, 1, 1) == pytest.approx(9.3e-3)
    assert measurement_time_s(1, 0, 0) == pytest.approx(3.55e-3)
    assert measurement_time_s(16, 16, 16) == pytest.approx(112.8e-3)


@pytest.mark.parametrize(
    ("pa", "t_c", "h", "reason"),
    [
        (70e3, 20.0, 30.0, ""),
        (29e3, 20.0, 30.0, "pressure"),
        (201e3, 20.0, 30.0, "pressure"),
        (70e3, -41.0, 30.0, "temperature"),
        (70e3, 86.0, 30.0, "temperature"),
        (70e3, 20.0, float("nan"), "humidity"),
    ],
)
def test_implausible(pa: float, t_c: float, h: float, reason: str) -> None:
    got = implausible(Bme280Reading(pa, t_c, h, 0, 0, 0))
    assert (reason in got) if reason else got == ""
