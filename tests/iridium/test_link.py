"""`run_session`: the session state machine with the real driver, against the project's
emulator on virtual time, and once through a real serial port against the independent
pty modem."""

from __future__ import annotations

import asyncio
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest

from seabotd.drivers.iridium import IridiumModem
from seabotd.hardware import serial_opener
from seabotd.iridium.link import run_session
from seabotd.iridium.session import SessionEnd, SessionRecord, SessionSettings
from seabotd.sim.gpio import EmulatedGpioLine
from seabotd.sim.iridium import IridiumEmulator, IridiumSimConfig
from tests.conftest import RunVirtual, Windows
from tests.iridium.pty_modem import PtyModem

MO = bytes(range(256)) + b"\r\nOK\r\nSBDRING\r\n" + bytes(range(69))  # 340 bytes


@dataclass
class Outcome:
    record: SessionRecord
    emulator: IridiumEmulator
    powered_at_end: bool
    handed_out: list[bytes]
    ended_at_s: float


def session(
    run_virtual: RunVirtual,
    mo: bytes = MO,
    budget_s: float = 600.0,
    config: IridiumSimConfig | None = None,
    settings: SessionSettings | None = None,
    setup: Callable[[IridiumEmulator], None] | None = None,
    **emulator: Any,
) -> Outcome:
    async def main() -> Outcome:
        loop = asyncio.get_running_loop()
        line = EmulatedGpioLine(loop.time)
        emu = IridiumEmulator(loop.time, config=config, power=line, **emulator)
        if setup is not None:
            setup(emu)
        modem = IridiumModem(emu)
        handed: list[bytes] = []
        record = await run_session(
            modem, line, mo, budget_s, settings=settings, on_mt=handed.append
        )
        return Outcome(record, emu, line.get(), handed, loop.time())

    return run_virtual(main())


def test_no_sky_retries_within_the_budget_and_returns_a_record(run_virtual: RunVirtual) -> None:
    wall = time.monotonic()
    out = session(run_virtual, budget_s=300, above_water=lambda: False)
    assert time.monotonic() - wall < 2.0
    r = out.record
    assert r.end is SessionEnd.BUDGET and not r.mo_sent and r.momsn is None
    assert len(r.attempts) >= 3
    assert all(a.result is not None and a.result.no_service for a in r.attempts)
    assert set(r.signal) == {0} and len(r.signal) > 1  # polled, then tried anyway
    starts = [a.time_s for a in r.attempts]
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert gaps == sorted(gaps) and gaps[0] < gaps[-1]  # backing off
    assert r.duration_s <= 300 and out.ended_at_s <= 300
    assert not out.powered_at_end and out.emulator.gateway.mo == []


def test_a_flaky_sky_eventually_lets_the_mo_through_byte_identical(
    run_virtual: RunVirtual,
) -> None:
    config = IridiumSimConfig(failure_probability=0.7, seed=4)
    out = session(run_virtual, budget_s=900, config=config)
    r = out.record
    assert r.end is SessionEnd.COMPLETE and r.mo_sent
    assert len(r.attempts) > 1 and not r.attempts[0].result.mo_ok  # type: ignore[union-attr]
    (stored,) = out.emulator.gateway.mo  # once: the buffer was cleared after it
    assert stored.payload == MO and stored.momsn == r.momsn == len(r.attempts)
    assert not out.powered_at_end and out.emulator.mo_buffer is None


def test_queued_mts_come_out_in_order_answering_the_ring(run_virtual: RunVirtual) -> None:
    mts = [b"\x01mission one", b"\x02" + bytes(269), b"\x03three\r\nOK\r\n"]

    def setup(emu: IridiumEmulator) -> None:
        for payload in mts:
            emu.gateway.queue_mt(payload)

    out = session(run_virtual, config=IridiumSimConfig(ring_in_reply=True), setup=setup)
    r = out.record
    assert r.end is SessionEnd.COMPLETE and r.mt == tuple(mts) and out.handed_out == mts
    assert out.emulator.gateway.mt_queued == 0
    assert "AT+SBDIXA" in out.emulator.commands
    assert [m.payload for m in out.emulator.gateway.mo] == [MO]  # not sent again
    assert [a.result.mt_queued for a in r.attempts if a.result] == [2, 1, 0]


def test_a_modem_that_hangs_is_power_cycled_and_the_session_completes(
    run_virtual: RunVirtual,
) -> None:
    config = IridiumSimConfig(hang_at_s=(4.0,))  # during the first SBDIX
    out = session(run_virtual, config=config)
    r = out.record
    assert r.end is SessionEnd.COMPLETE and r.mo_sent and r.power_cycles == 1
    assert out.emulator.hangs == 1 and out.emulator.power_ups == 2
    assert r.attempts[0].result is None and "AT+SBDIX: no answer within 90 s" in r.errors[0]
    assert [m.payload for m in out.emulator.gateway.mo] == [MO]
    assert 90 < r.duration_s < 120 and not out.powered_at_end


def test_a_modem_that_never_answers_ends_the_session_with_a_record(
    run_virtual: RunVirtual,
) -> None:
    out = session(run_virtual, budget_s=3600, faults=Windows(("off", 0.0, 1e9)))
    r = out.record
    assert r.end is SessionEnd.MODEM_SILENT and r.power_cycles == 2 and not r.mo_sent
    assert all("AT (boot): no answer" in e for e in r.errors) and len(r.errors) == 3
    assert r.duration_s == pytest.approx(10 + 2 * (2.5 + 10))
    assert not out.powered_at_end and out.emulator.power_ups == 3


def test_a_corrupted_mt_is_retried_then_counted_and_the_next_one_read(
    run_virtual: RunVirtual,
) -> None:
    def setup(emu: IridiumEmulator) -> None:
        emu.gateway.queue_mt(b"garbled", corrupt=True)
        emu.gateway.queue_mt(b"fine")

    out = session(run_virtual, setup=setup)
    r = out.record
    assert r.mt == (b"fine",) and r.mt_corrupted == 2 and r.mt_lost == 1
    assert r.end is SessionEnd.COMPLETE and any("corrupted MT" in e for e in r.errors)


def test_an_outage_then_service_within_the_budget(run_virtual: RunVirtual) -> None:
    config = IridiumSimConfig(outages=((0.0, 100.0),), sbdix_s=15.0)
    out = session(run_virtual, config=config)
    r = out.record
    codes = [a.result.mo_status for a in r.attempts if a.result]
    assert codes[-1] == 0 and set(codes[:-1]) == {32} and r.mo_sent
    assert out.emulator.gateway.mo[0].time_s >= 100


def test_cancelled_the_modem_is_switched_off(run_virtual: RunVirtual) -> None:
    async def main() -> tuple[bool, bool]:
        loop = asyncio.get_running_loop()
        line = EmulatedGpioLine(loop.time)
        emu = IridiumEmulator(loop.time, power=line, config=IridiumSimConfig(sbdix_s=30))
        task = asyncio.ensure_future(run_session(IridiumModem(emu), line, b"x", 600))
        await asyncio.sleep(10)
        on_during = line.get()
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return on_during, line.get()

    assert run_virtual(main()) == (True, False)


class PtyPower:
    """The pty modem's power line, as a `GpioLine`."""

    def __init__(self, modem: PtyModem) -> None:
        self.modem = modem
        self.level = False

    def set(self, active: bool) -> None:
        self.level = active
        self.modem.power(active)

    def get(self) -> bool:
        return self.level

    def close(self) -> None:
        pass


async def test_a_session_through_a_real_serial_port() -> None:
    t0 = time.monotonic()
    settings = SessionSettings(boot_timeout_s=1.0, command_timeout_s=1.0, sbdix_timeout_s=1.0)
    with PtyModem(powered=False, ring_mid_reply=True) as pty:
        pty.queue_mt(b"first MT")
        pty.queue_mt(b"second MT \x00\xff")
        power = PtyPower(pty)
        stream = await serial_opener(pty.port, 19200, "Iridium modem")()
        try:
            modem = IridiumModem(stream, timeout_s=1.0, sbdix_timeout_s=1.0)
            record = await run_session(modem, power, MO, 30.0, settings=settings)
        finally:
            await stream.close()
        assert record.end is SessionEnd.COMPLETE, record.detail
        assert pty.received_mo == [(1, MO)]  # byte-identical, and sent once
        assert record.mt == (b"first MT", b"second MT \x00\xff") and record.momsn == 1
        assert "AT+SBDIXA" in pty.commands  # the ring between +SBDIX and OK
        assert not power.level
    assert time.monotonic() - t0 < 2.0
