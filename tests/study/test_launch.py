"""The ``study`` command's entry point (``study.launch``): a Ctrl-C or SIGTERM that lands while
the command loads, or in a command that does not catch it, says one line and exits 130.

Each case runs in its own interpreter, the signal sent from inside the import it is to land in
(an import hook sends it to its own process as a chosen module starts to load), so where it
lands does not depend on timing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HOOK = """
import os, signal, sys
class Hook:
    def find_spec(self, name, path=None, target=None):
        if name == {module!r}:
            sys.meta_path.remove(self)
            os.kill(os.getpid(), signal.{signal})
        return None
sys.meta_path.insert(0, Hook())
sys.argv = ["study", "status", "--data", {data!r}]
{entry}
"""
LAUNCH = "from study.launch import main; main()"
DIRECT = "from study.cli import main; main()"  # the entry point of before


def _run(tmp_path: Path, module: str, signum: str, entry: str) -> subprocess.CompletedProcess[str]:
    code = HOOK.format(module=module, signal=signum, data=str(tmp_path / "data"), entry=entry)
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=tmp_path
    )


@pytest.mark.parametrize("signum", ["SIGINT", "SIGTERM"])
def test_an_interrupt_while_the_command_loads_says_one_line(tmp_path: Path, signum: str) -> None:
    # typer is imported by study.cli, inside the entry point's window
    got = _run(tmp_path, "typer", signum, LAUNCH)
    assert got.returncode == 130
    assert got.stderr == "error: interrupted\n"
    assert got.stdout == ""


def test_without_the_entry_point_the_same_interrupt_printed_a_traceback(tmp_path: Path) -> None:
    # the control: the same signal at the same import, the command loaded the way it was before
    got = _run(tmp_path, "typer", "SIGINT", DIRECT)
    assert got.returncode != 130
    assert "Traceback" in got.stderr
    assert "KeyboardInterrupt" in got.stderr


def test_a_ctrl_c_a_command_does_not_catch_says_one_line(tmp_path: Path) -> None:
    # study.subjects is imported by `study status` as it runs: after the entry point has put
    # Python's own handler back, so this is the command's interrupt, which typer turns into
    # status 130 without a word
    got = _run(tmp_path, "study.subjects", "SIGINT", LAUNCH)
    assert got.returncode == 130
    assert got.stderr == "error: interrupted\n"


def test_the_entry_point_leaves_the_handlers_as_they_were(tmp_path: Path) -> None:
    # Python's Ctrl-C handler is back once the command is loaded; an ignored signal (a
    # background job's Ctrl-C) was never taken over, so it is still ignored
    code = """
import signal, sys
signal.signal(signal.SIGTERM, signal.SIG_IGN)
import study.cli
study.cli.main = lambda: print(signal.getsignal(signal.SIGINT) is signal.default_int_handler,
                               signal.getsignal(signal.SIGTERM) is signal.SIG_IGN)
from study.launch import main
main()
"""
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert got.stdout.split() == ["True", "True"], got.stderr


def test_the_installed_command_is_the_entry_point() -> None:
    # the console script that pip wrote for this environment loads study.launch
    script = Path(sys.executable).parent / "study"
    assert script.is_file()
    assert "from study.launch import main" in script.read_text()
    assert os.access(script, os.X_OK)


def test_python_dash_m_study_goes_through_the_entry_point(tmp_path: Path) -> None:
    # study/__main__.py run as `python -m study` runs it
    got = _run(
        tmp_path, "typer", "SIGINT", "import runpy; runpy.run_module('study', run_name='__main__')"
    )
    assert got.returncode == 130
    assert got.stderr == "error: interrupted\n"


def test_an_interrupt_before_the_command_catches_its_own_says_one_line() -> None:
    # the few instructions between the handlers put back and the command's own try: an
    # interrupt there (here the command itself raising it at once) is said in one line too
    code = """
import study.cli
def interrupted():
    raise KeyboardInterrupt
study.cli.main = interrupted
from study.launch import main
main()
"""
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert got.returncode == 130
    assert got.stderr == "error: interrupted\n"
