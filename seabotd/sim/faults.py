"""Fault injection schedule: which fault (PX4 vocabulary) a device suffers at a sim time."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from seabotd.config import FaultConfig

FaultKind = Literal["garbage", "stuck", "nack", "jam"]


class FaultSchedule:
    """The fault windows [start_s, start_s + duration_s) of one device.

    When windows overlap, the one that started first wins. With no fault, `active` is a
    single truth test, since emulators call it at every transfer.
    """

    __slots__ = ("_windows",)

    def __init__(self, faults: Sequence[FaultConfig], device: str) -> None:
        self._windows: tuple[tuple[float, float, FaultKind], ...] = tuple(
            sorted(
                (
                    (
                        f.start_s,
                        math.inf if f.duration_s is None else f.start_s + f.duration_s,
                        f.kind,
                    )
                    for f in faults
                    if f.device == device
                ),
                key=lambda w: w[0],
            )
        )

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

    def active(self, t: float) -> FaultKind | None:
        if not self._windows:
            return None
        for start, end, kind in self._windows:
            if t < start:
                return None
            if t < end:
                return kind
        return None
