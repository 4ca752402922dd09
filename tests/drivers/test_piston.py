"""Piston board codec and backend driver (against a recording fake bus)."""

from __future__ import annotations

import asyncio
import itertools

import pytest

from seabotd.config import PistonConfig
from seabotd.drivers.piston import (
    PistonBoard,
    PistonBoardState,
    decode_state,
    encode_state,
)
from seabotd.errors import DeviceTimeout, ProtocolError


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
