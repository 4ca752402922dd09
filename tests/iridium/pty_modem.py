"""A minimal Iridium 9602 on a pseudo-terminal, written apart from seabotd (stdlib only).

The modem holds the master side of an `os.openpty()` pair and serves it from a thread;
the code under test opens `port` (the slave's device path) as a serial port, as it would
open /dev/ttyUSB0. It knows the few commands the float uses, framed as the real modem
frames them (CR LF before and after each line, echo on after power-up):

    AT  ATE0  ATE1  AT+SBDMTA=<0|1>  AT+CSQ  AT+SBDWB=<n>  AT+SBDIX  AT+SBDIXA
    AT+SBDRB  AT+SBDD0

Knobs: `csq`, `sbdix_delay_s`, `ring_mid_reply` (the next SBDIX reply carries SBDRING
between its +SBDIX line and its OK), `corrupt_mt` (SBDRB frames with a wrong checksum),
`powered` (set by `power(on)`: off, it ignores everything; after power-up it is deaf for
`boot_s`). It is deliberately independent of `seabotd.sim.iridium`: two emulators that
agree with one driver are better evidence than one.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from collections import deque
from types import TracebackType


def _sum16(data: bytes) -> bytes:
    total = 0
    for byte in data:
        total = (total + byte) % 65536
    return bytes([total >> 8, total & 0xFF])


class PtyModem:
    """`with PtyModem() as modem:` serves the modem on `modem.port` until the block ends."""

    def __init__(
        self,
        *,
        csq: int = 4,
        sbdix_delay_s: float = 0.05,
        boot_s: float = 0.1,
        ring_mid_reply: bool = False,
        corrupt_mt: bool = False,
        powered: bool = True,
    ) -> None:
        self.csq = csq
        self.sbdix_delay_s = sbdix_delay_s
        self.boot_s = boot_s
        self.ring_mid_reply = ring_mid_reply
        self.corrupt_mt = corrupt_mt
        self.received_mo: list[tuple[int, bytes]] = []
        """(MOMSN, payload) of each MO message the "gateway" got."""
        self.mt_queue: deque[bytes] = deque()
        self.commands: list[str] = []
        self.momsn = 0
        self._lock = threading.Lock()
        self._master, self._slave = os.openpty()
        for fd in (self._master, self._slave):
            tty.setraw(fd)
        self.port = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._serve, name="pty-modem", daemon=True)
        self._stopping = False
        self._powered = powered
        self._awake_at = 0.0
        self._reset()

    def _reset(self) -> None:
        self.echo = True
        self.ring_alerts = False
        self._line = b""
        self._binary_left = -1  # bytes of SBDWB payload + checksum still expected
        self._binary = b""
        self._mo: bytes | None = None
        self._mt: bytes | None = None

    # -- control, from the test's thread -----------------------------------------------

    def power(self, on: bool) -> None:
        with self._lock:
            if on and not self._powered:
                self._awake_at = time.monotonic() + self.boot_s
            if not on:
                self._reset()
            self._powered = on

    def queue_mt(self, payload: bytes) -> None:
        with self._lock:
            self.mt_queue.append(payload)

    def __enter__(self) -> PtyModem:
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stopping = True
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    # -- the modem, on its thread -------------------------------------------------------

    def _serve(self) -> None:
        while not self._stopping:
            ready, _, _ = select.select([self._master, self._wake_r], [], [], 0.5)
            if self._master not in ready:
                continue
            try:
                data = os.read(self._master, 1024)
            except OSError:
                return
            with self._lock:
                if not self._powered or time.monotonic() < self._awake_at:
                    continue
                for byte in data:
                    self._byte(byte)

    def _write(self, data: bytes) -> None:
        os.write(self._master, data)

    def _say(self, *lines: str) -> None:
        self._write(b"".join(b"\r\n" + line.encode() + b"\r\n" for line in lines))

    def _byte(self, byte: int) -> None:
        if self._binary_left > 0:
            self._binary += bytes([byte])
            self._binary_left -= 1
            if self._binary_left == 0:
                self._binary_left = -1
                payload, check = self._binary[:-2], self._binary[-2:]
                if check == _sum16(payload):
                    self._mo = payload
                    self._say("0", "OK")
                else:
                    self._say("2", "OK")
            return
        if self.echo:
            self._write(bytes([byte]))
        if byte == 13:
            line, self._line = self._line.decode(errors="replace").strip().upper(), b""
            if line.startswith("AT"):
                self.commands.append(line)
                self._command(line)
        elif byte != 10:
            self._line += bytes([byte])

    def _command(self, line: str) -> None:
        if line == "AT":
            self._say("OK")
        elif line in ("ATE0", "ATE1"):
            self.echo = line == "ATE1"
            self._say("OK")
        elif line.startswith("AT+SBDMTA="):
            self.ring_alerts = line.endswith("1")
            self._say("OK")
        elif line == "AT+CSQ":
            self._say(f"+CSQ:{self.csq}", "OK")
        elif line.startswith("AT+SBDWB="):
            size = line.split("=", 1)[1]
            if not size.isdigit() or not 1 <= int(size) <= 340:
                self._say("3", "OK")
            else:
                self._binary, self._binary_left = b"", int(size) + 2
                self._say("READY")
        elif line in ("AT+SBDIX", "AT+SBDIXA"):
            time.sleep(self.sbdix_delay_s)  # the modem is busy: nothing else is read
            self._sbdix()
        elif line == "AT+SBDRB":
            payload = self._mt or b""
            check = _sum16(payload)
            if self.corrupt_mt:
                check = bytes([check[0] ^ 0xFF, check[1]])
            self._write(len(payload).to_bytes(2, "big") + payload + check)
            self._say("OK")
        elif line == "AT+SBDD0":
            self._mo = None
            self._say("0", "OK")
        else:
            self._say("ERROR")

    def _sbdix(self) -> None:
        if self._mo is not None:
            self.momsn += 1
            self.received_mo.append((self.momsn, self._mo))
        if self.mt_queue:
            self._mt = self.mt_queue.popleft()
            mt = f"1, {len(self.received_mo) + 100}, {len(self._mt)}, {len(self.mt_queue)}"
        else:
            mt = "0, 0, 0, 0"
        lines = [f"+SBDIX: 0, {self.momsn}, {mt}", "OK"]
        if self.ring_mid_reply:
            self.ring_mid_reply = False
            lines.insert(1, "SBDRING")
        self._say(*lines)
