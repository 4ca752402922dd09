"""Byte-exact emulator of the TE 89BSD, fed by the physics model, with injectable faults.

A conversion samples the true pressure (plus gaussian noise) and temperature when it is
commanded and turns them into raw counts with the exact inverse of the datasheet
formula, so the real driver's compensation gives the truth back to within one count.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

from seabotd.drivers.bsd89 import (
    CMD_ADC_READ,
    CMD_CONVERT_D1,
    CMD_CONVERT_D2,
    CMD_RESET,
    PA_PER_BAR,
    PROM_ADDRESSES,
    REFERENCE_CALIBRATION,
    Bsd89Calibration,
    d1_for_pressure,
    d2_for_temperature,
    encode_prom,
)
from seabotd.sim.faults import FaultGate, FaultKind, FaultSchedule
from seabotd.sim.i2c import I2CDevice, NackError, sized_reply


class Bsd89Emulator(I2CDevice):
    """The 89BSD at its address on an `EmulatedI2CBus`.

    `source()` gives the true (absolute pressure Pa, temperature degC) now; `now()` the sim
    time. Faults, checked at every transfer: "nack" NACKs everything, "intermittent" NACKs
    each transfer with its probability, "garbage" makes ADC reads uniformly random,
    "stuck" repeats the D1 and D2 results of when it began, "wrong" converts the absolute
    pressure (Pa, noise included) as pressure * scale + bias (the temperature stays right).
    """

    __slots__ = (
        "_cal",
        "_conversion_time_s",
        "_full_scale_bar",
        "_gate",
        "_kind",
        "_last",
        "_noise_pa",
        "_now",
        "_prom",
        "_result",
        "_rng",
        "_source",
        "_started_s",
        "_stuck",
        "_t_cache",
        "conversions",
    )

    def __init__(
        self,
        source: Callable[[], tuple[float, float]],
        now: Callable[[], float],
        faults: FaultSchedule,
        rng: random.Random,
        noise_pa: float,
        cal: Bsd89Calibration = REFERENCE_CALIBRATION,
        conversion_time_s: float = 0.0091,
        full_scale_bar: float = 6.0,
    ) -> None:
        if noise_pa < 0:
            raise ValueError("noise_pa must be >= 0")
        self._source = source
        self._now = now
        self._rng = rng
        self._noise_pa = noise_pa
        self._cal = cal
        self._conversion_time_s = conversion_time_s
        self._full_scale_bar = full_scale_bar
        self._prom = {
            register: word.to_bytes(2, "big")
            for register, word in zip(PROM_ADDRESSES, encode_prom(cal), strict=True)
        }
        self._kind: int | None = None
        self._result = 0
        self._started_s = -math.inf
        self._last = {CMD_CONVERT_D1: 0, CMD_CONVERT_D2: 0}
        self._stuck: dict[int, int] | None = None
        self._gate: FaultGate[dict[int, int]] = FaultGate(
            faults, "89BSD", lambda: dict(self._last), rng
        )
        self._t_cache = (math.nan, 0)
        self.conversions = 0

    def _fault(self) -> FaultKind | None:
        fault = self._gate.check(self._now())
        self._stuck = self._gate.frozen
        return fault

    def _d2(self, t_c: float) -> int:
        # Water temperature changes slowly: skip the square root when it has not.
        cached_t, cached_d2 = self._t_cache
        if t_c == cached_t:
            return cached_d2
        d2 = d2_for_temperature(t_c, self._cal)
        self._t_cache = (t_c, d2)
        return d2

    def write(self, register: int, data: bytes) -> None:
        fault = self._fault()
        if register == CMD_CONVERT_D1:
            pressure_pa, t_c = self._source()
            if self._noise_pa:
                pressure_pa += self._rng.gauss(0.0, self._noise_pa)
            if fault == "wrong":
                pressure_pa = self._gate.distort(pressure_pa)
            value = d1_for_pressure(
                pressure_pa / PA_PER_BAR, self._d2(t_c), self._cal, self._full_scale_bar
            )
        elif register == CMD_CONVERT_D2:
            value = self._d2(self._source()[1])
        elif register == CMD_RESET:
            self._kind = None
            self._result = 0
            return
        elif register == CMD_ADC_READ or register in self._prom:
            return  # the command phase of a read, sent without reading
        else:
            raise NackError(f"89BSD: no command 0x{register:02x}")
        self._kind = register
        self._result = value
        self._started_s = self._now()
        self._last[register] = value
        self.conversions += 1

    def read(self, register: int, length: int) -> bytes:
        fault = self._fault()
        if register == CMD_ADC_READ:
            kind = self._kind
            if fault == "garbage":
                value = self._rng.getrandbits(24)
            elif kind is None:
                value = 0
            elif self._stuck is not None:
                value = self._stuck[kind]
            elif self._now() - self._started_s < self._conversion_time_s:
                value = 0
            else:
                value = self._result
            return sized_reply(value.to_bytes(3, "big"), length)
        prom = self._prom.get(register)
        if fault == "identity" and prom is not None:
            return bytes(length)  # another chip at this address: its PROM reads zeros
        if prom is None:
            raise NackError(f"89BSD: no register 0x{register:02x}")
        return sized_reply(prom, length)
