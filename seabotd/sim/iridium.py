"""An Iridium 9602/9603 SBD modem, its gateway and the sky, as a `ByteStream`.

`IridiumEmulator` answers the AT commands `seabotd.drivers.iridium` uses, byte for byte
as the modem frames them (CR LF text CR LF; echo on after power-up until `ATE0`):
`AT`, `ATE0`/`ATE1`, `AT+SBDMTA=0|1` (and `?`), `AT+CSQ`, `AT+CSQF`, `AT+SBDWB=<n>`
(READY, payload and checksum, result 0-3), `AT+SBDIX`/`AT+SBDIXA`, `AT+SBDRB`,
`AT+SBDD0|1|2`; anything else starting with AT is `ERROR`.

Time is the event loop's: an SBDIX's answer is scheduled `sbdix_s` later with
`loop.call_later`, so on the virtual-time loop a 20 s session costs no wall time; `now`
must be that loop's clock.

The gateway (`SbdGateway`) keeps every MO message that got through (`mo`, with its MOMSN
and time) and the queue of MT messages (`queue_mt`), which it numbers (MTMSN) as it
queues them. The MOMSN counts as a modem's does: it goes up on every SBDIX attempted with
a message in the MO buffer, whatever the outcome, so the gateway sees gaps.

The sky: no service while `above_water()` is false (the antenna under water) or during
an outage (`outages`); otherwise an SBDIX fails with `failure_probability` (seeded), with
one of `failure_codes`. The modem: off while its power line is low, deaf for `boot_s`
after power-up, hung from each `hang_at_s` time (it answers nothing) until power-cycled;
a ring alert (`SBDRING`) follows each MT queued while ring alerts are on (`AT+SBDMTA=1`),
either at once or, with `ring_in_reply`, between the lines of the next reply; an MT can
be corrupted on the way to the serial port (`queue_mt(corrupt=True)` or
`corrupt_mt_probability`): its SBDRB checksum is wrong.

Faults (`FaultSource`, `seabotd.sim.faults`): "off"/"nack" make the modem deaf and mute
while they last, "hang" hangs it until power-cycled, "garbage" replaces its replies by
random bytes, "stuck" answers every command with its previous reply, "slow" makes
every `receive()` and `send()` take `latency_s` longer (a congested serial link).
"""

from __future__ import annotations

import asyncio
import random
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from seabotd.immutable import immutable
from seabotd.iridium.at import MO_MAX_BYTES, MT_MAX_BYTES, sbd_checksum
from seabotd.sim.faults import FaultSource, latency_now
from seabotd.sim.gpio import EmulatedGpioLine

if TYPE_CHECKING:
    from seabotd.drivers.serial import ByteStream

_MAX_LINE = 512
"""A command line longer than this is dropped (the modem's input buffer)."""


@dataclass(frozen=True)
class IridiumSimConfig:
    """The emulated modem's and sky's behaviour."""

    boot_s: float = 1.0
    """After power-up the modem answers nothing for this long."""
    echo: bool = True
    """Echo after power-up (a 9602's factory default)."""
    csq: int = 5
    """Signal bars with service (0 without)."""
    csq_s: float = 0.5
    """How long `AT+CSQ` takes (`AT+CSQF` answers at once)."""
    sbdix_s: float = 8.0
    """How long an SBDIX session takes (a slow sky: 20 s or more)."""
    failure_probability: float = 0.0
    """Chance that an SBDIX with service fails anyway (a flaky sky)."""
    failure_codes: tuple[int, ...] = (10, 13, 17, 18)
    """MO status of such a failure, drawn at random: call timed out, RF drop, gateway
    not responding, connection lost."""
    outages: tuple[tuple[float, float], ...] = ()
    """[start_s, end_s) loop times without service."""
    hang_at_s: tuple[float, ...] = ()
    """Loop times at which the modem hangs (answers nothing until power-cycled)."""
    ring_in_reply: bool = False
    """A ring alert waits for the next reply of two lines or more and goes between them."""
    corrupt_mt_probability: float = 0.0
    """Chance that an MT is corrupted between the modem's buffer and the serial port."""
    payload_timeout_s: float = 60.0
    """`AT+SBDWB`: result 1 when the payload did not all arrive within this."""
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("boot_s", "csq_s", "sbdix_s", "payload_timeout_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0")
        for name in ("failure_probability", "corrupt_mt_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be within [0, 1]")
        if not 0 <= self.csq <= 5:
            raise ValueError("csq must be 0-5")
        if not self.failure_codes or any(c in range(5) or c == 32 for c in self.failure_codes):
            raise ValueError("failure_codes must be failures (not 0-4 nor 32)")
        for start, end in self.outages:
            if not end > start:
                raise ValueError(f"outage ({start}, {end}) must end after it starts")


@immutable
class MoMessage:
    """An MO message the gateway received."""

    momsn: int
    time_s: float
    payload: bytes


@immutable
class MtMessage:
    mtmsn: int
    payload: bytes
    corrupt: bool = False


class SbdGateway:
    """The Iridium gateway's side of one modem: MO messages received, MT messages queued."""

    def __init__(self) -> None:
        self.mo: list[MoMessage] = []
        self.mt_delivered: list[MtMessage] = []
        self._queue: deque[MtMessage] = deque()
        self._mtmsn = 0
        self._listeners: list[Callable[[], None]] = []

    @property
    def mt_queued(self) -> int:
        return len(self._queue)

    def queue_mt(self, payload: bytes, *, corrupt: bool = False) -> int:
        """Queue an MT message (1..270 bytes) for the modem; returns its MTMSN.
        `corrupt`: its bytes will reach the serial port with a wrong checksum."""
        if not 1 <= len(payload) <= MT_MAX_BYTES:
            raise ValueError(f"an MT message is 1..{MT_MAX_BYTES} bytes, not {len(payload)}")
        self._mtmsn = (self._mtmsn + 1) & 0xFFFF
        self._queue.append(MtMessage(self._mtmsn, bytes(payload), corrupt))
        for listener in self._listeners:
            listener()
        return self._mtmsn

    def on_queue(self, listener: Callable[[], None]) -> None:
        """Call `listener()` whenever an MT message is queued (the ring alert)."""
        self._listeners.append(listener)

    def receive_mo(self, momsn: int, time_s: float, payload: bytes) -> None:
        self.mo.append(MoMessage(momsn, time_s, bytes(payload)))

    def deliver_mt(self) -> MtMessage | None:
        """The oldest queued MT message, taken off the queue, or None."""
        if not self._queue:
            return None
        message = self._queue.popleft()
        self.mt_delivered.append(message)
        return message


def _line(text: str) -> bytes:
    return b"\r\n" + text.encode("ascii") + b"\r\n"


class IridiumEmulator:
    """An Iridium SBD modem as a `ByteStream` (see the module's docstring).

    `power`: the modem's power line; the modem follows it (through the line's
    `on_change`) and is on from the start when the line is. Without one it is always on.
    `above_water()`: whether the antenna is out of the water (default: always).
    """

    def __init__(
        self,
        now: Callable[[], float],
        *,
        config: IridiumSimConfig | None = None,
        gateway: SbdGateway | None = None,
        above_water: Callable[[], bool] | None = None,
        power: EmulatedGpioLine | None = None,
        faults: FaultSource | None = None,
        momsn: int = 0,
    ) -> None:
        self._now = now
        self.config = config if config is not None else IridiumSimConfig()
        self.gateway = gateway if gateway is not None else SbdGateway()
        self._above_water = above_water
        self._faults = faults
        self._latency = latency_now(faults, now)
        self._rng = random.Random(self.config.seed)
        self._hangs = sorted(self.config.hang_at_s)
        self.momsn = momsn & 0xFFFF
        """The MOMSN of the last SBDIX attempted with an MO message (kept over power cycles)."""
        self._out = bytearray()
        self._readable = asyncio.Event()
        self._closed = False
        self._generation = 0
        self._timers: list[asyncio.TimerHandle] = []
        self._last_reply = _line("OK")
        # counters, for tests and reports
        self.commands: list[str] = []
        self.sbdix_count = 0
        self.power_ups = 0
        self.hangs = 0
        self._reset_volatile()
        self.gateway.on_queue(self._on_mt_queued)
        self.powered = True
        self._ready_at = now()
        if power is not None:
            self.powered = power.get()
            previous = power.on_change

            def follow(active: bool) -> None:
                if previous is not None:
                    previous(active)
                self.set_power(active)

            power.on_change = follow

    def _reset_volatile(self) -> None:
        """What a power cycle loses."""
        self.echo = self.config.echo
        self.ring_alerts = False
        self.mo_buffer: bytes | None = None
        self.mt_buffer: MtMessage | None = None
        self._hung = False
        self._line_in = bytearray()
        self._binary: bytearray | None = None
        self._binary_size = 0
        self._payload_timer: asyncio.TimerHandle | None = None
        self._busy = False
        self._ring_owed = False

    # -- the world's controls ---------------------------------------------------------

    def set_power(self, on: bool) -> None:
        """Power the modem on or off (what its power line does)."""
        if on == self.powered:
            return
        self.powered = on
        self._generation += 1
        for timer in self._timers:
            timer.cancel()
        self._timers.clear()
        self._out.clear()
        self._readable.clear()
        self._reset_volatile()
        if on:
            self.power_ups += 1
            self._ready_at = self._now() + self.config.boot_s

    @property
    def hung(self) -> bool:
        """The modem is hung (it answers nothing until power-cycled)."""
        self._check_hang(self._now())
        return self._hung

    def hang(self) -> None:
        """The modem hangs now: it answers nothing until it is power-cycled (what it had
        sent already stays on the line)."""
        if not self._hung:
            self._hung = True
            self.hangs += 1

    def ring(self) -> None:
        """Send a ring alert now (or with the next reply, with `ring_in_reply`)."""
        self._ring_owed = True
        self._flush_ring()

    def service(self, t: float | None = None) -> bool:
        """Whether the sky gives service at `t` (now by default)."""
        t = self._now() if t is None else t
        if self._above_water is not None and not self._above_water():
            return False
        return not any(start <= t < end for start, end in self.config.outages)

    # -- ByteStream ---------------------------------------------------------------------

    async def receive(self, max_bytes: int = 4096) -> bytes:
        if max_bytes < 1:
            raise ValueError("max_bytes must be positive")
        while True:
            while not self._out:
                if self._closed:
                    return b""
                self._readable.clear()
                await self._readable.wait()
            if self._latency is None or not await self._late(self._latency):
                break
            if self._closed:
                return b""
            if self._out:  # still there after the wait (a power cycle clears it)
                break
        out = bytes(self._out[:max_bytes])
        del self._out[:max_bytes]
        return out

    async def send(self, data: bytes) -> None:
        if self._latency is not None:
            await self._late(self._latency)
        if self._closed:
            return
        self._feed(bytes(data))

    @staticmethod
    async def _late(latency: Callable[[], float]) -> bool:
        """Wait out a "slow" fault's latency now; whether there was one."""
        delay = latency()
        if delay <= 0.0:
            return False
        await asyncio.sleep(delay)
        return True

    async def close(self) -> None:
        self._closed = True
        for timer in self._timers:
            timer.cancel()
        self._timers.clear()
        self._readable.set()

    # -- the modem ----------------------------------------------------------------------

    def _fault(self, t: float) -> str | None:
        return None if self._faults is None else self._faults.active(t)

    def _check_hang(self, t: float) -> None:
        while self._hangs and self._hangs[0] <= t:
            self._hangs.pop(0)
            if self.powered:
                self.hang()
        if self.powered and self._faults is not None and self._faults.active(t) == "hang":
            self.hang()

    def _answering(self, t: float) -> bool:
        self._check_hang(t)
        if not self.powered or self._hung or t < self._ready_at:
            return False
        return self._fault(t) not in ("off", "nack")

    def _emit(self, data: bytes) -> None:
        t = self._now()
        if not self._answering(t):
            return
        fault = self._fault(t)
        if fault == "garbage":
            data = self._rng.randbytes(len(data))
        self._out += data
        self._readable.set()

    def _reply(self, *lines: str) -> None:
        """A reply of `lines`; with `ring_in_reply` an owed ring goes after the first."""
        parts = [_line(text) for text in lines]
        if self._ring_owed and self.config.ring_in_reply and len(parts) >= 2 and self._can_ring():
            parts.insert(1, _line("SBDRING"))
            self._ring_owed = False
        data = b"".join(parts)
        if self._fault(self._now()) == "stuck":
            data = self._last_reply
        self._last_reply = data
        self._emit(data)
        self._flush_ring()

    def _can_ring(self) -> bool:
        return (
            self.ring_alerts
            and self.gateway.mt_queued > 0
            and self.service()
            and self._answering(self._now())
        )

    def _flush_ring(self) -> None:
        """An owed ring alert goes out now unless it waits for a reply (`ring_in_reply`)
        or the modem is busy with a command."""
        if (
            self._ring_owed
            and not self.config.ring_in_reply
            and not self._busy
            and self._binary is None
            and self._can_ring()
        ):
            self._ring_owed = False
            self._emit(_line("SBDRING"))

    def _on_mt_queued(self) -> None:
        self._ring_owed = True
        self._flush_ring()

    def _later(self, delay_s: float, callback: Callable[[], None]) -> asyncio.TimerHandle:
        generation = self._generation

        def fire() -> None:
            self._timers = [t for t in self._timers if t is not handle]
            if generation == self._generation and not self._closed:
                callback()

        handle = asyncio.get_running_loop().call_later(delay_s, fire)
        self._timers.append(handle)
        return handle

    def _feed(self, data: bytes) -> None:
        if not self._answering(self._now()):
            return
        for byte in data:
            if self._binary is not None:
                self._binary.append(byte)
                if len(self._binary) == self._binary_size + 2:
                    self._end_binary()
                continue
            if self._busy:
                continue  # a command is running: the modem ignores what it is sent
            if self.echo:
                self._emit(bytes((byte,)))
            if byte == 0x0D:
                line = self._line_in.decode("ascii", "replace").strip()
                self._line_in.clear()
                self._execute(line)
            elif byte != 0x0A:
                if len(self._line_in) < _MAX_LINE:
                    self._line_in.append(byte)
                else:
                    self._line_in.clear()

    def _execute(self, line: str) -> None:
        command = line.upper()
        if not command.startswith("AT"):
            return  # not a command: the modem ignores it
        self.commands.append(command)
        if command == "AT":
            self._reply("OK")
        elif command in ("ATE", "ATE0", "ATE1"):
            self.echo = command == "ATE1"
            self._reply("OK")
        elif command in ("AT+SBDMTA=0", "AT+SBDMTA=1"):
            self.ring_alerts = command.endswith("1")
            if self.ring_alerts and self.gateway.mt_queued:
                self._ring_owed = True  # the gateway rings for what waits there
            self._reply("OK")
        elif command == "AT+SBDMTA?":
            self._reply(f"+SBDMTA:{int(self.ring_alerts)}", "OK")
        elif command == "AT+CSQF":
            self._reply(f"+CSQF:{self._csq()}", "OK")
        elif command == "AT+CSQ":
            self._busy = True
            self._later(self.config.csq_s, self._end_csq)
        elif command.startswith("AT+SBDWB="):
            self._sbdwb(command.removeprefix("AT+SBDWB="))
        elif command in ("AT+SBDIX", "AT+SBDIXA"):
            self._busy = True
            self._later(self.config.sbdix_s, self._end_sbdix)
        elif command == "AT+SBDRB":
            self._sbdrb()
        elif command in ("AT+SBDD0", "AT+SBDD1", "AT+SBDD2"):
            if command[-1] in "02":
                self.mo_buffer = None
            if command[-1] in "12":
                self.mt_buffer = None
            self._reply("0", "OK")
        else:
            self._reply("ERROR")

    def _csq(self) -> int:
        return self.config.csq if self.service() else 0

    def _end_csq(self) -> None:
        self._busy = False
        self._reply(f"+CSQ:{self._csq()}", "OK")

    def _sbdwb(self, argument: str) -> None:
        if not argument.isdigit() or not 1 <= int(argument) <= MO_MAX_BYTES:
            self._reply("3", "OK")
            return
        self._binary = bytearray()
        self._binary_size = int(argument)
        self._reply("READY")
        self._payload_timer = self._later(self.config.payload_timeout_s, self._binary_timeout)

    def _binary_timeout(self) -> None:
        if self._binary is not None:
            self._binary = None
            self._reply("1", "OK")

    def _end_binary(self) -> None:
        assert self._binary is not None
        payload, checksum = bytes(self._binary[:-2]), bytes(self._binary[-2:])
        self._binary = None
        if self._payload_timer is not None:
            self._payload_timer.cancel()
            if self._payload_timer in self._timers:
                self._timers.remove(self._payload_timer)
            self._payload_timer = None
        if checksum != sbd_checksum(payload):
            self._reply("2", "OK")
            return
        self.mo_buffer = payload
        self._reply("0", "OK")

    def _end_sbdix(self) -> None:
        self._busy = False
        t = self._now()
        if not self._answering(t):
            return  # hung (or switched off) during the session: no answer
        self.sbdix_count += 1
        if self.mo_buffer is not None:
            self.momsn = (self.momsn + 1) & 0xFFFF
        if not self.service(t):
            self._reply(f"+SBDIX: 32, {self.momsn}, 2, 0, 0, 0", "OK")
            return
        if self.config.failure_probability and (
            self._rng.random() < self.config.failure_probability
        ):
            code = self._rng.choice(self.config.failure_codes)
            self._reply(f"+SBDIX: {code}, {self.momsn}, 2, 0, 0, 0", "OK")
            return
        mo_status = 0
        if self.mo_buffer is not None:
            self.gateway.receive_mo(self.momsn, t, self.mo_buffer)
        message = self.gateway.deliver_mt()
        if message is None:
            mt = "0, 0, 0"
            mt_status = 0
        else:
            self.mt_buffer = message
            self._ring_owed = False  # the ring was for this message
            mt = f"{message.mtmsn}, {len(message.payload)}, {self.gateway.mt_queued}"
            mt_status = 1
        self._reply(f"+SBDIX: {mo_status}, {self.momsn}, {mt_status}, {mt}", "OK")

    def _sbdrb(self) -> None:
        message = self.mt_buffer
        payload = b"" if message is None else message.payload
        checksum = sbd_checksum(payload)
        corrupt = message is not None and (
            message.corrupt
            or (
                self.config.corrupt_mt_probability > 0
                and self._rng.random() < self.config.corrupt_mt_probability
            )
        )
        if corrupt:
            checksum = bytes((checksum[0], checksum[1] ^ 0x5A))
        frame = len(payload).to_bytes(2, "big") + payload + checksum
        self._emit(frame)
        self._reply("OK")


if TYPE_CHECKING:

    def _is_a_byte_stream(emulator: IridiumEmulator) -> ByteStream:
        return emulator
