"""Speed and size of trial logs (prints figures; asserts nothing).

Run: ``.venv/bin/python benchmarks/log.py``. Records one simulated trial, then prints: the
write rate (messages per second through ``TrialLog``, loop side and until the file is finished),
bytes per message, MB per trial-second, the message indexes' share and each channel's rate and raw
payload, and the read rate of ``study.logread.read_log`` next to the plain ``mcap``
reader decoding each message with the standard library (``struct``) in the same run.
"""

from __future__ import annotations

import statistics
import struct
import sys
import tempfile
import time
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

from mcap.reader import make_reader

from study.log import TrialLog
from study.logformat import SIGNALS
from study.logread import read_log
from study.record import trial_metadata
from study.trial import TrialSetup, run_trial


def main() -> None:
    setup = TrialSetup(condition="H/V", seed=3, participant=1)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "trial.mcap"
        t0 = time.perf_counter()
        run_trial(setup)
        bare = time.perf_counter() - t0
        t0 = time.perf_counter()
        with TrialLog(path, trial_metadata(setup)) as log:
            result = run_trial(setup, log=log)
            loop_done = time.perf_counter()
        finished = time.perf_counter()
        n = log.messages
        size = path.stat().st_size
        print(
            f"trial: {result.outcome} at {result.time:.1f} s simulated, {n} messages, {size / 1e6:.1f} MB"
        )
        print(f"bytes per message:          {size / n:8.1f}")
        print(f"size per trial-second:      {size / 1e6 / result.time:8.3f} MB   (goal <= 0.08)")
        print(f"message indexes:            {_index_bytes(path) / size:8.1%} of the file")
        by_topic = _payload_by_topic(path)
        for topic, (count, raw) in sorted(by_topic.items(), key=lambda kv: -kv[1][1]):
            print(
                f"  {topic:16s} {count / result.time:7.0f} msg/s  {raw / 1e6 / result.time:6.3f} MB/s raw payload"
            )
        print(f"loop without a log:         {bare:8.2f} s wall")
        print(
            f"loop with the log:          {loop_done - t0:8.2f} s wall ({n / (loop_done - t0):,.0f} msg/s handed over)"
        )
        print(
            f"until the file is finished: {finished - t0:8.2f} s wall ({n / (finished - t0):,.0f} msg/s written)"
        )
        reads = []
        for _ in range(5):
            t0 = time.perf_counter()
            data = read_log(path)
            reads.append(time.perf_counter() - t0)
        ours = statistics.median(reads)
        print(
            f"read_log (all channels):    {data.message_count / ours:12,.0f} msg/s   (goal >= 300,000)"
        )
        print(f"                            {result.time / ours:12,.0f} trial-seconds per second")
        unpack = {topic: ch.packer().unpack_from for topic, ch in SIGNALS.items()}
        t0 = time.perf_counter()
        count = 0
        with path.open("rb") as f:
            for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
                decode = unpack.get(channel.topic)
                if decode is not None:
                    decode(message.data, 4)
                count += 1
        plain = time.perf_counter() - t0
        print(f"plain mcap reader + struct: {count / plain:12,.0f} msg/s   (same file, same run)")


def _index_bytes(path: Path) -> int:
    """Bytes of the file's message index records (opcode 0x07), found by walking the records."""
    raw = path.read_bytes()
    pos, total = 8, 0
    while pos + 9 <= len(raw) - 8:
        op = raw[pos]
        length = struct.unpack_from("<Q", raw, pos + 1)[0]
        if op == 0x07:
            total += 9 + length
        pos += 9 + length
    return total


def _payload_by_topic(path: Path) -> dict[str, tuple[int, int]]:
    out: dict[str, tuple[int, int]] = {}
    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            n, b = out.get(channel.topic, (0, 0))
            out[channel.topic] = (n + 1, b + len(message.data))
    return out


if __name__ == "__main__":
    main()
