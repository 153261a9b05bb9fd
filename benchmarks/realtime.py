"""Real-time loop quality on this machine (prints figures; asserts nothing: it is a noisy VM).

Run: ``.venv/bin/python benchmarks/realtime.py [seconds] [person]`` (default 60 per case;
``person`` runs case 5 alone). Cases:

1. the scheduler on the wall clock with a 1 kHz task (the master device: a haptic-cue
   computation) and a 500 Hz task (a controller step), one process;
2. the same while a trial log is being written (the MCAP writer thread compressing ~3,500
   messages a second in the same interpreter);
3. as 2, with the 1 kHz loop in a process of its own, exchanging the handle position and the
   feasible direction with the 500 Hz process through shared memory;
4. a naive loop that calls ``time.sleep(period)`` between 1 kHz iterations;
5. the real trial loop on the simulated lab with a person's seat, on the wall clock and logged,
   once with the participant's window open (its own process, drawing at 30 Hz, a scripted mouse
   path as input; SDL's dummy driver unless there is a display) and once with the window closed
   (the same loop writing to the same shared memory, no window process), alternating; lateness
   from the log's /timing channel (p99 of each second, and missed instants per second).

For each it prints the deadline-miss rate and the 99th percentile of the lateness of the 1 kHz
instants. "Late" means more than 0.5 ms after the deadline, "missed" means after the next
instant's deadline.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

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
from study.log import TrialLog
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


class LogLoad:
    """A trial log being written at the rate of a real trial (~3,500 messages a second)."""

    def __init__(self, path: Path) -> None:
        self.log = TrialLog(path, {"kind": "benchmark"})
        self.k = 0

    def task(self, now: int) -> None:  # at 1 kHz: 3.5 messages per call on average
        log = self.log
        log.signal("/sim/truth", now, (0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
        log.signal("/master", now, (0.01, 0.02, 0.1, 0.2, 0.3, 0.4))
        if self.k % 2 == 0:
            log.signal("/estimate", now, (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7))
            log.signal("/controller", now, tuple(float(i) for i in range(28)))
        self.k += 1


def _own_process(seconds: float, shared: Any, conn: Any) -> None:
    def device_shared(now: int) -> None:
        fx, fy = shared[2], shared[3]  # feasible direction from the controller process
        d = mismatch(0.01, 0.03, fx, fy)
        haptic_cue(d[0], d[1], 52.0, 12.0)
        shared[0], shared[1] = 0.01, 0.03  # handle position for the controller process

    stats = run_wall_clock(Schedule([Rate("device", 1000, device_shared)]), seconds)
    conn.send(stats)


def _person_trial(seconds: float, window: bool, tmp: Path) -> tuple[float, float, float, float]:
    """One wall-clock trial with a person's seat (the scripted hand pushes straight on, so the
    robots may hit the first bend before ``seconds``); (median p99 s, worst p99 s, missed per
    second, frames drawn per second of the trial)."""
    import os

    from devices.screen.station import ParticipantScreen
    from study.lab import person_seat, screen_scene, simulated_lab
    from study.logread import read_log
    from study.record import record_trial
    from study.trial import TrialSetup

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    setup = TrialSetup(condition="H/V", seed=1, time_limit=seconds)
    path = [{"t": 0.1, "type": "mousedown", "pos": [800, 200]}]
    screen = ParticipantScreen(
        screen_scene(setup.course), input="mouse", substitute="pull", script=[path]
    )
    if window:
        screen.open()
    else:  # the loop's side alone: the same memory writes and reads, nobody drawing
        screen.gone = lambda: None  # type: ignore[method-assign]
    lab = simulated_lab(setup, person_seat(screen, "pull"), wall_clock=True)
    screen.begin()
    f0 = screen.frames()
    log = tmp / f"person-{window}-{time.monotonic_ns()}.mcap"
    result = record_trial(setup, log, trial_options={"lab": lab})
    frames = screen.frames() - f0
    screen.close()
    t = read_log(log, ["/timing"]).signal("/timing")
    p99 = sorted(t["p99_lateness_s"].tolist())
    return p99[len(p99) // 2], p99[-1], float(t["missed"].mean()), frames / result.time


def person_case(seconds: float) -> None:
    rows: dict[bool, list[tuple[float, float, float, float]]] = {True: [], False: []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(4):
            for window in (True, False) if k % 2 == 0 else (False, True):
                rows[window].append(_person_trial(seconds, window, Path(tmp)))
    for window, runs in rows.items():
        med = sorted(r[0] for r in runs)[len(runs) // 2]
        worst = max(r[1] for r in runs)
        missed = sum(r[2] for r in runs) / len(runs)
        fps = sum(r[3] for r in runs) / len(runs)
        name = "5. trial loop, window open" if window else "5. trial loop, window closed"
        print(
            f"{name:<34} p99 per second: median {1e6 * med:7.0f} us  worst {1e6 * worst:7.0f} us  "
            f"missed {missed:6.2f} /s  frames {fps:5.1f} /s"
        )


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    if len(sys.argv) > 2 and sys.argv[2] == "person":
        person_case(seconds)
        return
    sched = Schedule([Rate("device", 1000, device), Rate("controller", 500, control)])
    report("1. one process, 1 kHz + 500 Hz", run_wall_clock(sched, seconds))
    with tempfile.TemporaryDirectory() as tmp:
        load = LogLoad(Path(tmp) / "a.mcap")

        def device_and_log(now: int) -> None:
            device(now)
            load.task(now)

        sched = Schedule([Rate("device", 1000, device_and_log), Rate("controller", 500, control)])
        report("2. one process, log being written", run_wall_clock(sched, seconds))
        load.log.close()
        load = LogLoad(Path(tmp) / "b.mcap")
        shared = mp.Array("d", [0.0, 0.0, 0.0, 1.0], lock=False)
        parent, child = mp.Pipe()
        proc = mp.get_context("fork").Process(target=_own_process, args=(seconds, shared, child))
        proc.start()

        def control_and_log(now: int) -> None:
            control(now)
            shared[2], shared[3] = 0.05, 0.99
            load.task(now)
            load.task(now)

        run_wall_clock(Schedule([Rate("controller", 500, control_and_log)]), seconds)
        stats = parent.recv()
        proc.join()
        load.log.close()
        report("3. 1 kHz in its own process, logging", stats)
    report("4. naive time.sleep(1 ms) loop", naive(seconds))
    person_case(min(seconds, 20.0))


if __name__ == "__main__":
    main()
