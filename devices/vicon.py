"""VICON motion capture through the Vicon Tracker UDP object stream (no SDK: standard sockets).

Tracker sends one UDP datagram per frame (240 Hz in the seed), little-endian:

    FrameNumber   uint32
    ItemsInBlock  uint8
    then per item:
      ItemID        uint8    (0: an object)
      ItemDataSize  uint16   (72 for an object: the fields below)
      ItemName      char[24] (NUL-padded)
      TransX/Y/Z    float64  mm, in the Tracker's world frame
      RotX/Y/Z      float64  rad, the object's rotation as Euler angles (X, then Y, then Z)

For robots on the floor RotX and RotY are near zero and RotZ is the yaw. The driver converts mm to
m, takes the yaw, and reports an object that is missing from a frame, or reported at exactly
zero (what Tracker sends for an occluded object), as a dropout (``valid = False``), never as a
pose at the origin. Duplicated and late datagrams (a frame number not newer than the last) are
dropped. The time of a frame comes from its frame number, n / rate, plus the clock offset: the
smallest (arrival - n / rate) seen over the last second (a frame arrives no earlier than it was
taken, and the least delayed one says best when that was), so network jitter and reordering do not
move a frame's time, no frame is timed after its arrival, and a Tracker clock a little fast or
slow is followed within a second. Arrivals are read on the host's clock (the loop's ``now`` is
its schedule's time, which runs behind the clock while the loop is late): the trial's time 0 on
that clock is set at the first drain after :meth:`ViconTracker.restart`.
"""

from __future__ import annotations

import math
import socket
import struct
import time
from collections import deque
from collections.abc import Callable

from devices.interfaces import PoseFrame

HEADER = struct.Struct("<IB")
ITEM_HEADER = struct.Struct("<BH")
OBJECT = struct.Struct("<24s6d")
OBJECT_ID = 0


class ViconError(RuntimeError):
    """The stream cannot be received (port in use, bad address)."""


def parse(data: bytes) -> tuple[int, dict[str, tuple[float, float, float] | None]] | None:
    """(frame number, {object name: (x m, y m, yaw rad) or None if occluded}) of a datagram,
    or None when it is not a Tracker object datagram."""
    if len(data) < HEADER.size:
        return None
    frame, count = HEADER.unpack_from(data, 0)
    objects: dict[str, tuple[float, float, float] | None] = {}
    at = HEADER.size
    for _ in range(count):
        if at + ITEM_HEADER.size > len(data):
            return None
        item, size = ITEM_HEADER.unpack_from(data, at)
        at += ITEM_HEADER.size
        if at + size > len(data):
            return None
        if item == OBJECT_ID and size >= OBJECT.size:
            raw, tx, ty, tz, rx, ry, rz = OBJECT.unpack_from(data, at)
            name = raw.split(b"\0", 1)[0].decode("utf-8", "replace")
            values = (tx, ty, tz, rx, ry, rz)
            if all(v == 0.0 for v in values) or not all(math.isfinite(v) for v in values):
                objects[name] = None  # occluded
            else:
                objects[name] = (tx / 1000.0, ty / 1000.0, rz)
        at += size
    return frame, objects


def pack(
    frame: int, objects: dict[str, tuple[float, float, float] | None], height: float = 0.0
) -> bytes:
    """A datagram as Tracker sends it (for tests and replays): poses in m and rad at ``height``
    m above the floor (the markers'), None for an occluded object (sent as zeros)."""
    out = [HEADER.pack(frame & 0xFFFFFFFF, len(objects))]
    for name, pose in objects.items():
        x, y, yaw = pose if pose is not None else (0.0, 0.0, 0.0)
        scale = 1000.0 if pose is not None else 0.0
        body = OBJECT.pack(name.encode()[:24], x * scale, y * scale, height * scale, 0.0, 0.0, yaw)
        out.append(ITEM_HEADER.pack(OBJECT_ID, len(body)) + body)
    return b"".join(out)


class ViconTracker:
    """MotionCapture from a Vicon Tracker UDP stream: ``names`` are the Tracker's object names
    of robot 1 and robot 2."""

    def __init__(
        self,
        names: tuple[str, str],
        *,
        host: str = "0.0.0.0",
        port: int = 51001,
        rate_hz: int = 240,
        sock: socket.socket | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.names = names
        self.rate_hz = rate_hz
        self._clock = clock
        self._epoch: int | None = None  # the trial's time 0 on the clock
        if sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind((host, port))
            except OSError as exc:
                sock.close()
                raise ViconError(
                    f"vicon: cannot receive on {host}:{port} ({exc.strerror})"
                ) from None
        sock.setblocking(False)
        self.sock = sock
        self._last: int | None = None
        # (frame number, arrival ns - its n / rate) of the newest frame of each recent batch
        self._offsets: deque[tuple[int, int]] = deque()
        self.received = 0
        self.dropped_late = 0

    def drain_into(self, now_ns: int, sink: Callable[[PoseFrame], None]) -> None:
        batch: list[tuple[int, dict[str, tuple[float, float, float] | None]]] = []
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            parsed = parse(data)
            if parsed is None:
                continue
            frame = parsed[0]
            if self._last is not None and frame <= self._last:
                self.dropped_late += 1  # a duplicate, or later than a newer frame
                continue
            self._last = frame
            batch.append(parsed)
        clock_now = self._clock()
        if self._epoch is None:
            self._epoch = clock_now - now_ns
        if not batch:
            return
        arrived = clock_now - self._epoch  # in trial time; later than now_ns while the loop lags
        self.received += len(batch)
        newest = batch[-1][0]  # frame numbers rise through a batch (older ones were dropped)
        rate = self.rate_hz
        offsets = self._offsets
        candidate = (
            arrived - newest * 1_000_000_000 // rate
        )  # the newest came by now, at the latest
        while offsets and offsets[-1][1] >= candidate:
            offsets.pop()  # a smaller offset makes the larger, older ones irrelevant
        offsets.append((newest, candidate))
        while newest - offsets[0][0] > rate:
            offsets.popleft()  # older than a second
        offset = offsets[0][1]  # the smallest of the last second
        n1, n2 = self.names
        for frame, objects in batch:
            t_ns = offset + frame * 1_000_000_000 // rate
            for robot, name in ((1, n1), (2, n2)):
                pose = objects.get(name)
                if pose is None:
                    sink(PoseFrame(robot, t_ns, math.nan, math.nan, math.nan, False))
                else:
                    sink(PoseFrame(robot, t_ns, pose[0], pose[1], pose[2], True))

    def restart(self) -> int:
        """A new trial (its clock starts again at 0): drop the datagrams waiting since the last
        one and time the next frame from its arrival. Returns how many were dropped."""
        self._offsets.clear()
        self._epoch = None
        n = 0
        while True:
            try:
                self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return n
            n += 1

    def poll(self, now_ns: int) -> list[PoseFrame]:
        out: list[PoseFrame] = []
        self.drain_into(now_ns, out.append)
        return out

    def close(self) -> None:
        self.sock.close()
