"""The byte-stream seam between serial drivers (GNSS, later Iridium) and the world.

`ByteStream` is the whole contract a serial driver sees. On the float it is
`SerialStream` (a UART through pyserial-asyncio-fast); in simulation an emulator that
produces the device's bytes (`seabotd.sim.gnss.GnssEmulator`). Callers bound every wait
with `asyncio.timeout`; a stream raises `DeviceIOError` when the port fails.

Why pyserial-asyncio-fast rather than pyserial-asyncio: it is the maintained fork
(home-assistant-libs; pyserial-asyncio's last release, 0.6, is from 2021) with the same
API (`open_serial_connection(url=..., baudrate=...)` gives an asyncio StreamReader and
StreamWriter), it opens the port in an executor instead of blocking the loop and writes
at once instead of on the next loop iteration, and on POSIX it waits on the file
descriptor with `loop.add_reader`, so a pseudo-terminal works like a UART: the tests
drive `SerialStream` through `os.openpty()`.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
from typing import Protocol

from seabotd.errors import DeviceIOError


class ByteStream(Protocol):
    """A bidirectional byte stream. Raises `DeviceIOError` when the device fails."""

    async def receive(self, max_bytes: int = 4096) -> bytes:
        """Wait for at least one byte and return up to `max_bytes`; b'' only at end of stream."""
        ...

    async def send(self, data: bytes) -> None:
        """Queue `data` for the device and wait until the transport accepted it."""
        ...

    async def close(self) -> None:
        """Release the device; a later `receive` returns b''."""
        ...


_REASONS = {
    errno.ENOENT: "no such device",
    errno.ENODEV: "no such device",
    errno.ENXIO: "no such device",
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.EBUSY: "device busy",
    errno.EIO: "I/O error",
    errno.EISDIR: "a directory, not a serial port",
    errno.ENOTTY: "not a serial port",
}


def _reason(exc: BaseException) -> str:
    """A short, one-line reason for an OSError or pyserial's SerialException (an OSError)."""
    code = getattr(exc, "errno", None)
    if isinstance(code, int) and code in _REASONS:
        return _REASONS[code]
    text = " ".join(str(exc).split()) or type(exc).__name__
    if "returned no data" in text:
        return "device disconnected (readable but no data)"
    if "Inappropriate ioctl" in text:  # pyserial wraps termios' ENOTTY in its own text
        return "not a serial port"
    return text


class SerialStream:
    """A serial port as a `ByteStream`; made by `open_serial`."""

    __slots__ = ("_closed", "_label", "_port", "_reader", "_writer")

    def __init__(
        self,
        reader: asyncio.StreamReader,
        writer: asyncio.StreamWriter,
        port: str,
        label: str = "GNSS",
    ) -> None:
        self._reader = reader
        self._writer = writer
        self._port = port
        self._label = label
        self._closed = False

    @property
    def port(self) -> str:
        return self._port

    def _error(self, exc: BaseException) -> DeviceIOError:
        return DeviceIOError(f"{self._label} port {self._port}: {_reason(exc)}")

    async def receive(self, max_bytes: int = 4096) -> bytes:
        if self._closed:
            return b""
        try:
            return await self._reader.read(max_bytes)
        except OSError as exc:
            raise self._error(exc) from exc

    async def send(self, data: bytes) -> None:
        if self._closed:
            raise DeviceIOError(f"{self._label} port {self._port}: closed")
        try:
            self._writer.write(data)
            await self._writer.drain()
        except OSError as exc:
            raise self._error(exc) from exc

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.close()
        with contextlib.suppress(OSError):
            await self._writer.wait_closed()


async def open_serial(port: str, baud: int, label: str = "GNSS") -> SerialStream:
    """Open `port` at `baud` 8N1. Raises `DeviceIOError` naming the port ("GNSS port
    /dev/ttyUSB9: no such device"); pyserial is imported here, so the simulator runs
    without it."""
    import serial_asyncio_fast

    try:
        reader, writer = await serial_asyncio_fast.open_serial_connection(url=port, baudrate=baud)
    except (OSError, ValueError) as exc:
        raise DeviceIOError(f"{label} port {port}: {_reason(exc)}") from exc
    return SerialStream(reader, writer, port, label)
