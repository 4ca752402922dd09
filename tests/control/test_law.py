"""The depth-control law (paper section 4.1): vector field, eq. 17 and the economical rate."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from seabotd.config import FloatConfig
from seabotd.control.law import (
    acceleration,
    beta_for,
    control_rate,
    economical_rate,
    output,
    vector_field,
)

FLT = FloatConfig()
A = FLT.a
B = FLT.b
CHI = 2.15e-6
ALPHA = 1.0
BETA = beta_for(0.04)

State = tuple[float, float, float]  # (dz, z, V_p)


def closed_loop(zbar: float, s: float, alpha: float, beta: float) -> Callable[[State], State]:
    """Eq. 12 with u of eq. 17 computed from the exact state and the true A, B, chi."""

    def rhs(x: State) -> State:
        dz, z, v_p = x
        ddz = -A * (v_p - CHI * z) - B * abs(dz) * dz
        u = control_rate(dz, z, v_p, CHI, zbar, alpha, beta, s, A, B)
        return ddz, dz, u

    return rhs


def rk4(rhs: Callable[[State], State], x: State, h: float) -> State:
    def add(p: State, k: State, c: float) -> State:
        return (p[0] + c * k[0], p[1] + c * k[1], p[2] + c * k[2])

    k1 = rhs(x)
    k2 = rhs(add(x, k1, h / 2))
    k3 = rhs(add(x, k2, h / 2))
    k4 = rhs(add(x, k3, h))
    return (
        x[0] + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
        x[1] + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
        x[2] + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]),
    )


# -- vector field (eq. 13) -----------------------------------------------------------------


def test_beta_for_gives_the_limit_velocity_as_the_field_maximum() -> None:
    assert beta_for(0.04) == pytest.approx(0.08 / math.pi)
    for v in (0.01, 0.04, 0.3):
        assert beta_for(v) * math.pi / 2 == pytest.approx(v)


def test_vector_field_signs() -> None:
    # z positive downward: above the set point the float must go down (dz > 0).
    assert vector_field(2.0, 5.0, ALPHA, BETA) > 0
    assert vector_field(8.0, 5.0, ALPHA, BETA) < 0
    assert vector_field(5.0, 5.0, ALPHA, BETA) == 0.0


def test_vector_field_values() -> None:
    assert vector_field(4.0, 5.0, 1.0, BETA) == pytest.approx(BETA * math.pi / 4)
    assert vector_field(3.0, 5.0, 2.0, BETA) == pytest.approx(BETA * math.pi / 4)
    assert vector_field(5.0, 3.0, 1.0, 0.1) == pytest.approx(-0.1 * math.atan(2.0))
    # Odd in the error.
    assert vector_field(5.0 + 0.7, 5.0, 1.0, BETA) == pytest.approx(
        -vector_field(5.0 - 0.7, 5.0, 1.0, BETA)
    )


def test_vector_field_limits_to_beta_pi_over_2() -> None:
    assert vector_field(-1e9, 0.0, ALPHA, BETA) == pytest.approx(BETA * math.pi / 2, rel=1e-8)
    assert vector_field(1e9, 0.0, ALPHA, BETA) == pytest.approx(-BETA * math.pi / 2, rel=1e-8)
    for z in (-50.0, -5.0, 0.0, 4.9, 10.0, 60.0):
        assert abs(vector_field(z, 5.0, ALPHA, BETA)) < 0.04


def test_output_is_zero_on_the_field() -> None:
    dz = vector_field(2.0, 5.0, ALPHA, BETA)
    assert output(dz, 2.0, 5.0, ALPHA, BETA) == 0.0
    assert output(dz + 0.01, 2.0, 5.0, ALPHA, BETA) == pytest.approx(0.01)


def test_acceleration_is_eq_7() -> None:
    assert acceleration(0.1, 10.0, 5e-5, CHI, A, B) == pytest.approx(
        -A * (5e-5 - CHI * 10.0) - B * 0.01
    )
    assert acceleration(-0.1, 10.0, CHI * 10.0, CHI, A, B) == pytest.approx(B * 0.01)


# -- eq. 17 --------------------------------------------------------------------------------


def test_control_rate_is_zero_at_rest_on_the_set_point() -> None:
    assert control_rate(0.0, 5.0, CHI * 5.0, CHI, 5.0, ALPHA, BETA, -1.0, A, B) == pytest.approx(
        0.0, abs=1e-18
    )


def test_control_rate_signs() -> None:
    # At rest and neutral above the set point: retract the piston to sink.
    assert control_rate(0.0, 2.0, CHI * 2.0, CHI, 5.0, ALPHA, BETA, -1.0, A, B) < 0
    # At rest and neutral below the set point: push the piston out to rise.
    assert control_rate(0.0, 8.0, CHI * 8.0, CHI, 5.0, ALPHA, BETA, -1.0, A, B) > 0


@pytest.mark.parametrize("s", [-1.0, -0.5])
@pytest.mark.parametrize(
    ("x0", "zbar"),
    [
        ((0.01, 2.0, CHI * 2.0 + 2e-6), 5.0),  # above the set point, slow, buoyant
        ((-0.02, 8.0, CHI * 8.0 - 1e-5), 5.0),  # below it, rising too fast (dz crosses 0)
        ((0.0, 10.0, CHI * 10.0), 10.0),  # at rest on it, neutral: y stays 0
    ],
)
def test_control_law_places_a_double_pole_on_y(x0: State, zbar: float, s: float) -> None:
    dz, z, v_p = x0
    y0 = output(dz, z, zbar, ALPHA, BETA)
    e = (zbar - z) / ALPHA
    dy0 = acceleration(dz, z, v_p, CHI, A, B) + (BETA / ALPHA) * dz / (1 + e * e)

    def expected(t: float) -> float:
        return (y0 + (dy0 - s * y0) * t) * math.exp(s * t)

    rhs = closed_loop(zbar, s, ALPHA, BETA)
    h = 2e-3
    checks = {0.5: 0.0, 1.0: 0.0, 2.0: 0.0, 5.0: 0.0, 10.0: 0.0}
    x = x0
    step = 0
    for t_check in sorted(checks):
        while step * h < t_check - h / 2:
            x = rk4(rhs, x, h)
            step += 1
        checks[t_check] = output(x[0], x[1], zbar, ALPHA, BETA)
    scale = max(abs(y0), abs(dy0), 1e-3)
    for t, y in checks.items():
        assert y == pytest.approx(expected(t), abs=1e-7 * scale), f"t = {t}"
    # The test is not vacuous: y really moved (or, on the set point, stayed at 0).
    if y0 != 0.0:
        assert abs(checks[1.0] - y0) > 1e-3 * abs(y0)


def test_y_is_not_on_the_double_pole_with_the_wrong_model() -> None:
    """The property test above can fail: a law using a wrong chi misses the double pole."""
    x: State = (0.01, 2.0, CHI * 2.0 + 2e-6)
    zbar, s = 5.0, -1.0
    y0 = output(x[0], x[1], zbar, ALPHA, BETA)
    e = (zbar - x[1]) / ALPHA
    dy0 = acceleration(x[0], x[1], x[2], CHI, A, B) + BETA * x[0] / (1 + e * e)

    def rhs(p: State) -> State:
        dz, z, v_p = p
        ddz = -A * (v_p - CHI * z) - B * abs(dz) * dz
        # The law believes chi = 0: its acceleration is wrong by A chi z.
        return ddz, dz, control_rate(dz, z, v_p, 0.0, zbar, ALPHA, BETA, s, A, B)

    for _ in range(round(5.0 / 2e-3)):
        x = rk4(rhs, x, 2e-3)
    y = output(x[0], x[1], zbar, ALPHA, BETA)
    assert abs(y - (y0 + (dy0 - s * y0) * 5.0) * math.exp(s * 5.0)) > 1e-4


@pytest.mark.parametrize(("z0", "zbar"), [(2.0, 5.0), (12.0, 5.0)])
def test_depth_converges_without_overshoot_from_the_field(z0: float, zbar: float) -> None:
    s = -1.0
    dz0 = vector_field(z0, zbar, ALPHA, BETA)
    e = (zbar - z0) / ALPHA
    # Choose V_p so that the float also accelerates along the field (y = y' = 0).
    ddz_on_field = -(BETA / ALPHA) * dz0 / (1 + e * e)
    v_p0 = CHI * z0 + (-ddz_on_field - B * abs(dz0) * dz0) / A
    x: State = (dz0, z0, v_p0)
    assert output(x[0], x[1], zbar, ALPHA, BETA) == 0.0
    assert acceleration(*x, CHI, A, B) == pytest.approx(ddz_on_field, rel=1e-9)

    rhs = closed_loop(zbar, s, ALPHA, BETA)
    h = 0.02
    direction = 1.0 if zbar > z0 else -1.0
    previous = z0
    for _ in range(round(400.0 / h)):
        x = rk4(rhs, x, h)
        # Monotone approach, never past the set point, never faster than the limit.
        assert direction * (x[1] - previous) >= -1e-12
        assert direction * (zbar - x[1]) >= 0.0
        assert abs(x[0]) <= 0.04 + 1e-9
        assert abs(output(x[0], x[1], zbar, ALPHA, BETA)) < 1e-9
        previous = x[1]
    assert x[1] == pytest.approx(zbar, abs=0.01)
    # The piston ends at the equilibrium volume of the set point.
    assert x[2] == pytest.approx(CHI * zbar, abs=5e-8)


# -- economical rate (section 5.1) ---------------------------------------------------------

BETAS = tuple(beta_for(0.03) + i * (beta_for(0.05) - beta_for(0.03)) / 4 for i in range(5))


def rates(dz: float, z: float, v_p: float, betas: tuple[float, ...]) -> list[float]:
    return [control_rate(dz, z, v_p, CHI, 5.0, ALPHA, b, -1.0, A, B) for b in betas]


def economical(dz: float, z: float, v_p: float, betas: tuple[float, ...]) -> float:
    return economical_rate(dz, z, v_p, CHI, 5.0, ALPHA, betas, -1.0, A, B)


@pytest.mark.parametrize("dz", [0.03, 0.035, 0.04])
def test_economical_rate_is_zero_when_u_changes_sign(dz: float) -> None:
    us = rates(dz, 2.0, CHI * 2.0, BETAS)
    assert min(us) < 0 < max(us)  # precondition of the case
    assert economical(dz, 2.0, CHI * 2.0, BETAS) == 0.0
    assert economical(dz, 2.0, CHI * 2.0, BETAS[::-1]) == 0.0


def test_economical_rate_is_zero_when_the_sign_change_is_between_the_ends() -> None:
    # Two betas only: the ends have opposite signs.
    betas = (BETAS[0], BETAS[-1])
    us = rates(0.035, 2.0, CHI * 2.0, betas)
    assert us[0] > 0 > us[1]
    assert economical(0.035, 2.0, CHI * 2.0, betas) == 0.0


@pytest.mark.parametrize(
    "state",
    [
        (0.025, 2.0, CHI * 2.0),  # every u negative
        (0.05, 4.0, CHI * 4.0),  # every u positive
        (0.0, 2.0, CHI * 2.0 - 3e-6),
    ],
)
def test_economical_rate_is_the_smallest_u_when_the_sign_holds(state: State) -> None:
    us = rates(*state, BETAS)
    assert all(u < 0 for u in us) or all(u > 0 for u in us)  # precondition of the case
    smallest = min(us, key=abs)
    assert smallest != 0.0
    assert economical(*state, BETAS) == smallest
    assert economical(*state, BETAS[::-1]) == smallest
    # Not simply the first or the last one.
    assert economical(*state, (BETAS[2],)) == us[2]


def test_economical_rate_picks_the_middle_when_it_is_the_smallest() -> None:
    betas = (BETAS[4], BETAS[0], BETAS[2])
    us = rates(0.05, 4.0, CHI * 4.0, betas)
    assert all(u > 0 for u in us)
    assert economical(0.05, 4.0, CHI * 4.0, betas) == min(us, key=abs)
    assert economical(0.05, 4.0, CHI * 4.0, betas) == us[0]
