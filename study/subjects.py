"""Participants (pseudonymous IDs only), their consent record and their session plan."""

from __future__ import annotations

import datetime as dt
import re
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from study import __version__
from study.orders import latin_square_order, random_order
from study.protocol import PROTOCOLS, Protocol, attempt_failed
from study.store import StoreError, read, write_new

ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,31}")


class SubjectError(ValueError):
    """A bad subject ID or request."""


def check_id(subject: str) -> str:
    """The ID if it is pseudonymous-looking (letters, digits, - and _; no spaces, so no names)."""
    if not ID_PATTERN.fullmatch(subject):
        raise SubjectError(
            f"subject: {subject!r} is not a pseudonymous ID (1-32 letters, digits, '-' or '_', "
            "starting with a letter or digit; never a name)"
        )
    return subject


def subject_dir(data: Path, subject: str) -> Path:
    return data / check_id(subject)


def check_registration(
    data: Path, subject: str, consent_given: bool, form_version: str, date: str | None
) -> None:
    """Everything :func:`add_subject` checks, without writing anything."""
    check_id(subject)
    if not consent_given:
        raise SubjectError(
            "consent: a subject is registered only after informed consent (--consent-given)"
        )
    if not form_version.strip():
        raise SubjectError("consent: the consent form's version is required (--consent-form)")
    if date is not None:
        try:
            dt.date.fromisoformat(date)
        except ValueError:
            raise SubjectError(f"consent: date must be YYYY-MM-DD, got {date!r}") from None
    if (subject_dir(data, subject) / "subject.json").exists():
        raise SubjectError(f"subject: {subject} is already registered")


def add_subject(
    data: Path,
    subject: str,
    *,
    consent_given: bool,
    form_version: str,
    date: str | None = None,
    synthetic: bool = False,
    demographics: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Register a subject with the record that informed consent was given."""
    check_registration(data, subject, consent_given, form_version, date)
    when = date or dt.date.today().isoformat()
    record = {
        "id": subject,
        "consent": {"given": True, "date": when, "form_version": form_version.strip()},
        "registered_with": __version__,
        "synthetic": synthetic,
        "demographics": demographics,
    }
    path = subject_dir(data, subject) / "subject.json"
    try:
        write_new(path, record)  # refuses an existing record even if one appeared meanwhile
        from study.store import append_manifest

        append_manifest(path.parent, path)
    except StoreError as exc:
        raise SubjectError(str(exc)) from None
    return record


def exclude_subject(data: Path, subject: str, reason: str) -> Path:
    """Record that a subject is left out of the analysis, and why (``exclusion.json``, never
    overwritten: an exclusion stands once recorded). The subject's data are kept."""
    sdir = subject_dir(data, subject)
    if not (sdir / "subject.json").exists():
        raise SubjectError(f"subject: {subject} is not registered in {data}")
    reason = reason.strip()
    if not reason:
        raise SubjectError("reason: an exclusion needs a reason")
    path = sdir / "exclusion.json"
    if path.exists():
        raise SubjectError(f"subject: {subject} is already excluded ({read(path).get('reason')})")
    import datetime

    write_new(
        path, {"subject": subject, "reason": reason, "date": datetime.date.today().isoformat()}
    )
    from study.store import append_manifest

    append_manifest(sdir, path)
    return path


def subjects(data: Path) -> list[str]:
    """Registered subject IDs, sorted."""
    if not data.is_dir():
        return []
    return sorted(p.parent.name for p in data.glob("*/subject.json"))


@dataclass(frozen=True)
class Plan:
    """A subject's session plan: written before anything else and never changed."""

    subject: str
    protocol: str
    protocol_sha256: str
    order: tuple[str, ...]
    order_policy: str
    order_seed: int | None  #: for a random order
    subject_index: int | None  #: for a Latin square: the row used
    trial_seeds: tuple[int, ...]  #: one per condition, for the simulated lab
    #: the SHA-256 of the course and of the synthetic participants' pool the protocol named
    #: (None in a plan written before plans recorded them)
    course_sha256: str | None = None
    population_sha256: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "subject": self.subject,
            "protocol": self.protocol,
            "protocol_sha256": self.protocol_sha256,
            "order": list(self.order),
            "order_policy": self.order_policy,
            "order_seed": self.order_seed,
            "subject_index": self.subject_index,
            "trial_seeds": list(self.trial_seeds),
            "course_sha256": self.course_sha256,
            "population_sha256": self.population_sha256,
        }


def consent_record(data: Path, subject: str) -> dict[str, Any]:
    """The subject's registration record, checked: informed consent given, with its date and
    form version (a ``subject.json`` that is not one is refused by name)."""
    path = subject_dir(data, subject) / "subject.json"
    try:
        rec = read(path)
    except StoreError as exc:
        raise SubjectError(str(exc)) from None
    consent = rec.get("consent") if isinstance(rec, dict) else None
    ok = (
        isinstance(consent, dict)
        and consent.get("given") is True
        and isinstance(consent.get("date"), str)
        and isinstance(consent.get("form_version"), str)
        and rec.get("id") == subject
    )
    if not ok:
        raise SubjectError(
            f"{path}: not a consent record for {subject} (id, consent.given, date, form_version)"
        )
    return dict(rec)


def _built_in(protocol: Protocol) -> bool:
    """Whether ``protocol`` was read from the software's own files (not a study folder's copy)."""
    if protocol.path is None:
        return False
    try:
        return protocol.path.resolve().is_relative_to(PROTOCOLS.resolve())
    except OSError:
        return False


def make_plan(
    data: Path,
    subject: str,
    protocol: Protocol,
    seed: int | None = None,
    index: int | None = None,
) -> Plan:
    """Write the subject's plan (condition order and seeds) or return the one already written.
    ``index``: the subject's row of a Latin square (default: the subjects planned before it in
    ``data``)."""
    sdir = subject_dir(data, subject)
    if not (sdir / "subject.json").exists():
        raise SubjectError(
            f"subject: {subject} is not registered (study subjects add {subject} ...)"
        )
    consent_record(data, subject)
    path = sdir / "plan.json"
    if path.exists():
        plan = load_plan(data, subject)
        if plan.protocol_sha256 != protocol.sha256:
            if plan.protocol != protocol.name:  # another protocol given, or none (paper)
                raise SubjectError(
                    f"plan: {subject} was planned with protocol {plan.protocol}, not "
                    f"{protocol.name}: give it (--protocol {plan.protocol}, the file or the name)"
                )
            _refuse_changed(
                f"plan: {subject} was planned with protocol {plan.protocol}", "protocol",
                plan.protocol_sha256, protocol.sha256, _built_in(protocol),
                "put the file back as it was, or save the change as a new protocol (another "
                "file and name) for new subjects",
            )  # fmt: skip
        same_named_file(plan, protocol, "course", plan.course_sha256, protocol.course.sha256)
        return plan
    names = [c.name for c in protocol.conditions]
    order_seed = secrets.randbits(32) if seed is None else seed
    if protocol.order_policy == "random":
        order = [names[i] for i in random_order(len(names), order_seed)]
        index = None
    else:
        if index is None:
            index = sum(1 for s in subjects(data) if (data / s / "plan.json").exists())
        order = [names[i] for i in latin_square_order(len(names), index)]
    plan = Plan(
        subject=subject,
        protocol=protocol.name,
        protocol_sha256=protocol.sha256,
        order=tuple(order),
        order_policy=protocol.order_policy,
        order_seed=order_seed if protocol.order_policy == "random" else None,
        subject_index=index,
        trial_seeds=tuple(derived_seeds(order_seed, len(names))),
        course_sha256=protocol.course.sha256,
        population_sha256=protocol.population.sha256,
    )
    write_new(path, plan.as_dict())
    from study.store import append_manifest

    append_manifest(path.parent, path)
    return plan


def same_named_file(plan: Plan, protocol: Protocol, what: str, then: str | None, now: str) -> None:
    """Refuse (SubjectError) a subject whose protocol names another ``what`` file (its
    ``course``, or the ``pool`` of synthetic participants) than the one it was planned with:
    the protocol's own hash does not cover the files it names, and a subject's trials are all
    on one course, by one participant. A plan from before plans recorded them (``then`` None)
    is not checked."""
    if then is None or then == now:
        return
    _refuse_changed(
        f"plan: {plan.subject} was planned with protocol {plan.protocol}'s {what}", what, then,
        now, _built_in(protocol),
        f"put the {what} file back as it was, or name the changed one in a new protocol "
        "(another file and name) for new subjects",
    )  # fmt: skip


def _refuse_changed(
    planned: str, what: str, then: str, now: str, built_in: bool, remedy: str
) -> None:
    """SubjectError: the ``what`` file ``planned`` names had SHA-256 ``then`` and has ``now``.
    A built-in file changed with the software (another version planned the subject); a study's
    own file was edited, and ``remedy`` says what to do."""
    if built_in:
        raise SubjectError(
            f"{planned} ({then[:12]}) as another version of this software had it, not as this "
            f"one has it ({now[:12]}): a subject's {what} does not change; finish the subject "
            "with that version, or plan new subjects in another data folder (--data)"
        )
    raise SubjectError(
        f"{planned} ({then[:12]}), not this one ({now[:12]}): a subject's {what} does not "
        f"change; {remedy}"
    )


def derived_seeds(seed: int, n: int) -> list[int]:
    """``n`` trial seeds derived from the plan's seed (for the simulated lab)."""
    return [int(v) for v in np.random.default_rng([seed, 11]).integers(0, 2**31 - 1, size=n)]


def load_plan(data: Path, subject: str) -> Plan:
    raw = read(subject_dir(data, subject) / "plan.json")
    return Plan(
        subject=raw["subject"],
        protocol=raw["protocol"],
        protocol_sha256=raw["protocol_sha256"],
        order=tuple(raw["order"]),
        order_policy=raw["order_policy"],
        order_seed=raw["order_seed"],
        subject_index=raw["subject_index"],
        trial_seeds=tuple(raw["trial_seeds"]),
        course_sha256=_sha(raw.get("course_sha256")),
        population_sha256=_sha(raw.get("population_sha256")),
    )


def _sha(value: object) -> str | None:
    """A plan's recorded SHA-256, or None: none recorded (or not one, as a hand edit may leave)."""
    return value if isinstance(value, str) else None


def plural(n: int, thing: str) -> str:
    """``n`` things, in English: 1 attempt, 2 attempts."""
    return f"{n} {thing}" + ("" if n == 1 else "s")


def status(data: Path, subject: str | None = None) -> list[str]:
    """One line per subject: consent, plan, progress."""
    ids = [check_id(subject)] if subject else subjects(data)
    if subject and subject not in subjects(data):
        raise SubjectError(f"subject: {subject} is not registered")
    lines = []
    for s in ids:
        consent = consent_record(data, s)["consent"]
        line = f"{s}: consent {consent['date']} (form {consent['form_version']})"
        if (data / s / "plan.json").exists():
            plan = load_plan(data, s)
            line += f"; protocol {plan.protocol}, order {' > '.join(plan.order)}"
            parts = []
            for i, name in enumerate(plan.order):
                slug = name.replace("/", "-")
                recs = [read(r) for r in sorted((data / s / slug).glob("attempt-*.json"))]
                if not recs:
                    runs = len(list((data / s / slug).glob("practice-*.json")))
                    if runs:
                        over = (data / s / slug / "practice.json").exists()
                        parts.append(
                            f"{name} {'practice over' if over else 'practising'} "
                            f"({plural(runs, 'practice run')})"
                        )
                    continue
                # the record says whether it failed under its protocol (older records do not:
                # the paper's failures then) and whether it was measured
                failed = [attempt_failed(r) for r in recs]
                ok = any(
                    r["outcome"] == "success" or (r.get("counts") == "measured" and not f)
                    for r, f in zip(recs, failed, strict=True)
                )
                fails = sum(failed)
                # a condition left without a success ended in the ultimate failure: its form
                # was filled, or the session went on to the next condition
                later = any((data / s / n.replace("/", "-")).is_dir() for n in plan.order[i + 1 :])
                ended = (data / s / f"tlx-{slug}.json").exists() or later
                state = "done" if ok else "ultimate failure" if ended else "in progress"
                parts.append(f"{name} {state} ({plural(len(recs), 'attempt')}, {fails} failed)")
            line += "; " + (", ".join(parts) if parts else "no attempts yet")
            if (data / s / "survey.json").exists():
                line += "; complete"
        else:
            line += "; no plan yet"
        lines.append(line + _manifest_note(data / s))
    return lines


def _manifest_note(sdir: Path) -> str:
    """What the status says of files the manifest does not list, or whose bytes changed. While a
    session runs, the file it is writing is not listed yet: no alarm for it, the session said."""
    from study.store import session_holder, unlisted

    missing, changed = unlisted(sdir)
    note = ""
    running = session_holder(sdir)
    if running is not None:
        note += f"; session running ({running}): files it has not listed yet are not checked"
    elif missing:
        note += f"; NOT IN THE MANIFEST: {', '.join(missing)}"
    if changed:
        note += f"; CHANGED OR GONE SINCE RECORDED: {', '.join(changed)}"
    return note
