"""Questionnaires in the terminal: NASA-TLX (raw and, when asked, weighted).

Keys: Up/Down move between items, Left/Right change the rating in steps of 5 (0-100, 21
gradations), Enter on "Review" shows every answer, then "y" saves and "n" goes back. Every item
must be set before the form can be reviewed. Ctrl-C leaves without saving anything.
"""

from __future__ import annotations

import itertools
import os
import sys
import termios
import tty
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

#: The six NASA-TLX subscales (Hart and Staveland 1988) with their standard definitions and ends.
_LOW_HIGH = "Very Low|Very High"
TLX_ITEMS: tuple[tuple[str, str, str, str], ...] = (
    ("mental", "Mental Demand", "How mentally demanding was the task?", _LOW_HIGH),
    ("physical", "Physical Demand", "How physically demanding was the task?", _LOW_HIGH),
    ("temporal", "Temporal Demand", "How hurried or rushed was the pace of the task?", _LOW_HIGH),
    ("performance", "Performance",
     "How successful were you in accomplishing what you were asked to do?", "Perfect|Failure"),
    ("effort", "Effort",
     "How hard did you have to work to accomplish your level of performance?", _LOW_HIGH),
    ("frustration", "Frustration",
     "How insecure, discouraged, irritated, stressed, and annoyed were you?", _LOW_HIGH),
)  # fmt: skip

PAIRS = tuple(itertools.combinations([k for k, *_ in TLX_ITEMS], 2))  # the 15 comparisons

UP, DOWN, LEFT, RIGHT, ENTER, CTRL_C = "up", "down", "left", "right", "enter", "ctrl-c"
_KEYS = {
    "\x1b[A": UP,
    "\x1b[B": DOWN,
    "\x1b[C": RIGHT,
    "\x1b[D": LEFT,
    "\r": ENTER,
    "\n": ENTER,
    "\x03": CTRL_C,
}


class FormAborted(Exception):  # noqa: N818 (a signal: the participant left the form)
    """The form was left with Ctrl-C; nothing was saved."""


@dataclass
class TlxAnswers:
    """Raw ratings (0-100) and, if asked, the 15 pairwise choices."""

    ratings: dict[str, int]
    pairs: dict[str, str] | None = None

    def raw_score(self) -> float:
        """Raw TLX: the mean of the six ratings."""
        return sum(self.ratings.values()) / len(self.ratings)

    def weights(self) -> dict[str, int] | None:
        """How often each subscale was chosen in the 15 comparisons (0-5, summing to 15)."""
        if self.pairs is None:
            return None
        w = {k: 0 for k, *_ in TLX_ITEMS}
        for choice in self.pairs.values():
            w[choice] += 1
        return w

    def weighted_score(self) -> float | None:
        """Weighted TLX: sum of rating x weight over 15."""
        w = self.weights()
        if w is None:
            return None
        return sum(self.ratings[k] * w[k] for k in w) / 15.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "ratings": dict(self.ratings),
            "raw_score": self.raw_score(),
            "pairs": self.pairs,
            "weights": self.weights(),
            "weighted_score": self.weighted_score(),
        }


def performance_index(failures: int, ultimate: bool) -> int:
    """The seed's performance index: 20 per failure, 100 for an ultimate failure (Section 4.3)."""
    return 100 if ultimate else min(100, 20 * failures)


class Terminal:
    """Raw key input and full-screen output on a tty (or any pair of file descriptors)."""

    def __init__(self, fd_in: int | None = None, out: Any = None) -> None:
        self.fd = sys.stdin.fileno() if fd_in is None else fd_in
        self.out = out or sys.stdout
        self._saved: list[Any] | None = None

    def __enter__(self) -> Terminal:
        if os.isatty(self.fd):
            self._saved = termios.tcgetattr(self.fd)
            tty.setraw(self.fd)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
        self.out.write("\r\n")
        self.out.flush()

    def key(self) -> str:
        data = os.read(self.fd, 1).decode(errors="replace")
        if data == "\x1b":
            data += os.read(self.fd, 2).decode(errors="replace")
        if data == "":
            raise FormAborted("input closed")
        return _KEYS.get(data, data)

    def show(self, lines: list[str]) -> None:
        self.out.write("\x1b[2J\x1b[H" + "\r\n".join(lines) + "\r\n")
        self.out.flush()


def _scale(value: int | None, width: int = 21) -> str:
    if value is None:
        return "[" + "." * width + "]  --"
    pos = value // 5
    return "[" + "-" * pos + "|" + "-" * (width - pos - 1) + f"]  {value:3d}"


def run_tlx(
    term: Terminal, title: str, weights: bool, key: Callable[[], str] | None = None
) -> TlxAnswers:
    """Fill the TLX on ``term``; returns the confirmed answers or raises :class:`FormAborted`."""
    read = key or term.key
    values: list[int | None] = [None] * len(TLX_ITEMS)
    row = 0
    note = ""
    while True:
        lines = [
            f"NASA-TLX: {title}",
            "Rate the part of the trial after the red line (degraded tracking).",
            "",
        ]
        for i, (_, name, question, ends) in enumerate(TLX_ITEMS):
            low, high = ends.split("|")
            mark = ">" if i == row else " "
            lines.append(f"{mark} {name:<16} {low:>9} {_scale(values[i])} {high}")
            if i == row:
                lines.append(f"    {question}")
        mark = ">" if row == len(TLX_ITEMS) else " "
        lines += [
            "",
            f"{mark} Review and save",
            "",
            "Up/Down: item   Left/Right: rating   Enter: review   Ctrl-C: leave",
        ]
        if note:
            lines.append(note)
        term.show(lines)
        k = read()
        note = ""
        if k == CTRL_C:
            raise FormAborted("left the form")
        if k == UP:
            row = max(0, row - 1)
        elif k == DOWN:
            row = min(len(TLX_ITEMS), row + 1)
        elif k in (LEFT, RIGHT) and row < len(TLX_ITEMS):
            v = values[row]
            if v is None:
                values[row] = 50
            else:
                values[row] = max(0, min(100, v + (5 if k == RIGHT else -5)))
        elif k == ENTER:
            if row < len(TLX_ITEMS):
                row += 1
                continue
            missing = [TLX_ITEMS[i][1] for i, v in enumerate(values) if v is None]
            if missing:
                note = f"Please rate every item first: {', '.join(missing)}"
                continue
            ratings = {TLX_ITEMS[i][0]: int(v) for i, v in enumerate(values) if v is not None}
            pairs = _pairwise(term, read) if weights else None
            answers = TlxAnswers(ratings, pairs)
            if _review(term, read, title, answers):
                return answers


def _pairwise(term: Terminal, read: Callable[[], str]) -> dict[str, str]:
    names = {k: n for k, n, *_ in TLX_ITEMS}
    out = {}
    for i, (a, b) in enumerate(PAIRS):
        while True:
            term.show([f"Comparison {i + 1} of 15: which contributed more to your workload?", "",
                       f"  Left:  {names[a]}", f"  Right: {names[b]}"])  # fmt: skip
            k = read()
            if k == CTRL_C:
                raise FormAborted("left the form")
            if k in (LEFT, RIGHT):
                out[f"{a}/{b}"] = a if k == LEFT else b
                break
    return out


def _review(term: Terminal, read: Callable[[], str], title: str, answers: TlxAnswers) -> bool:
    lines = [f"Review: {title}", ""]
    for k, name, *_ in TLX_ITEMS:
        lines.append(f"  {name:<16} {answers.ratings[k]:3d}")
    lines += ["", f"  raw score {answers.raw_score():.1f}"]
    if answers.weighted_score() is not None:
        lines.append(f"  weighted score {answers.weighted_score():.1f}")
    lines += ["", "Save these answers? y: save   n: change them   Ctrl-C: leave without saving"]
    while True:
        term.show(lines)
        k = read()
        if k == CTRL_C:
            raise FormAborted("left the form")
        if k in ("y", "Y"):
            return True
        if k in ("n", "N"):
            return False
