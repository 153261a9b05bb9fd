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


def test_the_status_line_at_80_columns_is_cut_with_a_mark() -> None:
    long = "practice H/V: t  12.3 s  progress  40 %  |eL|  1.2 mm  ||d||  3.4 mm   [e] end practice"
    line = status_line(long, 80)
    assert len(line[1:-3]) == 79
    assert line[1:-3].endswith("…")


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
