"""How often a synthetic driver turns robot 1 around (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/branch.py [--draws 12] [--speed-correction X]``. The
tracking control has two branches that move the camera alike (docs/controller.md, eq 14's
claim): robot 1 ahead of the camera robot, or turned around (the relative heading past 90
degrees, u1L negative), and a command that swings through turning on the spot can carry the
pair from one to the other. The seed's robots never turned around. For each protocol's pool
(the performance protocol's expert, the paper protocol's drivers) this draws participants as a
study does and runs each in the four conditions (the protocol's gains, the paper protocol's
degraded after line 2, the fixed haptic gain), and prints per condition how many attempts ran
on the reversed branch, the share of time they spent there, and the timeouts, with robot 1's
turning command: its RMS, the share of time at the controller's turning limit, and the share
with its commanded wheel speeds past the wheels' limit, and how robot 1 turns against the camera
robot: the RMS of each one's true turning rate and of their relative heading ``a`` and its rate
(medians over the attempts).
``--speed-correction X`` overrides the pools' ``speed_correction`` (0: the driver of before).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from multiprocessing import get_context
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))

import numpy as np

from devices.sim.profiles import PROFILES
from study.analysis.extract import turned_around_s
from study.protocol import load_protocol
from study.session import _setup
from study.trial import CONDITIONS, run_trial

Job = tuple[str, int, str, float | None]


def _one(job: Job) -> tuple[str, str, float, str, float, float, float, float, float, float, float]:
    name, seed, condition, correction = job
    protocol = load_protocol(name)
    p = protocol.population.draw(np.random.default_rng([seed, 1, 0]))
    if correction is not None:
        p = dataclasses.replace(p, speed_correction=correction)
    kh = protocol.haptic_gain or protocol.haptic_default_gain
    degrade = protocol.degrade_at_line2
    setup = _setup(protocol, condition, 1000 + seed, "lab", p, kh, degrade, protocol.time_limit_s)
    result = run_trial(setup)
    s = result.signals
    turned = turned_around_s(s["t"], s["phi1"], s["phi2"]) / s["t"][-1]  # share of the run
    u2 = result.signals["u2_l"]
    limited = np.abs(u2) >= 0.999 * protocol.controller.max_turn_rate
    rms = float(np.sqrt(np.mean(u2**2)))
    robot = PROFILES["lab"].robot
    v1, w1 = result.signals["v1"], result.signals["w1"]
    wheel = (np.abs(v1) + 0.5 * robot.track * np.abs(w1)) / robot.wheel_radius
    past = float(np.mean(wheel > robot.wheel_speed_limit))
    t = s["t"]
    phi1, phi2 = np.unwrap(s["phi1"]), np.unwrap(s["phi2"])
    ms = [float(np.sqrt(np.mean(x**2))) for x in (np.gradient(phi1, t), np.gradient(phi2, t))]
    a = np.angle(np.exp(1j * (phi1 - phi2)))  # wrapped to +-pi
    a_rms = float(np.sqrt(np.mean(a**2)))
    a_rate = float(np.sqrt(np.mean(np.gradient(np.unwrap(a), t) ** 2)))
    return (
        name,
        condition,
        turned,
        result.outcome,
        rms,
        float(np.mean(limited)),
        past,
        ms[0],
        ms[1],
        a_rms,
        a_rate,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=12)
    ap.add_argument("--speed-correction", type=float, default=None)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    names = ("performance", "paper")
    jobs = [
        (n, s, c, args.speed_correction)
        for n in names
        for s in range(1, args.draws + 1)
        for c in CONDITIONS
    ]
    with get_context("spawn").Pool(args.jobs) as pool:
        results = pool.map(_one, jobs)
    correction = args.speed_correction
    override = "" if correction is None else f", speed_correction {correction}"
    print(f"{args.draws} draws of each pool, one attempt per condition{override}")
    for n in names:
        print(f"{n}: attempts with robot 1 turned around (share of their time), timeouts")
        for c in CONDITIONS:
            mine = [r for r in results if r[0] == n and r[1] == c]
            turned = [r[2] for r in mine if r[2] > 0.0]
            share = f" ({np.mean(turned) * 100:.0f} % of the time)" if turned else ""
            timeouts = sum(r[3] == "timeout" for r in mine)
            rms, limited, past, w1, w2, a, a_rate = (
                np.median([r[k] for r in mine]) for k in range(4, 11)
            )
            print(
                f"  {c:6s} {len(turned):2d} of {len(mine)}{share}, {timeouts} timeouts; robot 1's "
                f"turning {rms:.2f} rad/s RMS, {limited * 100:.0f} % of the time at the limit, "
                f"its wheels past theirs {past * 100:.0f} %; true turning RMS robot 1 {w1:.2f}, "
                f"camera robot {w2:.2f} rad/s; a {a:.2f} rad RMS, changing at {a_rate:.2f} rad/s"
            )


if __name__ == "__main__":
    main()
