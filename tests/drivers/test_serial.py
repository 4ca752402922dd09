"""`SerialStream` over pyserial-asyncio-fast, against a pseudo-terminal."""

from __future__ import annotations

import asyncio
import contextlib
import os
import tty
from collections.abc import Iterator
from pathlib import Path

import pytest

from seabotd.drivers.serial import ByteStream, SerialStream, open_serial
from seabotd.errors import DeviceIOError


@pytest.fixture
def pty() -> Iterator[tuple[int, str]]:
    """(master fd, slave device path); the slave stays open so closing a stream is not a hangup."""
    master, slave = os.openpty()
    tty.setraw(master)
    os.set_blocking(master, False)
    try:
        yield master, os.ttyname(slave)
    finally:
        for fd in (master, slave):
            with contextlib.suppress(OSError):  # a test may have closed the master
                os.close(fd)


async def read_master(master: int, n: int, timeout_s: float = 2.0) -> bytes:
    got = b""
    async with asyncio.timeout(timeout_s):
        while len(got) < n:
            try:
                got += os.read(master, 4096)
            except BlockingIOError:
                await asyncio.sleep(0.005)
    return got


async def receive_exactly(stream: ByteStream, n: int, timeout_s: float = 2.0) -> bytes:
    got = b""
    async with asyncio.timeout(timeout_s):
        while len(got) < n:
            chunk = await stream.receive(64)
            assert chunk, "unexpected end of stream"
            assert len(chunk) <= 64
            got += chunk
    return got


async def test_bytes_flow_both_ways(pty: tuple[int, str]) -> None:
    master, port = pty
    stream = await open_serial(port, 9600)
    assert isinstance(stream, SerialStream) and stream.port == port
    try:
        payload = bytes(range(256)) * 4  # raw mode: every byte value, no CR/LF mangling
        os.write(master, payload)
        assert await receive_exactly(stream, len(payload)) == payload
        await stream.send(b"$PUBX,40,GSV,0,0,0,0*59\r\n")
        assert await read_master(master, 25) == b"$PUBX,40,GSV,0,0,0,0*59\r\n"
        # receive waits for data: bounded by the caller's timeout
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(0.05):
                await stream.receive()
    finally:
        await stream.close()


async def test_close_makes_receive_return_end_of_stream(pty: tuple[int, str]) -> None:
    _, port = pty
    stream = await open_serial(port, 115200)
    await stream.close()
    await stream.close()  # idempotent
    assert await stream.receive() == b""
    with pytest.raises(DeviceIOError, match="closed"):
        await stream.send(b"x")


async def test_a_missing_port_is_a_device_io_error_naming_it() -> None:
    with pytest.raises(DeviceIOError) as info:
        await open_serial("/dev/ttyUSB9-seabot-test", 9600)
    assert str(info.value) == "GNSS port /dev/ttyUSB9-seabot-test: no such device"
    with pytest.raises(DeviceIOError, match=r"^Iridium port /nonexistent/tty: no such device$"):
        await open_serial("/nonexistent/tty", 19200, label="Iridium")


async def test_a_hangup_is_a_device_io_error(pty: tuple[int, str]) -> None:
    master, port = pty
    stream = await open_serial(port, 9600)
    try:
        os.write(master, b"abc")
        assert await receive_exactly(stream, 3) == b"abc"
        os.close(master)  # the far end goes away: the slave reads EIO
        with pytest.raises(DeviceIOError, match=f"^GNSS port {port}: "):
            async with asyncio.timeout(2.0):
                while await stream.receive():
                    pass
    finally:
        await stream.close()


@pytest.mark.parametrize(
    ("port", "why"),
    [
        ("dir", "a directory, not a serial port"),
        ("file", "not a serial port"),
        ("/dev/null", "not a serial port"),
    ],
)
async def test_a_port_that_is_no_serial_port_is_named_in_a_few_words(
    tmp_path: Path, port: str, why: str
) -> None:
    """It read "[Errno 21] could not open port /tmp: [Errno 21] Is a directory"."""
    if port == "dir":
        port = str(tmp_path)
    elif port == "file":
        (tmp_path / "f").write_text("x")
        port = str(tmp_path / "f")
    with pytest.raises(DeviceIOError) as info:
        await open_serial(port, 9600)
    assert str(info.value) == f"GNSS port {port}: {why}"
