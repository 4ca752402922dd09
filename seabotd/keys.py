"""Per-float secret keys: the file that authenticates commands (Zenoh) and MT messages.

A key file holds the key as hexadecimal text (whitespace anywhere, lines starting with
`#` ignored), 16 to 64 bytes, e.g. written by ``seabotd shore keygen FILE``. The float and the
shore hold the same file; nobody without it can command the float.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from seabotd.errors import SeabotError
from seabotd.files import read_capped

MIN_KEY_BYTES = 16
MAX_KEY_BYTES = 64
KEY_BYTES = 32
MAX_KEY_FILE_BYTES = 4096


class KeyFileError(SeabotError):
    """A key file is missing, unreadable or does not hold a key."""


def parse_key(text: bytes | str, source: str = "key") -> bytes:
    """The key in the contents of a key file: hex digits (`MIN_KEY_BYTES` to
    `MAX_KEY_BYTES` bytes), whitespace anywhere, lines starting with `#` ignored.
    KeyFileError with a one-line message otherwise."""
    if isinstance(text, bytes):
        try:
            text = text.decode("ascii")
        except UnicodeDecodeError:
            raise KeyFileError(f"{source}: not a text file of hex digits") from None
    lines = text.splitlines()
    digits = "".join("".join(line.split()) for line in lines if not line.lstrip().startswith("#"))
    if not digits:
        raise KeyFileError(f"{source}: no key in it (hex digits expected)")
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        odd = len(digits) % 2 and all(c in "0123456789abcdefABCDEF" for c in digits)
        problem = "an odd number of hex digits" if odd else "not hex digits"
        raise KeyFileError(f"{source}: {problem}") from None
    if len(key) < MIN_KEY_BYTES:
        raise KeyFileError(
            f"{source}: a {len(key)}-byte key is too short: at least {MIN_KEY_BYTES} bytes "
            f"({2 * MIN_KEY_BYTES} hex digits)"
        )
    if len(key) > MAX_KEY_BYTES:
        raise KeyFileError(f"{source}: a {len(key)}-byte key, more than {MAX_KEY_BYTES} bytes")
    return key


def load_key(path: Path) -> bytes:
    """Read a key file; raises KeyFileError naming the file and the reason."""
    # Regular files only: a FIFO nobody writes would hang the daemon or the shore tool.
    raw = read_capped(path, MAX_KEY_FILE_BYTES, "a key file", KeyFileError, regular_only=True)
    return parse_key(raw, str(path))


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
