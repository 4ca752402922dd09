"""Piston board codec and backend driver (against a recording fake bus)."""

from __future__ import annotations

import asyncio
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import pytest

from seabotd.bus import Bus
from seabotd.config import FaultConfig, PistonConfig
from seabotd.drivers.piston import (
    TRANSFER_ATTEMPTS,
    PistonBoard,
    PistonBoardState,
    PistonMonitor,
    Verdict,
    decode_state,
    encode_state,
    run_piston,
)
from seabotd.errors import DeviceIOError, DeviceTimeout, ProtocolError
from seabotd.messages import DeviceHealth, PistonCommand, PistonState
from seabotd.sim.faults import FaultSchedule
from seabotd.sim.i2c import EmulatedI2CBus
from seabotd.sim.piston import PistonBoardEmulator
from tests.conftest import RunVirtual

SPEED = 20.0
TICK_M3 = 7.16e-8


def state(**fields: object) -> PistonBoardState:
    base: dict[str, object] = {
        "position_ticks": 0,
        "switch_out": False,
        "switch_in": False,
        "mode": "regulation",
        "motor_on": False,
        "enabled": False,
        "setpoint_ticks": 0,
        "speed": 0,
    }
    base |= fields
    return PistonBoardState(**base)  # type: ignore[arg-type]


def test_decode_a_captured_block() -> None:
    got = decode_state(bytes([0x34, 0x12, 0x25, 0xE8, 0x03, 0x50]))
    assert got == PistonBoardState(
        position_ticks=0x1234,
        switch_out=True,
        switch_in=False,
        mode="regulation",
        motor_on=False,
        enabled=True,
        setpoint_ticks=1000,
        speed=0x50,
    )


@pytest.mark.parametrize(
    ("status", "field"),
    [
        (0x01, "switch_out"),
        (0x02, "switch_in"),
        (0x10, "motor_on"),
        (0x20, "enabled"),
    ],
)
def test_each_status_bit(status: int, field: str) -> None:
    got = decode_state(bytes([0, 0, status, 0, 0, 0]))
    flags = {f: getattr(got, f) for f in ("switch_out", "switch_in", "motor_on", "enabled")}
    assert flags == {f: f == field for f in flags}
    assert got.mode == "reset"


@pytest.mark.parametrize(
    ("bits", "mode"), [(0b00, "reset"), (0b01, "regulation"), (0b10, "emergency")]
)
def test_mode_bits(bits: int, mode: str) -> None:
    assert decode_state(bytes([0, 0, bits << 2, 0, 0, 0])).mode == mode


def test_mode_3_is_refused() -> None:
    with pytest.raises(ProtocolError, match="state 3"):
        decode_state(bytes([0, 0, 0b1100, 0, 0, 0]))


def test_wrong_length_is_refused() -> None:
    with pytest.raises(ProtocolError):
        decode_state(bytes(5))


def test_position_is_signed_and_set_point_unsigned() -> None:
    got = decode_state(bytes([0xFF, 0xFF, 0x04, 0xFF, 0xFF, 0]))
    assert got.position_ticks == -1
    assert got.setpoint_ticks == 65535


def test_encode_decode_round_trip() -> None:
    for out, inn, mode, motor, enabled in itertools.product(
        (False, True), (False, True), ("reset", "regulation", "emergency"), (False, True), (0, 1)
    ):
        for pos, sp, speed in ((0, 0, 0), (2400, 1200, 20), (-3, 65535, 255), (32767, 1, 7)):
            s = state(
                position_ticks=pos,
                switch_out=out,
                switch_in=inn,
                mode=mode,
                motor_on=motor,
                enabled=bool(enabled),
                setpoint_ticks=sp,
                speed=speed,
            )
            block = encode_state(s)
            assert len(block) == 6
            assert decode_state(block) == s


def test_encode_is_little_endian() -> None:
    block = encode_state(state(position_ticks=0x0102, setpoint_ticks=0x0304, speed=9))
    assert block == bytes([0x02, 0x01, 0x04, 0x04, 0x03, 9])


def test_encode_refuses_out_of_range_fields() -> None:
    with pytest.raises(ValueError):
        encode_state(state(position_ticks=40000))
    with pytest.raises(ValueError):
        encode_state(state(setpoint_ticks=-1))
    with pytest.raises(ValueError):
        encode_state(state(speed=256))


# ---------------------------------------------------------------- backend


class RecordingBus:
    def __init__(self, replies: dict[int, bytes] | None = None) -> None:
        self.writes: list[tuple[int, int, bytes]] = []
        self.reads: list[tuple[int, int, int]] = []
        self.replies = replies or {}

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        self.writes.append((address, register, data))

    async def read(self, address: int, register: int, length: int) -> bytes:
        self.reads.append((address, register, length))
        return self.replies[register]


async def test_commands_are_register_value_pairs() -> None:
    bus = RecordingBus()
    board = PistonBoard(bus, PistonConfig())
    await board.reset()
    await board.motor(True)
    await board.motor(False)
    await board.set_setpoint(0x0958)
    await board.emergency()
    assert bus.writes == [
        (0x38, 0x01, b"\x01"),
        (0x38, 0x02, b"\x01"),
        (0x38, 0x02, b"\x00"),
        (0x38, 0x10, b"\x58\x09"),
        (0x38, 0xB0, b"\x01"),
    ]


async def test_set_point_out_of_range_is_refused() -> None:
    bus = RecordingBus()
    board = PistonBoard(bus, PistonConfig())
    for bad in (-1, 65536):
        with pytest.raises(ValueError):
            await board.set_setpoint(bad)
    await board.set_setpoint(65535)
    assert bus.writes == [(0x38, 0x10, b"\xff\xff")]


async def test_reads() -> None:
    bus = RecordingBus({0xC0: b"\x08", 0x00: bytes([0x10, 0, 0x15, 0x20, 0, 3])})
    board = PistonBoard(bus, PistonConfig(address=0x40))
    assert await board.version() == 8
    got = await board.read_state()
    assert (got.position_ticks, got.setpoint_ticks, got.switch_out, got.motor_on) == (
        16,
        32,
        True,
        True,
    )
    assert bus.reads == [(0x40, 0xC0, 1), (0x40, 0x00, 6)]


async def test_short_reply_is_a_protocol_error() -> None:
    board = PistonBoard(RecordingBus({0x00: bytes(4)}), PistonConfig())
    with pytest.raises(ProtocolError):
        await board.read_state()


class NackingBus(RecordingBus):
    """NACKs the first `nacks` transfers to each register in `registers`."""

    def __init__(self, replies: dict[int, bytes], registers: set[int], nacks: int) -> None:
        super().__init__(replies)
        self.left = dict.fromkeys(registers, nacks)

    def _nack(self, register: int) -> None:
        if self.left.get(register, 0) > 0:
            self.left[register] -= 1
            raise DeviceIOError(f"I2C 0x38: 0x{register:02x} NACKed")

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        self._nack(register)
        await super().write(address, register, data)

    async def read(self, address: int, register: int, length: int) -> bytes:
        self._nack(register)
        return await super().read(address, register, length)


async def test_the_exchange_and_the_emergency_are_retried_the_reset_is_not() -> None:
    """A NACKed set point, state read or emergency is tried again at once, up to
    TRANSFER_ATTEMPTS in all; a reset is never sent twice (it would start its run out
    again)."""
    state_block = bytes([0x10, 0, 0x15, 0x20, 0, 3])
    bus = NackingBus({0x00: state_block}, {0x10, 0x00, 0xB0, 0x01}, TRANSFER_ATTEMPTS - 1)
    board = PistonBoard(bus, PistonConfig())
    assert await board.exchange(0x20) == state_block
    await board.command_emergency()
    assert board.recovered == 3
    assert bus.writes == [(0x38, 0x10, b"\x20\x00"), (0x38, 0xB0, b"\x01")]
    with pytest.raises(DeviceIOError):
        await board.reset()
    bus.left = {0x00: TRANSFER_ATTEMPTS}
    with pytest.raises(DeviceIOError):
        await board.exchange(None)
    assert board.recovered == 3


class HangingBus:
    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        await asyncio.Event().wait()

    async def read(self, address: int, register: int, length: int) -> bytes:
        await asyncio.Event().wait()
        raise AssertionError("unreachable")


async def test_the_5hz_exchange_is_timed_out() -> None:
    board = PistonBoard(HangingBus(), PistonConfig(timeout_s=0.01))
    with pytest.raises(DeviceTimeout):
        await board.exchange(5)
    with pytest.raises(DeviceTimeout):
        await board.exchange(None)


# ---------------------------------------------------------------- monitor (pure)

STROKE = 2400


def block(**fields: object) -> bytes:
    return encode_state(state(**{"mode": "regulation", "motor_on": True, **fields}))


def test_monitor_refuses_what_no_board_can_say() -> None:
    m = PistonMonitor(STROKE, jam_timeout_s=3.0)
    m.wrote(500)
    assert m.judge(0.0, block(position_ticks=100, setpoint_ticks=500)).ok
    for bad, reason in [
        (bytes([100, 0, 0b1100, 0xF4, 1, 0]), "garbage: piston status"),
        (block(position_ticks=2451, setpoint_ticks=500), "implausible: position 2451 outside"),
        (block(position_ticks=-51, setpoint_ticks=500), "implausible: position -51 outside"),
        (block(position_ticks=100, setpoint_ticks=501), "implausible: set point 501 read"),
        (block(position_ticks=130, setpoint_ticks=500), "implausible: position 100 then 130"),
        (block(position_ticks=100, setpoint_ticks=500, mode="reset"), "implausible: reset"),
        (
            block(position_ticks=100, setpoint_ticks=500, switch_out=True, switch_in=True),
            "switches: both end switches closed at 100 ticks",
        ),
        (
            block(position_ticks=100, setpoint_ticks=500, switch_in=True),
            "switches: the in switch closed at 100 ticks, mid-stroke",
        ),
        (
            block(position_ticks=100, setpoint_ticks=500, switch_out=True),
            "switches: the out switch closed at 100 ticks, mid-stroke",
        ),
    ]:
        verdict = m.judge(0.2, bad)
        assert verdict.state is None and verdict.fault is not None, bad
        assert verdict.fault.startswith(reason), verdict.fault
    # 16 ticks in 0.2 s is the bound (4 x 20 ticks/s, plus 4), from the last good block
    assert m.judge(0.2, block(position_ticks=120, setpoint_ticks=500)).state is None  # held
    assert m.judge(0.4, block(position_ticks=124, setpoint_ticks=500)).ok  # confirmed


def test_monitor_believes_again_only_two_agreeing_blocks() -> None:
    m = PistonMonitor(STROKE, jam_timeout_s=3.0)
    m.wrote(500)
    assert m.judge(0.0, block(position_ticks=100, setpoint_ticks=500, enabled=True)).ok
    assert m.judge(0.2, bytes([1, 2, 3, 4, 5, 6])).fault is not None
    # A lucky garbage block that passes every check is held, and the next one disowns it.
    held = m.judge(0.4, block(position_ticks=110, setpoint_ticks=500, speed=99))
    assert held == Verdict(None)
    assert m.judge(0.6, block(position_ticks=200, setpoint_ticks=500)).state is None
    assert m.judge(0.8, block(position_ticks=116, setpoint_ticks=500)).state is None
    verdict = m.judge(1.0, block(position_ticks=120, setpoint_ticks=500))
    assert verdict.ok and verdict.state is not None and verdict.state.position_ticks == 120


def test_monitor_tells_stuck_from_jammed_with_a_probe() -> None:
    frozen = block(position_ticks=200, setpoint_ticks=1000, enabled=True, speed=20)
    for jammed in (False, True):
        m = PistonMonitor(STROKE, jam_timeout_s=3.0)
        m.wrote(1000)
        t = 0.0
        verdict = m.judge(t, frozen)
        while not verdict.probe:  # the same block while it should move: which is it?
            assert verdict.ok and verdict.state is not None
            t += 0.2
            verdict = m.judge(t, frozen)
        assert t == pytest.approx(1.2)
        assert m.probe_value() == 999
        m.wrote(999)
        t += 0.2
        if not jammed:
            verdict = m.judge(t, frozen)
            assert verdict.state is None and verdict.fault is not None
            assert verdict.fault.startswith("stuck")
            m.wrote(1000)
            assert m.judge(t + 0.2, frozen).fault == verdict.fault  # until the bytes change
            continue
        echoed = block(position_ticks=200, setpoint_ticks=999, enabled=True, speed=20)
        assert m.judge(t, echoed).ok
        m.wrote(1000)
        while verdict.fault is None:
            t += 0.2
            verdict = m.judge(t, frozen)
            assert verdict.state is not None and not verdict.probe
        assert verdict.fault.startswith("jam: position 200")
        assert 3.0 < t < 3.3  # more than jam_timeout_s without the count moving
        assert m.judge(t + 0.2, block(position_ticks=204, setpoint_ticks=1000)).ok


def test_monitor_sees_no_fault_in_a_piston_at_rest_or_at_a_stop() -> None:
    m = PistonMonitor(STROKE, jam_timeout_s=3.0)
    m.wrote(500)
    resting = block(position_ticks=497, setpoint_ticks=500, enabled=True)  # in its dead band
    m.wrote(65535)
    at_the_stop = block(position_ticks=2400, setpoint_ticks=65535, switch_in=True)
    m2 = PistonMonitor(STROKE, jam_timeout_s=3.0)
    m2.wrote(500)
    m3 = PistonMonitor(STROKE, jam_timeout_s=3.0)  # set point 0 and out: nothing to do
    motor_off = block(position_ticks=300, setpoint_ticks=0, motor_on=False)
    for i in range(100):
        t = 0.2 * i
        for monitor, b in ((m2, resting), (m, at_the_stop), (m3, motor_off)):
            v = monitor.judge(t, b)
            assert v.ok and not v.probe and v.state is not None


# ---------------------------------------------------------------- frontend against faults


class Transfers:
    """The emulated bus, physics caught up before each transfer, every write logged."""

    def __init__(self, emu: PistonBoardEmulator, loop: asyncio.AbstractEventLoop) -> None:
        self.emu = emu
        self.loop = loop
        self.inner = EmulatedI2CBus({0x38: emu}, self._catch_up)
        self.t = loop.time()
        self.writes: list[tuple[float, int, bytes]] = []

    def _catch_up(self) -> None:
        t = self.loop.time()
        self.emu.advance(t - self.t)
        self.t = t

    async def write(self, address: int, register: int, data: bytes = b"") -> None:
        self.writes.append((self.loop.time(), register, data))
        await self.inner.write(address, register, data)

    async def read(self, address: int, register: int, length: int) -> bytes:
        return await self.inner.read(address, register, length)


@dataclass
class Trace:
    emu: PistonBoardEmulator
    i2c: Transfers
    states: list[PistonState] = field(default_factory=list)
    health: list[DeviceHealth] = field(default_factory=list)
    truth: list[tuple[float, float]] = field(default_factory=list)  # (time, position_exact)

    def states_between(self, start: float, end: float) -> list[PistonState]:
        return [s for s in self.states if start <= s.time_s < end]

    def writes_to(self, register: int) -> list[tuple[float, bytes]]:
        return [(t, d) for t, r, d in self.i2c.writes if r == register]


Commands = list[tuple[float, int, str]]  # from time, set point, mode


def trace(
    run_virtual: RunVirtual,
    commands: Commands,
    end_s: float,
    faults: Sequence[FaultConfig] = (),
    start_ticks: float | None = None,
    cfg: PistonConfig | None = None,
) -> Trace:
    """run_piston against the emulator on virtual time, commanded at 5 Hz like control."""
    cfg = cfg or PistonConfig()

    async def main() -> Trace:
        loop = asyncio.get_running_loop()
        emu = PistonBoardEmulator(
            loop.time, FaultSchedule(faults, "piston"), SPEED, start_ticks=start_ticks
        )
        i2c = Transfers(emu, loop)
        run = Trace(emu, i2c)
        bus = Bus()
        sub = bus.subscribe(PistonState, DeviceHealth, maxsize=1_000_000)
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(run_piston(bus, i2c, cfg, TICK_M3, stroke_ticks=STROKE))
            t0 = loop.time()
            for k in range(round(end_s / 0.2)):
                now = loop.time() - t0
                current = [c for c in commands if c[0] <= now + 1e-9]
                if current:
                    _, ticks, mode = current[-1]
                    bus.publish(PistonCommand(loop.time(), ticks, -ticks * TICK_M3, 0.0, mode))
                run.truth.append((now, emu.position_exact))
                await asyncio.sleep(t0 + 0.2 * (k + 1) - loop.time())
            task.cancel()
        for m in sub.drain():
            if isinstance(m, PistonState):
                run.states.append(m)
            elif isinstance(m, DeviceHealth):
                run.health.append(m)
        return run

    return run_virtual(main())


def fault(kind: str, start_s: float, duration_s: float | None) -> FaultConfig:
    return FaultConfig.model_validate(
        {"device": "piston", "kind": kind, "start_s": start_s, "duration_s": duration_s}
    )


def down_and_up(run: Trace) -> tuple[DeviceHealth, DeviceHealth | None]:
    """The one outage of the run (after the start's `up`)."""
    assert run.health[0].healthy and all(h.device == "piston" for h in run.health)
    assert [h.healthy for h in run.health[1:]] in ([False], [False, True]), run.health
    return run.health[1], run.health[2] if len(run.health) == 3 else None


def test_garbage_is_reported_at_once_and_never_published(run_virtual: RunVirtual) -> None:
    run = trace(run_virtual, [(0.0, 1000, "control")], 30.0, [fault("garbage", 10.0, 5.0)])
    down, up = down_and_up(run)
    assert down.reason.startswith(("garbage", "implausible"))
    assert 10.0 <= down.time_s <= 10.2  # latency: the first read
    assert up is not None and 15.0 <= up.time_s <= 15.4  # two agreeing blocks
    assert not run.states_between(10.0, 15.0)
    for s in run.states:  # every published state is the truth
        assert s.setpoint_ticks == 1000 and s.mode == "regulation"
        assert s.position_ticks == pytest.approx(SPEED * s.time_s, abs=5.0)
        assert s.volume_m3 == -s.position_ticks * TICK_M3


def test_garbage_for_good_never_gets_through(run_virtual: RunVirtual) -> None:
    run = trace(run_virtual, [(0.0, 1000, "control")], 900.0, [fault("garbage", 10.0, None)])
    down, up = down_and_up(run)
    assert up is None and down.reason.startswith(("garbage", "implausible"))
    assert not run.states_between(10.0, math.inf)
    # Writes still land: the piston went on to its set point and the watchdog was fed.
    assert run.emu.position_exact == 1000.0 and run.emu.mode == "regulation"


def test_stuck_while_moving_is_found_by_a_probe_and_not_published(run_virtual: RunVirtual) -> None:
    run = trace(run_virtual, [(0.0, 1000, "control")], 30.0, [fault("stuck", 10.0, 10.0)])
    down, up = down_and_up(run)
    assert down.reason.startswith("stuck")
    assert 11.0 <= down.time_s <= 11.8  # latency: 1 s of the same block, then the probe
    # The probe: one tick off for one exchange, then back.
    probes = [t for t, d in run.writes_to(0x10) if d == (999).to_bytes(2, "little")]
    assert len(probes) == 1 and 11.0 < probes[0] <= down.time_s  # its exchange tells
    frozen = run.states_between(10.0, down.time_s)
    assert len({s.position_ticks for s in frozen}) == 1  # the few before it was sure
    assert not run.states_between(down.time_s, 20.0)
    assert up is not None and 20.0 <= up.time_s <= 20.2
    # The motor went on underneath (it started at 0.4 s), and the count says so at once.
    truth_at_20 = next(p for t, p in run.truth if t >= 20.0)
    assert truth_at_20 == pytest.approx(392.0)
    assert run.states_between(20.0, 21.0)[0].position_ticks == pytest.approx(392.0, abs=4.0)


def test_stuck_at_rest_is_found_at_the_next_set_point(run_virtual: RunVirtual) -> None:
    commands = [(0.0, 300, "control"), (25.0, 600, "control")]
    run = trace(run_virtual, commands, 50.0, [fault("stuck", 20.0, 20.0)])
    down, up = down_and_up(run)
    assert down.reason.startswith("stuck") and "600 written" in down.reason
    assert 26.0 <= down.time_s <= 26.4  # latency from the set point change
    assert {s.position_ticks for s in run.states_between(20.0, 25.0)} == {300}  # true
    assert not run.states_between(25.0, 40.0)  # the set point echo gave it away at once
    assert up is not None and 40.0 <= up.time_s <= 40.2
    assert run.states_between(40.0, 41.0)[0].position_ticks == 600


def test_jam_while_moving_is_reported_and_still_published(run_virtual: RunVirtual) -> None:
    run = trace(run_virtual, [(0.0, 1000, "control")], 30.0, [fault("jam", 10.0, 10.0)])
    down, up = down_and_up(run)
    assert down.reason.startswith("jam")
    assert 12.6 <= down.time_s <= 13.4  # latency: jam_timeout_s (3 s) from the last move
    during = run.states_between(10.0, 20.0)
    assert len(during) >= 49  # at 5 Hz: the count is true, the estimator needs it
    jammed_at = during[0].position_ticks
    assert {s.position_ticks for s in during} == {jammed_at}
    assert jammed_at == pytest.approx(200.0, abs=10.0)
    assert all(s.volume_m3 == -jammed_at * TICK_M3 for s in during)
    probes = [t for t, d in run.writes_to(0x10) if d == (999).to_bytes(2, "little")]
    assert len(probes) == 1 and probes[0] < down.time_s  # the board still follows writes
    assert up is not None and 20.0 <= up.time_s <= 20.4  # the count moves again
    assert run.emu.setpoint_ticks == 0  # safe state on exit; 1000 before it
    assert run.states[-1].setpoint_ticks == 1000


def test_jam_at_rest_is_found_once_it_should_move(run_virtual: RunVirtual) -> None:
    commands = [(0.0, 300, "control"), (25.0, 600, "control")]
    run = trace(run_virtual, commands, 50.0, [fault("jam", 20.0, 20.0)])
    down, up = down_and_up(run)
    assert down.reason.startswith("jam: position 300")
    assert 28.0 <= down.time_s <= 28.4  # latency: jam_timeout_s from the new set point
    assert {s.position_ticks for s in run.states_between(20.0, 40.0)} == {300}
    assert not [t for t, d in run.writes_to(0x10) if d == (599).to_bytes(2, "little")]
    assert up is not None and 40.0 <= up.time_s <= 40.4


def test_an_emergency_command_commands_the_boards_emergency_once(run_virtual: RunVirtual) -> None:
    # Before it, a normal run: holding, pushing past the in stop, back: no fault, no probe.
    commands = [(0.0, 700, "control"), (60.0, 3000, "control"), (200.0, 800, "control")]
    run = trace(run_virtual, [*commands, (300.0, 0, "emergency")], 360.0)
    assert [h.healthy for h in run.health] == [True]
    values = {int.from_bytes(d, "little") for _, d in run.writes_to(0x10)}
    assert values == {0, 700, 3000, 800}
    assert run.states_between(299.0, 300.0)[-1].position_ticks == 800
    emergencies = run.writes_to(0xB0)
    assert emergencies == [(pytest.approx(300.0, abs=0.21), b"\x01")]
    assert run.emu.mode == "emergency"
    out = run.states_between(300.2, 360.0)
    assert {s.mode for s in out} == {"emergency"}
    assert all(s.setpoint_ticks == 0 for s in out)
    # Out at speed from 800: at the out switch 40 s later, and it stays there.
    at_switch = next(s for s in out if s.switch_out)
    assert at_switch.time_s == pytest.approx(340.0, abs=0.5)
    assert run.states[-1].position_ticks == 0 and run.states[-1].switch_out


@pytest.mark.parametrize(
    ("kind", "end_s", "referenced_s"),
    [
        ("garbage", 15.0, 40.0),  # 800 ticks out at 20 ticks/s, as without it
        ("stuck", 50.0, 50.0),  # out by 40 s, seen once the block is fresh
        ("jam", 15.0, 50.0),  # 10 s without moving
    ],
)
def test_a_fault_during_the_reset_only_delays_it(
    run_virtual: RunVirtual, kind: str, end_s: float, referenced_s: float
) -> None:
    run = trace(run_virtual, [], 70.0, [fault(kind, 5.0, end_s - 5.0)], start_ticks=800)
    assert run.emu.referenced
    first = run.states[0]
    assert (first.position_ticks, first.switch_out, first.mode) == (0, True, "regulation")
    assert referenced_s <= first.time_s <= referenced_s + 0.6
    if kind == "garbage":
        assert [h.healthy for h in run.health] == [True, False, True]
        assert run.health[1].reason.startswith("implausible during the reset")
        assert 5.0 <= run.health[1].time_s <= 5.2 and 15.0 <= run.health[2].time_s <= 15.6


@pytest.mark.parametrize("kind", ["garbage", "stuck", "jam"])
def test_a_fault_for_good_during_the_reset_is_a_device_timeout(
    run_virtual: RunVirtual, kind: str
) -> None:
    with pytest.raises(ExceptionGroup) as info:
        trace(
            run_virtual, [], 90.0, [fault(kind, 5.0, None)], 800, PistonConfig(reset_timeout_s=60.0)
        )
    assert info.group_contains(DeviceTimeout)


def test_a_stalled_control_loop_lets_the_firmware_watchdog_surface_the_float(
    run_virtual: RunVirtual,
) -> None:
    """Control commands at 5 Hz for 30 s, then stalls: the set point stops being refreshed,
    and the board's own 60 s watchdog drives the piston out."""
    cfg = PistonConfig()

    async def main() -> Trace:
        loop = asyncio.get_running_loop()
        emu = PistonBoardEmulator(loop.time, FaultSchedule((), "piston"), SPEED)
        i2c = Transfers(emu, loop)
        run = Trace(emu, i2c)
        bus = Bus()
        sub = bus.subscribe(PistonState, DeviceHealth, maxsize=1_000_000)
        async with asyncio.TaskGroup() as tg:
            task = tg.create_task(run_piston(bus, i2c, cfg, TICK_M3, stroke_ticks=STROKE))
            t0 = loop.time()
            for k in range(round(200.0 / 0.2)):
                if loop.time() - t0 < 30.0:
                    bus.publish(PistonCommand(loop.time(), 800, -800 * TICK_M3, 0.0, "control"))
                await asyncio.sleep(t0 + 0.2 * (k + 1) - loop.time())
            task.cancel()
        run.states = [m for m in sub.drain() if isinstance(m, PistonState)]
        return run

    run = run_virtual(main())
    writes = [t for t, _ in run.writes_to(0x10) if t < 199.0]  # not the exit's safe state
    # No refresh after the last command plus command_stale_s.
    assert max(writes) <= 30.0 + cfg.command_stale_s + 0.5
    held = run.states_between(45.0, max(writes) + cfg.firmware_watchdog_s - 1.0)
    assert held and all(s.mode == "regulation" and s.position_ticks == 800 for s in held)
    # The watchdog fires 60 s after the last write, then 800 ticks out at 20 ticks/s.
    fired = next(s for s in run.states if s.mode == "emergency")
    assert fired.time_s == pytest.approx(max(writes) + cfg.firmware_watchdog_s, abs=0.5)
    assert run.states[-1].position_ticks == 0 and run.states[-1].switch_out
