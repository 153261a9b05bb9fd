"""Human command mapping and command-tracking control (seed Section 3.2.2, eqs 15-20, 22)."""

from __future__ import annotations

import numpy as np

from controller.gains import SymmetricGain
from controller.kinematics import Vector


def command_from_master(xh: float, yh: float, eta1: float, eta2: float) -> tuple[float, float]:
    r"""Desired forward speed and turning rate of the camera robot from the master position (eq 15).

    Notes
    -----
    .. math:: v_2^d = \eta_1 y_h,\qquad w_2^d = \eta_2 x_h

    Parameters
    ----------
    xh : master position to the user's left, m (positive turns the view left)
    yh : master position away from the user, m (positive drives forward)
    eta1 : forward scaling, (m/s)/m
    eta2 : turning scaling, (rad/s)/m

    Returns
    -------
    (vd2 in m/s, wd2 in rad/s)
    """
    return eta1 * yh, eta2 * xh


def tracked_velocities(u1L: float, ca: float, sa: float, L: float) -> tuple[float, float]:
    r"""Camera-robot velocities :math:`(v_2', w_2') = (\cos a\,u_L^1,\ \sin a\,u_L^1/L)`
    produced by the locked motion (eqs 16-17), in m/s and rad/s."""
    return ca * u1L, sa * u1L / L


def tracking_errors(
    u1L: float, ca: float, sa: float, vd: float, wd: float, L: float
) -> tuple[float, float]:
    r"""Tracking errors :math:`e_v = v_2' - v_2^d` (m/s) and :math:`e_w = w_2' - w_2^d` (rad/s)
    of eq 18."""
    return ca * u1L - vd, sa * u1L / L - wd


def coupling_matrix(u1L: float, ca: float, sa: float, L: float) -> Vector:
    r"""Matrix :math:`P` of eq 19, with :math:`\det P = u_L^1 / L`.

    .. math:: P = \begin{bmatrix}\cos a & -\sin a\,u_L^1\\
                  \tfrac1L\sin a & \tfrac1L\cos a\,u_L^1\end{bmatrix}
    """
    return np.array([[ca, -sa * u1L], [sa / L, ca * u1L / L]])


def tracking_control(
    u1L: float,
    ca: float,
    sa: float,
    phi2_rate: float,
    ev: float,
    ew: float,
    vd_rate: float,
    wd_rate: float,
    lam: SymmetricGain,
    L: float,
) -> tuple[float, float]:
    r"""Tracking control of eq 20: the rate of :math:`u_L^1` (m/s^2) and :math:`u_L^2` (rad/s).

    Notes
    -----
    With :math:`r = (\dot v_2^d, \dot w_2^d) - \Lambda (e_v, e_w)`, eq 20 reads
    :math:`(\dot u_L^1, u_L^2) = P^{-1}[r - (\sin a\,\dot\phi_2 u_L^1,\,
    -\tfrac1L\cos a\,\dot\phi_2 u_L^1)]`. Using
    :math:`P^{-1} = \begin{bmatrix}\cos a & L\sin a\\ -\sin a/u_L^1 & L\cos a/u_L^1\end{bmatrix}`
    the :math:`\dot\phi_2` terms cancel in the first row and sum to :math:`\dot\phi_2` in the
    second:

    .. math:: \dot u_L^1 = \cos a\,r_1 + L\sin a\,r_2,\qquad
              u_L^2 = \dot\phi_2 + \frac{-\sin a\,r_1 + L\cos a\,r_2}{u_L^1}

    so that :math:`\dot e = -\Lambda e` and :math:`\dot V = -e^T\Lambda e` (eq 18). Defined for
    :math:`u_L^1 \ne 0` only; :func:`controller.step.controller_step` handles zero by the
    bootstrapping of eq 22.

    Parameters
    ----------
    u1L : locked speed, m/s, non-zero
    ca, sa : cos and sin of ``phi1 - phi2``
    phi2_rate : measured turning rate of the camera robot, rad/s
    ev, ew : tracking errors, m/s and rad/s
    vd_rate, wd_rate : feedforward, rates of the command in m/s^2 and rad/s^2 (0 when off)
    lam : tracking gain Lambda, SPD, 1/s
    L : squeezing distance, m

    Raises
    ------
    ValueError
        If ``u1L == 0`` (P is singular there).
    """
    if u1L == 0.0:
        raise ValueError("tracking_control: u1L = 0 makes P singular; bootstrap first (eq 22)")
    le1 = lam.k11 * ev + lam.k12 * ew  # lam.apply(ev, ew), written out for the compiled loop
    le2 = lam.k12 * ev + lam.k22 * ew
    r1 = vd_rate - le1
    r2 = wd_rate - le2
    return ca * r1 + L * sa * r2, phi2_rate + (L * ca * r2 - sa * r1) / u1L
