"""Speed of ``study power`` (prints figures; asserts nothing).

Run: ``.venv/bin/python benchmarks/power.py [--subjects 4:12:2] [--studies 50] [--jobs 2]``.

1. Trials per second per core: the paper protocol's trials (each condition, practice and
   attempts' settings, several seeds) run one after another in this process, without logs, as
   a power run's sessions run them.
2. The wall time of a ``--subjects`` x ``--studies`` power run of the paper protocol on this
   machine, with the local process pool and with Dask's LocalCluster, in the same run (each
   from an empty session store; the same sessions, so the same table, which is checked).
   ``--studies`` below 50 times a smaller run and also prints what 50 would take at the same
   rate of sessions (sessions are independent: the wall time is proportional to their count).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

# Run as a script, this file's folder comes first on sys.path; keep it from hiding packages.
_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))

from study.power import SessionCache, cache_path, make_spec, power_table, run_sessions


def trials_per_second(count: int) -> tuple[float, float]:
    """(trials per second, times real time) of ``count`` paper trials on this core."""
    from study.protocol import load_protocol
    from study.session import _setup
    from study.trial import run_trial

    proto = load_protocol("paper")
    names = [c.name for c in proto.conditions]
    setups = [
        _setup(proto, names[k % 4], 1000 + k, "lab", None, 52.0, True, proto.time_limit_s)
        for k in range(count)
    ]
    run_trial(setups[0])  # warm-up (imports, caches)
    t0 = time.perf_counter()
    simulated = sum(run_trial(s).time for s in setups)
    wall = time.perf_counter() - t0
    return count / wall, simulated / wall


def timed_run(
    subjects: str, studies: int, jobs: int, scheduler: str
) -> tuple[float, int, list[Any]]:
    spec = make_spec("paper", subjects, studies, 1)
    with tempfile.TemporaryDirectory() as tmp:
        cache = SessionCache(cache_path(Path(tmp), spec))
        t0 = time.perf_counter()
        ran = run_sessions(spec, cache, jobs=jobs, scheduler=scheduler)
        rows, _ = power_table(spec, cache.results)
        wall = time.perf_counter() - t0
    return wall, ran, rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--subjects", default="4:12:2")
    parser.add_argument("--studies", type=int, default=50)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--trials", type=int, default=8, help="trials timed for the per-core rate")
    args = parser.parse_args()
    rate, factor = trials_per_second(args.trials)
    print(f"trials per second per core: {rate:5.2f}   ({factor:5.1f} x real time, paper trials)")
    walls = {}
    tables = []
    for scheduler in ("processes", "local"):
        wall, ran, rows = timed_run(args.subjects, args.studies, args.jobs, scheduler)
        walls[scheduler] = wall
        tables.append(rows)
        name = "process pool" if scheduler == "processes" else "Dask LocalCluster"
        line = (
            f"{args.subjects} x {args.studies} power run, {name:<17} ({args.jobs} workers): "
            f"{wall:7.1f} s for {ran} sessions ({wall / ran:.2f} s each)"
        )
        if args.studies != 50:
            line += f"; 50 studies at this rate: {wall * 50 / args.studies / 60:.1f} min"
        print(line)
    print(f"same power table on both: {tables[0] == tables[1]}")
    ratio = walls["local"] / walls["processes"]
    print(f"LocalCluster / process pool wall time: {ratio:.2f}")


if __name__ == "__main__":
    main()
