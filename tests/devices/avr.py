"""The robots' firmware under simavr for tests: building it (avr-gcc) and its harness (gcc), and
one emulated Uno per :class:`Robot` with its UART on a pseudo-terminal and its PWM record."""

from __future__ import annotations

import shutil
import subprocess
import threading
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[2] / "devices" / "firmware"
NEUTRAL = 128  #: PWM compare value of a standing motor


def build(out: Path) -> tuple[Path, Path]:
    """The firmware (avr-gcc) and the simavr harness (gcc), built from the sources into ``out``."""
    for tool in ("avr-gcc", "gcc"):
        assert shutil.which(tool), f"{tool} is missing: the test command installs it"
    assert Path("/usr/include/simavr/sim_avr.h").exists(), "libsimavr-dev is missing"
    elf, harness = out / "robot.elf", out / "harness"
    cc = ["avr-gcc", "-mmcu=atmega328p", "-DF_CPU=16000000UL", "-Os", "-Wall", "-Werror"]
    subprocess.run([*cc, "-o", str(elf), str(FIRMWARE / "robot.c")], check=True)
    subprocess.run(
        ["gcc", "-O2", "-Wall", "-Werror", "-I/usr/include/simavr", "-o", str(harness),
         str(FIRMWARE / "harness.c"), "-lsimavr", "-lsimavrparts", "-lpthread", "-lutil"],
        check=True,
    )  # fmt: skip
    return elf, harness


class Robot:
    """One simulated Uno: the harness's process, its pseudo-terminal and its PWM record.
    ``realtime``: simavr's time kept to the wall clock (the harness's ``-r``)."""

    def __init__(self, built: tuple[Path, Path], *, realtime: bool = False) -> None:
        self.built = built
        elf, harness = built
        self.proc = subprocess.Popen(
            [str(harness), *(["-r"] if realtime else []), str(elf)],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        assert self.proc.stdout is not None
        self.pty = ""
        for line in self.proc.stdout:
            if line.startswith("pty "):
                self.pty = line.split()[1]
                break
        assert self.pty, "the harness gave no pseudo-terminal"
        self.pwm: list[tuple[int, int, int]] = []  # (OCR0A, OCR0B, cycle)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.startswith("pwm "):
                a, b, c = line.split()[1:]
                self.pwm.append((int(a), int(b), int(c)))

    def duty(self) -> tuple[int, int]:
        """The PWM compare values now (left, right)."""
        pwm = self.pwm
        return (pwm[-1][0], pwm[-1][1]) if pwm else (NEUTRAL, NEUTRAL)

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(5)
