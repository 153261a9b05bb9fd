"""Parameter profiles of the simulated lab: ``ideal`` and ``lab``.

``lab`` resembles the seed's hardware (Section 4.1): differential-drive robots with Maxon BLDC
motors and 18:1 gearboxes in velocity mode, commanded by PWM from an Arduino Uno over XBee at
57600 baud and about 500 Hz; VICON at 240 Hz with sub-millimetre resolution; an Omega 3. The
seed gives no wheel, motor or noise figures, so every number below is chosen and says why.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field


@dataclass(frozen=True)
class RobotProfile:
    """One robot's drive."""

    wheel_radius: float  #: m
    track: float  #: m, distance between the wheels
    wheel_speed_limit: float  #: rad/s at the wheel
    motor_time_constant: float  #: s, first-order lag of the velocity loop (0: none)
    pwm_levels: int  #: distinct speed commands from -limit to +limit (0: not quantised)
    radio_latency: float  #: s from the controller to the wheels
    slip_std: float  #: relative std of wheel slip per millisecond (0: none)
    footprint_radius: float  #: m, disc that covers the robot (for collisions)
    #: relative std of each wheel's slowly varying traction (floor, tyre load, the sponge's pull
    #: on the robot): a first-order random process (0: none)
    traction_std: float = 0.0
    traction_time: float = 1.0  #: s, its correlation time
    #: its law at each instant: "normal" (unbounded), or "uniform": the same process mapped
    #: through the normal distribution function to a uniform law of the same std, bounded at
    #: +-sqrt(3) std (see devices.sim.robots.traction)
    traction_shape: str = "normal"
    #: std (rad/s at the wheel) of an error added to each wheel's speed: its velocity servo
    #: following the command under a varying load (casters, floor, the sponge's pull), an error
    #: that a load torque sets whatever the wheel's speed; the traction's process with the
    #: uniform law, correlated over ``speed_error_time`` (0: none; neither built-in profile has it:
    #: probed in docs/calibration-record.md)
    speed_error_std: float = 0.0
    speed_error_time: float = 1.0  #: s, its correlation time
    #: rad/s: below this wheel speed the error shrinks in proportion, so a stopped robot stands
    speed_error_onset: float = 1.0


@dataclass(frozen=True)
class MocapProfile:
    """Motion capture."""

    rate_hz: int  #: frames per second
    position_noise: float  #: m, std per coordinate
    yaw_noise: float  #: rad, std
    latency: float  #: s from capture to delivery
    drop_probability: float  #: per frame and robot, single-frame dropouts
    burst_probability: float  #: per frame and robot, start of a burst of dropouts
    burst_max: float  #: s, longest burst


@dataclass(frozen=True)
class MasterProfile:
    """The master device's horizontal plane."""

    mass: float  #: kg, moving mass at the handle
    damping: float  #: N s/m, viscous damping of the mechanism
    workspace_radius: float  #: m, the handle's reach from the centre
    wall_stiffness: float  #: N/m, the mechanical stop at the workspace edge
    force_limit: float  #: N, largest force the device gives
    resolution: float  #: m, encoder quantisation of the reported position (0: none)


@dataclass(frozen=True)
class LabProfile:
    """A whole simulated lab."""

    name: str
    robot: RobotProfile
    mocap: MocapProfile
    master: MasterProfile
    plant_rate_hz: int = 1000  #: integration rate of the robots
    object_half_length: float = 0.15  #: m, the squeezed sponge along the robots' axis
    object_half_width: float = 0.10  #: m, across it
    notes: dict[str, str] = field(default_factory=dict)


# Omega 3 (Force Dimension data sheet): translation workspace 160 mm diameter x 110 mm, 12 N
# continuous force, resolution below 0.01 mm. Moving mass and damping are not published: chosen.
_OMEGA3 = MasterProfile(
    mass=0.25,
    damping=2.0,
    workspace_radius=0.08,
    wall_stiffness=3000.0,
    force_limit=12.0,
    resolution=1e-5,
)

#: Relative std of each wheel's slow traction variation in the lab profile: Table 1's |eL|RMS of
#: 2.2 mm with one expert and the high gain is the lab's own (docs/calibration.md).
TRACTION_STD = 0.065

LAB = LabProfile(
    name="lab",
    robot=RobotProfile(
        # 35 mm wheels and a 0.22 m track: a robot of about 0.26 m diameter ("similar size" robots
        # holding a sponge 57.5 cm apart). 18:1 gearboxes on Maxon flat BLDC motors run the
        # wheels up to about 14 rad/s (134 rpm, 0.49 m/s).
        wheel_radius=0.035,
        track=0.22,
        wheel_speed_limit=14.0,
        # Velocity-mode servo amplifiers settle in tens of ms: 25 ms.
        motor_time_constant=0.025,
        # Arduino analogWrite is 8-bit; amplifiers map 10-90 % duty to -max..+max: 205 levels.
        pwm_levels=205,
        # XBee PRO at 57600 baud: ~10-byte packets take 1.7 ms on air, plus buffering: 4 ms.
        radio_latency=0.004,
        # High floor friction (the seed neglects slip): 0.5 % per millisecond, random.
        slip_std=0.005,
        footprint_radius=0.13,
        # Floors, tyre load and the sponge's pull vary slowly, and within bounds: a wheel's
        # rolling radius and slip change by a few per cent, not by a third (docs/simulated-lab.md).
        traction_std=TRACTION_STD,
        traction_time=1.0,
        traction_shape="uniform",
    ),
    mocap=MocapProfile(
        rate_hz=240,
        position_noise=0.0002,  # VICON: sub-millimetre
        yaw_noise=0.002,
        latency=0.005,
        drop_probability=0.01,
        burst_probability=0.002,  # about one burst every 2 s per robot
        burst_max=0.1,
    ),
    master=_OMEGA3,
)

IDEAL = LabProfile(
    name="ideal",
    robot=RobotProfile(
        wheel_radius=0.035,
        track=0.22,
        wheel_speed_limit=1e6,
        motor_time_constant=0.0,
        pwm_levels=0,
        radio_latency=0.0,
        slip_std=0.0,
        footprint_radius=0.13,
    ),
    mocap=MocapProfile(
        rate_hz=240,
        position_noise=0.0,
        yaw_noise=0.0,
        latency=0.0,
        drop_probability=0.0,
        burst_probability=0.0,
        burst_max=0.0,
    ),
    master=_OMEGA3,
)

PROFILES = {"ideal": IDEAL, "lab": LAB}

#: What each profile's name meant in earlier revisions, for re-running the logs they recorded
#: (a log's metadata says ``profile_revision``; one without it is revision 1). Revision 2 bounded
#: the lab's traction variation (uniform, std 0.06; revision 1: normal, std 0.06); revision 3
#: raised its std to TRACTION_STD, 6.5 %, with eq 14's stiffened potential (docs/calibration.md).
PROFILE_REVISION = 3
EARLIER_PROFILES = {
    ("lab", 1): dataclasses.replace(
        LAB,
        robot=dataclasses.replace(LAB.robot, traction_std=0.06, traction_shape="normal"),
    ),
    ("lab", 2): dataclasses.replace(LAB, robot=dataclasses.replace(LAB.robot, traction_std=0.06)),
}


#: The parts of a profile that a rig file can change (its ``[lab.robot]``, ``[lab.mocap]`` and
#: ``[lab.master]`` tables): their number figures, and the word figures of ``_WORDS``.
PARTS: dict[str, type] = {"robot": RobotProfile, "mocap": MocapProfile, "master": MasterProfile}
#: Figures that take a word, and the words each takes.
_WORDS: dict[tuple[str, str], tuple[str, ...]] = {
    ("robot", "traction_shape"): ("normal", "uniform"),
}
#: Figures that a change must keep above zero (rates, sizes, times); every other one >= 0.
_POSITIVE = {
    "wheel_radius", "track", "wheel_speed_limit", "footprint_radius", "traction_time",
    "speed_error_time", "speed_error_onset", "rate_hz", "mass", "workspace_radius",
}  # fmt: skip


class ProfileError(ValueError):
    """A change to a profile that no profile part has, or a value it cannot take (one line)."""


def _number_fields(part: str) -> dict[str, type]:
    kinds = {"int": int, "float": float}
    return {f.name: kinds[str(f.type)] for f in dataclasses.fields(PARTS[part]) if f.type in kinds}


def _checked(part: str, figure: str, value: object) -> int | float | str:
    """``value`` as the type of ``part.figure``, or ProfileError."""
    if part not in PARTS:
        raise ProfileError(f"{part}: no such part of a lab profile (one of {', '.join(PARTS)})")
    kinds = _number_fields(part)
    words = _WORDS.get((part, figure))
    if words is not None:
        if not isinstance(value, str) or value not in words:
            raise ProfileError(f"{part}.{figure}: must be one of {', '.join(words)}, got {value!r}")
        return value
    if figure not in kinds:
        known = sorted([*kinds, *(f for p, f in _WORDS if p == part)])
        raise ProfileError(f"{part}.{figure}: no such figure (one of {', '.join(known)})")
    kind = kinds[figure]
    whole = kind is int
    if isinstance(value, bool) or not isinstance(value, int if whole else int | float):
        want = "a whole number" if whole else "a number"
        raise ProfileError(f"{part}.{figure}: must be {want}, got {value!r}")
    number: int | float = int(value) if whole else float(value)
    positive = figure in _POSITIVE
    if not math.isfinite(number) or number < 0 or (positive and number == 0):
        raise ProfileError(
            f"{part}.{figure}: must be {'> 0' if positive else '>= 0'}, got {value!r}"
        )
    return number


def changed_name(name: str, changes: Mapping[str, Mapping[str, object]]) -> str:
    """The name of profile ``name`` with ``changes`` (part -> figure -> value) made: ``name``
    followed by ``+PART.FIGURE=VALUE`` for each, sorted, each value as Python writes it (so the
    name gives back the same numbers exactly). A log records this name, so a trial on a changed
    lab re-runs on it. ProfileError for a figure no part has or a value it cannot take."""
    items = [
        f"{part}.{figure}={_written(_checked(part, figure, value))}"
        for part, figures in changes.items()
        for figure, value in figures.items()
    ]
    return name + "".join(f"+{item}" for item in sorted(items))


def _written(value: int | float | str) -> str:
    """A changed figure as its name writes it: a word as it is, a number as Python writes it,
    1e+16 as 1e16 (which Python reads the same: "+" parts the name's items)."""
    return value if isinstance(value, str) else repr(value).replace("e+", "e")


def _changes(items: list[str]) -> dict[str, dict[str, int | float | str]]:
    """``PART.FIGURE=VALUE`` items (a changed name's) -> part -> figure -> value; ProfileError."""
    out: dict[str, dict[str, int | float | str]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        part, dot, figure = key.partition(".")
        if not sep or not dot:
            raise ProfileError(f"{item}: want PART.FIGURE=VALUE")
        kinds = _number_fields(part) if part in PARTS else {}
        try:
            value: int | float | str = (
                text if (part, figure) in _WORDS else kinds.get(figure, float)(text)
            )
        except ValueError:
            raise ProfileError(f"{item}: {text!r} is not a number") from None
        out.setdefault(part, {})[figure] = _checked(part, figure, value)
    return out


def profile_named(name: str) -> LabProfile | None:
    """The profile ``name``, or ``NAME@REVISION`` as that revision defined it (see
    :func:`revised_name`), either with the changes a :func:`changed_name` adds; None: no such
    profile, or a change it cannot take."""
    base, *items = name.split("+")
    core, _, rev = base.partition("@")
    if rev:
        profile = EARLIER_PROFILES.get((core, int(rev))) if rev.isdigit() else None
    else:
        profile = PROFILES.get(base)
    if profile is None or not items:
        return profile
    try:
        changes = _changes(items)
    except ProfileError:
        return None
    for part, figures in changes.items():
        profile = dataclasses.replace(
            profile, **{part: dataclasses.replace(getattr(profile, part), **figures)}
        )
    return profile


def revised_name(name: str, revision: int) -> str:
    """The name that gives profile ``name`` as revision ``revision`` defined it: ``NAME@1`` if
    it has changed since, else ``name`` (a changed name's changes kept after it)."""
    base, plus, items = name.partition("+")
    return (f"{base}@{revision}" if (base, revision) in EARLIER_PROFILES else base) + plus + items


def unrevised_name(name: str) -> str:
    """``name`` without its ``@REVISION`` (``lab@2+robot.mass=1.0``: ``lab+robot.mass=1.0``):
    which profile, with which changes, whatever the revision."""
    base, plus, items = name.partition("+")
    return base.partition("@")[0] + plus + items


def same_as_revision(name: str, revision: int) -> int:
    """The revision whose lab a log of ``revision`` ran on, for telling labs apart: its own
    where that revision's profile is not today's (one kept in ``EARLIER_PROFILES``), else the
    current one, since a profile unchanged since (the ideal one) is the same lab (a later
    version's revision is its own)."""
    base = name.partition("+")[0].partition("@")[0]
    if revision > PROFILE_REVISION or (base, revision) in EARLIER_PROFILES:
        return revision
    return PROFILE_REVISION


def lab_label(name: str, revision: int) -> str:
    """What a study calls the lab a log ran on: the profile's name (``NAME@1`` is ``NAME``) and
    the revision, such as ``lab revision 2``, and a rig's changes to it, such as ``lab
    revision 2 with robot.traction_std=0.0``."""
    base, _, items = name.partition("+")
    label = f"{base.partition('@')[0]} revision {revision}"
    return label + (f" with {items.replace('+', ', ')}" if items else "")


def logged_revision(meta: Mapping[str, str]) -> int:
    """The revision of the profile a log's trial metadata names: its ``profile_revision``, or 1
    for a log written before profiles had revisions."""
    return int(meta.get("profile_revision", "1"))


def revision_of(name: str) -> int:
    """The revision a profile name stands for (``NAME@1``: 1; a plain name: the current)."""
    rev = name.partition("+")[0].partition("@")[2]
    return int(rev) if rev.isdigit() else PROFILE_REVISION
