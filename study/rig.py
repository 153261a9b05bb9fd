"""The rig a session runs on, from a small TOML file (``protocols/rigs/<name>.toml``).

A rig says what drives the trials: the simulated lab (with a device profile) and whose input
(a synthetic participant). Loading checks each key and says what is not available yet: the
hardware drivers and the operator station for a person's input are still to come.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from study.protocol import PROTOCOLS

RIGS = PROTOCOLS / "rigs"
DEFAULT_RIG = "sim-lab"


class RigError(ValueError):
    """A rig file that cannot be used; the message names the key."""


@dataclass(frozen=True)
class Rig:
    name: str
    kind: str  #: "simulated"
    profile: str  #: simulated device profile
    participant: str  #: "synthetic"
    path: Path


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
    if participant == "person":
        raise RigError(
            f"{p}: participant: a person's input needs the operator station, which is not built "
            'yet; use "synthetic"'
        )
    if participant != "synthetic":
        raise RigError(f'{p}: participant: must be "synthetic", got {participant!r}')
    unknown = sorted(set(data) - {"kind", "profile", "participant"})
    if unknown:
        raise RigError(f"{p}: unknown key {unknown[0]!r}")
    return Rig(p.stem, str(kind), str(profile), str(participant), p)
