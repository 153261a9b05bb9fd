"""The real rig: its devices opened for a session, checked, and put in a trial's lab.

:class:`Devices` opens every device a ``kind = "hardware"`` rig names (the two robots' serial
ports, the VICON stream, the webcam and, when the person drives with it, the Omega 3), closes
what it opened if one of them fails, and keeps them across the session's trials: a port is
opened exclusively once, the Omega 3's 1 kHz process and the camera's thread run throughout.
Their preflight (:func:`study.check.check_devices`: rates and latencies, the robots stopped) runs
in ``study check`` and before a hardware session's first trial. :meth:`Devices.lab` fills a trial's
slots: the motion capture (whose frames are logged as they arrive and give the course monitor
its poses), the robots, the master device, the camera (its pictures to the participant's screen
and, JPEG-compressed, to the log), and the person at the screen.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from devices.interfaces import MasterDevice, Operator, PoseFrame
from devices.omega import MasterError, OmegaMaster
from devices.serial_robots import LinkError, RobotLink, SerialRobots
from devices.vicon import ViconError, ViconTracker
from devices.webcam import CameraError, Webcam
from study.lab import Lab
from study.logformat import mocap_row
from study.rig import HardwareSpec
from study.scheduler import Rate

if TYPE_CHECKING:
    from study.log import TrialLog


class HardwareError(RuntimeError):
    """A device of the real rig cannot be used; the message names it."""


#: How far (m, rad) a robot may stand from its start pose when a trial starts.
PLACE_TOLERANCE = (0.05, 0.15)


def _off_start(q: Sequence[float], start: Sequence[float]) -> str | None:
    """What is off between the robots' poses ``q`` and the trial's ``start`` (None: nothing)."""
    dist, turn = PLACE_TOLERANCE
    for k in (0, 1):
        x, y, h = q[3 * k : 3 * k + 3]
        sx, sy, sh = start[3 * k : 3 * k + 3]
        d = math.hypot(x - sx, y - sy)
        a = abs(math.remainder(h - sh, 2 * math.pi))
        if d > dist or a > turn:
            return (
                f"robot {k + 1} is {100 * d:.0f} cm and {math.degrees(a):.0f} degrees from its "
                f"place ({sx:.2f}, {sy:.2f}) m facing {math.degrees(sh):.0f} degrees"
            )
    return None


class TrackedMocap:
    """The VICON stream as the trial loop's motion capture, keeping each robot's latest seen pose
    (the course monitor's) and logging every frame as it arrives (``log``, set per trial)."""

    def __init__(self, tracker: ViconTracker, lost_after_s: float) -> None:
        self.tracker = tracker
        self.rate_hz = tracker.rate_hz
        self.lost_after_ns = int(lost_after_s * 1e9)
        self.log: TrialLog | None = None
        self.q = [math.nan] * 6  # x1 y1 phi1 x2 y2 phi2 as last seen
        self.seen_ns = [-1, -1]  # the trial time each robot was last seen
        self.last_ns = -1  # the trial time of the latest frame
        self._held: PoseFrame | None = None  # robot 1's sample, until robot 2's of its frame

    def record_to(self, log: TrialLog | None) -> None:
        """Log every frame into ``log`` from now on (None: stop logging)."""
        self.log, self._held = log, None

    def restart(self) -> None:
        self.tracker.restart()
        self._held = None
        self.seen_ns = [-1, -1]
        self.last_ns = -1

    def _take(self, f: PoseFrame) -> None:
        self.last_ns = f.t_ns
        if f.valid:
            k = 3 * (f.robot - 1)
            self.q[k], self.q[k + 1], self.q[k + 2] = f.x, f.y, f.yaw
            self.seen_ns[f.robot - 1] = f.t_ns
        log = self.log
        if log is None:
            return
        # One log message per frame, both robots: the tracker reports robot 1 then robot 2 of
        # each frame; a robot missing from a frame is logged as not seen.
        held = self._held
        if f.robot == 1:
            if held is not None:
                log.signal("/mocap/frame", held.t_ns, mocap_row(held, None))
            self._held = f
        elif held is not None and held.t_ns == f.t_ns:
            log.signal("/mocap/frame", f.t_ns, mocap_row(held, f))
            self._held = None
        else:
            if held is not None:
                log.signal("/mocap/frame", held.t_ns, mocap_row(held, None))
            log.signal("/mocap/frame", f.t_ns, mocap_row(None, f))
            self._held = None

    def drain_into(self, now_ns: int, sink: Callable[[PoseFrame], None]) -> None:
        take = self._take

        def both(f: PoseFrame) -> None:
            if f.t_ns < 0:
                return  # taken before the trial's first instant: it belongs to no trial
            take(f)
            sink(f)

        self.tracker.drain_into(now_ns, both)

    def poll(self, now_ns: int) -> list[PoseFrame]:
        out: list[PoseFrame] = []
        self.drain_into(now_ns, out.append)
        return out

    def pose(self) -> list[float]:
        return self.q

    def lost(self, now_ns: int) -> str | None:
        """Why the robots' poses are gone (no frame, or a robot unseen, for too long)."""
        limit = self.lost_after_ns
        if now_ns - max(self.last_ns, 0) > limit:
            return f"vicon: no frame for {(now_ns - max(self.last_ns, 0)) * 1e-6:.0f} ms"
        for robot, name in enumerate(self.tracker.names):
            quiet_ms = (now_ns - max(self.seen_ns[robot], 0)) * 1e-6
            if quiet_ms > limit * 1e-6:
                return f"vicon: {name} (robot {robot + 1}) unseen for {quiet_ms:.0f} ms"
        return None


#: What a device's driver raises when it cannot open.
OPEN_ERRORS = (LinkError, ViconError, CameraError, MasterError)


def device_openers(
    spec: HardwareSpec, picture_size: tuple[int, int], omega_sdk: str | None
) -> list[tuple[str, Callable[[], Any]]]:
    """Each device of the real rig by the name the check gives it, with how to open it: robot 1's
    and robot 2's links, VICON, the camera, the Omega 3 (if the rig has one). Each opened object
    has ``close``."""
    r, m, c = spec.robots, spec.mocap, spec.camera

    def link(port: str) -> Callable[[], RobotLink]:
        return lambda: RobotLink(port, r.geometry, baud=r.baud, ack_timeout_s=r.ack_timeout_s,
                                 max_in_flight=r.max_in_flight)  # fmt: skip

    def camera() -> Webcam:
        return Webcam(c.source, size=picture_size, rate_hz=c.rate_hz,
                      jpeg_quality=c.jpeg_quality, loop=c.loop)  # fmt: skip

    openers: list[tuple[str, Callable[[], Any]]] = [
        *((f"robot {i + 1}", link(port)) for i, port in enumerate(r.ports)),
        ("mocap", lambda: ViconTracker(m.objects, host=m.host, port=m.port, rate_hz=m.rate_hz)),
        ("camera", camera),
    ]
    if omega_sdk is not None:
        openers.append(("master", lambda: OmegaMaster(omega_sdk)))
    return openers


class Devices:
    """The real rig's devices for a session (open on construction; :meth:`close` them)."""

    def __init__(
        self,
        spec: HardwareSpec,
        *,
        picture_size: tuple[int, int] = (640, 480),
        omega_sdk: str | None = None,
    ) -> None:
        self.spec = spec
        self._closers: list[Callable[[], None]] = []
        opened: dict[str, Any] = {}
        try:
            for name, open_device in device_openers(spec, picture_size, omega_sdk):
                opened[name] = open_device()
                self._closers.append(opened[name].close)
        except OPEN_ERRORS as exc:
            self.close()
            raise HardwareError(str(exc)) from None
        self.robots = SerialRobots(opened["robot 1"], opened["robot 2"])
        self.mocap = TrackedMocap(opened["mocap"], spec.mocap.lost_after_s)
        self.camera: Webcam = opened["camera"]
        self.omega: OmegaMaster | None = opened.get("master")

    def close(self) -> None:
        """Stop the robots and release every device (the last opened first)."""
        closers, self._closers = self._closers, []
        for close in reversed(closers):
            with contextlib.suppress(Exception):
                close()

    # --- a trial --------------------------------------------------------------------------------
    def fault(self, now_ns: int) -> str | None:
        """Why the rig's devices other than the robots (whose links the loop polls as the drive)
        can no longer run the trial: VICON lost, the camera without pictures, the Omega 3 gone."""
        return (
            self.mocap.lost(now_ns)
            or self.camera.fault()
            or (self.omega.fault() if self.omega is not None else None)
        )

    def begin(
        self,
        start: Sequence[float] | None = None,
        *,
        timeout_s: float = 2.0,
        place_s: float = 60.0,
        say: Callable[[str], None] | None = None,
    ) -> None:
        """A trial starts: both robots seen by VICON and, given the trial's ``start`` pose
        (x1 y1 phi1 x2 y2 phi2), standing on it (within :data:`PLACE_TOLERANCE`; ``say`` is told
        once what is off, and the experimenter has ``place_s`` to put them there); then the
        trial's clock at 0 for VICON and the Omega 3 released to the loop's force. Raises
        :class:`HardwareError` when VICON does not see both robots or they are not placed."""
        mocap = self.mocap
        mocap.restart()
        t0 = time.monotonic_ns()
        told = False
        while True:
            now = time.monotonic_ns() - t0
            mocap.drain_into(now, lambda f: None)
            seen = min(mocap.seen_ns) >= 0
            off = _off_start(mocap.pose(), start) if seen and start is not None else None
            if seen and off is None:
                break
            if not seen and now > timeout_s * 1e9:
                pairs = zip(mocap.tracker.names, mocap.seen_ns, strict=True)
                names = [n for n, s in pairs if s < 0]
                raise HardwareError(
                    f"vicon: {', '.join(names)} not seen within {timeout_s:g} s "
                    "(Tracker running, objects named as in the rig file, robots in the volume?)"
                )
            if off is not None:
                if not told and say is not None:
                    say(f"place the robots at the start: {off}")
                    told = True
                if now > place_s * 1e9:
                    raise HardwareError(f"the robots are not at the start: {off}")
            time.sleep(0.002)
        mocap.restart()  # the frames just taken belong to no trial
        if self.omega is not None:
            self.omega.hold(False)

    def end(self) -> None:
        """The trial is over: the robots stopped, the Omega 3's handle held by its spring."""
        self.robots.stop(0)
        if self.omega is not None:
            self.omega.hold(True)

    def lab(self, operator: Operator, master: MasterDevice) -> Lab:
        """The slots of one trial, driven by ``operator`` on ``master``."""
        mocap, camera, spec = self.mocap, self.camera, self.spec

        def tasks(log: TrialLog | None) -> list[Rate]:
            mocap.record_to(log)
            if log is None:
                return []
            last = [0]
            epoch = [-1]  # the trial's time 0 on the host's monotonic clock (set at the first)

            def picture(now: int) -> None:
                if epoch[0] < 0:
                    epoch[0] = time.monotonic_ns() - now
                shot = camera.latest()
                if shot is not None and shot.seq != last[0]:
                    last[0] = shot.seq
                    log.image(max(0, shot.t_ns - epoch[0]), shot.jpeg)

            return [Rate("picture", camera.rate_hz, picture)]

        return Lab(
            mocap=mocap,
            drive=self.robots,
            master=master,
            camera=camera,
            operator=operator,
            pose=mocap.pose,
            tasks=tasks,
            footprint_radius=spec.robots.footprint_radius,
            object_half_length=spec.object_half_length,
            object_half_width=spec.object_half_width,
            wall_clock=True,
            fault=self.fault,
            pictures=True,
            kind="hardware",
        )
