"""Plausibility of a pressure stream: is this reading physically possible? Pure.

A reading is plausible when it is finite, within the sensor's range and above a floor
near the atmosphere (no water depth gives less than the air's pressure), and when it
does not jump farther from the last plausible reading than the float can move in the
time between them (`max_rate_pa_s`, plus `jump_noise_pa` for the sensor's noise).

After a gap (no plausible reading for `confirm_gap_s`) there is no reference left to
compare with, and the stream has to earn trust again: it is plausible once
`confirm_samples` consecutive readings agree with each other by the same jump rule,
each within `confirm_samples * confirm_gap_s` (5 s) of the one before: a failed read
between two of them breaks nothing, so an intermittent bus still confirms. Garbage
never does (uniform random counts land within a few hPa of each other far too
rarely); a sensor that came back does within a second.
"""

from __future__ import annotations

import math

from seabotd.immutable import immutable


@immutable
class PlausibilityLimits:
    min_pa: float
    max_pa: float
    max_rate_pa_s: float
    jump_noise_pa: float
    confirm_samples: int
    confirm_gap_s: float


class PressurePlausibility:
    """Feed every reading in time order to `check`, and every failed read to `miss`."""

    __slots__ = (
        "_anchor_p",
        "_anchor_t",
        "_chain",
        "_chain_p",
        "_chain_t",
        "_limits",
        "confirming",
    )

    def __init__(self, limits: PlausibilityLimits) -> None:
        self._limits = limits
        self._anchor_t = -math.inf
        self._anchor_p = math.nan
        self._chain = 0
        self._chain_t = -math.inf
        self._chain_p = math.nan
        self.confirming = False
        """The last reading was refused only because the stream is earning trust again
        (after a gap): no fault, the sensor answered a possible value."""

    def _agrees(self, t0: float, p0: float, t: float, p: float) -> bool:
        lim = self._limits
        return abs(p - p0) <= lim.jump_noise_pa + lim.max_rate_pa_s * max(0.0, t - t0)

    def miss(self) -> None:
        """The device gave no reading. A chain of agreeing readings is not broken by a
        miss, only by two readings more than `confirm_samples * confirm_gap_s` apart
        (5 s; a miss did break it: a
        sensor that NACKed a third of its transfers was hardly ever trusted again, and
        the float sank 1.3 m past a 45 m stop while most of its readings came)."""

    def check(self, time_s: float, pressure_pa: float) -> str:
        """'' when the reading is plausible, else why not (a short phrase)."""
        lim = self._limits
        self.confirming = False
        if not math.isfinite(pressure_pa):
            self._chain = 0
            return "not a number"
        if pressure_pa < lim.min_pa:
            self._chain = 0
            return f"{pressure_pa:.0f} Pa is below the atmosphere's floor of {lim.min_pa:.0f} Pa"
        if pressure_pa > lim.max_pa:
            self._chain = 0
            return f"{pressure_pa:.0f} Pa is beyond the sensor's range of {lim.max_pa:.0f} Pa"
        if (
            self._chain
            and time_s - self._chain_t <= lim.confirm_samples * lim.confirm_gap_s
            and self._agrees(self._chain_t, self._chain_p, time_s, pressure_pa)
        ):
            self._chain += 1
        else:
            self._chain = 1
        self._chain_t = time_s
        self._chain_p = pressure_pa
        recent = time_s - self._anchor_t <= lim.confirm_gap_s
        if (recent and self._agrees(self._anchor_t, self._anchor_p, time_s, pressure_pa)) or (
            self._chain >= lim.confirm_samples
        ):
            self._anchor_t = time_s
            self._anchor_p = pressure_pa
            return ""
        if recent:
            jump = pressure_pa - self._anchor_p
            return f"jump of {jump:+.0f} Pa in {time_s - self._anchor_t:.1f} s"
        self.confirming = True
        return f"confirming ({self._chain}/{lim.confirm_samples} agreeing readings)"
