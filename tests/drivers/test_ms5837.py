"""Pure part of the MS5837-30BA driver: CRC-4, PROM, integer compensation and its inverses."""

from __future__ import annotations

import random

import pytest

from seabotd.drivers.ms5837 import (
    ADC_MAX,
    REFERENCE_CALIBRATION,
    Ms5837Calibration,
    cdiv,
    compensate,
    convert,
    crc4,
    d1_for_pressure,
    d2_for_temperature,
    decode_prom,
    encode_prom,
    temperature_counts,
)

D1, D2 = 4958179, 6815414

# ---------------------------------------------------------------- the datasheet vector


def test_datasheet_vector_first_order() -> None:
    # C's int64 arithmetic (truncating division): checked against the same expressions
    # compiled with gcc, which print P=39998 TEMP=1982.
    assert compensate(D1, D2, REFERENCE_CALIBRATION, second_order=False) == (39998, 1982)


def test_the_datasheets_1981_is_floor_division() -> None:
    """The hardware notes' TEMP = 1981 needs dT * C6 / 2^23 = -18.58 floored; C truncates
    it to -18, so a C (and this) driver reads 1982. P = 39998 either way."""
    c = REFERENCE_CALIBRATION
    dt = D2 - c.C5 * 256
    assert dt == -5962
    assert 2000 + dt * c.C6 // (1 << 23) == 1981
    assert 2000 + cdiv(dt * c.C6, 1 << 23) == 1982


def test_datasheet_vector_second_order() -> None:
    # TEMP < 2000: Ti = 3 dT^2 / 2^33 = 0, OFFi = 3 * 18^2 / 2 = 486, SENSi = 5 * 324 / 8 =
    # 202: too small to move P by a count.
    assert compensate(D1, D2, REFERENCE_CALIBRATION) == (39998, 1982)
    assert convert(D1, D2, REFERENCE_CALIBRATION) == (399980.0, 19.82)


def test_truncating_division() -> None:
    assert [cdiv(7, 2), cdiv(-7, 2), cdiv(7, -2), cdiv(-7, -2)] == [3, -3, -3, 3]
    assert cdiv(-8, 2) == -4 and cdiv(0, -5) == 0
    # Negative dT: OFF and SENS differ from floor division by one count.
    c = REFERENCE_CALIBRATION
    dt = D2 - c.C5 * 256
    assert cdiv(c.C4 * dt, 128) == -1041207 != c.C4 * dt // 128
    assert cdiv(c.C3 * dt, 256) == -473420 != c.C3 * dt // 256


def reference_second_order(d1: int, d2: int, c: Ms5837Calibration) -> tuple[int, int]:
    """The datasheet's second order written out again, with floats truncated by int()."""
    dt = d2 - c.C5 * 256
    temp = 2000 + int(dt * c.C6 / 2**23)
    off = c.C2 * 2**16 + int(c.C4 * dt / 2**7)
    sens = c.C1 * 2**15 + int(c.C3 * dt / 2**8)
    if temp < 2000:
        ti = int(3 * dt * dt / 2**33)
        offi = int(3 * (temp - 2000) ** 2 / 2)
        sensi = int(5 * (temp - 2000) ** 2 / 2**3)
        if temp < -1500:
            offi += 7 * (temp + 1500) ** 2
            sensi += 4 * (temp + 1500) ** 2
    else:
        ti = int(2 * dt * dt / 2**37)
        offi = int((temp - 2000) ** 2 / 2**4)
        sensi = 0
    p = int((int(d1 * (sens - sensi) / 2**21) - (off - offi)) / 2**13)
    return p, temp - ti


@pytest.mark.parametrize(
    "d2", [4_500_000, 5_600_000, 6_000_000, 6_815_414, 6_821_376, 7_300_000, 8_000_000]
)
def test_second_order_branches_match_the_formula(d2: int) -> None:
    c = REFERENCE_CALIBRATION
    for d1 in (4_000_000, D1, 7_000_000):
        assert compensate(d1, d2, c) == pytest.approx(reference_second_order(d1, d2, c), abs=1)
    assert temperature_counts(d2, c) == compensate(D1, d2, c)[1]


def test_second_order_branches_are_all_exercised() -> None:
    c = REFERENCE_CALIBRATION
    temps = {d2: compensate(D1, d2, c, second_order=False)[1] for d2 in (4_500_000, 7_300_000)}
    assert temps[4_500_000] < -1500 and temps[7_300_000] > 2000
    # at -25 degC the second order moves the temperature by degrees
    assert temperature_counts(4_500_000, c) - temps[4_500_000] < -300


# ---------------------------------------------------------------- CRC-4 and PROM

GOLDEN_CRC = [
    # (words, CRC) from the AN520 / Blue Robotics C crc4() compiled with gcc.
    ([0x0340, 34982, 36352, 20328, 22354, 26646, 26146], 9),
    ([0x0000, 1, 2, 3, 4, 5, 6], 9),
    ([0x0FFF, 65535, 0, 4660, 43981, 1, 32768], 15),
    ([0x1234, 0xBEEF, 0x0001, 0x8000, 0x7FFF, 0xFFFF, 0x5A5A], 15),
    ([0x0ABC, 40000, 30000, 20000, 10000, 5000, 2500], 14),
    ([0x0000, 0, 0, 0, 0, 0, 1], 15),
]


@pytest.mark.parametrize(("words", "crc"), GOLDEN_CRC)
def test_crc4_matches_the_reference_c(words: list[int], crc: int) -> None:
    assert crc4(words) == crc
    # the stored nibble is ignored by the computation
    assert crc4([words[0] ^ 0xF000, *words[1:]]) == crc


def test_encode_decode_round_trip_with_crc() -> None:
    words = encode_prom(REFERENCE_CALIBRATION)
    assert words == [0x9340, 34982, 36352, 20328, 22354, 26646, 26146]
    assert decode_prom(words) == REFERENCE_CALIBRATION
    assert REFERENCE_CALIBRATION.version == 0x1A
    rng = random.Random(7)
    for _ in range(200):
        cal = Ms5837Calibration(*(rng.randrange(1 << 16) for _ in range(6)), rng.randrange(4096))
        assert decode_prom(encode_prom(cal)) == cal


def test_corrupted_proms_are_refused() -> None:
    good = encode_prom(REFERENCE_CALIBRATION)
    with pytest.raises(ValueError, match="CRC"):
        decode_prom([good[0] ^ 0x1000, *good[1:]])  # wrong stored CRC
    detected = 0
    flips = 0
    for i in range(7):
        for bit in range(12 if i == 0 else 16):
            words = list(good)
            words[i] ^= 1 << bit
            flips += 1
            try:
                decode_prom(words)
            except ValueError:
                detected += 1
    assert (detected, flips) == (flips, 108)  # every single-bit error is caught
    with pytest.raises(ValueError, match="7 words"):
        decode_prom(good[:6])
    with pytest.raises(ValueError):
        encode_prom(Ms5837Calibration(1 << 16, 0, 0, 0, 0, 0))


# ---------------------------------------------------------------- inverses


def test_inverses_read_back_within_half_a_count() -> None:
    c = REFERENCE_CALIBRATION
    rng = random.Random(11)
    worst_pa = worst_c = 0.0
    for _ in range(3000):
        t_c = rng.uniform(-5.0, 40.0)
        pa = rng.uniform(0.0, 30e5)
        d2 = d2_for_temperature(t_c, c)
        d1 = d1_for_pressure(pa, d2, c)
        p_read, t_read = convert(d1, d2, c)
        worst_pa = max(worst_pa, abs(p_read - pa))
        worst_c = max(worst_c, abs(t_read - t_c))
    # the output counts are 10 Pa and 0.01 degC: nearest count, so at most half of one
    assert worst_pa <= 5.0 + 1e-6
    assert worst_c <= 0.005 + 1e-9
    assert worst_pa > 4.0  # (the bound is tight: the grid is really 10 Pa)


def test_inverse_d1_is_the_physical_one() -> None:
    # The real-valued inverse of the datasheet vector lies within the D1 band of P = 39998.
    c = REFERENCE_CALIBRATION
    d1 = d1_for_pressure(399_980.0, D2, c)
    assert compensate(d1, D2, c)[0] == 39998
    assert abs(d1 - D1) < 20


def test_inverse_d1_saturates() -> None:
    c = REFERENCE_CALIBRATION
    assert d1_for_pressure(1e8, D2, c) == ADC_MAX
    assert d1_for_pressure(-1e7, D2, c) == 1
    assert convert(ADC_MAX, D2, c)[0] > 80e5  # the ADC saturates near 83 bar
