"""Simulated motion capture: noisy, late frames of the true poses, with dropouts."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

import numpy as np

from devices.interfaces import PoseFrame
from devices.sim.profiles import MocapProfile

Pose6 = tuple[float, float, float, float, float, float]


def dropout_mask(p: MocapProfile, frames: int, rng: np.random.Generator) -> np.ndarray:
    """Boolean (frames,) array, True where the frame is dropped: single frames with
    ``drop_probability``, and bursts starting with ``burst_probability`` lasting 2 frames up to
    ``burst_max`` s (uniform)."""
    drop = rng.random(frames) < p.drop_probability
    longest = max(2, int(p.burst_max * p.rate_hz))
    starts = np.flatnonzero(rng.random(frames) < p.burst_probability)
    lengths = rng.integers(2, longest + 1, size=starts.size)
    for s, n in zip(starts.tolist(), lengths.tolist(), strict=True):
        drop[s : s + n] = True
    return drop


class SimMocap:
    """MotionCapture over the true poses given by ``truth()``; call :meth:`capture` at the frame
    rate (the trial loop schedules it) and :meth:`poll` whenever."""

    def __init__(
        self,
        profile: MocapProfile,
        truth: Callable[[], Pose6],
        rng: np.random.Generator,
        duration_s: float,
        *,
        lists: bool = True,
    ) -> None:
        self.profile = profile
        self.rate_hz = profile.rate_hz
        self._truth = truth
        n = int(duration_s * profile.rate_hz) + 2
        noise_rng, drop_rng = rng.spawn(2)
        scale = np.array([profile.position_noise, profile.position_noise, profile.yaw_noise] * 2)
        #: every frame's noise (n, 6) and the two robots' dropouts (n,), drawn up front (the
        #: compiled loop reads these arrays; the Python loop lists of them: ``lists``)
        self.noise = noise_rng.normal(size=(n, 6)) * scale
        self.drop1 = dropout_mask(profile, n, drop_rng)
        self.drop2 = dropout_mask(profile, n, drop_rng)
        self._noise = self.noise.tolist() if lists else []
        self._drop1 = self.drop1.tolist() if lists else []
        self._drop2 = self.drop2.tolist() if lists else []
        self._latency_ns = round(profile.latency * 1e9)
        self._queue: deque[PoseFrame] = deque()
        self._k = 0

    def capture(self, now_ns: int) -> tuple[PoseFrame, PoseFrame]:
        """Take one frame of both robots now; it becomes available after the latency."""
        k = self._k if self._k < len(self._noise) else len(self._noise) - 1
        self._k += 1
        q = self._truth()
        e = self._noise[k]
        wrap = math.pi
        yaw1 = (q[2] + e[2] + wrap) % (2 * wrap) - wrap  # VICON reports wrapped angles
        yaw2 = (q[5] + e[5] + wrap) % (2 * wrap) - wrap
        f1 = PoseFrame(1, now_ns, q[0] + e[0], q[1] + e[1], yaw1, not self._drop1[k])
        f2 = PoseFrame(2, now_ns, q[3] + e[3], q[4] + e[4], yaw2, not self._drop2[k])
        self._queue.append(f1)
        self._queue.append(f2)
        return f1, f2

    def drain_into(self, now_ns: int, sink: Callable[[PoseFrame], None]) -> None:
        """Hand every frame due by ``now_ns`` to ``sink`` (:meth:`poll` without the list)."""
        queue = self._queue
        lat = self._latency_ns
        while queue and queue[0].t_ns + lat <= now_ns:
            sink(queue.popleft())

    def poll(self, now_ns: int) -> list[PoseFrame]:
        """Frames whose delivery time has come, oldest first."""
        out = []
        queue = self._queue
        lat = self._latency_ns
        while queue and queue[0].t_ns + lat <= now_ns:
            out.append(queue.popleft())
        return out
