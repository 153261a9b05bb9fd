"""Study protocols: a study's design as a validated, frozen description with a content hash.

``protocols/paper.toml`` is the seed's Section 4.3, ``protocols/performance.toml`` its
Section 4.2 (docs/protocols.md explains every key). Loading checks everything and names the
offending entry: ``conditions[2].haptic_gain: must be >= 42 N/m``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.errors import ControllerConfigError
from controller.gains import SymmetricGain
from controller.step import ControllerConfig
from protocols import ROOT
from study.course import Course, CourseError, load_course
from study.population import Population, PopulationError, default_population, load_population

#: The built-in protocols, courses and rigs: the ``protocols`` package's data (package data in
#: an installed wheel, the repository's ``protocols/`` in a checkout).
PROTOCOLS = ROOT


def find_file(ref: str | Path, folder: str = "") -> Path:
    """The file ``ref`` names: a path if one exists, else a name (``paper``, ``sim-lab``).

    A name is looked up in the current folder's ``protocols/<folder>`` first (a study folder made
    by ``study init``, or the repository), then among the built-in files. What is not found is
    returned as given, for the caller to report as unreadable.
    """
    p = Path(ref)
    if p.exists() or p.suffix or len(p.parts) != 1:
        return p
    for base in (Path("protocols"), PROTOCOLS):
        candidate = base / folder / f"{p}.toml"
        if candidate.is_file():
            return candidate
    return p


def builtin_names(folder: str = "") -> list[str]:
    """The names of the built-in files in ``folder`` (``""``, ``"courses"``, ``"rigs"``)."""
    return sorted(f.stem for f in (PROTOCOLS / folder).glob("*.toml"))


CONDITION_NAMES = ("NH/NV", "H/NV", "NH/V", "H/V")
#: What a protocol may declare as its primary outcome (columns of the attempts table) and test.
PRIMARY_MEASURES = ("eL_rms", "eL_max", "ev_rms", "ew_rms", "d_rms", "d_max", "time_s")
PRIMARY_TESTS = ("anova_2x2", "anova_oneway", "mixed_model")
#: The outcomes the paper counts as a failure (Section 4.3), and a failure marked by hand: what
#: an attempt record without its own ``failed`` (written before records carried it) counts.
PAPER_FAILURES = ("collision", "timeout", "failure")


def attempt_failed(record: dict[str, Any]) -> bool:
    """Whether an attempt record failed: under its protocol (its ``failed``, written by the
    session from the protocol's ``trial.failure``), else by the paper's failures."""
    return bool(record.get("failed", record.get("outcome") in PAPER_FAILURES))


class ProtocolError(ValueError):
    """A protocol file that cannot be used; the message starts with the entry's path."""


@dataclass(frozen=True)
class Condition:
    """One experimental condition."""

    name: str
    haptic: bool
    visual: bool
    haptic_gain: float | None  #: N/m, fixed for this condition (None: the protocol's policy)


@dataclass(frozen=True)
class Analysis:
    """The protocol's primary analysis, fixed before the data (``[analysis]``)."""

    primary: str  #: the primary outcome, one of :data:`PRIMARY_MEASURES`
    test: str  #: one of :data:`PRIMARY_TESTS`
    alpha: float  #: the significance level of the primary test


@dataclass(frozen=True)
class Protocol:
    """A loaded protocol."""

    name: str
    description: str
    course: Course
    conditions: tuple[Condition, ...]
    order_policy: str  #: "random" (per subject, from a recorded seed) or "latin-square"
    practice_policy: str  #: "block" (all conditions before the first) or "experimenter-ends"
    practice_gains: str  #: "high"
    practice_synthetic_s: float  #: s of practice a synthetic participant gets without a console
    haptic_policy: str  #: "fixed" or "subject-chooses"
    haptic_gain: float | None  #: N/m when fixed
    haptic_min_gain: float  #: N/m, lowest a subject may choose (0 when fixed)
    haptic_default_gain: float  #: N/m, first offered to a subject
    high_gain: SymmetricGain
    low_gain: SymmetricGain
    degrade_at_line2: bool
    window_s: float
    time_limit_s: float
    failures: tuple[str, ...]
    redo_failures: bool
    ultimate_failure_after: int
    tlx: bool
    tlx_weights: bool
    performance_index: str
    survey: bool
    demographics: bool
    source_text: str
    sha256: str
    path: Path | None
    #: how a person's input without force display shows the haptic force ("pull", "rumble"); None:
    #: it cannot, and H conditions are refused on such an input
    haptic_substitute: str | None = None
    #: the declared primary analysis (``[analysis]``): None when the protocol declares none
    analysis: Analysis | None = None
    #: the synthetic participants' pool (``[participants] population``; the built-in default)
    population: Population = dataclasses.field(default_factory=default_population)
    #: the controller's settings: the master-to-command scaling of eq 15 (``[command]``)
    controller: ControllerConfig = dataclasses.field(default_factory=ControllerConfig)

    def condition(self, name: str) -> Condition:
        """The condition called ``name``."""
        for c in self.conditions:
            if c.name == name:
                return c
        raise ProtocolError(f"conditions: no condition {name!r} in protocol {self.name}")


def _get(table: dict[str, Any], key: str, path: str) -> Any:
    if not isinstance(table, dict) or key not in table:
        raise ProtocolError(f"{path}.{key}: missing" if path else f"{key}: missing")
    return table[key]


def _table(data: dict[str, Any], key: str) -> dict[str, Any]:
    value = _get(data, key, "")
    if not isinstance(value, dict):
        raise ProtocolError(f"{key}: must be a table")
    return value


def _bool(table: dict[str, Any], key: str, path: str) -> bool:
    value = _get(table, key, path)
    if not isinstance(value, bool):
        raise ProtocolError(f"{path}.{key}: must be true or false, got {value!r}")
    return value


def _num(
    table: dict[str, Any],
    key: str,
    path: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    above: float | None = None,
    unit: str = "",
) -> float:
    """A number in bounds: >= ``minimum``, > ``above``, <= ``maximum`` (docs/protocols.md)."""
    value = _get(table, key, path)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ProtocolError(f"{path}.{key}: must be a number, got {value!r}")
    u = f" {unit}" if unit else ""
    if minimum is not None and value < minimum:
        raise ProtocolError(f"{path}.{key}: must be >= {minimum:g}{u}, got {value:g}")
    if above is not None and value <= above:
        raise ProtocolError(f"{path}.{key}: must be > {above:g}{u}, got {value:g}")
    if maximum is not None and value > maximum:
        raise ProtocolError(f"{path}.{key}: must be <= {maximum:g}{u}, got {value:g}")
    return float(value)


#: Bounds of the protocol's numbers (beyond them a value is a typing mistake, not a design).
MAX_GAIN = 100.0  #: 1/s, a tracking gain's entries (the study's are 4-10)
MAX_HAPTIC_GAIN = 1000.0  #: N/m (the seed's 42-52)
MAX_TIME_LIMIT = 3600.0  #: s (the seed's 100)
MAX_WINDOW = 60.0  #: s, the degradation window (the seed's 1.5)
MAX_PRACTICE = 3600.0  #: s, a synthetic participant's practice per condition


def _known(table: dict[str, Any], path: str, keys: set[str]) -> None:
    """Refuse a key the protocol does not know (a misspelt one would otherwise be ignored)."""
    unknown = sorted(set(table) - keys)
    if unknown:
        where = f"{path}.{unknown[0]}" if path else unknown[0]
        raise ProtocolError(f"{where}: unknown key (known: {', '.join(sorted(keys))})")


def _choice(table: dict[str, Any], key: str, path: str, options: tuple[str, ...]) -> str:
    value = _get(table, key, path)
    if value not in options:
        raise ProtocolError(f"{path}.{key}: must be one of {', '.join(options)}, got {value!r}")
    return str(value)


def _gain(table: dict[str, Any], key: str, path: str) -> SymmetricGain:
    value = _get(table, key, path)
    if not (
        isinstance(value, list)
        and len(value) == 3
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise ProtocolError(f"{path}.{key}: must be [l11, l12, l22] in 1/s, got {value!r}")
    if not all(math.isfinite(v) and abs(v) <= MAX_GAIN for v in value):
        raise ProtocolError(
            f"{path}.{key}: entries must be within +-{MAX_GAIN:g} 1/s, got {value!r}"
        )
    try:
        return SymmetricGain.spd(*map(float, value), name=f"{path}.{key}")
    except ControllerConfigError as exc:
        raise ProtocolError(str(exc)) from None


def parse_protocol(text: str, base: Path | None = None, source: str = "protocol") -> Protocol:
    """Build a protocol from TOML text; course paths are relative to ``base``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(f"{source}: not valid TOML: {exc}") from None
    _known(data, "", {"name", "description", "course", "order", "practice", "haptic", "gains",
                      "trial", "forms", "conditions", "analysis", "participants",
                      "command", "grasp"})  # fmt: skip
    name = _get(data, "name", "")
    if not isinstance(name, str) or not name:
        raise ProtocolError("name: must be a non-empty string")
    description = str(data.get("description", ""))
    course_ref = _get(data, "course", "")
    if not isinstance(course_ref, str):
        raise ProtocolError("course: must be a path to a course file")
    course_path = (base or PROTOCOLS) / course_ref
    try:
        course = load_course(course_path)
    except CourseError as exc:
        raise ProtocolError(f"course: {exc}") from None

    participants = _table(data, "participants") if "participants" in data else {}
    _known(participants, "participants", {"population"})
    population = default_population()
    if "population" in participants:
        ref = participants["population"]
        if not isinstance(ref, str) or not ref:
            raise ProtocolError("participants.population: must be a path to a population file")
        try:
            population = load_population((base or PROTOCOLS) / ref)
        except PopulationError as exc:
            raise ProtocolError(f"participants.population: {exc}") from None

    order_table = _table(data, "order")
    _known(order_table, "order", {"policy"})
    order = _choice(order_table, "policy", "order", ("random", "latin-square"))
    practice = _table(data, "practice")
    _known(practice, "practice", {"policy", "gains", "synthetic_s"})
    practice_policy = _choice(practice, "policy", "practice", ("block", "experimenter-ends"))
    practice_gains = _choice(practice, "gains", "practice", ("high",))
    practice_synthetic_s = (
        _num(practice, "synthetic_s", "practice", minimum=0.0, maximum=MAX_PRACTICE, unit="s")
        if "synthetic_s" in practice
        else 20.0
    )

    haptic = _table(data, "haptic")
    _known(haptic, "haptic", {"policy", "substitute", "gain", "min_gain", "default_gain"})

    def haptic_num(table: dict[str, Any], key: str, path: str, minimum: float = 0.0) -> float:
        return _num(table, key, path, minimum=minimum, maximum=MAX_HAPTIC_GAIN, unit="N/m")

    haptic_policy = _choice(haptic, "policy", "haptic", ("fixed", "subject-chooses"))
    substitute = (
        _choice(haptic, "substitute", "haptic", ("pull", "rumble"))
        if "substitute" in haptic
        else None
    )
    if haptic_policy == "fixed":
        fixed: float | None = haptic_num(haptic, "gain", "haptic")
        min_gain = 0.0
        default_gain = fixed or 0.0
    else:
        fixed = None
        min_gain = haptic_num(haptic, "min_gain", "haptic")
        default_gain = haptic_num(haptic, "default_gain", "haptic", min_gain)

    gains = _table(data, "gains")
    _known(gains, "gains", {"high", "low", "degrade_at_line2", "window_s"})
    high = _gain(gains, "high", "gains")
    low = _gain(gains, "low", "gains")
    degrade = _bool(gains, "degrade_at_line2", "gains")
    window = _num(gains, "window_s", "gains", above=0.0, maximum=MAX_WINDOW, unit="s")

    command = data.get("command", {})
    if not isinstance(command, dict):
        raise ProtocolError("command: must be a table (eta1, eta2, scale, rate_filter_s)")
    _known(command, "command", {"eta1", "eta2", "scale", "rate_filter_s"})
    from study.trial import CALIBRATED  # what the synthetic participants are made for

    # protocol key -> (ControllerConfig field, unit); a key left out keeps the calibrated value
    keys = {"eta1": ("eta1", "(m/s)/m"), "eta2": ("eta2", "(rad/s)/m"),
            "scale": ("command_scale", "command metres per handle metre")}  # fmt: skip
    given: dict[str, Any] = {  # ControllerConfig field -> value
        field: _num(command, key, "command", above=0.0, maximum=1000.0, unit=unit)
        for key, (field, unit) in keys.items()
        if key in command
    }
    if "rate_filter_s" in command:
        given["rate_filter"] = _num(
            command, "rate_filter_s", "command", minimum=0.0, maximum=1.0, unit="s"
        )
    grasp = data.get("grasp", {})
    if not isinstance(grasp, dict):
        raise ProtocolError(
            "grasp: must be a table (centring_gain, stiffening, stiffening_length_m)"
        )
    _known(grasp, "grasp", {"centring_gain", "stiffening", "stiffening_length_m"})
    if "centring_gain" in grasp:
        given["centring_gain"] = _num(grasp, "centring_gain", "grasp", above=0.0, maximum=100.0)
    if "stiffening" in grasp:
        given["grasp_stiffening"] = _num(grasp, "stiffening", "grasp", minimum=0.0, maximum=100.0)
    if "stiffening_length_m" in grasp:
        given["grasp_stiffening_length"] = _num(
            grasp, "stiffening_length_m", "grasp", above=0.0, maximum=1.0, unit="m"
        )
    controller = dataclasses.replace(CALIBRATED, **given)

    trial = _table(data, "trial")
    _known(trial, "trial", {"time_limit_s", "failure", "redo_failures", "ultimate_failure_after"})
    time_limit = _num(trial, "time_limit_s", "trial", minimum=1.0, maximum=MAX_TIME_LIMIT, unit="s")
    failures = _get(trial, "failure", "trial")
    if not (isinstance(failures, list) and all(f in ("collision", "timeout") for f in failures)):
        raise ProtocolError("trial.failure: must be a list of 'collision' and 'timeout'")
    redo = _bool(trial, "redo_failures", "trial")
    ultimate = _get(trial, "ultimate_failure_after", "trial")
    if isinstance(ultimate, bool) or not isinstance(ultimate, int) or not 1 <= ultimate <= 100:
        raise ProtocolError("trial.ultimate_failure_after: must be a whole number in 1-100")

    forms = _table(data, "forms")
    _known(forms, "forms", {"tlx", "tlx_weights", "performance_index", "survey", "demographics"})
    tlx = _bool(forms, "tlx", "forms")
    tlx_weights = _bool(forms, "tlx_weights", "forms")
    index = _choice(forms, "performance_index", "forms", ("20-per-failure", "none"))
    survey = _bool(forms, "survey", "forms")
    demographics = _bool(forms, "demographics", "forms")

    analysis = None
    if "analysis" in data:
        table = _table(data, "analysis")
        _known(table, "analysis", {"primary", "test", "alpha"})
        analysis = Analysis(
            primary=_choice(table, "primary", "analysis", PRIMARY_MEASURES),
            test=_choice(table, "test", "analysis", PRIMARY_TESTS),
            alpha=_num(table, "alpha", "analysis", above=0.0, maximum=0.5, unit="")
            if "alpha" in table
            else 0.05,
        )

    raw = _get(data, "conditions", "")
    if not isinstance(raw, list) or not raw:
        raise ProtocolError("conditions: must be a non-empty list")
    conditions = []
    seen = set()
    for i, entry in enumerate(raw):
        path = f"conditions[{i}]"
        if not isinstance(entry, dict):
            raise ProtocolError(f"{path}: must be a table")
        _known(entry, path, {"name", "haptic", "visual", "haptic_gain"})
        cname = _choice(entry, "name", path, CONDITION_NAMES)
        if cname in seen:
            raise ProtocolError(f"{path}.name: {cname} appears twice")
        seen.add(cname)
        h = _bool(entry, "haptic", path)
        v = _bool(entry, "visual", path)
        if (h, v) != (cname.startswith("H/"), cname.endswith("/V")):
            raise ProtocolError(f"{path}: haptic/visual do not match the name {cname}")
        gain = None
        if "haptic_gain" in entry:
            if not h:
                raise ProtocolError(
                    f"{path}.haptic_gain: only a haptic condition has a haptic gain"
                )
            gain = haptic_num(entry, "haptic_gain", path, max(min_gain, 0.0))
        conditions.append(Condition(cname, h, v, gain))
    return Protocol(
        name=name,
        description=description,
        course=course,
        conditions=tuple(conditions),
        order_policy=order,
        practice_policy=practice_policy,
        haptic_substitute=substitute,
        practice_gains=practice_gains,
        practice_synthetic_s=practice_synthetic_s,
        haptic_policy=haptic_policy,
        haptic_gain=fixed,
        haptic_min_gain=min_gain,
        haptic_default_gain=default_gain,
        high_gain=high,
        low_gain=low,
        degrade_at_line2=degrade,
        window_s=window,
        time_limit_s=time_limit,
        failures=tuple(failures),
        redo_failures=redo,
        ultimate_failure_after=ultimate,
        tlx=tlx,
        tlx_weights=tlx_weights,
        performance_index=index,
        survey=survey,
        demographics=demographics,
        source_text=text,
        sha256=hashlib.sha256(text.encode()).hexdigest(),
        path=None,
        analysis=analysis,
        population=population,
        controller=controller,
    )


def load_protocol(path: str | Path) -> Protocol:
    """Load a protocol file, or a protocol by name (``paper``; :func:`find_file`)."""
    p = find_file(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProtocolError(
            f"{p}: no such file, nor a built-in protocol ({', '.join(builtin_names())})"
        ) from None
    except OSError as exc:
        raise ProtocolError(f"{p}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    return dataclasses.replace(parse_protocol(text, p.parent, str(p)), path=p)
