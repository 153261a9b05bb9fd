"""The participant's screen: the first-person view, the visual cue, the window process, a person's
input. Drawn headless with SDL's dummy video driver (a real window under Xvfb is in
tests/devices/test_screen_xvfb.py)."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame

from controller import ControllerConfig
from controller.feedback import feasible_direction
from devices.screen.draw import (
    CUE_LINE,
    CUE_POINT,
    device_to_px,
    draw_cue,
    draw_view,
    layout,
    px_to_device,
)
from devices.screen.scene import ROBOT, Camera, polygons
from devices.screen.station import ParticipantScreen
from study.lab import person_seat, screen_scene, simulated_lab
from study.trial import TrialResult, TrialSetup, run_trial
from tests.realtime import realtime

SETUP = TrialSetup(condition="NH/V", seed=1, time_limit=6.0)
SCENE = screen_scene(SETUP.course)
CAMERA = Camera()
L = ControllerConfig().L


@pytest.fixture(scope="module")
def surface() -> pygame.Surface:
    pygame.display.init()
    return pygame.Surface(layout(CAMERA, True).size)


def _poses(
    station: float, a: float
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Robot 2 on the course at ``station``; robot 1 L ahead along its heading (h(q) = 0), turned
    by ``a`` = phi1 - phi2."""
    x2, y2, h = SETUP.course.pose_at(station)
    return (x2, y2, h), (x2 + L * math.cos(h), y2 + L * math.sin(h), h + a)


def _mask(
    img: pygame.Surface, rect: pygame.Rect, color: tuple[int, int, int], tol: int = 60
) -> np.ndarray:
    px = pygame.surfarray.pixels3d(img.subsurface(rect)).astype(int).transpose(1, 0, 2)
    mask: np.ndarray = np.all(np.abs(px - np.array(color)) <= tol, axis=2)  # (rows, cols)
    return mask


@pytest.mark.parametrize(("station", "a"), [(0.4, 0.0), (2.0, 0.3), (5.0, -0.4), (7.5, 0.2)])
def test_the_first_view_shows_the_fore_running_robot_at_the_centre(
    surface: pygame.Surface, station: float, a: float
) -> None:
    lay = layout(CAMERA, True)
    pose2, pose1 = _poses(station, a)
    draw_view(surface, lay.view, SCENE, CAMERA, pose2, pose1)
    robot = _mask(surface, lay.view, ROBOT)
    cy, cx = lay.view.height // 2, lay.view.width // 2
    assert robot[cy, cx], "the picture's centre is not the fore-running robot"
    cols = np.flatnonzero(robot[cy])
    assert abs(0.5 * (cols.min() + cols.max()) - cx) <= 3  # centred across, within 3 px


@given(
    x=st.floats(-5.0, 5.0),
    y=st.floats(-5.0, 5.0),
    h=st.floats(-math.pi, math.pi),
    d=st.floats(0.1, 4.0),
    lat=st.floats(-0.5, 0.5),
    z=st.floats(0.0, 0.3),
)
@settings(max_examples=200, deadline=None)
def test_the_camera_is_a_pinhole_on_the_robots_axis(
    x: float, y: float, h: float, d: float, lat: float, z: float
) -> None:
    cam = CAMERA
    p = (x + d * math.cos(h) - lat * math.sin(h), y + d * math.sin(h) + lat * math.cos(h), z)
    right, down, depth = cam.to_camera((x, y, h), p)
    # a rotation: distances to the camera are kept
    dist = math.dist((x, y, cam.mount_height), p)
    assert math.isclose(math.hypot(right, down, depth), dist, rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(right, -lat, abs_tol=1e-12)  # + lat is to the left
    # the horizontal field of view: a point at the edge of the view is on the picture's edge
    edge = cam.to_pixel((depth * math.tan(0.5 * cam.hfov), down, depth))
    assert math.isclose(edge[0], cam.width, rel_tol=1e-9)
    # robot 1's mid-height L ahead is the picture's centre (the pitch aims there)
    u, v = cam.to_pixel(cam.to_camera((x, y, h), (x + L * math.cos(h), y + L * math.sin(h), 0.06)))
    assert math.isclose(u, cam.width / 2, abs_tol=1e-6)
    assert math.isclose(v, cam.height / 2, abs_tol=1e-6)


def test_faces_behind_the_camera_are_clipped_away() -> None:
    pose2, pose1 = _poses(3.0, 0.0)
    floor, upright = polygons(SCENE, CAMERA, pose2, pose1)
    for pts, _ in floor + upright:
        assert len(pts) >= 3
        assert all(math.isfinite(u) and math.isfinite(v) for u, v in pts)


@pytest.mark.parametrize("a", [-1.2, -0.5, -0.1, 0.0, 0.25, 0.7, 1.4])
def test_the_cue_line_has_the_feasible_direction_and_the_point_is_the_command(
    surface: pygame.Surface, a: float
) -> None:
    cfg = ControllerConfig()
    # e_f from the seed's definition (eq 23's line; the normalisation as derived in
    # docs/controller.md), not from the code that drew it
    fx, fy = cfg.eta1 * math.sin(a), cfg.L * cfg.eta2 * math.cos(a)
    n = math.hypot(fx, fy)
    ef = (fx / n, fy / n)
    assert np.allclose(ef, feasible_direction(math.cos(a), math.sin(a), cfg.eta1, cfg.eta2, cfg.L))
    lay = layout(CAMERA, False)
    radius = 0.08
    xh, yh = 0.031 * math.cos(3 * a + 1), 0.027 * math.sin(2 * a + 0.4)
    surface.fill((0, 0, 0))
    draw_cue(surface, lay.cue, radius, ef, (xh, yh))
    red = _mask(surface, lay.cue, CUE_LINE, tol=30)
    rows, cols = np.nonzero(red)
    pts = np.column_stack([cols, rows]).astype(float)
    pts -= pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts, full_matrices=False)
    drawn = math.degrees(math.atan2(vt[0][1], vt[0][0]))
    # on the screen +xh is leftwards and +yh upwards: e_f = (efx, efy) is the pixel direction
    # (-efx, -efy) with rows growing downwards
    expected = math.degrees(math.atan2(-ef[1], -ef[0]))
    diff = (drawn - expected + 90.0) % 180.0 - 90.0  # a line has no sign
    assert abs(diff) < 1.0
    white = _mask(surface, lay.cue, CUE_POINT, tol=10)
    rows, cols = np.nonzero(white)
    got = (lay.cue.x + cols.mean() + 0.5, lay.cue.y + rows.mean() + 0.5)  # pixel centres
    scale = 0.45 * lay.cue.width / radius
    want = (lay.cue.centerx - scale * xh, lay.cue.centery - scale * yh)
    assert math.dist(got, want) <= 1.0
    assert np.allclose(device_to_px(lay.cue, radius, xh, yh), want)


@given(st.floats(-0.079, 0.079), st.floats(-0.079, 0.079))
def test_the_pad_maps_back_to_the_device(xh: float, yh: float) -> None:
    lay = layout(CAMERA, True)
    assert lay.pad is not None
    px, py = device_to_px(lay.pad, 0.08, xh, yh)
    if math.hypot(xh, yh) <= 0.08:
        back = px_to_device(lay.pad, 0.08, px, py)
        assert np.allclose(back, (xh, yh), atol=1e-12)


def _scripted(
    events: list[dict[str, object]], condition: str, seconds: float = 6.0
) -> tuple[TrialResult, int]:
    """A trial driven through the window by a scripted mouse path; (result, frames drawn)."""
    setup = TrialSetup(condition=condition, seed=1, time_limit=seconds)
    screen = ParticipantScreen(screen_scene(setup.course), input="mouse", script=[events])
    screen.open()
    try:
        lab = simulated_lab(setup, person_seat(screen), wall_clock=True)
        f0 = screen.frames()
        screen.begin()
        result = run_trial(setup, lab=lab)
        frames = screen.frames() - f0
        screen.end()
        return result, frames
    finally:
        screen.close()


# The pad's centre is (800, 240) and 0.08 m is 144 px: 20 mm forward is 36 px up.
FORWARD = [
    {"t": 0.1, "type": "mousedown", "pos": [800, 204]},
    {"t": 1.5, "type": "motion", "pos": [795, 200]},
]


@realtime
def test_a_mouse_path_drives_the_robots_and_the_view_holds_30_hz() -> None:
    result, frames = _scripted(FORWARD, "NH/V", seconds=4.0)
    assert result.outcome == "timeout"
    s = result.signals
    # the command is the pointer's position in the pad (20 mm forward, then 22 mm and 2.8 mm
    # left) in the command space, command_scale x the handle's metres
    k = TrialSetup().controller.command_scale
    assert np.isclose(s["yh"][len(s["yh"]) // 4], k * 0.02, atol=k * 1e-3)
    assert np.isclose(s["yh"][-1], k * 40 / 1800, atol=k * 1e-3)
    assert np.isclose(s["xh"][-1], k * 5 / 1800, atol=k * 1e-3)
    assert s["x1"][-1] - s["x1"][0] > 0.1  # the robots drove forward
    assert 27 <= frames / result.time <= 31  # the window drew at 30 Hz while the loop ran


class _Drive:
    """A robot drive that records what it is told, in front of the simulated one."""

    def __init__(self, inner: Any, at: tuple[int, Any] | None = None) -> None:
        self.inner = inner
        self.calls: list[tuple[str, int, tuple[float, ...]]] = []
        self.at = at  # (trial time in ns, what to do once it is reached)

    def send(self, now_ns: int, u: tuple[float, float, float, float]) -> None:
        self.calls.append(("send", now_ns, u))
        if self.at is not None and now_ns >= self.at[0]:
            self.at[1]()
            self.at = None
        self.inner.send(now_ns, u)

    def stop(self, now_ns: int) -> None:
        self.calls.append(("stop", now_ns, ()))
        self.inner.stop(now_ns)

    def fault(self) -> str | None:
        return None


def _until_gone(condition: str, end: str, seconds: float = 8.0) -> tuple[TrialResult, _Drive]:
    """A trial whose window goes away after 2 s: ``end`` is "quit" (the participant closes it)
    or "kill" (its process dies)."""
    events = [*FORWARD, {"t": 2.0, "type": "quit"}] if end == "quit" else FORWARD
    setup = TrialSetup(condition=condition, seed=1, time_limit=seconds)
    screen = ParticipantScreen(screen_scene(setup.course), input="mouse", script=[events])
    screen.open()
    try:
        lab = simulated_lab(setup, person_seat(screen), wall_clock=True)
        # the window's process is killed at 2 s of the trial's own clock (a timer started
        # here would count the trial's start-up too)
        drive = _Drive(lab.drive, at=(2_000_000_000, screen._proc.kill) if end == "kill" else None)
        lab.drive = drive
        screen.begin()
        result = run_trial(setup, lab=lab)
        return result, drive
    finally:
        screen.close()


@realtime
@pytest.mark.parametrize(
    ("end", "reason"),
    [
        ("quit", "the participant closed the window"),
        ("kill", "the participant's window stopped (exit code -9)"),
    ],
)
def test_the_window_going_away_aborts_the_attempt_and_stops_the_robots(
    end: str, reason: str
) -> None:
    result, drive = _until_gone("NH/NV", end)
    assert result.outcome == "abort"
    assert result.reason == reason
    assert 1.9 < result.time < 2.3
    moving = [u for what, _, u in drive.calls if what == "send" and any(u)]
    assert moving  # the robots were driving
    assert drive.calls[-1][0] == "stop"  # and the last command stops them
    assert drive.calls[-1][1] == round(result.time * 1e9)


def test_the_nv_screen_draws_no_cue_and_the_v_screen_does(tmp_path: Path) -> None:
    pictures = {}
    for condition in ("NH/NV", "NH/V"):
        setup = TrialSetup(condition=condition, seed=1, time_limit=3.0)
        screen = ParticipantScreen(screen_scene(setup.course), input="mouse", script=[FORWARD])
        screen.open()
        try:
            lab = simulated_lab(setup, person_seat(screen), wall_clock=True)
            screen.begin()
            run_trial(setup, lab=lab)
            path = tmp_path / f"{condition.replace('/', '-')}.png"
            screen.screenshot(str(path))  # the last picture, drawn during the trial
            pictures[condition] = pygame.image.load(str(path))
        finally:
            screen.close()
    cue = layout(CAMERA, True).cue
    assert not _mask(pictures["NH/NV"], cue, CUE_LINE, tol=30).any()
    assert not _mask(pictures["NH/NV"], cue, CUE_POINT, tol=10).any()
    assert _mask(pictures["NH/V"], cue, CUE_LINE, tol=30).sum() > 50
    assert _mask(pictures["NH/V"], cue, CUE_POINT, tol=10).sum() > 20


def _event(kind: int, **attrs: Any) -> pygame.event.Event:
    return pygame.event.Event(kind, **attrs)


def test_the_keyboard_pushes_the_command_and_lets_it_return() -> None:
    from devices.screen.window import KEY_LAG_S, _Input

    keys = _Input("keyboard", 0.08, None)
    keys.handle(_event(pygame.KEYDOWN, key=pygame.K_UP), pygame)
    keys.handle(_event(pygame.KEYDOWN, key=pygame.K_LEFT), pygame)
    for _ in range(250):  # 1 s at 250 Hz
        xh, yh, engaged = keys.update(0.004)
    # a first-order lag towards 3/4 of the radius, left and forward
    target = 0.75 * 0.08 * (1 - math.exp(-1.0 / KEY_LAG_S))
    assert engaged
    assert math.isclose(xh, target, rel_tol=1e-9)
    assert math.isclose(yh, target, rel_tol=1e-9)
    keys.handle(_event(pygame.KEYUP, key=pygame.K_UP), pygame)
    keys.handle(_event(pygame.KEYUP, key=pygame.K_LEFT), pygame)
    for _ in range(1000):
        xh, yh, engaged = keys.update(0.004)
    assert not engaged
    assert abs(xh) < 1e-8
    assert abs(yh) < 1e-8
    keys.handle(_event(pygame.KEYDOWN, key=pygame.K_RIGHT), pygame)
    keys.update(0.1)
    keys.handle(_event(pygame.KEYDOWN, key=pygame.K_SPACE), pygame)
    assert (keys.xh, keys.yh) == (0.0, 0.0)  # space centres at once


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_the_gamepad_stick_spans_the_workspace(sx: float, sy: float) -> None:
    from devices.screen.window import DEAD_ZONE, _Input

    pad = _Input("gamepad", 0.08, None)
    pad.handle(_event(pygame.JOYAXISMOTION, instance_id=0, axis=0, value=sx), pygame)
    pad.handle(_event(pygame.JOYAXISMOTION, instance_id=0, axis=1, value=sy), pygame)
    xh, yh, engaged = pad.update(0.004)
    ex = 0.0 if abs(sx) < DEAD_ZONE else -sx * 0.08  # stick left (negative) is +xh (left)
    ey = 0.0 if abs(sy) < DEAD_ZONE else -sy * 0.08  # stick up (negative) is +yh (forward)
    n = math.hypot(ex, ey)
    if n > 0.08:
        ex, ey = ex * 0.08 / n, ey * 0.08 / n
    assert math.isclose(xh, ex, abs_tol=1e-12)
    assert math.isclose(yh, ey, abs_tol=1e-12)
    assert math.hypot(xh, yh) <= 0.08 + 1e-12
    assert engaged == (n > 0)


def test_a_scripted_keyboard_drives_through_the_window() -> None:
    setup = TrialSetup(condition="NH/NV", seed=1, time_limit=3.0)
    screen = ParticipantScreen(
        screen_scene(setup.course),
        input="keyboard",
        script=[[{"t": 0.1, "type": "keydown", "key": "up"}]],
    )
    screen.open()
    try:
        lab = simulated_lab(setup, person_seat(screen), wall_clock=True)
        screen.begin()
        r = run_trial(setup, lab=lab)
    finally:
        screen.close()
    # after ~2.9 s of "up" the handle is close to 3/4 of the radius forward, nothing sideways
    # (the command is command_scale times that)
    k = setup.controller.command_scale
    assert 0.055 * k < r.signals["yh"][-1] <= 0.06 * k
    assert r.signals["xh"][-1] == 0.0


class _Still:
    """The screen's side of a ScreenMaster: the person holds the pointer at one place."""

    input = "mouse"

    def __init__(self, xh: float, yh: float) -> None:
        self.at = (xh, yh)
        self.shown: list[tuple[float, float]] = []

    def command(self) -> tuple[float, float]:
        return self.at

    def show_force(self, fx: float, fy: float) -> None:
        self.shown.append((fx, fy))


@given(st.floats(-0.08, 0.08), st.floats(-0.08, 0.08), st.floats(-12, 12), st.floats(-12, 12))
def test_the_pull_substitute_moves_the_command_as_a_relaxed_hand(
    xh: float, yh: float, fx: float, fy: float
) -> None:
    from devices.screen.station import PULL_STIFFNESS, ScreenMaster

    still = _Still(xh, yh)
    screen: Any = still  # stands in for the ParticipantScreen
    master = ScreenMaster(screen, 12.0, "pull")
    assert master.read(0) == (xh, yh)  # no force yet
    master.apply_force(0, fx, fy)
    gx, gy = master.force()
    assert math.hypot(gx, gy) <= 12.0 * (1 + 1e-12)  # the Omega 3's limit
    x, y = master.read(1)
    assert math.isclose(x, xh + gx / PULL_STIFFNESS, abs_tol=1e-15)
    assert math.isclose(y, yh + gy / PULL_STIFFNESS, abs_tol=1e-15)
    assert still.shown == []  # pull shows nothing on the gamepad
    none = ScreenMaster(screen, 12.0, None)
    none.apply_force(0, fx, fy)
    assert none.read(0) == (xh, yh)  # without a substitute the force is only logged
    rumble = ScreenMaster(screen, 12.0, "rumble")
    rumble.apply_force(0, fx, fy)
    assert rumble.read(0) == (xh, yh)
    assert still.shown[-1] == rumble.force()  # the window shakes the gamepad with it


def test_shared_memory_reads_are_consistent_and_never_hang() -> None:
    import multiprocessing as mp

    from devices.screen import shared as sh

    arr = mp.get_context("spawn").Array("d", sh.INPUT_SIZE, lock=False)
    sh.write(arr, {sh.XH: 0.01, sh.YH: 0.02})
    assert sh.read(arr, (sh.XH, sh.YH)) == (0.01, 0.02)
    assert int(arr[sh.SEQ]) % 2 == 0
    arr[sh.SEQ] += 1.0  # a writer that died in the middle of a write
    arr[sh.XH] = 0.03
    assert sh.read(arr, (sh.XH, sh.YH)) == (0.03, 0.02)  # returns, with what is there


def test_the_input_is_sampled_once_per_instant() -> None:
    """Every task of one instant of the loop sees the same command, however the window moves it
    meanwhile (the log's /master and /controller then agree); the next instant samples anew."""
    from devices.screen.station import ScreenMaster

    still = _Still(0.01, 0.02)
    screen: Any = still
    master = ScreenMaster(screen, 12.0, None)
    assert master.read(5_000_000) == (0.01, 0.02)
    still.at = (0.03, 0.04)  # the window wrote a new command within the instant
    assert master.read(5_000_000) == (0.01, 0.02)
    assert master.read(6_000_000) == (0.03, 0.04)
