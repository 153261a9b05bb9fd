"""The pose pipeline bridges motion-capture dropouts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices.interfaces import PoseFrame
from devices.pose import PoseEstimator


def _circle(t: float, v: float = 0.3, w: float = 1.0) -> tuple[float, float, float]:
    # A robot on a circle of radius v / w, starting at the origin heading +x.
    r = v / w
    return r * math.sin(w * t), r * (1 - math.cos(w * t)), w * t


def _feed(
    est: PoseEstimator, drop: set[int], noise: float, rng: np.random.Generator, n: int
) -> list[float]:
    errors = []
    for k in range(n):
        t_ns = round(k * 1e9 / 240)
        x, y, yaw = _circle(k / 240)
        wrapped = (yaw + math.pi) % (2 * math.pi) - math.pi
        e = rng.normal(0, noise, 3) if noise else np.zeros(3)
        for robot in (1, 2):
            est.update(
                PoseFrame(robot, t_ns, x + e[0], y + e[1], wrapped + e[2] * 10, k not in drop)
            )
        if k in drop or k - 1 in drop:
            px, py, _ = est.pose(1, t_ns)
            errors.append(math.hypot(px - x, py - y))
    return errors


def test_estimator_bridges_a_100_ms_burst_and_single_drops() -> None:
    rng = np.random.default_rng(3)
    burst = set(range(400, 424))  # 24 frames = 100 ms
    singles = {500, 520, 521, 700}
    est = PoseEstimator()
    errors = _feed(est, burst | singles, 0.0002, rng, 900)
    # Coasting on the velocity through 100 ms at 0.3 m/s and 1 rad/s (0.3 m/s^2 centripetal):
    # the constant-velocity guess is off by a t^2 / 2 = 1.5 mm at the end.
    assert max(errors) < 2.5e-3
    assert est.frames_missing == 2 * len(burst | singles)
    # After the gap the estimate is back within noise.
    t_ns = round(899 * 1e9 / 240)
    x, y, yaw = _circle(899 / 240)
    px, py, pyaw = est.pose(1, t_ns)
    assert math.hypot(px - x, py - y) < 1e-3
    assert pyaw == pytest.approx(yaw, abs=0.01)  # unwrapped through several turns... of 3.7 rad
    assert est.rates(1)[2] == pytest.approx(1.0, abs=0.05)


def test_estimator_unwraps_yaw_and_extrapolates_for_latency() -> None:
    est = PoseEstimator()
    rng = np.random.default_rng(0)
    _feed(est, set(), 0.0, rng, 240 * 5)  # 5 s: 5 rad, across the +-pi wrap
    t_last = round((240 * 5 - 1) * 1e9 / 240)
    ahead = t_last + 5_000_000  # ask 5 ms after the last frame
    x, y, yaw = _circle(ahead * 1e-9)
    px, py, pyaw = est.pose(2, ahead)
    assert pyaw == pytest.approx(yaw, abs=1e-3)
    assert math.hypot(px - x, py - y) < 1e-4


def test_stale_after_a_long_gap() -> None:
    est = PoseEstimator()
    est.update(PoseFrame(1, 0, 0.0, 0.0, 0.0, True))
    est.update(PoseFrame(2, 0, 0.0, 0.0, 0.0, True))
    assert est.ready()
    assert not est.stale(100_000_000)
    assert est.stale(300_000_000)


def _swerve(steps: int, burst: range, reckon: bool, start_yaw: float = 0.0) -> list[float]:
    """A robot at 0.3 m/s that swerves from +1.5 to -1.5 rad/s as a 150 ms burst of dropouts
    starts, told its commands at 500 Hz: the estimate's error over the burst and after it."""
    from devices.pose import PoseFilterConfig

    est = PoseEstimator(PoseFilterConfig(dead_reckoning=reckon))
    pose, v, errors = [0.0, 0.0, start_yaw], 0.3, []
    dt_ns = 2_000_000  # 500 Hz: the controller's rate; a frame every other step (250 Hz)
    for k in range(steps):
        t_ns = k * dt_ns
        w = 1.5 if k < burst.start else -1.5
        est.command(t_ns, (v, w, v, w))
        if k % 2 == 0:
            wrapped = (pose[2] + math.pi) % (2 * math.pi) - math.pi
            for robot in (1, 2):
                est.update(PoseFrame(robot, t_ns, pose[0], pose[1], wrapped, k not in burst))
        px, py, pyaw = est.pose(1, t_ns)
        if k >= burst.start:
            errors.append(max(math.hypot(px - pose[0], py - pose[1]), abs(pyaw - pose[2])))
        pose[0] += v * math.cos(pose[2]) * dt_ns * 1e-9
        pose[1] += v * math.sin(pose[2]) * dt_ns * 1e-9
        pose[2] += w * dt_ns * 1e-9
    return errors


def test_dead_reckoning_rides_out_a_burst_in_which_the_robot_swerves() -> None:
    burst = range(300, 375)  # 150 ms
    reckoned = _swerve(500, burst, True)
    coasted = _swerve(500, burst, False)
    # coasting keeps turning the old way: 3 rad/s x 0.15 s = 0.45 rad wrong by the end
    assert max(coasted) > 0.2
    assert max(reckoned) < 0.01  # m and rad: the commands say where it went
    assert max(reckoned[-100:]) < 1e-3  # and it is back on the frames afterwards


def test_dead_reckoning_keeps_the_yaw_unwrapped_across_the_wrap() -> None:
    # yaw passes +pi during the burst: the frame after it is wrapped, the estimate must not jump
    errors = _swerve(500, range(300, 375), True, start_yaw=math.pi - 0.55)
    assert max(errors) < 0.01
