"""Speed of the controller step and of the bare closed loop (prints figures; asserts nothing).

Run: ``.venv/bin/python benchmarks/controller.py``. Prints the median time of one
``controller_step``, of the literal numpy-matrix version of the same step and their ratio, and how
many times faster than real time a bare 100 s closed loop at 500 Hz runs (controller plus the
exact arc step of both robots, nothing recorded), and the same with ``closed_loop``'s recording.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path and its name would hide the
# ``controller`` package; drop that folder.
_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

import numpy as np

from controller import (
    ControllerConfig,
    ControllerState,
    SymmetricGain,
    TrackingGains,
    controller_step,
)
from controller.closed_loop import closed_loop, rest_pose
from controller.kinematics import product_step
from controller.reference import reference_step

CONFIG = ControllerConfig()
GAINS = TrackingGains(SymmetricGain(10.0, 0.0, 10.0), True, 52.0)


def _median_call_us(fn, calls: int, repeats: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - t0) / calls)
    return statistics.median(times) * 1e6


def step_times() -> tuple[float, float]:
    """Median microseconds per step: (fast step, numpy-matrix step), on varied realistic inputs."""
    rng = np.random.default_rng(0)
    Pose = tuple[float, float, float, float, float, float]
    inputs: list[tuple[Pose, float, float, float, ControllerState]] = []
    for _ in range(64):
        a = float(rng.uniform(-0.8, 0.8))
        p2 = float(rng.uniform(-3, 3))
        q: Pose = (
            0.575 * math.cos(p2) + 0.002, 0.575 * math.sin(p2) - 0.001, p2 + a, 0.0, 0.0, p2
        )  # fmt: skip
        state = ControllerState(float(rng.uniform(0.05, 0.3)), 0.2, 0.1, True)
        w = float(rng.uniform(-1, 1))
        xh, yh = (float(v) for v in rng.uniform(-0.08, 0.08, 2))
        inputs.append((q, w, xh, yh, state))
    it = [0]

    def fast() -> None:
        q, w, xh, yh, st = inputs[it[0] & 63]
        it[0] += 1
        controller_step(q, w, xh, yh, GAINS, CONFIG, st)

    def matrix() -> None:
        q, w, xh, yh, st = inputs[it[0] & 63]
        it[0] += 1
        reference_step(np.array(q), w, xh, yh, GAINS, CONFIG, st)

    return _median_call_us(fast, 20000, 15), _median_call_us(matrix, 1000, 9)


def bare_loop_speedup(seconds: float = 100.0) -> float:
    """Real-time factor of the bare loop: controller + exact kinematics, nothing kept."""
    n = round(seconds / CONFIG.dt)
    t = np.arange(n) * CONFIG.dt
    master = np.column_stack([0.02 * np.sin(2 * np.pi * t / 6.0), np.full(n, 0.05)]).tolist()
    dt = CONFIG.dt
    factors = []
    for _ in range(5):
        q = rest_pose()
        state = ControllerState()
        phi2_rate = 0.0
        t0 = time.perf_counter()
        for xh, yh in master:
            out = controller_step(q, phi2_rate, xh, yh, GAINS, CONFIG, state)
            state = out.state
            q = product_step(q, out.u, dt)
            phi2_rate = out.u[3]
        factors.append(seconds / (time.perf_counter() - t0))
    return statistics.median(factors)


def recorded_loop_speedup(seconds: float = 100.0) -> float:
    """Real-time factor of :func:`closed_loop`, which also keeps every signal in arrays."""
    n = round(seconds / CONFIG.dt)
    t = np.arange(n) * CONFIG.dt
    master = np.column_stack([0.02 * np.sin(2 * np.pi * t / 6.0), np.full(n, 0.05)])
    factors = []
    for _ in range(3):
        t0 = time.perf_counter()
        closed_loop(rest_pose(), master, GAINS, CONFIG)
        factors.append(seconds / (time.perf_counter() - t0))
    return statistics.median(factors)


def main() -> None:
    fast, matrix = step_times()
    print(f"controller step (plain floats):      {fast:8.2f} us median   (goal <= 10 us)")
    print(f"controller step (numpy matrices):    {matrix:8.2f} us median")
    print(f"ratio matrix / plain:                {matrix / fast:8.1f} x")
    bare = bare_loop_speedup()
    print(f"bare 100 s loop at 500 Hz:           {bare:8.0f} x real time (goal >= 200x)")
    print(f"closed_loop() with recording:        {recorded_loop_speedup():8.0f} x real time")


if __name__ == "__main__":
    main()
