"""A synthetic participant: a first-person-view driver with a hand on the master device.

Vision (30 Hz, the camera's rate): the two-point visual control model of steering (Salvucci and
Gray 2004). The driver looks along the camera robot's heading with the camera's limited field of
view, picks a near point and a far point on the route ahead, and changes its turning command as

    d wd / dt = k_far * d(theta_far)/dt + k_near * d(theta_near)/dt + k_int * theta_near

where theta are the points' visual angles (a far point outside the field of view is seen at its
edge), read with observation noise (``view_noise``; Kleinman, Baron and Levison 1970). The points
slide along the route with the driver (``sliding_points``; on the route's samples before, which
made them jump a sample at a time). The handle's sideways position commands the turning rate
(eq 15), so it plays the part of the steering-wheel angle of the original model. Speed: the
preferred speed, slowed when the far point swings off-centre (a bend ahead).

Action: what the driver decides reaches the hand after a reaction delay (McRuer's crossover model
puts the effective delay of human tracking near 0.2 s), with motor noise, through the muscles'
activation (a first-order lag, ``activation_time``), so the hand's pull moves smoothly between
the decisions it takes at the camera's rate. The hand holds the handle through an impedance
(stiffness, damping), so the device's haptic force moves it; in haptic conditions the driver
also yields to the force by a personal degree, and in visual conditions it moves its command
toward the feasible line it sees (10 Hz cue) by another (a driver with ``felt_line`` also toward
the line across the force it feels, in H/NV).

Styles (docs/calibration.md gives the sources): it corrects toward a cue only beyond a personal
threshold of mismatch seen or force felt (the seed's aggressive subjects), and answers the visual
cue by steering at the speed it drives; it slows for the difficulty it perceives beyond a
tolerance (the view turning other than it expects: the whole command, or only its feasible part
when a cue shows where the feasible set is; Fuller 2005, Engström et al. 2018, Summala 2007)
and speeds up gently (``speed_rise``); it lets go of turns the view does not follow (restraint,
an internal model of the robots); its hand drifts where it cannot see it (Wann and Ibrahim
1992) and stops at the workspace's edge. Every style's parameter defaults to the driver of before
(0), so logs of then re-run as they were. It works in the handle's metres.

Parameters are drawn per participant from a population file (:mod:`study.population`; the
built-in ``protocols/populations/default.toml``), documented in docs/simulated-lab.md.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.feedback import feasible_direction, mismatch
from devices.interfaces import CueState
from devices.sim.master import SimMaster

#: Logitech C170: 58 degrees diagonal, 4:3 picture, so 2 atan(tan(29 deg) * 4/5) = 47.8 degrees.
C170_HORIZONTAL_FOV = 2.0 * math.atan(math.tan(math.radians(29.0)) * 0.8)
#: N, the smallest force on the hand whose direction it reads
FORCE_FELT = 0.2


def route_place(route: Any, i: int, x: float, y: float) -> float:
    """Where ``(x, y)`` is along the route, in samples (fractional): its projection on the
    segment before or after sample ``i`` (the nearest), whichever is closer."""
    n = len(route)
    place = float(i)
    best = math.inf
    for j in (i - 1, i):
        if 0 <= j < n - 1:
            ax, ay = route[j][0], route[j][1]
            dx, dy = route[j + 1][0] - ax, route[j + 1][1] - ay
            l2 = dx * dx + dy * dy
            t = ((x - ax) * dx + (y - ay) * dy) / l2 if l2 > 0.0 else 0.0
            t = max(0.0, min(1.0, t))
            ex, ey = ax + t * dx - x, ay + t * dy - y
            d = ex * ex + ey * ey
            if d < best:
                best = d
                place = j + t
    return place


def route_angle(route: Any, place: float, x: float, y: float, heading: float) -> float:
    """The visual angle (rad, wrapped to +-pi) from ``(x, y)`` looking along ``heading`` of the
    route's point at ``place`` samples (fractional: between two samples, on the segment joining
    them; a whole number: that sample itself; past the end, the last sample)."""
    n = len(route)
    k = min(int(place), n - 1)
    rx, ry = route[k][0], route[k][1]
    f = place - k
    if f > 0.0 and k < n - 1:
        rx += f * (route[k + 1][0] - rx)
        ry += f * (route[k + 1][1] - ry)
    a = math.atan2(ry - y, rx - x) - heading
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class ParticipantParams:
    """One synthetic participant. Units: s, m, m/s, N/m, N s/m; gains as in the module docs."""

    reaction_delay: float
    preferred_speed: float
    near_distance: float
    far_distance: float
    k_far: float
    k_near: float
    k_int: float
    bend_slowdown: float  #: relative slowdown when the far point is at the edge of view
    motor_noise: float  #: std of the hand target per vision update, m
    hand_stiffness: float
    hand_damping: float
    haptic_yield: float  #: 0..1, how far the driver follows the haptic force on purpose
    visual_compliance: float  #: 1/s, how fast it moves its command onto the feasible line it sees
    lapse_rate: float = 0.0  #: lapses of attention per minute (0 in logs from before lapses)
    lapse_duration: float = 0.0  #: s a lapse lasts: the driver makes no new decision meanwhile
    #: m: the mismatch it lets stand: it corrects toward the cue only beyond it (0: always; the
    #: seed's "aggressive" subjects correct "only when too far from the feasible set")
    cue_threshold: float = 0.0
    #: N: the force it lets stand: it yields to the haptic cue on purpose only beyond it
    force_threshold: float = 0.0
    #: how much it slows down for the difficulty it perceives (0: not at all)
    caution: float = 0.0
    #: s, how long its sense of the difficulty lasts (a first-order memory)
    difficulty_memory: float = 3.0
    #: 1: it answers the visual cue by steering only, at the speed it drives; 0: by moving the
    #: handle straight toward the line (forward speed too, as before)
    steer_to_cue: float = 0.0
    #: m, std of the slow drift of its hand on the handle it cannot see (0: none); it corrects
    #: the drift it sees as the command's sphere of the visual cue
    hand_drift: float = 0.0
    drift_time: float = 1.0  #: s, the drift's correlation time
    #: 1/s, how fast it lets go of the turn it commands beyond what it sees the view do (an
    #: internal model of the robots: 0, none, it keeps pushing; the seed's expert, a high one)
    restraint: float = 0.0
    #: m/s^2, how fast its intended speed rises at most (0: at once, as before): a driver
    #: accelerates gently from rest and out of a bend, slowing down is never held back
    speed_rise: float = 0.0
    #: 1: what it expects the view to do is the feasible part of its command when a cue tells it
    #: where the feasible set is (the line it sees, or the line across the force it feels), so
    #: only the rest surprises it; 0: it expects the whole command (as before)
    cue_expectation: float = 0.0
    #: rad/s: the difficulty it takes in its stride; only what it perceives beyond this slows it
    #: (0: all of it, as before)
    difficulty_tolerance: float = 0.0
    #: 1: its near and far points slide along the route with it (where it is between two of the
    #: route's samples, the points are too); 0: each sits on the route sample a whole number of
    #: samples past the nearest one, as before, so both jump a sample each time the nearest one
    #: changes (a sawtooth in the steering at the rate samples pass: 8 Hz at 0.16 m/s)
    sliding_points: float = 0.0
    #: rad, std of the noise on each visual angle it reads, per look (0: none): observation noise
    #: (Kleinman, Baron and Levison 1970), here on the near and far points' angles only
    view_noise: float = 0.0
    #: s, the time constant of the muscles' activation between what the driver decides and how
    #: its hand pulls (a first-order lag; Zajac 1989): its decisions come at the camera's rate,
    #: its pull follows them smoothly (0: none, the pull steps with each decision, as before)
    activation_time: float = 0.0
    #: 1/s, how fast it corrects the drift of its hand along the speed axis from the robots'
    #: speed it sees in the camera's view (the optic flow; Larish and Flach 1990), in every
    #: condition; where the visual cue shows the drift faster, at the cue's rate (0: only what
    #: the cue shows, as before)
    speed_correction: float = 0.0
    #: N: in haptic conditions, from this force on it reads the feasible line off the force it
    #: feels (the line across the force: the device pushes straight toward it) and steers its
    #: command onto that line as onto the one it sees (its visual compliance, beyond its cue
    #: threshold); it also expects the robots to do only its command's part along that line
    #: (cue_expectation) from this force on. 0: it does not read the line off the force, it only
    #: yields to it (and its expectation reads the line from FORCE_FELT), as before
    felt_line: float = 0.0
    #: s: it steers on its near and far angles as it predicts them this far ahead, each less
    #: this time the turning it expects its command to make (eta2 times its handle's sideways
    #: position; where a cue shows it the feasible line, only its command's part along that
    #: line, as cue_expectation reads it): the operator's internal model and predictor
    #: (Kleinman, Baron and Levison 1970), right only where a cue shows it what the robots can
    #: do. 0: it steers on the angles it sees, as before
    predict_ahead: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """Plain dict, for logs and JSON."""
        return asdict(self)


_UNIT = (0.0, 1.0, False)  #: a share or a switch: 0 to 1
_NONNEGATIVE = (0.0, math.inf, False)
_POSITIVE = (0.0, math.inf, True)  #: above 0 (a divisor, a stiffness, a distance)
#: Each parameter's physical range: (lowest, highest, whether the lowest itself is excluded). A
#: population file whose distribution can draw outside it is refused (study.population): a
#: negative stiffness or gain, a yield beyond 1, a memory of 0 s would run, and mean nothing.
RANGES: dict[str, tuple[float, float, bool]] = {
    "reaction_delay": (0.0, 2.0, False),
    "preferred_speed": _POSITIVE,
    "near_distance": _POSITIVE,
    "far_distance": _POSITIVE,
    "k_far": _NONNEGATIVE,
    "k_near": _NONNEGATIVE,
    "k_int": _NONNEGATIVE,
    "bend_slowdown": _UNIT,
    "motor_noise": _NONNEGATIVE,
    "hand_stiffness": _POSITIVE,
    "hand_damping": _NONNEGATIVE,
    "haptic_yield": _UNIT,
    "visual_compliance": _NONNEGATIVE,
    "lapse_rate": _NONNEGATIVE,
    "lapse_duration": _NONNEGATIVE,
    "cue_threshold": _NONNEGATIVE,
    "force_threshold": _NONNEGATIVE,
    "caution": _NONNEGATIVE,
    "difficulty_memory": _POSITIVE,
    "steer_to_cue": _UNIT,
    "hand_drift": _NONNEGATIVE,
    "drift_time": _POSITIVE,
    "restraint": _NONNEGATIVE,
    "speed_rise": _NONNEGATIVE,
    "cue_expectation": _UNIT,
    "difficulty_tolerance": _NONNEGATIVE,
    "sliding_points": _UNIT,
    "view_noise": _NONNEGATIVE,
    "activation_time": _NONNEGATIVE,
    "speed_correction": _NONNEGATIVE,
    "felt_line": _NONNEGATIVE,
    "predict_ahead": (0.0, 2.0, False),
}


class SyntheticParticipant:
    """Drives the route: an :class:`devices.interfaces.Operator` holding the handle of a
    :class:`SimMaster`; :meth:`see` at the camera rate, :meth:`cue` at the visual-cue rate,
    :meth:`act` at the device rate."""

    def __init__(
        self,
        params: ParticipantParams,
        route: NDArray[np.float64],
        eta1: float,
        eta2: float,
        L: float,
        haptic: bool,
        visual: bool,
        rng: np.random.Generator,
        *,
        master: SimMaster,
        fov: float = C170_HORIZONTAL_FOV,
    ) -> None:
        self.p = params
        self.route = route  #: the route it follows, (n, 2) m
        self._route = route.tolist()
        seg = np.hypot(*np.diff(route, axis=0).T)
        self._spacing = float(np.mean(seg)) if seg.size else 0.02
        self.eta1, self.eta2, self.L = eta1, eta2, L
        self.haptic, self.visual = haptic, visual
        self.half_fov = 0.5 * fov
        self._rng = rng
        self._index = 0
        self._wd = 0.0
        self._theta_near = 0.0
        self._theta_far = 0.0
        self._primed = False
        self._last_ns = 0
        self._queue: deque[tuple[int, float, float]] = deque()
        self._delay_ns = round(params.reaction_delay * 1e9)
        self.target = (0.0, 0.0)  # hand target on the handle (xh, yh), m
        self._pull = (0.0, 0.0)  # where the muscles' activation has got to on the way there
        tau = params.activation_time
        self._activation = 1.0 - math.exp(-master.dt / tau) if tau > 0.0 else 1.0
        self._cue: tuple[float, float] | None = None  # feasible direction seen on the screen
        self._felt = (0.0, 0.0)
        self.hand_force_last = (0.0, 0.0)  #: the force of the last :meth:`act`, N
        self._master = master  # the handle it holds: :meth:`act` moves it
        self._reach = 0.95 * master.profile.workspace_radius  # it feels the workspace's edge
        self._drift = (0.0, 0.0)  # the hand's drift from where it means to be, m
        self._speed = 0.0  # the speed it last intended, m/s
        self._difficulty = 0.0  # perceived: how far the robots are from doing what it commands
        self._last_heading = math.nan
        self._lapse_until = 0
        self._lapse_p = params.lapse_rate / 60.0  # per second of driving
        self._lapse_ns = round(params.lapse_duration * 1e9)
        self.lapses: list[int] = []  #: start times of the lapses so far, ns
        # What the hand lived: sums of squared forces (the device's on it, its own on the
        # handle) and their count, and snapshots of them at each look (for the forms' segment).
        self._felt_sq = self._hand_sq = 0.0
        self._acts = 0
        self._marks: list[tuple[int, float, float, int]] = []

    # Vision
    def _ahead(self, x: float, y: float) -> int:
        route = self._route
        best, best_d = self._index, math.inf
        window = int(1.5 / self._spacing)
        for i in range(self._index, min(len(route), self._index + window)):
            rx, ry = route[i]
            d = (rx - x) ** 2 + (ry - y) ** 2
            if d < best_d:
                best, best_d = i, d
        self._index = best
        return best

    def see(self, now_ns: int, view: object) -> None:
        """Look through the camera (a :class:`CameraView`: the camera robot's pose) and decide."""
        p = self.p
        self._marks.append((now_ns, self._felt_sq, self._hand_sq, self._acts))
        if now_ns < self._lapse_until:
            return  # attention elsewhere: the hand keeps its last target
        # the hazard runs while it attends: the time since its last look or its lapse's end
        chance = self._lapse_p * (now_ns - max(self._last_ns, self._lapse_until)) * 1e-9
        if self._lapse_p > 0.0 and self._primed and self._rng.random() < chance:
            self._lapse_until = now_ns + self._lapse_ns
            self.lapses.append(now_ns)
            self._last_ns = now_ns
            return
        x, y, heading = view.x, view.y, view.heading  # type: ignore[attr-defined]
        i = self._ahead(x, y)
        # where along the route it looks from: between two samples, or (the driver of before)
        # the nearest sample, so that its points sit a whole number of samples ahead
        if p.sliding_points:
            here = route_place(self._route, i, x, y)
            ahead_near, ahead_far = p.near_distance / self._spacing, p.far_distance / self._spacing
        else:
            here = float(i)
            ahead_near = int(p.near_distance / self._spacing)
            ahead_far = int(p.far_distance / self._spacing)
        near = route_angle(self._route, here + ahead_near, x, y, heading)
        far = route_angle(self._route, here + ahead_far, x, y, heading)
        if p.view_noise > 0.0:  # where it reads the points to be
            seen = self._rng.normal(0.0, p.view_noise, size=2)
            near, far = near + float(seen[0]), far + float(seen[1])
        hf = self.half_fov
        near = max(-hf, min(hf, near))
        far = max(-hf, min(hf, far))
        # the handle's sideways position whose turning it expects (its prediction, its caution)
        expected = self._expected_turn() if p.predict_ahead > 0.0 or p.caution > 0.0 else 0.0
        if p.predict_ahead > 0.0:  # where its command will have turned the points by then
            ahead = p.predict_ahead * self.eta2 * expected
            near, far = near - ahead, far - ahead
        dt = (now_ns - self._last_ns) * 1e-9 if self._primed else 0.0
        if self._primed:
            self._wd += p.k_far * (far - self._theta_far) + p.k_near * (near - self._theta_near)
            self._wd += p.k_int * near * dt
        self._theta_near, self._theta_far = near, far
        self._primed = True
        self._last_ns = now_ns
        turned = (heading - self._last_heading + math.pi) % (2.0 * math.pi) - math.pi
        seen_rate = turned / dt if dt > 0 else 0.0
        self._last_heading = heading
        if p.restraint > 0.0 and math.isfinite(seen_rate):
            # It knows the robots lag: the turn it commands beyond the view's it lets go of
            # (the operator's adaptation to the controlled element, McRuer and Jex 1967).
            excess = self._wd - seen_rate
            if excess * self._wd > 0.0:
                self._wd -= min(1.0, p.restraint * dt) * excess
        speed = p.preferred_speed * (1.0 - p.bend_slowdown * abs(far) / hf)
        if p.caution > 0.0:
            # Speed adapts to the difficulty perceived (Fuller 2005: drivers keep task demand
            # below their capability): the view turning other than the handle says.
            surprise = abs(self.eta2 * expected - seen_rate) if math.isfinite(seen_rate) else 0.0
            k = min(1.0, dt / p.difficulty_memory) if dt > 0 else 0.0
            self._difficulty += k * (surprise - self._difficulty)
            speed /= 1.0 + p.caution * max(0.0, self._difficulty - p.difficulty_tolerance)
        if p.speed_rise > 0.0:  # it speeds up gently (from rest: from 0 at its first look)
            speed = min(speed, self._speed + p.speed_rise * dt)
        if i >= len(self._route) - 2:
            speed = 0.0
        self._speed = speed
        xh = self._wd / self.eta2
        yh = speed / self.eta1
        # the line it sees, or (if it reads it so) the line across the force it feels
        line = None
        if self.visual:
            line = self._cue
        elif self.haptic and p.felt_line > 0.0:
            line = self._felt_line(p.felt_line)
        if line is not None:
            dx, dy = mismatch(xh, yh, *line)
            if dx * dx + dy * dy > p.cue_threshold * p.cue_threshold:
                c = min(1.0, p.visual_compliance * dt)
                if p.steer_to_cue:
                    # It steers the sphere onto the line at the speed it drives: the handle's
                    # sideways position toward the line's at this yh (never reversing for it).
                    fx, fy = line
                    if abs(fy) > 1e-6:
                        xh += c * (yh * fx / fy - xh)
                else:
                    xh, yh = xh - c * dx, yh - c * dy
        if self.haptic:
            fx, fy = self._felt
            if fx * fx + fy * fy > p.force_threshold * p.force_threshold:
                k = p.haptic_yield / p.hand_stiffness
                xh, yh = xh + k * fx, yh + k * fy
        r = math.hypot(xh, yh)
        if r > self._reach:  # it does not mean to go past the edge it feels
            xh, yh = xh * self._reach / r, yh * self._reach / r
        # The compromise becomes the driver's intention: knowing the robots cannot follow the
        # part of its command the cue showed infeasible, it does not keep pushing it.
        self._wd = xh * self.eta2
        noise = self._rng.normal(0.0, p.motor_noise, size=2)
        tx, ty = xh + float(noise[0]), yh + float(noise[1])
        if p.hand_drift > 0.0 and dt > 0.0:
            # Proprioception drifts without sight of the hand (Wann and Ibrahim 1992): a slow
            # random offset (Ornstein-Uhlenbeck), seen and corrected when the cue shows it.
            a = min(1.0, dt / p.drift_time)
            kick = self._rng.normal(0.0, p.hand_drift * math.sqrt(2.0 * a), size=2)
            shown = min(1.0, p.visual_compliance * dt) if self.visual else 0.0
            keep = max(0.0, 1.0 - a - shown)
            # its speed it also sees in the view's flow, whether or not a cue is shown
            keep_y = max(0.0, 1.0 - a - max(shown, min(1.0, p.speed_correction * dt)))
            self._drift = (self._drift[0] * keep + kick[0], self._drift[1] * keep_y + kick[1])
            tx, ty = tx + self._drift[0], ty + self._drift[1]
        r = math.hypot(tx, ty)
        if r > self._reach:  # nor does its hand, drifting or not: it stops at the edge
            tx, ty = tx * self._reach / r, ty * self._reach / r
        self._queue.append((now_ns + self._delay_ns, tx, ty))

    def _expected_turn(self) -> float:
        """The handle's sideways position whose turning (times eta2) it expects the robots to
        make: all of it, or where it knows the feasible line (cue_expectation), the part of its
        command along that line."""
        xh, yh = self._master.x, self._master.y
        expected = xh
        if self.p.cue_expectation > 0.0:
            line = self._known_line()
            if line is not None:
                along = line[0] * xh + line[1] * yh
                expected += self.p.cue_expectation * (along * line[0] - xh)
        return expected

    def _known_line(self) -> tuple[float, float] | None:
        """The feasible direction a cue tells it: the line it sees, else the line across the
        force it feels (the haptic force pushes straight toward the feasible line), if any."""
        if self.visual and self._cue is not None:
            return self._cue
        if self.haptic:
            return self._felt_line(self.p.felt_line or FORCE_FELT)
        return None

    def _felt_line(self, least: float) -> tuple[float, float] | None:
        """The feasible direction across the force it feels, if that force is beyond ``least``
        N (the device's force is the mismatch's, toward the line: eq 24), else None."""
        fx, fy = self._felt
        f = math.hypot(fx, fy)
        if f > least:
            return fy / f, -fx / f
        return None

    def cue(self, now_ns: int, cue: CueState) -> None:
        """See the visual cue (the feasible line for the relative heading ``cue.a``), when shown."""
        if self.visual:
            a = cue.a
            self._cue = feasible_direction(math.cos(a), math.sin(a), self.eta1, self.eta2, self.L)

    # Hand
    def act(self, now_ns: int) -> tuple[float, float]:
        """One device step: the hand's force on the handle (N), from the hand target, the
        handle's position and velocity, and the device force it feels; the handle moves."""
        queue = self._queue
        while queue and queue[0][0] <= now_ns:
            _, tx, ty = queue.popleft()
            self.target = (tx, ty)
        m = self._master
        fx, fy = self._felt = (m.fx, m.fy)
        p = self.p
        tx, ty = self.target
        a = self._activation
        if a < 1.0:  # the activation follows the decision with a first-order lag
            px, py = self._pull
            tx, ty = self._pull = (px + a * (tx - px), py + a * (ty - py))
        force = (
            p.hand_stiffness * (tx - m.x) - p.hand_damping * m.vx,
            p.hand_stiffness * (ty - m.y) - p.hand_damping * m.vy,
        )
        self.hand_force_last = force
        self._felt_sq += fx * fx + fy * fy
        self._hand_sq += force[0] * force[0] + force[1] * force[1]
        self._acts += 1
        m.advance(*force)
        return force

    def experience(self, since_ns: int) -> dict[str, float]:
        """What only the participant knows of the trial from ``since_ns`` on: the RMS of the
        device's force on its hand and of its hand's force on the handle (N), and its lapses."""
        now = (0, self._felt_sq, self._hand_sq, self._acts)
        _, felt0, hand0, n0 = next((m for m in self._marks if m[0] >= since_ns), now)
        n = max(self._acts - n0, 1)
        return {
            "felt_force_rms": math.sqrt((self._felt_sq - felt0) / n),
            "hand_force_rms": math.sqrt((self._hand_sq - hand0) / n),
            "lapses": float(sum(1 for t in self.lapses if t >= since_ns)),
        }

    def absent(self) -> str | None:
        """A synthetic participant never leaves."""
        return None
