"""One interface per device kind. The simulated lab and the real drivers implement these, and
the same contract tests (tests/devices/test_contracts.py) run over every implementation.

Times are integer nanoseconds on the trial's clock; positions in m, angles in rad, forces in N.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable


class PoseFrame(NamedTuple):
    """One motion-capture sample of one robot. ``valid`` is False for a dropped frame (the
    system reported the frame but could not see the robot's markers)."""

    robot: int  #: 1 (fore-running) or 2 (camera)
    t_ns: int  #: capture time
    x: float
    y: float
    yaw: float
    valid: bool


@runtime_checkable
class MotionCapture(Protocol):
    """Poses of both robots (VICON at 240 Hz in the seed)."""

    rate_hz: int

    def poll(self, now_ns: int) -> list[PoseFrame]:
        """Frames that have arrived since the last poll, oldest first."""
        ...


@runtime_checkable
class RobotDrive(Protocol):
    """Wheel-level commands to both robots (two Arduinos over XBee in the seed)."""

    def send(self, now_ns: int, u: tuple[float, float, float, float]) -> None:
        """Command (v1 m/s, w1 rad/s, v2 m/s, w2 rad/s); the driver converts to wheel speeds."""
        ...

    def stop(self, now_ns: int) -> None:
        """Command both robots to stand still."""
        ...


@runtime_checkable
class MasterDevice(Protocol):
    """The 2-DOF master handle (Omega 3's horizontal plane in the seed)."""

    force_limit: float  #: largest force the device gives, N

    def read(self, now_ns: int) -> tuple[float, float]:
        """Handle position (xh to the user's left, yh away from the user), m."""
        ...

    def apply_force(self, now_ns: int, fx: float, fy: float) -> None:
        """Force on the handle, N (clipped by the device to ``force_limit``)."""
        ...


@runtime_checkable
class Camera(Protocol):
    """The first-person-view camera on the over-seeing robot (30 Hz)."""

    rate_hz: int
    horizontal_fov: float  #: rad

    def frame(self, now_ns: int) -> object:
        """The latest frame (an image for a real camera, a scene description in simulation)."""
        ...
