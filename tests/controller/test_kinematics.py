"""Product-system kinematics (eqs 1-3) and the exact arc step."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from controller.kinematics import (
    constraint_matrix,
    product_step,
    product_velocity,
    unconstrained_distribution,
    unicycle_step,
    wrap_angle,
)
from tests.strategies import angles, configurations, positions, rates, speeds


@given(configurations)
def test_unconstrained_distribution_spans_the_null_space_of_the_constraint(
    q: tuple[float, ...],
) -> None:
    qa = np.array(q)
    D = unconstrained_distribution(qa)
    A = constraint_matrix(qa)
    np.testing.assert_allclose(A @ D, 0.0, atol=1e-15)
    # D has orthonormal columns and A full row rank: together they span R^6.
    np.testing.assert_allclose(D.T @ D, np.eye(4), atol=1e-15)
    assert np.linalg.matrix_rank(np.hstack([D, A.T])) == 6


def _rk4_unicycle(
    x: float, y: float, phi: float, v: float, w: float, dt: float, n: int
) -> np.ndarray:
    """Independent fine Runge-Kutta integration of the unicycle ODE."""

    def f(s: np.ndarray) -> np.ndarray:
        return np.array([v * math.cos(s[2]), v * math.sin(s[2]), w])

    s = np.array([x, y, phi])
    h = dt / n
    for _ in range(n):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        s = s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


@given(positions, positions, angles, speeds, rates, st.floats(1e-4, 0.5))
def test_arc_step_matches_fine_ode_integration(
    x: float, y: float, phi: float, v: float, w: float, dt: float
) -> None:
    exact = np.array(unicycle_step(x, y, phi, v, w, dt))
    np.testing.assert_allclose(exact, _rk4_unicycle(x, y, phi, v, w, dt, 200), atol=1e-11)


@given(positions, positions, angles, speeds, rates, st.floats(1e-4, 0.5), st.floats(1e-4, 0.5))
def test_arc_steps_compose_like_the_flow(
    x: float, y: float, phi: float, v: float, w: float, t1: float, t2: float
) -> None:
    # The exact flow of a time-invariant ODE satisfies F(t2) o F(t1) = F(t1 + t2); Euler does not.
    two = unicycle_step(*unicycle_step(x, y, phi, v, w, t1), v, w, t2)
    one = unicycle_step(x, y, phi, v, w, t1 + t2)
    np.testing.assert_allclose(two, one, atol=1e-12)


@given(angles, speeds)
def test_arc_step_is_continuous_through_straight_motion(phi: float, v: float) -> None:
    straight = unicycle_step(0.0, 0.0, phi, v, 0.0, 0.1)
    assert straight[:2] == (0.1 * v * math.cos(phi), 0.1 * v * math.sin(phi))
    for w in (1e-12, 1e-6, 1.999e-3, 2.001e-3):  # both sides of the series switch at |w dt/2|=1e-4
        bent = unicycle_step(0.0, 0.0, phi, v, w, 0.1)
        ref = _rk4_unicycle(0.0, 0.0, phi, v, w, 0.1, 50)
        np.testing.assert_allclose(bent, ref, atol=1e-15)


@given(configurations, st.tuples(speeds, rates, speeds, rates))
def test_product_step_velocity_is_eq_3(q: tuple[float, ...], u: tuple[float, ...]) -> None:
    dt = 1e-6
    after: np.ndarray = np.array(product_step(q, u, dt))  # type: ignore[arg-type]
    before: np.ndarray = np.array(product_step(q, u, -dt))  # type: ignore[arg-type]
    np.testing.assert_allclose(
        (after - before) / (2 * dt), product_velocity(np.array(q), np.array(u)), atol=1e-6
    )


@given(st.floats(-100.0, 100.0))
def test_wrap_angle_range_and_equivalence(angle: float) -> None:
    wrapped = wrap_angle(angle)
    assert -math.pi <= wrapped < math.pi
    assert math.isclose(math.cos(wrapped), math.cos(angle), abs_tol=1e-12)
    assert math.isclose(math.sin(wrapped), math.sin(angle), abs_tol=1e-12)
