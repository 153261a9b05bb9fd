"""How much the synthetic participants behave like the seed's subjects (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/fidelity.py [--subjects 7] [--seed 1] [--studies 1] [--jobs 2]
[--keep DIR] [--paper PROTOCOL] [--performance PROTOCOL] [--tables 2,1] [--rig RIG]`` (the
built-in protocols by default; a file to try other gains, command scaling or participant pool;
``--rig`` a simulated rig whose ``[lab.robot]`` and the like change the lab, for both tables).
Runs the paper protocol's synthetic study (as ``study demo`` does: sessions with practice, redo
on failure, ultimate failures) and the performance protocol's single synthetic user, then prints
Table 2 and Table 1 beside the seed's values: every cell's ratio, how many are within +-30 %,
and whether each ordering the seed states holds (``study.analysis.fidelity``). Also the failures
per condition, and the largest true |eL| of every attempt (the simulated lab's ground truth).
With ``--studies K``, each table's study also runs at the next K-1 seeds: each study's cells,
failures and largest true |eL|, the failures pooled over all K and the true |eL| over all their
attempts, in how many studies each ordering held (a study of 7 subjects has a few failures at
most, so one study says little about which condition fails most), and the cells that fell
outside in most studies, with their ratios, and each cell's median ratio over the K studies
(what the pool does in the middle, apart from one draw's luck). For Table 1 that is K draws
of its single user, each cell one attempt's RMS or largest sample. Last, the draws against each
other (``study.analysis.fidelity.agreement``): how many cells one study matches of another, the
other standing where the seed stands. The seed's tables are one draw of its people too, so that
is what a single draw can be expected to match of them if the model were its people. And how
much of the tracking error is mismatch, ours and the seed's at the protocol's eta
(``study.analysis.fidelity.mismatch_share``: RMS ||d|| over the RMS of (ew/eta2, ev/eta1), at
most 1 for a run at those eta), with the largest eta2 the seed's cells allow, and for Table 1
the same of one run's maxima (``MAX_ROWS``: a run's largest ||d|| is bounded by its largest |ew|
and |ev| as the RMS are). And each row's spread over the four conditions
(``study.analysis.fidelity.spread_ranks``: its coefficient of variation), the seed's among the
studies': whether the seed's cues change a row as much as ours.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

from study.analysis.collect import collect
from study.analysis.fidelity import (
    MAX_ROWS,
    RMS_ROWS,
    Comparison,
    agreement,
    compare,
    condition_spread,
    median_ratios,
    mismatch_shares,
    seed_ranks,
    spread_ranks,
)
from study.analysis.tables import by_protocol, make_table
from study.demo import run_synthetic_study
from study.protocol import load_protocol
from study.rig import Rig, load_rig


@dataclass(frozen=True)
class Study:
    """One synthetic study, compared with the seed's table."""

    attempts: pd.DataFrame
    wall: float  #: s to run and collect it
    conds: list[str]
    failures: dict[str, float]  #: failed attempts per condition
    result: Comparison
    ultimate: int  #: ultimate failures
    eta: tuple[float, float]  #: the protocol's eta1, eta2 of eq 15 (its command space)


def _study(
    which: int, name: str, subjects: int, seed: int, root: Path, jobs: int, rig: Rig | None = None
) -> Study:
    """One synthetic study of Table ``which``'s protocol, compared with the seed (on ``rig``, a
    simulated rig with synthetic participants; None: the default)."""
    data = root / f"table{which}-seed{seed}" / "data"
    t0 = time.perf_counter()
    protocol = load_protocol(name)
    run_synthetic_study(data, protocol, subjects, seed, jobs, rig)
    study = collect(data, None, jobs=jobs)
    wall = time.perf_counter() - t0
    a = study.attempts
    (part,) = by_protocol(a)  # the one protocol the study ran
    conds, failures = part.conditions, part.failures
    table = make_table(part.measured, which, conds)
    result = compare(table, which, failures if which == 2 else None)
    ultimate = a.groupby(["subject", "condition"])["measured"].any()
    eta = (protocol.controller.eta1, protocol.controller.eta2)
    return Study(a, wall, conds, failures, result, int((~ultimate).sum()), eta)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=7)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--studies", type=int, default=1, help="studies of each table, seeds seed, seed+1..."
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--keep", type=Path, help="write the studies here (default: a temporary dir)")
    ap.add_argument("--paper", default="paper", help="the Table 2 study's protocol")
    ap.add_argument("--performance", default="performance", help="the Table 1 user's protocol")
    ap.add_argument("--tables", default="2,1", help="which tables to run (default: 2,1)")
    ap.add_argument(
        "--rig",
        help="a simulated rig (name or file) for both tables, such as one whose [lab.robot] "
        "changes the lab's robots (docs/simulated-lab.md); default: sim-lab",
    )
    args = ap.parse_args()
    runs = {2: (args.paper, args.subjects), 1: (args.performance, 1)}
    try:  # bad input: one line before anything runs (ProtocolError and RigError are ValueErrors)
        names = [t.strip() for t in args.tables.split(",")]
        if not all(t in ("1", "2") for t in names):
            raise ValueError(f"--tables {args.tables!r}: want 1, 2 or both (2,1)")
        tables = [int(t) for t in names]
        for which in tables:
            load_protocol(runs[which][0])
        rig = load_rig(args.rig) if args.rig else None
        if rig is not None and not rig.synthetic_lab:
            raise ValueError(
                f"--rig {args.rig}: want a simulated rig with synthetic participants, got "
                f"{rig.kind} with a {rig.participant} participant"
            )
    except ValueError as exc:
        sys.exit(f"error: {exc}")
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        for which in tables:
            name, subjects = runs[which]
            one = _study(which, name, subjects, args.seed, root, args.jobs, rig)
            a, conds, failures, result = one.attempts, one.conds, one.failures, one.result
            print(f"== {name} protocol: {subjects} synthetic subject(s), seed {args.seed}, "
                  f"{len(a)} attempts ({one.wall:.0f} s)")  # fmt: skip
            print("\n".join(result.lines()))
            print("failures per condition: " + ", ".join(f"{c} {failures[c]:.0f}" for c in conds))
            print(f"ultimate failures: {one.ultimate}")
            _shares([one])
            if len(a["eL_true_max_run"].dropna()):
                print(
                    "true |eL| MAX over every attempt's whole run (ground truth, /sim/truth): "
                    + _true_peaks([one])
                )
            print()
            if args.studies > 1:
                _more_studies(one, which, name, subjects, args, root, rig)


def _true_peaks(studies: list[Study]) -> str:
    """The largest true |eL| (each attempt's whole run, the simulated lab's ground truth) over
    the studies' attempts, and how many attempts went over 1 and 1.5 cm (the seed's bounds)."""
    worst = pd.concat([one.attempts["eL_true_max_run"] for one in studies]).dropna()
    if not len(worst):
        return "not in the logs"
    return (
        f"{worst.max() * 1000:.1f} mm; attempts over 1 cm: {int((worst > 0.01).sum())}, over "
        f"1.5 cm: {int((worst > 0.015).sum())} of {len(worst)}"
    )


def _more_studies(
    first: Study,
    which: int,
    name: str,
    subjects: int,
    args: argparse.Namespace,
    root: Path,
    rig: Rig | None,
) -> None:
    """Table ``which``'s study at ``args.studies`` seeds (for Table 1, as many draws of its
    single user): each one's cells and failures, the failures pooled, and how often each stated
    ordering held."""
    studies = [first] + [
        _study(which, name, subjects, args.seed + k, root, args.jobs, rig)
        for k in range(1, args.studies)
    ]
    conds = first.conds
    print(
        f"== {name} protocol at {args.studies} seeds ({args.seed}-{args.seed + args.studies - 1})"
    )
    for k, one in enumerate(studies):
        f = one.failures
        print(
            f"seed {args.seed + k}: {one.result.within} of {len(one.result.cells)} cells within, "
            "failures "
            + ", ".join(f"{c} {f[c]:.0f}" for c in conds)
            + f", ultimate {one.ultimate}"
            + f", largest true |eL| {one.attempts['eL_true_max_run'].max() * 1000:.1f} mm"
        )
    pooled = {c: sum(one.failures[c] for one in studies) for c in conds}
    attempts = {
        c: sum(int((one.attempts["condition"] == c).sum()) for one in studies) for c in conds
    }
    print("failures pooled: " + ", ".join(f"{c} {pooled[c]:.0f} of {attempts[c]}" for c in conds))
    print("true |eL| MAX over every attempt of the studies: " + _true_peaks(studies))
    for o, _ in first.result.orderings:
        if o.row == "failures":
            verdict = "holds" if o.holds(pooled) else "FAILS"
            print(f"ordering {verdict} on the pooled failures: {o.source}")
    for o, _ in first.result.orderings:
        held = sum(1 for one in studies for oo, ok in one.result.orderings if oo == o and ok)
        print(f"ordering held in {held} of {len(studies)} studies: {o.source}")
    cells = [one.result.within for one in studies]
    print(f"cells within +-30 %: {min(cells)}-{max(cells)} of {len(first.result.cells)}, "
          f"mean {sum(cells) / len(cells):.1f}")  # fmt: skip
    outside: dict[tuple[str, str], list[float]] = {}
    for one in studies:
        result = one.result
        for c in result.cells:
            if not c.within(result.tolerance):
                outside.setdefault((c.row, c.condition), []).append(c.ratio)
    worst = sorted(outside.items(), key=lambda kv: -len(kv[1]))
    print("cells outside most often (studies, their ratios): " + ("; ".join(
        f"{row} {cond} {len(r)} ({_spread(r)})" for (row, cond), r in worst[:8]
    ) or "none"))  # fmt: skip
    _medians(studies)
    _shares(studies)
    _ranks(studies)
    _spread_ranks(studies)
    same = agreement([one.result for one in studies])
    print(
        f"draws against draws (each of the {len(studies)} studies where the seed stands, "
        f"{same.pairs} pairs): {same.mean:.1f} of {same.cells} cells within +-"
        f"{first.result.tolerance:.0%} (range {same.least}-{same.most}), all {same.cells} in "
        f"{same.all_within:.0%} of pairs: what a draw matches of another draw of this model"
    )
    print()


def _spread(ratios: list[float]) -> str:
    """The range of a cell's ratios over studies; a study with no value for it (no measured
    attempt in that condition) is counted apart."""
    finite = [r for r in ratios if math.isfinite(r)]
    text = f"{min(finite):.2f}-{max(finite):.2f}" if finite else "no value"
    missing = len(ratios) - len(finite)
    return text + (f", {missing} without a value" if missing and finite else "")


def _medians(studies: list[Study]) -> None:
    """Each cell's median over the studies against the seed's: what the pool (for Table 1, the
    single user's population) does in the middle, apart from one draw's luck. A MAX cell is one
    attempt's largest sample, so single draws spread widely about it."""
    first = studies[0].result
    rows = list(dict.fromkeys(c.row for c in first.cells))
    conds = list(dict.fromkeys(c.condition for c in first.cells))
    medians = median_ratios([one.result for one in studies])
    tol = first.tolerance
    inside = sum(1 for m in medians.values() if abs(m - 1.0) <= tol)
    print(f"median ratio over the {len(studies)} studies: " + " / ".join(conds))
    for row in rows:
        cells = [medians.get((row, c), float("nan")) for c in conds]
        print(f"  {row:<20}" + "".join(
            f"{m:7.2f}{'*' if not abs(m - 1.0) <= tol else ' '}" for m in cells
        ))  # fmt: skip
    print(f"medians within +-{tol:.0%}: {inside} of {len(medians)} cells (* outside)")


def _shares(studies: list[Study]) -> None:
    """How much of the tracking error is mismatch (``study.analysis.fidelity.mismatch_share``),
    ours (the median over the studies) and the seed's, at the protocol's eta of eq 15; and the
    largest eta2 with which the seed's cells are consistent at its eta1."""
    eta1, eta2 = studies[0].eta
    for rows, what in (
        (RMS_ROWS, "tracking error that is mismatch, RMS ||d|| over RMS (ew/eta2, ev/eta1)"),
        # Table 1 only: one run's maxima bound each other; a mean of maxima over subjects does not
        (MAX_ROWS, "one run's largest mismatch over its largest (ew/eta2, ev/eta1), MAX ||d|| "
         "over (MAX ew/eta2, MAX ev/eta1)"),
    ):  # fmt: skip
        shares = [mismatch_shares(one.result, eta1, eta2, rows) for one in studies]
        conds = [c for c in studies[0].conds if all(c in s for s in shares)]
        if not conds:
            continue
        median = {c: statistics.median(s[c].ours for s in shares) for c in conds}
        first = shares[0]
        print(
            f"{what} at this protocol's eta1 {eta1:g}, eta2 {eta2:g} (at most 1): "
            + ", ".join(f"{c} {median[c]:.2f} (seed {first[c].seed:.2f})" for c in conds)
            + "; the seed's cells allow eta2 up to "
            + ", ".join(f"{first[c].seed_eta2_max:.2f}" for c in conds)
        )


def _ranks(studies: list[Study]) -> None:
    """Each cell's seed value among the studies' values: inside their range or not, against
    what one more draw of the model would do (outside with probability 2 / (K + 1))."""
    first = studies[0].result
    ranks = seed_ranks([one.result for one in studies])
    k = len(studies)
    inside = sum(r.inside for r in ranks.values())
    expected = len(ranks) * (k - 1) / (k + 1)
    print(
        f"the seed's value within the range of the {k} studies' values: {inside} of "
        f"{len(ranks)} cells ({expected:.1f} expected if the seed's were one more draw of "
        "this model, whatever each cell's spread)"
    )
    seed = {(c.row, c.condition): c.reference for c in first.cells}
    out = [
        f"{row} {cond} (studies {r.low:.3g}-{r.high:.3g}, seed {seed[(row, cond)]:.3g})"
        for (row, cond), r in ranks.items()
        if not r.inside
    ]
    print("  outside: " + ("; ".join(out) or "none"))


def _spread_ranks(studies: list[Study]) -> None:
    """Each row's spread over the conditions (its coefficient of variation), the seed's among
    the studies': whether the seed's conditions differ in that row as much as a study's do."""
    ranks = spread_ranks([one.result for one in studies])
    seed = {
        row: condition_spread([c.reference for c in studies[0].result.cells if c.row == row])
        for row in ranks
    }
    inside = sum(r.inside for r in ranks.values())
    print(
        f"each row's spread over the conditions (CV), the seed's within the {len(studies)} "
        f"studies' range: {inside} of {len(ranks)} rows"
    )
    for row, r in ranks.items():
        mark = " " if r.inside else "*"
        print(
            f"  {row:<20} seed {seed[row]:6.1%}{mark} studies {r.low:6.1%}-{r.high:6.1%}, "
            f"{r.below:g} of {r.draws} below the seed's"
        )


if __name__ == "__main__":
    main()
