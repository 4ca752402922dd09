"""The thruster board emulator, and the thruster frontend against it."""

from __future__ import annotations

import asyncio
import itertools
import logging
import random
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

import pytest

from seabotd.bus import Bus
from seabotd.config import ThrustersConfig
from seabotd.drivers.thrusters import STOP, ThrusterBoard, run_thrusters
from seabotd.errors import DeviceIOError
from seabotd.messages import DeviceHealth, ThrusterCommand
from seabotd.sim.i2c import EmulatedI2CBus, NackError
from seabotd.sim.thrusters import ThrusterBoardEmulator
from tests.conftest import RunVirtual, Windows

ADDRESS = 0x20


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


# ---------------------------------------------------------------- emulator alone


def test_records_pwm_and_stops_after_3_s_without_a_write() -> None:
    clock = Clock()
    emu = ThrusterBoardEmulator(clock)
    assert emu.pwm == (150, 150, 150) and not emu.running
    emu.write(0x00, bytes([170, 130, 150]))
    assert emu.pwm == (170, 130, 150)
    assert emu.efforts == (0.5, -0.5)
    clock.t = 2.99
    emu.write(0x00, b"")  # a bare register byte neither commands nor feeds
    emu.write(0x05, b"\x01")  # no ESC there
    assert emu.running
    clock.t = 3.0
    assert emu.pwm == (150, 150, 150) and emu.efforts == (0.0, 0.0)
    assert emu.watchdog_stops == 1
    emu.write(0x01, b"\xbe")  # consecutive registers: the second ESC alone
    assert emu.pwm == (150, 190, 150)
    clock.t = 10.0
    assert emu.watchdog_stops == 2
    assert [w[0] for w in emu.writes] == [0.0, 3.0]
    assert emu.read(0xC0, 1) == b"\x05"
    assert emu.read(0x00, 3) == bytes(3)


def test_nack_fault_drops_writes() -> None:
    clock = Clock()
    emu = ThrusterBoardEmulator(clock, Windows(("nack", 1.0, 2.0)))
    emu.write(0x00, bytes([160, 160, 150]))
    clock.t = 1.5
    with pytest.raises(NackError):
        emu.write(0x00, bytes([190, 190, 150]))
    with pytest.raises(NackError):
        emu.read(0xC0, 1)
    assert emu.pwm == (160, 160, 150)
    clock.t = 3.0
    assert emu.pwm == (150, 150, 150)  # the NACKed write did not feed the watchdog


def test_garbage_and_stuck_faults_on_reads_writes_still_land() -> None:
    clock = Clock()
    emu = ThrusterBoardEmulator(
        clock, Windows(("garbage", 1.0, 2.0), ("stuck", 2.0, 3.0)), rng=random.Random(1)
    )
    assert emu.read(0xC0, 2) == b"\x05\x00"
    clock.t = 1.5
    noise = [emu.read(0xC0, 2) for _ in range(10)]
    assert len(set(noise)) > 5
    emu.write(0x00, bytes([120, 180, 150]))
    assert emu.pwm == (120, 180, 150)
    clock.t = 2.5
    assert emu.read(0x00, 3) == b"\x05\x00\x00"  # the last block read, whatever the register
    emu.write(0x00, bytes([140, 160, 150]))
    assert emu.efforts == (-0.25, 0.25)


async def test_driver_against_the_emulator() -> None:
    loop = asyncio.get_running_loop()
    emu = ThrusterBoardEmulator(loop.time)
    board = ThrusterBoard(EmulatedI2CBus({ADDRESS: emu}), ThrustersConfig())
    await board.command(1.0, -0.25)
    assert emu.pwm == (190, 140, 150)
    await board.stop()
    assert emu.pwm == (150, 150, 150)
    nacking = ThrusterBoardEmulator(loop.time, Windows(("nack", 0.0, 1e9)))
    with pytest.raises(DeviceIOError):
        await ThrusterBoard(EmulatedI2CBus({ADDRESS: nacking}), ThrustersConfig()).stop()


# ---------------------------------------------------------------- frontend


@dataclass
class Run:
    emu: ThrusterBoardEmulator
    health: list[DeviceHealth] = field(default_factory=list)
    samples: list[tuple[float, tuple[int, ...]]] = field(default_factory=list)


Script = Callable[[Bus, Run], Awaitable[None]]


class FailingBus:
    """Raises a bug-like error (not a DeviceError) on the `fail_at`-th write only."""

    def __init__(self, inner: EmulatedI2CBus, fail_at: int) -> None:
        self.inner = inner
        self.fail_at = fail_at
        self.count = 0

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        self.count += 1
        if self.count == self.fail_at:
            raise RuntimeError("boom")
        await self.inner.write(address, register, data)

    async def read(self, address: int, register: int, length: int) -> bytes:
        return await self.inner.read(address, register, length)


def run_frontend(
    run_virtual: RunVirtual,
    script: Script,
    cfg: ThrustersConfig | None = None,
    faults: Windows | None = None,
    fail_at: int | None = None,
    sibling_fails_at: float | None = None,
    renew: bool = True,
) -> Run:
    """Run the thruster task under `script`; with `renew`, whatever command the script
    published last is renewed every 0.5 s, as the navigation task does."""
    cfg = cfg or ThrustersConfig()

    async def renewer(bus: Bus) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(0.5)
            latest = bus.latest(ThrusterCommand)
            if latest is not None:
                bus.publish(ThrusterCommand(loop.time(), latest.left, latest.right))

    async def sampler(run: Run) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(0.1)
            run.samples.append((loop.time(), run.emu.pwm))

    async def sibling(delay: float) -> None:
        await asyncio.sleep(delay)
        raise RuntimeError("another task failed")

    async def main() -> Run:
        loop = asyncio.get_running_loop()
        emu = ThrusterBoardEmulator(loop.time, faults)
        run = Run(emu)
        bus = Bus()
        sub = bus.subscribe(DeviceHealth, maxsize=1_000_000)
        emulated = EmulatedI2CBus({ADDRESS: emu})
        i2c = emulated if fail_at is None else FailingBus(emulated, fail_at)
        try:
            async with asyncio.TaskGroup() as tg:
                task = tg.create_task(run_thrusters(bus, i2c, cfg))
                watch = tg.create_task(sampler(run))
                renewing = tg.create_task(renewer(bus)) if renew else None
                if sibling_fails_at is not None:
                    tg.create_task(sibling(sibling_fails_at))
                await script(bus, run)
                task.cancel()
                watch.cancel()
                if renewing is not None:
                    renewing.cancel()
        finally:
            run.health = [m for m in sub.drain() if isinstance(m, DeviceHealth)]
        return run

    return run_virtual(main())


def command(left: float, right: float) -> ThrusterCommand:
    return ThrusterCommand(asyncio.get_running_loop().time(), left, right)


def test_active_command_is_rewritten_inside_the_board_watchdog(run_virtual: RunVirtual) -> None:
    async def script(bus: Bus, run: Run) -> None:
        await asyncio.sleep(1.0)
        bus.publish(command(0.5, 0.2))
        bus.publish(command(0.5, -0.5))  # only the newest counts
        await asyncio.sleep(60.0)

    run = run_frontend(run_virtual, script)
    writes = run.emu.writes
    assert writes[0] == (0.0, 0x00, STOP)
    assert writes[1][0] == pytest.approx(1.0) and writes[1][1:] == (0x00, bytes([170, 130, 150]))
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(writes[1:])]
    assert len(gaps) >= 59 and max(gaps[:-1]) == pytest.approx(1.0)
    assert run.emu.watchdog_stops == 0
    running = [pwm for t, pwm in run.samples if 1.0 < t < 61.0]
    assert running and all(pwm == (170, 130, 150) for pwm in running)
    assert [h.healthy for h in run.health] == [True]
    assert all(h.device == "thrusters" for h in run.health)


@pytest.mark.timeout(20)
@pytest.mark.parametrize("refresh_s", [0.3, 0.7, 2.5])
def test_any_refresh_period_is_kept(run_virtual: RunVirtual, refresh_s: float) -> None:
    # Periods that do not add up exactly in floating point must not stall the loop.
    async def script(bus: Bus, run: Run) -> None:
        bus.publish(command(-1.0, 1.0))
        await asyncio.sleep(30.0)

    run = run_frontend(run_virtual, script, cfg=ThrustersConfig(refresh_s=refresh_s))
    times = [w[0] for w in run.emu.writes[:-1]]  # the last one: the exit's stop
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert max(gaps) <= refresh_s + 1e-9 and min(gaps) >= refresh_s - 2e-3
    assert len(times) == pytest.approx(30.0 / refresh_s, abs=1.0)
    assert run.emu.watchdog_stops == 0


def test_zero_command_writes_stop_once(run_virtual: RunVirtual) -> None:
    async def script(bus: Bus, run: Run) -> None:
        bus.publish(command(0.3, 0.3))
        await asyncio.sleep(5.0)
        bus.publish(command(0.0, 0.0))
        await asyncio.sleep(20.0)
        assert run.emu.pwm == (150, 150, 150)
        bus.publish(command(0.0, 0.0))  # an unchanged stop is not rewritten
        await asyncio.sleep(5.0)

    run = run_frontend(run_virtual, script)
    after = [w for w in run.emu.writes if w[0] >= 4.9 and w[2] == STOP]
    assert [w[0] for w in after] == pytest.approx([5.0, 30.0])  # the change, then the exit
    assert not [w for w in run.emu.writes if w[0] > 5.001 and w[2] != STOP]
    assert run.emu.watchdog_stops == 0


def test_cancel_stops_the_thrusters(run_virtual: RunVirtual) -> None:
    async def script(bus: Bus, run: Run) -> None:
        bus.publish(command(1.0, 1.0))
        await asyncio.sleep(7.3)
        assert run.emu.pwm == (190, 190, 150)

    run = run_frontend(run_virtual, script)
    assert run.emu.writes[-1][0] == pytest.approx(7.3) and run.emu.writes[-1][2] == STOP
    assert run.emu.pwm == (150, 150, 150) and run.emu.watchdog_stops == 0


def test_another_task_failing_stops_the_thrusters(run_virtual: RunVirtual) -> None:
    emus: list[ThrusterBoardEmulator] = []

    async def script(bus: Bus, run: Run) -> None:
        emus.append(run.emu)
        bus.publish(command(0.8, -0.8))
        await asyncio.sleep(100.0)

    with pytest.raises(ExceptionGroup) as info:
        run_frontend(run_virtual, script, sibling_fails_at=4.2)
    assert info.group_contains(RuntimeError, match="another task failed")
    emu = emus[0]
    assert emu.writes[-1][0] == pytest.approx(4.2) and emu.writes[-1][2] == STOP
    assert emu.pwm == (150, 150, 150) and emu.watchdog_stops == 0


def test_an_error_inside_the_task_stops_the_thrusters(run_virtual: RunVirtual) -> None:
    emus: list[ThrusterBoardEmulator] = []

    async def script(bus: Bus, run: Run) -> None:
        emus.append(run.emu)
        bus.publish(command(0.8, -0.8))
        await asyncio.sleep(100.0)

    with pytest.raises(ExceptionGroup) as info:
        run_frontend(run_virtual, script, fail_at=4)  # the command, two refreshes, then the bug
    assert info.group_contains(RuntimeError, match="boom")
    emu = emus[0]
    active = bytes([182, 118, 150])
    assert [w[2] for w in emu.writes] == [active, active, active, STOP]
    assert emu.writes[-1][0] == pytest.approx(3.0) and emu.watchdog_stops == 0


def test_the_exit_stop_never_raises(
    run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    async def script(bus: Bus, run: Run) -> None:
        bus.publish(command(0.5, 0.5))
        await asyncio.sleep(10.0)

    with caplog.at_level(logging.WARNING, logger="seabotd.thrusters"):
        run = run_frontend(run_virtual, script, faults=Windows(("nack", 5.0, 1e9)))
    assert any("could not command stop" in r.getMessage() for r in caplog.records)
    assert [h.healthy for h in run.health] == [True, False]


def test_nack_fault_reports_down_once_and_up_once(
    run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    async def script(bus: Bus, run: Run) -> None:
        bus.publish(command(0.5, 0.5))
        await asyncio.sleep(30.0)

    with caplog.at_level(logging.INFO, logger="seabotd.thrusters"):
        run = run_frontend(run_virtual, script, faults=Windows(("nack", 10.0, 15.0)))
    assert [h.healthy for h in run.health] == [True, False, True]
    assert 10.0 <= run.health[1].time_s <= 11.0  # the first refresh inside the window
    assert 15.0 <= run.health[2].time_s <= 15.2  # retried every 0.2 s
    assert run.emu.watchdog_stops == 1  # 5 s without a landed write: the board stopped
    back = [pwm for t, pwm in run.samples if 15.25 < t < 30.0]
    assert back and all(pwm == (170, 170, 150) for pwm in back)
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1


@pytest.mark.parametrize("kind", ["garbage", "stuck"])
def test_read_faults_do_not_touch_the_write_only_driver(run_virtual: RunVirtual, kind: str) -> None:
    async def script(bus: Bus, run: Run) -> None:
        bus.publish(command(-0.5, 0.5))
        await asyncio.sleep(20.0)

    run = run_frontend(run_virtual, script, faults=Windows((kind, 5.0, 10.0)))
    assert [h.healthy for h in run.health] == [True]
    assert run.emu.watchdog_stops == 0
    assert all(pwm == (130, 170, 150) for t, pwm in run.samples if t < 20.0)


def test_a_command_nobody_renews_stops_the_thrusters(run_virtual: RunVirtual) -> None:
    """Navigation stalls after its first command: the board is no longer fed, and the
    task writes stop `command_stale_s` later (before the board's own 3 s watchdog)."""

    async def script(bus: Bus, run: Run) -> None:
        bus.publish(command(0.5, 0.5))
        await asyncio.sleep(10.0)

    run = run_frontend(run_virtual, script, renew=False)
    writes = run.emu.writes
    assert writes[1][2] == bytes([170, 170, 150])
    stop = next(w for w in writes[2:] if w[2] == STOP)
    assert 2.0 <= stop[0] <= 2.0 + ThrustersConfig().refresh_s + 1e-6
    assert [w for w in writes if w[0] > stop[0] and w[2] != STOP] == []
    assert run.emu.watchdog_stops == 0
