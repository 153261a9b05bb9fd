"""The robots' radio link (prints figures; asserts nothing).

Run: ``.venv/bin/python benchmarks/link.py``. Prints the command frame's size, the share of the
57600-baud link it uses at 500 Hz (goal <= 70 %), the host's time to turn one robot's (v, w)
into a frame (wheel speeds, levels, CRC-8), and, where avr-gcc and simavr are installed, the
firmware's cycles per frame under simavr (PB0 high while a complete frame is checked and applied;
the acknowledgement's transmission is not counted) and its share of the 32,000 cycles of a 2 ms
cycle at 16 MHz.
"""

from __future__ import annotations

import shutil
import statistics
import subprocess
import sys
import tempfile
import time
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
    if shutil.which("avr-gcc") and Path("/usr/include/simavr/sim_avr.h").exists():
        cycles = firmware_cycles()
        med = statistics.median(cycles)
        print(
            f"firmware per frame under simavr: median {med:.0f} cycles, max {max(cycles)} "
            f"({100 * med / 32000:.1f} % of a 2 ms cycle at 16 MHz; {len(cycles)} frames)"
        )
    else:
        print("firmware cycles: avr-gcc or simavr not installed (the test command installs them)")


def firmware_cycles(frames: int = 200) -> list[int]:
    """Cycles the firmware spends per frame (PB0 high to low), for ``frames`` frames."""
    import serial

    src = _here.parent / "devices" / "firmware"
    with tempfile.TemporaryDirectory() as tmp:
        elf, harness = Path(tmp) / "robot.elf", Path(tmp) / "harness"
        subprocess.run(
            ["avr-gcc", "-mmcu=atmega328p", "-DF_CPU=16000000UL", "-Os", "-o", str(elf),
             str(src / "robot.c")], check=True,
        )  # fmt: skip
        subprocess.run(
            ["gcc", "-O2", "-I/usr/include/simavr", "-o", str(harness), str(src / "harness.c"),
             "-lsimavr", "-lsimavrparts", "-lpthread", "-lutil"], check=True,
        )  # fmt: skip
        proc = subprocess.Popen(
            [str(harness), str(elf)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
        )
        assert proc.stdout is not None
        pty = next(line.split()[1] for line in proc.stdout if line.startswith("pty "))
        port = serial.Serial(pty, 57600, timeout=0)
        for k in range(frames):
            port.write(encode(k, (k * 37) % 2001 - 1000, 1000 - (k * 53) % 2001))
            time.sleep(0.004)
        time.sleep(0.2)
        proc.terminate()
        out = proc.stdout.read()
    rises: list[int] = []
    cycles: list[int] = []
    for line in out.splitlines():
        if line.startswith("pin 1 "):
            rises.append(int(line.split()[2]))
        elif line.startswith("pin 0 ") and rises:
            cycles.append(int(line.split()[2]) - rises.pop())
    return cycles


if __name__ == "__main__":
    main()
