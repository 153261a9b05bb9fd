"""Whether two studies' cells differ by more than their subjects do: a permutation test per cell.

``study compare`` against another study's folder puts every cell of one protocol's table (and of
its forms) beside the other study's and counts those within a tolerance. A pilot of a few people
differs from a rehearsal by noise as well as by behaviour, so each cell is also tested: under the
hypothesis that the two studies' subjects come from one population, which study a subject's
attempt belongs to is arbitrary. So the cell's difference (ours minus the reference's, computed
as the table computes the cell: pooled RMS, mean of the maxima, mean, minimum, maximum or
standard deviation of the times, mean answer) is set against the same difference over the
subjects shuffled between the two studies, and its p-value is the share of shuffles at least as
extreme, twice the smaller tail's (Fisher 1935; Good 2005, *Permutation, Parametric and Bootstrap
Tests of Hypotheses*). The shuffles are every split of the pooled subjects when there are at most
:data:`RESAMPLES` of them (an exact test), else :data:`RESAMPLES` random ones with a seed fixed
per cell (``scipy.stats.permutation_test``). The p-values of one table are adjusted together by
Holm's method (:func:`study.analysis.stats.holm`, as the report's pairwise tests are).

A Table 2 cell has one measured attempt per subject, a Table 1 cell one run per condition; each
study needs two or more in a cell for it to be tested, so a study of one user is not.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from study.analysis.tables import TABLE1_ROWS, TABLE2_ROWS, cell_arrays, pool

# scipy.stats is imported where a test is made: a comparison with the seed or a printed table
# makes none, and its import takes a second

RESAMPLES = 9999  #: random splits of the subjects when there are more distinct ones than this
ALPHA = 0.05  #: the level a Holm-adjusted p-value is read at
TIES = 1e-9  #: differences closer than this times the values' magnitude are ties

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Sample:
    """One study's values behind one cell: a value per subject (per run, in Table 1), the
    samples each value is the RMS over (for a pooled RMS), and how the cell pools them."""

    values: Array
    weights: Array
    how: str  #: "rms", "avemax", "mean", "max", "min" or "std" (study.analysis.tables.pool)


@dataclass(frozen=True)
class CellTest:
    """One cell's test: its two-sided p-value and the Holm-adjusted one over its table (NaN:
    not tested), and how many distinct splits of the subjects there are."""

    row: str
    condition: str
    p: float
    p_holm: float
    splits: int

    @property
    def differs(self) -> bool:
        return math.isfinite(self.p_holm) and self.p_holm < ALPHA


def table_samples(measured: pd.DataFrame, which: int) -> dict[tuple[str, str], Sample]:
    """Each cell's sample of Table ``which`` from a protocol's measured attempts (one row per
    subject and condition in Table 2, per run in Table 1), keyed (row label, condition)."""
    spec = TABLE1_ROWS if which == 1 else TABLE2_ROWS
    out = {}
    for condition, group in measured.groupby("condition"):
        for label, metric, how in spec:
            out[(label, str(condition))] = Sample(*cell_arrays(group, metric, how), how)
    return out


def answer_samples(answers: pd.DataFrame) -> dict[tuple[str, str], Sample]:
    """Each forms cell's sample (its mean answer) from answers in the long form: a row per
    subject, condition and item (columns ``row``, ``condition``, ``value``)."""
    out = {}
    for (row, condition), group in answers.groupby(["row", "condition"]):
        v = group["value"].to_numpy(dtype=float)
        out[(str(row), str(condition))] = Sample(v, np.ones_like(v), "mean")
    return out


def splits(n_ours: int, n_theirs: int) -> int:
    """The distinct ways to split the pooled subjects into the two studies' sizes."""
    return math.comb(n_ours + n_theirs, n_ours)


def cell_test(ours: Sample, theirs: Sample, seed: Sequence[int]) -> float:
    """Two-sided p-value of the cell's difference, ours minus theirs, over the subjects shuffled
    between the two (exact when there are at most :data:`RESAMPLES` distinct splits); NaN when
    either side has fewer than two values (``scipy.stats.permutation_test`` asks for two; a
    standard deviation too) or a NaN."""
    values = np.concatenate([ours.values, theirs.values])
    weights = np.concatenate([ours.weights, theirs.weights])
    n1, n2 = ours.values.size, theirs.values.size
    if min(n1, n2) < 2 or not np.all(np.isfinite(values)):
        return math.nan
    if ours.how == "rms" and not (np.all(weights > 0) and np.all(np.isfinite(weights))):
        return math.nan
    from scipy.stats import permutation_test

    def difference(x: Array, y: Array, axis: int = -1) -> Array:
        i, j = x.astype(int), y.astype(int)  # indices into the pooled subjects
        return pool(values[i], weights[i], ours.how) - pool(values[j], weights[j], ours.how)

    result = permutation_test(
        (np.arange(n1, dtype=float), np.arange(n1, n1 + n2, dtype=float)),
        difference,
        permutation_type="independent",
        vectorized=True,
        n_resamples=RESAMPLES,
        alternative="two-sided",
        rng=np.random.default_rng(list(seed)),
    )
    # The p-value from the null distribution, with ties judged on the data's scale: a split
    # whose difference is within TIES times the values' largest magnitude of the observed
    # difference ties with it (the same numbers summed in another order differ by rounding;
    # scipy's own tolerance is relative to the observed difference, so none when that is 0).
    null = np.asarray(result.null_distribution, dtype=float)
    observed, tie = float(result.statistic), TIES * float(np.max(np.abs(values)))
    greater = int(np.sum(null >= observed - tie))
    less = int(np.sum(null <= observed + tie))
    exact = splits(n1, n2) <= RESAMPLES  # every split enumerated, the observed one among them
    extra = 0 if exact else 1  # a random sample of splits counts the observed one too
    p = 2.0 * (min(greater, less) + extra) / (null.size + extra)
    return min(1.0, p)


def cell_tests(
    ours: Mapping[tuple[str, str], Sample],
    theirs: Mapping[tuple[str, str], Sample],
    cells: Sequence[tuple[str, str]],
) -> tuple[CellTest, ...]:
    """The test of each of ``cells`` (row label, condition) that both studies have, with Holm's
    adjustment over those tested; a cell either lacks is not tested (NaN)."""
    raw = []
    for key in cells:
        a, b = ours.get(key), theirs.get(key)
        if a is None or b is None:
            raw.append((key, math.nan, 0))
            continue
        seed = (zlib.crc32(f"{key[0]}|{key[1]}".encode()), 20261225)  # the cell's own, by name
        raw.append((key, cell_test(a, b, seed), splits(a.values.size, b.values.size)))
    tested = [i for i, (_, p, _) in enumerate(raw) if math.isfinite(p)]
    by_holm = [math.nan] * len(raw)
    if tested:
        from study.analysis.stats import holm  # the report's (checked against statsmodels')

        for i, q in zip(tested, holm([raw[i][1] for i in tested]), strict=True):
            by_holm[i] = float(q)
    return tuple(
        CellTest(row, cond, p, q, n) for ((row, cond), p, n), q in zip(raw, by_holm, strict=True)
    )


def smallest_p(tests: Sequence[CellTest]) -> float:
    """The smallest two-sided p-value any tested cell's subjects allow: 2 over the most distinct
    splits a cell has (its observed split the most extreme of all, in one direction)."""
    most = max((t.splits for t in tests if math.isfinite(t.p)), default=0)
    return min(1.0, 2.0 / most) if most else math.nan


def summary(tests: Sequence[CellTest], ratio: Callable[[str, str], float]) -> list[str]:
    """The tests as text: how many cells differ beyond the subjects' spread, which (with their
    ratio, ``ratio(row, condition)``, and p-value), or why none can."""
    tested = [t for t in tests if math.isfinite(t.p)]
    if not tested:
        return [
            "beyond the subjects' spread: no cell can be tested (each study needs two subjects "
            "or more in a cell, two runs in Table 1)"
        ]
    differ = [t for t in tested if t.differs]
    head = (
        f"beyond the subjects' spread: {len(differ)} of {len(tested)} cells (a permutation test "
        f"over the two studies' subjects, Holm over the table, p < {ALPHA:g})"
    )
    out = [head]
    low = smallest_p(tested)
    if low * len(tested) >= ALPHA:  # Holm's first step compares the smallest with alpha / m
        out.append(
            f"  with these subjects no cell can: the smallest p a cell can reach is {low:.2g}, "
            f"and Holm over {len(tested)} cells asks for {ALPHA / len(tested):.2g}"
        )
    for t in differ:
        out.append(
            f"  {t.row} {t.condition}: ours / ref = {ratio(t.row, t.condition):.2f}, "
            f"p = {t.p:.2g} (Holm {t.p_holm:.2g})"
        )
    return out
