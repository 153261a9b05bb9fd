"""The real rig's stand-ins working together, for tests: two emulated Unos (the real firmware
under simavr, in real time) whose PWM moves two unicycles on a floor, and a Vicon Tracker that
films them, sending their poses as Tracker's UDP object stream. The loop the rig closes is the
real one: host driver -> radio frames -> firmware -> PWM -> motion -> VICON datagrams -> pose
estimator -> controller.

All of it runs in a process of its own, as the lab's robots and Tracker's machine do: in the
test's process the trial loop (which spins to keep its deadlines) would starve it of Python's
lock."""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import socket
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from devices.robot_link import NEUTRAL
from devices.robot_model import DriveGeometry
from devices.vicon import pack

MARKERS = 0.12  #: m, the markers' height on the robots (an object at the origin is not "zero")
#: The firmware's duty: 128 + 102 level / 1000 (10 % to 90 % of the PWM cycle)
DUTY_SPAN = 102
# shared slots
Q = 0  #: x1 y1 phi1 x2 y2 phi2
FILMING = 6  #: 1: Tracker sends
OCCLUDED = 7  #: 7, 8: robot 1, robot 2 hidden
DUTY = 9  #: 9, 10: robot 1 (left, right); 11, 12: robot 2
FRAMES = 13
STOP = 14
LONGEST = 15  #: s, the longest gap between two frames sent (the stand-in's own lateness)
CARRY = 16  #: s: both robots standing this long are carried back to the start (0: never)
CARRIED = 17  #: times they were carried back
START = 18  #: 18-23, the start pose
SIZE = 24


def wheel_speed(compare: int, limit: float) -> float:
    """The wheel speed (rad/s) a motor amplifier gives for a PWM compare value."""
    return (compare - NEUTRAL) / DUTY_SPAN * limit


def _floor(
    arr: Any,
    conn: Any,
    built: tuple[Path, Path],
    geometry: tuple[float, float, float],
    port: int,
    names: tuple[str, str],
    rate_hz: int,
) -> None:
    from tests.devices.avr import Robot

    robots = [Robot(built, realtime=True), Robot(built, realtime=True)]
    conn.send([r.pty for r in robots])
    g = DriveGeometry(*geometry)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    parent = os.getppid()
    period = 1.0 / rate_hz
    start = last = time.perf_counter()
    frame = 0
    last_sent = start
    standing_since = start
    try:
        while arr[STOP] == 0.0 and os.getppid() == parent:
            time.sleep(max(0.0, start + (frame + 1) * period - time.perf_counter()))
            now = time.perf_counter()
            dt, last = now - last, now
            for k, robot in enumerate(robots):
                a, b = robot.duty()
                arr[DUTY + 2 * k], arr[DUTY + 2 * k + 1] = a, b
                lim = g.wheel_speed_limit
                v, w = g.body_speeds(wheel_speed(a, lim), wheel_speed(b, lim))
                x, y, phi = arr[3 * k], arr[3 * k + 1], arr[3 * k + 2]
                mid = phi + 0.5 * w * dt
                arr[3 * k] = x + v * dt * math.cos(mid)
                arr[3 * k + 1] = y + v * dt * math.sin(mid)
                arr[3 * k + 2] = phi + w * dt
            if any(robot.duty() != (NEUTRAL, NEUTRAL) for robot in robots):
                standing_since = now
            elif arr[CARRY] > 0 and now - standing_since > arr[CARRY]:
                home = [arr[START + k] for k in range(6)]
                if any(abs(arr[Q + k] - home[k]) > 1e-9 for k in range(6)):
                    for k in range(6):  # the experimenter puts them back for the next trial
                        arr[Q + k] = home[k]
                    arr[CARRIED] += 1
            # Tracker's cameras run on their own clock: the frame number is the time's (a late
            # send skips numbers, as a datagram lost would)
            frame = max(frame + 1, int((now - start) * rate_hz))
            if arr[FILMING] == 0.0:
                continue
            poses = {  # Tracker's yaw is wrapped to (-pi, pi]
                name: None
                if arr[OCCLUDED + k] != 0.0
                else (arr[3 * k], arr[3 * k + 1], math.remainder(arr[3 * k + 2], 2 * math.pi))
                for k, name in enumerate(names)
            }
            sock.sendto(pack(frame, poses, MARKERS), ("127.0.0.1", port))
            arr[FRAMES] += 1
            sent = time.perf_counter()
            if arr[FRAMES] > 1:
                arr[LONGEST] = max(arr[LONGEST], sent - last_sent)
            last_sent = sent
    finally:
        sock.close()
        for r in robots:
            r.kill()


class Floor:
    """Both emulated robots and the Tracker that films them at ``rate_hz``, sending to ``port``
    (``ptys``: the robots' serial ports, robot 1 then robot 2)."""

    def __init__(
        self,
        built: tuple[Path, Path],
        geometry: DriveGeometry,
        start: Sequence[float],
        port: int,
        names: tuple[str, str] = ("robot1", "robot2"),
        rate_hz: int = 240,
        carry_back_s: float = 0.0,
    ) -> None:
        """``carry_back_s``: once both robots have stood still this long away from ``start``,
        they are put back on it (the experimenter between trials; 0: never)."""
        ctx = mp.get_context("spawn")
        self.arr: Any = ctx.Array("d", SIZE, lock=False)
        for k, v in enumerate(start):
            self.arr[Q + k] = self.arr[START + k] = float(v)
        self.arr[CARRY] = carry_back_s
        for k in range(4):
            self.arr[DUTY + k] = NEUTRAL
        self.arr[FILMING] = 1.0
        ours, theirs = ctx.Pipe()
        geo = (geometry.wheel_radius, geometry.track, geometry.wheel_speed_limit)
        self.proc: Any = ctx.Process(
            target=_floor, args=(self.arr, theirs, built, geo, port, names, rate_hz), daemon=True
        )
        self.proc.start()
        assert ours.poll(30), "the floor's robots did not start"
        self.ptys: list[str] = ours.recv()

    def pose(self) -> list[float]:
        return [self.arr[Q + k] for k in range(6)]

    def duty(self, robot: int) -> tuple[int, int]:
        """Robot ``robot``'s (1 or 2) PWM compare values now (left, right)."""
        k = DUTY + 2 * (robot - 1)
        return int(self.arr[k]), int(self.arr[k + 1])

    def film(self, on: bool) -> None:
        """Tracker sends (True) or has gone quiet (False)."""
        self.arr[FILMING] = 1.0 if on else 0.0

    def occlude(self, robot: int) -> None:
        self.arr[OCCLUDED + robot - 1] = 1.0

    def longest_gap(self) -> float:
        """s, the longest time between two frames sent so far."""
        return float(self.arr[LONGEST])

    def carried(self) -> int:
        """Times the robots were carried back to the start."""
        return int(self.arr[CARRIED])

    def frames(self) -> int:
        return int(self.arr[FRAMES])

    def close(self) -> None:
        self.arr[STOP] = 1.0
        self.proc.join(5)
        if self.proc.is_alive():
            self.proc.kill()
