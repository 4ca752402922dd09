"""`run_gnss` against the emulator on virtual time, and a real capture through a pty."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import random
import tty
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from seabotd.bus import Bus
from seabotd.config import Config, GnssConfig
from seabotd.daemon import _gnss
from seabotd.drivers.gnss import run_gnss
from seabotd.drivers.serial import ByteStream, open_serial
from seabotd.errors import DeviceIOError
from seabotd.hardware import serial_opener
from seabotd.messages import DeviceHealth, GnssFix
from seabotd.sim.gnss import GnssEmulator, GnssState
from tests.conftest import RunVirtual

QUECTEL = Path(__file__).resolve().parents[1] / "data" / "nmea" / "quectel-l76k-nmea.log"
EPOCH = datetime(2026, 6, 1, 12, 0, 0, tzinfo=UTC)


class Window:
    def __init__(self, kind: str, start_s: float, end_s: float) -> None:
        self.kind, self.start_s, self.end_s = kind, start_s, end_s

    def active(self, t: float) -> str | None:
        return self.kind if self.start_s <= t < self.end_s else None


@dataclass
class Run:
    fixes: list[GnssFix]
    health: list[DeviceHealth]


def run_task(
    run_virtual: RunVirtual,
    duration_s: float,
    make_stream: Callable[[Callable[[], float]], ByteStream],
    cfg: GnssConfig | None = None,
    reopened: bool = False,
) -> Run:
    """`run_gnss` on the stream for `duration_s`; `reopened`: the daemon's GNSS task,
    which reopens the port (here: `make_stream` again) when `run_gnss` returns."""
    cfg = cfg or GnssConfig(timeout_s=3.0)

    async def main() -> Run:
        loop = asyncio.get_running_loop()
        bus = Bus()
        sub = bus.subscribe(GnssFix, DeviceHealth, maxsize=1_000_000)

        async def opener() -> ByteStream:
            return make_stream(loop.time)

        async with asyncio.TaskGroup() as tg:
            if reopened:
                task = tg.create_task(_gnss(bus, Config().model_copy(update={"gnss": cfg}), opener))
            else:
                task = tg.create_task(run_gnss(bus, make_stream(loop.time), cfg))
            await asyncio.sleep(duration_s)
            task.cancel()
        msgs = sub.drain()
        return Run(
            [m for m in msgs if isinstance(m, GnssFix)],
            [m for m in msgs if isinstance(m, DeviceHealth)],
        )

    return run_virtual(main())


def emulator(
    faults: Window | None = None, under_water: tuple[float, float] = (-1.0, -1.0), **kw: float
) -> Callable[[Callable[[], float]], ByteStream]:
    def make(now: Callable[[], float]) -> ByteStream:
        def state() -> GnssState:
            t = now()
            wet = under_water[0] <= t < under_water[1]
            return (EPOCH + timedelta(seconds=t), 48.4 + 1e-6 * t, -4.5, not wet, 0.0, 0.0)

        return GnssEmulator(now, state, random.Random(5), faults, **kw)

    return make


def test_publishes_one_fix_per_second_and_health_once(run_virtual: RunVirtual) -> None:
    run = run_task(run_virtual, 120.5, emulator(ubx_probability=0.2, corrupt_probability=0.0))
    assert len(run.fixes) == 121
    assert [f.time_s for f in run.fixes] == [float(k) for k in range(121)]
    assert all(f.fix_quality == 1 and f.lat_deg == pytest.approx(48.4, abs=1e-3) for f in run.fixes)
    assert run.fixes[60].utc == "2026-06-01T12:01:00Z"
    assert [(h.healthy, h.time_s, h.device) for h in run.health] == [(True, 0.0, "gnss")]


def test_corrupted_sentences_cost_no_epoch(run_virtual: RunVirtual) -> None:
    run = run_task(run_virtual, 100.5, emulator(corrupt_probability=0.3))
    # An epoch whose GGA or RMC was corrupted is given from the other one, a second late.
    assert 99 <= len(run.fixes) <= 101
    assert all(not math.isnan(f.lat_deg) for f in run.fixes)
    assert len(run.health) == 1


def test_silence_reports_down_then_up(run_virtual: RunVirtual) -> None:
    run = run_task(run_virtual, 30.5, emulator(Window("nack", 10.0, 20.0)))
    assert [(h.healthy, h.time_s) for h in run.health] == [(True, 0.0), (False, 12.0), (True, 20.0)]
    assert "no valid NMEA for 3 s" in run.health[1].reason
    assert [f.time_s for f in run.fixes if 9.5 < f.time_s < 20.5] == [20.0]  # none in the gap
    assert len(run.fixes) == 21


def test_garbage_is_survived_and_counts_as_silence(run_virtual: RunVirtual) -> None:
    run = run_task(run_virtual, 30.5, emulator(Window("garbage", 10.0, 20.0)))
    assert [h.healthy for h in run.health] == [True, False, True]
    assert 12.0 <= run.health[1].time_s <= 13.0
    assert all(not (9.5 < f.time_s < 19.5) for f in run.fixes)
    assert len(run.fixes) == 21


def test_under_water_publishes_no_position(run_virtual: RunVirtual) -> None:
    run = run_task(run_virtual, 20.5, emulator(under_water=(5.0, 15.0)))
    assert len(run.fixes) == 21
    for f in run.fixes:
        wet = 5.0 <= f.time_s < 15.0
        assert (f.fix_quality == 0) == wet and math.isnan(f.lat_deg) == wet
    # the receiver still talks (no fix is not silence)
    assert [h.healthy for h in run.health] == [True]


class Failing:
    """A stream that ends (b'') or fails with DeviceIOError, then recovers after `fail_s`."""

    def __init__(self, now: Callable[[], float], fail: str, fail_s: float) -> None:
        self.now, self.fail, self.fail_s = now, fail, fail_s
        self.calls: list[float] = []
        self.inner = emulator()(now)

    async def receive(self, max_bytes: int = 4096) -> bytes:
        if self.now() < self.fail_s:
            self.calls.append(self.now())
            if self.fail == "eof":
                return b""
            raise DeviceIOError("GNSS port /dev/ttyX: I/O error")
        return await self.inner.receive(max_bytes)

    async def send(self, data: bytes) -> None:
        pass

    async def close(self) -> None:
        pass


@pytest.mark.parametrize("fail", ["eof", "error"])
def test_end_of_stream_and_errors_reopen_the_port_every_second(
    run_virtual: RunVirtual, fail: str
) -> None:
    """`run_gnss` returns on end of stream or an error (a port that failed stays at end of
    stream) and the daemon's GNSS task reopens the port; health is one down, one up."""
    streams: list[Failing] = []

    def make(now: Callable[[], float]) -> ByteStream:
        if not streams:
            streams.append(Failing(now, fail, 4.5))
        return streams[0]

    alone = run_task(run_virtual, 10.5, make)
    assert streams[0].calls == [0.0] and alone.fixes == []  # returned: nothing reads on
    streams.clear()
    run = run_task(run_virtual, 10.5, make, reopened=True)
    assert streams[0].calls == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert [(h.healthy, h.time_s) for h in run.health] == [(False, 0.0), (True, 5.0)]
    reason = run.health[0].reason
    assert reason == ("end of stream" if fail == "eof" else "GNSS port /dev/ttyX: I/O error")
    assert [f.time_s for f in run.fixes] == [5.0, 6.0, 7.0, 8.0, 9.0, 10.0]


# ---------------------------------------------------------------- hardware backend


async def test_real_capture_through_a_pty_into_run_gnss() -> None:
    """The hardware path end to end: bytes on a (pseudo) UART, SerialStream, run_gnss."""
    master, slave = os.openpty()
    tty.setraw(master)
    os.set_blocking(master, False)
    data = QUECTEL.read_bytes()
    bus = Bus()
    sub = bus.subscribe(GnssFix, DeviceHealth, maxsize=100_000)
    msgs: list[GnssFix | DeviceHealth] = []
    cfg = GnssConfig(backend="hardware", port=os.ttyname(slave), baud=115200, timeout_s=0.5)
    stream = await open_serial(cfg.port, cfg.baud)
    try:
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(run_gnss(bus, stream, cfg))
            pos = 0
            async with asyncio.timeout(20.0):
                while pos < len(data):
                    try:
                        pos += os.write(master, data[pos : pos + 512])
                    except BlockingIOError:
                        await asyncio.sleep(0.002)
                    await asyncio.sleep(0)
                # then silence: health goes down and the last half epoch is flushed
                while not any(isinstance(m, DeviceHealth) and not m.healthy for m in msgs):
                    await sub.wait_message(0.05)
                    msgs += sub.drain()
            task.cancel()
    finally:
        await stream.close()
        os.close(master)
        os.close(slave)
    msgs += sub.drain()
    fixes = [m for m in msgs if isinstance(m, GnssFix)]
    health = [m for m in msgs if isinstance(m, DeviceHealth)]
    assert len(fixes) == 151
    assert all(f.fix_quality == 1 for f in fixes)
    assert fixes[0].utc == "2026-08-05T05:52:34Z"
    assert fixes[0].lat_deg == pytest.approx(47 + 39.71890 / 60, abs=1e-9)
    assert fixes[0].lon_deg == pytest.approx(-(122 + 19.58362 / 60), abs=1e-9)
    assert [h.healthy for h in health] == [True, False]


async def test_a_receiver_unplugged_and_plugged_back_is_read_again(tmp_path: Path) -> None:
    """A USB receiver that goes away (the port at end of stream, EIO) and comes back under
    the same name: the daemon's GNSS task reopens the port and fixes come again (it once
    read the dead stream for ever)."""
    data = QUECTEL.read_bytes()[:20_000]
    link = tmp_path / "gnss0"
    bus = Bus()
    sub = bus.subscribe(GnssFix, DeviceHealth, maxsize=100_000)
    cfg = Config().model_copy(
        update={"gnss": GnssConfig(backend="hardware", port=str(link), baud=115200, timeout_s=0.5)}
    )

    def plug() -> tuple[int, int]:
        master, slave = os.openpty()
        tty.setraw(master)
        os.set_blocking(master, False)
        with contextlib.suppress(FileNotFoundError):
            link.unlink()
        link.symlink_to(os.ttyname(slave))
        return master, slave

    async def stream(master: int) -> None:
        """A receiver talks all the time: the capture, again and again."""
        pos = 0
        while True:
            try:
                pos += os.write(master, data[pos % len(data) : pos % len(data) + 512])
            except BlockingIOError:
                await asyncio.sleep(0.002)
            except OSError:
                return  # unplugged
            await asyncio.sleep(0.001)

    seen: list[GnssFix | DeviceHealth] = []

    async def fixes_after(t0: float) -> int:
        async with asyncio.timeout(15.0):
            while True:
                await sub.wait_message(0.05)
                seen.extend(sub.drain())
                got = [m for m in seen if isinstance(m, GnssFix) and m.time_s > t0]
                if got:
                    return len(got)

    loop = asyncio.get_running_loop()
    master, slave = plug()
    task = asyncio.create_task(_gnss(bus, cfg, serial_opener(str(link), 115200, "GNSS")))
    talk = asyncio.create_task(stream(master))
    try:
        assert await fixes_after(0.0)
        talk.cancel()
        os.close(master)  # unplugged
        os.close(slave)
        await asyncio.sleep(0.2)
        master, slave = plug()  # back, under the same name
        t0 = loop.time()
        talk = asyncio.create_task(stream(master))
        assert await fixes_after(t0)
        # Health said once that it was gone and once that it was back.
        assert [m.healthy for m in seen if isinstance(m, DeviceHealth)] == [True, False, True]
    finally:
        for t in (task, talk):
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await t
        os.close(master)
        os.close(slave)
