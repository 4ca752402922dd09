"""Key files: one format for Zenoh commands and Iridium MT messages."""

from __future__ import annotations

from pathlib import Path

import pytest

from seabotd.keys import KeyFileError, load_key, parse_key, write_new_key

KEY = bytes(range(16))


def test_a_key_file_of_hex() -> None:
    text = b"# float seabot1\n0001020304050607\n  08090a0b 0c0d0e0f\n"
    assert parse_key(text, "k") == KEY
    assert parse_key(KEY.hex().upper().encode()) == KEY
    assert parse_key(bytes(64).hex().encode()) == bytes(64)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (b"", "no key"),
        (b"# only a comment\n", "no key"),
        (bytes(15).hex().encode(), "15-byte key is too short: at least 16 bytes"),
        (bytes(65).hex().encode(), "more than 64"),
        (KEY.hex().encode() + b"0", "odd number"),
        (b"zz" * 16, "not hex"),
        (bytes(range(200, 232)), "not a text file"),
    ],
)
def test_bad_key_files_are_refused(text: bytes, match: str) -> None:
    with pytest.raises(KeyFileError, match=match) as info:
        parse_key(text, "float.key")
    assert str(info.value).startswith("float.key: ")


def test_a_new_key_file_is_private_and_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "float.key"
    key = write_new_key(path)
    assert load_key(path) == key and len(key) == 32
    assert path.stat().st_mode & 0o077 == 0
    with pytest.raises(KeyFileError, match="exists already"):
        write_new_key(path)
    assert load_key(path) == key


@pytest.mark.parametrize("name", ["missing.key", "dir"])
def test_a_key_file_that_cannot_be_read_is_one_line(tmp_path: Path, name: str) -> None:
    (tmp_path / "dir").mkdir()
    with pytest.raises(KeyFileError, match=f"^{tmp_path / name}: "):
        load_key(tmp_path / name)
