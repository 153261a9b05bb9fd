"""Grasp shape map and nonholonomic passive decomposition (seed Sections 2.2-2.3, eqs 4-13).

Matrix forms (numpy) follow the seed's equations one to one and serve analysis and tests; the
closed forms :func:`decode` and :func:`shape_map` are what the 500 Hz controller step uses.
Throughout, ``a = phi1 - phi2`` is the relative heading of the fore-running robot.
"""

from __future__ import annotations

import math

import numpy as np

from controller.kinematics import Vector, unconstrained_distribution


def shape_map(q: Vector | tuple[float, ...], L: float) -> tuple[float, float]:
    r"""Grasp shape map :math:`h(q)` of eq 4, in m.

    Notes
    -----
    .. math:: h(q) = \begin{pmatrix} x_1 - x_2 - L\cos\phi_2 \\ y_1 - y_2 - L\sin\phi_2
              \end{pmatrix}

    ``h = 0`` means the axle centres are ``L`` apart (squeeze grasp) and robot 2 points at
    robot 1 (the camera is centred on robot 1).

    Parameters
    ----------
    q : configuration (x1 m, y1 m, phi1 rad, x2 m, y2 m, phi2 rad)
    L : squeezing distance in m (0.575 in the seed, Section 4.1)

    References
    ----------
    Seed paper, Section 2.2, eq 4.
    """
    return (q[0] - q[3] - L * math.cos(q[5]), q[1] - q[4] - L * math.sin(q[5]))


def shape_jacobian(q: Vector, L: float) -> Vector:
    r""":math:`\partial h/\partial q \in \mathbb{R}^{2\times 6}`; its transpose spans
    :math:`\Delta_\perp` (eq 6)."""
    s2, c2 = math.sin(q[5]), math.cos(q[5])
    return np.array([[1.0, 0.0, 0.0, -1.0, 0.0, L * s2], [0.0, 1.0, 0.0, 0.0, -1.0, -L * c2]])


def tangential_distribution(q: Vector, L: float) -> Vector:
    r"""Matrix :math:`\Delta_\top(q) \in \mathbb{R}^{6\times 4}` spanning the null space of
    :math:`\partial h/\partial q` (eq 5): the motions that keep :math:`h(q)` constant."""
    s2, c2 = math.sin(q[5]), math.cos(q[5])
    return np.array(
        [
            [L * s2, -L * c2, 0.0, 0.0, 0.0, -1.0],
            [1.0, 0.0, 0.0, 1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        ]
    ).T


def normal_distribution(q: Vector, L: float) -> Vector:
    r"""Matrix :math:`\Delta_\perp(q) = (\partial h/\partial q)^T \in \mathbb{R}^{6\times 2}`
    (eq 6), the Euclidean orthogonal complement of :math:`\Delta_\top`."""
    return shape_jacobian(q, L).T


def locked_distribution(q: Vector, L: float) -> Vector:
    r"""Locked distribution :math:`D_A \cap \Delta_\top`, a 6x2 matrix (eq 9).

    Notes
    -----
    .. math:: D_A\cap\Delta_\top = \begin{bmatrix}
        \cos\phi_1 & \sin\phi_1 & 0 & \cos a\cos\phi_2 & \cos a\sin\phi_2 & \tfrac1L\sin a\\
        0 & 0 & 1 & 0 & 0 & 0\end{bmatrix}^T,\qquad a = \phi_1 - \phi_2

    Column 1 moves the pair as one rigid body about the instantaneous centre of rotation
    (robot 1 forward at 1 m/s), column 2 turns robot 1 on the spot. Both keep ``h`` constant and
    respect the no-slip constraint.

    References
    ----------
    Seed paper, Section 2.3, eq 9.
    """
    p1, p2 = q[2], q[5]
    a = p1 - p2
    ca, sa = math.cos(a), math.sin(a)
    return np.array(
        [
            [math.cos(p1), 0.0],
            [math.sin(p1), 0.0],
            [0.0, 1.0],
            [ca * math.cos(p2), 0.0],
            [ca * math.sin(p2), 0.0],
            [sa / L, 0.0],
        ]
    )


def shape_distribution(q: Vector, L: float, tol: float = 1e-12) -> Vector:
    r"""Shape distribution :math:`D_A \cap \Delta_\perp` (eq 10): a 6x0 matrix unless
    :math:`|\sin(\phi_1-\phi_2)| \le` ``tol``, where it is the 6x1 matrix
    :math:`[\cos\phi_1, \sin\phi_1, 0, -\cos\phi_2, -\sin\phi_2, 0]^T`."""
    p1, p2 = q[2], q[5]
    if abs(math.sin(p1 - p2)) > tol:
        return np.zeros((6, 0))
    return np.array(
        [[math.cos(p1)], [math.sin(p1)], [0.0], [-math.cos(p2)], [-math.sin(p2)], [0.0]]
    )


def quotient_distribution(q: Vector, L: float) -> Vector:
    r"""Quotient distribution :math:`D_c`, a 6x2 matrix (eq 11).

    Notes
    -----
    :math:`D_c` spans the orthogonal complement of :math:`D_A\cap\Delta_\top` inside
    :math:`D_A` (Euclidean metric on :math:`\dot q`, which mixes m/s and rad/s as the seed does):

    .. math:: D_c = \begin{bmatrix}
        \cos\phi_1 & \sin\phi_1 & 0 & -\cos a\cos\phi_2 & -\cos a\sin\phi_2 & -L\sin a\\
        0 & 0 & 0 & \sin a\cos\phi_2 & \sin a\sin\phi_2 & -L\cos a\end{bmatrix}^T

    References
    ----------
    Seed paper, Section 2.3, eq 11.
    """
    p1, p2 = q[2], q[5]
    a = p1 - p2
    ca, sa = math.cos(a), math.sin(a)
    c2, s2 = math.cos(p2), math.sin(p2)
    return np.array(
        [
            [math.cos(p1), 0.0],
            [math.sin(p1), 0.0],
            [0.0, 0.0],
            [-ca * c2, sa * c2],
            [-ca * s2, sa * s2],
            [-L * sa, -L * ca],
        ]
    )


def decomposition_matrix(q: Vector, L: float) -> Vector:
    r"""Decomposition matrix :math:`S(q) = [D_A\cap\Delta_\top,\ D_c] \in \mathbb{R}^{6\times4}`
    of eq 12, with :math:`\dot q = S(q)\,(u_L; u_C)`.

    Notes
    -----
    :math:`S = D_A M` with :math:`M = D_A^T S` (see :func:`decode`), and
    :math:`\det M = 2L\cos^2 a + L\sin^2 a + \sin^2 a / L > 0`, so S has full rank 4 at every
    configuration.
    """
    return np.hstack([locked_distribution(q, L), quotient_distribution(q, L)])


def decode_matrix(q: Vector, L: float) -> Vector:
    r"""Matrix of eq 13: :math:`u = [D_A^T D_A]^{-1} D_A^T S\,(u_L; u_C)`, computed as written."""
    D = unconstrained_distribution(q)
    return np.asarray(np.linalg.solve(D.T @ D, D.T @ decomposition_matrix(q, L)))


def decode(
    uL1: float, uL2: float, uC1: float, uC2: float, ca: float, sa: float, L: float
) -> tuple[float, float, float, float]:
    r"""Wheel-level input ``u = (v1, w1, v2, w2)`` from locked ``uL`` and quotient ``uC`` (eq 13).

    Notes
    -----
    :math:`D_A` has orthonormal columns, so eq 13 reduces to :math:`u = D_A^T S (u_L; u_C)`:

    .. math::
        v_1 = u_L^1 + u_C^1,\quad w_1 = u_L^2,\quad
        v_2 = \cos a\,(u_L^1 - u_C^1) + \sin a\,u_C^2,\quad
        w_2 = \tfrac1L\sin a\,u_L^1 - L\sin a\,u_C^1 - L\cos a\,u_C^2

    Parameters
    ----------
    uL1 : locked command, m/s (forward speed of robot 1 along the rigid-body motion)
    uL2 : locked command, rad/s (turning rate of robot 1)
    uC1, uC2 : quotient (grasping) command, in the seed's mixed units
    ca, sa : cos and sin of ``a = phi1 - phi2``
    L : squeezing distance, m
    """
    return (
        uL1 + uC1,
        uL2,
        ca * (uL1 - uC1) + sa * uC2,
        sa * uL1 / L - L * (sa * uC1 + ca * uC2),
    )
