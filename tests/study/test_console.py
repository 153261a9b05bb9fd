"""Progress bars and the live status line: on a terminal only, and never wider than it."""

from __future__ import annotations

import io
import os
import pty
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from study.console import status_line, trial_status
from study.replay import _progress


@given(text=st.text(max_size=300), columns=st.integers(2, 400))
def test_a_status_line_fits_the_terminal_less_one_column(text: str, columns: int) -> None:
    line = status_line(text, columns)
    assert line.startswith("\r")
    assert line.endswith("\x1b[K")  # what a longer earlier line left is cleared
    shown = line[1:-3]
    assert len(shown) <= columns - 1  # never wraps, so a redraw never scrolls
    if len(text) <= columns - 1:
        assert shown == text


@given(text=st.text(max_size=200), tail=st.text(max_size=40), columns=st.integers(2, 300))
def test_the_keys_stay_in_view_when_the_line_is_cut(text: str, tail: str, columns: int) -> None:
    shown = status_line(text, columns, tail)[1:-3]
    assert len(shown) <= columns - 1
    if len(tail) <= columns - 1:
        assert shown.endswith(tail)


def test_the_status_line_at_80_columns_keeps_the_keys() -> None:
    info = "H/V, practice 1 (kh 52 N/m): t  12.3 s  progress  40 %  |eL|  1.2 mm  ||d||  3.4 mm"
    line = status_line(info, 80, tail="  [e] end practice  [a] abort")
    assert len(line[1:-3]) == 79
    assert line[1:-3].endswith("…  [e] end practice  [a] abort")


LIVE = {"t": 99.95, "progress": 0.456, "eL": -0.0123, "d": 0.1234}  # the widest figures


@given(
    title=st.sampled_from(
        ["H/NV, practice 12 (kh 52 N/m)", "H/NV, attempt 3", "subject S01, condition NH/V"]
    ),
    practice=st.booleans(),
    columns=st.integers(2, 300),
)
def test_a_trials_status_keeps_its_figures_and_keys_before_its_title(
    title: str, practice: bool, columns: int
) -> None:
    shown = trial_status(title, LIVE, practice, columns)[1:-3]
    assert len(shown) <= columns - 1
    keys = "  [e] end practice  [a] abort" if practice else "  [a] abort  [f] failure"
    short_keys = "  e:end a:abort" if practice else "  a:abort f:failure"
    wide = f"{title}: t 100.0 s  progress  46 %  |eL| 12.3 mm  ||d|| 123.4 mm"
    narrow = "100.0s 46% |eL| 12.3 ||d|| 123.4 mm"
    if columns - 1 >= len(wide) + len(keys):
        assert shown == wide + keys
    elif columns - 1 >= len("X…: ") + len(narrow) + len(short_keys):  # a title of one letter
        assert "|eL| 12.3" in shown
        assert "||d|| 123.4 mm" in shown
        assert shown.endswith(short_keys)
        assert shown.startswith(title) or "…: " in shown  # cut only after the rest is short


def test_a_haptic_practice_run_on_an_80_column_terminal_shows_every_figure() -> None:
    info = {"t": 12.3, "progress": 0.45, "eL": 0.0023, "d": 0.0125}
    shown = trial_status("H/NV, practice 1 (kh 52 N/m)", info, True, 80)[1:-3]
    assert shown == "H/NV, practice 1 (kh 52 N/m): 12.3s 45% |eL| 2.3 ||d|| 12.5 mm  e:end a:abort"
    assert len(shown) <= 79
    wide = trial_status("H/NV, practice 1 (kh 52 N/m)", info, True, 120)[1:-3]
    assert wide == (
        "H/NV, practice 1 (kh 52 N/m): t  12.3 s  progress  45 %  |eL|  2.3 mm  ||d|| 12.5 mm"
        "  [e] end practice  [a] abort"
    )
    cut = trial_status("H/NV, practice 1 (kh 52 N/m)", info, True, 60)[1:-3]
    assert cut.endswith("…: 12.3s 45% |eL| 2.3 ||d|| 12.5 mm  e:end a:abort")
    assert len(cut) == 59


def test_progress_bars_only_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    piped = io.StringIO()
    monkeypatch.setattr(sys, "stderr", piped)
    _progress(5, 10)
    assert piped.getvalue() == ""  # a log file or a pipe gets no bar
    master, slave = pty.openpty()
    try:
        terminal = os.fdopen(slave, "w", closefd=False)
        monkeypatch.setattr(sys, "stderr", terminal)
        _progress(5, 10)
        terminal.flush()
        written = os.read(master, 1000).decode()
        assert "rendering [" in written
        assert " 50%" in written
    finally:
        os.close(master)
        os.close(slave)
