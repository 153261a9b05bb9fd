"""One scheduler, one clock: tasks at several integer rates driven from a common base tick.

The base tick is the least common multiple of the rates (6 kHz for 1000, 500, 240, 30 and 10 Hz),
so every task fires on exact ticks and nothing drifts. The firing pattern repeats every
``cycle`` ticks (0.1 s for those rates) and is computed once, so running the schedule costs one
list lookup per firing instant, not one test per task per tick.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

Task = Callable[[int], object]  # called with the current time in ns; its result is ignored


@dataclass(frozen=True)
class Rate:
    """A task and the rate it runs at, in Hz (a positive integer)."""

    name: str
    hz: int
    task: Task


class ScheduleError(ValueError):
    """A rate that the scheduler cannot place on a common tick."""


class StopSchedule(Exception):  # noqa: N818 (a signal, not an error)
    """Raised by a task to end the run after the current instant's remaining tasks are skipped."""


class Schedule:
    """The fixed firing pattern of a set of tasks.

    Tasks due at the same instant run in the order they were given, so that order is the data
    flow of one instant (for example: read the master device, then run the controller).
    """

    def __init__(self, rates: Sequence[Rate]) -> None:
        if not rates:
            raise ScheduleError("schedule: no tasks")
        for r in rates:
            if not (isinstance(r.hz, int) and r.hz > 0):
                raise ScheduleError(
                    f"{r.name}: rate must be a positive integer number of Hz, got {r.hz}"
                )
        self.rates = tuple(rates)
        self.base_hz = math.lcm(*(r.hz for r in rates))
        strides = [self.base_hz // r.hz for r in rates]
        self.cycle = math.lcm(*strides)
        pattern: list[tuple[int, tuple[Task, ...]]] = []
        for tick in range(self.cycle):
            due = tuple(r.task for r, s in zip(rates, strides, strict=True) if tick % s == 0)
            if due:
                pattern.append((tick, due))
        self.pattern = tuple(pattern)

    def timed(self) -> tuple[Schedule, dict[str, float]]:
        """A copy whose tasks add their wall time (s) to the returned dict, by task name."""
        spent = {r.name: 0.0 for r in self.rates}
        clock = time.perf_counter

        def wrap(r: Rate) -> Rate:
            task, name = r.task, r.name

            def timed_task(now: int) -> None:
                t0 = clock()
                task(now)
                spent[name] += clock() - t0

            return Rate(name, r.hz, timed_task)

        return Schedule([wrap(r) for r in self.rates]), spent

    def tick_ns(self, tick: int) -> int:
        """Time in integer nanoseconds of a base tick (rounded to the nearest nanosecond)."""
        return (tick * 1_000_000_000 + self.base_hz // 2) // self.base_hz

    def run(self, stop: Callable[[], bool] | None = None, until_ns: int | None = None) -> int:
        """Run on a virtual clock, as fast as the CPU allows, until a task raises
        :class:`StopSchedule`, ``stop()`` is true after an instant, or the clock passes
        ``until_ns``. Returns the time of the last instant run (the one that stopped it)."""
        base = self.base_hz
        cycle = self.cycle
        limit = until_ns if until_ns is not None else -1
        # Instants as nanosecond offsets within a cycle; exact whenever a cycle is a whole
        # number of nanoseconds (0.1 s for the trial's rates), else computed tick by tick.
        whole = (cycle * 1_000_000_000) % base == 0
        cycle_ns = cycle * 1_000_000_000 // base
        pattern = [(self.tick_ns(tick), tick, tasks) for tick, tasks in self.pattern]
        start_tick = 0
        start_ns = 0
        last = 0
        while True:
            for offset_ns, offset, tasks in pattern:
                now = start_ns + offset_ns if whole else self.tick_ns(start_tick + offset)
                if limit >= 0 and now > limit:
                    return last
                try:
                    for task in tasks:
                        task(now)
                except StopSchedule:
                    return now
                last = now
                if stop is not None and stop():
                    return last
            start_tick += cycle
            start_ns += cycle_ns


@dataclass
class Lateness:
    """Deadline statistics of a wall-clock run (or of one second of it)."""

    instants: int = 0
    late: int = 0  #: instants that started more than ``late_after_s`` after their deadline
    missed: int = 0  #: instants that started after the next instant's deadline
    max_s: float = 0.0
    samples: list[float] = field(default_factory=list)  #: lateness of every instant, s
    last_ns: int = 0  #: scheduled time of the last instant run

    def p99(self) -> float:
        """99th percentile of the lateness, s."""
        if not self.samples:
            return 0.0
        ordered = sorted(self.samples)
        return ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]


def run_wall_clock(
    schedule: Schedule,
    until_s: float,
    *,
    spin_s: float = 0.0002,
    late_after_s: float = 0.0005,
    on_second: Callable[[int, Lateness], None] | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> Lateness:
    """Run ``schedule`` against the wall clock for ``until_s`` seconds.

    Each instant has an absolute deadline (start + its scheduled time), so lateness never
    accumulates into drift: the loop sleeps until ``spin_s`` before the deadline and spins the
    rest. Tasks receive the scheduled time. ``on_second`` gets the statistics of each second
    (for the log's /timing channel); the return value covers the whole run.
    """
    total = Lateness()
    second = Lateness()
    next_report = 1_000_000_000
    start = clock()
    base = schedule.base_hz
    instants = [(schedule.tick_ns(t), tasks) for t, tasks in schedule.pattern]
    cycle_ns = schedule.cycle * 1_000_000_000 // base
    offsets = [t for t, _ in instants] + [cycle_ns]
    limit = int(until_s * 1e9)
    cycle_start = 0
    while True:
        for i, (offset, tasks) in enumerate(instants):
            now = cycle_start + offset
            if now > limit:
                return total
            total.last_ns = now
            deadline = start + now * 1e-9
            wait = deadline - clock() - spin_s
            if wait > 0:
                time.sleep(wait)
            while clock() < deadline:
                pass
            late = clock() - deadline
            gap = (offsets[i + 1] - offset) * 1e-9
            for stats in (total, second):
                stats.instants += 1
                stats.samples.append(late)
                stats.max_s = max(stats.max_s, late)
                if late > late_after_s:
                    stats.late += 1
                if late > gap:
                    stats.missed += 1
            try:
                for task in tasks:
                    task(now)
            except StopSchedule:
                return total
            if now >= next_report:
                if on_second is not None:
                    on_second(now, second)
                second = Lateness()
                next_report += 1_000_000_000
        cycle_start += cycle_ns
