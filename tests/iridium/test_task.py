"""The daemon's Iridium sessions end to end on the simulated float: MOs at the gateway
that decode into the float's true positions, MT missions and commands, refusals named in
the next MO, no sky, a ring in a reply, corrupted MTs, and a modem on a real pty."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from seabotd.bus import Bus
from seabotd.config import Config
from seabotd.daemon import RunResult, run_missions
from seabotd.iridium.codec import (
    EmergencyCause,
    MtRefusal,
    NewMission,
    NewStart,
    Phase,
    SetParameters,
    SleepUntil,
    Surface,
    decode_telemetry,
    encode_mt,
)
from seabotd.iridium.shore import iridium_main
from seabotd.messages import IridiumSession, OperatorCommand
from seabotd.mission.model import Mission, parse_mission
from seabotd.mission.runner import REPLACED
from seabotd.net.link import CounterStore
from seabotd.sim.hardware import sim_hardware
from seabotd.sim.world import SimWorld
from tests.conftest import RunVirtual
from tests.iridium.pty_modem import PtyModem

KEY = bytes(range(32))
EARTH_M_PER_DEG = 111_195.0


def mission(*legs: tuple[float, float]) -> Mission:
    return parse_mission(
        {
            "version": 1,
            "start": "now",
            "waypoint": [{"depth_m": d, "duration_s": t} for d, t in legs],
        }
    )


THREE_LEGS = mission((0.0, 300), (2.0, 600), (0.0, 300), (2.0, 600), (0.0, 300))
NEXT = mission((3.0, 700))


def distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    dy = (lat1 - lat2) * EARTH_M_PER_DEG
    dx = (lon1 - lon2) * EARTH_M_PER_DEG * math.cos(math.radians(lat1))
    return math.hypot(dx, dy)


@dataclass
class Run:
    results: list[RunResult]
    world: SimWorld
    track: list[tuple[float, float, float]]
    utc_track: list[tuple[datetime, float, float]]
    sessions: list[IridiumSession]
    orders: list[OperatorCommand]


def run(
    run_virtual: RunVirtual,
    plan: Mission,
    cfg: Config | None = None,
    before: Callable[[SimWorld], None] | None = None,
    key: bytes | None = KEY,
    speed: float | None = None,
    counters: CounterStore | None = None,
) -> Run:
    cfg = cfg or Config()

    async def scenario() -> Run:
        loop = asyncio.get_running_loop()
        bus = Bus()
        hardware, world = sim_hardware(cfg, plan, loop, bus.publish)
        if before is not None:
            before(world)
        track: list[tuple[float, float, float]] = []
        utc_track: list[tuple[datetime, float, float]] = []
        sub = bus.subscribe(IridiumSession, OperatorCommand, maxsize=1000)

        async def follow() -> None:
            while True:
                world.advance()
                lat, lon = world.drift.lat_deg, world.drift.lon_deg
                track.append((loop.time(), lat, lon))
                utc_track.append((hardware.utc.now(), lat, lon))
                await asyncio.sleep(0.5)

        follower = asyncio.create_task(follow())
        try:
            results = await run_missions(
                cfg,
                plan,
                hardware=hardware,
                bus=bus,
                iridium_key=key,
                iridium_counters=counters or CounterStore(None),
            )
        finally:
            follower.cancel()
        msgs = sub.drain()
        return Run(
            results,
            world,
            track,
            utc_track,
            [m for m in msgs if isinstance(m, IridiumSession)],
            [m for m in msgs if isinstance(m, OperatorCommand)],
        )

    return run_virtual(scenario(), speed=speed)


def truth_at(track: list[tuple[float, float, float]], t: float) -> tuple[float, float]:
    _, lat, lon = min(track, key=lambda p: abs(p[0] - t))
    return lat, lon


def test_three_surface_legs_leave_three_mos_with_the_true_positions(
    run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, "seabotd.iridium")
    r = run(run_virtual, THREE_LEGS)
    assert r.results[-1].failure is None
    assert r.world.modem is not None
    mos = r.world.modem.gateway.mo
    assert len(mos) == 4  # three surface waypoints and the end of the mission
    assert [m.momsn for m in mos] == [1, 2, 3, 4]
    for mo in mos:
        t = decode_telemetry(mo.payload)
        lat, lon = truth_at(r.track, mo.time_s)
        assert distance_m(t.lat_deg, t.lon_deg, lat, lon) < 2.0
        assert t.fix_quality > 0 and t.safety.name == "NOMINAL"
        assert all(10.0 < v < 13.0 for v in t.pack_v)
    phases = [decode_telemetry(m.payload).phase for m in mos]
    assert phases[:3] == [Phase.SURFACE] * 3
    assert decode_telemetry(mos[1].payload).stops_done == 1
    assert decode_telemetry(mos[1].payload).max_depth_m == pytest.approx(2.0, abs=0.05)
    assert [s.mo_sent for s in r.sessions] == [True] * 4
    assert [s.mo_hex for s in r.sessions] == [m.payload.hex() for m in mos]
    # A session that sent is logged for the record, not as a warning.
    said = [r for r in caplog.records if r.getMessage().startswith("Iridium session (")]
    assert len(said) == 4 and all(r.levelno == logging.INFO for r in said)


def test_an_mt_mission_replaces_the_current_one_at_the_next_surfacing(
    run_virtual: RunVirtual,
) -> None:
    mt = encode_mt(NewMission(NEXT), KEY, 7)

    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(mt)

    r = run(run_virtual, THREE_LEGS, before=queue)
    first, second = r.results
    assert first.failure == REPLACED
    assert second.failure is None
    assert second.summary is not None
    dives = [s for s in second.summary.stops if not s.surface]
    assert len(dives) == 1 and dives[0].depth_m == 3.0
    assert r.world.modem is not None
    last = decode_telemetry(r.world.modem.gateway.mo[-1].payload)
    assert last.last_mt_counter == 7 and last.last_mt_refusal == MtRefusal.NONE


def test_a_forged_and_a_replayed_mt_are_refused_and_named_in_the_next_mo(
    run_virtual: RunVirtual,
) -> None:
    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        gateway = world.modem.gateway
        gateway.queue_mt(encode_mt(SetParameters((("safety.min_pack_v", 9.0),)), KEY, 5))
        gateway.queue_mt(encode_mt(Surface(), b"\x01" * 32, 6))  # another key
        gateway.queue_mt(encode_mt(Surface(), KEY, 5))  # replayed counter

    r = run(run_virtual, THREE_LEGS, before=queue)
    assert r.results[-1].failure is None  # neither surface command was obeyed
    assert [(o.command, o.key, o.value) for o in r.orders] == [("set", "safety.min_pack_v", 9.0)]
    assert r.world.modem is not None
    second = decode_telemetry(r.world.modem.gateway.mo[1].payload)
    assert second.last_mt_counter == 5
    assert second.last_mt_refusal == MtRefusal.REPLAYED  # the last of the two refused


def test_an_mt_limit_the_live_reading_already_passes_is_refused(
    run_virtual: RunVirtual,
) -> None:
    """`safety.min_pack_v` 13 V over packs at 12 V (within its bounds): the power rule
    would have fired at once and aborted the mission. Refused, and said in the next MO."""

    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(
            encode_mt(SetParameters((("safety.min_pack_v", 13.0),)), KEY, 4)
        )

    r = run(run_virtual, THREE_LEGS, before=queue)
    assert r.results[-1].failure is None
    assert r.orders == []
    assert r.world.modem is not None
    second = decode_telemetry(r.world.modem.gateway.mo[1].payload)
    assert second.last_mt_refusal == MtRefusal.OUT_OF_BOUNDS
    assert second.last_mt_counter == 0  # refused: its counter not used up


def test_an_mt_new_start_out_of_bounds_is_refused_as_a_file_would_be(
    run_virtual: RunVirtual, tmp_path: Path
) -> None:
    """A new start in 2136 (a typo): a copy of the mission with it skipped the start's
    bounds, was accepted, and the mission was then dropped by an energy abort (and
    refused from the spool after any restart). Now refused, the counter not used up."""

    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(encode_mt(NewStart(datetime(2136, 2, 7, tzinfo=UTC)), KEY, 3))

    store = CounterStore(tmp_path / "mt-counter")
    r = run(run_virtual, THREE_LEGS, before=queue, counters=store)
    assert len(r.results) == 1 and r.results[0].failure is None  # not replaced
    assert r.world.modem is not None
    second = decode_telemetry(r.world.modem.gateway.mo[1].payload)
    assert second.last_mt_refusal == MtRefusal.MISSION_REFUSED and store.last == 0


def test_an_mt_whose_counter_cannot_be_kept_is_refused_not_run(
    run_virtual: RunVirtual, tmp_path: Path
) -> None:
    """The counter file's directory gone (or read-only under ProtectSystem): the first
    MT killed the daemon mid-mission. Now it is not executed (it could be replayed) and
    the next MO names the refusal; the mission goes on."""

    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(encode_mt(Surface(), KEY, 3))

    store = CounterStore(tmp_path / "gone" / "mt-counter")
    r = run(run_virtual, THREE_LEGS, before=queue, counters=store)
    assert r.results[-1].failure is None and r.orders == []
    assert r.world.modem is not None
    second = decode_telemetry(r.world.modem.gateway.mo[1].payload)
    assert second.last_mt_refusal == MtRefusal.OTHER and store.last == 0


def test_without_a_key_every_mt_is_refused(run_virtual: RunVirtual) -> None:
    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(encode_mt(Surface(), KEY, 1))

    r = run(run_virtual, THREE_LEGS, before=queue, key=None)
    assert r.results[-1].failure is None and r.orders == []
    assert r.world.modem is not None
    assert decode_telemetry(r.world.modem.gateway.mo[1].payload).last_mt_refusal == (
        MtRefusal.NO_KEY
    )


def test_with_no_sky_the_float_retries_within_its_budget_and_goes_on(
    run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    cfg = Config.model_validate({"sim": {"iridium": {"no_service": True}}})
    r = run(run_virtual, THREE_LEGS, cfg)
    assert r.results[-1].failure is None
    assert r.world.modem is not None and r.world.modem.gateway.mo == []
    assert len(r.sessions) == 4
    for s in r.sessions:
        assert not s.mo_sent and s.attempts >= 2 and s.mo_status == 32
        codes = s.sbdix.split(";")
        assert len(codes) == s.attempts and all(c.startswith("32,") for c in codes)
    # Each surface session stays within what its 300 s waypoint had left.
    assert all(s.duration_s <= 300.0 for s in r.sessions[:3])
    assert r.sessions[-1].duration_s <= Config().iridium.session_budget_s + 15.0
    said = [r for r in caplog.records if r.getMessage().startswith("Iridium session (")]
    assert len(said) == 4 and all(r.levelno == logging.WARNING for r in said)
    assert "MO not sent" in said[0].getMessage()


def test_a_ring_in_a_reply_and_corrupted_mts_are_survived(run_virtual: RunVirtual) -> None:
    cfg = Config.model_validate(
        {"sim": {"iridium": {"ring_in_reply": True, "corrupt_mt_probability": 1.0}}}
    )

    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(encode_mt(Surface(), KEY, 1))

    r = run(run_virtual, THREE_LEGS, cfg, before=queue)
    assert r.results[-1].failure is None and r.orders == []
    assert all(s.mo_sent for s in r.sessions)


def test_an_mt_surface_ends_the_mission_at_once(run_virtual: RunVirtual) -> None:
    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(encode_mt(Surface(), KEY, 3))

    r = run(run_virtual, THREE_LEGS, before=queue)
    assert r.results[-1].failure == "surfaced on operator command"
    assert [o.command for o in r.orders] == ["surface"]


SIM_START = datetime(2026, 12, 17, 8, 0, tzinfo=UTC)


def test_an_mt_sleep_puts_the_float_to_sleep_through_the_power_board(
    run_virtual: RunVirtual,
) -> None:
    """At the first surface leg's session an MT asks the float to sleep until 10:00: it
    leaves the mission at that safe point, asks the power board to cut its power 30 s
    later and to wake it at 10:00, and the run ends asleep (exit 0)."""
    until = SIM_START + timedelta(hours=2)

    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(encode_mt(SleepUntil(until), KEY, 4))

    cfg = Config.model_validate({"sim": {"start_utc": "2026-12-17T08:00:00Z"}})
    r = run(run_virtual, THREE_LEGS, cfg=cfg, before=queue)
    last = r.results[-1]
    assert last.sleeping_until == until and last.failure is None
    power = r.world.power
    assert power.sleep_requested
    # Asked at the first session (within the first surface leg), woken at 10:00.
    asleep_s = max(t for t, _, _ in r.track)
    assert asleep_s < 300.0
    assert power.wakeup_s == pytest.approx(7200.0 - asleep_s - 30.0, abs=2.0)
    assert r.world.physics.z < 0.1  # it never dived


@pytest.mark.parametrize(
    ("offset", "why"),
    [(timedelta(seconds=30), "outside 120 s"), (timedelta(days=30), "outside 120 s..921599 s")],
    ids=["too soon", "beyond the countdown"],
)
def test_an_mt_sleep_the_board_cannot_count_is_refused_and_named(
    run_virtual: RunVirtual, offset: timedelta, why: str, caplog: pytest.LogCaptureFixture
) -> None:
    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(encode_mt(SleepUntil(SIM_START + offset), KEY, 4))

    cfg = Config.model_validate({"sim": {"start_utc": "2026-12-17T08:00:00Z"}})
    r = run(run_virtual, THREE_LEGS, cfg=cfg, before=queue)
    assert r.results[-1].sleeping_until is None and r.results[-1].failure is None
    assert not r.world.power.sleep_requested
    second = decode_telemetry(r.world.modem.gateway.mo[1].payload)
    assert second.last_mt_refusal == MtRefusal.OUT_OF_BOUNDS
    assert why in caplog.text


def test_a_modem_on_a_pty_as_a_real_one_on_a_serial_port(
    run_virtual: RunVirtual, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The project's driver through the real serial backend against an emulator written
    apart from the project; the MT made by `seabotd iridium encode-mission`."""
    key_file = tmp_path / "k.key"
    key_file.write_text(KEY.hex() + "\n")
    next_file = tmp_path / "next.toml"
    next_file.write_text(
        'version = 1\nstart = "now"\n[[waypoint]]\ndepth_m = 1.5\nduration_s = 500\n'
    )
    assert (
        iridium_main(
            [
                "encode-mission",
                str(next_file),
                "--key-file",
                str(key_file),
                "--counter",
                "9",
                "--out",
                str(tmp_path / "next.sbd"),
            ]
        )
        == 0
    )
    capsys.readouterr()
    short = mission((0.0, 120), (1.0, 500), (0.0, 120))
    with PtyModem() as modem:
        modem.queue_mt((tmp_path / "next.sbd").read_bytes())
        cfg = Config.model_validate({"modem": {"backend": "hardware", "port": modem.port}})
        r = run(run_virtual, short, cfg, speed=40.0)
        received = list(modem.received_mo)
    first, second = r.results
    assert first.failure == REPLACED and second.failure is None
    assert second.summary is not None
    assert [s.depth_m for s in second.summary.stops if not s.surface] == [1.5]
    assert len(received) >= 2
    for _, payload in received:
        assert iridium_main(["decode", payload.hex(), "--json"]) == 0
        decoded: dict[str, Any] = json.loads(capsys.readouterr().out)
        t = decode_telemetry(payload)
        assert decoded["lat_deg"] == pytest.approx(t.lat_deg)
        assert math.isfinite(t.lat_deg)
    assert decode_telemetry(received[-1][1]).last_mt_counter == 9


def test_three_surface_legs_through_a_pty_modem_decode_to_the_true_positions(
    run_virtual: RunVirtual, capsys: pytest.CaptureFixture[str]
) -> None:
    """As a real modem on a serial port: every MO the independent emulator received is
    decoded by `seabotd iridium decode --json` into where the float truly was and how it
    was; a ring in the middle of a reply is survived."""
    legs = mission((0.0, 60), (1.0, 400), (0.0, 60), (1.0, 400), (0.0, 60))
    with PtyModem(ring_mid_reply=True) as modem:
        cfg = Config.model_validate({"modem": {"backend": "hardware", "port": modem.port}})
        r = run(run_virtual, legs, cfg, speed=40.0)
        received = list(modem.received_mo)
    assert r.results[-1].failure is None
    assert [n for n, _ in received] == [1, 2, 3, 4]  # three surface legs and the end
    capsys.readouterr()
    for n, (_, payload) in enumerate(received):
        assert iridium_main(["decode", payload.hex(), "--json"]) == 0
        decoded: dict[str, Any] = json.loads(capsys.readouterr().out)
        when = datetime.fromisoformat(decoded["time"].replace("Z", "+00:00"))
        _, lat, lon = min(r.utc_track, key=lambda p: abs((p[0] - when).total_seconds()))
        assert distance_m(decoded["lat_deg"], decoded["lon_deg"], lat, lon) < 2.0
        assert decoded["safety"] == "nominal" and decoded["emergency_cause"] == "none"
        assert decoded["phase"] == ("surface" if n < 3 else "surfacing")
        assert all(10.0 < v < 13.0 for v in decoded["pack_v"])
        assert decoded["stops_done"] == [0, 1, 1, 0][n]  # dived since the last MO


async def _missions(
    cfg: Config,
    plan: Mission,
    *,
    serve: bool,
    before: Callable[[SimWorld], None] | None = None,
    until_s: float | None = None,
) -> tuple[list[RunResult], SimWorld]:
    """`run_missions` on the simulated float (serving or not) to its end, or cancelled
    after `until_s` of loop time (then no result)."""
    loop = asyncio.get_running_loop()
    bus = Bus()
    hardware, world = sim_hardware(cfg, plan, loop, bus.publish)
    if before is not None:
        before(world)
    call = run_missions(
        cfg,
        plan,
        hardware=hardware,
        bus=bus,
        iridium_key=KEY,
        iridium_counters=CounterStore(None),
        serve=serve,
    )
    if until_s is None:
        return await call, world
    task = asyncio.create_task(call)
    await asyncio.sleep(until_s)
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task
    return [], world


@pytest.mark.parametrize("serve", [False, True])
def test_a_float_that_cannot_dive_calls_home_with_its_position(
    run_virtual: RunVirtual, serve: bool
) -> None:
    """A required device dead at boot: the daemon ended without a single session, and
    under systemd restarted, failed and ended again, for ever, silent. Now it sends the
    cause (code 21) and a fresh position; serving, it calls again every idle period until
    the device answers, and then ends for a fresh start."""
    cfg = Config.model_validate(
        {
            "safety": {"preflight_s": 4.0},
            "iridium": {"idle_period_s": 600},
            "sim": {
                "faults": [
                    {"device": "pressure", "kind": "off", "start_s": 0.0, "duration_s": 1500.0}
                ]
            },
        }
    )

    results, world = run_virtual(_missions(cfg, THREE_LEGS, serve=serve))
    assert results[-1].failure is not None and results[-1].failure.startswith("refusing to dive")
    assert world.modem is not None
    mos = [decode_telemetry(m.payload) for m in world.modem.gateway.mo]
    assert len(mos) == (3 if serve else 1)  # at 0, 600 and 1200 s; at 1800 s it answers
    for mo in mos:
        assert mo.emergency_cause == EmergencyCause.DEVICES
        assert mo.fix_quality > 0 and math.isfinite(mo.lat_deg) and math.isfinite(mo.lon_deg)


def test_a_float_waiting_for_its_start_calls_every_idle_period(run_virtual: RunVirtual) -> None:
    """A start an hour ahead (a typo, or a planned one): the float waited silent at the
    surface, and a correcting MT reached it only at the start. Now a session every
    `idle_period_s`, each over before the start; the MT is taken at the session after it
    was queued, and the dive is not delayed."""
    late = mission((2.0, 300)).model_copy(update={"start": SIM_START + timedelta(hours=1)})

    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(
            encode_mt(SetParameters((("safety.min_pack_v", 9.0),)), KEY, 7)
        )

    cfg = Config.model_validate(
        {"sim": {"start_utc": "2026-12-17T08:00:00Z"}, "iridium": {"idle_period_s": 900}}
    )
    r = run(run_virtual, late, cfg=cfg, before=queue)
    assert r.results[-1].failure is None
    waiting = [s for s in r.sessions if s.why == "waiting for the start"]
    assert len(waiting) == 4, [(s.time_s, s.why) for s in r.sessions]  # 0, 900, 1800, 2700 s
    assert all(s.time_s + 1.0 < 3600.0 for s in waiting)
    assert [(o.command, o.key) for o in r.orders] == [("set", "safety.min_pack_v")]
    # (No failure: the stop, 300 s from the start, was reached: the dive was on time.)


def test_an_emergency_stays_latched_through_idle_periods_without_a_state(
    run_virtual: RunVirtual,
) -> None:
    """Serving without `--state-dir`: an MT abort latched the emergency for the mission,
    and the idle periods after it forgot it (their MOs said nominal, and a new mission
    would have dived without a clear). It is held in memory from run to run."""
    from seabotd.iridium.codec import Abort, SafetyState

    cfg = Config.model_validate({"iridium": {"idle_period_s": 600}})
    plan = mission((0.0, 200), (2.0, 400), (0.0, 200))

    def queue(world: SimWorld) -> None:
        assert world.modem is not None
        world.modem.gateway.queue_mt(encode_mt(Abort(), KEY, 1))

    _, world = run_virtual(_missions(cfg, plan, serve=True, before=queue, until_s=3000.0))
    assert world.modem is not None
    mos = [decode_telemetry(m.payload) for m in world.modem.gateway.mo]
    assert len(mos) >= 4  # the abort's session and those of the idle periods after it
    assert all(mo.safety != SafetyState.NOMINAL for mo in mos[1:]), [mo.safety for mo in mos]


@pytest.mark.parametrize("latency_s", [0.3, 1.0])
def test_a_slow_modem_link_still_boots_and_sends(run_virtual: RunVirtual, latency_s: float) -> None:
    """0.3 s each way: every boot `AT` timed out at its 0.5 s poll and its late `OK` was
    dropped as stale, for the whole deployment. The polls now grow."""
    fault = {"device": "modem", "kind": "slow", "start_s": 0.0, "latency_s": latency_s}
    cfg = Config.model_validate({"sim": {"faults": [fault]}})
    r = run(run_virtual, THREE_LEGS, cfg)
    assert r.results[-1].failure is None
    assert r.world.modem is not None and len(r.world.modem.gateway.mo) == 4
