"""Where a Ctrl-C lands in a command's first moments, and what it says (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/interrupts.py [--step 0.005] [--until 0.35] [--signal INT]``.
Starts ``study status`` (in an empty folder) again and again, sends the signal after 0, step,
2 step, ... s, and prints each outcome (exit status, a traceback or not, the first words on
stderr) with the delays it came at: where the entry point (``study/launch.py``) and the command
give their one line, and the start-up window before either can (docs/protocols.md).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", type=float, default=0.005)
    ap.add_argument("--until", type=float, default=0.35)
    ap.add_argument("--signal", default="INT", choices=["INT", "TERM"])
    args = ap.parse_args()
    sig = getattr(signal, "SIG" + args.signal)
    command = [str(Path(sys.executable).parent / "study"), "status"]
    outcomes: dict[tuple[int, bool, str], list[float]] = defaultdict(list)
    with tempfile.TemporaryDirectory() as folder:
        n = round(args.until / args.step)
        for k in range(n):
            delay = k * args.step
            child = subprocess.Popen(
                command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=folder
            )
            time.sleep(delay)
            child.send_signal(sig)
            _, err = child.communicate(timeout=60)
            traceback = "Traceback" in err or "Fatal Python error" in err
            outcomes[(child.returncode, traceback, err.strip()[:40])].append(delay)
    print(f"study status, SIG{args.signal} after 0-{args.until:g} s in steps of {args.step:g} s")
    for (rc, traceback, said), delays in sorted(outcomes.items(), key=lambda kv: kv[1][0]):
        print(
            f"  exit {rc:4d}{' TRACEBACK' if traceback else ''}: {said!r} at {len(delays)} "
            f"delays, {min(delays):.3f}-{max(delays):.3f} s"
        )


if __name__ == "__main__":
    main()
