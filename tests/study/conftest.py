"""A small synthetic study, run once through the real ``study demo`` command and shared."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from study.store import MANIFEST


@dataclass(frozen=True)
class DemoStudy:
    data: Path
    reports: Path
    result: subprocess.CompletedProcess[str]

    def copy(self, to: Path) -> Path:
        """The data under ``to``: hard links (instant; a test replaces a file, never edits it),
        but each subject's manifest copied, since the commands append to it in place (``study
        exclude`` does): a copy's change must not reach the shared study or another copy."""
        dst = to / "data"
        shutil.copytree(self.data, dst, copy_function=_link_or_copy)
        return dst


def _link_or_copy(src: str, dst: str) -> None:
    if Path(src).name == MANIFEST:
        shutil.copy2(src, dst)
    else:
        os.link(src, dst)


def run_study(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "study", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


@pytest.fixture(scope="session")
def demo_study(tmp_path_factory: pytest.TempPathFactory) -> DemoStudy:
    """The demo's study, made once for the whole run: with several workers (pytest-xdist) the
    first that needs it makes it (``study demo`` then has both cores) and the others wait for it
    and share it, as the tests of one worker do (a test copies it before changing anything)."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return _make_demo(tmp_path_factory.mktemp("demo"))
    root = tmp_path_factory.getbasetemp().parent / "demo-shared"  # the run's, all workers'
    root.mkdir(exist_ok=True)
    with (root / ".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        made = root / "result.json"
        if made.exists():
            saved = json.loads(made.read_text())
            result = subprocess.CompletedProcess(saved["args"], 0, saved["stdout"], saved["stderr"])
            return DemoStudy(root / "data", root / "reports", result)
        demo = _make_demo(root)
        r = demo.result
        made.write_text(json.dumps({"args": r.args, "stdout": r.stdout, "stderr": r.stderr}))
        return demo


def _make_demo(root: Path) -> DemoStudy:
    data, reports = root / "data", root / "reports"
    result = run_study(
        "demo", "--subjects", "4", "--seed", "6", "--data", str(data), "--reports", str(reports)
    )
    assert result.returncode == 0, result.stderr
    return DemoStudy(data, reports, result)
