"""What makes the true grasp error grow: the simulated lab with and without each of its
non-idealities (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/grasp.py [trials-per-participant]``. Runs NH/V trials of two
synthetic participants under the paper protocol's controller and gains on the ``lab`` profile,
then on the same profile without its slow traction variation, without motion-capture dropouts,
and with the pose estimator coasting on velocity (not dead-reckoning on the commands) through
dropouts, and prints the largest true |eL| of each trial (``/sim/truth``'s ground truth, in
memory here): its maximum and median over the trials, and how many exceed 5 mm, 1 cm and 1.5 cm.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

import numpy as np

import study.trial
from controller.metrics import grasp_distance_error
from devices.pose import PoseEstimator, PoseFilterConfig
from devices.sim.profiles import PROFILES
from study.protocol import load_protocol
from study.trial import TrialSetup, run_trial


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 12
    lab = PROFILES["lab"]
    PROFILES["without traction"] = dataclasses.replace(
        lab, robot=dataclasses.replace(lab.robot, traction_std=0.0)
    )
    no_drops = dataclasses.replace(lab.mocap, drop_probability=0.0, burst_probability=0.0)
    PROFILES["without dropouts"] = dataclasses.replace(lab, mocap=no_drops)
    paper = load_protocol("paper")
    print(f"lab robots: {lab.robot}\nlab motion capture: {lab.mocap}")
    variants = [("lab", "lab", True), ("without traction", "without traction", True),
                ("without dropouts", "without dropouts", True),
                ("lab, estimator coasting", "lab", False)]  # fmt: skip
    for label, profile, reckon in variants:
        config = PoseFilterConfig(dead_reckoning=reckon)
        setattr(study.trial, "PoseEstimator", lambda c=config: PoseEstimator(c))  # noqa: B010
        worst = []
        for seed in range(1, n + 1):
            for participant in (3, 7):
                setup = TrialSetup(
                    condition="NH/V", seed=seed, participant=participant, profile=profile,
                    controller=paper.controller, high_gain=paper.high_gain,
                    low_gain=paper.low_gain,
                )  # fmt: skip
                s = run_trial(setup).signals
                e = grasp_distance_error(s["x1"], s["y1"], s["x2"], s["y2"], setup.controller.L)
                worst.append(float(np.max(np.abs(e))))
        w = np.array(worst)
        print(
            f"{label:24s} true |eL| MAX over {len(w)} trials: largest {w.max() * 1000:.1f} mm, "
            f"median {np.median(w) * 1000:.1f} mm; over 5 mm: {int((w > 0.005).sum())}, "
            f"over 1 cm: {int((w > 0.01).sum())}, over 1.5 cm: {int((w > 0.015).sum())}"
        )


if __name__ == "__main__":
    main()
