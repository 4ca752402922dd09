"""The recorder's files: Foxglove channels, log lines, rotation, recovery after a crash,
the log directory's size limit, and the daemon's next start in the same directory."""

from __future__ import annotations

import asyncio
import errno
import json
import logging
import os
import shutil
import threading
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader

from seabotd.bus import Bus
from seabotd.clock import SimulatedUtcClock
from seabotd.config import Config, RecorderConfig
from seabotd.daemon import run_daemon
from seabotd.errors import ConfigError
from seabotd.logfiles import (
    RECOVERED_METADATA,
    enforce_dir_limit,
    in_use,
    new_run_path,
    part_path,
    recover_directory,
    recover_file,
    run_files,
)
from seabotd.logread import has_footer
from seabotd.messages import DeviceHealth, GnssFix, PressureSample
from seabotd.mission.model import parse_mission
from seabotd.recorder import (
    BackendName,
    McapRecorder,
    RecorderLogHandler,
    open_recorder,
    read_messages,
    run_recorder,
)
from seabotd.topics import (
    LOCATION_FIX_SCHEMA,
    LOG_SCHEMA,
    LogLine,
    encode_location_fix,
    encode_log,
    foxglove_level,
)
from tests.conftest import RunVirtual
from tests.test_recorder import BACKENDS, EPOCH, FLOAT_ID, own_topics, samples, utc_ns

V = jsonschema.Draft202012Validator


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> BackendName:
    name: BackendName = request.param
    return name


def pressures(t0: float, n: int, step: float = 0.2) -> list[PressureSample]:
    return [PressureSample(t0 + i * step, 1e5 + i, 15.0) for i in range(n)]


def finished(path: Path) -> bool:
    with open(path, "rb") as f:
        return has_footer(f) and make_reader(f).get_summary() is not None


def times(path: Path) -> list[float]:
    return [d["time_s"] for t, _, d in read_messages(path, own_topics)]


# -- Foxglove schemas ------------------------------------------------------------------


def test_a_gnss_fix_is_also_a_foxglove_location_fix(tmp_path: Path, backend: BackendName) -> None:
    path = tmp_path / "gnss.mcap"
    fix = GnssFix(3.0, "2019-10-10T15:06:03Z", 48.1983, -3.0168, 1, 9, 1.2, 0.1, 270.0)
    lost = GnssFix(4.0, "", float("nan"), float("nan"), 0, 0, float("nan"), 0.0, 0.0)
    with McapRecorder(path, FLOAT_ID, utc_ns, backend=backend) as rec:
        rec.write_many([fix, lost])
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        by_topic = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        schema = by_topic[f"seabot/{FLOAT_ID}/gnss/location"]
        assert schema.name == "foxglove.LocationFix" and schema.encoding == "jsonschema"
        got = [(c.topic, json.loads(m.data), m.log_time) for _, c, m in reader.iter_messages()]
    plain = [d for t, d, _ in got if t.endswith("/gnss_fix")]
    location = [(d, ns) for t, d, ns in got if t.endswith("/gnss/location")]
    assert len(plain) == 2  # the plain channel keeps every fix
    assert len(location) == 1  # no position, nothing for a map
    loc, ns = location[0]
    V(json.loads(schema.data)).validate(loc)
    assert (loc["latitude"], loc["longitude"]) == (48.1983, -3.0168)
    assert loc["timestamp"] == {"sec": ns // 10**9, "nsec": ns % 10**9} and ns == utc_ns(3.0)
    sigma2 = (1.2 * 3.0) ** 2
    assert loc["position_covariance"] == pytest.approx(
        [sigma2, 0, 0, 0, sigma2, 0, 0, 0, 4 * sigma2]
    )
    assert loc["position_covariance_type"] == 1  # approximated


def test_location_fix_without_hdop_has_an_unknown_covariance() -> None:
    fix = GnssFix(1.0, "", 10.0, 20.0, 1, 4, float("nan"), 0.0, 0.0)
    loc = json.loads(encode_location_fix(fix, 1_500_000_000) or b"null")
    V(LOCATION_FIX_SCHEMA).validate(loc)
    assert loc["position_covariance_type"] == 0 and loc["position_covariance"] == [0.0] * 9
    assert loc["timestamp"] == {"sec": 1, "nsec": 500_000_000}


@pytest.mark.parametrize(
    ("levelno", "level"),
    [
        (logging.DEBUG, 1),
        (logging.INFO, 2),
        (logging.WARNING, 3),
        (logging.ERROR, 4),
        (logging.CRITICAL, 5),
        (35, 3),
    ],
)
def test_foxglove_log_levels(levelno: int, level: int) -> None:
    assert foxglove_level(levelno) == level
    line = LogLine(1.0, level, "hello", "seabotd.x", "x.py", 7)
    data = json.loads(encode_log(line, 2_000_000_001))
    V(LOG_SCHEMA).validate(data)
    assert data == {
        "timestamp": {"sec": 2, "nsec": 1},
        "level": level,
        "message": "hello",
        "name": "seabotd.x",
        "file": "x.py",
        "line": 7,
    }


def test_schemas_are_valid_json_schemas() -> None:
    V.check_schema(LOCATION_FIX_SCHEMA)
    V.check_schema(LOG_SCHEMA)
    with pytest.raises(jsonschema.ValidationError):
        V(LOG_SCHEMA).validate(
            {
                "timestamp": {"sec": 0, "nsec": 0},
                "level": 9,
                "message": "",
                "name": "",
                "file": "",
                "line": 0,
            }
        )


# -- log lines -------------------------------------------------------------------------


def _log_lines(path: Path) -> list[dict[str, Any]]:
    return [d for t, _, d in read_messages(path, lambda t: t.endswith("/log"))]


async def test_the_daemons_warnings_are_recorded_as_foxglove_log(
    tmp_path: Path, backend: BackendName
) -> None:
    loop = asyncio.get_running_loop()
    path = tmp_path / "log.mcap"
    cfg = RecorderConfig(flush_period_s=0.05, queue_size=100)
    rec = open_recorder(
        path, FLOAT_ID, cfg, utc_ns, durable=False, clock=loop.time, backend=backend
    )
    bus = Bus()
    task = asyncio.create_task(run_recorder(bus, rec, cfg))
    await asyncio.sleep(0)
    logging.getLogger("seabotd.control").warning("piston at %d ticks", 1200)
    logging.getLogger("seabotd.control").info("not at the default level")
    logging.getLogger("elsewhere").error("not of the seabotd tree")
    line_no = _this_line() + 1
    logging.getLogger("seabotd.safety").error("leak: humidity %.0f %%", 75.0)
    await asyncio.sleep(0.2)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    lines = _log_lines(path)
    assert [(d["level"], d["name"], d["message"]) for d in lines] == [
        (3, "seabotd.control", "piston at 1200 ticks"),
        (4, "seabotd.safety", "leak: humidity 75 %"),
    ]
    assert lines[1]["file"] == __file__ and lines[1]["line"] == line_no
    assert rec.log_handler is not None
    assert rec.log_handler not in logging.getLogger("seabotd").handlers  # removed at the end


def _this_line() -> int:
    import inspect

    frame = inspect.currentframe()
    assert frame is not None and frame.f_back is not None
    return frame.f_back.f_lineno


async def test_a_log_line_of_the_recorder_while_it_writes_does_not_feed_itself(
    tmp_path: Path,
) -> None:
    """Whatever the recorder logs while writing is not recorded: were it, each write of
    a log line would log another, forever."""
    loop = asyncio.get_running_loop()
    talkative = logging.getLogger("seabotd.recorder.test")

    def chatty_utc_ns(t: float) -> int:
        talkative.warning("mapping %s", t)  # logged from inside write_many
        return utc_ns(t)

    path = tmp_path / "loop.mcap"
    cfg = RecorderConfig(flush_period_s=0.05, queue_size=100)
    rec = open_recorder(
        path, FLOAT_ID, cfg, chatty_utc_ns, durable=False, clock=loop.time, backend="python"
    )
    bus = Bus()
    task = asyncio.create_task(run_recorder(bus, rec, cfg))
    await asyncio.sleep(0)
    bus.publish(PressureSample(1.0, 1e5, 15.0))
    logging.getLogger("seabotd.mission").warning("one line from outside")
    await asyncio.sleep(0.5)  # ten wake-ups
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert [d["message"] for d in _log_lines(path)] == ["one line from outside"]


def test_the_log_handler_never_blocks_and_drops_the_oldest() -> None:
    clock = iter(range(10_000))
    handler = RecorderLogHandler(lambda: float(next(clock)), maxlen=10)
    log = logging.getLogger("seabotd.test.flood")
    log.addHandler(handler)
    log.propagate = False
    try:
        threads = [
            threading.Thread(target=lambda k=k: [log.error("%d-%d", k, i) for i in range(50)])
            for k in range(4)
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        log.removeHandler(handler)
        log.propagate = True
    lines = handler.drain()
    assert len(lines) == 11  # the newest 10, and one that says how many were dropped
    assert "190 log lines not recorded" in lines[-1].message
    assert handler.drain() == []


def test_a_log_line_with_a_traceback_keeps_it(tmp_path: Path) -> None:
    handler = RecorderLogHandler(lambda: 1.0)
    log = logging.getLogger("seabotd.test.exc")
    log.addHandler(handler)
    try:
        try:
            raise OSError(errno.EIO, "bus error")
        except OSError:
            log.exception("piston read failed")
    finally:
        log.removeHandler(handler)
    (line,) = handler.drain()
    assert line.message.startswith("piston read failed\nTraceback")
    assert "bus error" in line.message and line.level == 4


# -- names -----------------------------------------------------------------------------


def test_run_names_sort_in_order_and_never_collide(tmp_path: Path) -> None:
    t = datetime(2019, 10, 10, 15, 6, tzinfo=UTC)
    first = new_run_path(tmp_path, "seabot-7", t)
    assert first.name == "seabot-7-20191010T150600Z-0001.mcap"
    first.write_bytes(b"")
    again = new_run_path(tmp_path, "seabot-7", t)
    assert again.name == "seabot-7-20191010T150600Z_1-0001.mcap"
    again.write_bytes(b"")
    later = new_run_path(tmp_path, "seabot-7", t.replace(second=1))
    parts = [part_path(first, n) for n in (1, 2, 10)]
    assert [p.name for p in parts] == [
        "seabot-7-20191010T150600Z-0001.mcap",
        "seabot-7-20191010T150600Z-0002.mcap",
        "seabot-7-20191010T150600Z-0010.mcap",
    ]
    for p in parts:
        p.write_bytes(b"")
    names = [p.name for p in sorted([later, again, *parts[::-1]])]
    assert names == [p.name for p in [*parts, again, later]]  # by name = by start
    assert run_files(parts[1]) == parts
    assert run_files(again) == [again]
    # Its torn tail kept aside still reserves the name of a run.
    (tmp_path / "seabot-7-20191010T150602Z-0001.mcap.torn").write_bytes(b"x")
    taken = new_run_path(tmp_path, "seabot-7", t.replace(second=2))
    assert taken.name == "seabot-7-20191010T150602Z_1-0001.mcap"


def test_a_first_file_with_another_name_is_followed_by_numbered_parts(tmp_path: Path) -> None:
    first = tmp_path / "short.mcap"
    assert part_path(first, 2) == tmp_path / "short-0002.mcap"
    first.write_bytes(b"")
    part_path(first, 2).write_bytes(b"")
    assert run_files(first) == [first, tmp_path / "short-0002.mcap"]


# -- rotation --------------------------------------------------------------------------


def test_rotate_finishes_the_file_and_goes_on_in_the_next(
    tmp_path: Path, backend: BackendName
) -> None:
    first = tmp_path / "seabot-7-20191010T150600Z-0001.mcap"
    rec = McapRecorder(first, FLOAT_ID, utc_ns, backend=backend)
    rec.write_many(pressures(0.0, 10))
    second = rec.rotate()
    assert second == tmp_path / "seabot-7-20191010T150600Z-0002.mcap" == rec.path
    assert finished(first)
    rec.write_many(pressures(2.0, 5))
    rec.write(samples(3.0)[7])  # a GNSS fix: its channels registered again in this file
    rec.close()
    assert finished(second)
    assert times(first) == [p.time_s for p in pressures(0.0, 10)]
    assert times(second) == [p.time_s for p in pressures(2.0, 5)] + [3.0]
    stats = rec.statistics()
    assert stats.files == (first, second)
    assert stats.per_topic[f"seabot/{FLOAT_ID}/pressure_sample"] == 15
    assert stats.per_topic[f"seabot/{FLOAT_ID}/gnss/location"] == 1
    with open(second, "rb") as f:
        meta = next(make_reader(f).iter_metadata()).metadata
    assert meta["part"] == "2" and meta["first_file"] == first.name


def test_rotation_never_overwrites_a_file(tmp_path: Path) -> None:
    first = tmp_path / "x.mcap"
    other = tmp_path / "x-0002.mcap"
    other.write_bytes(b"another run's file")
    rec = McapRecorder(first, FLOAT_ID, utc_ns, backend="python")
    assert rec.rotate() == tmp_path / "x-0003.mcap"
    rec.close()
    assert other.read_bytes() == b"another run's file"


def _run_task(
    path: Path, cfg: RecorderConfig, n: int, wall_step: float, backend: BackendName
) -> McapRecorder:
    """run_recorder on virtual time over `n` pressure samples at 5 Hz, the wall clock
    advancing `wall_step` per reading; returns the closed recorder."""
    from seabotd.clock import VirtualTimeLoop

    loop = VirtualTimeLoop()
    clock = SimulatedUtcClock(loop.time, EPOCH)
    rec = McapRecorder(path, FLOAT_ID, clock.utc_ns, durable=False, backend=backend)
    wall = iter(i * wall_step for i in range(10**7))

    async def main() -> None:
        bus = Bus()
        task = asyncio.create_task(run_recorder(bus, rec, cfg, wall_clock=lambda: next(wall)))
        for _ in range(n):
            await asyncio.sleep(0.2)
            bus.publish(PressureSample(loop.time(), 2e5, 15.0))
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    return rec


def test_run_recorder_rotates_by_size(tmp_path: Path, backend: BackendName) -> None:
    cfg = RecorderConfig(flush_period_s=1.0, queue_size=1000, rotate_bytes=65_536, rotate_s=0)
    rec = _run_task(tmp_path / "size-0001.mcap", cfg, 5000, 1.0, backend)  # 1000 s at 5 Hz
    files = rec.statistics().files
    assert len(files) >= 3
    assert all(finished(f) for f in files)
    assert run_files(files[0]) == list(files)
    got = [t for f in files for t in times(f)]
    assert got == pytest.approx([0.2 * (i + 1) for i in range(5000)])  # none lost, none twice
    for f in files[:-1]:  # rotated at the first flush past the size
        assert 65_536 <= f.stat().st_size < 65_536 + 20_000


def test_the_room_made_at_a_rotation_never_takes_a_part_of_the_run(
    tmp_path: Path, backend: BackendName
) -> None:
    """A directory over `max_dir_bytes` makes room from older runs only: the earlier
    parts of the run being written were removed once (attack report), and the parts
    left had no set points for `log summary`."""
    older = tmp_path / "older-0001.mcap"
    older.write_bytes(b"x" * 200_000)
    os.utime(older, ns=(0, 0))
    cfg = RecorderConfig(
        flush_period_s=1.0, queue_size=1000, rotate_bytes=65_536, rotate_s=0, max_dir_bytes=2**20
    )
    rec = _run_task(tmp_path / "run-0001.mcap", cfg, 15_000, 1.0, backend)  # 3000 s at 5 Hz
    files = rec.statistics().files
    assert sum(f.stat().st_size for f in files) > 2**20  # this run alone is over the limit
    assert all(f.exists() for f in files)
    assert not older.exists()  # the older run made room
    got = [t for f in files for t in times(f)]
    assert got == pytest.approx([0.2 * (i + 1) for i in range(15_000)])


def test_run_recorder_rotates_by_wall_clock_time(tmp_path: Path, backend: BackendName) -> None:
    # 0.5 s of wall time per wake-up (1 s of loop time): a new file every 10 s of wall time.
    cfg = RecorderConfig(flush_period_s=1.0, queue_size=1000, rotate_s=10.0)
    rec = _run_task(tmp_path / "time-0001.mcap", cfg, 500, 0.5, backend)  # 100 s simulated
    files = rec.statistics().files
    assert len(files) == pytest.approx(5, abs=1)  # 50 s of wall time
    assert all(finished(f) for f in files)
    got = [t for f in files for t in times(f)]
    assert got == pytest.approx([0.2 * (i + 1) for i in range(500)])


async def test_a_disk_full_at_rotation_stops_the_recorder_not_the_float(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, backend: BackendName
) -> None:
    import seabotd.recorder as recorder_module

    def full_for_new_files(file: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        if mode == "xb" and str(file).endswith("-0002.mcap"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(file))
        return open(file, mode, *args, **kwargs)

    monkeypatch.setattr(recorder_module, "open", full_for_new_files, raising=False)
    path = tmp_path / "full-0001.mcap"
    bus = Bus()
    health = bus.subscribe(DeviceHealth, maxsize=100)
    rec = McapRecorder(path, FLOAT_ID, utc_ns, durable=False, backend=backend)
    cfg = RecorderConfig(flush_period_s=0.05, queue_size=1000, rotate_s=1.0)
    wall = [0.0]
    task = asyncio.create_task(run_recorder(bus, rec, cfg, wall_clock=lambda: wall[0]))
    await asyncio.sleep(0)
    before = pressures(0.0, 20)
    for msg in before:
        bus.publish(msg)
    await asyncio.sleep(0.12)
    wall[0] = 1.5  # the rotation is due, and the new file cannot be created
    await asyncio.sleep(0.1)
    for msg in pressures(10.0, 20):
        bus.publish(msg)
    await asyncio.sleep(0.15)
    assert not task.done()  # the float's TaskGroup lives on
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    down = [h for h in health.drain() if h.device == "recorder"]
    assert len(down) == 1 and not down[0].healthy
    assert os.strerror(errno.ENOSPC) in down[0].reason
    assert rec.failure is not None and rec.closed
    assert finished(path)  # the first file was finished before the next one failed
    assert times(path) == [p.time_s for p in before]


def test_rotation_limits_are_validated() -> None:
    for bad in ({"rotate_bytes": 1000}, {"rotate_s": 0.5}, {"max_dir_bytes": 10}):
        with pytest.raises(ValueError, match="0 "):
            RecorderConfig(**bad)  # type: ignore[arg-type]
    cfg = RecorderConfig(rotate_bytes=0, rotate_s=0, max_dir_bytes=0)
    assert (cfg.rotate_bytes, cfg.rotate_s, cfg.max_dir_bytes) == (0, 0, 0)
    default = RecorderConfig()
    assert default.flush_period_s == 1.0
    assert (default.rotate_bytes, default.rotate_s) == (64 * 2**20, 3600.0)
    assert default.max_dir_bytes == 2 * 2**30


def test_a_config_file_refuses_a_tiny_rotation(tmp_path: Path) -> None:
    from seabotd.config import load_config

    path = tmp_path / "c.toml"
    path.write_text("[recorder]\nrotate_bytes = 100\n")
    with pytest.raises(ConfigError, match=r"recorder\.rotate_bytes"):
        load_config(path)


# -- recovery --------------------------------------------------------------------------


def crashed(path: Path, backend: BackendName, batches: int = 3, size: int = 50) -> list[float]:
    """Write a file as a crash leaves it: `batches` flushed, one more in the chunk in
    progress, never finished. Returns the times that were flushed."""
    rec = McapRecorder(path, FLOAT_ID, utc_ns, backend=backend)
    flushed = []
    for b in range(batches):
        batch = pressures(b * 10.0, size)
        rec.write_many(batch)
        rec.write(samples(b * 10.0 + 5.0)[7])  # a GNSS fix: two channels
        rec.flush()
        flushed += [m.time_s for m in batch] + [b * 10.0 + 5.0]
    rec.write_many(pressures(99.0, 10))
    copy = path.with_name("copy.tmp")
    shutil.copy(path, copy)
    rec.close()
    os.replace(copy, path)  # the file as it was on the disk when the process died
    return sorted(flushed)


def test_recovery_makes_a_finished_file_of_every_flushed_message(
    tmp_path: Path, backend: BackendName, caplog: Any
) -> None:
    path = tmp_path / "crash.mcap"
    flushed = crashed(path, backend)
    os.utime(path, ns=(1_000_000_000, 1_000_000_000))
    assert not finished(path)
    before = list(read_messages(path))
    with caplog.at_level(logging.WARNING):
        (done,) = recover_directory(tmp_path)
    assert finished(path)
    assert list(read_messages(path)) == before  # every message, the same times and fields
    assert times(path) == flushed
    assert done.messages == len(before) and done.torn_bytes == 0 and done.torn_path is None
    assert path.stat().st_mtime_ns == 1_000_000_000  # keeps its place among the old runs
    assert "recovered crash.mcap" in caplog.text
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert "recovered" in reader.get_header().library
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        summary = reader.get_summary()
        assert summary is not None
        names = {s.name for s in summary.schemas.values()}
    assert meta["seabotd"]["float_id"] == FLOAT_ID  # the original metadata, kept
    assert meta[RECOVERED_METADATA]["messages"] == str(len(before))
    assert {"foxglove.LocationFix", "seabotd.messages.PressureSample"} <= names
    assert list(tmp_path.iterdir()) == [path]  # no temp file left
    assert recover_directory(tmp_path) == []  # finished now: nothing more to do


@pytest.mark.parametrize("tail", ["torn", "zeros"])
def test_recovery_keeps_the_unreadable_bytes_aside(
    tmp_path: Path, backend: BackendName, tail: str
) -> None:
    path = tmp_path / "torn.mcap"
    flushed = crashed(path, backend)
    good = path.stat().st_size
    rec = McapRecorder(tmp_path / "other.mcap", FLOAT_ID, utc_ns, backend=backend)
    rec.write_many(pressures(50.0, 200))
    rec.flush()
    with open(tmp_path / "other.mcap", "rb") as f:  # a chunk, cut short: a power cut
        f.seek(rec.statistics().file_bytes // 2)
        cut_chunk = f.read(300)
    rec.close()
    (tmp_path / "other.mcap").unlink()
    # A chunk's header, then less than it says; or zeros, as ext4 may leave after a crash.
    junk = b"\x06" + (10**6).to_bytes(8, "little") + cut_chunk if tail == "torn" else bytes(4096)
    with open(path, "ab") as f:
        f.write(junk)
    size = path.stat().st_size
    done = recover_file(path)
    assert done is not None
    assert times(path) == flushed
    assert done.torn_bytes == size - good
    torn = path.with_name("torn.mcap.torn")
    if tail == "torn":
        assert done.torn_path == torn
        assert torn.read_bytes() == junk  # byte for byte
    else:
        assert done.torn_path is None and not torn.exists()  # zeros are no data


def test_recovery_reads_past_a_damaged_chunk_and_keeps_its_bytes(
    tmp_path: Path, backend: BackendName
) -> None:
    """A bit flipped in the second of three flushed chunks of a crashed run: recovery
    stopped there and put the rest, which the log tools read, in a `.torn` file no tool
    reads (2380 of 7138 messages kept in the hostile round's run). It reads past it now,
    and keeps the damaged chunk's bytes aside."""
    from tests.mcap_records import nth_chunk

    path = tmp_path / "flip.mcap"
    flushed = crashed(path, backend)
    data = bytearray(path.read_bytes())
    pos, length = nth_chunk(data, 2)
    chunk = bytes(data[pos : pos + 9 + length])
    data[pos + 9 + length - 7] ^= 0x10
    path.write_bytes(bytes(data))
    done = recover_file(path)
    assert done is not None and finished(path)
    lost = [t for t in flushed if 10.0 <= t < 20.0]  # the second batch
    assert times(path) == [t for t in flushed if t not in lost]
    assert done.damaged_records == 1
    damaged = path.with_name("flip.mcap.damaged")
    assert done.damaged_path == damaged
    kept = damaged.read_bytes()
    assert len(kept) == len(chunk) and kept != chunk  # byte for byte, the flip with it


def test_recovery_stops_when_the_daemon_stops(tmp_path: Path, backend: BackendName) -> None:
    """A SIGTERM during start-up recovery of eight big logs waited for all eight (22 s;
    systemd's TimeoutStopSec is 30), then made an empty log. A stop now ends it at the
    next record, the files left as they were, and no new log is made."""
    import threading

    from seabotd.recorder import open_recorder

    first, second = tmp_path / "a-0001.mcap", tmp_path / "b-0001.mcap"
    crashed(first, backend)
    crashed(second, backend)
    before = {p: p.read_bytes() for p in (first, second)}
    stop = threading.Event()
    stop.set()
    assert recover_directory(tmp_path, 30.0, stop=stop) == []
    assert {p: p.read_bytes() for p in (first, second)} == before
    new = tmp_path / "c-0001.mcap"
    with pytest.raises(InterruptedError):
        open_recorder(new, FLOAT_ID, RecorderConfig(), utc_ns, stop=stop)
    assert not new.exists()


def test_recovery_leaves_alone_what_it_must_not_touch(
    tmp_path: Path, backend: BackendName, caplog: Any
) -> None:
    (tmp_path / "notes.mcap").write_bytes(b"not an mcap file at all")
    (tmp_path / "empty.mcap").write_bytes(b"")  # created, then the process died
    (tmp_path / "half.mcap.recovering").write_bytes(b"\x89MCAP")  # a recovery cut short
    live = McapRecorder(tmp_path / "live.mcap", FLOAT_ID, utc_ns, backend=backend)
    live.write_many(pressures(0.0, 10))
    live.flush()
    assert in_use(tmp_path / "live.mcap")
    with caplog.at_level(logging.WARNING):
        assert recover_directory(tmp_path) == []
    assert (tmp_path / "notes.mcap").read_bytes() == b"not an mcap file at all"
    assert "not an MCAP file" in caplog.text
    assert not (tmp_path / "empty.mcap").exists()
    assert not (tmp_path / "half.mcap.recovering").exists()
    assert not finished(tmp_path / "live.mcap")  # still being written: untouched
    live.close()
    assert not in_use(tmp_path / "live.mcap")


def test_recovery_is_bounded_in_time(tmp_path: Path, backend: BackendName, caplog: Any) -> None:
    path = tmp_path / "big.mcap"
    crashed(path, backend, batches=20, size=200)
    original = path.read_bytes()
    ticks = iter(range(10**6))  # each look at the clock: one second later
    with caplog.at_level(logging.WARNING):
        assert recover_directory(tmp_path, budget_s=10.0, clock=lambda: float(next(ticks))) == []
    assert path.read_bytes() == original  # left exactly as it was, for the next start
    assert "left as it is" in caplog.text
    assert list(tmp_path.iterdir()) == [path]
    # Not tried again in this process (each try would block every run for the whole
    # budget, the idle periods of --serve too): the next start tries it.
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        assert recover_directory(tmp_path, budget_s=10.0, clock=lambda: float(next(ticks))) == []
    assert caplog.text == "" and path.read_bytes() == original


def test_recovery_on_a_full_disk_leaves_the_file_as_it_was(
    tmp_path: Path, backend: BackendName, monkeypatch: pytest.MonkeyPatch, caplog: Any
) -> None:
    path = tmp_path / "crash.mcap"
    crashed(path, backend)
    original = path.read_bytes()
    real_fsync = os.fsync

    def no_room(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", no_room)
    with caplog.at_level(logging.ERROR):
        assert recover_directory(tmp_path) == []
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert path.read_bytes() == original
    assert "cannot recover" in caplog.text
    assert list(tmp_path.iterdir()) == [path]


# -- the log directory's size ---------------------------------------------------------


def test_the_oldest_logs_go_first_never_the_current_one(tmp_path: Path, caplog: Any) -> None:
    files = []
    for i in range(5):
        p = tmp_path / f"run{i}-0001.mcap"
        p.write_bytes(b"x" * 400_000)
        os.utime(p, ns=(i * 10**9, (10 - i) * 10**9))  # run4 is the oldest
        files.append(p)
    (tmp_path / "run3-0001.mcap.torn").write_bytes(b"t" * 100)
    os.utime(tmp_path / "run3-0001.mcap.torn", ns=(0, 10**6))
    (tmp_path / "mission.toml").write_bytes(b"m" * 900_000)  # not a log: not counted
    current = files[4]
    with caplog.at_level(logging.WARNING):
        removed = enforce_dir_limit(tmp_path, 1_100_000, keep=[current])
    # 2 000 100 bytes of logs: the oldest go first (the torn tail, then run3...), but
    # not run4, the current one, although it is older still.
    assert removed == [tmp_path / "run3-0001.mcap.torn", files[3], files[2], files[1]]
    assert current.exists() and files[0].exists()
    assert "max_dir_bytes" in caplog.text
    assert enforce_dir_limit(tmp_path, 0) == []  # 0: no limit


def test_a_file_in_use_is_never_removed(tmp_path: Path) -> None:
    live = McapRecorder(tmp_path / "live.mcap", FLOAT_ID, utc_ns, backend="python")
    live.write_many(pressures(0.0, 1000))
    live.flush()
    os.utime(tmp_path / "live.mcap", ns=(0, 0))  # the oldest
    (tmp_path / "old.mcap").write_bytes(b"x" * 2_000_000)
    removed = enforce_dir_limit(tmp_path, 2**20)
    assert removed == [tmp_path / "old.mcap"]
    live.close()


# -- the daemon's next start ----------------------------------------------------------

TINY = parse_mission(
    {"version": 1, "start": "now", "waypoint": [{"depth_m": 1.0, "duration_s": 120}]}
)


def test_the_next_start_recovers_the_crashed_run_and_says_so(
    tmp_path: Path, run_virtual: RunVirtual
) -> None:
    old = tmp_path / "seabot1-20191010T150000Z-0001.mcap"
    flushed = crashed(old, "python")
    big = tmp_path / "seabot1-20191009T000000Z-0001.mcap"  # an old run, finished
    with McapRecorder(big, "seabot1", utc_ns, backend="python") as rec:
        rec.write_many(pressures(0.0, 100))
    big.write_bytes(big.read_bytes() + b"\0" * 3_000_000)  # padded: 3 MiB
    os.utime(big, ns=(0, 0))
    cfg = Config()
    cfg = cfg.model_copy(
        update={"recorder": cfg.recorder.model_copy(update={"max_dir_bytes": 2**21})}
    )
    new = tmp_path / "seabot1-20191010T160000Z-0001.mcap"
    result = run_virtual(run_daemon(cfg, TINY, log_path=new))
    assert result.mcap_path == new
    assert finished(old) and times(old) == flushed
    assert finished(new)
    assert not big.exists()  # 2 MiB at most: the oldest run went
    messages = [d["message"] for d in _log_lines(new)]
    assert any("recovered seabot1-20191010T150000Z-0001.mcap" in m for m in messages), messages
    assert any("removed the old log seabot1-20191009T000000Z-0001.mcap" in m for m in messages)


def test_an_mcap_that_is_garbage_past_its_magic_keeps_every_byte(tmp_path: Path) -> None:
    junk = tmp_path / "seabot1-20191010T150000Z-0001.mcap"
    garbage = bytes([0x42]) + os.urandom(4999)  # opcode 0x42: no record MCAP knows
    junk.write_bytes(b"\x89MCAP0\r\n" + garbage)
    (done,) = recover_directory(tmp_path)
    assert done.messages == 0
    assert finished(junk)  # a valid, empty file now
    assert (tmp_path / (junk.name + ".torn")).read_bytes() == garbage  # every byte kept


def test_a_new_file_holds_its_header_before_any_flush(tmp_path: Path, backend: BackendName) -> None:
    """A kill -9 just after a rotation left a 0-byte part, and the log tools refused the
    whole run ("empty"): the header is written out as the file is started."""
    from seabotd.logread import load

    rec = McapRecorder(tmp_path / "run-0001.mcap", FLOAT_ID, utc_ns, backend=backend)
    copy = tmp_path / "killed-0001.mcap"
    shutil.copy(rec.path, copy)  # what a kill -9 leaves now
    rec.close()
    assert copy.stat().st_size > 8
    assert load(copy, report=lambda _: None).messages == []


def test_a_log_removed_while_written_goes_on_in_a_new_part_and_says_so(
    tmp_path: Path, backend: BackendName
) -> None:
    """`rm -rf` of the log directory mid-run lost the whole log silently (exit 0, no
    file, the recorder never reported): the recorder notices at its next flush, makes
    the directory again, goes on in the next part and reports itself down."""
    from seabotd.clock import VirtualTimeLoop

    log_dir = tmp_path / "logs"
    loop = VirtualTimeLoop()
    clock = SimulatedUtcClock(loop.time, EPOCH)
    rec = McapRecorder(
        log_dir / "run-0001.mcap", FLOAT_ID, clock.utc_ns, durable=False, backend=backend
    )
    cfg = RecorderConfig(flush_period_s=1.0, queue_size=1000, rotate_bytes=0, rotate_s=0)
    health: list[DeviceHealth] = []

    async def main() -> None:
        bus = Bus()
        sub = bus.subscribe(DeviceHealth)
        task = asyncio.create_task(run_recorder(bus, rec, cfg, wall_clock=loop.time))
        for i in range(500):
            await asyncio.sleep(0.2)
            bus.publish(PressureSample(loop.time(), 2e5, 15.0))
            if i == 250:
                shutil.rmtree(log_dir)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        health.extend(sub.drain())

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    assert [p.name for p in rec.paths] == ["run-0001.mcap", "run-0002.mcap"]
    assert not rec.paths[0].exists() and finished(rec.paths[1])
    got = times(rec.paths[1])
    assert got and got[-1] == pytest.approx(100.0) and got[0] <= 52.0  # at most a second lost more
    assert [(h.device, h.healthy) for h in health] == [("recorder", False)]
    assert health[0].reason == "run-0001.mcap removed while written; going on in run-0002.mcap"


def test_a_recorder_never_writes_over_a_file_that_exists(tmp_path: Path) -> None:
    """Two daemons that picked one name (the same second, one log directory) wrote one
    file of both: the second one is refused (and its run goes on unrecorded)."""
    first = McapRecorder(tmp_path / "run-0001.mcap", FLOAT_ID, utc_ns, backend="python")
    with pytest.raises(FileExistsError, match="another seabotd on this log directory"):
        McapRecorder(tmp_path / "run-0001.mcap", FLOAT_ID, utc_ns, backend="python")
    (tmp_path / "run-0002.mcap").write_bytes(b"someone else's")
    assert first.rotate() == tmp_path / "run-0003.mcap"
    first.close()
    assert (tmp_path / "run-0002.mcap").read_bytes() == b"someone else's"
