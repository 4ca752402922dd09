"""Fault injection schedule: which fault (PX4 vocabulary) a device suffers at a sim time.

Where each kind acts: "nack", "garbage", "stuck", "wrong" and "intermittent" inside the
emulators (`FaultGate`, at every transfer); "slow" in what carries the transfers (the
emulated I2C bus, SPI device and byte streams, which are async and can take time:
`latency_now`), since an emulator answers synchronously.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Sequence
from typing import Generic, Protocol, TypeVar

from seabotd.config import FaultConfig
from seabotd.sim.i2c import NackError

FaultKind = str
"""A kind of `seabotd.devices` (an emulator acts on the kinds it knows)."""
T = TypeVar("T")

_DEFAULT_DROP_SEED = 0x1D
"""Seed of the drops of a gate built without an rng."""


class FaultSource(Protocol):
    """What an emulator needs of a fault schedule (`FaultSchedule`, or a test's own)."""

    def active(self, t: float) -> str | None: ...


def _details(faults: FaultSource | None) -> Callable[[float], FaultConfig | None] | None:
    """`faults.fault_at`, which gives the parameters of the active fault (a
    `FaultSchedule` has it; a test's bare `FaultSource` may not)."""
    at: Callable[[float], FaultConfig | None] | None = getattr(faults, "fault_at", None)
    return at


def fault_config(faults: FaultSource | None, t: float) -> FaultConfig | None:
    """The active fault at `t` with its parameters, when `faults` knows them (None
    otherwise, or without a fault)."""
    at = _details(faults)
    return None if at is None else at(t)


class FaultGate(Generic[T]):
    """An emulator's faults at a transfer, the same way for every device.

    `check(t)` raises the NACK of a "nack" fault, and of an "intermittent" one with its
    `drop_probability` (drawn from `rng`, the emulator's seeded generator), and returns
    the active kind (None without one). While a "stuck" fault lasts, `frozen` holds what
    `snapshot()` gave when it began (the device's last answer), and None otherwise; while
    a "wrong" one lasts, `wrong` is its (scale, bias), which the emulator applies to the
    quantity it measures (`distort`), and None otherwise.
    """

    __slots__ = ("_at", "_faults", "_name", "_rng", "_snapshot", "frozen", "wrong")

    def __init__(
        self,
        faults: FaultSource | None,
        name: str,
        snapshot: Callable[[], T],
        rng: random.Random | None = None,
    ) -> None:
        # An empty schedule is falsy: skipped without a call at every transfer.
        self._faults = faults if faults else None
        self._at = _details(faults)
        self._name = name
        self._snapshot = snapshot
        self._rng = rng if rng is not None else random.Random(_DEFAULT_DROP_SEED)
        self.frozen: T | None = None
        self.wrong: tuple[float, float] | None = None

    def _fault_at(self, t: float, kind: str) -> FaultConfig:
        at = self._at
        fault = None if at is None else at(t)
        if fault is None or fault.kind != kind:
            raise TypeError(
                f"{self._name}: a {kind!r} fault needs its parameters: give the emulator "
                "a FaultSchedule (or a source with fault_at(t))"
            )
        return fault

    def check(self, t: float) -> str | None:
        faults = self._faults
        fault = None if faults is None else faults.active(t)
        if fault is None:
            self.frozen = None
            self.wrong = None
            return None
        if fault == "nack":
            raise NackError(f"{self._name}: injected NACK")
        if fault == "stuck":
            if self.frozen is None:
                self.frozen = self._snapshot()
        else:
            self.frozen = None
        if fault == "wrong":
            config = self._fault_at(t, fault)
            self.wrong = (config.scale, config.bias)
        else:
            self.wrong = None
        if fault == "intermittent":
            p = self._fault_at(t, fault).drop_probability
            if p is not None and self._rng.random() < p:
                raise NackError(f"{self._name}: injected NACK (intermittent)")
        return fault

    def distort(self, value: float) -> float:
        """`value` as a "wrong" device reads it (unchanged without that fault)."""
        wrong = self.wrong
        if wrong is None:
            return value
        return value * wrong[0] + wrong[1]


class FaultSchedule:
    """The fault windows [start_s, start_s + duration_s) of one device.

    When windows overlap, the one that started first wins. With no fault, `active` is a
    single truth test, since emulators call it at every transfer (and `FaultGate` does not
    even call it: an empty schedule is falsy).
    """

    __slots__ = ("_entries", "_kinds", "_windows")

    def __init__(self, faults: Sequence[FaultConfig], device: str) -> None:
        entries = sorted(
            (
                (
                    f.start_s,
                    math.inf if f.duration_s is None else f.start_s + f.duration_s,
                    f,
                )
                for f in faults
                if f.device == device
            ),
            key=lambda w: w[0],
        )
        self._entries: tuple[tuple[float, float, FaultConfig], ...] = tuple(entries)
        self._windows: tuple[tuple[float, float, FaultKind], ...] = tuple(
            (start, end, f.kind) for start, end, f in entries
        )
        self._kinds = frozenset(f.kind for _, _, f in entries)

    @classmethod
    def none(cls) -> FaultSchedule:
        """A schedule without faults."""
        return cls((), "")

    def __bool__(self) -> bool:
        return bool(self._windows)

    @property
    def windows(self) -> tuple[tuple[float, float, FaultKind], ...]:
        """(start_s, end_s, kind), sorted by start."""
        return self._windows

    @property
    def kinds(self) -> frozenset[FaultKind]:
        """Every kind the schedule holds, at any time."""
        return self._kinds

    def active(self, t: float) -> FaultKind | None:
        if not self._windows:
            return None
        for start, end, kind in self._windows:
            if t < start:
                return None
            if t < end:
                return kind
        return None

    def fault_at(self, t: float) -> FaultConfig | None:
        """The fault `active(t)` names, with its parameters."""
        for start, end, fault in self._entries:
            if t < start:
                return None
            if t < end:
                return fault
        return None

    def latency_s(self, t: float) -> float:
        """What a "slow" fault adds to a transfer at `t` (0 without one)."""
        fault = self.fault_at(t)
        if fault is None or fault.kind != "slow" or fault.latency_s is None:
            return 0.0
        return fault.latency_s


def latency_now(faults: FaultSource | None, now: Callable[[], float]) -> Callable[[], float] | None:
    """The latency (s) `faults`' "slow" windows add to a transfer now, or None when it
    has none (a `FaultSchedule` without "slow", or another source): what the emulated
    bus, SPI device and streams take, to cost nothing per transfer without the fault."""
    if not isinstance(faults, FaultSchedule) or "slow" not in faults.kinds:
        return None
    latency_s = faults.latency_s

    def latency() -> float:
        return latency_s(now())

    return latency
