"""The mission file, version 1: parsing, one-line refusals and the configured limits.

Version 2 (steps, loops, since_start_s) is tested in test_loops.py."""

from __future__ import annotations

import math
import tomllib
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from seabotd.config import MissionLimits
from seabotd.errors import MissionError, SeabotError
from seabotd.mission.model import (
    MAX_LEGS,
    MAX_WAYPOINT_DURATION_S,
    MAX_WAYPOINTS,
    MISSION_VERSION,
    Mission,
    Waypoint,
    check_limits,
    distinct_legs,
    format_mission,
    load_mission,
    parse_mission,
)

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "config" / "missions"

VALID = """\
version = 1
start = "now"

[[waypoint]]
depth_m = 10.0
duration_s = 1200
limit_velocity_m_s = 0.04

[[waypoint]]
depth_m = 2.5
duration_s = 300
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "mission.toml"
    path.write_text(text, encoding="utf-8")
    return path


def refusal(tmp_path: Path, text: str) -> tuple[Path, str]:
    path = write(tmp_path, text)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    return path, message


def one_waypoint(**extra: object) -> dict[str, object]:
    data: dict[str, object] = {"version": 1, "waypoint": [{"depth_m": 5.0, "duration_s": 60.0}]}
    data.update(extra)
    return data


# -- valid files ---------------------------------------------------------------------------


def test_valid_file_starting_now(tmp_path: Path) -> None:
    mission = load_mission(write(tmp_path, VALID))
    assert mission.version == 1
    assert mission.start == "now"
    assert mission.waypoint == (
        Waypoint(depth_m=10.0, duration_s=1200.0, limit_velocity_m_s=0.04),
        Waypoint(depth_m=2.5, duration_s=300.0, limit_velocity_m_s=None),
    )
    assert mission.duration_s == 1500.0


def test_start_defaults_to_now() -> None:
    assert parse_mission(one_waypoint()).start == "now"


def test_valid_file_starting_at_an_rfc3339_string(tmp_path: Path) -> None:
    mission = load_mission(write(tmp_path, VALID.replace('"now"', '"2019-10-10T15:06:00Z"')))
    assert mission.start == datetime(2019, 10, 10, 15, 6, tzinfo=UTC)
    assert isinstance(mission.start, datetime)
    assert mission.start.utcoffset() is not None
    assert mission.start.utcoffset().total_seconds() == 0  # type: ignore[union-attr]


def test_start_with_an_offset_is_converted_to_utc() -> None:
    mission = parse_mission(one_waypoint(start="2019-10-10T17:06:00+02:00"))
    assert mission.start == datetime(2019, 10, 10, 15, 6, tzinfo=UTC)


def test_start_as_a_toml_offset_datetime(tmp_path: Path) -> None:
    text = VALID.replace('start = "now"', "start = 2019-10-10T15:06:00Z")
    mission = load_mission(write(tmp_path, text))
    assert mission.start == datetime(2019, 10, 10, 15, 6, tzinfo=UTC)


def test_a_version_1_file_keeps_no_program() -> None:
    mission = parse_mission(one_waypoint())
    assert mission.step is None
    assert mission.waypoint == (Waypoint(depth_m=5.0, duration_s=60.0),)


def test_mission_is_frozen() -> None:
    mission = parse_mission(one_waypoint())
    with pytest.raises(ValueError):
        mission.start = "later"  # type: ignore[misc, assignment]
    assert isinstance(mission, Mission)


# -- refusals ------------------------------------------------------------------------------


def test_missing_waypoint(tmp_path: Path) -> None:
    _, message = refusal(tmp_path, 'version = 1\nstart = "now"\n')
    assert "waypoint" in message
    assert "required" in message.lower()


def test_empty_waypoint_list() -> None:
    with pytest.raises(MissionError, match="waypoint"):
        parse_mission({"version": 1, "waypoint": []}, "m.toml")


def test_negative_duration(tmp_path: Path) -> None:
    _, message = refusal(tmp_path, VALID.replace("duration_s = 300", "duration_s = -300"))
    assert "waypoint.1.duration_s" in message
    assert "greater than 0" in message


def test_zero_duration_is_refused() -> None:
    data = {"version": 1, "waypoint": [{"depth_m": 5.0, "duration_s": 0}]}
    with pytest.raises(MissionError, match=r"waypoint\.0\.duration_s"):
        parse_mission(data)


@pytest.mark.parametrize("seconds", [5e-324, 1e-300, 1e-9])
def test_a_waypoint_shorter_than_a_millisecond_is_refused(seconds: float) -> None:
    """A first surface waypoint of 5e-324 s passed `mission check` and the run ended in
    a ZeroDivisionError traceback, exit 1 (its end is its start in floating point)."""
    data = {"version": 1, "waypoint": [{"depth_m": 0.0, "duration_s": seconds}]}
    with pytest.raises(MissionError, match=r"waypoint\.0\.duration_s: .* shorter than 1 ms"):
        parse_mission(data)
    data["waypoint"][0]["duration_s"] = 1e-3  # type: ignore[index]
    assert parse_mission(data).duration_s == 1e-3


def test_negative_depth() -> None:
    data = {"version": 1, "waypoint": [{"depth_m": -1.0, "duration_s": 60}]}
    with pytest.raises(MissionError, match=r"waypoint\.0\.depth_m"):
        parse_mission(data)


def test_missing_depth() -> None:
    data = {"version": 1, "waypoint": [{"duration_s": 60}]}
    with pytest.raises(MissionError, match=r"waypoint\.0\.depth_m: Field required"):
        parse_mission(data)


def test_unknown_top_level_key(tmp_path: Path) -> None:
    _, message = refusal(tmp_path, "name = 'dive'\n" + VALID)
    assert "name: unknown key" in message


def test_unknown_waypoint_key(tmp_path: Path) -> None:
    _, message = refusal(tmp_path, VALID.replace("limit_velocity_m_s", "speed_m_s"))
    assert "waypoint.0.speed_m_s: unknown key" in message


def test_non_positive_limit_velocity() -> None:
    data = {"version": 1, "waypoint": [{"depth_m": 1, "duration_s": 60, "limit_velocity_m_s": 0}]}
    with pytest.raises(MissionError, match=r"waypoint\.0\.limit_velocity_m_s"):
        parse_mission(data)


def test_naive_start_string(tmp_path: Path) -> None:
    _, message = refusal(tmp_path, VALID.replace('"now"', '"2019-10-10T15:06:00"'))
    assert "start:" in message
    assert "time zone" in message


def test_naive_toml_local_datetime(tmp_path: Path) -> None:
    _, message = refusal(tmp_path, VALID.replace('start = "now"', "start = 2019-10-10T15:06:00"))
    assert "start:" in message
    assert "time zone" in message


def test_start_that_is_not_a_time() -> None:
    with pytest.raises(MissionError, match=r"start: .*'now' or an RFC 3339 UTC time"):
        parse_mission(one_waypoint(start="tomorrow morning"), "m.toml")


def test_version_from_the_future(tmp_path: Path) -> None:
    _, message = refusal(tmp_path, VALID.replace("version = 1", "version = 3"))
    assert message.endswith(": version 3 is from a newer seabotd (this one reads 2)")


def test_version_2_is_not_a_version_1_file_with_another_number(tmp_path: Path) -> None:
    # Version 2 lists its stops as [[step]]: a [[waypoint]] list is refused, pointing there.
    _, message = refusal(tmp_path, VALID.replace("version = 1", "version = 2"))
    assert message.endswith(
        ": waypoint: version 2 lists its waypoints and loops as [[step]], in order "
        "(docs/mission.md)"
    )


@pytest.mark.parametrize(
    ("key", "value"),
    [("since_start_s", "600"), ("seafloor", "true"), ("approach_velocity_m_s", "0.01")],
)
def test_version_2_waypoint_keys_are_refused_in_version_1(
    tmp_path: Path, key: str, value: str
) -> None:
    _, message = refusal(tmp_path, VALID + f"{key} = {value}\n")
    assert message.endswith(
        f": waypoint.1.{key}: {key} needs version = 2, where the waypoints are [[step]] "
        "(docs/mission.md)"
    )


def test_version_2_waypoint_fields_are_refused_in_a_version_1_mission_built_in_python() -> None:
    with pytest.raises(ValidationError, match=r"seafloor needs version = 2"):
        Mission(version=1, waypoint=(Waypoint(depth_m=1.0, duration_s=60.0, seafloor=True),))
    plain = Mission(version=1, waypoint=(Waypoint(depth_m=1.0, duration_s=60.0),))
    assert plain.waypoint[0].seafloor is False
    assert plain.waypoint[0].approach_velocity_m_s is None
    assert plain.step is None


def test_steps_are_refused_in_version_1(tmp_path: Path) -> None:
    text = "version = 1\n[[step]]\ndepth_m = 1.0\nduration_s = 60\n"
    path, message = refusal(tmp_path, text)
    assert message == (
        f"{path}: waypoint: Field required; "
        f"{path}: step: [[step]] (loops, since_start_s) needs version = 2 (docs/mission.md)"
    )


def test_missing_version() -> None:
    data = one_waypoint()
    del data["version"]
    with pytest.raises(MissionError, match="version: Field required"):
        parse_mission(data, "m.toml")


def test_version_zero() -> None:
    with pytest.raises(MissionError, match="version"):
        parse_mission(one_waypoint(version=0))


def test_source_names_the_file_in_every_message() -> None:
    with pytest.raises(MissionError) as info:
        parse_mission({"version": 1, "bogus": 1, "waypoint": []}, "here.toml")
    parts = str(info.value).split("; ")
    assert len(parts) == 2
    assert all(part.startswith("here.toml: ") for part in parts)


def test_malformed_toml(tmp_path: Path) -> None:
    path, message = refusal(tmp_path, "version = 1\n[[waypoint]\n")
    assert "malformed TOML" in message
    assert str(path) in message


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.toml"
    with pytest.raises(MissionError, match="no such file") as info:
        load_mission(path)
    assert str(path) in str(info.value)


def test_mission_error_is_a_seabot_error() -> None:
    assert issubclass(MissionError, SeabotError)
    assert MISSION_VERSION == 2


# -- size and sanity limits ----------------------------------------------------------------


def stops(n: int, depths: tuple[float, ...] = (10.0, 20.0)) -> list[dict[str, object]]:
    return [{"depth_m": depths[i % len(depths)], "duration_s": 60.0} for i in range(n)]


def test_the_most_waypoints_is_accepted() -> None:
    mission = parse_mission({"version": 1, "waypoint": stops(MAX_WAYPOINTS)})
    assert len(mission.waypoint) == MAX_WAYPOINTS
    assert mission.legs == 3  # 0 -> 10, 10 -> 20, 20 -> 10


def test_too_many_waypoints_is_refused_in_one_line() -> None:
    with pytest.raises(MissionError) as info:
        parse_mission({"version": 1, "waypoint": stops(MAX_WAYPOINTS + 1)}, "big.toml")
    message = str(info.value)
    assert message == (
        f"big.toml: waypoint: {MAX_WAYPOINTS + 1} waypoints, more than the "
        f"limit of {MAX_WAYPOINTS} (docs/mission.md)"
    )


def test_too_many_waypoints_is_refused_before_validating_them() -> None:
    # A million waypoints that are not even tables: one line, about the count.
    with pytest.raises(MissionError, match=r"^m: waypoint: .*1000000 waypoints") as info:
        parse_mission({"version": 1, "waypoint": [None] * 1_000_000}, "m")
    assert ";" not in str(info.value)


def test_too_many_distinct_legs_is_refused() -> None:
    depths = tuple(i / 10 for i in range(1, MAX_LEGS + 1))  # 0.1 ... m: a leg each
    parse_mission({"version": 1, "waypoint": stops(MAX_LEGS, depths)})
    more = (*depths, depths[-1] + 0.1)
    with pytest.raises(MissionError) as info:
        parse_mission({"version": 1, "waypoint": stops(MAX_LEGS + 1, more)}, "m")
    assert str(info.value) == (
        f"m: waypoint: {MAX_LEGS + 1} distinct legs (from depth, to depth, "
        f"limit velocity), more than the limit of {MAX_LEGS} (docs/mission.md)"
    )


def test_a_staircase_profile_down_to_50_m_and_back_fits_the_leg_limit() -> None:
    down = [round(0.2 * i, 1) for i in range(1, 251)]  # 0.2 ... 50 m
    up = [round(0.2 * i, 1) for i in range(249, -1, -1)]  # 49.8 ... 0 m
    mission = parse_mission({"version": 1, "waypoint": stops(500, tuple(down + up))})
    assert mission.legs == MAX_LEGS == 500


def test_distinct_legs_counts_depth_changes_and_velocities() -> None:
    waypoints = (
        Waypoint(depth_m=5.0, duration_s=60.0),  # 0 -> 5
        Waypoint(depth_m=5.0, duration_s=60.0),  # no depth change: no leg
        Waypoint(depth_m=0.0, duration_s=60.0),  # 5 -> 0
        Waypoint(depth_m=5.0, duration_s=60.0),  # 0 -> 5 again
        Waypoint(depth_m=0.0, duration_s=60.0, limit_velocity_m_s=0.04),  # another speed
    )
    assert distinct_legs(waypoints) == 3


def test_the_empty_waypoint_list_is_one_line() -> None:
    with pytest.raises(MissionError) as info:
        parse_mission({"version": 1, "waypoint": []}, "m")
    assert str(info.value) == "m: waypoint: at least one waypoint is required"


def test_an_invalid_waypoint_is_not_also_reported_as_missing() -> None:
    with pytest.raises(MissionError) as info:
        parse_mission({"version": 1, "waypoint": [{"depth_m": -1.0, "duration_s": 60}]}, "m")
    assert str(info.value) == "m: waypoint.0.depth_m: Input should be greater than or equal to 0"


@pytest.mark.parametrize(
    "start",
    [
        "0001-01-01T00:00:00Z",
        "9999-12-31T23:59:59Z",
        "1999-12-31T23:59:59Z",
        "2100-01-01T00:00:00Z",
        "2100-01-01T03:00:00+02:00",
    ],
)
def test_start_far_in_the_past_or_future_is_refused(start: str) -> None:
    with pytest.raises(MissionError) as info:
        parse_mission(one_waypoint(start=start), "m.toml")
    message = str(info.value)
    assert message.startswith("m.toml: start: ")
    assert message.endswith("is not between 2000-01-01 and 2100-01-01 UTC (docs/mission.md)")
    assert ";" not in message and "\n" not in message


@pytest.mark.parametrize("start", ["9999-12-31T23:59:59-01:00", "0001-01-01T00:00:00+01:00"])
def test_a_start_whose_offset_takes_it_out_of_the_calendar_is_refused(start: str) -> None:
    """In UTC these are in the years 10000 and 0: an OverflowError escaped (a traceback
    from mission check, the Iridium encoder, the shore upload)."""
    with pytest.raises(MissionError) as info:
        parse_mission(one_waypoint(start=start), "m.toml")
    assert str(info.value).startswith("m.toml: start: ")
    assert "out of range in UTC" in str(info.value)


def test_a_toml_datetime_start_with_an_offset_is_kept_in_utc(tmp_path: Path) -> None:
    """Like a string start: written back, the file reads the same (it did not, and so
    its digest changed from one writing to the next)."""
    text = VALID.replace('start = "now"', "start = 2019-10-10T15:06:00+02:00")
    path = tmp_path / "m.toml"
    path.write_text(text)
    mission = load_mission(path)
    assert mission.start == datetime(2019, 10, 10, 13, 6, tzinfo=UTC)
    assert mission.start.utcoffset() == timedelta(0)
    again = format_mission(parse_mission(tomllib.loads(format_mission(mission))))
    assert again == format_mission(mission)


def test_start_bounds_as_toml_datetimes(tmp_path: Path) -> None:
    for year in ("0001", "9999"):
        text = VALID.replace('start = "now"', f"start = {year}-06-01T00:00:00Z")
        _, message = refusal(tmp_path, text)
        assert f"start: {year}-06-01T00:00:00+00:00 is not between" in message


@pytest.mark.parametrize(
    ("start", "expected"),
    [
        ("2000-01-01T00:00:00Z", datetime(2000, 1, 1, tzinfo=UTC)),
        ("2099-12-31T23:59:59Z", datetime(2099, 12, 31, 23, 59, 59, tzinfo=UTC)),
        ("2100-01-01T01:00:00+02:00", datetime(2099, 12, 31, 23, tzinfo=UTC)),
    ],
)
def test_start_within_the_bounds_is_accepted(start: str, expected: datetime) -> None:
    assert parse_mission(one_waypoint(start=start)).start == expected


def test_a_stop_longer_than_30_days_is_refused() -> None:
    assert MAX_WAYPOINT_DURATION_S == 30 * 86400
    ok = {"version": 1, "waypoint": [{"depth_m": 5.0, "duration_s": 30 * 86400}]}
    assert parse_mission(ok).duration_s == 30 * 86400
    long = {"version": 1, "waypoint": [{"depth_m": 5.0, "duration_s": 30 * 86400 + 1}]}
    with pytest.raises(MissionError) as info:
        parse_mission(long, "m")
    assert str(info.value) == (
        "m: waypoint.0.duration_s: 2592001 s is longer than 30 days (2592000 s), the longest stop"
    )


@pytest.mark.parametrize("key", ["depth_m", "duration_s", "limit_velocity_m_s"])
@pytest.mark.parametrize("value", ["inf", "-inf", "nan"])
def test_non_finite_numbers_are_refused(tmp_path: Path, key: str, value: str) -> None:
    numbers = {"depth_m": "5.0", "duration_s": "60", "limit_velocity_m_s": "0.04"}
    numbers[key] = value
    text = "version = 1\n[[waypoint]]\n" + "".join(f"{k} = {v}\n" for k, v in numbers.items())
    _, message = refusal(tmp_path, text)
    assert f"waypoint.0.{key}: " in message
    assert ";" not in message


def test_non_finite_numbers_are_refused_by_the_model_itself() -> None:
    for bad in (math.inf, math.nan):
        with pytest.raises(ValidationError, match="finite"):
            Waypoint(depth_m=bad, duration_s=60.0)
        with pytest.raises(ValidationError, match="finite"):
            Waypoint(depth_m=1.0, duration_s=60.0, limit_velocity_m_s=bad)


def test_negative_zero_depth_is_zero() -> None:
    mission = parse_mission({"version": 1, "waypoint": [{"depth_m": -0.0, "duration_s": 60}]})
    assert math.copysign(1.0, mission.waypoint[0].depth_m) == 1.0
    assert mission.legs == 0


# -- limits --------------------------------------------------------------------------------


def deep_mission(*depths: float, velocity: float | None = None) -> Mission:
    return parse_mission(
        {
            "version": 1,
            "waypoint": [
                {"depth_m": d, "duration_s": 60.0}
                | ({} if velocity is None else {"limit_velocity_m_s": velocity})
                for d in depths
            ],
        }
    )


def test_check_limits_accepts_a_mission_within_the_envelope() -> None:
    check_limits(deep_mission(0.0, 10.0, 50.0), MissionLimits())


def test_check_limits_refuses_depth_beyond_the_limit_naming_the_waypoint() -> None:
    mission = deep_mission(10.0, 20.0, 30.0)
    with pytest.raises(MissionError) as info:
        check_limits(mission, MissionLimits(max_depth_m=25.0), "dive.toml")
    message = str(info.value)
    assert message.startswith("dive.toml: waypoint 2: ")
    assert "depth_m 30" in message
    assert "25" in message


def test_check_limits_refuses_excessive_limit_velocity() -> None:
    mission = deep_mission(10.0, velocity=0.5)
    with pytest.raises(MissionError, match=r"waypoint 0: limit_velocity_m_s 0\.5"):
        check_limits(mission, MissionLimits())


def test_check_limits_uses_the_configured_limits() -> None:
    mission = deep_mission(40.0, velocity=0.2)
    check_limits(mission, MissionLimits(max_depth_m=40.0, max_limit_velocity_m_s=0.2))
    with pytest.raises(MissionError, match="waypoint 0"):
        check_limits(mission, MissionLimits(max_depth_m=39.9))
    with pytest.raises(MissionError, match="waypoint 0"):
        check_limits(mission, MissionLimits(max_limit_velocity_m_s=0.19))


# -- bundled missions ----------------------------------------------------------------------


def test_bundled_basin_mission() -> None:
    mission = load_mission(MISSIONS / "basin.toml")
    assert mission.start == "now"
    assert [w.depth_m for w in mission.waypoint] == [1.0, 5.0, 10.0, 15.0, 18.0]
    assert all(w.limit_velocity_m_s == 0.04 for w in mission.waypoint)
    assert all(w.duration_s > 0 for w in mission.waypoint)
    check_limits(mission, MissionLimits())


def test_bundled_guerledan_mission() -> None:
    mission = load_mission(MISSIONS / "guerledan.toml")
    assert mission.start == datetime(2019, 10, 10, 15, 6, tzinfo=UTC)
    cycle = [10.0, 17.5, 25.0, 17.0, 9.5, 2.0, 0.0]
    assert [w.depth_m for w in mission.waypoint] == cycle * 8
    assert mission.duration_s == 61200.0
    assert mission.duration_s == 17 * 3600
    check_limits(mission, MissionLimits())


def test_bundled_default_mission() -> None:
    mission = load_mission(MISSIONS / "default.toml")
    assert mission.start == "now"
    check_limits(mission, MissionLimits())


def test_a_surface_wait_is_version_2_and_says_what_it_waits_for() -> None:
    from seabotd.config import Config
    from seabotd.design.mission_check import check_mission
    from seabotd.errors import MissionError
    from seabotd.mission.accept import accept_mission
    from seabotd.mission.model import format_mission

    def mission(wait: object, depth: float = 0.0, version: int = 2, next_s: float = 1200) -> Any:
        key = "step" if version == 2 else "waypoint"
        return parse_mission(
            {
                "version": version,
                key: [
                    {"depth_m": depth, "duration_s": 60, "wait": wait},
                    {"depth_m": 2.0, "duration_s": next_s},
                ],
            }
        )

    m = mission({"gnss_fix_s": 120, "iridium": True})
    assert m.waypoint[0].wait is not None and m.waypoint[0].wait.gnss_fix_s == 120
    assert parse_mission(tomllib.loads(format_mission(m))) == m
    with pytest.raises(MissionError, match="wait needs gnss_fix_s or iridium = true"):
        mission({})
    with pytest.raises(MissionError, match="wait needs version = 2"):
        mission({"gnss_fix_s": 10}, version=1)
    cfg = Config()
    with pytest.raises(MissionError, match="only a surface waypoint"):
        accept_mission(mission({"gnss_fix_s": 10}, depth=2.0), cfg, "m")
    with pytest.raises(MissionError, match="taken from waypoint 1, which lasts only 100 s"):
        accept_mission(mission({"gnss_fix_s": 120}, next_s=100), cfg, "m")
    short = check_mission(mission({"gnss_fix_s": 120}, next_s=100), cfg)
    assert not short.ok and [f.rule for f in short.findings if f.rule == "wait"] == ["wait"]
    # Checked at its longest: the 2 m stop keeps 1200 - 600 s, enough to reach it.
    assert m.waypoint[0].wait_limit_s(cfg.iridium.session_budget_s) == 600.0
    assert accept_mission(m, cfg, "m") == []
    # ... but not 1200 - 600 s of a stop the float cannot reach in that time.
    far = parse_mission(
        {
            "version": 2,
            "step": [
                {"depth_m": 0.0, "duration_s": 60, "wait": {"iridium": True}},
                {"depth_m": 20.0, "duration_s": 1200, "limit_velocity_m_s": 0.04},
            ],
        }
    )
    assert check_mission(far.model_copy(update={"waypoint": (far.waypoint[1],)}), cfg).ok
    assert not check_mission(far, cfg).ok


def test_a_wrong_version_is_the_only_problem_named() -> None:
    """`version = 2.0` with version-2 steps: the steps are not also said to need version 2,
    nor the waypoints to be missing (they read against the wrong format)."""
    with pytest.raises(MissionError) as info:
        parse_mission({"version": 2.0, "step": [{"depth_m": 2.0, "duration_s": 400}]}, "m")
    assert str(info.value) == "m: version: must be the integer 1 or 2, not 2.0"


def two_stops_from(start: str) -> Mission:
    """5 m then 8 m, half an hour each, from a fixed UTC start."""
    waypoints = [{"depth_m": 5.0, "duration_s": 1800}, {"depth_m": 8.0, "duration_s": 1800}]
    return parse_mission({"version": 1, "start": start, "waypoint": waypoints})


def test_an_upload_whose_fixed_start_is_over_is_refused() -> None:
    """accept_mission with the float's UTC (an upload): a mission already over is refused
    in one line, one under way is accepted with a warning; without a UTC (a clock not
    synchronised) neither is judged."""
    from seabotd.config import Config
    from seabotd.errors import MissionError
    from seabotd.mission.accept import accept_mission

    scheduled = two_stops_from("2026-12-17T10:00:00Z")
    cfg = Config()
    with pytest.raises(MissionError, match=r"^MT 7: the mission starting .* ended 3600 s ago"):
        accept_mission(scheduled, cfg, "MT 7", datetime(2026, 12, 17, 12, 0, tzinfo=UTC))
    warnings = accept_mission(scheduled, cfg, "MT 7", datetime(2026, 12, 17, 10, 45, tzinfo=UTC))
    assert warnings == [
        "MT 7: the mission starting 2026-12-17T10:00:00Z is taken up 2700 s late: the float "
        "joins it at waypoint 1 (8 m), the stops before it are missed"
    ]
    warnings = accept_mission(
        scheduled, cfg, "MT 7", datetime(2026, 12, 17, 10, 58, 20, tzinfo=UTC)
    )
    assert warnings == [
        "MT 7: the mission starting 2026-12-17T10:00:00Z is taken up 3500 s late: the float "
        "joins it at waypoint 1 (8 m), the stops before it are missed; waypoint 1 (8 m) has "
        "100 s left: the float needs about 464 s to get there from the surface, and will "
        "miss it"
    ]
    assert accept_mission(scheduled, cfg, "MT 7") == []
    assert accept_mission(scheduled, cfg, "MT 7", datetime(2026, 12, 17, 9, 0, tzinfo=UTC)) == []


def test_an_upload_whose_start_is_too_far_to_wait_for_awake_is_warned_of() -> None:
    """Waiting awake for a fixed start drains the battery (2.5 W of electronics): from 85 h
    before a one-hour mission, even a full battery (226 Wh) has less left than the
    pre-dive check wants, and the float would refuse the dive when the time came. The
    upload is accepted (a sleep may follow it) with a warning that says so."""
    from seabotd.config import Config
    from seabotd.design.rules import energy_needed_wh
    from seabotd.mission.accept import accept_mission

    scheduled = two_stops_from("2026-12-21T10:00:00Z")
    cfg = Config()
    assert energy_needed_wh(cfg, 3600.0) == pytest.approx(13.75)
    limit_h = (226.0 - 13.75) / 2.5  # 84.9 h
    start = datetime(2026, 12, 21, 10, 0, tzinfo=UTC)
    assert accept_mission(scheduled, cfg, "MT 7", start - timedelta(hours=limit_h - 0.1)) == []
    warnings = accept_mission(scheduled, cfg, "MT 7", start - timedelta(hours=96))
    assert warnings == [
        "MT 7: the float waits 96 h awake for the start, which costs 240 Wh at 2.5 W: even "
        "from a full battery (226 Wh) it has 0 Wh left then, and refuses the dive, which "
        "needs 13.75 Wh with the pre-dive margin; put it to sleep until shortly before the "
        "start"
    ]
    [warning] = accept_mission(scheduled, cfg, "MT 7", start - timedelta(hours=limit_h + 0.1))
    assert "it has 13.5 Wh left then" in warning


def test_a_limit_velocity_slower_than_a_tenth_of_a_millimetre_a_second_is_refused() -> None:
    """1e-300 m/s passed, and `mission check` printed arrival times of 300 digits."""
    data = {
        "version": 1,
        "waypoint": [{"depth_m": 5.0, "duration_s": 600, "limit_velocity_m_s": 1e-300}],
    }
    with pytest.raises(MissionError, match=r"limit_velocity_m_s: .* slower than 0.0001 m/s"):
        parse_mission(data)
    data["waypoint"][0]["limit_velocity_m_s"] = 1e-4  # type: ignore[index]
    assert parse_mission(data).waypoint[0].limit_velocity_m_s == 1e-4
