"""`seabotd design` and `seabotd mission check` as a user runs them."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from seabotd.design import design_main, mission_check_main

RULES = [
    "max_depth",
    "terminal_velocity",
    "piston_limited_velocity",
    "control_rate",
    "piston_increment",
    "energy",
    "hull_tube",
    "hull_caps",
]


def run_json(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, Any]]:
    status = design_main([*argv, "--json"])
    return status, json.loads(capsys.readouterr().out)


def test_json_has_exactly_the_issue_keys(capsys: pytest.CaptureFixture[str]) -> None:
    status, data = run_json([], capsys)
    assert status == 0
    assert list(data) == [
        "max_depth_m",
        "terminal_velocity_m_s",
        "piston_limited_velocity_m_s",
        "control_rate_bound_m3_s",
        "piston_increment",
        "energy",
        "hull",
        "checks",
    ]
    tv = data["terminal_velocity_m_s"]
    assert set(tv) == {"surface", "at_depth"}
    assert set(tv["surface"]) == {"descent", "ascent"}
    assert set(tv["at_depth"]) == {"depth_m", "descent", "ascent"}
    assert tv["at_depth"]["depth_m"] == 50.0
    assert tv["surface"]["descent"] > 0 > tv["surface"]["ascent"]
    cr = data["control_rate_bound_m3_s"]
    assert set(cr) == {"nominal", "with_velocity_noise", "within_piston_rate"}
    assert len(cr["nominal"]) == 2 and cr["nominal"][0] <= cr["nominal"][1]
    assert cr["with_velocity_noise"][0] <= cr["nominal"][0]
    assert cr["within_piston_rate"] is True
    assert data["piston_increment"] == {
        "required_max_m3": pytest.approx(2.294e-7, rel=1e-3),
        "codewheel_step_m3": 7.16e-8,
        "ok": True,
    }
    assert set(data["energy"]) == {
        "delta_z_m",
        "max_velocity_m_s",
        "motor_time_s",
        "energy_wh",
    }
    assert set(data["hull"]) == {
        "tube_min_thickness_m",
        "cap_min_thickness_m",
        "compressibility_pa_inv",
        "chi_theory_m2",
        "passively_stable",
    }
    checks = data["checks"]
    assert [c["name"] for c in checks] == RULES
    assert all(set(c) == {"name", "ok", "detail"} and c["ok"] is True for c in checks)


def test_readable_report_shows_every_rule(capsys: pytest.CaptureFixture[str]) -> None:
    assert design_main([]) == 0
    out = capsys.readouterr().out
    for rule in RULES:
        assert f"PASS  {rule}  [" in out
    for eq in ("eq. 19", "eq. 20", "eq. 17", "section 3.1.1", "eqs. 8-10"):
        assert eq in out
    assert "inputs: " in out and "value:  " in out
    assert "all 8 rules pass" in out


def test_a_failing_float_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "coarse.toml"
    config.write_text("[float]\npiston_tick_volume_m3 = 5e-7\n[control]\nhold_buoyancy_m3 = 1e-6\n")
    assert design_main(["--config", str(config)]) == 1
    out = capsys.readouterr().out
    assert "FAIL  piston_increment" in out
    assert "1 of 8 rules fail: piston_increment" in out
    status, data = run_json(["--config", str(config)], capsys)
    assert status == 1
    assert data["piston_increment"]["ok"] is False
    failing = [c["name"] for c in data["checks"] if not c["ok"]]
    assert failing == ["piston_increment"]


@pytest.mark.parametrize(
    "text",
    [None, "[float\n", "[float]\nno_such_key = 1\n", "[float]\nmass_kg = -1\n"],
)
def test_bad_config_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str | None
) -> None:
    config = tmp_path / "float.toml"
    if text is not None:
        config.write_text(text)
    assert design_main(["--config", str(config)]) == 2
    assert mission_check_main([str(config), "--config", str(config)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 2
    assert all(line.startswith(f"seabotd: error: {config}") for line in lines)


def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert design_main(["--bogus"]) == 2
    assert mission_check_main([]) == 2
    assert "usage: seabotd mission check" in capsys.readouterr().err
    assert design_main(["--help"]) == 0
    assert "usage: seabotd design" in capsys.readouterr().out


def test_mission_check_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "m.toml"
    path.write_text(
        "version = 1\n[[waypoint]]\ndepth_m = 10.0\nduration_s = 600\n"
        "[[waypoint]]\ndepth_m = 80.0\nduration_s = 600\n"
    )
    assert mission_check_main([str(path), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["ok"] is False
    assert data["violations"][0].startswith("waypoint 1 (80 m): depth 80 m is beyond")
    assert {"predicted_duration_s", "predicted_energy_wh"} <= set(data)


def test_python_m_seabotd_design(tmp_path: Path) -> None:
    path = tmp_path / "m.toml"
    path.write_text("version = 1\n[[waypoint]]\ndepth_m = 10.0\nduration_s = 600\n")
    design = subprocess.run(
        [sys.executable, "-m", "seabotd.design", "--json"], capture_output=True, text=True
    )
    assert design.returncode == 0, design.stderr
    assert json.loads(design.stdout)["max_depth_m"] == pytest.approx(69.9, abs=0.01)
    check = subprocess.run(
        [sys.executable, "-m", "seabotd.design", "mission", "check", str(path)],
        capture_output=True,
        text=True,
    )
    assert check.returncode == 0, check.stderr
    assert "the mission fits" in check.stdout
    missing = subprocess.run(
        [sys.executable, "-m", "seabotd.design", "mission", "check", str(tmp_path / "no.toml")],
        capture_output=True,
        text=True,
    )
    assert missing.returncode == 2
    assert missing.stderr == f"seabotd: error: {tmp_path / 'no.toml'}: no such file\n"


def strict_json(text: str) -> Any:
    """Parse RFC 8259 JSON: NaN, Infinity and -Infinity are not JSON."""

    def refuse(token: str) -> None:
        raise ValueError(f"not strict JSON: {token}")

    return json.loads(text, parse_constant=refuse)


UNBOUNDED = "[float]\npiston_rate_max_m3_s = 1e-320\n"  # accepted, but the motor time is infinite


def test_design_json_is_strict_when_a_figure_is_unbounded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "slow.toml"
    config.write_text(UNBOUNDED)
    assert design_main(["--config", str(config), "--json"]) == 1
    out = capsys.readouterr().out
    assert "Infinity" not in out and "NaN" not in out
    data = strict_json(out)
    assert data["energy"]["motor_time_s"] is None
    assert data["energy"]["energy_wh"] is None
    assert data["piston_increment"]["codewheel_step_m3"] == 7.16e-8  # finite values stay


def test_mission_check_json_is_strict_when_a_figure_is_unbounded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "slow.toml"
    config.write_text(UNBOUNDED)
    mission = tmp_path / "m.toml"
    mission.write_text("version = 1\n[[waypoint]]\ndepth_m = 10.0\nduration_s = 600\n")
    assert mission_check_main([str(mission), "--config", str(config), "--json"]) == 1
    data = strict_json(capsys.readouterr().out)
    assert data["ok"] is False
    assert data["predicted_energy_wh"] is None


def test_json_text_nulls_every_non_finite_number() -> None:
    from seabotd.design.cli import to_json_text

    data = {"a": math.inf, "b": [1.0, -math.inf, (math.nan, 2)], "c": {"d": True, "e": "x"}}
    assert strict_json(to_json_text(data)) == {
        "a": None,
        "b": [1.0, None, [None, 2]],
        "c": {"d": True, "e": "x"},
    }


@pytest.mark.parametrize("command", ["design", "mission check"])
def test_an_overflow_in_the_rules_is_one_line_and_exit_2(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    command: str,
) -> None:
    import seabotd.design.cli as design_cli

    def overflow(*args: Any) -> Any:
        raise OverflowError("(34, 'Numerical result out of range')")

    monkeypatch.setattr(design_cli, "design_report", overflow)
    monkeypatch.setattr(design_cli, "check_mission", overflow)
    mission = tmp_path / "m.toml"
    mission.write_text("version = 1\n[[waypoint]]\ndepth_m = 10.0\nduration_s = 600\n")
    if command == "design":
        status = design_main(["--json"])
    else:
        status = mission_check_main([str(mission), "--json"])
    assert status == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    expected = (
        "seabotd: error: the built-in reference float: the design rules cannot be computed "
        "for this float ((34, 'Numerical result out of range'))"
        if command == "design"
        else f"seabotd: error: {mission} on the built-in reference float: the mission check "
        "cannot be computed ((34, 'Numerical result out of range'))"
    )
    assert captured.err.splitlines() == [expected]


def test_an_overflow_from_a_mission_beyond_the_limits_names_its_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A waypoint at 1e300 m/s overflowed the rules, and the error blamed the float."""
    mission = tmp_path / "m.toml"
    mission.write_text(
        "version = 1\n[[waypoint]]\ndepth_m = 5.0\nduration_s = 600\nlimit_velocity_m_s = 1e300\n"
    )
    assert mission_check_main([str(mission)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"seabotd: error: {mission}: waypoint 0: limit_velocity_m_s 1e+300 is beyond the "
        "configured limit of 0.3 m/s"
    ]
