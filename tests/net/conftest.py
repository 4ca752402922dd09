"""The `shore` fixture: a router, floats and a client session on 127.0.0.1."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.net.test_zenoh_e2e import Shore


@pytest.fixture
def shore(tmp_path: Path) -> Iterator[Shore]:
    s = Shore(tmp_path)
    try:
        yield s
    finally:
        s.close()
