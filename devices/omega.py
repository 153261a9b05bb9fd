"""The Force Dimension Omega 3 as the master device, in a process of its own.

The seed uses the Omega 3's horizontal plane: the handle's position commands the camera robot
(eq 15) and the haptic cue (eq 24) is displayed as a force at 1 kHz. The device is driven through
the ``forcedimension-core`` bindings (``pip install 'teleop-study[omega]'``; they need Force
Dimension's SDK at run time) by a 1 kHz loop in a child process, so nothing in the trial loop's
process (the log's compression, the garbage collector, the GIL) can stall it. The two sides share
two small seqlocked arrays, each with one writer (as the participant's screen does): the child
writes the handle's position into one, the loop the force it wants into the other. (A seqlock
with two writers loses increments of its sequence number and can be left odd for ever: every
read then spins through all its retries.) While no trial runs the child holds the handle
with a gentle spring towards the centre.

Axes: the SDK's base frame has x towards the operator, y to the operator's right and z up; the
seed's master space has +xh to the participant's left and +yh away from them (Figure 6), so
xh = -y and yh = -x. Forces map back the same way.
"""

from __future__ import annotations

import importlib
import math
import multiprocessing as mp
import os
import signal
import time
from typing import Any

from devices.screen import shared as sh

# the device's array (the child writes; SEQ = 0)
XH, YH = 1, 2  #: m, the handle
STEPS = 3  #: 1 kHz steps done
DEVICE_SIZE = 4
# the command array (the loop writes; SEQ = 0)
FX, FY = 1, 2  #: N, the force wanted in master space
HOLD = 3  #: 1: no trial runs, the child holds the handle with the centring spring
COMMAND_SIZE = 4

RATE_HZ = 1000
HOLD_STIFFNESS = 20.0  #: N/m, the gentle spring between trials (chosen)
FORCE_LIMIT = 12.0  #: N, the Omega 3's continuous force


class MasterError(RuntimeError):
    """The master device cannot be used (SDK or device missing)."""


def _device_loop(dev: Any, cmd: Any, conn: Any, sdk_name: str) -> None:
    """The child: open the device, then at 1 kHz read the handle and apply the force."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the session handles Ctrl-C and stops us
    try:
        dhd = importlib.import_module(sdk_name)
    except ImportError as exc:
        conn.send(("error", f"the Force Dimension bindings are missing ({exc}); "
                            "pip install 'teleop-study[omega]' and the vendor's SDK"))  # fmt: skip
        return
    if dhd.open() < 0:
        conn.send(("error", f"no Omega 3 found ({dhd.errorGetLastStr()})"))
        return
    conn.send(("ready", str(dhd.getSystemName() or "omega")))
    parent = os.getppid()
    pos = [0.0, 0.0, 0.0]
    period = 1.0 / RATE_HZ
    next_t = time.perf_counter()
    steps = 0
    try:
        while True:
            if dhd.getPosition(out=pos) < 0:
                conn.send(("error", f"the Omega 3 stopped answering ({dhd.errorGetLastStr()})"))
                return
            xh, yh = -pos[1], -pos[0]
            fx, fy, hold = sh.read(cmd, (FX, FY, HOLD))
            if hold == 1.0:
                fx, fy = -HOLD_STIFFNESS * xh, -HOLD_STIFFNESS * yh
            n = math.hypot(fx, fy)
            if n > FORCE_LIMIT:
                fx, fy = fx * FORCE_LIMIT / n, fy * FORCE_LIMIT / n
            dhd.setForce([-fy, -fx, 0.0])  # back to the SDK's frame
            steps += 1
            sh.write(dev, {XH: xh, YH: yh, STEPS: float(steps)})
            if steps % 500 == 0 and (os.getppid() != parent or conn.poll()):
                return  # the session is gone, or told us to stop
            next_t += period
            wait = next_t - time.perf_counter()
            if wait > 0.0002:
                time.sleep(wait - 0.0002)
            while time.perf_counter() < next_t:
                pass
            if next_t < time.perf_counter() - 0.05:
                next_t = time.perf_counter()  # a stall: do not try to catch up
    finally:
        dhd.setForce([0.0, 0.0, 0.0])
        dhd.close()


class OmegaMaster:
    """MasterDevice: the Omega 3's horizontal plane, from its own 1 kHz process."""

    force_limit = FORCE_LIMIT

    def __init__(self, sdk: str = "forcedimension_core.dhd", timeout_s: float = 10.0) -> None:
        ctx = mp.get_context("spawn")
        self._dev: Any = ctx.Array("d", DEVICE_SIZE, lock=False)
        self._cmd: Any = ctx.Array("d", COMMAND_SIZE, lock=False)
        self._cmd[HOLD] = 1.0
        ours, theirs = ctx.Pipe()
        self._conn = ours
        self._proc: Any = ctx.Process(
            target=_device_loop, args=(self._dev, self._cmd, theirs, sdk), daemon=True
        )
        self._proc.start()
        self._f = (0.0, 0.0)
        self._held = (-1, 0.0, 0.0)
        if not ours.poll(timeout_s):
            self.close()
            raise MasterError(f"the Omega 3's process did not start within {timeout_s:g} s")
        msg = ours.recv()
        if msg[0] != "ready":
            self.close()
            raise MasterError(str(msg[1]))
        self.name = str(msg[1])

    def read(self, now_ns: int) -> tuple[float, float]:
        """The handle, sampled once per instant of the loop (every task of an instant sees the
        same position, so the master channel and the controller agree in the log)."""
        t, xh, yh = self._held
        if t != now_ns:
            xh, yh = sh.read(self._dev, (XH, YH))
            self._held = (now_ns, xh, yh)
        return xh, yh

    def apply_force(self, now_ns: int, fx: float, fy: float) -> None:
        n = math.hypot(fx, fy)
        if n > FORCE_LIMIT:
            fx, fy = fx * FORCE_LIMIT / n, fy * FORCE_LIMIT / n
        self._f = (fx, fy)
        sh.write(self._cmd, {FX: fx, FY: fy})

    def force(self) -> tuple[float, float]:
        return self._f

    def hold(self, on: bool) -> None:
        """Between trials (True) the handle is held by the centring spring; during one, the
        loop's force alone."""
        sh.write(self._cmd, {HOLD: 1.0 if on else 0.0, FX: 0.0, FY: 0.0})

    def steps(self) -> int:
        """1 kHz steps the device's process has done."""
        return int(self._dev[STEPS])

    def fault(self) -> str | None:
        """Why the device is gone, else None."""
        if self._conn.poll():
            msg = self._conn.recv()
            if msg[0] == "error":
                return str(msg[1])
        if not self._proc.is_alive():
            return f"the Omega 3's process stopped (exit code {self._proc.exitcode})"
        return None

    def close(self) -> None:
        if self._proc.is_alive():
            self._conn.send(("stop",))
            self._proc.join(2.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(1.0)
        self._conn.close()
