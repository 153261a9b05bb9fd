"""Inferential statistics the seed did not do, for its 2 x 2 within-subject design.

- Repeated-measures ANOVA, haptic x visual (both main effects and the interaction; each factor
  has two levels, so sphericity holds trivially), and the one-way four-level view with Mauchly's
  test and the Greenhouse-Geisser correction (pingouin's ``rm_anova``). Effect sizes: partial
  eta squared ``F df1 / (F df1 + df2)`` and pingouin's generalised eta squared.
- Friedman's test (chi-squared approximation with the tie correction, scipy) with Kendall's
  ``W = Q / (n (k - 1))``; pairwise Wilcoxon signed-rank tests (scipy), Holm-corrected.
  The Wilcoxon p-value is exact: the permutation distribution over all 2^n sign assignments of
  the ranked differences, which stays exact with ties; zero differences are dropped first
  (Wilcoxon's convention). Above 16 pairs the normal approximation (with the tie correction, no
  continuity correction) is used. The method is stated beside every result.
- A linear mixed model (statsmodels ``MixedLM``, REML) on attempts, ``y ~ haptic * visual`` with a
  random intercept per subject, for when attempts per subject differ.

Small samples: with n pairs the smallest two-sided Wilcoxon p is 2 / 2^n, so after Holm over m
comparisons the smallest attainable p is ``min(1, m 2^(1 - n))`` (0.094 for n = 7, m = 6); the
report says when this cannot reach the significance level.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

ALPHA = 0.05
EXACT_MAX_PAIRS = 16


def complete_wide(long: pd.DataFrame, dv: str, conditions: Sequence[str]) -> pd.DataFrame:
    """Subjects x conditions of ``dv`` (one value per subject and condition: the mean if several),
    keeping only subjects with a finite value in every condition."""
    sub = long[long["condition"].isin(conditions)][["subject", "condition", dv]]
    sub = sub[np.isfinite(sub[dv].astype(float))]
    wide = sub.pivot_table(index="subject", columns="condition", values=dv, aggfunc="mean")
    wide = wide.reindex(columns=list(conditions))
    return wide.dropna()


def partial_eta_squared(F: float, df1: float, df2: float) -> float:
    return F * df1 / (F * df1 + df2) if math.isfinite(F) else math.nan


def rm_anova_2x2(wide: pd.DataFrame) -> list[dict[str, Any]]:
    """Haptic x visual repeated-measures ANOVA on a subjects x (NH/NV, H/NV, NH/V, H/V) table."""
    import pingouin as pg

    n = len(wide)
    if n < 2:
        return []
    long = wide.reset_index().melt(id_vars="subject", var_name="condition", value_name="y")
    long["haptic"] = long["condition"].str.startswith("H/").map({True: "H", False: "NH"})
    long["visual"] = long["condition"].str.endswith("/V").map({True: "V", False: "NV"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = pg.rm_anova(long, dv="y", within=["haptic", "visual"], subject="subject")
    out = []
    for rec in table.to_dict("records"):
        F, df1, df2 = float(rec["F"]), float(rec["ddof1"]), float(rec["ddof2"])
        out.append(
            {
                "effect": str(rec["Source"]).replace(" * ", " x "),
                "n": n,
                "F": F,
                "df1": df1,
                "df2": df2,
                "p": float(rec["p_unc"]),
                "partial_eta2": partial_eta_squared(F, df1, df2),
                "generalized_eta2": float(rec["ng2"]),
            }
        )
    return out


def rm_anova_oneway(wide: pd.DataFrame) -> dict[str, Any] | None:
    """One-way repeated-measures ANOVA over the conditions, with Mauchly's test and the
    Greenhouse-Geisser epsilon and corrected p."""
    import pingouin as pg

    n, k = wide.shape
    if n < 3 or k < 2:
        return None
    y = wide.to_numpy(dtype=float)
    if np.allclose(y - y.mean(axis=1, keepdims=True), 0.0):
        return None  # no subject's values differ between conditions: nothing to test
    long = wide.reset_index().melt(id_vars="subject", var_name="condition", value_name="y")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = pg.rm_anova(
            long, dv="y", within="condition", subject="subject", correction=True, detailed=True
        )
    eff, err = t.iloc[0], t.iloc[1]
    F, df1, df2 = float(eff["F"]), float(eff["DF"]), float(err["DF"])
    # With fewer subjects than conditions the contrasts' covariance is singular: Mauchly's W is
    # 0 by construction, not evidence against sphericity, so the test is not reported.
    spherical_test = n >= k
    return {
        "n": n,
        "k": k,
        "F": F,
        "df1": df1,
        "df2": df2,
        "p": float(eff["p_unc"]),
        "gg_epsilon": float(eff["eps"]),
        "p_gg": float(eff["p_GG_corr"]),
        "mauchly_W": float(eff["W_spher"]) if spherical_test else math.nan,
        "mauchly_p": float(eff["p_spher"]) if spherical_test else math.nan,
        "partial_eta2": partial_eta_squared(F, df1, df2),
        "generalized_eta2": float(eff["ng2"]),
    }


def friedman(wide: pd.DataFrame) -> dict[str, Any] | None:
    """Friedman's chi-squared (tie-corrected) and Kendall's W over the conditions."""
    from scipy import stats

    n, k = wide.shape
    if n < 2 or k < 3:
        return None
    cols = [wide[c].to_numpy(dtype=float) for c in wide.columns]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        q, p = stats.friedmanchisquare(*cols)
    q = float(q)
    if not math.isfinite(q):  # every subject gave the same value everywhere
        q, p = 0.0, 1.0
    return {
        "n": n,
        "k": k,
        "Q": q,
        "df": k - 1,
        "p": float(p),
        "kendall_W": q / (n * (k - 1)),
        "method": "chi-squared approximation, tie-corrected",
        "min_p": float(stats.chi2.sf(n * (k - 1), k - 1)),
    }


def wilcoxon(x: np.ndarray, y: np.ndarray) -> dict[str, Any]:
    """Two-sided Wilcoxon signed-rank test of paired x, y (see the module's note on the method)."""
    from scipy import stats

    d = np.asarray(x, dtype=float) - np.asarray(y, dtype=float)
    n, nz = int(d.size), int(np.count_nonzero(d))
    if nz == 0:
        return {
            "n": n,
            "n_nonzero": 0,
            "W": 0.0,
            "p": 1.0,
            "r_rb": 0.0,
            "method": "all differences zero",
        }
    if nz <= EXACT_MAX_PAIRS:
        method: Any = stats.PermutationMethod(n_resamples=2**nz)
        name = f"exact (all 2^{nz} sign assignments; ties kept, zeros dropped)"
    else:
        method, name = "asymptotic", "normal approximation, tie-corrected, no continuity correction"
    d = d[d != 0]  # Wilcoxon's convention; and with zeros kept scipy would need 2^n_all flips
    ranks = stats.rankdata(np.abs(d))
    plus, minus = float(ranks[d > 0].sum()), float(ranks[d < 0].sum())
    if nz == 1:  # both sign assignments are as extreme as the observed one
        return {"n": n, "n_nonzero": 1, "W": min(plus, minus), "p": 1.0,
                "r_rb": (plus - minus) / (plus + minus), "method": name}  # fmt: skip
    res = stats.wilcoxon(d, zero_method="wilcox", method=method)
    return {
        "n": n,
        "n_nonzero": nz,
        "W": float(res.statistic),
        "p": float(res.pvalue),
        "r_rb": (plus - minus) / (plus + minus),
        "method": name,
    }


def holm(p: Sequence[float]) -> list[float]:
    """Holm-adjusted p-values: the k-th smallest times (m - k + 1), made monotone, capped at 1.

    Written out because statsmodels' ``multipletests`` runs the garbage collector on every call
    (0.1 s each here); the tests check this against it."""
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i])
    out = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * float(p[i])))
        out[i] = running
    return out


def min_holm_wilcoxon_p(n: int, m: int) -> float:
    """Smallest Holm-adjusted two-sided Wilcoxon p attainable with n pairs and m comparisons."""
    return min(1.0, m * 2.0 ** (1 - n)) if n > 0 else 1.0


def pairwise_wilcoxon(wide: pd.DataFrame) -> list[dict[str, Any]]:
    """Every pair of conditions, Holm-corrected across the pairs."""
    pairs = list(itertools.combinations(wide.columns, 2))
    if len(wide) < 1:
        return []
    rows = []
    for a, b in pairs:
        r = wilcoxon(wide[a].to_numpy(), wide[b].to_numpy())
        rows.append({"a": a, "b": b, **r, "median_diff": float(np.median(wide[a] - wide[b]))})
    adjusted = holm([r["p"] for r in rows])
    for r, padj in zip(rows, adjusted, strict=True):
        r["p_holm"] = padj
    return rows


def mixed_model(attempts: pd.DataFrame, dv: str) -> dict[str, Any] | None:
    """``dv ~ haptic * visual + (1 | subject)`` by REML on every attempt with a finite ``dv``."""
    import statsmodels.formula.api as smf

    d = attempts[["subject", "haptic", "visual", dv]].copy()
    d = d[np.isfinite(d[dv].astype(float))]
    if d["subject"].nunique() < 2 or len(d) < 6:
        return None
    d["haptic"] = d["haptic"].astype(int)
    d["visual"] = d["visual"].astype(int)
    d["y"] = d[dv].astype(float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            fit = smf.mixedlm("y ~ haptic * visual", d, groups=d["subject"]).fit(reml=True)
        except (ValueError, np.linalg.LinAlgError) as exc:
            return {"error": str(exc), "n_attempts": len(d), "n_subjects": d["subject"].nunique()}
    coef = []
    with warnings.catch_warnings():  # the standard errors are computed lazily, here
        warnings.simplefilter("ignore")
        for name in fit.fe_params.index:
            coef.append(
                {
                    "term": name.replace(":", " x "),
                    "estimate": float(fit.fe_params[name]),
                    "se": float(fit.bse_fe[name]),
                    "z": float(fit.tvalues[name]),
                    "p": float(fit.pvalues[name]),
                }
            )
    return {
        "n_attempts": len(d),
        "n_subjects": int(d["subject"].nunique()),
        "attempts_per_subject": sorted(set(d.groupby("subject").size().tolist())),
        "subject_variance": float(fit.cov_re.iloc[0, 0]),
        "residual_variance": float(fit.scale),
        "converged": bool(fit.converged),
        "coefficients": coef,
    }
