"""An interrupt raised where Python cannot raise it (a C library's callback into Python, as
numba's compiler makes through llvmlite) is delivered again, without a traceback
(``study.interrupts``). Each case runs in its own interpreter: the signals are real."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from study.interrupts import deliver_later

_SCRIPT = """
import ctypes, signal, sys, time
from study.interrupts import keep_lost_interrupts
{setup}

@ctypes.CFUNCTYPE(None)
def callback():  # called through C, as the compiler's callbacks are
    raise {raised}

try:
    callback()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        time.sleep(0.001)
except {caught}:
    print("stopped")
else:
    print("lost")
"""


def _run(setup: str, raised: str, caught: str) -> subprocess.CompletedProcess[str]:
    code = _SCRIPT.format(setup=textwrap.dedent(setup), raised=raised, caught=caught)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=30)  # fmt: skip


def test_without_the_hook_python_prints_the_interrupt_and_loses_it() -> None:
    # what happened to `study demo` on SIGTERM during a cold compile, once in a while
    r = _run("", "KeyboardInterrupt", "KeyboardInterrupt")
    assert r.stdout.strip() == "lost"
    assert "Traceback" in r.stderr


@pytest.mark.parametrize(
    ("setup", "raised"),
    [
        ("keep_lost_interrupts()", "KeyboardInterrupt"),  # Ctrl-C, or SIGTERM as Ctrl-C
        (  # the power analysis's workers: SIGTERM raises SystemExit
            """
            def end(signum, frame):
                raise SystemExit(1)
            signal.signal(signal.SIGTERM, end)
            keep_lost_interrupts(signal.SIGTERM, (SystemExit,))
            """,
            "SystemExit(1)",
        ),
    ],
)
def test_a_lost_interrupt_is_delivered_again_without_a_traceback(setup: str, raised: str) -> None:
    caught = raised.split("(")[0]
    # with the CLI's hook installed after it (for Ctrl-C: the same hook again, which changes
    # nothing; for the workers' SystemExit: a second hook, which passes it on)
    r = _run(textwrap.dedent(setup) + "\nkeep_lost_interrupts()", raised, caught)
    assert r.stdout.strip() == "stopped"
    assert r.stderr == ""


def test_an_interrupt_sent_again_that_lands_in_the_hook_is_sent_once_more() -> None:
    # On a loaded machine the main thread may not run again until the thread it started has
    # sent the signal, whose handler then raised inside the hook, as unraisable again: "lost",
    # "Exception ignored in sys.unraisablehook" (4 of 60 runs with six busy processes on two
    # cores; once in CI). A timer that sends at once and a start that dawdles make it certain.
    slow = """
        import threading, time
        class Dawdling(threading.Timer):
            first = True
            def __init__(self, interval, function, args):
                super().__init__(0.0 if Dawdling.first else interval, function, args)
            def start(self):
                first, Dawdling.first = Dawdling.first, False
                super().start()
                if first:
                    time.sleep(0.2)  # the signal arrives by now, inside the hook
        threading.Timer = Dawdling
        """
    code = _SCRIPT.format(
        setup="keep_lost_interrupts()", raised="KeyboardInterrupt", caught="KeyboardInterrupt"
    )
    code = textwrap.dedent(slow) + code
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert r.stdout.strip() == "stopped", r.stderr
    assert r.stderr == ""


def test_an_interrupt_raised_while_the_timer_starts_starts_another() -> None:
    started: list[tuple[float, tuple[int, int]]] = []

    class Timer:
        def __init__(self, interval: float, function: object, args: tuple[int, int]) -> None:
            assert function is os.kill
            self.call = (interval, args)
            self.daemon = False

        def start(self) -> None:
            assert self.daemon
            started.append(self.call)
            if len(started) < 3:  # the signal of the one before lands here
                raise KeyboardInterrupt

    deliver_later(signal.SIGINT, (KeyboardInterrupt,), timer=Timer)
    assert started == [(0.005, (os.getpid(), signal.SIGINT))] * 3
    # an exception of another kind is not the signal: it goes on up
    started.clear()
    with pytest.raises(KeyboardInterrupt):
        deliver_later(signal.SIGTERM, (SystemExit,), timer=Timer)


def test_other_exceptions_in_a_callback_are_still_reported() -> None:
    r = _run("keep_lost_interrupts()", "ValueError('a real fault')", "ValueError")
    assert r.stdout.strip() == "lost"  # it cannot propagate, and it is not an interrupt
    assert "ValueError: a real fault" in r.stderr


# C code that catches an exception itself and prints it (PyErr_Print, as PyRun_SimpleString does):
# a traceback without "Exception ignored", and the interrupt is gone. The demo's workers met it
# once, in an import that numba makes from C, on a fresh clone's CI.
_PRINTED = """
import ctypes, os, signal, sys, threading
from study.demo import _stop_handler
{setup}
threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGTERM)).start()
r = ctypes.pythonapi.PyRun_SimpleString(b"import time\\nfor _ in range(100): time.sleep(0.02)")
sys.stdout.write(f"went on ({{r}})\\n")
sys.stdout.flush()
os._exit(0)
"""


def _printed(setup: str) -> subprocess.CompletedProcess[str]:
    code = _PRINTED.format(setup=textwrap.dedent(setup))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=30)  # fmt: skip


def test_an_interrupt_that_c_code_prints_is_printed_with_a_traceback() -> None:
    r = _printed(
        """
        def handler(signum, frame):
            raise KeyboardInterrupt
        signal.signal(signal.SIGTERM, handler)
        """
    )
    assert r.stdout.strip() == "went on (-1)"  # caught in C, not propagated
    assert "Traceback" in r.stderr
    assert "KeyboardInterrupt" in r.stderr


def test_a_demo_worker_told_to_stop_prints_nothing_even_where_c_code_prints_it() -> None:
    r = _printed("signal.signal(signal.SIGTERM, _stop_handler([True]))  # in a session")
    assert r.stdout.strip() == "went on (-1)"  # lost still: its main process ends it
    assert r.stderr == ""


def test_a_demo_worker_between_sessions_ends_at_once_with_130() -> None:
    r = _printed("signal.signal(signal.SIGTERM, _stop_handler([False]))")
    assert r.returncode == 130
    assert r.stdout == ""
    assert r.stderr == ""
