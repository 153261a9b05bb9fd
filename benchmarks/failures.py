"""Where the synthetic drivers' failures come from (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/failures.py [--drivers 16] [--lapse-scale 3] [--seed 7]``.
Draws that many drivers from the default pool, scales each one's lapse rate (failures are rare at
the pool's own rate), and runs each in the four conditions with the same trial seed, so the
conditions differ only by their cues. Prints the outcomes per condition, then every failed
trial (driver, what hit what, when): a collision at the same moment in every condition is one
the cues did not change. The runs behind docs/calibration-record.md's failure paragraph.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import sys
from multiprocessing import get_context
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))

import numpy as np

from study.population import default_population
from study.trial import CONDITIONS, TrialSetup, run_trial


def _one(job: tuple[int, int, str, float]) -> tuple[str, int, str, str, float]:
    seed, driver, condition, scale = job
    p = default_population().draw(np.random.default_rng([seed, driver, 0]))
    p = dataclasses.replace(p, lapse_rate=p.lapse_rate * scale)
    setup = TrialSetup(
        condition=condition, seed=100 + driver, participant=driver, participant_params=p
    )
    r = run_trial(setup)
    return condition, driver, r.outcome, r.reason, r.time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drivers", type=int, default=16)
    ap.add_argument("--lapse-scale", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    jobs = [
        (args.seed, d, c, args.lapse_scale) for d in range(1, args.drivers + 1) for c in CONDITIONS
    ]
    with get_context("spawn").Pool(args.jobs) as pool:
        results = pool.map(_one, jobs)
    count = collections.Counter((c, o) for c, _, o, _, _ in results)
    print(f"{args.drivers} drivers (pool seed {args.seed}), lapse rate x {args.lapse_scale:g}")
    for c in CONDITIONS:
        failed = args.drivers - count[(c, "success")]
        parts = ", ".join(f"{o} {count[(c, o)]}" for o in ("success", "collision", "timeout"))
        print(f"  {c:6s} failed {failed:2d} of {args.drivers}  ({parts})")
    print("failed trials (condition, driver, reason, time):")
    for c, d, o, why, t in sorted(results, key=lambda r: (r[1], r[0])):
        if o != "success":
            print(f"  {c:6s} driver {d:2d}  {why} at {t:.1f} s")


if __name__ == "__main__":
    main()
