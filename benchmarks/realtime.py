"""Real-time loop quality on this machine (prints figures; asserts nothing: it is a noisy VM).

Run: ``.venv/bin/python benchmarks/realtime.py [seconds]`` (default 60). Runs the scheduler on
the wall clock with a 1 kHz task (the master device: a haptic-cue computation) and a 500 Hz task
(a controller step) for the given time, then a naive loop that calls ``time.sleep(period)``
between 1 kHz iterations for as long, and prints for each the deadline-miss rate and the 99th
percentile of the lateness. "Late" means more than 0.5 ms after the deadline, "missed" means
after the next instant's deadline.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

from controller import (
    ControllerConfig,
    ControllerState,
    SymmetricGain,
    TrackingGains,
    controller_step,
)
from controller.feedback import feasible_direction, haptic_cue, mismatch
from study.scheduler import Lateness, Rate, Schedule, run_wall_clock

CONFIG = ControllerConfig()
GAINS = TrackingGains(SymmetricGain(10.0, 0.0, 10.0), True, 52.0)
Q = (0.575, 0.001, 0.1, 0.0, 0.0, 0.05)


def device(now: int) -> None:
    fx, fy = feasible_direction(0.99, 0.05, 4.0, 12.0, 0.575)
    d = mismatch(0.01, 0.03, fx, fy)
    haptic_cue(d[0], d[1], 52.0, 12.0)


def control(now: int) -> None:
    controller_step(Q, 0.05, 0.01, 0.03, GAINS, CONFIG, ControllerState(0.2, 0.1, 0.1, True))


def naive(seconds: float) -> Lateness:
    """for each period: work, then time.sleep(period); lateness against the ideal grid."""
    stats = Lateness()
    period = 0.001
    start = time.perf_counter()
    k = 0
    while True:
        now = time.perf_counter()
        ideal = start + k * period
        if now - start > seconds:
            return stats
        late = now - ideal
        stats.instants += 1
        stats.samples.append(late)
        stats.max_s = max(stats.max_s, late)
        stats.late += late > 0.0005
        stats.missed += late > period
        device(0)
        if k % 2 == 0:
            control(0)
        time.sleep(period)
        k += 1


def report(name: str, s: Lateness) -> None:
    print(
        f"{name:<34} {s.instants:>8} instants  late {100 * s.late / s.instants:6.2f} %  "
        f"missed {100 * s.missed / s.instants:6.2f} %  p99 {1e6 * s.p99():9.0f} us  max {1e3 * s.max_s:7.1f} ms"
    )


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    sched = Schedule([Rate("device", 1000, device), Rate("controller", 500, control)])
    report("absolute deadlines, 1 kHz + 500 Hz", run_wall_clock(sched, seconds))
    report("naive time.sleep(1 ms) loop", naive(seconds))


if __name__ == "__main__":
    main()
