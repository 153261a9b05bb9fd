"""The participant's screen in a real X window, under Xvfb (Debian's xvfb, which the test command
installs): the window is an X11 window, draws at 30 Hz, and shows what the headless tests check."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pygame
import pytest

from devices.screen.draw import CUE_LINE, CUE_POINT, layout
from devices.screen.scene import ROBOT, Camera
from devices.screen.station import ParticipantScreen
from study.lab import person_seat, screen_scene, simulated_lab
from study.trial import TrialSetup, run_trial
from tests.devices.test_screen import FORWARD, _mask
from tests.realtime import realtime


@pytest.fixture(scope="module")
def display() -> Iterator[str]:
    xvfb = shutil.which("Xvfb")
    assert xvfb, "Xvfb is missing: the test command installs it (apt-get install xvfb)"
    n = next(k for k in range(90, 200) if not Path(f"/tmp/.X{k}-lock").exists())
    proc = subprocess.Popen(
        [xvfb, f":{n}", "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 10
        while not Path(f"/tmp/.X11-unix/X{n}").exists():
            assert proc.poll() is None, "Xvfb did not start"
            assert time.monotonic() < deadline, "Xvfb did not start within 10 s"
            time.sleep(0.05)
        yield f":{n}"
    finally:
        proc.terminate()
        proc.wait(5)


@realtime
def test_a_real_window_draws_the_view_and_the_cue_at_30_hz(
    display: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("DISPLAY", display)
    monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)  # SDL picks X11 by itself
    setup = TrialSetup(condition="H/V", seed=1, time_limit=4.0)
    screen = ParticipantScreen(
        screen_scene(setup.course), input="mouse", substitute="pull", script=[FORWARD]
    )
    screen.open()
    try:
        assert screen.driver == "x11"
        lab = simulated_lab(setup, person_seat(screen, "pull"), wall_clock=True)
        screen.begin()
        f0, t0 = screen.frames(), time.perf_counter()
        result = run_trial(setup, lab=lab)
        wall = time.perf_counter() - t0
        frames = screen.frames() - f0
        shot = tmp_path / "x11.png"
        screen.screenshot(str(shot))
    finally:
        screen.close()
    assert result.outcome == "timeout"
    assert math.isclose(wall, result.time, rel_tol=0.1)  # the loop kept its rate meanwhile
    assert 27 <= frames / wall <= 31
    img = pygame.image.load(str(shot))
    lay = layout(Camera(), True)
    assert img.get_size() == lay.size
    robot = _mask(img, lay.view, ROBOT)
    assert robot[lay.view.height // 2, lay.view.width // 2]
    assert _mask(img, lay.cue, CUE_LINE, tol=30).sum() > 50
    assert _mask(img, lay.cue, CUE_POINT, tol=10).sum() > 20
    assert float(np.max(result.signals["yh"])) > 0.015  # the scripted mouse drove


def test_without_a_display_the_window_refuses_to_open() -> None:
    # Without a display and without SDL's dummy driver, the window refuses to open (one line)
    # rather than draw where nobody sees it.
    hidden = ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER", "XDG_RUNTIME_DIR")
    env = {k: v for k, v in os.environ.items() if k not in hidden}
    code = (
        "from devices.screen.station import ParticipantScreen, ScreenError\n"
        "from study.course import default_course\n"
        "from study.lab import screen_scene\n"
        "if __name__ == '__main__':\n"
        "    s = ParticipantScreen(screen_scene(default_course()))\n"
        "    try:\n"
        "        s.open()\n"
        "    except ScreenError as e:\n"
        "        print(e)\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60
    )
    assert "no display to show the window on" in r.stdout, r.stderr
    assert "XDG_RUNTIME_DIR" not in r.stderr  # SDL's own complaint, before it gave up: gone
