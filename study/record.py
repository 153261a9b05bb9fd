"""Recording, recovering and re-checking trial logs."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import signal
import struct
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from numpy.typing import NDArray

from controller import (
    ControllerConfig,
    ControllerState,
    SymmetricGain,
    TrackingGains,
    controller_step,
)
from devices.sim.profiles import logged_revision, revised_name, revision_of
from study import __version__
from study.course import parse_course
from study.log import LogError, TrialLog
from study.logbulk import BulkLog
from study.logformat import (
    EVENTS_TOPIC,
    GAIN_FIELDS,
    LEGACY_LINE2_DETAIL,
    PROFILE,
    line2_detail,
)
from study.logread import LogData, SignalData, read_log
from study.trial import (
    TrialResult,
    TrialSetup,
    interrupted_compiled,
    participant_params,
    run_trial,
)


def trial_metadata(
    setup: TrialSetup,
    subject: str = "synthetic",
    attempt: int = 1,
    protocol: str = "",
    protocol_sha256: str = "",
    phase: str = "attempt",
    devices: dict[str, Any] | None = None,
) -> dict[str, str]:
    """The log's ``trial`` metadata record: everything needed to re-run the trial, and whose
    attempt it is (subject, attempt, protocol), so that the log explains itself. ``devices``
    (from the session) says who drove: a person's ``operator``, ``input`` and
    ``haptic_display`` (how the haptic force was shown: ``none`` or a substitute)."""
    person = devices is not None and devices.get("operator") == "person"
    params = setup.participant_params or participant_params(setup.seed, setup.participant)
    cfg = dataclasses.asdict(setup.controller)
    who = {
        "operator": "person" if person else "synthetic participant",
        "input": str((devices or {}).get("input", "simulated hand")),
        "haptic_display": str((devices or {}).get("haptic_display", "simulated device")),
    }
    return {
        **who,
        "kind": "simulation",
        "subject": subject,
        "condition": setup.condition,
        "attempt": str(attempt),
        "phase": phase,  # "attempt" or "practice"
        "seed": str(setup.seed),
        "participant": str(setup.participant),
        "profile": setup.profile,
        "profile_revision": str(revision_of(setup.profile)),
        "time_limit_s": repr(setup.time_limit),
        "degrade": json.dumps(setup.degrade),
        "window_s": repr(setup.window),
        "kh": repr(setup.kh),
        "high_gain": json.dumps(list(setup.high_gain)),
        "low_gain": json.dumps(list(setup.low_gain)),
        "controller": json.dumps(cfg),
        "participant_params": "null" if person else json.dumps(params.as_dict()),
        "course_name": setup.course.name,
        "course_sha256": setup.course.sha256,
        "course": setup.course.source_text,
        "protocol": protocol,
        "protocol_sha256": protocol_sha256,
        "software_version": __version__,
    }


def setup_from_metadata(meta: dict[str, str]) -> TrialSetup:
    """Rebuild the :class:`TrialSetup` a log was recorded with."""
    try:
        cfg = json.loads(meta["controller"])
        cfg["grasp_gain"] = SymmetricGain(*cfg["grasp_gain"])
        from devices.sim.participant import ParticipantParams

        p_params = json.loads(meta["participant_params"])

        return TrialSetup(
            condition=meta["condition"],
            seed=int(meta["seed"]),
            participant=int(meta["participant"]),
            # a log of an earlier revision re-runs on the profile as it was then
            profile=revised_name(meta["profile"], logged_revision(meta)),
            course=parse_course(meta["course"]),
            controller=ControllerConfig(**cfg),
            high_gain=SymmetricGain(*json.loads(meta["high_gain"])),
            low_gain=SymmetricGain(*json.loads(meta["low_gain"])),
            degrade=json.loads(meta["degrade"]),
            window=float(meta["window_s"]),
            kh=float(meta["kh"]),
            time_limit=float(meta["time_limit_s"]),
            participant_params=(None if p_params is None else ParticipantParams(**p_params)),
        )
    except (KeyError, ValueError, TypeError) as exc:
        raise LogError(f"trial metadata incomplete or invalid: {exc}") from None


def record_trial(
    setup: TrialSetup,
    path: str | Path,
    *,
    trial_options: dict[str, Any] | None = None,
    identity: dict[str, Any] | None = None,
    devices: dict[str, Any] | None = None,
    **log_options: Any,
) -> TrialResult:
    """Run a trial and record it to ``path``; the file is finished even on Ctrl-C/SIGTERM.
    ``trial_options`` go to :func:`run_trial` (``abort``, ``on_status``, ...); ``identity``
    (subject, attempt, protocol, protocol_sha256) to :func:`trial_metadata`."""
    meta = trial_metadata(setup, **(identity or {}), devices=devices)
    options = dict(trial_options or {})
    given = {k: v for k, v in log_options.items() if v is not None}
    if options.get("compiled") is not False and _plain(options) and set(given) <= {"start_ns"}:
        # It runs compiled: over in a fraction of a second, so the log is written whole after
        # it (BulkLog: the same messages as a streaming log, ten times faster).
        meta["kind"] = "simulation"
        # numba loads before the file appears (as the lab does below): a signal in the middle
        # of its import would leave it half loaded for the writing of the log.
        importlib.import_module("study.kernel.loop")
        importlib.import_module("study.kernel.records")
        # the file, once created, is finished: a stop waits until it is sure to be
        whole, held = _created_holding_stops(lambda: BulkLog(path, meta, **given))
        with whole:
            try:
                held.release()  # a stop that waited is raised here
                return run_trial(setup, log=whole, **options)  # (it handles Ctrl-C itself)
            except KeyboardInterrupt:  # before the loop's own handling
                return interrupted_compiled(setup, whole)
    lab = options.get("lab")
    if lab is None and options.get("replay_master") is None:
        # The simulated lab is built before the file exists (drawing its noise takes a few
        # tenths of a second), so the file's appearance means the trial is about to run.
        from study.lab import simulated_lab

        lab = options["lab"] = simulated_lab(setup, wall_clock=bool(options.get("wall_clock")))
    if lab is not None:
        meta["kind"] = lab.kind  # a real rig's log is re-checked, not re-simulated
        if lab.pictures:
            log_options.setdefault("images", True)  # the real camera's pictures go in the log
    log, held = _created_holding_stops(lambda: TrialLog(path, meta, **log_options))
    with log:
        try:
            held.release()
            return run_trial(setup, log=log, **options)
        except KeyboardInterrupt:  # before the loop started (the loop handles its own)
            log.event(0, "abort", "interrupted before the trial started")
            raise


_STOPS = (signal.SIGINT, signal.SIGTERM)
_Log = TypeVar("_Log", BulkLog, TrialLog)


class _HeldStops:
    """Ctrl-C and SIGTERM held back while a log's file is created and its ``with`` entered: a
    stop landing in between would leave the file unfinished, or finished without its abort.
    Their handlers are replaced by one that notes the signal; :meth:`release` puts them back
    and hands a noted stop to its own handler (Ctrl-C's raises KeyboardInterrupt; a default
    SIGTERM ends the process, as it would have). A signal mask would not do: it holds a signal
    back from one thread only, and the kernel gives a stop sent to the process to any thread
    that does not block it (numpy's, the log's writer), whose arrival the main thread then
    handles at once. Signal handlers are the main thread's: elsewhere nothing is held."""

    def __init__(self) -> None:
        self.noted: list[int] = []
        self.previous: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for number in _STOPS:
                self.previous[number] = signal.signal(number, self._note)

    def _note(self, number: int, frame: object) -> None:
        self.noted.append(number)

    def release(self) -> None:
        """Put the handlers back; a stop noted meanwhile goes to its handler now."""
        previous, self.previous = self.previous, {}
        for number, handler in previous.items():
            signal.signal(number, handler)
        if self.noted:
            number = self.noted[0]
            handler = previous.get(number)
            if callable(handler):
                handler(number, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(number)


def _created_holding_stops(make: Callable[[], _Log]) -> tuple[_Log, _HeldStops]:
    """``make()`` (a log, which creates its file) with the stops held; they stay held until the
    caller, inside the log's ``with``, releases them. If ``make`` fails, they are released
    before its error goes on."""
    held = _HeldStops()
    try:
        return make(), held
    except BaseException:
        held.release()
        raise


def _plain(options: dict[str, Any]) -> bool:
    """Whether :func:`run_trial` with these options runs the compiled loop (the simulated lab
    with its synthetic participant, nothing polled or replayed, a virtual clock)."""
    live = ("lab", "abort", "on_status", "replay_master", "timings", "wall_clock")
    return not any(options.get(k) for k in live)


def recover(path: str | Path, out: str | Path | None = None) -> tuple[Path, int]:
    """Rewrite a log cut off by a crash into a complete, indexed file; returns (path, messages).

    Everything up to the last complete record is kept; the original is left untouched. A file
    that is damaged, not merely cut off, is refused (:class:`LogError` naming the byte), and so
    is one that is complete (there is nothing to recover), and one cut before its first complete
    chunk (no message to keep).
    """
    src = Path(path)
    dst = Path(out) if out is not None else src.with_name(src.stem + ".recovered.mcap")
    if dst.exists():
        raise LogError(f"{dst}: already exists (logs are never overwritten)")
    # damage (not a cut) is refused here, naming the byte: nothing is written
    if read_log(src).complete:
        raise LogError(f"{src}: complete already, nothing to recover (use the file as it is)")
    try:
        data = src.open("rb")
    except OSError as exc:
        raise LogError(f"{src}: cannot read ({exc.strerror})") from None
    count = 0
    with data, dst.open("xb") as fout:
        w = Writer(fout, compression=CompressionType.ZSTD, enable_data_crcs=True)
        started = False
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        try:
            reader = StreamReader(data, skip_magic=False, emit_chunks=False, validate_crcs=True)
            for rec in reader.records:
                if isinstance(rec, Header):
                    w.start(profile=rec.profile or PROFILE, library=rec.library)
                    started = True
                elif isinstance(rec, Schema) and rec.id not in schemas:
                    schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel) and rec.id not in channels:
                    channels[rec.id] = w.register_channel(
                        rec.topic, rec.message_encoding, schemas.get(rec.schema_id, 0), rec.metadata
                    )
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    cid = channels[rec.channel_id]
                    w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    count += 1
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, rec.metadata)
                elif isinstance(rec, DataEnd):
                    break
        except (McapError, EOFError, ValueError, struct.error):
            pass  # the cut: keep everything read so far
        if not started:
            dst.unlink()
            raise LogError(f"{src}: no MCAP header: nothing to recover")
        if not count:  # a file of schemas and channels alone would pass for a recovered log
            dst.unlink()
            raise LogError(f"{src}: cut off before its first complete chunk: no message to recover")
        w.finish()
    return dst, count


@dataclasses.dataclass(frozen=True)
class Verification:
    """What :func:`verify` found."""

    kind: str  #: simulation or hardware
    steps: int  #: controller steps compared
    max_trajectory_diff: float | None  #: largest |re-run - recorded| over the re-run channels
    max_command_diff: float  #: largest |re-run - recorded| of the controller outputs
    complete: bool = True  #: the log has its end record (a cut-off log is never identical)
    verified_s: float = 0.0  #: how far into the trial the log was compared, s
    problems: tuple[str, ...] = ()  #: what does not reproduce or does not match, in words
    compared: tuple[str, ...] = ()  #: the channels compared

    @property
    def ok(self) -> bool:
        return (
            self.complete
            and not self.problems
            and self.max_command_diff == 0.0
            and (self.max_trajectory_diff in (None, 0.0))
        )


#: Channels every re-run on the simulated lab must reproduce exactly. A synthetic participant's
#: trial is re-run whole (the participant too), so every channel is compared; a person's is
#: re-run from the master positions the controller read, so the master device's and the cue's
#: channels (the person's side) can only be checked for their CRCs, not re-derived.
_COMPARED = ("/sim/truth", "/mocap/frame", "/controller", "/controller/detail", "/controller/gains")
_COMPARED_JSON = ("/tf", "/foxglove/scene")


def _step_outputs(out: Any) -> tuple[float, ...]:
    """A ``ControllerOutput`` in the order of :data:`_OUT`."""
    return (*out.u, *out.uL, *out.uC, out.ev, out.ew, *out.d, *out.ef, *out.tau_h, *out.state[:3])


_OUT = ("v1", "w1", "v2", "w2", "u1_l", "u2_l", "u1_c", "u2_c", "ev", "ew", "dx", "dy", "efx",
        "efy", "tau_x", "tau_y", "next_u1_l", "next_vd", "next_wd")  # fmt: skip


def _gains_per_step(log: LogData, ctl: SignalData) -> NDArray[np.float64]:
    """The gains in force at each controller step (n x 5): format 2 logs them when they change
    (``/controller/gains``), format 1 in every ``/controller`` message."""
    if log.format < 2:
        return np.column_stack([ctl[f] for f in GAIN_FIELDS])
    g = log.signal("/controller/gains")
    at = np.searchsorted(g.t_ns, ctl.t_ns, side="right") - 1
    if len(ctl) and (at < 0).any():
        raise LogError(f"{log.path}: controller steps before the first /controller/gains message")
    return np.column_stack([g[f] for f in GAIN_FIELDS])[at]


def recheck_controller(log: LogData, config: ControllerConfig) -> tuple[int, float]:
    """Re-run ``controller_step`` on the recorded measurements, inputs and gains (carrying its
    state from step to step, from rest) and return (steps, largest difference from the recorded
    outputs). A float32 field is compared with the re-run's value rounded to float32, as the
    loop recorded it; a field logged at 100 Hz (``/controller/detail``) at its steps."""
    est = log.estimate()
    ctl = log.signal("/controller")
    n = len(ctl)
    if len(est) != n or not np.array_equal(est.t_ns, ctl.t_ns):
        raise LogError(f"{log.path}: the estimate and /controller differ in length or times")
    e = np.column_stack(
        [est[f] for f in ("x1", "y1", "phi1", "x2", "y2", "phi2", "phi2_rate")]
    ).tolist()
    xh, yh = ctl["xh"].tolist(), ctl["yh"].tolist()
    g = _gains_per_step(log, ctl).tolist()
    got = np.empty((n, len(_OUT)))
    modes = np.empty(n)
    state = ControllerState()
    for k in range(n):
        lam11, lam12, lam22, ff, kh = g[k]
        gains = TrackingGains(SymmetricGain(lam11, lam12, lam22), bool(ff), kh)
        out = controller_step(tuple(e[k][:6]), e[k][6], xh[k], yh[k], gains, config, state)
        got[k] = _step_outputs(out)
        modes[k] = int(out.mode)
        state = out.state
    worst = 0.0 if np.array_equal(modes, ctl["mode"]) else float("inf")
    recorded = [(ctl, np.arange(n))]
    if log.format >= 2:
        detail = log.signal("/controller/detail")
        at = np.searchsorted(ctl.t_ns, detail.t_ns)
        if (at >= n).any() or not np.array_equal(ctl.t_ns[np.minimum(at, n - 1)], detail.t_ns):
            return n, float("inf")  # a detail message at no controller step
        recorded.append((detail, at))
    column = {name: i for i, name in enumerate(_OUT)}
    for channel, steps in recorded:
        for name in channel.fields:
            if name not in column:
                continue
            value = got[steps, column[name]]
            if channel.types.get(name) == "float32":
                value = value.astype(np.float32).astype(np.float64)
            diff = np.abs(value - channel[name])
            if diff.size:
                worst = max(worst, float("inf") if np.isnan(diff).any() else float(diff.max()))
    return n, worst


def _current_event(message: dict[str, Any], degrade: bool) -> dict[str, Any]:
    """A recorded event as this version writes it: the line-2 event's detail of earlier logs
    (:data:`LEGACY_LINE2_DETAIL` in every trial) is read as :func:`line2_detail`'s."""
    if message.get("event") == "line2" and message.get("detail") == LEGACY_LINE2_DETAIL:
        return {**message, "detail": line2_detail(degrade)}
    return message


def verify(path: str | Path) -> Verification:
    """Prove a log complete and unchanged: check its hashes, re-run it and compare every channel
    the re-run can reproduce (see docs/log-format.md). A log cut off by a crash is compared as far
    as it goes and is never identical."""
    log = read_log(path)
    meta = log.metadata.get("trial")
    if meta is None:
        raise LogError(f"{path}: no trial metadata record")
    problems: list[str] = []
    if not log.complete:
        problems.append("the log is cut off (no end record)")
    course_text = meta.get("course", "")
    if hashlib.sha256(course_text.encode()).hexdigest() != meta.get("course_sha256"):
        problems.append("the course text does not match its recorded SHA-256")
    ctl = log.signal("/controller")
    verified_s = float(ctl.t_ns[-1]) * 1e-9 if len(ctl) else 0.0
    synthetic = meta.get("participant_params", "null") != "null"
    events = log.events()
    on_course = bool(events) and events[-1][1] in ("success", "collision", "timeout")
    # A synthetic participant's finished trial that ended on the course is re-run whole. One the
    # experimenter or a signal ended (at a moment no re-run reproduces), and a person's, are
    # re-run from the master positions the controller read: their master channel must then be
    # what was read.
    whole = synthetic and log.complete and on_course
    if not whole:
        problems += _master_agrees(log)
    rechecked = ("/estimate", "/controller") if log.format < 2 else _COMPARED[2:]
    if meta.get("kind") != "simulation" or log.format < 2:
        if log.format < 2 and meta.get("kind") == "simulation":
            problems.append(
                "log format 1 (written before float32 inputs): its controller steps are "
                "re-checked, but a re-run writes format 2 and cannot be compared with it"
            )
        steps, command_diff = recheck_controller(log, ControllerConfig(**_controller_dict(meta)))
        return Verification(
            meta.get("kind", "hardware"), steps, None, command_diff, log.complete, verified_s,
            tuple(problems), rechecked,
        )  # fmt: skip
    setup = setup_from_metadata(meta)
    steps, command_diff = recheck_controller(log, setup.controller)
    with tempfile.TemporaryDirectory() as tmp:
        again = Path(tmp) / "rerun.mcap"
        writer = BulkLog if whole else TrialLog  # a whole re-run runs compiled
        with writer(again, meta, start_ns=log.start_ns) as rerun_log:  # same wall stamps
            if whole:  # the whole trial again, the synthetic participant too
                run_trial(setup, log=rerun_log)
            else:  # the master positions the controller read, in the participant's place
                replay = list(
                    zip(ctl.t_ns.tolist(), ctl["xh"].tolist(), ctl["yh"].tolist(), strict=True)
                )
                run_trial(setup, log=rerun_log, replay_master=replay)
        new = read_log(again)
    signals = [t for t in log.signals if whole or t in _COMPARED]
    if whole and _virtual(log):
        compared_json = [t for t in log.messages]
    else:
        compared_json = [t for t in _COMPARED_JSON if t in log.messages]
        signals = [t for t in signals if t != "/timing"]
    traj = 0.0
    for topic in signals:
        a, b = log.signal(topic), new.signals.get(topic)
        k = len(a)
        if b is not None and not log.complete:
            k = min(k, len(b))  # cut off: as far as both go (the re-run ends at its last input)
        if b is None or len(b) < k or (log.complete and len(b) != k):
            problems.append(f"{topic}: {k} messages recorded, {0 if b is None else len(b)} re-run")
            continue
        if not np.array_equal(a.t_ns[:k], b.t_ns[:k]):
            problems.append(f"{topic}: the message times differ")
            continue
        for name in a.fields:
            if k:
                d = np.abs(a[name][:k] - b[name][:k])
                both_nan = np.isnan(a[name][:k]) & np.isnan(b[name][:k])
                worst = float(np.max(np.where(both_nan, 0.0, d)))
                if worst != worst:
                    worst = float("inf")
                traj = max(traj, worst)
    for topic in compared_json:
        a_msgs, b_msgs = log.messages[topic], new.messages.get(topic, [])
        if topic == EVENTS_TOPIC:
            a_msgs = [(t, _current_event(m, setup.degrade)) for t, m in a_msgs]
        if not log.complete and len(ctl):
            # cut off: the re-run ends at the last controller step's input, before that
            # instant's other messages (a cut can fall just after them)
            last = int(ctl.t_ns[-1])
            a_msgs = [m for m in a_msgs if m[0] < last]
        if a_msgs != b_msgs[: len(a_msgs)] or (log.complete and len(a_msgs) != len(b_msgs)):
            problems.append(f"{topic}: the messages differ from the re-run's")
    return Verification(
        "simulation", steps, traj, command_diff, log.complete, verified_s, tuple(problems),
        tuple(signals + compared_json),
    )  # fmt: skip


def _master_agrees(log: LogData) -> list[str]:
    """A person's (or the real rig's) master channel cannot be re-derived: each of its records
    during the controller's steps must fall on a step and hold the position the controller read
    then (the input is sampled once per instant of the loop, so every task of an instant sees
    the same position). Format 1 logged the master at every device instant, so there every
    controller step must have its record."""
    master, ctl = log.signals.get("/master"), log.signal("/controller")
    if master is None or not len(ctl):
        return []
    if log.format < 2:
        at = np.searchsorted(master.t_ns, ctl.t_ns)
        ok = at < len(master)
        ok[ok] = master.t_ns[at[ok]] == ctl.t_ns[ok]
        if not ok.all():
            return [f"/master: no record at {int((~ok).sum())} of the controller's steps"]
        bad = (master["xh"][at] != ctl["xh"]) | (master["yh"][at] != ctl["yh"])
    else:
        inside = (master.t_ns >= ctl.t_ns[0]) & (master.t_ns <= ctl.t_ns[-1])
        t = master.t_ns[inside]
        step = np.minimum(np.searchsorted(ctl.t_ns, t), len(ctl) - 1)
        off = ctl.t_ns[step] != t
        if off.any():
            return [f"/master: {int(off.sum())} records fall on no controller step"]
        bad = (master["xh"][inside] != ctl["xh"][step]) | (master["yh"][inside] != ctl["yh"][step])
    if bad.any():
        return [
            f"/master: the handle differs from what the controller read at {int(bad.sum())} steps"
        ]
    return []


def _virtual(log: LogData) -> bool:
    """The trial ran on the virtual clock (its /timing rows say so)."""
    timing = log.signals.get("/timing")
    return timing is None or len(timing) == 0 or bool(np.all(timing["virtual"] == 1.0))


def _controller_dict(meta: dict[str, str]) -> dict[str, Any]:
    cfg: dict[str, Any] = json.loads(meta["controller"])
    cfg["grasp_gain"] = SymmetricGain(*cfg["grasp_gain"])
    return cfg


__all__ = [
    "Verification",
    "record_trial",
    "recover",
    "setup_from_metadata",
    "trial_metadata",
    "verify",
]
