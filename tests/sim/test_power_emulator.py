"""The power board emulator and battery model, and the power frontend against them."""

from __future__ import annotations

import asyncio
import logging
import random
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field

import pytest

from seabotd.bus import Bus
from seabotd.config import PowerConfig
from seabotd.drivers.power import (
    EMERGENCY_FLASHES,
    SURFACE_FLASHES,
    PowerBoard,
    decode_voltages,
    encode_voltages,
    led_pattern,
    remaining_energy_wh,
    run_power,
)
from seabotd.errors import DeviceIOError
from seabotd.messages import BatteryState, DeviceHealth
from seabotd.sim.i2c import EmulatedI2CBus, NackError
from seabotd.sim.power import BatteryModel, PowerBoardEmulator
from tests.conftest import RunVirtual, Windows

ADDRESS = 0x39
CAPACITY_WH = 226.0


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


# ---------------------------------------------------------------- battery model


def test_battery_model_follows_the_curve_and_drains() -> None:
    model = BatteryModel(CAPACITY_WH)
    assert model.volts() == pytest.approx((12.6,) * 4)
    assert model.remaining_wh == pytest.approx(CAPACITY_WH)
    model.drain(113.0)
    assert model() == pytest.approx((11.1,) * 4)  # 50 %: 3.7 V per cell
    assert model.soc() == pytest.approx((0.5,) * 4)
    model.drain(1000.0)
    assert model.remaining_wh == 0.0
    assert model.volts() == pytest.approx((9.9,) * 4)
    with pytest.raises(ValueError):
        model.drain(-1.0)
    mixed = BatteryModel(200.0, cells_per_pack=4, soc=(1.0, 0.25, 0.5, 0.0))
    assert mixed.volts() == pytest.approx((16.8, 14.4, 14.8, 13.2))
    assert mixed.remaining_wh == pytest.approx(87.5)
    mixed.drain(20.0)  # 5 Wh from each pack; the empty one gives nothing
    assert mixed.remaining_wh == pytest.approx(72.5)
    with pytest.raises(ValueError):
        BatteryModel(200.0, soc=(1.0, 1.0))


# ---------------------------------------------------------------- emulator alone


def test_registers_are_byte_exact() -> None:
    clock = Clock()
    emu = PowerBoardEmulator(clock, lambda: (11.09375, 12.0, 15.984375, 10.0))
    volts = bytes([0xC6, 0x02, 0x00, 0x03, 0xFF, 0x03, 0x80, 0x02])
    assert emu.read(0x00, 8) == volts
    assert emu.read(0x00, 10) == volts + b"\x00\x01"  # flash off, power on
    assert emu.read(0x06, 2) == bytes([0x80, 0x02])
    assert emu.read(0xC0, 1) == b"\x09"
    assert emu.read(0xC0, 2) == b"\x09\x00"
    assert emu.read(0x42, 3) == bytes(3)
    emu.write(0x02, b"\x05")
    emu.write(0x01, b"\x01")
    assert emu.read(0x08, 2) == b"\x01\x01"
    assert (emu.flash_on, emu.flash_count) == (True, 5)
    emu.write(0x03, bytes([1, 2, 5]))  # consecutive registers: h, m, s
    assert emu.wakeup_hms == [1, 2, 5] and emu.wakeup_s == 3725
    emu.write(0x06, b"\x0a")
    emu.write(0x07, b"\x1e")
    assert (emu.cut_delay_s, emu.watchdog_min) == (10, 30)
    emu.write(0x07, b"")  # a bare register byte is ignored
    emu.write(0x07, b"\x00")  # 0 minutes is not a watchdog
    assert emu.watchdog_min == 30


def test_watchdog_fires_after_its_minutes_without_a_read() -> None:
    clock = Clock()
    emu = PowerBoardEmulator(clock, BatteryModel(CAPACITY_WH))
    clock.t = 3599.0
    assert emu.pi_power_cycles == 0
    emu.read(0x00, 8)  # feeds it
    emu.write(0x01, b"\x01")  # writes do not
    clock.t = 3599.0 + 3599.9
    assert not emu.pi_power_cycled
    clock.t = 3599.0 + 3600.0
    assert emu.pi_power_cycles == 1 and emu.power_cycle_times == [7199.0]
    clock.t = 7199.0 + 2 * 3600.0 + 1.0  # it restarts each time it fires
    assert emu.power_cycle_times == [7199.0, 10799.0, 14399.0]
    emu.write(0x07, b"\x02")
    emu.read(0xC0, 1)
    clock.t += 120.0
    assert emu.pi_power_cycles == 4


def test_nacked_reads_do_not_feed_the_watchdog() -> None:
    clock = Clock()
    emu = PowerBoardEmulator(clock, BatteryModel(CAPACITY_WH), Windows(("nack", 0.0, 1e9)))
    for t in range(0, 3600, 10):
        clock.t = float(t)
        with pytest.raises(NackError):
            emu.read(0x00, 8)
        with pytest.raises(NackError):
            emu.write(0x07, b"\x05")
    clock.t = 3600.0
    assert emu.pi_power_cycles == 1 and emu.watchdog_min == 60


def test_sleep_request_cuts_then_wakes_and_pauses_the_watchdog() -> None:
    clock = Clock()
    emu = PowerBoardEmulator(clock, BatteryModel(CAPACITY_WH))
    emu.write(0x07, b"\x01")
    emu.write(0x03, bytes([0, 1, 0]))  # wake up 60 s after the cut
    emu.write(0x06, b"\x0a")  # cut 10 s after the request
    emu.write(0x00, b"\x02")
    assert emu.sleep_requested and emu.pi_powered
    assert emu.read(0x09, 1) == b"\x02"
    clock.t = 9.9
    assert emu.pi_powered
    clock.t = 10.0
    assert not emu.pi_powered
    clock.t = 69.9
    assert not emu.pi_powered and emu.pi_power_cycles == 0  # 60 s passed, but off
    clock.t = 70.0
    assert emu.pi_powered and not emu.sleep_requested and emu.wakeups == 1
    clock.t = 129.9
    assert emu.pi_power_cycles == 0  # the count restarted at the wake-up
    clock.t = 130.0
    assert emu.power_cycle_times == [130.0]
    emu.write(0x00, b"\x02")
    emu.write(0x00, b"\x01")  # power on again: the request is withdrawn
    clock.t = 1000.0
    assert emu.pi_powered and emu.wakeups == 1


def test_nack_fault_nacks_every_transfer() -> None:
    clock = Clock()
    emu = PowerBoardEmulator(clock, BatteryModel(CAPACITY_WH), Windows(("nack", 1.0, 2.0)))
    emu.read(0x00, 8)
    clock.t = 1.5
    with pytest.raises(NackError):
        emu.read(0x00, 8)
    with pytest.raises(NackError):
        emu.write(0x07, b"\x05")
    clock.t = 2.0
    emu.write(0x07, b"\x05")
    assert emu.watchdog_min == 5


def test_garbage_fault_is_random_and_reproducible() -> None:
    def garbage(rng: random.Random | None) -> list[bytes]:
        clock = Clock()
        faults = Windows(("garbage", 1.0, 2.0))
        emu = PowerBoardEmulator(clock, BatteryModel(CAPACITY_WH), faults, rng=rng)
        good = emu.read(0x00, 8)
        clock.t = 1.5
        reads = [emu.read(0x00, 8) for _ in range(20)] + [emu.read(0xC0, 1)]
        emu.write(0x01, b"\x01")  # writes still land
        assert emu.flash_on
        clock.t = 2.0
        assert emu.read(0x00, 8) == good
        return reads

    reads = garbage(None)
    assert len(set(reads[:20])) == 20 and all(len(r) == 8 for r in reads[:20])
    assert garbage(None) == reads
    assert garbage(random.Random(7)) != reads


def test_stuck_fault_repeats_the_last_read_block() -> None:
    clock = Clock()
    model = BatteryModel(CAPACITY_WH)
    emu = PowerBoardEmulator(clock, model, Windows(("stuck", 10.0, 20.0)))
    block = emu.read(0x00, 8)
    clock.t = 10.0
    model.drain(113.0)
    assert emu.read(0x00, 8) == block  # the pack changed, the answer did not
    assert emu.read(0xC0, 1) == block[:1]  # whatever the register
    emu.write(0x07, b"\x05")
    assert emu.watchdog_min == 5
    clock.t = 20.0
    assert decode_voltages(emu.read(0x00, 8)) == pytest.approx((11.1,) * 4, abs=0.01)
    assert emu.read(0xC0, 1) == b"\x09"
    clock.t = 25.0
    emu2 = PowerBoardEmulator(clock, model, Windows(("stuck", 0.0, 100.0)))
    assert emu2.read(0x00, 8) == bytes(8)  # nothing was read before: zeros


async def test_driver_against_the_emulator() -> None:
    loop = asyncio.get_running_loop()
    model = BatteryModel(CAPACITY_WH, soc=(1.0, 0.5, 1.0, 0.0))
    emu = PowerBoardEmulator(loop.time, model)
    board = PowerBoard(EmulatedI2CBus({ADDRESS: emu}), PowerConfig())
    assert await board.check_version() == 0x09
    assert await board.read_voltages() == decode_voltages(encode_voltages((12.6, 11.1, 12.6, 9.9)))
    await board.set_watchdog(7)
    await board.request_sleep(3725, 30)
    assert (emu.watchdog_min, emu.wakeup_s, emu.cut_delay_s, emu.sleep_requested) == (
        7,
        3725,
        30,
        True,
    )
    await board.flash(4)
    assert (emu.flash_on, emu.flash_count) == (True, 4)
    nacking = PowerBoardEmulator(loop.time, model, Windows(("nack", 0.0, 1e9)))
    with pytest.raises(DeviceIOError):
        await PowerBoard(EmulatedI2CBus({ADDRESS: nacking}), PowerConfig()).read_block()


# ---------------------------------------------------------------- frontend


@dataclass
class Run:
    emu: PowerBoardEmulator
    states: list[BatteryState] = field(default_factory=list)
    health: list[DeviceHealth] = field(default_factory=list)


Script = Callable[[Bus, Run], Awaitable[None]]


def run_frontend(
    run_virtual: RunVirtual,
    script: Script,
    cfg: PowerConfig | None = None,
    battery: Callable[[], Sequence[float]] | None = None,
    faults: Windows | None = None,
    alive: Callable[[float], bool] = lambda t: True,
    led: Callable[[], int] | None = None,
) -> Run:
    cfg = cfg or PowerConfig(period_s=1.0)

    async def main() -> Run:
        loop = asyncio.get_running_loop()
        emu = PowerBoardEmulator(loop.time, battery or BatteryModel(CAPACITY_WH), faults)
        run = Run(emu)
        bus = Bus()
        sub = bus.subscribe(BatteryState, DeviceHealth, maxsize=1_000_000)
        i2c = EmulatedI2CBus({ADDRESS: emu})
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(
                run_power(bus, i2c, cfg, CAPACITY_WH, lambda: alive(loop.time()), led=led)
            )
            await script(bus, run)
            task.cancel()
        for m in sub.drain():
            if isinstance(m, BatteryState):
                run.states.append(m)
            elif isinstance(m, DeviceHealth):
                run.health.append(m)
        return run

    return run_virtual(main())


def sleep_for(seconds: float) -> Script:
    async def script(bus: Bus, run: Run) -> None:
        await asyncio.sleep(seconds)

    return script


def test_publishes_battery_state_every_period(run_virtual: RunVirtual) -> None:
    model = BatteryModel(CAPACITY_WH, soc=(1.0, 0.5, 1.0, 1.0))
    run = run_frontend(
        run_virtual, sleep_for(10.5), cfg=PowerConfig(period_s=1.0, watchdog_min=15), battery=model
    )
    assert [s.time_s for s in run.states] == [float(t) for t in range(11)]
    s = run.states[-1]
    assert (s.pack1_v, s.pack2_v) == (12.59375, 11.09375)  # 806 and 710 counts
    assert s.lowest_v == 11.09375
    assert s.remaining_wh == pytest.approx(remaining_energy_wh(11.09375, 3, CAPACITY_WH))
    assert s.remaining_wh == pytest.approx(111.8, abs=0.1)
    assert [h.healthy for h in run.health] == [True]
    assert all(h.device == "power" for h in run.health)
    assert run.emu.watchdog_min == 15  # set at start


def test_watchdog_is_fed_while_alive(run_virtual: RunVirtual) -> None:
    run = run_frontend(run_virtual, sleep_for(4 * 3600.0 + 0.5))
    assert run.emu.pi_power_cycles == 0
    assert len(run.states) == 4 * 3600 + 1


def test_watchdog_fires_when_the_loops_are_not_alive(
    run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    def alive(t: float) -> bool:
        return not 100.0 <= t < 5000.0

    with caplog.at_level(logging.INFO, logger="seabotd.power"):
        run = run_frontend(run_virtual, sleep_for(9000.5), alive=alive)
    # The last read at 99 s; 60 min later the board power-cycles the Pi, and only once:
    # reading resumes at 5000 s.
    assert run.emu.power_cycle_times == [99.0 + 3600.0]
    assert not [s for s in run.states if 99.0 < s.time_s < 5000.0]
    assert run.states[-1].time_s == 9000.0
    errors = [r for r in caplog.records if r.levelno == logging.ERROR]
    assert len(errors) == 1 and "no longer feeding" in errors[0].getMessage()
    assert len([r for r in caplog.records if "alive again" in r.getMessage()]) == 1
    assert [h.healthy for h in run.health] == [True]  # the board itself is fine


def test_watchdog_minutes_from_the_config(run_virtual: RunVirtual) -> None:
    run = run_frontend(
        run_virtual,
        sleep_for(1000.0),
        cfg=PowerConfig(period_s=1.0, watchdog_min=5),
        alive=lambda t: t < 50.0,
    )
    assert run.emu.power_cycle_times == [49.0 + 300.0, 49.0 + 600.0, 49.0 + 900.0]


def test_never_alive_never_reads(run_virtual: RunVirtual) -> None:
    run = run_frontend(run_virtual, sleep_for(4000.0), alive=lambda t: False)
    assert run.emu.reads == 0 and not run.states and not run.health
    assert run.emu.power_cycle_times == [3600.0]  # its default 60 min, never set


def test_implausible_voltages_are_not_published(run_virtual: RunVirtual) -> None:
    model = BatteryModel(CAPACITY_WH)

    def battery() -> tuple[float, ...]:
        t = asyncio.get_running_loop().time()
        volts = model.volts()
        return (volts[0], 14.0, volts[2], volts[3]) if 10.0 <= t < 20.0 else volts

    run = run_frontend(run_virtual, sleep_for(30.5), battery=battery)
    assert not [s for s in run.states if 10.0 <= s.time_s < 20.0]
    assert len(run.states) == 21
    assert [h.healthy for h in run.health] == [True, False, True]
    assert run.health[1].time_s == 10.0 and run.health[2].time_s == 20.0
    assert run.health[1].reason == "implausible: pack 2 reads 14.00 V, outside 6.00..13.00 V"


def test_a_dead_pack_is_implausible(run_virtual: RunVirtual) -> None:
    run = run_frontend(run_virtual, sleep_for(5.0), battery=lambda: (12.0, 12.0, 0.0, 12.0))
    assert not run.states
    assert [h.healthy for h in run.health] == [False]
    assert "pack 3" in run.health[0].reason


@pytest.mark.parametrize("kind", ["nack", "garbage", "stuck"])
def test_each_fault_reports_down_once_and_up_once(
    run_virtual: RunVirtual, kind: str, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.INFO, logger="seabotd.power"):
        run = run_frontend(run_virtual, sleep_for(40.5), faults=Windows((kind, 10.0, 20.0)))
    assert [h.healthy for h in run.health] == [True, False, True]
    assert run.health[1].time_s == 10.0 and run.health[2].time_s == 20.0
    assert not [s for s in run.states if 10.0 <= s.time_s < 20.0]
    assert len(run.states) == 31
    assert all(s.lowest_v == pytest.approx(12.6, abs=0.02) for s in run.states)
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1
    assert run.emu.pi_power_cycles == 0


def test_start_retries_while_the_board_nacks(run_virtual: RunVirtual) -> None:
    run = run_frontend(
        run_virtual,
        sleep_for(10.0),
        cfg=PowerConfig(period_s=1.0, watchdog_min=9),
        faults=Windows(("nack", 0.0, 3.5)),
    )
    assert [h.healthy for h in run.health] == [False, True]
    assert run.health[1].time_s == 4.0
    assert run.states[0].time_s == 4.0
    assert run.emu.watchdog_min == 9


def test_the_led_follows_the_float(run_virtual: RunVirtual) -> None:
    """Off under water, the surface pattern up, the emergency pattern after one; written
    to the board only when it changes."""
    phase = {"emergency": False, "up": True}

    async def script(bus: Bus, run: Run) -> None:
        await asyncio.sleep(2.5)
        shown.append((run.emu.flash_on, run.emu.flash_count))
        phase["up"] = False
        await asyncio.sleep(2.0)
        shown.append((run.emu.flash_on, run.emu.flash_count))
        phase["emergency"] = True
        await asyncio.sleep(2.0)
        shown.append((run.emu.flash_on, run.emu.flash_count))

    shown: list[tuple[bool, int]] = []
    run = run_frontend(
        run_virtual, script, led=lambda: led_pattern(phase["emergency"], phase["up"])
    )
    assert shown[0] == (True, SURFACE_FLASHES)
    assert shown[1][0] is False
    assert shown[2] == (True, EMERGENCY_FLASHES)
    assert len(run.states) >= 6  # the battery readings go on
