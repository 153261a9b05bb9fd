"""Speed of a whole simulated trial (prints figures; asserts nothing).

Run: ``.venv/bin/python benchmarks/trial.py [--against REF]``. Runs a full 100 s trial (a slow
synthetic driver, so it ends on the time limit) with every rate and the ``lab`` profile on one
core (the compiled loop, as ``study power`` runs it), and prints how many times faster than real
time it ran, the same trial on the Python loop (and whether it is the same, bit for bit), and the
Python loop's wall time in each task.

``--against REF`` (default: the last commit before the loop took its devices from the rig) runs
the same trial with the project as it was at that git revision (exported to a temporary folder),
alternating old and new runs, each in a fresh process, so the two loops are compared on the same
machine at the same moment; it also says whether both give the same signals bit for bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path; keep it from hiding packages.
_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))  # for benchmarks.controller, the yardstick

import numpy as np

from study.trial import TrialSetup, participant_params, run_trial

#: The last commit whose trial loop built its simulated devices inside itself.
BEFORE_LAB = "f13f861"

# One timed run in a fresh process, in whichever tree is first on sys.path: prints the wall time,
# the simulated time and a digest of every recorded signal.
_ONE_RUN = """
import dataclasses, hashlib, json, time
from study.trial import SIGNALS, TrialSetup, participant_params, run_trial
slow = dataclasses.replace(participant_params(1, 1), preferred_speed=0.07)
setup = TrialSetup(condition="H/V", seed=1, participant=1, profile="lab", participant_params=slow)
run_trial(setup)  # warm-up
t0 = time.perf_counter()
r = run_trial(setup)
wall = time.perf_counter() - t0
h = hashlib.sha256()
for name in SIGNALS:
    h.update(r.signals[name].tobytes())
print(json.dumps({"wall": wall, "time": r.time, "digest": h.hexdigest()}))
"""


def export(ref: str, into: Path) -> Path:
    """The project's tree at git revision ``ref``, unpacked into ``into``."""
    tar = subprocess.run(
        ["git", "-C", str(_here.parent), "archive", "--format=tar", ref],
        capture_output=True,
        check=True,
    ).stdout
    with tarfile.open(fileobj=BytesIO(tar)) as t:
        t.extractall(into, filter="data")
    return into


def one_run(tree: Path) -> dict[str, float | str]:
    out = subprocess.run(
        [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(tree)!r})\n{_ONE_RUN}"],
        capture_output=True,
        text=True,
        check=True,
        cwd=tree,
    ).stdout
    result: dict[str, float | str] = json.loads(out.strip().splitlines()[-1])
    return result


def compare(ref: str, rounds: int = 5) -> None:
    """Old and new loop on the same trial, alternating, each run in a fresh process."""
    with tempfile.TemporaryDirectory() as tmp:
        old_tree = export(ref, Path(tmp))
        old: list[dict[str, float | str]] = []
        new: list[dict[str, float | str]] = []
        for k in range(rounds):
            pair = [(new, _here.parent), (old, old_tree)]
            for runs, tree in pair if k % 2 == 0 else pair[::-1]:
                runs.append(one_run(tree))
    wall_new = statistics.median(float(r["wall"]) for r in new)
    wall_old = statistics.median(float(r["wall"]) for r in old)
    same = {r["digest"] for r in new} == {r["digest"] for r in old} and len(
        {r["digest"] for r in new}
    ) == 1
    sim = float(new[0]["time"])
    print(
        f"new loop (this tree):      {wall_new:6.3f} s  {sim / wall_new:6.1f} x   (median of {rounds}, fresh processes)"
    )
    print(
        f"old loop ({ref}):         {wall_old:6.3f} s  {float(old[0]['time']) / wall_old:6.1f} x   (alternating with the new)"
    )
    print(
        f"new / old wall time:       {wall_new / wall_old:6.3f}   same signals bit for bit: {same}"
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--against", default=BEFORE_LAB, help="git revision of the old loop")
    parser.add_argument("--no-old", action="store_true", help="time only the current loop")
    args = parser.parse_args()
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
    digest = hashlib.sha256(b"".join(v.tobytes() for v in result.signals.values())).hexdigest()
    print(f"trial: {result.outcome} after {result.time:.1f} s simulated ({setup.condition}, lab)")
    print(f"wall time (median of 5):   {wall:6.3f} s   (signals {digest[:12]})")
    print(f"real-time factor:          {result.time / wall:6.1f} x   (goal >= 500x, floor 200x)")
    # The same trial on the Python loop (run_trial(compiled=False)): the same signals?
    t0 = time.perf_counter()
    python = run_trial(setup, compiled=False)
    wall_py = time.perf_counter() - t0
    same = (
        all(
            np.array_equal(python.signals[k].view(np.uint64), v.view(np.uint64))
            for k, v in result.signals.items()
        )
        and python.summary() == result.summary()
    )
    print(
        f"the Python loop:           {wall_py:6.3f} s  {result.time / wall_py:6.1f} x   "
        f"(compiled is {wall_py / wall:.0f} times faster; same trial bit for bit: {same})"
    )
    if not args.no_old:
        compare(args.against)
    # The machine's speed varies (a shared VM): the controller step, timed in the same run, is
    # the yardstick (3.7 us when this machine is quiet) for comparing runs.
    from benchmarks.controller import step_times

    fast, _ = step_times()
    print(f"machine yardstick:         controller step {fast:.2f} us in this run")
    spent: dict[str, float] = {}
    t0 = time.perf_counter()
    run_trial(setup, timings=spent)
    total = time.perf_counter() - t0
    print("time per task of the Python loop (one instrumented run; the timers add their cost):")
    for name, seconds in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {name:<11} {seconds:6.3f} s  {100 * seconds / total:5.1f} %")
    rest = total - sum(spent.values())
    share = 100 * rest / total
    print(f"  {'scheduler':<11} {rest:6.3f} s  {share:5.1f} %  (loop, clock, set-up, arrays)")


if __name__ == "__main__":
    main()
