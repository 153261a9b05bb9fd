"""Comparing a study's tables with the seed's (``study.analysis.fidelity``), on tables built by
hand: the seed's own values, scaled copies at the tolerance's edge, and broken orderings."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from study.analysis.fidelity import (
    MAX_ROWS,
    SEED_TABLE1,
    SEED_TABLE2,
    SEED_TABLES,
    Cell,
    Comparison,
    agreement,
    compare,
    condition_spread,
    largest_eta2,
    median_ratios,
    mismatch_share,
    mismatch_shares,
    reference_from,
    seed_ranks,
    spread_ranks,
)
from study.analysis.tables import CONDITIONS, TABLE1_ROWS, TABLE2_ROWS, Table


def _table(which: int, scale: float = 1.0, swap: tuple[str, str] | None = None) -> Table:
    seed = SEED_TABLES[which]
    rows = tuple(label for label, _, _ in (TABLE1_ROWS if which == 1 else TABLE2_ROWS))
    cols = list(CONDITIONS)
    if swap is not None:
        i, j = cols.index(swap[0]), cols.index(swap[1])
        cols[i], cols[j] = cols[j], cols[i]  # the values of one condition under the other's name
    values = tuple(tuple(v * scale for v in seed[r]) for r in rows)
    return Table("t", rows, tuple(cols), values, (7,) * 4, "N", (6,) * len(rows))


def test_the_seeds_tables_as_printed() -> None:
    # spot checks against the seed's text (Tables 1 and 2)
    assert SEED_TABLE1["||d||MAX (m)"] == (0.035118, 0.021458, 0.019595, 0.015293)
    assert SEED_TABLE2["TAVG (s)"] == (75.47, 71.05, 79.37, 73.98)
    assert len(SEED_TABLE1) * 4 == 32
    assert len(SEED_TABLE2) * 4 == 48
    assert set(SEED_TABLE2) == {label for label, _, _ in TABLE2_ROWS}
    assert set(SEED_TABLE1) == {label for label, _, _ in TABLE1_ROWS}


@pytest.mark.parametrize("which", [1, 2])
def test_the_seed_matches_itself_and_every_stated_ordering_holds(which: int) -> None:
    failures = {"NH/NV": 9.0, "H/NV": 3.0, "NH/V": 4.0, "H/V": 1.0}
    c = compare(_table(which), which, failures)
    assert c.within == len(c.cells) == (32 if which == 1 else 48)
    assert all(c.ratio == 1.0 for c in c.cells)
    assert [ok for _, ok in c.orderings] == [True] * len(c.orderings)
    text = "\n".join(c.lines())
    assert f"within +-30%: {c.within} of {len(c.cells)} cells" in text
    assert "FAILS" not in text


@pytest.mark.parametrize(("scale", "within"), [(1.29, 48), (1.31, 0), (0.71, 48), (0.69, 0)])
def test_the_tolerance_is_relative_and_inclusive_of_30_percent(scale: float, within: int) -> None:
    assert compare(_table(2, scale), 2).within == within


def test_a_swapped_pair_of_conditions_breaks_the_ordering() -> None:
    c = compare(_table(2, swap=("NH/NV", "H/NV")), 2, None)
    d_order, failures = c.orderings
    assert d_order[1] is False  # ||d|| AVE-MAX no longer largest in NH/NV
    assert failures[1] is None  # no failures given: not checked
    assert "ordering FAILS" in "\n".join(c.lines())
    assert c.within < 48


@pytest.mark.parametrize(
    ("failures", "holds"),
    [
        ({"NH/NV": 5.0, "H/NV": 5.0, "NH/V": 1.0, "H/V": 0.0}, False),  # a tie is not "highest"
        ({"NH/NV": 6.0, "H/NV": 5.0, "NH/V": 1.0, "H/V": 0.0}, True),
        ({"NH/NV": 0.0, "H/NV": 0.0, "NH/V": 0.0, "H/V": 0.0}, False),
    ],
)
def test_the_failure_ordering(failures: dict[str, float], holds: bool) -> None:
    (_, ok) = compare(_table(2), 2, failures).orderings[1]
    assert ok is holds


def _draw(values: list[float], tolerance: float = 0.30) -> Comparison:
    """A comparison of one made-up study whose cells hold ``values`` (the seed's values do not
    matter to agreement)."""
    cells = tuple(Cell("|eL|RMS (m)", CONDITIONS[k], v, 1.0) for k, v in enumerate(values))
    return Comparison(1, cells, (), tolerance)


def test_draws_agree_by_the_ratio_of_each_pair_counted_both_ways() -> None:
    # one cell at 1.0, 1.2 and 1.5: 1.0/1.2 = 0.83, 1.2/1.0 = 1.2, 1.2/1.5 = 0.8, 1.5/1.2 = 1.25
    # agree; 1.0/1.5 = 0.67 and 1.5/1.0 = 1.5 do not: 4 of the 6 ordered pairs
    a = agreement([_draw([1.0]), _draw([1.2]), _draw([1.5])])
    assert (a.pairs, a.cells, a.least, a.most) == (6, 1, 0, 1)
    assert a.mean == pytest.approx(4 / 6)
    assert a.all_within == pytest.approx(4 / 6)


def test_identical_draws_agree_on_every_cell_and_a_missing_value_on_none() -> None:
    same = agreement([_draw([1.0, 2.0, 3.0, 4.0])] * 3)
    assert (same.pairs, same.mean, same.least, same.all_within) == (6, 4.0, 4, 1.0)
    gap = agreement([_draw([1.0, 2.0, 3.0, 4.0]), _draw([1.0, 2.0, float("nan"), 4.0])])
    assert (gap.mean, gap.most, gap.all_within) == (3.0, 3, 0.0)
    # the tolerance is the draws': 1.25 / 1.0 is within 30 %, not 20 %; 1.0 / 1.25 = 0.8 both
    assert agreement([_draw([1.0]), _draw([1.25])]).mean == 1.0
    assert agreement([_draw([1.0], 0.2), _draw([1.25], 0.2)]).mean == 0.5


def test_agreement_needs_two_draws() -> None:
    with pytest.raises(ValueError, match="two draws"):
        agreement([_draw([1.0])])


def test_median_ratios_over_draws_skip_a_missing_value() -> None:
    # the seed's value is 1.0 in _draw, so a cell's ratio is its value
    draws = [_draw([1.0, 2.0]), _draw([3.0, float("nan")]), _draw([2.5, 4.0]), _draw([0.5, 1.0])]
    got = median_ratios(draws)
    assert got[("|eL|RMS (m)", "NH/NV")] == pytest.approx(1.75)  # of 0.5, 1.0, 2.5, 3.0
    assert got[("|eL|RMS (m)", "H/NV")] == pytest.approx(2.0)  # of 1.0, 2.0, 4.0
    assert math.isnan(median_ratios([_draw([float("nan")])])[("|eL|RMS (m)", "NH/NV")])


def _seeded(value: float, seed: float) -> Comparison:
    """One made-up study with one cell: ``value`` beside the seed's ``seed``."""
    return Comparison(1, (Cell("|eL|MAX (m)", "NH/NV", value, seed),), (), 0.30)


@pytest.mark.parametrize(
    ("seed", "below", "inside"),
    [(0.5, 0.0, False), (3.0, 2.5, True), (5.0, 4.5, True), (5.5, 5.0, False), (2.5, 2.0, True)],
)
def test_the_seeds_rank_among_the_draws(seed: float, below: float, inside: bool) -> None:
    # draws of 1..5 and one without a value: the seed's value below all of them, equal to the
    # middle one (half on each side), equal to the largest (inside: a draw at or above it),
    # above all of them, or between two
    draws = [_seeded(v, seed) for v in (1.0, 2.0, 3.0, 4.0, 5.0, float("nan"))]
    r = seed_ranks(draws)[("|eL|MAX (m)", "NH/NV")]
    assert (r.below, r.above, r.draws) == (below, 5 - below, 5)
    assert (r.low, r.high) == (1.0, 5.0)
    assert r.inside is inside


@given(
    values=st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=30),
    seed=st.floats(-1e3, 1e3),
)
def test_the_seed_is_inside_exactly_when_between_the_draws_extremes(
    values: list[float], seed: float
) -> None:
    r = seed_ranks([_seeded(v, seed) for v in values])[("|eL|MAX (m)", "NH/NV")]
    assert r.below + r.above == len(values)
    assert r.below == sum(v < seed for v in values) + 0.5 * values.count(seed)
    assert r.inside == (min(values) <= seed <= max(values))


def test_a_draw_of_the_model_falls_outside_k_draws_at_two_in_k_plus_one() -> None:
    # the claim behind the count printed by benchmarks/fidelity.py: if the seed's value were
    # one more draw of the same law, it would fall outside the range of K draws with
    # probability 2 / (K + 1); checked by simulation against the formula (4000 trials of K = 8
    # draws of a skewed law, a one-run maximum's: outside at 2/9 = 0.222, binomial SE 0.007)
    rng = np.random.default_rng(0)
    k, trials = 8, 4000
    outside = 0
    for _ in range(trials):
        x = rng.gumbel(size=k + 1)
        r = seed_ranks([_seeded(v, x[0]) for v in x[1:]])[("|eL|MAX (m)", "NH/NV")]
        outside += not r.inside
    assert outside / trials == pytest.approx(2 / (k + 1), abs=0.025)


def test_the_mismatch_share_of_a_run_through_the_controllers_own_functions() -> None:
    # A made-up run: random relative headings, rigid-pair speeds and commands, each step's d and
    # (ev, ew) from the controller's functions; the share from the three RMS values equals the
    # RMS of ||d|| over that of |E| computed sample by sample, and stays at most 1.
    from controller.feedback import feasible_direction, mismatch
    from controller.tracking import command_from_master, tracking_errors

    rng = np.random.default_rng(5)
    eta1, eta2, L = 1.6, 1.2, 0.575
    d2, e2, ev2, ew2 = [], [], [], []
    for a, u, xh, yh in zip(
        rng.uniform(-1, 1, 500), rng.uniform(0, 0.2, 500), *rng.normal(0, 0.04, (2, 500)),
        strict=True,
    ):  # fmt: skip
        ca, sa = math.cos(a), math.sin(a)
        d = mismatch(xh, yh, *feasible_direction(ca, sa, eta1, eta2, L))
        ev, ew = tracking_errors(u, ca, sa, *command_from_master(xh, yh, eta1, eta2), L)
        d2.append(d[0] ** 2 + d[1] ** 2)
        e2.append((ew / eta2) ** 2 + (ev / eta1) ** 2)
        ev2.append(ev**2)
        ew2.append(ew**2)
    d_rms, ev_rms, ew_rms = (math.sqrt(float(np.mean(x))) for x in (d2, ev2, ew2))
    share = mismatch_share(d_rms, ev_rms, ew_rms, eta1, eta2)
    assert math.isclose(share, math.sqrt(np.mean(d2) / np.mean(e2)), rel_tol=1e-12)
    assert 0.3 < share < 1.0
    # and the largest eta2 its cells allow is above the one it was made with
    assert largest_eta2(d_rms, ev_rms, ew_rms, eta1) > eta2


def test_the_largest_eta2_the_seeds_table_2_allows_is_where_its_share_reaches_1() -> None:
    d, ev, ew = (SEED_TABLE2[r][0] for r in ("||d||RMS (m)", "|ev|RMS (m/s)", "|ew|RMS (rad/s)"))
    top = largest_eta2(d, ev, ew, 1.6)
    # by hand: 0.062530 / sqrt(0.049297^2 - (0.018598 / 1.6)^2) = 0.062530 / 0.047907
    assert top == pytest.approx(1.3052, abs=1e-4)
    assert mismatch_share(d, ev, ew, 1.6, top) == pytest.approx(1.0, abs=1e-12)
    assert mismatch_share(d, ev, ew, 1.6, 1.2) < 1.0 < mismatch_share(d, ev, ew, 1.6, 1.4)
    # a mismatch no larger than the forward error alone allows bounds nothing
    assert largest_eta2(0.01, 0.032, 0.05, 1.6) == math.inf


def test_mismatch_shares_per_condition_ours_and_the_seeds() -> None:
    half = compare(_table(2, 0.5), 2)  # every cell half the seed's: the same shares
    shares = mismatch_shares(half, 1.6, 1.2)
    assert list(shares) == list(CONDITIONS)
    for got in shares.values():
        assert got.ours == pytest.approx(got.seed, rel=1e-12)  # the share has no scale
    # by hand, NH/NV: (0.062530 / 1.2)^2 = 0.00271528, (0.018598 / 1.6)^2 = 0.00013511,
    # 0.049297 / sqrt(0.00285039) = 0.049297 / 0.0533891
    assert shares["NH/NV"].seed == pytest.approx(0.92335, abs=1e-5)
    assert shares["NH/NV"].seed_eta2_max == pytest.approx(1.3052, abs=1e-4)
    assert 0.84 < min(s.seed for s in shares.values()) < max(s.seed for s in shares.values()) < 0.94
    # a comparison without the three RMS rows has none
    assert mismatch_shares(_draw([1.0, 1.0, 1.0, 1.0]), 1.6, 1.2) == {}


@given(
    st.integers(0, 2**32 - 1),
    st.floats(0.5, 8.0),
    st.floats(0.3, 12.0),
    st.floats(0.2, 1.0),
    st.integers(1, 200),
)
def test_one_runs_maxima_bound_each_other_as_the_rms_do(
    seed: int, eta1: float, eta2: float, L: float, n: int
) -> None:
    """Any run through the controller's own functions (random relative headings, rigid-pair
    speeds, commands): its largest ||d|| is at most the norm of (its largest |ew| / eta2, its
    largest |ev| / eta1), so the share of its MAX cells is at most 1 and the eta2 they allow is
    at least the one it ran with."""
    from controller.feedback import feasible_direction, mismatch
    from controller.tracking import command_from_master, tracking_errors

    rng = np.random.default_rng(seed)
    d_max = ev_max = ew_max = 0.0
    for a, u, xh, yh in zip(
        rng.uniform(-1.5, 1.5, n), rng.uniform(-0.1, 0.3, n), *rng.normal(0, 0.05, (2, n)),
        strict=True,
    ):  # fmt: skip
        ca, sa = math.cos(a), math.sin(a)
        d = mismatch(xh, yh, *feasible_direction(ca, sa, eta1, eta2, L))
        ev, ew = tracking_errors(u, ca, sa, *command_from_master(xh, yh, eta1, eta2), L)
        d_max, ev_max, ew_max = (
            max(d_max, math.hypot(*d)),
            max(ev_max, abs(ev)),
            max(ew_max, abs(ew)),
        )
    if ev_max == ew_max == 0.0:
        return
    assert mismatch_share(d_max, ev_max, ew_max, eta1, eta2) <= 1.0 + 1e-9
    assert largest_eta2(d_max, ev_max, ew_max, eta1) >= eta2 * (1.0 - 1e-9)


def test_the_seeds_table_1_maxima_are_out_of_reach_at_the_performance_protocols_eta() -> None:
    # by hand, NH/NV at eta1 4, eta2 3: (0.074306 / 3)^2 = 0.00061349, (0.033519 / 4)^2 =
    # 0.00007022, 0.035118 / sqrt(0.00068371) = 0.035118 / 0.026148 = 1.343: no run at these eta
    # has these three maxima; 0.074306 / sqrt(0.035118^2 - 0.00007022) = 2.1788
    shares = mismatch_shares(compare(_table(1, 1.0), 1), 4.0, 3.0, MAX_ROWS)
    assert list(shares) == list(CONDITIONS)
    assert shares["NH/NV"].seed == pytest.approx(1.3431, abs=1e-4)
    assert shares["NH/NV"].seed_eta2_max == pytest.approx(2.1788, abs=1e-4)
    assert shares["H/NV"].seed > 1.0 > shares["NH/V"].seed > shares["H/V"].seed
    # Table 2 has AVE-MAX rows (a mean of maxima over subjects bounds nothing): no MAX shares
    assert mismatch_shares(compare(_table(2, 1.0), 2), 1.6, 1.2, MAX_ROWS) == {}


def test_a_rows_spread_over_the_conditions_worked_by_hand() -> None:
    # the seed's Table 1 |eL|RMS, in mm: 2.195, 2.161, 2.179, 2.078; mean 2.15325, deviations
    # 0.04175, 0.00775, 0.02575, -0.07525, squares summing to 0.0081288, over 3: 0.0027096,
    # sd 0.052054, CV 0.052054 / 2.15325
    assert condition_spread(SEED_TABLE1["|eL|RMS (m)"]) == pytest.approx(0.024175, abs=2e-6)
    assert condition_spread([2.0, 2.0, 2.0, 2.0]) == 0.0
    assert condition_spread([1.0, 3.0]) == pytest.approx(math.sqrt(2.0) / 2.0)  # sd sqrt(2), mean 2
    assert condition_spread([3.0, 6.0]) == pytest.approx(condition_spread([1.0, 2.0]))  # no scale
    for bad in ([1.0], [1.0, float("nan")], [1.0, -1.0]):
        assert math.isnan(condition_spread(bad))


def test_the_seeds_spread_ranked_among_the_draws() -> None:
    # draws whose every row is the seed's times one factor per condition: factors alike give
    # the seed's own spread (equal: half on each side); a flat draw lies below the seed's in
    # every row, one with factors far apart above
    seed = compare(_table(1), 1)

    def scaled(factors: tuple[float, float, float, float]) -> Comparison:
        k = dict(zip(CONDITIONS, factors, strict=True))
        cells = (Cell(c.row, c.condition, c.reference * k[c.condition], c.reference)
                 for c in seed.cells)  # fmt: skip
        return Comparison(1, tuple(cells), (), 0.30)

    draws = [scaled((1.0, 1.0, 1.0, 1.0)), scaled((1.0, 1.0, 1.0, 1.0))]
    ranks = spread_ranks(draws)
    assert list(ranks) == list(SEED_TABLE1)
    assert all((r.below, r.above, r.inside) == (1.0, 1.0, True) for r in ranks.values())
    flat = [Comparison(1, tuple(Cell(c.row, c.condition, 1.0, c.reference) for c in seed.cells),
                       (), 0.30)]  # fmt: skip
    wide = [scaled((1.0, 3.0, 0.3, 2.0))]
    for r in spread_ranks(flat + wide).values():
        assert (r.below, r.above, r.inside) == (1.0, 1.0, True)
    for r in spread_ranks(flat + flat).values():
        assert (r.below, r.inside) == (2.0, False)
    # a draw missing a condition's value is left out of that row only
    gap = Comparison(1, tuple(Cell(c.row, c.condition, math.nan if c.row == "|eL|RMS (m)" and
                                   c.condition == "H/V" else c.value, c.reference)
                              for c in seed.cells), (), 0.30)  # fmt: skip
    got = spread_ranks([gap, scaled((1.0, 1.0, 1.0, 1.0))])
    assert got["|eL|RMS (m)"].draws == 1
    assert got["|ev|RMS (m/s)"].draws == 2
    assert spread_ranks([]) == {}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--paper", "nowhere.toml"], "nowhere.toml: no such file"),
        (["--tables", "3"], "--tables '3': want 1, 2 or both"),
        (["--tables", "x"], "--tables 'x': want 1, 2 or both"),
        (["--tables", "12"], "--tables '12': want 1, 2 or both"),
        (["--tables", "1", "--rig", "nowhere"], "nowhere: no such file"),
        (["--tables", "1", "--rig", "sim-person"], "want a simulated rig with synthetic"),
    ],
)
def test_the_fidelity_benchmark_refuses_bad_input_in_one_line(
    args: list[str], message: str
) -> None:
    """Before running any study: a clear one-line error and a non-zero exit, no traceback."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    run = subprocess.run(
        [sys.executable, str(root / "benchmarks" / "fidelity.py"), *args],
        capture_output=True, text=True, timeout=60, cwd=root,
    )  # fmt: skip
    assert run.returncode != 0
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith("error: ")
    assert message in lines[0]
    assert run.stdout == ""


def _by_hand(which: int, values: Mapping[str, tuple[float, ...]], cols: tuple[str, ...]) -> Table:
    rows = tuple(label for label, _, _ in (TABLE1_ROWS if which == 1 else TABLE2_ROWS))
    cells = tuple(values[r] for r in rows)
    return Table("t", rows, cols, cells, (3,) * len(cols), "N", (6,) * len(rows))


@given(st.floats(0.2, 5.0), st.sampled_from([1, 2]))
def test_a_study_against_a_scaled_copy_of_itself_has_that_ratio_in_every_cell(
    k: float, which: int
) -> None:
    assume(abs(abs(k - 1.0) - 0.30) > 1e-9)  # at the edge, rounding decides
    reference = reference_from(_table(which), None, "the pilot")
    c = compare(_table(which, k), which, None, 0.30, reference)
    assert len(c.cells) == (32 if which == 1 else 48)
    assert all(cell.ratio == pytest.approx(k, rel=1e-12) for cell in c.cells)
    assert c.within == (len(c.cells) if abs(k - 1.0) < 0.30 else 0)
    # scaling keeps every row's order, so every ordering the reference shows holds
    assert c.orderings
    assert all(ok for _, ok in c.orderings)
    assert "ours / ref = ratio" in "\n".join(c.lines())


def test_a_references_orderings_are_its_own_largest_and_smallest_condition() -> None:
    rows = {label: (4.0, 3.0, 2.0, 1.0) for label, _, _ in TABLE2_ROWS}
    rows["TAVG (s)"] = (1.0, 3.0, 3.0, 2.0)  # the largest tied: no ordering for this row
    rows["TSTDV (s)"] = (math.nan, 1.0, 5.0, 2.0)  # one condition without a value
    ref = reference_from(
        _by_hand(2, rows, CONDITIONS), {"NH/NV": 1, "H/NV": 4, "NH/V": 0, "H/V": 0}, "P"
    )
    got = {o.row: o for o in ref.orderings}
    assert "TAVG (s)" not in got
    assert (got["|eL|RMS (m)"].largest, got["|eL|RMS (m)"].smallest) == ("NH/NV", "H/V")
    assert set(got["|eL|RMS (m)"].between) == {"H/NV", "NH/V"}
    assert (got["TSTDV (s)"].largest, got["TSTDV (s)"].smallest) == ("NH/V", "H/NV")
    assert got["TSTDV (s)"].between == ("H/V",)
    assert got["failures"].largest == "H/NV"
    assert ref.values["TSTDV (s)"][0] != ref.values["TSTDV (s)"][0]  # NaN kept, not zero
    # a study with the reference's order in every row but one, and other failures
    ours = dict(rows)
    ours["|ev|RMS (m/s)"] = (1.0, 3.0, 2.0, 4.0)
    c = compare(
        _by_hand(2, ours, CONDITIONS), 2, {"NH/NV": 5, "H/NV": 1, "NH/V": 0, "H/V": 0}, 0.3, ref
    )
    text = "\n".join(c.lines())
    assert "ordering differs  P: |ev|RMS (m/s) largest in NH/NV, smallest in H/V" in text
    assert "FAILS" not in text  # a study's own order is no claim
    verdicts = {o.row: ok for o, ok in c.orderings}
    assert verdicts["|ev|RMS (m/s)"] is False
    assert verdicts["failures"] is False
    assert sum(ok is False for ok in verdicts.values()) == 2
    # the condition the reference has no value for makes no cell
    assert not [x for x in c.cells if x.row == "TSTDV (s)" and x.condition == "NH/NV"]
    assert len(c.cells) == 47


def test_no_failures_or_tied_failures_give_no_failure_ordering() -> None:
    for failures in (
        None,
        {c: 0.0 for c in CONDITIONS},
        {"NH/NV": 2, "H/NV": 2, "NH/V": 0, "H/V": 1},
    ):
        ref = reference_from(_table(2), failures, "P")
        assert all(o.row != "failures" for o in ref.orderings)


def test_a_cell_of_zeros_matches_and_a_zero_reference_has_no_ratio() -> None:
    assert Cell("r", "H/V", 0.0, 0.0).ratio == 1.0
    assert Cell("r", "H/V", 0.0, 0.0).within(0.3)
    assert math.isnan(Cell("r", "H/V", 2.0, 0.0).ratio)
    assert not Cell("r", "H/V", 2.0, 0.0).within(0.3)
    assert Cell("r", "H/V", 0.0, 2.0).ratio == 0.0
