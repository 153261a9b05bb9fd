"""The pose pipeline: motion-capture frames in, a smooth estimate of both robots out.

The seed "implement[s] some simple estimation and low-pass filtering algorithms to address sudden
occasional data missing from the MOCAP system" (Section 4.1). Here that is, per robot and per
coordinate (x, y, unwrapped yaw), a critically damped alpha-beta tracker that coasts on its velocity
through missing frames, with a first-order low-pass filter on the velocity it reports. Queries
extrapolate to the asking time, which also makes up for the motion-capture latency. The same
pipeline serves the simulated and the real motion capture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from devices.interfaces import PoseFrame


@dataclass(frozen=True, slots=True)
class PoseFilterConfig:
    """Tracker gains and limits.

    alpha : position correction per frame (beta follows as alpha^2 / (2 - alpha), the
        critically damped choice)
    velocity_cutoff_hz : cut-off of the low-pass filter on the reported velocity
    max_coast_s : after this long without a valid frame the estimate is declared stale
    dead_reckoning : through missing frames, move a robot by the commands it was sent (when the
        loop tells them, :meth:`PoseEstimator.command`) rather than on its last velocity, and
        restart its velocity from them when it is seen again
    """

    alpha: float = 0.5
    velocity_cutoff_hz: float = 20.0
    max_coast_s: float = 0.25
    dead_reckoning: bool = True


class _Track:
    __slots__ = ("cmd", "cmd_t", "dr", "dr_t", "missing_since", "prev", "t", "v", "vf", "x")

    def __init__(self) -> None:
        self.t = -1  # ns of the last frame, -1 before the first valid frame
        self.x = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.vf = [0.0, 0.0, 0.0]
        self.missing_since = -1
        self.cmd: tuple[float, float] | None = None  # the last (v, w) sent, once known
        self.cmd_t = -1  # ns it was sent
        self.prev: tuple[float, float] | None = None  # the one before it
        self.dr = [0.0, 0.0, 0.0]  # dead-reckoned pose through missing frames, at dr_t
        self.dr_t = -1  # ns; -1: not dead-reckoning


def _arc(pose: list[float], v: float, w: float, dt: float) -> None:
    """Move ``pose`` (x, y, yaw) in place along the arc of (v, w) for ``dt`` s."""
    half = 0.5 * w * dt
    sinc = 1.0 - half * half / 6.0 if -1e-4 < half < 1e-4 else math.sin(half) / half
    chord, mid = v * dt * sinc, pose[2] + half
    pose[0] += chord * math.cos(mid)
    pose[1] += chord * math.sin(mid)
    pose[2] += w * dt


class PoseEstimator:
    """Estimates of robots 1 and 2 from their frames (fed in time order, per robot)."""

    def __init__(self, config: PoseFilterConfig | None = None) -> None:
        self.config = config or PoseFilterConfig()
        a = self.config.alpha
        self._alpha = a
        self._beta = a * a / (2.0 - a)
        self._tracks = {1: _Track(), 2: _Track()}
        self._gain_dt = -1.0
        self._gain = 0.0
        self.frames_seen = 0
        self.frames_missing = 0
        self._reckon = self.config.dead_reckoning

    def command(self, now_ns: int, u: tuple[float, float, float, float]) -> None:
        """The commands (v1, w1, v2, w2) the robots were sent at ``now_ns``, for dead reckoning
        through missing frames."""
        if not self._reckon:
            return
        for tr, v, w in ((self._tracks[1], u[0], u[1]), (self._tracks[2], u[2], u[3])):
            if tr.dr_t >= 0 and tr.cmd is not None and now_ns > tr.dr_t:
                _arc(tr.dr, tr.cmd[0], tr.cmd[1], (now_ns - tr.dr_t) * 1e-9)
                tr.dr_t = now_ns
            tr.prev, tr.cmd, tr.cmd_t = tr.cmd, (v, w), now_ns

    def update(self, frame: PoseFrame) -> None:
        """Take one frame (valid or dropped)."""
        robot, t_ns, fx, fy, fyaw, valid = frame
        tr = self._tracks[robot]
        self.frames_seen += 1
        if not valid:
            self.frames_missing += 1
            if tr.t >= 0 and tr.missing_since < 0:
                tr.missing_since = t_ns
                if self._reckon and tr.cmd is not None:  # from the last frame's estimate on
                    tr.dr, tr.dr_t = list(tr.x), tr.t
                    if tr.prev is not None and tr.cmd_t > tr.t:  # sent before the latest one
                        _arc(tr.dr, tr.prev[0], tr.prev[1], (tr.cmd_t - tr.t) * 1e-9)
                        tr.dr_t = tr.cmd_t
            return
        if tr.dr_t >= 0:  # seen again after dead reckoning: restart from the commands
            near = self._reckoned(tr, t_ns)[2]  # the yaw, unwrapped next to the reckoned one
            yaw = near + (fyaw - near + math.pi) % (2.0 * math.pi) - math.pi
            tr.dr_t = -1
            v, w = tr.cmd  # type: ignore[misc]
            tr.t, tr.x, tr.missing_since = t_ns, [fx, fy, yaw], -1
            tr.v = [v * math.cos(yaw), v * math.sin(yaw), w]
            tr.vf = list(tr.v)
            return
        if tr.t < 0:
            tr.t = t_ns
            tr.x = [fx, fy, fyaw]
            tr.missing_since = -1
            return
        dt = (t_ns - tr.t) * 1e-9
        if dt <= 0.0:
            return
        alpha, beta = self._alpha, self._beta
        if abs(dt - self._gain_dt) > 1e-6:  # frames come at a fixed rate: compute the gain once
            self._gain_dt = dt
            self._gain = 1.0 - math.exp(-2.0 * math.pi * self.config.velocity_cutoff_hz * dt)
        gain = self._gain
        x, v, vf = tr.x, tr.v, tr.vf
        # x, y, then yaw (measured wrapped, estimated unwrapped), written out for speed.
        pred = x[0] + v[0] * dt
        r = fx - pred
        x[0] = pred + alpha * r
        v[0] += beta * r / dt
        vf[0] += gain * (v[0] - vf[0])
        pred = x[1] + v[1] * dt
        r = fy - pred
        x[1] = pred + alpha * r
        v[1] += beta * r / dt
        vf[1] += gain * (v[1] - vf[1])
        pred = x[2] + v[2] * dt
        r = (fyaw - pred + math.pi) % (2.0 * math.pi) - math.pi
        x[2] = pred + alpha * r
        v[2] += beta * r / dt
        vf[2] += gain * (v[2] - vf[2])
        tr.t = t_ns
        tr.missing_since = -1

    def ready(self) -> bool:
        """True once both robots have been seen."""
        return self._tracks[1].t >= 0 and self._tracks[2].t >= 0

    def stale(self, now_ns: int) -> bool:
        """True if either robot has been missing for longer than ``max_coast_s``."""
        limit = int(self.config.max_coast_s * 1e9)
        return any(tr.t < 0 or now_ns - tr.t > limit for tr in self._tracks.values())

    def _reckoned(self, tr: _Track, now_ns: int) -> tuple[float, float, float]:
        if tr.dr_t >= 0 and tr.cmd is not None:
            pose = list(tr.dr)
            _arc(pose, tr.cmd[0], tr.cmd[1], max(0, now_ns - tr.dr_t) * 1e-9)
            return pose[0], pose[1], pose[2]
        dt = (now_ns - tr.t) * 1e-9 if tr.t >= 0 else 0.0
        x, v = tr.x, tr.vf
        return x[0] + v[0] * dt, x[1] + v[1] * dt, x[2] + v[2] * dt

    def pose(self, robot: int, now_ns: int) -> tuple[float, float, float]:
        """(x m, y m, yaw rad, unwrapped) of a robot extrapolated to ``now_ns`` (dead-reckoned on
        its commands while it is missing)."""
        tr = self._tracks[robot]
        if tr.dr_t >= 0:
            return self._reckoned(tr, now_ns)
        dt = (now_ns - tr.t) * 1e-9 if tr.t >= 0 else 0.0
        x, v = tr.x, tr.vf
        return x[0] + v[0] * dt, x[1] + v[1] * dt, x[2] + v[2] * dt

    def yaw_rate(self, robot: int) -> float:
        """Filtered yaw rate of a robot, rad/s."""
        return self._tracks[robot].vf[2]

    def rates(self, robot: int) -> tuple[float, float, float]:
        """Filtered (vx m/s, vy m/s, yaw rate rad/s) of a robot."""
        return tuple(self._tracks[robot].vf)  # type: ignore[return-value]

    def configuration(self, now_ns: int) -> tuple[float, float, float, float, float, float]:
        """The controller's q = (x1, y1, phi1, x2, y2, phi2) at ``now_ns``."""
        a, b = self._tracks[1], self._tracks[2]
        if a.dr_t >= 0 or b.dr_t >= 0:
            return (*self._reckoned(a, now_ns), *self._reckoned(b, now_ns))
        da = (now_ns - a.t) * 1e-9
        db = (now_ns - b.t) * 1e-9
        xa, va, xb, vb = a.x, a.vf, b.x, b.vf
        return (
            xa[0] + va[0] * da, xa[1] + va[1] * da, xa[2] + va[2] * da,
            xb[0] + vb[0] * db, xb[1] + vb[1] * db, xb[2] + vb[2] * db,
        )  # fmt: skip
