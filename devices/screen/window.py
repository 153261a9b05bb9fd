"""The participant's window: a process of its own that draws the screen and reads the input.

Started by :class:`devices.screen.station.ParticipantScreen`. It draws at 30 Hz what the loop last
wrote into the shared memory (the camera frame; in V conditions the visual cue) and reads the
participant's input at about 250 Hz into it; it never waits for the loop, and the loop never
waits for it. Closing the window sets the shared ``CLOSED`` flag and ends the process.

Inputs: ``mouse`` (the pad beside the view: the pointer's position while the left button is held
is (xh, yh); releasing it returns the command to the centre, which stops the robots), ``gamepad``
(the left stick, its full throw the workspace's radius, with a small dead zone), ``keyboard``
(the arrow keys push the command towards three quarters of the workspace in their direction
with a 0.25 s lag; releasing them lets it return; space centres it at once), or ``omega``: the
window reads no input (the person drives with the Omega 3).

A scripted input (``script``: SDL events with times relative to each trial's start) is posted
into the window's own event queue, so a recorded mouse path goes through the same handling as a
hand on the mouse (tests, demonstrations).
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from typing import Any

from devices.screen import shared as sh

DRAW_HZ = 30
INPUT_HZ = 250
DEAD_ZONE = 0.08
KEY_LAG_S = 0.25


class _Input:
    """The command from whichever input the rig names, in the master device's plane (m)."""

    def __init__(self, kind: str, radius: float, pad: Any) -> None:
        self.kind, self.radius, self.pad = kind, radius, pad
        self.xh = self.yh = 0.0
        self.button = False
        self.pointer = (0.0, 0.0)
        self.keys = {"left": False, "right": False, "up": False, "down": False}
        self.stick = [0.0, 0.0]
        self.joystick: Any = None

    def handle(self, event: Any, pygame: Any) -> None:
        from devices.screen.draw import pad_square, px_to_device

        t = event.type
        if self.kind == "mouse" and self.pad is not None:
            square = pad_square(self.pad)
            if (
                t == pygame.MOUSEBUTTONDOWN
                and event.button == 1
                and self.pad.collidepoint(event.pos)
            ):
                self.button = True
            elif t == pygame.MOUSEBUTTONUP and event.button == 1:
                self.button = False
            if t in (pygame.MOUSEBUTTONDOWN, pygame.MOUSEMOTION, pygame.MOUSEBUTTONUP):
                self.pointer = px_to_device(square, self.radius, *event.pos)
        elif self.kind == "keyboard" and t in (pygame.KEYDOWN, pygame.KEYUP):
            names = {pygame.K_LEFT: "left", pygame.K_RIGHT: "right"}
            names |= {pygame.K_UP: "up", pygame.K_DOWN: "down"}
            if event.key in names:
                self.keys[names[event.key]] = t == pygame.KEYDOWN
            elif event.key == pygame.K_SPACE and t == pygame.KEYDOWN:
                self.xh = self.yh = 0.0
        elif self.kind == "gamepad":
            if t == pygame.JOYDEVICEADDED and self.joystick is None:
                self.joystick = pygame.joystick.Joystick(event.device_index)
            elif t == pygame.JOYAXISMOTION and event.axis in (0, 1):
                v = float(event.value)
                self.stick[event.axis] = 0.0 if abs(v) < DEAD_ZONE else v

    def update(self, dt: float) -> tuple[float, float, bool]:
        """(xh, yh, engaged) now (nothing: the person drives with the master device)."""
        r = self.radius
        if self.kind == "omega":
            return 0.0, 0.0, False
        if self.kind == "mouse":
            self.xh, self.yh = self.pointer if self.button else (0.0, 0.0)
            return self.xh, self.yh, self.button
        if self.kind == "keyboard":
            k = self.keys
            tx = 0.75 * r * (float(k["left"]) - float(k["right"]))
            ty = 0.75 * r * (float(k["up"]) - float(k["down"]))
            a = 1.0 - math.exp(-dt / KEY_LAG_S)
            self.xh += a * (tx - self.xh)
            self.yh += a * (ty - self.yh)
            return self.xh, self.yh, any(k.values())
        sx, sy = self.stick
        self.xh, self.yh = -sx * r, -sy * r  # stick left/up are negative axis values in SDL
        n = math.hypot(self.xh, self.yh)
        if n > r:
            self.xh, self.yh = self.xh * r / n, self.yh * r / n
        return self.xh, self.yh, n > 0.0


def _post_script(pygame: Any, events: list[dict[str, Any]], since: float) -> list[dict[str, Any]]:
    """Post the scripted events that are due; returns those still to come."""
    keys = {"left": pygame.K_LEFT, "right": pygame.K_RIGHT, "up": pygame.K_UP}
    keys |= {"down": pygame.K_DOWN, "space": pygame.K_SPACE}
    while events and events[0]["t"] <= since:
        e = events.pop(0)
        kind = e["type"]
        if kind == "quit":
            pygame.event.post(pygame.event.Event(pygame.QUIT))
        elif kind in ("mousedown", "mouseup"):
            typ = pygame.MOUSEBUTTONDOWN if kind == "mousedown" else pygame.MOUSEBUTTONUP
            pygame.event.post(pygame.event.Event(typ, pos=tuple(e["pos"]), button=1))
        elif kind == "motion":
            pygame.event.post(
                pygame.event.Event(
                    pygame.MOUSEMOTION, pos=tuple(e["pos"]), rel=(0, 0), buttons=(1, 0, 0)
                )
            )
        elif kind in ("keydown", "keyup"):
            typ = pygame.KEYDOWN if kind == "keydown" else pygame.KEYUP
            pygame.event.post(pygame.event.Event(typ, key=keys[e["key"]], mod=0, unicode=""))
        elif kind == "axis":
            pygame.event.post(
                pygame.event.Event(
                    pygame.JOYAXISMOTION, instance_id=0, axis=e["axis"], value=e["value"]
                )
            )
    return events


def _no_display() -> bool:
    """On Linux, no X or Wayland display to open and no SDL video driver chosen by hand: SDL would
    probe Wayland (printing "XDG_RUNTIME_DIR is invalid" where that is unset) and fall back to
    drawing nowhere."""
    env = os.environ
    return (
        sys.platform.startswith("linux")
        and not env.get("DISPLAY")
        and not env.get("WAYLAND_DISPLAY")
        and "SDL_VIDEODRIVER" not in env
    )


def run_window(view: Any, inp: Any, conn: Any, config: dict[str, Any], picture: Any = None) -> None:
    """The window process's main: until the window is closed, the parent dies or it is told
    to quit. ``picture``: the real camera's picture buffer (shown instead of the scene)."""
    # Ctrl-C on the terminal reaches the whole process group: the session handles it (and closes
    # this window); the window must not die of it first.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    from devices.screen.draw import draw_cue, draw_message, draw_pad, draw_view, layout

    parent = os.getppid()
    camera, scene, radius = config["camera"], config["scene"], config["workspace_radius"]
    lay = layout(camera, config["input"] == "mouse")
    try:
        if _no_display():  # say so before SDL probes for one (and prints its own complaints)
            raise pygame.error("no display to show the window on (neither DISPLAY nor "
                               "WAYLAND_DISPLAY is set)")  # fmt: skip
        pygame.display.init()
        pygame.font.init()
        if config["input"] == "gamepad":
            pygame.joystick.init()
        screen = pygame.display.set_mode(lay.size)
        driver = pygame.display.get_driver()
        if driver in ("offscreen", "dummy") and "SDL_VIDEODRIVER" not in os.environ:
            # SDL fell back to drawing nowhere: nobody would see the window
            raise pygame.error(f"no display to show the window on (SDL chose {driver!r})")
    except pygame.error as exc:  # no display: say why, in one line, to the loop's side
        conn.send(("error", f"{exc} (video driver {os.environ.get('SDL_VIDEODRIVER', 'default')})"))
        pygame.quit()
        return
    pygame.display.set_caption(config.get("caption", "participant"))
    conn.send(("ready", pygame.display.get_driver()))
    source = _Input(config["input"], radius, lay.pad)
    script: list[list[dict[str, Any]]] = config.get("script") or []
    pending: list[dict[str, Any]] = []
    trial_seen, trial_start = 0.0, 0.0
    message = ["Please wait: the experimenter starts the next run."]
    frames = 0
    next_draw = time.perf_counter()
    last = time.perf_counter()
    sh.write(inp, {sh.READY: 1.0})
    rumble = config.get("substitute") == "rumble"
    force_limit = float(config.get("force_limit", 12.0))
    size = (camera.width, camera.height)
    shown: Any = None  # the camera picture last drawn (kept while a new one is being copied)
    try:
        while True:
            now = time.perf_counter()
            phase, trial = sh.read(view, (sh.PHASE, sh.TRIAL))
            if trial != trial_seen:  # a new trial: its part of the script starts now
                trial_seen, trial_start = trial, now
                k = int(trial) - 1
                pending = [dict(e) for e in script[min(k, len(script) - 1)]] if script else []
            if pending and phase == 1.0:
                pending = _post_script(pygame, pending, now - trial_start)
            for event in pygame.event.get():
                if event.type == pygame.QUIT:
                    sh.write(inp, {sh.CLOSED: 1.0, sh.XH: 0.0, sh.YH: 0.0})
                    return
                source.handle(event, pygame)
            xh, yh, engaged = source.update(now - last)
            last = now
            sh.write(inp, {sh.XH: xh, sh.YH: yh, sh.ENGAGED: float(engaged)})
            try:
                while conn.poll():
                    msg = conn.recv()
                    if msg[0] == "quit":
                        return
                    if msg[0] == "message":
                        message = list(msg[1])
                    elif msg[0] == "screenshot":  # the picture last drawn, as a PNG
                        pygame.image.save(screen, msg[1])
                        conn.send(("screenshot", msg[1]))
            except (EOFError, OSError):  # the session's end of the pipe is gone: so is it
                return
            if os.getppid() != parent:
                return
            if now >= next_draw:
                vals = sh.read(view, tuple(range(sh.VIEW_SIZE)))
                if vals[sh.PHASE] == 1.0:
                    if picture is None:
                        cam_pose = (vals[sh.CAM_X], vals[sh.CAM_Y], vals[sh.CAM_H])
                        r1_pose = (vals[sh.R1_X], vals[sh.R1_Y], vals[sh.R1_H])
                        draw_view(screen, lay.view, scene, camera, cam_pose, r1_pose)
                    else:
                        data = sh.read_picture(view, picture)
                        if data is not None:
                            shown = pygame.image.frombuffer(data, size, "BGR")  # keeps data
                        if shown is not None:
                            screen.blit(shown, lay.view)
                        else:
                            screen.fill((0, 0, 0), lay.view)
                            draw_message(screen, lay.view, ["Waiting for the camera ..."])
                    if vals[sh.CUE_SHOWN] == 1.0:
                        draw_cue(
                            screen,
                            lay.cue,
                            radius,
                            (vals[sh.CUE_EFX], vals[sh.CUE_EFY]),
                            (vals[sh.CUE_XH], vals[sh.CUE_YH]),
                        )
                else:
                    screen.fill((0, 0, 0), lay.view)
                    draw_message(screen, lay.view, message)
                if lay.pad is not None:
                    draw_pad(screen, lay.pad, radius, engaged)
                if rumble and source.joystick is not None:
                    f = math.hypot(vals[sh.FORCE_X], vals[sh.FORCE_Y]) / force_limit
                    source.joystick.rumble(min(1.0, f), min(1.0, f), 100)
                pygame.display.flip()
                frames += 1
                sh.write(inp, {sh.FRAMES: float(frames)})
                next_draw += 1.0 / DRAW_HZ
                if next_draw < now:  # fell behind (a stall): do not try to catch up
                    next_draw = now + 1.0 / DRAW_HZ
            time.sleep(max(0.0, min(1.0 / INPUT_HZ, next_draw - time.perf_counter())))
    finally:
        pygame.quit()
