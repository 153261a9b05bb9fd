"""The experimenter's console during a trial: a live status line and two keys.

While a trial runs the terminal shows the condition and attempt, the trial time, the progress
along the course and the live |eL| and ||d||. Keys: ``a`` aborts the attempt (it is kept, marked
aborted, and run again), ``f`` marks it a failure by hand (it counts like a collision); the reason
is logged. In practice ``e`` ends the practice (``f`` does nothing: practice cannot fail). Between
trials the console asks questions (another practice run? which haptic gain?) on a normal line.
Ctrl-C stops the session (resumable).
"""

from __future__ import annotations

import os
import select
import sys
import termios
import tty
from typing import Any


class TerminalConsole:
    """Console on the process's own terminal (cbreak mode during a trial, so Ctrl-C still works)."""

    def __init__(self) -> None:
        self.fd = sys.stdin.fileno()
        self.title = ""
        self.practice = False
        self._saved: list[Any] | None = None

    @staticmethod
    def available() -> bool:
        return sys.stdin.isatty() and sys.stdout.isatty()

    def start(self, title: str, practice: bool = False) -> None:
        self.title = title
        self.practice = practice
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)

    def stop(self) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None
        sys.stdout.write("\n")
        sys.stdout.flush()

    def status(self, info: dict[str, float]) -> None:
        import shutil

        columns = shutil.get_terminal_size().columns
        sys.stdout.write(trial_status(self.title, info, self.practice, columns))
        sys.stdout.flush()

    def poll(self) -> object:
        ready, _, _ = select.select([self.fd], [], [], 0)
        if not ready:
            return None
        key = os.read(self.fd, 1).decode(errors="replace")
        if key == "a":
            return "aborted by the experimenter"
        if key == "e" and self.practice:
            return ("practice-end", "practice ended by the experimenter")
        if key == "f" and not self.practice:
            return ("failure", "failure marked by the experimenter")
        return None

    def ask(self, question: str, default: str) -> str:
        """A line typed by the experimenter (Enter alone gives ``default``)."""
        hint = f" [{default}]" if default else ""
        sys.stdout.write(f"{question}{hint}: ")  # input() would prompt on stderr here
        sys.stdout.flush()
        answer = sys.stdin.readline()
        if not answer:  # end of input
            return default
        return answer.strip() or default


def trial_status(title: str, info: dict[str, float], practice: bool, columns: int) -> str:
    """The live status line of a trial, in the widest of three layouts that fits ``columns``.

    Wide: ``H/NV, practice 1 (kh 52 N/m): t  12.3 s  progress  45 %  |eL|  2.3 mm  ||d|| 12.5 mm
    [e] end practice  [a] abort`` (113 characters). Narrower, the keys are shortened first
    (``e:end a:abort``), then the figures (``12.3s 45% |eL| 2.3 ||d|| 12.5 mm``, both in mm); only
    then is the title cut, so on an 80-column terminal every figure and key stays in view.
    """
    t, progress = info["t"], 100 * max(0.0, info["progress"])
    el, d = 1000 * abs(info["eL"]), 1000 * info["d"]
    wide = f"t {t:5.1f} s  progress {progress:3.0f} %  |eL| {el:4.1f} mm  ||d|| {d:4.1f} mm"
    narrow = f"{t:.1f}s {progress:.0f}% |eL| {el:.1f} ||d|| {d:.1f} mm"
    keys = "  [e] end practice  [a] abort" if practice else "  [a] abort  [f] failure"
    short_keys = "  e:end a:abort" if practice else "  a:abort f:failure"
    room = columns - 1
    for figures, tail in ((wide, keys), (wide, short_keys), (narrow, short_keys)):
        if len(title) + 2 + len(figures) + len(tail) <= room:
            return status_line(f"{title}: {figures}", columns, tail)
    left = room - len(tail) - 2 - len(narrow)  # what is left for the title
    if left >= 2:
        return status_line(f"{title[: left - 1]}…: {narrow}", columns, short_keys)
    return status_line(f"{title}: {narrow}", columns, short_keys)  # the figures cut


def status_line(text: str, columns: int | None = None, tail: str = "") -> str:
    """``text`` then ``tail`` redrawn in place on one terminal line, cut to the terminal's width
    less one column (a line as wide as the terminal wraps on many terminals, and every redraw
    then scrolls), then the rest of the line cleared. ``text`` is cut first (marked with an
    ellipsis), so the ``tail`` (the keys the experimenter can press) stays in view."""
    import shutil

    width = (columns or shutil.get_terminal_size().columns) - 1
    if len(tail) > width:
        tail = ""
    room = width - len(tail)
    if len(text) > room:
        text = text[: max(0, room - 1)] + "…" if room > 1 else text[:room]
    return "\r" + text + tail + "\x1b[K"
