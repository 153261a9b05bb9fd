"""Autonomous grasping and camera-centring control (seed Section 3.1, eq 14)."""

from __future__ import annotations

import math

import numpy as np

from controller.decomposition import quotient_distribution, shape_jacobian, shape_map
from controller.gains import SymmetricGain
from controller.kinematics import Vector

#: Default length ``h_s`` of the stiffened potential, m (protocols/paper.toml sets it with
#: ``[grasp] stiffening_length_m``; docs/controller.md, Eq 14).
STIFFENING_LENGTH = 0.05


def stiffening_scale(K: SymmetricGain, length: float) -> float:
    """``psi_s = kbar h_s^2 / 2`` with ``kbar`` the mean of ``K``'s eigenvalues: for ``K = k I``
    the stiffening's ``psi / psi_s`` is ``|h|^2 / h_s^2``."""
    return 0.25 * (K.k11 + K.k22) * length * length


def quadratic_potential(h1: float, h2: float, K: SymmetricGain) -> float:
    """``psi = h^T K h / 2``: eq 14's quadratic potential, and what the stiffened one is a
    function of (written out, for the compiled loop)."""
    return 0.5 * (h1 * (K.k11 * h1 + K.k12 * h2) + h2 * (K.k12 * h1 + K.k22 * h2))


def grasp_potential(
    h1: float,
    h2: float,
    K: SymmetricGain,
    stiffening: float = 0.0,
    length: float = STIFFENING_LENGTH,
) -> float:
    r"""Potential :math:`\varphi_h(h) = f(\psi)`, :math:`\psi = \tfrac12 h^T K h`, in the units of
    ``K`` times m^2.

    With ``stiffening`` :math:`\beta = 0` (the default) :math:`f(\psi) = \psi`: the quadratic
    potential. Otherwise :math:`f(\psi) = (1 + \beta)\psi - \beta\psi_s
    \ln(1 + \psi/\psi_s)`, whose slope :math:`f'(\psi) = 1 + \beta\psi/(\psi + \psi_s)`
    (:func:`grasp_stiffness`) is 1 at ``h = 0`` and rises towards :math:`1 + \beta` far from it:
    quadratic near ``h = 0``, as eq 14 asks, and stiffer beyond ``length`` (:math:`\psi_s =
    \bar k\,h_s^2/2`, :math:`\bar k` the mean eigenvalue of ``K``). Positive definite (zero if
    and only if ``h = 0``) because ``K`` is and ``f`` is increasing with ``f(0) = 0``.
    """
    psi = quadratic_potential(h1, h2, K)
    if stiffening == 0.0:
        return psi
    scale = stiffening_scale(K, length)
    return (1.0 + stiffening) * psi - stiffening * scale * math.log1p(psi / scale)


def grasp_stiffness(
    h1: float,
    h2: float,
    K: SymmetricGain,
    stiffening: float = 0.0,
    length: float = STIFFENING_LENGTH,
) -> float:
    r"""Slope :math:`f'(\psi) = 1 + \beta\psi/(\psi + \psi_s)` of :func:`grasp_potential`, so
    that its gradient is :math:`f'(\psi) K h`: 1 with ``stiffening`` 0, and within
    :math:`[1, 1 + \beta)` otherwise."""
    if stiffening == 0.0:
        return 1.0
    return stiffness_at(quadratic_potential(h1, h2, K), K, stiffening, length)


def stiffness_at(psi: float, K: SymmetricGain, stiffening: float, length: float) -> float:
    """:func:`grasp_stiffness` from ``psi = h^T K h / 2`` (for a caller that has ``K h``)."""
    return 1.0 + stiffening * psi / (psi + stiffening_scale(K, length))


def grasping_control_trig(
    h1: float,
    h2: float,
    c1: float,
    s1: float,
    c2: float,
    s2: float,
    ca: float,
    sa: float,
    K: SymmetricGain,
    L: float,
    centring: float = 1.0,
    stiffening: float = 0.0,
    length: float = STIFFENING_LENGTH,
) -> tuple[float, float]:
    r"""Quotient command :math:`u_C` of eq 14 from ``h`` and precomputed sines and cosines.

    Notes
    -----
    With :math:`g = f'(\psi) K h = (\partial\varphi_h/\partial h)^T` (:func:`grasp_potential`;
    :math:`f' = 1`, ``g = K h``, with ``stiffening`` 0),

    .. math:: u_C = -D_c^T(q)\,\Big[\frac{\partial h}{\partial q}\Big]^T g

    expands to :math:`u_C^1 = -(g\cdot e_1 + \cos a\,(g\cdot e_2) - L^2 \sin a\,(g\times e_2))`
    and :math:`u_C^2 = \sin a\,(g\cdot e_2) + L^2\cos a\,(g\times e_2)` with the headings
    :math:`e_i = (\cos\phi_i, \sin\phi_i)` and :math:`g\times e_2 = g_1\sin\phi_2 -
    g_2\cos\phi_2`. Along the closed loop :math:`\dot\varphi_h = -\|u_C\|^2`.

    ``centring`` (:math:`\gamma`, default 1: eq 14 as printed) multiplies the second quotient
    component: :math:`u_C = -\mathrm{diag}(1, \gamma)\,D_c^T (\partial h/\partial q)^T g`, the
    gradient in the metric :math:`\mathrm{diag}(1, 1/\gamma)` of the quotient coordinates. Then
    :math:`\dot\varphi_h = -(u_{C1}^2 + u_{C2}^2/\gamma)`, still negative unless
    :math:`u_C = 0`, and with the robots on one heading the camera centres at
    :math:`\gamma k L^4` per second instead of :math:`k L^4` (docs/controller.md).

    Parameters
    ----------
    h1, h2 : grasp shape error of eq 4, m
    c1, s1, c2, s2 : cos and sin of phi1 and phi2
    ca, sa : cos and sin of ``phi1 - phi2``
    K : potential gain, SPD
    L : squeezing distance, m
    centring : weight gamma > 0 of the second quotient component (1: as printed)
    stiffening, length : beta >= 0 and h_s > 0 m of the stiffened potential (0: quadratic)
    """
    g1 = K.k11 * h1 + K.k12 * h2  # K.apply(h1, h2), written out for the compiled loop
    g2 = K.k12 * h1 + K.k22 * h2
    if stiffening != 0.0:  # grasp_stiffness, from the K h at hand
        slope = stiffness_at(0.5 * (h1 * g1 + h2 * g2), K, stiffening, length)
        g1 *= slope
        g2 *= slope
    along2 = c2 * g1 + s2 * g2
    cross2 = s2 * g1 - c2 * g2
    LL = L * L
    return (
        -(c1 * g1 + s1 * g2 + ca * along2 - LL * sa * cross2),
        centring * (sa * along2 + LL * ca * cross2),
    )


def grasping_control(
    q: Vector | tuple[float, ...],
    K: SymmetricGain,
    L: float,
    centring: float = 1.0,
    stiffening: float = 0.0,
    length: float = STIFFENING_LENGTH,
) -> tuple[float, float]:
    """Quotient command ``uC`` of eq 14 at ``q`` (see :func:`grasping_control_trig`)."""
    h1, h2 = shape_map(q, L)
    p1, p2 = q[2], q[5]
    a = p1 - p2
    return grasping_control_trig(
        h1,
        h2,
        math.cos(p1),
        math.sin(p1),
        math.cos(p2),
        math.sin(p2),
        math.cos(a),
        math.sin(a),
        K,
        L,
        centring,
        stiffening,
        length,
    )


def grasping_control_matrix(
    q: Vector,
    K: SymmetricGain,
    L: float,
    centring: float = 1.0,
    stiffening: float = 0.0,
    length: float = STIFFENING_LENGTH,
) -> Vector:
    """Eq 14 evaluated literally with numpy matrices (reference for tests and benchmarks), its
    second component weighted by ``centring`` and its potential stiffened by ``stiffening``
    (see :func:`grasping_control_trig`)."""
    h = np.array(shape_map(q, L))
    grad = grasp_stiffness(h[0], h[1], K, stiffening, length) * (K.matrix() @ h)
    weight = np.diag([1.0, centring])
    return np.asarray(-weight @ quotient_distribution(q, L).T @ shape_jacobian(q, L).T @ grad)
