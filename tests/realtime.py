"""The real-time tests: run by themselves, and re-run once.

Some tests check deadlines on this machine's wall clock: the participant's window at 30 frames
a second, the firmware under simavr answering within milliseconds, the stand-in rig holding the
grasp through a loop that closes over six processes (two emulated Unos, the floor and Tracker,
Xvfb, the window, the trial loop) on two cores. They share the machine with whatever else runs
there, and CI's machines are shared: a burst of someone else's work can take a core for a
fraction of a second, and a deadline is missed through no fault of the code.

So the suite runs them by themselves, one at a time, after the rest (the README's test command:
``pytest -n 2 -m "not realtime"`` runs the others on two workers, then ``pytest -m realtime``
these alone): two workers fill both cores, and a deadline checked beside them would measure
the other worker, not the code.

Each such test is marked :func:`realtime`: if it fails, pytest-rerunfailures runs it once more
(fixtures made anew), after a pause of 2 s, and the report names it (`-rR` in pyproject's
addopts: a "rerun test summary"). Failing twice in a
row fails the suite, so a real regression (a loop that cannot keep 30 Hz at all, a firmware that
misses its watchdog) still fails; what it no longer does is fail CI for one unlucky second.
A sleeping probe of the scheduler's latency and the kernel's CPU pressure (PSI) were both tried
to tell an unlucky second from a slow machine; neither told them apart (the probe saw 5-10 ms
while the window missed its 30 Hz under two busy loops), so the re-run is unconditional.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import pytest

F = TypeVar("F", bound=Callable[..., Any])

#: the marks of a test that checks wall-clock deadlines (a module's ``pytestmark``): ``realtime``,
#: and the one re-run
MARKS = [pytest.mark.realtime, pytest.mark.flaky(reruns=1, reruns_delay=2)]


def realtime(test: F) -> F:
    """Mark ``test`` as one that checks wall-clock deadlines (:data:`MARKS`)."""
    for mark in MARKS:
        test = mark(test)
    return test
