"""Condition orders."""

from __future__ import annotations

from collections import Counter

import pytest
from hypothesis import given
from hypothesis import strategies as st

from study.orders import balanced_latin_square, latin_square_order, random_order


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 8])
def test_latin_square_is_latin_and_carry_over_balanced(n: int) -> None:
    rows = balanced_latin_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for row in rows:
        assert sorted(row) == list(range(n))  # every row an order of all conditions
    for col in range(n):  # every position holds every condition equally often
        counts = Counter(row[col] for row in rows)
        assert set(counts.values()) == {len(rows) // n}
    pairs = Counter((row[i], row[i + 1]) for row in rows for i in range(n - 1))
    expected = 1 if n % 2 == 0 else 2
    assert all(pairs[(a, b)] == expected for a in range(n) for b in range(n) if a != b)
    assert all(pairs[(a, a)] == 0 for a in range(n))


def test_the_four_condition_square() -> None:
    assert balanced_latin_square(4) == [[0, 1, 3, 2], [1, 2, 0, 3], [2, 3, 1, 0], [3, 0, 2, 1]]
    assert latin_square_order(4, 5) == [1, 2, 0, 3]


@given(st.integers(0, 2**32 - 1), st.integers(1, 8))
def test_random_order_is_a_reproducible_permutation(seed: int, n: int) -> None:
    order = random_order(n, seed)
    assert sorted(order) == list(range(n))
    assert random_order(n, seed) == order


def test_random_orders_vary_with_the_seed() -> None:
    orders = {tuple(random_order(4, s)) for s in range(200)}
    assert len(orders) == 24  # all 4! orders occur
