"""The report's statistics against values computed independently.

Sources of the expected values (each test says which it uses):
- R's documented examples: ``wilcox.test`` on the depression data of Hollander & Wolfe (1973,
  p. 29; R's ?wilcox.test: V = 40, one-sided p = 0.01953) and ``friedman.test`` on the
  RoundingTimes data (Hollander & Wolfe 1973, p. 140; R's ?friedman.test: chi-squared = 11.143,
  df = 2, p = 0.003805).
- statsmodels' ``AnovaRM`` (a separate implementation of the repeated-measures ANOVA) and its
  ``multipletests`` (Holm).
- Textbook formulas written out here with numpy: Mauchly's W and its chi-squared approximation,
  the Greenhouse-Geisser epsilon (Greenhouse & Geisser 1959), the paired t-test identity
  F = t^2 for a two-level within factor, Kendall's W from the rank sums.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from study.analysis import stats

CONDS = ["NH/NV", "H/NV", "NH/V", "H/V"]

# R: ?wilcox.test (Hollander & Wolfe 1973, p. 29): depression scale before (x) and after (y).
DEPRESSION_X = [1.83, 0.50, 1.62, 2.48, 1.68, 1.88, 1.55, 3.06, 1.30]
DEPRESSION_Y = [0.878, 0.647, 0.598, 2.05, 1.06, 1.29, 1.06, 3.14, 1.29]

# R: ?friedman.test (Hollander & Wolfe 1973, p. 140): times of 22 players rounding first base
# by three methods.
ROUNDING_TIMES = np.array(
    [
        5.40,
        5.50,
        5.55,
        5.85,
        5.70,
        5.75,
        5.20,
        5.60,
        5.50,
        5.55,
        5.50,
        5.40,
        5.90,
        5.85,
        5.70,
        5.45,
        5.55,
        5.60,
        5.40,
        5.40,
        5.35,
        5.45,
        5.50,
        5.35,
        5.25,
        5.15,
        5.00,
        5.85,
        5.80,
        5.70,
        5.25,
        5.20,
        5.10,
        5.65,
        5.55,
        5.45,
        5.60,
        5.35,
        5.45,
        5.05,
        5.00,
        4.95,
        5.50,
        5.50,
        5.40,
        5.45,
        5.55,
        5.50,
        5.55,
        5.55,
        5.35,
        5.45,
        5.50,
        5.55,
        5.50,
        5.45,
        5.25,
        5.65,
        5.60,
        5.40,
        5.70,
        5.65,
        5.55,
        6.30,
        6.30,
        6.25,
    ]
).reshape(22, 3)


def _wide(values: np.ndarray, columns: list[str] = CONDS) -> pd.DataFrame:
    idx = pd.Index([f"S{i:02d}" for i in range(len(values))], name="subject")
    return pd.DataFrame(values, index=idx, columns=columns)


def _design(seed: int, n: int = 8) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    subject = rng.normal(0, 1.0, size=(n, 1))
    effects = np.array([0.0, 0.8, 0.4, 1.5])  # NH/NV, H/NV, NH/V, H/V
    noise = rng.normal(0, 0.6, size=(n, 4)) * np.array([1.0, 1.3, 0.7, 2.0])  # not spherical
    return _wide(subject + effects + noise)


def test_wilcoxon_matches_r_on_the_depression_data() -> None:
    r = stats.wilcoxon(np.array(DEPRESSION_X), np.array(DEPRESSION_Y))
    assert r["p"] == pytest.approx(2 * 0.01953, abs=5e-5)  # R: V = 40, p = 0.01953 one-sided
    assert r["W"] == 5.0  # min(V+, V-) with V+ = 40 of 45
    assert r["r_rb"] == pytest.approx((40 - 5) / 45)
    assert r["method"].startswith("exact")


def test_friedman_matches_r_on_the_rounding_times() -> None:
    r = stats.friedman(_wide(ROUNDING_TIMES, ["round out", "narrow angle", "wide angle"]))
    assert r is not None
    assert r["Q"] == pytest.approx(11.143, abs=5e-4)
    assert r["df"] == 2
    assert r["p"] == pytest.approx(0.003805, abs=5e-7)
    assert r["kendall_W"] == pytest.approx(11.142857 / (22 * 2), rel=1e-6)


def test_kendalls_w_equals_the_rank_sum_formula_without_ties() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(9, 4))
    r = stats.friedman(_wide(x))
    ranks = np.argsort(np.argsort(x, axis=1), axis=1) + 1
    sums = ranks.sum(axis=0)
    n, k = x.shape
    s = float(np.sum((sums - sums.mean()) ** 2))
    assert r is not None
    assert r["kendall_W"] == pytest.approx(12 * s / (n**2 * (k**3 - k)))


@settings(max_examples=25, deadline=None)  # statsmodels runs gc.collect per call
@given(st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=1, max_size=12))
def test_holm_matches_statsmodels(p: list[float]) -> None:
    from statsmodels.stats.multitest import multipletests

    expected = multipletests(p, method="holm")[1]
    assert stats.holm(p) == pytest.approx(list(expected), abs=1e-12)


@pytest.mark.parametrize(("n", "m"), [(7, 6), (6, 6), (10, 6), (7, 1), (3, 3)])
def test_smallest_holm_wilcoxon_p_is_attained_by_unanimous_subjects(n: int, m: int) -> None:
    floor = stats.min_holm_wilcoxon_p(n, m)
    # every subject better in every later condition: each pair's p is the smallest possible
    k = int((1 + math.isqrt(1 + 8 * m)) // 2)
    assert k * (k - 1) // 2 == m
    x = np.arange(n)[:, None] * 0.01 + np.arange(k)[None, :] * 10.0
    rows = stats.pairwise_wilcoxon(_wide(x, [f"c{j}" for j in range(k)]))
    assert min(r["p_holm"] for r in rows) == pytest.approx(floor)
    if (n, m) == (7, 6):
        assert floor == pytest.approx(0.09375)  # 6 x 2 / 2^7: no Holm-corrected pair can pass


def test_exact_wilcoxon_handles_ties_and_zeros_by_enumeration() -> None:
    d = np.array([5.0, 5.0, -10.0, 10.0, 10.0, 15.0, 0.0])
    r = stats.wilcoxon(d, np.zeros_like(d))
    nz = d[d != 0]
    ranks = sps.rankdata(np.abs(nz))
    observed = ranks[nz > 0].sum()
    flips = np.array(list(itertools.product([0, 1], repeat=nz.size)))
    tplus = flips @ ranks
    centre = ranks.sum() / 2
    expected = np.mean(np.abs(tplus - centre) >= abs(observed - centre) - 1e-12)
    assert (r["n"], r["n_nonzero"]) == (7, 6)
    assert r["p"] == pytest.approx(expected)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_two_by_two_anova_matches_statsmodels_and_the_paired_t_identity(seed: int) -> None:
    from statsmodels.stats.anova import AnovaRM

    wide = _design(seed)
    rows = {r["effect"]: r for r in stats.rm_anova_2x2(wide)}
    long = wide.reset_index().melt(id_vars="subject", var_name="condition", value_name="y")
    long["haptic"] = long["condition"].str.startswith("H/")
    long["visual"] = long["condition"].str.endswith("/V")
    ref = AnovaRM(long, "y", "subject", within=["haptic", "visual"]).fit().anova_table
    for ours, theirs in (
        ("haptic", "haptic"),
        ("visual", "visual"),
        ("haptic x visual", "haptic:visual"),
    ):
        assert rows[ours]["F"] == pytest.approx(ref.loc[theirs, "F Value"], rel=1e-9)
        assert rows[ours]["p"] == pytest.approx(ref.loc[theirs, "Pr > F"], rel=1e-7)
        assert (rows[ours]["df1"], rows[ours]["df2"]) == (1, len(wide) - 1)
    # a two-level within factor: F is the square of the paired t on the subjects' contrasts
    h = (wide["H/NV"] + wide["H/V"]) / 2 - (wide["NH/NV"] + wide["NH/V"]) / 2
    t = sps.ttest_1samp(h, 0.0).statistic
    assert rows["haptic"]["F"] == pytest.approx(t**2, rel=1e-9)
    inter = (wide["H/V"] - wide["NH/V"]) - (wide["H/NV"] - wide["NH/NV"])
    assert rows["haptic x visual"]["F"] == pytest.approx(
        sps.ttest_1samp(inter, 0.0).statistic ** 2, rel=1e-9
    )
    f, d2 = rows["haptic"]["F"], rows["haptic"]["df2"]
    assert rows["haptic"]["partial_eta2"] == pytest.approx(f / (f + d2))


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_one_way_anova_mauchly_and_greenhouse_geisser_by_the_textbook(seed: int) -> None:
    from statsmodels.stats.anova import AnovaRM

    wide = _design(seed, n=9)
    r = stats.rm_anova_oneway(wide)
    assert r is not None
    y = wide.to_numpy()
    n, k = y.shape
    p = k - 1
    # Helmert contrasts, normalised: an orthonormal basis orthogonal to the mean, built
    # independently of the QR basis the code uses (W and epsilon do not depend on the basis)
    m = np.zeros((k, p))
    for j in range(1, k):
        m[:j, j - 1] = 1.0
        m[j, j - 1] = -float(j)
    m /= np.linalg.norm(m, axis=0)
    s = m.T @ np.cov(y, rowvar=False) @ m
    w = np.linalg.det(s) / (np.trace(s) / p) ** p
    chi2 = -(n - 1 - (2 * p * p + p + 2) / (6 * p)) * math.log(w)
    eps = np.trace(s) ** 2 / (p * np.trace(s @ s))
    assert r["mauchly_W"] == pytest.approx(w, rel=1e-6)
    # the p-value follows R's mauchly.test, which adds Anderson's second-order term to the
    # first-order chi-squared approximation; the two differ by a few thousandths at this n
    first_order = sps.chi2.sf(chi2, p * (p + 1) / 2 - 1)
    assert r["mauchly_p"] == pytest.approx(first_order, abs=0.01)
    assert r["gg_epsilon"] == pytest.approx(eps, rel=1e-6)
    long = wide.reset_index().melt(id_vars="subject", var_name="condition", value_name="y")
    ref = AnovaRM(long, "y", "subject", within=["condition"]).fit().anova_table
    F = ref.loc["condition", "F Value"]
    assert r["F"] == pytest.approx(F, rel=1e-9)
    assert r["p"] == pytest.approx(ref.loc["condition", "Pr > F"], rel=1e-7)
    assert r["p_gg"] == pytest.approx(sps.f.sf(F, eps * p, eps * p * (n - 1)), rel=1e-6)


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_anovas_agree_with_pingouin(seed: int) -> None:
    # pingouin (GPL, a test dependency only) is an independent implementation of both tables,
    # Mauchly's p with R's second-order term included
    import pingouin as pg

    wide = _design(seed, n=9)
    long = wide.reset_index().melt(id_vars="subject", var_name="condition", value_name="y")
    one = stats.rm_anova_oneway(wide)
    assert one is not None
    ref = pg.rm_anova(long, dv="y", within="condition", subject="subject", correction=True)
    row = ref.iloc[0]
    for ours, theirs in (
        ("F", "F"),
        ("p", "p_unc"),
        ("gg_epsilon", "eps"),
        ("p_gg", "p_GG_corr"),
        ("mauchly_W", "W_spher"),
        ("mauchly_p", "p_spher"),
        ("generalized_eta2", "ng2"),
    ):
        assert one[ours] == pytest.approx(float(row[theirs]), rel=1e-7), ours
    long["haptic"] = long["condition"].str.startswith("H/").map({True: "H", False: "NH"})
    long["visual"] = long["condition"].str.endswith("/V").map({True: "V", False: "NV"})
    two = {r["effect"]: r for r in stats.rm_anova_2x2(wide)}
    ref2 = pg.rm_anova(long, dv="y", within=["haptic", "visual"], subject="subject")
    for rec in ref2.to_dict("records"):
        mine = two[str(rec["Source"]).replace(" * ", " x ")]
        assert mine["F"] == pytest.approx(rec["F"], rel=1e-9)
        assert mine["p"] == pytest.approx(rec["p_unc"], rel=1e-7)
        assert mine["generalized_eta2"] == pytest.approx(rec["ng2"], rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(2, 9),
    seed=st.integers(0, 2**32 - 1),
)
def test_two_by_two_sums_of_squares_partition_the_total(n: int, seed: int) -> None:
    y = np.random.default_rng(seed).normal(0, 3, (n, 2, 2))
    ss = stats._sums_of_squares_2x2(y)
    assert sum(ss.values()) == pytest.approx(float(np.sum((y - y.mean()) ** 2)), rel=1e-9)
    assert all(v >= -1e-9 for v in ss.values())
    # adding a constant per subject changes only SS_subjects
    shifted = stats._sums_of_squares_2x2(y + np.arange(n)[:, None, None])
    for key in ("A", "B", "AB", "AS", "BS", "ABS"):
        assert shifted[key] == pytest.approx(ss[key], rel=1e-7, abs=1e-9)


def test_mauchly_is_not_reported_with_fewer_subjects_than_conditions() -> None:
    # 3 subjects, 4 conditions: the 3 x 3 covariance of the contrasts has rank 2, W = 0 always
    r = stats.rm_anova_oneway(_design(7, n=3))
    assert r is not None
    assert math.isnan(r["mauchly_W"])
    assert math.isnan(r["mauchly_p"])
    assert 1 / 3 <= r["gg_epsilon"] <= 1.0  # epsilon is still defined, within its bounds
    assert math.isfinite(r["p_gg"])


def test_mixed_model_recovers_the_cell_contrasts_of_a_balanced_design() -> None:
    # balanced (every subject every condition twice): REML fixed effects are the cell-mean
    # contrasts of the 2 x 2 design, whatever the variance components
    rng = np.random.default_rng(5)
    rows = []
    for s in range(8):
        u = rng.normal(0, 1.0)
        for c in CONDS:
            for _ in range(2):
                h, v = c.startswith("H/"), c.endswith("/V")
                y = 2.0 + u - 0.5 * h - 0.3 * v + 0.2 * h * v + rng.normal(0, 0.3)
                rows.append({"subject": f"S{s}", "condition": c, "haptic": h, "visual": v, "y": y})
    d = pd.DataFrame(rows)
    r = stats.mixed_model(d, "y")
    assert r is not None
    coef = {c["term"]: c["estimate"] for c in r["coefficients"]}
    cell = d.groupby("condition")["y"].mean()
    assert coef["Intercept"] == pytest.approx(cell["NH/NV"], abs=1e-6)
    assert coef["haptic"] == pytest.approx(cell["H/NV"] - cell["NH/NV"], abs=1e-6)
    assert coef["visual"] == pytest.approx(cell["NH/V"] - cell["NH/NV"], abs=1e-6)
    inter = cell["H/V"] - cell["NH/V"] - cell["H/NV"] + cell["NH/NV"]
    assert coef["haptic x visual"] == pytest.approx(inter, abs=1e-6)
    assert r["n_attempts"] == 64
    assert r["n_subjects"] == 8
    assert r["subject_variance"] > 0.1  # the subjects' spread (sd 1) is found


def test_wilcoxon_with_one_or_no_non_zero_difference_cannot_reject() -> None:
    one = stats.wilcoxon(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 5.0]))
    assert (one["n_nonzero"], one["p"]) == (1, 1.0)
    none = stats.wilcoxon(np.ones(4), np.ones(4))
    assert (none["n_nonzero"], none["p"]) == (0, 1.0)


def test_complete_wide_keeps_only_subjects_with_every_condition() -> None:
    long = pd.DataFrame(
        {
            "subject": ["A", "A", "B", "B", "C"],
            "condition": ["NH/NV", "H/V"] * 2 + ["NH/NV"],
            "y": [1.0, 2.0, 3.0, float("nan"), 5.0],
        }
    )
    wide = stats.complete_wide(long, "y", ["NH/NV", "H/V"])
    assert list(wide.index) == ["A"]
    assert list(wide.columns) == ["NH/NV", "H/V"]


def test_constant_data_give_no_test_rather_than_a_crash() -> None:
    w = _wide(np.ones((5, 4)))
    assert stats.rm_anova_oneway(w) is None
    assert all(math.isnan(r["F"]) for r in stats.rm_anova_2x2(w))
    fr = stats.friedman(w)
    assert fr is not None
    assert (fr["Q"], fr["p"]) == (0.0, 1.0)
    assert {r["p_holm"] for r in stats.pairwise_wilcoxon(w)} == {1.0}


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(-6, 6), min_size=2, max_size=11),
    st.lists(st.integers(-6, 6), min_size=2, max_size=11),
)
def test_exact_wilcoxon_is_scipys_permutation_test(a: list[int], b: list[int]) -> None:
    """The enumeration against scipy's own exact permutation method (ties and zeros drawn
    often: small integers), computed independently of it."""
    k = min(len(a), len(b))
    x, y = np.array(a[:k], dtype=float) * 0.5, np.array(b[:k], dtype=float) * 0.5
    r = stats.wilcoxon(x, y)
    d = (x - y)[x != y]
    if d.size < 2:
        return
    ref = sps.wilcoxon(d, zero_method="wilcox", method=sps.PermutationMethod(n_resamples=2**d.size))
    assert r["W"] == pytest.approx(float(ref.statistic))
    assert r["p"] == pytest.approx(float(ref.pvalue), rel=1e-12)
