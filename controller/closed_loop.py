"""The controller closed on the exact kinematics: the bare loop used by tests, demo and benchmark.

The robots follow their commands exactly (eq 3 under a zero-order hold, integrated as arcs) and
the controller measures the true configuration, with the camera robot's turning rate taken as the
rate it turned at over the last period. Devices, delays and noise belong to the simulated lab.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from controller.kinematics import Vector, product_step
from controller.step import (
    ControllerConfig,
    ControllerState,
    TrackingGains,
    controller_step,
)

Pose = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class ClosedLoopResult:
    """Samples of one closed-loop run; row k is the controller step at ``t[k]``.

    ``q`` has one more row than the others: the configuration after the last step.
    """

    t: Vector  #: (N,) s
    q: Vector  #: (N+1, 6) m, rad
    master: Vector  #: (N, 2) xh, yh in m
    u: Vector  #: (N, 4) v1, w1, v2, w2
    uL: Vector  #: (N, 2)
    uC: Vector  #: (N, 2)
    ev: Vector  #: (N,) m/s
    ew: Vector  #: (N,) rad/s
    d: Vector  #: (N, 2) m
    tau_h: Vector  #: (N, 2) N
    mode: Vector  #: (N,) int, see controller.step.Mode


MasterPolicy = Callable[[float, Pose], tuple[float, float]]


def closed_loop(
    q0: Pose,
    master: ArrayLike | MasterPolicy,
    gains: TrackingGains | Callable[[float], TrackingGains],
    config: ControllerConfig,
    state: ControllerState | None = None,
    steps: int | None = None,
) -> ClosedLoopResult:
    """Run controller steps of ``config.dt`` s on the exact kinematics.

    Parameters
    ----------
    q0 : initial configuration (x1, y1, phi1, x2, y2, phi2), m and rad
    master : (N, 2) master positions (xh, yh) in m, one row per step; or a function of the time
        in s and the configuration returning them (then ``steps`` says how many)
    gains : gains in force, or a function of the time in s returning them (e.g. a schedule)
    config : controller parameters
    state : initial controller state; at rest (``ControllerState()``) by default
    steps : number of steps when ``master`` is a function
    """
    dt = config.dt
    policy: MasterPolicy | None = None
    if callable(master):
        if steps is None:
            raise ValueError("closed_loop: steps is required when master is a function")
        policy, n, table_in = master, steps, None
    else:
        table_in = np.asarray(master, dtype=float).reshape(-1, 2)
        n = len(table_in)
    gains_at = gains if callable(gains) else None
    fixed = gains if isinstance(gains, TrackingGains) else None
    st = ControllerState() if state is None else state
    q: Pose = tuple(float(v) for v in q0)  # type: ignore[assignment]
    phi2_rate = 0.0
    qs = [q]
    rows = []
    commands_in = table_in.tolist() if table_in is not None else None
    commands_out = []
    for k in range(n):
        t = k * dt
        if commands_in is not None:
            xh, yh = commands_in[k]
        else:
            assert policy is not None
            xh, yh = policy(t, q)
            commands_out.append((xh, yh))
        g = gains_at(t) if gains_at is not None else fixed
        assert g is not None
        out = controller_step(q, phi2_rate, xh, yh, g, config, st)
        st = out.state
        u = out.u
        q = product_step(q, u, dt)
        phi2_rate = u[3]
        qs.append(q)
        rows.append(u + out.uL + out.uC + (out.ev, out.ew) + out.d + out.tau_h + (out.mode,))
    table = np.array(rows, dtype=float).reshape(n, 15)
    return ClosedLoopResult(
        t=np.arange(n, dtype=np.float64) * dt,
        q=np.array(qs),
        master=table_in if table_in is not None else np.array(commands_out).reshape(n, 2),
        u=table[:, 0:4],
        uL=table[:, 4:6],
        uC=table[:, 6:8],
        ev=table[:, 8],
        ew=table[:, 9],
        d=table[:, 10:12],
        tau_h=table[:, 12:14],
        mode=table[:, 14].astype(int),
    )


def rest_pose(x2: float = 0.0, y2: float = 0.0, phi: float = 0.0, L: float = 0.575) -> Pose:
    """Both robots heading ``phi`` with robot 1 exactly ``L`` ahead of robot 2 (h(q) = 0)."""
    return (x2 + L * math.cos(phi), y2 + L * math.sin(phi), phi, x2, y2, phi)
