"""The Omega 3 driver's own process, its rate and its hand-over, with a stand-in for the SDK
(tests/devices/fake_dhd.py) that implements the few calls the driver uses."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pytest

from devices.interfaces import MasterDevice
from devices.omega import HOLD_STIFFNESS, MasterError, OmegaMaster

FAKE = "tests.devices.fake_dhd"


def test_a_missing_sdk_or_device_is_one_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(MasterError, match="Force Dimension bindings are missing"):
        OmegaMaster(sdk="no_such_sdk_module")
    monkeypatch.setenv("FAKE_DHD_NODEVICE", "1")
    with pytest.raises(MasterError, match="no Omega 3 found"):
        OmegaMaster(sdk=FAKE)


def test_the_device_process_hands_over_position_and_force(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = tmp_path / "dhd.json"
    monkeypatch.setenv("FAKE_DHD_LOG", str(log))
    omega = OmegaMaster(sdk=FAKE)
    try:
        assert isinstance(omega, MasterDevice)
        assert omega.name == "fake omega.3"
        time.sleep(0.3)  # held by the centring spring: no trial runs
        omega.hold(False)
        omega.apply_force(0, 1.0, 2.0)  # master space: 1 N to the left, 2 N away
        t0, s0 = time.perf_counter(), omega.steps()
        samples: list[tuple[float, float]] = []
        while time.perf_counter() - t0 < 1.0:
            samples.append(omega.read(len(samples) + 1))  # each read a new instant of the loop
            time.sleep(0.01)
        rate = (omega.steps() - s0) / (time.perf_counter() - t0)
        assert omega.fault() is None
    finally:
        omega.close()
    # the handle: yh = -x = 0.02 m, xh = -y = the 10 mm sway
    assert all(math.isclose(yh, 0.02) for _, yh in samples)
    assert max(xh for xh, _ in samples) > 0.009
    assert min(xh for xh, _ in samples) < -0.009
    # measured here, asserted loosely (a shared VM): the loop runs at about 1 kHz
    assert rate > 300, rate
    record = json.loads(log.read_text())
    forces = record["forces"]
    # the force in the SDK's frame is (-fy, -fx): (-2, -1) once handed over, zero at the close
    assert [-2.0, -1.0, 0.0] in [f[1:] for f in forces]
    assert forces[-1][1:] == [0.0, 0.0, 0.0]
    # before the hand-over the centring spring held the handle: master force -k (xh, yh), so
    # the SDK's force (-fy, -fx) = (k yh, k xh) = (0.4 N, k xh(t)) with the fake's path
    early = [f for f in forces if 0.05 < f[0] < 0.25]
    assert early
    for t, fx_sdk, fy_sdk, _ in early:
        assert math.isclose(fx_sdk, HOLD_STIFFNESS * 0.02, rel_tol=1e-12)
        xh = 0.01 * math.sin(2 * math.pi * t)  # -y of the fake's path
        assert (
            abs(fy_sdk - HOLD_STIFFNESS * xh) < HOLD_STIFFNESS * 0.01 * 2 * math.pi * 0.02
        )  # 20 ms of sway


def test_each_shared_array_has_one_writer_so_reads_never_spin() -> None:
    """The loop writes forces at 1 kHz while the device's process writes the handle at 1 kHz:
    with one seqlock for both, increments of its sequence number were lost, it was left odd and
    every read spun through all its retries (0.7 ms per read in a trial)."""
    from devices.screen import shared as sh

    omega = OmegaMaster(sdk=FAKE)
    try:
        omega.hold(False)
        writes = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 0.5:
            omega.apply_force(0, 0.5, -0.5)
            writes += 1
        assert omega._cmd[sh.SEQ] == 2 * (writes + 1)  # every write counted (and the hold)
        reads = []
        for k in range(2000):
            r0 = time.perf_counter()
            omega.read(k + 1)  # a new instant each time: a real read of the shared memory
            reads.append(time.perf_counter() - r0)
        reads.sort()
        assert reads[len(reads) // 2] < 50e-6  # a read is a few memory accesses, not 1000 retries
    finally:
        omega.close()
