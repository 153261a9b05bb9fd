"""How close a study's tables come to the seed's: cell by cell and by the orderings it states.

The seed (Sections 4.2 and 4.3) prints Table 1 (one skilled user, the performance experiment)
and Table 2 (seven subjects, the human-subject study); its text states orderings among the
conditions. :func:`compare` puts a :class:`study.analysis.tables.Table` beside the seed's:
the ratio of every cell, how many are within a tolerance (+-30 % by default), and whether each
stated ordering holds. Over several studies of one model, :func:`median_ratios` gives each
cell's middle, :func:`agreement` how well the studies match each other, and :func:`seed_ranks`
whether each of the seed's values falls within the studies' range (as one more draw of the
model would, but for 2 in K + 1), and :func:`spread_ranks` the same for how much each row
differs between the conditions. ``benchmarks/fidelity.py`` runs the synthetic studies and
prints them.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from study.analysis.tables import CONDITIONS, Table

#: Table 1 of the seed, rows as in :data:`study.analysis.tables.TABLE1_ROWS`, columns
#: NH/NV, H/NV, NH/V, H/V.
SEED_TABLE1: dict[str, tuple[float, float, float, float]] = {
    "|eL|RMS (m)": (0.002195, 0.002161, 0.002179, 0.002078),
    "|eL|MAX (m)": (0.008198, 0.007985, 0.007551, 0.006855),
    "|ev|RMS (m/s)": (0.006356, 0.005814, 0.005899, 0.005763),
    "|ev|MAX (m/s)": (0.033519, 0.026255, 0.031364, 0.022857),
    "|ew|RMS (rad/s)": (0.021435, 0.019833, 0.020651, 0.019568),
    "|ew|MAX (rad/s)": (0.074306, 0.053766, 0.060287, 0.053194),
    "||d||RMS (m)": (0.006548, 0.004647, 0.004693, 0.004570),
    "||d||MAX (m)": (0.035118, 0.021458, 0.019595, 0.015293),
}

#: Table 2 of the seed (AVE-MAX: the mean over subjects of each subject's maximum).
SEED_TABLE2: dict[str, tuple[float, float, float, float]] = {
    "|eL|RMS (m)": (0.003162, 0.003011, 0.002774, 0.002682),
    "|eL|AVE-MAX (m)": (0.010270, 0.010121, 0.009676, 0.008943),
    "|ev|RMS (m/s)": (0.018598, 0.017591, 0.016786, 0.016511),
    "|ev|AVE-MAX (m/s)": (0.063864, 0.060646, 0.050353, 0.045046),
    "|ew|RMS (rad/s)": (0.062530, 0.057567, 0.058462, 0.051390),
    "|ew|AVE-MAX (rad/s)": (0.162902, 0.149765, 0.163775, 0.143228),
    "||d||RMS (m)": (0.049297, 0.041817, 0.046364, 0.037677),
    "||d||AVE-MAX (m)": (0.134272, 0.107576, 0.126546, 0.105373),
    "TAVG (s)": (75.47, 71.05, 79.37, 73.98),
    "TMIN (s)": (59.54, 58.26, 63.09, 58.88),
    "TMAX (s)": (98.21, 87.59, 89.35, 95.18),
    "TSTDV (s)": (13.11, 8.12, 8.87, 12.45),
}

SEED_TABLES = {1: SEED_TABLE1, 2: SEED_TABLE2}


@dataclass(frozen=True)
class Ordering:
    """An ordering the seed states, about one row (or the failures): ``largest`` above the
    ``between`` conditions, which are above ``smallest``."""

    row: str  #: a table row, or "failures" (attempts failed per condition)
    largest: str
    smallest: str
    between: tuple[str, ...]
    source: str  #: where the seed says it

    def holds(self, values: Mapping[str, float]) -> bool:
        top, low = values[self.largest], values[self.smallest]
        mid = [values[c] for c in self.between]
        if self.row == "failures":  # "the highest rate of failure": ties with it do not count
            return all(top > v for c, v in values.items() if c != self.largest)
        return all(top > v > low for v in mid) and top > low


#: The orderings the seed states (Section 4.2 on Figure 14, Section 4.3 on Table 2 and the
#: failures).
SEED_ORDERINGS: dict[int, tuple[Ordering, ...]] = {
    1: (
        Ordering(
            "||d||RMS (m)", "NH/NV", "H/V", ("H/NV", "NH/V"),
            "4.2: ||d|| largest with no feedback, smallest with H/V, the others between",
        ),
        Ordering(
            "||d||MAX (m)", "NH/NV", "H/V", ("H/NV", "NH/V"),
            "4.2 (Table 1): the same for the maximum",
        ),
    ),
    2: (
        Ordering(
            "||d||AVE-MAX (m)", "NH/NV", "H/V", ("H/NV", "NH/V"),
            "4.3: ||d||AVE-MAX maximum for NH/NV, minimum for H/V, NH/V and H/NV in between",
        ),
        Ordering(
            "failures", "NH/NV", "H/V", (),
            "4.3: the case of NH/NV still exhibits the highest rate of failure",
        ),
    ),
}  # fmt: skip


@dataclass(frozen=True)
class Cell:
    """One cell of a table beside the reference's (the seed's, or another study's)."""

    row: str
    condition: str
    value: float
    reference: float

    @property
    def ratio(self) -> float:
        """Ours over the reference's; 1 when both are 0 (no failures in either, say), NaN when
        only the reference's is."""
        if self.reference:
            return self.value / self.reference
        return 1.0 if self.value == 0 else math.nan

    def within(self, tolerance: float) -> bool:
        return math.isfinite(self.ratio) and abs(self.ratio - 1.0) <= tolerance


@dataclass(frozen=True)
class Reference:
    """What a table is compared with: its values and the orderings a study should show."""

    name: str  #: how the comparison names it in its heading ("seed", "ref")
    #: row -> one value per condition of :data:`CONDITIONS` (NaN: none)
    values: Mapping[str, tuple[float, ...]]
    orderings: tuple[Ordering, ...]
    #: the orderings are claims its text makes (the seed's: "holds"/"FAILS"), or only what its
    #: values show (another study's, where a few subjects' noise can order two conditions:
    #: "same"/"differs")
    stated: bool = True


def seed_reference(which: int) -> Reference:
    """The seed's Table ``which`` (1 or 2) and the orderings its text states."""
    return Reference("seed", SEED_TABLES[which], SEED_ORDERINGS[which])


def reference_from(table: Table, failures: Mapping[str, float] | None, source: str) -> Reference:
    """Another study's table (a pilot with people, say) as the reference. Its orderings are its
    own: for every row with a single largest and a single smallest condition, the same two in
    the compared study (the others between them, as the seed's orderings read); and, when one
    condition has the most failed attempts (``failures``), the same one. ``source`` names the
    study in each ordering's text."""
    by_row = {
        row: dict(zip(table.columns, values, strict=True))
        for row, values in zip(table.rows, table.values, strict=True)
    }
    values = {
        row: tuple(float(got.get(c, math.nan)) for c in CONDITIONS) for row, got in by_row.items()
    }
    orderings = []
    for row, got in by_row.items():
        finite = {c: float(v) for c, v in got.items() if c in CONDITIONS and math.isfinite(v)}
        if len(finite) < 2:
            continue
        top, low = max(finite.values()), min(finite.values())
        tops = [c for c, v in finite.items() if v == top]
        lows = [c for c, v in finite.items() if v == low]
        if len(tops) == 1 and len(lows) == 1 and top > low:
            between = tuple(c for c in finite if c not in (tops[0], lows[0]))
            orderings.append(
                Ordering(
                    row, tops[0], lows[0], between,
                    f"{source}: {row} largest in {tops[0]}, smallest in {lows[0]}",
                )
            )  # fmt: skip
    if failures:
        most = max(failures.values())
        worst = [c for c, v in failures.items() if v == most]
        if most > 0 and len(worst) == 1:
            fewest = min(failures, key=lambda c: failures[c])
            orderings.append(
                Ordering("failures", worst[0], fewest, (), f"{source}: most failures in {worst[0]}")
            )
    return Reference("ref", values, tuple(orderings), stated=False)


@dataclass(frozen=True)
class Comparison:
    which: int
    cells: tuple[Cell, ...]
    orderings: tuple[tuple[Ordering, bool | None], ...]  #: None: not checkable (no data)
    tolerance: float
    against: str = "seed"  #: the reference's name in the heading
    title: str = ""  #: the heading's first word (empty: "Table 1" or "Table 2")
    stated: bool = True  #: the orderings are the reference's claims (:attr:`Reference.stated`)

    @property
    def within(self) -> int:
        return sum(c.within(self.tolerance) for c in self.cells)

    def lines(self) -> list[str]:
        """The comparison as text: each row with value, reference, ratio per condition."""
        conds = list(dict.fromkeys(c.condition for c in self.cells))
        title = self.title or f"Table {self.which}"
        head = f"{title:22s}" + "".join(f"{c:>28s}" for c in conds)
        words = f"ours / {self.against} = ratio"
        out = [head, f"{'':22s}" + f"{words:>28s}" * len(conds)]
        rows = list(dict.fromkeys(c.row for c in self.cells))
        for row in rows:
            text = f"{row:22s}"
            for c in (x for x in self.cells if x.row == row):
                mark = " " if c.within(self.tolerance) else "*"
                text += f"{_g(c.value):>10s} /{_g(c.reference):>9s} ={c.ratio:6.2f}{mark}"
            out.append(text)
        out.append(
            f"within +-{self.tolerance:.0%}: {self.within} of {len(self.cells)} cells (* outside)"
        )
        for o, ok in self.orderings:
            yes, no = ("holds", "FAILS") if self.stated else ("same", "differs")
            verdict = "n/a" if ok is None else (yes if ok else no)
            out.append(f"ordering {verdict:5s}  {o.source}")
        return out


def _g(v: float) -> str:
    if not math.isfinite(v):
        return "n/a"
    return f"{v:.2f}" if abs(v) >= 1 else f"{v:.5f}"


def compare(
    table: Table,
    which: int,
    failures: Mapping[str, float] | None = None,
    tolerance: float = 0.30,
    reference: Reference | None = None,
) -> Comparison:
    """``table`` (Table 1 or 2 of a study) beside ``reference`` (None: the seed's Table
    ``which``, :func:`seed_reference`); ``failures``: failed attempts per condition (for a
    failure ordering; None leaves it unchecked). A condition the reference has no value for
    makes no cell."""
    ref = reference if reference is not None else seed_reference(which)
    cells = []
    for row, values in zip(table.rows, table.values, strict=True):
        if row not in ref.values:
            continue
        for cond, v in zip(table.columns, values, strict=True):
            if cond in CONDITIONS and math.isfinite(r := ref.values[row][CONDITIONS.index(cond)]):
                cells.append(Cell(row, cond, float(v), r))
    by_row = {
        row: dict(zip(table.columns, values, strict=True))
        for row, values in zip(table.rows, table.values, strict=True)
    }
    checks: list[tuple[Ordering, bool | None]] = []
    for o in ref.orderings:
        got = failures if o.row == "failures" else by_row.get(o.row)
        if got is None or not _complete(got, (o.largest, o.smallest, *o.between)):
            checks.append((o, None))
        else:
            checks.append((o, o.holds(got)))
    return Comparison(which, tuple(cells), tuple(checks), tolerance, ref.name, stated=ref.stated)


def _complete(values: Mapping[str, float], conds: Sequence[str]) -> bool:
    return all(c in values and math.isfinite(values[c]) for c in conds)


def median_ratios(draws: Sequence[Comparison]) -> dict[tuple[str, str], float]:
    """Each cell's median ratio (ours / the seed's) over ``draws``, comparisons of studies of
    one model: what the model does in the middle, apart from one draw's luck. A draw without a
    value for a cell counts as no value (NaN), which the median skips."""
    ratios: dict[tuple[str, str], list[float]] = {}
    for d in draws:
        for c in d.cells:
            ratios.setdefault((c.row, c.condition), []).append(c.ratio)
    return {
        k: statistics.median(f) if (f := [r for r in v if math.isfinite(r)]) else math.nan
        for k, v in ratios.items()
    }


@dataclass(frozen=True)
class Agreement:
    """How well draws of one model agree with each other (:func:`agreement`)."""

    pairs: int  #: ordered pairs of draws compared
    cells: int  #: cells in each comparison
    mean: float  #: cells within the tolerance, averaged over the pairs
    least: int
    most: int
    all_within: float  #: share of the pairs that agree on every cell


def agreement(draws: Sequence[Comparison]) -> Agreement:
    """Each of ``draws`` (comparisons of studies of one model with the seed) against each other,
    the other standing where the seed stands: for every ordered pair, the cells whose values are
    within the tolerance of each other (the ratio first / second, as :meth:`Cell.ratio` is ours /
    the seed's). The seed's tables are one draw too, of its subjects or of its single user, so
    this is what one draw of the model can be expected to match of them if the model were the
    seed's people: the mark for :attr:`Comparison.within`, apart from the model's errors."""
    if len(draws) < 2:
        raise ValueError("agreement needs two draws or more")
    tol = draws[0].tolerance
    values = [{(c.row, c.condition): c.value for c in d.cells} for d in draws]
    keys = [(c.row, c.condition) for c in draws[0].cells]
    counts = []
    for i, mine in enumerate(values):
        for j, theirs in enumerate(values):
            if i != j:
                counts.append(
                    sum(
                        Cell(k[0], k[1], mine.get(k, math.nan), theirs.get(k, math.nan)).within(tol)
                        for k in keys
                    )
                )
    return Agreement(
        pairs=len(counts),
        cells=len(keys),
        mean=sum(counts) / len(counts),
        least=min(counts),
        most=max(counts),
        all_within=sum(n == len(keys) for n in counts) / len(counts),
    )


@dataclass(frozen=True)
class SeedRank:
    """Where the seed's value of one cell falls among the model's draws (:func:`seed_ranks`)."""

    below: float  #: draws whose value is below the seed's (a draw equal to it counts half)
    above: float  #: draws whose value is above it (the other half of an equal one)
    low: float  #: the draws' smallest value (NaN: no draw has one)
    high: float  #: their largest

    @property
    def draws(self) -> int:
        return round(self.below + self.above)

    @property
    def inside(self) -> bool:
        """The seed's value within the range of the draws: some draw at or below it, and some
        at or above it."""
        return self.below > 0 and self.above > 0


def seed_ranks(draws: Sequence[Comparison]) -> dict[tuple[str, str], SeedRank]:
    """Each cell's seed value ranked among ``draws`` (comparisons of studies of one model).

    The seed's tables are one draw of its subjects (or of its single user). If they were one
    more draw of the model, the seed's value would be exchangeable with the model's ``K``
    values, so its rank among the ``K + 1`` would be uniform and it would fall outside the range
    of the ``K`` (below all of them or above all) with probability ``2 / (K + 1)``, whatever the
    cell's spread: a noisy cell (one run's maximum, an SD over 7 subjects) passes when the model
    spreads as the seed's draw could have, and a steady one fails when the model sits off it,
    where a fixed tolerance treats both alike. A draw without a value for a cell is left out of
    that cell."""
    values: dict[tuple[str, str], list[float]] = {}
    seeds: dict[tuple[str, str], float] = {}
    for d in draws:
        for c in d.cells:
            seeds[(c.row, c.condition)] = c.reference
            got = values.setdefault((c.row, c.condition), [])
            if math.isfinite(c.value):
                got.append(c.value)
    return {key: _rank(seeds[key], vs) for key, vs in values.items()}


def _rank(seed: float, values: Sequence[float]) -> SeedRank:
    """``seed`` among ``values`` (finite numbers)."""
    below = sum(v < seed for v in values) + 0.5 * sum(v == seed for v in values)
    return SeedRank(
        below=below,
        above=len(values) - below,
        low=min(values) if values else math.nan,
        high=max(values) if values else math.nan,
    )


def condition_spread(values: Sequence[float]) -> float:
    """How much one row differs between the conditions: the coefficient of variation of its
    values over them (sample standard deviation, ``n - 1``, over the mean). NaN with fewer than
    two values, a value that is not finite, or a mean of 0."""
    if len(values) < 2 or not all(math.isfinite(v) for v in values):
        return math.nan
    mean = statistics.fmean(values)
    return statistics.stdev(values) / mean if mean != 0 else math.nan


def spread_ranks(draws: Sequence[Comparison]) -> dict[str, SeedRank]:
    """Each row's :func:`condition_spread` of the seed's values ranked among the draws' (as
    :func:`seed_ranks` ranks cells): whether the seed's conditions differ as much as a draw's
    do. A cell-by-cell check passes a model whose every cell is near the seed's while its cues
    change a row the seed's leave alone (or the other way round); this asks about the pattern.
    A draw without a value in some condition of a row is left out of that row."""
    if not draws:
        return {}
    seeds: dict[str, list[float]] = {}
    for c in draws[0].cells:
        seeds.setdefault(c.row, []).append(c.reference)
    out = {}
    for row, seed in seeds.items():
        spreads = [condition_spread([c.value for c in d.cells if c.row == row]) for d in draws]
        out[row] = _rank(condition_spread(seed), [v for v in spreads if math.isfinite(v)])
    return out


#: The Table rows (the same in both tables) that :func:`mismatch_shares` reads.
RMS_ROWS = ("||d||RMS (m)", "|ev|RMS (m/s)", "|ew|RMS (rad/s)")
#: Table 1's maxima of one run each, which bound each other as the RMS do (:func:`mismatch_shares`
#: with ``rows=MAX_ROWS``). Not Table 2's AVE-MAX: a mean of maxima over subjects bounds nothing.
MAX_ROWS = ("||d||MAX (m)", "|ev|MAX (m/s)", "|ew|MAX (rad/s)")


def mismatch_share(d_rms: float, ev_rms: float, ew_rms: float, eta1: float, eta2: float) -> float:
    r"""The share of the tracking error that is mismatch: RMS :math:`\|d\|` over the RMS of the
    tracking error in the command space of eq 15, :math:`E = (e_w / \eta_2, e_v / \eta_1)`.

    At every controller step :math:`E` is the feasible point
    :math:`u_1^L (s / (L \eta_2), c / \eta_1)` less the command :math:`(x_h, y_h)` (eqs 15-18).
    The feasible point lies on the feasible line of :math:`e_f`, so the component of :math:`E`
    across the line is :math:`-d` (eq 23) and :math:`\|d\| \le |E|`; the rest of :math:`E` is
    along the line, the rigid pair's speed :math:`u_1^L` behind the command's. Averaged over a
    run, :math:`\mathrm{RMS}\|d\|^2 \le \mathrm{RMS}(e_w)^2 / \eta_2^2
    + \mathrm{RMS}(e_v)^2 / \eta_1^2`, so the share is at most 1 for any run made with these
    :math:`\eta` (tested on the controller's own functions in tests/controller/test_feedback.py).

    The same holds of one run's maxima: :math:`\max\|d\| \le \max|E| \le
    \sqrt{\max|e_w|^2 / \eta_2^2 + \max|e_v|^2 / \eta_1^2}` (the largest :math:`|E|` has its
    two parts no larger than their own maxima), so given the three MAX values the same
    quotient is at most 1 too."""
    return d_rms / math.sqrt((ew_rms / eta2) ** 2 + (ev_rms / eta1) ** 2)


def largest_eta2(d_rms: float, ev_rms: float, ew_rms: float, eta1: float) -> float:
    r"""The largest :math:`\eta_2` with which a table's three RMS cells are consistent given
    :math:`\eta_1` (the :func:`mismatch_share` at most 1):
    :math:`e_w / \sqrt{\|d\|^2 - e_v^2 / \eta_1^2}`; infinite when the mismatch is no larger than
    the forward error alone allows."""
    rest = d_rms**2 - (ev_rms / eta1) ** 2
    return ew_rms / math.sqrt(rest) if rest > 0 else math.inf


@dataclass(frozen=True)
class MismatchShare:
    """:func:`mismatch_share` of one condition, ours and the seed's (both at the protocol's
    eta), and the largest eta2 the seed's cells allow at its eta1."""

    ours: float
    seed: float
    seed_eta2_max: float


def mismatch_shares(
    c: Comparison, eta1: float, eta2: float, rows: tuple[str, str, str] = RMS_ROWS
) -> dict[str, MismatchShare]:
    """Per condition of a comparison that has the three ``rows`` (||d||, |ev|, |ew|):
    :data:`RMS_ROWS`, or Table 1's :data:`MAX_ROWS`."""
    got: dict[str, dict[str, Cell]] = {}
    for cell in c.cells:
        if cell.row in rows:
            got.setdefault(cell.condition, {})[cell.row] = cell
    out = {}
    for cond, cells in got.items():
        if len(cells) < len(rows):
            continue
        d, ev, ew = (cells[r] for r in rows)
        out[cond] = MismatchShare(
            ours=mismatch_share(d.value, ev.value, ew.value, eta1, eta2),
            seed=mismatch_share(d.reference, ev.reference, ew.reference, eta1, eta2),
            seed_eta2_max=largest_eta2(d.reference, ev.reference, ew.reference, eta1),
        )
    return out
