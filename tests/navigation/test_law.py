"""Surface navigation laws: geodesics, the sawtooth, mixing, the heading's sources, the
capture's hysteresis, the time limit, and closed loops on the simulated drift (GNSS noise
1 m per axis, heading noise 2 deg) against currents the thrusters can and cannot beat."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import pytest

from seabotd.messages import Attitude, GnssFix
from seabotd.navigation.law import (
    LawName,
    NavDecision,
    NavigationSettings,
    Navigator,
    NavTarget,
    distance_bearing,
    law_efforts,
    mix,
    offset,
    position_of,
    saturate,
    sawtooth,
    select_heading,
)
from seabotd.sim.drift import EARTH_RADIUS_M, Drift

LAT0, LON0 = 48.35, -4.5
S = NavigationSettings()
LAWS: tuple[LawName, ...] = ("tanh_sawtooth", "heading_pd")


# ---------------------------------------------------------------- geometry


@pytest.mark.parametrize(
    ("angle", "wrapped"),
    [
        (0.0, 0.0),
        (179.5, 179.5),
        (180.0, -180.0),
        (-180.0, -180.0),
        (-180.5, 179.5),
        (181.0, -179.0),
        (359.0, -1.0),
        (-359.0, 1.0),
        (540.0, -180.0),
        (720.25, 0.25),
    ],
)
def test_sawtooth_wraps_to_minus_180_to_180(angle: float, wrapped: float) -> None:
    assert sawtooth(angle) == pytest.approx(wrapped, abs=1e-9)
    assert -180.0 <= sawtooth(angle) < 180.0


def test_distance_and_bearing_are_wgs84_geodesics() -> None:
    # One degree of meridian from the equator on the WGS84 ellipsoid (a sphere: 111195 m).
    d, b = distance_bearing(0.0, 0.0, 1.0, 0.0)
    assert d == pytest.approx(110_574.389, abs=0.01)
    assert b == pytest.approx(0.0, abs=1e-9)
    # One degree of the equator: a * pi / 180.
    d, b = distance_bearing(0.0, 0.0, 0.0, 1.0)
    assert d == pytest.approx(6_378_137.0 * math.pi / 180.0, abs=1e-3)
    assert b == pytest.approx(90.0)
    # Across the antimeridian, westward target seen from the east side.
    d, b = distance_bearing(0.0, 179.9999, 0.0, -179.9999)
    assert d == pytest.approx(22.264, abs=1e-3)
    assert b == pytest.approx(90.0)
    d, b = distance_bearing(0.0, -179.9999, 0.0, 179.9999)
    assert b == pytest.approx(270.0)


@pytest.mark.parametrize("bearing", [0.0, 37.0, 90.0, 181.0, 270.0, 359.0])
def test_offset_and_distance_bearing_agree(bearing: float) -> None:
    lat, lon = offset(LAT0, LON0, bearing, 200.0)
    d, b = distance_bearing(LAT0, LON0, lat, lon)
    assert d == pytest.approx(200.0, abs=1e-6)
    assert sawtooth(b - bearing) == pytest.approx(0.0, abs=1e-6)


# ---------------------------------------------------------------- mixing and the laws


@pytest.mark.parametrize(
    ("forward", "turn", "left", "right"),
    [
        (1.0, 0.0, 1.0, 1.0),
        (0.0, 0.0, 0.0, 0.0),
        (1.0, 0.3, 1.0, 0.4),  # forward cut to 0.7: the turn keeps its 0.3
        (1.0, -0.3, 0.4, 1.0),
        (0.5, 0.2, 0.7, 0.3),  # room enough: unchanged
        (1.0, 1.0, 1.0, -1.0),  # full turn: on the spot
        (0.5, 2.0, 1.0, -1.0),
        (3.0, 0.0, 1.0, 1.0),
        (-0.9, 0.5, 0.0, -1.0),
        (math.nan, 0.5, 0.5, -0.5),
        (0.5, math.nan, 0.5, 0.5),
    ],
)
def test_mix_keeps_the_turn_and_bounds_each_thruster(
    forward: float, turn: float, left: float, right: float
) -> None:
    assert mix(forward, turn) == pytest.approx((left, right))


def test_mix_never_exceeds_one_and_the_turn_is_exact() -> None:
    values = [i / 4.0 for i in range(-8, 9)]
    for f in values:
        for t in values:
            left, right = mix(f, t)
            assert abs(left) <= 1.0 and abs(right) <= 1.0
            assert (left - right) / 2.0 == pytest.approx(saturate(t))
            # The forward effort is the one asked for whenever it fits.
            if abs(saturate(f)) + abs(saturate(t)) <= 1.0:
                assert (left + right) / 2.0 == pytest.approx(saturate(f))


def test_heading_pd_law() -> None:
    s = NavigationSettings(law="heading_pd", forward_effort=0.8)
    # Constant forward effort whatever the distance; k_psi e - k_r r.
    assert law_efforts(s, 3.0, 10.0, 0.0) == pytest.approx((0.8, 0.2))
    assert law_efforts(s, 3000.0, 10.0, 2.0) == pytest.approx((0.8, 0.2 - 0.08))
    assert law_efforts(s, 100.0, -20.0, -5.0) == pytest.approx((0.8, -0.4 + 0.2))
    # Saturated beyond 50 deg, wrapped beyond 180 deg (350 deg is -10 deg).
    assert law_efforts(s, 100.0, 120.0, 0.0) == pytest.approx((0.8, 1.0))
    assert law_efforts(s, 100.0, 350.0, 0.0) == pytest.approx((0.8, -0.2))


def test_tanh_sawtooth_law() -> None:
    s = NavigationSettings(approach_distance_m=10.0, rate_gain_s_per_deg=0.0)
    forward, turn = law_efforts(s, 10.0, 45.0, 0.0)
    assert forward == pytest.approx(math.tanh(1.0))
    assert turn == pytest.approx(3.6 * 45.0 / 180.0)
    assert law_efforts(s, 0.0, 0.0, 0.0) == pytest.approx((0.0, 0.0))
    assert law_efforts(s, 1e4, 0.0, 0.0)[0] == pytest.approx(1.0)
    # The sawtooth of the error: 190 deg to starboard is 170 deg to port.
    assert law_efforts(s, 100.0, 190.0, 0.0)[1] == pytest.approx(-1.0)
    assert law_efforts(s, 100.0, -10.0, 0.0)[1] == pytest.approx(-0.2)
    damped = NavigationSettings(rate_gain_s_per_deg=0.05)
    assert law_efforts(damped, 100.0, 10.0, 4.0)[1] == pytest.approx(0.2 - 0.2)
    assert law_efforts(damped, 100.0, 10.0, math.nan)[1] == pytest.approx(0.2)


@pytest.mark.parametrize(
    "bad",
    [
        {"law": "bang_bang"},
        {"period_s": 0.0},
        {"period_s": math.nan},
        {"forward_effort": 1.5},
        {"forward_effort": True},
        {"heading_gain_per_deg": -0.01},
        {"rate_gain_s_per_deg": math.inf},
        {"approach_distance_m": 0.0},
        {"hysteresis_factor": 0.9},
        {"fix_timeout_s": 0.0},
        {"course_min_speed_m_s": -0.1},
        {"station_keeping": 1},
    ],
)
def test_settings_refuse_bad_values(bad: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        NavigationSettings(**bad)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "bad",
    [
        {"lat_deg": 91.0},
        {"lon_deg": math.nan},
        {"radius_m": 0.0},
        {"time_limit_s": 0.0},
        {"time_limit_s": math.inf},
        {"hold_s": -1.0},
    ],
)
def test_targets_refuse_bad_values(bad: dict[str, float]) -> None:
    values: dict[str, float] = {"lat_deg": LAT0, "lon_deg": LON0} | bad
    with pytest.raises(ValueError):
        NavTarget(**values)


# ---------------------------------------------------------------- inputs


def fix(
    time_s: float = 10.0,
    quality: int = 1,
    lat: float = LAT0,
    lon: float = LON0,
    speed: float = 0.0,
    course: float = 0.0,
) -> GnssFix:
    return GnssFix(time_s, "", lat, lon, quality, 9, 0.9, speed, course)


def attitude(time_s: float = 10.0, heading: float = 30.0, yaw_rate: float = 1.5) -> Attitude:
    return Attitude(time_s, 2.0, -1.0, heading, 0.0, 0.0, yaw_rate)


def test_position_of_takes_only_a_fresh_valid_fix() -> None:
    assert position_of(fix(), 12.0, S) == (LAT0, LON0)
    assert position_of(fix(), 13.0, S) == (LAT0, LON0)
    assert position_of(fix(), 13.1, S) is None  # older than fix_timeout_s
    assert position_of(fix(quality=0), 10.0, S) is None
    assert position_of(fix(quality=0, lat=math.nan, lon=math.nan), 10.0, S) is None
    assert position_of(fix(lat=math.nan), 10.0, S) is None
    assert position_of(fix(lon=200.0), 10.0, S) is None
    assert position_of(None, 10.0, S) is None


def test_heading_from_the_imu_first() -> None:
    h = select_heading(attitude(heading=-30.0), fix(speed=1.0, course=200.0), 10.5, S)
    assert (h.heading_deg, h.yaw_rate_deg_s, h.source) == (330.0, 1.5, "imu")


def test_heading_falls_back_on_the_course_over_ground_when_moving() -> None:
    no_mag = attitude(heading=math.nan)
    h = select_heading(no_mag, fix(speed=0.3, course=200.0), 10.5, S)
    assert (h.heading_deg, h.yaw_rate_deg_s, h.source) == (200.0, 1.5, "gnss")
    # A stale attitude: no heading, no gyro either.
    h = select_heading(attitude(time_s=8.0), fix(speed=0.3, course=200.0), 10.5, S)
    assert (h.heading_deg, h.yaw_rate_deg_s, h.source) == (200.0, 0.0, "gnss")
    h = select_heading(None, fix(speed=0.3, course=-90.0), 10.5, S)
    assert (h.heading_deg, h.source) == (270.0, "gnss")


@pytest.mark.parametrize(
    "gnss",
    [
        fix(speed=0.2, course=200.0),  # not above the threshold
        fix(speed=0.05, course=200.0),
        fix(speed=0.5, course=math.nan),
        fix(speed=math.nan, course=200.0),
        fix(time_s=5.0, speed=0.5, course=200.0),  # stale
        fix(quality=0, lat=math.nan, lon=math.nan, speed=0.5, course=200.0),
        None,
    ],
)
def test_no_heading_without_imu_and_without_motion(gnss: GnssFix | None) -> None:
    h = select_heading(attitude(heading=math.nan, yaw_rate=-2.0), gnss, 10.5, S)
    assert h.heading_deg is None and h.source == "none"
    assert h.yaw_rate_deg_s == -2.0


# ---------------------------------------------------------------- the navigator


def at(distance_m: float, bearing_from_target_deg: float = 180.0) -> tuple[float, float]:
    """A position `distance_m` from the target (south of it by default)."""
    return offset(LAT0, LON0, bearing_from_target_deg, distance_m)


def navigator(**settings: object) -> Navigator:
    target = NavTarget(LAT0, LON0, radius_m=5.0, time_limit_s=100.0)
    return Navigator(target, NavigationSettings(**settings), start_s=1000.0)  # type: ignore[arg-type]


def test_steering_turns_towards_the_target_the_short_way() -> None:
    nav = navigator()
    # The target is due north: heading 350 turns to starboard, heading 10 to port.
    d = nav.step(1000.0, at(100.0), 350.0)
    assert d.status == "steering"
    assert sawtooth(d.bearing_deg) == pytest.approx(0.0, abs=1e-6)
    assert d.bearing_error_deg == pytest.approx(10.0)
    assert d.left > d.right
    assert d.distance_m == pytest.approx(100.0, abs=1e-6)
    d = nav.step(1000.5, at(100.0), 10.0)
    assert d.bearing_error_deg == pytest.approx(-10.0)
    assert d.left < d.right
    # Heading away (170 deg off to port): a full turn to starboard on the spot.
    d = nav.step(1001.0, at(100.0), 190.0)
    assert d.bearing_error_deg == pytest.approx(170.0)
    assert (d.left, d.right) == pytest.approx((1.0, -1.0))
    assert d.elapsed_s == pytest.approx(1.0)


def test_capture_with_hysteresis_and_station_keeping() -> None:
    nav = navigator()
    statuses = []
    for i, dist in enumerate([20.0, 5.2, 4.9, 6.0, 7.4, 7.6, 6.0, 5.1, 4.8]):
        d = nav.step(1000.0 + i, at(dist), 0.0)
        statuses.append(d.status)
        if d.status == "arrived":
            assert (d.left, d.right) == (0.0, 0.0)
        else:
            assert d.left > 0.0 and d.right > 0.0
    assert statuses == [
        "steering",
        "steering",
        "arrived",  # within 5 m
        "arrived",  # within the 7.5 m of the hysteresis
        "arrived",
        "steering",  # beyond 7.5 m: steer back
        "steering",  # not yet within 5 m
        "steering",
        "arrived",
    ]
    assert nav.arrived_s == 1002.0
    assert nav.reached


def test_without_station_keeping_arrival_is_final() -> None:
    nav = navigator(station_keeping=False)
    assert nav.step(1000.0, at(4.0), 0.0).status == "arrived"
    assert nav.step(1001.0, at(50.0), 0.0).status == "arrived"
    assert nav.arrived_s == 1000.0


def test_steering_by_the_course_keeps_the_speed_up() -> None:
    nav = navigator()
    # 170 deg off: by the heading a turn on the spot, by the course a wide turn under way.
    d = nav.step(1000.0, at(100.0), 190.0, heading_is_course=True)
    assert (d.forward, d.turn) == pytest.approx((0.6, 0.4))
    assert (d.left, d.right) == pytest.approx((1.0, 0.2))
    # Near the target tanh(d / d0) would fade below F_c = 0.6.
    d = nav.step(1001.0, at(6.0), 0.0, heading_is_course=True)
    assert d.forward == pytest.approx(0.6)
    d = nav.step(1002.0, at(6.0), 0.0)
    assert d.forward == pytest.approx(math.tanh(0.6))


def test_no_fix_no_heading_and_inhibited_stop_the_thrusters() -> None:
    nav = navigator()
    d = nav.step(1000.0, None, 0.0)
    assert (d.status, d.left, d.right) == ("no_fix", 0.0, 0.0)
    assert math.isnan(d.distance_m)
    d = nav.step(1001.0, at(30.0), None)
    assert (d.status, d.left, d.right) == ("no_heading", 0.0, 0.0)
    assert d.distance_m == pytest.approx(30.0)
    assert nav.step(1002.0, at(30.0), math.nan).status == "no_heading"
    d = nav.step(1003.0, at(30.0), 0.0, inhibited=True)
    assert (d.status, d.left, d.right) == ("inhibited", 0.0, 0.0)
    # Without a fix the last known distance is kept.
    d = nav.step(1004.0, None, 0.0)
    assert d.status == "no_fix" and d.distance_m == pytest.approx(30.0)
    d = nav.step(1005.0, (math.nan, LON0), 0.0)
    assert d.status == "no_fix" and d.distance_m == pytest.approx(30.0)
    assert nav.step(1006.0, at(30.0), 0.0).status == "steering"


def test_timeout_is_a_latched_miss_with_the_distance_left() -> None:
    nav = navigator()
    assert nav.step(1099.5, at(40.0), 0.0).status == "steering"
    d = nav.step(1100.0, at(38.0), 0.0)
    assert (d.status, d.left, d.right) == ("timeout", 0.0, 0.0)
    assert d.distance_m == pytest.approx(38.0)
    # Latched: even a later arrival is not one.
    d = nav.step(1101.0, at(1.0), 0.0)
    assert d.status == "timeout" and not nav.reached
    d = nav.step(1102.0, None, None)
    assert d.status == "timeout" and d.distance_m == pytest.approx(1.0)


def test_the_time_limit_bounds_the_reaching_only() -> None:
    nav = navigator()
    assert nav.step(1050.0, at(3.0), 0.0).status == "arrived"
    # Station keeping after the limit: no timeout once reached.
    assert nav.step(1150.0, at(20.0), 0.0).status == "steering"
    assert nav.step(1151.0, at(2.0), 0.0).status == "arrived"


# ---------------------------------------------------------------- closed loops on the drift

DT = 0.1
GNSS_SIGMA_M = 1.0
"""Per axis (north, east): about 1.4 m horizontal RMS."""
HEADING_SIGMA_DEG = 2.0
SPEED_MAX = 0.5


@dataclass(frozen=True)
class Run:
    decision: NavDecision
    """The last decision (arrived or timeout)."""
    arrived_ever: bool
    true_distance_m: float
    """The true distance at the end."""
    hold_max_m: float
    """During the station keeping after arrival, the largest true distance."""


def navigate(
    law: LawName,
    distance_m: float,
    time_limit_s: float,
    current_m_s: float,
    current_to_deg: float,
    *,
    start_heading_deg: float = 135.0,
    seed: int = 1,
    hold_s: float = 0.0,
) -> Run:
    """The float starts at rest heading `start_heading_deg`, the target `distance_m` due
    north, a current flowing towards `current_to_deg` (180: head-on). The law runs at its
    period on the true position plus noise and the true heading plus noise."""
    rng = random.Random(seed)
    settings = NavigationSettings(law=law)
    target_lat, target_lon = offset(LAT0, LON0, 0.0, distance_m)
    target = NavTarget(target_lat, target_lon, radius_m=5.0, time_limit_s=time_limit_s)
    c = math.radians(current_to_deg)
    plant = Drift(
        LAT0,
        LON0,
        current_m_s * math.sin(c),
        current_m_s * math.cos(c),
        heading_deg=start_heading_deg,
        speed_max_m_s=SPEED_MAX,
    )
    nav = Navigator(target, settings, start_s=0.0)
    every = round(settings.period_s / DT)
    left = right = 0.0
    arrived_ever = False
    hold_max = 0.0
    k = 0
    while True:
        t = k * DT
        if k % every == 0:
            north, east = rng.gauss(0.0, GNSS_SIGMA_M), rng.gauss(0.0, GNSS_SIGMA_M)
            lat = plant.lat_deg + math.degrees(north / EARTH_RADIUS_M)
            cos_lat = math.cos(math.radians(plant.lat_deg))
            lon = plant.lon_deg + math.degrees(east / (EARTH_RADIUS_M * cos_lat))
            heading = plant.heading_deg + rng.gauss(0.0, HEADING_SIGMA_DEG)
            d = nav.step(t, (lat, lon), heading, plant.yaw_rate_deg_s)
            arrived_ever = arrived_ever or d.status == "arrived"
            left, right = d.left, d.right
            true_d = distance_bearing(plant.lat_deg, plant.lon_deg, target_lat, target_lon)[0]
            if nav.arrived_s is not None:
                hold_max = max(hold_max, true_d)
            done = d.status == "timeout" or (
                nav.arrived_s is not None and t >= nav.arrived_s + hold_s
            )
            if done:
                return Run(d, arrived_ever, true_d, hold_max)
        plant.step(DT, left, right)
        k += 1


LIMITS = {50.0: 300.0, 200.0: 900.0}
"""Time limits of the closed-loop runs (s) by target distance (m)."""


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("distance", [50.0, 200.0])
@pytest.mark.parametrize("current_to", [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0])
def test_reaches_the_target_against_a_tenth_of_a_metre_per_second(
    law: LawName, distance: float, current_to: float
) -> None:
    run = navigate(law, distance, LIMITS[distance], 0.1, current_to)
    assert run.decision.status == "arrived"
    # Arrival is judged on the noisy fix: the truth is within the radius plus the noise.
    assert run.true_distance_m <= 5.0 + 3.0 * GNSS_SIGMA_M
    # Not much slower than straight at full speed against the current, plus turning.
    straight_s = (distance - 5.0) / (SPEED_MAX - 0.1)
    assert run.decision.elapsed_s <= 1.25 * straight_s + 30.0


@pytest.mark.parametrize("law", LAWS)
def test_keeps_station_after_arrival(law: LawName) -> None:
    run = navigate(law, 50.0, 300.0, 0.1, 90.0, hold_s=600.0)
    assert run.decision.status in ("arrived", "steering")
    # Drifted out to the hysteresis radius, steered back, the noise on top.
    assert run.hold_max_m <= 7.5 + 3.0 * GNSS_SIGMA_M


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize(("current_to", "seed"), [(180.0, 1), (180.0, 2), (90.0, 1), (270.0, 3)])
def test_a_current_stronger_than_the_thrusters_is_an_honest_miss(
    law: LawName, current_to: float, seed: int
) -> None:
    run = navigate(law, 50.0, 300.0, 0.7, current_to, seed=seed)
    assert not run.arrived_ever
    assert run.decision.status == "timeout"
    assert (run.decision.left, run.decision.right) == (0.0, 0.0)
    assert run.decision.elapsed_s == pytest.approx(300.0)
    # Carried away: at least (0.7 - 0.5) m/s for 300 s across or back.
    assert run.decision.distance_m > 50.0
    assert run.true_distance_m == pytest.approx(run.decision.distance_m, abs=5.0)
