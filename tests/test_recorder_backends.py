"""The two MCAP writers behind McapRecorder (foxglove-sdk's Rust writer, the pure-Python
mcap writer): the same file from both, a crash after a flush, a disk that fills up at
any byte, and how foxglove-sdk reports a write error.
"""

from __future__ import annotations

import errno
import functools
import gc
import io
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from seabotd.messages import PressureSample, SafetyStatus
from seabotd.recorder import (
    CHUNK_SIZE_BYTES,
    BackendName,
    McapRecorder,
    available_backends,
    read_messages,
)
from tests.test_recorder import (
    BACKENDS,
    FIRST_SEQUENCE,
    FLOAT_ID,
    as_dict,
    fill_disk_at,
    own_topics,
    samples,
    utc_ns,
)

needs_foxglove = pytest.mark.skipif(
    "foxglove" not in available_backends(), reason="foxglove-sdk is not installed"
)


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> BackendName:
    """The MCAP writer under test."""
    name: BackendName = request.param
    return name


def batches(count: int, big: int | None = None) -> list[list[Any]]:
    """`count` batches of one message of each type, 0.2 s apart; batch `big` also holds
    more PressureSamples than fit in one chunk (the writer ends a chunk by itself)."""
    out: list[list[Any]] = []
    for i in range(count):
        batch = samples(i * 0.2)
        if i == big:
            n = CHUNK_SIZE_BYTES // 100  # >= 100 bytes of JSON each: more than a chunk
            batch += [PressureSample(i * 0.2 + k * 1e-5, 1e5 + k, 15.0) for k in range(n)]
        out.append(batch)
    return out


def dicts(msgs: list[Any]) -> list[dict[str, Any]]:
    return [as_dict(m) for m in msgs]


def read(path: Path) -> list[dict[str, Any]]:
    """The bus messages of a file (not the Foxglove channels derived from them)."""
    return [d for _, _, d in read_messages(path, own_topics)]


# -- the same file from both writers ------------------------------------------------------


def _describe(path: Path) -> dict[str, Any]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        topics = {c.id: c.topic for c in summary.channels.values()}
        messages = []
        sequences: dict[str, list[int]] = {}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            messages.append((channel.topic, message.log_time, message.publish_time, message.data))
            sequences.setdefault(channel.topic, []).append(message.sequence)
        return {
            "profile": header.profile,
            "schemas": sorted((s.name, s.encoding, s.data) for s in summary.schemas.values()),
            "channels": sorted(
                (c.topic, c.message_encoding, summary.schemas[c.schema_id].name, c.metadata)
                for c in summary.channels.values()
            ),
            # Less the run's first file, which names this one (the two have other names).
            "metadata": [
                (m.name, {k: v for k, v in m.metadata.items() if k != "first_file"})
                for m in reader.iter_metadata()
            ],
            "compression": {c.compression for c in summary.chunk_indexes},
            "chunks": len(summary.chunk_indexes),
            "counts": {topics[i]: n for i, n in summary.statistics.channel_message_counts.items()},
            "messages": messages,
            "sequences": sequences,
        }


@needs_foxglove
def test_both_writers_write_the_same_file(tmp_path: Path) -> None:
    files = {}
    for name in ("foxglove", "python"):
        path = files[name] = tmp_path / f"{name}.mcap"
        with McapRecorder(path, FLOAT_ID, utc_ns, profile="seabot", backend=name) as rec:
            for batch in batches(6, big=3):
                rec.write_many(batch)
                rec.flush()
    fox, py = _describe(files["foxglove"]), _describe(files["python"])
    assert fox["compression"] == py["compression"] == {"zstd"}
    assert fox["chunks"] == py["chunks"] >= 7  # one per flush, one more for the big batch
    for name, first in FIRST_SEQUENCE.items():
        described = fox if name == "foxglove" else py
        for topic, sequence in described.pop("sequences").items():
            assert sequence == list(range(first, first + len(sequence))), (name, topic)
    assert fox == py  # everything but the header's library and the sequence numbers
    assert read(files["foxglove"]) == read(files["python"])


def test_two_recorders_in_one_process_keep_their_messages_apart(
    tmp_path: Path, backend: BackendName
) -> None:
    # foxglove-sdk routes a channel's messages to every sink of its context: each
    # recorder has a context of its own, so neither file gets the other's messages.
    a = McapRecorder(tmp_path / "a.mcap", FLOAT_ID, utc_ns, backend=backend)
    b = McapRecorder(tmp_path / "b.mcap", FLOAT_ID, utc_ns, backend=backend)
    a.write_many(samples(1.0))
    b.write(PressureSample(2.0, 1e5, 15.0))
    a.write(PressureSample(3.0, 2e5, 15.0))
    a.close()
    b.close()
    assert read(tmp_path / "a.mcap") == dicts([*samples(1.0), PressureSample(3.0, 2e5, 15.0)])
    assert read(tmp_path / "b.mcap") == dicts([PressureSample(2.0, 1e5, 15.0)])


# -- a crash: what a flush made durable survives ---------------------------------------


def test_a_crash_after_flush_keeps_every_flushed_message(
    tmp_path: Path, backend: BackendName, caplog: Any
) -> None:
    path = tmp_path / "live.mcap"
    first, second, big = batches(3, big=2)
    rec = McapRecorder(path, FLOAT_ID, utc_ns, backend=backend)
    rec.write_many(first)
    rec.flush()
    flushed = tmp_path / "flushed.mcap"  # the disk as kill -9 would leave it
    shutil.copy(path, flushed)
    rec.write_many(second)  # in the chunk in progress
    in_progress = tmp_path / "in_progress.mcap"
    shutil.copy(path, in_progress)
    rec.write_many(big)  # the writer ends a full chunk by itself
    chunk_ended = tmp_path / "chunk_ended.mcap"
    shutil.copy(path, chunk_ended)
    with caplog.at_level(logging.WARNING, logger="seabotd.recorder"):
        assert read(flushed) == dicts(first)
        assert read(in_progress) == dicts(first)
        got = read(chunk_ended)
    assert "unfinished" in caplog.text  # none has a footer: they were scanned
    everything = dicts(first + second + big)
    assert len(first) + len(second) < len(got) < len(everything)
    assert got == everything[: len(got)]
    rec.close()
    assert read(path) == everything


_KILLED_CHILD = """
import os, signal, sys
from pathlib import Path
from seabotd.messages import PressureSample
from seabotd.recorder import McapRecorder

rec = McapRecorder(Path(sys.argv[1]), "seabot-7", lambda t: int(t * 1e9), backend=sys.argv[2])
for i in range(5):
    rec.write_many(PressureSample(i + k / 100, 1e5 + k, 15.0) for k in range(100))
    rec.flush()
rec.write_many(PressureSample(9.0 + k / 100, 1e5, 15.0) for k in range(100))  # not flushed
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_kill_9_after_flush_keeps_every_flushed_message(
    tmp_path: Path, backend: BackendName
) -> None:
    path = tmp_path / "killed.mcap"
    child = subprocess.run(
        [sys.executable, "-c", _KILLED_CHILD, str(path), backend], capture_output=True, timeout=60
    )
    assert child.returncode == -signal.SIGKILL, child.stderr.decode()
    got = read(path)
    assert len(got) == 500
    assert [d["time_s"] for d in got] == [i + k / 100 for i in range(5) for k in range(100)]


# -- a full disk, at any byte ----------------------------------------------------------


def _record_on_a_disk_of(
    path: Path, backend: BackendName, room: int | None, monkeypatch: pytest.MonkeyPatch | None
) -> tuple[int, int, McapRecorder | None]:
    """Write 8 batches (one bigger than a chunk), flushing after each, on a disk that
    holds `room` bytes. Returns how many messages were flushed (flush returned), how
    many write_many took, and the closed recorder (None if the header did not fit)."""
    if monkeypatch is not None:
        fill_disk_at(monkeypatch, [room])
    try:
        rec = McapRecorder(path, FLOAT_ID, utc_ns, backend=backend)
    except OSError as exc:
        assert exc.errno == errno.ENOSPC
        return 0, 0, None
    taken = 0
    flushed = 0
    raised: list[OSError] = []
    for batch in batches(8, big=4):
        try:
            rec.write_many(batch)
            taken += len(batch)
            rec.flush()
            flushed = taken
        except OSError as exc:
            raised.append(exc)
            assert exc.errno == errno.ENOSPC
            assert rec.failure is exc
            with pytest.raises(ValueError, match="stopped writing"):
                rec.write(SafetyStatus(99.0, False, ""))
            rec.flush()  # stopped: does nothing, raises nothing
            break
    accepted = rec.statistics().messages  # those of a write_many cut short too
    assert taken <= accepted <= taken + (len(batch) if raised else 0)
    rec.close()  # never raises
    assert rec.closed
    if raised or rec.failure is not None:
        assert rec.failure is not None and rec.failure.errno == errno.ENOSPC
    return flushed, accepted, rec


def test_the_full_disk_scenario_on_a_disk_with_room(
    tmp_path: Path, backend: BackendName, monkeypatch: pytest.MonkeyPatch
) -> None:
    flushed, accepted, rec = _record_on_a_disk_of(tmp_path / "f.mcap", backend, None, monkeypatch)
    assert rec is not None and rec.failure is None
    everything = [m for batch in batches(8, big=4) for m in batch]
    assert flushed == accepted == len(everything)
    assert read(tmp_path / "f.mcap") == dicts(everything)


@functools.cache
def _full_file_size(backend: BackendName) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "size.mcap"
        _record_on_a_disk_of(path, backend, None, None)
        return path.stat().st_size


# Where the disk fills up: `fraction` of the finished file's size plus `offset` bytes.
# In the header, the metadata, a chunk, a message index, the summary, the footer's
# trailing magic, or (1.0, 0) just enough room.
FILL_POINTS = [(0.0, 8), (0.0, 30), *((i / 20, 0) for i in range(1, 20))] + [
    (1.0, d) for d in (-1500, -600, -200, -40, -9, -1, 0)
]


@pytest.mark.parametrize(
    ("fraction", "offset"), FILL_POINTS, ids=[f"{f:g}{o:+d}" for f, o in FILL_POINTS]
)
def test_a_disk_that_fills_up_anywhere_leaves_a_readable_file(
    tmp_path: Path,
    backend: BackendName,
    monkeypatch: pytest.MonkeyPatch,
    fraction: float,
    offset: int,
) -> None:
    size = _full_file_size(backend)
    room = int(size * fraction) + offset
    path = tmp_path / "full.mcap"
    flushed, accepted, rec = _record_on_a_disk_of(path, backend, room, monkeypatch)
    assert path.stat().st_size <= room
    got = read(path)
    everything = dicts([m for batch in batches(8, big=4) for m in batch])
    # Nothing flushed is lost. The message whose write_many raised is not counted, but
    # the Python writer puts it in the chunk it then fails to end: it may be in the file.
    assert flushed <= len(got) <= accepted + (backend == "python")
    assert got == everything[: len(got)]  # nothing torn, reordered or made up
    if room >= size:
        assert rec is not None and rec.failure is None
        assert got == everything
    else:
        assert rec is None or rec.failure is not None


def test_a_disk_full_while_a_chunk_fills_up_stops_write_many(
    tmp_path: Path, backend: BackendName, monkeypatch: pytest.MonkeyPatch, caplog: Any
) -> None:
    # foxglove-sdk only logs an error of the write made by Channel.log (the chunk was
    # full): the recorder sees it through its file object and raises it all the same.
    limit: list[int | None] = [None]
    fill_disk_at(monkeypatch, limit)
    path = tmp_path / "full.mcap"
    first, big = batches(2, big=1)
    rec = McapRecorder(path, FLOAT_ID, utc_ns, backend=backend)
    rec.write_many(first)
    rec.flush()
    limit[0] = rec.statistics().file_bytes + 1000  # the next chunk does not fit
    with caplog.at_level(logging.WARNING), pytest.raises(OSError) as info:
        rec.write_many(big)
    assert info.value.errno == errno.ENOSPC
    assert rec.failure is info.value
    assert len(first) < rec.statistics().messages < len(first) + len(big)
    rec.close()
    del rec, info  # (the traceback refers to the recorder)
    gc.collect()  # a foxglove writer not closed would finish itself now, and log an error
    assert read(path) == dicts(first)
    foxglove_logs = [r for r in caplog.records if r.name.startswith("foxglove")]
    assert len(foxglove_logs) <= 1  # the failed write, not one per message after it
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


def test_after_a_failed_fsync_nothing_more_is_written(
    tmp_path: Path, backend: BackendName, monkeypatch: pytest.MonkeyPatch, caplog: Any
) -> None:
    path = tmp_path / "eio.mcap"
    first, second = batches(2)
    rec = McapRecorder(path, FLOAT_ID, utc_ns, backend=backend)
    rec.write_many(first)
    rec.flush()

    def fsync(fd: int) -> None:
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(os, "fsync", fsync)
    rec.write_many(second)
    with pytest.raises(OSError) as info:
        rec.flush()  # written and flushed, but not known to be on the disk
    assert rec.failure is info.value and info.value.errno == errno.EIO
    size = path.stat().st_size
    rec.close()
    del rec, info  # (the traceback refers to the recorder)
    gc.collect()  # a foxglove writer left open would be finished (or fail to be) now
    assert path.stat().st_size == size  # stopped: no summary, no footer
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert read(path) == dicts(first + second)


@pytest.mark.parametrize("report", ["swallowed", "runtime_error"])
def test_the_recorder_stops_however_the_writer_reports_a_write_error(
    tmp_path: Path,
    backend: BackendName,
    monkeypatch: pytest.MonkeyPatch,
    report: str,
) -> None:
    """Whether the writer raises the file's OSError (the Python writer), only logs it
    (foxglove-sdk 0.30 in Channel.log) or raises an error of its own (foxglove-sdk's
    flush and close): the recorder raises the OSError once and stops."""
    real_register = McapRecorder._register

    def register(self: McapRecorder, kind: type) -> Any:
        channel = real_register(self, kind)
        log = channel.log

        def reporting_log(data: bytes, t_ns: int) -> None:
            try:
                log(data, t_ns)
            except (OSError, RuntimeError) as exc:
                if report == "swallowed":
                    return
                raise RuntimeError("MCAP error: I/O error from writing") from exc
            if report == "runtime_error" and self._out.error is not None:
                raise RuntimeError("MCAP error: I/O error from writing")

        channel.log = reporting_log
        return channel

    monkeypatch.setattr(McapRecorder, "_register", register)
    limit: list[int | None] = [None]
    fill_disk_at(monkeypatch, limit)
    path = tmp_path / "full.mcap"
    first, big = batches(2, big=1)
    rec = McapRecorder(path, FLOAT_ID, utc_ns, backend=backend)
    rec.write_many(first)
    rec.flush()
    limit[0] = rec.statistics().file_bytes + 1000
    with pytest.raises(OSError) as info:
        rec.write_many(big)
    assert info.value.errno == errno.ENOSPC
    assert rec.failure is info.value
    with pytest.raises(ValueError, match="stopped writing"):
        rec.write_many(first)
    rec.close()
    assert read(path) == dicts(first)


# -- foxglove-sdk itself -----------------------------------------------------------------


class _NoRoomAfter(io.BytesIO):
    """A file object that takes `room` bytes, then raises ENOSPC."""

    def __init__(self, room: int) -> None:
        super().__init__()
        self.room = room

    def write(self, data: Any) -> int:
        if self.tell() + len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return super().write(data)


@needs_foxglove
def test_what_foxglove_sdk_does_when_its_file_object_fails(caplog: Any) -> None:
    """foxglove-sdk 0.30: a write error met by Channel.log (a full chunk) is logged as a
    warning and not raised; flush and close raise RuntimeError, without the OSError;
    the writer then refuses to write. The recorder copes with other ways too (above)."""
    import foxglove
    from foxglove.mcap import MCAPWriteOptions

    out = _NoRoomAfter(2000)
    context = foxglove.Context()
    options = MCAPWriteOptions(chunk_size=4096, disable_seeking=True, compression=None)
    writer = foxglove.open_mcap(out, context=context, writer_options=options)
    schema = foxglove.Schema(name="T", encoding="jsonschema", data=b"{}")
    channel = foxglove.Channel("t", schema=schema, message_encoding="json", context=context)
    with caplog.at_level(logging.WARNING):
        for i in range(100):  # 6 KB: a chunk ends and cannot be written
            channel.log(b'{"pressure_pa": 100000.0, "temperature_c": 15.0}', log_time=i)
    assert "No space left on device" in caplog.text
    assert all(r.levelno == logging.WARNING for r in caplog.records)
    with pytest.raises(RuntimeError, match="MCAP error") as info:
        writer.flush()
    assert not isinstance(info.value, OSError)
    with pytest.raises(RuntimeError):
        writer.close()
    assert out.tell() <= 2000


def test_without_foxglove_sdk_the_python_writer_records(tmp_path: Path) -> None:
    """A Raspberry Pi on 32-bit ARM has no foxglove-sdk wheel: importing it fails."""
    script = textwrap.dedent(
        """
        import sys
        sys.modules["foxglove"] = None  # import foxglove raises ImportError
        from pathlib import Path
        from seabotd.messages import PressureSample
        from seabotd.recorder import McapRecorder, available_backends, read_messages
        assert available_backends() == ("python",), available_backends()
        path = Path(sys.argv[1])
        with McapRecorder(path, "seabot-7", lambda t: int(t * 1e9)) as rec:
            assert rec.backend == "python"
            rec.write(PressureSample(1.0, 1e5, 15.0))
        print(len(list(read_messages(path))))
        """
    )
    path = tmp_path / "pi.mcap"
    child = subprocess.run(
        [sys.executable, "-c", script, str(path)], capture_output=True, text=True, timeout=60
    )
    assert child.returncode == 0, child.stderr
    assert child.stdout.split() == ["1"]
    with open(path, "rb") as f:
        assert "mcap-python" in make_reader(f).get_header().library
