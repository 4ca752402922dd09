"""Reading the small files a user hands seabotd (configuration, missions, keys, messages),
and writing small files whole (`write_atomic`)."""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path


def size_text(n: int) -> str:
    """`1024 KiB` for a whole number of KiB, else `300 bytes`."""
    return f"{n // 1024} KiB" if n >= 1024 and n % 1024 == 0 else f"{n} bytes"


def read_capped(
    path: Path, limit: int, what: str, error: type[Exception], regular_only: bool = False
) -> bytes:
    """At most `limit` bytes of `path`, else `error` with one line naming the file: it is
    missing, a directory, unreadable, or larger (an endless file such as /dev/zero is
    refused after reading one byte more than `limit`). `what` names what it should be,
    e.g. "a key file". `regular_only`: anything but a regular file (a FIFO, a device) is
    refused, and opening never waits (a FIFO nobody writes would block for ever: what the
    daemon reads unattended, the spool, must never hang on it)."""
    try:
        if regular_only:
            fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                os.close(fd)
                raise error(f"{path}: not a regular file, not {what}")
            os.set_blocking(fd, True)
            f = os.fdopen(fd, "rb")
        else:
            f = path.open("rb")
        with f:
            data = f.read(limit + 1)
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: a directory, not {what}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise error(f"{path}: larger than {size_text(limit)}: not {what}")
    return data


def write_atomic(
    path: Path, data: str | bytes, *, public: bool = False, sync_dir: bool = False
) -> None:
    """`data` into `path` whole or not at all: written to a temporary dotfile beside it
    (unique: two writers never share one), synced, then renamed over it, so that a
    crash leaves the old file or the new one, never half of one, and readers that skip
    dotfiles never see the temporary. `public`: readable as a file the process creates
    normally is (0666 less the umask) instead of the temporary's 0600. `sync_dir`: the
    directory is synced after the rename too (the new name survives a power cut).
    OSError as raised, the temporary removed."""
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        if public:
            os.fchmod(fd, 0o666 & ~process_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if sync_dir:
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def process_umask() -> int:
    """The process's umask, read without changing it (`os.umask` sets it to read it,
    which another thread could see)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022
