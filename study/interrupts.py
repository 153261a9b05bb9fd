"""Interrupts that must not be lost: Ctrl-C or SIGTERM arriving while a C library runs Python.

The commands stop on Ctrl-C and SIGTERM by raising KeyboardInterrupt (or, in the power
analysis's workers, SystemExit) from the signal handler, wherever Python is. Python runs a
handler at the next bytecode it executes, and that can be inside a callback that a C library
makes into Python: numba's compiler, through llvmlite, calls back into Python while it compiles
the trial loop, which on a fresh install takes seconds. An exception raised there cannot
propagate through the C code; Python prints it as "Exception ignored in ..." with a traceback
and drops it, so the command printed a traceback and did not stop until it was killed.

:func:`keep_lost_interrupts` installs a ``sys.unraisablehook`` that prints nothing for such an
exception and has the signal delivered again a few milliseconds later, so the interrupt lands
where it can propagate (numba's compiler is Python code between its callbacks; one that lands in
a callback again is sent again, and so is one that lands in the hook itself while it starts the
sending thread, as it can on a loaded machine: :func:`deliver_later`). Every other unraisable
exception goes to the hook there was before.

Some C code catches the exception itself and prints it, with a traceback but without "Exception
ignored" (``PyErr_Print``, as ``PyRun_SimpleString`` does; a demo worker met it once, by its
traceback during an import made from C), and that goes on as if nothing happened. A worker told
to stop has nothing left to say: its main process says once that the command stopped, and ends
the worker after a grace period if the interrupt was lost. So the demo's workers call
:func:`quiet_stderr` as they are told to stop.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Any


def keep_lost_interrupts(
    signum: int = signal.SIGINT,
    kinds: tuple[type[BaseException], ...] = (KeyboardInterrupt,),
) -> None:
    """Make an exception of ``kinds`` that Python could not raise (an unraisable one) deliver
    ``signum`` again, whose handler raises it where it can propagate. Installing it twice with
    the same arguments changes nothing."""
    previous = sys.unraisablehook
    if getattr(previous, "_keeps", None) == (signum, kinds):
        return

    def hook(unraisable: Any) -> None:
        if unraisable.exc_type is not None and issubclass(unraisable.exc_type, kinds):
            # not from here: a handler run now would raise inside this hook, as unraisable
            # again; a few milliseconds on, the main thread is out of the callback
            deliver_later(signum, kinds)
            return
        previous(unraisable)

    hook._keeps = (signum, kinds)  # type: ignore[attr-defined]
    sys.unraisablehook = hook


#: How many times :func:`deliver_later` starts its timer again before it gives up.
RETRIES = 100


def deliver_later(
    signum: int,
    kinds: tuple[type[BaseException], ...],
    timer: Any = threading.Timer,
) -> None:
    """Send ``signum`` to this process a few milliseconds from now, from another thread.

    Starting the thread waits for it to start, and on a loaded machine the main thread may
    not run again until the signal has been sent. Its handler then raises in here, inside the
    unraisable hook, where the interrupt would be lost again, with a traceback ("Exception
    ignored in sys.unraisablehook"). So an exception of ``kinds`` raised while the timer starts
    is the signal come back too early: it is sent once more (at most ``RETRIES`` times)."""
    for _ in range(RETRIES):
        try:
            again = timer(0.005, os.kill, (os.getpid(), signum))
            again.daemon = True
            again.start()
            return
        except kinds:
            continue


def quiet_stderr() -> None:
    """Send this process's standard error to the null device from now on (file descriptor 2, so
    C code's writes too). For a worker that has been told to stop: whatever it would print now,
    a traceback of the interrupt printed by C code included, its main process has said already.
    Does nothing if the null device cannot be opened."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        return
    os.dup2(null, 2)
    os.close(null)
