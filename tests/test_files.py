"""Small files read with a cap, and written whole (`seabotd.files`)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from seabotd.files import process_umask, read_capped, write_atomic


class Refused(Exception):
    pass


def test_write_atomic_replaces_the_file_whole_and_leaves_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "answer.json"
    path.write_text("old")
    write_atomic(path, "new é")
    write_atomic(tmp_path / "raw", b"\x00\xff")
    assert path.read_text(encoding="utf-8") == "new é"
    assert (tmp_path / "raw").read_bytes() == b"\x00\xff"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["answer.json", "raw"]
    # Private by default (mkstemp's 0600), as a created file when public.
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    write_atomic(path, "shared", public=True, sync_dir=True)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~process_umask()


def test_a_failed_write_keeps_the_old_file_and_removes_the_temporary(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    path.write_text("old")
    (tmp_path / "dir").mkdir()
    with pytest.raises(OSError):
        write_atomic(tmp_path / "dir", "cannot replace a directory")
    with pytest.raises(TypeError):
        write_atomic(path, 42)  # type: ignore[arg-type]
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "state.json"]


def test_the_umask_is_read_without_changing_it() -> None:
    before = os.umask(0o027)
    try:
        assert process_umask() == 0o027
        assert os.umask(0o027) == 0o027
    finally:
        os.umask(before)


def test_read_capped_refuses_what_is_not_a_small_regular_file(tmp_path: Path) -> None:
    small = tmp_path / "key"
    small.write_bytes(b"x" * 10)
    assert read_capped(small, 10, "a key file", Refused) == b"x" * 10
    with pytest.raises(Refused, match=r"larger than 9 bytes: not a key file$"):
        read_capped(small, 9, "a key file", Refused)
    with pytest.raises(Refused, match=r"no such file$"):
        read_capped(tmp_path / "none", 10, "a key file", Refused)
    with pytest.raises(Refused, match=r"a directory, not a key file$"):
        read_capped(tmp_path, 10, "a key file", Refused)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)  # nobody writes: opening it blocking would wait for ever
    with pytest.raises(Refused, match=r"not a regular file, not a key file$"):
        read_capped(fifo, 10, "a key file", Refused, regular_only=True)
