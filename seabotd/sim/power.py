"""Byte-exact emulator of the power board (firmware 0x09), and a pure battery model.

The emulator follows the register map of `seabotd.drivers.power`: reads auto-increment
over 0x00..0x09 (the four voltage counts, the flash state, the power state) and 0xC0 is
the version; unknown registers read as 0. A write is a register byte and values for
consecutive registers; a bare register byte is ignored.

Its watchdog counts the time since the last acknowledged read; when it reaches the set
minutes (default 60) the board power-cycles the Pi (`pi_power_cycles`, and the time of
each in `power_cycle_times`) and the count restarts. Writes do not feed it. A sleep
request (0x00 = 2) cuts the Pi's power `cut_delay_s` later and restores it
`wakeup_s` after the cut; while the power is off the watchdog does not count, and it
restarts at the wake-up.

Faults, from any object with `active(t) -> 'nack' | 'garbage' | 'stuck' | None` (a
`seabotd.sim.faults.FaultSchedule`, for instance), checked at every transfer: "nack"
NACKs every transfer (and so does not feed the watchdog); "garbage" makes every read
return bytes from a seeded `random.Random`; "stuck" is a hung firmware whose I2C
transmit buffer is no longer refilled: every read returns the block of the last read
before the fault (zeros if there was none), whatever the register; "intermittent" NACKs
each transfer with its probability; "wrong" reads every pack's voltage as
volts * scale + bias (V). Writes land under garbage and stuck.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Sequence

from seabotd.drivers.power import (
    FIRMWARE_VERSION,
    PACKS,
    POWER_ON,
    POWER_SLEEP,
    REG_CUT_DELAY,
    REG_FLASH_COUNT,
    REG_FLASH_LED,
    REG_POWER,
    REG_VERSION,
    REG_WAKEUP_HOURS,
    REG_WAKEUP_MINUTES,
    REG_WAKEUP_SECONDS,
    REG_WATCHDOG,
    cell_voltage_from_soc,
    encode_voltages,
)
from seabotd.sim.faults import FaultGate, FaultSource
from seabotd.sim.i2c import I2CDevice, sized_reply

DEFAULT_RNG_SEED = 0x39
"""Seed of the garbage generator when no `rng` is given (the board's address)."""
DEFAULT_WATCHDOG_MIN = 60

DROP_FACTOR = 2.0 / 3.0
"""A "drop" fault: each 3-cell pack reads as if one cell had failed short."""


class BatteryModel:
    """Four equal packs in parallel duty, `capacity_wh` in total; no clock, no I/O.

    Each pack's voltage is `cells_per_pack` times the LiPo open-circuit curve of
    `seabotd.drivers.power` at its state of charge. `drain(energy_wh)` takes the energy
    equally from every pack (a pack that is empty gives nothing). Call the model for the
    four voltages (it is the emulator's battery callable).
    """

    __slots__ = ("_cells", "_energy", "_pack_wh")

    def __init__(
        self,
        capacity_wh: float,
        cells_per_pack: int = 3,
        soc: float | Sequence[float] = 1.0,
    ) -> None:
        if not capacity_wh > 0.0:
            raise ValueError(f"capacity {capacity_wh} Wh must be positive")
        if cells_per_pack < 1:
            raise ValueError(f"cells_per_pack must be at least 1, got {cells_per_pack}")
        socs = (soc,) * PACKS if isinstance(soc, int | float) else tuple(soc)
        if len(socs) != PACKS or not all(0.0 <= s <= 1.0 for s in socs):
            raise ValueError(f"soc must be one or {PACKS} values in 0..1, got {soc!r}")
        self._cells = cells_per_pack
        self._pack_wh = capacity_wh / PACKS
        self._energy = [s * self._pack_wh for s in socs]

    @property
    def remaining_wh(self) -> float:
        return sum(self._energy)

    @property
    def pack_energy_wh(self) -> tuple[float, ...]:
        return tuple(self._energy)

    def restore(self, pack_energy_wh: list[float]) -> None:
        if len(pack_energy_wh) != PACKS:
            raise ValueError(f"{PACKS} packs expected")
        self._energy = [min(max(float(e), 0.0), self._pack_wh) for e in pack_energy_wh]

    def soc(self) -> tuple[float, ...]:
        return tuple(e / self._pack_wh for e in self._energy)

    def volts(self) -> tuple[float, ...]:
        return tuple(self._cells * cell_voltage_from_soc(s) for s in self.soc())

    def __call__(self) -> tuple[float, ...]:
        return self.volts()

    def drain(self, energy_wh: float) -> None:
        if not energy_wh >= 0.0 or not math.isfinite(energy_wh):
            raise ValueError(f"drained energy {energy_wh} Wh must be finite and >= 0")
        share = energy_wh / PACKS
        self._energy = [max(e - share, 0.0) for e in self._energy]


class PowerBoardEmulator(I2CDevice):
    """The power board on an `EmulatedI2CBus`; time comes from `now` (the loop clock)."""

    __slots__ = (
        "_battery",
        "_cut_at",
        "_cycle_times",
        "_fed_at",
        "_frozen",
        "_gate",
        "_last_block",
        "_now",
        "_off",
        "_rng",
        "_wake_at",
        "cut_delay_s",
        "flash_count",
        "flash_on",
        "power_state",
        "reads",
        "wakeup_hms",
        "wakeups",
        "watchdog_min",
    )

    def __init__(
        self,
        now: Callable[[], float],
        battery: Callable[[], Sequence[float]],
        faults: FaultSource | None = None,
        rng: random.Random | None = None,
    ) -> None:
        self._now = now
        self._battery = battery
        self._rng = random.Random(DEFAULT_RNG_SEED) if rng is None else rng
        self._fed_at = now()
        self._frozen: bytes | None = None
        self._gate: FaultGate[bytes] = FaultGate(
            faults,
            "power board",
            lambda: b"" if self._last_block is None else self._last_block,
            self._rng,
        )
        self._last_block: bytes | None = None
        self._cut_at: float | None = None
        self._wake_at = math.inf
        self._off: list[tuple[float, float]] = []
        """(power cut, wake-up) of each sleep, for the world's energy account."""
        self.watchdog_min = DEFAULT_WATCHDOG_MIN
        self._cycle_times: list[float] = []
        self.power_state = POWER_ON
        self.flash_on = False
        self.flash_count = 0
        self.wakeup_hms = [0, 0, 0]
        self.cut_delay_s = 0
        self.wakeups = 0
        self.reads = 0

    # ------------------------------------------------------------ observation

    @property
    def power_cycle_times(self) -> list[float]:
        """When the watchdog power-cycled the Pi, up to now."""
        self._update()
        return list(self._cycle_times)

    @property
    def pi_power_cycles(self) -> int:
        """How many times the watchdog power-cycled the Pi so far."""
        return len(self.power_cycle_times)

    @property
    def pi_power_cycled(self) -> bool:
        return self.pi_power_cycles > 0

    @property
    def wakeup_s(self) -> int:
        h, m, s = self.wakeup_hms
        return h * 3600 + m * 60 + s

    @property
    def sleep_requested(self) -> bool:
        self._update()
        return self.power_state == POWER_SLEEP

    @property
    def pi_powered(self) -> bool:
        """False between the power cut of a sleep request and the wake-up."""
        self._update()
        return self._cut_at is None or self._now() < self._cut_at

    def pi_powered_at(self, t: float) -> bool:
        """Whether the Pi had (or will have, as things stand) its power at loop time `t`."""
        return not any(cut <= t < wake for cut, wake in self._off)

    def block(self, dropped: bool = False, wrong: tuple[float, float] | None = None) -> bytes:
        """The 10 bytes at 0x00..0x09 now: voltage counts, flash state, power state.
        `dropped`: every pack lost one of its three cells (a "drop" fault); `wrong`:
        (scale, bias), every pack reads volts * scale + bias (a "wrong" fault)."""
        self._update()
        volts = tuple(v * DROP_FACTOR if dropped else v for v in self._battery())
        if wrong is not None:
            scale, bias = wrong
            volts = tuple(v * scale + bias for v in volts)
        return encode_voltages(volts) + bytes((int(self.flash_on), self.power_state))

    # ------------------------------------------------------------ time

    def _update(self) -> None:
        t = self._now()
        while True:
            due = self._fed_at + 60.0 * self.watchdog_min
            cut = self._cut_at
            if cut is not None and cut <= min(due, t):
                if t < self._wake_at:
                    return  # the Pi is off: nothing to watch
                self._fed_at = self._wake_at
                self._cut_at = None
                self._wake_at = math.inf
                self.power_state = POWER_ON
                self.wakeups += 1
                continue
            if due > t:
                return
            self._cycle_times.append(due)
            self._fed_at = due

    # ------------------------------------------------------------ I2C

    def _fault(self) -> str | None:
        fault = self._gate.check(self._now())
        self._frozen = self._gate.frozen
        return fault

    def write(self, register: int, data: bytes) -> None:
        self._fault()
        self._update()
        for i, value in enumerate(data):
            reg = register + i
            if reg == REG_POWER:
                if value == POWER_ON:
                    if self._cut_at is not None and self._off:
                        self._off.pop()  # the sleep asked is called off before its cut
                    self.power_state = POWER_ON
                    self._cut_at = None
                    self._wake_at = math.inf
                elif value == POWER_SLEEP:
                    if self._cut_at is not None and self._off:
                        self._off.pop()  # asked again: the new request replaces it
                    self.power_state = POWER_SLEEP
                    self._cut_at = self._now() + self.cut_delay_s
                    self._wake_at = self._cut_at + self.wakeup_s
                    self._off.append((self._cut_at, self._wake_at))
            elif reg == REG_FLASH_LED:
                self.flash_on = value != 0
            elif reg == REG_FLASH_COUNT:
                self.flash_count = value
            elif reg in (REG_WAKEUP_HOURS, REG_WAKEUP_MINUTES, REG_WAKEUP_SECONDS):
                self.wakeup_hms[reg - REG_WAKEUP_HOURS] = value
            elif reg == REG_CUT_DELAY:
                self.cut_delay_s = value
            elif reg == REG_WATCHDOG and value > 0:
                self.watchdog_min = value

    def read(self, register: int, length: int) -> bytes:
        fault = self._fault()
        self._update()
        self.reads += 1
        self._fed_at = self._now()
        if register == REG_VERSION:
            version = FIRMWARE_VERSION - 1 if fault == "identity" else FIRMWARE_VERSION
            true = sized_reply(bytes((version,)), length)
        else:
            block = self.block(dropped=fault == "drop", wrong=self._gate.wrong)
            true = sized_reply(block[register:], length) if register < len(block) else bytes(length)
        if fault == "stuck" and self._frozen is not None:
            return sized_reply(self._frozen, length)
        self._last_block = true
        if fault == "garbage":
            return self._rng.randbytes(length)
        return true
