"""Finding records in an MCAP file's bytes, for the tests that damage one."""

from __future__ import annotations

import struct

CHUNK = 0x06


def nth_chunk(data: bytes | bytearray, n: int) -> tuple[int, int]:
    """Offset and record length of the `n`-th chunk record (1 is the first)."""
    pos, seen = 8, 0
    while True:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == CHUNK:
            seen += 1
            if seen == n:
                return pos, length
        pos += 9 + length
