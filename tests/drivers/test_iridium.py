"""The Iridium SBD driver: against the project's emulator (virtual time), against scripted
byte streams (the reply formats a real modem may use), and through `SerialStream` on a
pseudo-terminal against the independent `tests/iridium/pty_modem.py`."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Coroutine
from typing import Any

import pytest

from seabotd.drivers.iridium import (
    CorruptMtError,
    IridiumError,
    IridiumModem,
    ModemCommandError,
    ModemTimeout,
    SbdWriteError,
)
from seabotd.errors import DeviceError, DeviceIOError, DeviceTimeout, ProtocolError
from seabotd.hardware import serial_opener
from seabotd.iridium.at import MT_MAX_BYTES, SbdixResult, parse_csq, parse_sbdix, sbd_checksum
from seabotd.sim.gpio import EmulatedGpioLine
from seabotd.sim.iridium import IridiumEmulator, IridiumSimConfig
from tests.conftest import RunVirtual
from tests.iridium.pty_modem import PtyModem

Scenario = Callable[[IridiumEmulator, IridiumModem, EmulatedGpioLine], Coroutine[Any, Any, Any]]


def run_with_emulator(
    run_virtual: RunVirtual,
    scenario: Scenario,
    config: IridiumSimConfig | None = None,
    **emulator: Any,
) -> Any:
    """Run `scenario(emulator, modem, power_line)` on virtual time, the modem powered."""

    async def main() -> Any:
        loop = asyncio.get_running_loop()
        line = EmulatedGpioLine(loop.time, initial=True)
        emu = IridiumEmulator(loop.time, config=config, power=line, **emulator)
        modem = IridiumModem(emu)
        return await scenario(emu, modem, line)

    return run_virtual(main())


class Tap:
    """A `ByteStream` between the driver and the emulator that records both directions
    and can change what the driver sends (line noise)."""

    def __init__(self, inner: IridiumEmulator) -> None:
        self.inner = inner
        self.rx = bytearray()
        self.tx = bytearray()
        self.mangle: Callable[[bytes], bytes] | None = None

    async def receive(self, max_bytes: int = 4096) -> bytes:
        data = await self.inner.receive(max_bytes)
        self.rx += data
        return data

    async def send(self, data: bytes) -> None:
        self.tx += data
        if self.mangle is not None:
            data = self.mangle(data)
        await self.inner.send(data)

    async def close(self) -> None:
        await self.inner.close()


# -- the codec ----------------------------------------------------------------------------


def test_checksum_is_the_low_16_bits_of_the_sum_high_byte_first() -> None:
    assert sbd_checksum(b"hello") == b"\x02\x14"  # 104+101+108+108+111 = 532
    assert sbd_checksum(b"\xff" * 300) == (300 * 255 & 0xFFFF).to_bytes(2, "big")
    assert sbd_checksum(b"\xff" * 300) == b"\x2a\xd4"  # 76500 - 65536 = 10964: wraps
    assert sbd_checksum(b"") == b"\x00\x00"


def test_sbdix_lines_parse_into_a_typed_result() -> None:
    r = parse_sbdix("+SBDIX: 1, 12, 1, 3, 40, 2")
    assert r == SbdixResult(1, 12, 1, 3, 40, 2)
    assert r.mo_ok and r.mt_received and not r.no_service
    failed = parse_sbdix("+SBDIX:32,7,2,0,0,0")
    assert failed.no_service and not failed.mt_received and not failed.mo_ok
    for code in (5, 10, 13, 18, 32, 35, 36, 37, 38, 64, 65):
        assert not parse_sbdix(f"+SBDIX: {code}, 1, 0, 0, 0, 0").mo_ok
    for code in range(5):
        assert parse_sbdix(f"+SBDIX: {code}, 1, 0, 0, 0, 0").mo_ok
    for bad in ("+SBDIX: 0, 1, 0, 0, 0", "+SBDI: 0, 1, 0, 0, 0, 0", "+SBDIX: 0, x, 0, 0, 0, 0"):
        with pytest.raises(ValueError):
            parse_sbdix(bad)


def test_csq_lines_parse() -> None:
    assert parse_csq("+CSQ:4") == 4
    assert parse_csq("+CSQF: 0") == 0
    for bad in ("+CSQ:6", "+CSQ:", "CSQ:3", "+SBDIX: 1"):
        with pytest.raises(ValueError):
            parse_csq(bad)


def test_the_error_family() -> None:
    assert issubclass(ModemTimeout, DeviceTimeout) and issubclass(ModemTimeout, IridiumError)
    for cls in (ModemCommandError, SbdWriteError, CorruptMtError):
        assert issubclass(cls, ProtocolError) and issubclass(cls, IridiumError)
    assert issubclass(IridiumError, DeviceError)
    assert str(ModemTimeout("Iridium modem", "AT+SBDIX", 90)) == (
        "Iridium modem: AT+SBDIX: no answer within 90 s"
    )


# -- against the project's emulator -----------------------------------------------------


def test_init_turns_echo_off_and_ring_alerts_on_tolerating_the_echo(
    run_virtual: RunVirtual,
) -> None:
    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        tap = Tap(emu)
        modem = IridiumModem(tap)
        assert emu.echo
        assert await modem.command("AT") == []
        assert bytes(tap.rx) == b"AT\r\r\nOK\r\n"  # echoed, and still understood
        await modem.init()
        assert not emu.echo and emu.ring_alerts
        assert await modem.signal_quality() == 5
        assert await modem.signal_quality(fast=True) == 5
        assert emu.commands == ["AT", "ATE0", "AT+SBDMTA=1", "AT+CSQ", "AT+CSQF"]

    run_with_emulator(run_virtual, scenario)


def test_an_mo_reaches_the_gateway_byte_for_byte_and_stays_until_cleared(
    run_virtual: RunVirtual,
) -> None:
    payload = bytes(range(256)) + b"\r\nOK\r\n" + bytes(78)  # 340 bytes, CR LF and all

    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        loop = asyncio.get_running_loop()
        await modem.init()
        await modem.write_mo(payload)
        assert emu.mo_buffer == payload
        t0 = loop.time()
        first = await modem.initiate_session()
        assert loop.time() - t0 == pytest.approx(emu.config.sbdix_s)
        assert first == SbdixResult(0, 1, 0, 0, 0, 0)
        # a successful session does not clear the MO buffer: the next one sends it again
        second = await modem.initiate_session()
        assert second.momsn == 2
        assert [(m.momsn, m.payload) for m in emu.gateway.mo] == [(1, payload), (2, payload)]
        await modem.clear_mo()
        assert emu.mo_buffer is None
        third = await modem.initiate_session()
        assert third.momsn == 2 and len(emu.gateway.mo) == 2

    run_with_emulator(run_virtual, scenario)


def test_an_mt_is_read_with_its_length_and_checksum_checked(run_virtual: RunVirtual) -> None:
    mt = b"\x00\x01\r\n" + b"mission" * 30 + b"\xff"  # 215 bytes, starts like a length

    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        await modem.init(ring_alerts=False)
        assert await modem.read_mt() == b""  # the MT buffer is empty
        mtmsn = emu.gateway.queue_mt(mt)
        emu.gateway.queue_mt(b"next")
        r = await modem.initiate_session()
        assert (r.mt_status, r.mtmsn, r.mt_length, r.mt_queued) == (1, mtmsn, len(mt), 1)
        assert await modem.read_mt(expected_length=r.mt_length) == mt
        assert await modem.read_mt() == mt  # still in the buffer
        assert not modem.ring_pending  # ring alerts are off

    run_with_emulator(run_virtual, scenario)


def test_a_ring_between_the_lines_of_a_reply_is_removed_and_remembered(
    run_virtual: RunVirtual,
) -> None:
    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        tap = Tap(emu)
        modem = IridiumModem(tap)
        await modem.init()
        emu.gateway.queue_mt(b"go deeper")
        assert not modem.ring_pending
        start = len(tap.rx)
        assert await modem.signal_quality() == 5
        assert bytes(tap.rx[start:]) == b"\r\n+CSQ:5\r\n\r\nSBDRING\r\n\r\nOK\r\n"
        assert modem.ring_pending and modem.rings == 1
        assert modem.take_ring() and not modem.take_ring()
        # answering it: AT+SBDIXA fetches the message
        r = await modem.initiate_session(answer_ring=True)
        assert r.mt_received and emu.commands[-1] == "AT+SBDIXA"
        assert await modem.read_mt() == b"go deeper"

    run_with_emulator(run_virtual, scenario, IridiumSimConfig(ring_in_reply=True))


def test_an_unsolicited_ring_while_idle_is_found_before_the_next_reply(
    run_virtual: RunVirtual,
) -> None:
    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        await modem.init()
        emu.gateway.queue_mt(b"x")  # the ring goes out at once, nobody reading
        await asyncio.sleep(30)
        assert not modem.ring_pending
        assert await modem.command("AT") == []
        assert modem.take_ring()

    run_with_emulator(run_virtual, scenario)


def test_a_corrupted_mt_is_a_typed_error_and_the_driver_stays_in_step(
    run_virtual: RunVirtual,
) -> None:
    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        await modem.init(ring_alerts=False)
        emu.gateway.queue_mt(b"tampered with", corrupt=True)
        r = await modem.initiate_session()
        with pytest.raises(CorruptMtError, match="bad checksum"):
            await modem.read_mt(expected_length=r.mt_length)
        assert await modem.signal_quality() == 5  # the OK after the frame was consumed
        assert await modem.command("AT") == []

    run_with_emulator(run_virtual, scenario)


def test_sbdwb_result_codes_are_typed_errors(run_virtual: RunVirtual) -> None:
    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        loop = asyncio.get_running_loop()
        tap = Tap(emu)
        modem = IridiumModem(tap)
        await modem.init()
        # a bit flipped on the line: the modem computes another checksum
        tap.mangle = lambda d: d if d.startswith(b"AT") else bytes([d[0] ^ 1]) + d[1:]
        with pytest.raises(SbdWriteError, match=r"result 2 \(bad checksum\)") as info:
            await modem.write_mo(b"telemetry")
        assert info.value.code == 2 and emu.mo_buffer is None
        # the payload lost on the line: the modem gives up after 60 s
        tap.mangle = lambda d: d if d.startswith(b"AT") else b""
        t0 = loop.time()
        with pytest.raises(SbdWriteError) as info:
            await modem.write_mo(b"telemetry", timeout_s=70)
        assert info.value.code == 1 and loop.time() - t0 == pytest.approx(60)
        tap.mangle = None
        # a bad size is refused without a word to the modem, as the modem would (3)
        sent = len(tap.tx)
        for bad in (b"", bytes(341)):
            with pytest.raises(SbdWriteError) as info:
                await modem.write_mo(bad)
            assert info.value.code == 3
        assert len(tap.tx) == sent
        assert await modem.command("AT+SBDWB=341") == ["3"]  # the modem's own answer
        await modem.write_mo(b"telemetry")
        assert emu.mo_buffer == b"telemetry"

    run_with_emulator(run_virtual, scenario)


def test_a_hung_modem_times_out_naming_the_command_and_recovers_by_power_cycle(
    run_virtual: RunVirtual,
) -> None:
    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        loop = asyncio.get_running_loop()
        await modem.init()
        await modem.write_mo(b"lost in the hang")
        await asyncio.sleep(10)  # the modem hangs at t=5
        t0 = loop.time()
        with pytest.raises(ModemTimeout, match=r"^Iridium modem: AT\+CSQ: no answer within 5 s$"):
            await modem.signal_quality()
        assert loop.time() - t0 == pytest.approx(5.0)
        with pytest.raises(ModemTimeout) as info:
            await modem.command("AT", timeout_s=1)
        assert info.value.command == "AT"
        offs: list[float] = []
        line.on_change = _chain(line.on_change, lambda on: offs.append(loop.time()))
        t0 = loop.time()
        await modem.power_cycle(line)
        assert offs[1] - offs[0] == pytest.approx(2.5)  # off more than 2 s
        assert line.get() and emu.power_ups == 1
        assert loop.time() - t0 >= 2.5 + emu.config.boot_s
        assert not emu.echo and emu.ring_alerts  # re-initialised
        assert emu.mo_buffer is None  # lost with the power
        await modem.write_mo(b"again")
        assert (await modem.initiate_session()).mo_ok
        assert [m.payload for m in emu.gateway.mo] == [b"again"]

    run_with_emulator(run_virtual, scenario, IridiumSimConfig(hang_at_s=(5.0,)))


def _chain(
    first: Callable[[bool], None] | None, then: Callable[[bool], None]
) -> Callable[[bool], None]:
    def both(on: bool) -> None:
        if first is not None:
            first(on)
        then(on)

    return both


def test_a_slow_sbdix_is_bounded_by_its_own_longer_timeout(run_virtual: RunVirtual) -> None:
    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        loop = asyncio.get_running_loop()
        await modem.init()
        t0 = loop.time()
        assert (await modem.initiate_session()).mo_ok  # 40 s: longer than timeout_s
        assert loop.time() - t0 == pytest.approx(40)
        slow = IridiumModem(emu, sbdix_timeout_s=30)
        with pytest.raises(ModemTimeout, match=r"AT\+SBDIX: no answer within 30 s"):
            await slow.initiate_session()

    wall = time.monotonic()
    run_with_emulator(run_virtual, scenario, IridiumSimConfig(sbdix_s=40))
    assert time.monotonic() - wall < 1.0  # virtual time


def test_no_service_under_water(run_virtual: RunVirtual) -> None:
    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        await modem.init()
        assert await modem.signal_quality() == 0
        await modem.write_mo(b"x")
        r = await modem.initiate_session()
        assert r.no_service and not r.mo_ok and r.mt_status == 2
        assert emu.gateway.mo == []

    run_with_emulator(run_virtual, scenario, above_water=lambda: False)


def test_error_unknown_command_and_end_of_stream(run_virtual: RunVirtual) -> None:
    async def scenario(emu: IridiumEmulator, modem: IridiumModem, line: EmulatedGpioLine) -> None:
        with pytest.raises(ModemCommandError, match=r"AT\+BOGUS: ERROR"):
            await modem.command("AT+BOGUS")
        await modem.close()
        with pytest.raises(DeviceIOError, match="end of stream"):
            await modem.command("AT")

    run_with_emulator(run_virtual, scenario)


def test_power_on_waits_for_the_boot_and_gives_up_on_a_dead_modem(
    run_virtual: RunVirtual,
) -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        line = EmulatedGpioLine(loop.time)
        emu = IridiumEmulator(loop.time, power=line, config=IridiumSimConfig(boot_s=1.2))
        modem = IridiumModem(emu)
        await modem.power_on(line)
        assert 1.2 <= loop.time() <= 2.0 and not emu.echo
        # a line that powers nothing: the modem never answers
        dead = EmulatedGpioLine(loop.time)
        silent = IridiumModem(IridiumEmulator(loop.time, power=EmulatedGpioLine(loop.time)))
        t0 = loop.time()
        with pytest.raises(ModemTimeout, match=r"AT \(boot\): no answer within 3 s"):
            await silent.power_on(dead, boot_timeout_s=3)
        assert loop.time() - t0 == pytest.approx(3)

    run_virtual(main())


# -- reply formats the emulator does not produce ------------------------------------------


class Scripted:
    """A `ByteStream` that answers each command (its CR stripped) with canned bytes."""

    def __init__(self, replies: dict[bytes, bytes]) -> None:
        self.replies = replies
        self.out = bytearray()
        self.ready = asyncio.Event()

    async def receive(self, max_bytes: int = 4096) -> bytes:
        while not self.out:
            self.ready.clear()
            await self.ready.wait()
        data = bytes(self.out[:max_bytes])
        del self.out[:max_bytes]
        return data

    async def send(self, data: bytes) -> None:
        self.out += self.replies.get(data.rstrip(b"\r"), b"")
        self.ready.set()

    async def close(self) -> None:
        pass


def frame(payload: bytes, checksum: bytes | None = None) -> bytes:
    check = sbd_checksum(payload) if checksum is None else checksum
    return len(payload).to_bytes(2, "big") + payload + check


def test_sbdrb_with_echo_a_ring_first_and_ok_right_after_the_binary(
    run_virtual: RunVirtual,
) -> None:
    payload = b"\r\nSBDRING\r\nOK\r\n"  # text inside the binary must not confuse it
    stream = Scripted(
        {
            b"AT+SBDRB": b"AT+SBDRB\rSBDRING\r\n" + frame(payload) + b"OK\r\nSBDRING\r\n",
            b"AT": b"\r\nOK\r\n",
        }
    )

    async def main() -> None:
        modem = IridiumModem(stream)
        assert await modem.read_mt() == payload
        assert modem.take_ring() and modem.rings == 1
        assert await modem.command("AT") == []
        assert modem.rings == 2  # the ring after the OK, found before the next reply

    run_virtual(main())


def test_sbdrb_frames_that_are_wrong(run_virtual: RunVirtual) -> None:
    async def read(replies: bytes, expected: int | None = None) -> bytes | CorruptMtError:
        modem = IridiumModem(Scripted({b"AT+SBDRB": replies, b"AT": b"\r\nOK\r\n"}))
        try:
            got: bytes | CorruptMtError = await modem.read_mt(expected_length=expected, timeout_s=2)
        except CorruptMtError as exc:
            got = exc
        assert await modem.command("AT") == []  # in step afterwards
        return got

    async def main() -> list[bytes | CorruptMtError]:
        too_long = (MT_MAX_BYTES + 1).to_bytes(2, "big") + bytes(MT_MAX_BYTES + 3)
        return [
            await read(frame(b"abc") + b"\r\nOK\r\n"),
            await read(frame(b"abc") + b"\r\nOK\r\n", expected=4),
            await read(frame(b"abc", b"\x00\x00") + b"\r\nOK\r\n"),
            await read(too_long + b"\r\nOK\r\n"),
        ]

    good, short, checksum, long = run_virtual(main())
    assert good == b"abc"
    assert isinstance(short, CorruptMtError) and "length 3, +SBDIX said 4" in str(short)
    assert isinstance(checksum, CorruptMtError) and "bad checksum 0000" in str(checksum)
    assert isinstance(long, CorruptMtError) and f"length {MT_MAX_BYTES + 1} >" in str(long)
    # a frame shorter than its length says: given up at the timeout, as corrupted
    modem = IridiumModem(Scripted({b"AT+SBDRB": b"\x00\x64" + b"short"}))
    with pytest.raises(CorruptMtError, match="truncated"):
        run_virtual(modem.read_mt(timeout_s=2))


def test_lines_left_after_a_reply_are_not_taken_for_the_next_one(
    run_virtual: RunVirtual,
) -> None:
    # Arriving in one read with the OK of AT: a late +CSQ and its OK, and a ring.
    stream = Scripted(
        {
            b"AT": b"\r\nOK\r\n\r\n+CSQ:1\r\n\r\nSBDRING\r\n\r\nOK\r\n",
            b"AT+CSQ": b"\r\n+CSQ:3\r\n\r\nOK\r\n",
        }
    )

    async def main() -> tuple[int, bool]:
        modem = IridiumModem(stream)
        await modem.command("AT")
        return await modem.signal_quality(), modem.take_ring()

    assert run_virtual(main()) == (3, True)


# -- through SerialStream on a pseudo-terminal, against an independent emulator --------


async def open_modem(pty: PtyModem, timeout_s: float = 1.0) -> IridiumModem:
    stream = await serial_opener(pty.port, 19200, "Iridium modem")()
    return IridiumModem(stream, timeout_s=timeout_s, sbdix_timeout_s=timeout_s)


async def test_every_command_through_a_real_serial_port() -> None:
    t0 = time.monotonic()
    with PtyModem(ring_mid_reply=True) as pty:
        pty.queue_mt(b"\x01\x02 new mission \r\n")
        modem = await open_modem(pty)
        try:
            await modem.wait_ready(timeout_s=1.0)  # echo still on
            await modem.init()
            assert not pty.echo and pty.ring_alerts
            assert await modem.signal_quality() == 4
            payload = bytes(range(200))
            await modem.write_mo(payload)
            r = await modem.initiate_session()
            assert r == SbdixResult(0, 1, 1, 101, 17, 0)
            assert modem.take_ring()  # between +SBDIX and OK
            assert pty.received_mo == [(1, payload)]
            await modem.clear_mo()
            assert await modem.read_mt(expected_length=r.mt_length) == b"\x01\x02 new mission \r\n"
            r = await modem.initiate_session(answer_ring=True)
            assert r == SbdixResult(0, 1, 0, 0, 0, 0) and pty.received_mo == [(1, payload)]
            assert pty.commands[-1] == "AT+SBDIXA"
        finally:
            await modem.close()
    assert time.monotonic() - t0 < 2.0


async def test_corruption_and_silence_through_a_real_serial_port() -> None:
    with PtyModem(corrupt_mt=True) as pty:
        pty.queue_mt(b"abc")
        modem = await open_modem(pty, timeout_s=0.3)
        try:
            await modem.init()
            r = await modem.initiate_session()
            with pytest.raises(CorruptMtError):
                await modem.read_mt(expected_length=r.mt_length)
            assert await modem.command("AT") == []
            pty.power(False)
            with pytest.raises(ModemTimeout, match=r"AT\+CSQ: no answer within 0.3 s"):
                await modem.signal_quality()
        finally:
            await modem.close()
