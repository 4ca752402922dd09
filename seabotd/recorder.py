"""The MCAP recorder: every bus message, JSON-encoded, one channel per message type.

Channels are named ``seabot/<float_id>/<TOPIC>`` (the same key expressions the Zenoh
publisher uses), carry ``json`` messages and a ``jsonschema`` schema derived from the
message dataclass. ``log_time`` and ``publish_time`` are nanoseconds of UTC (simulated
UTC in simulation), mapped from the message's loop-clock ``time_s`` by the injected
``utc_ns`` function. Non-finite floats are written as ``null``.

`run_recorder` wakes once per ``flush_period_s``: it drains its subscription, writes,
ends the current chunk and fsyncs, so a crash loses at most one flush period (plus
whatever the bus queue held). A write error (a full disk) stops the recording, never
the float: it is published as an unhealthy ``recorder`` device and the file is left
unfinished but readable. `read_messages` reads a finished file through its index
and an unfinished one (crash, power cut) by scanning it up to the first torn record.

Two MCAP writers, one file format: the Rust writer of foxglove-sdk when it imports
(about 1.5 µs a message on a PC, compression included), else the pure-Python ``mcap``
writer (about 7.5 µs; foxglove-sdk has no wheel for 32-bit ARM). JSON encoding adds
about 3 µs with either. `McapRecorder` drives one through `_Backend`; both write the
same channels, schemas, times, metadata and 256 KiB zstd chunks. They differ in the
header's ``library`` only (per-channel ``sequence`` numbers start at 1 with both: the
SDK numbers messages itself, from 1).
"""

from __future__ import annotations

import asyncio
import errno
import importlib.util
import json
import logging
import os
import time
import typing
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import IO, Any, Protocol

import orjson
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

try:  # the Rust MCAP writer; foxglove-sdk has no wheel for 32-bit ARM (a Raspberry Pi OS armhf)
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions
except ImportError:
    _HAVE_FOXGLOVE = False
else:
    _HAVE_FOXGLOVE = True

from seabotd.bus import Bus, Subscription
from seabotd.config import RecorderConfig
from seabotd.messages import DeviceHealth
from seabotd.topics import Recordable, encode, field_names, json_schema, schema_bytes, topic_name

__all__ = [
    "CHUNK_SIZE_BYTES",
    "BackendName",
    "McapRecorder",
    "RecorderStatistics",
    "available_backends",
    "encode",
    "json_schema",
    "read_messages",
    "run_recorder",
    "topic_name",
]

logger = logging.getLogger("seabotd.recorder")

CHUNK_SIZE_BYTES = 256 * 1024
"""Upper bound of an MCAP chunk; `flush()` ends chunks long before on a float at 5 Hz."""

_MCAP_MAGIC = b"\x89MCAP0\r\n"

try:
    _SEABOTD_VERSION = version("seabotd")
except PackageNotFoundError:  # running from a source tree that was never installed
    _SEABOTD_VERSION = "0+unknown"


@dataclass(frozen=True, slots=True)
class RecorderStatistics:
    """Counters of a recorder. `bytes` counts JSON payloads; `file_bytes` what reached the
    file (the chunk in progress is not there until the next flush)."""

    messages: int
    bytes: int
    file_bytes: int
    flushes: int
    per_topic: Mapping[str, int]


BackendName = typing.Literal["auto", "foxglove", "python"]


def available_backends() -> tuple[str, ...]:
    """The MCAP writers `McapRecorder` can use here, preferred first."""
    return ("foxglove", "python") if _HAVE_FOXGLOVE else ("python",)


def _backend_name(backend: str) -> str:
    if backend == "auto":
        return available_backends()[0]
    if backend not in ("foxglove", "python"):
        raise ValueError(f"unknown MCAP writer backend {backend!r}: auto, foxglove or python")
    if backend not in available_backends():
        raise RuntimeError("the foxglove MCAP writer needs foxglove-sdk, which is not installed")
    return backend


class _GuardedFile:
    """The file object the MCAP writer writes to.

    Keeps the first OSError (foxglove-sdk catches an error of a write made by
    ``Channel.log`` and only logs it: the recorder learns of it here) and refuses every
    write after it, so nothing is appended to a file that ends in a record cut short.
    ``seek(0, SEEK_CUR)`` is answered without flushing the buffered file (the foxglove
    writer asks for its position around every chunk).
    """

    __slots__ = ("error", "file")

    def __init__(self, file: IO[bytes]) -> None:
        self.file = file
        self.error: OSError | None = None

    def stop(self) -> None:
        """Refuse every write from now on (the recorder stopped for another reason)."""
        if self.error is None:
            self.error = OSError(errno.ECANCELED, "the recorder stopped writing")

    def _refuse(self) -> OSError:
        assert self.error is not None
        return OSError(self.error.errno, f"not written after an error: {self.error.strerror}")

    def write(self, data: bytes | bytearray) -> int:
        if self.error is not None:
            raise self._refuse()
        try:
            return self.file.write(data)
        except OSError as exc:
            self.error = exc
            raise

    def flush(self) -> None:
        if self.error is not None:
            raise self._refuse()
        try:
            self.file.flush()
        except OSError as exc:
            self.error = exc
            raise

    def tell(self) -> int:
        return self.file.tell()

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        if offset == 0 and whence == os.SEEK_CUR:
            return self.file.tell()
        return self.file.seek(offset, whence)


class _Backend(Protocol):
    """An MCAP writer as `McapRecorder` drives it. Each writes through a `_GuardedFile`
    (which sees every OSError) and raises OSError for a write error."""

    compression: CompressionType

    def add_channel(
        self, topic: str, schema_name: str, schema: bytes
    ) -> Callable[[bytes, int], None]:
        """Register a json channel with its jsonschema; returns its ``log(data, time_ns)``
        (log_time = publish_time = time_ns, the next sequence number of the channel)."""
        ...

    def flush(self) -> None:
        """End the chunk in progress, write it and flush the file object (no fsync)."""
        ...

    def finish(self) -> None:
        """Write the rest: chunk in progress, summary, footer (the file stays open)."""
        ...

    def abandon(self) -> None:
        """After a write error: let the writer go, writing nothing more."""
        ...


class _PythonBackend:
    """The pure-Python ``mcap`` writer (runs everywhere)."""

    def __init__(self, out: _GuardedFile, profile: str, metadata: dict[str, str]) -> None:
        if not hasattr(Writer, "flush"):
            raise RuntimeError(
                "the installed mcap has no Writer.flush(); the recorder needs it "
                "to end chunks on demand (mcap 1.6 has it)"
            )
        self.compression = _compression()
        stream = typing.cast(IO[bytes], out)  # the Writer only writes, tells and flushes
        self._writer = Writer(stream, chunk_size=CHUNK_SIZE_BYTES, compression=self.compression)
        self._writer.start(
            profile=profile, library=f"seabotd/{_SEABOTD_VERSION} {LIBRARY_IDENTIFIER}"
        )
        self._writer.add_metadata("seabotd", metadata)

    def add_channel(
        self, topic: str, schema_name: str, schema: bytes
    ) -> Callable[[bytes, int], None]:
        schema_id = self._writer.register_schema(
            name=schema_name, encoding="jsonschema", data=schema
        )
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_id
        )
        add = self._writer.add_message
        sequence = 1  # from 1, as foxglove-sdk numbers them: the same files from both

        def log(data: bytes, t_ns: int) -> None:
            nonlocal sequence
            add(channel_id, t_ns, data, t_ns, sequence)
            sequence = (sequence + 1) & 0xFFFF_FFFF  # MCAP sequence: uint32

        return log

    def flush(self) -> None:
        # Ends the chunk in progress and flushes the file object (mcap has it untyped).
        self._writer.flush()  # type: ignore[no-untyped-call]

    def finish(self) -> None:
        self._writer.finish()  # type: ignore[no-untyped-call]

    def abandon(self) -> None:
        pass  # holds nothing but memory


class _FoxgloveBackend:
    """The Rust MCAP writer of foxglove-sdk (wheels for x86_64 and aarch64 Linux).

    A `foxglove.Context` of its own, never the SDK's global one: the recorder's channels
    reach this file only. ``disable_seeking`` makes the writer keep the chunk in progress
    in memory and write each chunk whole when it ends, as the Python writer does (with
    seeking it streams the chunk and patches its header afterwards). Its errors are
    RuntimeError: they are raised as the OSError the file object met, if any, else as
    EIO (the writer is broken either way, and the recorder stops, not the float).
    """

    compression = CompressionType.ZSTD

    def __init__(self, out: _GuardedFile, profile: str, metadata: dict[str, str]) -> None:
        self._out = out
        self._context = foxglove.Context()
        self._channels: list[foxglove.Channel] = []
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd,
            profile=profile,
            chunk_size=CHUNK_SIZE_BYTES,
            disable_seeking=True,
            compression_threads=0,  # one core's work, on the daemon's thread, as before
        )
        try:
            self._writer = foxglove.open_mcap(out, context=self._context, writer_options=options)
        except RuntimeError as exc:
            raise self._error(exc) from exc
        try:
            self._writer.write_metadata("seabotd", metadata)
        except RuntimeError as exc:
            self.abandon()
            raise self._error(exc) from exc

    def _error(self, exc: RuntimeError) -> OSError:
        if self._out.error is not None:
            return self._out.error
        return OSError(errno.EIO, f"foxglove MCAP writer: {exc}")

    def add_channel(
        self, topic: str, schema_name: str, schema: bytes
    ) -> Callable[[bytes, int], None]:
        channel = foxglove.Channel(
            topic,
            schema=foxglove.Schema(name=schema_name, encoding="jsonschema", data=schema),
            message_encoding="json",
            context=self._context,
        )
        self._channels.append(channel)
        # The channel's core: its log(bytes, log_time) skips the wrapper's type dispatch
        # (1.0 instead of 1.9 µs a message). An error is logged by the SDK, not raised.
        return channel.base.log

    def flush(self) -> None:
        try:
            self._writer.flush()
        except RuntimeError as exc:
            raise self._error(exc) from exc

    def finish(self) -> None:
        try:
            self._writer.close()
        except RuntimeError as exc:
            raise self._error(exc) from exc
        finally:
            self._close_channels()

    def abandon(self) -> None:
        self._out.stop()  # e.g. after a failed fsync, which the file object did not see
        try:
            self._writer.close()  # writes nothing: the file object refuses every write
        except RuntimeError:
            pass
        finally:
            self._close_channels()

    def _close_channels(self) -> None:
        for channel in self._channels:
            channel.close()
        self._channels.clear()


class _Channel:
    __slots__ = ("count", "log", "topic")

    def __init__(self, topic: str, log: Callable[[bytes, int], None]) -> None:
        self.topic = topic
        self.log = log
        self.count = 0


def _compression() -> CompressionType:
    """zstd if the mcap writer can use it, else lz4, else none (any reader reads all three)."""
    if importlib.util.find_spec("zstandard") is not None:
        return CompressionType.ZSTD
    if importlib.util.find_spec("lz4") is not None:
        return CompressionType.LZ4
    return CompressionType.NONE


class McapRecorder:
    """Writes bus messages to one MCAP file.

    ``utc_ns`` maps a loop-clock time (``msg.time_s``) to nanoseconds of UTC, e.g.
    ``UtcClock.utc_ns``. With ``durable`` (the default) `flush` fsyncs the file; a
    simulation that does not care about power cuts may turn it off. ``backend`` picks
    the MCAP writer: ``"auto"`` (foxglove-sdk if installed, else the pure-Python mcap
    writer), ``"foxglove"`` or ``"python"``; `backend` tells which one writes.
    Synchronous: `write` and `flush` do blocking file I/O and are meant to be called
    in batches, once per flush period (see `run_recorder`).
    """

    def __init__(
        self,
        path: Path,
        float_id: str,
        utc_ns: Callable[[float], int],
        profile: str = "",
        *,
        durable: bool = True,
        backend: BackendName = "auto",
    ) -> None:
        self.backend = _backend_name(backend)
        self.path = Path(path)
        self.float_id = float_id
        self.durable = durable
        self._utc_ns = utc_ns
        self._channels: dict[type, _Channel] = {}
        self._messages = 0
        self._bytes = 0
        self._flushes = 0
        self._closed = False
        self._failure: OSError | None = None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed by close())
        self._out = _GuardedFile(self._file)
        metadata = {"float_id": float_id, "time": "log_time and publish_time are ns of UTC"}
        try:
            backend_class = _FoxgloveBackend if self.backend == "foxglove" else _PythonBackend
            self._writer: _Backend = backend_class(self._out, profile, metadata)
        except BaseException:
            self._file.close()
            raise
        self.compression = self._writer.compression

    def _register(self, kind: type) -> _Channel:
        field_names(kind)  # refuses a non-dataclass before anything is written
        topic = topic_name(self.float_id, kind)
        log = self._writer.add_channel(
            topic, f"{kind.__module__}.{kind.__qualname__}", schema_bytes(kind)
        )
        channel = _Channel(topic, log)
        self._channels[kind] = channel
        return channel

    def write(self, msg: Recordable) -> None:
        """Append one message (into the chunk in progress: durable after `flush`)."""
        self.write_many((msg,))

    def write_many(self, msgs: Iterable[Recordable]) -> None:
        """Append messages in order; the recorder's hot path (a batch per flush period).

        An OSError (a full disk) is raised once and stops the recorder: see `failure`.
        """
        if self._closed:
            raise ValueError(f"recorder {self.path} is closed")
        if self._failure is not None:
            raise ValueError(f"recorder {self.path} stopped writing: {self._failure}")
        channels = self._channels
        utc_ns = self._utc_ns
        out = self._out
        dumps = orjson.dumps  # the message type was checked when its channel was registered
        count = 0
        size = 0
        try:
            for msg in msgs:
                channel = channels.get(type(msg))
                if channel is None:
                    channel = self._register(type(msg))
                data = dumps(msg)
                channel.log(data, utc_ns(msg.time_s))
                if out.error is not None:  # a chunk was due and could not be written, and
                    raise out.error  # the writer only logged it (foxglove-sdk does)
                channel.count += 1
                count += 1
                size += len(data)
        except OSError as exc:  # a chunk reached CHUNK_SIZE_BYTES and could not be written
            self._failure = exc
            raise
        except RuntimeError as exc:  # the same, from a writer that wraps the file's error
            if out.error is None:
                raise
            self._failure = out.error
            raise out.error from exc
        finally:
            self._messages += count
            self._bytes += size

    def flush(self) -> None:
        """Make everything written so far durable: end the chunk, flush, fsync.

        An OSError (a full disk) is raised once and stops the recorder: see `failure`.
        """
        if self._closed or self._failure is not None:
            return
        try:
            self._writer.flush()
            if self._out.error is not None:
                raise self._out.error
            if self.durable:
                os.fsync(self._file.fileno())
        except OSError as exc:
            self._failure = exc
            raise
        self._flushes += 1

    def close(self) -> None:
        """Finish the file (summary, footer, trailing magic) and close it. Idempotent.

        Never raises OSError: after a write error (see `failure`) the file is closed
        unfinished, and `read_messages` reads it up to its last complete chunk.
        """
        if self._closed:
            return
        self._closed = True
        try:
            if self._failure is None:
                self._writer.finish()
                if self._out.error is not None:
                    raise self._out.error
                self._file.flush()
                if self.durable:
                    os.fsync(self._file.fileno())
        except OSError as exc:
            self._failure = exc
            logger.warning("%s: cannot finish the file: %s", self.path, exc)
        finally:
            try:
                if self._failure is not None:
                    self._writer.abandon()
            finally:
                try:
                    self._file.close()  # may flush what the file object still buffers
                except OSError as exc:
                    if self._failure is None:
                        self._failure = exc
                        logger.warning("%s: cannot close the file: %s", self.path, exc)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def failure(self) -> OSError | None:
        """The write error (e.g. ENOSPC, a full disk) that stopped this recorder, if any.

        After it, `write_many` refuses, `flush` does nothing and `close` does not finish
        the file: everything flushed before the error stays readable.
        """
        return self._failure

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def statistics(self) -> RecorderStatistics:
        return RecorderStatistics(
            messages=self._messages,
            bytes=self._bytes,
            file_bytes=self.path.stat().st_size if self._closed else self._file.tell(),
            flushes=self._flushes,
            per_topic={c.topic: c.count for c in self._channels.values()},
        )


def _write_all(recorder: McapRecorder, sub: Subscription[Any], warned: bool) -> bool:
    recorder.write_many(sub.drain())
    if sub.dropped and not warned:
        logger.warning(
            "recorder queue overflowed (queue_size=%d): %d messages dropped so far; "
            "raise [recorder] queue_size or shorten flush_period_s",
            sub.maxsize,
            sub.dropped,
        )
        return True
    return warned


async def run_recorder(
    bus: Bus,
    recorder: McapRecorder,
    cfg: RecorderConfig,
    wall_clock: Callable[[], float] = time.monotonic,
) -> None:
    """Record every bus message until cancelled, then finish the file.

    Wakes once per ``cfg.flush_period_s`` of loop time (never per message) and drains
    the subscription into the file. The file is flushed (chunk ended, fsynced) once
    ``cfg.flush_period_s`` of *wall-clock* time has passed since the last flush: a
    crash or power cut loses at most that much real time of records, and a simulation
    at 1000x real time does not pay a chunk every two simulated seconds. On the float
    the two clocks agree. On cancellation or error the remaining messages are written
    and the file is closed. Whether to run at all (``cfg.enabled``) is the caller's
    decision.

    A write error (OSError: a full disk, an I/O error) never leaves this task: it is
    logged once and published as ``DeviceHealth(device="recorder", healthy=False)``,
    and from then on messages are drained and counted, not written, so the float
    carries on unrecorded. The file stays readable up to its last complete chunk.
    """
    sub: Subscription[Any] = bus.subscribe(maxsize=cfg.queue_size)
    warned = False
    lost = 0
    last_flush = wall_clock()

    def fault(exc: OSError) -> None:
        logger.error("recorder %s: recording stopped, the mission goes on: %s", recorder.path, exc)
        reason = f"write error: {exc.strerror or exc}"
        bus.publish(DeviceHealth(asyncio.get_running_loop().time(), "recorder", False, reason))

    try:
        while True:
            await asyncio.sleep(cfg.flush_period_s)
            if recorder.failure is not None:
                lost += len(sub.drain())
                continue
            try:
                warned = _write_all(recorder, sub, warned)
                now = wall_clock()
                if now - last_flush >= cfg.flush_period_s * (1.0 - 1e-9):
                    recorder.flush()
                    last_flush = now
            except OSError as exc:
                fault(exc)
    finally:
        bus.unsubscribe(sub)
        try:
            if recorder.failure is None:
                try:
                    _write_all(recorder, sub, warned)
                except OSError as exc:
                    fault(exc)
            lost += len(sub.drain())
        finally:
            recorder.close()
            if sub.dropped or lost:
                logger.info(
                    "recorder closed %s; %d messages dropped, %d not written after an error",
                    recorder.path,
                    sub.dropped,
                    lost,
                )


def _has_footer(f: IO[bytes]) -> bool:
    size = f.seek(0, os.SEEK_END)
    if size < 2 * len(_MCAP_MAGIC):
        return False
    f.seek(-len(_MCAP_MAGIC), os.SEEK_END)
    tail = f.read(len(_MCAP_MAGIC))
    f.seek(0)
    return tail == _MCAP_MAGIC


def _scan(f: IO[bytes], path: Path) -> list[tuple[str, int, bytes]]:
    """Messages of a file with no footer, in file order, up to the first torn record."""
    schemas: set[int] = set()
    channels: dict[int, str] = {}
    found: list[tuple[str, int, bytes]] = []

    def take(record: object) -> None:
        if isinstance(record, Schema):
            schemas.add(record.id)
        elif isinstance(record, Channel):
            channels[record.id] = record.topic
        elif isinstance(record, Message):
            found.append((channels[record.channel_id], record.log_time, record.data))

    try:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                # Decode the whole chunk before taking any of it: a torn chunk is all lost.
                for inner in breakup_chunk(record, validate_crc=True):
                    take(inner)
            else:
                take(record)
    except Exception as exc:
        # The file ends in a record cut short (crash mid-write, or simply not finished):
        # depending on where it was cut that fails in the framing, the decompressor or the
        # CRC check. Whichever, the readable part of the file ends there.
        logger.warning(
            "%s is unfinished (%s: %s); recovered %d messages",
            path,
            type(exc).__name__,
            exc or "end of file",
            len(found),
        )
    return found


def read_messages(path: Path) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Yield (topic, log_time_ns, fields) of every message of an MCAP log, in log-time order.

    A finished file is read through its index; one whose writer never finished (crash,
    power cut, still being written) is scanned, and yields every flushed chunk.
    """
    with open(path, "rb") as f:
        records: Iterator[tuple[str, int, bytes]] | None = None
        if _has_footer(f):
            reader = SeekingReader(f)
            try:
                reader.get_summary()
            except (McapError, ValueError):
                logger.warning("%s: unreadable footer or summary; scanning the file", path)
                f.seek(0)
            else:
                records = (
                    (channel.topic, message.log_time, message.data)
                    for _, channel, message in reader.iter_messages(log_time_order=True)
                )
        if records is None:
            records = iter(sorted(_scan(f, path), key=lambda m: m[1]))  # stable: file order
        for topic, log_time, data in records:
            yield topic, log_time, json.loads(data)
