"""The files of the MCAP log directory: their names, recovery after a crash, room.

**Names.** A run's log is a set of files ``<float_id>-<UTC start>-<part>.mcap``, e.g.
``seabot1-20191010T150600Z-0001.mcap`` then ``-0002`` after the first rotation: sorted
by name, runs come in the order they started and each run's files in order. A run
whose name is taken (two simulated runs from the same simulated epoch) gets ``_1``,
``_2``... after its UTC stamp. `run_files` finds every file of a run from any of them.

**Recovery.** A file whose writer never finished (a crash, kill -9, a power cut) has no
footer. `recover_directory`, run before the daemon starts a new log, rewrites every
readable message of each such file into a new, finished MCAP file (temp file, fsync,
``os.replace``: the file keeps its name and modification time, and at no moment is
there no file). Nothing unreadable is thrown away: bytes past the last whole record
that are not all zero are kept beside it, byte for byte, as ``<name>.torn``. A file in
use by a live writer (the recorder holds an exclusive `flock` on its file) is left alone;
so is one that is not an MCAP file at all. The whole pass is bounded in time.

**Room.** `enforce_dir_limit` removes the oldest log files (by modification time) until
the directory holds at most ``[recorder] max_dir_bytes``, never the file being written.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import glob
import logging
import math
import os
import re
import threading
import time
from collections.abc import Callable, Collection, Iterator
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import IO

from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from seabotd.immutable import immutable
from seabotd.logread import MAGIC, Scanner, has_footer

__all__ = [
    "RECOVERED_METADATA",
    "Recovery",
    "enforce_dir_limit",
    "in_use",
    "lock",
    "new_run_path",
    "part_path",
    "recover_directory",
    "recover_file",
    "run_files",
]

logger = logging.getLogger("seabotd.recorder")

PART_DIGITS = 4
_PART = re.compile(r"^(?P<run>.+)-(?P<part>\d{4,})\.mcap$")
RECOVERING_SUFFIX = ".recovering"
TORN_SUFFIX = ".torn"
DAMAGED_SUFFIX = ".damaged"
"""The raw records a recovery skipped (a chunk with a bad CRC), kept byte for byte."""
RECOVERED_METADATA = "seabotd.recovered"
"""The metadata record a recovered file carries: what was recovered, from what."""
RECOVERY_CHUNK_BYTES = 256 * 1024

try:
    _SEABOTD_VERSION = version("seabotd")
except PackageNotFoundError:  # running from a source tree that was never installed
    _SEABOTD_VERSION = "0+unknown"


# -- names -----------------------------------------------------------------------------


def new_run_path(log_dir: Path, float_id: str, when: datetime) -> Path:
    """The first file of a new run started at `when` (UTC): ``<float_id>-<stamp>-0001.mcap``,
    with ``_<k>`` after the stamp when a run of that name has files already."""
    stamp = when.astimezone(UTC).strftime("%Y%m%dT%H%M%SZ")
    stem = run = f"{float_id}-{stamp}"
    k = 0
    while _run_taken(log_dir, run):
        k += 1
        run = f"{stem}_{k}"
    return log_dir / f"{run}-{1:0{PART_DIGITS}d}.mcap"


def _run_taken(log_dir: Path, run: str) -> bool:
    pattern = f"{glob.escape(run)}-[0-9][0-9][0-9][0-9]*.mcap*"
    return any(_PART.match(p.name.split(".mcap")[0] + ".mcap") for p in log_dir.glob(pattern))


def part_path(first: Path, part: int) -> Path:
    """The file of part `part` (1: `first`) of the run whose first file is `first`.

    ``run-0001.mcap`` -> ``run-0002.mcap``...; a first file named otherwise
    (``x.mcap``) is followed by ``x-0002.mcap``...
    """
    if part < 1:
        raise ValueError("parts count from 1")
    if part == 1:
        return first
    m = _PART.match(first.name)
    if m is not None:
        n = int(m["part"]) + part - 1
        return first.with_name(f"{m['run']}-{n:0{PART_DIGITS}d}.mcap")
    return first.with_name(f"{first.stem}-{part:0{PART_DIGITS}d}.mcap")


def run_of(path: Path) -> str:
    """The run a log file is a part of (`<run>-0001.mcap` -> `<run>`), else its name."""
    m = _PART.match(Path(path).name)
    return m["run"] if m else Path(path).name


def run_files(path: Path) -> list[Path]:
    """Every existing file of the run `path` is a file of, in order."""
    m = _PART.match(path.name)
    if m is None:
        prefix, first = path.stem, [path] if path.exists() else []
    else:
        prefix, first = m["run"], []
    parts: list[tuple[int, Path]] = []
    for p in path.parent.glob(f"{glob.escape(prefix)}-*.mcap"):
        pm = _PART.match(p.name)
        if pm is not None and pm["run"] == prefix:
            parts.append((int(pm["part"]), p))
    return first + [p for _, p in sorted(parts)]


# -- who writes a file -----------------------------------------------------------------


def lock(f: IO[bytes]) -> None:
    """Mark `f` as being written (an exclusive flock, released when it is closed or the
    process dies): `in_use` sees it, and neither recovery nor clean-up touches it."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)


def in_use(path: Path) -> bool:
    """Another open file holds `lock` on `path` (a live recorder, here or elsewhere)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as exc:
        return exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES)
    finally:
        os.close(fd)  # releases the shared lock too
    return False


def _fsync_dir(directory: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


# -- recovery --------------------------------------------------------------------------


@immutable
class Recovery:
    """What `recover_file` did to one file."""

    path: Path
    messages: int
    bytes_before: int
    bytes_after: int
    torn_bytes: int
    """Bytes past the last whole record (a chunk cut mid-write, say)."""
    torn_path: Path | None
    """Where those bytes were kept (None: there were none, or all were zero)."""
    problem: str
    """Where and why the readable part ended."""
    last_log_time_ns: int | None
    damaged_records: int = 0
    """Records skipped on the way, unreadable (a flipped bit), the rest read past them."""
    damaged_path: Path | None = None
    """Where their bytes were kept."""


class _OutOfTime(Exception):
    pass


def _tail_has_data(f: IO[bytes], start: int, size: int) -> bool:
    f.seek(start)
    left = size - start
    while left > 0:
        block = f.read(min(left, 1 << 20))
        if not block:
            return False
        if block.count(0) != len(block):
            return True
        left -= len(block)
    return False


def _copy_tail(f: IO[bytes], start: int, size: int, out_path: Path) -> None:
    f.seek(start)
    with open(out_path, "xb") as out:
        left = size - start
        while left > 0:
            block = f.read(min(left, 1 << 20))
            if not block:
                break
            out.write(block)
            left -= len(block)
        out.flush()
        os.fsync(out.fileno())


def _free_name(path: Path) -> Path:
    candidate, k = path, 0
    while candidate.exists():
        k += 1
        candidate = path.with_name(f"{path.name}.{k}")
    return candidate


def _compression() -> CompressionType:
    import importlib.util

    if importlib.util.find_spec("zstandard") is not None:
        return CompressionType.ZSTD
    if importlib.util.find_spec("lz4") is not None:
        return CompressionType.LZ4
    return CompressionType.NONE


def recover_file(
    path: Path, deadline: float | None = None, clock: Callable[[], float] = time.monotonic
) -> Recovery | None:
    """Rewrite the readable part of the unfinished MCAP file `path` into a finished one
    of the same name (see the module's doc). None when there was nothing to do (it has a
    footer, it is in use, it is not an MCAP file) or the time ran out (`deadline`, on
    `clock`): then the file is left exactly as it was. OSError (a full disk) likewise
    leaves the file as it was, and is raised.
    """
    tmp = path.with_name(path.name + RECOVERING_SUFFIX)
    with open(path, "rb") as f:
        stat = os.fstat(f.fileno())
        if has_footer(f) or in_use(path):
            return None
        head = f.read(len(MAGIC))
        f.seek(0)
        if head != MAGIC:
            if MAGIC.startswith(head) and stat.st_size < len(MAGIC):
                # Created, then the process died before its header reached the disk.
                path.unlink()
                logger.warning("%s: empty log of a crashed run removed", path)
            else:
                logger.warning("%s: not an MCAP file: left as it is", path)
            return None
        # A damaged record in the middle (one flipped bit) is skipped and the scan goes
        # on: stopping there threw away every chunk after it, which the log tools read.
        scanner = Scanner(f, stat.st_size, skip_damaged=True)
        try:
            with open(tmp, "wb") as out:
                rw = _rewrite(scanner, out, deadline, clock)
                torn = stat.st_size - scanner.good_bytes
                torn_path = damaged_path = None
                if torn > 0 and _tail_has_data(f, scanner.good_bytes, stat.st_size):
                    torn_path = _free_name(path.with_name(path.name + TORN_SUFFIX))
                if scanner.skipped_ranges:
                    damaged_path = _free_name(path.with_name(path.name + DAMAGED_SUFFIX))
                _finish(rw, scanner, torn, torn_path, stat.st_size)
            if torn_path is not None:
                # The torn bytes live in the original only: kept before it is replaced.
                _copy_tail(f, scanner.good_bytes, stat.st_size, torn_path)
                os.utime(torn_path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
            if damaged_path is not None:
                _copy_ranges(f, scanner.skipped_ranges, damaged_path)
                os.utime(damaged_path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
            os.utime(tmp, ns=(stat.st_atime_ns, stat.st_mtime_ns))  # its place in the order
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise
    _fsync_dir(path.parent)
    messages, last = rw.messages, rw.last
    result = Recovery(
        path=path,
        messages=messages,
        bytes_before=stat.st_size,
        bytes_after=path.stat().st_size,
        torn_bytes=torn,
        torn_path=torn_path,
        problem=scanner.problem,
        last_log_time_ns=last,
        damaged_records=len(scanner.skipped_ranges),
        damaged_path=damaged_path,
    )
    kept = f", kept in {torn_path.name}" if torn_path is not None else ""
    if damaged_path is not None:
        kept += (
            f"; {len(scanner.skipped_ranges)} damaged records skipped, kept in "
            f"{damaged_path.name}: {scanner.skipped[0]}"
        )
    last_utc = "" if last is None else f" up to {_utc(last)}"
    logger.warning(
        "recovered %s, left unfinished by a crash: %d messages%s (%s; %d bytes unreadable%s)",
        path.name,
        messages,
        last_utc,
        scanner.problem,
        torn,
        kept,
    )
    return result


def _copy_ranges(f: IO[bytes], ranges: list[tuple[int, int]], out_path: Path) -> None:
    with open(out_path, "xb") as out:
        for start, end in ranges:
            f.seek(start)
            out.write(f.read(end - start))
        out.flush()
        os.fsync(out.fileno())


def _utc(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns / 1e9, UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class _Rewriter:
    """Writes the records of a scan into a new file, with ids of its own."""

    def __init__(self, out: IO[bytes]) -> None:
        self.out = out
        self.writer = Writer(out, chunk_size=RECOVERY_CHUNK_BYTES, compression=_compression())
        self.started = False
        self.schemas: dict[int, int] = {0: 0}
        self.channels: dict[int, int] = {}
        self.messages = 0
        self.last: int | None = None

    def start(self, profile: str = "", library: str = "") -> None:
        if self.started:
            return
        self.started = True
        note = f"seabotd/{_SEABOTD_VERSION} {LIBRARY_IDENTIFIER} (recovered"
        self.writer.start(profile=profile, library=f"{note} from {library or '?'})")


def _rewrite(
    scanner: Scanner, out: IO[bytes], deadline: float | None, clock: Callable[[], float]
) -> _Rewriter:
    rw = _Rewriter(out)
    writer = rw.writer
    for record in scanner.records():
        if deadline is not None and clock() > deadline:
            raise _OutOfTime
        if isinstance(record, Header):
            rw.start(record.profile, record.library)
            continue
        rw.start()
        if isinstance(record, Schema):
            if record.id not in rw.schemas:
                rw.schemas[record.id] = writer.register_schema(
                    record.name, record.encoding, record.data
                )
        elif isinstance(record, Channel):
            if record.id not in rw.channels and record.schema_id in rw.schemas:
                rw.channels[record.id] = writer.register_channel(
                    record.topic,
                    record.message_encoding,
                    rw.schemas[record.schema_id],
                    record.metadata,
                )
        elif isinstance(record, Message):
            channel = rw.channels.get(record.channel_id)
            if channel is None:
                continue  # its channel record was lost: nothing says what it is
            writer.add_message(
                channel, record.log_time, record.data, record.publish_time, record.sequence
            )
            rw.messages += 1
            rw.last = record.log_time if rw.last is None else max(rw.last, record.log_time)
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, record.metadata)
        elif isinstance(record, Attachment):
            writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
        elif isinstance(record, Footer):
            break
    rw.start()
    return rw


def _finish(rw: _Rewriter, scanner: Scanner, torn: int, torn_path: Path | None, size: int) -> None:
    rw.writer.add_metadata(
        RECOVERED_METADATA,
        {
            "source_bytes": str(size),
            "readable_bytes": str(scanner.good_bytes),
            "messages": str(rw.messages),
            "problem": scanner.problem,
            "torn_bytes": str(torn),
            "torn_file": torn_path.name if torn_path is not None else "",
            "damaged_records": str(len(scanner.skipped_ranges)),
            "recovered_at": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        },
    )
    rw.writer.finish()  # type: ignore[no-untyped-call]
    rw.out.flush()
    os.fsync(rw.out.fileno())


def _candidates(log_dir: Path) -> Iterator[Path]:
    """Unfinished-looking .mcap files of `log_dir`, newest first."""
    files = []
    for p in log_dir.glob("*.mcap"):
        try:
            st = p.stat()
        except OSError:
            continue
        if p.is_file():
            files.append((st.st_mtime_ns, p.name, p))
    for _, _, p in sorted(files, reverse=True):
        yield p


_GIVEN_UP: set[tuple[str, int]] = set()
"""(file, size) of the unfinished logs whose recovery ran out of its budget in this
process: not tried again at every run (each try would cost the whole budget), only at
the next start."""


def recover_directory(
    log_dir: Path,
    budget_s: float = 30.0,
    clock: Callable[[], float] = time.monotonic,
    stop: threading.Event | None = None,
) -> list[Recovery]:
    """Recover every unfinished MCAP file of `log_dir`, newest first, for at most
    `budget_s` (a file not done by then is left as it is, for the next start), and
    until `stop` is set (the daemon stops: the file under way is left as it was, the
    others for the next start; a SIGTERM waited for eight files, 22 s). Never raises
    for a file: each problem is logged, and the file left as it was."""
    if not log_dir.is_dir():
        return []
    deadline = clock() + budget_s
    if stop is not None:
        timer = clock

        def clock() -> float:
            return math.inf if stop.is_set() else timer()

    for stale in log_dir.glob(f"*.mcap{RECOVERING_SUFFIX}"):
        # A recovery cut short: the original is still there, whole (os.replace is atomic).
        with contextlib.suppress(OSError):
            stale.unlink()
    done: list[Recovery] = []
    for path in _candidates(log_dir):
        try:
            with open(path, "rb") as f:
                if has_footer(f):
                    continue
            key = (str(path.resolve()), path.stat().st_size)
        except OSError:
            continue
        if key in _GIVEN_UP:
            continue  # ran out of its budget once in this process: not again, every run
        if clock() > deadline:
            logger.warning(
                "%s is unfinished but recovery ran out of its %g s: left for the next start",
                path.name,
                budget_s,
            )
            continue
        try:
            result = recover_file(path, deadline, clock)
        except _OutOfTime:
            _GIVEN_UP.add(key)
            logger.warning(
                "%s: recovery stopped after %g s: left as it is, for the next start",
                path.name,
                budget_s,
            )
        except OSError as exc:
            logger.error("%s: cannot recover it (%s): left as it is", path.name, exc)
        except Exception as exc:  # a bug must not keep the float from diving
            logger.error(
                "%s: recovery failed (%s: %s): left as it is", path.name, type(exc).__name__, exc
            )
        else:
            if result is not None:
                done.append(result)
    return done


# -- room ------------------------------------------------------------------------------


def _log_file(name: str) -> bool:
    return name.endswith(".mcap") or name.endswith(".mcap" + TORN_SUFFIX)


def enforce_dir_limit(log_dir: Path, max_bytes: int, keep: Collection[Path] = ()) -> list[Path]:
    """Remove the oldest log files of `log_dir` (``*.mcap``, ``*.mcap.torn``, by
    modification time) until it holds at most `max_bytes` of them; never one of `keep`
    nor one `in_use`. 0: no limit. Returns what was removed; never raises."""
    if max_bytes <= 0:
        return []
    kept = {os.path.realpath(p) for p in keep}
    files: list[tuple[int, str, Path, int]] = []
    try:
        entries = list(os.scandir(log_dir))
    except OSError as exc:
        logger.error("cannot list the log directory %s: %s", log_dir, exc)
        return []
    total = 0
    for entry in entries:
        if not _log_file(entry.name):
            continue
        try:
            if not entry.is_file(follow_symlinks=False):
                continue
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        total += st.st_size
        files.append((st.st_mtime_ns, entry.name, Path(entry.path), st.st_size))
    removed: list[Path] = []
    if total <= max_bytes:
        return removed
    for _, _, path, size in sorted(files):
        if total <= max_bytes:
            break
        if os.path.realpath(path) in kept or in_use(path):
            continue
        try:
            path.unlink()
        except OSError as exc:
            logger.error("cannot remove the old log %s: %s", path, exc)
            continue
        total -= size
        removed.append(path)
        logger.warning(
            "removed the old log %s (%.1f MiB): the log directory holds more than "
            "[recorder] max_dir_bytes = %d",
            path.name,
            size / 2**20,
            max_bytes,
        )
    return removed
