"""The compiled trial loop gives the Python loop's trials, bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from study.trial import CONDITIONS, SIGNALS, TrialError, TrialResult, TrialSetup, run_trial
from study.trial import participant_params as drawn


def same(a: TrialResult, b: TrialResult) -> None:
    """Every recorded signal to the bit, the outcome, the metrics and what was lived."""
    for name in SIGNALS:
        x, y = a.signals[name], b.signals[name]
        assert x.shape == y.shape, name
        assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), name
    assert a.summary() == b.summary()
    assert a.experience == b.experience


def both(setup: TrialSetup) -> tuple[TrialResult, TrialResult]:
    return run_trial(setup, compiled=True), run_trial(setup, compiled=False)


@settings(max_examples=12, deadline=None)
@given(
    st.sampled_from(list(CONDITIONS)),
    st.integers(1, 10_000),
    st.integers(1, 30),
    st.sampled_from(["lab", "ideal"]),
    st.floats(3.0, 25.0),
)
def test_short_trials_are_the_python_loops(
    condition: str, seed: int, participant: int, profile: str, limit: float
) -> None:
    setup = TrialSetup(
        condition=condition, seed=seed, participant=participant, profile=profile,
        time_limit=limit,
    )  # fmt: skip
    compiled, python = both(setup)
    assert python.outcome in ("timeout", "collision")  # short: no time to reach the finish
    same(compiled, python)


@pytest.mark.parametrize("condition", list(CONDITIONS))
def test_whole_trials_with_the_gain_degradation_are_the_python_loops(condition: str) -> None:
    compiled, python = both(TrialSetup(condition=condition, seed=3, participant=2))
    assert python.outcome == "success"
    assert python.line2_time is not None
    same(compiled, python)


def test_a_collision_is_the_python_loops() -> None:
    # a driver who keeps looking away: its lapses put the robots into a wall or a box
    p = dataclasses.replace(drawn(5, 1), lapse_rate=30.0, lapse_duration=4.0)
    setup = TrialSetup(condition="NH/NV", seed=5, participant=1, participant_params=p)
    compiled, python = both(setup)
    assert python.outcome == "collision", python.reason
    assert compiled.reason == python.reason
    same(compiled, python)


@pytest.mark.parametrize("sliding", [0.0, 1.0])
def test_a_noisy_view_is_the_python_loops(sliding: float) -> None:
    # the angles read with noise (the rng's draws between the lapse's and the hand's), on the
    # route's samples (the driver of before) or sliding between them
    p = dataclasses.replace(drawn(7, 3), view_noise=0.006, sliding_points=sliding)
    setup = TrialSetup(condition="NH/V", seed=7, participant=3, participant_params=p,
                       time_limit=20.0)  # fmt: skip
    same(*both(setup))


@pytest.mark.parametrize("activation", [0.0, 0.1])
def test_the_hands_activation_is_the_python_loops(activation: float) -> None:
    # the pools' drivers pull through a 40 ms activation; none (the driver of before) and a
    # slow one are the Python loop's too
    p = dataclasses.replace(drawn(4, 2), activation_time=activation)
    setup = TrialSetup(condition="H/V", seed=4, participant=2, participant_params=p,
                       time_limit=20.0)  # fmt: skip
    same(*both(setup))


@pytest.mark.parametrize("condition", ["H/NV", "H/V"])
def test_a_driver_reading_the_line_off_the_force_is_the_python_loops(condition: str) -> None:
    # the expert's style: in H/NV it steers onto the line across the force it feels (a low
    # threshold, so it reads it often), in H/V onto the line it sees; its expectation too
    p = dataclasses.replace(drawn(6, 2), felt_line=0.05, caution=1.0, cue_expectation=1.0,
                            cue_threshold=0.002, steer_to_cue=1.0)  # fmt: skip
    setup = TrialSetup(condition=condition, seed=6, participant=2, participant_params=p,
                       time_limit=20.0)  # fmt: skip
    same(*both(setup))


@pytest.mark.parametrize("condition", ["NH/NV", "H/NV", "NH/V"])
def test_a_driver_who_predicts_is_the_python_loops(condition: str) -> None:
    # predict_ahead, with the caution that reads the same expectation: no cue (its whole
    # command expected), the force's line, the line it sees
    p = dataclasses.replace(drawn(6, 2), predict_ahead=0.4, caution=2.0, cue_expectation=1.0)
    setup = TrialSetup(condition=condition, seed=6, participant=2, participant_params=p,
                       time_limit=20.0)  # fmt: skip
    same(*both(setup))


@pytest.mark.parametrize(("condition", "traction"), [("NH/NV", 0.0), ("H/V", 0.03)])
def test_a_lab_with_the_wheels_speed_error_is_the_python_loops(
    condition: str, traction: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a lab whose wheels' servos add an error (with or without the traction), as probed in
    # docs/calibration.md; whole runs (one ends at the finish, one in a wall), through the
    # start and the stops, where the error fades
    from devices.sim.profiles import PROFILES

    lab = PROFILES["lab"]
    robot = dataclasses.replace(lab.robot, traction_std=traction, speed_error_std=0.16)
    monkeypatch.setitem(PROFILES, "servo", dataclasses.replace(lab, name="servo", robot=robot))
    compiled, python = both(TrialSetup(condition=condition, seed=3, participant=2, profile="servo"))
    assert python.outcome == ("success" if traction == 0.0 else "collision")
    same(compiled, python)
    plain = run_trial(TrialSetup(condition=condition, seed=3, participant=2), compiled=True)
    assert python.metrics != plain.metrics  # the error is there


def test_a_plain_trial_runs_compiled_by_default_and_others_do_not(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import study.kernel.loop as kernel

    calls: list[TrialSetup] = []
    real = kernel.compiled_trial

    def spy(setup: TrialSetup, log: object = None) -> TrialResult:
        calls.append(setup)
        result: TrialResult = real(setup, log)  # type: ignore[arg-type]
        return result

    monkeypatch.setattr(kernel, "compiled_trial", spy)
    setup = TrialSetup(time_limit=2.0)
    run_trial(setup)
    assert calls == [setup]
    run_trial(setup, on_status=lambda status: None)  # a console: the Python loop
    assert calls == [setup]
    with pytest.raises(TrialError, match="compiled"):
        run_trial(setup, compiled=True, on_status=lambda status: None)
