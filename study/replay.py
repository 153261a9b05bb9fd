"""Looking at a logged trial: top-down view, master-device space and error signals.

``study replay FILE`` opens a window (space: pause, + / -: speed) when a display exists;
``--out trial.mp4`` (or ``.gif``) renders the same animation to a file without one, with a
progress bar on stderr.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from study.analysis.extract import END_EVENTS
from study.console import status_line
from study.course import Course, parse_course
from study.log import LogError
from study.logread import SignalData, read_log


@dataclass
class ReplayData:
    """What the viewer draws, sampled at the controller rate."""

    t: NDArray[np.float64]  #: s
    q: NDArray[np.float64]  #: (n, 6) poses (true in simulation, else estimated)
    xh: NDArray[np.float64]
    yh: NDArray[np.float64]
    efx: NDArray[np.float64]
    efy: NDArray[np.float64]
    ev: NDArray[np.float64]
    ew: NDArray[np.float64]
    d: NDArray[np.float64]
    course: Course
    title: str
    line2: float | None  #: s
    robot_radius: float
    #: command metres per handle metre (the controller's ``command_scale``): the device panel
    #: draws the handle's plane, as the participant's screen does, at ``1 / scale``
    scale: float = 1.0


def load_replay(path: str | Path) -> ReplayData:
    """Read what the viewer needs from a log."""
    log = read_log(path)
    meta = log.metadata.get("trial")
    if meta is None or "course" not in meta:
        raise LogError(f"{path}: no trial metadata with the course")
    ctl = log.signal("/controller")
    if len(ctl) == 0:
        raise LogError(f"{path}: no controller steps to show")
    source = log.signals.get("/sim/truth") or log.estimate()
    q = np.column_stack(
        [_held(source, f, ctl.t_ns) for f in ("x1", "y1", "phi1", "x2", "y2", "phi2")]
    )
    detail = ctl if log.format < 2 else log.signal("/controller/detail")
    line2 = next((t * 1e-9 for t, e, _ in log.events() if e == "line2"), None)
    end = [e for e in log.events() if e[1] not in ("start", "line2")]
    outcome = f", {end[-1][1]} at {end[-1][0] * 1e-9:.1f} s" if end else ""
    try:
        scale = float(json.loads(meta.get("controller") or "{}").get("command_scale", 1.0))
    except (ValueError, TypeError, AttributeError):
        scale = 1.0
    return ReplayData(
        t=ctl.t_ns.astype(np.float64) * 1e-9,
        q=q,
        xh=ctl["xh"],
        yh=ctl["yh"],
        efx=_held(detail, "efx", ctl.t_ns),
        efy=_held(detail, "efy", ctl.t_ns),
        ev=ctl["ev"],
        ew=ctl["ew"],
        d=np.hypot(ctl["dx"], ctl["dy"]),
        course=parse_course(meta["course"]),
        title=f"{meta.get('condition', '?')}, seed {meta.get('seed', '?')}, "
        f"participant {meta.get('participant', '?')}{outcome}",
        line2=line2,
        robot_radius=0.13,
        scale=scale if math.isfinite(scale) and scale > 0 else 1.0,
    )


#: The trial record's entries :func:`describe` prints, in this order, with their labels (the
#: course's text and the JSON of the controller and the participant are printed apart).
_INFO = (
    ("subject", "subject"), ("condition", "condition"), ("phase", "phase"),
    ("attempt", "attempt"), ("protocol", "protocol"), ("kind", "kind"), ("profile", "lab"),
    ("profile_revision", "lab revision"),
    ("operator", "operator"), ("input", "input"), ("seed", "trial seed"), ("kh", "kh (N/m)"),
    ("degrade", "gain degradation"), ("time_limit_s", "time limit (s)"),
    ("course_name", "course"), ("software_version", "software"),
)  # fmt: skip


def describe(path: str | Path) -> list[str]:
    """What a log says of its trial, as lines of text: who, which condition and protocol, how
    it ended (its events), the controller's settings and, for a synthetic participant, the
    parameters it was drawn with (``participant_params``). A log cut off by a crash is described
    as far as it goes; :class:`LogError` for a file that is not a trial log."""
    log = read_log(path, ["/events"])
    meta = log.metadata.get("trial")
    if meta is None:
        raise LogError(f"{path}: no trial metadata record")
    lines = [f"{label}: {meta[key]}" for key, label in _INFO if meta.get(key, "") != ""]
    events = log.events()
    ends = [(t, e, d) for t, e, d in events if e in END_EVENTS]
    line2 = next((t for t, e, _ in events if e == "line2"), None)
    if ends:
        t, e, d = ends[-1]
        lines.append(f"outcome: {e} at {t * 1e-9:.2f} s" + (f" ({d})" if d else ""))
    else:
        lines.append("outcome: none logged (the trial did not end in this file)")
    if line2 is not None:
        lines.append(f"line 2 at {line2 * 1e-9:.2f} s")
    if not log.complete:
        lines.append("the file is cut off (a crash): 'study recover' can salvage it")
    for key, label in (("controller", "controller"), ("participant_params", "participant")):
        try:
            values = json.loads(meta.get(key) or "null")
        except ValueError:
            lines.append(f"{label}: unreadable ({key} is not JSON)")
            continue
        if isinstance(values, dict) and values:
            lines.append(f"{label}:")
            width = max(len(k) for k in values)
            lines += [f"  {k:{width}s}  {_value(v)}" for k, v in values.items()]
    return lines


def _value(v: object) -> str:
    """A metadata value, numbers to 4 significant digits."""
    if isinstance(v, float):
        return f"{v:.4g}"
    return json.dumps(v) if isinstance(v, list | dict) else str(v)


def _held(channel: SignalData, name: str, t_ns: NDArray[np.int64]) -> NDArray[np.float64]:
    """Field ``name`` of ``channel`` at the times ``t_ns``: its latest sample then (its first
    before it has one); nan if the channel is empty."""
    if not len(channel):
        return np.full(t_ns.shape, np.nan)
    at = np.clip(np.searchsorted(channel.t_ns, t_ns, side="right") - 1, 0, len(channel) - 1)
    return channel[name][at]


def draw_course(
    ax: Any,
    course: Course,
    wall: tuple[str, float] = ("0.4", 1.5),
    obstacle: str = "0.6",
    line_width: float = 2.0,
) -> None:
    """The course seen from above: walls, obstacles, line 2 (red) and the finish (green)."""
    from matplotlib.patches import Polygon

    for side in course.walls():
        ax.plot(side[:, 0], side[:, 1], color=wall[0], lw=wall[1])
    for ob in course.obstacles:
        ax.add_patch(Polygon(np.array(ob.vertices), closed=True, color=obstacle))
    for station, colour in ((course.line2_station, "red"), (course.finish_station, "green")):
        a, b = course.line_segment(station)
        ax.plot([a[0], b[0]], [a[1], b[1]], color=colour, lw=line_width)
    ax.set_aspect("equal")


class Viewer:
    """The figure and its animated artists."""

    def __init__(self, data: ReplayData) -> None:
        import matplotlib.pyplot as plt
        from matplotlib.patches import Circle

        self.data = data
        fig = plt.figure(figsize=(12, 6.5))
        gs = fig.add_gridspec(3, 2, width_ratios=[1.3, 1])
        top = fig.add_subplot(gs[:, 0])
        dev = fig.add_subplot(gs[0:2, 1])
        err = fig.add_subplot(gs[2, 1])
        self.fig = fig
        draw_course(top, data.course)
        top.set_title("top-down view")
        top.set_xlabel("x (m)")
        top.set_ylabel("y (m)")
        r = data.robot_radius
        self.robot1 = Circle((0, 0), r, color="tab:blue", alpha=0.8)
        self.robot2 = Circle((0, 0), r, color="tab:orange", alpha=0.8)
        top.add_patch(self.robot1)
        top.add_patch(self.robot2)
        (self.obj,) = top.plot([], [], color="gold", lw=6, solid_capstyle="round")
        (self.trail,) = top.plot([], [], color="tab:orange", lw=0.8, alpha=0.6)
        (self.heading,) = top.plot([], [], color="k", lw=1)
        lim = 0.09
        dev.add_patch(Circle((0, 0), 0.08, fill=False, color="0.5", ls="--"))
        (self.feasible,) = dev.plot([], [], color="red", lw=2, label="feasible set")
        (self.command,) = dev.plot(
            [], [], "o", color="white", mec="k", ms=10, label="command (xh, yh)"
        )
        (self.mismatch,) = dev.plot([], [], color="purple", lw=1.5, label="mismatch d")
        dev.set_xlim(lim, -lim)  # +xh is to the user's left
        dev.set_ylim(-lim, lim)
        dev.set_aspect("equal")
        scaled = f" (the command is {data.scale:g} x the handle)" if data.scale != 1.0 else ""
        dev.set_title("master device space" + scaled)
        dev.set_xlabel("xh (m, + left)")
        dev.set_ylabel("yh (m, + forward)")
        dev.legend(loc="lower left", fontsize=7)
        err.plot(data.t, data.ev, lw=0.8, label="ev (m/s)")
        err.plot(data.t, data.ew, lw=0.8, label="ew (rad/s)")
        err.plot(data.t, data.d, lw=0.8, label="||d|| (m)")
        if data.line2 is not None:
            err.axvline(data.line2, color="red", lw=0.8)
        self.cursor = err.axvline(0.0, color="k", lw=1)
        err.set_xlabel("t (s)")
        err.legend(loc="upper right", fontsize=7)
        self.clock = fig.suptitle(data.title)
        fig.tight_layout()

    def draw(self, k: int) -> list[Any]:
        """Move the artists to controller step ``k``."""
        d = self.data
        x1, y1, _, x2, y2, p2 = d.q[k]
        self.robot1.center = (x1, y1)
        self.robot2.center = (x2, y2)
        self.obj.set_data([x2, x1], [y2, y1])
        start = max(0, k - 5000)
        self.trail.set_data(d.q[start : k + 1 : 10, 3], d.q[start : k + 1 : 10, 4])
        self.heading.set_data([x2, x2 + 0.3 * math.cos(p2)], [y2, y2 + 0.3 * math.sin(p2)])
        ex, ey = d.efx[k], d.efy[k]
        self.feasible.set_data([-0.1 * ex, 0.1 * ex], [-0.1 * ey, 0.1 * ey])
        xh, yh = d.xh[k] / d.scale, d.yh[k] / d.scale  # the handle, as the screen draws it
        p = ex * xh + ey * yh
        self.command.set_data([xh], [yh])
        self.mismatch.set_data([p * ex, xh], [p * ey, yh])
        self.cursor.set_xdata([d.t[k], d.t[k]])
        self.clock.set_text(f"{d.title}   t = {d.t[k]:5.1f} s")
        return [
            self.robot1,
            self.robot2,
            self.obj,
            self.trail,
            self.heading,
            self.feasible,
            self.command,
            self.mismatch,
            self.cursor,
            self.clock,
        ]


def frame_steps(data: ReplayData, fps: float, speed: float) -> list[int]:
    """Controller-step indices of the frames: ``speed`` trial seconds per second at ``fps``."""
    times = np.arange(data.t[0], data.t[-1] + 1e-9, speed / fps)
    steps: list[int] = np.clip(np.searchsorted(data.t, times), 0, len(data.t) - 1).tolist()
    return steps


def render(path: str | Path, out: str | Path, fps: float = 15.0, speed: float = 2.0) -> int:
    """Render a log to a video or GIF without a display; returns the number of frames."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import animation

    target = Path(out)
    if target.exists():
        raise LogError(f"{target}: already exists (not overwritten)")
    suffix = target.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise LogError(f"{target}: the video must end in .mp4 or .gif")
    if not (fps >= 1 and speed > 0):
        raise LogError("fps: must be a whole number >= 1; speed: must be positive")
    rate = round(fps)
    ffmpeg = _ffmpeg() if suffix == ".mp4" else None
    data = load_replay(path)
    viewer = Viewer(data)
    steps = frame_steps(data, rate, speed)
    if suffix == ".gif":
        writer: animation.AbstractMovieWriter = animation.PillowWriter(fps=rate)
    else:
        matplotlib.rcParams["animation.ffmpeg_path"] = ffmpeg
        writer = animation.FFMpegWriter(
            fps=rate, codec="libx264", extra_args=["-pix_fmt", "yuv420p"]
        )
    total = len(steps)
    try:
        with writer.saving(viewer.fig, str(target), dpi=80):
            for i, k in enumerate(steps):
                viewer.draw(k)
                writer.grab_frame()
                _progress(i + 1, total)
    except BaseException:
        target.unlink(missing_ok=True)  # no half-written video left behind
        raise
    finally:
        if sys.stderr.isatty():
            sys.stderr.write("\n")
    return total


def _progress(done: int, total: int) -> None:
    """The rendering bar, on a terminal only (redrawn when the percentage moves)."""
    if not sys.stderr.isatty():
        return
    if done != total and (100 * done // total) == (100 * (done - 1) // total):
        return
    width = 30
    filled = width * done // total
    bar = "#" * filled + "." * (width - filled)
    text = f"rendering [{bar}] {100 * done // total:3d}% ({done}/{total} frames)"
    sys.stderr.write(status_line(text))
    sys.stderr.flush()


class Player:
    """Playback state of the window: position, speed, pause; driven by a timer and the keys."""

    def __init__(self, viewer: Viewer, speed: float = 1.0, interval_ms: int = 50) -> None:
        self.viewer = viewer
        t = viewer.data.t
        self.dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.002
        self.k = 0.0
        self.speed = speed
        self.paused = False
        self.interval_ms = interval_ms

    def on_key(self, key: str | None) -> None:
        """Space pauses or resumes, + (or =) doubles the speed, - halves it, Home restarts."""
        if key == " ":
            self.paused = not self.paused
        elif key in ("+", "="):
            self.speed *= 2.0
        elif key == "-":
            self.speed /= 2.0
        elif key == "home":
            self.k = 0.0

    def tick(self, _frame: int = 0) -> list[Any]:
        """Advance one timer interval (unless paused) and redraw."""
        if not self.paused:
            last = len(self.viewer.data.t) - 1
            self.k = min(self.k + self.speed * self.interval_ms / 1000.0 / self.dt, float(last))
        return self.viewer.draw(int(self.k))


def show(path: str | Path, speed: float = 1.0) -> None:
    """Play a log in a window: space pauses, + and - change the speed, Home restarts."""
    replay = load_replay(path)  # a file that cannot be shown is said first
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise LogError("no display: use --out trial.mp4 (or .gif) to render a video instead")
    import matplotlib.pyplot as plt
    from matplotlib import animation

    player = Player(Viewer(replay), speed)
    player.viewer.fig.canvas.mpl_connect("key_press_event", lambda e: player.on_key(e.key))
    anim = animation.FuncAnimation(
        player.viewer.fig, player.tick, interval=player.interval_ms, cache_frame_data=False
    )
    plt.show()
    del anim


def _ffmpeg() -> str:
    """The ffmpeg program for an .mp4: the ``video`` extra's (imageio-ffmpeg), else the system's."""
    try:
        import imageio_ffmpeg
    except ImportError:
        import shutil

        found = shutil.which("ffmpeg")
        if found is None:
            raise LogError(
                "an .mp4 needs ffmpeg: pip install 'teleop-study[video]' (or install ffmpeg), "
                "or write a .gif"
            ) from None
        return found
    return str(imageio_ffmpeg.get_ffmpeg_exe())
