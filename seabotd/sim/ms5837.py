"""Byte-exact emulator of the TE MS5837-30BA, fed by the physics model, with injectable faults.

A conversion samples the true pressure (plus gaussian noise) and temperature when it is
commanded and turns them into raw counts by searching the integer D2, then D1, that the
datasheet's second-order compensation maps back to them, so the real driver reads the
truth to within half an output count (5 Pa, 0.005 degC).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

from seabotd.drivers.ms5837 import (
    CMD_ADC_READ,
    CMD_CONVERT_D1_BY_OSR,
    CMD_CONVERT_D2_BY_OSR,
    CMD_RESET,
    CONVERSION_TIME_BY_OSR_S,
    PROM_ADDRESSES,
    REFERENCE_CALIBRATION,
    Ms5837Calibration,
    d1_for_pressure,
    d2_for_temperature,
    encode_prom,
)
from seabotd.sim.faults import FaultGate, FaultSource
from seabotd.sim.i2c import I2CDevice, NackError, sized_reply

_D1 = 1
_D2 = 2
_COMMANDS = {
    **{cmd: (_D1, CONVERSION_TIME_BY_OSR_S[osr]) for osr, cmd in CMD_CONVERT_D1_BY_OSR.items()},
    **{cmd: (_D2, CONVERSION_TIME_BY_OSR_S[osr]) for osr, cmd in CMD_CONVERT_D2_BY_OSR.items()},
}


class Ms5837Emulator(I2CDevice):
    """The MS5837-30BA at its address on an `EmulatedI2CBus`.

    `source()` gives the true (absolute pressure Pa, temperature degC) now; `now()` the sim
    time. Faults, checked at every transfer: "nack" NACKs everything, "intermittent" NACKs
    each transfer with its probability, "garbage" makes ADC reads uniformly random,
    "stuck" repeats the D1 and D2 results of when it began, "wrong" converts the absolute
    pressure (Pa, noise included) as pressure * scale + bias. Every
    OSR is accepted, with its datasheet maximum conversion time (scaled by
    `conversion_scale`, 1 by default).
    """

    __slots__ = (
        "_cal",
        "_gate",
        "_kind",
        "_last",
        "_noise_pa",
        "_now",
        "_prom",
        "_ready_s",
        "_result",
        "_rng",
        "_scale",
        "_source",
        "_stuck",
        "_t_cache",
        "conversions",
    )

    def __init__(
        self,
        source: Callable[[], tuple[float, float]],
        now: Callable[[], float],
        faults: FaultSource | None,
        rng: random.Random,
        noise_pa: float,
        cal: Ms5837Calibration = REFERENCE_CALIBRATION,
        conversion_scale: float = 1.0,
    ) -> None:
        if noise_pa < 0:
            raise ValueError("noise_pa must be >= 0")
        self._source = source
        self._now = now
        self._rng = rng
        self._noise_pa = noise_pa
        self._cal = cal
        self._scale = conversion_scale
        self._prom = {
            register: word.to_bytes(2, "big")
            for register, word in zip(PROM_ADDRESSES, encode_prom(cal), strict=True)
        }
        self._kind: int | None = None
        self._result = 0
        self._ready_s = math.inf
        self._last = {_D1: 0, _D2: 0}
        self._stuck: dict[int, int] | None = None
        self._gate: FaultGate[dict[int, int]] = FaultGate(
            faults, "MS5837", lambda: dict(self._last), rng
        )
        self._t_cache = (math.nan, 0)
        self.conversions = 0

    def _fault(self) -> str | None:
        fault = self._gate.check(self._now())
        self._stuck = self._gate.frozen
        return fault

    def _d2(self, t_c: float) -> int:
        # Water temperature changes slowly: skip the search when it has not.
        cached_t, cached_d2 = self._t_cache
        if t_c == cached_t:
            return cached_d2
        d2 = d2_for_temperature(t_c, self._cal)
        self._t_cache = (t_c, d2)
        return d2

    def write(self, register: int, data: bytes) -> None:
        fault = self._fault()
        command = _COMMANDS.get(register)
        if command is not None:
            kind, conversion_s = command
            pressure_pa, t_c = self._source()
            d2 = self._d2(t_c)
            if kind == _D1:
                if self._noise_pa:
                    pressure_pa += self._rng.gauss(0.0, self._noise_pa)
                if fault == "wrong":
                    pressure_pa = self._gate.distort(pressure_pa)
                value = d1_for_pressure(pressure_pa, d2, self._cal)
            else:
                value = d2
            self._kind = kind
            self._result = value
            self._ready_s = self._now() + conversion_s * self._scale
            self._last[kind] = value
            self.conversions += 1
        elif register == CMD_RESET:
            self._kind = None
            self._result = 0
        elif register == CMD_ADC_READ or register in self._prom:
            return  # the command phase of a read, sent without reading
        else:
            raise NackError(f"MS5837: no command 0x{register:02x}")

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
            elif self._now() < self._ready_s:
                value = 0
            else:
                value = self._result
            return sized_reply(value.to_bytes(3, "big"), length)
        prom = self._prom.get(register)
        if fault == "identity" and prom is not None:
            return bytes(length)  # another chip at this address: its PROM reads zeros
        if prom is None:
            raise NackError(f"MS5837: no register 0x{register:02x}")
        return sized_reply(prom, length)
