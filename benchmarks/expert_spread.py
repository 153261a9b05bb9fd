"""How much one run's maxima vary for the performance protocol's expert (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/expert_spread.py [--seeds 6] [--no-yield]``. Table 1's MAX
rows are each one attempt's largest sample. This draws the performance protocol's synthetic
expert and runs it in every condition with several trial seeds (its practice and its session
left out: the protocol's controller, gains and fixed haptic gain, no degradation, the whole run),
and prints each condition's |ew|MAX, |eL|MAX and ||d||MAX per seed with their median and range,
beside the seed's Table 1. ``--no-yield``: the expert does not yield to the haptic force on
purpose (its hand's impedance still does), to see what the haptic cue itself does to them.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from multiprocessing import get_context
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))

import numpy as np

from benchmarks import expert_setup
from study.analysis.fidelity import SEED_TABLE1
from study.protocol import load_protocol
from study.trial import CONDITIONS, run_trial

ROWS = (("ew_max", "|ew|MAX (rad/s)"), ("eL_max", "|eL|MAX (m)"), ("d_max", "||d||MAX (m)"))


def _one(job: tuple[int, str, bool]) -> tuple[int, str, dict[str, float]]:
    seed, condition, no_yield = job
    protocol = load_protocol("performance")
    unyielding = (lambda p: dataclasses.replace(p, haptic_yield=0.0)) if no_yield else None
    setup = expert_setup(protocol, seed, condition, unyielding)
    m = run_trial(setup).metrics
    return seed, condition, {key: float(getattr(m, key)) for key, _ in ROWS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--no-yield", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    jobs = [(s, c, args.no_yield) for s in range(1, args.seeds + 1) for c in CONDITIONS]
    with get_context("spawn").Pool(args.jobs) as pool:
        results = pool.map(_one, jobs)
    print(f"performance protocol's expert, {args.seeds} seeds" + (", no yield" * args.no_yield))
    for key, row in ROWS:
        print(row)
        for k, c in enumerate(CONDITIONS):
            v = np.array([r[2][key] for r in results if r[1] == c])
            seed_value = SEED_TABLE1[row][k]
            print(
                f"  {c:6s} median {np.median(v):.4f} (range {v.min():.4f}-{v.max():.4f}, "
                f"{v.min() / seed_value:.2f}-{v.max() / seed_value:.2f} of the seed's "
                f"{seed_value:.4f})  per seed: {' '.join(f'{x:.3f}' for x in v)}"
            )


if __name__ == "__main__":
    main()
