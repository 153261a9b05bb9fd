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
from dataclasses import dataclass, field
from typing import Any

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
from devices.pose import PoseEstimator
from devices.sim.camera import SimCamera
from devices.sim.master import SimMaster
from devices.sim.mocap import SimMocap
from devices.sim.participant import ParticipantParams, SyntheticParticipant
from devices.sim.profiles import PROFILES, LabProfile
from devices.sim.robots import SimRobots
from study.course import Course, default_course, footprint_points
from study.log import TrialLog
from study.logformat import SCENE_TOPIC, TF_RATE_HZ, TF_TOPIC, frame_transforms, scene_update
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


@dataclass(frozen=True)
class TrialSetup:
    """Everything a simulated trial depends on (and nothing else).

    The tracking gains are chosen (the seed gives none): the high gain tracks to a few mm/s, the
    low one leaves a visible lag, as in the seed's Tables 1 and 2.
    """

    condition: str = "H/V"
    seed: int = 1
    participant: int = 1
    profile: str = "lab"
    course: Course = field(default_factory=default_course)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    high_gain: SymmetricGain = SymmetricGain(10.0, 0.0, 10.0)
    low_gain: SymmetricGain = SymmetricGain(4.0, 0.0, 4.0)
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
    participant: ParticipantParams
    signals: dict[str, NDArray[np.float64]]  #: controller-rate samples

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
            "participant": self.participant.as_dict(),
        }


def participant_params(seed: int, participant: int) -> ParticipantParams:
    """The parameters of synthetic participant ``participant`` in the study seeded ``seed``."""
    return ParticipantParams.draw(np.random.default_rng([seed, participant, 0]))


def start_pose(course: Course, L: float) -> tuple[float, float, float, float, float, float]:
    """Robot 2 at the start station facing along the corridor, robot 1 L ahead: h(q) = 0."""
    x2, y2, heading = course.pose_at(course.start_station)
    return (x2 + L * math.cos(heading), y2 + L * math.sin(heading), heading, x2, y2, heading)


# Row layout of the recorded controller-rate signals.
SIGNALS = (
    "t", "x1", "y1", "phi1", "x2", "y2", "phi2",
    "x1_est", "y1_est", "phi1_est", "x2_est", "y2_est", "phi2_est", "phi2_rate_est",
    "xh", "yh", "v1", "w1", "v2", "w2", "u1L", "u2L", "u1C", "u2C", "ev", "ew", "dx", "dy",
    "lam11", "lam12", "lam22", "feedforward", "mode",
)  # fmt: skip


def run_trial(
    setup: TrialSetup,
    abort: Callable[[], object] | None = None,
    timings: dict[str, float] | None = None,
    log: TrialLog | None = None,
    replay_master: Sequence[tuple[float, float]] | None = None,
    wall_clock: bool = False,
    on_status: Callable[[dict[str, float]], None] | None = None,
) -> TrialResult:
    """Run one trial on the simulated lab; deterministic for a given ``setup``.

    ``abort`` is polled at the monitor rate: a true value ends the trial as aborted (a string is
    the reason), ``("failure", reason)`` ends it as a failure marked by hand. ``on_status`` gets
    the elapsed time, progress, eL and ||d|| twice a second of trial time (the console).
    ``timings``, if given, receives the wall time spent in each task (s), for the benchmark.
    ``log`` records every signal at its own rate. ``replay_master`` replaces the participant:
    the controller reads these master positions, one per controller step, as recorded (for
    ``study replay --verify``). ``wall_clock`` runs the same schedule against real time (as on
    hardware), logging deadline statistics each second.
    """
    haptic, visual = parse_condition(setup.condition)
    profile: LabProfile = PROFILES.get(setup.profile)  # type: ignore[assignment]
    if profile is None:
        raise TrialError(f"profile: must be one of {', '.join(PROFILES)}, got {setup.profile!r}")
    cfg = setup.controller
    course = setup.course
    root = np.random.SeedSequence([setup.seed, setup.participant, 1])
    rng_robots, rng_mocap, rng_person = (np.random.default_rng(s) for s in root.spawn(3))
    params = setup.participant_params or participant_params(setup.seed, setup.participant)
    duration = setup.time_limit + 1.0

    robots = SimRobots(
        profile.robot, start_pose(course, cfg.L), profile.plant_rate_hz, rng_robots, duration
    )
    mocap = SimMocap(profile.mocap, robots.pose, rng_mocap, duration)
    master = SimMaster(profile.master, 1000)
    person = SyntheticParticipant(
        params, course.route(), cfg.eta1, cfg.eta2, cfg.L, haptic, visual, rng_person
    )
    camera = SimCamera(robots.pose)
    estimator = PoseEstimator()

    rows = array("d")  # flat controller-rate record, SIGNALS per step
    state = ControllerState()
    line2_ns = -1
    end: list[tuple[str, str, int]] = []
    a_est = 0.0
    kh = setup.kh if haptic else 0.0
    high, low, window = setup.high_gain, setup.low_gain, setup.window
    limit_ns = int(setup.time_limit * 1e9)
    radius = profile.robot.footprint_radius
    half_len, half_wid = profile.object_half_length, profile.object_half_width

    ef = [0.0, 1.0]  # feasible direction for the latest estimate of a (set by the controller)
    last_d = [0.0, 0.0]  # the controller's latest mismatch, for the console

    def device(now: int) -> None:
        if kh > 0.0:
            x, y = master.read(now)
            d1, d2 = mismatch(x, y, ef[0], ef[1])
            f1, f2 = haptic_cue(d1, d2, kh, master.force_limit)  # limited to the device's force
            master.hold_force(f1, f2)
        hx, hy = person.hand_force(
            now, master.x, master.y, master.vx, master.vy, master.fx, master.fy
        )
        master.advance(hx, hy)

    gains_high = TrackingGains(high, True, kh)
    gains_low = TrackingGains(low, False, kh)
    window_ns = int(window * 1e9)
    ready = [False]
    replay = list(replay_master) if replay_master is not None else None
    replay_k = [0]
    replay_end = [False]

    def control(now: int) -> None:
        nonlocal state, a_est
        mocap.drain_into(now, estimator.update)
        if not ready[0]:
            if not estimator.ready():
                robots.send(now, (0.0, 0.0, 0.0, 0.0))
                return
            ready[0] = True
        q = estimator.configuration(now)
        rate2 = estimator.yaw_rate(2)
        if replay is None:
            xh, yh = master.read(now)
        else:
            k = replay_k[0]
            if k >= len(replay):
                replay_end[0] = True
                raise StopSchedule
            xh, yh = replay[k]
            replay_k[0] = k + 1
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
        robots.send(now, out.u)
        a_est = q[2] - q[5]
        ef[0], ef[1] = out.ef
        last_d[0], last_d[1] = out.d
        qt = robots.q
        rows.extend(
            (now * 1e-9, *qt, *q, rate2, xh, yh, *out.u, *out.uL, *out.uC, out.ev, out.ew, *out.d,
             *lam, float(ff), float(out.mode))
        )  # fmt: skip
        if log is not None:
            st = out.state
            log.signal("/estimate", now, (*q, rate2))
            log.signal(
                "/controller", now,
                (xh, yh, *out.u, *out.uL, *out.uC, out.ev, out.ew, *out.d, *out.ef, *out.tau_h,
                 *lam, float(ff), gains.kh, float(out.mode), st.u1L, st.vd_prev, st.wd_prev,
                 float(st.primed)),
            )  # fmt: skip

    def vision(now: int) -> None:
        view = camera.frame(now)
        person.see(now, (view.x, view.y, view.heading))

    def cue(now: int) -> None:
        person.cue(now, a_est)

    hint = [course.piece_index(course.start_station)] * 2  # pieces of robots 1 and 2
    status_k = [0]

    def monitor(now: int) -> None:
        nonlocal line2_ns
        q = robots.q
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
                log.event(now, "line2", "robot 1 crossed line 2: gain degradation starts")
        if s1 >= course.finish_station:
            end.append(("success", "robot 1 crossed the finish line", now))
        elif now >= limit_ns:
            end.append(("timeout", f"over the {setup.time_limit:g} s limit", now))
        elif abort is not None:
            verdict = abort()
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

    plant_task: Callable[[int], object] = robots.advance
    mocap_task: Callable[[int], object] = mocap.capture
    device_task, cue_task = device, cue
    extra: list[Rate] = []
    if log is not None:
        plant_dt_ns = round(1e9 / profile.plant_rate_hz)
        instants = [0]

        def plant_task(now: int) -> None:
            robots.advance(now)
            log.signal("/sim/truth", now + plant_dt_ns, robots.pose())

        def mocap_task(now: int) -> None:
            for f in mocap.capture(now):
                log.signal(
                    "/mocap/frame", f.t_ns, (float(f.robot), f.x, f.y, f.yaw, float(f.valid))
                )

        def device_task(now: int) -> None:
            device(now)
            x, y = master.read(now)
            hx, hy = person.hand_force_last
            log.signal("/master", now, (x, y, master.fx, master.fy, hx, hy))

        def cue_task(now: int) -> None:
            cue(now)
            x, y = master.read(now)
            log.signal("/cue", now, (ef[0], ef[1], x, y, 1.0 if visual else 0.0))

        def tf_task(now: int) -> None:
            log.json(TF_TOPIC, now, frame_transforms(now, robots.pose()))

        def timing_task(now: int) -> None:
            log.signal("/timing", now, (float(instants[0]), 0.0, 0.0, 0.0, 0.0, 1.0))

        extra = [Rate("tf", TF_RATE_HZ, tf_task)]
        if not wall_clock:
            extra.append(Rate("timing", 1, timing_task))
        log.json(SCENE_TOPIC, 0, scene_update(course, radius))
        log.event(
            0, "start", f"{setup.condition} seed {setup.seed} participant {setup.participant}"
        )
    tasks = [
        Rate("plant", profile.plant_rate_hz, plant_task),
        Rate("mocap", profile.mocap.rate_hz, mocap_task),
    ]
    if replay is None:  # the participant's side: the recorded master positions replace it
        tasks += [
            Rate("device", 1000, device_task),
            Rate("vision", camera.rate_hz, vision),
            Rate("cue", 10, cue_task),
        ]
    tasks += [Rate("controller", round(1.0 / cfg.dt), control), Rate("monitor", 100, monitor)]
    schedule = Schedule(tasks + extra)
    if timings is not None:
        schedule, spent = schedule.timed()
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

            run_wall_clock(schedule, setup.time_limit + 1.0, on_second=each_second)
        else:
            schedule.run()
    except KeyboardInterrupt:
        end.append(("abort", "interrupted", int(rows[-len(SIGNALS)] * 1e9) if rows else 0))
    finally:
        if gc_was_enabled:
            gc.enable()
    robots.stop(0)
    if timings is not None:
        timings.update(spent)
    if not end and replay_end[0]:
        end.append(("abort", "replay: recorded inputs ended", int(rows[-len(SIGNALS)] * 1e9)))
    outcome, reason, end_ns = end[0]
    if log is not None:
        log.event(end_ns, outcome, reason)
    data = np.frombuffer(rows, dtype=np.float64).reshape(-1, len(SIGNALS)).copy()
    signals = {name: data[:, i] for i, name in enumerate(SIGNALS)}
    eL = grasp_distance_error(
        signals["x1_est"], signals["y1_est"], signals["x2_est"], signals["y2_est"], cfg.L
    )
    dn = np.hypot(signals["dx"], signals["dy"])
    metrics = trial_metrics(eL, signals["ev"], signals["ew"], dn)
    degraded = None
    line2_time = line2_ns * 1e-9 if line2_ns >= 0 else None
    if line2_time is not None:
        mask = signals["t"] >= line2_time
        degraded = trial_metrics(eL[mask], signals["ev"][mask], signals["ew"][mask], dn[mask])
    return TrialResult(
        outcome, reason, end_ns * 1e-9, line2_time, metrics, degraded, params, signals
    )
