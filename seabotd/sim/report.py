"""Per-stop performance of a simulated mission, measured on the true depth.

For each depth stop: time to settle (after which the error stays within
`settle_band_m`), overshoot past the target in the direction of travel, RMS and max
error over the second half of the stop, and the fraction of that half during which the
piston's motor ran (motor time / hold time: never more than 100 %). Pure: fed samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from seabotd.config import FloatConfig
from seabotd.immutable import immutable
from seabotd.mission.plan import MissionPlan

JOIN_LATE_S = 1.0
"""A first sample this long after its stop began: the mission was taken up late."""


@dataclass
class _Stop:
    index: int
    depth_m: float
    start_s: float
    end_s: float
    direction: float
    surface: bool
    mode: str = ""
    last_out_s: float = math.nan
    skipped: bool = False
    overshoot_m: float = 0.0
    n_half: int = 0
    sum_sq: float = 0.0
    max_err_m: float = 0.0
    moving_half_s: float = 0.0
    v_eq_error_m3: float = 0.0


@immutable
class StopSummary:
    waypoint: int
    depth_m: float
    surface: bool
    settle_s: float
    overshoot_m: float
    rms_error_m: float
    max_error_m: float
    piston_moving_fraction: float
    equilibrium_error_m3: float
    mode: str = ""
    """"isotherm" or "yoyo": the depth follows the water, no error is measured."""
    skipped: bool = False
    """Over before the float took the mission up (joined late): nothing to measure."""
    reached_before: bool = False
    """Skipped, and reached before a restart took the mission up."""


@immutable
class MissionSummary:
    stops: tuple[StopSummary, ...]
    motor_time_s: float
    energy_wh: float
    piston_travel_m3: float
    eq20_travel_bound_m3: float
    max_abs_estimate: float
    all_finite: bool


@dataclass
class MissionReport:
    """Accumulates truth samples; `summary()` gives the per-stop table."""

    plan: MissionPlan
    flt: FloatConfig
    start_s: float
    settle_band_m: float = 0.02
    _stops: list[_Stop] = field(default_factory=list)
    _last_volume: float | None = None
    _travel: float = 0.0
    _motor_time: float = 0.0
    _all_finite: bool = True
    _max_abs: float = 0.0
    _cursor: int = 0
    _joined: bool = False
    reached_before: frozenset[int] = frozenset()
    """Stops reached before a restart took the mission up (the state's)."""

    def __post_init__(self) -> None:
        prev = 0.0
        z_f = self.plan.transition_depth_m
        for i, wp in enumerate(self.plan.mission.waypoint):
            start = self.start_s + self.plan.waypoint_start_s(i)
            self._stops.append(
                _Stop(
                    index=i,
                    depth_m=wp.depth_m,
                    start_s=start,
                    end_s=start + wp.duration_s,
                    direction=1.0 if wp.depth_m >= prev else -1.0,
                    surface=wp.depth_m < z_f,
                    mode=(
                        ""
                        if wp.temperature_mode is None
                        else ("isotherm" if wp.isotherm is not None else "yoyo")
                    ),
                    last_out_s=start,
                )
            )
            prev = wp.depth_m

    def _stop_at(self, t: float) -> _Stop | None:
        # Samples come in time order: start the search at the last stop found.
        stops = self._stops
        i = self._cursor
        if i < len(stops) and t < stops[i].start_s:
            i = 0
        while i < len(stops) and t >= stops[i].end_s:
            i += 1
        self._cursor = min(i, len(stops) - 1)
        if i < len(stops) and stops[i].start_s <= t:
            return stops[i]
        return None

    def add_truth(
        self, t: float, depth_m: float, piston_volume_m3: float, motor_time_s: float
    ) -> None:
        step = 0.0 if self._last_volume is None else abs(piston_volume_m3 - self._last_volume)
        self._last_volume = piston_volume_m3
        self._travel += step
        moved_s = max(0.0, motor_time_s - self._motor_time)
        self._motor_time = motor_time_s
        if not self._joined:
            self._join(t, depth_m)
        stop = self._stop_at(t)
        if stop is None or stop.surface or stop.mode:
            return
        err = depth_m - stop.depth_m
        if abs(err) > self.settle_band_m:
            stop.last_out_s = t
        stop.overshoot_m = max(stop.overshoot_m, err * stop.direction)
        if t >= 0.5 * (stop.start_s + stop.end_s):
            stop.n_half += 1
            stop.sum_sq += err * err
            stop.max_err_m = max(stop.max_err_m, abs(err))
            stop.moving_half_s += moved_s

    def _join(self, t: float, depth_m: float) -> None:
        """The first sample: a mission taken up late (`JOIN_LATE_S` after a stop began)
        has the stops already over skipped, and the one under way measured from here, in
        the direction the float has to go (not the one from the stop before, which it
        never reached: its overshoot was the whole way down)."""
        self._joined = True
        for stop in self._stops:
            if stop.end_s <= t:
                stop.skipped = True
            elif stop.start_s + JOIN_LATE_S < t:
                stop.start_s = stop.last_out_s = t
                stop.direction = 1.0 if stop.depth_m >= depth_m else -1.0

    def add_estimate(
        self, t: float, values: tuple[float, ...], equilibrium_error_m3: float
    ) -> None:
        """Track finiteness, and the equilibrium-volume error over each stop's second half."""
        for v in values:
            if not math.isfinite(v):
                self._all_finite = False
            else:
                self._max_abs = max(self._max_abs, abs(v))
        stop = self._stop_at(t)
        if stop is not None and not stop.surface and t >= 0.5 * (stop.start_s + stop.end_s):
            stop.v_eq_error_m3 = max(stop.v_eq_error_m3, abs(equilibrium_error_m3))

    def summary(self) -> MissionSummary:
        flt = self.flt
        rows = []
        for s in self._stops:
            hold = 0.5 * (s.end_s - s.start_s)
            rows.append(
                StopSummary(
                    waypoint=s.index,
                    depth_m=s.depth_m,
                    surface=s.surface,
                    settle_s=s.last_out_s - s.start_s,
                    overshoot_m=max(0.0, s.overshoot_m),
                    rms_error_m=math.sqrt(s.sum_sq / s.n_half) if s.n_half else math.nan,
                    max_error_m=s.max_err_m if s.n_half else math.nan,
                    piston_moving_fraction=s.moving_half_s / hold if hold > 0 else math.nan,
                    equilibrium_error_m3=s.v_eq_error_m3,
                    mode=s.mode,
                    skipped=s.skipped,
                    reached_before=s.skipped and s.index in self.reached_before,
                )
            )
        return MissionSummary(
            stops=tuple(rows),
            motor_time_s=self._motor_time,
            energy_wh=self._motor_time * flt.motor_power_w / 3600.0,
            piston_travel_m3=self._travel,
            eq20_travel_bound_m3=eq20_travel_bound(self.plan, flt),
            max_abs_estimate=self._max_abs,
            all_finite=self._all_finite,
        )


def eq20_travel_bound(plan: MissionPlan, flt: FloatConfig) -> float:
    """Eq. 20 summed over the mission's depth changes: 2 (B/A) v^2 + |chi dz| each."""
    total = 0.0
    prev = 0.0
    for wp in plan.mission.waypoint:
        if wp.depth_m != prev:
            v = wp.limit_velocity_m_s or plan.default_limit_velocity_m_s
            total += 2.0 * flt.b / flt.a * v * v + abs(flt.chi_m2 * (wp.depth_m - prev))
        prev = wp.depth_m
    return total


def format_summary(summary: MissionSummary) -> str:
    lines = [
        "stop  target_m  settle_s  overshoot_cm  rms_cm  max_cm  piston_moving_%",
    ]
    for s in summary.stops:
        if s.surface:
            lines.append(f"{s.waypoint:>4}  {s.depth_m:>8.2f}  (surface stop)")
            continue
        if s.skipped:
            why = (
                "reached before the restart"
                if s.reached_before
                else "skipped: over when the float joined"
            )
            lines.append(f"{s.waypoint:>4}  {s.depth_m:>8.2f}  ({why})")
            continue
        if s.mode:
            lines.append(
                f"{s.waypoint:>4}  {s.depth_m:>8.2f}  ({s.mode}: the depth follows the water)"
            )
            continue
        if not math.isfinite(s.rms_error_m):
            lines.append(
                f"{s.waypoint:>4}  {s.depth_m:>8.2f}  (not measured: the run did not reach "
                "its second half)"
            )
            continue
        lines.append(
            f"{s.waypoint:>4}  {s.depth_m:>8.2f}  {s.settle_s:>8.0f}  {s.overshoot_m * 100:>12.2f}"
            f"  {s.rms_error_m * 100:>6.2f}  {s.max_error_m * 100:>6.2f}"
            f"  {s.piston_moving_fraction * 100:>15.2f}"
        )
    lines.append(
        f"piston: motor {summary.motor_time_s:.0f} s, energy {summary.energy_wh:.3f} Wh, "
        f"travel {summary.piston_travel_m3:.3e} m3 (eq. 20 lower bound "
        f"{summary.eq20_travel_bound_m3:.3e} m3)"
    )
    return "\n".join(lines)
