"""Grasping and camera-centring control (eq 14)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from controller.decomposition import decode, shape_jacobian, shape_map
from controller.gains import SymmetricGain
from controller.grasping import (
    grasp_potential,
    grasp_stiffness,
    grasping_control,
    grasping_control_matrix,
)
from controller.kinematics import product_velocity
from tests.strategies import angles, configurations, lengths, positions, spd_gains, speeds

small = st.floats(-0.05, 0.05, allow_nan=False)
#: eq 14's weight on the second quotient component (1: as printed)
centrings = st.one_of(st.just(1.0), st.floats(0.2, 5.0))
#: the stiffened potential's beta (0: quadratic, as printed) and its length h_s, m
stiffenings = st.one_of(st.just(0.0), st.floats(0.01, 5.0))
stiff_lengths = st.floats(0.005, 0.2)


@given(spd_gains(), speeds, speeds)
def test_potential_is_positive_definite(K: SymmetricGain, h1: float, h2: float) -> None:
    squared = h1 * h1 + h2 * h2
    assume(squared == 0.0 or squared > 1e-300)  # a subnormal |h|^2 has lost the digits compared
    value = grasp_potential(h1, h2, K)
    # Bounded below by the smallest eigenvalue: zero only at h = 0.
    assert value >= 0.5 * K.min_eigenvalue() * (h1 * h1 + h2 * h2) * (1 - 1e-9)
    assert grasp_potential(0.0, 0.0, K) == 0.0


@given(spd_gains(), small, small, stiffenings, stiff_lengths)
def test_stiffened_potential_is_quadratic_near_zero_and_between_one_and_1_plus_beta_times_it(
    K: SymmetricGain, h1: float, h2: float, beta: float, hs: float
) -> None:
    """f(psi) with f' = 1 + beta psi / (psi + psi_s): psi <= f(psi) <= (1 + beta) psi, so
    positive definite; f'(0) = 1 (quadratic near h = 0, as eq 14 asks); the slope within [1,
    1 + beta], rising with |h| along a ray."""
    psi = grasp_potential(h1, h2, K)
    value = grasp_potential(h1, h2, K, beta, hs)
    assert psi * (1 - 1e-12) <= value <= (1 + beta) * psi * (1 + 1e-12) + 1e-300
    slopes = [grasp_stiffness(t * h1, t * h2, K, beta, hs) for t in (0.0, 0.25, 0.5, 1.0, 2.0)]
    assert slopes[0] == 1.0
    assert all(1.0 <= x <= 1.0 + beta for x in slopes)
    assert slopes == sorted(slopes)
    # quadratic near zero: at |h| a thousandth of h_s, f(psi) / psi - 1 is about beta psi /
    # (2 psi_s), at most beta (lambda_max / kbar) 1e-6 / 2
    size = math.hypot(h1, h2)
    assume(size > 1e-9)
    t = 1e-3 * hs / size
    quadratic = grasp_potential(t * h1, t * h2, K)
    near = grasp_potential(t * h1, t * h2, K, beta, hs)
    assert 0.0 <= near / quadratic - 1.0 <= beta * 1e-6 + 1e-9


@given(spd_gains(), small, small, st.floats(0.01, 5.0), stiff_lengths)
def test_stiffened_potential_gradient_is_its_slope_times_K_h(
    K: SymmetricGain, h1: float, h2: float, beta: float, hs: float
) -> None:
    """The gradient eq 14 uses, f'(psi) K h, is the potential's (central differences in h), so
    the closed loop keeps d phi_h / dt = -|uC|^2 (below)."""
    step = 1e-7

    def phi(x1: float, x2: float) -> float:
        return grasp_potential(x1, x2, K, beta, hs)

    numeric = [
        (phi(h1 + step, h2) - phi(h1 - step, h2)) / (2 * step),
        (phi(h1, h2 + step) - phi(h1, h2 - step)) / (2 * step),
    ]
    g = grasp_stiffness(h1, h2, K, beta, hs) * (K.matrix() @ np.array([h1, h2]))
    scale = max(K.k11, K.k22) * (1 + beta)
    np.testing.assert_allclose(numeric, g, rtol=1e-5, atol=1e-7 * scale)


def test_stiffened_slope_at_the_length_is_1_plus_half_beta_for_an_isotropic_gain() -> None:
    """For K = k I, psi / psi_s = |h|^2 / h_s^2: at |h| = h_s the slope is 1 + beta / 2, at
    |h| = 3 h_s 1 + 0.9 beta (worked by hand)."""
    K = SymmetricGain(10.0, 0.0, 10.0)
    assert math.isclose(grasp_stiffness(0.03, 0.04, K, 2.0, 0.05), 2.0, rel_tol=1e-12)
    assert math.isclose(grasp_stiffness(0.0, 0.15, K, 2.0, 0.05), 2.8, rel_tol=1e-12)
    assert grasp_stiffness(0.0, 0.15, K, 0.0, 0.05) == 1.0


@given(configurations, spd_gains(), lengths, centrings, stiffenings, stiff_lengths)
def test_closed_form_matches_eq_14_as_written(
    q: tuple[float, ...], K: SymmetricGain, L: float, gamma: float, beta: float, hs: float
) -> None:
    np.testing.assert_allclose(
        grasping_control(q, K, L, gamma, beta, hs),
        grasping_control_matrix(np.array(q), K, L, gamma, beta, hs),
        rtol=1e-12,
        atol=1e-12,
    )


@given(configurations, spd_gains(), lengths, speeds, speeds, centrings, stiffenings, stiff_lengths)
def test_potential_decreases_at_rate_uC_squared_whatever_uL(
    q: tuple[float, ...],
    K: SymmetricGain,
    L: float,
    uL1: float,
    uL2: float,
    gamma: float,
    beta: float,
    hs: float,
) -> None:
    """d phi_h / dt = -(uC1^2 + uC2^2 / gamma) whatever the locked command: |uC|^2 as printed
    (gamma = 1), and negative definite in uC for every weight gamma > 0, the quadratic
    potential's or the stiffened one's (beta > 0)."""
    qa = np.array(q)
    uC = grasping_control(q, K, L, gamma, beta, hs)
    a = q[2] - q[5]
    u = decode(uL1, uL2, uC[0], uC[1], math.cos(a), math.sin(a), L)
    qdot = product_velocity(qa, np.array(u))
    # Chain rule with the analytic gradient ...
    h = shape_map(q, L)
    grad = grasp_stiffness(*h, K, beta, hs) * (K.matrix() @ np.array(h))
    rate = float(grad @ shape_jacobian(qa, L) @ qdot)
    expected = -(uC[0] ** 2 + uC[1] ** 2 / gamma)
    assert math.isclose(rate, expected, rel_tol=1e-9, abs_tol=1e-9)
    # ... and by differentiating phi_h(q(t)) numerically along qdot, over a step of 1e-6 in q
    # (h is not linear in phi2: a fixed step in t leaves a truncation error that grows with qdot)
    eps = 1e-6 / max(1.0, float(np.linalg.norm(qdot)))

    def phi(x: np.ndarray) -> float:
        return grasp_potential(*shape_map(x, L), K, beta, hs)

    numeric = (phi(qa + eps * qdot) - phi(qa - eps * qdot)) / (2 * eps)
    assert math.isclose(numeric, expected, rel_tol=1e-5, abs_tol=1e-5)


@given(configurations, spd_gains(), lengths)
def test_no_grasp_error_no_grasp_command(q: tuple[float, ...], K: SymmetricGain, L: float) -> None:
    x2, y2, p2 = q[3], q[4], q[5]
    on_shape = (x2 + L * math.cos(p2), y2 + L * math.sin(p2), q[2], x2, y2, p2)
    assert np.allclose(grasping_control(on_shape, K, L), 0.0, atol=1e-9)


@given(configurations, spd_gains(1.0, 20.0), lengths, speeds, speeds, stiffenings)
def test_potential_decrease_along_a_continuous_trajectory(
    q: tuple[float, ...], K: SymmetricGain, L: float, uL1: float, uL2: float, beta: float
) -> None:
    """phi_h(t) - phi_h(0) = -int |uC|^2 dt along qdot = D_A decode(uL, uC(q)), integrated
    finely with RK4 (continuous time, no zero-order hold), for a constant locked command."""
    x2, y2, p2 = q[3], q[4], q[5]
    start = np.array(
        [x2 + L * math.cos(p2) + 0.01, y2 + L * math.sin(p2) - 0.005, q[2], x2, y2, p2]
    )

    def rates(s: np.ndarray) -> tuple[np.ndarray, float]:
        uC = grasping_control(s, K, L, 1.0, beta, 0.01)
        a = s[2] - s[5]
        u = decode(uL1, uL2, uC[0], uC[1], math.cos(a), math.sin(a), L)
        return product_velocity(s, np.array(u)), uC[0] ** 2 + uC[1] ** 2

    def phi(s: np.ndarray) -> float:
        return grasp_potential(*shape_map(s, L), K, beta, 0.01)

    s = start
    h = 2e-4 / (1 + beta)  # the stiffened loop is up to 1 + beta times faster
    integral = 0.0
    for _ in range(1000):  # 0.2 s (as printed)
        k1, p1 = rates(s)
        k2, p2_ = rates(s + 0.5 * h * k1)
        k3, p3 = rates(s + 0.5 * h * k2)
        k4, p4 = rates(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        integral += h / 6 * (p1 + 2 * p2_ + 2 * p3 + p4)
    assert phi(s) <= phi(start)
    assert math.isclose(phi(s) - phi(start), -integral, rel_tol=1e-5, abs_tol=1e-10)


@given(positions, positions, angles, st.floats(0.5, 50.0), lengths, small, small, centrings)
def test_aligned_robots_close_the_distance_at_4k_and_centre_the_camera_at_k_L4(
    x2: float, y2: float, p: float, k: float, L: float, along: float, across: float, gamma: float
) -> None:
    """With K = k I and both robots on one heading (a = 0), eq 14 closes the shape error
    along the camera robot's heading (the distance) at rate 4k and across it (the camera's
    centring) at gamma k L^4: dh/dt = J q_dot = -J D_c diag(1, gamma) D_c^T J^T K h, exactly,
    for any h (benchmarks/grasp_gain.py prints both rates for a up to 1.2 rad)."""
    e = np.array([math.cos(p), math.sin(p)])
    n = np.array([-math.sin(p), math.cos(p)])
    h = along * e + across * n
    q = (x2 + L * e[0] + h[0], y2 + L * e[1] + h[1], p, x2, y2, p)
    K = SymmetricGain(k, 0.0, k)
    uC = grasping_control(q, K, L, gamma)
    u = decode(0.0, 0.0, uC[0], uC[1], 1.0, 0.0, L)
    hdot = shape_jacobian(np.array(q), L) @ product_velocity(np.array(q), np.array(u))
    # relative to the error, plus the round-off of building q from positions up to 10 m: h
    # carries a few ulps of 10 m (1e-14 m), which the fastest of the two rates multiplies
    rate = k * max(4.0, gamma * L**4)
    bound = 1e-9 * k * max(1.0, gamma) * (abs(along) + abs(across)) + 1e-13 * rate
    assert abs(float(hdot @ e) + 4.0 * k * along) <= bound
    assert abs(float(hdot @ n) + gamma * k * L**4 * across) <= bound
