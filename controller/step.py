"""One step of the semi-autonomous controller (seed Section 3): measured state in, commands out.

The step is a pure function: it takes the measured configuration, the measured turning rate of
the camera robot, the master position, the gains in force and its own previous state, and
returns the wheel-level command together with every intermediate signal worth logging and its
next state. It reads no clock and keeps no hidden state, so replaying the same inputs gives the
same outputs bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple

from controller.decomposition import decode
from controller.errors import ControllerConfigError
from controller.feedback import feasible_component, feasible_direction, haptic_cue, mismatch
from controller.gains import SymmetricGain
from controller.grasping import STIFFENING_LENGTH, grasping_control_trig
from controller.tracking import tracking_control, tracking_errors


def _positive(name: str, value: float, unit: str) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ControllerConfigError(
            f"{name}: must be a positive finite number of {unit}, got {value}"
        )


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """Fixed parameters of the controller; validated on construction.

    Attributes
    ----------
    L : squeezing distance, m (seed Section 4.1: 0.575)
    eta1 : forward scaling of eq 15, (m/s)/m (chosen; the seed gives no value)
    eta2 : turning scaling of eq 15, (rad/s)/m (chosen)
    grasp_gain : gain K of the potential ``phi_h = h^T K h / 2`` of eq 14 (chosen)
    centring_gain : weight gamma of eq 14's second quotient component, the camera's centring
        (1: eq 14 as printed; see docs/controller.md): with the robots on one heading the
        camera centres at ``gamma k L^4`` per second while the distance closes at ``4 k``
    grasp_stiffening, grasp_stiffening_length : beta >= 0 and h_s (m) of eq 14's potential
        ``f(h^T K h / 2)``, whose slope ``1 + beta psi / (psi + psi_s)`` is 1 at ``h = 0`` (0: the
        quadratic potential; controller.grasping.grasp_potential, docs/controller.md)
    dt : controller period, s (seed Section 4.1: about 500 Hz)
    force_limit : largest force the master device gives, N (Omega 3: 12 N continuous)
    bootstrap_eps : |u1L| below this (m/s) counts as ``u1L = 0`` for the bootstrapping of
        eq 22 and the stop rule (chosen: 1 mm/s)
    command_scale : the command of eq 15 is ``(xh, yh) = command_scale x`` the handle's position
        (chosen, default 1: the handle's metres). The controller, the cues and the logs work in
        this command space; the seed's ||d|| of up to 13 cm, beyond the Omega 3's 8 cm reach,
        says its command space was scaled (docs/controller.md)
    max_turn_rate : limit on ``u2L``, the fore-running robot's turning rate, rad/s. Eq 20 sets
        ``u2L ~ 1/u1L``; at 500 Hz a small ``u1L`` turns that into an angle step of more than a
        radian and the robot spins (see docs/controller.md). Chosen default 4 rad/s, about what
        a seed-sized robot turns at 0.5 m/s wheel speed and 0.25 m track; ``math.inf`` gives
        eq 20 unlimited
    """

    L: float = 0.575
    eta1: float = 4.0
    eta2: float = 12.0
    grasp_gain: SymmetricGain = field(default_factory=lambda: SymmetricGain(10.0, 0.0, 10.0))
    dt: float = 0.002
    force_limit: float = 12.0
    bootstrap_eps: float = 1e-3
    max_turn_rate: float = 4.0
    command_scale: float = 1.0
    rate_filter: float = 0.0
    centring_gain: float = 1.0
    grasp_stiffening: float = 0.0
    grasp_stiffening_length: float = STIFFENING_LENGTH

    def __post_init__(self) -> None:
        _positive("command_scale", self.command_scale, "command metres per handle metre")
        _positive("L", self.L, "m")
        _positive("eta1", self.eta1, "(m/s)/m")
        _positive("eta2", self.eta2, "(rad/s)/m")
        _positive("dt", self.dt, "s")
        _positive("force_limit", self.force_limit, "N")
        _positive("bootstrap_eps", self.bootstrap_eps, "m/s")
        _positive("centring_gain", self.centring_gain, "(a weight)")
        _positive("grasp_stiffening_length", self.grasp_stiffening_length, "m")
        if not (math.isfinite(self.grasp_stiffening) and self.grasp_stiffening >= 0.0):
            raise ControllerConfigError(
                f"grasp_stiffening: must be a finite number >= 0, got {self.grasp_stiffening}"
            )
        if not (self.max_turn_rate > 0.0):
            raise ControllerConfigError(
                f"max_turn_rate: must be > 0 rad/s, got {self.max_turn_rate}"
            )
        if not (math.isfinite(self.rate_filter) and self.rate_filter >= 0.0):
            raise ControllerConfigError(
                f"rate_filter: must be a finite number of s >= 0, got {self.rate_filter}"
            )
        SymmetricGain.spd(*self.grasp_gain, name="grasp_gain")


class TrackingGains(NamedTuple):
    """Gains that may change during a trial (the schedule of Section 4.3, the subject's kh).

    Attributes
    ----------
    lam : tracking gain Lambda of eq 20, SPD, 1/s
    feedforward : whether eq 20 uses the command rates (vd2', wd2')
    kh : haptic gain of eq 24, N/m (0 gives no force)
    """

    lam: SymmetricGain
    feedforward: bool = True
    kh: float = 0.0


class Mode(IntEnum):
    """How the tracking control produced ``uL`` in a step."""

    TRACKING = 0  #: eq 20 with the integrated u1L
    BOOTSTRAPPED = 1  #: u1L was zero and was replaced by the feasible component (eq 22)
    STOPPED = 2  #: u1L and the feasible component were both zero: uL = 0 (Section 3.2.2)


class ControllerState(NamedTuple):
    """What the controller carries from one step to the next.

    Attributes
    ----------
    u1L : integrated locked speed, m/s
    vd_prev, wd_prev : previous command, m/s and rad/s (for the feedforward rates)
    primed : False before the first step (no previous command, so no feedforward)
    vd_rate, wd_rate : the filtered command rates, m/s^2 and rad/s^2 (with ``rate_filter > 0``;
        kept whether or not the feedforward is on, so it resumes from the command's rate)
    """

    u1L: float = 0.0
    vd_prev: float = 0.0
    wd_prev: float = 0.0
    primed: bool = False
    vd_rate: float = 0.0
    wd_rate: float = 0.0


class ControllerOutput(NamedTuple):
    """Everything one step produces. Units: m, s, rad, N."""

    u: tuple[float, float, float, float]  #: (v1, w1, v2, w2), m/s and rad/s
    uL: tuple[float, float]  #: locked command (u1L m/s, u2L rad/s)
    uC: tuple[float, float]  #: quotient (grasping) command of eq 14
    ev: float  #: forward tracking error, m/s
    ew: float  #: turning tracking error, rad/s
    d: tuple[float, float]  #: mismatch of eq 23 in the device space, m
    ef: tuple[float, float]  #: unit feasible direction in the device space (the visual cue's line)
    tau_h: tuple[float, float]  #: haptic cue of eq 24, N (to apply when the haptic cue is on)
    mode: Mode
    state: ControllerState  #: state for the next step


def controller_step(
    q: tuple[float, float, float, float, float, float],
    phi2_rate: float,
    xh: float,
    yh: float,
    gains: TrackingGains,
    config: ControllerConfig,
    state: ControllerState,
) -> ControllerOutput:
    r"""One step of the semi-autonomous controller (eqs 13-24).

    Notes
    -----
    1. Command (eq 15): :math:`v_2^d = \eta_1 y_h`, :math:`w_2^d = \eta_2 x_h`; its rates for the
       feedforward are backward differences over ``dt`` (zero on the first step or when off),
       with ``rate_filter`` :math:`\tau > 0` passed through the discrete first-order low-pass
       :math:`r_k = r_{k-1} + \frac{dt}{\tau + dt}(\Delta_k / dt - r_{k-1})`.
    2. Bootstrapping (Section 3.2.2): if :math:`|u_L^1| <` ``bootstrap_eps`` it is replaced by the
       feasible component :math:`\bar u_L^1` of eq 22; if that is below ``bootstrap_eps`` too,
       :math:`(u_L^1, u_L^2) = 0` and the robots stop (the grasping control stays on).
    3. Tracking (eqs 18-20): :math:`e = (e_v, e_w)`, :math:`u_L^2` from eq 20 and the rate of
       :math:`u_L^1`, integrated by one forward-Euler step into the next state. An integration
       step that carries :math:`u_L^1` across zero lands on zero, so the next step bootstraps.
    4. Grasping (eq 14) and decoding (eq 13) into :math:`u = (v_1, w_1, v_2, w_2)`.
    5. Mismatch and haptic cue (eqs 23-24), the force limited to ``force_limit``.

    The result is finite for every finite input: P is inverted only when
    :math:`|u_L^1| \ge` ``bootstrap_eps``, and the feasible direction is defined at every
    :math:`a`, including the singular configurations :math:`\phi_1 = \phi_2` and
    :math:`\phi_1 - \phi_2 = \pm\pi/2` of Figure 5.

    Parameters
    ----------
    q : measured configuration (x1, y1, phi1, x2, y2, phi2) in m and rad
    phi2_rate : measured turning rate of the camera robot, rad/s
    xh, yh : master-device position, m
    gains : tracking gain, feedforward switch and haptic gain in force
    config : fixed parameters
    state : the previous step's ``state`` (``ControllerState()`` at rest, before the first step)

    References
    ----------
    Seed paper, Sections 2.3 and 3, eqs 13-24.
    """
    return step_core(
        q, phi2_rate, xh, yh, gains.lam, gains.feedforward, gains.kh, config.L, config.dt,
        config.bootstrap_eps, config.eta1, config.eta2, config.grasp_gain, config.force_limit,
        config.max_turn_rate, config.rate_filter, config.centring_gain, config.grasp_stiffening,
        config.grasp_stiffening_length, state,
    )  # fmt: skip


def step_core(
    q: tuple[float, float, float, float, float, float],
    phi2_rate: float,
    xh: float,
    yh: float,
    lam: SymmetricGain,
    feedforward: bool,
    kh: float,
    L: float,
    dt: float,
    eps: float,
    eta1: float,
    eta2: float,
    grasp_gain: SymmetricGain,
    force_limit: float,
    max_turn_rate: float,
    rate_filter: float,
    centring_gain: float,
    stiffening: float,
    stiffening_length: float,
    state: ControllerState,
) -> ControllerOutput:
    """:func:`controller_step` with the gains and the configuration as plain values: scalar
    code only, so the compiled trial loop (:mod:`study.kernel`) compiles this same source."""
    p1 = q[2]
    p2 = q[5]
    c1 = math.cos(p1)
    s1 = math.sin(p1)
    c2 = math.cos(p2)
    s2 = math.sin(p2)
    ca = c1 * c2 + s1 * s2  # cos(phi1 - phi2)
    sa = s1 * c2 - c1 * s2  # sin(phi1 - phi2)

    vd = eta1 * yh
    wd = eta2 * xh
    if state.primed:
        vd_rate = (vd - state.vd_prev) / dt
        wd_rate = (wd - state.wd_prev) / dt
        lag = rate_filter
        if lag > 0.0:
            k = dt / (lag + dt)
            vd_rate = state.vd_rate + k * (vd_rate - state.vd_rate)
            wd_rate = state.wd_rate + k * (wd_rate - state.wd_rate)
    else:
        vd_rate = wd_rate = 0.0
    rates = (vd_rate, wd_rate)  # the state's, whether or not the feedforward uses them
    if not feedforward:
        vd_rate = wd_rate = 0.0

    u1L = state.u1L
    mode = Mode.TRACKING
    if -eps < u1L < eps:
        u1L = feasible_component(vd, wd, ca, sa, L)
        mode = Mode.BOOTSTRAPPED
        if -eps < u1L < eps:
            u1L = 0.0
            mode = Mode.STOPPED

    ev, ew = tracking_errors(u1L, ca, sa, vd, wd, L)
    if mode == Mode.STOPPED:
        u1L_rate = u2L = 0.0
        u1L_next = 0.0
    else:
        u1L_rate, u2L = tracking_control(u1L, ca, sa, phi2_rate, ev, ew, vd_rate, wd_rate, lam, L)
        limit = max_turn_rate
        if u2L > limit:
            u2L = limit
        elif u2L < -limit:
            u2L = -limit
        u1L_next = u1L + dt * u1L_rate
        if u1L_next * u1L < 0.0:
            u1L_next = 0.0

    h1 = q[0] - q[3] - L * c2
    h2 = q[1] - q[4] - L * s2
    uC1, uC2 = grasping_control_trig(
        h1, h2, c1, s1, c2, s2, ca, sa, grasp_gain, L, centring_gain, stiffening, stiffening_length
    )
    u = decode(u1L, u2L, uC1, uC2, ca, sa, L)

    fx, fy = feasible_direction(ca, sa, eta1, eta2, L)
    d = mismatch(xh, yh, fx, fy)
    tau = haptic_cue(d[0], d[1], kh, force_limit)

    return ControllerOutput(
        u,
        (u1L, u2L),
        (uC1, uC2),
        ev,
        ew,
        d,
        (fx, fy),
        tau,
        mode,
        ControllerState(u1L_next, vd, wd, True, rates[0], rates[1]),
    )
