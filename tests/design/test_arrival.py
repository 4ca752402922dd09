"""The arrival predictor (seabotd.design.arrival) against independent computations and
against the simulated float."""

from __future__ import annotations

import math

import mpmath
import pytest

import seabotd.design.arrival as arrival
from seabotd.bus import Bus
from seabotd.config import Config
from seabotd.daemon import RunResult, run_daemon
from seabotd.design.arrival import (
    ARRIVAL_TOLERANCE_M,
    SETTLE_TOLERANCE_M,
    FloatModel,
    Predictor,
    field_integral,
    field_time_s,
    leg,
    predict_arrivals,
    sinking,
    surfacing_s,
    velocity_for,
)
from seabotd.design.mission_check import check_mission
from seabotd.design.rules import ascent_time_s
from seabotd.messages import DepthSetpoint, SimTruth
from seabotd.mission.model import parse_mission
from seabotd.sim.report import MissionReport
from tests.conftest import RunVirtual

REF = Config()
MODEL = FloatModel.of(REF)


@pytest.mark.parametrize(
    ("e_from", "e_to"),
    [(13.2, 0.05), (13.2, 0.02), (0.7, 0.05), (1.0, 0.5), (5000.0, 5.0), (50.0, 1e-4)],
)
def test_field_integral_against_mpmath(e_from: float, e_to: float) -> None:
    exact = mpmath.quad(lambda e: 1 / mpmath.atan(e), [e_to, min(1.0, e_from), e_from])
    assert field_integral(e_from, e_to) == pytest.approx(float(exact), rel=1e-7)
    assert field_integral(e_to, e_from) == 0.0


def test_field_time_against_integrating_the_field() -> None:
    """dz/dt = beta atan((zbar - z)/alpha), RK4 at 0.05 s, until within 5 cm."""
    alpha, v, zbar = 1.5, 0.03, 7.0
    beta = v * 2 / math.pi

    def f(z: float) -> float:
        return beta * math.atan((zbar - z) / alpha)

    z, t, h = 0.3, 0.0, 0.05
    while zbar - z > ARRIVAL_TOLERANCE_M:
        k1 = f(z)
        k2 = f(z + h / 2 * k1)
        k3 = f(z + h / 2 * k2)
        k4 = f(z + h * k3)
        z += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    assert field_time_s(zbar - 0.3, ARRIVAL_TOLERANCE_M, alpha, v) == pytest.approx(t, abs=0.1)
    # Never faster than the limit velocity; twice the velocity, half the time.
    assert t > (zbar - 0.3 - ARRIVAL_TOLERANCE_M) / v
    assert field_time_s(6.7, 0.05, alpha, 2 * v) == pytest.approx(
        field_time_s(6.7, 0.05, alpha, v) / 2, rel=1e-12
    )


def test_sinking_phases() -> None:
    fl, ctl = REF.float, REF.control
    r = ctl.sink_rate_m3_s
    first = sinking(MODEL, 0.04, first=True)
    later = sinking(MODEL, 0.04, first=False)
    # The piston retracts from fully out (V_p^+) to neutral at the sink rate: 105 s.
    assert first.retract_s == pytest.approx(fl.piston_volume_max_m3 / r)
    assert first.retract_s == pytest.approx(105.03, abs=0.01)
    # Then d = A r t^3 / 6 for the departure depth, and two readings to confirm it.
    t_d = (6 * ctl.departure_depth_m / (fl.a * r)) ** (1 / 3)
    assert first.departure_s == pytest.approx(t_d + 2 * REF.pressure_sensor.period_s)
    # Only the start waits for the surface pressure (10 readings at 5 Hz).
    assert first.reference_s == pytest.approx(2.0)
    assert later.reference_s == 0.0
    assert first.total_s - later.total_s == pytest.approx(2.0)
    # To z_f: faster than the speed it leaves the surface with, slower than v/2 + chi's.
    length = ctl.transition_depth_m - ctl.departure_depth_m
    departure_speed = fl.a * r * t_d**2 / 2
    top = math.sqrt(0.02**2 + fl.a / fl.b * fl.chi_m2 * ctl.transition_depth_m)
    assert length / top < later.descent_s < length / departure_speed
    assert departure_speed < later.speed_m_s < top


def test_drag_relaxation_against_integration() -> None:
    b, vt, length = REF.float.b, 0.03, 0.29
    for v0 in (0.005, 0.06):
        z, dz, t, h = 0.0, v0, 0.0, 1e-3
        while z < length:
            dz += h * b * (vt * vt - dz * abs(dz))
            z += h * dz
            t += h
        time_s, speed = arrival._drag_relaxation(b, vt, v0, length)
        assert time_s == pytest.approx(t, rel=2e-3)
        assert speed == pytest.approx(dz, rel=2e-3)


@pytest.mark.parametrize("depth", [2.0, 5.0, 13.5, 45.0])
def test_surfacing_against_integrating_eq7(depth: float) -> None:
    """Eq. 7 with the piston ramping out from neutral, explicit Euler at 5 ms."""
    fl = REF.float
    a, b, chi, top, rate = fl.a, fl.b, fl.chi_m2, fl.piston_volume_max_m3, fl.piston_rate_max_m3_s
    z, dz, t, h = depth, 0.0, 0.0, 5e-3
    while z > ARRIVAL_TOLERANCE_M:
        volume = min(top, chi * depth + rate * t)
        dz += h * (-a * (volume - chi * z) - b * abs(dz) * dz)
        z += h * dz
        t += h
    predicted = surfacing_s(MODEL, depth, ARRIVAL_TOLERANCE_M)
    assert predicted == pytest.approx(t, rel=0.01, abs=0.5)
    # Bounds: no faster than with the piston already out, no slower than stroke + ascent.
    assert ascent_time_s(a, b, chi, top, depth) < predicted
    assert predicted < (top - chi * depth) / rate + ascent_time_s(a, b, chi, top, depth)


def test_a_float_that_cannot_come_up_never_arrives() -> None:
    heavy = Config.model_validate(
        {"float": {"max_depth_m": 100.0}, "mission": {"max_depth_m": 100.0}}
    )
    assert surfacing_s(FloatModel.of(heavy), 75.0, ARRIVAL_TOLERANCE_M) == math.inf


def test_the_suggested_velocity_is_the_smallest_that_settles() -> None:
    shape = leg(MODEL, 0.0, 13.5, first=True)
    assert shape.times_s(0.02)[1] > 900.0
    v = velocity_for(shape, 900.0, 0.02, 0.3)
    assert v == 0.027
    assert shape.times_s(v)[1] <= 900.0 < shape.times_s(v - 0.001)[1]
    # Beyond what the other rules allow: none.
    assert velocity_for(shape, 900.0, 0.02, 0.026) is None
    # The sinking alone takes 130 s: no velocity settles a 100 s stop.
    assert velocity_for(shape, 100.0, 0.02, 0.3) is None


def test_legs_are_computed_once_per_distinct_leg(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[float, float, bool]] = []
    real = arrival.leg

    def counting(model: FloatModel, from_m: float, to_m: float, *, first: bool) -> arrival.Leg:
        calls.append((from_m, to_m, first))
        return real(model, from_m, to_m, first=first)

    monkeypatch.setattr(arrival, "leg", counting)
    cycle = [(10.0, 1200.0, 0.04), (17.5, 1200.0, 0.04), (25.0, 1200.0, 0.02), (0.0, 450.0, 0.04)]
    waypoints = [cycle[i % 4] for i in range(10_000)]
    predicted = predict_arrivals(waypoints, REF)
    assert len(predicted) == 10_000
    # 0 -> 10 at the start and after each surfacing, then 3 more: 5 distinct legs.
    assert sorted(set(calls)) == sorted(calls)
    assert len(calls) == 5
    # The cached times are the fresh ones, each under its own window.
    start = 0.0
    previous = 0.0
    for i, (depth, duration, v) in enumerate(waypoints[:9]):
        fresh = real(MODEL, previous, depth, first=i == 0).times_s(v)
        assert predicted[i].start_s == start
        assert predicted[i].arrival_s == start + fresh[0]
        assert predicted[i].settle_s == start + fresh[1]
        start += duration
        previous = depth
    assert predicted[-1].end_s == pytest.approx(2500 * (3 * 1200.0 + 450.0))


# --- against the simulated float ------------------------------------------------------

SIM_TOLERANCE_REL = 0.10
SIM_TOLERANCE_S = 20.0
"""Predicted within max(10 %, 20 s) of the simulation (measured: 1-8 s, under 2.5 %)."""


class _Recorder(Bus):
    """The daemon's bus, keeping the true depth and when each stop began."""

    def __init__(self) -> None:
        super().__init__()
        self.truth: list[tuple[float, float]] = []
        self.starts: dict[int, float] = {}

    def publish(self, msg: object) -> None:
        if isinstance(msg, SimTruth):
            self.truth.append((msg.time_s, msg.depth_m))
        elif isinstance(msg, DepthSetpoint) and msg.waypoint >= 0:
            self.starts.setdefault(msg.waypoint, msg.time_s)
        super().publish(msg)


def test_predicted_arrivals_against_the_simulated_float(run_virtual: RunVirtual) -> None:
    """The daemon on the simulated float (whose compressibility is quadratic, not the
    configuration's linear chi): from the surface to 13.5 m at 0.02 m/s, up to 5 m,
    a surface stop, and from the surface again to 8 m at 0.06 m/s."""
    waypoints: list[dict[str, float]] = [
        {"depth_m": 13.5, "duration_s": 1200, "limit_velocity_m_s": 0.02},
        {"depth_m": 5.0, "duration_s": 450},
        {"depth_m": 0.0, "duration_s": 150},
        {"depth_m": 8.0, "duration_s": 420, "limit_velocity_m_s": 0.06},
    ]
    result = _check_against_the_simulation(run_virtual, waypoints)
    # The piston's energy too (mission check's battery rule): 2.55 Wh predicted, 2.66 Wh
    # simulated; eq. 20 alone, without the surface strokes, predicted 0.93 Wh.
    assert result.summary is not None
    check = check_mission(parse_mission({"version": 1, "waypoint": waypoints}), REF)
    simulated = result.summary.energy_wh
    assert abs(check.piston_energy_wh - simulated) <= 0.15 * simulated, (
        check.piston_energy_wh,
        simulated,
    )


def test_shallow_stops_from_the_surface_need_the_stopping_distance(
    run_virtual: RunVirtual,
) -> None:
    """From the surface the float reaches z_f at the sinking's speed (about 1.9 cm/s)
    and needs `stopping_distance_m` (8.7 cm) to stop: mission check refuses a dive stop
    nearer than that below z_f (one at 0.35 m was overshot by 3.6 cm); at 0.39 m and
    deeper the stops are predicted and not overshot."""
    from seabotd.design.arrival import stopping_distance_m

    stop_m = stopping_distance_m(MODEL, 0.04)
    assert 0.08 < stop_m < 0.095
    near = check_mission(
        parse_mission({"version": 1, "waypoint": [{"depth_m": 0.35, "duration_s": 300}]}), REF
    )
    assert [(f.waypoint, f.rule) for f in near.findings] == [(0, "shallow_stop")]
    result = _check_against_the_simulation(
        run_virtual,
        [
            {"depth_m": 0.39, "duration_s": 400},
            {"depth_m": 0.0, "duration_s": 150},
            {"depth_m": 0.5, "duration_s": 400},
        ],
    )
    assert result.summary is not None
    dives = [s for s in result.summary.stops if not s.surface]
    assert len(dives) == 2
    assert max(s.overshoot_m for s in dives) < 0.01, [s.overshoot_m for s in dives]


def test_a_slow_approach_is_predicted(run_virtual: RunVirtual) -> None:
    """`approach_velocity_m_s` caps the limit velocity within alpha of the stop: the
    last metre at 0.01 m/s (instead of 0.04) takes minutes more, and the predictor
    counts them (before, a stop that the approach made too short passed the check)."""
    _check_against_the_simulation(
        run_virtual,
        [
            {"depth_m": 5.0, "duration_s": 1500, "approach_velocity_m_s": 0.01},
            {"depth_m": 8.0, "duration_s": 900, "approach_velocity_m_s": 0.01},
        ],
        version=2,
    )
    fast, slow = (
        Predictor(REF).waypoints([(8.0, 900.0, 0.04, approach)])[0] for approach in (None, 0.01)
    )
    assert slow.settle_s > fast.settle_s + 200.0


def _check_against_the_simulation(
    run_virtual: RunVirtual, waypoints: list[dict[str, float]], *, version: int = 1
) -> RunResult:
    key = "waypoint" if version == 1 else "step"
    mission = parse_mission({"version": version, key: waypoints})
    predictor = Predictor(REF)
    predicted = predictor.waypoints(
        (
            w.depth_m,
            w.duration_s,
            w.limit_velocity_m_s or REF.control.limit_velocity_m_s,
            w.approach_velocity_m_s,
        )
        for w in mission.waypoint
    )
    bus = _Recorder()
    result = run_virtual(run_daemon(REF, mission, bus=bus))
    assert result.failure is None and result.summary is not None
    errors = []
    for p, stop in zip(predicted, result.summary.stops, strict=True):
        start = bus.starts[p.index]
        target = 0.0 if p.surface else p.depth_m
        arrived = next(
            t - start
            for t, z in bus.truth
            if start <= t < start + p.duration_s and abs(z - target) < ARRIVAL_TOLERANCE_M
        )
        cases = [("arrival", p.arrival_s - p.start_s, arrived)]
        if not p.surface:  # the report's settle band is SETTLE_TOLERANCE_M
            cases.append(("settle", p.settle_s - p.start_s, stop.settle_s))
        for what, pred, sim in cases:
            errors.append((p.index, what, round(pred, 1), round(sim, 1)))
            assert abs(pred - sim) <= max(SIM_TOLERANCE_REL * sim, SIM_TOLERANCE_S), errors
    # The sinking from the surface is part of it: without it the first stop would be
    # predicted 130 s early.
    assert predicted[0].sinking_s > 100.0
    # The settle compared is the simulator's: its band is the predictor's tolerance.
    assert MissionReport.__dataclass_fields__["settle_band_m"].default == SETTLE_TOLERANCE_M
    return result


def test_a_leg_may_start_where_a_temperature_mode_left_the_float() -> None:
    """`leaves[i]`: where waypoint i's temperature mode may have taken the float, the
    start of the leg to waypoint i + 1 (mission_check gives the window's far end)."""
    stops = [(10.0, 1800.0, 0.04), (0.0, 600.0, 0.04), (5.0, 600.0, 0.04)]
    plain = Predictor(REF).waypoints(stops)
    moved = Predictor(REF).waypoints(stops, {0: 25.0})
    assert [w.from_depth_m for w in plain] == [0.0, 10.0, 0.0]
    assert [w.from_depth_m for w in moved] == [0.0, 25.0, 0.0]
    assert moved[0] == plain[0] and moved[2] == plain[2]
    assert moved[1].arrival_s > plain[1].arrival_s
    assert moved[1] == Predictor(REF).waypoints([(25.0, 1800.0, 0.04), stops[1]])[1]
    assert arrival.predict_arrivals(stops, REF, {0: 25.0}) == moved


def test_the_piston_energy_of_short_surface_stops(run_virtual: RunVirtual) -> None:
    """30 s at the surface between dives to 0.5 m: the piston only gets that far out
    before it goes back in (the check counted a full stroke out and in, 3x the
    simulated energy); predicted within 20 % of the simulated float."""
    waypoints: list[dict[str, float]] = []
    for _ in range(6):
        waypoints += [{"depth_m": 0.5, "duration_s": 250}, {"depth_m": 0.0, "duration_s": 30}]
    mission = parse_mission({"version": 1, "waypoint": waypoints})
    result = run_virtual(run_daemon(REF, mission))
    assert result.summary is not None
    simulated = result.summary.energy_wh
    predicted = check_mission(mission, REF).piston_energy_wh
    assert abs(predicted - simulated) <= 0.2 * simulated, (predicted, simulated)
