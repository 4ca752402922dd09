"""kill -9 of a running daemon: the log it leaves reads back (with the mcap library's
stream reader and with ours), holds every message older than two seconds of wall time
before the kill, and is recovered into a finished file at the next start."""

from __future__ import annotations

import itertools
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from seabotd.logfiles import recover_directory
from seabotd.logread import has_footer
from seabotd.recorder import read_messages

MISSION = 'version = 1\nstart = "now"\n[[waypoint]]\ndepth_m = 1.0\nduration_s = 300\n'
KILL_AFTER_S = 3.9
"""After the log appears: just before the recorder's fourth flush, the worst moment."""


def test_kill_9_loses_at_most_about_a_second_and_the_log_is_recovered(tmp_path: Path) -> None:
    mission = tmp_path / "m.toml"
    mission.write_text(MISSION)
    logs = tmp_path / "logs"
    # --speed 1: the simulated UTC of a message is the wall-clock time it was published
    # (a "now" mission's simulated epoch is the real time at start, taken before the
    # loop's clock starts: the ages measured below can only be larger than the true ones).
    args = ["--sim", "--speed", "1", "--no-progress", "--mission", str(mission)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "seabotd.cli", *args, "--log-dir", str(logs)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 30
        while not list(logs.glob("*.mcap")) and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(KILL_AFTER_S)
        kill_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == -signal.SIGKILL, err.decode()
    (log,) = logs.glob("*.mcap")
    with open(log, "rb") as f:
        assert not has_footer(f)
        # The mcap library's stream reader reads every record, up to the missing footer.
        streamed = 0
        with pytest.raises(EndOfFile):
            for record in StreamReader(f).records:
                streamed += isinstance(record, Message)
    got = list(read_messages(log))
    assert streamed == len(got) > 100
    newest_age_s = (kill_ns - max(t for _, t, _ in got)) / 1e9
    print(f"kill -9: the newest message kept was {newest_age_s:.3f} s old")
    assert newest_age_s <= 2.0
    # Nothing missing before it: the 5 Hz pressure samples from the start, without a gap.
    pressure = [m["time_s"] for topic, _, m in got if topic.endswith("/pressure_sample")]
    assert pressure[0] < 0.5
    assert all(b - a < 0.3 for a, b in itertools.pairwise(pressure))
    assert pressure[-1] > KILL_AFTER_S - 2.0

    (done,) = recover_directory(logs)  # as the next start does
    assert done.messages == len(got) and done.torn_bytes == 0
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(got)
    assert list(read_messages(log)) == got
