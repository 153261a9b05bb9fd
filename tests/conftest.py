"""Settings for the whole suite."""

from __future__ import annotations

import compileall
import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# The properties are checked for correctness, not speed: a per-example deadline only makes them
# flaky on a slow or busy machine (CI has two cores). Speed is measured by benchmarks/.
settings.register_profile("suite", deadline=None)
settings.load_profile("suite")

PACKAGES = ("study", "controller", "devices", "protocols")


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the package's bytecode once, before the workers start.

    The suite starts some 450 Python processes (the command through ``subprocess``, sessions,
    windows), each importing the package from this checkout. Where the environment forbids
    writing bytecode (``PYTHONDONTWRITEBYTECODE``, set on the machines this project is checked
    on), every one of them compiled its 18,000 lines again: 0.3 s a process. Python still reads
    the bytecode it finds, checked against the source's time stamp, so an edited file is never
    served stale.
    """
    if not sys.dont_write_bytecode or os.environ.get("PYTEST_XDIST_WORKER"):
        return
    root = Path(__file__).resolve().parent.parent
    for package in PACKAGES:
        compileall.compile_dir(root / package, quiet=1)
