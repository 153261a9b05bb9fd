"""The rig a session runs on, from a small TOML file (``protocols/rigs/<name>.toml``).

A rig says what fills the trial loop's slots: the simulated lab (with a device profile), and who
drives: a synthetic participant, or a person at the participant's screen with an input device
(``input = "mouse" | "gamepad" | "keyboard"``; an optional ``script`` plays a recorded input path
into the window, for tests and demonstrations). Loading checks each key; the hardware drivers are
still to come. :func:`check_rig_protocol` refuses a protocol the rig cannot run (H conditions on
an input that cannot display a force, unless the protocol names a substitute).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from devices.screen.station import INPUTS, SUBSTITUTES
from study.protocol import PROTOCOLS, Protocol

RIGS = PROTOCOLS / "rigs"
DEFAULT_RIG = "sim-lab"


class RigError(ValueError):
    """A rig file that cannot be used; the message names the key."""


@dataclass(frozen=True)
class Rig:
    name: str
    kind: str  #: "simulated"
    profile: str  #: simulated device profile
    participant: str  #: "synthetic" or "person"
    path: Path
    input: str | None = None  #: a person's input device
    script: tuple[tuple[dict[str, Any], ...], ...] | None = None  #: scripted input, per trial

    @property
    def person(self) -> bool:
        return self.participant == "person"


def load_rig(ref: str | Path = DEFAULT_RIG) -> Rig:
    """Load a rig by name (``protocols/rigs/<name>.toml``) or path."""
    from devices.sim.profiles import PROFILES

    p = Path(ref)
    if not p.suffix and not p.exists():
        p = RIGS / f"{p}.toml"
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RigError(f"{p}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise RigError(f"{p}: not valid TOML ({exc})") from None
    kind = data.get("kind")
    if kind == "hardware":
        raise RigError(f"{p}: kind: the hardware drivers are not built yet; use a simulated rig")
    if kind != "simulated":
        raise RigError(f'{p}: kind: must be "simulated", got {kind!r}')
    profile = data.get("profile")
    if profile not in PROFILES:
        raise RigError(f"{p}: profile: must be one of {', '.join(PROFILES)}, got {profile!r}")
    participant = data.get("participant")
    if participant not in ("synthetic", "person"):
        raise RigError(f'{p}: participant: must be "synthetic" or "person", got {participant!r}')
    unknown = sorted(set(data) - {"kind", "profile", "participant", "input", "script"})
    if unknown:
        raise RigError(f"{p}: unknown key {unknown[0]!r}")
    device = data.get("input")
    if participant == "synthetic" and ("input" in data or "script" in data):
        key = "input" if "input" in data else "script"
        raise RigError(f'{p}: {key}: only for a person (participant = "person")')
    if participant == "person" and device not in INPUTS:
        raise RigError(f"{p}: input: must be one of {', '.join(INPUTS)}, got {device!r}")
    script = _script(p, data["script"]) if "script" in data else None
    return Rig(p.stem, str(kind), str(profile), str(participant), p, device, script)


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
    if not rig.person:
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
