"""The mission state machine, as a pure function of elapsed mission time.

Waypoint i is active from `start + sum(durations[:i])` for its `duration_s`; after the last
one the float surfaces. A waypoint shallower than the control's transition depth z_f
is a surface stop (piston out): the float cannot hold a depth above z_f.
"""

from __future__ import annotations

from dataclasses import replace
from itertools import accumulate
from typing import Literal

from seabotd.immutable import immutable
from seabotd.mission.model import Mission

Phase = Literal["waiting", "dive", "surface", "surfacing"]


@immutable
class Target:
    phase: Phase
    waypoint: int
    depth_m: float
    limit_velocity_m_s: float


class MissionPlan:
    """Maps seconds since the mission start to the active target."""

    def __init__(self, mission: Mission, default_limit_velocity_m_s: float, z_f_m: float) -> None:
        self.mission = mission
        self._ends = tuple(accumulate(w.duration_s for w in mission.waypoint))
        self._default_v = default_limit_velocity_m_s
        self._z_f = z_f_m

    @property
    def transition_depth_m(self) -> float:
        """z_f: waypoints shallower than this are surface stops."""
        return self._z_f

    @property
    def default_limit_velocity_m_s(self) -> float:
        return self._default_v

    @property
    def duration_s(self) -> float:
        return self._ends[-1]

    def waypoint_start_s(self, index: int) -> float:
        return 0.0 if index == 0 else self._ends[index - 1]

    def next_boundary_s(self, elapsed_s: float) -> float:
        """The next time a waypoint begins or ends (inf after the last one)."""
        if elapsed_s < 0:
            return 0.0
        for end in self._ends:
            if elapsed_s < end:
                return end
        return float("inf")

    def target(self, elapsed_s: float) -> Target:
        if elapsed_s < 0:
            return Target("waiting", -1, 0.0, self._default_v)
        for i, end in enumerate(self._ends):
            if elapsed_s < end:
                wp = self.mission.waypoint[i]
                v = wp.limit_velocity_m_s or self._default_v
                phase: Phase = "dive" if wp.depth_m >= self._z_f else "surface"
                return Target(phase, i, wp.depth_m, v)
        return Target("surfacing", -1, 0.0, self._default_v)


def approach(
    target: Target, approach_velocity_m_s: float | None, depth_m: float | None, alpha_m: float
) -> Target:
    """`target` with its limit velocity capped at the waypoint's `approach_velocity_m_s`
    once the float (at `depth_m`, None: unknown) is within `alpha_m`, the vector field's
    approach distance (eq. 13), of the stop; unchanged otherwise."""
    if (
        approach_velocity_m_s is None
        or depth_m is None
        or target.phase != "dive"
        or abs(depth_m - target.depth_m) > alpha_m
        or approach_velocity_m_s >= target.limit_velocity_m_s
    ):
        return target
    return replace(target, limit_velocity_m_s=approach_velocity_m_s)
