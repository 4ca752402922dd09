"""Byte-exact emulator of the TSYS01 behind its bridge, and a water temperature profile.

A conversion samples the true temperature (plus, with an rng, gaussian noise) when it
is commanded and turns it into the 24-bit count the datasheet polynomial maps nearest to
it, so the real driver gives the truth back to within a count (4e-5 degC).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

from seabotd.drivers.tsys01 import (
    CMD_ADC_READ,
    CMD_CONVERT,
    CMD_RESET,
    EXAMPLE_CALIBRATION,
    PROM_ADDRESSES,
    Tsys01Calibration,
    adc_for_temperature,
    encode_prom,
)
from seabotd.sim.faults import FaultGate, FaultSource
from seabotd.sim.i2c import I2CDevice, NackError, sized_reply

CONVERSION_TIME_S = 0.06
"""The bridge answers a conversion's result 60 ms after the command (0 before)."""
NOISE_C = 0.002
_CLOCK_EPS_S = 1e-9
"""A read exactly `conversion_time_s` after the command is on time, whatever the float
rounding of the loop clock."""


def water_temperature_profile(
    depth_m: float, surface_c: float, deep_c: float, thermocline_m: float, width_m: float
) -> float:
    """degC at `depth_m`: `surface_c` above a tanh thermocline centred at `thermocline_m`
    of half-width `width_m`, `deep_c` below it."""
    if width_m <= 0:
        raise ValueError("width_m must be positive")
    x = (depth_m - thermocline_m) / width_m
    return deep_c + (surface_c - deep_c) * 0.5 * (1.0 - math.tanh(x))


class Tsys01Emulator(I2CDevice):
    """The TSYS01 (through its bridge) on an `EmulatedI2CBus`.

    `source()` gives the true water temperature now; `now()` the sim time. Faults,
    checked at every transfer: "nack" NACKs everything, "intermittent" NACKs each transfer
    with its probability, "garbage" makes ADC reads uniformly random, "stuck" repeats the
    result of when it began, "wrong" converts the temperature (degC, noise included) as
    temperature * scale + bias.
    """

    __slots__ = (
        "_cal",
        "_conversion_time_s",
        "_garbage",
        "_gate",
        "_last",
        "_noise_c",
        "_now",
        "_prom",
        "_result",
        "_rng",
        "_source",
        "_started_s",
        "_stuck",
        "conversions",
    )

    def __init__(
        self,
        source: Callable[[], float],
        now: Callable[[], float],
        faults: FaultSource | None = None,
        calibration: Tsys01Calibration = EXAMPLE_CALIBRATION,
        rng: random.Random | None = None,
        noise_c: float = NOISE_C,
        conversion_time_s: float = CONVERSION_TIME_S,
    ) -> None:
        """Without an `rng` the emulator is noiseless (for exact round trips)."""
        self._source = source
        self._now = now
        self._cal = calibration
        self._rng = rng
        self._garbage = rng if rng is not None else random.Random(0x01)
        self._noise_c = noise_c
        self._conversion_time_s = conversion_time_s
        self._prom = {
            register: word.to_bytes(2, "big")
            for register, word in zip(PROM_ADDRESSES, encode_prom(calibration), strict=True)
        }
        self._result: int | None = None
        self._last = 0
        self._started_s = -math.inf
        self._stuck: int | None = None
        self._gate: FaultGate[int] = FaultGate(faults, "TSYS01", lambda: self._last, self._garbage)
        self.conversions = 0

    def _fault(self) -> str | None:
        fault = self._gate.check(self._now())
        self._stuck = self._gate.frozen
        return fault

    def write(self, register: int, data: bytes) -> None:
        fault = self._fault()
        if register == CMD_CONVERT:
            t_c = self._source()
            if self._rng is not None and self._noise_c:
                t_c += self._rng.gauss(0.0, self._noise_c)
            if fault == "wrong":
                t_c = self._gate.distort(t_c)
            self._result = self._last = adc_for_temperature(t_c, self._cal)
            self._started_s = self._now()
            self.conversions += 1
        elif register == CMD_RESET:
            self._result = None
        elif register == CMD_ADC_READ or register in self._prom:
            return  # the command phase of a read, sent without reading
        else:
            raise NackError(f"TSYS01: no command 0x{register:02x}")

    def read(self, register: int, length: int) -> bytes:
        fault = self._fault()
        if register == CMD_ADC_READ:
            if fault == "garbage":
                value = self._garbage.getrandbits(24)
            elif self._result is None:
                value = 0
            elif self._stuck is not None:
                value = self._stuck
            elif self._now() - self._started_s < self._conversion_time_s - _CLOCK_EPS_S:
                value = 0
            else:
                value = self._result
            return sized_reply(value.to_bytes(3, "big"), length)
        prom = self._prom.get(register)
        if prom is None:
            raise NackError(f"TSYS01: no register 0x{register:02x}")
        return sized_reply(prom, length)
