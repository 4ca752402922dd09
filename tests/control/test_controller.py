"""The depth controller: sinking FSM, departure observation of V0, eq. 17 within the
piston's limits, and an end-to-end check through the bare loop."""

from __future__ import annotations

import itertools
import math

import pytest

from seabotd.config import Config, ControlConfig, FloatConfig, SimConfig
from seabotd.control.controller import Command, Departure, DepthController
from seabotd.mission.model import parse_mission
from seabotd.sim.bare import BareResult, run_bare
from seabotd.sim.physics import FloatPhysics

FLT = FloatConfig()
CTL = ControlConfig()
A = FLT.a
B = FLT.b
TICK = FLT.piston_tick_volume_m3
STROKE = FLT.piston_stroke_ticks
V_MIN = -STROKE * TICK
RATE_MAX = FLT.piston_rate_max_m3_s
R = CTL.sink_rate_m3_s
DT = 0.2
V0 = 1.503e-4  # the reference float's V0 (SimConfig.piston_offset_m3)
CHI = 2.0e-6
V_LIM = 0.04


def step(
    ctl: DepthController,
    *,
    dt: float = DT,
    dive: bool = True,
    dz: float = 0.0,
    z: float = 0.0,
    v_m: float = 0.0,
    v0: float = V0,
    chi: float = CHI,
    valid: bool = True,
    zbar: float = 5.0,
    v_lim: float = V_LIM,
) -> tuple[Command, Departure | None]:
    return ctl.step(dt, dive, dz, z, v_m, v0, chi, valid, zbar, v_lim)


def controlling(volume_m3: float) -> DepthController:
    """A controller already in "control", with its set point on `volume_m3`."""
    ctl = DepthController(FLT, CTL)
    ctl.mode = "control"
    ctl.volume_m3 = volume_m3
    ctl.setpoint_ticks = round(-volume_m3 / TICK)
    return ctl


def departure_time(z: float) -> float:
    """Time for a float taking on volume at rate R from neutral to sink by z (eq. 7)."""
    return (6.0 * z / (A * R)) ** (1.0 / 3.0)


# -- surface -----------------------------------------------------------------------------


def test_no_dive_is_the_surface_with_the_piston_out() -> None:
    ctl = DepthController(FLT, CTL)
    cmd, dep = step(ctl, dive=False, z=0.0, v_m=-5e-5)
    assert cmd == Command("surface", 0, 0.0, 0.0)
    assert dep is None


def test_no_dive_from_control_returns_to_the_surface() -> None:
    ctl = controlling(-1.4e-4)
    cmd, dep = step(ctl, dive=False, z=5.0, v_m=-1.4e-4)
    assert cmd == Command("surface", 0, 0.0, 0.0)
    assert dep is None
    assert ctl.mode == "surface"


# -- sink --------------------------------------------------------------------------------


def test_sink_retracts_at_the_sink_rate_from_the_measured_volume() -> None:
    ctl = DepthController(FLT, CTL)
    v_start = -1e-5
    previous = round(-v_start / TICK)
    for n in range(1, 51):
        cmd, dep = step(ctl, z=0.0, v_m=v_start)
        assert dep is None
        assert cmd.mode == "sink"
        assert cmd.rate_m3_s == -R
        expected = v_start - n * R * DT
        assert cmd.volume_m3 == pytest.approx(expected, rel=1e-12, abs=1e-15)
        # R dt is about 4 ticks: more than the dead band, so the set point follows.
        assert cmd.setpoint_ticks == round(-expected / TICK)
        assert cmd.setpoint_ticks - previous == pytest.approx(R * DT / TICK, abs=1.0)
        previous = cmd.setpoint_ticks


def test_one_reading_below_the_departure_depth_is_not_a_departure() -> None:
    ctl = DepthController(FLT, CTL)
    step(ctl, z=0.0)
    z_dep = CTL.departure_depth_m
    for z in (2 * z_dep, 0.5 * z_dep, 2 * z_dep, 0.0, 2 * z_dep):
        cmd, dep = step(ctl, z=z, v_m=-1.4e-4)
        assert dep is None
        assert cmd.mode == "sink"
    cmd, dep = step(ctl, z=2 * z_dep, v_m=-1.4e-4)
    assert dep is not None
    assert cmd.mode == "descend"


def test_departure_observes_v0_from_the_sinking_time_and_goes_just_below_neutral() -> None:
    ctl = DepthController(FLT, CTL)
    step(ctl, z=0.0, v_m=-1.3e-4)
    z = 0.02
    v_m = -1.4e-4
    cmd, dep = step(ctl, z=z, v_m=v_m)
    assert dep is None
    cmd, dep = step(ctl, z=z, v_m=v_m)
    assert dep is not None
    t = (6.0 * z / (A * R)) ** (1.0 / 3.0)
    assert t == pytest.approx(5.31, abs=0.01)  # the formula, evaluated by hand
    assert dep.v0_m3 == pytest.approx(-v_m - R * t, rel=1e-12)
    assert dep.sigma_m3 == pytest.approx(max(0.25 * R * t, 2 * TICK), rel=1e-12)
    assert cmd.mode == "descend"
    assert cmd.rate_m3_s == 0.0
    below = B / A * (V_LIM / 2) ** 2
    assert cmd.volume_m3 == pytest.approx(-dep.v0_m3 - below, rel=1e-12)
    # "Just below neutral": V_p = V_m + V0 is negative by about a dozen ticks.
    assert 5 * TICK < below < 20 * TICK
    assert cmd.setpoint_ticks == round(-cmd.volume_m3 / TICK)


def test_departure_formula_inverts_the_sinking_of_a_float_taking_on_volume() -> None:
    """Numerically: a float neutral at t = 0, losing volume at rate R, is at depth
    A R t^3 / 6 at time t (eq. 7, no drag, chi z negligible near the surface)."""
    h = 1e-3
    z = dz = 0.0
    t = 0.0
    while z < 0.02:
        dz += A * R * t * h
        z += dz * h
        t += h
    assert departure_time(z) == pytest.approx(t, rel=2e-3)


def test_departure_in_the_true_physics_observes_v0_within_its_sigma() -> None:
    sim = SimConfig()
    ctl = DepthController(FLT, CTL)
    phys = FloatPhysics(FLT, sim)
    phys.z = phys.surface_rest_depth(sim.piston_offset_m3)
    v_m = 0.0
    dep = None
    for _ in range(2000):
        for _ in range(20):
            phys.step(0.01, sim.piston_offset_m3 + v_m)
        # The prior (1.1e-4) is 4e-5 off: the observation must not depend on it.
        cmd, dep = step(ctl, z=max(phys.z, 0.0), v_m=v_m, v0=1.1e-4, chi=0.9e-6)
        if dep is not None:
            break
        v_m = cmd.volume_m3
    assert dep is not None
    r_t = R * departure_time(phys.z)
    error = dep.v0_m3 - sim.piston_offset_m3
    assert abs(error) < dep.sigma_m3
    assert abs(error) < 0.1 * r_t


# -- descend -----------------------------------------------------------------------------


def descending() -> tuple[DepthController, Command]:
    ctl = DepthController(FLT, CTL)
    step(ctl, z=0.0, v_m=-1.4e-4)
    step(ctl, z=0.02, v_m=-1.4e-4)
    cmd, dep = step(ctl, z=0.02, v_m=-1.4e-4)
    assert dep is not None
    assert cmd.mode == "descend"
    return ctl, cmd


def test_descend_holds_the_volume_until_the_transition_depth() -> None:
    ctl, first = descending()
    z_f = CTL.transition_depth_m
    for z in (0.05, 0.1, 0.2, z_f - 1e-3):
        cmd, dep = step(ctl, z=z, dz=0.01, v_m=first.volume_m3, zbar=5.0)
        assert dep is None
        assert cmd == Command("descend", first.setpoint_ticks, first.volume_m3, 0.0)
    cmd, dep = step(ctl, z=z_f, dz=0.01, v_m=first.volume_m3, v0=-first.volume_m3, zbar=5.0)
    assert dep is None
    assert cmd.mode == "control"


def test_a_float_back_at_the_surface_while_descending_sinks_again() -> None:
    """A departure seen early (V0 too light) set a volume that floats: in "descend" the
    float came back up and stayed at the surface until safety gave up (30 s without a
    valid estimate, a stalled dive). Two estimates at the surface in a row send it back
    to "sink", from the piston's volume; it leaves again, observed again."""
    ctl, first = descending()
    z_dep = CTL.departure_depth_m
    cmd, _ = step(ctl, z=0.1, v_m=first.volume_m3)
    cmd, _ = step(ctl, z=0.0, v_m=first.volume_m3)
    assert cmd.mode == "descend"  # one estimate at the surface is not enough
    cmd, _ = step(ctl, z=2 * z_dep, v_m=first.volume_m3)
    cmd, _ = step(ctl, z=0.0, v_m=first.volume_m3)
    assert cmd.mode == "descend"
    cmd, dep = step(ctl, z=z_dep, v_m=first.volume_m3)
    assert dep is None
    assert cmd.mode == "sink"
    assert cmd.rate_m3_s == -R
    assert cmd.volume_m3 == pytest.approx(first.volume_m3 - R * DT, abs=TICK)
    step(ctl, z=0.0, v_m=cmd.volume_m3)
    step(ctl, z=2 * z_dep, v_m=cmd.volume_m3)
    cmd, dep = step(ctl, z=2 * z_dep, v_m=cmd.volume_m3)
    assert dep is not None
    assert cmd.mode == "descend"


def test_descend_ignores_validity_above_the_transition_depth_but_not_below() -> None:
    ctl, first = descending()
    cmd, _ = step(ctl, z=0.1, v_m=first.volume_m3, valid=False)
    assert cmd.mode == "descend"
    cmd, _ = step(ctl, z=CTL.transition_depth_m + 0.01, v_m=first.volume_m3, valid=False)
    assert cmd.mode == "hold"
    assert cmd.volume_m3 == first.volume_m3


# -- control -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("dz", "z", "zbar", "sign"),
    [
        (2.0, 5.0, 5.0, 1.0),  # sinking far too fast: buoyancy at full rate
        (-2.0, 5.0, 5.0, -1.0),  # rising far too fast
        (0.0, 0.5, 50.0, -1.0),  # far above the target
        (0.0, 45.0, 1.0, 1.0),  # far below the target
    ],
)
def test_control_rate_never_exceeds_the_piston_rate(
    dz: float, z: float, zbar: float, sign: float
) -> None:
    v_m = -V0 + CHI * z
    ctl = controlling(v_m)
    cmd, _ = step(ctl, dz=dz, z=z, zbar=zbar, v_m=v_m)
    assert cmd.mode == "control"
    assert cmd.rate_m3_s == sign * RATE_MAX  # saturated, and in the right direction
    assert cmd.volume_m3 - v_m == pytest.approx(sign * RATE_MAX * DT, rel=1e-9)


@pytest.mark.parametrize(("dz", "end"), [(-1.0, V_MIN), (1.0, 0.0)])
def test_control_volume_stays_within_the_stroke(dz: float, end: float) -> None:
    ctl = controlling(-V0)
    v_m = -V0
    for _ in range(800):  # the full stroke takes 600 steps at the maximum rate
        cmd, _ = step(ctl, dz=dz, z=5.0, zbar=5.0, v_m=v_m)
        assert V_MIN <= cmd.volume_m3 <= 0.0
        assert 0 <= cmd.setpoint_ticks <= STROKE
        assert abs(cmd.rate_m3_s) <= RATE_MAX
        v_m = cmd.volume_m3
    assert cmd.volume_m3 == end
    assert cmd.setpoint_ticks == round(-end / TICK)


def test_control_command_stays_within_reach_of_the_measured_piston() -> None:
    """No wind-up: a piston that lags does not let the command run away."""
    v_m = -V0
    ctl = controlling(v_m)
    for _ in range(100):
        cmd, _ = step(ctl, dz=1.0, z=5.0, zbar=5.0, v_m=v_m)  # the piston never moves
        assert abs(cmd.volume_m3 - v_m) <= 8 * TICK + RATE_MAX * DT + 1e-15


def test_a_tiny_rate_leaves_the_set_point_alone() -> None:
    v_m = -2000 * TICK
    z = 5.0
    ctl = controlling(v_m)
    v0 = -v_m + CHI * z  # neutral: the only error is a tiny velocity
    cmd, _ = step(ctl, dz=1e-5, z=z, zbar=z, v_m=v_m, v0=v0)
    assert cmd.mode == "control"
    assert cmd.rate_m3_s != 0.0
    assert 0.0 < abs(cmd.volume_m3 - v_m) < 0.1 * TICK
    assert cmd.setpoint_ticks == 2000


def test_set_point_moves_only_beyond_the_dead_band() -> None:
    v_m = -2000 * TICK
    z = 5.0
    v0 = -v_m + CHI * z
    ctl = controlling(v_m)
    moved = still = 0
    for k in range(400):
        before = ctl.setpoint_ticks
        dz = 2e-4 * math.sin(k / 7.0)  # small errors in both directions
        cmd, _ = step(ctl, dz=dz, z=z, zbar=z, v_m=v_m, v0=v0)
        v_m = cmd.volume_m3
        desired = -cmd.volume_m3 / TICK
        if abs(desired - before) > CTL.deadband_ticks:
            assert cmd.setpoint_ticks == round(desired)
            moved += 1
        else:
            assert cmd.setpoint_ticks == before
            still += 1
    assert moved > 0
    assert still > 0


HOLD_M3 = CTL.hold_buoyancy_m3


def neutral(z: float, v0: float = V0, chi: float = CHI) -> float:
    """V_m at which the float is neutral at depth z (eq. 7: V_m + V0 = chi z)."""
    return chi * z - v0


def test_blind_and_heavy_the_piston_goes_out_to_just_lighter_than_neutral() -> None:
    """Braking for a deep stop when the readings go: the piston goes on out at the rate
    limit until the float is `hold_buoyancy_m3` lighter than neutral where the estimate
    says it is, then creeps on out by `hold_creep_m3_s` (the model it predicts with is
    wrong by more, the longer it predicts); control takes over when the estimate is
    valid again, and a new blind spell starts from the margin again."""
    z = 42.0
    v_m = neutral(z) - 40 * TICK  # heavy: sinking, braking not finished
    ctl = controlling(v_m)
    volumes = []
    for _ in range(40):
        cmd, dep = step(ctl, dz=0.07, z=z, zbar=45.0, v_m=v_m, valid=False)
        assert dep is None and cmd.mode == "hold"
        volumes.append(cmd.volume_m3)
        v_m = cmd.volume_m3  # the piston follows
    steps = [b - a for a, b in itertools.pairwise(volumes)]
    assert volumes[0] == pytest.approx(neutral(z) - 40 * TICK + RATE_MAX * DT)
    assert all(-1e-15 <= d <= RATE_MAX * DT + 1e-15 for d in steps)  # out, within the rate
    # 50 ticks to go at 4 a step: at the margin after 13 steps, then creeping.
    assert steps[14:] == pytest.approx([CTL.hold_creep_m3_s * DT] * len(steps[14:]))
    assert volumes[-1] == pytest.approx(neutral(z) + HOLD_M3 + CTL.hold_creep_m3_s * 39 * DT)
    assert ctl.setpoint_ticks == round(-volumes[-1] / TICK)
    cmd, _ = step(ctl, dz=0.0, z=z, zbar=45.0, v_m=v_m, valid=True)
    assert cmd.mode == "control"
    ctl.volume_m3 = v_m = neutral(z) + HOLD_M3 - TICK
    cmd, _ = step(ctl, z=z, zbar=45.0, v_m=v_m, valid=False)
    assert cmd.volume_m3 == pytest.approx(neutral(z) + HOLD_M3)  # no creep yet


def test_blind_the_margin_is_taken_at_the_deepest_estimate() -> None:
    """A prediction that turns back up (the model wrong, the float sinking on) does not
    lower the target: neutral is taken at the deepest depth estimated while blind."""
    v_m = neutral(42.0) - 40 * TICK
    ctl = controlling(v_m)
    for k in range(40):
        cmd, _ = step(ctl, dz=-0.02, z=42.0 - 0.05 * k, zbar=45.0, v_m=v_m, valid=False)
        v_m = cmd.volume_m3
    assert v_m == pytest.approx(neutral(42.0) + HOLD_M3 + CTL.hold_creep_m3_s * 39 * DT)


def test_blind_and_light_the_piston_stays() -> None:
    """Already lighter than neutral plus the margin (rising): nothing moves."""
    z = 20.0
    v_m = neutral(z) + 3 * HOLD_M3
    ctl = controlling(v_m)
    before = ctl.setpoint_ticks
    for _ in range(5):
        cmd, dep = step(ctl, dz=-0.05, z=z, zbar=10.0, v_m=v_m, valid=False)
        assert dep is None
        assert cmd == Command("hold", before, v_m, 0.0)


def test_blind_the_piston_never_goes_in() -> None:
    """The command was heavier than the piston (it was going in): blind, it stops where
    it is, even when the estimate's V0 would want it heavier still."""
    z = 10.0
    v_m = neutral(z) + 3 * HOLD_M3
    ctl = controlling(v_m - 8 * TICK)  # on its way in
    cmd, _ = step(ctl, dz=0.0, z=z, zbar=12.0, v_m=v_m, valid=False)
    assert cmd.mode == "hold" and cmd.rate_m3_s == 0.0
    assert cmd.volume_m3 == v_m
    assert cmd.setpoint_ticks == round(-v_m / TICK)
    for v0 in (V0 + 1e-4, math.nan, math.inf):  # an estimate that says "heavier", or none
        cmd, _ = step(ctl, z=z, zbar=12.0, v_m=v_m, v0=v0, valid=False)
        assert cmd.volume_m3 == v_m and cmd.rate_m3_s == 0.0


@pytest.mark.parametrize(
    ("dz", "v0", "chi"),
    [
        (math.nan, V0, CHI),
        (0.0, math.nan, CHI),
        (0.0, V0, math.nan),
        (math.inf, V0, CHI),
        (0.0, V0, math.inf),
    ],
)
def test_non_finite_rate_never_reaches_the_command(dz: float, v0: float, chi: float) -> None:
    """A non-finite estimate gives a non-finite u: the piston must stay where it is
    (the controller's `if not math.isfinite(u): u = 0.0`), not move at full rate."""
    v_m = -1.45e-4
    ctl = controlling(v_m)
    before = ctl.setpoint_ticks
    cmd, _ = step(ctl, dz=dz, z=5.0, zbar=5.0, v_m=v_m, v0=v0, chi=chi)
    assert math.isfinite(cmd.volume_m3)
    assert math.isfinite(cmd.rate_m3_s)
    assert cmd.rate_m3_s == 0.0
    assert cmd.volume_m3 == v_m
    assert cmd.setpoint_ticks == before


# -- end to end through the bare loop ----------------------------------------------------


@pytest.fixture(scope="module")
def bare_run() -> tuple[Config, BareResult, list[tuple[float, ...]]]:
    mission = parse_mission(
        {
            "version": 1,
            "start": "now",
            "waypoint": [
                {"depth_m": 1.0, "duration_s": 600},
                {"depth_m": 3.0, "duration_s": 600},
            ],
        }
    )
    cfg = Config()
    trace: list[tuple[float, ...]] = []
    return cfg, run_bare(cfg, mission, trace), trace


def test_bare_mission_holds_every_stop(
    bare_run: tuple[Config, BareResult, list[tuple[float, ...]]],
) -> None:
    _, result, _ = bare_run
    summary = result.summary
    assert summary.all_finite
    stops = [s for s in summary.stops if not s.surface]
    assert [s.depth_m for s in stops] == [1.0, 3.0]
    for s in stops:
        assert s.overshoot_m <= 0.01, s
        assert s.rms_error_m <= 0.005, s
        assert s.max_error_m <= 0.02, s
        assert s.piston_moving_fraction <= 0.05, s


def test_bare_cold_start_departure_observes_v0(
    bare_run: tuple[Config, BareResult, list[tuple[float, ...]]],
) -> None:
    cfg, _, trace = bare_run
    prior = cfg.estimation.v0_prior_m3
    truth = cfg.sim.piston_offset_m3
    assert abs(prior - truth) == pytest.approx(4e-5, rel=0.01)
    # V0 is untouched at the surface (no predict/update), so its first change is the
    # departure's observation.
    first = next(row for row in trace if row[5] != prior)
    t, z_true = first[0], first[1]
    assert 0.0 < z_true < 0.1
    assert t > cfg.control.surface_settle_s
    assert abs(first[5] - truth) <= 5e-6
    # The piston was retracting up to the departure, then goes back out a little.
    before = [row for row in trace if row[0] < t]
    assert before[-1][8] > before[-20][8]
    assert first[8] < before[-1][8]


def _frozen_model_run(integral_gain: float) -> float:
    """Mean true depth error over the last 300 s of a 5 m stop, with the estimator's
    V0 and chi frozen slightly wrong (a model it cannot correct): a steady bias."""
    cfg = Config()
    est = cfg.estimation.model_copy(
        update={
            "v0_prior_m3": cfg.sim.piston_offset_m3 + 3e-7,
            "v0_sigma_m3": 1e-12,
            "v0_drift_m3_per_sqrt_s": 0.0,
            "chi_prior_m2": 2.2e-6,
            "chi_sigma_m2": 1e-14,
            "chi_drift_m2_per_sqrt_s": 0.0,
            "chi_drift_m2_per_sqrt_m": 0.0,
        }
    )
    ctl = cfg.control.model_copy(update={"integral_gain": integral_gain})
    cfg = cfg.model_copy(update={"estimation": est, "control": ctl})
    mission = parse_mission({"version": 1, "waypoint": [{"depth_m": 5.0, "duration_s": 1200}]})
    trace: list[tuple[float, ...]] = []
    run_bare(cfg, mission, trace)
    late = [row[1] - 5.0 for row in trace if 900.0 <= row[0] <= 1200.0]
    return sum(late) / len(late)


def test_integral_effect_removes_a_steady_bias() -> None:
    assert abs(_frozen_model_run(0.0)) > 0.05
    assert abs(_frozen_model_run(0.01)) < 0.01


def test_integral_effect_is_bounded_and_reset_at_a_new_target() -> None:
    cfg = ControlConfig(integral_gain=1.0, integral_limit_m=0.05)
    ctl = DepthController(FloatConfig(), cfg)
    for _ in range(100):
        shifted = ctl._integral_effect(0.2, 4.5, 5.0)
    assert shifted == pytest.approx(5.05)
    assert ctl._integral_effect(0.2, 9.9, 10.0) == pytest.approx(10.0 + 0.2 * 0.1)
