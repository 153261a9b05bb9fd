"""Settings for the whole suite."""

from __future__ import annotations

import compileall
import os
import subprocess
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
    """Before the workers start: compile the package's bytecode and the trial loop once."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        return
    root = Path(__file__).resolve().parent.parent
    _compile_bytecode(root)
    _compile_trial_loop(root)


def _compile_bytecode(root: Path) -> None:
    """Compile the package's bytecode.

    The suite starts some 450 Python processes (the command through ``subprocess``, sessions,
    windows), each importing the package from this checkout. Where the environment forbids
    writing bytecode (``PYTHONDONTWRITEBYTECODE``, set on the machines this project is checked
    on), every one of them compiled its 18,000 lines again: 0.3 s a process. Python still reads
    the bytecode it finds, checked against the source's time stamp, so an edited file is never
    served stale.
    """
    if not sys.dont_write_bytecode:
        return
    for package in PACKAGES:
        compileall.compile_dir(root / package, quiet=1)


def _compile_trial_loop(root: Path) -> None:
    """Compile the trial loop (:mod:`study.kernel.loop`) into numba's cache, if it is not there.

    Cold, it takes 18.5 s; every worker and command that met it cold compiled it again at the
    same time (a fresh checkout's suite took 36 s longer on two cores than with the cache), and
    from the cache it loads in a second. Numba keys its cache on the source file's time stamp,
    as the check here does.
    """
    loop = root / "study" / "kernel" / "loop.py"
    index = (loop.parent / "__pycache__").glob("loop.run_compiled-*.nbi")
    if any(i.stat().st_mtime >= loop.stat().st_mtime for i in index):
        return
    trial = (
        "from study.trial import TrialSetup, run_trial; "
        "run_trial(TrialSetup(condition='H/V', seed=1, participant=1, time_limit=1.0))"
    )
    subprocess.run([sys.executable, "-c", trial], cwd=root, check=False)  # a failure: the tests say
