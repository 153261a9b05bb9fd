"""The memory the trial loop and the participant's window share, slot by slot.

Two arrays of doubles, each written by one side only, each guarded by a sequence number (odd
while a write is under way: a seqlock), so neither side ever waits for the other:

- ``VIEW`` (loop -> window): the camera frame at 30 Hz, the visual cue at 10 Hz, the haptic force
  (for a substitute display), the phase of the session;
- ``PICTURE`` (loop -> window, the real rig): the webcam's latest picture, BGR bytes at the
  view's size, guarded by its own sequence number in ``VIEW`` (:func:`write_picture`);
- ``INPUT`` (window -> loop): the participant's command (xh, yh) at the window's input rate, the
  frames drawn, and whether the window was closed.
"""

from __future__ import annotations

from typing import Any

# VIEW slots
SEQ = 0
PHASE = 1  #: 0 between trials, 1 a trial runs
VIEW_T = 2  #: s, trial time of the camera frame
CAM_X, CAM_Y, CAM_H = 3, 4, 5  #: the camera robot (robot 2): m, m, rad
R1_X, R1_Y, R1_H = 6, 7, 8  #: the fore-running robot (robot 1)
CUE_T = 9  #: s, trial time of the cue
CUE_EFX, CUE_EFY, CUE_XH, CUE_YH = 10, 11, 12, 13
CUE_SHOWN = 14  #: 1 in V conditions
FORCE_X, FORCE_Y = 15, 16  #: N, the haptic force (for a substitute display)
TRIAL = 17  #: counts the trials begun (the window restarts its input script on a new one)
PICTURE_SEQ = 18  #: the camera picture's own sequence number (odd while it is being copied)
PICTURES = 19  #: camera pictures written so far (0: none yet; the real rig's camera)
VIEW_SIZE = 20

# INPUT slots (SEQ = 0 as well)
XH, YH = 1, 2  #: m, the command in the master device's plane
CLOSED = 3  #: 1 once the participant closed the window
FRAMES = 4  #: frames drawn so far
READY = 5  #: 1 once the window is up
ENGAGED = 6  #: 1 while the participant holds the command (mouse button down, stick off centre)
INPUT_SIZE = 7


def write(arr: Any, values: dict[int, float]) -> None:
    """Write ``values`` (slot -> value) under the sequence number."""
    arr[SEQ] += 1.0  # odd: a write is under way
    for k, v in values.items():
        arr[k] = v
    arr[SEQ] += 1.0


#: Retries of a read before it gives up waiting for a consistent snapshot: a writer that died
#: in the middle of a write leaves the sequence number odd for ever, and the reader (the 1 kHz
#: loop, or the window) must not hang on it.
RETRIES = 1000


def read(arr: Any, slots: tuple[int, ...]) -> tuple[float, ...]:
    """A consistent snapshot of ``slots`` (retried while a write is under way; after
    :data:`RETRIES` the values as they are, whose writer is gone)."""
    for _ in range(RETRIES):
        s0 = arr[SEQ]
        out = tuple(arr[k] for k in slots)
        if s0 == arr[SEQ] and int(s0) % 2 == 0:
            return out
    return tuple(arr[k] for k in slots)


def write_picture(view: Any, buf: Any, image: Any) -> None:
    """Copy a BGR picture (bytes of the view's size) into ``buf`` under ``PICTURE_SEQ``."""
    view[PICTURE_SEQ] += 1.0
    memoryview(buf).cast("B")[:] = memoryview(image).cast("B")
    view[PICTURE_SEQ] += 1.0
    view[PICTURES] += 1.0


def read_picture(view: Any, buf: Any) -> bytes | None:
    """A consistent copy of the picture, or None (none yet, or it was being written: the window
    then keeps the last one it drew)."""
    s0 = view[PICTURE_SEQ]
    if view[PICTURES] == 0.0 or int(s0) % 2:
        return None
    data = bytes(buf)
    return data if view[PICTURE_SEQ] == s0 else None
