"""Table 1/2 metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given

from controller.feedback import feasible_direction, mismatch
from controller.metrics import grasp_distance_error, max_abs, mismatch_norm, rms, trial_metrics
from tests.strategies import angles, lengths, master, scalings


def test_grasp_distance_error_by_hand() -> None:
    # 3-4-5 triangle: distance 0.5 m, L = 0.575 m -> eL = -0.075 m.
    eL = grasp_distance_error([0.3, 0.575], [0.4, 0.0], [0.0, 0.0], [0.0, 0.0], 0.575)
    np.testing.assert_allclose(eL, [-0.075, 0.0], atol=1e-15)


def test_rms_and_max_by_hand() -> None:
    x = [3.0, -4.0]
    assert rms(x) == math.sqrt(12.5)
    assert max_abs(x) == 4.0
    assert math.isnan(rms([]))
    assert math.isnan(max_abs([]))
    m = trial_metrics([0.001, -0.002], [0.0, 0.01], [0.02, 0.0], [0.005, 0.005])
    assert (m.eL_max, m.ev_max, m.ew_max, m.d_rms) == (0.002, 0.01, 0.02, 0.005)
    assert math.isclose(m.eL_rms, math.sqrt((1e-6 + 4e-6) / 2))


@given(master, master, angles, angles, scalings, scalings, lengths)
def test_vectorised_mismatch_norm_matches_eq_23(
    xh: float, yh: float, p1: float, p2: float, eta1: float, eta2: float, L: float
) -> None:
    fx, fy = feasible_direction(math.cos(p1 - p2), math.sin(p1 - p2), eta1, eta2, L)
    d = mismatch(xh, yh, fx, fy)
    got = mismatch_norm([xh], [yh], [p1], [p2], eta1, eta2, L)[0]
    assert math.isclose(got, math.hypot(*d), rel_tol=1e-9, abs_tol=1e-13)
