"""MCAP recorder: schemas, encoding, round trip, crash recovery, the recording task.

Every test that writes a file runs once per MCAP writer (`backend`): foxglove-sdk's and
the pure-Python mcap writer. More on the writers in test_recorder_backends.py.
"""

from __future__ import annotations

import asyncio
import dataclasses
import errno
import io
import itertools
import json
import logging
import math
import os
import shutil
import typing
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader

from seabotd.bus import Bus
from seabotd.clock import SimulatedUtcClock, VirtualTimeLoop
from seabotd.config import RecorderConfig
from seabotd.messages import (
    ALL_MESSAGES,
    BatteryState,
    DepthEstimate,
    DepthSetpoint,
    DeviceHealth,
    GnssFix,
    InternalSample,
    PistonCommand,
    PistonState,
    PressureSample,
    SafetyStatus,
    SimTruth,
    ThrusterCommand,
    WaterTemperature,
)
from seabotd.recorder import (
    BackendName,
    McapRecorder,
    available_backends,
    encode,
    json_schema,
    read_messages,
    run_recorder,
    topic_name,
)
from seabotd.topics import encode_location_fix

EPOCH = datetime(2019, 10, 10, 15, 6, tzinfo=UTC)
EPOCH_NS = 1570719960 * 1_000_000_000
FLOAT_ID = "seabot-7"

BACKENDS = [
    pytest.param(
        "foxglove",
        marks=pytest.mark.skipif(
            "foxglove" not in available_backends(), reason="foxglove-sdk is not installed"
        ),
    ),
    "python",
]
FIRST_SEQUENCE = {"foxglove": 1, "python": 1}  # foxglove-sdk numbers from 1: both do


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> BackendName:
    """The MCAP writer under test."""
    name: BackendName = request.param
    return name


def utc_ns(time_s: float) -> int:
    return SimulatedUtcClock(lambda: 0.0, EPOCH).utc_ns(time_s)


def samples(t: float = 12.4) -> list[Any]:
    """One plausible instance of every message type, at loop time t."""
    return [
        PressureSample(t, 151_325.5, 14.8),
        PistonState(t, 1200, 6.3e-5, 1210, False, False, "regulation", True),
        PistonCommand(t, 1210, 6.2e-5, 1.0e-7, "regulation"),
        DepthEstimate(
            t,
            5.02,
            0.039,
            1.5e-4,
            2.1e-6,
            True,
            1e-4,
            1e-6,
            1e-12,
            1e-14,
            0.003,
            0,
            contradicted_m=0.0,  # (finite: a NaN is null in JSON, its schema a number)
        ),
        DepthSetpoint(t, 5.0, 0.04, 1, "dive"),
        SafetyStatus(t, False, ""),
        DeviceHealth(t, "pressure", True, "back"),
        GnssFix(t, "2019-10-10T15:06:12Z", 48.1983, -3.0168, 1, 9, 0.9, 0.1, 270.0),
        InternalSample(t, 70_000.0, 21.5, 35.0),
        WaterTemperature(t, 13.2),
        BatteryState(t, 12.4, 12.3, 12.5, 12.4, 12.3, 180.0),
        ThrusterCommand(t, 0.5, -0.25),
        SimTruth(t, 5.0, 0.04, 7.9e-5, 12.5),
    ]


DERIVED_TOPICS = ("/gnss/location", "/log")
"""The Foxglove channels: GNSS fixes as foxglove.LocationFix, log lines as foxglove.Log."""


def own_topics(topic: str) -> bool:
    """The bus messages' own channels, not the Foxglove channels derived from them."""
    return not topic.endswith(DERIVED_TOPICS)


def as_dict(msg: Any) -> dict[str, Any]:
    return {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}


def test_samples_cover_every_message_type() -> None:
    assert {type(m) for m in samples()} == set(ALL_MESSAGES)


@pytest.mark.parametrize("kind", ALL_MESSAGES, ids=lambda k: k.__name__)
def test_schema_lists_every_field_with_its_json_type(kind: type) -> None:
    schema = json_schema(kind)
    names = [f.name for f in dataclasses.fields(kind)]
    assert schema["type"] == "object"
    assert schema["title"] == kind.__name__
    assert schema["required"] == names
    assert list(schema["properties"]) == names
    assert "TOPIC" not in schema["properties"]
    expected = {float: "number", int: "integer", bool: "boolean", str: "string"}
    hints = typing.get_type_hints(kind)
    for name in names:
        assert schema["properties"][name]["type"] == expected[hints[name]]


@pytest.mark.parametrize("msg", samples(), ids=lambda m: type(m).__name__)
def test_schema_is_valid_and_accepts_the_encoded_message(msg: Any) -> None:
    schema = json_schema(type(msg))
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(json.loads(encode(msg)), schema, cls=jsonschema.Draft202012Validator)
    wrong = dict(as_dict(msg), time_s="late")
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(wrong, schema, cls=jsonschema.Draft202012Validator)


def test_schema_records_defaults_and_is_a_copy() -> None:
    schema = json_schema(PressureSample)
    assert schema["properties"]["valid"]["default"] is True
    assert schema["properties"]["over_range"]["default"] is False
    schema["required"].clear()
    assert json_schema(PressureSample)["required"]


def test_schema_refuses_a_type_json_cannot_express() -> None:
    @dataclasses.dataclass(frozen=True, slots=True)
    class Odd:
        time_s: float
        values: tuple[float, ...]

    with pytest.raises(TypeError, match=r"Odd\.values"):
        json_schema(Odd)


def test_encode_is_compact_json_of_the_fields() -> None:
    msg = DepthSetpoint(1.5, 5.0, 0.04, -1, "surfacing")
    data = encode(msg)
    assert data == (
        b'{"time_s":1.5,"depth_m":5.0,"limit_velocity_m_s":0.04,"waypoint":-1,"phase":"surfacing"}'
    )


def test_non_finite_floats_become_null() -> None:
    msg = DepthEstimate(1.0, math.nan, math.inf, -math.inf, 2e-6, False, 1, 1, 1, 1, 0.0, 3)
    data = encode(msg)
    decoded = json.loads(data)  # strict JSON: no NaN/Infinity tokens
    assert b"NaN" not in data and b"Infinity" not in data
    assert decoded["depth_m"] is None
    assert decoded["velocity_m_s"] is None
    assert decoded["v0_m3"] is None
    assert decoded["chi_m2"] == 2e-6
    assert decoded["rejected"] == 3


def test_topics_are_namespaced_by_float_id() -> None:
    assert topic_name(FLOAT_ID, DepthEstimate) == "seabot/seabot-7/depth_estimate"
    assert topic_name(FLOAT_ID, SimTruth) == "seabot/seabot-7/sim/truth"


def test_round_trip_of_every_message_type(tmp_path: Path, backend: BackendName) -> None:
    path = tmp_path / "log.mcap"
    written = samples(10.0) + samples(10.2) + samples(10.4)
    with McapRecorder(path, FLOAT_ID, utc_ns, profile="seabot", backend=backend) as rec:
        for msg in written:
            rec.write(msg)
        stats = rec.statistics()
    assert stats.messages == len(written)
    fixes = [m for m in written if isinstance(m, GnssFix)]
    location = [encode_location_fix(m, utc_ns(m.time_s)) for m in fixes]
    assert stats.bytes == sum(len(encode(m)) for m in written) + sum(
        len(b or b"") for b in location
    )
    assert stats.per_topic == {
        **{topic_name(FLOAT_ID, type(m)): 3 for m in samples()},
        f"seabot/{FLOAT_ID}/gnss/location": 3,
    }

    got = list(read_messages(path, own_topics))
    assert [(t, ns) for t, ns, _ in got] == [
        (topic_name(FLOAT_ID, type(m)), utc_ns(m.time_s)) for m in written
    ]
    assert [d for _, _, d in got] == [as_dict(m) for m in written]
    assert got[0][1] == EPOCH_NS + 10_000_000_000


def test_file_is_a_complete_mcap(tmp_path: Path, backend: BackendName) -> None:
    path = tmp_path / "log.mcap"
    with McapRecorder(path, FLOAT_ID, utc_ns, profile="seabot", backend=backend) as rec:
        for msg in samples(3.0) + samples(3.2):
            rec.write(msg)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "seabot"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        # Every type's channel, and the GNSS fixes' foxglove.LocationFix one.
        assert summary.statistics.message_count == 2 * (len(ALL_MESSAGES) + 1)
        assert len(summary.channels) == len(ALL_MESSAGES) + 1
        for schema in summary.schemas.values():
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["required"]
        for channel in summary.channels.values():
            assert channel.message_encoding == "json"
            assert channel.topic.startswith(f"seabot/{FLOAT_ID}/")
        sequences: dict[int, list[int]] = {}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            assert message.publish_time == message.log_time
            sequences.setdefault(channel.id, []).append(message.sequence)
        first = FIRST_SEQUENCE[backend]
        assert all(s == [first, first + 1] for s in sequences.values())
        assert next(iter(reader.iter_metadata())).metadata["float_id"] == FLOAT_ID


def test_the_file_is_written_by_the_backend_asked_for(tmp_path: Path, backend: BackendName) -> None:
    path = tmp_path / "log.mcap"
    with McapRecorder(path, FLOAT_ID, utc_ns, backend=backend) as rec:
        assert rec.backend == backend
        rec.write_many(samples())
    with open(path, "rb") as f:
        library = make_reader(f).get_header().library
    if backend == "python":
        assert library.startswith("seabotd/") and " mcap-python/" in library
    else:  # the Rust writer names itself, nothing else
        assert library.startswith("foxglove-sdk-python/")


def test_auto_prefers_foxglove_and_falls_back_on_the_python_writer(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import seabotd.recorder as recorder_module

    with McapRecorder(tmp_path / "auto.mcap", FLOAT_ID, utc_ns) as rec:
        assert rec.backend == available_backends()[0]
    monkeypatch.setattr(recorder_module, "_HAVE_FOXGLOVE", False)  # a 32-bit Pi: no wheel
    assert available_backends() == ("python",)
    with McapRecorder(tmp_path / "pi.mcap", FLOAT_ID, utc_ns) as rec:
        assert rec.backend == "python"
    with pytest.raises(RuntimeError, match="foxglove-sdk"):
        McapRecorder(tmp_path / "no.mcap", FLOAT_ID, utc_ns, backend="foxglove")
    with pytest.raises(ValueError, match="unknown"):
        McapRecorder(tmp_path / "no.mcap", FLOAT_ID, utc_ns, backend="rust")  # type: ignore[arg-type]
    assert not (tmp_path / "no.mcap").exists()


@pytest.mark.skipif("foxglove" not in available_backends(), reason="foxglove-sdk not installed")
def test_auto_is_foxglove_where_it_is_installed(tmp_path: Path) -> None:
    assert available_backends() == ("foxglove", "python")
    with McapRecorder(tmp_path / "auto.mcap", FLOAT_ID, utc_ns) as rec:
        assert rec.backend == "foxglove"


def test_read_messages_is_in_log_time_order(tmp_path: Path, backend: BackendName) -> None:
    path = tmp_path / "log.mcap"
    with McapRecorder(path, FLOAT_ID, utc_ns, backend=backend) as rec:
        rec.write(PressureSample(5.0, 1e5, 15.0))
        rec.flush()  # second chunk holds an earlier message
        rec.write(PressureSample(4.0, 1e5, 15.0))
    times = [ns for _, ns, _ in read_messages(path, own_topics)]
    assert times == [utc_ns(4.0), utc_ns(5.0)]


def test_unfinished_file_yields_what_was_flushed(tmp_path: Path, backend: BackendName) -> None:
    path = tmp_path / "crash.mcap"
    rec = McapRecorder(path, FLOAT_ID, utc_ns, backend=backend)
    flushed = samples(1.0) + samples(1.2)
    for msg in flushed:
        rec.write(msg)
    rec.flush()
    for msg in samples(1.4):  # in the chunk in progress: lost in a crash
        rec.write(msg)
    # The writer is never finished: no summary, no footer, as after a crash.
    got = list(read_messages(path, own_topics))
    assert [d for _, _, d in got] == [as_dict(m) for m in flushed]
    rec.flush()
    assert len(list(read_messages(path, own_topics))) == 3 * len(ALL_MESSAGES)
    rec.close()


def test_torn_file_yields_the_complete_chunks(
    tmp_path: Path, backend: BackendName, caplog: Any
) -> None:
    path = tmp_path / "torn.mcap"
    rec = McapRecorder(path, FLOAT_ID, utc_ns, backend=backend)
    for i in range(3):
        for msg in samples(float(i)):
            rec.write(msg)
        rec.flush()
    size_two_chunks = rec.statistics().file_bytes
    for msg in samples(3.0):
        rec.write(msg)
    rec.flush()
    torn = tmp_path / "cut.mcap"
    shutil.copy(path, torn)
    rec.close()
    # Cut inside the last chunk: power lost while it was being written.
    with open(torn, "r+b") as f:
        f.truncate(size_two_chunks + 40)
    with caplog.at_level(logging.WARNING, logger="seabotd.recorder"):
        got = list(read_messages(torn, own_topics))
    assert len(got) == 3 * len(ALL_MESSAGES)
    assert max(ns for _, ns, _ in got) == utc_ns(2.0)
    assert "unfinished" in caplog.text


def test_write_after_close_is_refused(tmp_path: Path, backend: BackendName) -> None:
    rec = McapRecorder(tmp_path / "a.mcap", FLOAT_ID, utc_ns, backend=backend)
    rec.close()
    rec.close()
    with pytest.raises(ValueError, match="closed"):
        rec.write(SafetyStatus(0.0, False, ""))


def test_a_non_message_is_refused(tmp_path: Path, backend: BackendName) -> None:
    with (
        McapRecorder(tmp_path / "a.mcap", FLOAT_ID, utc_ns, backend=backend) as rec,
        pytest.raises(TypeError),
    ):
        rec.write(object())  # type: ignore[arg-type]


async def test_run_recorder_flushes_periodically_and_closes_on_cancel(
    tmp_path: Path, backend: BackendName
) -> None:
    path = tmp_path / "run.mcap"
    bus = Bus()
    rec = McapRecorder(path, FLOAT_ID, utc_ns, durable=False, backend=backend)
    cfg = RecorderConfig(flush_period_s=0.05, queue_size=100)
    task = asyncio.create_task(run_recorder(bus, rec, cfg))
    await asyncio.sleep(0)  # let it subscribe
    first = samples(1.0)
    for msg in first:
        bus.publish(msg)
    await asyncio.sleep(0.25)
    assert not rec.closed
    assert [d for _, _, d in read_messages(path, own_topics)] == [as_dict(m) for m in first]
    last = samples(2.0)
    for msg in last:
        bus.publish(msg)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert rec.closed
    assert bus.statistics().subscribers == 0
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 2 * (len(ALL_MESSAGES) + 1)
    assert [d for _, _, d in read_messages(path, own_topics)] == [as_dict(m) for m in first + last]


class CountingRecorder(McapRecorder):
    flush_count = 0

    def flush(self) -> None:
        self.flush_count += 1
        super().flush()


def _run_virtual(path: Path, wall_clock: Any, backend: BackendName) -> CountingRecorder:
    loop = VirtualTimeLoop()
    clock = SimulatedUtcClock(loop.time, EPOCH)
    rec = CountingRecorder(path, FLOAT_ID, clock.utc_ns, durable=False, backend=backend)
    cfg = RecorderConfig(flush_period_s=2.0, queue_size=1000)

    async def main() -> None:
        bus = Bus()
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(run_recorder(bus, rec, cfg, wall_clock=wall_clock or loop.time))
            for _ in range(500):  # 100 s at 5 Hz
                await asyncio.sleep(0.2)
                bus.publish(PressureSample(loop.time(), 2e5, 15.0))
            task.cancel()

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    return rec


def test_run_recorder_wakes_once_per_flush_period_on_virtual_time(
    tmp_path: Path, backend: BackendName
) -> None:
    path = tmp_path / "virtual.mcap"
    rec = _run_virtual(path, None, backend)  # wall clock = loop clock, as on the float
    assert 49 <= rec.flush_count <= 50
    got = list(read_messages(path, own_topics))
    assert len(got) == 500
    assert got[-1][1] == EPOCH_NS + 100_000_000_000
    assert all(b[1] - a[1] == 200_000_000 for a, b in itertools.pairwise(got))


def test_run_recorder_flushes_on_wall_clock_time_not_simulated_time(
    tmp_path: Path, backend: BackendName
) -> None:
    path = tmp_path / "fast.mcap"
    wall = iter(float(i) * 0.3 for i in range(10_000))  # 0.3 s of real time per wake-up
    rec = _run_virtual(path, lambda: next(wall), backend)
    # 50 wake-ups over 100 simulated seconds but only 15 s of wall time: 7 flushes.
    assert 6 <= rec.flush_count <= 8
    assert len(list(read_messages(path, own_topics))) == 500


def test_a_wake_up_a_hair_early_still_flushes(tmp_path: Path, backend: BackendName) -> None:
    """On the float a wake-up comes one period after the last in both clocks, give or
    take the timer's jitter: one that comes 1 ms early flushes all the same, not a whole
    period later (that would double what a crash loses)."""
    path = tmp_path / "jitter.mcap"
    wall = iter(float(i) * 1.999 for i in range(10_000))  # 2 s periods, each 1 ms short
    rec = _run_virtual(path, lambda: next(wall), backend)
    assert 49 <= rec.flush_count <= 50


async def test_run_recorder_warns_once_about_drops(
    tmp_path: Path, backend: BackendName, caplog: Any
) -> None:
    path = tmp_path / "drops.mcap"
    bus = Bus()
    rec = McapRecorder(path, FLOAT_ID, utc_ns, durable=False, backend=backend)
    cfg = RecorderConfig(flush_period_s=0.05, queue_size=100)
    task = asyncio.create_task(run_recorder(bus, rec, cfg))
    await asyncio.sleep(0)
    with caplog.at_level(logging.WARNING, logger="seabotd.recorder"):
        for burst in range(2):
            for i in range(150):
                bus.publish(PressureSample(burst * 100 + i * 0.1, 1e5, 15.0))
            await asyncio.sleep(0.2)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "dropped" in warnings[0].getMessage()
    got = [m for m in read_messages(path, own_topics) if m[0].endswith("/pressure_sample")]
    assert len(got) == 200  # the newest 100 of each burst
    assert got[0][2]["time_s"] == pytest.approx(5.0)


# -- a full disk -----------------------------------------------------------------------


def fill_disk_at(monkeypatch: pytest.MonkeyPatch, limit: list[int | None]) -> None:
    """The recorder's files sit on a disk that is full once they hold `limit[0]` bytes
    (None: not yet): a write beyond is cut short, then fails with ENOSPC."""
    import seabotd.recorder as recorder_module

    class FillingFile(io.FileIO):
        def write(self, data: Any) -> int:
            room = limit[0]
            if room is not None:
                free = room - self.tell()
                if free <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                data = bytes(data)[:free]
            return super().write(data)

    def fake_open(file: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        if mode == "xb":
            return io.BufferedWriter(FillingFile(file, "xb"))
        return open(file, mode, *args, **kwargs)

    monkeypatch.setattr(recorder_module, "open", fake_open, raising=False)


def test_a_full_disk_stops_the_recorder_and_keeps_the_file_readable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, backend: BackendName
) -> None:
    limit: list[int | None] = [None]
    fill_disk_at(monkeypatch, limit)
    path = tmp_path / "full.mcap"
    rec = McapRecorder(path, FLOAT_ID, utc_ns, backend=backend)
    before = samples(1.0) + samples(1.2)
    rec.write_many(before)
    rec.flush()
    limit[0] = rec.statistics().file_bytes + 50  # 50 bytes left on the disk
    rec.write_many(samples(1.4))
    with pytest.raises(OSError) as info:
        rec.flush()
    assert info.value.errno == errno.ENOSPC
    assert rec.failure is info.value
    rec.flush()  # stopped: nothing more is written, nothing raised
    with pytest.raises(ValueError, match="stopped writing"):
        rec.write(SafetyStatus(1.6, False, ""))
    rec.close()  # does not raise on the full disk either
    assert rec.closed
    assert [d for _, _, d in read_messages(path, own_topics)] == [as_dict(m) for m in before]


def test_closing_on_a_full_disk_does_not_raise(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, backend: BackendName, caplog: Any
) -> None:
    limit: list[int | None] = [None]
    fill_disk_at(monkeypatch, limit)
    path = tmp_path / "full.mcap"
    rec = McapRecorder(path, FLOAT_ID, utc_ns, backend=backend)
    before = samples(1.0)
    rec.write_many(before)
    rec.flush()
    limit[0] = rec.statistics().file_bytes  # the summary and footer do not fit
    rec.write_many(samples(1.2))
    with caplog.at_level(logging.WARNING, logger="seabotd.recorder"):
        rec.close()
    assert rec.closed
    assert rec.failure is not None and rec.failure.errno == errno.ENOSPC
    assert "cannot finish" in caplog.text
    assert [d for _, _, d in read_messages(path, own_topics)] == [as_dict(m) for m in before]


async def test_run_recorder_survives_a_full_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, backend: BackendName, caplog: Any
) -> None:
    limit: list[int | None] = [None]
    fill_disk_at(monkeypatch, limit)
    path = tmp_path / "full.mcap"
    bus = Bus()
    health = bus.subscribe(DeviceHealth, maxsize=100)
    rec = McapRecorder(path, FLOAT_ID, utc_ns, durable=False, backend=backend)
    cfg = RecorderConfig(flush_period_s=0.05, queue_size=100)
    with caplog.at_level(logging.WARNING, logger="seabotd.recorder"):
        task = asyncio.create_task(run_recorder(bus, rec, cfg))
        await asyncio.sleep(0)  # let it subscribe
        before = samples(1.0)
        for msg in before:
            bus.publish(msg)
        await asyncio.sleep(0.25)  # written and flushed
        assert [d for _, _, d in read_messages(path, own_topics)] == [as_dict(m) for m in before]
        limit[0] = path.stat().st_size + 100  # the disk fills up
        for burst in range(6):
            for i in range(60):  # more than queue_size over the whole test
                bus.publish(PressureSample(2.0 + burst + i * 0.01, 1e5, 15.0))
            await asyncio.sleep(0.1)
            assert not task.done()  # the recorder task, hence the float's TaskGroup, lives on
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
    down = [h for h in health.drain() if h.device == "recorder"]
    assert len(down) == 1  # published once
    assert down[0].healthy is False
    assert os.strerror(errno.ENOSPC) in down[0].reason
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "recording stopped" in errors[0].getMessage()
    assert bus.statistics().dropped == 0  # drained all along: the queue never overflowed
    assert rec.closed and rec.failure is not None
    assert [d for _, _, d in read_messages(path, own_topics)] == [as_dict(m) for m in before]


async def test_an_overflowing_queue_reports_the_recorder_unhealthy(
    tmp_path: Path, backend: BackendName
) -> None:
    """Messages dropped between two drains: one warning line, the recorder still
    healthy, exit 0 (99 % of a run lost). Safety now hears of it, once."""
    bus = Bus()
    health = bus.subscribe(DeviceHealth, maxsize=100)
    rec = McapRecorder(tmp_path / "q.mcap", FLOAT_ID, utc_ns, durable=False, backend=backend)
    task = asyncio.create_task(
        run_recorder(bus, rec, RecorderConfig(flush_period_s=0.05, queue_size=100))
    )
    await asyncio.sleep(0)  # let it subscribe
    for burst in range(3):
        for i in range(150):  # more than the queue holds between two drains
            bus.publish(PressureSample(burst + i * 1e-3, 1e5, 15.0))
        await asyncio.sleep(0.1)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    down = [h for h in health.drain() if h.device == "recorder"]
    assert len(down) == 1 and not down[0].healthy
    assert "queue overflowed" in down[0].reason


def test_a_queue_that_cannot_hold_a_flush_period_is_refused() -> None:
    """queue_size 100 with a flush an hour apart was accepted, and dropped 99 % of a run."""
    with pytest.raises(ValueError, match="cannot hold flush_period_s = 3600 s of messages"):
        RecorderConfig(flush_period_s=3600, queue_size=100)
    assert RecorderConfig(flush_period_s=1.0, queue_size=200).queue_size == 200
