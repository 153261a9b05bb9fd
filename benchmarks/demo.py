"""Wall time of ``study demo`` (the 7 x 4 synthetic study with practice, then its report), as a
user runs it (prints figures; asserts nothing).

Run: ``.venv/bin/python benchmarks/demo.py [--runs N]``. Each run is the real command in a fresh
process into an empty temporary folder (imports, the compiled loop's loading from its cache,
the sessions on two workers, the report with its figures). It prints each run's total, the
sessions' and the report's shares (the report's own time, from its last line), and the
machine's yardstick (the Python controller step, as benchmarks/trial.py prints it). Goal: the
whole demo in 30 s or less on the project's 2-core machine.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))  # for benchmarks.controller, the yardstick


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1)
    args = parser.parse_args()
    for k in range(args.runs):
        tmp = Path(tempfile.mkdtemp(prefix="demo-bench-"))
        try:
            cmd = [sys.executable, "-m", "study", "demo", "--data", str(tmp / "data")]
            cmd += ["--reports", str(tmp / "reports")]
            t0 = time.perf_counter()
            done = subprocess.run(cmd, capture_output=True, text=True, check=False)
            total = time.perf_counter() - t0
            if done.returncode != 0:
                sys.exit(f"study demo failed: {done.stderr.strip()}")
            last = done.stdout.strip().splitlines()[-1]
            found = re.search(r"([0-9.]+) s$", last)
            report = float(found.group(1)) if found else float("nan")
            size = sum(p.stat().st_size for p in (tmp / "data").rglob("*")) / 1e6
            print(
                f"run {k + 1}: study demo {total:5.1f} s (the report {report:4.1f} s of it, the "
                f"rest sessions and start-up); {size:.0f} MB of data"
            )
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    from benchmarks.controller import step_times

    fast, _ = step_times()
    print(f"machine yardstick: controller step {fast:.2f} us (3.5-3.9 us on quiet days)")
    print("goal: <= 30 s")


if __name__ == "__main__":
    main()
