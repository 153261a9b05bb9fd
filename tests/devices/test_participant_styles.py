"""The synthetic participant's styles, each checked on whole trials against the same participant
without it (same seeds): a driver that lets a mismatch stand corrects less, a cautious one slows
down for what it finds difficult, and no hand goes past the workspace's edge."""

from __future__ import annotations

import dataclasses
import math
from typing import cast

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from controller.feedback import feasible_direction, haptic_cue, mismatch
from devices.sim.participant import ParticipantParams
from devices.sim.profiles import PROFILES
from study.protocol import load_protocol
from study.trial import TrialSetup, participant_params, run_trial


def _run(condition: str, seconds: float = 30.0, **params: float):  # type: ignore[no-untyped-def]
    return _run_seeded(condition, seconds, 3, params)


def _run_seeded(condition: str, seconds: float, seed: int, params: dict[str, float]):  # type: ignore[no-untyped-def]
    """One trial of participant 2's base style with ``params`` changed, at trial seed ``seed``."""
    base = dataclasses.replace(
        participant_params(3, 2), lapse_rate=0.0, caution=0.0, cue_threshold=0.0,
        force_threshold=0.0, restraint=0.0, hand_drift=0.0, difficulty_tolerance=0.0,
    )  # fmt: skip
    p = dataclasses.replace(base, **params)
    paper = load_protocol("paper")  # its command space and gains, where the styles matter
    return run_trial(
        TrialSetup(condition=condition, seed=seed, participant=2, participant_params=p,
                   time_limit=seconds, controller=paper.controller, high_gain=paper.high_gain,
                   low_gain=paper.low_gain)
    )  # fmt: skip


def test_a_driver_who_lets_the_mismatch_stand_corrects_less() -> None:
    follower = _run("NH/V", visual_compliance=4.0)
    aggressive = _run("NH/V", visual_compliance=4.0, cue_threshold=0.04)
    assert aggressive.metrics.d_rms > 1.3 * follower.metrics.d_rms  # 1.49x at these seeds
    felt = _run("H/NV", haptic_yield=0.8)
    stubborn = _run("H/NV", haptic_yield=0.8, force_threshold=3.0)
    assert stubborn.metrics.d_rms > felt.metrics.d_rms


def test_a_cautious_driver_slows_down_where_the_robots_do_not_follow() -> None:
    speeds = [np.mean(_run("NH/NV", seconds=40.0, caution=c).signals["yh"]) for c in (0, 2, 5)]
    assert speeds[2] < speeds[1] < 0.98 * speeds[0]  # the more cautious, the slower
    assert ParticipantParams.caution == 0.0  # the default keeps the driver of before


def test_a_driver_slows_only_for_the_difficulty_beyond_its_tolerance() -> None:
    # Below its tolerance a difficulty does not slow it: a tolerance above any it meets is the
    # same trial, to the bit, as no caution at all.
    calm = _run("NH/V", seconds=20.0, caution=15.0, difficulty_tolerance=10.0)
    none = _run("NH/V", seconds=20.0, caution=0.0)
    assert all(np.array_equal(calm.signals[k], none.signals[k]) for k in none.signals)

    # With a tolerance near what a cue leaves unpredicted, the cued condition is slowed less
    # and the blind one keeps most of its slowdown: the share of the caution's slowdown that the
    # tolerance leaves is 0.17-0.35 with the cue and 0.52-0.58 without it at trial seeds 3-7. (The
    # ratio of the two conditions' speeds is not a reliable sign of it: at 40 s both speed up.)
    def mean_yh(condition: str, caution: float, tolerance: float) -> float:
        r = _run(condition, seconds=40.0, caution=caution, difficulty_tolerance=tolerance,
                 cue_expectation=1.0)  # fmt: skip
        return float(np.mean(r.signals["yh"]))

    kept = {}
    for c in ("NH/V", "NH/NV"):
        free, slowed = mean_yh(c, 0.0, 0.0), mean_yh(c, 15.0, 0.0)
        kept[c] = (free - mean_yh(c, 15.0, 0.03)) / (free - slowed)
    assert 0.0 < kept["NH/V"] < 0.4 < 0.5 < kept["NH/NV"] < 1.0, kept
    assert ParticipantParams.difficulty_tolerance == 0.0  # the default keeps the driver of before


def test_no_hand_goes_past_the_workspace_edge() -> None:
    r = _run("NH/NV", seconds=40.0, k_int=6.0, k_near=6.0)  # a driver that winds up hard
    scale = load_protocol("paper").controller.command_scale  # the log is in the command space
    reach = np.hypot(r.signals["xh"], r.signals["yh"]) / scale
    edge = PROFILES["lab"].master.workspace_radius
    # the hand means to stop 5 % inside the edge; the handle's mass carries it a few mm into the
    # stop (3000 N/m) now and then (this underdamped hand, 4.2 N s/m: 3-5.5 mm over speed rises
    # 0-0.4 m/s^2), never the centimetres an unbounded wind-up would push it
    assert reach.max() < edge + 0.0075
    assert reach.max() > 0.8 * edge  # and this driver does push to it


def test_restraint_lets_go_of_turns_the_view_does_not_follow() -> None:
    pushy = dict(k_int=4.0, k_near=4.0)  # a driver that winds up
    free = _run("NH/NV", seconds=40.0, **pushy)
    held = _run("NH/NV", seconds=40.0, restraint=3.0, **pushy)
    assert held.metrics.d_max < 0.8 * free.metrics.d_max
    assert held.metrics.ew_max < free.metrics.ew_max


def test_a_drifting_hand_varies_the_speed_it_commands() -> None:
    still = _run("NH/NV", seconds=40.0)
    drifting = _run("NH/NV", seconds=40.0, hand_drift=0.008, drift_time=1.0)
    assert drifting.metrics.ev_rms > 1.5 * still.metrics.ev_rms
    assert ParticipantParams.hand_drift == 0.0


def test_a_driver_speeds_up_gently_from_rest() -> None:
    gentle = _run("NH/NV", seconds=6.0, speed_rise=0.2, motor_noise=0.0)
    sudden = _run("NH/NV", seconds=6.0, speed_rise=0.0, motor_noise=0.0)
    eta1 = load_protocol("paper").controller.eta1
    for r in (gentle, sudden):
        assert r.outcome == "timeout"  # still driving when the 6 s are up
    t, vd = gentle.signals["t"], eta1 * gentle.signals["yh"]
    # the speed it commands never runs ahead of speed_rise x time (its hand lags its intention)
    assert np.all(vd <= 0.2 * t + 1e-3)
    preferred = participant_params(3, 2).preferred_speed
    t_s, vd_s = sudden.signals["t"], eta1 * sudden.signals["yh"]
    # from rest to 80 % of its preferred speed: at once (the hand's lag) or over about a second
    reach = [float(tt[np.argmax(v > 0.8 * preferred)]) for tt, v in ((t, vd), (t_s, vd_s))]
    ramp = 0.8 * preferred / 0.2  # s, the time speed_rise takes to 80 % (0.73 s here)
    assert reach[1] < 0.5
    assert reach[0] > ramp - 0.3
    # and the controller's tracking error at the start is smaller for it
    start = t < 1.5
    ev_gentle, ev_sudden = gentle.signals["ev"][start], sudden.signals["ev"][start]
    assert np.abs(ev_gentle).max() < 0.5 * np.abs(ev_sudden).max()
    assert ParticipantParams.speed_rise == 0.0  # the default keeps the driver of before


def test_lapses_come_at_their_rate_of_attended_time_and_do_not_chain() -> None:
    """The lapse hazard runs only while the driver attends: a lapse's own seconds are not
    exposure, so the look after a lapse starts another with the chance of one look, not of the
    whole lapse (which had chained half the lapses of this driver into one long absence)."""
    from devices.sim.camera import CameraView
    from devices.sim.master import SimMaster
    from devices.sim.participant import SyntheticParticipant

    rate, duration = 6.0, 5.0  # per minute, s: 0.1 per attended second
    p = dataclasses.replace(participant_params(3, 2), lapse_rate=rate, lapse_duration=duration)
    route = np.column_stack([np.linspace(0.0, 100.0, 5001), np.zeros(5001)])
    driver = SyntheticParticipant(
        p, route, 1.6, 1.2, 0.575, False, False, np.random.default_rng(5),
        master=SimMaster(PROFILES["lab"].master, 1000),
    )  # fmt: skip
    look_ns = 1_000_000_000 // 30
    looks = 30 * 1200  # 20 min of looks at the camera's rate
    for k in range(looks):
        driver.see(k * look_ns, CameraView(k * look_ns, 0.0, 0.0, 0.0, 1.0))
    n = len(driver.lapses)
    # renewal: attended time = 1200 - n x 5 s, with 0.1 lapses per attended second: n near 80
    # (the hazard counting the lapses too gives n near 1200 x 0.1 = 120)
    expected = 0.1 * 1200.0 / (1.0 + 0.1 * duration)
    assert abs(n - expected) < 3.0 * np.sqrt(expected), (n, expected)
    gaps = np.diff(np.array(driver.lapses)) * 1e-9 - duration
    # a lapse right at the end of the last: the chance of one look, 0.1 / 30 (0.3 %)
    assert np.mean(gaps < 0.05) < 0.05


def test_a_cue_that_shows_the_feasible_set_explains_the_robots_lag() -> None:
    # A cautious driver slows for the turn the view does not follow. Shown where the feasible
    # set is (the line, or the force across it), it expects only the feasible part of its
    # command, so it is surprised less and drives faster; with no cue it cannot, and nothing
    # changes (the same trial to the bit).
    def mean_yh(condition: str, expects: float) -> float:
        r = _run(condition, seconds=40.0, caution=5.0, cue_expectation=expects)
        return float(np.mean(r.signals["yh"]))

    for condition in ("NH/V", "H/NV"):
        assert mean_yh(condition, 1.0) > 1.01 * mean_yh(condition, 0.0), condition
    blind = [_run("NH/NV", seconds=20.0, caution=5.0, cue_expectation=e) for e in (0.0, 1.0)]
    assert all(np.array_equal(blind[0].signals[k], blind[1].signals[k]) for k in blind[0].signals)
    assert ParticipantParams.cue_expectation == 0.0  # the default keeps the driver of before


def test_a_driver_who_reads_the_line_off_the_force_steers_onto_it() -> None:
    # The expert's style (felt_line): in H/NV it reads the feasible line off the force it feels
    # and steers onto it as onto the line it sees, so its mismatch is smaller than the same
    # driver's that only yields to the force; without a force nothing changes (to the bit), and
    # where it sees the line it steers onto that one.
    style = dict(visual_compliance=4.0, steer_to_cue=1.0, haptic_yield=0.3)
    yields = _run("H/NV", seconds=40.0, **style)
    reads = _run("H/NV", seconds=40.0, felt_line=0.05, **style)
    assert reads.metrics.d_rms < 0.85 * yields.metrics.d_rms  # 0.78x at these seeds
    assert reads.metrics.d_max < 0.8 * yields.metrics.d_max  # 0.60x
    for condition in ("NH/NV", "NH/V"):
        a = _run(condition, seconds=20.0, **style)
        b = _run(condition, seconds=20.0, felt_line=0.05, **style)
        assert all(np.array_equal(a.signals[k], b.signals[k]) for k in a.signals), condition
    assert ParticipantParams.felt_line == 0.0  # the default keeps the driver of before


def test_a_driver_who_predicts_steers_better_only_where_its_model_is_right() -> None:
    # predict_ahead: it steers on the angles it predicts, less the turning it expects its command
    # to make. A short prediction is good anticipation in every condition; a long one rests on
    # its model, which only a cue makes right: without one it expects the robots to turn as far
    # as it commands and they turn less, so it under-steers, then over-corrects. The mean of four
    # trial seeds: one run's ||d||RMS varies with the lab's draw by a tenth or more
    d = {
        (c, t): np.mean(
            [_run_seeded(c, 40.0, k, {"predict_ahead": t}).metrics.d_rms for k in (3, 4, 5, 6)]
        )
        for c in ("NH/NV", "NH/V")
        for t in (0.0, 0.3, 0.6)
    }
    for c in ("NH/NV", "NH/V"):
        assert d[(c, 0.3)] < 0.85 * d[(c, 0.0)], c  # 0.59x and 0.74x at these seeds
    assert d[("NH/NV", 0.6)] > 2.0 * d[("NH/V", 0.6)]  # 3.1x: the blind loop rings
    assert d[("NH/V", 0.6)] < 1.3 * d[("NH/V", 0.0)]  # 1.14x: the cued one does not
    assert ParticipantParams.predict_ahead == 0.0  # the default keeps the driver of before


@given(st.floats(-1.5, 1.5), st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(42.0, 80.0))
def test_the_line_across_the_force_is_the_feasible_line(
    a: float, xh: float, yh: float, kh: float
) -> None:
    # eq 24's force is -kh d, and d is the command's offset across the feasible line (eq 23):
    # the line across the force is that line, up to its sense, whatever the command
    from devices.sim.master import SimMaster
    from devices.sim.participant import SyntheticParticipant

    fx, fy = feasible_direction(math.cos(a), math.sin(a), 4.0, 3.0, 0.575)
    dx, dy = mismatch(xh, yh, fx, fy)
    force = haptic_cue(dx, dy, kh, 12.0)
    assume(math.hypot(*force) > 0.06)
    route = np.column_stack([np.linspace(0.0, 10.0, 501), np.zeros(501)])
    driver = SyntheticParticipant(
        participant_params(3, 2), route, 4.0, 3.0, 0.575, True, False, np.random.default_rng(1),
        master=SimMaster(PROFILES["lab"].master, 1000),
    )  # fmt: skip
    driver._felt = force
    line = driver._felt_line(0.05)
    assert line is not None
    assert abs(math.hypot(*line) - 1.0) < 1e-12  # a unit vector
    assert abs(abs(line[0] * fx + line[1] * fy) - 1.0) < 1e-9  # along the feasible line
    assert driver._felt_line(math.hypot(*force) + 1e-9) is None  # below its threshold: nothing


def test_the_hand_pulls_through_a_first_order_activation() -> None:
    """With ``activation_time`` tau the hand's pull follows a step of its decision as
    1 - exp(-t / tau) (the handle held still, the force is the stiffness times that); without
    it the pull steps at once, as the driver of before did."""
    from devices.sim.master import SimMaster
    from devices.sim.participant import SyntheticParticipant

    route = np.column_stack([np.linspace(0.0, 10.0, 501), np.zeros(501)])

    def pulls(tau: float, steps: int) -> list[float]:
        p = dataclasses.replace(participant_params(3, 2), activation_time=tau)
        master = SimMaster(PROFILES["lab"].master, 1000)
        driver = SyntheticParticipant(
            p, route, 1.6, 1.2, 0.575, False, False, np.random.default_rng(1), master=master
        )
        driver.target = (0.01, -0.02)  # a decision that has just reached the hand
        out = []
        for k in range(steps):
            master.x = master.y = master.vx = master.vy = 0.0  # the handle held at the centre
            fx, fy = driver.act(k * 1_000_000)
            assert abs(fy + 2.0 * fx) < 1e-12  # it pulls toward the target
            out.append(fx / (p.hand_stiffness * 0.01))  # the share of the step reached
        return out

    tau = 0.04
    got = pulls(tau, 200)
    want = [1.0 - np.exp(-0.001 * (k + 1) / tau) for k in range(200)]  # after k + 1 steps of 1 ms
    assert np.allclose(got, want, rtol=1e-12, atol=1e-15)
    assert abs(got[39] - (1.0 - np.exp(-1.0))) < 0.01  # one time constant: 63 %
    assert pulls(0.0, 3) == [1.0, 1.0, 1.0]
    assert ParticipantParams.activation_time == 0.0  # the default keeps the driver of before


class _StillRng:
    """A generator that draws no noise and no lapse: the drift's own decay shows alone."""

    def normal(self, loc: float, scale: float, size: int) -> np.ndarray:
        return np.zeros(size)

    def random(self) -> float:
        return 1.0


@pytest.mark.parametrize("visual", [False, True])
def test_the_speed_part_of_the_hands_drift_is_seen_in_the_views_flow(visual: bool) -> None:
    """Per look of dt the drift decays by 1 - dt / drift_time; its speed part (yh) also by
    ``speed_correction`` dt, in every condition (the optic flow shows the speed), and by the
    visual cue's rate instead where the cue shows it faster; with none, as before."""
    from types import SimpleNamespace

    from devices.sim.master import SimMaster
    from devices.sim.participant import SyntheticParticipant

    route = np.column_stack([np.linspace(0.0, 10.0, 501), np.zeros(501)])
    step = 33_333_333  # ns: a look at 30 Hz
    dt = step * 1e-9

    def decay(correction: float, compliance: float) -> tuple[float, float]:
        p = dataclasses.replace(
            participant_params(3, 2), hand_drift=0.005, drift_time=1.2, motor_noise=0.0,
            view_noise=0.0, lapse_rate=0.0, speed_correction=correction,
            visual_compliance=compliance,
        )  # fmt: skip
        m = SimMaster(PROFILES["lab"].master, 1000)
        still = cast(np.random.Generator, _StillRng())
        driver = SyntheticParticipant(p, route, 1.6, 1.2, 0.575, False, visual, still, master=m)
        view = SimpleNamespace(x=0.0, y=0.0, heading=0.0)
        driver.see(0, view)
        driver._drift = (0.004, 0.004)
        driver.see(step, view)
        return driver._drift[0] / 0.004, driver._drift[1] / 0.004

    a = dt / 1.2
    shown = 3.0 * dt if visual else 0.0
    assert decay(0.0, 3.0) == pytest.approx((1 - a - shown, 1 - a - shown), abs=1e-12)
    assert decay(6.0, 3.0) == pytest.approx((1 - a - shown, 1 - a - 6.0 * dt), abs=1e-12)
    slow = decay(1.0, 3.0)  # the cue, where shown, sees it faster than the flow does
    assert slow == pytest.approx((1 - a - shown, 1 - a - max(shown, dt)), abs=1e-12)
    assert ParticipantParams.speed_correction == 0.0  # the default keeps the driver of before


def test_the_expert_keeps_robot_1_ahead_of_the_camera() -> None:
    """The performance protocol's expert, without the visual cue, never puts the pair on the
    tracking control's other branch (robot 1 turned around, the relative heading past 90
    degrees), as the seed's robots never were; the driver of before, whose hand's drift along
    the speed axis nothing corrected, did (benchmarks/branch.py: 21 of 24 draws' NH/NV)."""
    from study.session import _setup

    protocol = load_protocol("performance")

    def turned(seed: int, correction: float | None) -> float:
        p = protocol.population.draw(np.random.default_rng([seed, 1, 0]))
        if correction is not None:
            p = dataclasses.replace(p, speed_correction=correction)
        setup = _setup(protocol, "NH/NV", 1000 + seed, "lab", p, 52.0, False, 100.0)
        s = run_trial(setup).signals
        a = s["phi1"] - s["phi2"]
        return float(np.mean(np.abs((a + np.pi) % (2 * np.pi) - np.pi) > np.pi / 2))

    assert [turned(seed, None) for seed in (1, 3, 4)] == [0.0, 0.0, 0.0]
    assert min(turned(seed, 0.0) for seed in (1, 3, 4)) > 0.1  # 83, 80 and 21 % of the time
