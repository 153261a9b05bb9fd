"""The trial loop of :func:`study.trial.run_trial` on the simulated lab, compiled.

One function, :func:`run_compiled`, runs a whole trial with a synthetic participant: the plant,
the motion capture and the pose estimator, the Omega 3 and the hand on it, the camera and the
participant's decisions, the visual cue, the controller and the course monitor, at their rates
and in the Python loop's order at every instant. Each part follows its Python original
statement by statement (named beside it), so the arithmetic is the same; the controller step
and the control laws are compiled from their own source. The devices' random streams are the
same: the noise the simulated lab draws up front is handed in, and the participant's generator
itself is passed in and drawn from as the Python participant draws from it.

``tests/kernel/test_loop.py`` checks every recorded signal, the outcome and what the participant
lived against the Python loop, bit for bit, over conditions, seeds and participants.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import fields
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from controller import numeric
from controller.feedback import feasible_direction, haptic_cue, mismatch
from controller.gains import SymmetricGain, gain_schedule
from controller.step import ControllerState, step_core
from devices.sim.mocap import SimMocap
from devices.sim.participant import (
    FORCE_FELT,
    ParticipantParams,
    SyntheticParticipant,
    route_angle,
    route_place,
)
from devices.sim.robots import SimRobots
from study import logformat
from study.kernel.jit import compiled, shared
from study.logformat import TF_RATE_HZ, THINNED_NS

if TYPE_CHECKING:
    from study.logbulk import BulkLog
    from study.trial import TrialResult, TrialSetup

shared(gain_schedule, step_core, route_place, route_angle)

_NAMES = [f.name for f in fields(ParticipantParams)]
# Indices into the participant's parameter vector (compile-time constants).
REACTION_DELAY = _NAMES.index("reaction_delay")
PREFERRED_SPEED = _NAMES.index("preferred_speed")
NEAR_DISTANCE = _NAMES.index("near_distance")
FAR_DISTANCE = _NAMES.index("far_distance")
K_FAR = _NAMES.index("k_far")
K_NEAR = _NAMES.index("k_near")
K_INT = _NAMES.index("k_int")
BEND_SLOWDOWN = _NAMES.index("bend_slowdown")
MOTOR_NOISE = _NAMES.index("motor_noise")
HAND_STIFFNESS = _NAMES.index("hand_stiffness")
HAND_DAMPING = _NAMES.index("hand_damping")
HAPTIC_YIELD = _NAMES.index("haptic_yield")
VISUAL_COMPLIANCE = _NAMES.index("visual_compliance")
LAPSE_RATE = _NAMES.index("lapse_rate")
LAPSE_DURATION = _NAMES.index("lapse_duration")
CUE_THRESHOLD = _NAMES.index("cue_threshold")
FORCE_THRESHOLD = _NAMES.index("force_threshold")
CAUTION = _NAMES.index("caution")
DIFFICULTY_MEMORY = _NAMES.index("difficulty_memory")
STEER_TO_CUE = _NAMES.index("steer_to_cue")
HAND_DRIFT = _NAMES.index("hand_drift")
DRIFT_TIME = _NAMES.index("drift_time")
RESTRAINT = _NAMES.index("restraint")
SPEED_RISE = _NAMES.index("speed_rise")
CUE_EXPECTATION = _NAMES.index("cue_expectation")
DIFFICULTY_TOLERANCE = _NAMES.index("difficulty_tolerance")
SLIDING_POINTS = _NAMES.index("sliding_points")
VIEW_NOISE = _NAMES.index("view_noise")
ACTIVATION_TIME = _NAMES.index("activation_time")
SPEED_CORRECTION = _NAMES.index("speed_correction")
FELT_LINE = _NAMES.index("felt_line")
PREDICT_AHEAD = _NAMES.index("predict_ahead")

# Tasks, as bits of an instant's mask, in the Python loop's order (study.trial.run_trial; the
# last two only in a logged trial).
PLANT, MOCAP, DEVICE, VISION, CUE, CONTROL, MONITOR, TF, TIMING = 1, 2, 4, 8, 16, 32, 64, 128, 256

# How a trial ended (the codes run_compiled returns).
END_NONE, END_COLLISION, END_SUCCESS, END_TIMEOUT = 0, 1, 2, 3

#: Columns of the recorded rows (study.trial.SIGNALS).
N_SIGNALS = 33

# Recording: the rows of each lg_ array run_compiled fills, counted in lg_n[LG_...]: /sim/truth
# (emitted ns, 6 true poses), /mocap/frame (ns, the row of study.logformat.mocap_row), /master
# (ns, xh, yh, fx, fy, hand fx, hand fy), /cue (ns, efx, efy, xh, yh), /tf (ns, 6 true poses),
# /timing (ns). lg_aux has a row per controller row (ns, efx, efy, tau_x, tau_y).
LG_TRUTH, LG_MOCAP, LG_MASTER, LG_CUE, LG_TF, LG_TIMING = 0, 1, 2, 3, 4, 5

TWO_PI = 2.0 * math.pi


@compiled
def controller_step_compiled(
    q: Any, phi2_rate: float, xh: float, yh: float, lam: Any, feedforward: bool, kh: float,
    L: float, dt: float, eps: float, eta1: float, eta2: float, grasp: Any, force_limit: float,
    max_turn_rate: float, rate_filter: float, centring: float, stiffening: float,
    stiffening_length: float, state: Any,
) -> Any:  # fmt: skip
    """:func:`controller.step.step_core`, compiled (what the loop runs; for the tests)."""
    return step_core(
        q, phi2_rate, xh, yh, lam, feedforward, kh, L, dt, eps, eta1, eta2, grasp, force_limit,
        max_turn_rate, rate_filter, centring, stiffening, stiffening_length, state,
    )  # fmt: skip


@compiled
def _felt_line(felt_x: float, felt_y: float, least: float) -> tuple[bool, float, float]:
    """SyntheticParticipant._felt_line: (found, the feasible direction across the force felt)
    if the force is beyond ``least`` N."""
    ff = numeric.hypot(felt_x, felt_y)
    if ff > least:
        return True, felt_y / ff, -felt_x / ff
    return False, 0.0, 0.0


@compiled
def _f32(x: float) -> float:
    """``x`` rounded to float32 and back (study.logformat.as_float32, one value). (numba's
    ``float()`` of a float32 stays a float32, and math.cos of it would be cosf.)"""
    return np.float64(np.float32(x))


@compiled
def _read(x: float, y: float, resolution: float, scale: float) -> tuple[float, float]:
    """SimMaster.read (quantised to the encoder's resolution) in the command space
    (ScaledMaster.read: ``scale`` times it)."""
    if resolution > 0:
        x = math.floor(x / resolution + 0.5) * resolution
        y = math.floor(y / resolution + 0.5) * resolution
    return scale * x, scale * y


@compiled
def _arc(pose: Any, v: float, w: float, dt: float) -> None:
    """devices.pose._arc."""
    half = 0.5 * w * dt
    sinc = 1.0 - half * half / 6.0 if -1e-4 < half < 1e-4 else math.sin(half) / half
    chord = v * dt * sinc
    mid = pose[2] + half
    pose[0] += chord * math.cos(mid)
    pose[1] += chord * math.sin(mid)
    pose[2] += w * dt


# --- the pose estimator (devices.pose.PoseEstimator), two tracks in arrays -------------------
# Per robot r (0, 1): t[r] ns of the last frame (-1 none); x, v, vf (3 each); missing_since;
# cmd (v, w), has_cmd, cmd_t; prev (v, w), has_prev; dr (3), dr_t (-1: not reckoning).


@compiled
def _est_command(
    now: int, u: Any, cmd: Any, has_cmd: Any, cmd_t: Any, prev: Any, has_prev: Any, dr: Any,
    dr_t: Any,
) -> None:  # fmt: skip
    """PoseEstimator.command (dead reckoning on)."""
    for r in range(2):
        v = u[2 * r]
        w = u[2 * r + 1]
        if dr_t[r] >= 0 and has_cmd[r] and now > dr_t[r]:
            _arc(dr[r], cmd[r, 0], cmd[r, 1], (now - dr_t[r]) * 1e-9)
            dr_t[r] = now
        prev[r, 0] = cmd[r, 0]
        prev[r, 1] = cmd[r, 1]
        has_prev[r] = has_cmd[r]
        cmd[r, 0] = v
        cmd[r, 1] = w
        has_cmd[r] = True
        cmd_t[r] = now


@compiled
def _est_update(
    r: int, t_ns: int, fx: float, fy: float, fyaw: float, valid: bool, tt: Any, x: Any, v: Any,
    vf: Any, missing: Any, cmd: Any, has_cmd: Any, cmd_t: Any, prev: Any, has_prev: Any,
    dr: Any, dr_t: Any, alpha: float, beta: float, cutoff: float, gain_cache: Any,
) -> None:  # fmt: skip
    """PoseEstimator.update (dead reckoning on); gain_cache = [gain_dt, gain]."""
    if not valid:
        if tt[r] >= 0 and missing[r] < 0:
            missing[r] = t_ns
            if has_cmd[r]:
                dr[r, 0] = x[r, 0]
                dr[r, 1] = x[r, 1]
                dr[r, 2] = x[r, 2]
                dr_t[r] = tt[r]
                if has_prev[r] and cmd_t[r] > tt[r]:
                    _arc(dr[r], prev[r, 0], prev[r, 1], (cmd_t[r] - tt[r]) * 1e-9)
                    dr_t[r] = cmd_t[r]
        return
    if dr_t[r] >= 0:
        # _reckoned(tr, t_ns)[2]
        p = dr[r].copy()
        _arc(p, cmd[r, 0], cmd[r, 1], max(0, t_ns - dr_t[r]) * 1e-9)
        near = p[2]
        yaw = near + (fyaw - near + math.pi) % TWO_PI - math.pi
        dr_t[r] = -1
        cv = cmd[r, 0]
        cw = cmd[r, 1]
        tt[r] = t_ns
        x[r, 0] = fx
        x[r, 1] = fy
        x[r, 2] = yaw
        missing[r] = -1
        v[r, 0] = cv * math.cos(yaw)
        v[r, 1] = cv * math.sin(yaw)
        v[r, 2] = cw
        vf[r, 0] = v[r, 0]
        vf[r, 1] = v[r, 1]
        vf[r, 2] = v[r, 2]
        return
    if tt[r] < 0:
        tt[r] = t_ns
        x[r, 0] = fx
        x[r, 1] = fy
        x[r, 2] = fyaw
        missing[r] = -1
        return
    dt = (t_ns - tt[r]) * 1e-9
    if dt <= 0.0:
        return
    if abs(dt - gain_cache[0]) > 1e-6:
        gain_cache[0] = dt
        gain_cache[1] = 1.0 - math.exp(-2.0 * math.pi * cutoff * dt)
    gain = gain_cache[1]
    pred = x[r, 0] + v[r, 0] * dt
    res = fx - pred
    x[r, 0] = pred + alpha * res
    v[r, 0] += beta * res / dt
    vf[r, 0] += gain * (v[r, 0] - vf[r, 0])
    pred = x[r, 1] + v[r, 1] * dt
    res = fy - pred
    x[r, 1] = pred + alpha * res
    v[r, 1] += beta * res / dt
    vf[r, 1] += gain * (v[r, 1] - vf[r, 1])
    pred = x[r, 2] + v[r, 2] * dt
    res = (fyaw - pred + math.pi) % TWO_PI - math.pi
    x[r, 2] = pred + alpha * res
    v[r, 2] += beta * res / dt
    vf[r, 2] += gain * (v[r, 2] - vf[r, 2])
    tt[r] = t_ns
    missing[r] = -1


@compiled
def _est_pose(
    r: int, now: int, tt: Any, x: Any, vf: Any, cmd: Any, has_cmd: Any, dr: Any, dr_t: Any
) -> tuple[float, float, float]:
    """PoseEstimator._reckoned / the extrapolation of configuration()."""
    if dr_t[r] >= 0 and has_cmd[r]:
        p = dr[r].copy()
        _arc(p, cmd[r, 0], cmd[r, 1], max(0, now - dr_t[r]) * 1e-9)
        return p[0], p[1], p[2]
    dt = (now - tt[r]) * 1e-9 if tt[r] >= 0 else 0.0
    return x[r, 0] + vf[r, 0] * dt, x[r, 1] + vf[r, 1] * dt, x[r, 2] + vf[r, 2] * dt


# --- the course (study.course.Course), pieces as rows ----------------------------------------
# piece row: s0, length, x0, y0, heading0, turn, radius, cx, cy


@compiled
def _piece(pc: Any, i: int) -> tuple[float, float, float, float, float, float, float]:
    """Piece i's start pose, turn, radius and centre (x0, y0, heading0, turn, radius, cx, cy)."""
    return pc[i, 2], pc[i, 3], pc[i, 4], pc[i, 5], pc[i, 6], pc[i, 7], pc[i, 8]


@compiled
def _project(pc: Any, i: int, x: float, y: float) -> tuple[float, float]:
    """Piece.project."""
    x0, y0, h0, turn, radius, cx, cy = _piece(pc, i)
    if radius == 0.0:
        c = math.cos(h0)
        s = math.sin(h0)
        dx = x - x0
        dy = y - y0
        return dx * c + dy * s, dy * c - dx * s
    sign = 1.0 if turn > 0 else -1.0
    dx = x - cx
    dy = y - cy
    rr = numeric.hypot(dx, dy)
    start = h0 - sign * math.pi / 2
    swept = sign * (math.atan2(dy, dx) - start)
    swept = (swept + math.pi) % (2 * math.pi) - math.pi
    if swept < -0.5 * (2 * math.pi - abs(turn)):
        swept += 2 * math.pi
    return swept * radius, sign * (radius - rr)


@compiled
def _piece_pose(pc: Any, i: int, ds: float) -> tuple[float, float, float]:
    """Piece.pose_at."""
    x0, y0, h0, turn, radius, cx, cy = _piece(pc, i)
    if radius == 0.0:
        c = math.cos(h0)
        s = math.sin(h0)
        return x0 + ds * c, y0 + ds * s, h0
    sign = 1.0 if turn > 0 else -1.0
    heading = h0 + sign * ds / radius
    ang = heading - sign * math.pi / 2
    return cx + radius * math.cos(ang), cy + radius * math.sin(ang), heading


@compiled
def _locate(pc: Any, x: float, y: float, near: int) -> tuple[float, float, int]:
    """Course._locate."""
    last = pc.shape[0] - 1
    if near >= 0:
        for i in (near, near + 1, near - 1):
            if 0 <= i <= last:
                t, lat = _project(pc, i, x, y)
                if (t >= 0.0 or i == 0) and (t <= pc[i, 1] or i == last):
                    return pc[i, 0] + t, lat, i
    best_lat = math.inf
    best_s = 0.0
    best_i = -1
    for i in range(last + 1):
        t, lat = _project(pc, i, x, y)
        if (t < 0.0 and i > 0) or (t > pc[i, 1] and i < last):
            continue
        if abs(lat) < abs(best_lat):
            best_lat = lat
            best_s = pc[i, 0] + t
            best_i = i
    if best_i >= 0:
        return best_s, best_lat, best_i
    dmin = math.inf
    for i in range(last + 1):
        for t in (0.0, pc[i, 1]):
            px, py, _ = _piece_pose(pc, i, t)
            d = numeric.hypot(x - px, y - py)
            if d < dmin:
                dmin = d
                best_s = pc[i, 0] + t
                best_lat = d
                best_i = i
    return best_s, best_lat, best_i


@compiled
def _piece_index(pc: Any, station: float) -> int:
    """Course.piece_index."""
    for i in range(pc.shape[0]):
        if station <= pc[i, 0] + pc[i, 1]:
            return i
    return int(pc.shape[0] - 1)


@compiled
def _obstacle_distance(verts: Any, a: int, b: int, x: float, y: float) -> float:
    """Obstacle.distance over vertices verts[a:b]."""
    inside = True
    best = math.inf
    n = b - a
    for i in range(n):
        ax = verts[a + i, 0]
        ay = verts[a + i, 1]
        bx = verts[a + (i + 1) % n, 0]
        by = verts[a + (i + 1) % n, 1]
        ex = bx - ax
        ey = by - ay
        px = x - ax
        py = y - ay
        if ex * py - ey * px < 0.0:
            inside = False
        t = (px * ex + py * ey) / (ex * ex + ey * ey)
        t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
        best = min(best, numeric.hypot(px - t * ex, py - t * ey))
    return 0.0 if inside else best


@compiled
def _circle_hit(
    pc: Any, width: float, length: float, boxes: Any, starts: Any, verts: Any, x: float,
    y: float, radius: float, near: int,
) -> int:  # fmt: skip
    """Course.circle_hit: -1 nothing, 0 the wall, 1 + k obstacle k."""
    station, lat, _ = _locate(pc, x, y, near)
    half = 0.5 * width
    if abs(lat) > half and near >= 0:
        station, lat, _ = _locate(pc, x, y, -1)
    if abs(lat) + radius > half or station - radius < 0.0 or station + radius > length:
        return 0
    for k in range(boxes.shape[0]):
        xmin, ymin, xmax, ymax = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3]
        if x + radius < xmin or x - radius > xmax or y + radius < ymin or y - radius > ymax:
            continue
        if _obstacle_distance(verts, starts[k], starts[k + 1], x, y) < radius:
            return 1 + k
    return -1


@compiled
def run_compiled(  # the whole loop in one function, as the Python one
    pattern_ns: Any, pattern_mask: Any, cycle_ns: int, limit_ns: int,
    # plant (devices.sim.robots.SimRobots)
    q0: Any, plant_dt: float, lag: float, radio_ns: int, wheel: Any, pwm_step: float,
    slip: Any, has_slip: bool, offset: Any, has_offset: bool, onset: float,
    # motion capture (devices.sim.mocap.SimMocap) and the estimator
    noise: Any, drop1: Any, drop2: Any, mocap_ns: int, alpha: float, beta: float,
    cutoff: float,
    # master (devices.sim.master.SimMaster) in the command space (ScaledMaster)
    mprof: Any, scale: float,
    # participant (devices.sim.participant.SyntheticParticipant)
    pp: Any, route: Any, spacing: float, peta1: float, peta2: float, half_fov: float,
    haptic: bool, visual: bool, rng: Any, reach: float, delay_ns: int, lapse_ns: int,
    # controller (study.trial.run_trial)
    ctrl: Any, grasp: SymmetricGain, high: SymmetricGain, low: SymmetricGain, window: float,
    window_ns: int, degrade: bool, kh: float,
    # course monitor
    pc: Any, width: float, length: float, boxes: Any, starts: Any, verts: Any,
    footprint: Any, start_piece: int, line2_station: float, finish_station: float,
    # outputs
    rows: Any, marks_t: Any, marks_f: Any, lapses: Any, out_i: Any, out_f: Any,
    # the log (when ``logging``; see Recording)
    logging: bool, plant_ns: int, lg_truth: Any, lg_mocap: Any, lg_master: Any, lg_cue: Any,
    lg_aux: Any, lg_tf: Any, lg_timing: Any, lg_n: Any,
) -> int:  # fmt: skip
    """One whole trial; returns the number of recorded rows. ``out_i`` receives (end code,
    end ns, line2 ns, what hit (-1, 0 robot 1, 1 robot 2, 2 object), what was hit (as
    _circle_hit), marks, lapses, acts); ``out_f`` (felt_sq, hand_sq). When ``logging``, the
    ``lg_`` arrays receive what the Python loop logs (their rows counted in ``lg_n``)."""
    L, dt, eps, eta1, eta2, force_limit, max_turn, rate_filter, centring = (
        ctrl[0],
        ctrl[1],
        ctrl[2],
        ctrl[3],
        ctrl[4],
        ctrl[5],
        ctrl[6],
        ctrl[7],
        ctrl[8],
    )
    stiffening, stiffening_length = ctrl[9], ctrl[10]
    # plant
    q = q0.copy()
    wheels = np.zeros(4)
    target = np.zeros(4)
    # Ring buffers for what is in flight, each larger than its latency can fill (a Python deque
    # in the original): commands to the wheels, motion-capture frames, the hand's targets.
    pcap = radio_ns // 2_000_000 + 64
    fcap = 2 * (mocap_ns // 4_000_000) + 64
    qcap = delay_ns // 33_000_000 + 64
    pend = np.zeros((pcap, 5))  # (due ns, four wheel targets)
    p_head = 0
    p_tail = 0
    k_slip = 0
    w_r, w_half, w_lim = wheel[0], wheel[1], wheel[2]
    rad = 0.5 * w_r
    turn_k = w_r / (2.0 * w_half)
    # mocap
    n_noise = noise.shape[0]
    k_mocap = 0
    frames = np.zeros((fcap, 6))  # (robot, t, x, y, yaw, valid)
    f_head = 0
    f_tail = 0
    # estimator
    tt = np.full(2, -1, dtype=np.int64)
    ex = np.zeros((2, 3))
    ev_ = np.zeros((2, 3))
    evf = np.zeros((2, 3))
    missing = np.full(2, -1, dtype=np.int64)
    cmd = np.zeros((2, 2))
    has_cmd = np.zeros(2, dtype=np.bool_)
    cmd_t = np.full(2, -1, dtype=np.int64)
    prev = np.zeros((2, 2))
    has_prev = np.zeros(2, dtype=np.bool_)
    dr = np.zeros((2, 3))
    dr_t = np.full(2, -1, dtype=np.int64)
    gain_cache = np.array([-1.0, 0.0])
    # master
    m_mass, m_damp, m_ws, m_wall, m_res, m_flim, m_dt = (
        mprof[0],
        mprof[1],
        mprof[2],
        mprof[3],
        mprof[4],
        mprof[5],
        mprof[6],
    )
    mx = my = mvx = mvy = mfx = mfy = 0.0
    # participant
    p_index = 0
    p_wd = 0.0
    th_near = th_far = 0.0
    primed = False
    last_ns = 0
    queue = np.zeros((qcap, 3))  # (due ns, tx, ty)
    q_head = 0
    q_tail = 0
    tgt_x = tgt_y = 0.0
    pull_x = pull_y = 0.0  # SyntheticParticipant._pull
    act_tau = pp[ACTIVATION_TIME]
    activation = 1.0 - math.exp(-m_dt / act_tau) if act_tau > 0.0 else 1.0
    has_cue = False
    cue_x = cue_y = 0.0
    felt_x = felt_y = 0.0
    drift_x = drift_y = 0.0
    p_speed = 0.0
    difficulty = 0.0
    last_heading = math.nan
    lapse_until = 0
    lapse_p = pp[LAPSE_RATE] / 60.0
    n_lapses = 0
    felt_sq = hand_sq = 0.0
    acts = 0
    n_marks = 0
    n_route = route.shape[0]
    window_pts = int(1.5 / spacing)
    # controller
    state = ControllerState(0.0, 0.0, 0.0, False, 0.0, 0.0)  # (numba fills no defaults)
    ready = False
    a_est = 0.0
    ef0, ef1 = 0.0, 1.0
    line2_ns = -1
    n_rows = 0
    # monitor
    hint0 = hint1 = start_piece
    fr, fhl, fhw = footprint[0], footprint[1], footprint[2]

    end = END_NONE
    end_ns = 0
    start_ns = 0
    while True:
        for j in range(pattern_ns.shape[0]):
            now = start_ns + pattern_ns[j]
            mask = pattern_mask[j]
            if mask & PLANT:  # SimRobots.advance
                while p_head != p_tail and pend[p_head, 0] <= now:
                    for i in range(4):
                        target[i] = pend[p_head, 1 + i]
                    p_head = (p_head + 1) % pcap
                for i in range(4):
                    wheels[i] += lag * (target[i] - wheels[i])
                l1, r1, l2, r2 = wheels[0], wheels[1], wheels[2], wheels[3]
                if has_slip and k_slip < slip.shape[0]:
                    l1, r1, l2, r2 = (
                        l1 * slip[k_slip, 0], r1 * slip[k_slip, 1], l2 * slip[k_slip, 2],
                        r2 * slip[k_slip, 3],
                    )  # fmt: skip
                if has_offset and k_slip < offset.shape[0]:  # the servos' errors, faded near 0
                    l1 += offset[k_slip, 0] * min(1.0, abs(wheels[0]) / onset)
                    r1 += offset[k_slip, 1] * min(1.0, abs(wheels[1]) / onset)
                    l2 += offset[k_slip, 2] * min(1.0, abs(wheels[2]) / onset)
                    r2 += offset[k_slip, 3] * min(1.0, abs(wheels[3]) / onset)
                k_slip += 1
                v = rad * (l1 + r1)
                rate = turn_k * (r1 - l1)
                half = 0.5 * rate * plant_dt
                sinc = 1.0 - half * half / 6.0 if -1e-4 < half < 1e-4 else math.sin(half) / half
                chord = v * plant_dt * sinc
                mid = q[2] + half
                q[0] += chord * math.cos(mid)
                q[1] += chord * math.sin(mid)
                q[2] += rate * plant_dt
                v = rad * (l2 + r2)
                rate = turn_k * (r2 - l2)
                half = 0.5 * rate * plant_dt
                sinc = 1.0 - half * half / 6.0 if -1e-4 < half < 1e-4 else math.sin(half) / half
                chord = v * plant_dt * sinc
                mid = q[5] + half
                q[3] += chord * math.cos(mid)
                q[4] += chord * math.sin(mid)
                q[5] += rate * plant_dt
                if logging and (now + plant_ns) % THINNED_NS == 0:  # lab.tasks' plant()
                    r = lg_truth[lg_n[LG_TRUTH]]
                    r[0] = now
                    for i in range(6):
                        r[1 + i] = q[i]
                    lg_n[LG_TRUTH] += 1
            if mask & MOCAP:  # SimMocap.capture
                k = k_mocap if k_mocap < n_noise else n_noise - 1
                k_mocap += 1
                yaw1 = (q[2] + noise[k, 2] + math.pi) % (2 * math.pi) - math.pi
                yaw2 = (q[5] + noise[k, 5] + math.pi) % (2 * math.pi) - math.pi
                frames[f_tail, 0] = 1.0
                frames[f_tail, 1] = now
                frames[f_tail, 2] = q[0] + noise[k, 0]
                frames[f_tail, 3] = q[1] + noise[k, 1]
                frames[f_tail, 4] = yaw1
                frames[f_tail, 5] = 0.0 if drop1[k] else 1.0
                f_tail = (f_tail + 1) % fcap
                frames[f_tail, 0] = 2.0
                frames[f_tail, 1] = now
                frames[f_tail, 2] = q[3] + noise[k, 3]
                frames[f_tail, 3] = q[4] + noise[k, 4]
                frames[f_tail, 4] = yaw2
                frames[f_tail, 5] = 0.0 if drop2[k] else 1.0
                f_tail = (f_tail + 1) % fcap
                if logging:  # lab.tasks' capture(): study.logformat.mocap_row
                    r = lg_mocap[lg_n[LG_MOCAP]]
                    r[0] = now
                    r[1], r[2], r[3] = q[0] + noise[k, 0], q[1] + noise[k, 1], yaw1
                    r[4], r[5], r[6] = q[3] + noise[k, 3], q[4] + noise[k, 4], yaw2
                    r[7] = 0.0 if drop1[k] else 1.0
                    r[8] = 0.0 if drop2[k] else 1.0
                    lg_n[LG_MOCAP] += 1
            if mask & DEVICE:  # run_trial's device(): the haptic cue, then the hand
                if kh > 0.0:
                    rx, ry = _read(mx, my, m_res, scale)
                    d1, d2 = mismatch(rx, ry, ef0, ef1)
                    f1, f2 = haptic_cue(d1, d2, kh, m_flim)
                    if f1 * f1 + f2 * f2 > m_flim * m_flim:  # SimMaster.apply_force
                        nn = numeric.hypot(f1, f2)
                        f1, f2 = f1 * m_flim / nn, f2 * m_flim / nn
                    mfx, mfy = f1, f2
                # SyntheticParticipant.act
                while q_head != q_tail and queue[q_head, 0] <= now:
                    tgt_x = queue[q_head, 1]
                    tgt_y = queue[q_head, 2]
                    q_head = (q_head + 1) % qcap
                felt_x, felt_y = mfx, mfy
                hx, hy = tgt_x, tgt_y
                if activation < 1.0:
                    pull_x += activation * (tgt_x - pull_x)
                    pull_y += activation * (tgt_y - pull_y)
                    hx, hy = pull_x, pull_y
                hfx = pp[HAND_STIFFNESS] * (hx - mx) - pp[HAND_DAMPING] * mvx
                hfy = pp[HAND_STIFFNESS] * (hy - my) - pp[HAND_DAMPING] * mvy
                felt_sq += felt_x * felt_x + felt_y * felt_y
                hand_sq += hfx * hfx + hfy * hfy
                acts += 1
                # SimMaster.advance
                fx = hfx + mfx - m_damp * mvx
                fy = hfy + mfy - m_damp * mvy
                rr = numeric.hypot(mx, my)
                if rr > m_ws:
                    kk = m_wall * (rr - m_ws) / rr
                    fx -= kk * mx
                    fy -= kk * my
                mvx += fx / m_mass * m_dt
                mvy += fy / m_mass * m_dt
                mx += mvx * m_dt
                my += mvy * m_dt
                if logging and now % THINNED_NS == 0:  # run_trial's logged device_task()
                    r = lg_master[lg_n[LG_MASTER]]
                    r[0] = now
                    r[1], r[2] = _read(mx, my, m_res, scale)
                    r[3], r[4], r[5], r[6] = mfx, mfy, hfx, hfy
                    lg_n[LG_MASTER] += 1
            if mask & VISION:  # SyntheticParticipant.see(now, camera frame)
                marks_t[n_marks] = now
                marks_f[n_marks, 0] = felt_sq
                marks_f[n_marks, 1] = hand_sq
                marks_f[n_marks, 2] = acts
                n_marks += 1
                skip = False
                if now < lapse_until:
                    skip = True
                else:
                    chance = lapse_p * (now - max(last_ns, lapse_until)) * 1e-9
                    if lapse_p > 0.0 and primed and rng.random() < chance:
                        lapse_until = now + lapse_ns
                        lapses[n_lapses] = now
                        n_lapses += 1
                        last_ns = now
                        skip = True
                if not skip:
                    cx_, cy_, heading = q[3], q[4], q[5]
                    # _ahead
                    best = p_index
                    best_d = math.inf
                    for i in range(p_index, min(n_route, p_index + window_pts)):
                        dd = (route[i, 0] - cx_) ** 2 + (route[i, 1] - cy_) ** 2
                        if dd < best_d:
                            best = i
                            best_d = dd
                    p_index = best
                    if pp[SLIDING_POINTS]:  # SyntheticParticipant.see
                        here = route_place(route, best, cx_, cy_)
                        ahead_near = pp[NEAR_DISTANCE] / spacing
                        ahead_far = pp[FAR_DISTANCE] / spacing
                    else:
                        here = float(best)
                        ahead_near = float(int(pp[NEAR_DISTANCE] / spacing))
                        ahead_far = float(int(pp[FAR_DISTANCE] / spacing))
                    near = route_angle(route, here + ahead_near, cx_, cy_, heading)
                    far = route_angle(route, here + ahead_far, cx_, cy_, heading)
                    if pp[VIEW_NOISE] > 0.0:
                        seen = rng.normal(0.0, pp[VIEW_NOISE], size=2)
                        near, far = near + seen[0], far + seen[1]
                    hf = half_fov
                    near = max(-hf, min(hf, near))
                    far = max(-hf, min(hf, far))
                    expected = 0.0  # read only by the prediction and the caution
                    if pp[PREDICT_AHEAD] > 0.0 or pp[CAUTION] > 0.0:
                        # SyntheticParticipant._expected_turn (and _known_line)
                        expected = mx
                        if pp[CUE_EXPECTATION] > 0.0:
                            known = False
                            lx = ly = 0.0
                            if visual and has_cue:
                                known, lx, ly = True, cue_x, cue_y
                            elif haptic:
                                least = pp[FELT_LINE] if pp[FELT_LINE] > 0.0 else FORCE_FELT
                                known, lx, ly = _felt_line(felt_x, felt_y, least)
                            if known:
                                along = lx * mx + ly * my
                                expected += pp[CUE_EXPECTATION] * (along * lx - mx)
                    if pp[PREDICT_AHEAD] > 0.0:
                        ahead = pp[PREDICT_AHEAD] * peta2 * expected
                        near, far = near - ahead, far - ahead
                    vdt = (now - last_ns) * 1e-9 if primed else 0.0
                    if primed:
                        p_wd += pp[K_FAR] * (far - th_far) + pp[K_NEAR] * (near - th_near)
                        p_wd += pp[K_INT] * near * vdt
                    th_near, th_far = near, far
                    primed = True
                    last_ns = now
                    turned = (heading - last_heading + math.pi) % (2.0 * math.pi) - math.pi
                    seen_rate = turned / vdt if vdt > 0 else 0.0
                    last_heading = heading
                    if pp[RESTRAINT] > 0.0 and math.isfinite(seen_rate):
                        excess = p_wd - seen_rate
                        if excess * p_wd > 0.0:
                            p_wd -= min(1.0, pp[RESTRAINT] * vdt) * excess
                    speed = pp[PREFERRED_SPEED] * (1.0 - pp[BEND_SLOWDOWN] * abs(far) / hf)
                    if pp[CAUTION] > 0.0:
                        surprise = (
                            abs(peta2 * expected - seen_rate) if math.isfinite(seen_rate) else 0.0
                        )
                        kd = min(1.0, vdt / pp[DIFFICULTY_MEMORY]) if vdt > 0 else 0.0
                        difficulty += kd * (surprise - difficulty)
                        speed /= 1.0 + pp[CAUTION] * max(0.0, difficulty - pp[DIFFICULTY_TOLERANCE])
                    if pp[SPEED_RISE] > 0.0:
                        speed = min(speed, p_speed + pp[SPEED_RISE] * vdt)
                    if best >= n_route - 2:
                        speed = 0.0
                    p_speed = speed
                    xh = p_wd / peta2
                    yh = speed / peta1
                    # the line it sees, or the line across the force it feels (felt_line)
                    seen_line = False
                    lx = ly = 0.0
                    if visual:
                        if has_cue:
                            seen_line, lx, ly = True, cue_x, cue_y
                    elif haptic and pp[FELT_LINE] > 0.0:
                        seen_line, lx, ly = _felt_line(felt_x, felt_y, pp[FELT_LINE])
                    if seen_line:
                        dx, dy = mismatch(xh, yh, lx, ly)
                        if dx * dx + dy * dy > pp[CUE_THRESHOLD] * pp[CUE_THRESHOLD]:
                            c = min(1.0, pp[VISUAL_COMPLIANCE] * vdt)
                            if pp[STEER_TO_CUE]:
                                if abs(ly) > 1e-6:
                                    xh += c * (yh * lx / ly - xh)
                            else:
                                xh, yh = xh - c * dx, yh - c * dy
                    felt = felt_x * felt_x + felt_y * felt_y
                    if haptic and felt > pp[FORCE_THRESHOLD] * pp[FORCE_THRESHOLD]:
                        ky = pp[HAPTIC_YIELD] / pp[HAND_STIFFNESS]
                        xh, yh = xh + ky * felt_x, yh + ky * felt_y
                    rr = numeric.hypot(xh, yh)
                    if rr > reach:
                        xh, yh = xh * reach / rr, yh * reach / rr
                    p_wd = xh * peta2
                    nz = rng.normal(0.0, pp[MOTOR_NOISE], size=2)
                    tx, ty = xh + float(nz[0]), yh + float(nz[1])
                    if pp[HAND_DRIFT] > 0.0 and vdt > 0.0:
                        ad = min(1.0, vdt / pp[DRIFT_TIME])
                        kick = rng.normal(0.0, pp[HAND_DRIFT] * math.sqrt(2.0 * ad), size=2)
                        shown = min(1.0, pp[VISUAL_COMPLIANCE] * vdt) if visual else 0.0
                        keep = max(0.0, 1.0 - ad - shown)
                        keep_y = max(
                            0.0, 1.0 - ad - max(shown, min(1.0, pp[SPEED_CORRECTION] * vdt))
                        )
                        drift_x, drift_y = drift_x * keep + kick[0], drift_y * keep_y + kick[1]
                        tx, ty = tx + drift_x, ty + drift_y
                    rr = numeric.hypot(tx, ty)
                    if rr > reach:
                        tx, ty = tx * reach / rr, ty * reach / rr
                    queue[q_tail, 0] = now + delay_ns
                    queue[q_tail, 1] = tx
                    queue[q_tail, 2] = ty
                    q_tail = (q_tail + 1) % qcap
            if mask & CUE and visual:  # run_trial's cue() -> SyntheticParticipant.cue
                cue_x, cue_y = feasible_direction(math.cos(a_est), math.sin(a_est), peta1, peta2, L)
                has_cue = True
            if logging and mask & CUE:  # run_trial's logged cue_task()
                r = lg_cue[lg_n[LG_CUE]]
                r[0] = now
                r[1], r[2] = ef0, ef1
                r[3], r[4] = _read(mx, my, m_res, scale)
                lg_n[LG_CUE] += 1
            if mask & CONTROL:  # run_trial's control()
                while f_head != f_tail and frames[f_head, 1] + mocap_ns <= now:
                    _est_update(
                        int(frames[f_head, 0]) - 1, int(frames[f_head, 1]), frames[f_head, 2],
                        frames[f_head, 3], frames[f_head, 4], frames[f_head, 5] > 0.5, tt, ex,
                        ev_, evf, missing, cmd, has_cmd, cmd_t, prev, has_prev, dr, dr_t,
                        alpha, beta, cutoff, gain_cache,
                    )  # fmt: skip
                    f_head = (f_head + 1) % fcap
                run = True
                if not ready:
                    if not (tt[0] >= 0 and tt[1] >= 0):
                        u0 = (0.0, 0.0, 0.0, 0.0)
                        _send(now, u0, pend, p_tail, radio_ns, w_r, w_half, w_lim, pwm_step)
                        p_tail = (p_tail + 1) % pcap
                        run = False
                    else:
                        ready = True
                if run:
                    a1 = _est_pose(0, now, tt, ex, evf, cmd, has_cmd, dr, dr_t)
                    a2 = _est_pose(1, now, tt, ex, evf, cmd, has_cmd, dr, dr_t)
                    rx, ry = _read(mx, my, m_res, scale)
                    qm = (
                        _f32(a1[0]), _f32(a1[1]), _f32(a1[2]), _f32(a2[0]), _f32(a2[1]),
                        _f32(a2[2]),
                    )  # fmt: skip
                    rate2 = _f32(evf[1, 2])
                    xh_c = _f32(rx)
                    yh_c = _f32(ry)
                    if not degrade or line2_ns < 0:
                        lam, ff = high, True
                    elif now - line2_ns >= window_ns:
                        lam, ff = low, False
                    else:
                        lam, ff = gain_schedule((now - line2_ns) * 1e-9, high, low, window)
                    out = step_core(
                        qm, rate2, xh_c, yh_c, lam, ff, kh, L, dt, eps, eta1, eta2, grasp,
                        force_limit, max_turn, rate_filter, centring, stiffening,
                        stiffening_length, state,
                    )  # fmt: skip
                    state = out.state
                    _send(now, out.u, pend, p_tail, radio_ns, w_r, w_half, w_lim, pwm_step)
                    p_tail = (p_tail + 1) % pcap
                    _est_command(now, out.u, cmd, has_cmd, cmd_t, prev, has_prev, dr, dr_t)
                    a_est = qm[2] - qm[5]
                    ef0, ef1 = out.ef
                    row = rows[n_rows]
                    row[0] = now * 1e-9
                    for i in range(6):
                        row[1 + i] = q[i]
                        row[7 + i] = qm[i]
                    row[13] = rate2
                    row[14] = xh_c
                    row[15] = yh_c
                    for i in range(4):
                        row[16 + i] = out.u[i]
                    row[20] = out.uL[0]
                    row[21] = out.uL[1]
                    row[22] = out.uC[0]
                    row[23] = out.uC[1]
                    row[24] = out.ev
                    row[25] = out.ew
                    row[26] = out.d[0]
                    row[27] = out.d[1]
                    row[28] = lam[0]
                    row[29] = lam[1]
                    row[30] = lam[2]
                    row[31] = 1.0 if ff else 0.0
                    row[32] = float(out.mode.value)
                    if logging:  # for /controller/detail
                        r = lg_aux[n_rows]
                        r[0] = now
                        r[1], r[2] = ef0, ef1
                        r[3], r[4] = out.tau_h
                    n_rows += 1
            if mask & MONITOR:  # run_trial's monitor()
                x1, y1, x2, y2 = q[0], q[1], q[3], q[4]
                cmx, cmy = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
                ddx, ddy = x1 - x2, y1 - y2
                nn = numeric.hypot(ddx, ddy)
                if nn == 0.0:
                    nn = 1.0
                ux, uy = ddx / nn * fhl, ddy / nn * fhl
                hit = -1
                what = -1
                for kf in range(5):
                    if kf == 0:
                        px, py, pr = x1, y1, fr
                    elif kf == 1:
                        px, py, pr = x2, y2, fr
                    elif kf == 2:
                        px, py, pr = cmx, cmy, fhw
                    elif kf == 3:
                        px, py, pr = cmx + ux, cmy + uy, fhw
                    else:
                        px, py, pr = cmx - ux, cmy - uy, fhw
                    hit = _circle_hit(
                        pc, width, length, boxes, starts, verts, px, py, pr,
                        hint0 if kf == 0 else hint1,
                    )  # fmt: skip
                    if hit >= 0:
                        what = kf if kf < 2 else 2
                        break
                if hit >= 0:
                    end = END_COLLISION
                    end_ns = now
                    out_i[3] = what
                    out_i[4] = hit
                else:
                    s1, _, _ = _locate(pc, q[0], q[1], hint0)
                    s2, _, _ = _locate(pc, q[3], q[4], hint1)
                    hint0 = _piece_index(pc, s1)
                    hint1 = _piece_index(pc, s2)
                    if line2_ns < 0 and s1 >= line2_station:
                        line2_ns = now
                    if s1 >= finish_station:
                        end = END_SUCCESS
                        end_ns = now
                    elif now >= limit_ns:
                        end = END_TIMEOUT
                        end_ns = now
                if end != END_NONE:
                    out_i[0] = end
                    out_i[1] = end_ns
                    out_i[2] = line2_ns
                    out_i[5] = n_marks
                    out_i[6] = n_lapses
                    out_i[7] = acts
                    out_f[0] = felt_sq
                    out_f[1] = hand_sq
                    return n_rows
            if logging and mask & TF:  # run_trial's tf_task(): the true poses
                r = lg_tf[lg_n[LG_TF]]
                r[0] = now
                for i in range(6):
                    r[1 + i] = q[i]
                lg_n[LG_TF] += 1
            if logging and mask & TIMING:  # run_trial's timing_task() (a virtual clock)
                lg_timing[lg_n[LG_TIMING]] = now
                lg_n[LG_TIMING] += 1
        start_ns += cycle_ns


@compiled
def _send(
    now: int, u: Any, pend: Any, p_tail: int, radio_ns: int, r: float, half: float, lim: float,
    step: float,
) -> None:  # fmt: skip
    """SimRobots.send (with a radio latency: queued for delivery)."""
    v1, w1, v2, w2 = u[0], u[1], u[2], u[3]
    tg = ((v1 - half * w1) / r, (v1 + half * w1) / r, (v2 - half * w2) / r, (v2 + half * w2) / r)
    pend[p_tail, 0] = now + radio_ns
    for i in range(4):
        w = tg[i]
        w = lim if w > lim else -lim if w < -lim else w
        if step:
            w = int((w + lim) / step + 0.5) * step - lim
        pend[p_tail, 1 + i] = w


@functools.cache
def _pattern(
    names: tuple[str, ...], hz: tuple[int, ...]
) -> tuple[NDArray[np.int64], NDArray[np.int64], int]:
    """The instants of one cycle of the Python loop's own Schedule over these rates (ns into the
    cycle), each one's tasks as a mask of bits in the order of ``names``, and the cycle (ns).
    (Built once per set of rates: a Schedule takes a twentieth of a second to lay out; the
    loop never writes them.)"""
    from study.scheduler import Rate, Schedule

    bit = {n: 1 << i for i, n in enumerate(names)}

    def tag(name: str) -> Callable[[int], object]:
        return lambda now: name

    sched = Schedule([Rate(n, h, tag(n)) for n, h in zip(names, hz, strict=True)])
    pattern_ns = np.array([sched.tick_ns(t) for t, _ in sched.pattern], dtype=np.int64)
    pattern_mask = np.array(
        [sum(bit[str(task(0))] for task in tasks) for _, tasks in sched.pattern], dtype=np.int64
    )
    return pattern_ns, pattern_mask, sched.cycle * 1_000_000_000 // sched.base_hz


def compiled_trial(setup: TrialSetup, log: BulkLog | None = None) -> TrialResult:
    """:func:`study.trial.run_trial` of ``setup`` on its simulated lab with its synthetic
    participant (no abort, no console), run by :func:`run_compiled`: the same
    :class:`study.trial.TrialResult`, bit for bit, and in ``log`` the same messages as the
    Python loop logs, in the same order."""
    from devices.pose import PoseFilterConfig
    from study.lab import simulated_lab
    from study.trial import _result, parse_condition

    haptic, visual = parse_condition(setup.condition)
    # the same devices and random draws as the Python loop's
    lab = simulated_lab(setup, lists=False)
    robots = cast(SimRobots, lab.drive)
    mocap = cast(SimMocap, lab.mocap)
    person = cast(SyntheticParticipant, lab.operator)
    course = setup.course
    master = person._master
    cfg = setup.controller
    profile = master.profile
    # The schedule's instants, from the Python loop's own Schedule over the same rates.
    names: tuple[str, ...] = (
        "plant", "mocap", "device", "vision", "cue", "controller", "monitor", "tf", "timing"
    )  # fmt: skip
    hz: tuple[int, ...] = (
        round(1.0 / robots.dt), mocap.rate_hz, 1000, lab.camera.rate_hz, 10,
        round(1.0 / cfg.dt), 100, TF_RATE_HZ, 1,
    )  # fmt: skip
    if log is None:  # the last two are the log's
        names, hz = names[:-2], hz[:-2]
    pattern_ns, pattern_mask, cycle_ns = _pattern(names, hz)
    slip = robots.slip if robots.slip is not None else np.ones((0, 4))
    offset = robots.offset if robots.offset is not None else np.zeros((0, 4))
    filt = PoseFilterConfig()
    a = filt.alpha
    pp = np.array([getattr(person.p, n) for n in _NAMES], dtype=np.float64)
    ctrl = np.array(
        [cfg.L, cfg.dt, cfg.bootstrap_eps, cfg.eta1, cfg.eta2, cfg.force_limit,
         cfg.max_turn_rate, cfg.rate_filter, cfg.centring_gain, cfg.grasp_stiffening,
         cfg.grasp_stiffening_length]
    )  # fmt: skip
    pieces = np.array(
        [[p.s0, p.length, p.x0, p.y0, p.heading0, p.turn, p.radius, p.cx, p.cy]
         for p in course.pieces]
    )  # fmt: skip
    boxes = np.array([ob.box for ob in course.obstacles]).reshape(-1, 4)
    verts = np.array([v for ob in course.obstacles for v in ob.vertices]).reshape(-1, 2)
    starts = np.cumsum([0] + [len(ob.vertices) for ob in course.obstacles]).astype(np.int64)
    limit_ns = int(setup.time_limit * 1e9)
    seconds = setup.time_limit + 1.0
    rows = np.zeros((int(seconds * hz[5]) + 16, N_SIGNALS))
    marks_t = np.zeros(int(seconds * hz[3]) + 16, dtype=np.int64)
    marks_f = np.zeros((marks_t.size, 3))
    lapses = np.zeros(marks_t.size, dtype=np.int64)
    out_i = np.zeros(8, dtype=np.int64)
    out_f = np.zeros(2)
    logging = log is not None

    def sized(per_second: float, width: int) -> NDArray[np.float64]:
        return np.zeros((int(seconds * per_second) + 16 if logging else 1, width))

    lg_truth, lg_master, lg_tf = sized(100, 7), sized(100, 7), sized(TF_RATE_HZ, 7)
    lg_mocap, lg_cue = sized(mocap.rate_hz, 9), sized(10, 5)
    lg_aux = np.zeros((len(rows) if logging else 1, 5))
    lg_timing = np.zeros(int(seconds) + 16 if logging else 1, dtype=np.int64)
    lg_n = np.zeros(6, dtype=np.int64)
    plant_ns = round(1e9 / hz[0])  # as the lab's logged plant task stamps /sim/truth
    n = run_compiled(
        pattern_ns, pattern_mask, cycle_ns, limit_ns,
        np.array(robots.q), robots.dt, robots._lag, robots._latency_ns,
        np.array(robots._wheel), robots._pwm_step, slip, robots.slip is not None,
        offset, robots.offset is not None, robots._onset,
        mocap.noise, mocap.drop1, mocap.drop2,
        mocap._latency_ns, a, a * a / (2.0 - a), filt.velocity_cutoff_hz,
        np.array([profile.mass, profile.damping, profile.workspace_radius,
                  profile.wall_stiffness, profile.resolution, master.force_limit, master.dt]),
        cfg.command_scale,
        pp, person.route, person._spacing, person.eta1, person.eta2,
        person.half_fov, haptic, visual, person._rng, person._reach, person._delay_ns,
        person._lapse_ns,
        ctrl, cfg.grasp_gain, setup.high_gain, setup.low_gain, setup.window,
        int(setup.window * 1e9), setup.degrade, setup.kh if haptic else 0.0,
        pieces, course.width, course.length, boxes, starts, verts,
        np.array([lab.footprint_radius, lab.object_half_length, lab.object_half_width]),
        course.piece_index(course.start_station), course.line2_station,
        course.finish_station,
        rows, marks_t, marks_f, lapses, out_i, out_f,
        logging, plant_ns, lg_truth, lg_mocap, lg_master, lg_cue, lg_aux, lg_tf, lg_timing, lg_n,
    )  # fmt: skip
    code, end_ns, line2_ns, what, hit, n_marks, n_lapses, acts = (int(v) for v in out_i)
    if code == END_COLLISION:
        thing = ("robot 1", "robot 2", "object")[what]
        obstacle = "wall" if hit == 0 else course.obstacles[hit - 1].name
        end = ("collision", f"{thing} hit {obstacle}", end_ns)
    elif code == END_SUCCESS:
        end = ("success", "robot 1 crossed the finish line", end_ns)
    else:
        end = ("timeout", f"over the {setup.time_limit:g} s limit", end_ns)
    # What the participant lived, for its experience(): as the Python participant keeps it.
    person._marks = [
        (int(t), float(f[0]), float(f[1]), int(f[2]))
        for t, f in zip(marks_t[:n_marks].tolist(), marks_f[:n_marks].tolist(), strict=True)
    ]
    person.lapses = lapses[:n_lapses].tolist()
    person._felt_sq, person._hand_sq, person._acts = float(out_f[0]), float(out_f[1]), acts
    if log is not None:
        counts = lg_n.tolist()
        _write_log(
            log, setup, lab, rows[:n], lg_aux[:n], lg_truth[: counts[LG_TRUTH]],
            lg_mocap[: counts[LG_MOCAP]], lg_master[: counts[LG_MASTER]],
            lg_cue[: counts[LG_CUE]], lg_tf[: counts[LG_TF]], lg_timing[: counts[LG_TIMING]],
            plant_ns, line2_ns, end, haptic, visual,
        )  # fmt: skip
    return _result(setup, rows[:n], end, line2_ns, lab.participant, person)


# Emission keys: the instant (ns) times 16 plus the place of the message within it, in the order
# the Python loop's tasks log at one instant (so the file's order is a streaming log's).
_R_TRUTH, _R_MOCAP, _R_MASTER, _R_CUE, _R_GAINS, _R_CTRL, _R_DETAIL, _R_LINE2, _R_TF, _R_TIMING = (
    range(10)
)


def _write_log(
    log: BulkLog, setup: TrialSetup, lab: Any, rows: NDArray[np.float64],
    aux: NDArray[np.float64], truth: NDArray[np.float64], frames: NDArray[np.float64],
    master: NDArray[np.float64], cue: NDArray[np.float64], tf: NDArray[np.float64],
    timing: NDArray[np.int64], plant_ns: int, line2_ns: int, end: tuple[str, str, int],
    haptic: bool, visual: bool,
) -> None:  # fmt: skip
    """What the Python loop logs (study.trial.run_trial with a log, study.lab's tasks), from the
    compiled loop's records."""
    from study.logformat import (
        CONTROLLER_INPUTS,
        CONTROLLER_OUTPUTS,
        SCENE_TOPIC,
        TF_TOPIC,
        frame_transforms_json,
        scene_update,
    )
    from study.trial import SIGNALS

    wall = log.start_ns
    log.json(SCENE_TOPIC, 0, scene_update(setup.course, lab.footprint_radius, wall), emit=-2)
    start = f"{setup.condition} seed {setup.seed} participant {setup.participant}"
    log.event(0, "start", start, emit=-1)

    def key(ns: NDArray[Any], place: int) -> NDArray[np.int64]:
        return np.asarray(ns, dtype=np.int64) * 16 + place

    t = truth[:, 0].astype(np.int64)
    log.signals("/sim/truth", key(t, _R_TRUTH), t + plant_ns, truth[:, 1:])
    t = frames[:, 0].astype(np.int64)
    log.signals("/mocap/frame", key(t, _R_MOCAP), t, frames[:, 1:])
    t = master[:, 0].astype(np.int64)
    log.signals("/master", key(t, _R_MASTER), t, master[:, 1:])
    t = cue[:, 0].astype(np.int64)
    shown = np.full((len(t), 1), 1.0 if visual else 0.0)
    log.signals("/cue", key(t, _R_CUE), t, np.hstack([cue[:, 1:], shown]))
    # the controller's channels, from its rows (columns: study.trial.SIGNALS) and aux
    col = {name: i for i, name in enumerate(SIGNALS)}

    def columns(*names: str) -> list[int]:
        return [col[n] for n in names]

    t = aux[:, 0].astype(np.int64)
    kh = setup.kh if haptic else 0.0
    gains = np.hstack(
        [rows[:, columns("lam11", "lam12", "lam22", "feedforward")], np.full((len(t), 1), kh)]
    )
    changed = np.ones(len(t), dtype=bool)  # logged at the first step and at each change
    changed[1:] = np.any(gains[1:] != gains[:-1], axis=1)
    log.signals("/controller/gains", key(t[changed], _R_GAINS), t[changed], gains[changed])
    inputs = [f"{n}_est" for n in CONTROLLER_INPUTS[:7]] + list(CONTROLLER_INPUTS[7:])
    step = rows[:, columns(*inputs, *CONTROLLER_OUTPUTS, "mode")]
    log.signals("/controller", key(t, _R_CTRL), t, step)
    thin = t % THINNED_NS == 0
    detail = np.hstack([rows[thin][:, columns("u1_l", "u2_l", "u1_c", "u2_c")], aux[thin, 1:5]])
    log.signals("/controller/detail", key(t[thin], _R_DETAIL), t[thin], detail)
    if line2_ns >= 0:
        detail_text = logformat.line2_detail(setup.degrade)
        log.event(line2_ns, "line2", detail_text, emit=line2_ns * 16 + _R_LINE2)
    for row in tf.tolist():
        ns = int(row[0])
        log.raw(TF_TOPIC, ns, frame_transforms_json(wall + ns, row[1:]), emit=ns * 16 + _R_TF)
    ones = np.zeros((len(timing), 6))
    ones[:, 5] = 1.0  # a virtual clock: no lateness
    log.signals("/timing", key(timing, _R_TIMING), timing, ones)
    log.event(end[2], end[0], end[1])
