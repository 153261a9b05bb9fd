"""Damaged logs by the thousand: one real log mutated N ways (seeded: bit flips, overwritten runs,
inserted junk, truncations, truncations with flips), each read back and, when the reader accepts
it, verified. Prints the figures (goal 0 each): exceptions other than LogError, damaged files read
as intact (changed data returned, or a cut-off file's data that is not a prefix of the
original's), and verify's false accepts (a changed or cut-off file called identical).

    .venv/bin/python benchmarks/fuzz.py [N=2000] [--verify-every K=1]
"""

from __future__ import annotations

import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from study.log import LogError
from study.logread import read_log
from study.record import record_trial, verify
from study.trial import TrialSetup
from tests.study.test_logfuzz import mutate, same_or_prefix


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    n = int(args[0]) if args else 2000
    every = 1
    if "--verify-every" in sys.argv:
        every = int(sys.argv[sys.argv.index("--verify-every") + 1])
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        src = tmp / "trial.mcap"
        record_trial(TrialSetup(condition="H/V", seed=3, time_limit=8.0), src)
        raw, want = src.read_bytes(), read_log(src)
        rng = np.random.default_rng(2026)
        other: Counter[str] = Counter()
        outcomes: Counter[str] = Counter()
        intact_wrong = false_accepts = verified = 0
        t0 = time.perf_counter()
        for case in range(n):
            _kind, bad = mutate(raw, rng)
            path = tmp / "m.mcap"
            path.write_bytes(bad)
            try:
                got = read_log(path)
            except LogError:
                outcomes["LogError"] += 1
                continue
            except Exception as exc:
                other[type(exc).__name__] += 1
                continue
            outcomes["read, complete" if got.complete else "read, cut off"] += 1
            if same_or_prefix(got, want) is not None:
                intact_wrong += 1
            if case % every == 0:
                verified += 1
                try:
                    v = verify(path)
                except LogError:
                    continue
                except Exception as exc:
                    other[f"verify {type(exc).__name__}"] += 1
                    continue
                if v.ok and (bad != raw and (not got.complete or same_or_prefix(got, want))):
                    false_accepts += 1
        elapsed = time.perf_counter() - t0
    print(f"{n} damaged copies of one {len(raw) / 1e6:.2f} MB log ({elapsed:.0f} s):")
    print(f"  read: {dict(outcomes)}")
    print(f"  exceptions other than LogError: {sum(other.values())} {dict(other) or ''}")
    print(f"  damaged files read as intact (changed numbers returned): {intact_wrong}")
    print(f"  verify's false accepts: {false_accepts} of {verified} verified")


if __name__ == "__main__":
    main()
