"""The multi-rate scheduler."""

from __future__ import annotations

import pytest

from study.scheduler import Rate, Schedule, ScheduleError


def test_rates_fire_on_exact_ticks_in_data_flow_order() -> None:
    log: list[tuple[str, int]] = []

    def task(name: str):  # type: ignore[no-untyped-def]
        return lambda now: log.append((name, now))

    rates = [(1000, "device"), (500, "control"), (240, "mocap"), (30, "fpv"), (10, "cue")]
    sched = Schedule([Rate(n, hz, task(n)) for hz, n in rates])
    assert sched.base_hz == 6000
    assert sched.cycle == 600  # 0.1 s
    sched.run(lambda: False, until_ns=999_999_999)
    for hz, name in rates:
        times = [t for n, t in log if n == name]
        assert len(times) == hz  # one second, t = 0 included, t = 1 s excluded
        expected = [round(k * 1e9 / hz) for k in range(hz)]
        assert times == expected  # no drift: every firing on its exact nanosecond
    # At t = 0 everything fires, in the order given.
    assert [n for n, t in log if t == 0] == ["device", "control", "mocap", "fpv", "cue"]


def test_stop_is_checked_after_each_instant() -> None:
    calls: list[int] = []
    sched = Schedule([Rate("a", 100, calls.append)])
    last = sched.run(lambda: len(calls) >= 7)
    assert len(calls) == 7
    assert last == 60_000_000


@pytest.mark.parametrize("hz", [0, -5, 2.5])
def test_bad_rates(hz: float) -> None:
    with pytest.raises(ScheduleError, match="x: rate must be a positive integer"):
        Schedule([Rate("x", hz, lambda now: None)])  # type: ignore[arg-type]


def test_timed_schedule_accounts_time_per_task() -> None:
    sched, spent = Schedule(
        [Rate("a", 100, lambda now: None), Rate("b", 10, lambda now: None)]
    ).timed()
    sched.run(lambda: False, until_ns=100_000_000)
    assert set(spent) == {"a", "b"}
    assert all(v >= 0 for v in spent.values())


def test_wall_clock_runs_the_same_schedule_on_exact_scheduled_times() -> None:
    from study.scheduler import run_wall_clock

    seen: list[tuple[str, int]] = []
    sched = Schedule(
        [
            Rate("a", 1000, lambda now: seen.append(("a", now))),
            Rate("b", 240, lambda now: seen.append(("b", now))),
        ]
    )
    reports = []
    stats = run_wall_clock(sched, 1.2, on_second=lambda now, s: reports.append((now, s.instants)))
    # Timing is not asserted (a shared machine); what is: every task ran at its scheduled times.
    a = [t for n, t in seen if n == "a"]
    b = [t for n, t in seen if n == "b"]
    assert a == [k * 1_000_000 for k in range(1201)]
    assert b == [round(k * 1e9 / 240) for k in range(289)]
    assert stats.instants == len(stats.samples) > 1200
    assert stats.missed <= stats.instants
    assert stats.max_s == max(stats.samples)
    assert len(reports) == 1
    assert reports[0][0] == 1_000_000_000
