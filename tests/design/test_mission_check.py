"""Missions against the reference float's envelope and battery."""

from __future__ import annotations

import copy
import hashlib
import math
from pathlib import Path
from typing import Any

import pytest

from seabotd.config import Config, load_config
from seabotd.design import (
    MissionCheck,
    ascent_time_s,
    check_mission,
    dive_energy,
    mission_check_main,
)
from seabotd.mission.model import Mission, Waypoint, parse_mission

REF = load_config(None)


def mission(*waypoints: dict[str, Any]) -> Mission:
    return parse_mission({"version": 1, "waypoint": list(waypoints)})


def basin() -> Mission:
    """The Ifremer basin test (section 5.1): five stops, 0.04 m/s."""
    return mission(*({"depth_m": z, "duration_s": 600.0} for z in (1.0, 5.0, 10.0, 15.0, 18.0)))


def test_basin_mission_fits() -> None:
    check = check_mission(basin(), REF)
    assert check.ok, check.violations
    assert check.violations == ()
    fl = REF.float
    ascent = ascent_time_s(fl.a, fl.b, fl.chi_m2, fl.piston_volume_max_m3, 18.0)
    assert check.predicted_duration_s == pytest.approx(5 * 600.0 + ascent)
    legs = sum(
        dive_energy(fl.a, fl.b, fl.chi_m2, dz, 0.04, fl.piston_rate_max_m3_s, 19.8).energy_wh
        for dz in (1.0, 4.0, 5.0, 5.0, 3.0)
    )
    surfacing = (fl.piston_volume_max_m3 - fl.chi_m2 * 18.0) / fl.piston_rate_max_m3_s
    piston = legs + surfacing * 19.8 / 3600
    assert check.piston_energy_wh == pytest.approx(piston)
    assert check.electronics_energy_wh == pytest.approx(2.5 * check.predicted_duration_s / 3600)
    assert check.predicted_energy_wh == pytest.approx(piston + check.electronics_energy_wh)
    assert check.to_json()["ok"] is True


def test_guerledan_mission_fits_the_battery() -> None:
    """Section 5.2: 8 series of 20-min stops at {10, 17.5, 25, 17, 9.5, 2, 0} m, ~17 h."""
    stops = [10.0, 17.5, 25.0, 17.0, 9.5, 2.0, 0.0] * 8
    check = check_mission(mission(*({"depth_m": z, "duration_s": 1200.0} for z in stops)), REF)
    assert check.ok, check.violations
    assert check.predicted_duration_s == pytest.approx(8 * 7 * 1200.0)
    assert 42.0 < check.predicted_energy_wh < 60.0  # 2.5 W for 18.7 h plus the piston


def test_too_deep_names_the_waypoint() -> None:
    check = check_mission(
        mission({"depth_m": 10.0, "duration_s": 60}, {"depth_m": 60.0, "duration_s": 60}), REF
    )
    assert not check.ok
    assert check.violations == (
        "waypoint 1 (60 m): depth 60 m is beyond the limit of 50 m (mission.max_depth_m)",
    )


def test_beyond_the_compressibility_limit() -> None:
    deep = Config.model_validate(
        {"float": {"max_depth_m": 100.0}, "mission": {"max_depth_m": 100.0}}
    )
    check = check_mission(mission({"depth_m": 75.0, "duration_s": 60}), deep)
    assert check.depth_limit_m == pytest.approx(69.91, abs=0.01)
    assert check.violations[0].startswith("waypoint 0 (75 m): depth 75 m is beyond the limit")
    assert "compensate compressibility" in check.violations[0]
    assert any("cannot surface from 75 m" in v for v in check.violations)
    assert math.isinf(check.predicted_duration_s)
    assert check.to_json()["predicted_duration_s"] is None


def test_too_fast_descent_names_the_waypoint() -> None:
    check = check_mission(
        mission(
            {"depth_m": 5.0, "duration_s": 300},
            {"depth_m": 25.0, "duration_s": 300, "limit_velocity_m_s": 0.15},
        ),
        REF,
    )
    # Descending from 5 m the slowest point is 5 m: sqrt(A/B (chi 5 m - V_p^-)) = 0.1185 m/s.
    assert check.violations[0] == (
        "waypoint 1 (25 m): limit velocity 0.15 m/s is beyond the terminal descent "
        "velocity 0.1185 m/s at 5 m (eq. 19)"
    )


def test_too_fast_ascent_names_the_waypoint() -> None:
    check = check_mission(
        mission(
            {"depth_m": 45.0, "duration_s": 3000},
            {"depth_m": 30.0, "duration_s": 300, "limit_velocity_m_s": 0.16},
        ),
        REF,
    )
    assert any(
        v.startswith("waypoint 1 (30 m): limit velocity 0.16 m/s is beyond the terminal ascent")
        and "at 45 m" in v
        for v in check.violations
    ), check.violations


def test_limit_velocity_beyond_the_configured_limit() -> None:
    check = check_mission(
        mission({"depth_m": 20.0, "duration_s": 300, "limit_velocity_m_s": 0.35}), REF
    )
    assert (
        "waypoint 0 (20 m): limit velocity 0.35 m/s is beyond mission.max_limit_velocity_m_s "
        "0.3 m/s" in check.violations
    )


def test_vector_field_beyond_the_piston_rate() -> None:
    slow = Config.model_validate({"float": {"piston_rate_max_m3_s": 2e-7}})
    check = check_mission(
        mission(
            {"depth_m": 10.0, "duration_s": 600},
            {"depth_m": 20.0, "duration_s": 600, "limit_velocity_m_s": 0.09},
        ),
        slow,
    )
    assert len(check.violations) == 1
    assert check.violations[0].startswith("waypoint 1 (20 m): following the vector field needs")
    assert "section 6" in check.violations[0]


def test_battery_exhausted_names_the_first_waypoint_past_capacity() -> None:
    # 2.5 W: 226 Wh last 90.4 h; the second stop ends at 100 h.
    check = check_mission(
        mission(
            {"depth_m": 10.0, "duration_s": 50 * 3600},
            {"depth_m": 15.0, "duration_s": 50 * 3600},
            {"depth_m": 5.0, "duration_s": 600},
        ),
        REF,
    )
    assert len(check.violations) == 1
    assert check.violations[0].startswith("waypoint 1 (15 m): battery exhausted: ")
    assert check.predicted_energy_wh > 226.0


def test_battery_exhausted_on_the_final_ascent() -> None:
    # 0.61 Wh by the end of the stop, 1.08 Wh once surfaced (a 105 s stroke, 3 min up).
    small = Config.model_validate({"float": {"battery_capacity_wh": 0.9}})
    check = check_mission(mission({"depth_m": 20.0, "duration_s": 600}), small)
    assert check.violations == (
        f"waypoint 0 (20 m): battery exhausted during the final ascent: "
        f"{check.predicted_energy_wh:.4g} Wh needed, capacity 0.9 Wh",
    )


def test_mission_check_main_exit_status(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.toml"
    good.write_text(
        "version = 1\n[[waypoint]]\ndepth_m = 10.0\nduration_s = 600\n"
        "[[waypoint]]\ndepth_m = 18.0\nduration_s = 600\n"
    )
    assert mission_check_main([str(good)]) == 0
    out = capsys.readouterr().out
    assert "predicted duration:" in out and "predicted energy:" in out
    assert "the mission fits" in out

    deep = tmp_path / "deep.toml"
    deep.write_text("version = 1\n[[waypoint]]\ndepth_m = 65.0\nduration_s = 600\n")
    assert mission_check_main([str(deep)]) == 1
    out = capsys.readouterr().out
    assert "waypoint 0 (65 m): depth 65 m is beyond the limit of 50 m" in out


@pytest.mark.parametrize(
    "text",
    [
        None,  # missing file
        "version = 1\n[[waypoint]\n",  # malformed TOML
        "version = 1\n",  # no waypoint
        "version = 1\n[[waypoint]]\ndepth_m = -3\nduration_s = 1\n",  # out of range
        "version = 9\n[[waypoint]]\ndepth_m = 3\nduration_s = 1\n",  # from the future
    ],
)
def test_unreadable_mission_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str | None
) -> None:
    path = tmp_path / "m.toml"
    if text is not None:
        path.write_text(text)
    assert mission_check_main([str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith(f"seabotd: error: {path}")
    assert "Traceback" not in captured.err


# -- many repeated, varied legs: the per-leg cache changes nothing -------------------------

# The reference float, spelled out so that a change of default does not move the figures.
PINNED = {
    "float": {
        "mass_kg": 9.0,
        "added_mass_kg": 9.0,
        "water_density_kg_m3": 1025.0,
        "gravity_m_s2": 9.81,
        "cross_section_m2": 4.5e-2,
        "drag_coefficient": 1.0,
        "chi_m2": 2.15e-6,
        "piston_volume_min_m3": -2.148e-5,
        "piston_volume_max_m3": 1.503e-4,
        "piston_rate_max_m3_s": 1.431e-6,
        "motor_power_w": 19.8,
        "electronics_power_w": 2.5,
        "battery_capacity_wh": 226.0,
        "max_depth_m": 50.0,
    },
    "control": {"alpha_m": 1.0, "pole_s": -1.0, "limit_velocity_m_s": 0.04},
    "mission": {"max_depth_m": 50.0, "max_limit_velocity_m_s": 0.3},
}

# 15 stops: repeated depths, the default and explicit velocities, too deep, too fast down
# and up, beyond the configured limit velocity; 450 waypoints exhaust the battery.
CYCLE = (
    (10.0, 600.0, None),
    (17.5, 1200.0, 0.02),
    (25.0, 900.0, 0.05),
    (17.0, 600.0, None),
    (17.0, 300.0, 0.06),
    (9.5, 300.0, 0.09),
    (2.0, 600.0, 0.04),
    (0.0, 450.0, None),
    (30.0, 1200.0, 0.15),
    (45.0, 600.0, 0.1),
    (60.0, 300.0, None),
    (5.0, 900.0, 0.16),
    (12.25, 600.0, 0.35),
    (0.2, 300.0, 0.03),
    (33.3, 2400.0, 0.07),
)


def repeated(n: int) -> Mission:
    return Mission(
        version=1,
        waypoint=tuple(
            Waypoint(depth_m=z, duration_s=t, limit_velocity_m_s=v)
            for z, t, v in (CYCLE[i % len(CYCLE)] for i in range(n))
        ),
    )


def fingerprint(check: MissionCheck) -> tuple[int, str, tuple[str, ...]]:
    figures = (
        check.predicted_duration_s,
        check.predicted_energy_wh,
        check.piston_energy_wh,
        check.electronics_energy_wh,
    )
    digest = hashlib.sha256("\n".join(check.violations).encode()).hexdigest()
    return len(check.violations), digest, tuple(x.hex() for x in figures)


# Computed by check_mission before legs were cached (every leg enclosed anew): the
# violations (count and SHA-256 of their lines) and the figures, bit for bit.
@pytest.mark.parametrize(
    ("rate", "expected"),
    [
        (
            1.431e-6,
            (
                241,
                "8e7aab6791e2d13c162c528cb3d9ee37e950c423cf1687031de317454ebeefa9",
                (
                    "0x1.49bcbc2e6cbb0p+18",
                    "0x1.9080de55305b5p+8",
                    "0x1.4c0c11bdaf51bp+7",
                    "0x1.d4f5aaecb164fp+7",
                ),
            ),
        ),
        (
            2e-7,  # slow piston: the vector field is beyond it on most legs
            (
                451,
                "56e9eb436501489e756dd3419e7d2ed5256381f0e984bf68543e8d9b81333bb9",
                (
                    "0x1.49bcbc2e6cbb0p+18",
                    "0x1.6398391298935p+10",
                    "0x1.28f983b50266bp+10",
                    "0x1.d4f5aaecb164fp+7",
                ),
            ),
        ),
    ],
)
def test_many_repeated_legs_give_the_same_verdict_as_before(
    rate: float, expected: tuple[int, str, tuple[str, ...]]
) -> None:
    data = copy.deepcopy(PINNED)
    data["float"]["piston_rate_max_m3_s"] = rate
    check = check_mission(repeated(450), Config.model_validate(data))
    assert fingerprint(check) == expected
    # Readable samples of what the digest covers: a cached leg's lines carry its own index.
    for i in (8, 8 + 15 * 29):
        assert (
            f"waypoint {i} (30 m): limit velocity 0.15 m/s is beyond the terminal descent "
            "velocity 0.09677 m/s at 0 m (eq. 19)"
        ) in check.violations
    assert sum("battery exhausted" in v for v in check.violations) == 1


def test_a_cached_leg_reports_like_a_fresh_one() -> None:
    """The same leg early and late in a mission: the same lines, under each index."""
    cfg = Config.model_validate(PINNED)
    once = check_mission(repeated(13), cfg)
    twice = check_mission(repeated(13 + 15), cfg)
    late = [
        v.replace("waypoint 27 ", "waypoint 12 ") for v in twice.violations if "waypoint 27 " in v
    ]
    assert late == [v for v in once.violations if v.startswith("waypoint 12 ")]
    assert late  # 12.25 m at 0.35 m/s: three violations
