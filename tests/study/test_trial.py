"""The trial loop on the simulated lab: determinism, outcomes, lines, and a synthetic study."""

from __future__ import annotations

import dataclasses
import math
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pytest

from study.course import default_course
from study.trial import CONDITIONS, TrialError, TrialSetup, participant_params, run_trial

COURSE = default_course()


def test_same_seed_same_trial_bit_for_bit() -> None:
    setup = TrialSetup(condition="H/V", seed=4, participant=2, time_limit=20.0)
    a, b = run_trial(setup), run_trial(setup)
    assert a.summary() == b.summary()
    for name in a.signals:
        assert np.array_equal(a.signals[name], b.signals[name]), name
    c = run_trial(dataclasses.replace(setup, seed=5))
    assert not np.array_equal(a.signals["x1"], c.signals["x1"])


def test_success_crosses_line2_and_the_finish_where_they_are() -> None:
    r = run_trial(TrialSetup(condition="H/V", seed=1, participant=1, profile="ideal"))
    assert r.outcome == "success"
    assert r.line2_time is not None
    s = r.signals
    # Robot 1 (true pose) reaches line 2 at the recorded time, within one monitor period (10 ms).
    k = int(np.searchsorted(s["t"], r.line2_time))
    station, _ = COURSE.locate(s["x1"][k], s["y1"][k])
    assert COURSE.line2_station <= station < COURSE.line2_station + 0.01
    before, _ = COURSE.locate(s["x1"][k - 10], s["y1"][k - 10])
    assert before < COURSE.line2_station
    station_end, _ = COURSE.locate(s["x1"][-1], s["y1"][-1])
    assert COURSE.finish_station <= station_end < COURSE.finish_station + 0.01
    # The gain starts to fall at line 2 and is the low gain 1.5 s later, feedforward off.
    after = s["t"] >= r.line2_time + 1.5
    setup = TrialSetup()
    assert np.all(s["lam11"][after] == setup.low_gain.k11)  # the low gain, 1/s
    assert np.all(s["feedforward"][after] == 0.0)
    assert np.all(s["lam11"][s["t"] < r.line2_time] == setup.high_gain.k11)
    assert 58.0 < r.time < 100.0


def test_collision_is_detected_and_named() -> None:
    # A driver that does not steer runs into the outer wall of the first turn.
    p = dataclasses.replace(participant_params(1, 1), k_far=0.0, k_near=0.0, k_int=0.0)
    r = run_trial(TrialSetup(condition="NH/NV", participant_params=p))
    assert r.outcome == "collision"
    assert "hit wall" in r.reason
    q = r.signals
    x, y = q["x1"][-1], q["y1"][-1]
    _station, lat = COURSE.locate(x, y)
    assert abs(lat) > 0.55 - 0.13 - 0.02  # where the footprint meets the wall


def test_timeout_and_abort() -> None:
    r = run_trial(TrialSetup(condition="NH/NV", time_limit=5.0))
    assert (r.outcome, r.time) == ("timeout", 5.0)
    calls: list[int] = []

    def abort() -> bool:  # polled at 100 Hz: aborts on the 100th poll
        calls.append(1)
        return len(calls) >= 100

    r = run_trial(TrialSetup(condition="NH/NV"), abort=abort)
    assert r.outcome == "abort"
    assert r.time == pytest.approx(1.0, abs=0.011)


def test_conditions_switch_the_cues() -> None:
    base = TrialSetup(seed=2, time_limit=15.0)
    h = run_trial(dataclasses.replace(base, condition="H/NV"))
    nh = run_trial(dataclasses.replace(base, condition="NH/NV"))
    # Same participant and seed: only the haptic cue differs, so the commands differ.
    assert not np.array_equal(h.signals["xh"], nh.signals["xh"])
    with pytest.raises(TrialError, match="condition: must be one of"):
        run_trial(dataclasses.replace(base, condition="H/X"))
    with pytest.raises(TrialError, match="profile: must be one of"):
        run_trial(dataclasses.replace(base, profile="mars"))


def _one(args: tuple[int, str]) -> tuple[str, int, str, float, float, float]:
    seed, condition = args
    r = run_trial(TrialSetup(condition=condition, seed=seed, participant=1, profile="lab"))
    part = r.metrics_degraded or r.metrics
    return condition, seed, r.outcome, r.time, r.metrics.eL_max, part.d_rms


SEEDS = range(1, 21)


@pytest.fixture(scope="module")
def study() -> list[tuple[str, int, str, float, float, float]]:
    jobs = [(s, c) for s in SEEDS for c in CONDITIONS]
    # spawn, not fork: the test process has threads (log writers, device readers) by now, and a
    # forked worker can die of a lock held at the fork (seen once: the pool then waits for ever)
    with get_context("spawn").Pool(2) as pool:
        return pool.map(_one, jobs)


def test_synthetic_participants_finish_most_of_the_time(study) -> None:  # type: ignore[no-untyped-def]
    finished = {}
    for condition in CONDITIONS:
        rows = [r for r in study if r[0] == condition]
        successes = [r for r in rows if r[2] == "success"]
        finished[condition] = len(successes) / len(rows)
        # 20 drivers of the pool, unpractised: lapses of attention make some fail in every
        # condition, and in NH/NV, where nothing explains the robots' lag, the cautious ones
        # run over 100 s too (measured: 9 of 20 finish NH/NV, 17-20 the cued conditions)
        least = 0.4 if condition == "NH/NV" else 0.8
        assert finished[condition] >= least, (condition, [r[2] for r in rows])
        times = [r[3] for r in successes]
        assert min(times) > 50.0
        assert max(times) < 100.0
    assert min(finished, key=lambda c: finished[c]) == "NH/NV", finished


def test_grasp_error_stays_within_1_6_centimetres(study) -> None:  # type: ignore[no-untyped-def]
    """The lab's traction variation, calibrated on the seed's |eL|RMS, brings maxima near 1 cm as
    in its Table 2; the seed's study stays below 1.5 cm, these 80 trials reach 1.37 cm (1.48 cm
    before the hand's activation lag; 1.84 cm with revision 1's normal law, 1.9 cm at dacf4ac):
    docs/calibration.md."""
    assert max(r[4] for r in study) < 0.016


def test_cues_reduce_the_mismatch(study) -> None:  # type: ignore[no-untyped-def]
    mean = {c: float(np.mean([r[5] for r in study if r[0] == c])) for c in CONDITIONS}
    assert mean["NH/NV"] > mean["H/V"]
    assert math.isfinite(mean["NH/V"])


# Digests of every recorded signal (SIGNALS order, float64 bytes) and of the outcome. The first
# of each pair was computed with the loop as it was at f13f861, before it took its devices from
# the rig (the loop then built the simulated devices inside itself); the second with the loop of
# log format 2, which rounds the controller's inputs to float32 before each step (the log then
# holds exactly what it computed from). Without that rounding the loop must still give the
# first digest bit for bit, so the rounding is the only change; with it, the second.
# Computed by: for each setup, run_trial(TrialSetup(**kw)), sha256 over
# r.signals[name].tobytes() for name in SIGNALS, then json.dumps([outcome, reason, time, line2]).
BEFORE_THE_LAB = [
    (
        {"condition": "H/V", "seed": 4, "participant": 2, "time_limit": 20.0},
        "207349479d4f1856884db9247c896bc358399c1c5321f2db38fdc13ae6b7542d",
        "cbd3184545510b0c37079a62cc3243fbf99287dd806871590784f75336d09c60",
    ),
    (
        {"condition": "NH/NV", "seed": 1, "participant": 1, "profile": "ideal", "time_limit": 12.0},
        "cbbaaaf6da49fbdc70717fe4893bc77d8c86b4bef975dd9f297c00bb986abf12",
        "789bdcaf9708d6e63b07e9cc92d21756646839ab3a4f870566c94692bac46288",
    ),
]


def _digest(kw: dict[str, object]) -> str:
    import hashlib
    import json

    from controller.gains import SymmetricGain
    from controller.step import ControllerConfig
    from study.population import load_population
    from study.trial import SIGNALS

    # The participant of then: drawn from the first pool (its parameters added since at their
    # defaults, which keep its behaviour of then: cues always followed, no drift, no slowing).
    first = load_population(Path(__file__).parents[1] / "data" / "population-first.toml")
    then = first.draw(np.random.default_rng([int(kw["seed"]), int(kw["participant"]), 0]))  # type: ignore[call-overload]
    old = {"controller": ControllerConfig(), "high_gain": SymmetricGain(10.0, 0.0, 10.0),
           "low_gain": SymmetricGain(4.0, 0.0, 4.0)}  # the settings of then  # fmt: skip
    # the Python loop: the test's monkeypatches of the lab and the estimator reach only it
    setup = TrialSetup(**kw, **old, participant_params=then)  # type: ignore[arg-type]
    r = run_trial(setup, compiled=False)
    h = hashlib.sha256()
    for name in SIGNALS:
        h.update(r.signals[name].tobytes())
    h.update(json.dumps([r.outcome, r.reason, r.time, r.line2_time]).encode())
    return h.hexdigest()


@pytest.mark.parametrize(("kw", "before", "now"), BEFORE_THE_LAB)
def test_the_loop_on_the_simulated_lab_gives_the_trials_of_the_loop_before_it(
    kw: dict[str, object], before: str, now: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from devices.sim.profiles import PROFILES

    # The lab of then: without the slow traction variation added to the lab profile since.
    lab = PROFILES["lab"]
    then = dataclasses.replace(lab, robot=dataclasses.replace(lab.robot, traction_std=0.0))
    monkeypatch.setitem(PROFILES, "lab", then)
    # The estimator of then: coasting on the last velocity through missing frames.
    from devices.pose import PoseEstimator, PoseFilterConfig

    coasting = PoseFilterConfig(dead_reckoning=False)
    monkeypatch.setattr("study.trial.PoseEstimator", lambda: PoseEstimator(coasting))
    assert _digest(kw) == now
    monkeypatch.setattr("study.trial.as_float32", tuple)  # the inputs as read, unrounded
    assert _digest(kw) == before


def test_a_driver_that_raises_mid_trial_still_stops_the_robots() -> None:
    """A task that raises (a driver's bug, a device error nobody turned into a fault) ends the
    trial with the exception, and the robots are told to stop first."""
    from study.lab import simulated_lab

    setup = TrialSetup(condition="NH/NV", seed=1, time_limit=5.0)
    lab = simulated_lab(setup)
    calls: list[str] = []
    inner = lab.drive

    class Breaking:
        def send(self, now_ns: int, u: tuple[float, float, float, float]) -> None:
            calls.append("send")
            if len(calls) == 300:
                raise RuntimeError("the driver broke")
            inner.send(now_ns, u)

        def stop(self, now_ns: int) -> None:
            calls.append("stop")
            inner.stop(now_ns)

        def fault(self) -> str | None:
            return None

    lab.drive = Breaking()
    with pytest.raises(RuntimeError, match="the driver broke"):
        run_trial(setup, lab=lab)
    assert calls[-1] == "stop"
    assert calls.count("send") == 300
