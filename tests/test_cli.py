"""The seabotd command line: clear one-line errors and exit 2 for bad input; a whole run."""

from __future__ import annotations

from pathlib import Path

import pytest

from seabotd.cli import main

GOOD = """version = 1
start = "now"
[[waypoint]]
depth_m = 1.0
duration_s = 400
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(err: str, *words: str) -> None:
    lines = [line for line in err.splitlines() if line.startswith("seabotd: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for word in words:
        assert word in lines[0], (word, lines[0])


@pytest.mark.parametrize(
    ("mission", "words"),
    [
        (None, ["no such file"]),
        ("version = 1\n[[waypoint]\n", ["malformed TOML"]),
        (GOOD + "colour = 'red'\n", ["waypoint.0.colour", "unknown key"]),
        (GOOD.replace("depth_m = 1.0", "depth_m = 80.0"), ["waypoint 0", "80"]),
        (GOOD.replace("duration_s = 400", "duration_s = -5"), ["waypoint.0.duration_s"]),
        ("version = 1\n", ["waypoint"]),
        (GOOD.replace("version = 1", "version = 3"), ["version 3", "newer"]),
        (GOOD.replace('"now"', '"2019-10-10T15:06:00"'), ["start", "time zone"]),
    ],
)
def test_bad_mission_gets_a_clear_error_and_exit_2(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    mission: str | None,
    words: list[str],
) -> None:
    path = tmp_path / "missing.toml" if mission is None else write(tmp_path, "m.toml", mission)
    code, _, err = run_cli(["--sim", "--speed", "max", "--mission", str(path)], capsys)
    assert code == 2
    assert_one_line_error(err, str(path), *words)


@pytest.mark.parametrize(
    ("config", "words"),
    [
        ("[control]\nalpha = 1.0\n", ["control.alpha", "unknown key"]),
        ("[sim]\npressure_noise_pa = -1\n", ["sim.pressure_noise_pa"]),
        ("[float\n", ["malformed TOML"]),
        ('[sim]\nstart_utc = "yesterday"\n', ["sim.start_utc"]),
    ],
)
def test_bad_config_gets_a_clear_error_and_exit_2(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    config: str,
    words: list[str],
) -> None:
    cfg = write(tmp_path, "c.toml", config)
    mission = write(tmp_path, "m.toml", GOOD)
    code, _, err = run_cli(
        ["--sim", "--speed", "max", "--config", str(cfg), "--mission", str(mission)], capsys
    )
    assert code == 2
    assert_one_line_error(err, str(cfg), *words)


def test_depth_beyond_a_configured_limit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = write(tmp_path, "c.toml", "[mission]\nmax_depth_m = 0.5\n")
    mission = write(tmp_path, "m.toml", GOOD)
    code, _, err = run_cli(
        ["--sim", "--speed", "max", "--config", str(cfg), "--mission", str(mission)], capsys
    )
    assert code == 2
    assert_one_line_error(err, "waypoint 0", "limit")


@pytest.mark.parametrize("speed", ["0", "-2", "fast"])
def test_bad_speed_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], speed: str
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--sim", "--speed", speed])
    assert exc.value.code == 2
    assert "--speed" in capsys.readouterr().err


def test_a_whole_run_prints_the_log_the_table_and_the_energy(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mission = write(tmp_path, "m.toml", GOOD)
    logs = tmp_path / "runs"
    code, out, err = run_cli(
        ["--sim", "--speed", "max", "--mission", str(mission), "--log-dir", str(logs)], capsys
    )
    assert code == 0, err
    mcaps = list(logs.glob("*.mcap"))
    assert len(mcaps) == 1
    assert f"mcap: {mcaps[0]}" in out
    assert "overshoot_cm" in out and "rms_cm" in out
    assert "energy" in out and "Wh" in out
    assert "mission:" in err  # the progress bar at --speed max
    # A second run never overwrites the first log.
    assert (
        run_cli(
            ["--sim", "--speed", "max", "--mission", str(mission), "--log-dir", str(logs)], capsys
        )[0]
        == 0
    )
    assert len(list(logs.glob("*.mcap"))) == 2


def test_subcommands_are_wired(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(["design", "--json"], capsys)
    assert code == 0
    assert '"max_depth_m"' in out
    code, out, _ = run_cli(["mission", "check", "config/missions/basin.toml"], capsys)
    assert code == 0
    assert "fits" in out


def test_a_mission_outside_the_float_envelope_is_refused_before_diving(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # 0.2 m/s down is within [mission] max_limit_velocity_m_s but beyond the float's
    # terminal descent velocity near the surface (eq. 19: about 0.1 m/s).
    mission = write(tmp_path, "m.toml", GOOD + "limit_velocity_m_s = 0.2\n")
    code, _, err = run_cli(["--sim", "--speed", "max", "--mission", str(mission)], capsys)
    assert code == 2
    assert_one_line_error(err, "waypoint 0")
