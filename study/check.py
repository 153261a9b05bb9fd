"""The preflight of a rig (``study check``): open every device of the rig, see it work, stop the
robots, and say in one line per device what was found.

On the simulated lab the devices are the simulated ones, run for one second of their own time
through the same interfaces the trial loop uses; a person's rig also opens the participant's
window. The hardware rig's check comes with its rig file (docs/hardware.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from devices.interfaces import PoseFrame
from study.course import default_course
from study.lab import (
    Lab,
    OperatorFactory,
    person_seat,
    screen_scene,
    simulated_lab,
    synthetic_operator,
)
from study.rig import Rig
from study.trial import TrialSetup


@dataclass(frozen=True)
class Finding:
    """What the check found of one device."""

    device: str
    ok: bool
    detail: str


def check_rig(rig: Rig) -> list[Finding]:
    """Open and exercise the rig's devices; a finding per device (the robots are stopped)."""
    setup = TrialSetup(condition="H/V", seed=1, profile=rig.profile, time_limit=2.0)
    found: list[Finding] = []
    seat: OperatorFactory = synthetic_operator
    screen = None
    if rig.person:
        from devices.screen.station import ParticipantScreen, ScreenError

        scene = screen_scene(default_course(), rig.profile)
        screen = ParticipantScreen(scene, input=str(rig.input))
        t0 = time.perf_counter()
        try:
            screen.open()
        except ScreenError as exc:
            return [Finding("screen", False, str(exc))]
        up = time.perf_counter() - t0
        screen.begin()
        f0 = screen.frames()
        time.sleep(0.5)
        fps = (screen.frames() - f0) / 0.5
        detail = f"participant's window up in {up:.2f} s (SDL {screen.driver}), {fps:.0f} frames/s"
        found.append(Finding("screen", fps > 10, f"{detail}, input {rig.input}"))
        seat = person_seat(screen)
    try:
        found += _exercise(simulated_lab(setup, seat), rig)
    finally:
        if screen is not None:
            screen.close()
    return found


def _exercise(lab: Lab, rig: Rig) -> list[Finding]:
    """One second of the simulated devices' own time through the loop's interfaces: frames in,
    a command out, then a stop, and the robots seen standing."""
    frames = [0, 0]  # all, valid

    def count(f: PoseFrame) -> None:
        frames[0] += 1
        frames[1] += f.valid

    tasks = lab.tasks(None)
    lab.drive.send(0, (0.1, 0.0, 0.1, 0.0))
    step_ns = 1_000_000  # the simulated lab's tasks run on multiples of 1 ms at most
    for k in range(1100):
        now = k * step_ns
        for task in tasks:
            period = round(1e9 / task.hz)
            if now % period < step_ns:
                task.task(now)
        lab.mocap.drain_into(now, count)
        if k == 500:
            lab.drive.stop(now)
        if k == 1000:
            before = list(lab.pose())
    still = math.dist(before[:2], list(lab.pose())[:2]) < 1e-6 and lab.drive.fault() is None
    xh, yh = lab.master.read(0)
    view = lab.camera.frame(0)
    fov = math.degrees(lab.camera.horizontal_fov)
    who = "the person's input" if rig.person else "simulated Omega 3"
    rate = frames[0] / 2 / 1.1
    return [
        Finding(
            "mocap",
            rate > 0.9 * lab.mocap.rate_hz,
            f"simulated, {rate:.0f} frames/s per robot ({frames[1]} of {frames[0]} valid)",
        ),
        Finding(
            "robots", still, f"simulated, driven then stopped: {'standing' if still else 'moving'}"
        ),
        Finding(
            "master",
            math.isfinite(xh) and math.isfinite(yh),
            f"{who}, handle at ({1000 * xh:.1f}, {1000 * yh:.1f}) mm, "
            f"force limit {lab.master.force_limit:g} N",
        ),
        Finding(
            "camera",
            view is not None,
            f"simulated, {lab.camera.rate_hz} Hz, {fov:.1f} degrees across",
        ),
    ]
