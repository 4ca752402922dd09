"""The mission file, version 2: ordered steps, nestable loops, since_start_s, the new
waypoint keys, their one-line refusals, the expansion and the round trip (docs/mission.md)."""

from __future__ import annotations

import math
import re
import time
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from seabotd.cli import main
from seabotd.config import Config, MissionLimits
from seabotd.design import check_mission
from seabotd.errors import MissionError
from seabotd.mission.accept import accept_mission
from seabotd.mission.model import (
    MAX_LEGS,
    MAX_LOOP_DEPTH,
    MAX_WAYPOINTS,
    Isotherm,
    Loop,
    Mission,
    Waypoint,
    WaypointStep,
    Yoyo,
    check_limits,
    count_waypoints,
    distinct_legs,
    expand_steps,
    format_mission,
    load_mission,
    mission_data,
    parse_mission,
    waypoint_origin,
)
from seabotd.mission.plan import MissionPlan

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "seabotd" / "data" / "missions"
DOC = REPO / "docs" / "mission.md"


def wp(depth: float, duration: float = 60.0, **extra: object) -> dict[str, object]:
    return {"depth_m": depth, "duration_s": duration, **extra}


def at(depth: float, since: float) -> dict[str, object]:
    """A waypoint ending `since` seconds after the mission start."""
    return {"depth_m": depth, "since_start_s": since}


def loop(repeat: object, *steps: dict[str, Any], **extra: object) -> dict[str, object]:
    return {"repeat": repeat, **extra, "step": list(steps)}


def program(*steps: object, **extra: object) -> dict[str, object]:
    return {"version": 2, **extra, "step": list(steps)}


def refused(data: dict[str, object]) -> str:
    with pytest.raises(MissionError) as info:
        parse_mission(data, "m.toml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("m.toml: ")
    return message


def depths(mission: Mission) -> list[float]:
    return [w.depth_m for w in mission.waypoint]


# -- expansion -----------------------------------------------------------------------------


def test_loose_waypoints_and_loops_keep_their_order() -> None:
    mission = parse_mission(program(wp(1), loop(2, wp(5), wp(6)), wp(2), loop(1, wp(7)), wp(0)))
    assert depths(mission) == [1, 5, 6, 5, 6, 2, 7, 0]
    assert mission.version == 2
    assert mission.duration_s == 8 * 60


def test_repetition_k_adds_k_increments_and_nested_increments_add_up() -> None:
    inner = loop(2, wp(3), depth_increment_m=-1.0)
    mission = parse_mission(program(wp(1), loop(3, wp(5), inner, depth_increment_m=2.0)))
    #            outer k=0        k=1            k=2
    assert depths(mission) == [1, 5, 3, 2, 7, 5, 4, 9, 7, 6]
    assert count_waypoints(mission.step or ()) == 10


def test_the_expanded_waypoints_carry_every_field() -> None:
    step = wp(4, 90, limit_velocity_m_s=0.03, approach_velocity_m_s=0.01, seafloor=True)
    mission = parse_mission(program(loop(2, step, depth_increment_m=0.5)))
    expected = Waypoint(
        depth_m=4.5,
        duration_s=90.0,
        limit_velocity_m_s=0.03,
        approach_velocity_m_s=0.01,
        seafloor=True,
    )
    assert mission.waypoint[1] == expected
    assert mission.waypoint[0] == expected.model_copy(update={"depth_m": 4.0})


def test_the_new_waypoint_keys_default_to_unset() -> None:
    (waypoint,) = parse_mission(program(wp(4))).waypoint
    assert waypoint.approach_velocity_m_s is None
    assert waypoint.seafloor is False


def test_a_depth_a_loop_changes_is_rounded_to_the_micrometre() -> None:
    mission = parse_mission(program(loop(4, wp(0.3), depth_increment_m=-0.1)))
    assert depths(mission) == [0.3, 0.2, 0.1, 0.0]  # 0.3 - 3 * 0.1 would be -5.6e-17
    assert math.copysign(1.0, depths(mission)[-1]) == 1.0
    assert mission.legs == 4  # 0 -> 0.3 -> 0.2 -> 0.1 -> 0
    kept = parse_mission(program(loop(2, wp(1.23456789), depth_increment_m=1.0)))
    assert depths(kept) == [1.23456789, 2.234568]  # repetition 0 keeps the depth as written


def test_equal_expanded_waypoints_are_shared_not_copied() -> None:
    mission = parse_mission(program(loop(1000, wp(5), wp(0))))
    assert len(mission.waypoint) == 2000
    assert len({id(w) for w in mission.waypoint}) == 2
    assert mission.legs == 2


def test_a_loop_of_a_version_1_list_is_the_same_mission() -> None:
    stops = [wp(10, 1200, limit_velocity_m_s=0.04), wp(2.5, 300)]
    flat = parse_mission({"version": 1, "waypoint": stops})
    assert parse_mission(program(*stops)).waypoint == flat.waypoint
    assert parse_mission(program(loop(1, *stops))).waypoint == flat.waypoint


def test_the_plan_runs_the_expanded_waypoints() -> None:
    mission = parse_mission(program(loop(3, wp(2, 100), wp(0, 50)), at(1, 600)))
    plan = MissionPlan(mission, default_limit_velocity_m_s=0.04, z_f_m=0.3)
    assert plan.duration_s == 600.0
    assert plan.target(0).depth_m == 2.0
    assert plan.target(120).phase == "surface"
    assert plan.target(160).depth_m == 2.0
    assert plan.target(460).waypoint == 6 and plan.target(460).depth_m == 1.0
    assert plan.target(600).phase == "surfacing"


# -- since_start_s -------------------------------------------------------------------------


def test_since_start_s_ends_a_waypoint_at_a_fixed_time_after_the_start() -> None:
    mission = parse_mission(
        program(
            wp(5, 1000),
            {"depth_m": 0.0, "since_start_s": 3600},
            loop(2, wp(8, 600)),
            {"depth_m": 0.0, "since_start_s": 7200.5},
        )
    )
    assert [w.duration_s for w in mission.waypoint] == [1000, 2600, 600, 600, 2400.5]
    plan = MissionPlan(mission, 0.04, 0.3)
    assert plan.waypoint_start_s(2) == 3600.0
    assert plan.duration_s == mission.duration_s == 7200.5


def test_since_start_s_may_start_the_mission() -> None:
    mission = parse_mission(program({"depth_m": 1.0, "since_start_s": 45}, wp(2, 5)))
    assert [w.duration_s for w in mission.waypoint] == [45.0, 5.0]


@pytest.mark.parametrize("since", [1000, 999.5, 1])
def test_since_start_s_not_after_the_previous_end_is_refused_with_the_index(
    since: float,
) -> None:
    data = program(loop(2, wp(5, 500)), {"depth_m": 0.0, "since_start_s": since})
    assert refused(data) == (
        f"m.toml: step.1.since_start_s: waypoint 2 would end {since:g} s after the start, "
        "not after the end of the one before (1000 s): since_start_s must increase"
    )


def test_since_start_s_making_a_stop_longer_than_30_days_is_refused() -> None:
    ok = program(wp(5, 100), {"depth_m": 0.0, "since_start_s": 100 + 30 * 86400})
    assert parse_mission(ok).waypoint[1].duration_s == 30 * 86400
    data = program(wp(5, 100), {"depth_m": 0.0, "since_start_s": 101 + 30 * 86400})
    assert refused(data) == (
        "m.toml: step.1.since_start_s: waypoint 1 would last 2592001 s, longer than 30 days "
        "(2592000 s), the longest stop"
    )


def test_since_start_s_is_refused_in_a_loop() -> None:
    data = program(loop(2, loop(3, wp(1), {"depth_m": 2.0, "since_start_s": 100})))
    assert refused(data) == (
        "m.toml: step.0.step.0.step.1.since_start_s: since_start_s is not allowed in a loop "
        "(every repetition would end at the same time): give duration_s (docs/mission.md)"
    )


def test_a_waypoint_gives_exactly_one_end() -> None:
    assert refused(program(wp(1, since_start_s=100))) == (
        "m.toml: step.0: give duration_s or since_start_s, not both"
    )
    assert refused(program(loop(2, {"depth_m": 1.0}))) == (
        "m.toml: step.0.step.0: a waypoint needs duration_s or since_start_s"
    )


# -- refusals ------------------------------------------------------------------------------


HUGE = 10**12


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (program(loop("3", wp(1))), "step.0.repeat: Input should be a valid integer"),
        (program(loop(2.0, wp(1))), "step.0.repeat: Input should be a valid integer"),
        (program(loop(True, wp(1))), "step.0.repeat: Input should be a valid integer"),
        (program({"step": [wp(1)]}), "step.0.repeat: Field required"),
        (
            program({"depth_increment_m": 1.0}),
            "step.0.repeat: Field required; m.toml: step.0.step: Field required",
        ),
        (program(loop(0, wp(1))), "step.0.repeat: Input should be greater than or equal to 1"),
        (program(loop(-2, wp(1))), "step.0.repeat: Input should be greater than or equal to 1"),
        (program(loop(2)), "step.0.step: a loop needs at least one step"),
        (program({"repeat": 2, "step": wp(1)}), "step.0.step: Input should be a valid tuple"),
        (
            program(loop(2, wp(1), depth_increment_m="1")),
            "step.0.depth_increment_m: Input should be a valid number",
        ),
        (
            program(loop(2, wp(1), depth_increment_m=math.inf)),
            "step.0.depth_increment_m: Input should be a finite number",
        ),
        (
            program(loop(2, wp(1), depth_increment_m=11_001)),
            "step.0.depth_increment_m: Input should be less than or equal to 11000",
        ),
        (
            program(loop(2, wp(1), colour="red")),
            "step.0.colour: unknown key",
        ),
        (
            program(loop(2, wp(1, colour="red"))),
            "step.0.step.0.colour: unknown key",
        ),
        (
            program(loop(2, wp(1), depth_m=4.0)),
            "step.0.depth_m: depth_m belongs to a waypoint, and this step is a loop (it has "
            "repeat/step): write the loop's waypoints as its own steps (docs/mission.md)",
        ),
        (
            program(wp(1), 3),
            "step.1: a step is a table: a waypoint (depth_m and duration_s or since_start_s) "
            "or a loop (repeat and step)",
        ),
        (program(), "step: at least one step is required"),
        ({"version": 2}, "step: Field required"),
        ({"version": 2, "step": "all of them"}, "step: Input should be a valid tuple"),
        (
            {"version": 2, "waypoint": [wp(1)]},
            "waypoint: version 2 lists its waypoints and loops as [[step]], in order "
            "(docs/mission.md)",
        ),
        (program(wp(1), name="dive"), "name: unknown key"),
        (program(wp(-1)), "step.0.depth_m: Input should be greater than or equal to 0"),
        (program(wp(1, 0)), "step.0.duration_s: Input should be greater than 0"),
        (program(wp(1, math.nan)), "step.0.duration_s: Input should be a finite number"),
        (
            program({"depth_m": 1.0, "since_start_s": -5}),
            "step.0.since_start_s: Input should be greater than 0",
        ),
        (
            program({"depth_m": 1.0, "since_start_s": math.inf}),
            "step.0.since_start_s: Input should be a finite number",
        ),
        (
            program(wp(1, approach_velocity_m_s=0)),
            "step.0.approach_velocity_m_s: Input should be greater than 0",
        ),
        (program(wp(1, seafloor="yes")), "step.0.seafloor: Input should be a valid boolean"),
        (program(wp(1, seafloor=1)), "step.0.seafloor: Input should be a valid boolean"),
        (
            program(wp(1), start="2019-10-10T15:06:00"),
            "start: start must be 'now' or an RFC 3339 UTC time "
            "('2019-10-10T15:06:00' has no time zone (write it in UTC, ending in Z))",
        ),
        (
            program(loop(HUGE, wp(1), wp(2))),
            f"step.0: repeat {HUGE} of 2 waypoints makes {2 * HUGE} waypoints, more than the "
            f"limit of {MAX_WAYPOINTS} (docs/mission.md)",
        ),
        (
            program(loop(3, loop(HUGE, wp(1)))),
            f"step.0.step.0: repeat {HUGE} of 1 waypoint makes {HUGE} waypoints, more than "
            f"the limit of {MAX_WAYPOINTS} (docs/mission.md)",
        ),
        (
            program(loop(101, loop(100, wp(1)))),
            f"step.0: repeat 101 of 100 waypoints makes 10100 waypoints, more than the limit "
            f"of {MAX_WAYPOINTS} (docs/mission.md)",
        ),
        (
            program(loop(5000, wp(1), wp(2)), wp(3)),
            f"step: 10001 waypoints once the loops are expanded, more than the limit of "
            f"{MAX_WAYPOINTS} (docs/mission.md)",
        ),
        (
            program(loop(MAX_LEGS + 1, wp(1), depth_increment_m=0.01)),
            f"step: {MAX_LEGS + 1} distinct legs (from depth, to depth, limit velocity) once "
            f"the loops are expanded, more than the limit of {MAX_LEGS} (docs/mission.md)",
        ),
    ],
)
def test_refusals_are_one_line_naming_the_key(data: dict[str, object], message: str) -> None:
    assert refused(data) == f"m.toml: {message}"


def test_a_huge_repeat_is_refused_at_once() -> None:
    start = time.perf_counter()
    for repeat in (10**12, 2**63 - 1, 10**100):
        with pytest.raises(MissionError, match=rf"repeat {repeat} of 7 waypoints"):
            parse_mission(program(loop(repeat, *(wp(i) for i in range(7)))))
    assert time.perf_counter() - start < 1.0


def test_counting_does_not_expand() -> None:
    steps = (
        Loop(
            repeat=100, step=(Loop(repeat=100, step=(WaypointStep(depth_m=1.0, duration_s=1.0),)),)
        ),
    )
    assert count_waypoints(steps) == 10_000
    assert len(expand_steps(steps)) == 10_000


def test_a_negative_depth_names_the_waypoint_the_loop_and_the_repetition() -> None:
    data = program(wp(1), loop(3, wp(2), wp(0.5), depth_increment_m=-1.0))
    assert refused(data) == (
        "m.toml: step.1.step.1.depth_m: 0.5 m + 1 × -1 m is -0.5 m, above the surface, in "
        "repetition 1 of step.1 (repetitions count from 0; docs/mission.md)"
    )


def test_a_negative_depth_in_nested_loops_names_every_repetition() -> None:
    inner = loop(3, wp(2.0), depth_increment_m=-0.75)
    data = program(loop(4, inner, depth_increment_m=-0.25))
    # 2 + j * -0.25 + k * -0.75: (0, 2) gives 0.5, (1, 2) 0.25, (2, 2) 0, (3, 2) -0.25.
    assert refused(data) == (
        "m.toml: step.0.step.0.step.0.depth_m: 2 m + 3 × -0.25 m + 2 × -0.75 m is -0.25 m, "
        "above the surface, in repetition 3 of step.0, repetition 2 of step.0.step.0 "
        "(repetitions count from 0; docs/mission.md)"
    )
    assert depths(parse_mission(program(loop(3, inner, depth_increment_m=-0.25))))[-1] == 0.0


def nested(levels: int) -> dict[str, object]:
    step: dict[str, object] = wp(1)
    for _ in range(levels):
        step = loop(1, step)
    return step


def test_loops_nest_up_to_the_limit() -> None:
    assert MAX_LOOP_DEPTH == 8
    assert depths(parse_mission(program(nested(MAX_LOOP_DEPTH)))) == [1.0]
    path = ".".join(["step.0"] * (MAX_LOOP_DEPTH + 1))
    assert refused(program(nested(MAX_LOOP_DEPTH + 1))) == (
        f"m.toml: {path}: a loop nested 9 deep, more than the limit of 8 (docs/mission.md)"
    )


def test_thousands_of_nested_loops_are_refused_before_validation() -> None:
    start = time.perf_counter()
    message = refused(program(nested(50_000)))
    assert message.endswith(": a loop nested 9 deep, more than the limit of 8 (docs/mission.md)")
    assert time.perf_counter() - start < 1.0


def test_too_many_written_waypoints_are_refused_before_validation() -> None:
    # Not even valid waypoints: the count is the only complaint.
    assert refused(program(*[{"depth_m": "x"}] * (MAX_WAYPOINTS + 1))) == (
        f"m.toml: step: {MAX_WAYPOINTS + 1} waypoints written, more than the limit of "
        f"{MAX_WAYPOINTS} (docs/mission.md)"
    )


def test_the_most_waypoints_is_accepted_once_expanded() -> None:
    mission = parse_mission(program(loop(MAX_WAYPOINTS // 2, wp(1), wp(2))))
    assert len(mission.waypoint) == MAX_WAYPOINTS


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "mission.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_refusals_from_a_toml_file_name_the_file_and_the_key(tmp_path: Path) -> None:
    text = (
        "version = 2\n[[step]]\nrepeat = 2\n[[step.step]]\ndepth_m = 1.0\nduration_s = 60\n"
        "[[step.step]]\ndepth_m = 2.0\nduration_s = 60\ndepth = 3\n"
    )
    path = write(tmp_path, text)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert str(info.value) == f"{path}: step.0.step.1.depth: unknown key"


def test_sub_steps_of_a_waypoint_make_it_a_loop_with_waypoint_keys(tmp_path: Path) -> None:
    # [[step.step]] after a waypoint's [[step]] adds to that waypoint: refused, clearly.
    text = "version = 2\n[[step]]\ndepth_m = 1.0\nduration_s = 60\n[[step.step]]\ndepth_m = 2.0\n"
    with pytest.raises(MissionError, match=r"step\.0\.depth_m: depth_m belongs to a waypoint"):
        load_mission(write(tmp_path, text))


def test_thousands_of_nested_toml_tables_are_one_line(tmp_path: Path) -> None:
    headers = "".join(f"[[{'.'.join(['step'] * n)}]]\nrepeat = 1\n" for n in range(1, 201))
    path = write(tmp_path, "version = 2\n" + headers)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert str(info.value).endswith(
        "a loop nested 9 deep, more than the limit of 8 (docs/mission.md)"
    )


@pytest.mark.parametrize(
    "value",
    [
        "[" * 100_000 + "]" * 100_000,
        "[" + "{ repeat = 1, step = [" * 3000 + "]}" * 3000 + "]",
    ],
)
def test_toml_nested_too_deeply_for_the_toml_reader_is_one_line(tmp_path: Path, value: str) -> None:
    path = write(tmp_path, f"version = 2\nstep = {value}\n")
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert str(info.value) == f"{path}: malformed TOML: nested too deeply to read"


def test_a_version_2_mission_built_in_python() -> None:
    step = (
        WaypointStep(depth_m=3.0, duration_s=10.0),
        Loop(repeat=2, step=(WaypointStep(depth_m=1.0, duration_s=5.0),)),
    )
    mission = Mission.model_validate({"version": 2, "step": step})
    assert depths(mission) == [3.0, 1.0, 1.0]
    assert mission.step == step
    with pytest.raises(ValidationError, match="lists its waypoints and loops as"):
        Mission(version=2, step=step, waypoint=mission.waypoint)


# -- messages that name a waypoint ---------------------------------------------------------


def test_waypoint_origin() -> None:
    mission = parse_mission(program(wp(1), loop(2, wp(2), loop(2, wp(3)))))
    assert [waypoint_origin(mission, i) for i in range(len(mission.waypoint))] == [
        "step.0",
        "step.1.step.0, repetition 0 of step.1",
        "step.1.step.1.step.0, repetition 0 of step.1, repetition 0 of step.1.step.1",
        "step.1.step.1.step.0, repetition 0 of step.1, repetition 1 of step.1.step.1",
        "step.1.step.0, repetition 1 of step.1",
        "step.1.step.1.step.0, repetition 1 of step.1, repetition 0 of step.1.step.1",
        "step.1.step.1.step.0, repetition 1 of step.1, repetition 1 of step.1.step.1",
    ]
    assert waypoint_origin(parse_mission({"version": 1, "waypoint": [wp(1), wp(2)]}), 1) == (
        "waypoint.1"
    )
    with pytest.raises(IndexError):
        waypoint_origin(mission, 7)
    with pytest.raises(IndexError):
        waypoint_origin(mission, -1)


def test_check_limits_names_where_a_waypoint_is_written() -> None:
    mission = parse_mission(program(wp(1), loop(3, wp(10), depth_increment_m=10.0)))
    with pytest.raises(MissionError) as info:
        check_limits(mission, MissionLimits(max_depth_m=25.0), "m.toml")
    assert str(info.value) == (
        "m.toml: waypoint 3 (step.1.step.0, repetition 2 of step.1): depth_m 30 is beyond "
        "the configured limit of 25 m"
    )
    check_limits(mission, MissionLimits(max_depth_m=30.0))


# -- the bundled Guerledan mission as a loop ------------------------------------------------


def test_guerledan_loop_is_the_flat_guerledan_mission() -> None:
    flat = load_mission(MISSIONS / "guerledan.toml")
    looped = load_mission(MISSIONS / "guerledan-loop.toml")
    assert looped.version == 2 and flat.version == 1
    assert looped.step is not None and len(looped.step) == 1
    assert isinstance(looped.step[0], Loop) and looped.step[0].repeat == 8
    assert len(looped.waypoint) == len(flat.waypoint) == 56
    fields = ("depth_m", "duration_s", "limit_velocity_m_s", "approach_velocity_m_s", "seafloor")
    for a, b in zip(looped.waypoint, flat.waypoint, strict=True):
        assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields]
    assert looped.waypoint == flat.waypoint
    assert looped.duration_s == flat.duration_s == 17 * 3600
    assert looped.start == flat.start
    assert looped.legs == flat.legs == 7


def test_guerledan_loop_passes_the_same_checks() -> None:
    cfg = Config()
    flat = load_mission(MISSIONS / "guerledan.toml")
    looped = load_mission(MISSIONS / "guerledan-loop.toml")
    accept_mission(looped, cfg, "guerledan-loop.toml")
    a, b = check_mission(looped, cfg), check_mission(flat, cfg)
    assert a.ok and a.violations == b.violations
    assert a.predicted_duration_s == b.predicted_duration_s
    assert a.predicted_energy_wh == b.predicted_energy_wh


def test_mission_check_reads_a_version_2_file(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["mission", "check", str(MISSIONS / "guerledan-loop.toml")])
    out, _ = capsys.readouterr()
    assert code == 0
    assert "all 56 stops reached" in out


def test_mission_check_refuses_a_bad_version_2_file_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (
        "version = 2\n[[step]]\nrepeat = 1000000000000\n"
        "[[step.step]]\ndepth_m = 1.0\nduration_s = 1\n"
    )
    code = main(["mission", "check", str(write(tmp_path, text))])
    _, err = capsys.readouterr()
    assert code == 2
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert "step.0: repeat 1000000000000 of 1 waypoint makes" in err


def test_a_version_2_mission_runs_in_the_simulator(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (
        'version = 2\nstart = "now"\n[[step]]\nrepeat = 2\ndepth_increment_m = 1.0\n'
        "[[step.step]]\ndepth_m = 1.0\nduration_s = 400\n"
        "[[step]]\ndepth_m = 0.0\nsince_start_s = 1000\n"
    )
    mission = write(tmp_path, text)
    args = ["--sim", "--speed", "max", "--no-progress", "--log-dir", str(tmp_path / "logs")]
    code = main([*args, "--mission", str(mission)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "(0.28 h, 3 waypoints)" in err  # since_start_s = 1000 s
    rows = [line.split()[:2] for line in out.splitlines() if re.match(r"\s+\d+\s", line)]
    assert rows == [["0", "1.00"], ["1", "2.00"], ["2", "0.00"]]
    assert len(list((tmp_path / "logs").glob("*.mcap"))) == 1


# -- the documentation ---------------------------------------------------------------------


def doc_examples() -> list[dict[str, Any]]:
    return [
        tomllib.loads(block) for block in re.findall(r"```toml\n(.*?)```", DOC.read_text(), re.S)
    ]


def test_the_documented_examples_read_as_documented() -> None:
    v1, v2, wait, temperature = (parse_mission(data, "doc") for data in doc_examples())
    assert depths(v1) == [10.0, 0.0]
    assert len(v2.waypoint) == 1 + 4 * (1 + 3 * 2 + 1) + 1 == 34
    assert depths(v2)[1:9] == [10.0, 12.0, 8.0, 12.0, 8.0, 12.0, 8.0, 6.0]
    assert depths(v2)[-9:] == [17.5, 19.5, 15.5, 19.5, 15.5, 19.5, 15.5, 13.5, 0.0]
    assert v2.duration_s == 18_000
    assert waypoint_origin(v2, 9) == "step.1.step.0, repetition 1 of step.1"
    text = " ".join(DOC.read_text().split())
    assert "`waypoint 9 (step.1.step.0, repetition 1 of step.1)`" in text
    isotherm, yoyo = temperature.waypoint
    assert isotherm.isotherm == Isotherm(temperature_c=12.5, min_depth_m=5.0, max_depth_m=25.0)
    assert yoyo.yoyo == Yoyo(warm_c=14.0, cold_c=11.0, min_depth_m=3.0, max_depth_m=25.0)
    assert (isotherm.depth_m, yoyo.depth_m) == (18.0, 3.0)
    surface = wait.waypoint[0]
    assert surface.wait is not None and (surface.wait.gnss_fix_s, surface.wait.iridium) == (
        300.0,
        True,
    )


def test_the_documented_messages_are_the_real_ones() -> None:
    text = " ".join(DOC.read_text().split())
    huge = refused(program(loop(10**12, *(wp(i) for i in range(7)))))
    assert f"`{huge}`" in text
    negative = refused(program(wp(1), loop(2, wp(0.5), depth_increment_m=-1.0)))
    documented = negative.split(" (repetitions count from 0")[0]
    assert f"`{documented} (repetitions count from 0; ...)`" in text


# -- properties ----------------------------------------------------------------------------

HALVES = st.integers(0, 40).map(lambda n: n / 2)  # exact in binary: no rounding to argue about


def waypoints() -> st.SearchStrategy[dict[str, object]]:
    return st.fixed_dictionaries(
        {"depth_m": HALVES, "duration_s": st.integers(1, 7200).map(float)},
        optional={
            "limit_velocity_m_s": st.sampled_from([0.02, 0.04, 0.1]),
            "approach_velocity_m_s": st.sampled_from([0.01, 0.05]),
            "seafloor": st.booleans(),
        },
    )


def steps(
    levels: int, increments: st.SearchStrategy[float]
) -> st.SearchStrategy[dict[str, object]]:
    if levels == 0:
        return waypoints()
    inner = steps(levels - 1, increments)
    loops = st.fixed_dictionaries(
        {"repeat": st.integers(1, 3), "step": st.lists(inner, min_size=1, max_size=3)},
        optional={"depth_increment_m": increments},
    )
    return st.one_of(waypoints(), loops)


def programs(increments: st.SearchStrategy[float]) -> st.SearchStrategy[list[dict[str, object]]]:
    return st.lists(steps(3, increments), min_size=1, max_size=4)


def product_count(entries: list[dict[str, object]]) -> int:
    """The documented formula: 1 per waypoint, repeat times the count of its steps per loop."""
    total = 0
    for e in entries:
        if "repeat" in e:
            total += int(e["repeat"]) * product_count(e["step"])  # type: ignore[call-overload, arg-type]
        else:
            total += 1
    return total


def reference(entries: list[dict[str, Any]], offset: float = 0.0) -> list[tuple[Any, ...]]:
    """A naive expansion: (depth, duration, limit, approach, seafloor) per waypoint."""
    out: list[tuple[Any, ...]] = []
    for e in entries:
        if "repeat" in e:
            for k in range(e["repeat"]):
                out += reference(e["step"], offset + k * e.get("depth_increment_m", 0.0))
        else:
            out.append(
                (
                    e["depth_m"] + offset,
                    e["duration_s"],
                    e.get("limit_velocity_m_s"),
                    e.get("approach_velocity_m_s"),
                    e.get("seafloor", False),
                )
            )
    return out


def as_tuple(w: Waypoint) -> tuple[Any, ...]:
    return (w.depth_m, w.duration_s, w.limit_velocity_m_s, w.approach_velocity_m_s, w.seafloor)


@settings(max_examples=150, deadline=None)
@given(programs(HALVES))
def test_the_expansion_is_the_product_formula_and_the_naive_expansion(
    entries: list[dict[str, Any]],
) -> None:
    expected = reference(entries)
    mission = parse_mission(program(*entries))
    assert len(mission.waypoint) == product_count(entries) == len(expected)
    assert count_waypoints(mission.step or ()) == len(expected)
    assert [as_tuple(w) for w in mission.waypoint] == expected
    assert mission.duration_s == sum(e[1] for e in expected)


@settings(max_examples=150, deadline=None)
@given(programs(st.integers(-6, 2).map(lambda n: n / 2)))
def test_a_program_is_refused_exactly_when_a_depth_comes_out_negative(
    entries: list[dict[str, Any]],
) -> None:
    expected = reference(entries)
    negative = [i for i, e in enumerate(expected) if e[0] < 0]
    if negative:
        message = refused(program(*entries))
        assert "depth_m: " in message and "above the surface, in repetition" in message
        assert f"is {expected[negative[0]][0]:g} m, above the surface" in message
    else:
        mission = parse_mission(program(*entries))
        assert [as_tuple(w) for w in mission.waypoint] == [(e[0] + 0.0, *e[1:]) for e in expected]


@settings(max_examples=150, deadline=None)
@given(
    programs(st.integers(-2, 4).map(lambda n: n / 4)),
    st.sampled_from(["now", "2019-10-10T15:06:00Z"]),
)
def test_a_version_2_mission_round_trips_through_its_file(
    entries: list[dict[str, object]], start: str
) -> None:
    try:
        mission = parse_mission(program(*entries, start=start))
    except MissionError:
        return  # a negative depth: refused above
    text = format_mission(mission)
    assert parse_mission(tomllib.loads(text)) == mission
    assert parse_mission(mission_data(mission)) == mission


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.fixed_dictionaries(
            {
                "depth_m": st.floats(0, 1000, allow_nan=False),
                "duration_s": st.floats(0.001, 30 * 86400),
            },
            optional={"limit_velocity_m_s": st.floats(1e-4, 10)},
        ),
        min_size=1,
        max_size=60,
    ),
    st.sampled_from(["now", "2019-10-10T15:06:00Z", "2099-12-31T23:59:59.5Z"]),
)
def test_a_version_1_file_parses_as_it_always_did(
    stops: list[dict[str, float]], start: str
) -> None:
    # Version 1 means the waypoints as written, one per table, in order; the same list as
    # version-2 steps is the same mission to run.
    data: dict[str, object] = {"version": 1, "start": start, "waypoint": stops}
    mission = parse_mission(data)
    assert mission.step is None
    assert mission.waypoint == tuple(Waypoint.model_validate(s) for s in stops)
    assert mission.duration_s == sum(s["duration_s"] for s in stops)
    legs = distinct_legs(mission.waypoint)
    as_version_2 = parse_mission(program(*stops, start=start))
    assert as_version_2.waypoint == mission.waypoint
    assert as_version_2.start == mission.start and mission.legs == legs
    assert parse_mission(tomllib.loads(format_mission(mission))) == mission
    assert mission_data(mission)["waypoint"] == [{k: v + 0.0 for k, v in s.items()} for s in stops]


def test_a_landing_waypoint_is_accepted() -> None:
    """seafloor = true: the float may rest on the bottom there (docs/safety.md,
    `seafloor`); accept_mission lets it through."""
    from seabotd.config import Config
    from seabotd.mission.accept import accept_mission
    from seabotd.mission.model import parse_mission

    mission = parse_mission(
        {
            "version": 2,
            "step": [
                {"depth_m": 2.0, "duration_s": 600},
                {"depth_m": 4.0, "duration_s": 600, "seafloor": True},
            ],
        }
    )
    assert accept_mission(mission, Config(), "m.toml") == []
    assert mission.waypoint[1].seafloor and not mission.waypoint[0].seafloor


# -- temperature modes (docs/mission.md, "Temperature modes") --------------------------------

ISO = {"temperature_c": 12.5, "min_depth_m": 5.0, "max_depth_m": 25.0}
YOYO = {"warm_c": 14.0, "cold_c": 11.0, "min_depth_m": 3.0, "max_depth_m": 25.0}

TEMPERATURE_TOML = """\
version = 2
start = "now"

[[step]]
depth_m = 10.0
duration_s = 1200
isotherm = { temperature_c = 12.5, min_depth_m = 5, max_depth_m = 25 }

[[step]]
repeat = 3
depth_increment_m = 2.0

[[step.step]]
depth_m = 3.0
duration_s = 600
limit_velocity_m_s = 0.08
yoyo = { warm_c = 14.0, cold_c = 11.0, min_depth_m = 3, max_depth_m = 25 }
"""


def test_temperature_modes_are_read_and_expanded(tmp_path: Path) -> None:
    mission = load_mission(write(tmp_path, TEMPERATURE_TOML))
    iso, *yoyos = mission.waypoint
    assert iso.isotherm == Isotherm(**ISO) and iso.yoyo is None
    assert iso.temperature_mode == iso.isotherm
    assert (iso.depth_m, iso.deepest_m) == (10.0, 25.0)
    # The loop's increment moves the window with depth_m.
    assert [(w.depth_m, w.yoyo.min_depth_m, w.yoyo.max_depth_m) for w in yoyos if w.yoyo] == [
        (3.0, 3.0, 25.0),
        (5.0, 5.0, 27.0),
        (7.0, 7.0, 29.0),
    ]
    assert [w.deepest_m for w in yoyos] == [25.0, 27.0, 29.0]
    assert {(w.yoyo.warm_c, w.yoyo.cold_c) for w in yoyos if w.yoyo} == {(14.0, 11.0)}
    assert all(w.limit_velocity_m_s == 0.08 for w in yoyos)
    plain = parse_mission(program(wp(4))).waypoint[0]
    assert plain.temperature_mode is None and plain.deepest_m == 4.0


def test_temperature_modes_round_trip_through_the_file(tmp_path: Path) -> None:
    mission = load_mission(write(tmp_path, TEMPERATURE_TOML))
    text = format_mission(mission)
    assert "isotherm = { temperature_c = 12.5, min_depth_m = 5.0, max_depth_m = 25.0 }" in text
    assert "yoyo = { warm_c = 14.0, cold_c = 11.0, min_depth_m = 3.0, max_depth_m = 25.0 }" in text
    assert parse_mission(tomllib.loads(text)) == mission
    assert parse_mission(mission_data(mission)) == mission


def test_a_window_a_loop_lifts_above_the_surface_is_refused() -> None:
    # depth_m 4 m stays at or below the surface in repetition 4; the window's top does not.
    message = refused(program(loop(5, wp(4, yoyo=YOYO), depth_increment_m=-1.0)))
    assert message == (
        "m.toml: step.0.step.0.yoyo.min_depth_m: 3 m + 4 × -1 m is -1 m, above the surface, "
        "in repetition 4 of step.0 (repetitions count from 0; docs/mission.md)"
    )
    mission = parse_mission(program(loop(4, wp(4, yoyo=YOYO), depth_increment_m=-1.0)))
    assert mission.waypoint[-1].yoyo == Yoyo(**{**YOYO, "min_depth_m": 0.0, "max_depth_m": 22.0})


@pytest.mark.parametrize(
    ("step", "message"),
    [
        (
            wp(10, isotherm=ISO, yoyo=YOYO),
            "step.0.yoyo: give isotherm or yoyo, not both: a waypoint has one mode",
        ),
        (
            wp(0, isotherm={**ISO, "min_depth_m": 0.0}, goto={"lat_deg": 48.0, "lon_deg": -3.0}),
            "step.0.goto: goto (a GNSS target, at the surface) cannot be combined with isotherm "
            "(a depth window)",
        ),
        (
            wp(10, yoyo=YOYO, seafloor=True),
            "step.0.seafloor: seafloor = true cannot be combined with yoyo (a depth window)",
        ),
        (
            wp(30, isotherm=ISO),
            "step.0.depth_m: depth_m 30 m (where the float goes first) is outside the isotherm "
            "window 5-25 m",
        ),
        (
            wp(2, yoyo={**YOYO, "min_depth_m": 3.0}),
            "step.0.depth_m: depth_m 2 m (where the float goes first) is outside the yoyo "
            "window 3-25 m",
        ),
        (
            wp(5, isotherm={**ISO, "max_depth_m": 5.5}),
            "step.0.isotherm.max_depth_m: max_depth_m 5.5 m must be at least 1 m below "
            "min_depth_m 5 m (docs/mission.md)",
        ),
        (
            wp(5, yoyo={**YOYO, "min_depth_m": 5.0, "max_depth_m": 4.0}),
            "step.0.yoyo.max_depth_m: max_depth_m 4 m must be at least 1 m below min_depth_m "
            "5 m (docs/mission.md)",
        ),
        (
            wp(5, yoyo={**YOYO, "warm_c": 11.0}),
            "step.0.yoyo.warm_c: warm_c 11 °C must be above cold_c 11 °C",
        ),
        (
            wp(5, yoyo={**YOYO, "warm_c": 10.0}),
            "step.0.yoyo.warm_c: warm_c 10 °C must be above cold_c 11 °C",
        ),
        (
            wp(5, isotherm={**ISO, "min_depth_m": -1.0}),
            "step.0.isotherm.min_depth_m: Input should be greater than or equal to 0",
        ),
        (
            wp(5, isotherm={**ISO, "temperature_c": 41.0}),
            "step.0.isotherm.temperature_c: Input should be less than or equal to 40",
        ),
        (
            wp(5, yoyo={**YOYO, "cold_c": -6.0}),
            "step.0.yoyo.cold_c: Input should be greater than or equal to -5",
        ),
        (
            wp(5, isotherm={**ISO, "temperature_c": math.nan}),
            "step.0.isotherm.temperature_c: Input should be a finite number",
        ),
        (
            wp(5, isotherm={"temperature_c": 12.5, "max_depth_m": 25.0}),
            "step.0.isotherm.min_depth_m: Field required",
        ),
        (
            wp(5, isotherm={**ISO, "tolerance_c": 0.1}),
            "step.0.isotherm.tolerance_c: unknown key",
        ),
        (wp(5, yoyo=14.0), "step.0.yoyo: Input should be a valid dictionary or instance of Yoyo"),
    ],
)
def test_temperature_mode_refusals_name_the_key(step: dict[str, object], message: str) -> None:
    assert refused(program(step)) == f"m.toml: {message}"


def test_a_window_exactly_a_metre_thick_and_depth_m_at_its_ends_are_accepted() -> None:
    mission = parse_mission(
        program(
            wp(5, isotherm={**ISO, "max_depth_m": 6.0}),
            wp(6, isotherm={**ISO, "max_depth_m": 6.0}),
            loop(
                3,
                wp(0.3, yoyo={**YOYO, "min_depth_m": 0.3, "max_depth_m": 1.3}),
                depth_increment_m=0.1,
            ),
        )
    )
    assert [w.deepest_m for w in mission.waypoint] == [6.0, 6.0, 1.3, 1.4, 1.5]


def test_temperature_modes_need_version_2() -> None:
    for key, mode in (("isotherm", ISO), ("yoyo", YOYO)):
        data = {"version": 1, "waypoint": [wp(1), wp(10, **{key: mode})]}
        assert refused(data) == (
            f"m.toml: waypoint.1.{key}: {key} needs version = 2, where the waypoints are "
            "[[step]] (docs/mission.md)"
        )


def test_the_configured_depth_limit_applies_to_the_window() -> None:
    mission = parse_mission(program(wp(2), loop(2, wp(10, isotherm=ISO), depth_increment_m=1.0)))
    with pytest.raises(MissionError) as info:
        check_limits(mission, MissionLimits(max_depth_m=25.5), "m.toml")
    assert str(info.value) == (
        "m.toml: waypoint 2 (step.1.step.0, repetition 1 of step.1): isotherm.max_depth_m 26 "
        "is beyond the configured limit of 25.5 m"
    )
    check_limits(mission, MissionLimits(max_depth_m=26.0))
    with pytest.raises(MissionError, match=r"isotherm\.max_depth_m 26 is beyond"):
        accept_mission(mission, Config(mission=MissionLimits(max_depth_m=25.5)), "m.toml")


def test_a_temperature_mission_is_accepted_and_checked(
    capsys: pytest.CaptureFixture[str],
) -> None:
    mission = load_mission(MISSIONS / "isotherm.toml")
    assert [w.temperature_mode is not None for w in mission.waypoint] == [True, True, False]
    warnings = accept_mission(mission, Config(), "isotherm.toml")
    assert len(warnings) == 2 and all("depends on the water" in w for w in warnings)
    code = main(["mission", "check", str(MISSIONS / "isotherm.toml")])
    out, _ = capsys.readouterr()
    assert code == 0
    assert "the mission fits (2 warnings)" in out


def test_the_plan_runs_a_temperature_waypoint_as_a_dive_to_its_depth() -> None:
    mission = parse_mission(program(wp(10, 100, isotherm=ISO)))
    target = MissionPlan(mission, 0.04, 0.3).target(50.0)
    assert (target.phase, target.waypoint, target.depth_m) == ("dive", 0, 10.0)
