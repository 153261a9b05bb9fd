"""One trial: the multi-rate loop that joins the controller, the devices and the task.

Rates (seed Section 4.1): master device and haptic cue 1 kHz, controller and robot commands
500 Hz, motion capture 240 Hz, camera 30 Hz, visual cue 10 Hz; the course monitor (collisions,
lines) runs at 100 Hz and the simulated robots are integrated at the plant rate (1 kHz). All run
from one :class:`study.scheduler.Schedule` on one clock.
"""

from __future__ import annotations

import gc
import math
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from controller import (
    ControllerConfig,
    ControllerState,
    SymmetricGain,
    TrackingGains,
    controller_step,
)
from controller.feedback import haptic_cue, mismatch
from controller.gains import gain_schedule
from controller.metrics import TrialMetrics, grasp_distance_error, trial_metrics
from devices.interfaces import CueState, ScaledMaster
from devices.pose import PoseEstimator
from devices.sim.participant import ParticipantParams
from study import logformat
from study.course import Course, default_course, footprint_points
from study.experience import experience_of
from study.lab import Lab, replay_operator, simulated_lab, synthetic_operator
from study.log import TrialLog
from study.logbulk import BulkLog
from study.logformat import (
    SCENE_TOPIC,
    TF_RATE_HZ,
    TF_TOPIC,
    THINNED_NS,
    as_float32,
    frame_transforms,
    scene_update,
)
from study.population import default_population
from study.scheduler import Lateness, Rate, Schedule, StopSchedule, run_wall_clock

CONDITIONS = {
    "NH/NV": (False, False),
    "H/NV": (True, False),
    "NH/V": (False, True),
    "H/V": (True, True),
}


class TrialError(ValueError):
    """Options that do not make a trial."""


def parse_condition(text: str) -> tuple[bool, bool]:
    """(haptic, visual) for a condition name such as ``H/V``."""
    key = text.strip().upper()
    if key not in CONDITIONS:
        raise TrialError(f"condition: must be one of {', '.join(CONDITIONS)}, got {text!r}")
    return CONDITIONS[key]


#: The controller's settings the synthetic participants are calibrated for (docs/calibration.md):
#: eq 15's command space 2.5 x the handle, 1.6 (m/s)/m and 1.2 (rad/s)/m of command, the command's
#: rates low-passed over 50 ms for the feedforward. The paper protocol states them; a protocol
#: without ``[command]`` gets them. Eq 14's potential is the protocol's own choice: without
#: ``[grasp]`` it is quadratic, as printed (and as it was for protocol files written before the
#: built-in ones stiffened it; see BUILT_IN).
CALIBRATED = ControllerConfig(eta1=1.6, eta2=1.2, command_scale=2.5, rate_filter=0.05)
#: The built-in protocols' controller (paper, pilot; performance has its own command space): the
#: calibrated one with eq 14's potential stiffened (``[grasp] stiffening = 2``,
#: ``stiffening_length_m = 0.05``; controller.grasping.grasp_potential), which the simulated
#: lab's traction is calibrated with (docs/calibration.md). What a trial set up without a
#: controller runs (``study sim``, the benchmarks).
BUILT_IN = replace(CALIBRATED, grasp_stiffening=2.0, grasp_stiffening_length=0.05)


@dataclass(frozen=True)
class TrialSetup:
    """Everything a simulated trial depends on (and nothing else).

    The tracking gains and the command space are chosen (the seed gives none): those the paper
    protocol states, calibrated on the seed's Tables 1 and 2 (docs/calibration.md).
    """

    condition: str = "H/V"
    seed: int = 1
    participant: int = 1
    profile: str = "lab"
    course: Course = field(default_factory=default_course)
    controller: ControllerConfig = field(default_factory=lambda: BUILT_IN)
    high_gain: SymmetricGain = SymmetricGain(4.5, 0.0, 4.5)
    low_gain: SymmetricGain = SymmetricGain(1.5, 0.0, 1.5)
    degrade: bool = True
    window: float = 1.5
    kh: float = 52.0
    time_limit: float = 100.0
    participant_params: ParticipantParams | None = None


@dataclass(frozen=True)
class TrialResult:
    """How a trial ended and what it measured."""

    outcome: str  #: success, collision, timeout or abort
    reason: str
    time: float  #: s from the start to the end
    line2_time: float | None  #: s at which robot 1 crossed line 2 (gain degradation start)
    metrics: TrialMetrics  #: whole trial
    metrics_degraded: TrialMetrics | None  #: from line 2 on
    participant: ParticipantParams | None  #: the synthetic participant (None: a person)
    signals: dict[str, NDArray[np.float64]]  #: controller-rate samples
    #: what the participant lived from line 2 on, or over the whole run in a trial that does
    #: not degrade (:func:`study.experience.experience_of`): what its forms ask about
    experience: dict[str, float] | None = None

    def summary(self) -> dict[str, Any]:
        """Plain, deterministic summary (JSON-ready)."""

        def m(x: TrialMetrics | None) -> dict[str, float] | None:
            return None if x is None else {k: float(v) for k, v in x._asdict().items()}

        return {
            "outcome": self.outcome,
            "reason": self.reason,
            "time_s": self.time,
            "line2_time_s": self.line2_time,
            "metrics": m(self.metrics),
            "metrics_degraded": m(self.metrics_degraded),
            "participant": None if self.participant is None else self.participant.as_dict(),
        }


def participant_params(seed: int, participant: int) -> ParticipantParams:
    """The parameters of synthetic participant ``participant`` in the study seeded ``seed``."""
    return default_population().draw(np.random.default_rng([seed, participant, 0]))


def start_pose(course: Course, L: float) -> tuple[float, float, float, float, float, float]:
    """Robot 2 at the start station facing along the corridor, robot 1 L ahead: h(q) = 0."""
    x2, y2, heading = course.pose_at(course.start_station)
    return (x2 + L * math.cos(heading), y2 + L * math.sin(heading), heading, x2, y2, heading)


# Row layout of the recorded controller-rate signals.
SIGNALS = (
    "t", "x1", "y1", "phi1", "x2", "y2", "phi2",
    "x1_est", "y1_est", "phi1_est", "x2_est", "y2_est", "phi2_est", "phi2_rate_est",
    "xh", "yh", "v1", "w1", "v2", "w2", "u1_l", "u2_l", "u1_c", "u2_c", "ev", "ew", "dx", "dy",
    "lam11", "lam12", "lam22", "feedforward", "mode",
)  # fmt: skip


def run_trial(
    setup: TrialSetup,
    abort: Callable[[], object] | None = None,
    timings: dict[str, float] | None = None,
    log: TrialLog | BulkLog | None = None,
    replay_master: Sequence[tuple[int, float, float]] | None = None,
    wall_clock: bool | None = None,
    on_status: Callable[[dict[str, float]], None] | None = None,
    lab: Lab | None = None,
    compiled: bool | None = None,
) -> TrialResult:
    """Run one trial on ``lab`` (the simulated lab with a synthetic participant by default).

    The loop talks only to the lab's slots (motion capture, robot drive, master device, camera,
    operator), so it is the same on every rig; on the simulated lab it is deterministic for a
    given ``setup``. ``abort`` is polled at the monitor rate: a true value ends the trial as
    aborted (a string is the reason), ``("failure", reason)`` ends it as a failure marked by
    hand; an operator who becomes absent (the participant's window closed) aborts it too.
    A robot drive that reports a fault (a dead radio link), or a rig that reports one of its other
    devices (``lab.fault``: motion capture lost, no camera pictures, the Omega 3 gone), aborts it
    with the fault as the reason.
    ``on_status`` gets the elapsed time, progress, eL and ||d|| twice a second of trial time
    (the console). ``timings``, if given, receives the wall time spent in each task (s), for the
    benchmark. ``log`` records every signal at its own rate. ``replay_master`` (time in ns, xh,
    yh per controller step, as recorded) replaces the participant on the simulated lab (for
    ``study replay --verify``). ``wall_clock`` runs the schedule against real time, logging
    deadline statistics each second; by default the lab says (a person's lab runs on it).
    The robots are commanded to stop on every way out.

    A trial on the simulated lab with its synthetic participant and none of the options above
    runs compiled (:mod:`study.kernel`: the same results to the bit, about 30 times faster), with
    a :class:`study.logbulk.BulkLog` as its ``log`` if any (the same messages as TrialLog's);
    ``compiled=False`` runs it here all the same, ``True`` insists (TrialError where it cannot).
    An interrupted compiled trial (Ctrl-C, SIGTERM) returns the Python loop's "interrupted"
    abort at time 0: nothing of it is kept (its log holds the abort event).
    """
    haptic, visual = parse_condition(setup.condition)
    bulk = isinstance(log, BulkLog)
    plain = (
        lab is None and (log is None or bulk) and abort is None and on_status is None
        and replay_master is None and not wall_clock and timings is None
    )  # fmt: skip
    if compiled or (compiled is None and plain):
        if not plain:
            raise TrialError("compiled: only a plain trial on the simulated lab runs compiled")
        whole = cast(BulkLog | None, log)
        try:
            from study.kernel.loop import compiled_trial  # (numba loads: a second or so)

            return compiled_trial(setup, whole)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: as the Python loop's interrupted trial
            return interrupted_compiled(setup, whole)
    if bulk:
        raise TrialError("a log written whole (BulkLog) is the compiled loop's only")
    assert not isinstance(log, BulkLog)
    if lab is None:
        seat = synthetic_operator if replay_master is None else replay_operator(replay_master)
        lab = simulated_lab(setup, seat, wall_clock=bool(wall_clock))
    on_wall = lab.wall_clock if wall_clock is None else wall_clock
    cfg = setup.controller
    course = setup.course
    mocap, drive, master, camera, operator = (
        lab.mocap, lab.drive, lab.master, lab.camera, lab.operator
    )  # fmt: skip
    if setup.controller.command_scale != 1.0 and replay_master is None:
        # the command space of eq 15 (a replay serves the recorded commands, already in it)
        master = ScaledMaster(master, setup.controller.command_scale)
    world = lab.pose
    estimator = PoseEstimator()

    rows = array("d")  # flat controller-rate record, SIGNALS per step
    state = ControllerState()
    line2_ns = -1
    end: list[tuple[str, str, int]] = []
    a_est = 0.0
    kh = setup.kh if haptic else 0.0
    high, low, window = setup.high_gain, setup.low_gain, setup.window
    limit_ns = int(setup.time_limit * 1e9)
    radius = lab.footprint_radius
    half_len, half_wid = lab.object_half_length, lab.object_half_width
    force_limit = master.force_limit

    ef = [0.0, 1.0]  # feasible direction for the latest estimate of a (set by the controller)
    last_d = [0.0, 0.0]  # the controller's latest mismatch, for the console
    hand = [(0.0, 0.0)]  # the operator's latest force on the handle, N

    read, apply_force, act = master.read, master.apply_force, operator.act

    def device(now: int) -> None:
        if kh > 0.0:
            x, y = read(now)
            d1, d2 = mismatch(x, y, ef[0], ef[1])
            f1, f2 = haptic_cue(d1, d2, kh, force_limit)  # limited to the device's force
            apply_force(now, f1, f2)
        hand[0] = act(now)

    gains_high = TrackingGains(high, True, kh)
    gains_low = TrackingGains(low, False, kh)
    window_ns = int(window * 1e9)
    ready = [False]
    logged_gains: list[Any] = [None, None]  # the gains object and row last logged
    send, update, told = drive.send, estimator.update, estimator.command

    def control(now: int) -> None:
        nonlocal state, a_est
        mocap.drain_into(now, update)
        if not ready[0]:
            if not estimator.ready():
                send(now, (0.0, 0.0, 0.0, 0.0))
                return
            ready[0] = True
        # The inputs at float32 (sub-micrometre here, far below the sensors' resolution), so
        # the log holds exactly what the controller computed from (docs/log-format.md, Size).
        v = as_float32((*estimator.configuration(now), estimator.yaw_rate(2), *read(now)))
        q = (v[0], v[1], v[2], v[3], v[4], v[5])
        rate2, xh, yh = v[6], v[7], v[8]
        if not setup.degrade or line2_ns < 0:
            gains = gains_high
        elif now - line2_ns >= window_ns:
            gains = gains_low
        else:
            lam_t, ff_t = gain_schedule((now - line2_ns) * 1e-9, high, low, window)
            gains = TrackingGains(lam_t, ff_t, kh)
        lam, ff = gains.lam, gains.feedforward
        out = controller_step(q, rate2, xh, yh, gains, cfg, state)
        state = out.state
        send(now, out.u)
        told(now, out.u)
        a_est = q[2] - q[5]
        ef[0], ef[1] = out.ef
        last_d[0], last_d[1] = out.d
        qt = world()
        rows.extend(
            (now * 1e-9, *qt, *q, rate2, xh, yh, *out.u, *out.uL, *out.uC, out.ev, out.ew, *out.d,
             *lam, float(ff), float(out.mode))
        )  # fmt: skip
        if log is not None:
            if gains is not logged_gains[0]:
                row = (*lam, float(ff), gains.kh)
                if row != logged_gains[1]:
                    log.signal("/controller/gains", now, row)
                    logged_gains[1] = row
                logged_gains[0] = gains
            log.signal(
                "/controller", now,
                (*q, rate2, xh, yh, *out.u, out.ev, out.ew, *out.d, int(out.mode)),
            )  # fmt: skip
            if now % THINNED_NS == 0:
                log.signal("/controller/detail", now, (*out.uL, *out.uC, *out.ef, *out.tau_h))

    frame, see = camera.frame, operator.see

    def vision(now: int) -> None:
        see(now, frame(now))

    per_handle = 1.0 / cfg.command_scale  # the picture is the handle's plane (scale-free)

    def cue(now: int) -> None:
        x, y = read(now)
        operator.cue(
            now, CueState(now, a_est, ef[0], ef[1], x * per_handle, y * per_handle, visual)
        )

    hint = [course.piece_index(course.start_station)] * 2  # pieces of robots 1 and 2
    rig_fault = lab.fault or (lambda now: None)
    status_k = [0]

    def monitor(now: int) -> None:
        nonlocal line2_ns
        q = world()
        for k, (what, x, y, r) in enumerate(footprint_points(q, radius, half_len, half_wid)):
            hit = course.circle_hit(x, y, r, hint[0] if k == 0 else hint[1])
            if hit is not None:
                end.append(("collision", f"{what} hit {hit}", now))
                raise StopSchedule
        s1, _ = course.locate(q[0], q[1], hint[0])
        s2, _ = course.locate(q[3], q[4], hint[1])
        hint[0], hint[1] = course.piece_index(s1), course.piece_index(s2)
        if line2_ns < 0 and s1 >= course.line2_station:
            line2_ns = now
            if log is not None:
                log.event(now, "line2", logformat.line2_detail(setup.degrade))
        if s1 >= course.finish_station:
            end.append(("success", "robot 1 crossed the finish line", now))
        elif now >= limit_ns:
            end.append(("timeout", f"over the {setup.time_limit:g} s limit", now))
        else:
            verdict = abort() if abort is not None else None
            if not verdict:
                verdict = operator.absent() or drive.fault() or rig_fault(now)
            if verdict:  # True, a reason, or ("failure", reason) for a failure marked by hand
                kind, why = verdict if isinstance(verdict, tuple) else ("abort", verdict)
                end.append((kind, why if isinstance(why, str) else "aborted", now))
        if end:
            raise StopSchedule
        if on_status is not None:
            status_k[0] += 1
            if status_k[0] % 50 == 0:  # 2 Hz of trial time
                span = course.finish_station - course.start_station
                est = estimator.configuration(now) if ready[0] else q
                el = math.hypot(est[0] - est[3], est[1] - est[4]) - cfg.L
                on_status({"t": now * 1e-9, "progress": (s1 - course.start_station) / span,
                           "eL": el, "d": math.hypot(*last_d)})  # fmt: skip

    device_task: Callable[[int], object] = device
    cue_task: Callable[[int], object] = cue
    extra: list[Rate] = []
    if log is not None:

        def device_task(now: int) -> None:
            device(now)
            if now % THINNED_NS == 0:
                x, y = read(now)
                log.signal("/master", now, (x, y, *master_force(), *hand[0]))

        def cue_task(now: int) -> None:
            cue(now)
            x, y = read(now)
            log.signal("/cue", now, (ef[0], ef[1], x, y, visual))

        wall = log.start_ns  # the Foxglove messages' own stamps are on the wall clock

        def tf_task(now: int) -> None:
            log.json(TF_TOPIC, now, frame_transforms(wall + now, world()))

        def timing_task(now: int) -> None:
            log.signal("/timing", now, (0.0, 0.0, 0.0, 0.0, 0.0, 1.0))

        master_force = master.force
        extra = [Rate("tf", TF_RATE_HZ, tf_task)]
        if not on_wall:
            extra.append(Rate("timing", 1, timing_task))
        log.json(SCENE_TOPIC, 0, scene_update(course, radius, wall))
        log.event(
            0, "start", f"{setup.condition} seed {setup.seed} participant {setup.participant}"
        )
    tasks = [
        *lab.tasks(log),
        Rate("device", 1000, device_task),
        Rate("vision", camera.rate_hz, vision),
        Rate("cue", 10, cue_task),
        Rate("controller", round(1.0 / cfg.dt), control),
        Rate("monitor", 100, monitor),
    ]
    schedule = Schedule(tasks + extra)
    if timings is not None:
        schedule, spent = schedule.timed()
    try:
        last_ns = _run_schedule(schedule, setup, log, on_wall, end)
    except BaseException:  # a task failed (a driver raised): the robots stop all the same
        drive.stop(int(rows[-len(SIGNALS)] * 1e9) if rows else 0)
        raise
    if last_ns is None:  # interrupted: the time of the last controller step
        last_ns = int(rows[-len(SIGNALS)] * 1e9) if rows else 0
        end.append(("abort", "interrupted", last_ns))
    drive.stop(last_ns)
    if timings is not None:
        timings.update(spent)
    if not end:
        gone = operator.absent() or "the loop ended without an outcome"
        end.append(("abort", gone, int(rows[-len(SIGNALS)] * 1e9) if rows else 0))
    if log is not None:
        log.event(end[0][2], end[0][0], end[0][1])
    return _result(setup, rows, end[0], line2_ns, lab.participant, operator)


def _run_schedule(
    schedule: Schedule,
    setup: TrialSetup,
    log: TrialLog | None,
    wall_clock: bool,
    end: list[tuple[str, str, int]],
) -> int | None:
    """Run the trial's schedule on the virtual or the wall clock; the time of the last instant,
    or None when Ctrl-C or SIGTERM interrupted it (the devices are stopped by the caller)."""
    # The loop allocates many small tuples and no reference cycles: the cyclic garbage collector
    # would only stall it (about 8 % of the run time), so it is paused for the trial.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        if wall_clock:

            def each_second(now: int, s: Lateness) -> None:
                if log is not None:
                    row = (float(s.instants), float(s.late), float(s.missed), s.max_s, s.p99(), 0.0)
                    log.signal("/timing", now, row)

            stats = run_wall_clock(schedule, setup.time_limit + 1.0, on_second=each_second)
            return stats.last_ns
        return schedule.run()
    except KeyboardInterrupt:
        return None
    finally:
        if gc_was_enabled:
            gc.enable()


def interrupted_compiled(setup: TrialSetup, whole: BulkLog | None) -> TrialResult:
    """What an interrupted compiled trial returns: the Python loop's "interrupted" abort at
    time 0. Nothing of the run is kept (it runs again whole); its log holds the abort event."""
    if whole is not None:
        whole.discard()
        whole.event(0, "abort", "interrupted")
    params = setup.participant_params or participant_params(setup.seed, setup.participant)
    return _result(setup, array("d"), ("abort", "interrupted", 0), -1, params)


def _result(
    setup: TrialSetup,
    rows: array[float] | NDArray[np.float64],
    end: tuple[str, str, int],
    line2_ns: int,
    participant: ParticipantParams | None,
    operator: object = None,
) -> TrialResult:
    """The trial's outcome, its metrics (whole run, and from line 2 on) and what its
    participant lived (with what a synthetic ``operator`` knows of its own hand)."""
    outcome, reason, end_ns = end
    data = np.frombuffer(rows, dtype=np.float64).reshape(-1, len(SIGNALS)).copy()
    signals = {name: data[:, i] for i, name in enumerate(SIGNALS)}
    eL = grasp_distance_error(
        signals["x1_est"],
        signals["y1_est"],
        signals["x2_est"],
        signals["y2_est"],
        setup.controller.L,
    )
    dn = np.hypot(signals["dx"], signals["dy"])
    metrics = trial_metrics(eL, signals["ev"], signals["ew"], dn)
    degraded = None
    line2_time = line2_ns * 1e-9 if line2_ns >= 0 else None
    if line2_time is not None:
        mask = signals["t"] >= line2_time
        degraded = trial_metrics(eL[mask], signals["ev"][mask], signals["ew"][mask], dn[mask])
    # what the forms ask about: from line 2 on where the gains degrade there, else the whole run
    since = line2_time if line2_time is not None and setup.degrade else 0.0
    own = getattr(operator, "experience", None)
    felt = own(round(since * 1e9)) if callable(own) else None
    lived = None
    if len(data):
        lived = experience_of(signals, since, end_ns * 1e-9, setup.time_limit, felt)
    return TrialResult(
        outcome, reason, end_ns * 1e-9, line2_time, metrics, degraded, participant, signals, lived
    )
