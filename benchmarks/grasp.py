"""What makes the true grasp error grow: the simulated lab with and without motion-capture
dropouts (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/grasp.py [trials-per-participant]``. Runs NH/V trials of two
synthetic participants on the ``lab`` profile and on the same profile without dropouts (single
frames and bursts), and prints the largest true |eL| (``/sim/truth``'s ground truth, in memory
here) per profile: its maximum and median over the trials and how many exceed 5 mm and 1 cm.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

import numpy as np

from devices.sim.profiles import PROFILES
from study.trial import TrialSetup, run_trial


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 12
    lab = PROFILES["lab"]
    no_drops = dataclasses.replace(lab.mocap, drop_probability=0.0, burst_probability=0.0)
    PROFILES["lab-without-dropouts"] = dataclasses.replace(lab, mocap=no_drops)
    print(f"lab motion capture: {lab.mocap}")
    for profile in ("lab", "lab-without-dropouts"):
        worst = []
        for seed in range(1, n + 1):
            for participant in (3, 7):
                setup = TrialSetup(
                    condition="NH/V", seed=seed, participant=participant, profile=profile
                )
                s = run_trial(setup).signals
                e = np.hypot(s["x1"] - s["x2"], s["y1"] - s["y2"]) - setup.controller.L
                worst.append(float(np.max(np.abs(e))))
        w = np.array(worst)
        print(
            f"{profile:22s} true |eL| MAX over {len(w)} trials: largest {w.max() * 1000:.1f} mm, "
            f"median {np.median(w) * 1000:.1f} mm; over 5 mm: {int((w > 0.005).sum())}, "
            f"over 1 cm: {int((w > 0.01).sum())}"
        )


if __name__ == "__main__":
    main()
