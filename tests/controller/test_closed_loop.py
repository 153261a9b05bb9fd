"""The controller closed on the exact kinematics (arcs under a zero-order hold at 500 Hz)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.closed_loop import ClosedLoopResult, closed_loop, rest_pose
from controller.gains import SymmetricGain
from controller.step import ControllerConfig, Mode, TrackingGains
from tests.controller.commands import (
    device_perpendicular_policy,
    driving,
    infeasible_policy,
    random_steps,
    smooth_random,
)

CONFIG = ControllerConfig()
DT = CONFIG.dt
L = CONFIG.L
K = CONFIG.grasp_gain
LAM = SymmetricGain(10.0, 0.0, 10.0)
N = 7500  # 15 s per run
SEEDS = range(4)
#: A small initial grasp error: 3 mm along, -2 mm across, camera 0.1 rad off robot 1.
Q_SMALL_H = (L + 0.003, -0.002, 0.1, 0.0, 0.0, 0.0)


def _h(q: np.ndarray) -> np.ndarray:
    return np.column_stack(
        [q[:, 0] - q[:, 3] - L * np.cos(q[:, 5]), q[:, 1] - q[:, 4] - L * np.sin(q[:, 5])]
    )


def _phi(h: np.ndarray) -> np.ndarray:
    Kh = h @ K.matrix()
    phi: np.ndarray = 0.5 * np.sum(h * Kh, axis=1)
    return phi


def _commands(kind: str, seed: int) -> np.ndarray | None:
    rng = np.random.default_rng(seed)
    if kind == "random":
        return smooth_random(rng, N, DT)
    if kind == "aggressive":
        return random_steps(rng, N, DT)
    if kind == "zero":
        return np.zeros((N, 2))
    return None


def _run(kind: str, seed: int, q0: tuple[float, ...], feedforward: bool) -> ClosedLoopResult:
    gains = TrackingGains(LAM, feedforward, 52.0)
    table = _commands(kind, seed)
    if table is not None:
        return closed_loop(q0, table, gains, CONFIG)  # type: ignore[arg-type]
    policy = (
        infeasible_policy(CONFIG) if kind == "infeasible" else device_perpendicular_policy(CONFIG)
    )
    return closed_loop(q0, policy, gains, CONFIG, steps=N)  # type: ignore[arg-type]


KINDS = ["random", "aggressive", "zero", "infeasible", "device-perpendicular"]


@pytest.mark.parametrize("feedforward", [True, False])
@pytest.mark.parametrize("kind", KINDS)
def test_grasp_potential_never_grows_beyond_the_discretisation_bound(
    kind: str, feedforward: bool
) -> None:
    """Per step, phi_h may grow only by what the zero-order hold adds to eq 14's decrease.

    With r = h(q+) - h(q) - dt (dh/dq) D_A u the arc-versus-tangent residual of one step,
    |r| <= R = dt^2/2 (|v1 w1| + |v2 w2| + L w2^2) (a chord of an arc deviates from its tangent by
    at most |v w| dt^2 / 2; the camera's lever arm L by L w2^2 dt^2 / 2). Since phi_h is
    quadratic, phi(h+) - phi(h) = -dt |uC|^2 + h^T K r + (1/2) dh^T K dh exactly, so

        phi(h+) - phi(h) <= -dt |uC|^2 + lmax(K) (|h| R + (dt |dh/dq D_A u| + R)^2 / 2).
    """
    lmax = float(np.linalg.eigvalsh(K.matrix())[-1])
    worst_growth = 0.0
    for seed in SEEDS:
        for q0 in (Q_SMALL_H, rest_pose(L=L)):
            run = _run(kind, seed, q0, feedforward)
            h = _h(run.q)
            phi = _phi(h)
            v1, w1, v2, w2 = run.u.T
            R = 0.5 * DT * DT * (np.abs(v1 * w1) + np.abs(v2 * w2) + L * w2 * w2)
            # dh/dq D_A u = (v1 c1 - v2 c2 + L s2 w2, v1 s1 - v2 s2 - L c2 w2)
            p1, p2 = run.q[:-1, 2], run.q[:-1, 5]
            first = np.hypot(
                v1 * np.cos(p1) - v2 * np.cos(p2) + L * np.sin(p2) * w2,
                v1 * np.sin(p1) - v2 * np.sin(p2) - L * np.cos(p2) * w2,
            )
            uC2 = np.sum(run.uC**2, axis=1)
            bound = -DT * uC2 + lmax * (np.hypot(*h[:-1].T) * R + 0.5 * (DT * first + R) ** 2)
            growth = np.diff(phi)
            assert np.all(growth <= bound + 1e-15), (kind, seed, float(np.max(growth - bound)))
            worst_growth = max(worst_growth, float(np.max(phi - phi[0])))
    # Stated figure: over 15 s of any of these commands phi_h never exceeds its start by more
    # than 1e-6 (K = 10 1/s: an |h| of 0.45 mm), measured at about 6e-7.
    assert worst_growth < 1e-6


@pytest.mark.parametrize("kind", KINDS)
def test_small_grasp_error_stays_small(kind: str) -> None:
    for seed in SEEDS:
        run = _run(kind, seed, Q_SMALL_H, True)
        norm_h = np.hypot(*_h(run.q).T)
        assert norm_h.max() <= norm_h[0] + 1e-9
        assert norm_h[-1] < 0.3e-3  # and it is driven down to the discretisation level


@pytest.mark.parametrize(
    "lam", [SymmetricGain(10.0, 0.0, 10.0), SymmetricGain(6.0, 2.0, 4.0)], ids=["diag", "full"]
)
def test_tracking_errors_decay_exponentially_for_a_feasible_command(lam: SymmetricGain) -> None:
    # A constant command is feasible once a = atan2(L wd, vd); from rest it is not yet, and eq 20
    # drives e to zero at rate lmin(Lambda): |e(t)| <= |e(0)| exp(-lmin t).
    n = 1500
    run = closed_loop(
        rest_pose(L=L), np.tile([0.01, 0.05], (n, 1)), TrackingGains(lam, True, 0.0), CONFIG
    )
    e = np.hypot(run.ev, run.ew)
    lmin = lam.min_eigenvalue()
    envelope = e[0] * np.exp(-0.97 * lmin * run.t) + 1e-9
    assert e[0] > 0.1
    assert np.all(e <= envelope)
    assert e[-1] < 1e-3 * e[0]
    if lam.k12 == 0.0:  # equal eigenvalues: the decay rate itself is lambda (Euler: +lambda dt/2)
        window = (run.t > 0.1) & (run.t < 1.0)
        slope = np.polyfit(run.t[window], np.log(e[window]), 1)[0]
        assert slope == pytest.approx(-lam.k11, rel=0.03)


def test_tracking_errors_decay_for_a_moving_feasible_command_with_feedforward() -> None:
    n = 5000
    t = np.arange(n) * DT
    master = np.column_stack([0.015 * np.sin(0.8 * t), 0.04 + 0.01 * np.cos(0.5 * t)])
    on = closed_loop(rest_pose(L=L), master, TrackingGains(LAM, True, 0.0), CONFIG)
    off = closed_loop(rest_pose(L=L), master, TrackingGains(LAM, False, 0.0), CONFIG)
    e_on = np.hypot(on.ev, on.ew)
    e_off = np.hypot(off.ev, off.ew)
    # The command starts feasible (straight ahead), so with feedforward e stays at the
    # discretisation level throughout: one step's change of a feasible command, O(dt).
    assert e_on[0] == 0.0
    assert e_on.max() < 5e-4
    late = t > 2.0
    # Without feedforward a lag remains (about |rate of command| / lambda); with it, almost none.
    assert e_off[late].max() > 10 * e_on[late].max()


@pytest.mark.parametrize("steps", [False, True], ids=["smooth", "jumps"])
@pytest.mark.parametrize("feedforward", [True, False])
def test_relative_heading_stays_within_the_command_cone(steps: bool, feedforward: bool) -> None:
    # Driving commands whose scaled direction atan2(L wd, vd) stays within +-45 degrees: a
    # follows it and never leaves the cone (so |phi1 - phi2| < pi holds with a wide margin).
    cone = math.pi / 4
    for seed in SEEDS:
        master = driving(np.random.default_rng(seed), N, DT, cone, steps)
        run = closed_loop(rest_pose(L=L), master, TrackingGains(LAM, feedforward, 0.0), CONFIG)
        a = run.q[:, 2] - run.q[:, 5]
        assert np.abs(a).max() <= cone + 0.01


@pytest.mark.parametrize("kind", ["zero", "infeasible"])
def test_relative_heading_kept_for_zero_and_infeasible_commands(kind: str) -> None:
    run = _run(kind, 0, Q_SMALL_H, True)
    a = run.q[:, 2] - run.q[:, 5]
    assert np.abs(a).max() < 0.11  # only the grasp control moves; a stays near its 0.1 start
    assert np.all(run.mode == Mode.STOPPED)


def test_a_command_turning_through_reverse_leaves_the_seed_assumption() -> None:
    # The seed's |phi1 - phi2| < pi does not follow from phi_h (h does not involve phi1). A
    # command that sweeps round through reverse drags a with it past pi. Documented limit.
    n = 15000
    t = np.arange(n) * DT
    angle = 0.5 * t  # the handle circles once in 12.6 s
    master = 0.04 * np.column_stack([np.sin(angle), np.cos(angle)])
    run = closed_loop(rest_pose(L=L), master, TrackingGains(LAM, True, 0.0), CONFIG)
    a = run.q[:, 2] - run.q[:, 5]
    assert np.abs(a).max() > math.pi
    assert np.hypot(*_h(run.q).T).max() < 1e-3  # the grasp holds all the same


def test_bootstrapping_starts_from_rest_and_a_zero_command_stops() -> None:
    n_drive, n_stop = 1000, 1500
    master = np.vstack([np.tile([0.005, 0.05], (n_drive, 1)), np.zeros((n_stop, 2))])
    run = closed_loop(rest_pose(L=L), master, TrackingGains(LAM, True, 52.0), CONFIG)
    assert run.mode[0] == Mode.BOOTSTRAPPED
    assert run.u[0, 0] > 0.1  # robot 1 drives at once
    moved = np.hypot(run.q[n_drive, 0] - run.q[0, 0], run.q[n_drive, 1] - run.q[0, 1])
    assert moved > 0.3
    stopped = np.flatnonzero(run.mode == Mode.STOPPED)
    assert stopped.size
    assert stopped[0] > n_drive  # it stops after the command does ...
    assert stopped[0] - n_drive < 0.8 / DT  # ... once u1L has decayed below 1 mm/s (ln(200)/10 s)
    assert np.all(run.mode[stopped[0] :] == Mode.STOPPED)  # and stays stopped
    tail = run.q[stopped[0] + 1 :]
    assert np.abs(tail - tail[0]).max() < 1e-4
    assert np.abs(run.uL[stopped[0] :]).max() == 0.0
