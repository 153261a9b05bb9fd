"""Feasible set, mismatch and haptic cue (eqs 21-24)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st

from controller.feedback import (
    feasible_component,
    feasible_coordinates,
    feasible_direction,
    haptic_cue,
    mismatch,
)
from controller.tracking import command_from_master, tracking_errors
from tests.strategies import angles, lengths, master, scalings, speeds


@given(speeds, speeds, angles, lengths)
def test_eq_21_is_orthogonal_and_eq_22_is_the_orthogonal_projection(
    vd: float, wd: float, a: float, L: float
) -> None:
    ca, sa = math.cos(a), math.sin(a)
    ubar, xi = feasible_coordinates(vd, wd, ca, sa, L)
    assert math.isclose(ubar**2 + xi**2, vd**2 + (L * wd) ** 2, rel_tol=1e-9, abs_tol=1e-15)
    assert ubar == feasible_component(vd, wd, ca, sa, L)
    z = np.array([vd, L * wd])
    line = np.array([ca, sa])
    # Projection residual is orthogonal to the feasible line ...
    assert abs(float((z - ubar * line) @ line)) < 1e-12
    # ... and ubar minimises the distance (independent least-squares solve).
    best = np.linalg.lstsq(line[:, None], z, rcond=None)[0][0]
    assert math.isclose(ubar, best, rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(
        abs(xi), float(np.linalg.norm(z - ubar * line)), rel_tol=1e-9, abs_tol=1e-12
    )


@given(angles, scalings, scalings, lengths)
def test_feasible_direction_is_unit_and_spans_the_mapped_feasible_set(
    a: float, eta1: float, eta2: float, L: float
) -> None:
    ca, sa = math.cos(a), math.sin(a)
    fx, fy = feasible_direction(ca, sa, eta1, eta2, L)
    assert math.isclose(math.hypot(fx, fy), 1.0, rel_tol=1e-14)
    # A feasible command (cos a, sin a / L) u, mapped back through eq 15, lies on span(e_f).
    for u in (-0.7, 0.2, 1.0):
        vd, wd = ca * u, sa * u / L
        xh, yh = wd / eta2, vd / eta1
        assert abs(fx * yh - fy * xh) < 1e-12
        assert np.allclose(mismatch(xh, yh, fx, fy), 0.0, atol=1e-12)
        # and it maps forward to the same command.
        assert np.allclose(command_from_master(xh, yh, eta1, eta2), (vd, wd), atol=1e-12)


@given(angles, scalings, scalings, lengths, master, master)
def test_mismatch_is_orthogonal_and_is_the_distance_to_the_line(
    a: float, eta1: float, eta2: float, L: float, xh: float, yh: float
) -> None:
    fx, fy = feasible_direction(math.cos(a), math.sin(a), eta1, eta2, L)
    d = np.array(mismatch(xh, yh, fx, fy))
    assert abs(float(d @ np.array([fx, fy]))) < 1e-12
    x = np.array([xh, yh])
    t = np.linalg.lstsq(np.array([[fx], [fy]]), x, rcond=None)[0][0]
    assert math.isclose(
        float(np.linalg.norm(d)), float(np.linalg.norm(x - t * np.array([fx, fy]))), abs_tol=1e-12
    )
    # d vanishes exactly when the command is feasible: feasibility means xh * fy = yh * fx.
    assert (np.linalg.norm(d) < 1e-9) == (abs(xh * fy - yh * fx) < 1e-9)


def test_seed_printed_normalisation_is_not_unit() -> None:
    # The seed's e_f divides by sqrt(eta1^2 + L^2 eta2^2); with eta1 != L eta2 that is not unit.
    eta1, eta2, L, a = 4.0, 12.0, 0.575, 0.3
    printed = np.array([eta1 * math.sin(a), L * eta2 * math.cos(a)]) / math.hypot(eta1, L * eta2)
    assert abs(np.linalg.norm(printed) - 1.0) > 0.05
    assert math.isclose(
        math.hypot(*feasible_direction(math.cos(a), math.sin(a), eta1, eta2, L)), 1.0
    )


@given(master, master, st.floats(0.0, 200.0), st.floats(0.1, 20.0))
@example(3.454369376199341e-161, 3.454369376199341e-161, 3.0, 1.0)  # found by CI: underflow
@example(4.0474973031562156e-57, 4.0474973031562156e-57, 8.693587505994412e-265, 1.0)  # subnormal
def test_haptic_cue_pushes_towards_the_line_within_the_force_limit(
    d1: float, d2: float, kh: float, limit: float
) -> None:
    f = np.array(haptic_cue(d1, d2, kh, limit))
    norm = math.hypot(*f)  # np.linalg.norm squares without scaling: underflows near 1e-160
    assert norm <= limit * (1 + 1e-12)
    assert math.isclose(norm, min(kh * math.hypot(d1, d2), limit), rel_tol=1e-9, abs_tol=1e-12)
    if norm > 1e-300:
        # normalise each vector before the dot product: products of tiny numbers underflow
        # (hypothesis found d ~ 1e-161). A force in the subnormal range (below 2.2e-308; found:
        # kh d ~ 3e-321) carries only a few significant bits, so its direction is not checked;
        # above 1e-300 a component's absolute error (at most 5e-324) turns it by < 1e-23.
        cos = float((f / norm) @ (np.array([d1, d2]) / math.hypot(d1, d2)))
        assert math.isclose(cos, -1.0, abs_tol=1e-9)  # exactly opposite d


def test_haptic_cue_is_eq_24_below_the_limit() -> None:
    assert haptic_cue(0.01, -0.02, 52.0, 12.0) == (-0.52, 1.04)


@given(angles, scalings, scalings, lengths, speeds, master, master)
def test_the_tracking_error_across_the_feasible_line_is_the_mismatch(
    a: float, eta1: float, eta2: float, L: float, u1L: float, xh: float, yh: float
) -> None:
    # eq 18's errors in the command space of eq 15, E = (ew / eta2, ev / eta1), are the feasible
    # point less the command: across the line they are -d, so ||d|| <= |E| (what
    # study.analysis.fidelity.mismatch_share relies on), and the rest is along e_f.
    ca, sa = math.cos(a), math.sin(a)
    fx, fy = feasible_direction(ca, sa, eta1, eta2, L)
    d = np.array(mismatch(xh, yh, fx, fy))
    vd, wd = command_from_master(xh, yh, eta1, eta2)
    ev, ew = tracking_errors(u1L, ca, sa, vd, wd, L)
    e = np.array([ew / eta2, ev / eta1])
    scale = 1.0 + float(np.abs(e).max() + np.abs(d).max())
    assert abs(float((e + d) @ np.array([-fy, fx]))) < 1e-12 * scale  # E + d lies along e_f
    assert float(np.linalg.norm(d)) <= float(np.linalg.norm(e)) + 1e-12 * scale
    along = float(e @ np.array([fx, fy]))
    assert math.isclose(
        float(e @ e), along**2 + float(d @ d), rel_tol=1e-9, abs_tol=1e-15 * scale**2
    )
