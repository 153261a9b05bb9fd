"""Speed of ``study report`` on the demo's study (prints figures; asserts nothing).

Run: ``.venv/bin/python benchmarks/report.py [DATA]``. Without DATA it first runs the demo's
synthetic study (7 subjects x 4 conditions, seed 1) into a temporary folder. Then it times the
real command (``python -m study report``, a fresh process each time, so imports count) three ways:
cold (an empty reports folder: every log read, every figure drawn), warm (nothing changed), and
after one changed input (an exclusion recorded: logs from the cache, tables, tests and figures
redone). Goals: cold <= 15 s, warm <= 2 s.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]


def _study(*args: str) -> tuple[float, str]:
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "study", *args], capture_output=True, text=True, check=False
    )
    elapsed = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"study {' '.join(args)} failed: {r.stderr.strip()}")
    return elapsed, r.stdout


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="report-bench-"))
    try:
        if len(sys.argv) > 1:
            source = Path(sys.argv[1])
        else:
            source = tmp / "demo"
            print("running the demo's study (7 x 4) ...", flush=True)
            _study("demo", "--data", str(source), "--reports", str(tmp / "demo-reports"))
        data = tmp / "data"
        shutil.copytree(source, data, copy_function=shutil.copy2)
        logs = sorted(data.glob("*/*/attempt-*.mcap"))
        size = sum(p.stat().st_size for p in logs) / 1e6
        print(f"study: {len(logs)} logs, {size:.0f} MB")
        reports = tmp / "reports"
        cold, out = _study("report", "--data", str(data), "--reports", str(reports))
        print(f"cold  {cold:5.2f} s   ({out.strip().splitlines()[-1]})")
        warm, out = _study("report", "--data", str(data), "--reports", str(reports))
        print(f"warm  {warm:5.2f} s   ({out.strip().splitlines()[-1]})")
        subject = sorted(p.name for p in data.iterdir() if p.is_dir())[-1]
        _study("exclude", subject, "--reason", "benchmark", "--data", str(data))
        changed, out = _study("report", "--data", str(data), "--reports", str(reports))
        print(f"after one change  {changed:5.2f} s   ({out.strip().splitlines()[-1]})")
        print("goals: cold <= 15 s, warm <= 2 s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
