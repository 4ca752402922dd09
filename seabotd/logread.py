"""Reading MCAP logs, finished or not.

A finished file (it ends in the footer's magic) is read through its summary and
index. An unfinished one (a crash, a power cut, a file still being written), or one its
index cannot read (damaged), is scanned record by record from its start, up to the first
record that is cut short: a chunk is decoded and its CRC checked whole before any of its
messages is taken, so a torn chunk is lost whole, never half-read, and one that does
not check out (a flipped bit) is skipped, the scan going on after it. `Scanner` is that
scan, with the byte offset where the readable part ends; `seabotd.logfiles` recovers a
file with it (keeping aside what it skipped).

Messages come as ``(topic, log_time_ns, fields)`` in log-time order. Pure reading: no
file is ever changed here.
"""

from __future__ import annotations

import io
import json
import logging
import os
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk

from seabotd.errors import SeabotError

__all__ = [
    "MAGIC",
    "LogContents",
    "LogFileError",
    "Scanner",
    "TopicFilter",
    "has_footer",
    "load",
    "open_log",
    "read_messages",
    "read_raw",
]

logger = logging.getLogger("seabotd.logread")

MAGIC = b"\x89MCAP0\r\n"
"""The 8 bytes an MCAP file starts with, and a finished one ends with."""

TopicFilter = Callable[[str], bool]
"""Which channels to read, by topic (None: all)."""

_RECORD_HEAD = struct.Struct("<BQ")

_READERS: dict[int, Callable[[ReadDataStream, int], McapRecord]] = {
    Opcode.HEADER: lambda s, n: Header.read(s),
    Opcode.FOOTER: lambda s, n: Footer.read(s),
    Opcode.SCHEMA: lambda s, n: Schema.read(s),
    Opcode.CHANNEL: lambda s, n: Channel.read(s),
    Opcode.MESSAGE: Message.read,
    Opcode.CHUNK: lambda s, n: Chunk.read(s),
    Opcode.METADATA: lambda s, n: Metadata.read(s),
    Opcode.ATTACHMENT: lambda s, n: Attachment.read(s),
    Opcode.DATA_END: lambda s, n: DataEnd.read(s),
}
"""The records a scan needs; the indexes and the summary's other records are skipped
(they only repeat what the data section says)."""


class LogFileError(SeabotError):
    """A file that is missing, unreadable, or not an MCAP file."""


def open_log(path: Path) -> IO[bytes]:
    """`path` opened for reading, checked to start as an MCAP file does (LogFileError if
    it is missing, unreadable or something else)."""
    try:
        f = open(path, "rb")  # noqa: SIM115 (returned)
    except FileNotFoundError:
        raise LogFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LogFileError(f"{path}: is a directory, not an MCAP file") from None
    except OSError as exc:
        raise LogFileError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    try:
        head = f.read(len(MAGIC))
    except OSError as exc:
        f.close()
        raise LogFileError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    if head != MAGIC:
        f.close()
        if not head:
            what = "empty"
        elif MAGIC.startswith(head):
            what = f"cut short in its header ({len(head)} of the {len(MAGIC)} bytes of MCAP magic)"
        else:
            what = "not an MCAP file (no MCAP magic at its start)"
        raise LogFileError(f"{path}: {what}")
    f.seek(0)
    return f


def has_footer(f: IO[bytes]) -> bool:
    """The file ends in the MCAP magic: its writer finished it (summary, footer). Leaves
    the file at its start."""
    size = f.seek(0, os.SEEK_END)
    finished = False
    if size >= 2 * len(MAGIC):
        f.seek(-len(MAGIC), os.SEEK_END)
        finished = f.read(len(MAGIC)) == MAGIC
    f.seek(0)
    return finished


_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary_start, offset_start, crc


def summary_intact(f: IO[bytes]) -> bool:
    """The summary of a finished file checks out against the footer's CRC (or the file
    has none, or no CRC): a flipped bit there renamed a channel, unsaid. Leaves the file
    at its start."""
    size = f.seek(0, os.SEEK_END)
    try:
        if size < len(MAGIC) * 2 + _FOOTER.size:
            return False
        footer_at = size - len(MAGIC) - _FOOTER.size
        f.seek(footer_at)
        opcode, _, start, _, crc = _FOOTER.unpack(f.read(_FOOTER.size))
        if opcode != Opcode.FOOTER:
            return False
        if start == 0 or crc == 0:
            return True  # no summary, or its writer computed no CRC
        if not len(MAGIC) <= start <= footer_at:
            return False
        f.seek(start)
        covered = footer_at + _FOOTER.size - 4 - start  # up to the CRC field itself
        value = 0
        while covered > 0:
            block = f.read(min(covered, 1 << 20))
            if not block:
                return False
            value = zlib.crc32(block, value)
            covered -= len(block)
        return bool(value == crc)
    finally:
        f.seek(0)


class Scanner:
    """The records of an MCAP file in file order, up to the first torn one.

    `records` yields the Header, Schemas, Channels, Messages, Metadata and Attachments
    (those inside a chunk once the whole chunk decoded and its CRC checked), and the
    Footer if the scan reaches it. Meanwhile `good_bytes` is the offset where the
    readable part ends (just past the last whole record); once the scan stops,
    `problem` says why it stopped short of a footer ("" if it reached one: `finished`).
    """

    def __init__(self, f: IO[bytes], size: int | None = None, skip_damaged: bool = False) -> None:
        """`skip_damaged`: a record whose framing holds but whose content does not (a
        chunk with a bad CRC: one flipped bit) is skipped, and the scan goes on to the
        next (`skipped` says where and why); else the scan stops there."""
        self._f = f
        self.size = f.seek(0, os.SEEK_END) if size is None else size
        f.seek(0)
        self.good_bytes = 0
        self.finished = False
        self.problem = ""
        self._skip = skip_damaged
        self.skipped: list[str] = []
        self.skipped_ranges: list[tuple[int, int]] = []
        """(start, end) byte offsets of each record skipped."""

    def records(self) -> Iterator[McapRecord]:
        f, size = self._f, self.size
        if f.read(len(MAGIC)) != MAGIC:
            self.problem = "no MCAP magic at its start"
            return
        pos = self.good_bytes = len(MAGIC)
        while True:
            head = f.read(_RECORD_HEAD.size)
            if not head:
                self.problem = "ends after a whole record, with no footer"
                return
            if len(head) < _RECORD_HEAD.size:
                self.problem = f"record cut short at byte {pos}"
                return
            opcode, length = _RECORD_HEAD.unpack(head)
            if opcode == 0 or opcode > 0x7F:  # 0 is reserved (e.g. a zero-filled tail)
                self.problem = f"no record at byte {pos} (opcode 0x{opcode:02x})"
                return
            if length > size - pos - _RECORD_HEAD.size:
                self.problem = f"record cut short at byte {pos}"
                return
            payload = f.read(length)
            if len(payload) < length:
                self.problem = f"record cut short at byte {pos}"
                return
            try:
                items = self._parse(opcode, payload)
            except Exception as exc:  # the framing held but the content does not
                why = f"unreadable record at byte {pos}: {type(exc).__name__}: {exc}"
                if not self._skip:
                    self.problem = why
                    return
                self.skipped.append(why)
                end = pos + _RECORD_HEAD.size + length
                self.skipped_ranges.append((pos, end))
                pos = self.good_bytes = end  # its framing is whole: the scan goes on
                continue
            pos += _RECORD_HEAD.size + length
            self.good_bytes = pos
            yield from items
            if items and isinstance(items[-1], Footer):
                self.finished = True
                return

    @staticmethod
    def _parse(opcode: int, payload: bytes) -> list[McapRecord]:
        read = _READERS.get(opcode)
        if read is None:
            return []
        stream = ReadDataStream(io.BytesIO(payload))
        record = read(stream, len(payload))  # EndOfFile if it claims more than its length
        if isinstance(record, Chunk):
            return breakup_chunk(record, validate_crc=True)
        return [record]


def _accept(topics: TopicFilter | None) -> TopicFilter:
    return topics if topics is not None else (lambda _: True)


@dataclass
class LogContents:
    """What `load` read of one file: every channel's topic with the number of its
    messages in the file, the messages of the channels asked for (log-time order), and
    how the file ended."""

    path: Path
    finished: bool
    topics: dict[str, int] = field(default_factory=dict)
    messages: list[tuple[str, int, bytes]] = field(default_factory=list)
    problem: str = ""
    """Why the file was scanned rather than read by its index ("" when it was)."""
    damaged: int = 0
    """Records skipped in the scan, unreadable (a chunk with a bad CRC)."""


def _scan(
    f: IO[bytes],
    topics: TopicFilter | None,
    contents: LogContents,
    known: dict[int, str] | None = None,
) -> list[tuple[str, int, bytes]]:
    """`known`: channel id -> topic from the summary of a finished file (a channel's
    record is written in the chunk of its first message: that chunk lost, the summary
    still says what its later messages are)."""
    accept = _accept(topics)
    channels: dict[int, tuple[str, bool]] = {
        cid: (topic, accept(topic)) for cid, topic in (known or {}).items()
    }
    found: list[tuple[str, int, bytes]] = []
    counts = contents.topics
    for topic, _ in channels.values():
        counts.setdefault(topic, 0)
    scanner = Scanner(f, skip_damaged=True)
    for record in scanner.records():
        if isinstance(record, Channel):
            if record.id not in channels:
                channels[record.id] = (record.topic, accept(record.topic))
                counts.setdefault(record.topic, 0)
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                continue  # its channel record was lost: nothing says what it is
            counts[channel[0]] += 1
            if channel[1]:
                found.append((channel[0], record.log_time, record.data))
    problems = []
    if scanner.skipped:
        # One flipped bit loses its chunk, not the rest of the file.
        contents.damaged = len(scanner.skipped)
        problems.append(f"{len(scanner.skipped)} damaged, skipped: {scanner.skipped[0]}")
    if not scanner.finished:
        problems.append(scanner.problem or "no footer")
    elif not has_footer(f):
        problems.append("cut short in its closing magic, after its footer")
    contents.problem = "; ".join(problems)
    contents.finished = scanner.finished
    found.sort(key=lambda m: m[1])  # stable: file order for equal times
    return found


def _report_default(message: str) -> None:
    logger.warning("%s", message)


def _unfinished_note(path: Path, contents: LogContents) -> str:
    read = sum(contents.topics.values())
    if contents.finished:
        return f"{path} is damaged ({contents.problem}); read {read} messages"
    what = "damaged and unfinished" if contents.damaged else "unfinished"
    return f"{path} is {what} ({contents.problem}); read {read} messages up to there"


def load(
    path: Path,
    topics: TopicFilter | None = None,
    *,
    report: Callable[[str], None] | None = None,
) -> LogContents:
    """Read one log whole: its channels and the messages of those `topics` accepts.

    LogFileError for a missing file or one that is not an MCAP. An unfinished file is
    scanned, and `report` (default: a warning on the ``seabotd.logread`` logger) told
    how far it could be read.
    """
    with open_log(path) as f:
        contents = LogContents(Path(path), finished=False)
        known: dict[int, str] = {}
        footer = has_footer(f)
        intact = footer and summary_intact(f)
        if footer and not intact:
            contents.problem = "its summary does not check out (CRC)"
        if intact:
            try:
                reader = SeekingReader(f, validate_crcs=True)
                summary = reader.get_summary()
                if summary is None:
                    raise ValueError("no summary")
                known = {cid: c.topic for cid, c in summary.channels.items()}
                counts = summary.statistics.channel_message_counts if summary.statistics else {}
                accept = _accept(topics)
                wanted = []
                for channel in summary.channels.values():
                    contents.topics[channel.topic] = counts.get(channel.id, 0)
                    if accept(channel.topic):
                        wanted.append(channel.topic)
                contents.messages = [
                    (channel.topic, message.log_time, message.data)
                    for _, channel, message in reader.iter_messages(
                        topics=wanted, log_time_order=True
                    )
                ]
                contents.finished = True
                return contents
            except Exception as exc:  # a damaged file fails in many ways
                # A damaged index or chunk (a bad CRC, a length or an opcode that lies:
                # KeyError, MemoryError, zstd's errors...): read it by scanning instead.
                contents.topics.clear()
                contents.problem = f"unreadable through its index ({type(exc).__name__}: {exc})"
                f.seek(0)
        problem = contents.problem
        contents.messages = _scan(f, topics, contents, known)
        if problem:
            contents.problem = f"{problem}; {contents.problem}"
    (report or _report_default)(_unfinished_note(path, contents))
    return contents


def read_raw(
    path: Path,
    topics: TopicFilter | None = None,
    *,
    report: Callable[[str], None] | None = None,
) -> Iterator[tuple[str, int, bytes]]:
    """Yield (topic, log_time_ns, JSON bytes) of the messages of a log, in log-time order.

    A finished file is streamed through its index (the channels `topics` rejects are
    not even decompressed where the index allows); an unfinished one is scanned first
    (see `load`).
    """
    with open_log(path) as f:
        summary = None
        if has_footer(f) and summary_intact(f):
            reader = SeekingReader(f, validate_crcs=True)
            try:
                summary = reader.get_summary()
            except Exception:  # a damaged file fails in many ways
                summary = None  # `load` scans it, and says so
        if summary is not None:
            accept = _accept(topics)
            wanted = [c.topic for c in summary.channels.values() if accept(c.topic)]
            last_ns, at_last = -1, 0
            try:
                for _, channel, message in reader.iter_messages(
                    topics=wanted, log_time_order=True
                ):
                    yield channel.topic, message.log_time, message.data
                    if message.log_time == last_ns:
                        at_last += 1
                    else:
                        last_ns, at_last = message.log_time, 1
            except Exception:  # a damaged chunk: read the rest by scanning, as `load`
                pass
            else:
                return
        else:
            last_ns, at_last = -1, 0
    # What was given cannot be taken back: the scan goes on after it (those of the
    # damaged chunk are lost, the rest given, in log-time order).
    for item in load(path, topics, report=report).messages:
        if item[1] < last_ns:
            continue
        if item[1] == last_ns and at_last:
            at_last -= 1
            continue
        yield item


def read_messages(
    path: Path,
    topics: TopicFilter | None = None,
    *,
    report: Callable[[str], None] | None = None,
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Yield (topic, log_time_ns, fields) of every message of an MCAP log, in log-time order.

    A finished file is read through its index; one whose writer never finished (crash,
    power cut, still being written) is scanned, and yields every whole chunk: see
    `load`. `topics` picks channels by topic (None: all).
    """
    for topic, log_time, data in read_raw(path, topics, report=report):
        yield topic, log_time, json.loads(data)
