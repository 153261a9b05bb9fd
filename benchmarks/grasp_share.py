"""How much of one run's grasp error is the lab's and how much the driver's (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/grasp_share.py [--draws 8] [--first 17] [--runs 8]
[--conditions NH/NV,NH/V]``, about 10 s at the defaults on 2 cores.

Table 1's |eL|MAX is one run's largest grasp error. A simulated trial draws its random numbers
from three independent streams: the robots' (traction and slip), the motion capture's and the
participant's (its observation and motor noise, lapses). This takes the performance protocol's
synthetic expert in the setting of ``benchmarks/expert_spread.py`` (draw ``d``: its parameters,
trial seed ``1000 + d``, no practice, the whole run, compiled) and re-runs each draw ``--runs``
times with only the robots' stream replaced by another (the lab varied, the driver as it was),
then ``--runs`` times with only the participant's replaced (the driver's noise varied, the lab as
it was). The coefficient of variation of |eL|RMS and |eL|MAX over each set of runs says how much
of a single run's value is the lab's realisation and how much the driver's; its median over the
draws is printed, with the lab's share of the two variances, and the spread over the draws
themselves (every stream and the parameters varied) beside it.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from multiprocessing import get_context
from pathlib import Path
from typing import Any

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))

import numpy as np

from benchmarks import expert_setup

#: the stream being replaced in this worker and the key of its replacement: set per job
_CURRENT: dict[str, Any] = {"stream": "", "key": (0, 0)}


def _replace_streams() -> None:
    """Worker initialiser: the robots' and the participant's constructors take the replacement
    generator when their stream is the one being varied (the trial's other streams are left)."""
    import devices.sim.participant as participant
    import devices.sim.robots as robots

    robots_init = robots.SimRobots.__init__
    driver_init = participant.SyntheticParticipant.__init__

    def new_robots(
        self: Any, profile: Any, q0: Any, rate: Any, rng: Any, *a: Any, **k: Any
    ) -> None:
        if _CURRENT["stream"] == "lab":
            rng = np.random.default_rng([77, *_CURRENT["key"]])
        robots_init(self, profile, q0, rate, rng, *a, **k)

    def new_driver(self: Any, *a: Any, **k: Any) -> None:
        if _CURRENT["stream"] == "driver":  # rng: the last positional argument (study/lab.py)
            a = (*a[:-1], np.random.default_rng([88, *_CURRENT["key"]]))
        driver_init(self, *a, **k)

    setattr(robots.SimRobots, "__init__", new_robots)  # noqa: B010 (a patch, on purpose)
    setattr(participant.SyntheticParticipant, "__init__", new_driver)  # noqa: B010


def _one(job: tuple[int, str, str, int]) -> tuple[int, str, str, float, float]:
    draw, condition, stream, k = job
    from study.protocol import load_protocol
    from study.trial import run_trial

    _CURRENT["stream"], _CURRENT["key"] = stream, (draw, k)
    setup = expert_setup(load_protocol("performance"), draw, condition)
    m = run_trial(setup, compiled=True).metrics
    return draw, condition, stream, float(m[0]), float(m[1])


def _cv(values: list[float]) -> float:
    x = np.asarray(values)
    return float(x.std() / x.mean())


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--first", type=int, default=17)
    ap.add_argument("--runs", type=int, default=8, help="runs per draw with one stream replaced")
    ap.add_argument("--conditions", default="NH/NV,NH/V")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    conditions = args.conditions.split(",")
    draws = range(args.first, args.first + args.draws)
    jobs = [
        (d, c, s, k)
        for d in draws
        for c in conditions
        for s, runs in (("lab", args.runs), ("driver", args.runs), ("", 1))
        for k in range(runs)
    ]
    with get_context("spawn").Pool(args.jobs, initializer=_replace_streams) as pool:
        rows = pool.map(_one, jobs, chunksize=4)
    runs: dict[tuple[int, str, str], list[tuple[float, float]]] = defaultdict(list)
    for d, c, s, rms, peak in rows:
        runs[(d, c, s)].append((rms, peak))
    print(
        f"== the performance protocol's expert, draws {draws.start}-{draws.stop - 1}, "
        f"{args.runs} runs each with one stream replaced"
    )
    for c in conditions:
        print(c)
        for i, name in enumerate(("|eL|RMS", "|eL|MAX")):
            cv = {
                s: float(np.median([_cv([r[i] for r in runs[(d, c, s)]]) for d in draws]))
                for s in ("lab", "driver")
            }
            share = cv["lab"] ** 2 / (cv["lab"] ** 2 + cv["driver"] ** 2)
            across = _cv([runs[(d, c, "")][0][i] for d in draws])
            print(
                f"  {name}: CV {cv['lab']:.3f} with the lab's stream varied, "
                f"{cv['driver']:.3f} with the driver's; the lab's share of the two variances "
                f"{share:.0%}; across the draws (everything varied) {across:.3f}"
            )


if __name__ == "__main__":
    main()
