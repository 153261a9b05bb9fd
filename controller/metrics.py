"""Trial metrics of seed Tables 1 and 2: eL, ev, ew, ||d|| and their RMS and maxima.

These work on whole arrays (one entry per controller sample), for analysis after a trial.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from controller.kinematics import Vector


def grasp_distance_error(
    x1: ArrayLike, y1: ArrayLike, x2: ArrayLike, y2: ArrayLike, L: float
) -> Vector:
    r"""Grasping distance error :math:`e_L = \sqrt{(x_1-x_2)^2 + (y_1-y_2)^2} - L`, in m.

    Signed: negative when the robots squeeze closer than ``L``. The seed evaluates this rather
    than :math:`\|h\|` because the rotating disks make only the distance matter (Section 4.2).
    """
    dx = np.asarray(x1, dtype=float) - np.asarray(x2, dtype=float)
    dy = np.asarray(y1, dtype=float) - np.asarray(y2, dtype=float)
    eL: Vector = np.hypot(dx, dy) - L
    return eL


def mismatch_norm(
    xh: ArrayLike,
    yh: ArrayLike,
    phi1: ArrayLike,
    phi2: ArrayLike,
    eta1: float,
    eta2: float,
    L: float,
) -> Vector:
    r"""Command-behaviour mismatch :math:`\|d\|` of eq 23 for whole arrays, in m.

    Equal to the absolute component of :math:`(x_h, y_h)` along the unit normal of the feasible
    line, :math:`|L\eta_2\cos a\,x_h - \eta_1\sin a\,y_h| / \sqrt{\eta_1^2\sin^2 a +
    L^2\eta_2^2\cos^2 a}` with :math:`a = \phi_1 - \phi_2`.
    """
    a = np.asarray(phi1, dtype=float) - np.asarray(phi2, dtype=float)
    fx = eta1 * np.sin(a)
    fy = L * eta2 * np.cos(a)
    x = np.asarray(xh, dtype=float)
    y = np.asarray(yh, dtype=float)
    norm: Vector = np.abs(fy * x - fx * y) / np.hypot(fx, fy)
    return norm


def rms(x: ArrayLike) -> float:
    """Root mean square of a signal (``nan`` for an empty one)."""
    a = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def max_abs(x: ArrayLike) -> float:
    """Largest absolute value of a signal (``nan`` for an empty one)."""
    a = np.asarray(x, dtype=float)
    return float(np.max(np.abs(a))) if a.size else float("nan")


class TrialMetrics(NamedTuple):
    """The rows of seed Table 1 for one trial: RMS and maximum of |eL|, |ev|, |ew|, ||d||."""

    eL_rms: float  # m
    eL_max: float  # m
    ev_rms: float  # m/s
    ev_max: float  # m/s
    ew_rms: float  # rad/s
    ew_max: float  # rad/s
    d_rms: float  # m
    d_max: float  # m


#: Row labels (with units) of seed Table 1 and the TrialMetrics field each shows.
TABLE1_ROWS = (
    ("|eL| RMS (m)", "eL_rms"),
    ("|eL| MAX (m)", "eL_max"),
    ("|ev| RMS (m/s)", "ev_rms"),
    ("|ev| MAX (m/s)", "ev_max"),
    ("|ew| RMS (rad/s)", "ew_rms"),
    ("|ew| MAX (rad/s)", "ew_max"),
    ("||d|| RMS (m)", "d_rms"),
    ("||d|| MAX (m)", "d_max"),
)


def trial_metrics(eL: ArrayLike, ev: ArrayLike, ew: ArrayLike, d_norm: ArrayLike) -> TrialMetrics:
    """Table 1 metrics from equally spaced samples of eL, ev, ew and ||d||."""
    return TrialMetrics(
        rms(eL),
        max_abs(eL),
        rms(ev),
        max_abs(ev),
        rms(ew),
        max_abs(ew),
        rms(d_norm),
        max_abs(d_norm),
    )
