"""The rig a session runs on, from a small TOML file (``protocols/rigs/<name>.toml``).

A rig says what fills the trial loop's slots: the simulated lab (``kind = "simulated"``, with a
device profile, which ``[lab.robot]``, ``[lab.mocap]`` and ``[lab.master]`` tables can change
figure by figure) or the real one (``kind = "hardware"``: the robots' serial ports, the VICON
stream, the webcam, the Omega 3, each in a section of its own; docs/hardware.md), and who
drives: a synthetic participant (simulated lab only), or a person at the participant's screen
with an input device (``input = "omega" | "mouse" | "gamepad" | "keyboard"``; an optional
``script`` plays a recorded input path into the window, for tests and demonstrations). Loading
checks each key and names the one that is wrong. :func:`check_rig_protocol` refuses a protocol
the rig cannot run (H conditions on an input that cannot display a force, unless the protocol
names a substitute).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from devices.robot_model import DriveGeometry
from devices.screen.station import INPUTS, NO_INPUT, SUBSTITUTES
from study.protocol import Protocol, builtin_names, find_file

#: The master device's own input: the Omega 3, which displays the haptic force itself.
OMEGA = NO_INPUT
#: What a person can drive with: the Omega 3 or an input at the participant's screen.
PERSON_INPUTS = (OMEGA, *INPUTS)
#: The simulated lab's profile whose geometry the screen draws on the real rig (the sponge and
#: robots seen in the camera's pictures are real; the profile only sizes the window's scene).
HARDWARE_PROFILE = "hardware"

DEFAULT_RIG = "sim-lab"


class RigError(ValueError):
    """A rig file that cannot be used; the message names the key."""


@dataclass(frozen=True)
class RobotsSpec:
    """The two robots: one serial port (XBee radio) each, and their drive geometry."""

    ports: tuple[str, str]  #: robot 1 (fore-running), robot 2 (camera)
    baud: int
    geometry: DriveGeometry
    ack_timeout_s: float  #: a link with no acknowledgement for this long is dead
    footprint_radius: float  #: m, disc that covers one robot (the course monitor's)
    max_in_flight: int = 4  #: unanswered frames after which a command waits (bounds the lag)


@dataclass(frozen=True)
class MocapSpec:
    """Vicon Tracker's UDP object stream."""

    host: str
    port: int
    objects: tuple[str, str]  #: Tracker's object names of robot 1 and robot 2
    rate_hz: int
    lost_after_s: float  #: a robot unseen (or no datagram) this long ends the attempt


@dataclass(frozen=True)
class CameraSpec:
    """The first-person-view webcam (or a video file standing in for it)."""

    source: int | str  #: device index, device path, or a video file
    rate_hz: int
    jpeg_quality: int
    loop: bool  #: a video file starts again at its end


@dataclass(frozen=True)
class HardwareSpec:
    """The real rig's devices (docs/hardware.md)."""

    robots: RobotsSpec
    mocap: MocapSpec
    camera: CameraSpec
    object_half_length: float  #: m, the sponge along the robots' axis
    object_half_width: float  #: m


@dataclass(frozen=True)
class Rig:
    name: str
    kind: str  #: "simulated" or "hardware"
    profile: str  #: simulated device profile ("hardware" on the real rig)
    participant: str  #: "synthetic" or "person"
    path: Path
    input: str | None = None  #: a person's input device
    script: tuple[tuple[dict[str, Any], ...], ...] | None = None  #: scripted input, per trial
    hardware: HardwareSpec | None = None  #: the real rig's devices
    omega_sdk: str = "forcedimension_core.dhd"  #: the Omega 3's bindings (module name)

    @property
    def person(self) -> bool:
        return self.participant == "person"

    @property
    def omega(self) -> bool:
        """The person drives with the Omega 3."""
        return self.input == OMEGA

    @property
    def synthetic_lab(self) -> bool:
        """The simulated lab driven by synthetic participants: what a synthetic study (power
        analysis, the fidelity benchmark) runs on."""
        return self.kind == "simulated" and not self.person


def load_rig(ref: str | Path = DEFAULT_RIG) -> Rig:
    """Load a rig by name (``protocols/rigs/<name>.toml``) or path."""
    from devices.sim.profiles import PROFILES

    p = find_file(ref, "rigs")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        names = ", ".join(builtin_names("rigs"))
        raise RigError(f"{p}: no such file, nor a built-in rig ({names})") from None
    except OSError as exc:
        raise RigError(f"{p}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise RigError(f"{p}: not valid TOML ({exc})") from None
    except UnicodeDecodeError as exc:
        raise RigError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    kind = data.get("kind")
    if kind not in ("simulated", "hardware"):
        raise RigError(f'{p}: kind: must be "simulated" or "hardware", got {kind!r}')
    hardware = kind == "hardware"
    top = {"kind", "participant", "input", "script", "master"}
    top |= {"robots", "mocap", "camera", "object"} if hardware else {"profile", "lab"}
    unknown = sorted(set(data) - top)
    if unknown:
        raise RigError(f"{p}: unknown key {unknown[0]!r}")
    profile: Any = HARDWARE_PROFILE if hardware else data.get("profile")
    if not hardware and profile not in PROFILES:
        raise RigError(f"{p}: profile: must be one of {', '.join(PROFILES)}, got {profile!r}")
    if "lab" in data:
        profile = _changed_lab(p, profile, data["lab"])
    participant = data.get("participant")
    if participant not in ("synthetic", "person"):
        raise RigError(f'{p}: participant: must be "synthetic" or "person", got {participant!r}')
    if hardware and participant != "person":
        raise RigError(
            f'{p}: participant: the real rig needs a person (participant = "person"); synthetic '
            "participants drive the simulated lab"
        )
    device = data.get("input")
    if participant == "synthetic" and ("input" in data or "script" in data):
        key = "input" if "input" in data else "script"
        raise RigError(f'{p}: {key}: only for a person (participant = "person")')
    if participant == "person" and device not in PERSON_INPUTS:
        raise RigError(f"{p}: input: must be one of {', '.join(PERSON_INPUTS)}, got {device!r}")
    master = _section(p, data, "master", {"sdk"}, required=False)
    if master and device != OMEGA:
        raise RigError(f'{p}: master: only for the Omega 3 (input = "omega")')
    sdk = _get(p, "master", master, "sdk", str, "forcedimension_core.dhd")
    script = _script(p, data["script"]) if "script" in data else None
    spec = _hardware(p, data) if hardware else None
    return Rig(p.stem, str(kind), str(profile), str(participant), p, device, script, spec, sdk)


def _changed_lab(p: Path, profile: str, lab: Any) -> str:
    """The profile's name with a simulated rig's ``[lab.robot]``, ``[lab.mocap]`` and
    ``[lab.master]`` changes made (devices.sim.profiles.changed_name: each log records it, so
    its trial re-runs on the same lab)."""
    from devices.sim.profiles import PARTS, ProfileError, changed_name

    if not isinstance(lab, dict):
        raise RigError(f"{p}: lab: must be tables [lab.robot], [lab.mocap] or [lab.master]")
    for part, figures in lab.items():
        if part not in PARTS:
            raise RigError(f"{p}: lab.{part}: unknown key (one of {', '.join(PARTS)})")
        if not isinstance(figures, dict):
            raise RigError(f"{p}: lab.{part}: must be a table of figures ([lab.{part}])")
    try:
        return changed_name(profile, lab)
    except ProfileError as exc:
        raise RigError(f"{p}: lab.{exc}") from None


def _section(p: Path, data: dict[str, Any], name: str, keys: set[str], *, required: bool = True
             ) -> dict[str, Any]:  # fmt: skip
    sec = data.get(name)
    if sec is None and not required:
        return {}
    if not isinstance(sec, dict):
        raise RigError(f"{p}: [{name}]: the section is missing")
    unknown = sorted(set(sec) - keys)
    if unknown:
        raise RigError(f"{p}: {name}.{unknown[0]}: unknown key")
    return sec


def _get(p: Path, name: str, sec: dict[str, Any], key: str, kind: type | tuple[type, ...],
         default: Any = None, *, positive: bool = False) -> Any:  # fmt: skip
    """``sec[key]`` of type ``kind`` (int accepted for float), or ``default`` if it may be left
    out (``default`` None: required)."""
    if key not in sec:
        if default is None:
            raise RigError(f"{p}: {name}.{key}: missing")
        return default
    v: Any = sec[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if float in kinds and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    wrong = (isinstance(v, bool) and bool not in kinds) or not isinstance(v, kinds)
    if wrong:
        names = " or ".join(k.__name__ for k in kinds)
        raise RigError(f"{p}: {name}.{key}: must be {names}, got {v!r}")
    if positive and not v > 0:  # a number (positive is asked of numbers only)
        raise RigError(f"{p}: {name}.{key}: must be positive, got {v!r}")
    return v


def _pair(p: Path, name: str, sec: dict[str, Any], key: str) -> tuple[str, str]:
    v = _get(p, name, sec, key, list)
    if len(v) != 2 or not all(isinstance(x, str) and x for x in v):
        raise RigError(f"{p}: {name}.{key}: must be two names (robot 1, robot 2), got {v!r}")
    if v[0] == v[1]:
        raise RigError(f"{p}: {name}.{key}: the two robots need different ones, got {v!r}")
    return str(v[0]), str(v[1])


def _hardware(p: Path, data: dict[str, Any]) -> HardwareSpec:
    """The devices of a ``kind = "hardware"`` rig, every key checked."""
    rkeys = {"ports", "baud", "wheel_radius", "track", "wheel_speed_limit", "ack_timeout_ms"}
    rkeys |= {"max_in_flight"}
    r = _section(p, data, "robots", rkeys | {"footprint_radius"})
    geometry = DriveGeometry(
        _get(p, "robots", r, "wheel_radius", float, positive=True),
        _get(p, "robots", r, "track", float, positive=True),
        _get(p, "robots", r, "wheel_speed_limit", float, positive=True),
    )
    robots = RobotsSpec(
        _pair(p, "robots", r, "ports"),
        _get(p, "robots", r, "baud", int, 57600, positive=True),
        geometry,
        _get(p, "robots", r, "ack_timeout_ms", float, 100.0, positive=True) / 1000.0,
        _get(p, "robots", r, "footprint_radius", float, positive=True),
        _get(p, "robots", r, "max_in_flight", int, 4, positive=True),
    )
    m = _section(p, data, "mocap", {"host", "port", "objects", "rate_hz", "lost_after_ms"})
    port = _get(p, "mocap", m, "port", int, 51001)
    if not 0 < port < 65536:
        raise RigError(f"{p}: mocap.port: must be a UDP port (1-65535), got {port}")
    mocap = MocapSpec(
        _get(p, "mocap", m, "host", str, "0.0.0.0"),
        port,
        _pair(p, "mocap", m, "objects"),
        _get(p, "mocap", m, "rate_hz", int, 240, positive=True),
        _get(p, "mocap", m, "lost_after_ms", float, 250.0, positive=True) / 1000.0,
    )
    c = _section(p, data, "camera", {"source", "rate_hz", "jpeg_quality", "loop"})
    source = _get(p, "camera", c, "source", (int, str))
    if isinstance(source, str) and not source.startswith("/dev/"):
        source = str((p.parent / source).resolve())  # a video file, relative to the rig file
    quality = _get(p, "camera", c, "jpeg_quality", int, 80)
    if not 1 <= quality <= 100:
        raise RigError(f"{p}: camera.jpeg_quality: must be 1-100, got {quality}")
    camera = CameraSpec(
        source,
        _get(p, "camera", c, "rate_hz", int, 30, positive=True),
        quality,
        _get(p, "camera", c, "loop", bool, False),
    )
    o = _section(p, data, "object", {"half_length", "half_width"})
    return HardwareSpec(
        robots,
        mocap,
        camera,
        _get(p, "object", o, "half_length", float, positive=True),
        _get(p, "object", o, "half_width", float, positive=True),
    )


def _script(rig: Path, ref: object) -> tuple[tuple[dict[str, Any], ...], ...]:
    """A scripted input: a JSON file (relative to the rig file) ``{"trials": [[event, ...], ...]}``
    where each event is ``{"t": s, "type": ..., ...}`` (see docs/participant.md)."""
    if not isinstance(ref, str):
        raise RigError(f"{rig}: script: must be a file name, got {ref!r}")
    path = (rig.parent / ref).resolve()
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RigError(f"{rig}: script: cannot read {path} ({exc.strerror})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RigError(f"{rig}: script: {path} is not JSON ({exc})") from None
    trials = data.get("trials") if isinstance(data, dict) else None
    kinds = {"mousedown", "mouseup", "motion", "keydown", "keyup", "axis", "quit"}
    if not isinstance(trials, list) or not trials:
        raise RigError(f"{rig}: script: {path} needs a non-empty list 'trials'")
    for i, events in enumerate(trials):
        if not isinstance(events, list):
            raise RigError(f"{rig}: script: trials[{i}] must be a list of events")
        for j, e in enumerate(events):
            ok = isinstance(e, dict) and e.get("type") in kinds
            t = e.get("t") if isinstance(e, dict) else None
            if not ok or isinstance(t, bool) or not isinstance(t, int | float):
                raise RigError(f"{rig}: script: trials[{i}][{j}] is not an event with a time 't'")
    return tuple(tuple(dict(e) for e in events) for events in trials)


def check_rig_protocol(rig: Rig, protocol: Protocol) -> None:
    """Refuse a protocol the rig cannot run, before anything is written."""
    if not rig.person or rig.omega:  # the Omega 3 displays the force itself
        return
    haptic = [c.name for c in protocol.conditions if c.haptic]
    sub = protocol.haptic_substitute
    if haptic and sub is None:
        raise RigError(
            f"protocol {protocol.name}: conditions {', '.join(haptic)} need a haptic force, which "
            f"the rig's input {rig.input!r} cannot display; name a substitute in the protocol "
            '([haptic] substitute = "pull" or "rumble") or leave out the H conditions'
        )
    if haptic and sub is not None and rig.input not in SUBSTITUTES[sub]:
        raise RigError(
            f"protocol {protocol.name}: haptic substitute {sub!r} needs "
            f"{' or '.join(SUBSTITUTES[sub])}, and the rig's input is {rig.input!r}"
        )
