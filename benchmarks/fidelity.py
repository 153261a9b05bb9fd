"""How much the synthetic participants behave like the seed's subjects (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/fidelity.py [--subjects 7] [--seed 1] [--jobs 2] [--keep DIR]
[--paper PROTOCOL] [--performance PROTOCOL] [--tables 2,1]`` (the built-in protocols by default; a file to try
other gains, command scaling or participant pool).
Runs the paper protocol's synthetic study (as ``study demo`` does: sessions with practice, redo
on failure, ultimate failures) and the performance protocol's single synthetic user, then prints
Table 2 and Table 1 beside the seed's values: every cell's ratio, how many are within +-30 %,
and whether each ordering the seed states holds (``study.analysis.fidelity``). Also the failures
per condition, and the largest true |eL| of every attempt (the simulated lab's ground truth).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

from study.analysis.collect import collect
from study.analysis.fidelity import compare
from study.analysis.tables import CONDITIONS, make_table
from study.demo import run_synthetic_study
from study.protocol import load_protocol

FAILED = ("collision", "timeout", "failure")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=7)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--keep", type=Path, help="write the studies here (default: a temporary dir)")
    ap.add_argument("--paper", default="paper", help="the Table 2 study's protocol")
    ap.add_argument("--performance", default="performance", help="the Table 1 user's protocol")
    ap.add_argument("--tables", default="2,1", help="which tables to run (default: 2,1)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        runs = {2: (args.paper, args.subjects), 1: (args.performance, 1)}
        for which in (int(t) for t in args.tables.split(",")):
            name, subjects = runs[which]
            data = root / f"table{which}" / "data"
            t0 = time.perf_counter()
            run_synthetic_study(data, load_protocol(name), subjects, args.seed, args.jobs)
            study = collect(data, None, jobs=args.jobs)
            wall = time.perf_counter() - t0
            a = study.attempts
            measured = a[a["measured"]]
            conds = [c for c in CONDITIONS if c in set(a["condition"])]
            table = make_table(measured, which, conds)
            failures = {
                c: float(a[(a["condition"] == c)]["outcome"].isin(FAILED).sum()) for c in conds
            }
            result = compare(table, which, failures if which == 2 else None)
            print(f"== {name} protocol: {subjects} synthetic subject(s), seed {args.seed}, "
                  f"{len(a)} attempts ({wall:.0f} s)")  # fmt: skip
            print("\n".join(result.lines()))
            print("failures per condition: " + ", ".join(f"{c} {failures[c]:.0f}" for c in conds))
            ultimate = a.groupby(["subject", "condition"])["measured"].any()
            print(f"ultimate failures: {int((~ultimate).sum())}")
            worst = a["eL_true_max_run"].dropna()
            if len(worst):
                print(
                    f"true |eL| MAX over every attempt's whole run (ground truth, /sim/truth): "
                    f"{worst.max() * 1000:.1f} mm; attempts over 1 cm: "
                    f"{int((worst > 0.01).sum())} of {len(worst)}"
                )
            print()


if __name__ == "__main__":
    main()
