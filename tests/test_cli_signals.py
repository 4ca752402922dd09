"""Ctrl-C, SIGTERM and SIGHUP stop a running daemon cleanly: exit status, a finished log."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from seabotd.recorder import read_messages


def _default_sigint() -> None:
    # A shell's background jobs ignore SIGINT; a user's terminal does not.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize(
    ("sig", "code", "word"),
    [
        (signal.SIGINT, 130, "interrupted"),
        (signal.SIGTERM, 143, "terminated"),
        (signal.SIGHUP, 129, "hung up"),  # the ssh session that started it dropped
    ],
)
def test_stop_is_clean(tmp_path: Path, sig: int, code: int, word: str) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "seabotd.cli", "--sim", "--speed", "50", "--log-dir", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,
    )
    try:
        deadline = time.monotonic() + 30
        while not list(tmp_path.glob("*.mcap")) and time.monotonic() < deadline:
            time.sleep(0.1)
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
