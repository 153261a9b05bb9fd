"""Master-device command generators for the closed-loop tests (device workspace +-8 cm)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from controller.feedback import feasible_direction
from controller.step import ControllerConfig

WORKSPACE = 0.08  # m, about the Omega 3's horizontal half-range


def smooth_random(
    rng: np.random.Generator, n: int, dt: float, bandwidth: float = 2.0, forward_only: bool = False
) -> np.ndarray:
    """Band-limited random positions: white noise through a critically damped 2nd-order filter
    (a hand on a device has a few hertz of bandwidth), clipped to the workspace."""
    wn = 2 * math.pi * bandwidth
    p = np.zeros(2)
    v = np.zeros(2)
    out = np.empty((n, 2))
    noise = rng.normal(scale=2 * WORKSPACE, size=(n, 2))
    for k in range(n):
        acc = wn * wn * (noise[k] - p) - 2 * wn * v
        v = v + acc * dt
        p = p + v * dt
        out[k] = p
    out = np.clip(out, -WORKSPACE, WORKSPACE)
    if forward_only:
        out[:, 1] = np.abs(out[:, 1])
    return out


def random_steps(
    rng: np.random.Generator, n: int, dt: float, hold: float = 0.3, forward_only: bool = False
) -> np.ndarray:
    """Aggressive commands: jumps to random points of the workspace edge every ``hold`` s."""
    k_hold = max(1, round(hold / dt))
    m = -(-n // k_hold)
    angle = rng.uniform(0.0, math.pi if forward_only else 2 * math.pi, size=m)
    pts = WORKSPACE * np.column_stack([np.cos(angle), np.sin(angle)])
    return np.repeat(pts, k_hold, axis=0)[:n]


def driving(rng: np.random.Generator, n: int, dt: float, cone: float, steps: bool) -> np.ndarray:
    """Driving-like commands: forward speed dominant, the scaled command angle
    ``atan2(L wd, vd)`` within +-``cone`` rad; smooth (2 Hz) or jumping every 0.3 s."""
    config = ControllerConfig()
    if steps:
        k_hold = round(0.3 / dt)
        m = -(-n // k_hold)
        theta = np.repeat(rng.uniform(-cone, cone, size=m), k_hold)[:n]
        rho = np.repeat(rng.uniform(0.05, 0.3, size=m), k_hold)[:n]
    else:
        raw = smooth_random(rng, n, dt)
        theta = cone * np.tanh(3.0 * raw[:, 0] / WORKSPACE)
        rho = 0.05 + 0.25 * np.abs(raw[:, 1]) / WORKSPACE
    vd = rho * np.cos(theta)
    wd = rho * np.sin(theta) / config.L
    return np.column_stack([wd / config.eta2, vd / config.eta1])


Policy = Callable[[float, tuple[float, float, float, float, float, float]], tuple[float, float]]


def infeasible_policy(config: ControllerConfig, magnitude: float = 0.3) -> Policy:
    """A command with no feasible component at all: (vd, L wd) along the infeasible direction
    (sin a, -cos a) of eq 21, so ubar = 0 whatever the configuration."""

    def policy(t: float, q: tuple[float, float, float, float, float, float]) -> tuple[float, float]:
        a = q[2] - q[5]
        vd = magnitude * math.sin(a)
        wd = -magnitude * math.cos(a) / config.L
        return (wd / config.eta2, vd / config.eta1)

    return policy


def device_perpendicular_policy(config: ControllerConfig, magnitude: float = 0.05) -> Policy:
    """A command perpendicular to e_f in the device space: infeasible in the device metric,
    which differs from eq 21's unless eta1 = L eta2, so it still has a feasible component."""

    def policy(t: float, q: tuple[float, float, float, float, float, float]) -> tuple[float, float]:
        a = q[2] - q[5]
        fx, fy = feasible_direction(math.cos(a), math.sin(a), config.eta1, config.eta2, config.L)
        return (magnitude * fy, -magnitude * fx)

    return policy
