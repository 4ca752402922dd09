"""The whole daemon on virtual time: real drivers, emulated devices, MCAP recording."""

from __future__ import annotations

import asyncio
import bisect
import logging
from pathlib import Path

import pytest

from seabotd.config import Config, FaultConfig
from seabotd.daemon import RunResult, run_daemon
from seabotd.mission.model import Mission, parse_mission
from seabotd.recorder import read_messages
from seabotd.sim.report import format_summary
from tests.conftest import RunVirtual

SHORT = parse_mission(
    {
        "version": 1,
        "start": "now",
        "waypoint": [
            {"depth_m": 1.0, "duration_s": 600, "limit_velocity_m_s": 0.04},
            {"depth_m": 3.0, "duration_s": 500},
        ],
    }
)


def run(
    run_virtual: RunVirtual, cfg: Config, mission: Mission, log: Path | None = None
) -> RunResult:
    return run_virtual(run_daemon(cfg, mission, log_path=log))


def with_sim(cfg: Config, **sim: object) -> Config:
    return cfg.model_copy(update={"sim": cfg.sim.model_copy(update=sim)})


def assert_bounds(result: RunResult) -> None:
    assert result.summary is not None
    stops = [s for s in result.summary.stops if not s.surface]
    assert stops
    for s in stops:
        assert s.overshoot_m <= 0.01, s
        assert s.rms_error_m <= 0.005, s
        assert s.max_error_m <= 0.02, s
        assert s.piston_moving_fraction <= 0.05, s
        assert s.equilibrium_error_m3 <= 1e-6, s
    assert result.summary.all_finite


@pytest.fixture(scope="module")
def short_run(
    tmp_path_factory: pytest.TempPathFactory, run_virtual: RunVirtual
) -> tuple[RunResult, Path]:
    log = tmp_path_factory.mktemp("run") / "short.mcap"
    return run(run_virtual, Config(), SHORT, log), log


def test_short_mission_meets_the_bounds_from_a_cold_start(
    short_run: tuple[RunResult, Path],
) -> None:
    result, _ = short_run
    assert_bounds(result)
    # The mission ends by itself once the float is back at the surface.
    assert SHORT.duration_s < result.sim_time_s < SHORT.duration_s + 600
    assert result.summary is not None and result.summary.energy_wh > 0


def test_everything_is_recorded(short_run: tuple[RunResult, Path]) -> None:
    result, log = short_run
    assert result.mcap_path == log
    counts: dict[str, int] = {}
    last: dict[str, dict[str, object]] = {}
    times = []
    for topic, t_ns, msg in read_messages(log):
        counts[topic] = counts.get(topic, 0) + 1
        last[topic] = msg
        times.append(t_ns)
    prefix = "seabot/seabot1/"
    for topic in (
        "depth_estimate",
        "depth_setpoint",
        "piston_state",
        "piston_command",
        "pressure_sample",
        "sim/truth",
        "safety_status",
    ):
        assert counts.get(prefix + topic, 0) > 0, topic
    # 5 Hz estimates and truth over the whole run.
    assert counts[prefix + "depth_estimate"] == pytest.approx(result.sim_time_s * 5, rel=0.02)
    assert counts[prefix + "sim/truth"] == pytest.approx(result.sim_time_s * 5, rel=0.02)
    assert set(last[prefix + "depth_estimate"]) >= {
        "depth_m",
        "velocity_m_s",
        "v0_m3",
        "chi_m2",
        "valid",
        "depth_var_m2",
    }
    assert set(last[prefix + "depth_setpoint"]) >= {"depth_m", "limit_velocity_m_s", "waypoint"}
    assert set(last[prefix + "piston_state"]) >= {
        "position_ticks",
        "volume_m3",
        "switch_out",
        "switch_in",
    }
    assert set(last[prefix + "sim/truth"]) >= {"depth_m", "velocity_m_s", "piston_volume_m3"}
    # log_time is UTC in ns, spanning the simulated run.
    span_s = (max(times) - min(times)) / 1e9
    assert span_s == pytest.approx(result.sim_time_s, abs=2.0)
    # The run ended at the surface with the piston out.
    assert last[prefix + "sim/truth"]["depth_m"] < 0.1  # type: ignore[operator]


def test_every_device_is_recorded_at_its_rate(short_run: tuple[RunResult, Path]) -> None:
    """Each device's topic at its configured rate; the attitude at 10 Hz at the surface
    and 1 Hz below it; no GNSS position while the antenna is under water."""
    result, log = short_run
    prefix = "seabot/seabot1/"
    by_topic: dict[str, list[dict[str, object]]] = {}
    for topic, _, msg in read_messages(log):
        by_topic.setdefault(topic.removeprefix(prefix), []).append(msg)
    duration = result.sim_time_s
    rates = {
        "pressure_sample": 5.0,
        "piston_state": 5.0,
        "internal_sample": 1.0,
        "water_temperature": 1.0,
        "battery_state": 1.0 / Config().power.period_s,
        "gnss_fix": 1.0,
    }
    for topic, hz in rates.items():
        assert len(by_topic.get(topic, [])) == pytest.approx(duration * hz, rel=0.03), topic
    truth = by_topic["sim/truth"]
    truth_t = [float(m["time_s"]) for m in truth]  # type: ignore[arg-type]

    def depth_at(t: float) -> float:
        i = min(bisect.bisect_left(truth_t, t), len(truth) - 1)
        return float(truth[i]["depth_m"])  # type: ignore[arg-type]

    fixes = by_topic["gnss_fix"]
    with_position = [f for f in fixes if f["lat_deg"] is not None]
    assert with_position, "no fix at all at the surface"
    for f in with_position:
        # The fix of an epoch comes about a second after the receiver computed it.
        t = float(f["time_s"])  # type: ignore[arg-type]
        assert min(depth_at(t - 1.2), depth_at(t)) < 0.0, f
    under = [f for f in fixes if depth_at(float(f["time_s"]) - 1.2) > 0.05]  # type: ignore[arg-type]
    assert under and all(f["lat_deg"] is None for f in under)
    attitude = by_topic["attitude"]
    surface = [a for a in attitude if depth_at(float(a["time_s"])) < 0.0]  # type: ignore[arg-type]
    deep = [a for a in attitude if depth_at(float(a["time_s"])) > 0.5]  # type: ignore[arg-type]
    surface_s = sum(0.2 for t in truth if float(t["depth_m"]) < 0.0)  # type: ignore[arg-type]
    deep_s = sum(0.2 for t in truth if float(t["depth_m"]) > 0.5)  # type: ignore[arg-type]
    assert len(surface) == pytest.approx(surface_s * 10, rel=0.1)
    assert len(deep) == pytest.approx(deep_s * 1, rel=0.1)
    healthy = {m["device"] for m in by_topic["device_health"] if m["healthy"]}
    assert healthy >= {"pressure", "piston", "power", "internal_sensor", "imu", "gnss"}


def test_garbage_burst_is_rejected_and_later_stops_hold(run_virtual: RunVirtual) -> None:
    fault = FaultConfig(device="pressure", kind="garbage", start_s=800.0, duration_s=10.0)
    result = run(run_virtual, with_sim(Config(), faults=(fault,)), SHORT)
    assert_bounds(result)


def test_pressure_sensor_silence_is_survived(run_virtual: RunVirtual) -> None:
    fault = FaultConfig(device="pressure", kind="nack", start_s=800.0, duration_s=5.0)
    result = run(run_virtual, with_sim(Config(), faults=(fault,)), SHORT)
    assert_bounds(result)


def test_without_mismatch_v0_and_chi_converge_by_the_third_stop(
    tmp_path: Path, run_virtual: RunVirtual
) -> None:
    cfg = with_sim(Config(), chi2_m=0.0)
    mission = parse_mission(
        {
            "version": 1,
            "waypoint": [
                {"depth_m": d, "duration_s": 900, "limit_velocity_m_s": 0.04}
                for d in (1.0, 5.0, 10.0)
            ],
        }
    )
    log = tmp_path / "conv.mcap"
    run(run_virtual, cfg, mission, log)
    estimates = [(t, m) for topic, t, m in read_messages(log) if topic.endswith("/depth_estimate")]
    t0 = estimates[0][0]
    end_third = [m for t, m in estimates if (t - t0) / 1e9 <= 2700.0][-1]
    piston_range = cfg.float.piston_volume_max_m3 - cfg.float.piston_volume_min_m3
    assert abs(end_third["v0_m3"] - cfg.sim.piston_offset_m3) <= 0.02 * piston_range
    assert abs(end_third["chi_m2"] - cfg.sim.chi_m2) <= 0.10 * cfg.sim.chi_m2


def test_a_long_sensor_outage_surfaces_the_float(tmp_path: Path, run_virtual: RunVirtual) -> None:
    fault = FaultConfig(device="pressure", kind="nack", start_s=700.0, duration_s=300.0)
    log = tmp_path / "outage.mcap"
    run(run_virtual, with_sim(Config(), faults=(fault,)), SHORT, log)
    t0 = None
    emergency_at = None
    depth_at_end = None
    for topic, t_ns, msg in read_messages(log):
        t0 = t_ns if t0 is None else t0
        t = (t_ns - t0) / 1e9
        if topic.endswith("/safety_status") and msg["emergency"] and emergency_at is None:
            emergency_at = t
        if topic.endswith("/sim/truth"):
            depth_at_end = msg["depth_m"]
    # The estimate stays valid while predicting alone (until its sigma passes 6 cm,
    # about 11 s, at most 20 s); 30 s after that ([safety] max_estimate_outage_s),
    # safety acts.
    assert emergency_at is not None and 738.0 <= emergency_at <= 755.0
    # The mission still wanted 3 m; safety brought the float up, and the run ended there.
    assert depth_at_end is not None and depth_at_end < 0.3


def test_a_float_that_learns_utc_from_gnss_starts_a_scheduled_mission_on_time(
    run_virtual: RunVirtual,
) -> None:
    """The float's clock (no RTC): UTC learnt from the receiver's fixes at the surface;
    the mission scheduled in UTC starts at its time, not at the Pi's idea of it."""
    import dataclasses

    from seabotd.bus import Bus
    from seabotd.clock import GnssUtcClock
    from seabotd.messages import DepthSetpoint
    from seabotd.sim.hardware import sim_hardware

    mission = parse_mission(
        {
            "version": 1,
            "start": "2019-10-10T15:06:00Z",
            "waypoint": [{"depth_m": 1.0, "duration_s": 300}],
        }
    )

    async def scenario() -> tuple[RunResult, list[DepthSetpoint], GnssUtcClock]:
        loop = asyncio.get_running_loop()
        bus = Bus()
        sub = bus.subscribe(DepthSetpoint, maxsize=100)
        hardware, _ = sim_hardware(Config(), mission, loop, bus.publish)
        clock = GnssUtcClock(loop.time)  # the system clock (2026) says 2019 is long past
        result = await run_daemon(
            Config(), mission, hardware=dataclasses.replace(hardware, utc=clock), bus=bus
        )
        return result, sub.drain(), clock

    result, setpoints, clock = run_virtual(scenario())
    assert clock.synchronised
    dive = next(s for s in setpoints if s.phase == "dive")
    # The simulated world starts a minute before the mission's UTC start.
    assert 59.0 <= dive.time_s <= 61.5
    assert result.failure is None


SCHEDULED = parse_mission(
    {
        "version": 1,
        "start": "2026-12-17T10:00:00Z",
        "waypoint": [{"depth_m": 5.0, "duration_s": 1800}, {"depth_m": 8.0, "duration_s": 1800}],
    }
)
"""Two stops of 30 min from a fixed start, for the late-start tests."""


@pytest.mark.parametrize(
    ("now", "refused", "first_dive"),
    [
        ("2026-12-17T12:00:00Z", True, None),  # an hour after its end
        ("2026-12-17T10:45:00Z", False, 1),  # 45 min into its first stop of 30 min
    ],
)
def test_a_mission_taken_up_after_its_fixed_start(
    run_virtual: RunVirtual,
    caplog: pytest.LogCaptureFixture,
    now: str,
    refused: bool,
    first_dive: int | None,
) -> None:
    """A fresh mission scheduled in UTC and uploaded (or started) late: one already over
    is refused before any dive, saying so; one under way is joined where its schedule
    is, with a warning naming the stops missed."""
    from seabotd.bus import Bus
    from seabotd.messages import DepthSetpoint

    mission = SCHEDULED
    cfg = Config.model_validate({"sim": {"start_utc": now}})
    bus = Bus()
    sub = bus.subscribe(DepthSetpoint, maxsize=10_000)
    with caplog.at_level(logging.WARNING, logger="seabotd.mission"):
        result = run_virtual(run_daemon(cfg, mission, bus=bus))
    dives = {s.waypoint for s in sub.drain() if s.phase == "dive"}
    late = [r.getMessage() for r in caplog.records if r.name == "seabotd.mission"]
    if refused:
        assert result.failure == (
            "refused before the dive: the mission starting 2026-12-17T10:00:00Z ended "
            "3600 s ago (it lasts 3600 s): nothing of it is left to run"
        )
        assert dives == set()
    else:
        assert late == [
            "the mission starting 2026-12-17T10:00:00Z is taken up 2700 s late: the float "
            "joins it at waypoint 1 (8 m), the stops before it are missed"
        ]
        assert dives == {first_dive}


def test_a_mission_joined_late_is_judged_on_the_stops_it_could_run(
    run_virtual: RunVirtual,
) -> None:
    """Joined in its second stop (5 m, after one at 10 m): the first stop, over before
    the float took the mission up, is skipped, not a failure ("stops never reached: 0"
    ended such a run with exit 1), and the stop joined is measured from the join, in
    the direction the float went (down from the surface: its overshoot read 503 cm, the
    whole way down measured against an ascent from 10 m)."""
    mission = parse_mission(
        {
            "version": 1,
            "start": "2026-12-17T10:00:00Z",
            "waypoint": [
                {"depth_m": 10.0, "duration_s": 600},
                {"depth_m": 5.0, "duration_s": 1500},
            ],
        }
    )
    cfg = Config.model_validate({"sim": {"start_utc": "2026-12-17T10:11:40Z"}})
    result = run_virtual(run_daemon(cfg, mission))
    assert result.failure is None
    assert result.summary is not None
    first, joined = result.summary.stops
    assert first.skipped and not joined.skipped
    assert joined.overshoot_m < 0.01
    assert joined.max_error_m < 0.02
    assert 0.0 < joined.settle_s < 600.0  # from the join (700 s into the mission)
    assert "(skipped: over when the float joined)" in format_summary(result.summary)


def test_a_stop_joined_late_with_too_little_time_left_is_warned_of_at_the_join(
    run_virtual: RunVirtual, caplog: pytest.LogCaptureFixture
) -> None:
    """Joined 3500 s late, the 8 m stop has 100 s left; from the surface the float needs
    about 460 s: said at the join, not only when the run ends with the stop never
    reached."""
    cfg = Config.model_validate({"sim": {"start_utc": "2026-12-17T10:58:20Z"}})
    with caplog.at_level(logging.WARNING, logger="seabotd.mission"):
        result = run_virtual(run_daemon(cfg, SCHEDULED))
    said = [r.getMessage() for r in caplog.records if r.name == "seabotd.mission"]
    assert said[:2] == [
        "the mission starting 2026-12-17T10:00:00Z is taken up 3500 s late: the float "
        "joins it at waypoint 1 (8 m), the stops before it are missed",
        "waypoint 1 (8 m) has 100 s left: the float needs about 464 s to get there from "
        "the surface, and will miss it",
    ]
    assert result.failure == "stops never reached: 1 (8 m)"


def test_a_late_start_still_goes_through_the_pre_dive_checks(run_virtual: RunVirtual) -> None:
    """Joined late, the mission is still checked before its first dive: a battery too
    small for it refuses it, and no dive set point ever goes out (the late-start check
    once took the pre-dive check's turn, publishing a dive for one period)."""
    from seabotd.bus import Bus
    from seabotd.messages import DepthSetpoint

    mission = SCHEDULED
    cfg = Config.model_validate(
        {"sim": {"start_utc": "2026-12-17T10:45:00Z"}, "float": {"battery_capacity_wh": 1.0}}
    )
    bus = Bus()
    sub = bus.subscribe(DepthSetpoint, maxsize=10_000)
    result = run_virtual(run_daemon(cfg, mission, bus=bus, pre_dive=True))
    assert result.failure is not None
    assert result.failure.startswith("refused before the dive: the batteries hold")
    assert [s for s in sub.drain() if s.phase == "dive"] == []


def test_the_ms5837_alternative_sensor_flies_the_same_mission(run_virtual: RunVirtual) -> None:
    """[pressure_sensor] model = "ms5837" (0x76, the BME280 strapped to 0x77): the same
    driver frontend, plausibility and EKF; the stops meet the same bounds."""
    cfg = Config.model_validate(
        {
            "pressure_sensor": {"model": "ms5837", "address": 0x76},
            "internal_sensor": {"address": 0x77},
        }
    )
    result = run(run_virtual, cfg, SHORT)
    assert result.failure is None
    assert_bounds(result)


@pytest.mark.parametrize(
    ("device", "why"),
    [
        ("piston", "piston on sim-i2c at 0x38: firmware 0x07, expected 0x08"),
        ("power", "power on sim-i2c at 0x39: no answer"),
        ("pressure", "pressure on sim-i2c at 0x77: "),
    ],
)
def test_no_dive_without_a_required_device(
    run_virtual: RunVirtual, tmp_path: Path, device: str, why: str
) -> None:
    """A wrong or silent piston, power board or pressure sensor: refused before the dive,
    after `[safety] preflight_s` of retries, with one line naming the device."""
    kind = "identity" if device != "power" else "off"
    cfg = with_sim(Config(), faults=(FaultConfig(device=device, kind=kind, start_s=0.0),))
    cfg = cfg.model_copy(update={"safety": cfg.safety.model_copy(update={"preflight_s": 6.0})})
    result = run(run_virtual, cfg, SHORT, tmp_path / "refused.mcap")
    assert result.failure is not None and result.failure.startswith("refusing to dive: ")
    assert why.split(": ")[0] in result.failure, result.failure
    if "no answer" not in why:
        assert why in result.failure, result.failure
    assert 6.0 <= result.sim_time_s < 9.0  # retried for preflight_s, then refused
    assert result.mcap_path is None and not (tmp_path / "refused.mcap").exists()


def test_a_piston_reset_that_never_finishes_refuses_the_dive(run_virtual: RunVirtual) -> None:
    """The board answers the preflight but is not referenced within `reset_timeout_s`:
    the float cannot be driven, and the run ends as a device problem (exit 1 with the
    cause, the float's life in recovery), not as a daemon error."""
    cfg = Config()
    cfg = cfg.model_copy(update={"piston": cfg.piston.model_copy(update={"reset_timeout_s": 0.05})})
    result = run(run_virtual, cfg, SHORT)
    assert result.failure == "refusing to dive: piston board did not finish its reset within 0.05 s"
    assert result.failure_is_preflight and result.summary is None
    assert result.sim_time_s < 1.0


def test_a_required_device_late_to_answer_is_waited_for(run_virtual: RunVirtual) -> None:
    fault = FaultConfig(device="piston", kind="off", start_s=0.0, duration_s=5.0)
    cfg = with_sim(Config(), faults=(fault,))
    result = run(run_virtual, cfg, SHORT)
    assert result.failure is None, result.failure


def test_a_log_that_cannot_start_never_stops_the_float(
    run_virtual: RunVirtual, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A full log disk at start (the recorder cannot open its file): the mission runs
    unrecorded, the recorder is reported down and safety warns of it (it once stopped
    the daemon, and systemd's restarts were refused for ever)."""
    import errno

    import seabotd.daemon as daemon
    from seabotd.bus import Bus
    from seabotd.messages import DeviceHealth, SafetyStatus

    def full_disk(*args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(daemon, "open_recorder", full_disk)
    bus = Bus()
    sub = bus.subscribe(DeviceHealth, SafetyStatus, maxsize=100_000)
    result = run_virtual(run_daemon(Config(), SHORT, log_path=tmp_path / "a.mcap", bus=bus))
    assert result.failure is None, result.failure
    assert_bounds(result)
    seen = sub.drain()
    down = [m for m in seen if isinstance(m, DeviceHealth) and m.device == "recorder"]
    assert [(m.healthy, m.reason) for m in down] == [
        (False, f"cannot start the log {tmp_path / 'a.mcap'}: No space left on device")
    ]
    assert any(
        isinstance(m, SafetyStatus) and "recorder: cannot start the log" in m.warnings for m in seen
    )
