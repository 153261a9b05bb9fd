"""A subject's session (seed Section 4.3): conditions in the planned order, attempts re-done on
failure, forms after each condition, everything saved the moment it exists, resumable.

Layout under ``data/<ID>/``: ``subject.json``, ``plan.json``, then per condition
``<C>/haptic.json`` (the haptic gain in force), ``<C>/attempt-NN.mcap`` and ``<C>/attempt-NN.json``
(its outcome), ``tlx-<C>.json``, and ``survey.json`` at the end. Nothing is overwritten: the state
of a session is what these files say, so ``run_session`` after a crash continues at the first
missing file. An attempt whose log exists without its outcome record was interrupted: it is
recorded as aborted (its log kept, recovered if it was cut off) and run again.

The participant is whoever the rig names: a synthetic participant (its forms answered
synthetically and marked ``synthetic``), or a person at the participant's screen
(``devices.screen``), who drives with the rig's input and answers every form in the terminal.
With the ``block`` practice policy (the seed's) all conditions are practised, in the planned
order, before the first condition's attempts; with ``experimenter-ends`` each condition's practice
comes just before its attempts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from typing import Protocol as Protocol_

import numpy as np

from devices.sim.participant import ParticipantParams
from devices.sim.profiles import (
    PROFILE_REVISION,
    lab_label,
    logged_revision,
    profile_named,
    revised_name,
    revision_of,
    unrevised_name,
)
from study.experience import from_record, respondent_bias, synthetic_survey, synthetic_tlx
from study.forms import (
    FormAborted,
    Terminal,
    TlxAnswers,
    performance_index,
    run_form,
    run_tlx,
    survey_items,
)
from study.log import LogError
from study.logread import read_log
from study.population import Population
from study.protocol import Protocol
from study.record import record_trial, recover
from study.rig import Rig, RigError, check_rig_protocol, load_rig
from study.store import (
    SubjectLock,
    append_manifest,
    manifest_files,
    read,
    sha256_file,
    write_new,
)
from study.subjects import Plan, make_plan, plural, same_named_file, subject_dir
from study.trial import TrialResult, TrialSetup, run_trial


def _slug(condition: str) -> str:
    return condition.replace("/", "-")


def synthetic_params(plan: Plan, population: Population) -> ParticipantParams:
    """The synthetic participant standing in for this subject (the same in every condition),
    drawn from the protocol's population."""
    return population.draw(np.random.default_rng([plan.trial_seeds[0], 99]))


class Console(Protocol_):
    """The experimenter's console (see study.console): a live line during a trial, keys polled
    by the trial (``a`` abort, ``f`` failure, ``e`` end practice), and questions between trials."""

    def start(self, title: str, practice: bool = False) -> None: ...
    def status(self, info: dict[str, float]) -> None: ...
    def poll(self) -> object: ...
    def stop(self) -> None: ...
    def ask(self, question: str, default: str) -> str: ...


#: Attempts in a row that the rig may end (a device fault, the window closed) before the session
#: stops and says so; the experimenter's own aborts do not count. Each run of the command gets as
#: many again, so a fixed rig resumes where it stopped.
MAX_RIG_ABORTS = 3
_BY_EXPERIMENTER = "aborted by the experimenter"

#: The outcome of a practice run ended by the experimenter's key.
PRACTICE_END = "practice-end"


@dataclass
class SessionProgress:
    """What a session did, for the console and the tests."""

    attempts: list[
        dict[str, Any]
    ]  #: the attempts this call ran (none when resuming a finished one)


def run_session(
    data: Path,
    subject: str,
    protocol: Protocol,
    *,
    on_event: Callable[[str], None] | None = None,
    console: Console | None = None,
    rig: Rig | None = None,
    live: Any = None,
    keep_logs: bool = True,
) -> SessionProgress:
    """Run (or resume) a subject's whole session on ``rig`` (the simulated lab by default).
    ``keep_logs=False`` (a synthetic session whose records alone are wanted: ``study power``)
    runs every trial through the same loop without writing its log; the records then name none.

    A rig the protocol cannot run on (H conditions on an input that cannot display a force) and
    a person's session without the experimenter's console are refused before anything is
    written."""
    rig = rig or load_rig()
    if not keep_logs and rig.person:
        raise RigError("a person's session keeps its logs")
    check_rig_protocol(rig, protocol)
    if rig.person and console is None:
        raise RigError(
            "a person's session needs the experimenter's console: run 'study run' in a terminal"
        )
    sdir = subject_dir(data, subject)
    # one session per subject at a time (the lock goes with the process, even a killed one)
    lock = SubjectLock(sdir, "study run") if sdir.is_dir() else None
    say = on_event or (lambda _msg: None)
    try:
        _same_participant(sdir, subject, rig)
        profile = _same_lab(sdir, subject, rig, say)
    except BaseException:
        if lock is not None:
            lock.release()
        raise
    seat = Seat(rig, protocol, console, say)
    seat.profile = profile
    seat.live = live  # a study.live.LiveView (--live): every attempt's log also feeds it
    seat.keep_logs = keep_logs
    try:
        seat.open()  # a window that cannot open is refused before anything is written
        plan = make_plan(data, subject, protocol)  # written first, or the existing one
        if seat.synthetic:  # the pool it is drawn from (a person's session does not use it)
            same_named_file(
                plan, protocol, "pool", plan.population_sha256, protocol.population.sha256
            )
        _sweep_manifest(sdir)
        seat.params = synthetic_params(plan, protocol.population)
        return _conditions(data, subject, protocol, plan, seat)
    finally:
        seat.close()
        if lock is not None:
            lock.release()


def _who(synthetic: bool, kind: str) -> str:
    """Who takes part, and on which lab, in words."""
    lab = "the real rig" if kind == "hardware" else "the simulated lab"
    return f"{'a synthetic participant' if synthetic else 'a person'} on {lab}"


def _same_participant(sdir: Path, subject: str, rig: Rig) -> None:
    """A session is one participant's on one lab: a person's session resumed on a rig that
    seats a synthetic participant would be finished by it (and the reverse, or the simulated
    lab's on the real rig), one session of two; so would a person's resumed with another input
    (a mouse, then a gamepad: another task, and another display of the haptic cue). Its runs'
    records say who ran them, with which input; refused before anything is written."""
    now = _who(not rig.person, rig.kind)
    for path, record in _run_records(sdir):
        then = _who(bool(record.get("synthetic", True)), str(record.get("rig", "simulated")))
        if then != now:
            raise RigError(
                f"subject {subject}: the session was begun by {then} "
                f"({path.relative_to(sdir)}), and rig {rig.name} seats {now}: resume it on "
                "the rig it began on (--rig)"
            )
        used = record.get("input")
        if rig.person and isinstance(used, str) and used != rig.input:  # one person, one input
            raise RigError(
                f"subject {subject}: the session was begun with input {used} "
                f"({path.relative_to(sdir)}), and rig {rig.name} takes {rig.input}: resume it "
                "on the rig it began on (--rig)"
            )


def _same_lab(sdir: Path, subject: str, rig: Rig, say: Callable[[str], None]) -> str:
    """The simulated lab a subject's runs go on (a profile name, devices.sim.profiles): the
    rig's, or the revision of it the session began on, so that one subject's runs are all on
    one lab (a session begun by an earlier version of the software finishes on its lab as that
    version had it, and says so). A session begun on another lab (another profile, or a rig's
    other changes to it), or on a revision this version cannot simulate, is refused before
    anything is written. Each run's record names its lab; an earlier version's record does not,
    and its log's metadata does. The real rig's runs have no profile."""
    if rig.kind != "simulated":
        return rig.profile
    labs: dict[tuple[str, int], Path] = {}
    for path, record in _run_records(sdir):
        lab = _record_lab(path, record)
        if lab is not None:
            labs.setdefault(lab, path)
    now = lab_label(rig.profile, PROFILE_REVISION)
    for (name, revision), path in labs.items():
        if unrevised_name(name) != rig.profile:
            raise RigError(
                f"subject {subject}: the session was begun on the simulated lab as "
                f"{lab_label(name, revision)} ({path.relative_to(sdir)}), and rig {rig.name} "
                f"runs {now}: resume it on the rig it began on (--rig)"
            )
    if not labs:
        return rig.profile
    (name, revision), path = max(labs.items(), key=lambda item: item[0][1])  # the latest
    profile = revised_name(rig.profile, revision)
    if revision > PROFILE_REVISION or profile_named(profile) is None:
        raise RigError(
            f"subject {subject}: the session was begun on the simulated lab as "
            f"{lab_label(name, revision)} ({path.relative_to(sdir)}), which this version of "
            "the software cannot simulate: finish it with the version that began it"
        )
    if profile != rig.profile:  # that lab has changed since (an unchanged one runs as it is)
        say(
            f"subject {subject}: resumed on {lab_label(profile, revision)}, the lab it began "
            f"on (this version's is revision {PROFILE_REVISION})"
        )
    return profile


def _record_lab(path: Path, record: dict[str, Any]) -> tuple[str, int] | None:
    """The simulated lab a run's record names (its profile name and revision), else its log's
    (an earlier version's record), or None: a run on the real rig, or without a readable log."""
    if record.get("rig", "simulated") != "simulated":
        return None
    try:
        return str(record["lab"]), int(record["lab_revision"])
    except (KeyError, TypeError, ValueError):
        pass  # an earlier version's record (or one edited by hand): its log says
    log = record.get("log")
    if not log or not (path.parent / str(log)).is_file():
        return None
    try:
        meta = read_log(path.parent / str(log), channels=()).metadata.get("trial", {})
    except LogError:
        return None
    if meta.get("kind") != "simulation" or "profile" not in meta:
        return None
    return meta["profile"], logged_revision(meta)


def _run_records(sdir: Path) -> Iterator[tuple[Path, dict[str, Any]]]:
    """Every run's record of a subject's session, practice runs first, each in name order."""
    for pattern in ("*/practice-*.json", "*/attempt-*.json"):
        for path in sorted(sdir.glob(pattern)):
            yield path, read(path)


class Seat:
    """Who takes part in a session and how: a synthetic participant, or a person at the
    participant's screen (opened for the session, re-opened if they close it) driving with an
    input at the screen or the Omega 3, on the simulated lab or the real rig (whose devices are
    opened and checked before the first trial, and kept for the session)."""

    def __init__(
        self,
        rig: Rig,
        protocol: Protocol,
        console: Console | None,
        say: Callable[[str], None],
    ) -> None:
        self.rig, self.console, self.say = rig, console, say
        self.synthetic = not rig.person
        #: the simulated lab's profile the trials run on: the rig's, or the revision of it the
        #: session began on (_same_lab); "hardware" on the real rig
        self.profile = rig.profile
        self.params: ParticipantParams | None = None  #: the synthetic participant, once planned
        self.screen: Any = None
        self.devices: Any = None  #: the real rig's devices, once open
        self.omega: Any = None  #: the Omega 3, when the person drives with it
        self.live: Any = None  #: the Foxglove live view (``--live``), fed by each log's writer
        self.keep_logs = True  #: False: trials run without their logs (synthetic sessions only)
        self.substitute = protocol.haptic_substitute if rig.person and not rig.omega else None
        if rig.person:
            from devices.screen.station import ParticipantScreen
            from study.lab import screen_scene

            hardware = rig.hardware is not None
            self.screen = ParticipantScreen(
                screen_scene(protocol.course, "lab" if hardware else rig.profile),
                input=str(rig.input),
                substitute=self.substitute,
                script=[list(t) for t in rig.script] if rig.script else None,
                pictures=hardware,
            )

    def describe(self) -> dict[str, Any]:
        """What the records say of the participant, the rig and the force display."""
        lab = (
            {"lab": self.profile, "lab_revision": revision_of(self.profile)}
            if self.rig.kind == "simulated"
            else {}
        )
        if self.synthetic:
            return {"synthetic": True, **lab}
        display = "omega" if self.rig.omega else self.substitute or "none"
        return {
            "synthetic": False,
            "operator": "person",
            "input": self.rig.input,
            "haptic_display": display,
            "rig": self.rig.kind,
            **lab,
        }

    def lab(self, setup: TrialSetup, title: str) -> Any:
        """The lab of one trial: None (the default simulated lab with the synthetic participant),
        the simulated lab with the person at the screen (whose window shows ``title``), or the
        real rig."""
        if self.screen is None:
            return None
        from devices.omega import FORCE_LIMIT
        from devices.screen.station import PersonOperator, ScreenMaster
        from study.lab import person_seat, simulated_lab

        self.screen.open()
        self.screen.message([title, "", "Wait for the experimenter to start."])
        if self.devices is not None:
            master = self.omega or ScreenMaster(self.screen, FORCE_LIMIT, self.substitute)
            return self.devices.lab(PersonOperator(self.screen), master)
        seat = person_seat(self.screen, self.substitute, master=self.omega)
        return simulated_lab(setup, seat, wall_clock=True)

    def open(self) -> None:
        """Open the participant's window (a person's session) and the real rig's devices, and
        check them; a device that fails is refused in one line before anything is written."""
        if self.screen is None:
            return
        self.screen.open()
        self.screen.message(["Welcome. The experimenter will start the first run."])
        rig = self.rig
        if rig.hardware is not None:
            from study.check import check_devices
            from study.hardware import Devices, HardwareError

            try:
                self.devices = Devices(
                    rig.hardware,
                    picture_size=self.screen.picture_size,
                    omega_sdk=rig.omega_sdk if rig.omega else None,
                )
            except HardwareError as exc:
                raise RigError(f"rig {rig.name}: {exc}") from None
            self.omega = self.devices.omega
            self.say(f"rig {rig.name}: checking every device")
            findings = check_devices(self.devices)
            for f in findings:
                self.say(f"{'ok  ' if f.ok else 'FAIL'} {f.device:<7} {f.detail}")
            bad = [f for f in findings if not f.ok]
            if bad:
                raise RigError(f"rig {rig.name}: {bad[0].device}: {bad[0].detail}")
        elif rig.omega:
            from devices.omega import MasterError, OmegaMaster

            try:
                self.omega = OmegaMaster(rig.omega_sdk)
            except MasterError as exc:
                raise RigError(f"rig {rig.name}: {exc}") from None

    def begin(self, setup: TrialSetup) -> None:
        """A trial starts (the window shows the view; on the real rig the robots are seen at
        the start, the clock starts; the Omega 3 leaves its holding spring)."""
        if self.devices is not None:
            from study.hardware import HardwareError
            from study.lab import start_pose

            try:
                self.devices.begin(start_pose(setup), say=self.say)
            except HardwareError as exc:
                raise RigError(f"rig {self.rig.name}: {exc}") from None
        elif self.omega is not None:
            self.omega.hold(False)
        if self.screen is not None:
            self.screen.begin()

    def end(self) -> None:
        """The trial is over: robots stopped, the Omega 3 held, the window says to wait."""
        if self.devices is not None:
            self.devices.end()
        elif self.omega is not None:
            self.omega.hold(True)
        if self.screen is not None:
            self.screen.end()

    def close(self) -> None:
        if self.devices is not None:
            self.devices.close()
        elif self.omega is not None:
            self.omega.close()
        self.devices = self.omega = None
        if self.screen is not None:
            self.screen.close()


def _conditions(
    data: Path, subject: str, protocol: Protocol, plan: Plan, seat: Seat
) -> SessionProgress:
    """The practice, attempts and forms of every condition in the planned order, then the
    survey; whatever already exists on disk is not done again."""
    say, console, params, profile = seat.say, seat.console, seat.params, seat.profile
    sdir = subject_dir(data, subject)
    done: list[dict[str, Any]] = []
    identity = {"subject": subject, "protocol": protocol.name, "protocol_sha256": protocol.sha256}
    block = protocol.practice_policy == "block"
    if block:  # the seed's preparatory period: every condition practised before the first
        for ci, name in enumerate(plan.order):
            cond = protocol.condition(name)
            cdir = sdir / _slug(name)
            cdir.mkdir(parents=True, exist_ok=True)
            _practice(cdir, name, protocol, plan, ci, seat, identity)
            _haptic_gain(cdir, protocol, cond.haptic, cond.haptic_gain, plan, ci, console)
    for ci, name in enumerate(plan.order):
        cond = protocol.condition(name)
        cdir = sdir / _slug(name)
        cdir.mkdir(parents=True, exist_ok=True)
        if not block:
            _practice(cdir, name, protocol, plan, ci, seat, identity)
        kh = _haptic_gain(cdir, protocol, cond.haptic, cond.haptic_gain, plan, ci, console)
        records = _attempt_records(cdir, seat)
        faults = 0  # attempts in a row that the rig ended (not the experimenter), this run
        while not _condition_done(records, protocol):
            n = len(records) + 1
            log = cdir / f"attempt-{n:02d}.mcap"
            say(f"{name}: attempt {n}")
            setup = _setup(
                protocol,
                name,
                plan.trial_seeds[ci] + n,
                profile,
                _practised(protocol, params, sdir, cdir),
                kh,
                protocol.degrade_at_line2,
                protocol.time_limit_s,
            )
            try:
                title = f"{name}, attempt {n}"
                result = _run(setup, log, seat, title, False, {**identity, "attempt": n})
            except KeyboardInterrupt:  # before the trial's loop started
                _write_aborted(cdir, name, n, log, "interrupted before the start", None, seat)
                raise
            if result.outcome == "abort":
                _write_aborted(cdir, name, n, log, result.reason, result.time, seat)
                records.append(read(cdir / f"attempt-{n:02d}.json"))
                if result.reason.startswith("interrupted"):  # Ctrl-C or SIGTERM: stop the session
                    say(f"{name}: attempt {n} interrupted at {result.time:.1f} s; stopping")
                    raise KeyboardInterrupt
                faults = 0 if result.reason.startswith(_BY_EXPERIMENTER) else faults + 1
                if faults >= MAX_RIG_ABORTS:
                    raise RigError(
                        f"{name}: {faults} attempts in a row ended by the rig ({result.reason}); "
                        "check it (study check --rig ...) and run the same command to resume"
                    )
                say(
                    f"{name}: attempt {n} aborted at {result.time:.1f} s ({result.reason}); "
                    "it runs again"
                )
                continue
            failed = result.outcome in _failures(protocol)
            rec = {
                "condition": name,
                "attempt": n,
                "outcome": result.outcome,
                "reason": result.reason,
                "time_s": result.time,
                "counts": "practice" if failed and protocol.redo_failures else "measured",
                "failed": failed,
                **_log_fields(log, seat),
                "metrics_degraded": (result.metrics_degraded or result.metrics)._asdict(),
                **seat.describe(),
            }
            if seat.synthetic and result.experience is not None:
                rec["experience"] = result.experience  # what its forms are answered from
            write_new(cdir / f"attempt-{n:02d}.json", rec)
            if seat.keep_logs:
                append_manifest(sdir, log)
            append_manifest(sdir, cdir / f"attempt-{n:02d}.json")
            records.append(rec)
            done.append(rec)
            say(f"{name}: attempt {n}: {result.outcome} ({result.reason}) at {result.time:.1f} s")
        tlx_path = sdir / f"tlx-{_slug(name)}.json"
        if protocol.tlx and not tlx_path.exists():
            failures = sum(1 for r in records if r["outcome"] in _failures(protocol))
            ultimate = _ultimate(records, protocol)
            if seat.synthetic:
                answers = TlxAnswers(
                    synthetic_tlx(
                        np.random.default_rng([plan.trial_seeds[ci], 5]),
                        from_record(records[-1]),
                        failures,
                        _bias(plan),
                    )
                )
            else:
                title = f"subject {subject}, condition {name}"
                answers = _person_form(
                    seat, run_tlx, title, protocol.tlx_weights, None, protocol.degrade_at_line2
                )
            write_new(
                tlx_path,
                {
                    "subject": subject,
                    "condition": name,
                    "protocol": protocol.name,
                    "protocol_sha256": protocol.sha256,
                    "synthetic": seat.synthetic,
                    **answers.as_dict(),
                    "failures": failures,
                    "ultimate_failure": ultimate,
                    "performance_index": performance_index(failures, ultimate),
                },
            )
            append_manifest(sdir, tlx_path)
            say(f"{name}: NASA-TLX saved (raw {answers.raw_score():.1f})")
    survey = sdir / "survey.json"
    if protocol.survey and not survey.exists():
        answers_s = (
            _synthetic_survey(sdir, protocol, plan)
            if seat.synthetic
            else _person_form(seat, _survey, subject, plan)
        )
        write_new(
            survey,
            {
                "subject": subject,
                "synthetic": seat.synthetic,
                "smaller_is_better": True,
                "answers": answers_s,
            },
        )
        append_manifest(sdir, survey)
        say("survey saved")
    return SessionProgress(done)


def _practised(
    protocol: Protocol, params: ParticipantParams | None, sdir: Path, cdir: Path
) -> ParticipantParams | None:
    """A synthetic participant as it is now: its drawn parameters after the runs it has
    completed in this session (practice runs and attempts of every condition, not those
    aborted) and the collisions and timeouts it has had in this condition, by its pool's
    ``[learning]`` (docs/simulated-lab.md). Counted from the records on disk, so a resumed
    session goes on as the participant stood."""
    if params is None:
        return None
    runs = hits = slow = 0
    for path, record in _run_records(sdir):
        outcome = record.get("outcome")
        runs += outcome != "aborted"
        if path.parent == cdir:
            hits += outcome == "collision"
            # a practice run ends at its time (a timeout of its own): only attempts count
            slow += outcome == "timeout" and path.name.startswith("attempt-")
    return protocol.population.learning.practised(params, runs, hits, slow)


def _bias(plan: Plan) -> float:
    """The synthetic participant's own offset on the forms' scales (the same in every form)."""
    return respondent_bias(np.random.default_rng([plan.trial_seeds[0], 7]))


def _synthetic_survey(
    sdir: Path, protocol: Protocol, plan: Plan
) -> dict[str, dict[str, int | str]]:
    """A synthetic participant's closing survey (smaller is better), from what it lived in each
    condition's last attempt and its failures there."""
    lived = {}
    for name in plan.order:
        records = [read(f) for f in sorted((sdir / _slug(name)).glob("attempt-*.json"))]
        if records:
            failures = sum(1 for r in records if r["outcome"] in _failures(protocol))
            lived[name] = (from_record(records[-1]), failures)
    rng = np.random.default_rng([plan.trial_seeds[0], 6])
    return {c: dict(a) for c, a in synthetic_survey(rng, lived, _bias(plan)).items()}


def _survey(term: Terminal, subject: str, plan: Plan) -> dict[str, dict[str, int | str]]:
    """The closing survey filled by the participant in the terminal."""
    values = run_form(
        term, f"Survey (subject {subject}): smaller is better", survey_items(list(plan.order))
    )
    answers: dict[str, dict[str, int | str]] = {}
    for key, value in values.items():
        cond, item = key.split("|")
        answers.setdefault(cond, {})[item] = value
    return answers


def _person_form(seat: Seat, fill: Callable[..., Any], *args: Any) -> Any:
    """A form the person fills in the terminal; leaving it (Ctrl-C) stops the session, which
    asks it again on resume (nothing is saved until the answers are confirmed)."""
    if seat.screen is not None:
        seat.screen.message(["Please answer the questions in the terminal."])
    try:
        with Terminal() as term:
            return fill(term, *args)
    except FormAborted:
        seat.say("the form was left without saving; 'study run' asks it again")
        raise KeyboardInterrupt from None


def _setup(
    protocol: Protocol,
    name: str,
    seed: int,
    profile: str,
    params: ParticipantParams | None,
    kh: float,
    degrade: bool,
    time_limit: float,
) -> TrialSetup:
    """A trial of condition ``name`` under ``protocol`` (practice: no degradation)."""
    return TrialSetup(
        condition=name,
        seed=seed,
        participant=1,
        profile=profile,
        course=protocol.course,
        controller=protocol.controller,
        high_gain=protocol.high_gain,
        low_gain=protocol.low_gain,
        degrade=degrade,
        window=protocol.window_s,
        kh=kh,
        time_limit=time_limit,
        participant_params=params,
    )


def _run(
    setup: TrialSetup,
    log: Path,
    seat: Seat,
    title: str,
    practice: bool,
    identity: dict[str, Any],
) -> TrialResult:
    """Record one trial on the seat's lab, with the console's live line and keys when there is a
    console (and the person's window when a person takes part)."""
    console = seat.console
    options: dict[str, Any] = {}
    lab = seat.lab(setup, title)
    if lab is not None:
        options["lab"] = lab
    if console is not None:
        options |= {"abort": console.poll, "on_status": console.status}
        console.start(title, practice)
    try:
        seat.begin(setup)
        if not seat.keep_logs:
            return run_trial(setup, **options)
        return record_trial(
            setup,
            log,
            trial_options=options,
            identity=identity,
            devices=seat.describe(),
            live=seat.live,
        )
    finally:
        seat.end()
        if console is not None:
            console.stop()


def _log_fields(log: Path, seat: Seat) -> dict[str, Any]:
    """What a run's record says of its log (nothing when the session keeps no logs)."""
    if not seat.keep_logs:
        return {"log": None}
    return {"log": log.name, "log_sha256": sha256_file(log)}


def _write_aborted(
    cdir: Path, name: str, n: int, log: Path, reason: str, t: float | None, seat: Seat
) -> None:
    rec = {
        "condition": name,
        "attempt": n,
        "outcome": "aborted",
        "reason": reason,
        "time_s": t,
        "counts": "practice",
        "log": log.name if seat.keep_logs else None,
        "log_sha256": sha256_file(log) if log.exists() else None,
        **seat.describe(),
    }
    write_new(cdir / f"attempt-{n:02d}.json", rec)
    if log.exists():
        append_manifest(cdir.parent, log)
    append_manifest(cdir.parent, cdir / f"attempt-{n:02d}.json")


def _chosen_gain(sdir: Path) -> float | None:
    """The haptic gain the subject chose in an earlier condition (one value for H/NV and H/V)."""
    for other in sorted(sdir.glob("*/haptic.json")):
        prior = read(other)
        if prior["kh"] > 0:
            return float(prior["kh"])
    return None


def _synthetic_choice(protocol: Protocol, plan: Plan) -> float:
    """The gain a synthetic subject prefers: at least the minimum."""
    rng = np.random.default_rng([plan.trial_seeds[0], 3])
    return float(max(protocol.haptic_min_gain, round(rng.uniform(protocol.haptic_min_gain, 70.0))))


def _ask_gain(console: Console, question: str, default: float, minimum: float) -> float:
    """A haptic gain typed at the console, asked again until it is a number >= minimum."""
    prompt = question
    while True:
        text = console.ask(prompt, f"{default:g}").strip() or f"{default:g}"
        try:
            kh = float(text)
        except ValueError:
            kh = math.nan
        if math.isfinite(kh) and kh >= minimum:
            return kh
        prompt = f"{text!r} is not a number >= {minimum:g} N/m; {question}"


def _trial_gain(
    cdir: Path, protocol: Protocol, haptic: bool, fixed: float | None, plan: Plan
) -> float | None:
    """The gain in force when it is not the subject's to choose (None: the subject chooses)."""
    if not haptic:
        return 0.0
    if fixed is not None:
        return fixed
    if protocol.haptic_policy == "fixed":
        return float(protocol.haptic_gain or 0.0)
    return _chosen_gain(cdir.parent)


def _haptic_gain(
    cdir: Path,
    protocol: Protocol,
    haptic: bool,
    fixed: float | None,
    plan: Plan,
    ci: int,
    console: Console | None = None,
) -> float:
    """The gain for the condition's attempts, recorded in ``haptic.json`` once: 0 without the
    cue, the protocol's fixed gain, or the one the subject picks after trying gains in practice
    (at least the minimum; the same for H/NV and H/V)."""
    path = cdir / "haptic.json"
    if path.exists():
        return float(read(path)["kh"])
    kh = _trial_gain(cdir, protocol, haptic, fixed, plan)
    record: dict[str, Any] = {"policy": protocol.haptic_policy}
    if kh is None:
        tried = [float(r["kh"]) for r in _practice_records(cdir) if r.get("kh")]
        synthetic = _synthetic_choice(protocol, plan)
        if console is None:
            kh, record["chosen_by"] = synthetic, "synthetic participant"
        else:
            question = (
                f"haptic gain the participant chose, N/m (>= {protocol.haptic_min_gain:g}; "
                f"tried: {', '.join(f'{t:g}' for t in tried) or 'none'})"
            )
            kh = _ask_gain(
                console, question, tried[-1] if tried else synthetic, protocol.haptic_min_gain
            )
            record["chosen_by"] = "participant, typed by the experimenter"
        record["tried"] = tried
    elif haptic and _chosen_gain(cdir.parent) == kh:
        record["chosen_by"] = "participant, in an earlier haptic condition"
    write_new(path, {"kh": kh, **record})
    append_manifest(cdir.parent, path)
    return kh


def _interrupted(rec: dict[str, Any]) -> bool:
    return str(rec.get("reason", "")).startswith("interrupted")


def _practice_records(cdir: Path) -> list[dict[str, Any]]:
    out = []
    n = 1
    while (cdir / f"practice-{n:02d}.json").exists():
        out.append(read(cdir / f"practice-{n:02d}.json"))
        n += 1
    return out


def _practice(
    cdir: Path,
    name: str,
    protocol: Protocol,
    plan: Plan,
    ci: int,
    seat: Seat,
    identity: dict[str, Any],
) -> None:
    """Preparatory practice with the high gain, no degradation, until the experimenter ends it
    (key ``e``, or ``e`` when asked after a run); without a console a synthetic participant
    practises ``practice.synthetic_s`` seconds. In a haptic condition whose gain the subject is
    to choose, each run asks the gain to try. Each run is logged (``practice-NN.mcap``) and
    recorded (``practice-NN.json``); ``practice.json`` marks the practice finished."""
    done = cdir / "practice.json"
    if done.exists():
        return
    console, say, params, profile = seat.console, seat.say, seat.params, seat.profile
    cond = protocol.condition(name)
    runs = _practice_records(cdir)
    ended_by = "synthetic participant, after its practice time"
    while True:
        n = len(runs) + 1
        log = cdir / f"practice-{n:02d}.mcap"
        rec_path = cdir / f"practice-{n:02d}.json"
        if log.exists():  # interrupted before its record: keep the log, record it, run again
            note = _keep_interrupted(cdir, log)
            write_new(
                rec_path,
                {
                    "condition": name,
                    "run": n,
                    "outcome": "aborted",
                    "reason": "interrupted" + note,
                    "log": log.name,
                    **seat.describe(),
                },
            )
            append_manifest(cdir.parent, rec_path)
            runs.append(read(rec_path))
            continue
        if console is None and any(not _interrupted(r) for r in runs):
            break  # a synthetic participant's one practice run is done
        kh = _trial_gain(cdir, protocol, cond.haptic, cond.haptic_gain, plan)
        if kh is None:  # the subject tries gains
            tried = [r["kh"] for r in runs if r.get("kh")]
            last = tried[-1] if tried else protocol.haptic_default_gain
            kh = (
                last
                if console is None
                else _ask_gain(
                    console,
                    f"{name} practice run {n}: haptic gain to try, N/m "
                    f"(>= {protocol.haptic_min_gain:g})",
                    last,
                    protocol.haptic_min_gain,
                )
            )
        limit = protocol.time_limit_s if console is not None else protocol.practice_synthetic_s
        setup = _setup(
            protocol,
            name,
            plan.trial_seeds[ci] + 1000 + n,
            profile,
            _practised(protocol, params, cdir.parent, cdir),
            kh,
            False,
            max(1.0, limit),
        )
        say(f"{name}: practice run {n}")
        title = f"{name}, practice {n}" + (f" (kh {kh:g} N/m)" if kh else "")
        result = _run(
            setup, log, seat, title, True, {**identity, "attempt": n, "phase": "practice"}
        )
        rec = {
            "condition": name,
            "run": n,
            "outcome": result.outcome,
            "reason": result.reason,
            "time_s": result.time,
            "kh": kh,
            **_log_fields(log, seat),
            **seat.describe(),
        }
        write_new(rec_path, rec)
        if seat.keep_logs:
            append_manifest(cdir.parent, log)
        append_manifest(cdir.parent, rec_path)
        runs.append(rec)
        if console is None and result.outcome == "timeout":  # the end it was set to run to
            say(f"{name}: practice run {n}: its {max(1.0, limit):g} s of practice done")
        else:
            say(
                f"{name}: practice run {n}: {result.outcome} ({result.reason}) "
                f"at {result.time:.1f} s"
            )
        if result.outcome == "abort" and result.reason.startswith("interrupted"):
            raise KeyboardInterrupt
        if result.outcome == PRACTICE_END:
            ended_by = "experimenter"
            break
        if console is not None:
            again = console.ask(f"{name}: another practice run? [Enter] yes, [e] end practice", "")
            if again.strip().lower().startswith("e"):
                ended_by = "experimenter"
                break
    write_new(
        done,
        {
            "condition": name,
            "runs": len(runs),
            "ended_by": ended_by,
            "seconds": sum(float(r.get("time_s") or 0.0) for r in runs),
        },
    )
    append_manifest(cdir.parent, done)
    ended = ended_by.split(",")[0]
    say(f"{name}: practice over after {plural(len(runs), 'run')}, ended by the {ended}")


def _attempt_records(cdir: Path, seat: Seat) -> list[dict[str, Any]]:
    """The condition's attempts so far; an interrupted attempt (log without record) is recorded
    as aborted now, its log kept (and recovered if it was cut off)."""
    records = []
    n = 1
    while True:
        log = cdir / f"attempt-{n:02d}.mcap"
        rec_path = cdir / f"attempt-{n:02d}.json"
        if rec_path.exists():
            records.append(read(rec_path))
        elif log.exists():
            note = "interrupted; the attempt is run again" + _keep_interrupted(cdir, log)
            rec = {
                "condition": cdir.name.replace("-", "/"),
                "attempt": n,
                "outcome": "aborted",
                "reason": note,
                "counts": "practice",
                "log": log.name,
                **seat.describe(),
            }
            write_new(rec_path, rec)
            append_manifest(cdir.parent, rec_path)
            records.append(rec)
        else:
            return records
        n += 1


def _sweep_manifest(sdir: Path) -> None:
    """List the files a killed session wrote but had no time to list (its records are written
    atomically, so a record on disk is whole; a log with its record was finished before the
    record was written). A log without its record is the interrupted run's, which its condition
    handles when it comes to it (:func:`_keep_interrupted`)."""
    from study.store import unlisted

    missing, _ = unlisted(sdir)
    for name in missing:
        path = sdir / name
        recovered = name.endswith(".recovered.mcap")
        if path.suffix == ".mcap" and not recovered and not path.with_suffix(".json").exists():
            continue  # the interrupted run's log
        append_manifest(sdir, path)


def _keep_interrupted(cdir: Path, log: Path) -> str:
    """The log of a run interrupted before its record (a killed session): kept as it is, a
    complete copy recovered if it was cut off, both listed in the manifest. Returns what the
    run's record says of it."""
    note = ""
    sdir = cdir.parent
    try:
        if log.stat().st_size == 0:  # a simulated trial's, written whole at its end
            note = "; killed before its log was written"
        elif not read_log(log).complete:
            fixed = log.with_name(log.stem + ".recovered.mcap")
            if not fixed.exists():
                fixed, _ = recover(log)
            note = f"; recovered into {fixed.name}"
            _list_once(sdir, fixed)
    except LogError as exc:
        note = f"; log unreadable ({exc})"
    _list_once(sdir, log)
    return note


def _list_once(sdir: Path, path: Path) -> None:
    """Put ``path`` in the subject's manifest unless it is there already (a resume after a
    kill in the middle of this may see it listed)."""
    if str(path.relative_to(sdir)) not in manifest_files(sdir):
        append_manifest(sdir, path)


def _failures(protocol: Protocol) -> tuple[str, ...]:
    """Outcomes that count as a failure: the protocol's, and a failure marked by hand."""
    return (*protocol.failures, "failure")


def _ultimate(records: list[dict[str, Any]], protocol: Protocol) -> bool:
    run = 0
    for r in records:
        if r["outcome"] in _failures(protocol):
            run += 1
        elif r["outcome"] == "success":
            run = 0
    return run >= protocol.ultimate_failure_after


def _condition_done(records: list[dict[str, Any]], protocol: Protocol) -> bool:
    # A success ends the condition, and so does any other outcome the protocol does not count as
    # a failure (a timeout under failure = ["collision"]): it is a measured attempt.
    if any(r["outcome"] not in (*_failures(protocol), "aborted") for r in records):
        return True
    if not protocol.redo_failures:
        return any(r["outcome"] in _failures(protocol) for r in records)
    return _ultimate(records, protocol)
