"""Reading the small files a user hands seabotd (configuration, missions, keys, messages)."""

from __future__ import annotations

from pathlib import Path


def size_text(n: int) -> str:
    """`1024 KiB` for a whole number of KiB, else `300 bytes`."""
    return f"{n // 1024} KiB" if n >= 1024 and n % 1024 == 0 else f"{n} bytes"


def read_capped(path: Path, limit: int, what: str, error: type[Exception]) -> bytes:
    """At most `limit` bytes of `path`, else `error` with one line naming the file: it is
    missing, a directory, unreadable, or larger (an endless file such as /dev/zero is
    refused after reading one byte more than `limit`). `what` names what it should be,
    e.g. "a key file"."""
    try:
        with path.open("rb") as f:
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
