"""The temperature modes (docs/mission.md, "Temperature modes"): the pure laws against the
simulator's thermocline, the runner's feed, and the whole daemon on virtual time."""

from __future__ import annotations

import asyncio
import bisect
import itertools
import math
import random
import time
from collections.abc import Callable
from dataclasses import dataclass

import pytest

from seabotd.bus import Bus
from seabotd.config import Config
from seabotd.daemon import run_daemon
from seabotd.messages import DepthEstimate, DepthSetpoint, SimTruth, WaterTemperature
from seabotd.mission.model import Isotherm, Mission, Yoyo, parse_mission
from seabotd.mission.plan import MissionPlan, Target
from seabotd.mission.temperature import (
    APPROACH_TOLERANCE_M,
    CONFIRM_SAMPLES,
    EDGE_TOLERANCE_M,
    RATE_FRACTION,
    TEMPERATURE_STALE_S,
    IsothermLaw,
    Sample,
    TemperatureLaw,
    YoyoLaw,
    law_for,
)
from seabotd.mission.temperature_feed import TemperatureModes
from seabotd.sim.tsys01 import NOISE_C, water_temperature_profile
from tests.conftest import RunVirtual

SURFACE_C, DEEP_C, THERMOCLINE_M, WIDTH_M = 15.0, 10.0, 15.0, 3.0
"""The simulator's defaults ([sim])."""


def water(depth_m: float) -> float:
    return water_temperature_profile(max(depth_m, 0.0), SURFACE_C, DEEP_C, THERMOCLINE_M, WIDTH_M)


def depth_of(temperature_c: float, profile: Callable[[float], float] = water) -> float:
    """Where `profile` (monotonic over 0-60 m) is `temperature_c`, by bisection."""
    low, high = 0.0, 60.0
    falling = profile(low) > profile(high)
    for _ in range(80):
        mid = 0.5 * (low + high)
        if (profile(mid) > temperature_c) == falling:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def test_the_simulated_isotherms() -> None:
    assert Config().sim.water_temperature_c == SURFACE_C
    assert Config().sim.deep_water_temperature_c == DEEP_C
    assert Config().sim.thermocline_depth_m == THERMOCLINE_M
    assert Config().sim.thermocline_width_m == WIDTH_M
    assert depth_of(12.5) == pytest.approx(15.0, abs=1e-9)
    assert depth_of(14.0) == pytest.approx(15.0 - 3.0 * math.atanh(0.6), abs=1e-9)  # 12.92 m
    assert depth_of(11.0) == pytest.approx(15.0 + 3.0 * math.atanh(0.6), abs=1e-9)  # 17.08 m


# -- a float for the pure laws -------------------------------------------------------------


@dataclass
class Trace:
    time_s: list[float]
    depth_m: list[float]
    setpoint_m: list[float]
    state: list[str]
    stale: list[bool]

    def after(self, t_s: float) -> list[float]:
        return [z for t, z in zip(self.time_s, self.depth_m, strict=True) if t >= t_s]


def fly(
    law: TemperatureLaw,
    start_m: float,
    duration_s: float,
    *,
    v_m_s: float = 0.04,
    alpha_m: float = 1.0,
    profile: Callable[[float], float] = water,
    noise_c: float = NOISE_C,
    seed: int = 7,
    silent: tuple[float, float] = (math.inf, math.inf),
) -> Trace:
    """A float on the field of eq. 13 (dz/dt -> v 2/pi atan((zbar - z)/alpha), reached
    through a 5 s lag: the hull's inertia and the piston), the TSYS01 read at 1 Hz with
    its noise; no reading at all during `silent`."""
    rng = random.Random(seed)
    trace = Trace([], [], [], [], [])
    z, dz, dt = start_m, 0.0, 0.2
    setpoint = law.update(0.0, None).depth_m
    for k in range(1, round(duration_s / dt)):
        t = k / 5.0  # exact on the whole seconds
        if k % 5 == 0:
            heard = not silent[0] <= t < silent[1]
            sample = Sample(t, z, profile(z) + rng.gauss(0.0, noise_c)) if heard else None
            out = law.update(t, sample)
            setpoint = out.depth_m
            trace.time_s.append(t)
            trace.depth_m.append(z)
            trace.setpoint_m.append(setpoint)
            trace.state.append(out.state)
            trace.stale.append(out.stale)
        field = v_m_s * 2.0 / math.pi * math.atan((setpoint - z) / alpha_m)
        dz += (field - dz) * dt / 5.0
        z += dz * dt
    return trace


def isotherm(
    temperature_c: float = 12.5, top: float = 5.0, bottom: float = 25.0, depth_m: float = 10.0
) -> IsothermLaw:
    mode = Isotherm(temperature_c=temperature_c, min_depth_m=top, max_depth_m=bottom)
    return IsothermLaw(mode, depth_m, limit_velocity_m_s=0.04, alpha_m=1.0, start_s=0.0)


def yoyo(
    warm_c: float = 14.0,
    cold_c: float = 11.0,
    top: float = 3.0,
    bottom: float = 25.0,
    depth_m: float = 10.0,
) -> YoyoLaw:
    mode = Yoyo(warm_c=warm_c, cold_c=cold_c, min_depth_m=top, max_depth_m=bottom)
    return YoyoLaw(mode, depth_m, start_s=0.0)


# -- the isotherm --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("start_m", "depth_m"),
    [(0.0, 10.0), (0.0, 20.0), (22.0, 22.0), (6.0, 6.0)],
    ids=["dive-to-10m", "dive-to-20m", "from-below", "from-above"],
)
def test_the_isotherm_settles_within_half_a_metre_and_stays(start_m: float, depth_m: float) -> None:
    law = isotherm(depth_m=depth_m)
    trace = fly(law, start_m, 2400.0)
    target = depth_of(12.5)
    settled = next(t for t in trace.time_s if all(abs(z - target) <= 0.5 for z in trace.after(t)))
    assert settled < 1200.0, settled
    # ... and it does not wander: the last 20 minutes within 10 cm.
    assert max(abs(z - target) for z in trace.after(1200.0)) < 0.1
    assert law.gradient_c_m is not None and law.gradient_c_m < 0  # colder below, measured
    assert all(5.0 <= sp <= 25.0 for sp in trace.setpoint_m)


def test_the_isotherm_goes_to_depth_m_first() -> None:
    law = isotherm(depth_m=20.0)  # below the isotherm (15 m): it goes through it
    trace = fly(law, 0.0, 1500.0)
    approach = [
        (z, sp)
        for z, sp, s in zip(trace.depth_m, trace.setpoint_m, trace.state, strict=True)
        if s == "approach"
    ]
    assert approach and all(sp == 20.0 for _, sp in approach)
    assert max(trace.depth_m) > 20.0 - APPROACH_TOLERANCE_M
    assert trace.state[-1] == "track"


def test_the_isotherm_set_point_moves_no_faster_than_the_controller_follows() -> None:
    law = isotherm(depth_m=6.0)
    trace = fly(law, 6.0, 1200.0)
    steps = [b - a for a, b in zip(trace.setpoint_m, trace.setpoint_m[1:], strict=False)]
    assert max(abs(s) for s in steps) <= RATE_FRACTION * 0.04 * 1.0 + 1e-12
    assert max(abs(s) for s in steps) > 0.9 * RATE_FRACTION * 0.04  # it does move at the limit


@pytest.mark.parametrize("noise_c", [NOISE_C, 0.01])
def test_the_isotherm_does_not_chase_noise(noise_c: float) -> None:
    """A float resting at the isotherm: the set point stays put, whatever the noise."""
    target = depth_of(12.5)
    law = isotherm(depth_m=target)
    rng = random.Random(3)
    # The profile through the thermocline, as on the way down, then 20 minutes at rest.
    points = [(float(t), target - 3.0 + 0.02 * t) for t in range(1, 150)]
    points += [(150.0 + t, target) for t in range(1200)]
    sp = []
    for t, z in points:
        out = law.update(t, Sample(t, z, water(z) + rng.gauss(0.0, noise_c)))
        if t >= 160.0:
            sp.append(out.depth_m)
    assert max(sp) - min(sp) < 0.01, (min(sp), max(sp))


def test_an_isotherm_outside_the_window_holds_its_nearer_end() -> None:
    law = isotherm(top=2.0, bottom=10.0, depth_m=8.0)  # 12.5 degC is at 15 m, below
    trace = fly(law, 0.0, 1800.0)
    assert trace.setpoint_m[-1] == 10.0
    assert trace.depth_m[-1] == pytest.approx(10.0, abs=0.05)


def test_the_isotherm_sign_comes_from_the_measured_gradient() -> None:
    """In water warmer below (an inversion), the isotherm is still found: the gradient
    measured on the way down says which way is colder."""

    def inverted(z: float) -> float:
        return water_temperature_profile(max(z, 0.0), DEEP_C, SURFACE_C, THERMOCLINE_M, WIDTH_M)

    law = isotherm(temperature_c=13.5, depth_m=10.0)
    trace = fly(law, 0.0, 2400.0, profile=inverted)
    target = depth_of(13.5, inverted)
    assert law.gradient_c_m is not None and law.gradient_c_m > 0
    assert max(abs(z - target) for z in trace.after(1500.0)) < 0.2


def test_the_isotherm_gain_follows_the_controller() -> None:
    mode = Isotherm(temperature_c=12.5, min_depth_m=5.0, max_depth_m=25.0)
    slow = IsothermLaw(mode, 10.0, limit_velocity_m_s=0.04, alpha_m=1.0, start_s=0.0)
    fast = IsothermLaw(mode, 10.0, limit_velocity_m_s=0.08, alpha_m=1.0, start_s=0.0)
    assert fast.gain_s_inv == pytest.approx(2 * slow.gain_s_inv)
    assert slow.gain_s_inv == pytest.approx(1.0 / (4.0 * math.pi / (2.0 * 0.04)))
    assert (slow.max_rate_m_s, fast.max_rate_m_s) == (0.02, 0.04)


# -- the yo-yo ------------------------------------------------------------------------------


def turns(trace: Trace) -> list[tuple[float, str, float]]:
    """(time, new direction, depth) at each turn after the approach."""
    out = []
    for i in range(1, len(trace.state)):
        before, after = trace.state[i - 1], trace.state[i]
        if before != after and before != "approach":
            out.append((trace.time_s[i], after, trace.depth_m[i]))
    return out


def test_the_yoyo_turns_at_its_temperatures() -> None:
    law = yoyo()
    trace = fly(law, 0.0, 3000.0)
    found = turns(trace)
    ups = [z for _, d, z in found if d == "up"]
    downs = [z for _, d, z in found if d == "down"]
    assert len(ups) >= 4 and len(downs) >= 4
    assert (law.bottom_turns, law.top_turns) == (len(ups), len(downs))
    # The last reading before each turn was beyond its threshold: turns at 11 degC on the
    # way down, 14 degC on the way up, within the confirmation's 3 s of travel.
    cold, warm = depth_of(11.0), depth_of(14.0)
    travel = (CONFIRM_SAMPLES + 1) * 0.04
    assert all(cold <= z <= cold + travel for z in ups), (cold, ups)
    assert all(warm - travel <= z <= warm for z in downs), (warm, downs)
    # Between the turns the float profiles the layer, inside the window.
    assert all(3.0 <= sp <= 25.0 for sp in trace.setpoint_m)
    assert {trace.setpoint_m[i] for i, s in enumerate(trace.state) if s == "down"} == {25.0}
    assert {trace.setpoint_m[i] for i, s in enumerate(trace.state) if s == "up"} == {3.0}


def feed(law: YoyoLaw, t0: float, readings: list[tuple[float, float]]) -> float:
    """(depth, degC) readings at 1 Hz from t0; returns the time after the last."""
    t = t0
    for z, c in readings:
        law.update(t, Sample(t, z, c))
        t += 1.0
    return t


def test_one_noisy_reading_does_not_turn_the_yoyo() -> None:
    law = yoyo(depth_m=10.0)
    t = feed(law, 1.0, [(10.0, 14.9)])  # at depth_m, warm: down first
    assert law.state == "down"
    # Single and double readings at or below 11 degC, among warmer ones: no turn.
    t = feed(law, t, [(15.0, 11.5), (15.1, 11.0), (15.2, 11.4), (15.3, 10.9), (15.4, 10.8)])
    t = feed(law, t, [(15.5, 11.2)] + [(15.6, 11.3)] * (CONFIRM_SAMPLES - 1))
    assert law.state == "down" and law.bottom_turns == 0
    t = feed(law, t, [(16.0, 11.0)] * (CONFIRM_SAMPLES - 1))
    assert law.state == "down"
    t = feed(law, t, [(16.1, 10.99)])
    assert law.state == "up" and law.bottom_turns == 1
    assert law.update(t, None).depth_m == 3.0
    # Up: colder readings never turn it back; warm ones must come three in a row.
    t = feed(law, t, [(15.0, 13.0), (14.0, 14.0), (13.9, 14.1), (13.8, 13.9)])
    assert law.state == "up"
    t = feed(law, t, [(13.0, 14.0)] * CONFIRM_SAMPLES)
    assert law.state == "down" and law.top_turns == 1
    assert law.update(t, None).depth_m == 25.0


def test_the_yoyo_turns_at_the_window_ends_when_the_water_does_not() -> None:
    law = yoyo(warm_c=20.0, cold_c=5.0, top=8.0, bottom=20.0, depth_m=10.0)
    trace = fly(law, 0.0, 3000.0)
    found = turns(trace)
    assert law.bottom_turns >= 2 and law.top_turns >= 2
    for _, direction, z in found:
        if direction == "up":
            assert 20.0 - EDGE_TOLERANCE_M <= z <= 20.0 + 0.05
        else:
            assert 8.0 - 0.05 <= z <= 8.0 + EDGE_TOLERANCE_M


def test_the_yoyo_starts_up_in_cold_water() -> None:
    law = yoyo(depth_m=20.0)
    law.update(1.0, Sample(1.0, 19.8, water(19.8)))
    assert law.state == "up" and law.setpoint_m == 3.0
    assert (law.bottom_turns, law.top_turns) == (0, 0)


def test_the_yoyo_goes_to_depth_m_first() -> None:
    law = yoyo(depth_m=10.0)
    for t, z in enumerate([0.5, 3.0, 6.0, 9.0], start=1):
        assert law.update(float(t), Sample(float(t), z, 9.0)).depth_m == 10.0  # cold: ignored
        assert law.state == "approach"
    law.update(5.0, Sample(5.0, 9.6, water(9.6)))
    assert law.state == "down"


# -- no temperature ------------------------------------------------------------------------


@pytest.mark.parametrize("make", [isotherm, yoyo], ids=["isotherm", "yoyo"])
def test_a_stale_sensor_holds_the_last_set_point(make: Callable[[], TemperatureLaw]) -> None:
    law = make()
    trace = fly(law, 0.0, 2000.0, silent=(900.0, 1300.0))
    i_quiet = trace.time_s.index(900.0)
    held = [
        (t, sp, stale)
        for t, sp, stale in zip(trace.time_s, trace.setpoint_m, trace.stale, strict=True)
        if 900.0 <= t < 1300.0
    ]
    last = trace.setpoint_m[i_quiet - 1]
    assert all(sp == last for _, sp, _ in held)
    assert all(stale == (t - 899.0 > TEMPERATURE_STALE_S) for t, _, stale in held)
    assert not any(trace.stale[trace.time_s.index(1300.0) :])  # back with the readings


def test_before_any_temperature_the_law_holds_depth_m() -> None:
    law = isotherm(depth_m=12.0)
    assert law.update(5.0, None) == law.update(5.0, None)
    assert law.update(5.0, None).depth_m == 12.0 and not law.update(5.0, None).stale
    out = law.update(TEMPERATURE_STALE_S + 0.5, None)
    assert out.depth_m == 12.0 and out.stale and out.state == "approach"


def test_a_reading_no_newer_than_the_last_is_ignored() -> None:
    law = yoyo(depth_m=10.0)
    law.update(1.0, Sample(1.0, 10.0, 14.9))
    assert law.state == "down"
    for t in (2.0, 3.0):
        law.update(t, Sample(2.0, 17.0, 10.0))  # the same reading, twice more
    assert law.state == "down"  # one reading, not three
    out = law.update(15.0, Sample(2.0, 17.0, 10.0))
    assert out.stale  # a repeated reading is no reading


def test_law_for() -> None:
    mission = parse_mission(
        {
            "version": 2,
            "step": [
                {"depth_m": 5.0, "duration_s": 60},
                {"depth_m": 9.0, "duration_s": 600, "isotherm": ISOTHERM},
                {"depth_m": 9.0, "duration_s": 600, "yoyo": YOYO},
            ],
        }
    )
    plain, iso, yo = mission.waypoint
    assert law_for(plain, 0.04, 1.0, 0.0) is None
    assert isinstance(law_for(iso, 0.04, 1.0, 0.0), IsothermLaw)
    law = law_for(yo, 0.04, 1.0, 0.0, stale_s=3.0)
    assert isinstance(law, YoyoLaw) and law.stale_s == 3.0


# -- the runner's feed ---------------------------------------------------------------------

ISOTHERM = {"temperature_c": 12.5, "min_depth_m": 5.0, "max_depth_m": 25.0}
YOYO = {"warm_c": 14.0, "cold_c": 11.0, "min_depth_m": 3.0, "max_depth_m": 25.0}


def estimate(time_s: float, depth_m: float, valid: bool = True) -> DepthEstimate:
    return DepthEstimate(time_s, depth_m, 0.0, 0.0, 0.0, valid, 1e-4, 1e-6, 1e-12, 1e-12, 0.0, 0)


def test_the_feed_moves_a_temperature_waypoint_and_leaves_the_others() -> None:
    mission = parse_mission(
        {
            "version": 2,
            "step": [
                {"depth_m": 5.0, "duration_s": 60},
                {
                    "depth_m": 20.0,
                    "duration_s": 600,
                    "limit_velocity_m_s": 0.06,
                    "isotherm": ISOTHERM,
                },
            ],
        }
    )
    bus = Bus()
    plan = MissionPlan(mission, 0.04, 0.3)
    modes = TemperatureModes(bus, plan)
    plain = plan.target(10.0)
    assert modes.target(plain, 10.0) is plain and modes.law is None
    dive = plan.target(100.0)
    assert dive == Target("dive", 1, 20.0, 0.06)
    assert modes.target(dive, 100.0) == dive  # no reading yet: depth_m
    assert isinstance(modes.law, IsothermLaw)
    # At 20 m the water is 10.5 degC, colder than 12.5: the set point rises, by at most
    # half the limit velocity per second.
    depths = []
    for k in range(1, 30):
        t = 100.0 + k
        bus.publish(estimate(t - 0.1, 20.0 - 0.002 * k))
        bus.publish(WaterTemperature(t - 0.5, water(20.0)))
        got = modes.target(dive, t)
        assert (got.phase, got.waypoint, got.limit_velocity_m_s) == ("dive", 1, 0.06)
        depths.append(got.depth_m)
    assert depths[0] == 20.0 and depths[-1] < depths[0]
    assert all(0.0 <= a - b <= 0.03 + 1e-9 for a, b in itertools.pairwise(depths))
    assert all(d == round(d, 3) for d in depths)
    # An invalid or old depth estimate is no sample: after 10 s the law holds, stale.
    bus.publish(estimate(130.0, 19.9, valid=False))
    for k in range(12):
        bus.publish(WaterTemperature(130.0 + k, water(20.0)))
        held = modes.target(dive, 130.5 + k)
    assert held.depth_m == depths[-1]
    assert modes.law is not None and modes.law.update(142.0, None).stale
    # Leaving the waypoint drops the law; coming back starts a new one.
    modes.target(plan.target(1e6), 1e6)
    assert modes.law is None
    assert modes.inside_window(1, 5.0) and modes.inside_window(1, 25.0)
    assert not modes.inside_window(1, 4.99) and not modes.inside_window(0, 5.0)
    assert not modes.inside_window(-1, 10.0) and not modes.inside_window(7, 10.0)


def test_a_temperature_stop_is_reached_inside_its_window(run_virtual: RunVirtual) -> None:
    """The runner's "stops never reached" check: a yo-yo stop whose set point the float
    never came within 10 cm of, but whose window it was in, was reached."""
    from datetime import UTC, datetime, timedelta

    from seabotd.mission.runner import run_mission

    mission = parse_mission(
        {"version": 2, "step": [{"depth_m": 10.0, "duration_s": 40, "yoyo": YOYO}]}
    )
    start = datetime(2026, 1, 1, tzinfo=UTC)

    class Clock:
        synchronised = True

        def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
            self.loop = loop

        def now(self) -> datetime:
            return start + timedelta(seconds=self.loop.time())

        def utc_ns(self, loop_time_s: float) -> int:
            return 0

    async def scenario(depth_m: float) -> tuple[str | None, list[DepthSetpoint]]:
        loop = asyncio.get_running_loop()
        bus = Bus()
        setpoints = bus.subscribe(DepthSetpoint, maxsize=1000)

        async def sensors() -> None:
            while True:
                now = loop.time()
                # At depth_m, then 2 m off it, always at 14.5 degC: the yo-yo goes down.
                z = depth_m if now < 20.0 else 0.05
                bus.publish(estimate(now, z))
                bus.publish(WaterTemperature(now, 14.5))
                await asyncio.sleep(0.5)

        fake = asyncio.ensure_future(sensors())
        plan = MissionPlan(mission, 0.04, 0.3)
        try:
            result = await run_mission(bus, plan, start, Clock(loop), 0.1)  # type: ignore[arg-type]
        finally:
            fake.cancel()
        return result, setpoints.drain()

    result, setpoints = run_virtual(scenario(10.4))  # 40 cm from depth_m: in the window
    assert result is None
    assert [(s.phase, s.depth_m) for s in setpoints][:3] == [
        ("dive", 10.0),
        ("dive", 25.0),
        ("surfacing", 0.0),
    ]
    result, _ = run_virtual(scenario(2.5))  # above the window (3-25 m): never reached
    assert result == "stops never reached: 0 (10 m)"


# -- the whole daemon, on virtual time -----------------------------------------------------


@dataclass
class Run:
    failure: str | None
    truth: list[SimTruth]
    setpoints: list[DepthSetpoint]
    wall_s: float

    def window(self, waypoint: int) -> tuple[float, float]:
        """When `waypoint` began and ended (loop time)."""
        begin = min(s.time_s for s in self.setpoints if s.waypoint == waypoint)
        end = min(s.time_s for s in self.setpoints if s.time_s > begin and s.waypoint != waypoint)
        return begin, end


def simulate(run_virtual: RunVirtual, mission: Mission) -> Run:
    bus = Bus()
    seen = bus.subscribe(SimTruth, DepthSetpoint, maxsize=1_000_000)
    wall = time.perf_counter()
    result = run_virtual(run_daemon(Config(), mission, bus=bus))
    wall_s = time.perf_counter() - wall
    messages = seen.drain()
    return Run(
        result.failure,
        [m for m in messages if isinstance(m, SimTruth)],
        [m for m in messages if isinstance(m, DepthSetpoint)],
        wall_s,
    )


def test_the_daemon_keeps_the_isotherm(run_virtual: RunVirtual) -> None:
    """20 minutes on 12.5 degC (15 m in the simulator), reached from below: over the
    second half of the waypoint the water at the float (truth) stays within 0.3 degC."""
    iso = {"temperature_c": 12.5, "min_depth_m": 8.0, "max_depth_m": 17.5}
    mission = parse_mission(
        {
            "version": 2,
            "step": [
                {"depth_m": 17.0, "duration_s": 500, "limit_velocity_m_s": 0.08},
                {"depth_m": 17.0, "duration_s": 1200, "limit_velocity_m_s": 0.08, "isotherm": iso},
            ],
        }
    )
    run = simulate(run_virtual, mission)
    assert run.failure is None
    begin, end = run.window(1)
    assert end - begin == pytest.approx(1200.0, abs=1.5)
    second_half = [m for m in run.truth if (begin + end) / 2 <= m.time_s < end]
    assert len(second_half) > 2500  # 5 Hz
    error = max(abs(water(m.depth_m) - 12.5) for m in second_half)
    assert error < 0.3, error
    # The set point moved (about once a second while it did), as the same waypoint.
    moving = [s for s in run.setpoints if s.waypoint == 1]
    assert len(moving) > 20 and {s.phase for s in moving} == {"dive"}
    assert all(8.0 <= s.depth_m <= 17.5 for s in moving)
    gaps = [b.time_s - a.time_s for a, b in itertools.pairwise(moving)]
    assert min(gaps) >= 0.99
    print(f"isotherm: max |T - 12.5| {error:.3f} degC in the second half, wall {run.wall_s:.1f} s")
    assert run.wall_s < 20.0


def test_the_daemon_runs_a_yoyo(run_virtual: RunVirtual) -> None:
    """25 minutes of yo-yo between 14 and 11 degC (12.9 m and 17.1 m in the simulator):
    at least 2 turns each way, each where the water at the float (truth) is beyond the
    threshold, and the float inside the window (with the controller's overshoot)."""
    yo = {"warm_c": 14.0, "cold_c": 11.0, "min_depth_m": 8.0, "max_depth_m": 19.5}
    mission = parse_mission(
        {
            "version": 2,
            "step": [
                {"depth_m": 19.0, "duration_s": 1500, "limit_velocity_m_s": 0.08, "yoyo": yo},
            ],
        }
    )
    run = simulate(run_virtual, mission)
    assert run.failure is None
    _, end = run.window(0)
    sps = [s for s in run.setpoints if s.waypoint == 0]
    assert {s.phase for s in sps} == {"dive"}
    assert sps[0].depth_m == 19.0
    times = [m.time_s for m in run.truth]

    def water_at(t: float) -> float:
        """The water at the float when the set point turned (the last truth before)."""
        return water(run.truth[bisect.bisect_right(times, t) - 1].depth_m)

    pairs = list(itertools.pairwise(sps))
    ups = [s.time_s for a, s in pairs if (a.depth_m, s.depth_m) == (19.5, 8.0)]
    downs = [s.time_s for a, s in pairs if (a.depth_m, s.depth_m) == (8.0, 19.5)]
    assert len(ups) >= 2 and len(downs) >= 2, (ups, downs)
    for t in ups:
        assert water_at(t) <= 11.0 + 0.05  # turned up in cold water
    for t in downs:
        assert water_at(t) >= 14.0 - 0.05  # turned down in warm water
    during = [m.depth_m for m in run.truth if min(ups + downs) <= m.time_s < end]
    assert min(during) > 8.0 - 1.0 and max(during) < 19.5 + 1.0
    print(
        f"yo-yo: {len(ups)} turns up, {len(downs)} down, depths {min(during):.2f}-"
        f"{max(during):.2f} m, wall {run.wall_s:.1f} s"
    )
    assert run.wall_s < 20.0


def test_the_documented_constants_are_the_laws() -> None:
    from pathlib import Path

    import seabotd.mission.temperature as law

    text = " ".join(
        (Path(__file__).resolve().parents[2] / "docs" / "mission.md").read_text().split()
    )
    assert law.APPROACH_TOLERANCE_M == 0.5 and "within 0.5 m of it" in text
    assert law.SMOOTHING_S == 5.0 and "the last 5 s of readings" in text
    assert law.GRADIENT_WINDOW_S == 120.0 and law.GRADIENT_SPAN_M == 0.5
    assert "the last 2 minutes of (depth, temperature) samples once they span 0.5 m" in text
    assert law.ISOTHERM_DEADBAND_C == 0.02 and "Within 0.02 °C of the target" in text
    assert law.RATE_FRACTION == 0.5 and "at most at v/2" in text
    assert law.LEAD_M == 1.5 and "within 1.5 m of the float" in text
    assert law.CONFIRM_SAMPLES == 3 and "3 readings in a row" in text
    assert law.EDGE_TOLERANCE_M == 0.2 and "within 0.2 m of the bottom" in text
    assert law.TEMPERATURE_STALE_S == 10.0 and "for more than 10 s (`TEMPERATURE_STALE_S`)" in text


def test_a_resumed_isotherm_starts_where_the_float_is() -> None:
    """After a restart in the middle of an isotherm stop (the float at 14.2 m, inside the
    window), the law starts from there, not back at its depth_m of 20 m; a fresh start
    goes to depth_m first."""
    mission = parse_mission(
        {
            "version": 2,
            "step": [{"depth_m": 20.0, "duration_s": 600, "isotherm": ISOTHERM}],
        }
    )
    plan = MissionPlan(mission, 0.04, 0.3)
    dive = plan.target(300.0)
    for resumed, first in ((True, 14.2), (False, 20.0)):
        bus = Bus()
        bus.publish(estimate(299.9, 14.2))
        bus.publish(WaterTemperature(299.5, water(14.2)))
        got = TemperatureModes(bus, plan, resumed=resumed).target(dive, 300.0)
        assert abs(got.depth_m - first) < 0.05, (resumed, got)
