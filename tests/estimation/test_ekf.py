"""Robustness of the EKF of eq. 18: convergence of V0 and chi, the innovation gate,
re-acquisition, covariance hygiene and non-finite inputs."""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Iterator

import pytest

from seabotd.config import EstimationConfig, FloatConfig, SimConfig
from seabotd.estimation.ekf import DepthEkf
from seabotd.sim.physics import FloatPhysics

FLT = FloatConfig()
CFG = EstimationConfig()
SIM = SimConfig(chi2_m=0.0)  # the estimator's linear compressibility is then exact
A = FLT.a
B = FLT.b
TICK = FLT.piston_tick_volume_m3
V0 = SIM.piston_offset_m3  # true V0: V_p = V_m + V0
CHI = SIM.chi_m2
DT = 0.2  # 5 Hz
NOISE = 2e-3


def make_ekf() -> DepthEkf:
    return DepthEkf(A, B, CFG)


def finite(ekf: DepthEkf) -> bool:
    return all(map(math.isfinite, ekf.x)) and all(math.isfinite(v) for r in ekf.p for v in r)


def oscillating_truth(
    seconds: float, period_s: float = 600.0
) -> Iterator[tuple[float, float, float]]:
    """(t, z, V_m) at 5 Hz: FloatPhysics (chi2 = 0) driven between 1 m and 9 m by a
    piston in whole ticks, commanded from the true state by inverse dynamics plus a PD
    term (zero-order hold over each 0.2 s period, as on the float). V_m is the volume
    held over the period that ends at t."""
    w = 2.0 * math.pi / period_s
    phys = FloatPhysics(FLT, SIM, z=1.0)
    v_m = -round((V0 - phys.equilibrium_volume(1.0)) / TICK) * TICK
    for k in range(1, round(seconds / DT) + 1):
        for _ in range(4):
            phys.step(DT / 4, V0 + v_m)
        t = k * DT
        yield t, phys.z, v_m
        z_r = 5.0 - 4.0 * math.cos(w * t)
        dz_r = 4.0 * w * math.sin(w * t)
        ddz_r = 4.0 * w * w * math.cos(w * t)
        acc = ddz_r + 0.01 * (z_r - phys.z) + 0.2 * (dz_r - phys.dz)
        v_p = phys.chi * phys.z - (acc + B * abs(phys.dz) * phys.dz) / A
        v_m = -round((V0 - v_p) / TICK) * TICK


class Holding:
    """A float holding a constant depth: V_m = -V0 + chi z keeps it still."""

    def __init__(self, z: float, seed: int) -> None:
        self.z = z
        self.v_m = -V0 + CHI * z
        self.rng = random.Random(seed)
        self.t = 0.0
        self.ekf = make_ekf()

    def reading(self) -> float:
        return self.z + self.rng.gauss(0.0, NOISE)

    def feed(self, z_meas: float) -> bool:
        self.t += DT
        self.ekf.predict(self.v_m, DT)
        return self.ekf.update(self.t, z_meas)

    def settle(self, seconds: float) -> None:
        for _ in range(round(seconds / DT)):
            self.feed(self.reading())


@pytest.fixture
def holding() -> Holding:
    h = Holding(10.0, seed=3)
    h.settle(300.0)
    assert h.ekf.valid
    assert h.ekf.x[1] == pytest.approx(10.0, abs=5e-3)
    return h


# -- (a) convergence -------------------------------------------------------------------


def test_v0_and_chi_converge_on_a_float_moving_between_depths() -> None:
    rng = random.Random(1)
    ekf = make_ekf()
    assert abs(ekf.x[2] - V0) > 0.2 * V0  # the prior is far off
    z = 0.0
    for t, z, v_m in oscillating_truth(1200.0):
        ekf.predict(v_m, DT)
        ekf.update(t, z + rng.gauss(0.0, NOISE))
    assert ekf.x[2] == pytest.approx(V0, rel=0.02)
    assert ekf.x[3] == pytest.approx(CHI, rel=0.10)
    assert ekf.x[1] == pytest.approx(z, abs=0.01)
    stats = ekf.statistics()
    assert stats.resets == 0
    assert stats.accepted > 0.99 * round(1200.0 / DT)


# -- (b) garbage burst ------------------------------------------------------------------


def test_a_burst_of_garbage_is_rejected_while_holding_a_depth(holding: Holding) -> None:
    ekf = holding.ekf
    z_before = ekf.x[1]
    garbage = random.Random(11)
    reacquired = ekf.reacquired
    accepted = 0
    worst = 0.0
    for _ in range(50):  # 10 s
        accepted += holding.feed(garbage.uniform(0.0, 60.0))
        worst = max(worst, abs(ekf.x[1] - z_before))
    assert accepted <= 2
    assert worst <= 0.02
    assert ekf.reacquired == reacquired
    for _ in range(10):
        assert holding.feed(holding.reading())
        worst = max(worst, abs(ekf.x[1] - z_before))
    assert worst <= 0.02
    assert ekf.x[1] == pytest.approx(10.0, abs=0.01)


# -- (c) re-acquisition after a displaced state -----------------------------------------


def test_a_displaced_state_is_reacquired_from_good_readings(holding: Holding) -> None:
    ekf = holding.ekf
    before = ekf.reacquired
    ekf.x[1] += 1.0
    n = CFG.reacquire_samples
    for _ in range(n - 1):
        assert not holding.feed(holding.reading())  # the gate refuses them...
    assert ekf.reacquired == before
    assert abs(ekf.x[1] - 10.0) > 0.9
    holding.feed(holding.reading())  # ...until they agree with each other
    assert ekf.reacquired == before + 1
    assert ekf.x[1] == pytest.approx(10.0, abs=0.01)
    assert ekf.valid
    for _ in range(20):
        assert holding.feed(holding.reading())
    assert ekf.x[1] == pytest.approx(10.0, abs=0.01)


# -- (d) stuck sensor ------------------------------------------------------------------


def test_identical_readings_never_trigger_a_reacquisition() -> None:
    values = random.Random(5)
    reacquired = []
    for _ in range(20):
        h = Holding(10.0, seed=3)
        h.settle(60.0)
        before = h.ekf.statistics()
        stuck = values.uniform(12.0, 50.0)  # the sensor froze on a far reading
        for _ in range(100):
            h.feed(stuck)
        after = h.ekf.statistics()
        if after.reacquired != before.reacquired:
            reacquired.append(stuck)
        else:
            assert after.rejected == before.rejected + 100
            assert h.ekf.x[1] == pytest.approx(10.0, abs=0.5)
    assert reacquired == []


def test_identical_readings_at_the_surface_never_trigger_a_reacquisition() -> None:
    values = random.Random(6)
    reacquired = []
    for _ in range(20):
        ekf = make_ekf()
        ekf.hold(0.0, 0.0)
        stuck = values.uniform(1.0, 20.0)
        for k in range(1, 101):
            ekf.hold(k * DT, stuck)
        if ekf.reacquired:
            reacquired.append(stuck)
        else:
            assert ekf.x[1] == 0.0
    assert reacquired == []


# -- (e) covariance hygiene --------------------------------------------------------------


def check_covariance(ekf: DepthEkf) -> None:
    p = ekf.p
    assert len(p) == 4
    assert all(len(row) == 4 for row in p)
    for i in range(4):
        assert p[i][i] > 0.0
        for j in range(4):
            assert p[i][j] == p[j][i]


def test_covariance_stays_symmetric_with_a_positive_diagonal() -> None:
    rng = random.Random(2)
    garbage = random.Random(12)
    ekf = make_ekf()
    check_covariance(ekf)
    for t, z, v_m in oscillating_truth(1800.0):
        ekf.predict(v_m, DT)
        check_covariance(ekf)
        in_burst = t % 200.0 < 10.0 and t > 100.0
        ekf.update(t, garbage.uniform(0.0, 60.0) if in_burst else z + rng.gauss(0.0, NOISE))
        check_covariance(ekf)
    stats = ekf.statistics()
    assert stats.rejected >= 8 * 45  # the bursts were seen and refused
    assert stats.resets == 0
    assert ekf.x[1] == pytest.approx(z, abs=0.01)


# -- (f) non-finite inputs ---------------------------------------------------------------


def test_a_nan_reading_leaves_a_finite_state(holding: Holding) -> None:
    ekf = holding.ekf
    before = ekf.statistics()
    holding.feed(math.nan)
    assert finite(ekf)
    after = ekf.statistics()
    assert after.resets + after.rejected > before.resets + before.rejected


def test_a_nan_reading_does_not_leave_a_valid_filter_that_forgot_the_depth(
    holding: Holding,
) -> None:
    """Documented: `valid` is False after a reset. A nan reading at 10 m must not give a
    filter claiming to be valid at another depth."""
    ekf = holding.ekf
    before = ekf.statistics()
    holding.feed(math.nan)
    if ekf.statistics().resets > before.resets:
        assert not ekf.valid, f"reset by a nan reading, yet valid at z = {ekf.x[1]}"
    else:
        assert ekf.x[1] == pytest.approx(10.0, abs=0.02)


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_repeated_non_finite_readings_leave_a_finite_state(holding: Holding, bad: float) -> None:
    ekf = holding.ekf
    for _ in range(2 * CFG.reacquire_samples):
        holding.feed(bad)
        assert finite(ekf)


def test_one_infinite_reading_among_good_rejected_ones_leaves_a_finite_state(
    holding: Holding,
) -> None:
    ekf = holding.ekf
    ekf.x[1] += 1.0  # the good readings are refused, and kept as candidates
    for _ in range(CFG.reacquire_samples - 1):
        holding.feed(holding.reading())
    holding.feed(math.inf)
    assert finite(ekf)


@pytest.mark.parametrize("bad", [math.inf, math.nan])
def test_non_finite_readings_at_the_surface_leave_a_finite_state(bad: float) -> None:
    ekf = make_ekf()
    ekf.hold(0.0, 0.0)
    for k in range(1, 2 * CFG.reacquire_samples):
        ekf.hold(k * DT, bad)
        assert finite(ekf)


@pytest.mark.parametrize("dt", [1e3, 1.7e9, 1e200, math.inf])
def test_predicting_with_a_huge_dt_leaves_a_finite_state(holding: Holding, dt: float) -> None:
    """1.7e9 s is a clock jumping from the epoch to today."""
    ekf = holding.ekf
    before = ekf.resets
    ekf.predict(0.0, dt)  # the piston fully out: the float accelerates upwards
    assert finite(ekf)
    check_covariance(ekf)
    assert not ekf.valid
    if not all(abs(v) < 1e300 for v in ekf.x):
        assert ekf.resets > before
    # and the filter works again afterwards, once readings have come for `regain_s`
    for _ in range(2 * CFG.reacquire_samples + round(CFG.regain_s / DT)):
        holding.feed(holding.reading())
    assert finite(ekf)
    assert ekf.valid
    assert ekf.x[1] == pytest.approx(10.0, abs=0.02)


def test_a_blown_up_state_is_reset_counted_and_recovers(holding: Holding) -> None:
    ekf = holding.ekf
    before = ekf.statistics().resets
    for _ in range(5):  # the second step overflows (|dz| dz and P ~ dt^4)
        ekf.predict(0.0, 1e100)
        assert finite(ekf)
        if ekf.resets > before:
            break
    assert ekf.statistics().resets == before + 1
    assert not ekf.valid
    assert (ekf.x[2], ekf.x[3]) == (CFG.v0_prior_m3, CFG.chi_prior_m2)
    # The filter must recover: good readings re-acquire the depth within seconds.
    for _ in range(50):
        holding.feed(holding.reading())
    assert ekf.valid, f"still invalid at z = {ekf.x[1]:.3g} after {ekf.resets - before} resets"
    assert ekf.x[1] == pytest.approx(10.0, abs=0.01)


# -- (g) validity ------------------------------------------------------------------------


def test_valid_only_while_readings_are_recent() -> None:
    # The time limit alone (the sigma bound is the next test's).
    ekf = DepthEkf(A, B, CFG.model_copy(update={"max_prediction_sigma_m": 1e9}))
    assert not ekf.valid
    ekf.predict(-CFG.v0_prior_m3, DT)
    assert not ekf.valid
    assert ekf.update(DT, 0.001)
    assert not ekf.valid  # one reading, the velocity still the prior's: `regain_s` first
    t = regained(ekf, DT, 0.001)
    assert ekf.valid
    steps = round(CFG.max_prediction_s / DT)
    for _ in range(steps - 1):
        ekf.predict(-CFG.v0_prior_m3, DT)
    assert ekf.valid  # 19.8 s
    ekf.predict(-CFG.v0_prior_m3, DT)
    ekf.predict(-CFG.v0_prior_m3, DT)
    assert not ekf.valid  # 20.2 s
    assert ekf.update(t + (steps + 1) * DT, 0.001)
    assert not ekf.valid
    regained(ekf, t + (steps + 1) * DT, 0.001)
    assert ekf.valid


def regained(ekf: DepthEkf, t: float, z: float) -> float:
    """Readings of `z` every DT from `t` on, for `regain_s`; returns the last time."""
    for _ in range(round(CFG.regain_s / DT)):
        t += DT
        ekf.predict(-CFG.v0_prior_m3, DT)
        assert ekf.update(t, z)
    return t


def test_an_unconfirmed_prediction_widens_until_it_is_not_valid() -> None:
    """At a stop with V0 and chi known, prediction alone drifts by the model mismatch: the
    stated sigma grows with the unmodelled acceleration and ends validity near 11 s. It
    stays as between readings for the first second (`REGAIN_GAP_S`), then takes the
    whole gap's widening at once."""
    ekf = make_ekf()
    ekf.start_at(5.0)  # known there (a restart under water): valid on the next reading
    ekf.x = [0.0, 5.0, 1e-5, 2e-6]
    ekf.p = [[1e-6 if i == j else 0.0 for j in range(4)] for i in range(4)]
    ekf.p[2][2], ekf.p[3][3] = 1e-16, 1e-18
    assert ekf.update(0.0, 5.0)
    v_m = ekf.equilibrium_volume(5.0)
    sigmas, t, last_valid = [], 0.0, 0.0
    while t < 30.0:
        ekf.predict(v_m, DT)
        ekf.unobserved(DT)
        t += DT
        sigmas.append(math.sqrt(ekf.p[1][1]))
        if ekf.valid:
            last_valid = t
    q = CFG.prediction_noise_m_s2**2
    expected = math.sqrt(q) * 10.0**1.5 / math.sqrt(3.0)  # sqrt(q t^3 / 3) at 10 s
    assert sigmas[49] == pytest.approx(expected, rel=0.05)
    whole = math.sqrt(q * 1.0**3 / 3.0)  # the widening of a 1 s gap, 1.7 mm
    assert sigmas[3] < 0.8 * whole < whole < sigmas[4]  # tight under 1 s, then all at once
    assert all(b >= a for a, b in itertools.pairwise(sigmas))
    assert 10.0 <= last_valid <= 12.0


@pytest.mark.parametrize("lost", [2, 3])
def test_one_reading_in_two_or_three_lost_leaves_the_velocity_tied(
    holding: Holding, lost: int
) -> None:
    """Readings under 1 s apart tie the velocity as well as any two readings do: a sensor
    that loses one reading in `lost` (a flaky bus) leaves the velocity sigma within 2x of
    all readings' (it was 27x: the velocity then moved by up to a millimetre per second
    at each reading, and eq. 17 answered at the piston's rate limit)."""
    ekf = holding.ekf
    tight = math.sqrt(ekf.p[0][0])
    worst, moves = 0.0, []
    for n in range(1500):  # 300 s
        if n % lost == 0:
            holding.t += DT
            ekf.predict(holding.v_m, DT)
            ekf.unobserved(DT)
        else:
            before = ekf.x[0]
            assert holding.feed(holding.reading())
            moves.append(abs(ekf.x[0] - before))
        worst = max(worst, math.sqrt(ekf.p[0][0]))
        assert ekf.valid
    assert worst < 2.0 * tight
    assert max(moves) < 3e-4  # m/s, at any reading


def test_readings_rejected_in_a_row_make_the_estimate_not_confident() -> None:
    ekf = make_ekf()
    ekf.start_at(5.0)  # known there (a restart under water): valid on the next reading
    ekf.x = [0.0, 5.0, 1e-5, 2e-6]
    assert ekf.update(0.0, 5.0)
    assert ekf.valid
    v_m = ekf.equilibrium_volume(5.0)
    for k in range(CFG.max_rejects):
        assert ekf.valid
        ekf.predict(v_m, DT)
        assert not ekf.update((k + 1) * DT, 5.0 + 0.3 * (-1) ** k)  # far off, and jumping
    assert not ekf.valid
    ekf.predict(v_m, DT)
    assert ekf.update((CFG.max_rejects + 1) * DT, 5.0)
    assert ekf.valid


# -- (h) hold at the surface -------------------------------------------------------------


def test_hold_rejects_a_jump_then_reacquires_on_agreeing_readings() -> None:
    rng = random.Random(4)
    ekf = make_ekf()
    t = 0.0
    for _ in range(10):
        t += DT
        assert ekf.hold(t, 0.02 + rng.gauss(0.0, NOISE))
    assert ekf.x[1] == pytest.approx(0.02, abs=0.01)
    assert ekf.x[0] == 0.0
    # A lone jump is refused and the next sane reading accepted.
    jump = 0.02 + 2.0 * CFG.surface_gate_m
    t += DT
    assert not ekf.hold(t, jump)
    assert ekf.x[1] == pytest.approx(0.02, abs=0.01)
    t += DT
    assert ekf.hold(t, 0.02 + rng.gauss(0.0, NOISE))
    # Readings that agree on the new depth are re-acquired.
    for _ in range(CFG.reacquire_samples - 1):
        t += DT
        assert not ekf.hold(t, jump + rng.gauss(0.0, NOISE))
        assert ekf.x[1] == pytest.approx(0.02, abs=0.01)
    assert ekf.reacquired == 0
    t += DT
    assert ekf.hold(t, jump + rng.gauss(0.0, NOISE))
    assert ekf.reacquired == 1
    assert ekf.x[1] == pytest.approx(jump, abs=0.01)
    assert ekf.valid


def test_hold_does_not_touch_v0_and_chi() -> None:
    ekf = make_ekf()
    ekf.x[2] = 1.4e-4
    ekf.x[3] = 1.5e-6
    for k in range(10):
        ekf.hold(k * DT, 0.001 * k)
    assert ekf.x[2] == 1.4e-4
    assert ekf.x[3] == 1.5e-6


# -- (i) observe_v0 ----------------------------------------------------------------------


@pytest.mark.parametrize("ratio", [1.0, 1.0 / 3.0, 10.0])
def test_observe_v0_pulls_in_proportion_to_the_variances(ratio: float) -> None:
    ekf = make_ekf()
    prior = ekf.x[2]
    var0 = ekf.p[2][2]
    assert var0 == pytest.approx(CFG.v0_sigma_m3**2)
    sigma = ratio * CFG.v0_sigma_m3
    obs = 1.5e-4
    others = (ekf.x[0], ekf.x[1], ekf.x[3])
    ekf.observe_v0(obs, sigma)
    gain = var0 / (var0 + sigma**2)  # 1/2, 9/10, 1/101
    assert ekf.x[2] == pytest.approx(prior + gain * (obs - prior), rel=1e-12)
    assert ekf.p[2][2] == pytest.approx(var0 * sigma**2 / (var0 + sigma**2), rel=1e-12)
    assert (ekf.x[0], ekf.x[1], ekf.x[3]) == others  # uncorrelated in the prior


def test_observe_v0_moves_correlated_components_through_the_covariance() -> None:
    rng = random.Random(7)
    ekf = make_ekf()
    for t, z, v_m in oscillating_truth(120.0):
        ekf.predict(v_m, DT)
        ekf.update(t, z + rng.gauss(0.0, NOISE))
    x = list(ekf.x)
    p = [list(row) for row in ekf.p]
    assert p[3][2] != 0.0
    sigma = 1e-6
    obs = x[2] + 3e-6
    ekf.observe_v0(obs, sigma)
    s = p[2][2] + sigma**2
    for i in range(4):
        assert ekf.x[i] == pytest.approx(x[i] + p[i][2] / s * (obs - x[2]), rel=1e-9, abs=1e-18)
    assert ekf.p[2][2] < p[2][2]
    check_covariance(ekf)


def test_an_estimate_left_without_readings_when_told_to_surface_is_invalid_at_once() -> None:
    """Pressure lost just as the ascent begins: the pilot coasts (the float is told to be
    at the surface, where eq. 18 does not hold). The estimate was updated under water,
    not pinned at the surface, and once stayed valid, frozen, for `max_prediction_s`
    while the float rose 0.8 m."""
    ekf = make_ekf()
    ekf.start_at(3.0)
    for _ in range(10):
        ekf.predict(0.0, 0.2)
        assert ekf.update(0.0, 3.0)
    assert ekf.valid
    ekf.coast(0.2)
    assert CFG.max_hold_s < 0.2
    assert not ekf.valid


def test_after_predicting_too_long_it_is_valid_again_only_after_regain_s_of_readings(
    holding: Holding,
) -> None:
    """One reading after a long blind spell fixes the depth, not the velocity: the
    estimate stays invalid until readings have come for `regain_s` (3 s), none more than
    1 s apart; a gap longer than that starts the count again. A short gap (under
    `max_prediction_s` and the sigma bound) never made it invalid, and costs nothing."""
    ekf = holding.ekf

    def blind(seconds: float) -> None:
        for _ in range(round(seconds / DT)):
            holding.t += DT
            ekf.predict(holding.v_m, DT)
            ekf.unobserved(DT)

    def readings_until_valid() -> int:
        for n in range(1, 1000):
            assert holding.feed(holding.reading())
            if ekf.valid:
                return n
        raise AssertionError("never valid")

    blind(1.0)
    assert ekf.valid
    assert readings_until_valid() == 1
    blind(25.0)
    assert not ekf.valid
    regain = round(CFG.regain_s / DT)
    assert readings_until_valid() == regain + 1  # the run starts at the first reading
    blind(25.0)
    for _ in range(8):
        assert holding.feed(holding.reading())
    blind(1.4)  # the run broken: it starts again
    assert not ekf.valid
    assert readings_until_valid() == regain + 1


def test_a_sensor_sampled_every_2_s_regains_validity() -> None:
    """Readings 2 s apart (`[pressure_sensor] period_s = 2`) are one run: a 1 s gap
    rule alone would never let the estimate be valid again after a blind spell."""
    ekf = make_ekf()
    ekf.start_at(5.0)
    ekf.x = [0.0, 5.0, 1e-5, 2e-6]
    v_m = ekf.equilibrium_volume(5.0)
    t = 0.0
    for _ in range(15):  # 30 s blind
        t += 2.0
        ekf.predict(v_m, 2.0)
        ekf.unobserved(2.0)
    assert not ekf.valid
    valid_after = None
    for n in range(1, 10):
        t += 2.0
        ekf.predict(v_m, 2.0)
        assert ekf.update(t, 5.0)
        if ekf.valid:
            valid_after = n
            break
    assert valid_after == 3  # the first reading starts the run; 4 s of them > 3 s


def test_a_rest_on_the_bottom_stays_valid_without_readings_a_surface_hold_does_not() -> None:
    """Resting on the bottom the held depth stands through missed readings for as long
    as the hold said (with 45 % of the readings lost, a hold valid 0.1 s sent the
    piston out at every gap); coasting, as on the way up, ages out at `max_hold_s`
    whatever the last hold said."""
    ekf = make_ekf()
    ekf.start_at(28.0)
    assert ekf.hold(0.0, 28.0, max_s=10.0)
    for _ in range(49):
        ekf.rest(0.2)
    assert ekf.valid  # 9.8 s
    ekf.rest(0.4)
    assert not ekf.valid
    assert ekf.hold(10.4, 28.0, max_s=10.0)
    ekf.coast(0.2)  # told to surface: no longer resting
    assert CFG.max_hold_s < 0.2
    assert not ekf.valid
    assert ekf.hold(10.6, 28.0)  # a surface hold: `max_hold_s`
    ekf.rest(0.2)
    assert not ekf.valid
