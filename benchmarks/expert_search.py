"""Search the expert pool's parameters for Table 1 (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/expert_search.py [--seconds 1500] [--train 24] [--held-out 36]
[--penalty 3] [--start SCALES.json] [--out SCALES.json] [--write POOL.toml] [--controller]``.

A local search (a random walk that keeps a step only when it does better) over one factor per
parameter of the performance protocol's pool, each multiplying that parameter in every draw (so
the pool's spread is kept), within 1/3 to 3. A candidate runs the pool's first ``--train``
draws in the four conditions, as ``benchmarks/expert_spread.py`` does (the protocol's controller,
gains and fixed haptic gain, the whole run, no practice, compiled), with the same trial seeds for
every candidate, and scores the mean number of Table 1's 32 cells within +-30 % of the seed's
per draw, less ``--penalty`` times the sum over cells of the squared log of the median ratio
(so that a cell outside in every draw costs more than one outside now and then). At the end the
best factors run on ``--held-out`` other draws beside the pool as it is, which says how much of
the gain was the training draws' own. ``--write`` writes a copy of the pool file with the best
factors applied to each distribution's numbers. ``--controller`` also searches a factor on
the protocol's feedforward rate filter, one on its high gain and one on its eta2 (``CONTROLLER``),
which it does not write: set them in the protocol file. About 3.5 s a candidate on two cores at 12
training draws.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import time
from multiprocessing import get_context
from pathlib import Path
from typing import Any

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))

import numpy as np

from benchmarks import expert_setup, table1_ratios, within
from study.analysis.fidelity import SEED_TABLE1
from study.protocol import load_protocol
from study.trial import CONDITIONS, run_trial

#: The parameters searched: the driver's, not the lab's (Table 2's pool shares the lab), and not
#: its speed (set by Table 1's |eL|RMS through the lab's traction: docs/calibration.md).
NAMES = (
    "reaction_delay", "k_far", "k_near", "k_int", "bend_slowdown", "motor_noise",
    "hand_stiffness", "hand_damping", "haptic_yield", "visual_compliance", "cue_threshold",
    "force_threshold", "caution", "hand_drift", "drift_time", "restraint", "view_noise",
    "activation_time", "speed_rise", "speed_correction",
)  # fmt: skip
#: The controller's settings that only Table 1 reads, searched with ``--controller``: the
#: command rates' low-pass of eq 20's feedforward (``[command] rate_filter_s``), the high
#: tracking gain Lambda_HG (``[gains] high``, all three entries) and the turning scale of eq 15
#: (``[command] eta2``; the driver's mapping with it). Table 2's degraded segment has its
#: feedforward off and the low gain (Section 4.3), and the paper protocol its own eta.
CONTROLLER = ("rate_filter", "high_gain", "eta2")
#: A factor's range.
LOW, HIGH = 1.0 / 3.0, 3.0
#: Parameters that are a share (0..1) whatever the factor.
SHARES = ("haptic_yield",)

Scales = dict[str, float]
_protocol: list[Any] = []


def _one(job: tuple[int, str, Scales]) -> tuple[int, str, list[float]]:
    draw, condition, scales = job
    if not _protocol:
        _protocol.append(load_protocol("performance"))

    def scaled(p: Any) -> Any:
        changed = {k: getattr(p, k) * v for k, v in scales.items() if k not in CONTROLLER}
        for k in SHARES:
            if k in changed:
                changed[k] = min(changed[k], 1.0)
        return dataclasses.replace(p, **changed)

    setup = expert_setup(_protocol[0], draw, condition, scaled)
    for name in ("rate_filter", "eta2"):  # the controller's, and the driver's eq 15 with it
        if name in scales:
            controller = setup.controller
            value = getattr(controller, name) * scales[name]
            setup = dataclasses.replace(
                setup, controller=dataclasses.replace(controller, **{name: value})
            )
    if "high_gain" in scales:
        g, f = setup.high_gain, scales["high_gain"]
        setup = dataclasses.replace(setup, high_gain=type(g)(g.k11 * f, g.k12 * f, g.k22 * f))
    return draw, condition, [float(x) for x in run_trial(setup, compiled=True).metrics]


def ratios(pool: Any, scales: Scales, draws: list[int]) -> np.ndarray:
    """Ours over the seed's: draws x Table 1's rows x conditions."""
    return table1_ratios(pool.map(_one, [(d, c, scales) for d in draws for c in CONDITIONS]), draws)


def score(r: np.ndarray, penalty: float) -> tuple[float, np.ndarray]:
    """The search's score of ``ratios``, and the cells within per draw."""
    per_draw = within(r).sum(axis=(1, 2))
    return float(per_draw.mean() - penalty * np.sum(np.log(np.median(r, axis=0)) ** 2)), per_draw


def write_pool(source: Path, target: Path, scales: Scales) -> None:
    """A copy of the pool file ``source`` with each scaled parameter's numbers multiplied."""
    number = r"(-?\d+(?:\.\d+)?(?:[eE]-?\d+)?)"
    lines = []
    for line in source.read_text().splitlines():
        name = line.split("=", 1)[0].strip()
        if name in scales:
            f = scales[name]

            def times(m: re.Match[str], f: float = f, name: str = name) -> str:
                v = float(m.group(2)) * f
                if name in SHARES:
                    v = min(v, 1.0)
                return f"{m.group(1)}{v:.4g}"

            keys = "low|high|mean|sd|min|max|value|scale"
            head, mark, tail = line.partition("source =")  # the numbers, not the source's text
            line = re.sub(rf"(\b(?:{keys}) = ){number}", times, head) + mark + tail
        lines.append(line)
    target.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1500.0)
    ap.add_argument("--train", type=int, default=24)
    ap.add_argument("--held-out", type=int, default=36)
    ap.add_argument("--penalty", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=0, help="the search's own random steps")
    ap.add_argument("--start", type=Path, help="factors to start from (JSON)")
    ap.add_argument("--out", type=Path, help="write the best factors here (JSON)")
    ap.add_argument("--write", type=Path, help="write the pool file with them applied here")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--controller", action="store_true", help="also search the controller's CONTROLLER"
    )
    args = ap.parse_args()
    names = NAMES + CONTROLLER if args.controller else NAMES
    rng = np.random.default_rng(args.seed)
    train = list(range(1, args.train + 1))
    held = list(range(args.train + 1, args.train + 1 + args.held_out))
    best: Scales = json.loads(args.start.read_text()) if args.start else {}
    with get_context("spawn").Pool(args.jobs) as pool:
        best_score, within = score(ratios(pool, best, train), args.penalty)
        print(f"start: score {best_score:.3f}, cells within {within.mean():.2f} a draw", flush=True)
        t0, tried = time.monotonic(), 0
        while time.monotonic() - t0 < args.seconds:
            tried += 1
            candidate = dict(best)
            for name in rng.choice(names, size=int(rng.integers(1, 4)), replace=False):
                step = float(np.exp(rng.normal(0.0, 0.2)))
                candidate[str(name)] = float(
                    np.clip(candidate.get(str(name), 1.0) * step, LOW, HIGH)
                )
            s, w = score(ratios(pool, candidate, train), args.penalty)
            if s > best_score:
                best, best_score, within = candidate, s, w
                shown = ", ".join(f"{k} x{v:.3f}" for k, v in sorted(best.items()))
                print(
                    f"{tried} tried, {time.monotonic() - t0:.0f} s: score {s:.3f}, cells within "
                    f"{w.mean():.2f} a draw; {shown}",
                    flush=True,
                )
                if args.out:
                    args.out.write_text(json.dumps(best, indent=1, sort_keys=True) + "\n")
        print(f"{tried} candidates in {time.monotonic() - t0:.0f} s")
        for label, scales in (("the pool as it is", {}), ("the best factors", best)):
            r = ratios(pool, scales, held)
            s, w = score(r, args.penalty)
            print(
                f"held-out draws {held[0]}-{held[-1]}, {label}: score {s:.3f}, cells within "
                f"{w.mean():.2f} a draw (range {w.min()}-{w.max()}; all 32 in "
                f"{np.mean(w == 32) * 100:.0f} %); medians of ours over the seed's:"
            )
            med = np.median(r, axis=0)
            for row, values in zip(SEED_TABLE1, med, strict=True):
                print(f"  {row:18s}" + "".join(f"{v:7.2f}" for v in values))
    if args.write:
        source = load_protocol("performance").population.path
        assert source is not None  # the performance protocol names its pool's file
        write_pool(source, args.write, best)
        print(f"wrote {args.write}")


if __name__ == "__main__":
    main()
