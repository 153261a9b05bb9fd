"""Simulated first-person-view camera: the view from the over-seeing robot.

A frame is a scene description, not pixels: the camera's pose and field of view (all the synthetic
participant's vision model uses: it looks up the route it sees from there) and the pose of the
fore-running robot it films. The participant's screen (``devices.screen``) renders the picture from
it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from devices.sim.participant import C170_HORIZONTAL_FOV

Pose6 = tuple[float, float, float, float, float, float]


class CameraView(NamedTuple):
    """What the simulated camera sees at one instant."""

    t_ns: int
    x: float  #: m, camera (robot 2 axle centre)
    y: float
    heading: float  #: rad, optical axis (robot 2's heading)
    horizontal_fov: float  #: rad
    x1: float = 0.0  #: m, the fore-running robot (robot 1) in view, axle centre
    y1: float = 0.0
    phi1: float = 0.0  #: rad


class SimCamera:
    """Camera over the true pose of robot 2 (Logitech C170-like: 30 Hz, 47.8 degrees)."""

    rate_hz = 30
    horizontal_fov = C170_HORIZONTAL_FOV

    def __init__(self, truth: Callable[[], Pose6]) -> None:
        self._truth = truth

    def frame(self, now_ns: int) -> CameraView:
        """The view now."""
        q = self._truth()
        return CameraView(now_ns, q[3], q[4], q[5], self.horizontal_fov, q[0], q[1], q[2])
