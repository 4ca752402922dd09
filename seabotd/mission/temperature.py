"""The temperature modes of a waypoint: the depth set point from the water temperature.

Pure: no I/O, no clock. The mission runner feeds a law `Sample`s (the time of a
`WaterTemperature` reading, the depth of the latest valid `DepthEstimate`, the
temperature) and publishes the depth it returns (docs/mission.md, "Temperature modes").

Both laws begin by taking the float to the waypoint's `depth_m` (`approach`): the set
point is `depth_m` until the float is within `APPROACH_TOLERANCE_M` of it. Then:

* **Isotherm** (`IsothermLaw`): the set point moves at gain x (T - T*) / |dT/dz|, the
  gradient dT/dz measured by a least-squares fit of the last `GRADIENT_WINDOW_S` of
  samples (once they span `GRADIENT_SPAN_M`; before that the water is assumed colder
  below, at `PRIOR_GRADIENT_C_M`), towards colder water when the float is too warm and
  warmer water when too cold. The temperature is the mean of the last `SMOOTHING_S`;
  within `ISOTHERM_DEADBAND_C` of the target the set point stays. The gain,
  1 / (4 tau) with tau = alpha pi / (2 v) the depth controller's own time constant near
  its target (eq. 13), makes the two loops critically damped; the set point moves at
  most at `RATE_FRACTION` of the limit velocity, stays within `LEAD_M` of the float and
  within the window (the window's edge is held when the isotherm is outside it).
* **Yo-yo** (`YoyoLaw`): down (set point `max_depth_m`) until `CONFIRM_SAMPLES`
  readings in a row are at or below `cold_c` or the float is within `EDGE_TOLERANCE_M`
  of the window's bottom, then up (set point `min_depth_m`) until as many are at or
  above `warm_c` or it is within `EDGE_TOLERANCE_M` of the top, and again. It starts
  down, unless the water at `depth_m` is already at or below `cold_c`. Two thresholds
  and a run of readings: one noisy reading never turns it.

With no new sample for more than `stale_s` (`TEMPERATURE_STALE_S` by default: no
reading, or no valid depth), a law holds its last set point (`depth_m` before any) and
says so (`Setpoint.stale`) until samples come back.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Literal

from seabotd.immutable import immutable
from seabotd.mission.model import Isotherm, Waypoint, Yoyo

TEMPERATURE_STALE_S = 10.0
"""No sample for longer than this: the law holds its set point (the water-temperature
driver itself declares the sensor stale after 10 periods of 1 s)."""

APPROACH_TOLERANCE_M = 0.5
"""The float has reached the waypoint's depth_m, where a temperature mode begins."""

SMOOTHING_S = 5.0
"""The isotherm law compares the target with the mean temperature over this long."""

ISOTHERM_DEADBAND_C = 0.02
"""Within this of the target temperature the isotherm's set point does not move: ten
times the TSYS01's noise (0.002 degC), a few cm of depth in a thermocline."""

GRADIENT_WINDOW_S = 120.0
"""dT/dz is fitted on the samples of the last two minutes."""

GRADIENT_SPAN_M = 0.5
"""... once they span at least this much depth; before that the last fit is kept."""

MIN_GRADIENT_C_M = 0.005
"""A fitted |dT/dz| below this is no gradient (the sign is not trusted): the last fit is
kept."""

PRIOR_GRADIENT_C_M = -0.1
"""dT/dz before any fit: the water colder below, as it nearly always is."""

GRADIENT_FLOOR_C_M = 0.02
"""|dT/dz| used in the isotherm law's depth error is at least this (a weak gradient
makes a large error, which the rate limit bounds anyway)."""

RATE_FRACTION = 0.5
"""The isotherm's set point moves at most at this fraction of the limit velocity: the
depth controller follows at the limit velocity at most."""

LEAD_M = 1.5
"""The isotherm's set point stays within this of the float (no wind-up when the float
cannot follow)."""

MAX_STEP_S = 2.0
"""The isotherm integrates at most this long between two samples (after a gap)."""

CONFIRM_SAMPLES = 3
"""The yo-yo turns on this many readings in a row beyond its threshold."""

EDGE_TOLERANCE_M = 0.2
"""The yo-yo turns within this of the window's end (the controller nears a target
asymptotically)."""


@immutable
class Sample:
    """One water temperature reading, at `time_s`, with the float's depth then."""

    time_s: float
    depth_m: float
    temperature_c: float


@immutable
class Setpoint:
    """What a law asks for: the depth, whether it is held for lack of samples, and the
    law's state ("approach", "track", "down", "up")."""

    depth_m: float
    stale: bool
    state: str


def _clamp(x: float, low: float, high: float) -> float:
    return min(high, max(low, x))


class _Law:
    """What both laws share: the approach to depth_m, samples in time order, staleness."""

    def __init__(
        self, depth_m: float, min_depth_m: float, max_depth_m: float, start_s: float, stale_s: float
    ) -> None:
        self.depth_m = depth_m
        self.min_depth_m = min_depth_m
        self.max_depth_m = max_depth_m
        self.stale_s = stale_s
        self.setpoint_m = depth_m
        self.state = "approach"
        self._last_s = start_s
        """The time of the last sample taken (the start before any)."""
        self._sampled = False

    def update(self, now_s: float, sample: Sample | None) -> Setpoint:
        """The set point at `now_s`, given the latest sample (None when there is none);
        a sample no newer than the last one taken (or than the start) is ignored."""
        if (
            sample is not None
            and sample.time_s > self._last_s
            and math.isfinite(sample.depth_m)
            and math.isfinite(sample.temperature_c)
        ):
            self._take(sample)
            self._last_s = sample.time_s
            self._sampled = True
        stale = now_s - self._last_s > self.stale_s
        return Setpoint(self.setpoint_m, stale, self.state)

    def _take(self, sample: Sample) -> None:
        if self.state == "approach":
            if abs(sample.depth_m - self.depth_m) > APPROACH_TOLERANCE_M:
                self._approaching(sample)
                return
            self._begin(sample)
        self._step(sample)

    def _approaching(self, sample: Sample) -> None:
        """A sample on the way to depth_m."""

    def _begin(self, sample: Sample) -> None:
        """The float has reached depth_m: the mode begins with this sample."""

    def _step(self, sample: Sample) -> None:
        raise NotImplementedError


class IsothermLaw(_Law):
    """Keep the depth where the water is `mode.temperature_c` (module docstring)."""

    def __init__(
        self,
        mode: Isotherm,
        depth_m: float,
        limit_velocity_m_s: float,
        alpha_m: float,
        start_s: float,
        stale_s: float = TEMPERATURE_STALE_S,
    ) -> None:
        super().__init__(depth_m, mode.min_depth_m, mode.max_depth_m, start_s, stale_s)
        self.target_c = mode.temperature_c
        tau_s = alpha_m * math.pi / (2.0 * limit_velocity_m_s)
        self.gain_s_inv = 1.0 / (4.0 * tau_s)
        self.max_rate_m_s = RATE_FRACTION * limit_velocity_m_s
        self.gradient_c_m: float | None = None
        """The last trusted fit of dT/dz (degC/m, positive: warmer below)."""
        self._samples: deque[Sample] = deque()

    def _approaching(self, sample: Sample) -> None:
        self._record(sample)

    def _begin(self, sample: Sample) -> None:
        self.state = "track"

    def _record(self, sample: Sample) -> None:
        samples = self._samples
        samples.append(sample)
        while samples[0].time_s < sample.time_s - GRADIENT_WINDOW_S:
            samples.popleft()
        depths = [s.depth_m for s in samples]
        if max(depths) - min(depths) < GRADIENT_SPAN_M:
            return
        n = len(samples)
        z_mean = sum(depths) / n
        t_mean = sum(s.temperature_c for s in samples) / n
        var = sum((z - z_mean) ** 2 for z in depths)
        cov = sum((s.depth_m - z_mean) * (s.temperature_c - t_mean) for s in samples)
        slope = cov / var
        if abs(slope) >= MIN_GRADIENT_C_M:
            self.gradient_c_m = slope

    def smoothed_c(self) -> float:
        """The mean temperature over the last SMOOTHING_S of samples."""
        last = self._samples[-1].time_s
        recent = [s.temperature_c for s in self._samples if s.time_s > last - SMOOTHING_S]
        return sum(recent) / len(recent)

    def _step(self, sample: Sample) -> None:
        dt = _clamp(sample.time_s - self._last_s, 0.0, MAX_STEP_S) if self._sampled else 0.0
        self._record(sample)
        error_c = self.smoothed_c() - self.target_c
        sp = self.setpoint_m
        if abs(error_c) > ISOTHERM_DEADBAND_C:
            gradient = self.gradient_c_m if self.gradient_c_m is not None else PRIOR_GRADIENT_C_M
            gradient = math.copysign(max(abs(gradient), GRADIENT_FLOOR_C_M), gradient)
            # Linearised, the isotherm is -(T - T*) / (dT/dz) below the float.
            excess_c = error_c - math.copysign(ISOTHERM_DEADBAND_C, error_c)
            rate = self.gain_s_inv * (-excess_c / gradient)
            sp += _clamp(rate, -self.max_rate_m_s, self.max_rate_m_s) * dt
        sp = _clamp(sp, sample.depth_m - LEAD_M, sample.depth_m + LEAD_M)
        self.setpoint_m = _clamp(sp, self.min_depth_m, self.max_depth_m)


Direction = Literal["down", "up"]


class YoyoLaw(_Law):
    """Profile between `mode.warm_c` and `mode.cold_c` within the window (module
    docstring). `bottom_turns` and `top_turns` count the turns, down to up and up to
    down, since the approach."""

    def __init__(
        self,
        mode: Yoyo,
        depth_m: float,
        start_s: float,
        stale_s: float = TEMPERATURE_STALE_S,
    ) -> None:
        super().__init__(depth_m, mode.min_depth_m, mode.max_depth_m, start_s, stale_s)
        self.warm_c = mode.warm_c
        self.cold_c = mode.cold_c
        self.bottom_turns = 0
        self.top_turns = 0
        self._beyond = 0
        """Readings in a row beyond the threshold of the current direction."""

    def _go(self, direction: Direction) -> None:
        self.state = direction
        self.setpoint_m = self.max_depth_m if direction == "down" else self.min_depth_m
        self._beyond = 0

    def _begin(self, sample: Sample) -> None:
        self._go("up" if sample.temperature_c <= self.cold_c else "down")

    def _step(self, sample: Sample) -> None:
        if self.state == "down":
            cold = sample.temperature_c <= self.cold_c
            self._beyond = self._beyond + 1 if cold else 0
            if (
                self._beyond >= CONFIRM_SAMPLES
                or sample.depth_m >= self.max_depth_m - EDGE_TOLERANCE_M
            ):
                self.bottom_turns += 1
                self._go("up")
        elif self.state == "up":
            warm = sample.temperature_c >= self.warm_c
            self._beyond = self._beyond + 1 if warm else 0
            if (
                self._beyond >= CONFIRM_SAMPLES
                or sample.depth_m <= self.min_depth_m + EDGE_TOLERANCE_M
            ):
                self.top_turns += 1
                self._go("down")


TemperatureLaw = IsothermLaw | YoyoLaw


def law_for(
    waypoint: Waypoint,
    limit_velocity_m_s: float,
    alpha_m: float,
    start_s: float,
    stale_s: float = TEMPERATURE_STALE_S,
    start_depth_m: float | None = None,
) -> TemperatureLaw | None:
    """The law of `waypoint`'s temperature mode, starting at `start_s` from its
    `depth_m` (or `start_depth_m`: where a resumed float already is); None without one.
    `limit_velocity_m_s` is the waypoint's (or the default), `alpha_m` the depth
    controller's (`[control] alpha_m`)."""
    depth = waypoint.depth_m if start_depth_m is None else start_depth_m
    if waypoint.isotherm is not None:
        return IsothermLaw(waypoint.isotherm, depth, limit_velocity_m_s, alpha_m, start_s, stale_s)
    if waypoint.yoyo is not None:
        return YoyoLaw(waypoint.yoyo, depth, start_s, stale_s)
    return None
