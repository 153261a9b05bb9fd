"""The trial log's channels: names, schemas and how their messages are encoded.

High-rate signals are fixed-layout records of primitives (float32 mostly) in CDR (schema encoding
``ros2msg``): the Foxglove app decodes them natively and plots every field, and the project's
reader decodes a whole channel at once with numpy, because every message of a channel has the
same layout. Events and the 3D scene are JSON with the Foxglove schema names the app recognises.
See docs/log-format.md (format 2; why float32 and these rates: its "Size" section).
"""

from __future__ import annotations

import json
import math
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Any

#: CDR encapsulation header, little-endian (the 4 bytes before every CDR payload).
CDR_LE = b"\x00\x01\x00\x00"

PROFILE = "teleop-study"  #: MCAP header profile
#: The metadata record holding the wall-clock time of trial time 0 (``start_ns``).
CLOCK_METADATA = "clock"


#: The log format this version writes (the metadata record ``log``, key ``format``). Format 1
#: (no such record) had one float64 per field, a separate ``/estimate``, the gains in every
#: ``/controller`` message, ``/sim/truth`` and ``/master`` at 1 kHz and one ``/mocap/frame``
#: message per robot; it still reads (the reader takes each channel's layout from the file).
LOG_FORMAT = 2
FORMAT_METADATA = "log"

#: ros2msg primitive -> (struct code, size in bytes) for the types the signal channels use.
PRIMITIVES = {"float64": ("d", 8), "float32": ("f", 4), "uint8": ("B", 1)}


@dataclass(frozen=True)
class SignalChannel:
    """A channel of fixed-layout records of primitives.

    ``types`` gives each field's ros2msg primitive, one letter per field: ``d`` float64, ``f``
    float32, ``B`` uint8. Fields come widest first, so CDR (which aligns each primitive to its
    size, counted from the end of the 4-byte header) needs no padding and every message of the
    channel has the same size.
    """

    topic: str
    schema: str  #: ros2msg type name
    fields: tuple[str, ...]
    types: str
    rate: str  #: documentation: how often it is written
    doc: str

    def __post_init__(self) -> None:
        sizes = [struct.calcsize(c) for c in self.types]
        if len(self.types) != len(self.fields) or sizes != sorted(sizes, reverse=True):
            raise ValueError(f"{self.topic}: one type per field, widest first")

    @property
    def schema_text(self) -> bytes:
        """The ros2msg definition: one primitive per field."""
        names = {code: name for name, (code, _) in PRIMITIVES.items()}
        lines = (f"{names[c]} {f}\n" for c, f in zip(self.types, self.fields, strict=True))
        return "".join(lines).encode()

    @property
    def size(self) -> int:
        """Payload size in bytes (header included)."""
        return 4 + struct.calcsize("<" + self.types)

    def packer(self) -> struct.Struct:
        """A struct that packs the fields after the CDR header."""
        return struct.Struct("<" + self.types)


def _f32(n: int, tail: str = "") -> str:
    return "f" * n + tail


#: The controller's inputs in ``/controller``: the pose estimate it used and the master position.
CONTROLLER_INPUTS = ("x1", "y1", "phi1", "x2", "y2", "phi2", "phi2_rate", "xh", "yh")
#: The controller's main outputs, every step (with ``mode``).
CONTROLLER_OUTPUTS = ("v1", "w1", "v2", "w2", "ev", "ew", "dx", "dy")
#: The rest of its outputs, in ``/controller/detail`` at 100 Hz (``THINNED_NS``).
CONTROLLER_DETAIL = ("u1_l", "u2_l", "u1_c", "u2_c", "efx", "efy", "tau_x", "tau_y")  # 100 Hz
GAIN_FIELDS = ("lam11", "lam12", "lam22", "feedforward", "kh")
#: Every ``THINNED_NS`` of trial time (100 Hz) the thinned channels take the sample of that instant:
#: ``/controller/detail`` (of 500 Hz), ``/sim/truth`` (of the 1 kHz plant), ``/master`` (of 1 kHz).
THINNED_NS = 10_000_000

SIGNALS: dict[str, SignalChannel] = {
    c.topic: c
    for c in (
        SignalChannel(
            "/sim/truth",
            "teleop_study/msg/TruePoses",
            ("x1", "y1", "phi1", "x2", "y2", "phi2"),
            _f32(6),
            "100 Hz: the plant step (1 kHz) at each 10 ms; simulation only",
            "true configuration of both robots (m, rad, unwrapped yaw)",
        ),
        SignalChannel(
            "/mocap/frame",
            "teleop_study/msg/MocapFrame",
            ("x1", "y1", "yaw1", "x2", "y2", "yaw2", "valid1", "valid2"),
            _f32(6, "BB"),
            "240 Hz; log time = capture time",
            "one motion-capture frame of both robots as delivered (valid 0: not seen)",
        ),
        SignalChannel(
            "/controller",
            "teleop_study/msg/ControllerStep",
            (*CONTROLLER_INPUTS, *CONTROLLER_OUTPUTS, "mode"),
            _f32(len(CONTROLLER_INPUTS) + len(CONTROLLER_OUTPUTS), "B"),
            "controller rate (500 Hz)",
            "one controller step: the estimate and master position it read, its command and errors",
        ),
        SignalChannel(
            "/controller/detail",
            "teleop_study/msg/ControllerDetail",
            CONTROLLER_DETAIL,
            _f32(len(CONTROLLER_DETAIL)),
            "100 Hz: the controller step at each 10 ms",
            "the rest of the step's outputs: locked and grasping commands, e_f, haptic force",
        ),
        SignalChannel(
            "/controller/gains",
            "teleop_study/msg/TrackingGains",
            GAIN_FIELDS,
            "ddddd",
            "at the first step and whenever they change (each step of the 1.5 s ramp)",
            "the gains in force from this step on",
        ),
        SignalChannel(
            "/master",
            "teleop_study/msg/MasterDevice",
            ("xh", "yh", "fx", "fy", "hand_fx", "hand_fy"),
            _f32(6),
            "100 Hz: the device instant (1 kHz) at each 10 ms",
            "handle position as read (m), device force applied (N), hand force (N, simulation)",
        ),
        SignalChannel(
            "/cue",
            "teleop_study/msg/VisualCue",
            ("efx", "efy", "xh", "yh", "shown"),
            _f32(4, "B"),
            "10 Hz",
            "the visual cue: feasible direction and command point (shown 1 in V conditions)",
        ),
        SignalChannel(
            "/timing",
            "teleop_study/msg/LoopTiming",
            ("instants", "late", "missed", "max_lateness_s", "p99_lateness_s", "virtual"),
            "dddddd",
            "1 Hz",
            "scheduler instants in the last second, misses and lateness (0 on a virtual clock)",
        ),
    )
}

_NAN3 = (math.nan, math.nan, math.nan)


def mocap_row(first: Any, second: Any) -> tuple[float | bool, ...]:
    """The ``/mocap/frame`` fields of one frame from its two robots' samples (objects with
    ``x y yaw valid``; None for a robot missing from the frame: not valid, nan)."""
    a = (first.x, first.y, first.yaw) if first is not None else _NAN3
    b = (second.x, second.y, second.yaw) if second is not None else _NAN3
    return (*a, *b, first is not None and first.valid, second is not None and second.valid)


#: Rounds values as a float32 field stores them (the controller's inputs are rounded before it
#: runs, so the log holds exactly what it computed from).
_F32_INPUTS = struct.Struct("<" + "f" * len(CONTROLLER_INPUTS))


def as_float32(values: Sequence[float]) -> tuple[float, ...]:
    """``values`` (the controller's inputs) rounded to float32, as Python floats."""
    return _F32_INPUTS.unpack(_F32_INPUTS.pack(*values))


EVENTS_TOPIC = "/events"

#: The line-2 event's detail as logs before it said whether the trial degrades wrote it in every
#: trial; :func:`study.record.verify` reads it as :func:`line2_detail`'s for the trial's setup.
LEGACY_LINE2_DETAIL = "robot 1 crossed line 2: gain degradation starts"


def line2_detail(degrade: bool) -> str:
    """The line-2 event's detail: whether the trial's gains degrade from there (the paper
    protocol's measured attempts) or not (practice, the performance protocol)."""
    if degrade:
        return LEGACY_LINE2_DETAIL
    return "robot 1 crossed line 2: no gain degradation in this trial"


SCENE_TOPIC = "/foxglove/scene"
TF_TOPIC = "/tf"
TF_RATE_HZ = 25

#: ROS 2 field names (the rule Foxglove's ros2msg parser enforces): lower case, digits and single
#: underscores, starting with a letter.
ROS2_FIELD = re.compile(r"^[a-z](?:_?[a-z0-9]+)*$")

EVENT_SCHEMA = json.dumps(
    {
        "title": "teleop_study.Event",
        "description": "A task event of a trial (docs/log-format.md)",
        "type": "object",
        "properties": {
            "event": {
                "type": "string",
                "enum": ["start", "line2", "success", "collision", "timeout", "abort"],
                "description": "What happened",
            },
            "detail": {"type": "string", "description": "In words: what, where, why"},
        },
        "required": ["event", "detail"],
        "additionalProperties": False,
    },
    separators=(",", ":"),
).encode()


def _time(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _vector(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": x, "y": y, "z": z}


def _yaw_quaternion(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _foxglove_schema(name: str) -> bytes:
    """Foxglove's official JSON schema ``name`` (package data; study/schemas/README.md)."""
    return (resources.files("study") / "schemas" / f"{name}.json").read_bytes().strip()


SCENE_SCHEMA = _foxglove_schema("foxglove.SceneUpdate")
TF_SCHEMA = _foxglove_schema("foxglove.FrameTransforms")


#: The first-person-view camera's pictures (the real rig), JPEG in a CompressedImage, CDR-encoded.
IMAGE_TOPIC = "/camera/image"
IMAGE_SCHEMA_NAME = "foxglove_msgs/msg/CompressedImage"
IMAGE_SCHEMA = (
    b"builtin_interfaces/Time timestamp\n"
    b"string frame_id\n"
    b"uint8[] data\n"
    b"string format\n"
    b"================================================================================\n"
    b"MSG: builtin_interfaces/Time\n"
    b"int32 sec\n"
    b"uint32 nanosec\n"
)
_U32 = struct.Struct("<I")


def _cdr_string(out: bytearray, text: str) -> None:
    """A CDR string (uint32 length counting the NUL, the bytes, the NUL), 4-aligned first."""
    out.extend(b"\0" * (-len(out) % 4))
    raw = text.encode()
    out.extend(_U32.pack(len(raw) + 1))
    out.extend(raw)
    out.append(0)


def encode_image(t_ns: int, data: bytes, fmt: str = "jpeg", frame_id: str = "camera") -> bytes:
    """A CompressedImage message (with the CDR header). Alignment counts from the end of the
    4-byte header, as CDR does."""
    body = bytearray(struct.pack("<iI", t_ns // 1_000_000_000, t_ns % 1_000_000_000))
    _cdr_string(body, frame_id)
    body.extend(b"\0" * (-len(body) % 4))
    body.extend(_U32.pack(len(data)))
    body.extend(data)
    _cdr_string(body, fmt)
    return CDR_LE + bytes(body)


def decode_image(msg: bytes) -> tuple[int, str, bytes, str]:
    """(stamp ns, frame_id, data, format) of a CompressedImage message."""
    if msg[:4] != CDR_LE or len(msg) < 16:
        raise ValueError("not a little-endian CDR message")
    b = memoryview(msg)[4:]
    sec, nsec = struct.unpack_from("<iI", b, 0)
    pos = 8

    def string(pos: int) -> tuple[str, int]:
        pos += -pos % 4
        n = _U32.unpack_from(b, pos)[0]
        return bytes(b[pos + 4 : pos + 3 + n]).decode(), pos + 4 + n

    frame_id, pos = string(pos)
    pos += -pos % 4
    n = _U32.unpack_from(b, pos)[0]
    if pos + 4 + n > len(b):
        raise ValueError("image data runs past the message")
    data = bytes(b[pos + 4 : pos + 4 + n])
    fmt, _ = string(pos + 4 + n)
    return sec * 1_000_000_000 + nsec, frame_id, data, fmt


#: A SceneEntity's primitive arrays, all required by foxglove.SceneUpdate; each entity fills some.
_NO_PRIMITIVES: dict[str, list[Any]] = {
    k: []
    for k in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
}


def scene_update(course: Any, robot_radius: float, t_ns: int = 0) -> dict[str, Any]:
    """A foxglove.SceneUpdate with the corridor walls, the boxes, line 2 and the finish line in
    the ``world`` frame, and a cylinder for each robot in its own frame (``robot1``, ``robot2``)."""
    left, right = course.walls()

    def line(
        points: list[tuple[float, float]], rgba: tuple[float, ...], loop: bool = False
    ) -> dict[str, Any]:
        return {
            "type": 1 if loop else 0,
            "pose": {"position": _vector(0, 0), "orientation": _yaw_quaternion(0.0)},
            "thickness": 0.02,
            "scale_invariant": False,
            "points": [_vector(x, y) for x, y in points],
            "color": dict(zip("rgba", rgba, strict=True)),
            "colors": [],
            "indices": [],
        }

    grey, red, green = (0.6, 0.6, 0.6, 1.0), (0.9, 0.1, 0.1, 1.0), (0.1, 0.8, 0.2, 1.0)
    lines = [line(left.tolist(), grey), line(right.tolist(), grey)]
    lines += [line(list(ob.vertices), grey, loop=True) for ob in course.obstacles]
    lines.append(line(list(course.line_segment(course.line2_station)), red))
    lines.append(line(list(course.line_segment(course.finish_station)), green))
    entities: list[dict[str, Any]] = [
        {
            **_NO_PRIMITIVES,
            "timestamp": _time(t_ns),
            "frame_id": "world",
            "id": "course",
            "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False,
            "metadata": [{"key": "course", "value": course.name}],
            "lines": lines,
        }
    ]
    for name, rgba in (("robot1", (0.2, 0.4, 0.9, 1.0)), ("robot2", (0.9, 0.6, 0.1, 1.0))):
        entities.append(
            {
                **_NO_PRIMITIVES,
                "timestamp": _time(t_ns),
                "frame_id": name,
                "id": name,
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": True,
                "metadata": [],
                "cylinders": [
                    {
                        "pose": {
                            "position": _vector(0, 0, 0.05),
                            "orientation": _yaw_quaternion(0.0),
                        },
                        "size": _vector(2 * robot_radius, 2 * robot_radius, 0.1),
                        "bottom_scale": 1.0,
                        "top_scale": 1.0,
                        "color": dict(zip("rgba", rgba, strict=True)),
                    }
                ],
                "arrows": [
                    {
                        "pose": {
                            "position": _vector(0, 0, 0.12),
                            "orientation": _yaw_quaternion(0.0),
                        },
                        "shaft_length": robot_radius,
                        "shaft_diameter": 0.02,
                        "head_length": 0.05,
                        "head_diameter": 0.05,
                        "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
                    }
                ],
            }
        )
    return {"deletions": [], "entities": entities}


def frame_transforms(t_ns: int, q: Sequence[float]) -> dict[str, Any]:
    """A foxglove.FrameTransforms placing ``robot1`` and ``robot2`` in ``world``."""
    stamp = _time(t_ns)
    return {
        "transforms": [
            {
                "timestamp": stamp,
                "parent_frame_id": "world",
                "child_frame_id": f"robot{i + 1}",
                "translation": _vector(q[3 * i], q[3 * i + 1]),
                "rotation": _yaw_quaternion(q[3 * i + 2]),
            }
            for i in range(2)
        ]
    }


_TF_JSON = (
    '{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":"world","child_frame_id":"robot%d",'
    '"translation":{"x":%s,"y":%s,"z":0.0},"rotation":{"x":0.0,"y":0.0,"z":%s,"w":%s}}'
)


def frame_transforms_json(t_ns: int, q: Sequence[float]) -> bytes:
    """:func:`frame_transforms` as the log stores it (compact JSON), the same bytes as
    ``json.dumps`` of it (floats by their repr, as json writes them), ten times faster."""
    if not all(map(math.isfinite, q)):  # json's NaN and Infinity: leave them to it
        return json.dumps(frame_transforms(t_ns, q), separators=(",", ":")).encode()
    sec, nsec = divmod(t_ns, 1_000_000_000)
    r = float.__repr__
    items = (
        _TF_JSON % (sec, nsec, i + 1, r(float(q[3 * i])), r(float(q[3 * i + 1])),
                    r(math.sin(q[3 * i + 2] / 2)), r(math.cos(q[3 * i + 2] / 2)))
        for i in range(2)
    )  # fmt: skip
    return ('{"transforms":[' + ",".join(items) + "]}").encode()
