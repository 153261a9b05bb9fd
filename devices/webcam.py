"""The first-person-view webcam (a Logitech C170 on the camera robot in the seed) through OpenCV.

OpenCV (``pip install 'teleop-study[camera]'``, the headless build) opens the device, or a video
file standing in for it. A capture thread of its own reads frames as they come (30 Hz), scales
them to the participant's view and compresses each to JPEG, so the trial loop never waits for the
camera: :meth:`Webcam.frame` hands it the latest picture (to the participant's screen) and
:meth:`Webcam.latest` the latest JPEG with its capture time (to the log, as a
``foxglove_msgs/msg/CompressedImage``). OpenCV releases Python's lock while it reads, scales and
encodes, so the thread takes little from the loop.

A video file plays at its own frame rate (as a camera would deliver it) and, when it ends, starts
again (``loop=True``) or leaves the camera without frames: after ``stale_s`` without a new frame
:meth:`Webcam.fault` says so, and the trial loop ends the attempt.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

from devices.sim.participant import C170_HORIZONTAL_FOV


class CameraError(RuntimeError):
    """The camera cannot be used (OpenCV missing, no such device or file)."""


class Shot(NamedTuple):
    """One captured frame."""

    seq: int  #: counts the frames captured since the camera opened (from 1)
    t_ns: int  #: capture time on the host's monotonic clock
    image: Any  #: HxWx3 uint8, BGR (OpenCV's order), at the view's size
    jpeg: bytes


def _cv2() -> Any:
    try:
        import cv2
    except ImportError as exc:
        raise CameraError(
            f"OpenCV is missing ({exc}); pip install 'teleop-study[camera]'"
        ) from None
    return cv2


class Webcam:
    """Camera: a webcam (``source`` an index like 0 or a device path like /dev/video0) or a
    video file standing in for one."""

    def __init__(
        self,
        source: int | str,
        *,
        size: tuple[int, int] = (640, 480),
        rate_hz: int = 30,
        jpeg_quality: int = 80,
        horizontal_fov: float = C170_HORIZONTAL_FOV,
        loop: bool = False,
        stale_s: float = 0.5,
        clock: Any = time.monotonic_ns,
    ) -> None:
        cv2 = _cv2()
        self._cv2 = cv2
        self.source = source
        self.size = size
        self.rate_hz = rate_hz
        self.horizontal_fov = horizontal_fov
        self.jpeg_quality = jpeg_quality
        self.stale_s = stale_s
        self._clock = clock
        self.is_file = isinstance(source, str) and Path(source).is_file()
        if isinstance(source, str) and not self.is_file and not source.startswith("/dev/"):
            raise CameraError(f"camera {source}: no such device or video file")
        cap = cv2.VideoCapture(source)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"camera {source}: cannot open")
        if not self.is_file:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
            cap.set(cv2.CAP_PROP_FPS, rate_hz)
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not a queue of old ones
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.file_fps = fps if self.is_file and math.isfinite(fps) and fps > 0 else float(rate_hz)
        self.loop = loop
        self._cap = cap
        self._lock = threading.Lock()
        self._shot: Shot | None = None
        self._error: str | None = None
        self._stop = threading.Event()
        self.captured = 0
        self.encode_s = 0.0  #: total time spent scaling and compressing (the thread's)
        self._opened_ns = clock()
        self._thread = threading.Thread(target=self._run, name="camera", daemon=True)
        self._thread.start()

    # --- capture thread -------------------------------------------------------------------------
    def _run(self) -> None:
        cv2, cap = self._cv2, self._cap
        params = [int(cv2.IMWRITE_JPEG_QUALITY), int(self.jpeg_quality)]
        period = 1.0 / self.file_fps
        next_t = time.perf_counter()
        try:
            while not self._stop.is_set():
                ok, img = cap.read()
                if not ok and self.is_file and self.loop:
                    cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    ok, img = cap.read()
                if not ok:
                    self._error = f"camera {self.source}: no more frames"
                    return
                t_ns = self._clock()
                t0 = time.perf_counter()
                if (img.shape[1], img.shape[0]) != self.size:
                    img = cv2.resize(img, self.size, interpolation=cv2.INTER_AREA)
                ok, buf = cv2.imencode(".jpg", img, params)
                self.encode_s += time.perf_counter() - t0
                if not ok:
                    self._error = f"camera {self.source}: JPEG compression failed"
                    return
                self.captured += 1
                shot = Shot(self.captured, t_ns, img, buf.tobytes())
                with self._lock:
                    self._shot = shot
                if self.is_file:  # a file plays at its own rate, as the camera would
                    next_t += period
                    wait = next_t - time.perf_counter()
                    if wait > 0:
                        self._stop.wait(wait)
                    else:
                        next_t = time.perf_counter()
        except Exception as exc:  # a device unplugged mid-read: the loop is told through fault()
            self._error = f"camera {self.source}: {exc}"

    # --- the loop's side ------------------------------------------------------------------------
    def latest(self) -> Shot | None:
        """The latest frame, or None before the first."""
        with self._lock:
            return self._shot

    def frame(self, now_ns: int) -> object:
        """The latest picture (BGR, the view's size), or None before the first frame."""
        shot = self.latest()
        return None if shot is None else shot.image

    def fault(self) -> str | None:
        """Why the camera gives no pictures, else None."""
        if self._error is not None:
            return self._error
        shot = self.latest()
        last = shot.t_ns if shot is not None else self._opened_ns
        quiet = (self._clock() - last) * 1e-9
        if quiet > self.stale_s + (2.0 if shot is None else 0.0):  # a device takes a while
            return f"camera {self.source}: no frame for {1000 * quiet:.0f} ms"
        return None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._cap.release()


def decode_jpeg(data: bytes) -> Any:
    """A JPEG back to a BGR image (tests, replays)."""
    import numpy as np

    cv2 = _cv2()
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise CameraError("not a JPEG image")
    return img
