"""Pure part of the TSYS01 driver: PROM layout, the datasheet polynomial and its inverse."""

from __future__ import annotations

import random

import pytest

from seabotd.drivers.tsys01 import (
    ADC_MAX,
    EXAMPLE_CALIBRATION,
    PROM_ADDRESSES,
    Tsys01Calibration,
    adc_for_temperature,
    decode_prom,
    encode_prom,
    temperature_c,
)

K = EXAMPLE_CALIBRATION


def by_the_formula(adc16: float, k4: int, k3: int, k2: int, k1: int, k0: int) -> float:
    """The datasheet's expression term by term (no Horner), for an independent check."""
    return (
        -2 * k4 * 10**-21 * adc16**4
        + 4 * k3 * 10**-16 * adc16**3
        - 2 * k2 * 10**-11 * adc16**2
        + 1 * k1 * 10**-6 * adc16
        - 1.5 * k0 * 10**-2
    )


def test_datasheet_example() -> None:
    # TSYS01 datasheet: k4..k0 = 28446, 24926, 36016, 32791, 40781; ADC24 = 9378708,
    # ADC16 = 36636 -> 10.58 degC.
    assert Tsys01Calibration(28446, 24926, 36016, 32791, 40781) == K
    t = temperature_c(9378708, K)
    assert round(t, 2) == 10.58
    assert t == pytest.approx(by_the_formula(9378708 / 256, 28446, 24926, 36016, 32791, 40781))
    assert by_the_formula(36636, 28446, 24926, 36016, 32791, 40781) == pytest.approx(
        10.586, abs=1e-3
    )


def test_adc16_36800_is_not_10_58() -> None:
    """The brief's ADC16 = 36800 is not the datasheet's example: it gives 12.05 degC."""
    assert temperature_c(36800 * 256, K) == pytest.approx(12.0548, abs=1e-4)
    assert temperature_c(36800 * 256, K) == pytest.approx(
        by_the_formula(36800, 28446, 24926, 36016, 32791, 40781), abs=1e-9
    )


@pytest.mark.parametrize("adc24", [1, 1000, 4_000_000, 9_378_708, 12_000_000, ADC_MAX])
def test_polynomial_matches_the_formula(adc24: int) -> None:
    assert temperature_c(adc24, K) == pytest.approx(
        by_the_formula(adc24 / 256, 28446, 24926, 36016, 32791, 40781), abs=1e-9
    )


def test_prom_from_hand_packed_bytes() -> None:
    assert PROM_ADDRESSES == (0xA2, 0xA4, 0xA6, 0xA8, 0xAA)
    raw = {  # big-endian words as read at each address
        0xA2: bytes.fromhex("6f1e"),  # k4 = 28446
        0xA4: bytes.fromhex("615e"),  # k3 = 24926
        0xA6: bytes.fromhex("8cb0"),  # k2 = 36016
        0xA8: bytes.fromhex("8017"),  # k1 = 32791
        0xAA: bytes.fromhex("9f4d"),  # k0 = 40781
    }
    words = [int.from_bytes(raw[a], "big") for a in PROM_ADDRESSES]
    assert decode_prom(words) == K
    assert encode_prom(K) == words


def test_prom_refuses_bad_words() -> None:
    with pytest.raises(ValueError):
        decode_prom([1, 2, 3, 4])
    with pytest.raises(ValueError):
        decode_prom([1, 2, 3, 4, 0x10000])
    with pytest.raises(ValueError):
        encode_prom(Tsys01Calibration(1, 2, 3, 4, -1))


def test_polynomial_rises_over_the_whole_adc_range() -> None:
    previous = temperature_c(1, K)
    for adc24 in range(1 + 4099, ADC_MAX, 4099):
        t = temperature_c(adc24, K)
        assert t > previous
        previous = t


def test_inverse_round_trip() -> None:
    for i in range(-50, 401):
        t_c = i / 10.0
        adc = adc_for_temperature(t_c, K)
        assert temperature_c(adc, K) == pytest.approx(t_c, abs=5e-5)
        # nearest: neither neighbour is closer
        for other in (adc - 1, adc + 1):
            assert abs(temperature_c(other, K) - t_c) >= abs(temperature_c(adc, K) - t_c)


def test_inverse_saturates_but_never_gives_zero() -> None:
    assert adc_for_temperature(-1000.0, K) == 1
    assert adc_for_temperature(1000.0, K) == ADC_MAX


def _bisection(t_c: float, cal: Tsys01Calibration) -> int:
    """The inverse by bisection over every count: the reference for the fast one."""
    low, high = 1, ADC_MAX
    if temperature_c(low, cal) >= t_c:
        return low
    if temperature_c(high, cal) <= t_c:
        return high
    while high - low > 1:
        mid = (low + high) // 2
        if temperature_c(mid, cal) < t_c:
            low = mid
        else:
            high = mid
    return low if t_c - temperature_c(low, cal) <= temperature_c(high, cal) - t_c else high


def test_inverse_is_the_bisection_s_count_for_many_sensors() -> None:
    rng = random.Random(7)
    calibrations = [K] + [
        Tsys01Calibration(
            *(round(v * rng.uniform(0.8, 1.2)) for v in (28446, 24926, 36016, 32791, 40781))
        )
        for _ in range(40)
    ]
    for cal in calibrations:
        for _ in range(60):
            t_c = rng.uniform(-45.0, 130.0)
            assert adc_for_temperature(t_c, cal) == _bisection(t_c, cal), (cal, t_c)
        # exactly on a count's temperature, and halfway between two
        adc = rng.randrange(2, ADC_MAX - 1)
        on = temperature_c(adc, cal)
        half = (on + temperature_c(adc + 1, cal)) / 2.0
        for t_c in (on, half):
            assert adc_for_temperature(t_c, cal) == _bisection(t_c, cal)
