"""The synthetic participant pool: each parameter's distribution, in a file a protocol names.

A population file (TOML; the built-in ``protocols/populations/default.toml``) gives a ``[skill]``
factor and, under ``[parameters]``, one entry per field of
:class:`devices.sim.participant.ParticipantParams`::

    reaction_delay = { distribution = "normal", mean = 0.20, sd = 0.03, min = 0.12, max = 0.30 }
    preferred_speed = { distribution = "uniform", low = 0.13, high = 0.20 }
    k_far = { distribution = "skill", scale = 1.2 }      # scale x the participant's skill factor
    lapse_rate = { distribution = "fixed", value = 0.0 }

``normal`` may be clipped (``min``, ``max``); ``lognormal`` is ``exp(normal(mu, sigma))``; each
entry may also carry ``unit`` and ``source`` (documentation). Drawing is deterministic: the skill
factor first, then the parameters in the dataclass's field order, one random number each (none
for ``skill`` and ``fixed``), so a lab's file with the default values draws exactly the default
participants. See docs/simulated-lab.md.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from devices.sim.participant import RANGES, ParticipantParams

#: What each distribution needs (and may have).
_REQUIRED = {
    "normal": ("mean", "sd"),
    "uniform": ("low", "high"),
    "lognormal": ("mu", "sigma"),
    "skill": ("scale",),
    "fixed": ("value",),
}
_OPTIONAL = {"normal": ("min", "max")}
_DOC = ("unit", "source")
FIELDS = tuple(f.name for f in dataclasses.fields(ParticipantParams))


class PopulationError(ValueError):
    """A population file that cannot be used (the message names the entry)."""


@dataclass(frozen=True)
class Distribution:
    kind: str
    args: dict[str, float]
    unit: str = ""
    source: str = ""

    def draw(self, rng: np.random.Generator, skill: float) -> float:
        a = self.args
        if self.kind == "normal":
            x = float(rng.normal(a["mean"], a["sd"]))
            if "min" in a or "max" in a:
                x = float(np.clip(x, a.get("min", -math.inf), a.get("max", math.inf)))
            return x
        if self.kind == "uniform":
            return float(rng.uniform(a["low"], a["high"]))
        if self.kind == "lognormal":
            return float(np.exp(rng.normal(a["mu"], a["sigma"])))
        if self.kind == "skill":
            return a["scale"] * skill
        return a["value"]  # fixed


@dataclass(frozen=True)
class Learning:
    """How a participant changes over a session's runs (``[learning]``; absent: it does not).

    skill_gain : how much its steering gains (k_far, k_near, k_int) rise with practice, as a
        fraction of the drawn ones, approached after many runs (McRuer and Jex 1967: practice
        raises the operator's gain and crossover frequency)
    exponent : the power law of practice (Newell and Rosenbloom 1981): after ``n`` runs the
        gains are ``1 + skill_gain * (1 - (1 + n) ** -exponent)`` times the drawn ones
    collision_slowdown : after each collision in a condition, its preferred speed in that
        condition's later runs is ``1 - collision_slowdown`` times what it was (Fuller 2005: a
        failure shows the task's demand exceeded its capability, and it lowers the demand)
    timeout_speedup : after each run of a condition it did not finish in time, its preferred
        speed in that condition's later runs is ``1 + timeout_speedup`` times what it was (the
        same account: it had capability to spare)
    """

    skill_gain: float = 0.0
    exponent: float = 0.5
    collision_slowdown: float = 0.0
    timeout_speedup: float = 0.0

    def practised(
        self, params: ParticipantParams, runs: int, collisions: int = 0, timeouts: int = 0
    ) -> ParticipantParams:
        """``params`` (as drawn) after ``runs`` earlier runs of the session, and ``collisions``
        and ``timeouts`` among the earlier runs of this condition; unchanged with no learning."""
        if runs < 0 or collisions < 0 or timeouts < 0:
            raise ValueError("runs, collisions and timeouts count from 0")
        g = 1.0 + self.skill_gain * (1.0 - (1.0 + runs) ** -self.exponent)
        v = (1.0 - self.collision_slowdown) ** collisions * (1.0 + self.timeout_speedup) ** timeouts
        if g == 1.0 and v == 1.0:
            return params
        return dataclasses.replace(
            params,
            k_far=params.k_far * g,
            k_near=params.k_near * g,
            k_int=params.k_int * g,
            preferred_speed=params.preferred_speed * v,
        )


def _number(value: Any) -> bool:
    """An int or float from TOML (not a bool, which Python counts as an int)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


_LEARNING = {  # key: (lowest, highest) allowed
    "skill_gain": (0.0, 10.0),
    "exponent": (0.0, 10.0),
    "collision_slowdown": (0.0, 0.9),
    "timeout_speedup": (0.0, 1.0),
}


def _learning(entry: Any) -> Learning:
    if not isinstance(entry, dict):
        raise PopulationError("[learning]: must be a table")
    values: dict[str, float] = {}
    for key, value in entry.items():
        if key in _DOC:
            continue
        if key not in _LEARNING:
            raise PopulationError(f"learning.{key}: unknown key")
        lo, hi = _LEARNING[key]
        if not _number(value) or not lo <= value <= hi:
            raise PopulationError(f"learning.{key}: must be a number from {lo:g} to {hi:g}")
        values[key] = float(value)
    return Learning(**values)


@dataclass(frozen=True)
class Population:
    """A loaded population file."""

    name: str
    description: str
    skill: Distribution
    parameters: dict[str, Distribution]
    text: str
    sha256: str
    path: Path | None = None
    learning: Learning = Learning()

    def draw(self, rng: np.random.Generator) -> ParticipantParams:
        """One participant of this pool."""
        skill = self.skill.draw(rng, 1.0)
        return ParticipantParams(**{f: self.parameters[f].draw(rng, skill) for f in FIELDS})


def _distribution(entry: Any, where: str, allow_skill: bool = True) -> Distribution:
    if not isinstance(entry, dict):
        raise PopulationError(f"{where}: must be a table with a distribution")
    kind = entry.get("distribution")
    kinds = [k for k in _REQUIRED if allow_skill or k != "skill"]
    if kind not in kinds:
        raise PopulationError(f"{where}.distribution: must be one of {', '.join(kinds)}")
    allowed = {"distribution", *_REQUIRED[kind], *_OPTIONAL.get(kind, ()), *_DOC}
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise PopulationError(f"{where}: unknown key {unknown[0]!r} for a {kind} distribution")
    args: dict[str, float] = {}
    for key in (*_REQUIRED[kind], *_OPTIONAL.get(kind, ())):
        if key not in entry:
            if key in _REQUIRED[kind]:
                raise PopulationError(f"{where}.{key}: missing")
            continue
        value = entry[key]
        if not _number(value) or not math.isfinite(value):
            raise PopulationError(f"{where}.{key}: must be a finite number, got {value!r}")
        args[key] = float(value)
    if kind == "normal" and args["sd"] < 0:
        raise PopulationError(f"{where}.sd: must be >= 0")
    if kind == "lognormal" and args["sigma"] < 0:
        raise PopulationError(f"{where}.sigma: must be >= 0")
    if kind == "uniform" and args["low"] > args["high"]:
        raise PopulationError(f"{where}: low must not exceed high")
    if kind == "normal" and args.get("min", -math.inf) > args.get("max", math.inf):
        raise PopulationError(f"{where}: min must not exceed max")
    return Distribution(kind, args, str(entry.get("unit", "")), str(entry.get("source", "")))


def _support(d: Distribution, skill: tuple[float, float]) -> tuple[float, float]:
    """The lowest and highest value ``d`` can draw (``skill``: the skill factor's)."""
    a = d.args
    if d.kind == "fixed":
        return a["value"], a["value"]
    if d.kind == "uniform":
        return a["low"], a["high"]
    if d.kind == "normal":
        if a["sd"] == 0.0:
            x = float(np.clip(a["mean"], a.get("min", -math.inf), a.get("max", math.inf)))
            return x, x
        return a.get("min", -math.inf), a.get("max", math.inf)
    if d.kind == "lognormal":
        x = math.exp(a["mu"])
        return (x, x) if a["sigma"] == 0.0 else (0.0, math.inf)
    ends = sorted(
        a["scale"] * k if math.isfinite(k) or a["scale"] != 0.0 else 0.0 for k in skill
    )  # skill: scale x the skill factor
    return ends[0], ends[1]


def _within_range(name: str, d: Distribution, skill: tuple[float, float]) -> None:
    """A parameter whose distribution can draw outside its physical range is refused."""
    lo, hi = _support(d, skill)
    low, high, open_low = RANGES[name]
    below = lo <= low if open_low else lo < low
    if below or hi > high:
        bound = ("above" if open_low else "at least") + f" {low:g}"
        span = bound + (f" and at most {high:g}" if math.isfinite(high) else "")
        unit = f" {d.unit}" if d.unit else ""
        drawn = f"{lo:g}{unit}" if below else f"{hi:g}{unit}"
        how = " (a normal law needs a min)" if d.kind == "normal" and "min" not in d.args else ""
        raise PopulationError(f"parameters.{name}: must be {span}, but can draw {drawn}{how}")


def parse_population(text: str, source: str = "population", path: Path | None = None) -> Population:
    """A population from TOML text; :class:`PopulationError` names what is wrong."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PopulationError(f"{source}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"name", "description", "skill", "parameters", "learning"})
    if unknown:
        raise PopulationError(f"{source}: unknown key {unknown[0]!r}")
    name = data.get("name", "")
    if not isinstance(name, str) or not name:
        raise PopulationError(f"{source}: name: must be a non-empty string")
    skill = _distribution(
        data.get("skill", {"distribution": "fixed", "value": 1.0}), "skill", allow_skill=False
    )
    params = data.get("parameters")
    if not isinstance(params, dict):
        raise PopulationError(f"{source}: [parameters]: missing")
    extra = sorted(set(params) - set(FIELDS))
    if extra:
        raise PopulationError(
            f"parameters.{extra[0]}: not a parameter of the synthetic participant"
        )
    missing = [f for f in FIELDS if f not in params]
    if missing:
        raise PopulationError(f"parameters.{missing[0]}: missing (every parameter needs an entry)")
    dists = {f: _distribution(params[f], f"parameters.{f}") for f in FIELDS}
    skill_range = _support(skill, (1.0, 1.0))
    for f in FIELDS:
        _within_range(f, dists[f], skill_range)
    return Population(
        name,
        str(data.get("description", "")),
        skill,
        dists,
        text,
        hashlib.sha256(text.encode()).hexdigest(),
        path,
        _learning(data.get("learning", {})),
    )


def load_population(path: str | Path) -> Population:
    """Read a population file (one line naming the file on any error)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise PopulationError(f"{p}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise PopulationError(f"{p}: not UTF-8 text") from None
    try:
        return parse_population(text, str(p), p)
    except PopulationError as exc:
        msg = str(exc)
        raise PopulationError(msg if msg.startswith(str(p)) else f"{p}: {msg}") from None


@functools.cache
def default_population() -> Population:
    """The built-in pool (``protocols/populations/default.toml``)."""
    from protocols import ROOT

    return load_population(Path(str(ROOT)) / "populations" / "default.toml")
