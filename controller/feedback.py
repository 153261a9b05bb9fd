"""Feasible set, command-behaviour mismatch and haptic cue (seed Section 3.2, eqs 21-24).

The over-seeing robot's command ``(vd2, wd2)`` is feasible when one locked speed ``u1L``
produces it: ``vd2 = cos(a) u1L`` and ``L wd2 = sin(a) u1L`` with ``a = phi1 - phi2``. In the
scaled command space ``(vd2, L wd2)`` the feasible set is the line spanned by
``(cos a, sin a)``; in the master-device space ``(xh, yh)`` it is the line spanned by ``e_f``.
"""

from __future__ import annotations

from controller.numeric import hypot


def feasible_coordinates(
    vd: float, wd: float, ca: float, sa: float, L: float
) -> tuple[float, float]:
    r"""Feasible and infeasible components :math:`(\bar u_L^1, \bar\xi_L^1)` of eq 21, in m/s.

    Notes
    -----
    .. math:: \begin{pmatrix}\bar u_L^1\\ \bar\xi_L^1\end{pmatrix} =
              \begin{bmatrix}\cos a & \sin a\\ \sin a & -\cos a\end{bmatrix}
              \begin{pmatrix} v_2^d \\ L w_2^d\end{pmatrix}

    The matrix is orthogonal (a reflection), so the two components carry the whole command:
    :math:`\bar u^2 + \bar\xi^2 = (v_2^d)^2 + (L w_2^d)^2`.
    """
    Lw = L * wd
    return ca * vd + sa * Lw, sa * vd - ca * Lw


def feasible_component(vd: float, wd: float, ca: float, sa: float, L: float) -> float:
    r"""Bootstrapping value :math:`\bar u_L^1 = v_2^d\cos a + L w_2^d\sin a` of eq 22, m/s.

    It is the coordinate of the Euclidean orthogonal projection of :math:`(v_2^d, L w_2^d)`
    onto the feasible line :math:`\mathrm{span}(\cos a, \sin a)`.
    """
    return ca * vd + sa * (L * wd)


def feasible_direction(
    ca: float, sa: float, eta1: float, eta2: float, L: float
) -> tuple[float, float]:
    r"""Unit vector :math:`e_f` spanning the feasible set in the master-device space.

    Notes
    -----
    A feasible command :math:`(v_2^d, w_2^d) = (\cos a, \sin a / L)\,u` maps through eq 15 to
    :math:`(x_h, y_h) = (\sin a/(L\eta_2), \cos a/\eta_1)\,u`, a line with direction
    :math:`(\eta_1\sin a, L\eta_2\cos a)`. Normalised,

    .. math:: e_f = \frac{(\eta_1\sin a,\ L\eta_2\cos a)}
                         {\sqrt{\eta_1^2\sin^2 a + L^2\eta_2^2\cos^2 a}}

    The seed prints the denominator as :math:`\sqrt{\eta_1^2 + L^2\eta_2^2}`, which gives a unit
    vector only when :math:`\eta_1 = L\eta_2` or :math:`|\sin a| = |\cos a|`; see
    ``docs/controller.md``. The denominator never vanishes since sin and cos never vanish together.
    """
    fx = eta1 * sa
    fy = L * eta2 * ca
    n = hypot(fx, fy)
    return fx / n, fy / n


def mismatch(xh: float, yh: float, fx: float, fy: float) -> tuple[float, float]:
    r"""Command-behaviour mismatch :math:`d = x - (e_f^T x) e_f` of eq 23, in m (device space).

    ``d`` is the component of the master position :math:`x = (x_h, y_h)` orthogonal to the
    feasible line; :math:`\|d\|` is the distance from the command to the feasible set.
    """
    p = fx * xh + fy * yh
    return xh - p * fx, yh - p * fy


def haptic_cue(d1: float, d2: float, kh: float, force_limit: float) -> tuple[float, float]:
    r"""Haptic force :math:`\tau_h = -k_h d` of eq 24, in N, limited to ``force_limit``.

    Notes
    -----
    When :math:`k_h\|d\|` exceeds the device's force limit the force is scaled down to the
    limit along the same direction, so the cue still points at the feasible line.

    Parameters
    ----------
    d1, d2 : mismatch, m
    kh : haptic gain, N/m (52 in the seed's performance experiment; >= 42 in its study)
    force_limit : largest force the device can give, N (12 N for the Omega 3)
    """
    f1 = -kh * d1
    f2 = -kh * d2
    n = hypot(f1, f2)
    if n > force_limit:
        scale = force_limit / n
        return f1 * scale, f2 * scale
    return f1, f2
