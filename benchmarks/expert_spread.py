"""How much one run's maxima vary for the performance protocol's expert (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/expert_spread.py [--seeds 6] [--first 1] [--no-yield]
[--set NAME=VALUE ...] [--lab NAME=VALUE ...] [--cells]``. Table 1's MAX rows are each one
attempt's largest sample. This draws the performance protocol's synthetic expert and runs it in
every condition with several trial seeds (its practice and its session left out: the protocol's
controller, gains and fixed haptic gain, no degradation, the whole run, compiled), and prints
each condition's |ew|MAX, |eL|MAX and ||d||MAX per seed with their median and range, beside the
seed's Table 1.

``--first``: the first draw (draws ``first`` to ``first + seeds - 1``), so that held-out draws
can be run. ``--no-yield``: the expert does not yield to the haptic force on purpose (its hand's
impedance still does), to see what the haptic cue itself does to them. ``--set NAME=VALUE``
(repeatable) sets one of the driver's parameters in every draw (``NAME=xF`` multiplies it by F
instead), to compare a change with the pool as it is on the same draws and trial seeds.
``--lab NAME=VALUE`` (repeatable, the same forms) sets one of the lab profile's robot figures
(``devices.sim.profiles.RobotProfile``: ``traction_std``, ``speed_error_std``, ...), compiled
all the same; a figure whose random draws come last (the speed error) leaves the streams before
it as they were.
``--cells``: also every Table 1 cell's median ratio to the seed's and the share of draws within
+-30 %, and the cells within per draw (what ``benchmarks/fidelity.py`` counts, without the
practice run and with these trial seeds), and each row's spread over the conditions beside the
seed's (as ``fidelity.py --studies K`` ranks it), and the grasp's tails (the median of each
run's |eL|MAX over its |eL|RMS beside the seed's).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from multiprocessing import get_context
from pathlib import Path
from typing import TypeVar

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))

import numpy as np

from benchmarks import expert_setup, table1_ratios, within
from devices.sim.participant import ParticipantParams
from devices.sim.profiles import LAB, ProfileError, RobotProfile, changed_name
from study.analysis.fidelity import SEED_TABLE1, condition_spread
from study.protocol import load_protocol
from study.trial import CONDITIONS, run_trial

ROWS = ("|ew|MAX (rad/s)", "|eL|MAX (m)", "||d||MAX (m)")  #: the rows printed per seed
Changes = tuple[tuple[str, str, float], ...]  # (name, "=" or "x", value)
T = TypeVar("T")


def _change(text: str, option: str, of: type, what: str) -> tuple[str, str, float]:
    """``NAME=VALUE`` or ``NAME=xFACTOR`` with NAME a number field of dataclass ``of`` ->
    (name, "=" or "x", number)."""
    name, sep, value = text.partition("=")
    names = {f.name for f in dataclasses.fields(of) if f.type in ("float", float)}
    if not sep or name not in names:
        raise argparse.ArgumentTypeError(f"{option} {text!r}: want NAME=VALUE with NAME {what}")
    how, number = ("x", value[1:]) if value.startswith("x") else ("=", value)
    try:
        return name, how, float(number)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{option} {text!r}: {number!r} is not a number") from None


def parse_set(text: str) -> tuple[str, str, float]:
    """``--set``: one of the driver's parameters."""
    return _change(text, "--set", ParticipantParams, "a parameter")


def parse_lab(text: str) -> tuple[str, str, float]:
    """``--lab``: one of the lab profile's robot figures (devices.sim.profiles.RobotProfile)."""
    return _change(text, "--lab", RobotProfile, "a robot figure of the lab profile")


def _changed(thing: T, changes: Changes) -> T:
    """``thing`` (a dataclass) with ``changes`` made."""
    new = {n: v if how == "=" else getattr(thing, n) * v for n, how, v in changes}
    return dataclasses.replace(thing, **new)  # type: ignore[type-var]


def _lab_named(lab: Changes) -> str:
    """The lab profile with ``lab``'s robot figures changed, by name, as a rig would change it
    (devices.sim.profiles.changed_name; ProfileError for a value the figure cannot take)."""
    robot = dataclasses.asdict(_changed(LAB.robot, lab))
    return changed_name("lab", {"robot": {n: robot[n] for n, _, _ in lab}}) if lab else "lab"


def _one(job: tuple[int, str, bool, Changes, str]) -> tuple[int, str, list[float]]:
    seed, condition, no_yield, changes, profile = job
    protocol = load_protocol("performance")

    def change(p: ParticipantParams) -> ParticipantParams:
        p = _changed(p, changes)
        return dataclasses.replace(p, haptic_yield=0.0) if no_yield else p

    setup = expert_setup(protocol, seed, condition, change, profile)
    return seed, condition, [float(x) for x in run_trial(setup, compiled=True).metrics]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--first", type=int, default=1)
    ap.add_argument("--no-yield", action="store_true")
    ap.add_argument("--set", type=parse_set, action="append", default=[], dest="changes")
    ap.add_argument("--lab", type=parse_lab, action="append", default=[])
    ap.add_argument("--cells", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    draws = list(range(args.first, args.first + args.seeds))
    changes: Changes = tuple(args.changes)
    lab: Changes = tuple(args.lab)
    try:
        profile = _lab_named(lab)
    except ProfileError as exc:
        ap.error(f"--lab: {exc}")
    jobs = [(s, c, args.no_yield, changes, profile) for s in draws for c in CONDITIONS]
    with get_context("spawn").Pool(args.jobs) as pool:
        results = pool.map(_one, jobs)
    ratio = table1_ratios(results, draws)  # draws x Table 1's rows x conditions
    said = ", ".join(
        [f"{n} {'x' if how == 'x' else '='}{v:g}" for n, how, v in changes]
        + [f"the lab's {n} {'x' if how == 'x' else '='}{v:g}" for n, how, v in lab]
    )
    print(
        f"performance protocol's expert, draws {draws[0]}-{draws[-1]}"
        + (", no yield" * args.no_yield)
        + (f", {said}" if said else "")
    )
    rows = list(SEED_TABLE1)
    for row in ROWS:
        print(row)
        i = rows.index(row)
        for k, c in enumerate(CONDITIONS):
            seed_value = SEED_TABLE1[row][k]
            v = ratio[:, i, k] * seed_value
            print(
                f"  {c:6s} median {np.median(v):.4f} (range {v.min():.4f}-{v.max():.4f}, "
                f"{v.min() / seed_value:.2f}-{v.max() / seed_value:.2f} of the seed's "
                f"{seed_value:.4f})  per seed: {' '.join(f'{x:.3f}' for x in v)}"
            )
    if args.cells:
        inside = within(ratio)
        per_draw = inside.sum(axis=(1, 2))
        print(
            f"cells within +-30 % a draw: {per_draw.mean():.2f} ({per_draw.min()}-"
            f"{per_draw.max()}), all 32 in {np.mean(per_draw == 32):.0%} of draws"
        )
        print("median ratio (share of draws within +-30 %): " + " / ".join(CONDITIONS))
        median, share = np.median(ratio, axis=0), inside.mean(axis=0)
        for i, row in enumerate(rows):
            cells = "  ".join(
                f"{median[i, k]:5.2f}{'*' if abs(median[i, k] - 1) > 0.3 else ' '}"
                f"({share[i, k]:.2f})"
                for k in range(len(CONDITIONS))
            )
            print(f"  {row:18s} {cells}")
        seed = np.array(list(SEED_TABLE1.values()))  # Table 1's rows x conditions
        rms, top = rows.index("|eL|RMS (m)"), rows.index("|eL|MAX (m)")
        values = ratio * seed
        tail = values[:, top] / values[:, rms]
        print(
            "a run's |eL|MAX over its |eL|RMS, medians (the grasp's tails): "
            + " / ".join(f"{m:.2f}" for m in np.median(tail, axis=0))
            + "; the seed's "
            + " / ".join(f"{m:.2f}" for m in seed[top] / seed[rms])
        )
        print(
            "each row's spread over the conditions (CV, study.analysis.fidelity.condition_spread): "
            "the seed's, the draws' median and range, the share of draws as flat as the seed's"
        )
        for i, row in enumerate(rows):
            seed_cv = condition_spread(SEED_TABLE1[row])
            ours = np.array([condition_spread(list(r * SEED_TABLE1[row])) for r in ratio[:, i]])
            print(
                f"  {row:18s} seed {seed_cv:6.1%}  draws {np.median(ours):6.1%} "
                f"({ours.min():.1%}-{ours.max():.1%}), {np.mean(ours <= seed_cv):.2f} as flat"
            )


if __name__ == "__main__":
    main()
