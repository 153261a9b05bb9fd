"""Progress bars and the live status line: on a terminal only, and never wider than it."""

from __future__ import annotations

import io
import os
import pty
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from study.console import status_line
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
