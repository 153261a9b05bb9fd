"""Speed of a whole simulated trial (prints figures; asserts nothing).

Run: ``.venv/bin/python benchmarks/trial.py``. Runs a full 100 s trial (a slow synthetic
driver, so it ends on the time limit) with every rate and the ``lab`` profile on one core, and
prints how many times faster than real time it ran and the wall time spent in each task.
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path; keep it from hiding packages.
_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))  # for benchmarks.controller, the yardstick

from study.trial import TrialSetup, participant_params, run_trial


def main() -> None:
    slow = dataclasses.replace(participant_params(1, 1), preferred_speed=0.07)
    setup = TrialSetup(
        condition="H/V", seed=1, participant=1, profile="lab", participant_params=slow
    )
    walls = []
    for _ in range(5):
        t0 = time.perf_counter()
        result = run_trial(setup)
        walls.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    print(f"trial: {result.outcome} after {result.time:.1f} s simulated ({setup.condition}, lab)")
    print(f"wall time (median of 5):   {wall:6.3f} s")
    print(f"real-time factor:          {result.time / wall:6.1f} x   (goal >= 100x)")
    # The machine's speed varies (a shared VM): the controller step, timed in the same run, is
    # the yardstick (3.7 us when this machine is quiet) for comparing runs.
    from benchmarks.controller import step_times

    fast, _ = step_times()
    print(f"machine yardstick:         controller step {fast:.2f} us in this run")
    spent: dict[str, float] = {}
    t0 = time.perf_counter()
    run_trial(setup, timings=spent)
    total = time.perf_counter() - t0
    print("time per task (one instrumented run; the timers add their own cost):")
    for name, seconds in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {name:<11} {seconds:6.3f} s  {100 * seconds / total:5.1f} %")
    rest = total - sum(spent.values())
    share = 100 * rest / total
    print(f"  {'scheduler':<11} {rest:6.3f} s  {share:5.1f} %  (loop, clock, set-up, arrays)")


if __name__ == "__main__":
    main()
