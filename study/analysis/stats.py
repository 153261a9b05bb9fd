"""Inferential statistics the seed did not do, for its 2 x 2 within-subject design.

- Repeated-measures ANOVA, haptic x visual (both main effects and the interaction; each factor
  has two levels, so sphericity holds trivially), and the one-way four-level view with Mauchly's
  test and the Greenhouse-Geisser correction, computed here from the sums of squares (numpy,
  scipy's F and chi-squared tails; the tests check them against statsmodels' ``AnovaRM``, the
  textbook formulas and pingouin). Effect sizes: partial eta squared ``F df1 / (F df1 + df2)``
  and generalised eta squared (Bakeman 2005).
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


def _sums_of_squares_2x2(y: np.ndarray) -> dict[str, float]:
    """Sums of squares of a two-factor within-subject design, ``y[subject, a, b]``.

    The textbook decomposition (Maxwell and Delaney, *Designing Experiments and Analyzing Data*,
    ch. 12): each effect's SS from the marginal means, each error term the effect-by-subject
    interaction, and ``total = S + A + B + AB + AS + BS + ABS``.
    """
    n, na, nb = y.shape
    g = y.mean()
    m_s = y.mean(axis=(1, 2))
    m_a = y.mean(axis=(0, 2))
    m_b = y.mean(axis=(0, 1))
    m_ab = y.mean(axis=0)
    m_as = y.mean(axis=2)  # subject x a
    m_bs = y.mean(axis=1)  # subject x b
    ss: dict[str, float] = {
        "S": na * nb * float(np.sum((m_s - g) ** 2)),
        "A": n * nb * float(np.sum((m_a - g) ** 2)),
        "B": n * na * float(np.sum((m_b - g) ** 2)),
    }
    ss["AB"] = n * float(np.sum((m_ab - g) ** 2)) - ss["A"] - ss["B"]
    ss["AS"] = nb * float(np.sum((m_as - g) ** 2)) - ss["S"] - ss["A"]
    ss["BS"] = na * float(np.sum((m_bs - g) ** 2)) - ss["S"] - ss["B"]
    total = float(np.sum((y - g) ** 2))
    ss["ABS"] = total - sum(ss.values())
    return ss


def rm_anova_2x2(wide: pd.DataFrame) -> list[dict[str, Any]]:
    """Haptic x visual repeated-measures ANOVA on a subjects x (NH/NV, H/NV, NH/V, H/V) table.

    Each effect is tested against its own effect-by-subject error term, with (1, n - 1) degrees
    of freedom (two levels per factor: sphericity holds trivially). Effect sizes: partial eta
    squared and the generalised eta squared of an all-within design (Olejnik and Algina 2003;
    Bakeman 2005, Table 1): ``SS_effect / (SS_effect + SS_subjects + every error SS)``.
    """
    from scipy import stats

    n = len(wide)
    if n < 2:
        return []
    y = np.empty((n, 2, 2))
    for a, h in enumerate(("NH", "H")):
        for b, v in enumerate(("NV", "V")):
            y[:, a, b] = wide[f"{h}/{v}"].to_numpy(dtype=float)
    ss = _sums_of_squares_2x2(y)
    every_error = ss["S"] + ss["AS"] + ss["BS"] + ss["ABS"]
    out = []
    for effect, eff, err in (
        ("haptic", "A", "AS"),
        ("visual", "B", "BS"),
        ("haptic x visual", "AB", "ABS"),
    ):
        df1, df2 = 1.0, float(n - 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            F = float(np.float64(ss[eff] / df1) / np.float64(ss[err] / df2))
            ng2 = float(np.float64(ss[eff]) / np.float64(ss[eff] + every_error))
        p = float(stats.f.sf(F, df1, df2)) if math.isfinite(F) else math.nan
        out.append(
            {
                "effect": effect,
                "n": n,
                "F": F,
                "df1": df1,
                "df2": df2,
                "p": p,
                "partial_eta2": partial_eta_squared(F, df1, df2),
                "generalized_eta2": ng2,
            }
        )
    return out


def mauchly(s: np.ndarray, n: int, k: int) -> tuple[float, float]:
    """Mauchly's W and its p-value, from the p x p covariance ``s`` of orthonormal contrasts of
    ``n`` subjects in ``k`` conditions.

    ``W = det(S) / (tr(S) / p)^p``; ``-(n - 1) rho ln W`` is approximately chi-squared with
    ``p (p + 1) / 2 - 1`` degrees of freedom, ``rho = 1 - (2p^2 + p + 2) / (6 p (n - 1))``
    (Mauchly 1940), with Anderson's second-order term ``w2`` as in R's ``mauchly.test`` (Anderson,
    *An Introduction to Multivariate Statistical Analysis*, 1958, sec. 10.7). Anderson's ``w2``
    has ``3p`` where R writes ``3k`` (k the number of conditions, p = k - 1 in a one-way
    design); R's is kept, so the p-value is the one analysts see in R (and SPSS-checked guides).
    """
    from scipy import stats

    p = s.shape[0]
    w = float(np.linalg.det(s) / (np.trace(s) / p) ** p)
    if w <= 0.0 or p < 2:
        return (w, math.nan) if p >= 2 else (1.0, 1.0)
    df = n - 1
    rho = 1 - (2 * p**2 + p + 2) / (6 * p * df)
    w2 = (
        (p + 2)
        * (p - 1)
        * (p - 2)
        * (2 * p**3 + 6 * p**2 + 3 * k + 2)
        / (288 * (df * p * rho) ** 2)
    )
    z = -df * rho * math.log(w)
    f = p * (p + 1) / 2 - 1
    pr1, pr2 = float(stats.chi2.sf(z, f)), float(stats.chi2.sf(z, f + 4))
    return w, pr1 + w2 * (pr2 - pr1)


def orthonormal_contrasts(k: int) -> np.ndarray:
    """A k x (k - 1) matrix of orthonormal columns, each orthogonal to the constant vector."""
    q, _ = np.linalg.qr(np.column_stack([np.ones(k), np.eye(k)[:, : k - 1]]))
    return np.asarray(q[:, 1:])


def rm_anova_oneway(wide: pd.DataFrame) -> dict[str, Any] | None:
    """One-way repeated-measures ANOVA over the conditions, with Mauchly's test and the
    Greenhouse-Geisser epsilon and corrected p.

    ``F = MS_conditions / MS_error`` on ``(k - 1, (k - 1)(n - 1))`` degrees of freedom; the
    Greenhouse-Geisser epsilon ``tr(S)^2 / (p tr(S^2))`` from the covariance ``S`` of
    orthonormal contrasts (Greenhouse and Geisser 1959) scales both; generalised eta squared is
    ``SS_conditions / SS_total`` in a one-way within design.
    """
    from scipy import stats

    n, k = wide.shape
    if n < 3 or k < 2:
        return None
    y = wide.to_numpy(dtype=float)
    if np.allclose(y - y.mean(axis=1, keepdims=True), 0.0):
        return None  # no subject's values differ between conditions: nothing to test
    g = y.mean()
    ss_cond = n * float(np.sum((y.mean(axis=0) - g) ** 2))
    ss_subj = k * float(np.sum((y.mean(axis=1) - g) ** 2))
    ss_total = float(np.sum((y - g) ** 2))
    ss_err = ss_total - ss_cond - ss_subj
    df1, df2 = float(k - 1), float((k - 1) * (n - 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        F = float(np.float64(ss_cond / df1) / np.float64(ss_err / df2))
    p = float(stats.f.sf(F, df1, df2)) if math.isfinite(F) else math.nan
    m = orthonormal_contrasts(k)
    s = m.T @ np.cov(y, rowvar=False) @ m
    with np.errstate(divide="ignore", invalid="ignore"):
        eps = float(np.trace(s) ** 2 / ((k - 1) * np.trace(s @ s)))
    if math.isfinite(eps):  # within [1 / (k - 1), 1] but for rounding
        eps = min(1.0, max(1.0 / (k - 1), eps))
    p_gg = float(stats.f.sf(F, eps * df1, eps * df2)) if math.isfinite(F) else math.nan
    # With fewer subjects than conditions the contrasts' covariance is singular: Mauchly's W is
    # 0 by construction, not evidence against sphericity, so the test is not reported.
    w, w_p = mauchly(s, n, k) if n >= k else (math.nan, math.nan)
    return {
        "n": n,
        "k": k,
        "F": F,
        "df1": df1,
        "df2": df2,
        "p": p,
        "gg_epsilon": eps,
        "p_gg": p_gg,
        "mauchly_W": w,
        "mauchly_p": w_p,
        "partial_eta2": partial_eta_squared(F, df1, df2),
        "generalized_eta2": ss_cond / ss_total,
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
    exact = nz <= EXACT_MAX_PAIRS
    if exact:
        name = f"exact (all 2^{nz} sign assignments; ties kept, zeros dropped)"
    else:
        name = "normal approximation, tie-corrected, no continuity correction"
    d = d[d != 0]  # Wilcoxon's convention; and with zeros kept there would be 2^n_all flips
    ranks = stats.rankdata(np.abs(d))
    plus, minus = float(ranks[d > 0].sum()), float(ranks[d < 0].sum())
    if nz == 1:  # both sign assignments are as extreme as the observed one
        return {"n": n, "n_nonzero": 1, "W": min(plus, minus), "p": 1.0,
                "r_rb": (plus - minus) / (plus + minus), "method": name}  # fmt: skip
    if exact:
        # Every assignment of signs to the ranks, equally likely under H0: the rank sum of the
        # positive ones is symmetric about half the total, so the two-sided p is the share of
        # assignments at least as far from it as the observed one (ranks are multiples of 1/2:
        # the sums are exact). scipy's permutation method gives the same, 50 times slower.
        signs = (np.arange(2**nz)[:, None] >> np.arange(nz)[None, :]) & 1
        centre = 0.5 * float(ranks.sum())
        far = np.abs(signs @ ranks - centre) >= abs(plus - centre)
        p = min(1.0, float(np.count_nonzero(far)) / 2**nz)
    else:
        method: Any = "asymptotic"
        p = float(stats.wilcoxon(d, zero_method="wilcox", method=method).pvalue)
    return {
        "n": n,
        "n_nonzero": nz,
        "W": min(plus, minus),
        "p": p,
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
