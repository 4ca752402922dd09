"""Safety rules as one pure decision (PX4 failsafe style): inputs in, verdict out.

An emergency is latched by the caller: once raised, the float surfaces and stays up.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    max_depth_m: float
    max_estimate_outage_s: float


@dataclass(frozen=True, slots=True)
class SafetyInputs:
    depth_m: float | None
    estimate_outage_s: float


def evaluate(inputs: SafetyInputs, limits: SafetyLimits) -> str | None:
    """The reason for an emergency ascent, or None; rules in order of precedence."""
    if inputs.depth_m is not None and inputs.depth_m > limits.max_depth_m:
        return f"depth {inputs.depth_m:.2f} m beyond the limit of {limits.max_depth_m:g} m"
    if inputs.estimate_outage_s > limits.max_estimate_outage_s:
        return f"no trustworthy depth estimate for {inputs.estimate_outage_s:.0f} s"
    return None
