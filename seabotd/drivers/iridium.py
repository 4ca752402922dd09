"""Iridium 9602/9603 SBD modem: AT commands over a `ByteStream`, power through a `GpioLine`.

The protocol as the modem speaks it at 19200 baud 8N1: a command is ASCII ending in CR;
each reply line ends in CR LF (the modem frames them as CR LF text CR LF; empty lines are
skipped) and a reply ends with `OK` or `ERROR`. The modem boots with echo on: `init()`
sends `ATE0`, and every reader skips the echo of its own command anyway.

- `AT+SBDWB=<n>` (1..340 bytes) answers `READY`; then the payload and its 2-byte checksum
  (the low 16 bits of the byte sum, high byte first); then a result line (`0` written,
  `1` payload not received within 60 s, `2` bad checksum, `3` bad size) and `OK`.
- `AT+SBDIX` (`AT+SBDIXA` to answer a ring alert) runs a session with the gateway, which
  can take tens of seconds: `+SBDIX: <MO status>, <MOMSN>, <MT status>, <MTMSN>,
  <MT length>, <MT queued>`, then `OK` (`SbdixResult`).
- `AT+SBDRB` answers raw binary: 2-byte length (big-endian), the MT payload, its 2-byte
  checksum, then `OK` (with or without CR LF before it).
- `AT+SBDD0` clears the MO buffer (a successful session does not): `0`, `OK`.
- `AT+CSQ` (`AT+CSQF`, fast): `+CSQ:<0-5>`, `OK`.
- `AT+SBDMTA=1` enables ring alerts: `SBDRING`, unsolicited, on a line boundary, even
  between the lines of another reply. Every reader removes it and remembers it
  (`ring_pending`, `take_ring()`), so the session answers with `AT+SBDIXA`.

Every command is bounded by a timeout (`timeout_s`, `sbdix_timeout_s` for SBDIX); its
expiry is a `ModemTimeout` naming the command. A modem that stops answering is
power-cycled through its GPIO line (`power_cycle`: off for `POWER_OFF_S`, more than the
2 s the modem needs to reset, then on and polled with `AT` until it answers). Nothing
here raises anything but `DeviceError`s (`IridiumError` and its subclasses, or the
stream's and the line's `DeviceIOError`).
"""

from __future__ import annotations

import asyncio
import logging

from seabotd.drivers.gpio import GpioLine
from seabotd.drivers.serial import ByteStream
from seabotd.errors import DeviceError, DeviceIOError, DeviceTimeout, ProtocolError
from seabotd.iridium.at import (
    MO_MAX_BYTES,
    MT_MAX_BYTES,
    RING,
    WRITE_RESULTS,
    SbdixResult,
    parse_csq,
    parse_sbdix,
    sbd_checksum,
)

COMMAND_TIMEOUT_S = 5.0
SBDIX_TIMEOUT_S = 90.0
BOOT_TIMEOUT_S = 10.0
"""How long `wait_ready` polls a modem just powered on (it answers after about 1 s)."""
BOOT_POLL_S = 0.5
"""How long each `AT` of `wait_ready` waits for its `OK`."""
POWER_OFF_S = 2.5
"""A power cycle keeps the modem off this long: it needs more than 2 s to reset."""
_MAX_BUFFER = 4096
"""Bytes kept without a line end before the reader drops them (garbage on the line)."""

_log = logging.getLogger("seabotd.iridium")


class IridiumError(DeviceError):
    """The modem could not do what it was asked."""


class ModemTimeout(IridiumError, DeviceTimeout):
    """The modem did not finish answering `command` within `timeout_s`."""

    def __init__(self, label: str, command: str, timeout_s: float) -> None:
        super().__init__(f"{label}: {command}: no answer within {timeout_s:g} s")
        self.command = command
        self.timeout_s = timeout_s


class ModemCommandError(IridiumError, ProtocolError):
    """The modem answered `ERROR`, or something its protocol does not allow."""

    def __init__(self, label: str, command: str, what: str) -> None:
        super().__init__(f"{label}: {command}: {what}")
        self.command = command


class SbdWriteError(IridiumError, ProtocolError):
    """`AT+SBDWB` did not store the MO message: `code` 1 timeout, 2 checksum, 3 size."""

    def __init__(self, label: str, code: int) -> None:
        what = WRITE_RESULTS.get(code, "unknown result")
        super().__init__(f"{label}: AT+SBDWB: result {code} ({what})")
        self.code = code


class CorruptMtError(IridiumError, ProtocolError):
    """`AT+SBDRB` gave a frame whose length or checksum is wrong."""


def _printable(data: bytes | bytearray) -> str:
    return data.decode("ascii", "backslashreplace")


class IridiumModem:
    """An Iridium SBD modem on `stream`. One command at a time (the caller serialises)."""

    def __init__(
        self,
        stream: ByteStream,
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        sbdix_timeout_s: float = SBDIX_TIMEOUT_S,
        label: str = "Iridium modem",
    ) -> None:
        self._stream = stream
        self._timeout_s = timeout_s
        self._sbdix_timeout_s = sbdix_timeout_s
        self._label = label
        self._buffer = bytearray()
        self._ring = False
        self.rings = 0
        """Ring alerts seen since construction."""

    @property
    def label(self) -> str:
        return self._label

    @property
    def ring_pending(self) -> bool:
        """A `SBDRING` arrived and was not taken yet."""
        return self._ring

    def take_ring(self) -> bool:
        """Whether a ring alert arrived since the last call; clears it."""
        ring, self._ring = self._ring, False
        return ring

    # -- power --------------------------------------------------------------------------

    async def power_on(self, line: GpioLine, boot_timeout_s: float = BOOT_TIMEOUT_S) -> None:
        """Switch the modem on, wait until it answers `AT` (`wait_ready`), then `init()`,
        all within `boot_timeout_s` (each init command is given at least `BOOT_POLL_S`)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + boot_timeout_s
        line.set(True)
        self.discard_input()
        await self.wait_ready(boot_timeout_s)
        await self.init(timeout_s=min(self._timeout_s, max(deadline - loop.time(), BOOT_POLL_S)))

    def power_off(self, line: GpioLine) -> None:
        line.set(False)
        self.discard_input()

    async def power_cycle(
        self,
        line: GpioLine,
        off_s: float = POWER_OFF_S,
        boot_timeout_s: float = BOOT_TIMEOUT_S,
    ) -> None:
        """Off for `off_s`, then `power_on`. The modem's MO and MT buffers are lost."""
        self.power_off(line)
        await asyncio.sleep(off_s)
        await self.power_on(line, boot_timeout_s)

    def discard_input(self) -> None:
        """Forget buffered bytes (after a power change, or a reply given up on); a whole
        `SBDRING` line among them is remembered."""
        self._scan_stale()
        self._buffer.clear()

    async def wait_ready(self, timeout_s: float = BOOT_TIMEOUT_S) -> None:
        """Send `AT` until the modem answers `OK`, for at most `timeout_s`. Each `AT`
        waits `BOOT_POLL_S`, then twice as long as the one before (up to the command
        timeout): a link slower than one poll (a late `OK` is dropped as stale) still
        boots."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        poll_s = BOOT_POLL_S
        while True:
            left = deadline - loop.time()
            if left <= 0:
                raise ModemTimeout(self._label, "AT (boot)", timeout_s)
            try:
                await self.command("AT", timeout_s=min(poll_s, left))
                return
            except (ModemTimeout, ModemCommandError):
                self.discard_input()
                poll_s = min(2.0 * poll_s, max(self._timeout_s, BOOT_POLL_S))

    async def init(self, ring_alerts: bool = True, *, timeout_s: float | None = None) -> None:
        """Echo off (`ATE0`) and ring alerts on (`AT+SBDMTA=1`) or off."""
        await self.command("ATE0", timeout_s=timeout_s)
        await self.command(f"AT+SBDMTA={1 if ring_alerts else 0}", timeout_s=timeout_s)

    # -- commands -----------------------------------------------------------------------

    async def command(self, command: str, *, timeout_s: float | None = None) -> list[str]:
        """Send `command` (without its CR) and return the lines of its reply before `OK`
        (echo and ring alerts removed). `ERROR` is a `ModemCommandError`."""
        timeout = self._timeout_s if timeout_s is None else timeout_s
        try:
            async with asyncio.timeout(timeout):
                await self._send_command(command)
                return await self._reply(command)
        except TimeoutError:
            raise ModemTimeout(self._label, command, timeout) from None

    async def signal_quality(self, *, fast: bool = False, timeout_s: float | None = None) -> int:
        """`AT+CSQ` (`AT+CSQF` with `fast`): signal strength, 0-5 bars."""
        command = "AT+CSQF" if fast else "AT+CSQ"
        lines = await self.command(command, timeout_s=timeout_s)
        for line in lines:
            try:
                return parse_csq(line)
            except ValueError:
                continue
        raise ModemCommandError(self._label, command, f"no +CSQ line in {lines!r}")

    async def write_mo(self, payload: bytes, *, timeout_s: float | None = None) -> None:
        """Store `payload` (1..340 bytes) in the modem's MO buffer (`AT+SBDWB`). The
        modem's refusal is an `SbdWriteError` with its result code (a payload of a bad
        size is refused before it is sent, as code 3)."""
        if not 1 <= len(payload) <= MO_MAX_BYTES:
            raise SbdWriteError(self._label, 3)
        command = f"AT+SBDWB={len(payload)}"
        timeout = self._timeout_s if timeout_s is None else timeout_s
        try:
            async with asyncio.timeout(timeout):
                await self._send_command(command)
                code = await self._write_mo(command, payload)
        except TimeoutError:
            raise ModemTimeout(self._label, command, timeout) from None
        if code != 0:
            raise SbdWriteError(self._label, code)

    async def _write_mo(self, command: str, payload: bytes) -> int:
        while True:
            line = await self._line(command)
            if line == "READY":
                break
            if line == "ERROR":
                raise ModemCommandError(self._label, command, "ERROR")
            if line.isdigit():  # refused at once (a bad size)
                await self._reply(command)
                return int(line)
            _log.debug("%s: %s: ignored %r", self._label, command, line)
        await self._send(payload + sbd_checksum(payload))
        while True:
            line = await self._line(command)
            if line.isdigit():
                await self._reply(command)
                return int(line)
            if line == "ERROR":
                raise ModemCommandError(self._label, command, "ERROR")
            _log.debug("%s: %s: ignored %r", self._label, command, line)

    async def initiate_session(
        self, *, answer_ring: bool = False, timeout_s: float | None = None
    ) -> SbdixResult:
        """`AT+SBDIX`, or `AT+SBDIXA` to answer a ring alert (which clears the pending ring)."""
        command = "AT+SBDIXA" if answer_ring else "AT+SBDIX"
        if answer_ring:
            self._ring = False
        timeout = self._sbdix_timeout_s if timeout_s is None else timeout_s
        lines = await self.command(command, timeout_s=timeout)
        for line in lines:
            if line.upper().startswith("+SBDIX:"):
                try:
                    return parse_sbdix(line)
                except ValueError as exc:
                    raise ModemCommandError(self._label, command, str(exc)) from None
        raise ModemCommandError(self._label, command, f"no +SBDIX line in {lines!r}")

    async def clear_mo(self, *, timeout_s: float | None = None) -> None:
        """`AT+SBDD0`: empty the MO buffer (a successful session leaves the message there)."""
        lines = await self.command("AT+SBDD0", timeout_s=timeout_s)
        codes = [line for line in lines if line.isdigit()]
        if codes != ["0"]:
            raise ModemCommandError(self._label, "AT+SBDD0", f"result {lines!r}, expected 0")

    async def read_mt(
        self, *, expected_length: int | None = None, timeout_s: float | None = None
    ) -> bytes:
        """`AT+SBDRB`: the MT message in the modem's buffer (b'' when it is empty). A frame
        whose length (above `MT_MAX_BYTES`, or not `expected_length`) or checksum is wrong
        is a `CorruptMtError`, raised once the modem's `OK` was read (or given up on)."""
        command = "AT+SBDRB"
        timeout = self._timeout_s if timeout_s is None else timeout_s
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        try:
            async with asyncio.timeout_at(deadline):
                await self._send_command(command)
                await self._skip_text_before_binary(command)
                length = int.from_bytes(await self._take(2), "big")
        except TimeoutError:
            raise ModemTimeout(self._label, command, timeout) from None
        problem: str | None = None
        payload = b""
        if length > MT_MAX_BYTES:
            problem = f"length {length} > {MT_MAX_BYTES}"
        else:
            try:
                async with asyncio.timeout_at(deadline):
                    frame = await self._take(length + 2)
            except TimeoutError:
                got = len(self._buffer)
                self._buffer.clear()
                raise CorruptMtError(
                    f"{self._label}: {command}: truncated frame (length says {length}, "
                    f"{got} bytes followed within {timeout:g} s)"
                ) from None
            payload, checksum = frame[:length], frame[length:]
            if checksum != sbd_checksum(payload):
                problem = f"bad checksum {checksum.hex()} (computed {sbd_checksum(payload).hex()})"
            elif expected_length is not None and length != expected_length:
                problem = f"length {length}, +SBDIX said {expected_length}"
        if problem is not None:
            # Drain what is left of the reply, quietly: the frame is what went wrong.
            try:
                async with asyncio.timeout_at(deadline):
                    await self._reply(command)
            except (TimeoutError, IridiumError):
                self._buffer.clear()
            raise CorruptMtError(f"{self._label}: {command}: corrupted MT: {problem}")
        try:
            async with asyncio.timeout_at(deadline):
                await self._reply(command)
        except TimeoutError:
            raise ModemTimeout(self._label, command, timeout) from None
        return payload

    async def close(self) -> None:
        await self._stream.close()

    # -- the line reader ------------------------------------------------------------------

    async def _send_command(self, command: str) -> None:
        self._scan_stale()
        await self._send(command.encode("ascii") + b"\r")

    async def _send(self, data: bytes) -> None:
        await self._stream.send(data)

    def _scan_stale(self) -> None:
        """Before a command: drop whole lines left from an earlier reply (a late answer),
        remembering a ring alert among them; a partial line stays (it may be a ring)."""
        while True:
            line = self._pop_line()
            if line is None:
                return
            if line == RING:
                self._note_ring()
            else:
                _log.debug("%s: dropped stale %r", self._label, line)

    def _note_ring(self) -> None:
        self._ring = True
        self.rings += 1

    def _pop_line(self) -> str | None:
        """The next non-empty line of the buffer, without its terminator, or None."""
        buffer = self._buffer
        start = 0
        while start < len(buffer) and buffer[start] in b"\r\n":
            start += 1
        if start:
            del buffer[:start]
        for end, byte in enumerate(buffer):
            if byte in b"\r\n":
                line = _printable(buffer[:end]).strip()
                del buffer[: end + 1]
                return line
        if len(buffer) > _MAX_BUFFER:
            _log.debug("%s: dropped %d bytes without a line end", self._label, len(buffer))
            buffer.clear()
        return None

    async def _fill(self) -> None:
        data = await self._stream.receive()
        if not data:
            raise DeviceIOError(f"{self._label}: end of stream")
        self._buffer += data

    async def _line(self, command: str) -> str:
        """The next line of a reply to `command`: ring alerts, the echo and empty lines
        removed."""
        while True:
            line = self._pop_line()
            if line is None:
                await self._fill()
                continue
            if line == RING:
                self._note_ring()
                continue
            if line.upper() == command.upper():  # the echo
                continue
            return line

    async def _reply(self, command: str) -> list[str]:
        """Lines until `OK` (returned without it); `ERROR` raises."""
        lines: list[str] = []
        while True:
            line = await self._line(command)
            if line == "OK":
                return lines
            if line == "ERROR":
                raise ModemCommandError(self._label, command, "ERROR")
            lines.append(line)

    async def _take(self, n: int) -> bytes:
        while len(self._buffer) < n:
            await self._fill()
        data = bytes(self._buffer[:n])
        del self._buffer[:n]
        return data

    async def _skip_text_before_binary(self, command: str) -> None:
        """Before `AT+SBDRB`'s binary: skip CR/LF, the echo and ring alerts. The frame's
        first byte is its length's high byte, 0 or 1 (at most 270 bytes): never a
        printable character, CR or LF, so text and binary cannot be confused."""
        while True:
            while self._buffer and self._buffer[0] in b"\r\n":
                del self._buffer[0]
            if not self._buffer:
                await self._fill()
                continue
            if self._buffer[0] < 0x20:
                return  # the binary frame starts
            line = self._pop_line()
            if line is None:
                await self._fill()
                continue
            if line == RING:
                self._note_ring()
            elif line == "ERROR":
                raise ModemCommandError(self._label, command, "ERROR")
            elif line.upper() != command.upper():
                _log.debug("%s: %s: ignored %r", self._label, command, line)
