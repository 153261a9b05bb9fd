"""The operator station on the loop's side: the participant's window, a person as the loop's
operator, and their input as the loop's master device.

:class:`ParticipantScreen` starts the window (:mod:`devices.screen.window`) in a process of its
own and talks to it only through shared memory (:mod:`devices.screen.shared`): writing the
camera frame or the cue, or reading the command, is a few memory accesses and never waits for the
window. :class:`PersonOperator` and :class:`ScreenMaster` put a person in the loop's operator and
master-device slots.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import time
from typing import Any

from devices.interfaces import CueState
from devices.screen import shared as sh
from devices.screen.scene import Camera, Scene

#: Inputs at the participant's screen a person can drive with (none of them displays a force).
INPUTS = ("mouse", "gamepad", "keyboard")
#: The window's input when the person drives with the master device (the Omega 3): none.
NO_INPUT = "omega"
#: Substitutes for the haptic force on inputs that cannot display one (named by the protocol):
#: ``rumble`` shakes a gamepad in proportion to |tau_h| (gamepad only); ``pull`` moves the command
#: as the force would move a hand of :data:`PULL_STIFFNESS` holding the handle (any input).
SUBSTITUTES = {"rumble": ("gamepad",), "pull": INPUTS}
PULL_STIFFNESS = 300.0  #: N/m, a relaxed grip (the synthetic hands' range is 150-400 N/m)


class ScreenError(RuntimeError):
    """The participant's window cannot be opened (no display, no pygame)."""


class ParticipantScreen:
    """The participant's window for a session: opened once, kept across trials, re-opened if the
    participant closed it."""

    def __init__(
        self,
        scene: Scene,
        *,
        input: str = "mouse",
        workspace_radius: float = 0.08,
        camera: Camera | None = None,
        substitute: str | None = None,
        force_limit: float = 12.0,
        script: list[list[dict[str, Any]]] | None = None,
        caption: str = "teleop-study: participant",
        pictures: bool = False,
    ) -> None:
        """``scene``: what the view renders from the simulated camera's pose; ``pictures``: the
        view shows the real camera's pictures instead (the real rig)."""
        if input not in (*INPUTS, NO_INPUT):
            raise ScreenError(f"input: must be one of {', '.join(INPUTS)}, got {input!r}")
        self.input = input
        self.config: dict[str, Any] = {
            "scene": scene,
            "camera": camera or Camera(),
            "input": input,
            "workspace_radius": workspace_radius,
            "substitute": substitute,
            "force_limit": force_limit,
            "script": script,
            "caption": caption,
            "pictures": pictures,
        }
        self._ctx = mp.get_context("spawn")  # a clean process for SDL, whatever the loop holds
        self.view: Any = self._ctx.Array("d", sh.VIEW_SIZE, lock=False)
        self.inp: Any = self._ctx.Array("d", sh.INPUT_SIZE, lock=False)
        cam = self.config["camera"]
        self.picture_size = (cam.width, cam.height)
        self.picture: Any = (
            self._ctx.RawArray("B", cam.width * cam.height * 3) if pictures else None
        )
        self._proc: Any = None
        self._conn: Any = None
        self._trials = 0
        self.driver = ""  #: SDL's video driver in the window (x11, wayland, dummy ...)

    # The window's life
    def open(self, timeout_s: float = 20.0) -> None:
        """Start the window if it is not up (again, after the participant closed it)."""
        if self._proc is not None and self._proc.is_alive() and self.inp[sh.CLOSED] == 0.0:
            return
        self.close()
        for k in range(sh.INPUT_SIZE):
            self.inp[k] = 0.0
        from devices.screen.window import run_window

        ours, theirs = self._ctx.Pipe()
        proc = self._ctx.Process(
            target=run_window,
            args=(self.view, self.inp, theirs, self.config, self.picture),
            daemon=True,
        )
        proc.start()
        self._proc, self._conn = proc, ours
        deadline = time.monotonic() + timeout_s
        while True:
            msg = ours.recv() if ours.poll(0.01) else None
            if msg is not None and msg[0] == "ready":
                self.driver = str(msg[1])
                return
            if not proc.is_alive() or msg is not None:
                why = str(msg[1]) if msg is not None else f"exit code {proc.exitcode}"
                self.close()
                raise ScreenError(
                    f"the participant's window did not open: {why}; is there a display "
                    "(DISPLAY set, or SDL_VIDEODRIVER=dummy for a window nobody sees)?"
                )
            if time.monotonic() > deadline:
                self.close()
                raise ScreenError(f"the participant's window did not open within {timeout_s} s")

    def close(self) -> None:
        """Close the window (if open) and end its process."""
        proc, conn = self._proc, self._conn
        self._proc = self._conn = None
        if proc is None:
            return
        if proc.is_alive():
            with contextlib.suppress(OSError, ValueError):
                conn.send(("quit",))
            proc.join(2.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(1.0)
        conn.close()

    def gone(self) -> str | None:
        """Why the window is no longer there, else None."""
        if self.inp[sh.CLOSED] == 1.0:
            return "the participant closed the window"
        proc = self._proc
        if proc is None or not proc.is_alive():
            code = None if proc is None else proc.exitcode
            return f"the participant's window stopped (exit code {code})"
        return None

    # Between trials
    def message(self, lines: list[str]) -> None:
        """Text the window shows between trials."""
        if self._conn is not None:
            self._conn.send(("message", list(lines)))

    def begin(self) -> None:
        """A trial starts: the window draws the view (and plays its script's next part)."""
        self._trials += 1
        sh.write(
            self.view,
            {sh.PHASE: 1.0, sh.TRIAL: float(self._trials), sh.CUE_SHOWN: 0.0, sh.VIEW_T: 0.0},
        )

    def end(self) -> None:
        """The trial is over: the window says to wait for the experimenter."""
        sh.write(self.view, {sh.PHASE: 0.0, sh.CUE_SHOWN: 0.0, sh.FORCE_X: 0.0, sh.FORCE_Y: 0.0})
        with contextlib.suppress(OSError, ValueError):  # a window already gone needs no message
            self.message(["This run is over.", "", "Please wait for the experimenter."])

    def screenshot(self, path: str, timeout_s: float = 5.0) -> None:
        """Save the picture the window last drew as a PNG."""
        if self._conn is None:
            raise ScreenError("the participant's window is not open")
        self._conn.send(("screenshot", str(path)))
        if not self._conn.poll(timeout_s):
            raise ScreenError("the participant's window did not answer")
        self._conn.recv()

    # During a trial (the loop's side: memory writes only)
    def show_view(
        self, t_ns: int, cam: tuple[float, float, float], r1: tuple[float, float, float]
    ) -> None:
        sh.write(
            self.view,
            {sh.VIEW_T: t_ns * 1e-9, sh.CAM_X: cam[0], sh.CAM_Y: cam[1], sh.CAM_H: cam[2],
             sh.R1_X: r1[0], sh.R1_Y: r1[1], sh.R1_H: r1[2]},
        )  # fmt: skip

    def show_picture(self, image: Any) -> None:
        """The camera's latest picture (BGR, HxWx3 uint8 at the view's size)."""
        if self.picture is None:
            raise ScreenError("this window shows the simulated view, not camera pictures")
        sh.write_picture(self.view, self.picture, image)

    def show_cue(self, cue: CueState) -> None:
        sh.write(
            self.view,
            {sh.CUE_T: cue.t_ns * 1e-9, sh.CUE_EFX: cue.efx, sh.CUE_EFY: cue.efy,
             sh.CUE_XH: cue.xh, sh.CUE_YH: cue.yh, sh.CUE_SHOWN: 1.0 if cue.shown else 0.0},
        )  # fmt: skip

    def show_force(self, fx: float, fy: float) -> None:
        sh.write(self.view, {sh.FORCE_X: fx, sh.FORCE_Y: fy})

    def command(self) -> tuple[float, float]:
        """The participant's command (xh, yh), m."""
        xh, yh = sh.read(self.inp, (sh.XH, sh.YH))
        return xh, yh

    def frames(self) -> int:
        """Frames the window has drawn since it opened."""
        return int(self.inp[sh.FRAMES])


class PersonOperator:
    """Operator: a person at the participant's screen. The camera frame and the cue go to the
    window; the person's hand is not in the simulation (their input is the master device)."""

    def __init__(self, screen: ParticipantScreen) -> None:
        self.screen = screen
        self._shown: object = None

    def see(self, now_ns: int, view: object) -> None:
        """A simulated camera's view (rendered by the window) or a real camera's picture
        (copied to it once: the same picture is not sent twice)."""
        if view is None or view is self._shown:
            return
        v: Any = view
        if hasattr(v, "heading"):
            self.screen.show_view(now_ns, (v.x, v.y, v.heading), (v.x1, v.y1, v.phi1))
        else:
            self._shown = view
            self.screen.show_picture(v)

    def cue(self, now_ns: int, cue: CueState) -> None:
        self.screen.show_cue(cue)

    def act(self, now_ns: int) -> tuple[float, float]:
        return math.nan, math.nan  # a person's hand force is not measured

    def absent(self) -> str | None:
        return self.screen.gone()


class ScreenMaster:
    """MasterDevice: the person's input on the participant's screen, in the Omega 3's horizontal
    workspace. It displays no force; with the ``pull`` substitute the force moves the command as
    it would move a relaxed hand (tau_h / :data:`PULL_STIFFNESS`), with ``rumble`` the window
    shakes the gamepad; either way the force is kept for the log."""

    def __init__(
        self, screen: ParticipantScreen, force_limit: float, substitute: str | None
    ) -> None:
        self.screen = screen
        self.force_limit = force_limit
        self.substitute = substitute
        self._f = (0.0, 0.0)
        self._held = (-1, 0.0, 0.0)  # (instant, xh, yh): the input sampled once per instant

    def read(self, now_ns: int) -> tuple[float, float]:
        """The person's command, sampled once per instant of the loop (every task of an instant
        sees the same input, so the master channel and the controller agree in the log)."""
        t, xh, yh = self._held
        if t != now_ns:
            xh, yh = self.screen.command()
            self._held = (now_ns, xh, yh)
        if self.substitute == "pull":
            fx, fy = self._f
            return xh + fx / PULL_STIFFNESS, yh + fy / PULL_STIFFNESS
        return xh, yh

    def apply_force(self, now_ns: int, fx: float, fy: float) -> None:
        lim = self.force_limit
        if fx * fx + fy * fy > lim * lim:
            n = math.hypot(fx, fy)
            fx, fy = fx * lim / n, fy * lim / n
        self._f = (fx, fy)
        if self.substitute == "rumble":
            self.screen.show_force(fx, fy)

    def force(self) -> tuple[float, float]:
        return self._f
