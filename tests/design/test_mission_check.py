"""Missions against the reference float's envelope and battery."""

from __future__ import annotations

import copy
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import mpmath
import pytest

from seabotd.config import Config, load_config
from seabotd.design import (
    MissionCheck,
    ascent_time_s,
    check_mission,
    dive_energy,
    mission_check_main,
)
from seabotd.mission.model import Mission, Waypoint, load_mission, parse_mission

REF = load_config(None)
ROOT = Path(__file__).resolve().parents[2]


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
    # From the surface the piston goes in from out to neutral (V_p^+) first.
    leaving = fl.piston_volume_max_m3 / fl.piston_rate_max_m3_s
    surfacing = (fl.piston_volume_max_m3 - fl.chi_m2 * 18.0) / fl.piston_rate_max_m3_s
    piston = legs + (leaving + surfacing) * 19.8 / 3600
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
    # 2.5 W for 18.7 h plus the piston: 14.2 Wh predicted, 19.6 Wh simulated (`seabotd
    # --sim --mission config/missions/guerledan.toml`; eq. 20 alone said 5.5 Wh).
    assert 12.0 < check.piston_energy_wh < 20.0
    assert 58.0 < check.predicted_energy_wh < 70.0


def test_too_deep_names_the_waypoint() -> None:
    check = check_mission(
        mission({"depth_m": 10.0, "duration_s": 600}, {"depth_m": 60.0, "duration_s": 2400}), REF
    )
    assert not check.ok
    assert check.violations == (
        "waypoint 1 (60 m): depth 60 m is beyond the limit of 46.6 m (the depth where the "
        "piston can no longer compensate compressibility (chi x 1.5, [mission] chi_margin))",
    )
    assert [(f.waypoint, f.rule, f.severity) for f in check.findings] == [
        (1, "depth_limit", "violation")
    ]


def test_beyond_the_compressibility_limit() -> None:
    """Section 6's limit (69.9 m for the reference float), with no margin asked and a
    sensor that reads deeper."""
    deep = Config.model_validate(
        {
            "float": {"max_depth_m": 100.0},
            "mission": {"max_depth_m": 100.0, "chi_margin": 1.0},
            "pressure_sensor": {"full_scale_bar": 30.0},
        }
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
            {"depth_m": 5.0, "duration_s": 600},
            {"depth_m": 25.0, "duration_s": 300, "limit_velocity_m_s": 0.15},
        ),
        REF,
    )
    # Descending from 5 m the slowest point is 5 m: sqrt(A/B (chi 5 m - V_p^-)) = 0.1185 m/s.
    assert check.violations[0] == (
        "waypoint 1 (25 m): limit velocity 0.15 m/s is beyond the terminal descent "
        "velocity 0.1185 m/s at 5 m (eq. 19)"
    )
    assert [(f.waypoint, f.rule) for f in check.findings] == [
        (1, "terminal_velocity"),
        (1, "piston_rate"),
    ]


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


@pytest.mark.parametrize(
    ("waypoint", "rule", "text"),
    [
        (
            {"depth_m": 5.0, "duration_s": 600, "goto": {"lat_deg": 48.0, "lon_deg": -3.0}},
            "surface_only",
            "waypoint 0 (5 m): goto at 5 m: the thrusters work only at the surface",
        ),
        (
            {
                "version": 2,
                "step": [{"depth_m": 5.0, "duration_s": 600, "wait": {"iridium": True}}],
            },
            "surface_only",
            "waypoint 0 (5 m): wait at 5 m: only a surface waypoint",
        ),
        (
            {
                "depth_m": 0.0,
                "duration_s": 600,
                "goto": {"lat_deg": 48.2, "lon_deg": -3.0, "time_limit_s": 601},
            },
            "goto_time_limit",
            "waypoint 0 (0 m): goto.time_limit_s = 601 s is longer than the waypoint (600 s)",
        ),
    ],
)
def test_what_the_daemon_refuses_mission_check_refuses(
    waypoint: dict[str, Any], rule: str, text: str
) -> None:
    """`mission check` once said "fits" for these, which the daemon then refused."""
    given = parse_mission(waypoint) if "version" in waypoint else mission(waypoint)
    check = check_mission(given, REF)
    assert not check.ok
    assert [f.rule for f in check.findings if f.severity == "violation"] == [rule]
    assert any(v.startswith(text) for v in check.violations), check.violations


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
    # 1.40 Wh by the end of the stop (the 105 s stroke in from the surface included),
    # 1.87 Wh once surfaced (a 105 s stroke out, 3 min up).
    small = Config.model_validate({"float": {"battery_capacity_wh": 1.6}})
    check = check_mission(mission({"depth_m": 20.0, "duration_s": 900}), small)
    assert check.violations == (
        f"waypoint 0 (20 m): battery exhausted during the final ascent: "
        f"{check.predicted_energy_wh:.4g} Wh needed, capacity 1.6 Wh",
    )
    assert [(f.waypoint, f.rule) for f in check.findings] == [(0, "battery")]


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
    assert "waypoint 0 (65 m): depth 65 m is beyond the limit of 46.6 m" in out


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
    "mission": {"max_depth_m": 50.0, "max_limit_velocity_m_s": 0.3, "chi_margin": 1.0},
    "pressure_sensor": {"full_scale_bar": 10.0},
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


ARRIVAL_RULES = ("unreachable", "unsettled")
"""The rules added with the arrival predictor, after these figures were pinned."""


def fingerprint(check: MissionCheck) -> tuple[int, str, tuple[str, ...]]:
    figures = (
        check.predicted_duration_s,
        check.predicted_energy_wh,
        check.piston_energy_wh,
        check.electronics_energy_wh,
    )
    lines = [
        f.message
        for f in check.findings
        if f.severity == "violation" and f.rule not in ARRIVAL_RULES
    ]
    digest = hashlib.sha256("\n".join(lines).encode()).hexdigest()
    return len(lines), digest, tuple(x.hex() for x in figures)


# Computed by check_mission before legs were cached (every leg enclosed anew): the
# violations (count and SHA-256 of their lines) and the figures, bit for bit. The
# arrival rules came later: they are left out here and checked below. Re-pinned when
# the piston's strokes at the surface were added to the energy (a short surface stop
# pushing the piston out only as far as its duration allows): the energy figures and
# the battery line (the battery runs out a few waypoints sooner) changed, nothing else.
@pytest.mark.parametrize(
    ("rate", "expected"),
    [
        (
            1.431e-6,
            (
                241,
                "b03b59b6599ec1cdcd8c24e235649f1178d2f2c513cd80a93210e8da22c372e8",
                (
                    "0x1.49bcbc2e6cbb0p+18",
                    "0x1.ce1058dd2d3a8p+8",
                    "0x1.c72b06cda9100p+7",
                    "0x1.d4f5aaecb164fp+7",
                ),
            ),
        ),
        (
            2e-7,  # slow piston: the vector field is beyond it on most legs
            (
                451,
                "3e07506a5564c9dc4cae568fea4a772f7532e1de708558e6a83f1ce7f2112cde",
                (
                    "0x1.49bcbc2e6cbb0p+18",
                    "0x1.a039f34a52fa6p+10",
                    "0x1.659b3decbccdcp+10",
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
    # The arrival rules, on top: 60 m from 45 m at 0.04 m/s in 300 s, in every cycle.
    late = [f for f in check.findings if f.rule == "unreachable"]
    assert [f.waypoint for f in late if f.waypoint is not None and f.waypoint % 15 == 10] == list(
        range(10, 450, 15)
    )
    assert all(f.message.startswith(f"waypoint {f.waypoint} (") for f in late)
    assert len(check.violations) == expected[0] + len(late)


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


# -- predicted arrivals (seabotd.design.arrival) ------------------------------------------


def field_s(distance_m: float, v: float, tolerance_m: float = 0.05, alpha: float = 1.0) -> float:
    """The field's time, (alpha / beta) int de / atan(e), by mpmath's quadrature."""
    e0, e1 = distance_m / alpha, tolerance_m / alpha
    integral = mpmath.quad(lambda e: 1 / mpmath.atan(e), [e1, min(1.0, e0), e0])
    return alpha / (v * 2 / math.pi) * float(integral)


def test_a_stop_the_float_cannot_reach_is_refused_with_the_right_numbers() -> None:
    """13.5 m from the surface at 0.02 m/s in 900 s: 675 s of transit at best, the field
    slows the float near the target, and the piston first takes 105 s to make it sink."""
    check = check_mission(
        mission({"depth_m": 13.5, "duration_s": 900, "limit_velocity_m_s": 0.02}), REF
    )
    assert not check.ok
    assert [(f.waypoint, f.rule, f.severity) for f in check.findings] == [
        (0, "unreachable", "violation")
    ]
    (wp,) = check.waypoints
    assert (wp.index, wp.depth_m, wp.start_s, wp.end_s) == (0, 13.5, 0.0, 900.0)
    assert not wp.reachable and not wp.settles
    # The field from z_f = 0.3 m to within 5 cm: 957 s, by an independent quadrature.
    field = field_s(13.5 - 0.3, 0.02)
    assert field == pytest.approx(957.4, abs=0.1)
    # The sinking: 105 s of piston, 4.6 s to leave the surface, 20 s to z_f, 2 s of
    # surface pressure at the start; the field's lag at z_f is under a second.
    assert wp.sinking_s == pytest.approx(131.9, abs=0.1)
    assert wp.sinking_s + field < wp.arrival_s < wp.sinking_s + field + 1.0
    # The simulated float arrives after 1083 s (tests/design/test_arrival.py runs it).
    assert wp.arrival_s == pytest.approx(1083.0, rel=0.02)
    assert check.violations == (
        "waypoint 0 (13.5 m): the float arrives (within 5 cm) after 1090 s (132 s of them "
        "to leave the surface), the stop ends at 900 s (0-900 s into the mission): give it "
        "at least 1170 s or a limit velocity of at least 0.027 m/s",
    )
    # The advice holds, and is the least that does (to 10 s, to two digits).
    for fixed in ({"duration_s": 1170}, {"limit_velocity_m_s": 0.027}):
        wp_data: dict[str, Any] = {"depth_m": 13.5, "duration_s": 900, "limit_velocity_m_s": 0.02}
        assert check_mission(mission({**wp_data, **fixed}), REF).findings == ()
    for short in ({"duration_s": 1160}, {"limit_velocity_m_s": 0.026}):
        wp_data = {"depth_m": 13.5, "duration_s": 900, "limit_velocity_m_s": 0.02}
        assert check_mission(mission({**wp_data, **short}), REF).findings != ()


def test_a_stop_13_5_m_below_the_previous_one() -> None:
    """Waypoint 2, 13.5 m below waypoint 1: no sinking, the field from rest."""
    check = check_mission(
        mission(
            {"depth_m": 2.0, "duration_s": 600},
            {"depth_m": 5.0, "duration_s": 600},
            {"depth_m": 18.5, "duration_s": 900, "limit_velocity_m_s": 0.02},
            {"depth_m": 10.0, "duration_s": 600},
        ),
        REF,
    )
    assert [(f.waypoint, f.rule) for f in check.findings] == [(2, "unreachable")]
    wp = check.waypoints[2]
    assert (wp.start_s, wp.end_s, wp.sinking_s) == (1200.0, 2100.0, 0.0)
    field = field_s(13.5, 0.02)
    # From rest the float lags the field: 2/3 sqrt(2 v_f / (A r)) = 5.1 s, the time the
    # piston takes to make it reach the field's speed (at least 2/|s| = 2 s).
    fl = REF.float
    v_f = 0.02 * 2 / math.pi * math.atan(13.5)
    lag = 2 / 3 * math.sqrt(2 * v_f / (fl.a * fl.piston_rate_max_m3_s))
    assert wp.arrival_s - wp.start_s == pytest.approx(field + lag, abs=0.01)
    message = check.violations[0]
    assert message.startswith(
        f"waypoint 2 (18.5 m): the float arrives (within 5 cm) after "
        f"{wp.arrival_s - wp.start_s:.0f} s, the stop ends at 900 s (1200-2100 s into the "
        "mission): give it at least "
    )
    assert message.endswith(" or a limit velocity of at least 0.024 m/s")


def test_a_stop_reached_but_not_settled_is_a_warning() -> None:
    # 13.5 m at 0.02 m/s: within 5 cm after 1090 s, within 2 cm after 1162 s.
    check = check_mission(
        mission({"depth_m": 13.5, "duration_s": 1120, "limit_velocity_m_s": 0.02}), REF
    )
    assert check.ok and check.violations == ()
    assert [(f.waypoint, f.rule, f.severity) for f in check.findings] == [
        (0, "unsettled", "warning")
    ]
    assert check.warnings == (
        "waypoint 0 (13.5 m): the float arrives (within 5 cm) after 1090 s (132 s of them "
        "to leave the surface) but settles (within 2 cm) only after 1162 s, the stop ends "
        "at 1120 s (0-1120 s into the mission): give it at least 1170 s or a limit "
        "velocity of at least 0.021 m/s",
    )
    assert check.waypoints[0].reachable and not check.waypoints[0].settles


def test_a_stop_made_too_short_by_its_approach_velocity() -> None:
    """The last metre at 0.005 m/s: 8 m from 5 m in 900 s is out of reach, whatever
    the limit velocity; the advice names the approach velocity."""
    legs = [
        {"depth_m": 5.0, "duration_s": 1500},
        {"depth_m": 8.0, "duration_s": 900, "approach_velocity_m_s": 0.005},
    ]
    check = check_mission(parse_mission({"version": 2, "step": legs}), REF)
    assert [(f.waypoint, f.rule) for f in check.findings] == [(1, "unreachable")]
    (text,) = check.violations
    assert "no limit velocity up to" in text
    assert text.endswith("or an approach_velocity_m_s above 0.005 m/s")
    del legs[1]["approach_velocity_m_s"]
    assert check_mission(parse_mission({"version": 2, "step": legs}), REF).findings == ()


def test_a_surface_stop_too_short_to_come_up() -> None:
    """From 40 m the piston takes 45 s to go out and the float 3 min to rise."""
    check = check_mission(
        mission({"depth_m": 40.0, "duration_s": 1500}, {"depth_m": 0.0, "duration_s": 120}), REF
    )
    assert [(f.waypoint, f.rule) for f in check.findings] == [(1, "unreachable")]
    wp = check.waypoints[1]
    assert wp.surface and wp.sinking_s == 0.0
    fl = REF.float
    rise = ascent_time_s(fl.a, fl.b, fl.chi_m2, fl.piston_volume_max_m3, 40.0)
    stroke = (fl.piston_volume_max_m3 - fl.chi_m2 * 40.0) / fl.piston_rate_max_m3_s
    assert rise < wp.arrival_s - wp.start_s < rise + stroke
    # A surface stop's velocity plays no part: only a longer stop is suggested.
    assert check.violations[0].endswith(
        f"give it at least {math.ceil((wp.settle_s - wp.start_s) / 10) * 10} s"
    )


@pytest.mark.parametrize(
    "path",
    sorted((ROOT / "seabotd/data/missions").glob("*.toml"))
    + sorted((ROOT / "config/missions").glob("*.toml")),
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_bundled_missions_pass_every_rule(path: Path) -> None:
    check = check_mission(load_mission(path), REF)
    # A temperature mode's warning (its depth depends on the water) is all that may come.
    findings = [f for f in check.findings if f.rule != "temperature_mode"]
    assert findings == [], findings
    assert all(f.severity == "warning" for f in check.findings)
    assert all(w.reachable and w.settles for w in check.waypoints)
    assert len(check.waypoints) == len(load_mission(path).waypoint)


def test_bundled_missions_are_found() -> None:
    names = {p.name for p in (ROOT / "seabotd/data/missions").glob("*.toml")}
    assert {"basin.toml", "default.toml", "guerledan.toml"} <= names


def test_json_keeps_its_keys_and_adds_the_waypoints() -> None:
    check = check_mission(
        mission(
            {"depth_m": 10.0, "duration_s": 600},
            {"depth_m": 13.5, "duration_s": 200, "limit_velocity_m_s": 0.02},
            {"depth_m": 60.0, "duration_s": 600},
        ),
        REF,
    )
    data = check.to_json()
    assert list(data) == [
        "ok",
        "predicted_duration_s",
        "predicted_energy_wh",
        "piston_energy_wh",
        "electronics_energy_wh",
        "battery_capacity_wh",
        "depth_limit_m",
        "violations",
        "warnings",
        "findings",
        "waypoints",
        "iridium_sessions",
        "iridium_credits",
        "thruster_energy_wh",
        "battery_left_wh",
        "gotos",
    ]
    assert data["violations"] == list(check.violations)
    assert all(isinstance(v, str) for v in data["violations"])
    assert [(f["waypoint"], f["rule"]) for f in data["findings"]] == [
        (1, "unreachable"),
        (2, "depth_limit"),
        (2, "unreachable"),
    ]
    assert [w["index"] for w in data["waypoints"]] == [0, 1, 2]
    second = data["waypoints"][1]
    assert {
        "index",
        "depth_m",
        "start_s",
        "end_s",
        "arrival_s",
        "settle_s",
        "reachable",
    } <= set(second)
    assert (second["depth_m"], second["start_s"], second["end_s"]) == (13.5, 600.0, 800.0)
    assert second["reachable"] is False
    assert second["arrival_s"] > second["end_s"]
    assert data["waypoints"][0]["reachable"] is True


def test_mission_check_main_names_the_unreachable_stop(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "late.toml"
    path.write_text(
        "version = 1\n[[waypoint]]\ndepth_m = 2.0\nduration_s = 600\n"
        "[[waypoint]]\ndepth_m = 15.5\nduration_s = 900\nlimit_velocity_m_s = 0.02\n"
    )
    assert mission_check_main([str(path)]) == 1
    out = capsys.readouterr().out
    assert "predicted arrivals: 1 of 2 stops unreachable" in out
    line = next(x for x in out.splitlines() if x.startswith("waypoint 1 (15.5 m): "))
    assert "the float arrives (within 5 cm) after " in line
    assert "the stop ends at 900 s (600-1500 s into the mission)" in line
    assert "give it at least " in line and "limit velocity of at least " in line
    assert out.rstrip().endswith("the mission does not fit: 1 violations")

    assert mission_check_main([str(path), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["findings"][0]["rule"] == "unreachable"
    assert data["waypoints"][1]["reachable"] is False

    path.write_text(
        "version = 1\n[[waypoint]]\ndepth_m = 13.5\nduration_s = 1120\nlimit_velocity_m_s = 0.02\n"
    )
    assert mission_check_main([str(path)]) == 0
    out = capsys.readouterr().out
    assert "warning: waypoint 0 (13.5 m): the float arrives" in out
    assert out.rstrip().endswith("the mission fits (1 warning)")


def test_a_stop_too_short_at_any_velocity() -> None:
    """After a surface stop, 10 m in 200 s: the 128 s of sinking leave 72 s, and the
    fastest the other rules allow, the terminal descent speed at the surface, needs more."""
    check = check_mission(
        mission(
            {"depth_m": 5.0, "duration_s": 600},
            {"depth_m": 0.2, "duration_s": 300},
            {"depth_m": 10.0, "duration_s": 200},
        ),
        REF,
    )
    assert [(f.waypoint, f.rule) for f in check.findings] == [(2, "unreachable")]
    assert check.violations[0].endswith("(no limit velocity up to 0.0968 m/s is enough)"), (
        check.violations
    )
    assert check.waypoints[2].sinking_s == pytest.approx(127.8, abs=0.1)


def test_the_iridium_sessions_and_their_credits_are_counted() -> None:
    from seabotd.mission.model import parse_mission

    legs = [(0.0, 300), (2.0, 600), (0.0, 20), (2.0, 600), (0.0, 300)]
    mission = parse_mission(
        {
            "version": 1,
            "start": "now",
            "waypoint": [{"depth_m": d, "duration_s": t} for d, t in legs],
        }
    )
    check = check_mission(mission, Config())
    # Two surface waypoints long enough for a session (20 s is not), and the end.
    assert (check.iridium_sessions, check.iridium_credits) == (3, 3)
    assert check.to_json()["iridium_sessions"] == 3
    off = Config.model_validate({"iridium": {"enabled": False}})
    assert check_mission(mission, off).iridium_sessions == 0


# -- temperature modes (docs/mission.md, "Temperature modes") --------------------------------

ISO = {"temperature_c": 12.5, "min_depth_m": 5.0, "max_depth_m": 25.0}
YOYO = {"warm_c": 14.0, "cold_c": 11.0, "min_depth_m": 5.0, "max_depth_m": 25.0}


def program(*steps: dict[str, Any]) -> Mission:
    return parse_mission({"version": 2, "step": list(steps)})


def test_a_temperature_mode_is_checked_to_its_window() -> None:
    check = check_mission(
        program(
            {"depth_m": 10.0, "duration_s": 1800, "isotherm": ISO},
            {"depth_m": 0.0, "duration_s": 600},
        ),
        REF,
    )
    assert check.ok, check.violations
    assert [(f.waypoint, f.rule, f.severity) for f in check.findings] == [
        (0, "temperature_mode", "warning")
    ]
    assert check.warnings == (
        "waypoint 0 (10 m): isotherm 12.5 °C: the depth held depends on the water, anywhere "
        "in 5-25 m; the arrival is predicted to depth_m 10 m and the next leg from 25 m; "
        "piston energy estimated for one leg from depth_m to the window's far end",
    )
    first, surface = check.waypoints
    plain = check_mission(
        program({"depth_m": 10.0, "duration_s": 1800}, {"depth_m": 0.0, "duration_s": 600}), REF
    )
    # The arrival is predicted to depth_m, as for a plain stop ...
    assert first == plain.waypoints[0]
    # ... and the next leg from the window's end farthest from it: the surface from 25 m.
    assert surface.from_depth_m == 25.0 and plain.waypoints[1].from_depth_m == 10.0
    assert surface.arrival_s - surface.start_s > plain.waypoints[1].arrival_s - surface.start_s
    fl = REF.float
    assert check.predicted_duration_s == pytest.approx(
        1800 + 600 + ascent_time_s(fl.a, fl.b, fl.chi_m2, fl.piston_volume_max_m3, 0.0)
    )

    # One more leg's energy, depth_m to the far end (15 m), and the stroke out to the
    # surface from neutral at 25 m instead of 10 m (15 m of chi less).
    def energy(dz: float) -> float:
        return dive_energy(fl.a, fl.b, fl.chi_m2, dz, 0.04, fl.piston_rate_max_m3_s, 19.8).energy_wh

    stroke_15_m_wh = fl.chi_m2 * 15.0 / fl.piston_rate_max_m3_s * 19.8 / 3600
    assert check.piston_energy_wh == pytest.approx(
        plain.piston_energy_wh + energy(15.0) - stroke_15_m_wh
    )


def test_the_next_leg_starts_from_the_far_end_of_the_window() -> None:
    check = check_mission(
        program(
            {"depth_m": 20.0, "duration_s": 1800, "yoyo": YOYO},
            {"depth_m": 22.0, "duration_s": 1200},
            {"depth_m": 6.0, "duration_s": 900, "isotherm": ISO},
        ),
        REF,
    )
    assert check.ok, check.violations
    assert [w.from_depth_m for w in check.waypoints] == [0.0, 5.0, 22.0]
    # After the last one, the final ascent from the window's bottom (the surface is
    # farthest from it): the same as a plain last stop at 25 m.
    plain = check_mission(
        program(
            {"depth_m": 20.0, "duration_s": 1800},
            {"depth_m": 22.0, "duration_s": 1200},
            {"depth_m": 25.0, "duration_s": 900},
        ),
        REF,
    )
    fl = REF.float
    final = ascent_time_s(fl.a, fl.b, fl.chi_m2, fl.piston_volume_max_m3, 25.0)
    assert check.predicted_duration_s == pytest.approx(3900 + final)
    assert check.predicted_duration_s == pytest.approx(plain.predicted_duration_s)


def test_the_yoyo_energy_counts_traverses_of_the_window() -> None:
    check = check_mission(
        program({"depth_m": 5.0, "duration_s": 3000, "limit_velocity_m_s": 0.05, "yoyo": YOYO}),
        REF,
    )
    plain = check_mission(
        program({"depth_m": 5.0, "duration_s": 3000, "limit_velocity_m_s": 0.05}), REF
    )
    fl = REF.float
    traverses = math.ceil(3000 * 0.05 / 20.0)  # 8
    leg = dive_energy(fl.a, fl.b, fl.chi_m2, 20.0, 0.05, fl.piston_rate_max_m3_s, 19.8)
    # ... and the surfacing from the window's bottom rather than from 5 m.
    stroke = (fl.chi_m2 * 25.0 - fl.chi_m2 * 5.0) / fl.piston_rate_max_m3_s * 19.8 / 3600
    assert check.piston_energy_wh == pytest.approx(
        plain.piston_energy_wh + traverses * leg.energy_wh - stroke
    )
    (warning,) = check.warnings
    assert "yo-yo between 14 and 11 °C" in warning
    assert "piston energy estimated for 8 traverses of the whole window" in warning


def test_the_depth_limit_applies_to_the_window_bottom() -> None:
    check = check_mission(
        program({"depth_m": 10.0, "duration_s": 1800, "isotherm": {**ISO, "max_depth_m": 60.0}}),
        REF,
    )
    assert not check.ok
    assert check.violations[0] == (
        "waypoint 0 (10 m): isotherm.max_depth_m 60 m is beyond the limit of 46.6 m "
        "(the depth where the piston can no longer compensate compressibility "
        "(chi x 1.5, [mission] chi_margin))"
    )
    deep = check_mission(program({"depth_m": 55.0, "duration_s": 1800}), REF)
    assert deep.violations[0].startswith("waypoint 0 (55 m): depth 55 m is beyond the limit")


def test_a_window_above_the_transition_depth_is_a_violation() -> None:
    check = check_mission(
        program({"depth_m": 2.0, "duration_s": 1800, "yoyo": {**YOYO, "min_depth_m": 0.0}}), REF
    )
    assert [f.rule for f in check.findings if f.severity == "violation"] == ["temperature_window"]
    assert check.violations == (
        "waypoint 0 (2 m): yoyo.min_depth_m 0 m is shallower than the transition depth z_f "
        "(0.3 m, [control] transition_depth_m): the float cannot hold a depth there",
    )


def test_the_legs_across_the_window_are_checked() -> None:
    """0.2 m/s is within what the float does at 40 m, but not across a 5-40 m window:
    slower than that descending at 5 m, ascending at 40 m (eq. 19)."""
    check = check_mission(
        program(
            {"depth_m": 40.0, "duration_s": 1800},
            {
                "depth_m": 40.0,
                "duration_s": 1800,
                "limit_velocity_m_s": 0.2,
                "yoyo": {**YOYO, "max_depth_m": 40.0},
            },
        ),
        REF,
    )
    across = [f for f in check.findings if "across the yoyo window" in f.message]
    assert [(f.waypoint, f.rule) for f in across] == [
        (1, "terminal_velocity"),
        (1, "piston_rate"),
        (1, "terminal_velocity"),
        (1, "piston_rate"),
    ]
    assert across[0].message == (
        "waypoint 1 (40 m): across the yoyo window: limit velocity 0.2 m/s is beyond the "
        "terminal descent velocity 0.1185 m/s at 5 m (eq. 19)"
    )
    assert "terminal ascent speed 0.1674 m/s at 40 m" in across[2].message
    # The same stop at 0.04 m/s fits: down and up across the window are legs like any.
    slow = program(
        {"depth_m": 40.0, "duration_s": 1800},
        {"depth_m": 40.0, "duration_s": 1800, "yoyo": {**YOYO, "max_depth_m": 40.0}},
    )
    assert check_mission(slow, REF).ok
    # A reachable depth_m never settles in the check's sense: no `unsettled` warning.
    assert "unsettled" not in {f.rule for f in check.findings}


def test_a_temperature_stop_too_short_to_reach_depth_m_is_refused() -> None:
    check = check_mission(program({"depth_m": 20.0, "duration_s": 300, "isotherm": ISO}), REF)
    assert [(f.rule, f.severity) for f in check.findings] == [
        ("temperature_mode", "warning"),
        ("unreachable", "violation"),
    ]


def test_gotos_count_their_distance_thruster_time_and_energy() -> None:
    """Two surface targets 0.01 deg of latitude apart (1112 m on WGS84): the first one's
    distance is unknown before the dive (its whole time limit is counted), the second
    is 1112 m away, which 300 s at 0.4 m/s cannot cover (a warning); both thrusters at
    full effort draw 2 x 30 W."""
    from seabotd.design.mission_check import check_mission

    mission = parse_mission(
        {
            "version": 2,
            "start": "now",
            "step": [
                {"depth_m": 0.0, "duration_s": 600, "goto": {"lat_deg": 48.2, "lon_deg": -3.0}},
                {"depth_m": 5.0, "duration_s": 600},
                {"depth_m": 0.0, "duration_s": 300, "goto": {"lat_deg": 48.21, "lon_deg": -3.0}},
            ],
        }
    )
    check = check_mission(mission, Config())
    first, second = check.gotos
    assert (first.waypoint, math.isnan(first.distance_m), first.drive_s) == (0, True, 600.0)
    assert second.waypoint == 2 and second.distance_m == pytest.approx(1111.9, abs=0.5)
    assert second.drive_s == 300.0
    assert check.thruster_energy_wh == pytest.approx(60.0 * 900.0 / 3600.0)
    without = check_mission(
        mission.model_copy(
            update={"waypoint": [w.model_copy(update={"goto": None}) for w in mission.waypoint]}
        ),
        Config(),
    )
    assert check.predicted_energy_wh == pytest.approx(without.predicted_energy_wh + 15.0)
    assert check.battery_left_wh == pytest.approx(226.0 - check.predicted_energy_wh)
    assert [f.rule for f in check.findings if f.severity == "warning"] == ["goto_time"]
    assert check.ok
    data = check.to_json()
    assert data["gotos"][0]["distance_m"] is None and data["thruster_energy_wh"] == 15.0


def test_a_target_within_reach_has_no_warning() -> None:
    from seabotd.design.mission_check import check_mission

    mission = parse_mission(
        {
            "version": 2,
            "start": "now",
            "step": [
                {"depth_m": 0.0, "duration_s": 600, "goto": {"lat_deg": 48.2, "lon_deg": -3.0}},
                {"depth_m": 0.0, "duration_s": 600, "goto": {"lat_deg": 48.201, "lon_deg": -3.0}},
            ],
        }
    )
    check = check_mission(mission, Config())
    assert check.gotos[1].drive_s == pytest.approx((111.2 - 5.0) / 0.4, abs=2.0)
    assert not check.warnings


def test_stops_are_limited_by_a_compressibility_margin_and_by_the_sensor() -> None:
    """A 49.4 m stop passed the check and the simulated float (more compressible deep)
    ran away past the sensor's full scale; a 49.8 m stop passed with no margin and went
    beyond what the 6 bar sensor reads."""
    check = check_mission(mission({"depth_m": 49.4, "duration_s": 1000}), REF)
    assert check.depth_limit_m == pytest.approx(46.6, abs=0.05)
    assert "chi x 1.5, [mission] chi_margin" in check.violations[0]
    no_margin = Config.model_validate({"mission": {"chi_margin": 1.0}})
    check = check_mission(mission({"depth_m": 49.8, "duration_s": 1000}), no_margin)
    assert check.depth_limit_m == pytest.approx((600_000 - 105_000) / (1025 * 9.81) - 1.0, abs=0.01)
    assert "the deepest the pressure sensor reads" in check.violations[0]


def test_a_mission_the_pre_dive_margin_refuses_is_refused_here_too() -> None:
    """66 h at 10 m: 165 Wh predicted fits the 226 Wh battery, but the float's pre-dive
    check asks for the electronics times [safety] energy_factor (1.5) plus the 10 Wh
    reserve, 257 Wh, and refuses it at the surface: mission check says so beforehand."""
    check = check_mission(mission({"depth_m": 10.0, "duration_s": 66 * 3600}), REF)
    assert check.predicted_energy_wh < REF.float.battery_capacity_wh
    assert [(f.waypoint, f.rule) for f in check.findings] == [(None, "battery")]
    (text,) = check.violations
    assert text.startswith("the float refuses this mission before its dive: it needs 2")
    assert text.endswith("the battery holds 226 Wh")
    assert check_mission(mission({"depth_m": 10.0, "duration_s": 50 * 3600}), REF).ok
