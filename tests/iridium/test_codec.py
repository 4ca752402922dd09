"""The Iridium SBD codec (docs/iridium.md): MO telemetry, compact missions, authenticated
MT commands and keys, against an independent reading of the documented layouts."""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from dataclasses import astuple, replace
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from seabotd.config import Config
from seabotd.errors import MissionError, SeabotError
from seabotd.iridium.codec import (
    EPOCH,
    MO_CREDIT_BYTES,
    MT_BODY_MAX_BYTES,
    MT_FORMAT,
    MT_MAX_BYTES,
    PARAMETERS,
    TELEMETRY_BYTES,
    TELEMETRY_FORMAT,
    TIME_MAX,
    Abort,
    ClearEmergency,
    Command,
    CommandKind,
    EmergencyCause,
    IridiumError,
    MtCommand,
    MtRefusal,
    MtRefused,
    NewMission,
    NewStart,
    Phase,
    SafetyState,
    SetParameters,
    SleepUntil,
    Surface,
    Telemetry,
    decode_mission,
    decode_mt,
    decode_telemetry,
    encode_mission,
    encode_mt,
    encode_telemetry,
)
from seabotd.mission.model import Mission, load_mission, mission_data, parse_mission
from seabotd.safety.rules import (
    OPERATOR_RULE,
    RULES,
    Action,
    SafetyInputs,
    SafetyLimits,
    verdict,
)

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "config" / "missions"
DOC = REPO / "docs" / "iridium.md"
KEY = bytes(range(16))
OTHER_KEY = bytes(range(1, 17))

EXAMPLE = Telemetry(
    time=datetime(2024, 6, 1, 8, 30, tzinfo=UTC),
    lat_deg=48.1983,
    lon_deg=-3.0168,
    fix_quality=1,
    phase=Phase.DIVE,
    waypoint=3,
    pack_v=(12.48, 12.47, 12.5, 12.49),
    internal_pressure_pa=61230.0,
    internal_temperature_c=21.5,
    humidity_pct=34.2,
    depth_m=17.5,
    max_depth_m=25.03,
    stops_done=3,
    last_mt_counter=7,
)
EXAMPLE_HEX = (
    "112ded98881cba7a18fe33ac4001020003000030c030b630d430ca17eb08660d5c06d609c700030000000700"
)
"""docs/iridium.md's telemetry example, byte for byte."""
SURFACE_HEX = "2100000001055b5382be7b152ac8"
"""docs/iridium.md's MT example: Surface, counter 1, key 000102...0f."""


def normal(t: Telemetry) -> tuple[Any, ...]:
    """`t` as a tuple with NaN made comparable."""

    def fix(value: Any) -> Any:
        if isinstance(value, float) and math.isnan(value):
            return "NaN"
        if isinstance(value, tuple):
            return tuple(fix(v) for v in value)
        return value

    fixed: tuple[Any, ...] = fix(astuple(t))
    return fixed


def signed(kind: int, body: bytes, counter: int = 5, key: bytes = KEY) -> bytes:
    """An MT message built from the documented layout, independently of the encoder."""
    message = bytes([MT_FORMAT]) + counter.to_bytes(4, "big") + bytes([kind]) + body
    return message + hmac.new(key, message, hashlib.sha256).digest()[:8]


def refused(data: bytes, last: int = 0, key: bytes = KEY) -> MtRefused:
    with pytest.raises(MtRefused) as info:
        decode_mt(data, key, last)
    assert "\n" not in str(info.value)
    return info.value


# -- MO telemetry ----------------------------------------------------------------------------


def test_the_telemetry_fits_one_50_byte_credit() -> None:
    assert TELEMETRY_BYTES == 44 <= MO_CREDIT_BYTES
    assert len(encode_telemetry(EXAMPLE)) == 44
    assert len(encode_telemetry(Telemetry())) == 44


def test_the_documented_example_is_byte_exact() -> None:
    assert encode_telemetry(EXAMPLE).hex() == EXAMPLE_HEX
    assert normal(decode_telemetry(bytes.fromhex(EXAMPLE_HEX))) == normal(EXAMPLE)
    assert EXAMPLE_HEX in DOC.read_text().replace("\n", "")


def test_the_layout_read_independently() -> None:
    """The offsets and units of docs/iridium.md's table, read with struct by hand."""
    data = encode_telemetry(EXAMPLE)
    assert data[0] == TELEMETRY_FORMAT == 0x11
    (seconds,) = struct.unpack_from(">I", data, 1)
    assert EPOCH + timedelta(seconds=seconds) == EXAMPLE.time
    assert seconds == int(datetime(2024, 6, 1, 8, 30, tzinfo=UTC).timestamp()) - 946_684_800
    assert struct.unpack_from(">ii", data, 5) == (481_983_000, -30_168_000)
    assert data[13:16] == bytes([1, Phase.DIVE, 0])  # fix quality, phase, waypoint high byte
    assert struct.unpack_from(">H", data, 15) == (3,)
    assert data[17:19] == bytes([SafetyState.NOMINAL, EmergencyCause.NONE])
    assert struct.unpack_from(">4H", data, 19) == (12_480, 12_470, 12_500, 12_490)
    assert struct.unpack_from(">HhH", data, 27) == (6_123, 2_150, 3_420)
    assert struct.unpack_from(">HHH", data, 33) == (1_750, 2_503, 3)
    assert struct.unpack_from(">IB", data, 39) == (7, MtRefusal.NONE)


def test_unknown_values_are_sentinels() -> None:
    data = encode_telemetry(Telemetry())
    assert struct.unpack_from(">I", data, 1) == (0xFFFF_FFFF,)
    assert struct.unpack_from(">ii", data, 5) == (-(2**31), -(2**31))
    assert struct.unpack_from(">H", data, 15) == (0xFFFF,)  # no waypoint
    assert struct.unpack_from(">4HHhHHH", data, 19) == (0xFFFF,) * 5 + (-0x8000,) + (0xFFFF,) * 3
    t = decode_telemetry(data)
    assert t.time is None and t.waypoint == -1
    assert all(math.isnan(v) for v in (t.lat_deg, t.lon_deg, *t.pack_v, t.depth_m))
    assert math.isnan(t.internal_temperature_c) and math.isnan(t.humidity_pct)


@pytest.mark.parametrize(
    ("field", "value", "decoded"),
    [
        ("depth_m", -0.3, 0.0),
        ("depth_m", 1000.0, 655.34),
        ("max_depth_m", math.inf, 655.34),
        ("humidity_pct", 120.0, 100.0),
        ("humidity_pct", -5.0, 0.0),
        ("internal_temperature_c", 400.0, 327.67),
        ("internal_temperature_c", -math.inf, -327.67),
        ("internal_pressure_pa", 1e9, 655_340.0),
        ("internal_pressure_pa", 61_234.0, 61_230.0),  # rounded to 10 Pa
        ("depth_m", 17.504, 17.5),  # rounded to 1 cm
    ],
)
def test_measurements_saturate_and_round(field: str, value: float, decoded: float) -> None:
    changes: dict[str, Any] = {field: value}
    t = decode_telemetry(encode_telemetry(replace(EXAMPLE, **changes)))
    assert getattr(t, field) == decoded


def test_voltages_saturate() -> None:
    t = decode_telemetry(encode_telemetry(replace(EXAMPLE, pack_v=(70.0, -1.0, math.nan, 0.0))))
    assert t.pack_v[:2] == (65.534, 0.0) and math.isnan(t.pack_v[2]) and t.pack_v[3] == 0.0


def test_time_is_truncated_to_the_second_and_lasts_until_2136() -> None:
    late = datetime(2024, 6, 1, 8, 30, 0, 900_000, tzinfo=UTC)
    assert decode_telemetry(encode_telemetry(replace(EXAMPLE, time=late))).time == EXAMPLE.time
    assert datetime(2136, 2, 7, 6, 28, 14, tzinfo=UTC) == TIME_MAX
    assert decode_telemetry(encode_telemetry(replace(EXAMPLE, time=TIME_MAX))).time == TIME_MAX
    assert decode_telemetry(encode_telemetry(replace(EXAMPLE, time=EPOCH))).time == EPOCH


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"time": datetime(2024, 6, 1)}, "no time zone"),
        ({"time": datetime(1999, 12, 31, 23, 59, 59, tzinfo=UTC)}, "outside 2000"),
        ({"time": TIME_MAX + timedelta(seconds=1)}, "outside 2000"),
        ({"lat_deg": 90.5}, "not a WGS84"),
        ({"lon_deg": -180.01}, "not a WGS84"),
        ({"lat_deg": math.nan}, "both NaN"),
        ({"lon_deg": math.nan}, "both NaN"),
        ({"waypoint": -2}, "waypoint"),
        ({"waypoint": 65_535}, "waypoint"),
        ({"fix_quality": 256}, "fix_quality"),
        ({"stops_done": 65_536}, "stops_done"),
        ({"last_mt_counter": -1}, "last_mt_counter"),
        ({"last_mt_counter": 2**32}, "last_mt_counter"),
        ({"pack_v": (12.0, 12.0, 12.0)}, "not 4"),
        ({"phase": 7}, "not a Phase code"),
        ({"last_mt_refusal": 12}, "not a MtRefusal code"),
    ],
)
def test_what_cannot_be_out_of_range_is_refused(changes: dict[str, Any], match: str) -> None:
    with pytest.raises(IridiumError, match=match):
        encode_telemetry(replace(EXAMPLE, **changes))


def test_every_truncation_and_extension_is_refused() -> None:
    data = encode_telemetry(EXAMPLE)
    for n in range(len(data)):
        with pytest.raises(IridiumError):
            decode_telemetry(data[:n])
    with pytest.raises(IridiumError, match="trailing"):
        decode_telemetry(data + b"\x00")


@pytest.mark.parametrize(
    ("first", "match"),
    [(0x12, "layout 2 is unknown"), (0x21, "an MT command"), (0x00, "not a SeaBot")],
)
def test_other_formats_are_refused(first: int, match: str) -> None:
    data = bytes([first]) + encode_telemetry(EXAMPLE)[1:]
    with pytest.raises(IridiumError, match=match):
        decode_telemetry(data)


def test_unknown_codes_decode_as_other() -> None:
    data = bytearray(encode_telemetry(EXAMPLE))
    data[14], data[17], data[18], data[43] = 200, 200, 200, 200
    t = decode_telemetry(bytes(data))
    assert (t.phase, t.safety, t.emergency_cause, t.last_mt_refusal) == (
        Phase.OTHER,
        SafetyState.OTHER,
        EmergencyCause.OTHER,
        MtRefusal.OTHER,
    )


def test_phase_names() -> None:
    plan = [Phase.from_name(n) for n in ("waiting", "dive", "surface", "surfacing")]
    assert plan == [Phase.WAITING, Phase.DIVE, Phase.SURFACE, Phase.SURFACING]
    assert Phase.from_name("pre-dive") is Phase.WAITING
    assert Phase.from_name("Emergency") is Phase.EMERGENCY
    assert Phase.from_name("cruising") is Phase.OTHER


LIMITS = SafetyLimits(
    max_depth_m=20.0,
    max_estimate_outage_s=30.0,
    max_piston_outage_s=10.0,
    max_surface_wait_s=600.0,
    max_humidity_pct=70.0,
    max_internal_pressure_pa=85_000.0,
    min_pack_v=10.0,
)


@pytest.mark.parametrize(
    ("inputs", "cause"),
    [
        (SafetyInputs(depth_m=25.0, estimate_outage_s=0.0), EmergencyCause.DEPTH_LIMIT),
        (SafetyInputs(depth_m=5.0, estimate_outage_s=0.0, sinking=True), EmergencyCause.SINKING),
        (SafetyInputs(None, 0.0, over_range_s=6.0), EmergencyCause.OVER_RANGE),
        (SafetyInputs(None, 0.0, humidity_pct=80.0), EmergencyCause.LEAK_HUMIDITY),
        (SafetyInputs(None, 0.0, internal_pressure_pa=90_000.0), EmergencyCause.LEAK_PRESSURE),
        (SafetyInputs(None, 0.0, highest_pack_v=9.0), EmergencyCause.BATTERY),
        (SafetyInputs(None, 0.0, piston_fault="jam: no motion"), EmergencyCause.PISTON_JAM),
        (SafetyInputs(None, 0.0, piston_outage_s=11.0), EmergencyCause.PISTON_OUTAGE),
        (SafetyInputs(None, 31.0), EmergencyCause.NO_ESTIMATE),
        (SafetyInputs(None, 0.0, surface_wait_s=601.0), EmergencyCause.SURFACE_WAIT),
    ],
)
def test_every_safety_rule_has_its_cause(inputs: SafetyInputs, cause: EmergencyCause) -> None:
    found = verdict(inputs, LIMITS)
    assert found is not None
    assert EmergencyCause.from_reason(found.cause) is cause
    assert EmergencyCause.from_status(found.rule, found.cause) is cause


def test_every_rule_that_acts_has_a_code_of_its_own() -> None:
    acting = [r for r, action in RULES.items() if action >= Action.ABORT] + [OPERATOR_RULE]
    codes = [EmergencyCause.from_status(rule, "") for rule in acting]
    assert EmergencyCause.OTHER not in codes and EmergencyCause.NONE not in codes
    assert len(set(codes)) == len(acting)
    # An unknown rule falls back to the reason's words.
    assert EmergencyCause.from_status("", "leak: humidity 80 %") is EmergencyCause.LEAK_HUMIDITY


def test_no_reason_and_an_unknown_reason() -> None:
    assert EmergencyCause.from_reason("") is EmergencyCause.NONE
    assert EmergencyCause.from_reason("a shark") is EmergencyCause.OTHER


def grid(low: int, high: int, den: int) -> st.SearchStrategy[float]:
    return st.integers(low, high).map(lambda n: n / den)


def maybe(values: st.SearchStrategy[float]) -> st.SearchStrategy[float]:
    return st.one_of(st.just(math.nan), values)


POSITIONS = st.one_of(
    st.just((math.nan, math.nan)),
    st.tuples(grid(-900_000_000, 900_000_000, 10**7), grid(-1_800_000_000, 1_800_000_000, 10**7)),
)
TELEMETRY = st.builds(
    lambda pos, **kw: Telemetry(lat_deg=pos[0], lon_deg=pos[1], **kw),
    POSITIONS,
    time=st.one_of(
        st.none(), st.integers(0, 2**32 - 2).map(lambda s: EPOCH + timedelta(seconds=s))
    ),
    fix_quality=st.integers(0, 255),
    phase=st.sampled_from(Phase),
    waypoint=st.integers(-1, 65_534),
    safety=st.sampled_from(SafetyState),
    emergency_cause=st.sampled_from(EmergencyCause),
    pack_v=st.tuples(*[maybe(grid(0, 65_534, 1000))] * 4),
    internal_pressure_pa=maybe(st.integers(0, 65_534).map(lambda n: float(n * 10))),
    internal_temperature_c=maybe(grid(-32_767, 32_767, 100)),
    humidity_pct=maybe(grid(0, 10_000, 100)),
    depth_m=maybe(grid(0, 65_534, 100)),
    max_depth_m=maybe(grid(0, 65_534, 100)),
    stops_done=st.integers(0, 65_535),
    last_mt_counter=st.integers(0, 2**32 - 1),
    last_mt_refusal=st.sampled_from(MtRefusal),
)


@settings(max_examples=300, deadline=None)
@given(TELEMETRY)
def test_telemetry_round_trips(t: Telemetry) -> None:
    data = encode_telemetry(t)
    assert len(data) == TELEMETRY_BYTES
    back = decode_telemetry(data)
    assert normal(back) == normal(t)
    assert encode_telemetry(back) == data


# -- the compact mission ---------------------------------------------------------------------


def guerledan_loop() -> Mission:
    return load_mission(MISSIONS / "guerledan-loop.toml")


def test_the_guerledan_loop_fits_one_mt_message() -> None:
    mission = guerledan_loop()
    assert len(mission.waypoint) == 56
    body = encode_mission(mission)
    assert len(body) == 43
    message = encode_mt(NewMission(mission), KEY, 1)
    assert len(message) == 57 <= MT_MAX_BYTES
    command = decode_mt(message, KEY, 0)
    assert command == MtCommand(1, NewMission(mission))
    assert isinstance(command.command, NewMission)
    assert command.command.mission.waypoint == mission.waypoint
    assert command.command.mission.step == mission.step


def test_the_flat_guerledan_is_too_large_and_says_so() -> None:
    mission = load_mission(MISSIONS / "guerledan.toml")
    assert decode_mission(encode_mission(mission)) == mission  # the codec itself has no limit
    with pytest.raises(IridiumError, match=r"would be 292 bytes, more than the 270.*loops"):
        encode_mt(NewMission(mission), KEY, 1)


def _has_temperature_modes(path: Path) -> bool:
    return any(w.temperature_mode is not None for w in load_mission(path).waypoint)


@pytest.mark.parametrize(
    "path",
    [p for p in sorted(MISSIONS.glob("*.toml")) if not _has_temperature_modes(p)],
    ids=lambda p: p.name,
)
def test_every_shipped_mission_round_trips(path: Path) -> None:
    mission = load_mission(path)
    data = encode_mission(mission)
    assert decode_mission(data) == mission
    assert mission_data(decode_mission(data)) == mission_data(mission)


def test_temperature_modes_are_refused_naming_the_waypoint() -> None:
    isotherm = {"temperature_c": 12.5, "min_depth_m": 5.0, "max_depth_m": 25.0}
    yoyo = {"warm_c": 14.0, "cold_c": 11.0, "min_depth_m": 3.0, "max_depth_m": 25.0}
    mission = parse_mission(
        {
            "version": 2,
            "step": [
                {"depth_m": 2.0, "duration_s": 60},
                {"repeat": 2, "step": [{"depth_m": 10.0, "duration_s": 600, "isotherm": isotherm}]},
            ],
        }
    )
    with pytest.raises(IridiumError) as info:
        encode_mission(mission)
    assert str(info.value).startswith(
        "step.1.step.0.isotherm: temperature modes are not in the compact MT format"
    )
    mission = parse_mission(
        {"version": 2, "step": [{"depth_m": 3.0, "duration_s": 600, "yoyo": yoyo}]}
    )
    with pytest.raises(IridiumError, match=r"^step\.0\.yoyo: temperature modes are not in"):
        encode_mt(NewMission(mission), KEY, 1)
    # The bundled example is refused too (and `mission check` still reads it: tests/design).
    with pytest.raises(IridiumError, match="temperature modes are not in the compact MT"):
        encode_mission(load_mission(MISSIONS / "isotherm.toml"))


def test_the_mission_layout_read_independently() -> None:
    """docs/iridium.md's worked example: the guerledan loop, byte by byte."""
    data = encode_mission(guerledan_loop())
    start = datetime(2019, 10, 10, 15, 6, tzinfo=UTC)
    assert data[0] == 2
    assert data[1:5] == (int(start.timestamp()) - 946_684_800).to_bytes(4, "big")
    assert data[5:9] == bytes([1, 0x80, 8, 7])  # one step, a loop, repeat 8, of 7 steps
    assert data[9:14] == bytes([0x00, 0xE8, 0x07, 0xB0, 0x09])  # 1000 cm, 1200 s
    assert data[-4:] == bytes([0x00, 0x00, 0xC2, 0x03])  # 0 cm, 450 s
    assert data.hex() in DOC.read_text().replace("\n", "")


def v2(*steps: dict[str, Any], start: str = "now") -> Mission:
    return parse_mission({"version": 2, "start": start, "step": list(steps)})


@pytest.mark.parametrize(
    ("mission", "match"),
    [
        (v2({"depth_m": 10.005, "duration_s": 60}), r"step\.0\.depth_m = 10\.005 .*0\.01 m"),
        (v2({"depth_m": 10, "duration_s": 60.5}), r"step\.0\.duration_s = 60\.5 .*1 s"),
        (
            v2({"depth_m": 10, "duration_s": 60, "limit_velocity_m_s": 0.0405}),
            r"step\.0\.limit_velocity_m_s = 0\.0405 .*0\.001 m/s",
        ),
        (
            v2({"depth_m": 10, "duration_s": 60, "approach_velocity_m_s": 0.0125}),
            r"approach_velocity_m_s = 0\.0125",
        ),
        (
            v2(
                {"repeat": 2, "depth_increment_m": 0.005, "step": [{"depth_m": 1, "duration_s": 9}]}
            ),
            r"step\.0\.depth_increment_m = 0\.005",
        ),
        (
            v2(
                {
                    "repeat": 2,
                    "step": [{"repeat": 2, "step": [{"depth_m": 1.001, "duration_s": 9}]}],
                }
            ),
            r"step\.0\.step\.0\.step\.0\.depth_m",
        ),
        (v2({"depth_m": 1, "since_start_s": 100.5}), r"step\.0\.since_start_s = 100\.5"),
        (
            v2({"depth_m": 1, "duration_s": 9}, start="2024-06-01T08:00:00.5Z"),
            "not a whole second",
        ),
        (
            parse_mission({"version": 1, "waypoint": [{"depth_m": 2.5, "duration_s": 0.25}]}),
            r"waypoint\.0\.duration_s = 0\.25",
        ),
    ],
)
def test_inexact_values_are_refused_not_rounded(mission: Mission, match: str) -> None:
    with pytest.raises(IridiumError, match=match) as info:
        encode_mission(mission)
    assert "not round" in str(info.value)


def test_values_at_the_resolution_are_exact() -> None:
    mission = v2(
        {"depth_m": 0.07, "duration_s": 1, "limit_velocity_m_s": 0.001},
        {"depth_m": 0.29, "duration_s": 2_592_000, "approach_velocity_m_s": 0.3},
        {"repeat": 3, "depth_increment_m": -0.01, "step": [{"depth_m": 12.34, "duration_s": 5}]},
        {"depth_m": 0, "since_start_s": 2_600_000},
        start="2099-12-31T23:59:59Z",
    )
    assert decode_mission(encode_mission(mission)) == mission


def test_malformed_missions_are_refused() -> None:
    data = encode_mission(guerledan_loop())
    for n in range(len(data)):
        with pytest.raises((IridiumError, MissionError)):
            decode_mission(data[:n])
    cases = [
        data + b"\x00",  # trailing byte
        bytes([3]) + data[1:],  # mission version 3
        data[:5] + bytes([1, 0x82]) + data[7:],  # unknown loop header bit
        data[:9] + bytes([0x40]) + data[10:],  # unknown waypoint flag
        data[:5] + bytes([1, 0x80, 0x88, 0x00]) + data[8:],  # non-canonical varint (8)
    ]
    for case in cases:
        with pytest.raises(IridiumError):
            decode_mission(case)


def test_loops_nested_too_deep_are_refused_before_recursing() -> None:
    deep = bytes([2, 0xFF, 0xFF, 0xFF, 0xFF]) + bytes([1, 0x80, 1]) * 200
    with pytest.raises(IridiumError, match="nested more than 8"):
        decode_mission(deep)


def test_a_version_1_waypoint_cannot_end_since_the_start() -> None:
    data = bytes([1, 0xFF, 0xFF, 0xFF, 0xFF, 1, 0x08, 0x64, 0x0A])
    with pytest.raises(IridiumError, match="unknown bits"):
        decode_mission(data)


CM = grid(0, 5_000, 100)
SECONDS = st.integers(1, 7_200).map(float)
MM_S = grid(1, 300, 1000)
STARTS = st.one_of(
    st.just("now"),
    st.integers(0, 3_155_759_999).map(
        lambda s: (EPOCH + timedelta(seconds=s)).isoformat().replace("+00:00", "Z")
    ),
)


def waypoints(version: int) -> st.SearchStrategy[dict[str, Any]]:
    optional: dict[str, st.SearchStrategy[Any]] = {"limit_velocity_m_s": MM_S}
    if version == 2:
        optional |= {"approach_velocity_m_s": MM_S, "seafloor": st.booleans()}
    return st.fixed_dictionaries({"depth_m": CM, "duration_s": SECONDS}, optional=optional)


def steps(levels: int) -> st.SearchStrategy[dict[str, Any]]:
    if levels == 0:
        return waypoints(2)
    loops = st.fixed_dictionaries(
        {"repeat": st.integers(1, 4), "step": st.lists(steps(levels - 1), min_size=1, max_size=3)},
        optional={"depth_increment_m": grid(-100, 300, 100)},
    )
    return st.one_of(waypoints(2), loops)


@st.composite
def v2_missions(draw: st.DrawFn) -> Mission:
    program = draw(st.lists(steps(3), min_size=1, max_size=4))
    data = {"version": 2, "start": draw(STARTS), "step": program}
    try:
        mission = parse_mission(data)
    except MissionError:
        assume(False)
        raise
    if draw(st.booleans()):  # end on a schedule: since_start_s after every stop
        end = {"depth_m": draw(CM), "since_start_s": mission.duration_s + draw(SECONDS)}
        mission = parse_mission({**data, "step": [*program, end]})
    return mission


@st.composite
def v1_missions(draw: st.DrawFn) -> Mission:
    stops = draw(st.lists(waypoints(1), min_size=1, max_size=60))
    return parse_mission({"version": 1, "start": draw(STARTS), "waypoint": stops})


def check_round_trip(mission: Mission) -> None:
    data = encode_mission(mission)
    back = decode_mission(data)
    assert back == mission
    assert back.waypoint == mission.waypoint
    assert encode_mission(back) == data
    if len(data) <= MT_BODY_MAX_BYTES:
        message = encode_mt(NewMission(mission), KEY, 9)
        assert len(message) == len(data) + 14 <= MT_MAX_BYTES
        assert decode_mt(message, KEY, 8) == MtCommand(9, NewMission(mission))
    else:
        with pytest.raises(IridiumError, match=f"would be {len(data) + 14} bytes"):
            encode_mt(NewMission(mission), KEY, 9)


@settings(max_examples=200, deadline=None)
@given(v2_missions())
def test_version_2_programs_round_trip(mission: Mission) -> None:
    assert mission.step is not None
    check_round_trip(mission)


@settings(max_examples=150, deadline=None)
@given(v1_missions())
def test_version_1_missions_round_trip(mission: Mission) -> None:
    assert mission.step is None
    check_round_trip(mission)


# -- MT commands -----------------------------------------------------------------------------

COMMANDS: list[Command] = [
    NewMission(guerledan_loop()),
    NewStart("now"),
    NewStart(datetime(2024, 6, 1, 8, tzinfo=UTC)),
    SetParameters((("safety.max_humidity_pct", 60.0), ("iridium.idle_period_s", 3600.0))),
    SleepUntil(datetime(2024, 6, 2, tzinfo=UTC)),
    Surface(),
    Abort(),
    ClearEmergency(),
]


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: type(c).__name__)
def test_every_command_round_trips(command: Command) -> None:
    message = encode_mt(command, KEY, 42)
    assert decode_mt(message, KEY, 41) == MtCommand(42, command)
    assert message[0] == MT_FORMAT and message[1:5] == (42).to_bytes(4, "big")
    tag = hmac.new(KEY, message[:-8], hashlib.sha256).digest()[:8]
    assert message[-8:] == tag


def test_the_documented_mt_examples_are_byte_exact() -> None:
    assert encode_mt(Surface(), KEY, 1).hex() == SURFACE_HEX
    assert signed(CommandKind.SURFACE, b"", counter=1).hex() == SURFACE_HEX
    doc = DOC.read_text()
    humidity = SetParameters((("safety.max_humidity_pct", 60.0),))
    for message in (
        encode_mt(Surface(), KEY, 1),
        encode_mt(humidity, KEY, 2),
        encode_mt(NewMission(guerledan_loop()), KEY, 1),
    ):
        assert f"`{message.hex()}`" in doc


def test_bodies_read_independently() -> None:
    start = datetime(2024, 6, 1, 8, tzinfo=UTC)
    seconds = (int(start.timestamp()) - 946_684_800).to_bytes(4, "big")
    assert encode_mt(NewStart(start), KEY, 5) == signed(CommandKind.NEW_START, seconds)
    assert encode_mt(NewStart("now"), KEY, 5) == signed(CommandKind.NEW_START, b"\xff" * 4)
    assert encode_mt(SleepUntil(start), KEY, 5) == signed(CommandKind.SLEEP_UNTIL, seconds)
    body = bytes([2, 1]) + struct.pack(">d", 60.0) + bytes([8]) + struct.pack(">d", 3600.0)
    assert encode_mt(COMMANDS[3], KEY, 5) == signed(CommandKind.SET_PARAMETERS, body)


def test_a_counter_must_grow() -> None:
    message = encode_mt(Surface(), KEY, 100)
    assert decode_mt(message, KEY, 99).counter == 100
    for last in (100, 101, 2**32 - 1):
        error = refused(message, last)
        assert error.cause is MtRefusal.REPLAYED and "100" in str(error)
        assert error.counter == 100


def test_another_key_is_a_bad_signature() -> None:
    error = refused(encode_mt(Surface(), OTHER_KEY, 3))
    assert error.cause is MtRefusal.BAD_SIGNATURE and error.counter is None


@pytest.mark.parametrize("command", [COMMANDS[0], COMMANDS[3], Surface()], ids=str)
def test_every_truncation_is_refused(command: Command) -> None:
    message = encode_mt(command, KEY, 7)
    for n in range(len(message)):
        error = refused(message[:n])
        assert error.cause in (MtRefusal.MALFORMED, MtRefusal.BAD_SIGNATURE), n


@pytest.mark.parametrize("command", [COMMANDS[0], COMMANDS[3], Surface()], ids=str)
def test_every_bit_flip_is_refused(command: Command) -> None:
    message = encode_mt(command, KEY, 7)
    for i in range(len(message)):
        for bit in range(8):
            flipped = bytearray(message)
            flipped[i] ^= 1 << bit
            error = refused(bytes(flipped))
            expected = MtRefusal.UNKNOWN_VERSION if i == 0 else MtRefusal.BAD_SIGNATURE
            assert error.cause is expected, (i, bit)


def test_a_message_beyond_270_bytes_is_too_large() -> None:
    message = signed(CommandKind.SURFACE, bytes(257))
    assert len(message) == 271
    assert refused(message).cause is MtRefusal.TOO_LARGE


def f64(value: float) -> bytes:
    return struct.pack(">d", value)


SET = CommandKind.SET_PARAMETERS
MISSION = CommandKind.NEW_MISSION


@pytest.mark.parametrize(
    ("kind", "body", "cause"),
    [
        (CommandKind.SURFACE, b"\x00", MtRefusal.MALFORMED),
        (CommandKind.NEW_START, b"\x00\x00\x01", MtRefusal.MALFORMED),
        (CommandKind.SLEEP_UNTIL, b"\xff" * 4, MtRefusal.MALFORMED),
        (SET, b"\x00", MtRefusal.MALFORMED),
        (SET, bytes([1, 1]) + b"\x00" * 7, MtRefusal.MALFORMED),
        (SET, bytes([2, 1]) + f64(60) + bytes([1]) + f64(61), MtRefusal.MALFORMED),
        (0, b"", MtRefusal.UNKNOWN_COMMAND),
        (99, b"", MtRefusal.UNKNOWN_COMMAND),
        (SET, bytes([1, 200]) + f64(1), MtRefusal.UNKNOWN_PARAMETER),
        (SET, bytes([1, 1]) + f64(101), MtRefusal.OUT_OF_BOUNDS),
        (SET, bytes([1, 1]) + f64(math.nan), MtRefusal.OUT_OF_BOUNDS),
        (SET, bytes([1, 8]) + f64(600.5), MtRefusal.OUT_OF_BOUNDS),
        (MISSION, b"\x02\xff\xff\xff\xff\x01", MtRefusal.MALFORMED),
        # version 2, start now, one loop repeated 0 times: valid bytes, an invalid mission
        (MISSION, bytes.fromhex("02ffffffff0180000100e807b009"), MtRefusal.MISSION_REFUSED),
        # a depth increment of -2 m taking the second repetition of 1 m above the surface
        (MISSION, bytes.fromhex("02ffffffff0181028f03010064b009"), MtRefusal.MISSION_REFUSED),
    ],
)
def test_authentic_but_wrong_bodies_are_refused(kind: int, body: bytes, cause: MtRefusal) -> None:
    error = refused(signed(kind, body, counter=12), last=11)
    assert error.cause is cause
    assert error.counter == 12  # authentic: the float may report which message it refused


def test_the_format_byte_is_checked() -> None:
    message = bytearray(encode_mt(Surface(), KEY, 3))
    message[0] = 0x22
    assert refused(bytes(message)).cause is MtRefusal.UNKNOWN_VERSION
    assert refused(encode_telemetry(EXAMPLE)).cause is MtRefusal.UNKNOWN_VERSION
    assert refused(b"").cause is MtRefusal.MALFORMED


@pytest.mark.parametrize("counter", [0, -1, 2**32, True, 1.0])
def test_the_encoder_refuses_a_bad_counter(counter: Any) -> None:
    with pytest.raises(IridiumError, match="counter"):
        encode_mt(Surface(), KEY, counter)


def test_the_largest_counter_is_accepted() -> None:
    assert decode_mt(encode_mt(Abort(), KEY, 2**32 - 1), KEY, 2**32 - 2).counter == 2**32 - 1


@pytest.mark.parametrize("key", [b"", bytes(15), bytes(65)])
def test_a_key_of_the_wrong_size_is_refused(key: bytes) -> None:
    with pytest.raises(IridiumError, match="16 to 64 bytes"):
        encode_mt(Surface(), key, 1)
    with pytest.raises(IridiumError, match="16 to 64 bytes"):
        decode_mt(encode_mt(Surface(), KEY, 1), key, 0)


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ((), "no parameter"),
        ((("safety.max_depth_m", 10.0),), "not a parameter the shore may set"),
        ((("safety.max_humidity_pct", 101.0),), r"outside 10\.\.100 %"),
        ((("safety.max_humidity_pct", math.inf),), "outside"),
        ((("iridium.idle_period_s", 600.5),), "not a whole number"),
        ((("safety.min_pack_v", 9.0), ("safety.min_pack_v", 9.5)), "twice"),
    ],
)
def test_the_encoder_refuses_bad_parameters(values: Any, match: str) -> None:
    with pytest.raises(IridiumError, match=match):
        encode_mt(SetParameters(values), KEY, 1)


def test_times_are_refused_outside_the_range_or_with_fractions() -> None:
    with pytest.raises(IridiumError, match="whole second"):
        encode_mt(SleepUntil(datetime(2024, 6, 1, 8, 0, 0, 1, tzinfo=UTC)), KEY, 1)
    with pytest.raises(IridiumError, match="outside"):
        encode_mt(NewStart(datetime(1999, 1, 1, tzinfo=UTC)), KEY, 1)
    with pytest.raises(IridiumError, match="no time zone"):
        encode_mt(SleepUntil(datetime(2024, 6, 1)), KEY, 1)


def test_parameter_ids_and_names_are_unique() -> None:
    assert len({p.id for p in PARAMETERS}) == len({p.name for p in PARAMETERS}) == len(PARAMETERS)
    assert all(1 <= p.id <= 255 and p.low < p.high for p in PARAMETERS)


@pytest.mark.parametrize("parameter", PARAMETERS, ids=lambda p: p.name)
def test_parameter_bounds_are_within_the_configuration(parameter: Any) -> None:
    section, key = parameter.name.split(".")
    for bound in (parameter.low, parameter.high):
        value = int(bound) if parameter.integer else bound
        cfg = Config.model_validate({section: {key: value}})
        assert getattr(getattr(cfg, section), key) == value


def test_iridium_errors_are_seabot_errors() -> None:
    assert issubclass(MtRefused, IridiumError) and issubclass(IridiumError, SeabotError)
