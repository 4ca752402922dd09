"""The mission file (version 1): parsing, one-line refusals and the configured limits."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import pytest

from seabotd.config import MissionLimits
from seabotd.errors import MissionError, SeabotError
from seabotd.mission.model import (
    MISSION_VERSION,
    Mission,
    Waypoint,
    check_limits,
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


def test_mission_is_frozen() -> None:
    mission = parse_mission(one_waypoint())
    with pytest.raises(ValueError):
        mission.start = "later"  # type: ignore[misc]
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
    _, message = refusal(tmp_path, VALID.replace("version = 1", "version = 2"))
    assert "version 2" in message
    assert "newer" in message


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
    assert MISSION_VERSION == 1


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
