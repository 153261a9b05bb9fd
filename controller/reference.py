"""The controller step written straight from the seed's matrices with numpy.

It follows the equations literally (building D_A, S, P and the projections and solving linear
systems) and is kept as an independent check of :func:`controller.step.controller_step` in the
tests and as the baseline the benchmark compares the fast step against. Not for the 500 Hz loop.
"""

from __future__ import annotations

import numpy as np

from controller.decomposition import decode_matrix
from controller.grasping import grasping_control_matrix
from controller.kinematics import Vector
from controller.step import ControllerConfig, ControllerState, Mode, TrackingGains
from controller.tracking import coupling_matrix


class ReferenceOutput:
    """Output of :func:`reference_step`; arrays instead of tuples."""

    __slots__ = ("d", "ef", "ev", "ew", "mode", "state", "tau_h", "u", "uC", "uL")

    def __init__(
        self,
        u: Vector,
        uL: Vector,
        uC: Vector,
        ev: float,
        ew: float,
        d: Vector,
        ef: Vector,
        tau_h: Vector,
        mode: Mode,
        state: ControllerState,
    ) -> None:
        self.u, self.uL, self.uC, self.ev, self.ew = u, uL, uC, ev, ew
        self.d, self.ef, self.tau_h, self.mode, self.state = d, ef, tau_h, mode, state


def reference_step(
    q: Vector,
    phi2_rate: float,
    xh: float,
    yh: float,
    gains: TrackingGains,
    config: ControllerConfig,
    state: ControllerState,
) -> ReferenceOutput:
    """Same inputs, outputs and rules as :func:`controller.step.controller_step`."""
    q = np.asarray(q, dtype=float)
    L, dt, eps = config.L, config.dt, config.bootstrap_eps
    a = q[2] - q[5]
    x = np.array([xh, yh])
    cmd = np.diag([config.eta2, config.eta1]) @ x  # (wd, vd), eq 15
    wd, vd = float(cmd[0]), float(cmd[1])
    filtered = np.zeros(2)
    if state.primed:
        filtered = (np.array([vd, wd]) - np.array([state.vd_prev, state.wd_prev])) / dt
        if config.rate_filter > 0.0:  # first-order low-pass, written as a weighted mean
            w = dt / (config.rate_filter + dt)
            filtered = (1.0 - w) * np.array([state.vd_rate, state.wd_rate]) + w * filtered
    rate = filtered if gains.feedforward else np.zeros(2)

    feasible = np.array([np.cos(a), np.sin(a)])  # feasible line in (vd, L wd), eq 21
    u1L = state.u1L
    mode = Mode.TRACKING
    if abs(u1L) < eps:
        u1L = float(feasible @ np.array([vd, L * wd]))  # eq 22
        mode = Mode.BOOTSTRAPPED
        if abs(u1L) < eps:
            u1L, mode = 0.0, Mode.STOPPED

    e = np.array([np.cos(a) * u1L, np.sin(a) * u1L / L]) - np.array([vd, wd])  # eqs 16-18
    if mode is Mode.STOPPED:
        u1L_rate, u2L, u1L_next = 0.0, 0.0, 0.0
    else:
        drift = np.array([np.sin(a) * phi2_rate * u1L, -np.cos(a) * phi2_rate * u1L / L])
        P = coupling_matrix(u1L, float(np.cos(a)), float(np.sin(a)), L)
        sol = np.linalg.solve(P, rate - drift - gains.lam.matrix() @ e)  # eq 20
        u1L_rate = float(sol[0])
        u2L = float(np.clip(sol[1], -config.max_turn_rate, config.max_turn_rate))
        u1L_next = u1L + dt * u1L_rate
        if u1L_next * u1L < 0.0:
            u1L_next = 0.0

    uL = np.array([u1L, u2L])
    uC = grasping_control_matrix(
        q,
        config.grasp_gain,
        L,
        config.centring_gain,
        config.grasp_stiffening,
        config.grasp_stiffening_length,
    )  # eq 14
    u = decode_matrix(q, L) @ np.concatenate([uL, uC])  # eq 13

    # Feasible set mapped into the device space: image of (vd, wd) = (cos a, sin a / L).
    direction = np.array([np.sin(a) / L / config.eta2, np.cos(a) / config.eta1])
    ef = direction / np.linalg.norm(direction)
    d = (np.eye(2) - np.outer(ef, ef)) @ x  # eq 23
    tau = -gains.kh * d  # eq 24
    norm = float(np.linalg.norm(tau))
    if norm > config.force_limit:
        tau = tau * (config.force_limit / norm)
    return ReferenceOutput(
        u,
        uL,
        uC,
        float(e[0]),
        float(e[1]),
        d,
        ef,
        tau,
        mode,
        ControllerState(u1L_next, vd, wd, True, float(filtered[0]), float(filtered[1])),
    )
