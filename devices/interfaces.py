"""One interface per device kind. The simulated lab and the real drivers implement these, and
the same contract tests (tests/devices/test_contracts.py) run over every implementation.

Times are integer nanoseconds on the trial's clock; positions in m, angles in rad, forces in N.
"""

from __future__ import annotations

from collections.abc import Callable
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

    def drain_into(self, now_ns: int, sink: Callable[[PoseFrame], None]) -> None:
        """Hand the frames that have arrived to ``sink``, oldest first (:meth:`poll` without the
        list: the trial loop's path)."""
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

    def fault(self) -> str | None:
        """Why the robots can no longer be commanded (a dead radio link), else None."""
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

    def force(self) -> tuple[float, float]:
        """The force the device displays now, N (nan where it cannot say), for the log."""
        ...


class ScaledMaster:
    """A master device read in a command space ``scale`` times its handle's metres (eq 15's
    ``(xh, yh)`` when the controller's ``command_scale`` is not 1); forces pass through."""

    def __init__(self, master: MasterDevice, scale: float) -> None:
        self.master, self.scale = master, scale
        self.force_limit = master.force_limit
        self.apply_force = master.apply_force
        self.force = master.force

    def read(self, now_ns: int) -> tuple[float, float]:
        x, y = self.master.read(now_ns)
        return self.scale * x, self.scale * y


@runtime_checkable
class Camera(Protocol):
    """The first-person-view camera on the over-seeing robot (30 Hz)."""

    rate_hz: int
    horizontal_fov: float  #: rad

    def frame(self, now_ns: int) -> object:
        """The latest frame (an image for a real camera, a scene description in simulation)."""
        ...


class CueState(NamedTuple):
    """What the visual cue shows at one instant (seed Figures 6 and 9), in the master device's
    space: the feasible line span[e_f] and the command point (xh, yh). ``shown`` is False in NV
    conditions (the cue is computed and logged, but nobody sees it)."""

    t_ns: int
    a: float  #: rad, phi1 - phi2 as estimated
    efx: float  #: unit feasible direction e_f (eq 23's line), master space
    efy: float
    xh: float  #: m, the command point
    yh: float
    shown: bool


@runtime_checkable
class Operator(Protocol):
    """Who drives: a synthetic participant on the simulated master, or a person at the
    participant's screen with an input device. The loop calls :meth:`see` at the camera rate,
    :meth:`cue` at the visual-cue rate and :meth:`act` at the master device's rate (after the
    haptic force is set), and polls :meth:`absent` at the monitor rate."""

    def see(self, now_ns: int, view: object) -> None:
        """A camera frame (what the participant's screen shows)."""
        ...

    def cue(self, now_ns: int, cue: CueState) -> None:
        """The visual cue's latest state (drawn only when ``cue.shown``)."""
        ...

    def act(self, now_ns: int) -> tuple[float, float]:
        """The hand acts on the master device; returns the hand's force, N (nan if unknown)."""
        ...

    def absent(self) -> str | None:
        """Why the operator can no longer take part (a closed window), else None."""
        ...
