"""Per-float secret keys: the file that authenticates commands (Zenoh) and MT messages.

A key file holds the key as hexadecimal text on one line (whitespace ignored), at least
`MIN_KEY_BYTES` bytes, e.g. written by ``seabotd shore keygen FILE``. The float and the
shore hold the same file; nobody without it can command the float.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from seabotd.errors import SeabotError

MIN_KEY_BYTES = 16
KEY_BYTES = 32
MAX_KEY_FILE_BYTES = 4096


class KeyFileError(SeabotError):
    """A key file is missing, unreadable or does not hold a key."""


def parse_key(text: str, source: str = "key") -> bytes:
    """The key held by a key file's text; raises KeyFileError with the reason."""
    digits = "".join(text.split())
    if not digits:
        raise KeyFileError(f"{source}: empty (expected the key as hexadecimal text)")
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        raise KeyFileError(
            f"{source}: not hexadecimal text (expected e.g. 64 hex digits)"
        ) from None
    if len(key) < MIN_KEY_BYTES:
        raise KeyFileError(
            f"{source}: a key of {len(key)} bytes is too short (at least {MIN_KEY_BYTES})"
        )
    return key


def load_key(path: Path) -> bytes:
    """Read a key file; raises KeyFileError naming the file and the reason."""
    try:
        with path.open("rb") as f:
            raw = f.read(MAX_KEY_FILE_BYTES + 1)
    except FileNotFoundError:
        raise KeyFileError(f"{path}: no such key file") from None
    except IsADirectoryError:
        raise KeyFileError(f"{path}: is a directory, not a key file") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read the key file: {exc.strerror or exc}") from None
    if len(raw) > MAX_KEY_FILE_BYTES:
        raise KeyFileError(f"{path}: over {MAX_KEY_FILE_BYTES} bytes: not a key file")
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise KeyFileError(f"{path}: not text (expected the key as hexadecimal text)") from None
    return parse_key(text, str(path))


def world_readable(path: Path) -> bool:
    """True when others than the owner and group may read the key file."""
    try:
        return bool(path.stat().st_mode & stat.S_IROTH)
    except OSError:
        return False


def write_new_key(path: Path) -> bytes:
    """Create `path` (mode 0600, never overwriting) holding a fresh random key."""
    key = secrets.token_bytes(KEY_BYTES)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{path}: exists already (a key is never overwritten)") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot create the key file: {exc.strerror or exc}") from None
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    return key
