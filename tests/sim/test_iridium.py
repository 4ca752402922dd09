"""The Iridium modem emulator at the byte level: what a 9602 sends back for each command,
its gateway's counters, its sky, its power line and its faults (virtual time)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Coroutine
from typing import Any

import pytest

from seabotd.drivers.serial import ByteStream
from seabotd.iridium.at import sbd_checksum
from seabotd.sim.gpio import EmulatedGpioLine
from seabotd.sim.iridium import IridiumEmulator, IridiumSimConfig, MoMessage, SbdGateway
from tests.conftest import RunVirtual, Windows


async def talk(stream: ByteStream, data: bytes, quiet_s: float = 1.0) -> bytes:
    """Send `data`, then collect what arrives until nothing has for `quiet_s`."""
    await stream.send(data)
    got = b""
    while True:
        try:
            async with asyncio.timeout(quiet_s):
                got += await stream.receive()
        except TimeoutError:
            return got


def sbdix(mo: int, momsn: int, mt: int = 0, mtmsn: int = 0, length: int = 0, q: int = 0) -> bytes:
    return f"\r\n+SBDIX: {mo}, {momsn}, {mt}, {mtmsn}, {length}, {q}\r\n\r\nOK\r\n".encode()


OK = b"\r\nOK\r\n"


def run(
    run_virtual: RunVirtual,
    scenario: Callable[[IridiumEmulator], Coroutine[Any, Any, Any]],
    config: IridiumSimConfig | None = None,
    *,
    echo_off: bool = True,
    **kwargs: Any,
) -> Any:
    async def main() -> Any:
        loop = asyncio.get_running_loop()
        emu = IridiumEmulator(loop.time, config=config, **kwargs)
        if echo_off:
            assert await talk(emu, b"ATE0\r") == b"ATE0\r" + OK
        return await scenario(emu)

    return run_virtual(main())


def test_echo_is_on_after_power_up_and_ate0_turns_it_off(run_virtual: RunVirtual) -> None:
    async def scenario(emu: IridiumEmulator) -> None:
        assert await talk(emu, b"AT\r") == b"AT\r" + OK
        assert await talk(emu, b"ATE0\r") == b"ATE0\r" + OK
        assert await talk(emu, b"AT\r") == OK
        assert await talk(emu, b"at+bogus\r") == b"\r\nERROR\r\n"
        assert await talk(emu, b"hello\r") == b""  # not a command: ignored
        assert await talk(emu, b"ATE1\r") == OK
        assert await talk(emu, b"AT+SBDMTA?\r") == b"AT+SBDMTA?\r\r\n+SBDMTA:0\r\n" + OK

    run(run_virtual, scenario, echo_off=False)


def test_sbdwb_ready_payload_checksum_and_result_codes(run_virtual: RunVirtual) -> None:
    async def scenario(emu: IridiumEmulator) -> None:
        loop = asyncio.get_running_loop()
        payload = b"\x00\rAT\r\n\xff"
        assert await talk(emu, b"AT+SBDWB=7\r") == b"\r\nREADY\r\n"
        assert await talk(emu, payload + sbd_checksum(payload)) == b"\r\n0\r\n" + OK
        assert emu.mo_buffer == payload
        assert await talk(emu, b"AT+SBDWB=7\r") == b"\r\nREADY\r\n"
        assert await talk(emu, payload + b"\x00\x00") == b"\r\n2\r\n" + OK  # bad checksum
        assert emu.mo_buffer == payload  # unchanged
        for size in (b"0", b"341", b"x"):
            assert await talk(emu, b"AT+SBDWB=" + size + b"\r") == b"\r\n3\r\n" + OK
        t0 = loop.time()
        assert await talk(emu, b"AT+SBDWB=7\r") == b"\r\nREADY\r\n"
        assert await talk(emu, b"abc", quiet_s=100) == b"\r\n1\r\n" + OK  # 3 bytes only
        assert loop.time() - t0 == pytest.approx(60 + 100)
        assert await talk(emu, b"AT\r") == OK  # back in command mode
        assert await talk(emu, b"AT+SBDD0\r") == b"\r\n0\r\n" + OK
        assert emu.mo_buffer is None

    run(run_virtual, scenario)


def test_sbdix_takes_its_time_on_the_loop_clock_and_no_wall_time(
    run_virtual: RunVirtual,
) -> None:
    async def scenario(emu: IridiumEmulator) -> None:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await emu.send(b"AT+SBDIX\r")
        await emu.send(b"AT\r")  # the modem is busy: ignored
        reply = await emu.receive()
        assert loop.time() - t0 == pytest.approx(25.0)
        assert reply == sbdix(0, 0)  # no MO: the MOMSN does not move
        assert await talk(emu, b"AT+CSQF\r") == b"\r\n+CSQF:3\r\n" + OK

    wall = time.monotonic()
    run(run_virtual, scenario, IridiumSimConfig(sbdix_s=25.0, csq=3))
    assert time.monotonic() - wall < 1.0


def test_momsn_counts_every_attempt_with_an_mo_and_the_gateway_keeps_what_got_through(
    run_virtual: RunVirtual,
) -> None:
    outage = (0.0, 20.0)

    async def scenario(emu: IridiumEmulator) -> None:
        loop = asyncio.get_running_loop()
        payload = b"telemetry"
        await talk(emu, b"AT+SBDWB=9\r")
        await talk(emu, payload + sbd_checksum(payload))
        assert await talk(emu, b"AT+CSQ\r") == b"\r\n+CSQ:0\r\n" + OK
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(32, 1, 2)  # during the outage
        await asyncio.sleep(20 - loop.time())
        assert await talk(emu, b"AT+CSQ\r") == b"\r\n+CSQ:5\r\n" + OK
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(0, 2)
        t_sent = loop.time() - 10
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(0, 3)  # sent again: not cleared
        await talk(emu, b"AT+SBDD0\r")
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(0, 3)  # nothing to send
        assert [(m.momsn, m.payload) for m in emu.gateway.mo] == [(2, payload), (3, payload)]
        assert [m.time_s for m in emu.gateway.mo] == pytest.approx([t_sent, t_sent + 18])
        assert isinstance(emu.gateway.mo[0], MoMessage)
        assert emu.sbdix_count == 4

    run(run_virtual, scenario, IridiumSimConfig(outages=(outage,), sbdix_s=8.0, csq_s=0.0))


def test_no_service_while_the_antenna_is_under_water(run_virtual: RunVirtual) -> None:
    wet = [True]

    async def scenario(emu: IridiumEmulator) -> None:
        assert not emu.service()
        assert await talk(emu, b"AT+CSQ\r") == b"\r\n+CSQ:0\r\n" + OK
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(32, 0, 2)
        wet[0] = False
        assert emu.service()
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(0, 0)

    run(run_virtual, scenario, above_water=lambda: not wet[0])


def test_an_mt_is_delivered_numbered_and_read_as_a_binary_frame(run_virtual: RunVirtual) -> None:
    gateway = SbdGateway()

    async def scenario(emu: IridiumEmulator) -> None:
        assert gateway.queue_mt(b"first") == 1
        assert gateway.queue_mt(b"second") == 2
        assert await talk(emu, b"AT+SBDRB\r") == b"\x00\x00\x00\x00" + OK  # empty buffer
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(0, 0, 1, 1, 5, 1)
        assert await talk(emu, b"AT+SBDRB\r") == b"\x00\x05first" + sbd_checksum(b"first") + OK
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(0, 0, 1, 2, 6, 0)
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(0, 0)
        assert await talk(emu, b"AT+SBDD1\r") == b"\r\n0\r\n" + OK
        assert await talk(emu, b"AT+SBDRB\r") == b"\x00\x00\x00\x00" + OK
        assert [m.payload for m in gateway.mt_delivered] == [b"first", b"second"]
        with pytest.raises(ValueError):
            gateway.queue_mt(bytes(271))

    run(run_virtual, scenario, gateway=gateway)


def test_a_corrupted_mt_has_a_wrong_checksum(run_virtual: RunVirtual) -> None:
    async def scenario(emu: IridiumEmulator) -> None:
        emu.gateway.queue_mt(b"mission", corrupt=True)
        await talk(emu, b"AT+SBDIX\r", 10)
        frame = await talk(emu, b"AT+SBDRB\r")
        assert frame[:9] == b"\x00\x07mission" and frame.endswith(OK)
        assert frame[9:11] != sbd_checksum(b"mission")

    run(run_virtual, scenario)


def test_ring_alerts_at_once_or_between_the_lines_of_the_next_reply(
    run_virtual: RunVirtual,
) -> None:
    async def at_once(emu: IridiumEmulator) -> None:
        emu.gateway.queue_mt(b"a")  # ring alerts are off after power-up: no ring
        assert await talk(emu, b"AT\r") == OK
        assert await talk(emu, b"AT+SBDMTA=1\r") == OK + b"\r\nSBDRING\r\n"  # one is owed
        emu.gateway.queue_mt(b"b")
        assert await emu.receive() == b"\r\nSBDRING\r\n"  # unsolicited, while idle

    run(run_virtual, at_once)

    async def in_reply(emu: IridiumEmulator) -> None:
        assert await talk(emu, b"AT+SBDMTA=1\r") == OK
        emu.gateway.queue_mt(b"a")
        assert await talk(emu, b"AT\r") == OK  # one line: the ring waits
        assert await talk(emu, b"AT+CSQF\r") == b"\r\n+CSQF:5\r\n\r\nSBDRING\r\n" + OK
        assert await talk(emu, b"AT+CSQF\r") == b"\r\n+CSQF:5\r\n" + OK  # once

    run(run_virtual, in_reply, IridiumSimConfig(ring_in_reply=True))

    async def no_service(emu: IridiumEmulator) -> None:
        assert await talk(emu, b"AT+SBDMTA=1\r") == OK
        emu.gateway.queue_mt(b"a")
        assert await talk(emu, b"AT\r") == OK  # no ring without the sky

    run(run_virtual, no_service, above_water=lambda: False)


def test_flaky_sky_is_seeded(run_virtual: RunVirtual) -> None:
    def codes(seed: int) -> list[int]:
        async def scenario(emu: IridiumEmulator) -> list[int]:
            out = []
            for _ in range(30):
                reply = await talk(emu, b"AT+SBDIX\r", 10)
                out.append(int(reply.split(b":")[1].split(b",")[0]))
            return out

        cfg = IridiumSimConfig(failure_probability=0.5, seed=seed)
        result: list[int] = run(run_virtual, scenario, cfg)
        return result

    first = codes(1)
    assert first == codes(1)
    assert first != codes(2)
    assert 0 in first and set(first) - {0} <= {10, 13, 17, 18} and len(set(first)) > 1
    assert 5 <= first.count(0) <= 25


def test_power_line_off_deaf_while_booting_buffers_lost_momsn_kept(
    run_virtual: RunVirtual,
) -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        line = EmulatedGpioLine(loop.time)
        emu = IridiumEmulator(loop.time, power=line, config=IridiumSimConfig(boot_s=1.5))
        assert not emu.powered
        assert await talk(emu, b"AT\r") == b""  # off
        line.set(True)
        assert await talk(emu, b"AT\r", 1.0) == b""  # booting
        await asyncio.sleep(0.5)
        assert await talk(emu, b"AT\r") == b"AT\r" + OK
        await talk(emu, b"ATE0\rAT+SBDWB=1\r")
        await talk(emu, b"x" + sbd_checksum(b"x"))
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(0, 1)
        line.set(False)
        line.set(True)
        await asyncio.sleep(2)
        assert emu.mo_buffer is None and emu.echo and emu.momsn == 1
        await talk(emu, b"ATE0\rAT+SBDWB=1\r")
        await talk(emu, b"y" + sbd_checksum(b"y"))
        assert await talk(emu, b"AT+SBDIX\r", 10) == sbdix(0, 2)
        # switched off in the middle of an SBDIX: no answer, ever
        await emu.send(b"AT+SBDIX\r")
        await asyncio.sleep(1)
        line.set(False)
        assert await talk(emu, b"", 20) == b""
        assert [m.payload for m in emu.gateway.mo] == [b"x", b"y"]
        assert emu.power_ups == 2

    run_virtual(main())


def test_a_hung_modem_answers_nothing_until_power_cycled(run_virtual: RunVirtual) -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        line = EmulatedGpioLine(loop.time, initial=True)
        cfg = IridiumSimConfig(hang_at_s=(10.0,), boot_s=1.0)
        emu = IridiumEmulator(loop.time, power=line, config=cfg)
        assert await talk(emu, b"AT\r") == b"AT\r" + OK
        await emu.send(b"AT+SBDIX\r")  # answers at 8 s, before the hang
        await asyncio.sleep(12)
        assert emu.hung and emu.hangs == 1
        assert await emu.receive() == b"AT+SBDIX\r" + sbdix(0, 0)  # sent before: still there
        assert await talk(emu, b"AT\r", 60) == b""
        line.set(False)
        await asyncio.sleep(2.5)
        line.set(True)
        await asyncio.sleep(1.0)
        assert await talk(emu, b"AT\r") == b"AT\r" + OK
        assert not emu.hung

    run_virtual(main())


def test_faults_off_garbage_stuck_and_hang(run_virtual: RunVirtual) -> None:
    faults = Windows(("off", 10, 20), ("garbage", 20, 30), ("stuck", 30, 40), ("hang", 50, 51))

    async def scenario(emu: IridiumEmulator) -> None:
        loop = asyncio.get_running_loop()
        await asyncio.sleep(10 - loop.time())
        assert await talk(emu, b"AT\r") == b""
        await asyncio.sleep(20 - loop.time())
        noise = await talk(emu, b"AT+CSQF\r")
        assert len(noise) == len(b"\r\n+CSQF:5\r\n" + OK) and noise != b"\r\n+CSQF:5\r\n" + OK
        await asyncio.sleep(30 - loop.time())
        assert await talk(emu, b"AT+CSQF\r") == b"\r\n+CSQF:5\r\n" + OK
        assert await talk(emu, b"AT+SBDD0\r") == b"\r\n+CSQF:5\r\n" + OK  # the same again
        await asyncio.sleep(40 - loop.time())
        assert await talk(emu, b"AT+SBDD0\r") == b"\r\n0\r\n" + OK
        await asyncio.sleep(50 - loop.time())
        assert await talk(emu, b"AT\r") == b""
        await asyncio.sleep(60 - loop.time())
        assert await talk(emu, b"AT\r") == b""  # still hung after the window
        assert emu.hung
        emu.set_power(False)
        emu.set_power(True)
        await asyncio.sleep(1.0)
        assert await talk(emu, b"AT\r") == b"AT\r" + OK

    run(run_virtual, scenario, faults=faults)


def test_close_ends_the_stream(run_virtual: RunVirtual) -> None:
    async def scenario(emu: IridiumEmulator) -> None:
        pending = asyncio.ensure_future(emu.receive())
        await asyncio.sleep(1)
        await emu.close()
        assert await pending == b""
        assert await emu.receive() == b""
        await emu.send(b"AT\r")  # ignored
        with pytest.raises(ValueError):
            await emu.receive(0)

    run(run_virtual, scenario)


@pytest.mark.parametrize(
    "bad",
    [
        {"failure_probability": 1.5},
        {"corrupt_mt_probability": -0.1},
        {"csq": 6},
        {"sbdix_s": -1.0},
        {"failure_codes": (0,)},
        {"failure_codes": (32,)},
        {"failure_codes": ()},
        {"outages": ((10.0, 5.0),)},
    ],
)
def test_config_is_checked(bad: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        IridiumSimConfig(**bad)
