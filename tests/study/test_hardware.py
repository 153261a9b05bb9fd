"""The real rig's lab on its most real stand-ins: the robots' firmware under simavr (real time)
behind pseudo-terminals, their PWM moving them on a floor that Vicon Tracker's UDP stream films
(tests/devices/floor.py), OpenCV reading a video file as the webcam, the Omega 3 driver's
process on a stand-in SDK, and the participant's window under Xvfb showing the camera's pictures.
The trial loop closes through all of them."""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pygame
import pytest

from devices.robot_model import DriveGeometry
from devices.screen.draw import CUE_LINE, layout
from devices.screen.scene import Camera
from devices.screen.station import ParticipantScreen, PersonOperator
from study.hardware import Devices, HardwareError
from study.lab import Lab, screen_scene, start_pose
from study.logread import read_log
from study.record import record_trial, verify
from study.rig import Rig, load_rig
from study.trial import TrialSetup
from tests.devices.avr import NEUTRAL, build
from tests.devices.floor import Floor
from tests.devices.test_screen import _mask
from tests.devices.test_screen_xvfb import display  # noqa: F401 (a fixture, used by name)
from tests.realtime import MARKS

pytestmark = MARKS  # every test here runs the rig's stand-ins in real time

ROOT = Path(__file__).resolve().parents[2]
GEOMETRY = DriveGeometry(0.035, 0.22, 14.0)
GREY = 90  #: the test video's grey level


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return build(tmp_path_factory.mktemp("firmware"))


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 640x480 MJPG video at 30 frames/s: grey with a white square at the centre."""
    path = tmp_path_factory.mktemp("video") / "fpv.avi"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (640, 480))
    for _ in range(30):
        img = np.full((480, 640, 3), GREY, np.uint8)
        img[200:280, 280:360] = 255
        out.write(img)
    out.release()
    return path


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


class StandIns:
    """Both emulated robots, the floor and Tracker, and the rig file that names them."""

    def __init__(
        self,
        built: tuple[Path, Path],
        video: Path,
        tmp: Path,
        setup: TrialSetup,
        carry_back_s: float = 0.0,
    ) -> None:
        self.port = free_udp_port()
        self.floor = Floor(built, GEOMETRY, start_pose(setup), self.port, carry_back_s=carry_back_s)
        self.rig_path = tmp / "bench.toml"
        self.rig_path.write_text(
            'kind = "hardware"\nparticipant = "person"\ninput = "omega"\n'
            '[master]\nsdk = "tests.devices.fake_dhd"\n'
            f"[robots]\nports = {json.dumps(self.floor.ptys)}\n"
            "wheel_radius = 0.035\ntrack = 0.22\nwheel_speed_limit = 14.0\n"
            "footprint_radius = 0.13\nack_timeout_ms = 300\n"
            f'[mocap]\nhost = "127.0.0.1"\nport = {self.port}\nobjects = ["robot1", "robot2"]\n'
            f'[camera]\nsource = "{video}"\nloop = true\n'
            "[object]\nhalf_length = 0.15\nhalf_width = 0.1\n"
        )
        self.rig: Rig = load_rig(self.rig_path)

    def standing(self) -> bool:
        """Both firmwares' PWM at neutral."""
        return all(self.floor.duty(k) == (NEUTRAL, NEUTRAL) for k in (1, 2))

    def close(self) -> None:
        self.floor.close()


@pytest.fixture
def bench(built: tuple[Path, Path], video: Path, tmp_path: Path) -> Iterator[StandIns]:
    s = StandIns(built, video, tmp_path, TrialSetup(condition="H/V"))
    yield s
    s.close()


def _screen(x_display: str, monkeypatch: pytest.MonkeyPatch) -> ParticipantScreen:
    monkeypatch.setenv("DISPLAY", x_display)
    monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
    return ParticipantScreen(screen_scene(TrialSetup().course), input="omega", pictures=True)


@contextlib.contextmanager
def _on_the_rig(
    bench: StandIns, x_display: str, monkeypatch: pytest.MonkeyPatch
) -> Iterator[tuple[ParticipantScreen, Devices, Lab]]:
    """The participant's window and the rig's devices open, and a trial's lab from them (the
    person at the window, the Omega 3 stand-in as the master); all closed afterwards."""
    screen = _screen(x_display, monkeypatch)
    screen.open()
    assert bench.rig.hardware is not None
    try:
        devices = Devices(
            bench.rig.hardware, picture_size=screen.picture_size, omega_sdk=bench.rig.omega_sdk
        )
        try:
            assert devices.omega is not None
            yield screen, devices, devices.lab(PersonOperator(screen), devices.omega)
        finally:
            devices.close()
    finally:
        screen.close()


def test_a_trial_closes_the_loop_through_every_stand_in(
    bench: StandIns,
    display: str,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
) -> None:
    setup = TrialSetup(condition="H/V", profile="hardware", time_limit=4.0)
    log = tmp_path / "trial.mcap"
    with _on_the_rig(bench, display, monkeypatch) as (screen, devices, lab):
        start = bench.floor.pose()
        devices.begin()
        screen.begin()
        result = record_trial(setup, log, trial_options={"lab": lab})
        shot = tmp_path / "screen.png"
        screen.screenshot(str(shot))
        devices.end()
        time.sleep(0.3)
        after_stop = bench.floor.pose()
        time.sleep(0.3)
        still = bench.floor.pose()
    assert (result.outcome, result.reason) == ("timeout", "over the 4 s limit")
    # the person pushed the handle 20 mm forward: the camera robot drove along the corridor
    course = setup.course
    s0, _ = course.locate(start[3], start[4])
    s1, _ = course.locate(after_stop[3], after_stop[4])
    assert s1 - s0 > 0.1, (start, after_stop)
    # ... and the controller kept robot 1 at L ahead of it (the grasp held)
    eL = math.hypot(after_stop[0] - after_stop[3], after_stop[1] - after_stop[4]) - 0.575
    assert abs(eL) < 0.02, eL
    assert result.metrics.eL_rms < 0.01
    late = read_log(log).signal("/timing")["max_lateness_s"]
    assert late.max() < 0.1  # the loop kept its deadlines throughout
    # the stop reached both firmwares: PWM neutral, the robots stand
    assert bench.standing()
    assert math.dist(after_stop[:2], still[:2]) < 1e-9
    assert math.dist(after_stop[3:5], still[3:5]) < 1e-9

    data = read_log(log)
    frames = data.signal("/mocap/frame")
    assert len(frames) > 0.8 * 240 * 4  # every frame logged as it arrived, both robots in it
    assert np.all(frames["valid1"] == 1.0)
    assert np.all(frames["valid2"] == 1.0)
    assert np.all(np.diff(frames.t_ns) > 0)  # one message per frame
    assert len(data.signal("/sim/truth")) == 0  # the world's poses are VICON's on the real rig
    stamps = [t for t, _ in data.images]
    assert 0.8 * 30 * 4 < len(stamps) <= 30 * 4 + 5
    assert stamps == sorted(stamps)
    assert stamps[0] >= 0
    assert stamps[-1] <= 4.2e9
    picture = cv2.imdecode(np.frombuffer(data.images[-1][1], np.uint8), cv2.IMREAD_COLOR)
    assert picture is not None
    assert abs(float(picture[:100].mean()) - GREY) < 3
    master = data.signal("/master")
    k = setup.controller.command_scale  # /master is in the command space
    assert np.median(master["yh"]) == pytest.approx(k * 0.02, abs=k * 1e-4)  # the stand-in's handle
    assert np.abs(master["fx"]).max() > 0.0  # the haptic cue went to the device
    # the window showed the camera's picture with the visual cue over it
    img = pygame.image.load(str(shot))
    lay = layout(Camera(), False)
    assert img.get_size() == lay.size
    px = pygame.surfarray.array3d(img)
    assert px[100, 50].tolist() == pytest.approx([GREY] * 3, abs=4)  # the video's grey
    assert px[320, 240].min() > 240  # its white square
    assert _mask(img, lay.cue, CUE_LINE, tol=30).sum() > 50


def test_vicon_lost_mid_trial_ends_the_attempt_with_the_reason(
    bench: StandIns,
    display: str,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
) -> None:
    setup = TrialSetup(condition="NH/NV", profile="hardware", time_limit=6.0)
    with _on_the_rig(bench, display, monkeypatch) as (screen, devices, lab):
        devices.begin()
        screen.begin()
        threading.Timer(1.0, bench.floor.film, (False,)).start()
        result = record_trial(setup, tmp_path / "t.mcap", trial_options={"lab": lab})
        devices.end()
    assert result.outcome == "abort"
    assert result.reason.startswith("vicon: no frame for")
    # 250 ms after the last frame (and a monitor step); the last frame came at 1.0 s of wall time,
    # less however long the trial took to start (up to 0.2 s on a loaded machine)
    assert 1.0 <= result.time <= 1.6
    assert bench.standing()


def test_a_robot_vicon_cannot_see_is_refused_before_the_trial(bench: StandIns) -> None:
    bench.floor.occlude(2)
    assert bench.rig.hardware is not None
    devices = Devices(bench.rig.hardware)
    try:
        with pytest.raises(HardwareError, match=r"vicon: robot2 not seen within 0.5 s"):
            devices.begin(timeout_s=0.5)
    finally:
        devices.close()


def test_a_missing_device_is_one_line_and_nothing_stays_open(
    bench: StandIns, tmp_path: Path
) -> None:
    assert bench.rig.hardware is not None
    spec = bench.rig.hardware
    import dataclasses

    bad_camera = dataclasses.replace(
        spec, camera=dataclasses.replace(spec.camera, source=str(tmp_path / "none.avi"))
    )
    with pytest.raises(HardwareError, match=r"^camera .*none.avi: no such device or video file$"):
        Devices(bad_camera)
    # the robots' ports were opened before the camera failed, and released again
    devices = Devices(spec)
    devices.close()
    bad_port = dataclasses.replace(
        spec, robots=dataclasses.replace(spec.robots, ports=(bench.floor.ptys[0], "/dev/nope"))
    )
    with pytest.raises(HardwareError, match=r"^robot port /dev/nope: cannot open"):
        Devices(bad_port)


def test_study_check_on_the_stand_ins(
    bench: StandIns,
    display: str,  # noqa: F811
) -> None:
    env = {**os.environ, "DISPLAY": display, "PYTHONPATH": str(ROOT)}
    env.pop("SDL_VIDEODRIVER", None)
    r = subprocess.run(
        [sys.executable, "-m", "study", "check", "--rig", str(bench.rig_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    for device in ("screen", "mocap", "robot 1", "robot 2", "camera", "master"):
        assert any(line.startswith(f"ok   {device}") for line in lines), r.stdout
    assert "round trip median" in r.stdout
    assert r.stdout.count("stop acknowledged") == 2
    assert f"rig {bench.rig_path.stem}: every device works" in r.stdout
    assert bench.standing()
    # VICON gone: the check fails, naming it
    bench.floor.film(False)
    r = subprocess.run(
        [sys.executable, "-m", "study", "check", "--rig", str(bench.rig_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert r.returncode == 1
    assert "FAIL mocap" in r.stdout
    assert r.stderr.strip().startswith(
        f"error: rig {bench.rig_path.stem}: mocap: vicon, 0 frames/s"
    )


def test_a_whole_session_on_the_stand_ins_through_study_run(
    built: tuple[Path, Path],
    video: Path,
    tmp_path: Path,
    display: str,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``study run --rig`` on the real rig's stand-ins, in a pseudo-terminal: the preflight before
    the first trial, each trial started once VICON sees the robots at the start (the stand-in's
    experimenter carries them back after each run), practice, attempts and forms to the end."""
    from study.subjects import add_subject
    from tests.study.test_forms import Pty, _answer_until, short_protocol
    from tests.study.test_person_session import _forms_to_the_end

    bench = StandIns(built, video, tmp_path, TrialSetup(condition="H/V"), carry_back_s=0.5)
    try:
        data = tmp_path / "data"
        add_subject(data, "A", consent_given=True, form_version="v1")
        monkeypatch.setenv("DISPLAY", display)
        monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
        args = ["--subject", "A", "--data", str(data), "--protocol", str(short_protocol(tmp_path))]
        t = Pty("run", *args, "--rig", str(bench.rig_path))
        t.expect("ok   master", "FAIL", timeout=60)
        _answer_until(t, "attempt 1")
        screen = t.screen  # (the forms start each screen afresh)
        _forms_to_the_end(t)
        code, err = t.finish()
    finally:
        bench.close()
    assert code == 0, err
    assert "rig bench: checking every device" in screen
    for device in ("mocap", "robot 1", "robot 2", "camera", "master"):
        assert f"ok   {device}" in screen
    sdir = data / "A"
    records = sorted(sdir.glob("*/attempt-*.json"))
    ends = [(rec.parent.name, rec.stem, json.loads(rec.read_text())["reason"]) for rec in records]
    assert len(records) == 2, ends  # (an attempt ended by the rig, say a late robot, is redone)
    for rec in records:
        r = json.loads(rec.read_text())
        assert (r["outcome"], r["counts"]) == ("timeout", "measured"), r
        assert (r["rig"], r["input"], r["haptic_display"]) == ("hardware", "omega", "omega")
        log = read_log(rec.with_suffix(".mcap"))
        assert log.metadata["trial"]["profile"] == "hardware"
        # pictures all through the 3 s attempt (the stand-in camera's rate is the host's: 45-90
        # in 3 s on a 2-core machine, so their spread is checked, not their number)
        shots = np.array([t for t, _ in log.images], dtype=float) * 1e-9
        assert len(shots) > 20
        assert shots[0] < 0.5
        assert shots[-1] > 2.5
        assert np.diff(shots).max() < 0.5
        assert len(log.signal("/mocap/frame")) > 0.8 * 240 * 3
        check = verify(rec.with_suffix(".mcap"))  # re-checked: the controller re-run on its inputs
        assert (check.kind, check.max_trajectory_diff) == ("hardware", None)
        assert check.ok
        assert check.steps > 1000
    assert bench.floor.carried() >= 3  # after each practice run and the first attempt


def test_a_person_with_the_omega_drives_the_simulated_lab(
    display: str,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
) -> None:
    """``input = "omega"`` on a simulated rig: the stand-in SDK's handle drives, the haptic cue
    goes to the device, and ``study check`` finds the Omega 3 (a missing one is one line)."""
    from devices.omega import OmegaMaster
    from study.lab import person_seat, simulated_lab

    rig = tmp_path / "sim-omega.toml"
    rig.write_text(
        (ROOT / "protocols" / "rigs" / "sim-omega.toml")
        .read_text()
        .replace("forcedimension_core.dhd", "tests.devices.fake_dhd")
    )
    env = {**os.environ, "DISPLAY": display, "PYTHONPATH": str(ROOT)}
    env.pop("SDL_VIDEODRIVER", None)
    r = subprocess.run(
        [sys.executable, "-m", "study", "check", "--rig", str(rig)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ok   master  Omega 3, handle at" in r.stdout
    r = subprocess.run(
        [sys.executable, "-m", "study", "check", "--rig", str(rig)],
        capture_output=True,
        text=True,
        env={**env, "FAKE_DHD_NODEVICE": "1"},
        timeout=120,
    )
    assert r.returncode == 1
    assert r.stderr.strip() == "error: rig sim-omega: master: no Omega 3 found (no device)"

    monkeypatch.setenv("DISPLAY", display)
    monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
    screen = ParticipantScreen(screen_scene(TrialSetup().course), input="omega")
    screen.open()
    omega = OmegaMaster("tests.devices.fake_dhd")
    try:
        setup = TrialSetup(condition="H/V", time_limit=3.0)
        lab = simulated_lab(setup, person_seat(screen, master=omega), wall_clock=True)
        omega.hold(False)
        screen.begin()
        log = tmp_path / "t.mcap"
        result = record_trial(setup, log, trial_options={"lab": lab})
    finally:
        omega.close()
        screen.close()
    assert result.outcome == "timeout"
    master = read_log(log).signal("/master")
    k = setup.controller.command_scale  # /master is in the command space
    assert np.median(master["yh"]) == pytest.approx(k * 0.02, abs=k * 1e-4)
    assert np.abs(master["fx"]).max() > 0.0
    assert result.signals["x2_est"][-1] - result.signals["x2_est"][0] > 0.05
