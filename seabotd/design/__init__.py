"""Design rules of the SeaBot paper (sections 3.1, 6, 7) and the mission check.

`design_report(cfg)` applies every rule to a float configuration; `check_mission`
validates a mission against the same envelope and the battery. Both are pure; the
command lines are in `seabotd.design.cli` (docs/design.md).
"""

from seabotd.design.cli import design_main, mission_check_main
from seabotd.design.mission_check import MissionCheck, check_mission
from seabotd.design.rules import (
    Bounds,
    Check,
    ControlRateBound,
    DesignReport,
    Enclosure,
    Energy,
    Hull,
    Note,
    PistonIncrement,
    TerminalVelocity,
    VectorField,
    ascent_time_s,
    cap_min_thickness,
    chi_from_compressibility,
    control_rate_bound,
    design_report,
    dive_energy,
    enclose,
    field_for,
    float_compressibility,
    hull_rules,
    max_depth,
    piston_increment,
    piston_limited_velocity,
    terminal_velocities,
    terminal_velocity,
    tube_min_thickness,
    tube_radial_travel,
)

__all__ = [
    "Bounds",
    "Check",
    "ControlRateBound",
    "DesignReport",
    "Enclosure",
    "Energy",
    "Hull",
    "MissionCheck",
    "Note",
    "PistonIncrement",
    "TerminalVelocity",
    "VectorField",
    "ascent_time_s",
    "cap_min_thickness",
    "check_mission",
    "chi_from_compressibility",
    "control_rate_bound",
    "design_main",
    "design_report",
    "dive_energy",
    "enclose",
    "field_for",
    "float_compressibility",
    "hull_rules",
    "max_depth",
    "mission_check_main",
    "piston_increment",
    "piston_limited_velocity",
    "terminal_velocities",
    "terminal_velocity",
    "tube_min_thickness",
    "tube_radial_travel",
]
