"""Simulated master device: a 2-DOF handle with mass, damping and a workspace edge."""

from __future__ import annotations

import math

from devices.sim.profiles import MasterProfile


class SimMaster:
    """MasterDevice whose handle is moved by an external (hand) force each step.

    ``m x'' = F_hand + F_device - c x' + F_wall``, integrated by semi-implicit Euler at the device
    rate; the device force is held between :meth:`apply_force` calls and limited to the force
    limit; the edge of the circular workspace is a stiff spring.
    """

    def __init__(self, profile: MasterProfile, rate_hz: int) -> None:
        self.profile = profile
        self.force_limit = profile.force_limit
        self.dt = 1.0 / rate_hz
        self.x = 0.0
        self.y = 0.0
        self.vx = 0.0
        self.vy = 0.0
        self.fx = 0.0
        self.fy = 0.0

    # MasterDevice
    def read(self, now_ns: int) -> tuple[float, float]:
        """Handle position quantised to the encoder resolution, m."""
        res = self.profile.resolution
        if res > 0:
            return math.floor(self.x / res + 0.5) * res, math.floor(self.y / res + 0.5) * res
        return self.x, self.y

    def apply_force(self, now_ns: int, fx: float, fy: float) -> None:
        """Set the device force (N), limited in norm to the force limit."""
        lim = self.force_limit
        if fx * fx + fy * fy > lim * lim:
            n = math.hypot(fx, fy)
            fx, fy = fx * lim / n, fy * lim / n
        self.fx, self.fy = fx, fy

    def force(self) -> tuple[float, float]:
        """The device force in effect, N."""
        return self.fx, self.fy

    def hold_force(self, fx: float, fy: float) -> None:
        """Set a device force already within the limit (the simulation's fast path)."""
        self.fx, self.fy = fx, fy

    # Physics
    def advance(self, hand_fx: float, hand_fy: float) -> None:
        """One device step under the hand's force (N)."""
        p = self.profile
        fx = hand_fx + self.fx - p.damping * self.vx
        fy = hand_fy + self.fy - p.damping * self.vy
        r = math.hypot(self.x, self.y)
        if r > p.workspace_radius:
            k = p.wall_stiffness * (r - p.workspace_radius) / r
            fx -= k * self.x
            fy -= k * self.y
        dt = self.dt
        self.vx += fx / p.mass * dt
        self.vy += fy / p.mass * dt
        self.x += self.vx * dt
        self.y += self.vy * dt
