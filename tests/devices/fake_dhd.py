"""A stand-in for ``forcedimension_core.dhd`` with the few calls the Omega 3 driver uses: the
handle moves along a known path (in the SDK's frame: x towards the operator, y to the right),
every force set is kept, and at ``close`` the record is written to ``$FAKE_DHD_LOG`` (JSON)."""

from __future__ import annotations

import builtins
import json
import math
import os
import time
from typing import Any

_t0 = 0.0
_forces: list[tuple[float, float, float, float]] = []
_reads = 0


def open() -> int:
    global _t0
    if os.environ.get("FAKE_DHD_NODEVICE"):
        return -1
    _t0 = time.perf_counter()
    return 0


def errorGetLastStr() -> str:
    return "no device" if os.environ.get("FAKE_DHD_NODEVICE") else "ok"


def getSystemName() -> str:
    return "fake omega.3"


def path(t: float) -> tuple[float, float]:
    """The handle's (x, y) in the SDK's frame at t s after open: 20 mm towards the operator's
    body is x = -0.02 (yh = +0.02), and a 1 Hz sway of 10 mm to the right and left."""
    return -0.02, -0.01 * math.sin(2 * math.pi * t)


def getPosition(out: list[float]) -> int:
    global _reads
    _reads += 1
    x, y = path(time.perf_counter() - _t0)
    out[0], out[1], out[2] = x, y, 0.0
    return 0


def setForce(f: Any) -> int:
    _forces.append((time.perf_counter() - _t0, float(f[0]), float(f[1]), float(f[2])))
    if len(_forces) > 20000:
        del _forces[:10000]
    return 0


def close() -> int:
    log = os.environ.get("FAKE_DHD_LOG")
    if log:
        with builtins.open(log, "w") as fh:
            json.dump({"reads": _reads, "forces": _forces[-5000:]}, fh)
    return 0
