"""Kinematics of the two-robot product system (seed Section 2.1, eqs 1-3) and its exact step.

Configuration ``q = (x1, y1, phi1, x2, y2, phi2)``: axle-centre positions in m and yaw angles in
rad of the fore-running robot 1 and the over-seeing (camera) robot 2, in the inertial frame.
Input ``u = (v1, w1, v2, w2)``: forward velocities in m/s and turning rates in rad/s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]

#: Below this |w * dt| (rad) the arc formula uses its Taylor series; the series' first omitted
#: term is then below 1e-17 relative, i.e. below double-precision rounding.
_SMALL_ARC = 1e-4


def constraint_matrix(q: Vector) -> Vector:
    r"""No-slip constraint matrix :math:`A(q) \in \mathbb{R}^{2\times 6}` of eq 1.

    Notes
    -----
    .. math:: A(q) = \operatorname{diag}(A_1(q_1), A_2(q_2)),\quad
              A_i = [\sin\phi_i,\ -\cos\phi_i,\ 0],\qquad A(q)\dot q = 0

    References
    ----------
    Seed paper, Section 2.1, eq 1.
    """
    s1, c1 = math.sin(q[2]), math.cos(q[2])
    s2, c2 = math.sin(q[5]), math.cos(q[5])
    return np.array([[s1, -c1, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, s2, -c2, 0.0]])


def unconstrained_distribution(q: Vector) -> Vector:
    r"""Matrix :math:`D_A(q) \in \mathbb{R}^{6\times 4}` spanning the null space of A (eq 2).

    Notes
    -----
    Columns: robot 1 forward, robot 1 turning, robot 2 forward, robot 2 turning.
    The columns are orthonormal, so :math:`D_A^T D_A = I_4`.

    References
    ----------
    Seed paper, Section 2.1, eq 2.
    """
    s1, c1 = math.sin(q[2]), math.cos(q[2])
    s2, c2 = math.sin(q[5]), math.cos(q[5])
    return np.array(
        [
            [c1, 0.0, 0.0, 0.0],
            [s1, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, c2, 0.0],
            [0.0, 0.0, s2, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def product_velocity(q: Vector, u: Vector) -> Vector:
    r"""Velocity :math:`\dot q = D_A(q) u` of the product system (eq 3), in m/s and rad/s."""
    qdot: Vector = unconstrained_distribution(q) @ np.asarray(u, dtype=float)
    return qdot


def unicycle_step(
    x: float, y: float, phi: float, v: float, w: float, dt: float
) -> tuple[float, float, float]:
    r"""Exact unicycle pose after ``dt`` s at constant speed ``v`` (m/s) and turn ``w`` (rad/s).

    Notes
    -----
    Integrating :math:`\dot x = v\cos\phi,\ \dot y = v\sin\phi,\ \dot\phi = w` with constant
    inputs gives an arc whose chord has length :math:`v\,\Delta t\,\mathrm{sinc}(w\Delta t/2)`
    and heading :math:`\phi + w\Delta t/2`:

    .. math:: \Delta x = v\Delta t\,\frac{\sin(w\Delta t/2)}{w\Delta t/2}\cos(\phi + w\Delta t/2)

    (and the same with :math:`\sin` for :math:`\Delta y`). Unlike the textbook form
    :math:`\frac{v}{w}(\sin(\phi + w\Delta t) - \sin\phi)` this has no division by ``w`` and
    no cancellation as ``w -> 0``; below ``|w dt| = 1e-4`` the sinc is evaluated by its series.
    The heading is not wrapped.
    """
    half = 0.5 * w * dt
    if abs(half) < _SMALL_ARC:
        sinc = 1.0 - half * half / 6.0
    else:
        sinc = math.sin(half) / half
    chord = v * dt * sinc
    mid = phi + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), phi + w * dt


def product_step(
    q: tuple[float, float, float, float, float, float],
    u: tuple[float, float, float, float],
    dt: float,
) -> tuple[float, float, float, float, float, float]:
    """Exact configuration of both robots after ``dt`` s at constant wheel-level input ``u``.

    This is the exact solution of eq 3 under a zero-order hold, i.e. what the robots do between
    two controller updates if they follow their commands without slip or lag.
    """
    x1, y1, p1 = unicycle_step(q[0], q[1], q[2], u[0], u[1], dt)
    x2, y2, p2 = unicycle_step(q[3], q[4], q[5], u[2], u[3], dt)
    return (x1, y1, p1, x2, y2, p2)


def wrap_angle(angle: float) -> float:
    """Angle in rad wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
