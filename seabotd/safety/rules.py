"""Safety rules as pure decisions (PX4 failsafe style): inputs in, verdict out.

Two decisions, both without a clock or I/O (time comes in as an argument):

* `evaluate`: the reason for an emergency ascent, or None, rules in order of
  precedence. The caller latches an emergency: once raised, the float surfaces and
  stays up.
* `SurfacingMonitor`: has the float surfaced? Confirmed by physics the float can
  trust, not by a pressure sensor that may be the very thing that failed: the piston
  reported fully out for long enough to rise from the deepest the float may have
  reached (`ascent_s`). When the piston cannot be read at all, the board's own
  firmware watchdog drives it out once the host stops writing; after `blind_s`
  (watchdog, full stroke and ascent) the float is taken to be up, unconfirmed. A
  trustworthy reading that the float is still deep outvotes the piston.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    max_depth_m: float
    max_estimate_outage_s: float
    max_piston_outage_s: float = math.inf
    max_surface_wait_s: float = math.inf
    max_over_range_s: float = 5.0
    max_humidity_pct: float = math.inf
    max_internal_pressure_pa: float = math.inf
    min_pack_v: float = -math.inf


@dataclass(frozen=True, slots=True)
class SafetyInputs:
    depth_m: float | None
    """The depth estimate while it is valid, else None."""
    estimate_outage_s: float
    """How long the float has been submerged without a valid estimate."""
    piston_fault: str = ""
    """Why the piston board is unhealthy ('' while it is healthy)."""
    piston_outage_s: float = 0.0
    """How long the piston has been unhealthy or silent."""
    surface_wait_s: float = 0.0
    """How long the float has waited at the surface for a trustworthy pressure stream."""
    over_range_s: float = 0.0
    """How long the pressure sensor has read beyond its full scale (deeper than it sees)."""
    sinking: bool = False
    """The piston has been out for the ascent time and the float is still deep."""
    humidity_pct: float | None = None
    """Inside the hull, confirmed over a few samples (None: no trustworthy reading)."""
    internal_pressure_pa: float | None = None
    highest_pack_v: float | None = None
    """The best of the four battery packs (every pack is below it)."""


def evaluate(inputs: SafetyInputs, limits: SafetyLimits) -> str | None:
    """The reason for an emergency ascent, or None; rules in order of precedence."""
    if inputs.depth_m is not None and inputs.depth_m > limits.max_depth_m:
        return f"depth {inputs.depth_m:.2f} m beyond the limit of {limits.max_depth_m:g} m"
    if inputs.sinking:
        return "the float stays deep with its piston fully out: too heavy to surface"
    if inputs.over_range_s > limits.max_over_range_s:
        return (
            f"pressure beyond the sensor's full scale for {inputs.over_range_s:.0f} s: "
            "deeper than the sensor can measure"
        )
    if inputs.humidity_pct is not None and inputs.humidity_pct > limits.max_humidity_pct:
        return (
            f"leak: humidity {inputs.humidity_pct:.0f} % in the hull "
            f"(limit {limits.max_humidity_pct:g} %)"
        )
    if (
        inputs.internal_pressure_pa is not None
        and inputs.internal_pressure_pa > limits.max_internal_pressure_pa
    ):
        return (
            f"leak: {inputs.internal_pressure_pa / 100:.0f} mbar in the hull "
            f"(limit {limits.max_internal_pressure_pa / 100:.0f} mbar)"
        )
    if inputs.highest_pack_v is not None and inputs.highest_pack_v < limits.min_pack_v:
        return f"battery: every pack below {limits.min_pack_v:g} V ({inputs.highest_pack_v:.2f} V)"
    if inputs.piston_fault.startswith("jam"):
        return f"piston {inputs.piston_fault}"
    if inputs.piston_outage_s > limits.max_piston_outage_s:
        what = inputs.piston_fault or "no state from the board"
        return f"piston unusable for {inputs.piston_outage_s:.0f} s ({what})"
    if inputs.estimate_outage_s > limits.max_estimate_outage_s:
        return f"no trustworthy depth estimate for {inputs.estimate_outage_s:.0f} s under water"
    if inputs.surface_wait_s > limits.max_surface_wait_s:
        return (
            f"no trustworthy pressure at the surface for {inputs.surface_wait_s:.0f} s: "
            "dive abandoned"
        )
    return None


@dataclass(frozen=True, slots=True)
class Surfacing:
    surfaced: bool
    confirmed_by: str
    """'piston out' (confirmed), 'deadline' (the piston could not be confirmed out), or ''."""
    sinking: bool = False
    """The piston has been out for the ascent time, yet a reading says the float is deep."""


class SurfacingMonitor:
    """Feed `update` with the time and what the piston board says, at any rate."""

    __slots__ = ("_ascent_s", "_blind_s", "_commanded_since", "_out_since")

    def __init__(self, ascent_s: float, blind_s: float) -> None:
        self._ascent_s = ascent_s
        self._blind_s = blind_s
        self._out_since = math.nan
        self._commanded_since = math.nan

    def update(
        self, time_s: float, commanded_out: bool, piston_out: bool | None, deep: bool = False
    ) -> Surfacing:
        """`commanded_out`: the piston is being sent fully out; `piston_out`: the board
        reports it fully out (None: no trustworthy report); `deep`: a trustworthy reading
        says the float is still under water (a heavy float sinks with its piston out),
        which the piston alone cannot outvote."""
        if not commanded_out:
            self._commanded_since = math.nan
            self._out_since = math.nan
            return Surfacing(False, "")
        if math.isnan(self._commanded_since):
            self._commanded_since = time_s
        sinking = False
        if piston_out:
            if math.isnan(self._out_since):
                self._out_since = time_s
            if time_s - self._out_since >= self._ascent_s:
                if not deep:
                    return Surfacing(True, "piston out")
                sinking = True
        else:
            self._out_since = math.nan
        if time_s - self._commanded_since >= self._blind_s:
            return Surfacing(True, "deadline", sinking)
        return Surfacing(False, "", sinking)
