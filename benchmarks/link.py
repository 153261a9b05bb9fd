"""The robots' radio link (prints figures; asserts nothing).

Run: ``.venv/bin/python benchmarks/link.py``. Prints the command frame's size, the share of the
57600-baud link it uses at 500 Hz (goal <= 70 %), and the host's time to turn one robot's (v, w)
into a frame (wheel speeds, levels, CRC-8).
"""

from __future__ import annotations

import sys
import timeit
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

from devices.robot_link import BAUD, FRAME_SIZE, encode, level, link_share
from devices.robot_model import DriveGeometry


def main() -> None:
    g = DriveGeometry(0.035, 0.22, 14.0)

    def one(v: float = 0.12, w: float = 0.3) -> bytes:
        left, right = g.wheel_speeds(v, w)
        return encode(17, level(left, 14.0), level(right, 14.0))

    n = 100_000
    seconds = min(timeit.repeat(one, number=n, repeat=5)) / n
    print(f"frame: {FRAME_SIZE} bytes, {FRAME_SIZE * 10} bits on air at {BAUD} baud 8N1")
    print(f"link share at 500 Hz: {100 * link_share(500):.1f} %  (goal <= 70 %)")
    print(f"host encode, (v, w) to frame: {1e6 * seconds:.2f} us per robot per step")


if __name__ == "__main__":
    main()
