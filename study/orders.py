"""Condition orders: a balanced Latin square across subjects, or a random order per subject."""

from __future__ import annotations

import numpy as np


def balanced_latin_square(n: int) -> list[list[int]]:
    """Williams' balanced Latin square for ``n`` conditions (``n`` even): ``n`` orders in which
    every condition appears once in every position and immediately follows every other
    condition exactly once (first-order carry-over balanced).

    For odd ``n`` no such square of ``n`` rows exists; this returns the ``2n`` rows of the
    square and its mirror, which together are balanced.
    """
    if n < 1:
        raise ValueError("balanced_latin_square: need at least one condition")
    first = [0]
    lo, hi = 1, n - 1
    for k in range(1, n):
        if k % 2 == 1:
            first.append(lo)
            lo += 1
        else:
            first.append(hi)
            hi -= 1
    rows = [[(c + r) % n for c in first] for r in range(n)]
    if n % 2 == 1:
        rows += [list(reversed(row)) for row in rows]
    return rows


def latin_square_order(n: int, subject_index: int) -> list[int]:
    """The order for the ``subject_index``-th subject (0-based): rows taken in turn."""
    rows = balanced_latin_square(n)
    return rows[subject_index % len(rows)]


def random_order(n: int, seed: int) -> list[int]:
    """A uniformly random order of ``n`` conditions from ``seed`` (reproducible)."""
    return [int(i) for i in np.random.default_rng([seed, 7]).permutation(n)]
