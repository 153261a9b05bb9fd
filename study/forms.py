"""Questionnaires in the terminal: NASA-TLX (raw and, when asked, weighted).

Keys: Up/Down move between items, Left/Right change the rating in steps of 5 (0-100, 21
gradations), Enter on "Review" shows every answer, then "y" saves and "n" goes back. Every item
must be set before the form can be reviewed. Ctrl-C leaves without saving anything.
"""

from __future__ import annotations

import itertools
import os
import select
import sys
import termios
import textwrap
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

#: The scores made from the TLX's answers (raw and weighted means, the seed's performance index):
#: key and display name.
TLX_SCORES: tuple[tuple[str, str], ...] = (
    ("raw", "TLX raw"),
    ("weighted", "TLX weighted"),
    ("performance_index", "performance index"),
)

#: The TLX's rows in a report's forms table: its six items (key and display name), then its scores.
TLX_ROWS: tuple[tuple[str, str], ...] = (*((k, name) for k, name, *_ in TLX_ITEMS), *TLX_SCORES)

#: The closing survey's two items per condition (seed Figure 23, bottom): key and display name.
SURVEY_ITEMS: tuple[tuple[str, str], ...] = (
    ("satisfaction", "Satisfaction"),
    ("helpfulness", "Helpfulness"),
)

PAIRS = tuple(itertools.combinations([k for k, *_ in TLX_ITEMS], 2))  # the 15 comparisons

UP, DOWN, LEFT, RIGHT, ENTER, CTRL_C = "up", "down", "left", "right", "enter", "ctrl-c"
ESC = "esc"
#: Not a key: the window changed size since the form was drawn (every form then draws again).
RESIZE = "resize"
#: How often a form waiting for a key looks whether its window changed size, s.
_RESIZE_POLL_S = 0.25
#: How long the bytes of one escape sequence may straggle behind its Esc (terminals send them
#: together; a person pressing Esc alone then another key is far slower than this).
_ESC_WAIT_S = 0.05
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
        self._pending = ""
        self._drawn: tuple[int, int] | None = None  # the window's size at the last show()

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

    def _read1(self) -> str:
        if self._pending:
            ch, self._pending = self._pending[0], self._pending[1:]
            return ch
        return os.read(self.fd, 1).decode(errors="replace")

    def _more(self) -> bool:
        """Another byte is there, or comes within the escape-sequence wait."""
        return bool(self._pending) or bool(select.select([self.fd], [], [], _ESC_WAIT_S)[0])

    def key(self) -> str:
        """The next key: a name from ``_KEYS``, :data:`ESC`, or the character typed.

        An escape sequence (an arrow: Esc [ A, or Esc O A in application mode) is read whole; an
        Esc with nothing after it within ``_ESC_WAIT_S`` is a lone :data:`ESC`, and an Esc followed
        by anything else gives :data:`ESC` and keeps that key for the next call, so nothing typed
        after a lone Esc is swallowed."""
        if not self._pending:  # wait for a key; a window that changes size meanwhile redraws
            while not select.select([self.fd], [], [], _RESIZE_POLL_S)[0]:
                if self._drawn is not None and self.size() != self._drawn:
                    return RESIZE
        ch = self._read1()
        if ch == "":
            raise FormAborted("input closed")
        if ch != "\x1b":
            return _KEYS.get(ch, ch)
        if not self._more():
            return ESC
        nxt = self._read1()
        if nxt not in ("[", "O"):
            self._pending = nxt + self._pending
            return ESC
        seq = "\x1b["
        while len(seq) < 8 and self._more():
            c = self._read1()
            seq += c
            if c.isalpha() or c == "~":
                break
        return _KEYS.get(seq, seq)

    def size(self) -> tuple[int, int] | None:
        """The output window's (columns, rows); None when the output is not a terminal or the
        terminal does not know its size."""
        try:
            fd = self.out.fileno()
            if not os.isatty(fd):
                return None
            size = os.get_terminal_size(fd)
        except (AttributeError, OSError, ValueError):  # io.StringIO, a closed file
            return None
        if size.columns <= 0 or size.lines <= 0:  # a terminal that does not say (a bare pty)
            return None
        return size.columns, size.lines

    def show(self, lines: list[str]) -> None:
        """The screen, whole; in a window too small for it (whose lines would wrap and push the
        top of the form out of sight) a request to make the window larger instead, until it is."""
        size = self._drawn = self.size()
        if size is not None:
            columns, rows = size
            wide, high = max(map(len, lines), default=0), len(lines) + 1  # the last line's newline
            if wide > columns or high > rows:
                ask = (
                    f"Please make this window larger: the form needs {wide} x {high} characters "
                    f"and the window has {columns} x {rows}. Ctrl-C leaves the form."
                )
                lines = textwrap.wrap(ask, max(columns, 8))[: max(rows - 1, 1)]
        self.out.write("\x1b[2J\x1b[H" + "\r\n".join(lines) + "\r\n")
        self.out.flush()


def _scale(value: int | None, width: int = 21) -> str:
    if value is None:
        return "[" + "." * width + "]  --"
    pos = value // 5
    return "[" + "-" * pos + "|" + "-" * (width - pos - 1) + f"]  {value:3d}"


@dataclass(frozen=True)
class Item:
    """One line of a form: a 0-100 scale (``ends`` = "low|high") or a choice (``options``)."""

    key: str
    label: str
    question: str
    ends: str = ""
    options: tuple[str, ...] = ()


def _show_value(item: Item, value: int | str | None) -> str:
    if item.options:
        return "--" if value is None else f"< {value} >"
    low, high = item.ends.split("|")
    return f"{low:>9} {_scale(value if isinstance(value, int) or value is None else None)} {high}"


def _edit(
    term: Terminal,
    read: Callable[[], str],
    header: list[str],
    items: list[Item],
    start: dict[str, int | str] | None = None,
) -> dict[str, int | str]:
    """Let the participant set every item; returns the values when they ask to review.
    ``start``: answers to go back to (after "n" at the review), with the cursor on Review."""
    values: list[int | str | None] = [None if start is None else start[it.key] for it in items]
    row = 0 if start is None else len(items)
    note = ""
    width = max(len(it.label) for it in items) + 2
    while True:
        lines = list(header)
        for i, it in enumerate(items):
            mark = ">" if i == row else " "
            lines.append(f"{mark} {it.label:<{width}} {_show_value(it, values[i])}")
            if i == row and it.question:
                lines.append(f"    {it.question}")
        mark = ">" if row == len(items) else " "
        lines += ["", f"{mark} Review and save", "",
                  "Up/Down: item   Left/Right: answer   Enter: review   Ctrl-C: leave"]  # fmt: skip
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
            row = min(len(items), row + 1)
        elif k in (LEFT, RIGHT) and row < len(items):
            it, v = items[row], values[row]
            step = 1 if k == RIGHT else -1
            if it.options:
                values[row] = it.options[
                    0 if v is None else (it.options.index(str(v)) + step) % len(it.options)
                ]
            else:
                values[row] = 50 if v is None else max(0, min(100, int(v) + 5 * step))
        elif k == ENTER:
            if row < len(items):
                row += 1
                continue
            missing = [items[i].label for i, v in enumerate(values) if v is None]
            if missing:
                note = f"Please answer every item first: {', '.join(missing)}"
                continue
            return {items[i].key: v for i, v in enumerate(values) if v is not None}


TLX_FORM = [Item(k, name, q, ends) for k, name, q, ends in TLX_ITEMS]


def run_tlx(
    term: Terminal,
    title: str,
    weights: bool,
    key: Callable[[], str] | None = None,
    degraded: bool = True,
) -> TlxAnswers:
    """Fill the TLX on ``term``; returns the confirmed answers or raises :class:`FormAborted`.
    ``degraded``: the protocol's tracking degrades at the red line, and the form asks about the
    part after it (the seed's Section 4.3); otherwise about the whole trial."""
    read = key or term.key
    header = [
        f"NASA-TLX: {title}",
        "Rate the part of the trial after the red line (degraded tracking)."
        if degraded
        else "Rate the trial as a whole.",
        "",
    ]
    values: dict[str, int | str] | None = None
    while True:
        values = _edit(term, read, header, TLX_FORM, values)
        ratings = {k: int(v) for k, v in values.items()}
        pairs = _pairwise(term, read) if weights else None
        answers = TlxAnswers(ratings, pairs)
        extra = [f"raw score {answers.raw_score():.1f}"]
        if answers.weighted_score() is not None:
            extra.append(f"weighted score {answers.weighted_score():.1f}")
        if _confirm(term, read, f"Review: {title}", TLX_FORM, values, extra):
            return answers


def survey_items(conditions: list[str]) -> list[Item]:
    """The closing survey (seed Figure 23, bottom): for each condition, satisfaction with the
    interface and how helpful it was, 0-100, smaller is better."""
    items = []
    for c in conditions:
        q1 = f"How unsatisfied were you with the interface in {c}?"
        q2 = f"How unhelpful was the interface in {c} for the task?"
        items.append(Item(f"{c}|satisfaction", f"{c} satisfaction", q1, "Satisfied|Unsatisfied"))
        items.append(Item(f"{c}|helpfulness", f"{c} helpfulness", q2, "Helpful|Unhelpful"))
    return items


#: Every demographic question can be declined: the last choice of each.
DECLINED = "prefer not to say"

DEMOGRAPHICS = [
    Item(
        "age_band",
        "Age",
        "Your age band.",
        options=("18-19", "20-29", "30-39", "40-49", "50-59", "60+", DECLINED),
    ),
    Item(
        "handedness",
        "Handedness",
        "Which hand do you write with?",
        options=("right", "left", "both", DECLINED),
    ),
    Item(
        "games",
        "Video games",
        "How often do you play video games?",
        options=("never", "sometimes", "weekly", "daily", DECLINED),
    ),
    Item(
        "teleoperation",
        "Teleoperation",
        "Have you driven robots or drones remotely before?",
        options=("never", "a few times", "often", DECLINED),
    ),
]


def run_form(
    term: Terminal, title: str, items: list[Item], key: Callable[[], str] | None = None
) -> dict[str, int | str]:
    """Fill a form of ``items``; returns the confirmed answers or raises :class:`FormAborted`."""
    read = key or term.key
    values: dict[str, int | str] | None = None
    while True:
        values = _edit(term, read, [title, ""], items, values)
        if _confirm(term, read, f"Review: {title}", items, values, []):
            return values


def _confirm(
    term: Terminal,
    read: Callable[[], str],
    title: str,
    items: list[Item],
    values: dict[str, int | str],
    extra: list[str],
) -> bool:
    width = max(len(it.label) for it in items) + 2
    lines = [title, ""] + [f"  {it.label:<{width}} {values[it.key]}" for it in items]
    lines += [
        "",
        *(f"  {e}" for e in extra),
        "",
        "Save these answers? y: save   n: change them   Ctrl-C: leave without saving",
    ]
    while True:
        term.show(lines)
        k = read()
        if k == CTRL_C:
            raise FormAborted("left the form")
        if k in ("y", "Y"):
            return True
        if k in ("n", "N"):
            return False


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
