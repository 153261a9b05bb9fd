"""A small synthetic study, run once through the real ``study demo`` command and shared."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest


@dataclass(frozen=True)
class DemoStudy:
    data: Path
    reports: Path
    result: subprocess.CompletedProcess[str]

    def copy(self, to: Path) -> Path:
        """The data as hard links under ``to`` (instant; replace a file, never edit it)."""
        dst = to / "data"
        shutil.copytree(self.data, dst, copy_function=os.link)
        return dst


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
    root = tmp_path_factory.mktemp("demo")
    data, reports = root / "data", root / "reports"
    result = run_study(
        "demo", "--subjects", "4", "--seed", "6", "--data", str(data), "--reports", str(reports)
    )
    assert result.returncode == 0, result.stderr
    return DemoStudy(data, reports, result)
