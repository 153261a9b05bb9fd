"""The permutation test of each compared cell (study.analysis.permute), checked against a brute
force written here: every split of the pooled subjects enumerated with itertools, each split's
cell computed from the cells' definitions written out here (the report's own pooling is checked
against them too), and the two-sided p-value taken from its definition; Holm's adjustment
against a step-down written here (the report's holm, which it uses, is checked against
statsmodels' in test_stats.py); and the test's level by simulation (an exact permutation test
rejects a true null at most alpha of the time)."""

from __future__ import annotations

import itertools
import math
import statistics

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import permutation_test

from study.analysis.permute import (
    ALPHA,
    CellTest,
    Sample,
    answer_samples,
    cell_test,
    cell_tests,
    smallest_p,
    splits,
    summary,
    table_samples,
)
from study.analysis.tables import _pool, pool

HOWS = ("rms", "avemax", "mean", "max", "min", "std")


def _cell(values: np.ndarray, weights: np.ndarray, how: str) -> float:
    """The cell by its definition (study/analysis/tables.py's docstring), written here: the RMS
    pooled over each value's samples, the mean of the maxima or of the times, their largest,
    smallest or sample standard deviation."""
    v, w = [float(x) for x in values], [float(x) for x in weights]
    if how == "rms":
        return math.sqrt(sum(wi * vi * vi for vi, wi in zip(v, w, strict=True)) / sum(w))
    if how in ("avemax", "mean"):
        return statistics.fmean(v)
    if how == "std":
        return statistics.stdev(v)
    return max(v) if how == "max" else min(v)


def _brute_force_p(a: Sample, b: Sample) -> float:
    """Every split of the pooled subjects into the two sizes; the cell's difference over each,
    by the report's pooling; p = 2 min(P(T >= t), P(T <= t)), capped at 1."""
    values = np.concatenate([a.values, b.values])
    weights = np.concatenate([a.weights, b.weights])
    n1, everyone = a.values.size, range(a.values.size + b.values.size)

    def diff(first: tuple[int, ...]) -> float:
        rest = [i for i in everyone if i not in first]
        mine, other = list(first), rest
        return _cell(values[mine], weights[mine], a.how) - _cell(
            values[other], weights[other], a.how
        )

    observed = diff(tuple(range(n1)))
    null = np.array([diff(c) for c in itertools.combinations(everyone, n1)])
    tie = 1e-9 * np.max(np.abs(values))  # sums in another order: ties within rounding
    greater = np.mean(null >= observed - tie)
    less = np.mean(null <= observed + tie)
    return min(1.0, 2.0 * min(greater, less))


# values from a few levels as well as any: ties (equal answers, equal maxima) are common in real
# cells, and a split's difference then equals the observed one up to rounding
levels = st.sampled_from([0.5, 1.0, 1.5]) | st.floats(0.5, 2.0)
samples = st.integers(2, 5).flatmap(lambda n: st.lists(levels, min_size=n, max_size=n))


@settings(max_examples=40, deadline=None)
@given(
    how=st.sampled_from(HOWS),
    ours=samples,
    theirs=samples,
    weights=st.lists(st.integers(500, 5000), min_size=10, max_size=10),
)
def test_the_exact_test_is_the_brute_force_over_every_split(
    how: str, ours: list[float], theirs: list[float], weights: list[int]
) -> None:
    w = np.array(weights, dtype=float)
    a = Sample(np.array(ours), w[: len(ours)], how)
    b = Sample(np.array(theirs), w[len(ours) : len(ours) + len(theirs)], how)
    assert splits(len(ours), len(theirs)) <= 252  # every split enumerated: an exact test
    got = cell_test(a, b, (0,))
    assert got == pytest.approx(_brute_force_p(a, b), abs=1e-12)
    # the pooling the test shuffles is the report's cell, and both are the definition
    assert float(pool(a.values, a.weights, how)) == pytest.approx(
        _cell(a.values, a.weights, how), rel=1e-12
    )
    metric = "T" if how in ("mean", "min", "max", "std") else "x"
    frame = pd.DataFrame({"time_s": a.values, "x_rms": a.values, "x_max": a.values, "n": a.weights})
    assert _pool(frame, metric, how) == pytest.approx(_cell(a.values, a.weights, how), rel=1e-12)
    # two-sided: which study is "ours" does not matter
    assert cell_test(b, a, (0,)) == pytest.approx(got, abs=1e-12)


def test_a_study_against_itself_has_p_1_and_a_clear_difference_is_found() -> None:
    rng = np.random.default_rng(3)
    v = rng.normal(2.0, 0.3, 8)
    same = Sample(v, np.ones(8), "mean")
    assert cell_test(same, same, (1,)) == pytest.approx(1.0)
    # ten subjects each, the means 5 standard deviations apart: 184756 splits, 9999 drawn
    a = Sample(rng.normal(2.0, 0.2, 10), np.ones(10), "mean")
    b = Sample(rng.normal(3.0, 0.2, 10), np.ones(10), "mean")
    p = cell_test(a, b, (2,))
    assert p <= 2.0 / (9999 + 1) + 1e-12  # beyond every one of the random splits
    assert cell_test(a, b, (2,)) == p  # its seed is fixed: the same p every time
    # closer means: the random splits' p-value is scipy's own, (count + 1) / (9999 + 1) twice
    c = Sample(a.values + 0.08, np.ones(10), "mean")
    ours = cell_test(a, c, (4,))
    scipy_p = permutation_test(
        (a.values, c.values),
        lambda x, y, axis: np.mean(x, axis) - np.mean(y, axis),
        n_resamples=9999,
        vectorized=True,
        rng=np.random.default_rng([4]),
    ).pvalue
    assert 0.001 < ours < 1.0
    assert ours == pytest.approx(scipy_p, rel=1e-12)


def test_a_true_null_is_rejected_at_most_alpha_of_the_time() -> None:
    """Both studies' subjects drawn from one population: the exact test rejects at most alpha
    of the time (its level), within 3 standard errors of 300 trials."""
    rng = np.random.default_rng(11)
    rejected = 0
    trials = 300
    for k in range(trials):
        a = Sample(rng.lognormal(0.0, 0.4, 6), rng.integers(800, 1200, 6).astype(float), "rms")
        b = Sample(rng.lognormal(0.0, 0.4, 6), rng.integers(800, 1200, 6).astype(float), "rms")
        rejected += cell_test(a, b, (k,)) < ALPHA
    assert rejected / trials <= ALPHA + 3.0 * math.sqrt(ALPHA * (1 - ALPHA) / trials)


def test_nothing_to_shuffle_is_not_tested() -> None:
    one = Sample(np.array([1.0]), np.array([100.0]), "rms")
    assert math.isnan(cell_test(one, one, (0,)))  # one run each (Table 1 of one user)
    two = Sample(np.array([1.0, 2.0]), np.ones(2), "std")
    assert math.isnan(cell_test(two, one, (0,)))  # one value on a side
    assert math.isfinite(cell_test(two, two, (0,)))
    bad = Sample(np.array([1.0, math.nan]), np.ones(2), "mean")
    assert math.isnan(cell_test(bad, two, (0,)))
    assert summary((CellTest("r", "NH/NV", math.nan, math.nan, 2),), lambda r, c: 1.0) == [
        "beyond the subjects' spread: no cell can be tested (each study needs two subjects or "
        "more in a cell, two runs in Table 1)"
    ]


def test_holm_over_a_table_is_the_hand_written_step_down() -> None:
    rng = np.random.default_rng(5)
    keys = [(f"row {i}", "H/V") for i in range(6)]
    ours, theirs = {}, {}
    for i, key in enumerate(keys):
        shift = 0.25 * i  # from no difference to a large one
        ours[key] = Sample(rng.normal(1.0, 0.1, 7), np.ones(7), "mean")
        theirs[key] = Sample(rng.normal(1.0 + shift, 0.1, 7), np.ones(7), "mean")
    tests = cell_tests(ours, theirs, [*keys, ("missing", "H/V")])
    assert math.isnan(tests[-1].p)  # a cell one study lacks
    assert math.isnan(tests[-1].p_holm)
    p = np.array([t.p for t in tests[:-1]])
    order = np.argsort(p)
    m = p.size
    hand = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, (m - rank) * p[i])
        hand[i] = min(1.0, running)
    assert [t.p_holm for t in tests[:-1]] == pytest.approx(list(hand), rel=1e-12)
    assert [t.splits for t in tests[:-1]] == [math.comb(14, 7)] * 6
    differ = [t for t in tests if t.differs]
    assert differ
    assert all(t.p_holm < ALPHA for t in differ)
    lines = summary(tests, lambda r, c: 2.0)
    assert lines[0].startswith(f"beyond the subjects' spread: {len(differ)} of 6 cells")
    assert len(lines) == 1 + len(differ)
    assert all("ours / ref = 2.00" in line for line in lines[1:])


def test_too_few_subjects_are_said_to_be_too_few() -> None:
    # four subjects each: 70 splits, the smallest p 2/70, and Holm over 48 cells asks 0.05/48
    tests = [CellTest(f"r{i}", "H/V", 0.5, 1.0, 70) for i in range(48)]
    assert smallest_p(tests) == pytest.approx(2 / 70)
    head, why = summary(tests, lambda r, c: 1.0)
    assert head.startswith("beyond the subjects' spread: 0 of 48 cells")
    assert "no cell can: the smallest p a cell can reach is 0.029" in why
    assert "Holm over 48 cells asks for 0.001" in why


def test_samples_come_from_the_measured_attempts_and_the_answers() -> None:
    metrics = [f"{m}_{k}" for m in ("eL", "ev", "ew", "d") for k in ("rms", "max")]
    errors = {name: [1.0, 2.0, 3.0, 4.0] for name in metrics}
    measured = pd.DataFrame(
        {
            "subject": ["A", "B", "A", "B"],
            "condition": ["H/V", "H/V", "NH/NV", "NH/NV"],
            "time_s": [70.0, 80.0, 90.0, 95.0],
            "n": [100, 300, 200, 200],
            **errors,
        }
    )
    got = table_samples(measured, 2)
    assert len(got) == 12 * 2  # every row of Table 2 in both conditions
    rms = got[("|eL|RMS (m)", "H/V")]
    assert rms.how == "rms"
    assert list(rms.values) == [1.0, 2.0]
    assert list(rms.weights) == [100, 300]
    assert float(pool(rms.values, rms.weights, "rms")) == pytest.approx(
        math.sqrt((100 * 1 + 300 * 4) / 400)
    )
    assert list(got[("TSTDV (s)", "NH/NV")].values) == [90.0, 95.0]
    assert got[("TSTDV (s)", "NH/NV")].how == "std"
    assert got[("||d||AVE-MAX (m)", "NH/NV")].how == "avemax"
    assert len(table_samples(measured, 1)) == 8 * 2
    answers = pd.DataFrame(
        {"subject": ["A", "B"], "condition": ["H/V"] * 2, "row": ["TLX raw"] * 2, "value": [40, 60]}
    )
    forms = answer_samples(answers)
    assert list(forms[("TLX raw", "H/V")].values) == [40.0, 60.0]
    assert forms[("TLX raw", "H/V")].how == "mean"
