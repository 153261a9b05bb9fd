"""Contract tests: every implementation of a device interface behaves the same way.

Each list holds factories for the implementations that can run here; the real drivers join
them (with a pseudo-terminal or a recorded session) as they are written.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from devices.interfaces import Camera, MasterDevice, MotionCapture, PoseFrame, RobotDrive
from devices.sim.camera import SimCamera
from devices.sim.master import SimMaster
from devices.sim.mocap import SimMocap
from devices.sim.profiles import LAB
from devices.sim.robots import SimRobots

Q0 = (0.575, 0.0, 0.0, 0.0, 0.0, 0.0)


class DriveHarness:
    """A drive and the means to watch it: ``advance`` lets time pass for the device (the plant of
    a simulated drive; for a real driver, reading what it sent), ``moving`` says whether the
    wheels are commanded or seen to turn."""

    def __init__(
        self, drive: RobotDrive, advance: Callable[[int], None], moving: Callable[[], bool]
    ):
        self.drive, self.advance, self.moving = drive, advance, moving


def _sim_robots() -> DriveHarness:
    robots = SimRobots(LAB.robot, Q0, 1000, np.random.default_rng(0), 10.0)
    return DriveHarness(robots, robots.advance, lambda: any(abs(w) > 1e-9 for w in robots.wheels))


def _sim_mocap() -> tuple[SimMocap, Callable[[int], object]]:
    mocap = SimMocap(LAB.mocap, lambda: Q0, np.random.default_rng(0), 10.0)
    return mocap, mocap.capture


MOCAPS = [pytest.param(_sim_mocap, id="sim")]
DRIVES = [pytest.param(_sim_robots, id="sim")]
MASTERS = [pytest.param(lambda: SimMaster(LAB.master, 1000), id="sim")]


@pytest.mark.parametrize("make", MOCAPS)
def test_motion_capture_contract(make) -> None:  # type: ignore[no-untyped-def]
    mocap, tick = make()
    assert isinstance(mocap, MotionCapture)
    seen = []
    for k in range(240):
        now = round(k * 1e9 / mocap.rate_hz)
        tick(now)
        seen.extend(mocap.poll(now + 50_000_000))
    times = [f.t_ns for f in seen]
    assert times == sorted(times)  # oldest first
    assert {f.robot for f in seen} == {1, 2}
    assert len(seen) == 2 * 240  # every frame once, dropped ones marked invalid
    assert mocap.poll(10**12) == []
    # drain_into hands over the same frames as poll, in the same order
    again, tick = make()
    drained: list[PoseFrame] = []
    for k in range(240):
        now = round(k * 1e9 / again.rate_hz)
        tick(now)
        again.drain_into(now + 50_000_000, drained.append)
    assert [(f.robot, f.t_ns) for f in drained] == [(f.robot, f.t_ns) for f in seen]


@pytest.mark.parametrize("make", DRIVES)
def test_robot_drive_contract(make) -> None:  # type: ignore[no-untyped-def]
    h = make()
    assert isinstance(h.drive, RobotDrive)
    h.drive.send(0, (0.2, 0.0, 0.2, 0.0))
    for k in range(100):
        h.advance(k * 1_000_000)
    assert h.moving()
    h.drive.stop(100_000_000)
    for k in range(100, 1000):
        h.advance(k * 1_000_000)
    assert not h.moving()  # stopped within 0.9 s


@pytest.mark.parametrize("make", MASTERS)
def test_master_device_contract(make) -> None:  # type: ignore[no-untyped-def]
    dev = make()
    assert isinstance(dev, MasterDevice)
    x, y = dev.read(0)
    assert isinstance(x, float)
    assert isinstance(y, float)
    dev.apply_force(0, 3 * dev.force_limit, 0.0)  # more than it can: clipped, not refused
    fx, fy = dev.force()
    assert fx == pytest.approx(dev.force_limit)
    assert fy == 0.0
    dev.apply_force(0, 0.0, 0.0)
    assert dev.force() == (0.0, 0.0)


CAMERAS = [pytest.param(lambda: SimCamera(lambda: Q0), id="sim")]


@pytest.mark.parametrize("make", CAMERAS)
def test_camera_contract(make) -> None:  # type: ignore[no-untyped-def]
    cam = make()
    assert isinstance(cam, Camera)
    assert cam.rate_hz == 30
    assert 0 < cam.horizontal_fov < 3.2
    assert cam.frame(0) is not None
