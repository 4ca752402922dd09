"""The temperature modes in the mission task: the law of the active waypoint
(`seabotd.mission.temperature`), fed from the bus, moves its depth set point.

During a dive waypoint with `isotherm` or `yoyo`, each call (the runner's 1 Hz loop)
pairs the latest `WaterTemperature` with the latest valid, fresh `DepthEstimate`, feeds
the law and returns the plan's target with the law's depth (rounded to the millimetre,
so that the runner publishes a `DepthSetpoint` only when it moves): the same phase
"dive", the same waypoint index. A stale sensor (the law holds its set point), its
recovery and each yo-yo turn are logged.
"""

from __future__ import annotations

import logging
import math

from seabotd.bus import Bus
from seabotd.config import ControlConfig
from seabotd.messages import DepthEstimate, WaterTemperature
from seabotd.mission.plan import MissionPlan, Target
from seabotd.mission.temperature import Sample, TemperatureLaw, YoyoLaw, law_for

DEFAULT_ALPHA_M = ControlConfig().alpha_m
"""`[control] alpha_m` by default: the depth controller's scale, which sets the
isotherm law's gain."""

DEPTH_FRESH_S = 2.0
"""A depth estimate older than this is not paired with a temperature reading (the
depth control task publishes one per pressure reading, 5 Hz)."""

SETPOINT_RESOLUTION_DIGITS = 3
"""The set point is published to the millimetre."""

_log = logging.getLogger("seabotd.mission")


class TemperatureModes:
    """The law of the active waypoint's temperature mode, one per waypoint run (made
    when the waypoint begins, dropped when it ends)."""

    def __init__(
        self, bus: Bus, plan: MissionPlan, alpha_m: float = DEFAULT_ALPHA_M, resumed: bool = False
    ) -> None:
        """`resumed`: the mission is taken up after a restart: the first law starts where
        the float already is when that is inside its window (not back at `depth_m`)."""
        self._resumed = resumed
        self._bus = bus
        self._plan = plan
        self._alpha_m = alpha_m
        self._waypoint = -1
        self._law: TemperatureLaw | None = None
        self._stale = False
        self._turns = 0

    @property
    def law(self) -> TemperatureLaw | None:
        """The active law (None outside a temperature-mode waypoint)."""
        return self._law

    def inside_window(self, waypoint: int, depth_m: float) -> bool:
        """Is `depth_m` inside the window of waypoint `waypoint`'s temperature mode?
        False for a waypoint without one."""
        if not 0 <= waypoint < len(self._plan.mission.waypoint):
            return False
        mode = self._plan.mission.waypoint[waypoint].temperature_mode
        return mode is not None and mode.min_depth_m <= depth_m <= mode.max_depth_m

    def target(self, target: Target, now_s: float) -> Target:
        """`target` with the depth of its waypoint's temperature mode, when it has one
        and is a dive; else `target` as it is."""
        waypoints = self._plan.mission.waypoint
        if target.phase != "dive" or not 0 <= target.waypoint < len(waypoints):
            self._drop()
            return target
        waypoint = waypoints[target.waypoint]
        if waypoint.temperature_mode is None:
            self._drop()
            return target
        if self._law is None or self._waypoint != target.waypoint:
            start: float | None = None
            if self._resumed:
                self._resumed = False
                sample = self._sample(now_s)
                if sample is not None and self.inside_window(target.waypoint, sample.depth_m):
                    start = round(sample.depth_m, SETPOINT_RESOLUTION_DIGITS)
                    _log.info(
                        "waypoint %d resumed: its law starts at %.2f m", target.waypoint, start
                    )
            self._law = law_for(
                waypoint, target.limit_velocity_m_s, self._alpha_m, now_s, start_depth_m=start
            )
            self._waypoint = target.waypoint
            self._stale = False
            self._turns = 0
        law = self._law
        assert law is not None
        out = law.update(now_s, self._sample(now_s))
        self._report(target.waypoint, law, out.stale, out.depth_m)
        depth = round(out.depth_m, SETPOINT_RESOLUTION_DIGITS) + 0.0
        return Target(target.phase, target.waypoint, depth, target.limit_velocity_m_s)

    def _sample(self, now_s: float) -> Sample | None:
        temperature = self._bus.latest(WaterTemperature)
        estimate = self._bus.latest(DepthEstimate)
        if temperature is None or estimate is None or not estimate.valid:
            return None
        if now_s - estimate.time_s > DEPTH_FRESH_S or not math.isfinite(estimate.depth_m):
            return None
        return Sample(temperature.time_s, estimate.depth_m, temperature.temperature_c)

    def _drop(self) -> None:
        self._law = None
        self._waypoint = -1

    def _report(self, waypoint: int, law: TemperatureLaw, stale: bool, depth_m: float) -> None:
        if stale != self._stale:
            self._stale = stale
            if stale:
                _log.warning(
                    "waypoint %d: no water temperature (or no valid depth) for more than "
                    "%g s: holding %.2f m",
                    waypoint,
                    law.stale_s,
                    depth_m,
                )
            else:
                _log.info("waypoint %d: water temperature back: %s resumes", waypoint, law.state)
        if isinstance(law, YoyoLaw):
            turns = law.bottom_turns + law.top_turns
            if turns != self._turns:
                self._turns = turns
                _log.info(
                    "waypoint %d: yo-yo turns %s (%d at the bottom, %d at the top)",
                    waypoint,
                    law.state,
                    law.bottom_turns,
                    law.top_turns,
                )
