"""The EKF's evolution matrix A_k against finite differences of its transition f."""

from __future__ import annotations

import numpy as np
import pytest

from seabotd.config import FloatConfig
from seabotd.estimation.ekf import jacobian, transition

A = FloatConfig().a
B = FloatConfig().b
# Perturbation per component of x = (dz, z, V0, chi), about 1e-6 of each one's typical
# magnitude (0.1 m/s, 1 m, 1e-4 m3, 1e-6 m2). |dz| dz is not twice differentiable at
# dz = 0, where the central difference is off by B dt h: h must stay small there.
STEPS = np.array([1e-7, 1e-6, 1e-10, 1e-12])

STATES = [
    # (dz, z, V0, chi), V_m
    ((0.0, 0.0, 1.1e-4, 0.9e-6), -1.1e-4),
    ((0.03, 5.0, 1.5e-4, 2.0e-6), -1.4e-4),
    ((-0.05, 12.0, 1.2e-4, 2.15e-6), -9.0e-5),
    ((-0.2, 25.0, 1.0e-4, -1.0e-6), 2.0e-5),
    ((0.25, 48.0, 0.5e-4, 3.0e-6), 1.0e-4),
]


def finite_difference(x: np.ndarray, v_m: float, dt: float) -> np.ndarray:
    jac = np.zeros((4, 4))
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = STEPS[j]
        plus = np.asarray(transition(x + dx, v_m, dt, A, B))
        minus = np.asarray(transition(x - dx, v_m, dt, A, B))
        jac[:, j] = (plus - minus) / (2 * STEPS[j])
    return jac


def test_transition_is_one_euler_step_of_eq_18() -> None:
    x = np.array([0.1, 10.0, 1.2e-4, 2e-6])
    v_m = -1e-4
    dt = 0.2
    ddz = -A * (v_m + 1.2e-4 - 2e-6 * 10.0) - B * 0.1 * 0.1
    np.testing.assert_allclose(
        transition(x, v_m, dt, A, B), [0.1 + dt * ddz, 10.0 + dt * 0.1, 1.2e-4, 2e-6], rtol=1e-14
    )


def test_transition_drag_opposes_negative_velocity() -> None:
    x = np.array([-0.1, 10.0, 0.0, 0.0])
    out = transition(x, 0.0, 1.0, A, B)
    assert out[0] == pytest.approx(-0.1 + B * 0.01)


@pytest.mark.parametrize(("x", "v_m"), STATES)
@pytest.mark.parametrize("dt", [0.05, 0.2, 1.0])
def test_jacobian_matches_central_differences(
    x: tuple[float, float, float, float], v_m: float, dt: float
) -> None:
    state = np.array(x)
    analytic = np.asarray(jacobian(state, v_m, dt, A, B))
    numeric = finite_difference(state, v_m, dt)
    assert analytic.shape == (4, 4)
    for i in range(4):
        for j in range(4):
            assert analytic[i, j] == pytest.approx(numeric[i, j], rel=1e-6, abs=1e-9), (i, j)


def test_jacobian_structure_of_section_4_2() -> None:
    dz, z, chi, dt = -0.05, 12.0, 2.15e-6, 0.2
    jac = np.asarray(jacobian(np.array([dz, z, 1e-4, chi]), -9e-5, dt, A, B))
    expected = np.eye(4) + dt * np.array(
        [
            [-2 * B * abs(dz), A * chi, -A, A * z],
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0],
        ]
    )
    np.testing.assert_allclose(jac, expected, rtol=1e-14, atol=0.0)


def test_jacobian_does_not_depend_on_v0_or_the_input() -> None:
    x = np.array([0.03, 5.0, 1.5e-4, 2e-6])
    base = np.asarray(jacobian(x, -1.4e-4, 0.2, A, B))
    other = np.asarray(jacobian(np.array([0.03, 5.0, 0.0, 2e-6]), 5e-5, 0.2, A, B))
    np.testing.assert_array_equal(base, other)
