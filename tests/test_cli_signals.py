"""Ctrl-C, SIGTERM and SIGHUP stop a running daemon cleanly: exit status, a finished log."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from seabotd.recorder import read_messages


@pytest.fixture(autouse=True)
def _undecided() -> Iterator[None]:
    """A test that runs `cli._execute` in-process leaves its stop decided (later signals
    ignored, as in the process that exits next): forgotten after each test."""
    yield
    from seabotd import cli

    cli._undecide()


def _default_sigint() -> None:
    # A shell's background jobs ignore SIGINT; a user's terminal does not.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _started(
    tmp_path: Path, module: str = "seabotd.cli", preexec: Any = _default_sigint
) -> subprocess.Popen[str]:
    """`--sim --speed 50` logging into `tmp_path`, once its log file exists."""
    proc = subprocess.Popen(
        [sys.executable, "-m", module, "--sim", "--speed", "50", "--log-dir", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=preexec,
    )
    deadline = time.monotonic() + 30
    while not list(tmp_path.glob("*.mcap")) and time.monotonic() < deadline:
        time.sleep(0.1)
    return proc


@pytest.mark.parametrize(
    ("sig", "code", "word"),
    [
        (signal.SIGINT, 130, "interrupted"),
        (signal.SIGTERM, 143, "terminated"),
        (signal.SIGHUP, 129, "hung up"),  # the ssh session that started it dropped
        # A stray `kill -USR1`: these killed the process, piston where it was, log open.
        (signal.SIGUSR1, 138, "user signal 1"),
        (signal.SIGUSR2, 140, "user signal 2"),
        (signal.SIGALRM, 142, "alarm"),
    ],
)
def test_stop_is_clean(tmp_path: Path, sig: int, code: int, word: str) -> None:
    proc = _started(tmp_path)
    try:
        time.sleep(3.0)  # about 150 s of simulated mission: the float is sinking
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == code, err
    assert word in err
    assert "Traceback" not in err
    (log,) = tmp_path.glob("*.mcap")
    assert f"mcap: {log}" in out
    messages = list(read_messages(log))
    assert len(messages) > 100
    assert any(topic.endswith("/piston_state") for topic, _, _ in messages)
    # The file was finished: it ends with the MCAP footer magic.
    with log.open("rb") as f:
        f.seek(-8, 2)
        assert f.read() == b"\x89MCAP0\r\n"


def test_a_stop_signal_as_the_loop_starts_still_stops_the_run(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """SIGTERM in the moment the event loop starts, before its own handlers: raised
    there, it could be swallowed by the loop (1 run in 8 at 0.23 s once kept running)."""
    import asyncio

    from seabotd import cli

    async def forever() -> None:
        await asyncio.sleep(3600.0)

    def factory() -> asyncio.AbstractEventLoop:
        cli._raise_terminated(signal.SIGTERM, None)  # as the signal would, now
        return asyncio.new_event_loop()

    code, result = cli._execute(factory, forever)
    assert (code, result) == (143, None)
    assert "seabotd: terminated; piston not driven, log closed" in capsys.readouterr().err


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGUSR1])
def test_a_stop_signal_as_the_work_ends_is_not_lost(sig: int) -> None:
    """A signal that comes as the mission's coroutine returns: the loop's own handler only
    noted it for later, and was removed with it unseen, so the run exited 0 (2 tries in
    8). In a child process: were the handler missing, the signal would kill it."""
    script = f"""
import asyncio, os, signal
from seabotd import cli

async def work():
    os.kill(os.getpid(), {int(sig)})  # delivered now, as the work returns
    return "done"

code, result = cli._execute(None, work)
print(code, result)
"""
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [str(128 + sig), "done"]
    word = {signal.SIGTERM: "terminated", signal.SIGUSR1: "user signal 1"}[sig]
    assert f"seabotd: {word}" in proc.stderr


_CLEANUP = """
import asyncio, os, signal, sys
from seabotd import cli

async def work():
    loop = asyncio.get_running_loop()
    loop.call_later(0.1, os.kill, os.getpid(), signal.SIGTERM)
    try:
        await asyncio.sleep(3600)
    except asyncio.CancelledError:
        os.kill(os.getpid(), {second})  # while the clean stop runs (the piston goes out)
        try:
            await asyncio.sleep({cleanup_s})
        except asyncio.CancelledError:
            print("cleanup cut short")
            raise
        print("cleanup done")
        raise

print(cli._execute(None, work)[0])
"""


@pytest.mark.parametrize("second", [signal.SIGINT, signal.SIGTERM])
def test_a_second_stop_signal_does_not_cut_the_clean_stop_short(second: int) -> None:
    """A second Ctrl-C or SIGTERM right after the first: the cleanup (where the piston's
    safe set point is written) runs to its end (a second Ctrl-C cancelled it)."""
    script = _CLEANUP.format(second=int(second), cleanup_s=0.3)
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60
    )
    assert proc.stdout.split() == ["cleanup", "done", "143"], (proc.stdout, proc.stderr)


def test_a_ctrl_c_long_after_the_first_stop_still_interrupts() -> None:
    """A cleanup that hangs: a Ctrl-C `STOP_AGAIN_S` after the stop began interrupts it
    (the status stays the first signal's: 143)."""
    from seabotd.cli import STOP_AGAIN_S

    script = _CLEANUP.format(second=int(signal.SIGINT), cleanup_s=3600).replace(
        "os.kill(os.getpid(), 2)",
        f"loop.call_later({STOP_AGAIN_S + 0.5}, os.kill, os.getpid(), 2)",
    )
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60
    )
    assert time.monotonic() - t0 < STOP_AGAIN_S + 20
    assert proc.stdout.split() == ["cleanup", "cut", "short", "143"], (proc.stdout, proc.stderr)


def test_signals_after_the_first_never_change_the_status_it_gave(tmp_path: Path) -> None:
    """SIGTERM, then SIGHUP every 5 ms until the process is gone: once the run had
    restored the default handlers, one of them killed it in its exit (-1, after a
    'terminated' line). The status stays the first signal's: 143."""
    proc = _started(tmp_path, "seabotd.entry")
    try:
        time.sleep(2.0)
        proc.send_signal(signal.SIGTERM)
        while proc.poll() is None:
            time.sleep(0.005)
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGHUP)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert "seabotd: terminated; piston sent out, log closed" in err


def _stopped_while_importing(module: str, run: str) -> None:
    """Run `run` (Python) with SIGTERM, then SIGINT, sent while `module` is imported: one
    line and the signal's status each time, no traceback."""
    code = (
        "import os, runpy, signal, sys\n"
        "real = __import__\n"
        "def slow(name, *a, **k):\n"
        f"    if name == {module!r}:\n"
        "        os.kill(os.getpid(), signal.SIG)\n"
        "    return real(name, *a, **k)\n"
        "import builtins; builtins.__import__ = slow\n"
        f"{run}\n"
    )
    for name, status, word in (("SIGTERM", 143, "terminated"), ("SIGINT", 130, "interrupted")):
        out = subprocess.run(
            [sys.executable, "-c", code.replace("signal.SIG)", f"signal.{name})")],
            capture_output=True,
            text=True,
            timeout=60,
            preexec_fn=_default_sigint,
        )
        assert out.returncode == status, out.stderr
        assert out.stderr.strip() == f"seabotd: {word}", out.stderr


def test_the_entry_point_imports_the_command_line_under_its_own_handlers() -> None:
    """Ctrl-C or SIGTERM while `seabotd` still imports its modules: one line, no traceback."""
    _stopped_while_importing("seabotd.cli", "import seabotd.entry as e; sys.exit(e.main())")


def test_python_m_seabotd_cli_imports_under_the_entry_points_handlers() -> None:
    """`python -m seabotd.cli` too: a stop signal while it imports the daemon's modules is
    one line and the signal's status (it was a traceback: KeyboardInterrupt, or a
    SIGTERM's death with no word)."""
    _stopped_while_importing(
        "seabotd.mission.accept",
        "sys.argv = ['seabotd.cli', '--help']; "
        "runpy.run_module('seabotd.cli', run_name='__main__', alter_sys=True)",
    )


def test_a_stop_signal_while_the_modules_load_is_held_then_raised() -> None:
    """Raised inside an import, a signal could be swallowed or rewrapped (a traceback
    once: RuntimeError: Error calling __set_name__); held, it is raised after it."""
    from seabotd import cli

    with pytest.raises(cli._Terminated) as info, cli._signals_held():
        cli._raise_terminated(signal.SIGHUP, None)  # as the signal would, now
        import seabotd.daemon  # noqa: F401  (what the hold is for)
    assert info.value.signum == signal.SIGHUP
    with pytest.raises(cli._Terminated):  # outside, raised at once again
        cli._raise_terminated(signal.SIGTERM, None)


def test_ctrl_c_while_the_modules_load_is_held_then_raised() -> None:
    """Ctrl-C 0.3 s after the start landed in pydantic's class creation, which rewrapped
    the KeyboardInterrupt: "RuntimeError: Error calling __set_name__", a traceback and
    exit 1. Held, it is raised after the imports."""
    from seabotd import cli

    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        pytest.skip("this runner does not leave Ctrl-C to Python")
    continued = []
    with pytest.raises(KeyboardInterrupt), cli._signals_held():
        signal.raise_signal(signal.SIGINT)
        continued.append(True)  # not raised inside: the import would have gone on
    assert continued
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


ENTRY_UNDER_CTRL_C = """
import builtins, signal, sys
real = builtins.__import__
def ctrl_c_in_the_import(name, *args, **kwargs):
    if name == "seabotd.cli":
        signal.raise_signal(signal.SIGINT)
        print("import went on", file=sys.stderr)
    return real(name, *args, **kwargs)
builtins.__import__ = ctrl_c_in_the_import
sys.argv = ["seabotd", "--help"]
from seabotd.entry import main
sys.exit(main())
"""


def test_ctrl_c_while_the_entry_point_imports_is_one_line() -> None:
    run = subprocess.run(
        [sys.executable, "-c", ENTRY_UNDER_CTRL_C],
        capture_output=True,
        text=True,
        preexec_fn=_default_sigint,
        timeout=120,
    )
    assert run.returncode == 130, run.stderr
    assert "import went on" in run.stderr  # held, not raised inside the import
    assert run.stderr.strip().splitlines()[-1] == "seabotd: interrupted"
    assert "Traceback" not in run.stderr


def _sighup_ignored() -> None:
    _default_sigint()
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as `nohup` starts it


@pytest.mark.parametrize("module", ["seabotd.entry", "seabotd.cli"])
def test_a_signal_ignored_at_start_stays_ignored_and_sigquit_stops_cleanly(
    tmp_path: Path, module: str
) -> None:
    """Started under `nohup` (SIGHUP ignored), a hang-up does not end the mission; a
    SIGQUIT (Ctrl-\\) stops it as cleanly as SIGTERM: 131, a finished log."""
    proc = _started(tmp_path, module, _sighup_ignored)
    try:
        time.sleep(1.0)
        proc.send_signal(signal.SIGHUP)
        time.sleep(1.0)
        assert proc.poll() is None, proc.communicate()[1]
        proc.send_signal(signal.SIGQUIT)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 131, err
    assert "seabotd: quit; piston sent out, log closed" in err
    (log,) = tmp_path.glob("*.mcap")
    with log.open("rb") as f:
        f.seek(-8, 2)
        assert f.read() == b"\x89MCAP0\r\n"


def test_a_stop_while_the_zenoh_session_opens_exits_cleanly(tmp_path: Path) -> None:
    """SIGTERM 0.4-0.5 s after the link starts, while its session is being opened in a
    thread: that thread is waited for (bounded) before the interpreter shuts down (it
    aborted the process, SIGABRT 'exception not rethrown', in 4 of 6 tries)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mission = tmp_path / "m.toml"
    mission.write_text("version = 1\n[[waypoint]]\ndepth_m = 2.0\nduration_s = 600\n")
    codes = []
    for delay in (0.40, 0.44, 0.48):
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "seabotd.entry",
                "--sim",
                "--speed",
                "20",
                "--listen",
                f"tcp/127.0.0.1:{port}",
                "--mission",
                str(mission),
                "--log-dir",
                str(tmp_path),
            ],
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=_default_sigint,
        )
        try:
            assert proc.stderr is not None
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                line = proc.stderr.readline()
                if not line or "zenoh" in line:
                    break
            time.sleep(delay)
            proc.send_signal(signal.SIGTERM)
            proc.communicate(timeout=30)
        finally:
            proc.kill()
        codes.append(proc.returncode)
    assert codes == [143, 143, 143]
