"""VICON through the Tracker UDP object stream: a sender on loopback replays a recorded trial's
poses in the stream's byte format, with dropped, reordered and duplicated datagrams, into the
driver and the same pose estimator the simulated lab uses."""

from __future__ import annotations

import math
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from devices.interfaces import MotionCapture, PoseFrame
from devices.pose import PoseEstimator
from devices.vicon import HEADER, OBJECT, ViconError, ViconTracker, pack, parse
from study.logread import read_log
from study.record import record_trial
from study.trial import TrialSetup

NAMES = ("robot1", "robot2")


@given(
    st.integers(0, 2**32 - 1),
    st.floats(-20.0, 20.0),
    st.floats(-20.0, 20.0),
    st.floats(-math.pi, math.pi),
)
def test_a_datagram_reads_back_in_metres_and_radians(
    frame: int, x: float, y: float, yaw: float
) -> None:
    got = parse(pack(frame, {"robot1": (x, y, yaw), "robot2": None}))
    assert got is not None
    number, objects = got
    assert number == frame
    pose = objects["robot1"]
    if (x, y, yaw) == (0.0, 0.0, 0.0):
        assert pose is None  # exactly zero is how Tracker marks an occluded object
    else:
        assert pose is not None
        assert math.isclose(pose[0], x, rel_tol=1e-12, abs_tol=1e-15)
        assert math.isclose(pose[1], y, rel_tol=1e-12, abs_tol=1e-15)
        assert pose[2] == yaw
    assert objects["robot2"] is None  # occluded: a dropout, never the origin


def test_the_byte_layout_is_trackers() -> None:
    data = pack(7, {"a": (0.001, 0.002, 0.5)})
    assert len(data) == 4 + 1 + 1 + 2 + 24 + 6 * 8
    assert data[:5] == (7).to_bytes(4, "little") + bytes([1])
    assert data[5] == 0  # ItemID: object
    assert int.from_bytes(data[6:8], "little") == OBJECT.size == 72
    assert data[8:9] == b"a"
    assert np.frombuffer(data[32:80], "<f8").tolist() == [1.0, 2.0, 0.0, 0.0, 0.0, 0.5]
    assert parse(data[:20]) is None  # cut short


def test_a_replayed_trial_through_loopback_with_losses(tmp_path: Path) -> None:
    # the poses of a recorded trial: /sim/truth, 100 Hz, interpolated at Tracker's 240 Hz
    log = tmp_path / "trial.mcap"
    record_trial(TrialSetup(condition="H/V", seed=2, time_limit=4.0), log)
    truth = read_log(log, ["/sim/truth"]).signal("/sim/truth")
    t = truth.t_ns.astype(float) * 1e-9
    frames = np.arange(0, int(t[-1] * 240))
    names = ("x1", "y1", "phi1", "x2", "y2", "phi2")  # (yaw unwrapped: interpolates)
    q = np.column_stack([np.interp(frames / 240.0, t, truth[f]) for f in names])
    rng = np.random.default_rng(4)
    datagrams = []
    for k, row in zip(frames.tolist(), q.tolist(), strict=True):
        r2 = None if 300 <= k < 312 else (row[3], row[4], row[5])  # robot 2 occluded 50 ms
        datagrams.append((k, pack(1000 + k, {"robot1": (row[0], row[1], row[2]), "robot2": r2})))
    sent: list[bytes] = []
    for _, d in datagrams:
        u = rng.random()
        if u < 0.03:
            continue  # dropped
        sent.append(d)
        if u > 0.97:
            sent.append(d)  # duplicated
    for i in range(0, len(sent) - 1, 37):  # some pairs swapped: reordered
        sent[i], sent[i + 1] = sent[i + 1], sent[i]

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    clock = [0]  # the host's clock, ns: here the loop is never late, so it is the loop's now
    vicon = ViconTracker(NAMES, sock=rx, clock=lambda: clock[0])
    assert isinstance(vicon, MotionCapture)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    est = PoseEstimator()
    seen: list[PoseFrame] = []

    def sink(f: PoseFrame) -> None:
        seen.append(f)
        est.update(f)

    worst = 0.0
    newest = 0  # the newest frame sent: the loop's clock is 2 ms past its capture (in time)
    for i, d in enumerate(sent):
        tx.sendto(d, rx.getsockname())
        newest = max(newest, HEADER.unpack_from(d)[0] - 1000)
        if i % 4 == 3:  # the loop drains at its own pace
            time.sleep(0.0002)
            clock[0] = round(newest * 1e9 / 240) + 2_000_000
            vicon.drain_into(clock[0], sink)
            if est.ready() and seen:
                last = seen[-1]
                offset = vicon._offsets[0][1]
                k = round((last.t_ns - offset) * 240 / 1e9) - 1000
                if 0 <= k < len(q) and last.robot == 2 and not 300 <= k < 330:
                    e = est.configuration(last.t_ns)
                    worst = max(worst, math.hypot(e[3] - q[k][3], e[4] - q[k][4]))
    time.sleep(0.01)
    clock[0] = round(newest * 1e9 / 240) + 2_000_000
    vicon.drain_into(clock[0], sink)
    tx.close()
    vicon.close()
    # every frame number at most once, oldest first, at exact 240 Hz spacing from its number
    times = [f.t_ns for f in seen if f.robot == 1]
    assert times == sorted(times)
    assert len(set(times)) == len(times)
    t0 = times[0]  # (each time is rounded to the ns on its own: 1 ns apart at most)
    assert all(abs(tn - t0 - round((tn - t0) * 240 / 1e9) * 1e9 / 240) <= 1 for tn in times)
    assert vicon.dropped_late > 0  # the duplicates and the late halves of swapped pairs
    # the occlusion came through as dropouts, never as a pose at the origin
    camera_robot = [f for f in seen if f.robot == 2]
    assert any(not f.valid for f in camera_robot)
    assert all(f.valid == math.isfinite(f.x) for f in camera_robot)
    assert not any(f.valid and f.x == 0.0 and f.y == 0.0 for f in camera_robot)
    assert worst < 0.003  # the estimator follows the replayed truth within 3 mm


@pytest.mark.parametrize(("true_rate", "lag_ms"), [(242.4, 1000 / 240), (237.6, 15.0)])
def test_no_frame_is_timed_after_it_arrived_and_a_restart_starts_afresh(
    true_rate: float, lag_ms: float
) -> None:
    """Tracker's clock 1 % fast or slow: frame n arrives at n / true_rate s, not n / 240; the
    times follow it (within one frame, or the 1 % drift of the one-second window)."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    clock = [0]
    vicon = ViconTracker(NAMES, sock=rx, clock=lambda: clock[0])
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    seen: list[tuple[int, int]] = []  # (frame time, arrival time)
    pose = (0.5, 0.25, 0.1)
    try:
        for n in range(500):
            tx.sendto(pack(n, {"robot1": pose, "robot2": pose}), rx.getsockname())
            now = clock[0] = round(n * 1e9 / true_rate)
            time.sleep(0.0001)
            for f in vicon.poll(now):
                seen.append((f.t_ns, now))
        assert len(seen) == 1000
        assert all(t <= arrived for t, arrived in seen)
        assert max(arrived - t for t, arrived in seen) < lag_ms * 1e6  # followed, no drift
        # frames sent between trials are dropped; the next trial's clock starts at its arrival
        for n in range(500, 510):
            tx.sendto(pack(n, {"robot1": pose, "robot2": pose}), rx.getsockname())
        time.sleep(0.01)
        assert vicon.restart() == 10
        tx.sendto(pack(600, {"robot1": pose, "robot2": pose}), rx.getsockname())
        time.sleep(0.01)
        clock[0] = 10**10 + 5_000_000  # the next trial starts 10 s later on the host's clock
        fresh = vicon.poll(5_000_000)
        assert [f.t_ns for f in fresh] == [5_000_000, 5_000_000]
    finally:
        tx.close()
        vicon.close()


def test_a_late_loop_does_not_make_the_frames_late() -> None:
    """The loop's now is its schedule's time; while it lags the clock (a stall), frames are
    still timed by when they came, so after the stall they are not a stall's length old."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    clock = [0]
    vicon = ViconTracker(NAMES, sock=rx, clock=lambda: clock[0])
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pose = (0.5, 0.25, 0.1)
    last: list[int] = []
    try:
        for n in range(480):  # 2 s of frames, drained each 2 ms of the loop's schedule
            tx.sendto(pack(n, {"robot1": pose, "robot2": pose}), rx.getsockname())
            t = round(n * 1e9 / 240)
            clock[0] = t
            lag = 250_000_000 if 300 <= n < 420 else 0  # the loop 250 ms behind, 0.25 s ago
            time.sleep(0.0001)
            for f in vicon.poll(t - lag):
                last.append(f.t_ns)
        # at the end the loop has caught up: the newest frame is this instant's
        assert clock[0] - last[-1] < 1e9 / 240
    finally:
        tx.close()
        vicon.close()


def test_a_port_in_use_is_one_clear_error() -> None:
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    port = busy.getsockname()[1]
    try:
        with pytest.raises(ViconError, match=f"cannot receive on 127.0.0.1:{port}"):
            ViconTracker(NAMES, host="127.0.0.1", port=port)
    finally:
        busy.close()
