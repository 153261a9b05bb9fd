"""Damaged logs: a real log mutated a few hundred ways (seeded: bit flips, overwritten runs,
inserted junk, truncations). Reading one either raises LogError naming the byte, or returns the
original's data (the whole of it for a finished file, a prefix of every channel for a cut-off
one): never an other exception, never changed numbers read as intact. benchmarks/fuzz.py runs
thousands."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from study.log import LogError
from study.logread import LogData, read_log
from study.record import record_trial
from study.trial import TrialSetup

CASES = 300


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, LogData]:
    path = tmp_path_factory.mktemp("fuzz") / "trial.mcap"
    record_trial(TrialSetup(condition="H/V", seed=3, time_limit=8.0), path)
    data = read_log(path)
    assert data.complete
    return path.read_bytes(), data


def mutate(raw: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    """One damaged copy of ``raw`` and what was done to it."""
    b = bytearray(raw)
    kind = ("flip", "run", "insert", "truncate", "truncate+flip")[int(rng.integers(5))]
    n = len(b)
    if kind in ("flip", "truncate+flip"):
        for _ in range(int(rng.integers(1, 4))):
            at = int(rng.integers(n))
            b[at] ^= 1 << int(rng.integers(8))
    if kind == "run":
        at = int(rng.integers(n - 16))
        b[at : at + 16] = rng.integers(0, 256, 16, dtype=np.uint8).tobytes()
    if kind == "insert":
        at = int(rng.integers(8, n))
        b[at:at] = rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
    if kind.startswith("truncate"):
        del b[int(rng.integers(8, n)) :]
    return kind, bytes(b)


def same_or_prefix(got: LogData, want: LogData) -> str | None:
    """What differs between a read of a damaged copy and the original (None: nothing; a cut-off
    file may hold a prefix of each channel)."""
    whole = got.complete
    if whole and got.metadata != want.metadata:
        return "metadata"
    for topic, sig in got.signals.items():
        ref = want.signals[topic]
        k = len(sig)
        if (whole and k != len(ref)) or k > len(ref):
            return f"{topic}: {k} messages of {len(ref)}"
        if not np.array_equal(sig.t_ns, ref.t_ns[:k]):
            return f"{topic}: times"
        for name, values in sig.fields.items():
            if not np.array_equal(values, ref.fields[name][:k], equal_nan=True):
                return f"{topic}.{name}"
    for topic, msgs in got.messages.items():
        ref_msgs = want.messages[topic]
        if (whole and len(msgs) != len(ref_msgs)) or msgs != ref_msgs[: len(msgs)]:
            return topic
    if whole and set(got.signals) != set(want.signals):
        return "channels"
    return None


def test_a_damaged_log_is_a_log_error_or_the_original(
    original: tuple[bytes, LogData], tmp_path: Path
) -> None:
    raw, want = original
    rng = np.random.default_rng(12)
    errors = kinds_read = 0
    for case in range(CASES):
        kind, bad = mutate(raw, rng)
        path = tmp_path / f"m{case}.mcap"
        path.write_bytes(bad)
        try:
            got = read_log(path)
        except LogError as exc:
            message = str(exc)
            errors += 1
            damage = message.startswith(f"{path}: ") and "\n" not in message
            assert damage, message  # one line, naming the file
            continue
        # any other exception fails the test here, with its traceback
        kinds_read += 1
        diff = same_or_prefix(got, want)
        assert diff is None, (
            f"case {case} ({kind}) read as {'intact' if got.complete else 'cut'}: {diff}"
        )
        if kind in ("flip", "run", "insert"):
            assert not got.complete or bad == raw, f"case {case} ({kind}): changed, read as intact"
    assert errors > CASES // 2  # most damage is caught as damage, not just as a cut


def test_damage_names_the_byte(original: tuple[bytes, LogData], tmp_path: Path) -> None:
    raw, _ = original
    bad = bytearray(raw)
    pos = 8  # the middle of the first chunk's record: inside its compressed data
    while raw[pos] != 0x06:
        pos += 9 + struct.unpack_from("<Q", raw, pos + 1)[0]
    at = pos + 9 + struct.unpack_from("<Q", raw, pos + 1)[0] // 2
    bad[at] ^= 0x10
    path = tmp_path / "flip.mcap"
    path.write_bytes(bytes(bad))
    with pytest.raises(LogError, match=r"flip.mcap: damaged at byte \d+: a chunk"):
        read_log(path)
