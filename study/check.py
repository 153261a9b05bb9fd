"""The preflight of a rig (``study check``): open every device of the rig, see it work, stop the
robots, and say in one line per device what was found.

On the simulated lab the devices are the simulated ones, run for one second of their own time
through the same interfaces the trial loop uses; a person's rig also opens the participant's
window. On the real rig (``kind = "hardware"``) every device is opened and exercised for a
second: VICON's frame rate and what it sees, each robot link's rate and round trip while the
robots are commanded to stand still, the camera's rate and picture age (shown in the window),
the Omega 3's rate (docs/hardware.md); ``study run`` runs the same check before a hardware
session's first trial.
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from devices.interfaces import PoseFrame
from study.course import default_course
from study.lab import (
    Lab,
    person_seat,
    screen_scene,
    simulated_lab,
    synthetic_operator,
)
from study.rig import Rig
from study.trial import TrialSetup

if TYPE_CHECKING:
    from devices.screen.station import ParticipantScreen
    from study.hardware import Devices


@dataclass(frozen=True)
class Finding:
    """What the check found of one device."""

    device: str
    ok: bool
    detail: str


def check_rig(rig: Rig) -> list[Finding]:
    """Open and exercise the rig's devices; a finding per device (the robots are stopped)."""
    found: list[Finding] = []
    screen = None
    if rig.person:
        from devices.screen.station import ScreenError

        screen = _screen(rig)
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
    try:
        if rig.hardware is not None:
            from study.hardware import Devices, HardwareError

            try:
                devices = Devices(
                    rig.hardware,
                    picture_size=screen.picture_size if screen is not None else (640, 480),
                    omega_sdk=rig.omega_sdk if rig.omega else None,
                )
            except HardwareError:
                # not all of them open: each alone, so that every one that fails is named
                size = screen.picture_size if screen is not None else (640, 480)
                return [*found, *_open_each(rig, size)]
            try:
                found += check_devices(devices, screen=screen)
            finally:
                devices.close()
        else:
            found += _check_simulated(rig, screen)
    finally:
        if screen is not None:
            screen.close()
    return found


def _open_each(rig: Rig, picture_size: tuple[int, int]) -> list[Finding]:
    """A finding per device of the real rig, each opened alone and closed again at once (when
    they do not all open, none is exercised)."""
    import contextlib

    from study.hardware import OPEN_ERRORS, device_openers

    assert rig.hardware is not None
    found = []
    omega_sdk = rig.omega_sdk if rig.omega else None
    for name, open_device in device_openers(rig.hardware, picture_size, omega_sdk):
        try:
            device = open_device()
        except OPEN_ERRORS as exc:
            found.append(Finding(name, False, str(exc)))
            continue
        with contextlib.suppress(Exception):
            device.close()
        found.append(Finding(name, True, "opens (not exercised: another device does not)"))
    return found


def _screen(rig: Rig) -> ParticipantScreen:
    """The participant's window of a person's rig (camera pictures on the real rig)."""
    from devices.screen.station import ParticipantScreen

    profile = "lab" if rig.hardware is not None else rig.profile
    return ParticipantScreen(
        screen_scene(default_course(), profile),
        input=str(rig.input),
        pictures=rig.hardware is not None,
    )


def _check_simulated(rig: Rig, screen: ParticipantScreen | None) -> list[Finding]:
    """The simulated lab's devices (and a person's master: their input, or the Omega 3)."""
    setup = TrialSetup(condition="H/V", seed=1, profile=rig.profile, time_limit=2.0)
    if screen is None:
        return _exercise(simulated_lab(setup, synthetic_operator), rig)
    omega = None
    if rig.omega:
        from devices.omega import MasterError, OmegaMaster

        try:
            omega = OmegaMaster(rig.omega_sdk)
        except MasterError as exc:
            return [Finding("master", False, str(exc))]
    try:
        return _exercise(simulated_lab(setup, person_seat(screen, master=omega)), rig)
    finally:
        if omega is not None:
            omega.close()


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
    who = "Omega 3" if rig.omega else "the person's input" if rig.person else "simulated Omega 3"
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


def check_devices(
    devices: Devices, seconds: float = 1.0, screen: ParticipantScreen | None = None
) -> list[Finding]:
    """Exercise the real rig's devices for ``seconds``: VICON's frame rate and what it sees, each
    robot link's rate and round trip (commanded to stand still), the camera's rate and the age
    of its pictures (shown on ``screen``, if given), the Omega 3's rate; then the robots are
    stopped."""
    mocap, robots, camera, omega = devices.mocap, devices.robots, devices.camera, devices.omega
    mocap.restart()
    for link in robots.links:
        link.round_trips.clear()
    sent0 = [link.sent for link in robots.links]
    acked0 = [link.acked for link in robots.links]
    frames = [0, 0, 0, 0]  # robot 1 all, valid; robot 2 all, valid
    arrivals: list[int] = []

    def count(f: PoseFrame) -> None:
        k = 2 * (f.robot - 1)
        frames[k] += 1
        frames[k + 1] += f.valid

    cam0 = camera.captured
    steps0 = omega.steps() if omega is not None else 0
    ages: list[float] = []
    t0 = time.monotonic_ns()
    next_send = 0
    while (now := time.monotonic_ns() - t0) < seconds * 1e9:
        before = frames[0]
        mocap.drain_into(now, count)
        if frames[0] > before:
            arrivals.append(now)
        if now >= next_send:  # the controller's 500 Hz, commanding a standstill
            robots.send(now, (0.0, 0.0, 0.0, 0.0))
            next_send += 2_000_000
        shot = camera.latest()
        if shot is not None:
            ages.append((time.monotonic_ns() - shot.t_ns) * 1e-6)
            if screen is not None:
                screen.show_picture(shot.image)
        time.sleep(0.0005)
    elapsed = (time.monotonic_ns() - t0) * 1e-9
    sent1 = [link.sent for link in robots.links]
    stop_seqs = [{(link.seq + k) & 0xFF for k in range(3)} for link in robots.links]
    robots.stop(0)  # three stop frames each: the robots must acknowledge one of them
    stopped = [False, False]
    deadline = time.monotonic() + 0.5
    while not all(stopped) and time.monotonic() < deadline:
        time.sleep(0.005)
        for i, link in enumerate(robots.links):
            link.poll()
            stopped[i] = stopped[i] or link.last_ack_seq in stop_seqs[i]
    found = []
    rate = frames[0] / elapsed
    gaps = [b - a for a, b in itertools.pairwise(arrivals)]
    jitter = max(gaps) * 1e-6 if gaps else math.nan
    names = devices.spec.mocap.objects
    ok = rate > 0.9 * mocap.rate_hz and frames[1] > 0 and frames[3] > 0
    found.append(
        Finding(
            "mocap",
            ok,
            f"vicon, {rate:.0f} frames/s (expected {mocap.rate_hz}); {names[0]} seen in "
            f"{frames[1]} of {frames[0]}, {names[1]} in {frames[3]} of {frames[2]}; "
            f"longest gap {jitter:.1f} ms",
        )
    )
    for i, link in enumerate(robots.links):
        sent, acked = sent1[i] - sent0[i], min(link.acked - acked0[i], sent1[i] - sent0[i])
        rtt = sorted(link.round_trips)
        why = link.fault()
        if rtt:
            median = statistics.median(rtt) * 1e3
            worst = rtt[min(len(rtt) - 1, int(0.99 * len(rtt)))] * 1e3
            latency = f"round trip median {median:.1f} ms, p99 {worst:.1f} ms"
        else:
            latency = "no acknowledgement"
        ok = why is None and sent > 0 and acked >= 0.9 * sent and stopped[i]
        detail = (
            f"{link.port_name}, {sent / elapsed:.0f} frames/s, {acked} of {sent} "
            f"acknowledged, {latency}; "
            + ("stop acknowledged" if stopped[i] else "the stop was not acknowledged")
        )
        found.append(Finding(f"robot {i + 1}", ok, why or detail))
    crate = (camera.captured - cam0) / elapsed
    why = camera.fault()
    age = statistics.median(ages) if ages else math.nan
    found.append(
        Finding(
            "camera",
            why is None and crate > 0.8 * camera.rate_hz,
            why
            or f"{camera.source}, {crate:.0f} frames/s (expected {camera.rate_hz}), "
            f"picture age median {age:.0f} ms",
        )
    )
    if omega is not None:
        srate = (omega.steps() - steps0) / elapsed
        why = omega.fault()
        xh, yh = omega.read(0)
        found.append(
            Finding(
                "master",
                why is None and srate > 0.9 * 1000,
                why
                or f"{omega.name}, {srate:.0f} steps/s (expected 1000), handle at "
                f"({1000 * xh:.1f}, {1000 * yh:.1f}) mm",
            )
        )
    return found
