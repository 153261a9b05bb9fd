"""Command mapping and tracking control (eqs 15-20)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from controller.gains import SymmetricGain
from controller.tracking import (
    command_from_master,
    coupling_matrix,
    tracked_velocities,
    tracking_control,
    tracking_errors,
)
from tests.strategies import angles, lengths, master, rates, scalings, spd_gains, speeds


@given(master, master, scalings, scalings)
def test_command_mapping_eq_15(xh: float, yh: float, eta1: float, eta2: float) -> None:
    vd, wd = command_from_master(xh, yh, eta1, eta2)
    assert vd == eta1 * yh
    assert wd == eta2 * xh
    if xh > 0:
        assert wd > 0  # handle to the left turns the view left


@given(speeds, angles, lengths)
def test_coupling_matrix_determinant(u1L: float, a: float, L: float) -> None:
    P = coupling_matrix(u1L, math.cos(a), math.sin(a), L)
    assert math.isclose(np.linalg.det(P), u1L / L, rel_tol=1e-9, abs_tol=1e-15)


def _errors(u1L: float, a: float, vd: float, wd: float, L: float) -> np.ndarray:
    return np.array(tracking_errors(u1L, math.cos(a), math.sin(a), vd, wd, L))


@given(speeds, angles, angles, lengths, rates, speeds, rates, speeds, rates, spd_gains())
def test_lyapunov_derivative_with_feedforward(
    u1L: float,
    phi1: float,
    phi2: float,
    L: float,
    phi2_rate: float,
    vd: float,
    wd: float,
    vd_rate: float,
    wd_rate: float,
    lam: SymmetricGain,
) -> None:
    assume(abs(u1L) > 0.05)
    a = phi1 - phi2
    e = _errors(u1L, a, vd, wd, L)
    u1L_rate, u2L = tracking_control(
        u1L, math.cos(a), math.sin(a), phi2_rate, e[0], e[1], vd_rate, wd_rate, lam, L
    )
    # Differentiate e(t) numerically along the closed loop: u1L moves at u1L_rate,
    # phi1 at u2L (phi1' = u2L, eq 12), phi2 at phi2_rate and the command at its rates, over a
    # step of 1e-6 in the fastest of them (eq 20's u2L ~ 1/u1L reaches hundreds of rad/s, and e
    # is not linear in a: a fixed step in t leaves a truncation error that grows with it).
    fastest = max(abs(u1L_rate), abs(u2L - phi2_rate), abs(vd_rate), abs(wd_rate), 1.0)
    h = 1e-6 / fastest

    def e_at(t: float) -> np.ndarray:
        return _errors(
            u1L + t * u1L_rate,
            a + t * (u2L - phi2_rate),
            vd + t * vd_rate,
            wd + t * wd_rate,
            L,
        )

    e_dot = (e_at(h) - e_at(-h)) / (2 * h)
    np.testing.assert_allclose(e_dot, -lam.matrix() @ e, rtol=1e-5, atol=1e-5)
    V_dot = float(e @ e_dot)
    assert math.isclose(V_dot, -float(e @ lam.matrix() @ e), rel_tol=1e-4, abs_tol=1e-5)


@given(speeds, angles, lengths, rates, speeds, rates, speeds, rates, spd_gains())
def test_closed_form_matches_solving_eq_20(
    u1L: float,
    a: float,
    L: float,
    phi2_rate: float,
    ev: float,
    ew: float,
    vd_rate: float,
    wd_rate: float,
    lam: SymmetricGain,
) -> None:
    assume(abs(u1L) > 1e-3)
    ca, sa = math.cos(a), math.sin(a)
    P = coupling_matrix(u1L, ca, sa, L)
    drift = np.array([sa * phi2_rate * u1L, -ca * phi2_rate * u1L / L])
    rhs = np.array([vd_rate, wd_rate]) - drift - lam.matrix() @ np.array([ev, ew])
    np.testing.assert_allclose(
        tracking_control(u1L, ca, sa, phi2_rate, ev, ew, vd_rate, wd_rate, lam, L),
        np.linalg.solve(P, rhs),
        rtol=1e-8,
        atol=1e-8,
    )


def test_tracking_control_refuses_zero_speed() -> None:
    with pytest.raises(ValueError, match="bootstrap"):
        tracking_control(0.0, 1.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, SymmetricGain(1.0, 0.0, 1.0), 0.5)


@given(speeds, angles, lengths)
def test_tracked_velocities_are_the_camera_robot_motion(u1L: float, a: float, L: float) -> None:
    v2, w2 = tracked_velocities(u1L, math.cos(a), math.sin(a), L)
    # With h = 0 the camera robot moves on a circle about the ICR with |v2| <= |u1L|.
    assert abs(v2) <= abs(u1L) + 1e-15
    assert math.isclose(v2**2 + (L * w2) ** 2, u1L**2, rel_tol=1e-12, abs_tol=1e-15)


@given(st.floats(1e-3, 1.0), st.floats(-1.4, 1.4))
def test_singular_configurations_stay_finite(u1L: float, a: float) -> None:
    lam = SymmetricGain(5.0, 0.0, 5.0)
    for angle in (0.0, math.pi / 2, -math.pi / 2, a):
        out = tracking_control(
            u1L, math.cos(angle), math.sin(angle), 0.3, 0.1, -0.2, 0.5, 0.5, lam, 0.575
        )
        assert all(math.isfinite(v) for v in out)
