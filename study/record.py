"""Recording, recovering and re-checking trial logs."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import struct
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from controller import (
    ControllerConfig,
    ControllerState,
    SymmetricGain,
    TrackingGains,
    controller_step,
)
from study import __version__
from study.course import parse_course
from study.log import LogError, TrialLog
from study.logformat import PROFILE
from study.logread import LogData, read_log
from study.trial import TrialResult, TrialSetup, participant_params, run_trial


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
            profile=meta["profile"],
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
    lab = (trial_options or {}).get("lab")
    if lab is not None:
        meta["kind"] = lab.kind  # a real rig's log is re-checked, not re-simulated
        if lab.pictures:
            log_options.setdefault("images", True)  # the real camera's pictures go in the log
    with TrialLog(path, meta, **log_options) as log:
        try:
            return run_trial(setup, log=log, **(trial_options or {}))
        except KeyboardInterrupt:  # before the loop started (the loop handles its own)
            log.event(0, "abort", "interrupted before the trial started")
            raise


def recover(path: str | Path, out: str | Path | None = None) -> tuple[Path, int]:
    """Rewrite a log cut off by a crash into a complete, indexed file; returns (path, messages).

    Everything up to the last complete record is kept; the original is left untouched. A file
    that is damaged, not merely cut off, is refused (:class:`LogError` naming the byte).
    """
    src = Path(path)
    dst = Path(out) if out is not None else src.with_name(src.stem + ".recovered.mcap")
    if dst.exists():
        raise LogError(f"{dst}: already exists (logs are never overwritten)")
    read_log(src)  # damage (not a cut) is refused here, naming the byte: nothing is written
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
_COMPARED = ("/sim/truth", "/mocap/frame", "/estimate", "/controller")
_COMPARED_JSON = ("/tf", "/foxglove/scene")

_OUT = ("v1", "w1", "v2", "w2", "u1_l", "u2_l", "u1_c", "u2_c", "ev", "ew", "dx", "dy", "efx",
        "efy", "tau_x", "tau_y", "next_u1_l", "next_vd", "next_wd")  # fmt: skip


def recheck_controller(log: LogData, config: ControllerConfig) -> tuple[int, float]:
    """Re-run ``controller_step`` on the recorded measurements, inputs, gains and states and
    return (steps, largest difference from the recorded outputs)."""
    est = log.signal("/estimate")
    ctl = log.signal("/controller")
    n = len(ctl)
    if len(est) != n:
        raise LogError(
            f"{log.path}: /estimate and /controller differ in length ({len(est)} vs {n})"
        )
    e = np.column_stack(
        [est[f] for f in ("x1", "y1", "phi1", "x2", "y2", "phi2", "phi2_rate")]
    ).tolist()
    c = {f: ctl[f].tolist() for f in ctl.fields}
    state = ControllerState()
    worst = 0.0
    for k in range(n):
        q = tuple(e[k][:6])
        gains = TrackingGains(
            SymmetricGain(c["lam11"][k], c["lam12"][k], c["lam22"][k]),
            bool(c["feedforward"][k]),
            c["kh"][k],
        )
        out = controller_step(q, e[k][6], c["xh"][k], c["yh"][k], gains, config, state)
        got = (
            *out.u,
            *out.uL,
            *out.uC,
            out.ev,
            out.ew,
            *out.d,
            *out.ef,
            *out.tau_h,
            *out.state[:3],
        )
        for name, value in zip(_OUT, got, strict=True):
            diff = abs(value - c[name][k])
            if diff > worst or diff != diff:
                worst = diff if diff == diff else float("inf")
        if int(out.mode) != int(c["mode"][k]):
            worst = float("inf")
        state = out.state
    return n, worst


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
    if meta.get("kind") != "simulation":
        steps, command_diff = recheck_controller(log, ControllerConfig(**_controller_dict(meta)))
        return Verification(
            meta.get("kind", "hardware"), steps, None, command_diff, log.complete, verified_s,
            tuple(problems), ("/estimate", "/controller"),
        )  # fmt: skip
    setup = setup_from_metadata(meta)
    steps, command_diff = recheck_controller(log, setup.controller)
    with tempfile.TemporaryDirectory() as tmp:
        again = Path(tmp) / "rerun.mcap"
        with TrialLog(again, meta, start_ns=log.start_ns) as rerun_log:  # same wall stamps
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
        if a_msgs != b_msgs[: len(a_msgs)] or (log.complete and len(a_msgs) != len(b_msgs)):
            problems.append(f"{topic}: the messages differ from the re-run's")
    return Verification(
        "simulation", steps, traj, command_diff, log.complete, verified_s, tuple(problems),
        tuple(signals + compared_json),
    )  # fmt: skip


def _master_agrees(log: LogData) -> list[str]:
    """A person's (or the real rig's) master channel cannot be re-derived: it must at least hold
    a record at every controller step, with the position the controller read then (the input is
    sampled once per instant of the loop)."""
    master, ctl = log.signals.get("/master"), log.signal("/controller")
    if master is None or not len(ctl):
        return []
    at = np.searchsorted(master.t_ns, ctl.t_ns)
    ok = at < len(master)
    ok[ok] = master.t_ns[at[ok]] == ctl.t_ns[ok]
    if not ok.all():
        return [f"/master: no record at {int((~ok).sum())} of the controller's steps"]
    bad = (master["xh"][at] != ctl["xh"]) | (master["yh"][at] != ctl["yh"])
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
