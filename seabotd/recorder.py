"""The MCAP recorder: every bus message, JSON-encoded, one channel per message type.

Channels are named ``seabot/<float_id>/<TOPIC>`` (the same key expressions the Zenoh
publisher uses), carry ``json`` messages and a ``jsonschema`` schema derived from the
message dataclass. ``log_time`` and ``publish_time`` are nanoseconds of UTC (simulated
UTC in simulation), mapped from the message's loop-clock ``time_s`` by the injected
``utc_ns`` function. Non-finite floats are written as ``null``. Two channels carry
schemas Foxglove knows (`seabotd.topics.channel_specs`): ``gnss/location``, every GNSS
fix with a position as foxglove.LocationFix, and ``log``, the daemon's log lines
(`RecorderLogHandler`) as foxglove.Log.

`run_recorder` wakes once per ``flush_period_s``: it drains its subscription, writes,
ends the current chunk and fsyncs, so a crash loses about one flush period (plus
whatever the bus queue held). It rotates the run's files by size and by time and
keeps the log directory within ``max_dir_bytes`` (`seabotd.logfiles`). A write error
(a full disk) stops the recording, never the float: it is published as an unhealthy
``recorder`` device and the file is left unfinished but readable. `open_recorder`
(the daemon's) first recovers the files a crash left unfinished. Reading:
`seabotd.logread` (`read_messages`, re-exported here).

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
import logging
import os
import threading
import time
import typing
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import IO, Any, Protocol

import orjson
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from seabotd.immutable import immutable

try:  # the Rust MCAP writer; foxglove-sdk has no wheel for 32-bit ARM (a Raspberry Pi OS armhf)
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions
except ImportError:
    _HAVE_FOXGLOVE = False
else:
    _HAVE_FOXGLOVE = True

from seabotd.bus import Bus, Subscription
from seabotd.config import RecorderConfig
from seabotd.logfiles import _fsync_dir, enforce_dir_limit, lock, part_path, recover_directory
from seabotd.logread import read_messages
from seabotd.messages import DeviceHealth
from seabotd.topics import (
    ChannelSpec,
    LogLine,
    Recordable,
    channel_specs,
    encode,
    field_names,
    foxglove_level,
    json_schema,
    topic_name,
)

__all__ = [
    "CHUNK_SIZE_BYTES",
    "BackendName",
    "LogLine",
    "McapRecorder",
    "RecorderLogHandler",
    "RecorderStatistics",
    "available_backends",
    "encode",
    "json_schema",
    "open_recorder",
    "read_messages",
    "recorder_busy",
    "run_recorder",
    "topic_name",
]

logger = logging.getLogger("seabotd.recorder")

CHUNK_SIZE_BYTES = 256 * 1024
"""Upper bound of an MCAP chunk; `flush()` ends chunks long before on a float at 5 Hz."""

try:
    _SEABOTD_VERSION = version("seabotd")
except PackageNotFoundError:  # running from a source tree that was never installed
    _SEABOTD_VERSION = "0+unknown"


@immutable
class RecorderStatistics:
    """Counters of a recorder. `messages` counts the messages written, `bytes` their JSON
    payloads (derived channels' included), `per_topic` each channel's messages, over
    every file of the run; `file_bytes` what reached the file being written (the chunk
    in progress is not there until the next flush)."""

    messages: int
    bytes: int
    file_bytes: int
    flushes: int
    per_topic: Mapping[str, int]
    files: tuple[Path, ...] = ()
    """Every file written so far, in order (the last one is being written)."""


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
    """A channel of the current file: its topic, its ``log(data, time_ns)``, its encoder
    (None: the message's own fields) and the channels derived from the same messages."""

    __slots__ = ("count", "derived", "encoder", "log", "registered", "spec", "topic")

    def __init__(
        self,
        topic: str,
        spec: ChannelSpec,
        log: Callable[[bytes, int], None] | None,
        derived: tuple[_Channel, ...] = (),
    ) -> None:
        self.topic = topic
        self.spec = spec
        self.encoder = spec.encoder
        self.registered = log is not None  # False: a derived channel, until its first message
        self.log: Callable[[bytes, int], None] = log or _unregistered
        self.derived = derived
        self.count = 0  # messages in this file


def _unregistered(data: bytes, t_ns: int) -> None:
    raise AssertionError("a channel written before it was registered")


def _compression() -> CompressionType:
    """zstd if the mcap writer can use it, else lz4, else none (any reader reads all three)."""
    if importlib.util.find_spec("zstandard") is not None:
        return CompressionType.ZSTD
    if importlib.util.find_spec("lz4") is not None:
        return CompressionType.LZ4
    return CompressionType.NONE


_state = threading.local()


class _Busy:
    """Marks the recorder's own file I/O on this thread: what it logs meanwhile is not
    recorded (`RecorderLogHandler`), so no log line of the recorder can feed itself."""

    __slots__ = ()

    def __enter__(self) -> None:
        _state.depth = getattr(_state, "depth", 0) + 1

    def __exit__(self, *exc_info: object) -> None:
        _state.depth -= 1


_BUSY = _Busy()


def recorder_busy() -> bool:
    """This thread is inside the recorder's writing (`McapRecorder`'s write, flush,
    rotate or close)."""
    return getattr(_state, "depth", 0) > 0


class McapRecorder:
    """Writes bus messages to an MCAP file, then the next one of its run on `rotate`.

    ``utc_ns`` maps a loop-clock time (``msg.time_s``) to nanoseconds of UTC, e.g.
    ``UtcClock.utc_ns``. With ``durable`` (the default) `flush` fsyncs the file; a
    simulation that does not care about power cuts may turn it off. ``backend`` picks
    the MCAP writer: ``"auto"`` (foxglove-sdk if installed, else the pure-Python mcap
    writer), ``"foxglove"`` or ``"python"``; `backend` tells which one writes.
    Synchronous: `write` and `flush` do blocking file I/O and are meant to be called
    in batches, once per flush period (see `run_recorder`).

    Each message goes on its own channel and on any Foxglove channel derived from it
    (`seabotd.topics.channel_specs`: a GNSS fix also as foxglove.LocationFix); a
    `LogLine` goes on the foxglove.Log channel. `path` is the file being written, the
    first of them (`paths`) the one given; `rotate` finishes it and goes on in the next
    (`seabotd.logfiles.part_path`). The file being written is locked (`flock`), which
    tells recovery and clean-up to leave it alone. `log_handler`, if set (see
    `open_recorder`), is installed by `run_recorder` while it runs.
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
        self.paths: list[Path] = []
        self.float_id = float_id
        self.durable = durable
        self.profile = profile
        self.log_handler: RecorderLogHandler | None = None
        self._utc_ns = utc_ns
        self._channels: dict[type, _Channel] = {}
        self._counts: dict[str, int] = {}
        self._messages = 0
        self._bytes = 0
        self._flushes = 0
        self._closed = False
        self._open_file = False
        self._failure: OSError | None = None
        self._open(self.path)
        self.compression = self._writer.compression

    def _open(self, path: Path) -> None:
        """Start writing `path` (header, metadata): the next file of the run."""
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            # Never over a file that exists: two writers would make one file of both.
            file: IO[bytes] = open(path, "xb")  # noqa: SIM115 (closed by _finish_file())
        except FileExistsError:
            raise FileExistsError(
                errno.EEXIST, f"{path.name} exists already (another seabotd on this log directory?)"
            ) from None
        lock(file)
        out = _GuardedFile(file)
        part = len(self.paths) + 1
        metadata = {
            "float_id": self.float_id,
            "time": "log_time and publish_time are ns of UTC",
            "part": str(part),
            "first_file": (self.paths[0] if self.paths else path).name,
        }
        try:
            backend_class = _FoxgloveBackend if self.backend == "foxglove" else _PythonBackend
            writer: _Backend = backend_class(out, self.profile, metadata)
        except BaseException:
            file.close()
            raise
        self.path, self._file, self._out, self._writer = path, file, out, writer
        self.paths.append(path)
        self._counts = self._per_topic()
        self._channels = {}  # each file registers its own channels
        self._open_file = True
        # The header on disk at once: a crash before the first flush leaves a file that
        # is a (short) MCAP, never an empty one that the log tools refuse.
        out.flush()
        if self.durable:
            os.fsync(file.fileno())
            _fsync_dir(path.parent)  # the new file's name survives a power cut too

    def _register(self, kind: type) -> _Channel:
        field_names(kind)  # refuses a non-dataclass before anything is written
        own, *others = channel_specs(kind)
        add = self._writer.add_channel
        prefix = f"seabot/{self.float_id}/"
        derived = tuple(_Channel(prefix + s.topic, s, None) for s in others)
        channel = _Channel(
            prefix + own.topic, own, add(prefix + own.topic, own.schema_name, own.schema), derived
        )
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
        with _BUSY:
            try:
                for msg in msgs:
                    channel = channels.get(type(msg))
                    if channel is None:
                        channel = self._register(type(msg))
                    t_ns = utc_ns(msg.time_s)
                    encoder = channel.encoder
                    data = dumps(msg) if encoder is None else encoder(msg, t_ns)
                    if data is not None:
                        channel.log(data, t_ns)
                        if out.error is not None:  # a chunk was due and could not be
                            raise out.error  # written, and the writer only logged it
                        channel.count += 1
                        size += len(data)
                    if channel.derived:
                        size += self._write_derived(channel.derived, msg, t_ns)
                    count += 1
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

    def _write_derived(self, derived: tuple[_Channel, ...], msg: Recordable, t_ns: int) -> int:
        size = 0
        for channel in derived:
            assert channel.encoder is not None  # a derived channel has its own encoding
            data = channel.encoder(msg, t_ns)
            if data is None:
                continue
            if not channel.registered:  # registered on its first message in this file
                spec = channel.spec
                channel.log = self._writer.add_channel(channel.topic, spec.schema_name, spec.schema)
                channel.registered = True
            channel.log(data, t_ns)
            if self._out.error is not None:
                raise self._out.error
            channel.count += 1
            size += len(data)
        return size

    def flush(self) -> None:
        """Make everything written so far durable: end the chunk, flush, fsync.

        An OSError (a full disk) is raised once and stops the recorder: see `failure`.
        """
        if self._closed or self._failure is not None:
            return
        with _BUSY:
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

    def rotate(self) -> Path:
        """Finish the file being written and go on in the next file of the run.

        Returns the new file. An OSError (a full disk) is raised once and stops the
        recorder: see `failure` (the finished file stays finished; a new one that could
        not be started is left unfinished, for recovery at the next start).
        """
        if self._closed:
            raise ValueError(f"recorder {self.path} is closed")
        if self._failure is not None:
            raise ValueError(f"recorder {self.path} stopped writing: {self._failure}")
        with _BUSY:
            self._finish_file()
            if self._failure is not None:
                raise self._failure
            n = len(self.paths) + 1
            while True:  # never over another file (a run that reused a name)
                path = part_path(self.paths[0], n)
                try:
                    self._open(path)
                    break
                except FileExistsError:
                    n += 1
                except OSError as exc:
                    self._failure = exc
                    raise
        logger.info("recorder: %s finished, going on in %s", self.paths[-2].name, path.name)
        return path

    def _finish_file(self) -> None:
        """Finish the file being written (summary, footer) and close it; never raises
        OSError: after a write error (see `failure`) the file is closed unfinished."""
        if not self._open_file:
            return
        self._open_file = False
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

    def close(self) -> None:
        """Finish the file (summary, footer, trailing magic) and close it. Idempotent.

        Never raises OSError: after a write error (see `failure`) the file is closed
        unfinished, and `read_messages` reads it up to its last complete chunk.
        """
        if self._closed:
            return
        self._closed = True
        with _BUSY:
            self._finish_file()

    @property
    def closed(self) -> bool:
        return self._closed

    def removed(self) -> bool:
        """The file being written is no longer in the directory (deleted, its directory
        too): what is written goes nowhere anyone can read."""
        if not self._open_file:
            return False
        try:
            return os.fstat(self._file.fileno()).st_nlink == 0
        except OSError:
            return False

    @property
    def failure(self) -> OSError | None:
        """The write error (e.g. ENOSPC, a full disk) that stopped this recorder, if any.

        After it, `write_many` refuses, `flush` does nothing and `close` does not finish
        the file: everything flushed before the error stays readable.
        """
        return self._failure

    @property
    def file_bytes(self) -> int:
        """Bytes of the file being written that reached it (not the chunk in progress)."""
        if self._open_file:
            return self._file.tell()
        try:
            return self.path.stat().st_size
        except OSError:
            return 0

    def _per_topic(self) -> dict[str, int]:
        """Messages per channel over every file: the files before, then this one's."""
        counts = dict(self._counts)
        for channel in self._channels.values():
            for c in (channel, *channel.derived):
                if c.count:
                    counts[c.topic] = counts.get(c.topic, 0) + c.count
        return counts

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def statistics(self) -> RecorderStatistics:
        return RecorderStatistics(
            messages=self._messages,
            bytes=self._bytes,
            file_bytes=self.file_bytes,
            flushes=self._flushes,
            per_topic=self._per_topic(),
            files=tuple(self.paths),
        )


# -- the daemon's log lines ------------------------------------------------------------

MAX_LOG_MESSAGE_CHARS = 16_384
"""A log line's text is cut beyond this (a traceback included)."""

LOG_LEVELS: dict[str, int] = {
    "debug": logging.DEBUG,
    "info": logging.INFO,
    "warning": logging.WARNING,
    "error": logging.ERROR,
}


class RecorderLogHandler(logging.Handler):
    """Puts `logging` records into the recorder: queued as `LogLine`, written by
    `run_recorder` at its next wake-up on ``seabot/<float_id>/log`` (foxglove.Log).

    Never blocks and never does I/O: `emit` appends to a bounded queue (the oldest
    lines are dropped past `maxlen`, and a line says how many at the next `drain`).
    Thread-safe. A record logged by the recorder itself while it writes (`recorder_busy`
    on that thread) is not queued, so a log line can never cause the next. `clock` is
    the loop clock (each line's ``time_s``, mapped to UTC like every message's).
    """

    def __init__(
        self, clock: Callable[[], float], level: int = logging.WARNING, maxlen: int = 1000
    ) -> None:
        super().__init__(level)
        self._clock = clock
        self._lines: deque[LogLine] = deque(maxlen=maxlen)
        self.dropped = 0
        self._reported = 0
        self._formatter = logging.Formatter()

    def emit(self, record: logging.LogRecord) -> None:
        if recorder_busy():
            return
        try:
            text = record.getMessage()
            if record.exc_info:
                text = f"{text}\n{self._formatter.formatException(record.exc_info)}"
            if len(text) > MAX_LOG_MESSAGE_CHARS:
                text = text[: MAX_LOG_MESSAGE_CHARS - 1] + "…"
            line = LogLine(
                self._clock(),
                foxglove_level(record.levelno),
                text,
                record.name,
                record.pathname or "",
                record.lineno or 0,
            )
        except Exception:
            self.handleError(record)  # prints to stderr; logs nothing
            return
        lines = self._lines
        if len(lines) == lines.maxlen:
            self.dropped += 1
        lines.append(line)

    def drain(self) -> list[LogLine]:
        """Every line queued so far (oldest first), and the queue emptied."""
        lines: list[LogLine] = []
        pop = self._lines.popleft
        while True:
            try:
                lines.append(pop())
            except IndexError:
                break
        dropped = self.dropped - self._reported
        if dropped > 0:
            self._reported += dropped
            lines.append(
                LogLine(
                    self._clock(),
                    foxglove_level(logging.WARNING),
                    f"{dropped} log lines not recorded: more than {self._lines.maxlen} "
                    "between two wake-ups of the recorder",
                    logger.name,
                    __file__,
                    0,
                )
            )
        return lines


# -- the recording task ----------------------------------------------------------------

FLUSH_SLACK = 0.9
"""A wake-up flushes once this fraction of ``flush_period_s`` of wall-clock time has
passed since the last flush: on the float, where wake-ups come a period apart in both
clocks, every one of them (a wake-up a hair early must not wait a whole period more)."""


def _write_all(recorder: McapRecorder, sub: Subscription[Any], warned: bool) -> bool:
    recorder.write_many(sub.drain())
    if recorder.log_handler is not None:
        recorder.write_many(recorder.log_handler.drain())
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
    about ``cfg.flush_period_s`` of *wall-clock* time (`FLUSH_SLACK` of it) has passed
    since the last flush: a crash or power cut loses about that much real time of
    records, and a simulation at 1000x real time does not pay a chunk every simulated
    second. On the float the two clocks agree: every wake-up flushes. On cancellation
    or error the remaining messages are written and the file is closed. Whether to run
    at all (``cfg.enabled``) is the caller's decision.

    At a flush, once the file holds ``cfg.rotate_bytes`` or has been written for
    ``cfg.rotate_s`` of wall-clock time, it is finished and the run goes on in its next
    file; then the oldest logs of the directory are removed past ``cfg.max_dir_bytes``.
    While it runs, the recorder's `log_handler` (if any) records the ``seabotd``
    loggers' lines.

    A write error (OSError: a full disk, an I/O error) never leaves this task: it is
    logged once and published as ``DeviceHealth(device="recorder", healthy=False)``,
    and from then on messages are drained and counted, not written, so the float
    carries on unrecorded. The file stays readable up to its last complete chunk.
    """
    sub: Subscription[Any] = bus.subscribe(maxsize=cfg.queue_size)
    handler = recorder.log_handler
    tree = logging.getLogger("seabotd")
    if handler is not None:
        tree.addHandler(handler)
    warned = False
    lost = 0
    last_flush = file_started = wall_clock()

    def fault(exc: OSError) -> None:
        logger.error("recorder %s: recording stopped, the mission goes on: %s", recorder.path, exc)
        reason = f"write error: {exc.strerror or exc}"
        bus.publish(DeviceHealth(asyncio.get_running_loop().time(), "recorder", False, reason))

    def rotation_due(now: float) -> bool:
        return (cfg.rotate_bytes > 0 and recorder.file_bytes >= cfg.rotate_bytes) or (
            cfg.rotate_s > 0 and now - file_started >= cfg.rotate_s
        )

    try:
        while True:
            await asyncio.sleep(cfg.flush_period_s)
            if recorder.failure is not None:
                lost += len(sub.drain())
                if handler is not None:
                    handler.drain()
                continue
            try:
                overflowed = warned
                warned = _write_all(recorder, sub, warned)
                if warned and not overflowed:
                    # Messages lost: the log is no longer whole, and safety hears of it
                    # (99 % of a run dropped said one line, exit 0, the recorder healthy).
                    reason = f"queue overflowed (queue_size={sub.maxsize}): messages dropped"
                    loop_time = asyncio.get_running_loop().time()
                    bus.publish(DeviceHealth(loop_time, "recorder", False, reason))
                now = wall_clock()
                if now - last_flush >= cfg.flush_period_s * FLUSH_SLACK:
                    recorder.flush()
                    last_flush = now
                    if recorder.removed():
                        gone = recorder.path
                        recorder.rotate()  # into a new part, its directory made again
                        file_started = now
                        logger.error(
                            "recorder: %s was removed while it was written (what it held "
                            "is lost): going on in %s",
                            gone,
                            recorder.path,
                        )
                        reason = (
                            f"{gone.name} removed while written; going on in {recorder.path.name}"
                        )
                        loop_time = asyncio.get_running_loop().time()
                        bus.publish(DeviceHealth(loop_time, "recorder", False, reason))
                    elif rotation_due(now):
                        recorder.rotate()
                        file_started = now
                        # Never a part of this run: only older runs make room.
                        enforce_dir_limit(
                            recorder.path.parent, cfg.max_dir_bytes, keep=recorder.paths
                        )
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
            if handler is not None:
                tree.removeHandler(handler)
            recorder.close()
            if sub.dropped or lost:
                logger.info(
                    "recorder closed %s; %d messages dropped, %d not written after an error",
                    recorder.path,
                    sub.dropped,
                    lost,
                )


def open_recorder(
    path: Path,
    float_id: str,
    cfg: RecorderConfig,
    utc_ns: Callable[[float], int],
    *,
    durable: bool = True,
    clock: Callable[[], float] = time.monotonic,
    backend: BackendName = "auto",
    recover: bool = True,
    stop: threading.Event | None = None,
) -> McapRecorder:
    """The daemon's recorder, writing the run that starts at `path` (blocking: the
    daemon calls it in a thread).

    Before the first file is opened, the unfinished files of the log directory (a
    crash) are recovered, for at most ``cfg.recover_s`` (`seabotd.logfiles`; not with
    `recover` false: a dive taken up after a restart is not kept waiting); after,
    the oldest logs are removed past ``cfg.max_dir_bytes``. Unless ``cfg.log_level``
    is "off", the recorder gets a `RecorderLogHandler` on `clock` (the loop clock),
    which `run_recorder` installs on the ``seabotd`` logger; what recovery and
    clean-up logged is already in it, so the new file says what was recovered.
    OSError if the first file cannot be started (as `McapRecorder`), InterruptedError
    when `stop` was set meanwhile (the daemon stops: no new file is made).
    """
    path = Path(path)
    handler = None
    if cfg.log_level != "off":
        handler = RecorderLogHandler(clock, LOG_LEVELS[cfg.log_level])
    tree = logging.getLogger("seabotd")
    if handler is not None:
        tree.addHandler(handler)
    try:
        if recover:
            recover_directory(path.parent, cfg.recover_s, stop=stop)
        if stop is not None and stop.is_set():
            raise InterruptedError("the daemon stops: no log started")
        recorder = McapRecorder(path, float_id, utc_ns, durable=durable, backend=backend)
        enforce_dir_limit(path.parent, cfg.max_dir_bytes, keep=recorder.paths)
    finally:
        if handler is not None:
            tree.removeHandler(handler)
    recorder.log_handler = handler
    return recorder
