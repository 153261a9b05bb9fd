"""Figures of a synthetic study on the simulated lab (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/synthetic_study.py [seeds]`` (default 20). One trial per seed
and condition with the ``lab`` profile, on both cores; prints, per condition, how many finished,
the completion times, the largest |eL| and the mean ||d|| RMS after line 2.
"""

from __future__ import annotations

import statistics
import sys
from multiprocessing import get_context
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

from study.trial import CONDITIONS, TrialSetup, run_trial


def _one(job: tuple[int, str]) -> tuple[str, str, float, float, float, float]:
    seed, condition = job
    r = run_trial(TrialSetup(condition=condition, seed=seed, profile="lab"))
    part = r.metrics_degraded or r.metrics
    return condition, r.outcome, r.time, r.metrics.eL_max, part.d_rms, part.ew_rms


def main() -> None:
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    jobs = [(s, c) for s in range(1, seeds + 1) for c in CONDITIONS]
    with get_context("fork").Pool(2) as pool:
        rows = pool.map(_one, jobs)
    print(f"{seeds} seeds x {len(CONDITIONS)} conditions, lab profile")
    print(f"{'condition':<8} {'finished':>9} {'T min':>7} {'T mean':>7} {'T max':>7} "
          f"{'|eL| max':>9} {'||d|| RMS':>10} {'|ew| RMS':>9}")  # fmt: skip
    for c in CONDITIONS:
        mine = [r for r in rows if r[0] == c]
        done = [r[2] for r in mine if r[1] == "success"]
        print(
            f"{c:<8} {len(done):>4}/{len(mine):<4} {min(done, default=0):7.1f} "
            f"{statistics.mean(done) if done else 0:7.1f} {max(done, default=0):7.1f} "
            f"{max(r[3] for r in mine):9.4f} {statistics.mean(r[4] for r in mine):10.5f} "
            f"{statistics.mean(r[5] for r in mine):9.5f}"
        )
    fails = [(r[0], r[1]) for r in rows if r[1] != "success"]
    print(f"failures: {fails}")


if __name__ == "__main__":
    main()
