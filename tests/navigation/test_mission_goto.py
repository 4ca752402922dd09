"""A surface waypoint's `goto` in a mission run by the daemon on the simulated float."""

from __future__ import annotations

import asyncio

import pytest

from seabotd.bus import Bus
from seabotd.config import Config
from seabotd.daemon import run_missions
from seabotd.errors import MissionError
from seabotd.iridium.codec import IridiumError, encode_mission
from seabotd.messages import NavigationResult, ThrusterCommand
from seabotd.mission.accept import accept_mission
from seabotd.mission.model import Mission, parse_mission
from seabotd.navigation.law import distance_bearing, offset
from seabotd.sim.hardware import sim_hardware
from tests.conftest import RunVirtual


def goto_mission(lat: float, lon: float, duration_s: float = 900.0, **goto: float) -> Mission:
    return parse_mission(
        {
            "version": 1,
            "start": "now",
            "waypoint": [
                {
                    "depth_m": 0.0,
                    "duration_s": duration_s,
                    "goto": {"lat_deg": lat, "lon_deg": lon, **goto},
                },
                {"depth_m": 2.0, "duration_s": 600},
            ],
        }
    )


def run(run_virtual: RunVirtual, cfg: Config, mission: Mission) -> tuple[list[object], float]:
    async def scenario() -> tuple[list[object], float]:
        bus = Bus()
        hardware, world = sim_hardware(cfg, mission, asyncio.get_running_loop(), bus.publish)
        sub = bus.subscribe(NavigationResult, ThrusterCommand, maxsize=100_000)
        results = await run_missions(cfg, mission, hardware=hardware, bus=bus)
        assert results[-1].failure is None, results[-1].failure
        goto = mission.waypoint[0].goto
        assert goto is not None
        d = world.drift
        at_end, _ = distance_bearing(d.lat_deg, d.lon_deg, goto.lat_deg, goto.lon_deg)
        return sub.drain(), at_end

    return run_virtual(scenario())


def test_the_float_reaches_a_target_50_m_away_against_a_current(run_virtual: RunVirtual) -> None:
    cfg = Config.model_validate({"sim": {"current_east_m_s": -0.1}})  # against: it drives east
    lat, lon = offset(cfg.sim.start_lat_deg, cfg.sim.start_lon_deg, 80.0, 50.0)  # 50 m ENE
    msgs, _ = run(run_virtual, cfg, goto_mission(lat, lon, radius_m=5.0))
    (result,) = [m for m in msgs if isinstance(m, NavigationResult)]
    assert result.reached and result.end == "arrived" and result.waypoint == 0
    assert result.time_to_reach_s < 300.0
    thrust = [m for m in msgs if isinstance(m, ThrusterCommand)]
    assert any(m.left > 0.5 for m in thrust)
    assert (thrust[-1].left, thrust[-1].right) == (0.0, 0.0)  # stopped before the dive


def test_a_current_stronger_than_the_thrusters_is_a_miss_and_the_mission_goes_on(
    run_virtual: RunVirtual,
) -> None:
    cfg = Config.model_validate({"sim": {"current_east_m_s": -0.8}})
    lat, lon = offset(cfg.sim.start_lat_deg, cfg.sim.start_lon_deg, 90.0, 200.0)  # 200 m E
    msgs, at_end = run(run_virtual, cfg, goto_mission(lat, lon, time_limit_s=300.0))
    (result,) = [m for m in msgs if isinstance(m, NavigationResult)]
    assert not result.reached and result.end == "timeout"
    assert result.distance_m > 200.0 and at_end > 200.0  # pushed away, and said so


def test_goto_only_at_the_surface_within_its_waypoint_and_not_over_iridium() -> None:
    cfg = Config()
    deep = parse_mission(
        {
            "version": 1,
            "start": "now",
            "waypoint": [
                {"depth_m": 3.0, "duration_s": 900, "goto": {"lat_deg": 48.2, "lon_deg": -3.0}}
            ],
        }
    )
    with pytest.raises(MissionError, match="thrusters work only at the surface"):
        accept_mission(deep, cfg, "m")
    long_limit = goto_mission(48.2, -3.0, duration_s=600.0, time_limit_s=700.0)
    with pytest.raises(MissionError, match="longer than the waypoint"):
        accept_mission(long_limit, cfg, "m")
    with pytest.raises(IridiumError, match="goto"):
        encode_mission(goto_mission(48.2, -3.0))
