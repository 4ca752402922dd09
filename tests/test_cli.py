"""The seabotd command line: clear one-line errors and exit 2 for bad input; a whole run."""

from __future__ import annotations

import errno
import io
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest

import seabotd.cli as cli
import seabotd.daemon
from seabotd.cli import build_parser, main
from seabotd.daemon import RunResult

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
        # Strict types: not 1 m, not 400 s, no infinities or NaN.
        (GOOD.replace("depth_m = 1.0", "depth_m = true"), ["waypoint.0.depth_m", "number"]),
        (GOOD.replace("400", '"400"'), ["waypoint.0.duration_s", "number"]),
        (GOOD.replace("depth_m = 1.0", "depth_m = nan"), ["waypoint.0.depth_m", "finite"]),
        (GOOD.replace("400", "inf"), ["waypoint.0.duration_s", "finite"]),
        (GOOD + "limit_velocity_m_s = inf\n", ["waypoint.0.limit_velocity_m_s", "finite"]),
        (GOOD.replace('start = "now"', "start = 5"), ["start"]),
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


@pytest.mark.parametrize(
    "speed", ["0", "-2", "fast", "1e9", "inf", "-inf", "nan", "1e300", "0.001", "10001", "1_0"]
)
def test_bad_speed_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], speed: str
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--sim", "--speed", speed])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert_one_line_error(err, "--speed")


@pytest.mark.parametrize(
    ("speed", "value"), [("max", None), ("10", 10.0), ("0.01", 0.01), ("10000", 10000.0)]
)
def test_sane_speeds_are_accepted(speed: str, value: float | None) -> None:
    assert build_parser().parse_args(["--speed", speed]).speed == value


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


# -- strict mission files keep TOML's arrays and datetimes; endless files ----------------


def test_a_toml_datetime_start_and_integer_depths_are_accepted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mission = write(
        tmp_path,
        "m.toml",
        "version = 1\nstart = 2019-10-10T15:06:00Z\n"
        "[[waypoint]]\ndepth_m = 1\nduration_s = 400\n"
        "[[waypoint]]\ndepth_m = 2\nduration_s = 400\n",
    )
    code, out, err = run_cli(["mission", "check", str(mission)], capsys)
    assert code == 0, err
    assert "fits" in out


def test_an_endless_mission_file_is_refused_on_one_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code, _, err = run_cli(["--sim", "--speed", "max", "--mission", "/dev/zero"], capsys)
    assert code == 2
    assert_one_line_error(err, "/dev/zero", "larger than")


# -- the log directory, checked before the run ---------------------------------------------


def fake_daemon(
    monkeypatch: pytest.MonkeyPatch, failure: str | None = None, wall_s: float = 0.5
) -> list[Any]:
    """Replace the daemon by one that writes a log (its magic only) and returns at once."""
    calls: list[Any] = []

    async def run_daemon(cfg: Any, mission: Any, **kwargs: Any) -> RunResult:
        log_path = kwargs.get("log_path")
        calls.append(log_path)
        if log_path is not None:
            log_path.write_bytes(b"\x89MCAP0\r\n")
        return RunResult(log_path, None, 400.0, wall_s, failure=failure)

    monkeypatch.setattr(seabotd.daemon, "run_daemon", run_daemon)
    return calls


def run_with_log_dir(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], log_dir: Path
) -> tuple[int, str]:
    mission = write(tmp_path, "m.toml", GOOD)
    args = ["--sim", "--speed", "max", "--no-progress", "--mission", str(mission)]
    code, _, err = run_cli([*args, "--log-dir", str(log_dir)], capsys)
    return code, err


def test_a_log_dir_that_is_a_file_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = fake_daemon(monkeypatch)
    log_dir = write(tmp_path, "runs", "a file")
    code, err = run_with_log_dir(tmp_path, capsys, log_dir)
    assert code == 2
    assert_one_line_error(err, f"--log-dir {log_dir}", "not a directory")
    assert calls == [] and "simulating" not in err


def test_a_log_dir_under_a_file_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = fake_daemon(monkeypatch)
    log_dir = write(tmp_path, "file", "a file") / "runs"
    code, err = run_with_log_dir(tmp_path, capsys, log_dir)
    assert code == 2
    assert_one_line_error(err, f"--log-dir {log_dir}", "cannot create it", "Not a directory")
    assert calls == []


def test_a_log_dir_that_cannot_be_created_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = fake_daemon(monkeypatch)
    log_dir = tmp_path / "runs"

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

    with monkeypatch.context() as m:
        m.setattr(Path, "mkdir", refuse)
        code, err = run_with_log_dir(tmp_path, capsys, log_dir)
    assert code == 2
    assert_one_line_error(err, f"--log-dir {log_dir}", "cannot create it", "Permission denied")
    assert calls == []


def test_a_read_only_log_dir_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The tests may run as root, whom mode bits do not stop: fake a read-only directory.
    calls = fake_daemon(monkeypatch)
    log_dir = tmp_path / "runs"
    log_dir.mkdir()
    with monkeypatch.context() as m:
        m.setattr(cli.os, "access", lambda path, mode: False)
        code, err = run_with_log_dir(tmp_path, capsys, log_dir)
    assert code == 2
    assert_one_line_error(err, f"--log-dir {log_dir}", "not writable")

    def read_only(*args: Any, **kwargs: Any) -> Any:
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    with monkeypatch.context() as m:
        m.setattr(tempfile, "mkstemp", read_only)  # the mode bits say yes, the probe no
        code, err = run_with_log_dir(tmp_path, capsys, log_dir)
    assert code == 2
    assert_one_line_error(err, f"--log-dir {log_dir}", "cannot write there", "Read-only")
    assert calls == []
    assert list(log_dir.iterdir()) == []  # no probe file, no log left behind


def test_a_full_disk_at_start_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = fake_daemon(monkeypatch)
    log_dir = tmp_path / "runs"
    free = [cli.MIN_FREE_BYTES - 1]
    real = shutil.disk_usage

    def disk_usage(path: Any) -> Any:
        usage = real(path)
        return type(usage)(usage.total, usage.total - free[0], free[0])

    monkeypatch.setattr(shutil, "disk_usage", disk_usage)
    code, err = run_with_log_dir(tmp_path, capsys, log_dir)
    assert code == 2
    assert_one_line_error(err, f"--log-dir {log_dir}", "MiB free", "16 MiB")
    assert calls == []
    free[0] = cli.MIN_FREE_BYTES  # just enough
    code, err = run_with_log_dir(tmp_path, capsys, log_dir)
    assert code == 0, err
    assert len(calls) == 1


def test_no_log_skips_the_log_dir_checks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = fake_daemon(monkeypatch)
    log_dir = write(tmp_path, "runs", "a file")
    mission = write(tmp_path, "m.toml", GOOD)
    args = ["--sim", "--speed", "max", "--no-progress", "--no-log", "--log-dir", str(log_dir)]
    code, _, err = run_cli([*args, "--mission", str(mission)], capsys)
    assert code == 0, err
    assert calls == [None]


# -- Ctrl-C and SIGTERM before the run: one line, 130 or 143 -------------------------------


@pytest.mark.parametrize("stage", ["load_config", "load_mission", "accept_mission"])
def test_ctrl_c_while_loading_or_checking_exits_130(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    stage: str,
) -> None:
    def interrupt(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, stage, interrupt)
    mission = write(tmp_path, "m.toml", GOOD)
    code, _, err = run_cli(["--sim", "--speed", "max", "--mission", str(mission)], capsys)
    assert code == 130
    assert err.splitlines() == ["seabotd: interrupted"]


@pytest.mark.parametrize("stage", ["load_config", "load_mission", "accept_mission"])
def test_sigterm_while_loading_or_checking_exits_143(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    stage: str,
) -> None:
    before = signal.getsignal(signal.SIGTERM)

    def terminate(*args: Any, **kwargs: Any) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(10)  # the handler raises first
        raise AssertionError("SIGTERM did not stop seabotd")

    monkeypatch.setattr(cli, stage, terminate)
    mission = write(tmp_path, "m.toml", GOOD)
    code, _, err = run_cli(["--sim", "--speed", "max", "--mission", str(mission)], capsys)
    assert code == 143
    assert err.splitlines() == ["seabotd: terminated"]
    assert signal.getsignal(signal.SIGTERM) is before  # restored


def test_ctrl_c_in_a_subcommand_exits_130(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import seabotd.design.cli

    def interrupt(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(seabotd.design.cli, "design_report", interrupt)
    code, _, err = run_cli(["design"], capsys)
    assert code == 130
    assert err.splitlines() == ["seabotd: interrupted"]


def _default_sigint() -> None:
    # A shell's background jobs ignore SIGINT; a user's terminal does not.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize(
    ("sig", "code", "word", "option"),
    [
        (signal.SIGINT, 130, "interrupted", "--mission"),
        (signal.SIGTERM, 143, "terminated", "--config"),
    ],
)
def test_a_signal_while_a_file_is_read_stops_on_one_line(
    tmp_path: Path, sig: int, code: int, word: str, option: str
) -> None:
    """A FIFO that never ends: seabotd waits in `read_toml` when the signal comes."""
    fifo = tmp_path / "blocked.toml"
    os.mkfifo(fifo)
    proc = subprocess.Popen(
        [sys.executable, "-m", "seabotd.cli", "--sim", "--no-log", option, str(fifo)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,
    )
    fd = None
    try:
        deadline = time.monotonic() + 60
        while fd is None:  # opening the writing end succeeds once seabotd opened the file
            try:
                fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
            except OSError as exc:
                if exc.errno != errno.ENXIO or time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        time.sleep(0.3)  # now in the read, waiting for the rest of the file
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        if fd is not None:
            os.close(fd)
        proc.kill()
    assert proc.returncode == code, err
    assert err.splitlines() == [f"seabotd: {word}"]


# -- a mission that fails: its cause, last, and exit 1 ---------------------------------------


def run_merged(monkeypatch: pytest.MonkeyPatch, args: list[str]) -> tuple[int, list[str]]:
    """Run main with stdout and stderr in one stream, to see the order of the lines."""
    both = io.StringIO()
    monkeypatch.setattr(sys, "stdout", both)
    monkeypatch.setattr(sys, "stderr", both)
    code = main(args)
    monkeypatch.undo()
    return code, both.getvalue().splitlines()


def test_a_failed_mission_prints_its_cause_after_the_log_and_exits_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cause = "piston unusable for 12 s (no state from the board)"
    fake_daemon(monkeypatch, failure=cause)
    mission = write(tmp_path, "m.toml", GOOD)
    logs = tmp_path / "runs"
    args = ["--sim", "--speed", "max", "--no-progress", "--log-dir", str(logs)]
    code, lines = run_merged(monkeypatch, [*args, "--mission", str(mission)])
    assert code == 1
    (mcap,) = logs.glob("*.mcap")
    summary = next(i for i, line in enumerate(lines) if line.startswith("simulated "))
    assert lines.index(f"mcap: {mcap}") < summary < len(lines) - 1
    assert lines[-1] == f"seabotd: mission failed: {cause}"
    assert not any("Traceback" in line for line in lines)


@pytest.mark.parametrize(
    ("wall_s", "line"),
    [(0.5, "simulated 400 s in 0.5 s (800x real time)"), (1e-6, "simulated 400 s in 0.0 s")],
)
def test_the_speed_up_is_printed_only_for_a_run_long_enough_to_time(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, wall_s: float, line: str
) -> None:
    """A run refused at once (simulated time passes, no wall time) gets no absurd ratio."""
    fake_daemon(monkeypatch, failure="refusing to dive: piston board did not answer", wall_s=wall_s)
    mission = write(tmp_path, "m.toml", GOOD)
    _, lines = run_merged(
        monkeypatch, ["--sim", "--speed", "max", "--no-log", "--mission", str(mission)]
    )
    assert line in lines


def test_a_mission_without_failure_exits_0(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake_daemon(monkeypatch, failure=None)
    mission = write(tmp_path, "m.toml", GOOD)
    code, lines = run_merged(
        monkeypatch, ["--sim", "--speed", "max", "--no-log", "--mission", str(mission)]
    )
    assert code == 0
    assert not any("failed" in line for line in lines)


def test_an_io_error_while_running_is_one_line_and_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    async def run_daemon(*args: Any, **kwargs: Any) -> RunResult:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "runs/x.mcap")

    monkeypatch.setattr(seabotd.daemon, "run_daemon", run_daemon)
    mission = write(tmp_path, "m.toml", GOOD)
    args = ["--sim", "--speed", "max", "--no-log", "--no-progress"]
    code, _, err = run_cli([*args, "--mission", str(mission)], capsys)
    assert code == 1
    assert_one_line_error(err, "No space left on device")
    assert "Traceback" not in err


def test_a_hardware_gnss_backend_refuses_a_simulation_faster_than_real_time(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[gnss]\nbackend = "hardware"\nport = "/dev/ttyUSB0"\n')
    code = main(["--sim", "--speed", "max", "--config", str(cfg), "--no-log"])
    assert code == 2
    assert "real time" in capsys.readouterr().err


def test_a_stop_too_short_to_settle_is_a_warning_and_the_mission_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Reached (within 5 cm) but not settled (2 cm) before it ends: said, not refused."""
    fake_daemon(monkeypatch, failure=None)
    text = (
        "version = 1\n[[waypoint]]\ndepth_m = 13.5\nduration_s = 1120\nlimit_velocity_m_s = 0.02\n"
    )
    mission = write(tmp_path, "m.toml", text)
    code, lines = run_merged(
        monkeypatch, ["--sim", "--speed", "max", "--no-log", "--mission", str(mission)]
    )
    assert code == 0
    warnings = [line for line in lines if line.startswith("seabotd: warning: ")]
    assert len(warnings) == 1 and "waypoint 0 (13.5 m)" in warnings[0], lines
    assert "settles (within 2 cm) only after" in warnings[0]


def test_foxglove_sdks_warnings_are_left_out_of_the_console() -> None:
    """On a full disk foxglove-sdk warns with a quoted traceback; the recorder says it
    in one line of its own."""
    import logging

    from seabotd.cli import quiet_foxglove

    def record(name: str, level: int) -> logging.LogRecord:
        return logging.LogRecord(name, level, __file__, 1, "McapError(...)", None, None)

    assert not quiet_foxglove(record("foxglove.log_sink_set", logging.WARNING))
    assert quiet_foxglove(record("foxglove.log_sink_set", logging.ERROR))
    assert quiet_foxglove(record("seabotd.recorder", logging.WARNING))


@pytest.mark.parametrize("section", ["commands", "iridium"])
def test_a_key_without_a_counter_file_is_warned_of(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, section: str
) -> None:
    """Without a counter file, a command signed before a restart is accepted again after
    it: said at start, once."""
    from seabotd.keys import write_new_key

    fake_daemon(monkeypatch)
    write_new_key(tmp_path / "k.key")
    cfg = write(tmp_path, "c.toml", f'[{section}]\nkey_file = "{tmp_path / "k.key"}"\n')
    mission = write(tmp_path, "m.toml", GOOD)
    argv = ["--sim", "--speed", "max", "--no-log", "--config", str(cfg), "--mission", str(mission)]
    _, lines = run_merged(monkeypatch, argv)
    warned = [line for line in lines if "without counter_file" in line]
    assert warned == [
        f"seabotd: warning: [{section}] key_file without counter_file: the counter is kept in "
        "memory only, and a command signed before a restart can be replayed after it"
    ]


def test_a_reader_gone_away_is_no_success(tmp_path: Path) -> None:
    """`seabotd mission check F | head -1` exited 0 for a mission that does not fit: a
    script with pipefail read "fits". Now 141, as a tool killed by SIGPIPE."""
    import subprocess
    import sys

    legs = "[[waypoint]]\ndepth_m = 80.0\nduration_s = 60\n" * 3000  # 3000 violations
    mission = write(tmp_path, "m.toml", "version = 1\n" + legs)
    check = subprocess.Popen(
        [sys.executable, "-m", "seabotd.cli", "mission", "check", str(mission)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert check.stdout is not None and check.stderr is not None
    check.stdout.readline()
    check.stdout.close()  # as `head -1` does
    err = check.stderr.read().decode()
    assert check.wait(timeout=60) == 141, err
    assert "Traceback" not in err


def test_a_log_that_was_never_written_is_not_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run whose log could not start (a full disk) ended with `mcap: <file>` naming a
    file of 0 bytes, never written."""
    from seabotd.cli import _print_logs

    empty, kept = tmp_path / "a-0001.mcap", tmp_path / "b-0001.mcap"
    empty.write_bytes(b"")
    kept.write_bytes(b"\x89MCAP0\r\n")
    _print_logs([empty, kept, tmp_path / "gone-0001.mcap"])
    assert capsys.readouterr().out.splitlines() == [f"mcap: {kept}"]


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--log-dir", ""], "--log-dir"),
        (["--state-dir", ""], "--state-dir"),
        (["--float-id", "a/b"], "--float-id"),
        (["--float-id", "x" * 65], "--float-id"),
    ],
)
def test_an_empty_directory_or_a_bad_float_id_names_its_flag(
    capsys: pytest.CaptureFixture[str], argv: list[str], flag: str
) -> None:
    """An empty --log-dir recorded into the current directory without a word; a bad
    --float-id was named 'command line: float_id: String should match pattern'."""
    with pytest.raises(SystemExit) as exc:
        main(["--sim", *argv])
    assert exc.value.code == 2
    assert_one_line_error(capsys.readouterr().err, f"argument {flag}")
