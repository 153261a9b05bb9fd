"""Simulated robots: the true kinematics of both robots from wheel-level commands."""

from __future__ import annotations

import math
from collections import deque
from itertools import accumulate

import numpy as np

from devices.robot_model import DriveGeometry
from devices.sim.profiles import RobotProfile

Pose6 = tuple[float, float, float, float, float, float]


#: math.erf over an array (numpy has no erf; scipy.special's import costs a trial 0.15 s)
_ERF = np.frompyfunc(math.erf, 1, 1)


def traction(
    rng: np.random.Generator, n: int, dt: float, std: float, tau: float, shape: str = "normal"
) -> np.ndarray:
    """``n`` steps of four wheels' traction variation: Ornstein-Uhlenbeck processes of
    stationary std ``std`` and correlation time ``tau`` s, started from their stationary law,
    drawn exactly every 10 ms and interpolated linearly between (numpy only: importing
    scipy.signal here would cost a trial seconds of start-up).

    ``shape="uniform"`` maps each value x through the normal distribution function, to
    ``sqrt(3) std erf(x / (sqrt(2) std))``: a uniform law of the same std within +-sqrt(3) std,
    whose correlation at a lag is ``(6/pi) asin(rho/2)`` for the process's ``rho`` (at most 0.02
    less). The same random numbers either way."""
    every = max(1, round(0.01 / dt))
    m = n // every + 2
    a = math.exp(-dt * every / tau)
    kicks = rng.normal(0.0, std * math.sqrt(1.0 - a * a), size=(m, 4))
    x = rng.normal(0.0, std, size=4).tolist()

    def step(v: float, k: float) -> float:
        return a * v + k

    # each wheel's recursion x <- a x + kick, in Python floats (the same numbers as ever)
    c = np.array([list(accumulate(kicks[1:, i].tolist(), step, initial=x[i])) for i in range(4)]).T
    if shape == "uniform":
        bound, scale = math.sqrt(3.0) * std, 1.0 / (math.sqrt(2.0) * std)
        c = bound * np.asarray(_ERF(c * scale), dtype=np.float64)
    elif shape != "normal":
        raise ValueError(f"traction shape: must be 'normal' or 'uniform', got {shape!r}")
    at = np.arange(n) / every
    grid = np.arange(m, dtype=float)
    return np.column_stack([np.interp(at, grid, c[:, i]) for i in range(4)])


class SimRobots:
    """Both robots, integrated at the plant rate.

    A command (v, w) per robot becomes wheel speeds (clipped to the limit), is quantised like a
    PWM duty cycle, reaches the wheels after the radio latency, and the wheels follow it with a
    first-order lag. Wheel slip scales each wheel's ground speed by a random factor, and a
    profile's speed error (none in the built-in ones) adds to it. Between plant steps each robot
    moves along the exact arc of its wheel speeds.
    """

    def __init__(
        self,
        profile: RobotProfile,
        q0: Pose6,
        rate_hz: int,
        rng: np.random.Generator,
        duration_s: float,
        *,
        lists: bool = True,
    ) -> None:
        self.profile = profile
        self.geometry = DriveGeometry(
            profile.wheel_radius, profile.track, profile.wheel_speed_limit
        )
        self.q: list[float] = [float(v) for v in q0]
        self.dt = 1.0 / rate_hz
        tau = profile.motor_time_constant
        self._lag = 1.0 - math.exp(-self.dt / tau) if tau > 0 else 1.0
        self.wheels = [0.0, 0.0, 0.0, 0.0]  # actual (l1, r1, l2, r2), rad/s
        self._target = [0.0, 0.0, 0.0, 0.0]
        self._latency_ns = round(profile.radio_latency * 1e9)
        self._pending: deque[tuple[int, list[float]]] = deque()
        n = int(duration_s * rate_hz) + 2
        slip = None
        if profile.slip_std > 0:
            slip = 1.0 - np.abs(rng.normal(0.0, profile.slip_std, size=(n, 4)))
        if profile.traction_std > 0:  # drawn after the fast slip, so that stream is unchanged
            p = profile
            wander = traction(rng, n, self.dt, p.traction_std, p.traction_time, p.traction_shape)
            slip = (np.ones((n, 4)) if slip is None else slip) * (1.0 + wander)
        #: the wheels' ground-speed factors per plant step (n, 4), None: none (the compiled loop
        #: reads this array; the Python loop a list of it, faster to index: ``lists``)
        self.slip = slip
        self._slip = slip.tolist() if slip is not None and lists else None
        offset = None
        if profile.speed_error_std > 0:  # drawn last, so the streams before it are unchanged
            p = profile
            if not p.speed_error_onset > 0:
                raise ValueError(f"speed_error_onset: must be > 0 rad/s, got {p.speed_error_onset}")
            offset = traction(rng, n, self.dt, p.speed_error_std, p.speed_error_time, "uniform")
        #: the error added to each wheel's speed per plant step (n, 4), rad/s, at and above the
        #: onset speed (below it in proportion); None: none (the compiled loop reads the array)
        self.offset = offset
        self._offset = offset.tolist() if offset is not None and lists else None
        self._onset = profile.speed_error_onset
        self._k = 0
        self._wheel = (profile.wheel_radius, 0.5 * profile.track, profile.wheel_speed_limit)
        levels = profile.pwm_levels
        self._pwm_step = 2.0 * profile.wheel_speed_limit / (levels - 1) if levels >= 2 else 0.0

    # RobotDrive
    def send(self, now_ns: int, u: tuple[float, float, float, float]) -> None:
        """Command (v1, w1, v2, w2); delivered after the radio latency."""
        r, half, lim = self._wheel
        v1, w1, v2, w2 = u
        target = [
            (v1 - half * w1) / r,
            (v1 + half * w1) / r,
            (v2 - half * w2) / r,
            (v2 + half * w2) / r,
        ]
        step = self._pwm_step
        for i in range(4):
            w = target[i]
            w = lim if w > lim else -lim if w < -lim else w  # the amplifier's speed limit
            if step:  # the PWM duty cycle's steps (quantise() written out)
                w = int((w + lim) / step + 0.5) * step - lim
            target[i] = w
        if self._latency_ns:
            self._pending.append((now_ns + self._latency_ns, target))
        else:
            self._target = target

    def fault(self) -> str | None:
        """A simulated link never fails."""
        return None

    def stop(self, now_ns: int) -> None:
        """Both robots to standstill (after the radio latency, like any command)."""
        self.send(now_ns, (0.0, 0.0, 0.0, 0.0))

    # Plant
    def advance(self, now_ns: int) -> None:
        """One plant step of ``dt`` s from ``now_ns`` (the hot loop: written out by hand)."""
        pending = self._pending
        while pending and pending[0][0] <= now_ns:
            self._target = pending.popleft()[1]
        lag = self._lag
        w = self.wheels
        t = self._target
        w[0] += lag * (t[0] - w[0])
        w[1] += lag * (t[1] - w[1])
        w[2] += lag * (t[2] - w[2])
        w[3] += lag * (t[3] - w[3])
        l1, r1, l2, r2 = w
        slip = self._slip
        if slip is not None and self._k < len(slip):
            s = slip[self._k]
            l1, r1, l2, r2 = l1 * s[0], r1 * s[1], l2 * s[2], r2 * s[3]
        offset = self._offset
        if offset is not None and self._k < len(offset):
            e, onset = offset[self._k], self._onset  # each wheel's servo error, faded near 0
            l1 += e[0] * min(1.0, abs(w[0]) / onset)
            r1 += e[1] * min(1.0, abs(w[1]) / onset)
            l2 += e[2] * min(1.0, abs(w[2]) / onset)
            r2 += e[3] * min(1.0, abs(w[3]) / onset)
        self._k += 1
        g = self.geometry
        rad = 0.5 * g.wheel_radius
        turn = g.wheel_radius / g.track
        q = self.q
        dt = self.dt
        # controller.kinematics.unicycle_step for both robots, written out (the plant's hot loop;
        # tests/devices/test_sim_robots.py checks the two agree).
        sin, cos = math.sin, math.cos
        v = rad * (l1 + r1)
        rate = turn * (r1 - l1)
        half = 0.5 * rate * dt
        sinc = 1.0 - half * half / 6.0 if -1e-4 < half < 1e-4 else sin(half) / half
        chord = v * dt * sinc
        mid = q[2] + half
        q[0] += chord * cos(mid)
        q[1] += chord * sin(mid)
        q[2] += rate * dt
        v = rad * (l2 + r2)
        rate = turn * (r2 - l2)
        half = 0.5 * rate * dt
        sinc = 1.0 - half * half / 6.0 if -1e-4 < half < 1e-4 else sin(half) / half
        chord = v * dt * sinc
        mid = q[5] + half
        q[3] += chord * cos(mid)
        q[4] += chord * sin(mid)
        q[5] += rate * dt

    def configuration(self) -> list[float]:
        """The true configuration as the live list (read it, never change it): no copy, for the
        loop's 500 Hz and 100 Hz readers."""
        return self.q

    def pose(self) -> Pose6:
        """The true configuration."""
        q = self.q
        return (q[0], q[1], q[2], q[3], q[4], q[5])
