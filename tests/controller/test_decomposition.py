"""Grasp shape map and the nonholonomic passive decomposition (eqs 4-13)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from controller.decomposition import (
    decode,
    decode_matrix,
    decomposition_matrix,
    locked_distribution,
    normal_distribution,
    quotient_distribution,
    shape_distribution,
    shape_jacobian,
    shape_map,
    tangential_distribution,
)
from controller.kinematics import constraint_matrix, unconstrained_distribution
from tests.strategies import angles, configurations, lengths, positions, speeds


def _numeric_jacobian(q: np.ndarray, L: float) -> np.ndarray:
    eps = 1e-6
    cols = []
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        cols.append((np.array(shape_map(q + dq, L)) - np.array(shape_map(q - dq, L))) / (2 * eps))
    return np.array(cols).T


@given(configurations, lengths)
def test_jacobian_is_the_derivative_of_h(q: tuple[float, ...], L: float) -> None:
    qa = np.array(q)
    np.testing.assert_allclose(shape_jacobian(qa, L), _numeric_jacobian(qa, L), atol=1e-8)


@given(configurations, lengths)
def test_tangential_and_normal_distributions(q: tuple[float, ...], L: float) -> None:
    qa = np.array(q)
    T = tangential_distribution(qa, L)
    N = normal_distribution(qa, L)
    np.testing.assert_allclose(shape_jacobian(qa, L) @ T, 0.0, atol=1e-14)  # null space of dh/dq
    assert np.linalg.matrix_rank(T) == 4
    np.testing.assert_allclose(T.T @ N, 0.0, atol=1e-14)  # orthogonal complement
    assert np.linalg.matrix_rank(np.hstack([T, N])) == 6


@given(configurations, lengths)
def test_locked_distribution_keeps_h_and_respects_no_slip(q: tuple[float, ...], L: float) -> None:
    qa = np.array(q)
    Lk = locked_distribution(qa, L)
    np.testing.assert_allclose(constraint_matrix(qa) @ Lk, 0.0, atol=1e-14)  # inside D_A
    np.testing.assert_allclose(shape_jacobian(qa, L) @ Lk, 0.0, atol=1e-14)  # inside Delta_T
    assert np.linalg.matrix_rank(Lk) == 2


@given(configurations, lengths, speeds, speeds)
def test_locked_motion_keeps_h_along_a_real_trajectory(
    q: tuple[float, ...], L: float, u1: float, u2: float
) -> None:
    # Follow qdot = (D_A cap Delta_T) uL with a fine RK4: h stays constant to integration accuracy.
    qa = np.array(q)
    h0 = np.array(shape_map(qa, L))

    def f(s: np.ndarray) -> np.ndarray:
        return np.asarray(locked_distribution(s, L) @ np.array([u1, u2]))

    h = 1e-3
    for _ in range(500):
        k1 = f(qa)
        k2 = f(qa + 0.5 * h * k1)
        k3 = f(qa + 0.5 * h * k2)
        k4 = f(qa + h * k3)
        qa = qa + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(shape_map(qa, L), h0, atol=1e-9)


@given(configurations, lengths)
def test_quotient_is_the_orthogonal_complement_of_locked_inside_D_A(
    q: tuple[float, ...], L: float
) -> None:
    qa = np.array(q)
    Dc = quotient_distribution(qa, L)
    np.testing.assert_allclose(constraint_matrix(qa) @ Dc, 0.0, atol=1e-14)
    np.testing.assert_allclose(locked_distribution(qa, L).T @ Dc, 0.0, atol=1e-14)
    assert np.linalg.matrix_rank(Dc) == 2


@given(configurations, lengths)
def test_quotient_is_in_neither_tangential_nor_normal(q: tuple[float, ...], L: float) -> None:
    qa = np.array(q)
    Dc = quotient_distribution(qa, L)
    # Every column changes h (not tangential) ...
    assert np.linalg.norm(shape_jacobian(qa, L) @ Dc[:, 0]) > 1e-6
    assert np.linalg.norm(shape_jacobian(qa, L) @ Dc[:, 1]) > 1e-6
    # ... and neither column is purely normal (it has a tangential component).
    T = tangential_distribution(qa, L)
    assert np.linalg.norm(T.T @ Dc[:, 0]) > 1e-6 or np.linalg.norm(T.T @ Dc[:, 1]) > 1e-6


@given(positions, positions, angles, positions, positions, lengths)
def test_shape_distribution_exists_only_when_headings_agree(
    x1: float, y1: float, phi: float, x2: float, y2: float, L: float
) -> None:
    aligned = np.array([x1, y1, phi, x2, y2, phi])
    S = shape_distribution(aligned, L)
    assert S.shape == (6, 1)
    np.testing.assert_allclose(constraint_matrix(aligned) @ S, 0.0, atol=1e-14)  # in D_A
    np.testing.assert_allclose(tangential_distribution(aligned, L).T @ S, 0.0, atol=1e-14)  # normal
    # The seed: the first column of Dc subsumes it at phi1 = phi2.
    np.testing.assert_allclose(quotient_distribution(aligned, L)[:, :1], S, atol=1e-15)
    skew = np.array([x1, y1, phi + 0.3, x2, y2, phi])
    assert shape_distribution(skew, L).shape == (6, 0)


@given(configurations, lengths)
def test_decomposition_matrix_has_full_rank_everywhere(q: tuple[float, ...], L: float) -> None:
    qa = np.array(q)
    S = decomposition_matrix(qa, L)
    assert np.linalg.matrix_rank(S) == 4
    a = q[2] - q[5]
    det = 2 * L * math.cos(a) ** 2 + L * math.sin(a) ** 2 + math.sin(a) ** 2 / L
    M = unconstrained_distribution(qa).T @ S
    assert math.isclose(np.linalg.det(M), det, rel_tol=1e-9)
    assert det >= min(L, 2 * L) > 0


@given(configurations, lengths, st.tuples(speeds, speeds, speeds, speeds))
def test_decoding_reproduces_qdot_exactly(
    q: tuple[float, ...], L: float, w: tuple[float, ...]
) -> None:
    qa = np.array(q)
    a = q[2] - q[5]
    u = decode(w[0], w[1], w[2], w[3], math.cos(a), math.sin(a), L)
    qdot_decoded = unconstrained_distribution(qa) @ np.array(u)
    qdot_decomposed = decomposition_matrix(qa, L) @ np.array(w)
    np.testing.assert_allclose(qdot_decoded, qdot_decomposed, atol=1e-12)
    np.testing.assert_allclose(decode_matrix(qa, L) @ np.array(w), u, atol=1e-12)


@given(configurations, lengths, speeds, speeds)
def test_grasp_control_does_not_move_the_locked_system(
    q: tuple[float, ...], L: float, c1: float, c2: float
) -> None:
    # (D_A cap Delta_T)^T Dc uC = 0: the grasping control never disturbs the teleoperation part.
    qa = np.array(q)
    np.testing.assert_allclose(
        locked_distribution(qa, L).T @ quotient_distribution(qa, L) @ np.array([c1, c2]),
        0.0,
        atol=1e-13,
    )
