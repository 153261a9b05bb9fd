"""The ``study`` command's entry point: a Ctrl-C or SIGTERM while the command loads says one line.

Loading the command (typer, click, rich; about a tenth of a second) happens before any of its
code can catch an interrupt, so Python's own handler printed a traceback of whatever import it
landed in. Until the command is loaded, Ctrl-C and SIGTERM now end the process at once with the
commands' own line and exit status 130: nothing can have been recorded yet. Then the handlers
there were are put back, and the command handles interrupts as before (docs/protocols.md). A
signal that was ignored (a background job's Ctrl-C) stays ignored. What this cannot cover is
Python's own start-up before this module runs (its ``site`` imports and the console script's
own, the first 10-30 ms: ``benchmarks/interrupts.py``)."""

from __future__ import annotations

import os
import signal
from types import FrameType

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: What every command says when it is interrupted and has nothing more to say (study.cli too).
INTERRUPTED = "error: interrupted"


def _say_interrupted() -> None:
    os.write(2, (INTERRUPTED + "\n").encode())


def _stop_loading(signum: int, frame: FrameType | None) -> None:
    _say_interrupted()
    os._exit(130)


def main() -> None:
    """Load the command with the interrupts held to one line, then run it."""
    previous = {}
    for s in _SIGNALS:
        if signal.getsignal(s) is not signal.SIG_IGN:
            previous[s] = signal.signal(s, _stop_loading)
    from study.cli import main as run

    try:
        for s, handler in previous.items():
            signal.signal(s, handler)
        run()
    except KeyboardInterrupt:  # between the handlers put back and the command's own catching
        _say_interrupted()
        raise SystemExit(130) from None
