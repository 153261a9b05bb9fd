"""The slots a trial loop takes its devices from, and the ways a rig fills them.

A :class:`Lab` holds one device per slot (motion capture, robot drive, master device, camera) and
the operator (a synthetic participant, a person at the participant's screen, or a recorded
input), plus whatever periodic work the rig itself needs (the simulated lab integrates its
robots and takes its motion-capture frames; real drivers run on their own). The trial loop
(:func:`study.trial.run_trial`) only ever talks to these slots, so it runs unchanged on every
rig. This module builds the simulated lab's slots; the hardware drivers fill the same slots.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from devices.interfaces import Camera, CueState, MasterDevice, MotionCapture, Operator, RobotDrive
from devices.screen.scene import Scene
from devices.screen.station import ParticipantScreen, PersonOperator, ScreenMaster
from devices.sim.camera import SimCamera
from devices.sim.master import SimMaster
from devices.sim.mocap import SimMocap
from devices.sim.participant import ParticipantParams, SyntheticParticipant
from devices.sim.profiles import PROFILES, LabProfile, profile_named
from devices.sim.robots import SimRobots
from study.logformat import THINNED_NS, mocap_row
from study.scheduler import Rate, StopSchedule

if TYPE_CHECKING:
    from study.course import Course
    from study.log import TrialLog
    from study.trial import TrialSetup

Pose6 = tuple[float, float, float, float, float, float]
#: The rig's own periodic work for one trial, given the trial's log (or None): run first at each
#: instant, before the loop's own tasks.
RigTasks = Callable[["TrialLog | None"], list[Rate]]


@dataclass
class Lab:
    """The devices of one trial, slot by slot.

    ``pose`` is the robots' configuration as the world knows it: the ground truth on the
    simulated lab, the latest motion-capture frame on the real rig. The course monitor
    (collisions, lines) and the scene shown in Foxglove use it; the controller never does (it
    sees only the motion capture, through the pose estimator).
    """

    mocap: MotionCapture
    drive: RobotDrive
    master: MasterDevice
    camera: Camera
    operator: Operator
    pose: Callable[[], Sequence[float]]
    tasks: RigTasks
    footprint_radius: float  #: m, disc that covers one robot
    object_half_length: float  #: m, the held object along the robots' axis
    object_half_width: float  #: m
    wall_clock: bool = False  #: run against real time (a person, real devices)
    participant: ParticipantParams | None = None  #: the synthetic participant, if one drives
    #: Why the rig's other devices (beyond the drive, whose fault the loop polls too) can no
    #: longer run the trial at ``now`` (motion capture lost, no camera pictures, the Omega 3
    #: gone), else None; polled at the monitor rate.
    fault: Callable[[int], str | None] | None = None
    pictures: bool = False  #: the camera gives pictures, logged on /camera/image (the real rig)
    kind: str = "simulation"  #: "simulation" or "hardware" (the log's metadata says which)


def _profile(name: str) -> LabProfile:
    profile = profile_named(name)
    if profile is None:
        from study.trial import TrialError

        raise TrialError(f"profile: must be one of {', '.join(PROFILES)}, got {name!r}")
    return profile


def start_pose(setup: TrialSetup) -> Pose6:
    """Robot 2 at the start station facing along the corridor, robot 1 L ahead: h(q) = 0."""
    x2, y2, heading = setup.course.pose_at(setup.course.start_station)
    L = setup.controller.L
    return (x2 + L * math.cos(heading), y2 + L * math.sin(heading), heading, x2, y2, heading)


class ReplayMaster:
    """A master device that plays back recorded handle positions (``study replay --verify``).

    ``read(now)`` gives the latest recorded position whose time is at or before ``now``; past
    the recording's end it ends the run (the recorded inputs are used up)."""

    force_limit = math.inf

    def __init__(self, recorded: Sequence[tuple[int, float, float]]) -> None:
        self._rec = list(recorded)
        self._k = 0
        self.ended = False
        self.served_last = False  #: the last recorded position has been read

    def read(self, now_ns: int) -> tuple[float, float]:
        rec = self._rec
        k = self._k
        while k + 1 < len(rec) and rec[k + 1][0] <= now_ns:
            k += 1
        self._k = k
        if not rec or now_ns > rec[-1][0]:
            self.ended = True
            raise StopSchedule
        self.served_last = k == len(rec) - 1
        return rec[k][1], rec[k][2]

    def apply_force(self, now_ns: int, fx: float, fy: float) -> None:
        pass

    def force(self) -> tuple[float, float]:
        return math.nan, math.nan


class ReplayOperator:
    """The operator of a replay: the recorded master positions stand in for the participant."""

    def __init__(self, master: ReplayMaster) -> None:
        self.master = master

    def see(self, now_ns: int, view: object) -> None:
        pass

    def cue(self, now_ns: int, cue: CueState) -> None:
        pass

    def act(self, now_ns: int) -> tuple[float, float]:
        return math.nan, math.nan

    def absent(self) -> str | None:
        # Every recorded trial ended at a monitor instant, right after its last controller step;
        # a trial that did not end on the course (aborted: a key, a closed window) ends here at
        # that same instant, once the last recorded position has been served.
        m = self.master
        return "replay: recorded inputs ended" if m.ended or m.served_last else None


class Seat(NamedTuple):
    """Who sits at the master device: the operator, the device it drives, and the synthetic
    participant's parameters when one drives."""

    operator: Operator
    master: MasterDevice
    participant: ParticipantParams | None = None


#: Builds the seat of a simulated lab, given the trial's setup, the operator's random generator
#: and the lab's profile.
OperatorFactory = Callable[["TrialSetup", np.random.Generator, LabProfile], Seat]


def synthetic_operator(setup: TrialSetup, rng: np.random.Generator, profile: LabProfile) -> Seat:
    """A synthetic participant (``setup``'s parameters) holding the simulated Omega 3."""
    from study.trial import parse_condition, participant_params

    haptic, visual = parse_condition(setup.condition)
    params = setup.participant_params or participant_params(setup.seed, setup.participant)
    cfg = setup.controller
    master = SimMaster(profile.master, 1000)
    s = cfg.command_scale  # its hand is in the handle's metres
    person = SyntheticParticipant(
        params, setup.course.route(), cfg.eta1 * s, cfg.eta2 * s, cfg.L, haptic, visual, rng,
        master=master,
    )  # fmt: skip
    return Seat(person, master, params)


def replay_operator(
    recorded: Sequence[tuple[int, float, float]],
) -> OperatorFactory:
    """The recorded master positions of a log, in place of the participant."""

    def make(setup: TrialSetup, rng: np.random.Generator, profile: LabProfile) -> Seat:
        master = ReplayMaster(recorded)
        return Seat(ReplayOperator(master), master)

    return make


def simulated_lab(
    setup: TrialSetup,
    operator: OperatorFactory = synthetic_operator,
    *,
    wall_clock: bool = False,
    lists: bool = True,
) -> Lab:
    """The simulated lab of ``setup.profile``: simulated robots (1 kHz plant), motion capture,
    camera, and the operator ``operator`` builds (a synthetic participant by default).

    The random streams are spawned from (seed, participant) in a fixed order, so the same setup
    gives the same trial bit for bit whoever drives. ``lists=False`` keeps the drawn noise in
    arrays only, for the compiled loop: this lab's own Python tasks then do not simulate it."""
    profile = _profile(setup.profile)
    root = np.random.SeedSequence([setup.seed, setup.participant, 1])
    rng_robots, rng_mocap, rng_person = (np.random.default_rng(s) for s in root.spawn(3))
    duration = setup.time_limit + 1.0
    robots = SimRobots(
        profile.robot, start_pose(setup), profile.plant_rate_hz, rng_robots, duration, lists=lists
    )
    mocap = SimMocap(profile.mocap, robots.pose, rng_mocap, duration, lists=lists)
    camera = SimCamera(robots.pose)
    seat = operator(setup, rng_person, profile)

    def tasks(log: TrialLog | None) -> list[Rate]:
        plant: Callable[[int], object] = robots.advance
        capture: Callable[[int], object] = mocap.capture
        if log is not None:
            plant_dt_ns = round(1e9 / profile.plant_rate_hz)
            advance, pose, signal = robots.advance, robots.pose, log.signal

            def plant(now: int) -> None:
                advance(now)
                after = now + plant_dt_ns
                if after % THINNED_NS == 0:
                    signal("/sim/truth", after, pose())

            def capture(now: int) -> None:
                f1, f2 = mocap.capture(now)  # one frame: robot 1's sample and robot 2's
                signal("/mocap/frame", f1.t_ns, mocap_row(f1, f2))

        return [
            Rate("plant", profile.plant_rate_hz, plant),
            Rate("mocap", profile.mocap.rate_hz, capture),
        ]

    return Lab(
        mocap=mocap,
        drive=robots,
        master=seat.master,
        camera=camera,
        operator=seat.operator,
        pose=robots.configuration,
        tasks=tasks,
        footprint_radius=profile.robot.footprint_radius,
        object_half_length=profile.object_half_length,
        object_half_width=profile.object_half_width,
        wall_clock=wall_clock,
        participant=seat.participant,
        fault=_master_fault(seat.master),
    )


def _master_fault(master: MasterDevice) -> Callable[[int], str | None] | None:
    """A real master device's fault on the simulated lab (the Omega 3 gone), if it says."""
    fault = getattr(master, "fault", None)
    if fault is None:
        return None
    return lambda now: fault()


def screen_scene(course: Course, profile_name: str = "lab") -> Scene:
    """What the participant's screen films on the simulated lab: the course's walls, obstacles,
    line 2 (red) and the finish line (green), and the robots and sponge of the profile."""
    from devices.screen.scene import FINISH, LINE2

    profile = _profile(profile_name)
    left, right = course.walls(0.1)

    def pts(a: np.ndarray) -> tuple[tuple[float, float], ...]:
        return tuple((float(x), float(y)) for x, y in a.tolist())

    return Scene(
        left_wall=pts(left),
        right_wall=pts(right),
        obstacles=tuple(tuple(ob.vertices) for ob in course.obstacles),
        lines=(
            (*course.line_segment(course.line2_station), LINE2),
            (*course.line_segment(course.finish_station), FINISH),
        ),
        robot_radius=profile.robot.footprint_radius,
        sponge_half_length=profile.object_half_length,
        sponge_half_width=profile.object_half_width,
    )


def person_seat(
    screen: ParticipantScreen,
    substitute: str | None = None,
    *,
    master: MasterDevice | None = None,
) -> OperatorFactory:
    """A person at the participant's screen, driving with the screen's input (mouse, gamepad
    or keyboard; the haptic force goes to ``substitute``, None: it is not displayed) or with a
    real master device (``master``, the Omega 3, which displays the force itself)."""

    def make(setup: TrialSetup, rng: np.random.Generator, profile: LabProfile) -> Seat:
        device = master or ScreenMaster(screen, profile.master.force_limit, substitute)
        return Seat(PersonOperator(screen), device)

    return make
