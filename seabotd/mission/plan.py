"""The mission state machine, as a pure function of elapsed mission time.

Waypoint i is active from `start + sum(durations[:i])` for its `duration_s`; after the last
one the float surfaces. A waypoint shallower than the control's transition depth z_f
is a surface stop (piston out): the float cannot hold a depth above z_f.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from datetime import datetime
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


LATE_START_S = 60.0
"""A mission with a fixed start taken up this late (a fresh one, not a resumed one) is
reported: the float joins it where its schedule is, the stops before are missed."""


def late_start(plan: MissionPlan, elapsed_s: float) -> str:
    """What to say of a fresh mission with a fixed start, `elapsed_s` after its start
    ("" when it is on time)."""
    if elapsed_s < LATE_START_S:
        return ""
    start = plan.mission.start
    when = start.isoformat().replace("+00:00", "Z") if isinstance(start, datetime) else start
    if elapsed_s >= plan.duration_s:
        return (
            f"the mission starting {when} ended {elapsed_s - plan.duration_s:.0f} s ago "
            f"(it lasts {plan.duration_s:.0f} s): nothing of it is left to run"
        )
    target = plan.target(elapsed_s)
    return (
        f"the mission starting {when} is taken up {elapsed_s:.0f} s late: the float joins "
        f"it at waypoint {target.waypoint} ({target.depth_m:g} m), the stops before it "
        "are missed"
    )


def late_reach(
    plan: MissionPlan, elapsed_s: float, reach_s: Callable[[float, float, float | None], float]
) -> str:
    """What to say when the stop a late float joins (from the surface, `elapsed_s` after
    the start) is left too little time to reach ("" when it has enough, or is no depth
    stop). `reach_s(depth_m, limit velocity, approach velocity)` is how long the float
    needs to arrive there from the surface (`seabotd.design.arrival`)."""
    target = plan.target(elapsed_s)
    if target.phase != "dive":
        return ""
    wp = plan.mission.waypoint[target.waypoint]
    if wp.isotherm is not None or wp.yoyo is not None:
        return ""  # its depth moves with the water: no one time to get there
    left = plan.waypoint_start_s(target.waypoint) + wp.duration_s - elapsed_s
    need = reach_s(target.depth_m, target.limit_velocity_m_s, wp.approach_velocity_m_s)
    if not need > left:
        return ""
    return (
        f"waypoint {target.waypoint} ({target.depth_m:g} m) has {left:.0f} s left: the float "
        f"needs about {need:.0f} s to get there from the surface, and will miss it"
    )
