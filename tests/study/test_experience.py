"""What a trial was like for its participant, and synthetic forms answered from it (never from the
condition's name): reversal counts checked on signals with a known count, the measures on
constructed signals, the ratings' direction, and whole trials and sessions."""

from __future__ import annotations

import inspect
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from study import experience
from study.experience import (
    REVERSAL_GAP,
    experience_of,
    from_record,
    reversals,
    synthetic_survey,
    synthetic_tlx,
    tlx_from_experience,
)
from study.trial import TrialSetup, run_trial


@given(
    st.integers(min_value=1, max_value=20),
    st.floats(min_value=1.5 * REVERSAL_GAP, max_value=0.05),
)
def test_a_sine_reverses_twice_a_period(periods: int, amplitude: float) -> None:
    t = np.linspace(0.0, periods, 200 * periods + 1)
    # from 0 up: an extreme at a quarter and three quarters of every period, each swung back
    # from by the amplitude (the last by the rise to 0 at the end)
    assert reversals(amplitude * np.sin(2 * math.pi * t)) == 2 * periods


@given(st.lists(st.floats(min_value=-0.5, max_value=0.5), min_size=2, max_size=200))
def test_reversals_within_the_gap_do_not_count(values: list[float]) -> None:
    x = np.array(values) * REVERSAL_GAP * 0.99  # every excursion smaller than the gap
    assert reversals(x) == 0
    assert reversals(np.array(values)) <= len(values) - 2  # at most one per inner sample


def _signals(seconds: float = 20.0, rate: float = 500.0, d: float = 0.01) -> dict[str, np.ndarray]:
    t = np.arange(0.0, seconds, 1.0 / rate)
    zero = np.zeros_like(t)
    xh = 0.01 * np.sin(2 * math.pi * 0.2 * t)  # 0.2 Hz: 24 reversals a minute
    return {"t": t, "dx": np.full_like(t, d), "dy": zero, "ew": np.full_like(t, 0.05), "xh": xh}


def test_the_measures_of_constructed_signals() -> None:
    s = _signals()
    exp = experience_of(s, 10.0, 60.0, 100.0, {"felt_force_rms": 1.5})
    assert exp["mismatch_rms"] == pytest.approx(0.01)
    assert exp["tracking_rms"] == pytest.approx(0.05)
    assert exp["time_pressure"] == pytest.approx(0.6)
    assert exp["felt_force_rms"] == 1.5
    # 10 s from line 2 on at 0.2 Hz: 4 reversals (the last swing cut off) over 1/6 minute
    assert exp["reversal_rate"] == pytest.approx(4 / (9.998 / 60.0), rel=0.01)


def test_ratings_grow_with_what_went_wrong() -> None:
    calm = experience_of(_signals(d=0.002), 0.0, 60.0, 100.0)
    rough = experience_of(_signals(d=0.04), 0.0, 60.0, 100.0)
    a, b = tlx_from_experience(calm, 0), tlx_from_experience(rough, 0)
    assert b["mental"] > a["mental"]
    assert b["frustration"] > a["frustration"]
    assert b["physical"] == a["physical"]  # the same forces
    failed = tlx_from_experience(calm, 2)
    assert all(failed[k] >= a[k] for k in a)
    assert failed["performance"] > a["performance"]
    pushed = tlx_from_experience({**calm, "hand_force_rms": 4.0}, 0)
    assert pushed["physical"] > a["physical"]
    assert pushed["effort"] > a["effort"]


def test_the_forms_never_see_the_condition() -> None:
    """No argument of the rating functions names a condition or a cue."""
    for fn in (tlx_from_experience, synthetic_tlx, synthetic_survey, experience_of):
        names = set(inspect.signature(fn).parameters)
        assert not names & {"haptic", "visual", "condition", "cue"}, fn
    src = inspect.getsource(experience)
    assert "haptic" not in src.replace("haptic cue", "")
    assert ".visual" not in src


@settings(max_examples=50, deadline=None)
@given(
    st.floats(min_value=0.0, max_value=0.2),
    st.integers(min_value=0, max_value=5),
    st.floats(min_value=-30.0, max_value=30.0),
)
def test_ratings_are_on_the_forms_scale(d: float, failures: int, bias: float) -> None:
    exp = {"mismatch_rms": d, "tracking_rms": d * 3, "hand_force_rms": d * 100}
    r = synthetic_tlx(np.random.default_rng(1), exp, failures, bias)
    assert set(r) == {"mental", "physical", "temporal", "performance", "effort", "frustration"}
    assert all(0 <= v <= 100 and v % 5 == 0 for v in r.values())


def test_the_survey_rates_the_smoother_condition_more_helpful() -> None:
    calm = {"mismatch_rms": 0.005, "reversal_rate": 10.0}
    rough = {"mismatch_rms": 0.06, "reversal_rate": 40.0}
    got = synthetic_survey(np.random.default_rng(3), {"X": (calm, 0), "Y": (rough, 2)}, 0.0)
    assert got["X"]["helpfulness"] < got["Y"]["helpfulness"]  # smaller is better
    assert got["X"]["satisfaction"] < got["Y"]["satisfaction"]


def test_a_record_of_before_experience_still_answers() -> None:
    rec = {"metrics_degraded": {"d_rms": 0.02, "ew_rms": 0.04}}
    assert from_record(rec) == {"mismatch_rms": 0.02, "tracking_rms": 0.04}
    assert from_record({"experience": {"mismatch_rms": 0.1}}) == {"mismatch_rms": 0.1}


def test_a_trial_carries_what_its_synthetic_participant_lived() -> None:
    r = run_trial(TrialSetup(condition="H/NV", seed=2, participant=3, time_limit=20.0))
    exp = r.experience
    assert exp is not None
    assert exp["mismatch_rms"] == pytest.approx(r.metrics_degraded.d_rms)  # type: ignore[union-attr]
    assert exp["felt_force_rms"] > 0.0  # the haptic cue pushed its hand
    assert exp["hand_force_rms"] > 0.0
    assert exp["time_pressure"] == pytest.approx(r.time / 20.0)
    quiet = run_trial(TrialSetup(condition="NH/NV", seed=2, participant=3, time_limit=20.0))
    assert quiet.experience is not None
    assert quiet.experience["felt_force_rms"] == 0.0  # no force on the hand without the cue
    # a trial that does not degrade at line 2 is lived (and rated) whole, as its forms ask
    whole = run_trial(
        TrialSetup(condition="H/NV", seed=2, participant=3, time_limit=20.0, degrade=False)
    )
    assert whole.line2_time is not None
    assert whole.experience is not None
    assert whole.experience["mismatch_rms"] == pytest.approx(whole.metrics.d_rms)
    assert whole.experience["mismatch_rms"] != pytest.approx(whole.metrics_degraded.d_rms)  # type: ignore[union-attr]


def test_a_synthetic_sessions_forms_come_from_its_records(demo_study) -> None:  # type: ignore[no-untyped-def]
    """Each TLX file of the demo's study equals the ratings its condition's last attempt record
    gives (the session's generator and bias), and every synthetic record carries its experience."""
    from study.session import _bias
    from study.subjects import load_plan

    data = demo_study.data
    forms = sorted(data.glob("*/tlx-*.json"))
    assert len(forms) >= 8
    for f in forms:
        tlx = json.loads(f.read_text())
        plan = load_plan(data, tlx["subject"])
        cdir = f.parent / tlx["condition"].replace("/", "-")
        recs = [json.loads(p.read_text()) for p in sorted(cdir.glob("attempt-*.json"))]
        assert all("experience" in r for r in recs if r["outcome"] != "aborted")
        ci = list(plan.order).index(tlx["condition"])
        again = synthetic_tlx(
            np.random.default_rng([plan.trial_seeds[ci], 5]),
            recs[-1]["experience"],
            tlx["failures"],
            _bias(plan),
        )
        assert tlx["ratings"] == again
