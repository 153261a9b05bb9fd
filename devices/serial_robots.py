"""The real robots' drive: two Arduino Uno robots, one serial port (XBee radio) each.

:class:`RobotLink` speaks the frame of :mod:`devices.robot_link` to one robot over pyserial: a
command becomes two wheel levels, is sent with the next sequence number, and the robot's
acknowledgements are read back without blocking. The link is dead when the port takes no data
for ``write_timeout_s`` (the radio's buffer full) or when no acknowledgement has come for
``ack_timeout_s``; the driver then
says so in :meth:`RobotLink.fault`, which the trial loop polls, and the attempt ends aborted with
that reason. :class:`SerialRobots` is the loop's RobotDrive over two links; it commands both
robots to stop on every way out (the loop's end, :meth:`close`, and the firmware's own 100 ms
watchdog when the host is gone).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from devices.robot_link import AckReader, encode, level
from devices.robot_model import DriveGeometry


class LinkError(RuntimeError):
    """A robot's serial port cannot be used (missing, busy, not a serial device)."""


class RobotLink:
    """The radio link to one robot."""

    def __init__(
        self,
        port: str,
        geometry: DriveGeometry,
        *,
        baud: int = 57600,
        ack_timeout_s: float = 0.1,
        write_timeout_s: float = 0.02,
        max_in_flight: int = 4,
        clock: Callable[[], float] = time.monotonic,
        opener: Callable[..., Any] | None = None,
    ) -> None:
        import serial  # pyserial

        self.port_name = port
        self.geometry = geometry
        self.ack_timeout_s = ack_timeout_s
        self._clock = clock
        try:
            self.port = (opener or serial.Serial)(port, baud, timeout=0, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"robot port {port}: cannot open ({exc})") from None
        # Frames are written to the (non-blocking) descriptor directly: pyserial's own write
        # timeout also fires when the process was merely descheduled during a write that went
        # through, and its non-blocking write spins while the port is full.
        fileno = getattr(self.port, "fileno", None)
        fd = fileno() if fileno is not None else None
        self._write: Callable[[bytes], int | None] = (
            self.port.write if fd is None else lambda data: os.write(fd, data)
        )
        self.write_timeout_s = write_timeout_s
        self.max_in_flight = max_in_flight
        self.held = 0  #: commands not sent because ``max_in_flight`` frames were unanswered
        self._full_since: float | None = None  # when the port last started refusing data
        self._serial = serial
        self._acks = AckReader()
        self.seq = 0
        self.sent = 0
        self.acked = 0
        self.last_ack_seq: int | None = None
        self._last_ack_t = clock()
        self._fault: str | None = None
        self._sent_t = [0.0] * 256  # when each sequence number last went out
        self._last_send_t = -float("inf")
        self.round_trips: deque[float] = deque(maxlen=2000)  #: s, frame out to its ack back

    def in_flight(self) -> int:
        """Frames sent whose acknowledgement (or a later frame's) has not come back."""
        if self.last_ack_seq is None:
            return min(self.sent, 255)
        return (self.seq - 1 - self.last_ack_seq) & 0xFF

    def send_levels(self, left: int, right: int) -> None:
        """Send one command frame (levels, per mille of full wheel speed); held back while
        ``max_in_flight`` frames are unanswered and the oldest of them went out less than a
        quarter of the acknowledgement timeout ago. The next command then goes out when the
        robot has caught up: a robot (or a radio) that takes the frames slower than they are sent
        gets the newest command late by at most that many frames, rather than a queue of old
        ones it works through seconds behind."""
        if self._fault is not None:
            return
        if self.in_flight() >= self.max_in_flight:
            self.poll()  # (only here: acknowledgements are read after every frame sent)
        if self.in_flight() >= self.max_in_flight:
            oldest = self._sent_t[(self.seq - self.in_flight()) & 0xFF]
            if self._clock() - oldest < 0.25 * self.ack_timeout_s:
                self.held += 1
                return
        frame = encode(self.seq, left, right)
        try:
            n = self._write(frame)
        except BlockingIOError:
            n = 0
        except (self._serial.SerialException, OSError) as exc:
            self._fault = f"robot link {self.port_name}: lost ({exc})"
            return
        now = self._clock()
        if n is not None and n < len(frame):  # the port is full (a partial frame is resynced)
            if self._full_since is None:
                self._full_since = now
            elif now - self._full_since > self.write_timeout_s:
                self._fault = (
                    f"robot link {self.port_name}: the port took no data for "
                    f"{1000 * (now - self._full_since):.0f} ms (the radio is not taking data)"
                )
            return
        self._full_since = None
        if now - self._last_send_t > self.ack_timeout_s:
            # the first frame after a pause (between trials): its acknowledgement is awaited from
            # now, not from the last one before the pause
            self._last_ack_t = max(self._last_ack_t, now)
        self._last_send_t = now
        self._sent_t[self.seq] = now
        self.seq = (self.seq + 1) & 0xFF
        self.sent += 1
        self.poll()

    def send(self, v: float, w: float) -> None:
        """Command forward speed v (m/s) and turn rate w (rad/s)."""
        g = self.geometry
        left, right = g.wheel_speeds(v, w)
        lim = g.wheel_speed_limit
        self.send_levels(level(left, lim), level(right, lim))

    def poll(self) -> None:
        """Read the acknowledgements that have come back."""
        if self._fault is not None:
            return
        try:
            waiting = self.port.in_waiting
            data = self.port.read(waiting) if waiting else b""
        except (self._serial.SerialException, OSError) as exc:
            self._fault = f"robot link {self.port_name}: lost ({exc})"
            return
        seen = self._acks.feed(data)
        if seen:
            now = self._clock()
            self.acked += len(seen)
            self.last_ack_seq = seen[-1]
            self._last_ack_t = now
            sent_t = self._sent_t
            self.round_trips.extend(now - sent_t[s] for s in seen)

    def fault(self) -> str | None:
        """Why the link is dead, else None."""
        if self._fault is None and self.sent:
            quiet = self._clock() - self._last_ack_t
            if quiet > self.ack_timeout_s:
                self._fault = (
                    f"robot link {self.port_name}: no acknowledgement for {1000 * quiet:.0f} ms"
                )
        return self._fault

    def stop(self) -> None:
        """Command the robot to stand still (sent even on a faulty link: it may get through)."""
        fault, self._fault = self._fault, None
        for _ in range(3):
            try:
                self._write(encode(self.seq, 0, 0))
            except (self._serial.SerialException, OSError):
                break
            self._sent_t[self.seq] = self._clock()
            self.seq = (self.seq + 1) & 0xFF
        self._fault = fault

    def close(self) -> None:
        """Stop the robot and release the port."""
        self.stop()
        with contextlib.suppress(self._serial.SerialException, OSError):
            self.port.close()


class SerialRobots:
    """RobotDrive over the two robots' links (robot 1 the fore-running, robot 2 the camera)."""

    def __init__(self, robot1: RobotLink, robot2: RobotLink) -> None:
        self.links = (robot1, robot2)

    def send(self, now_ns: int, u: tuple[float, float, float, float]) -> None:
        v1, w1, v2, w2 = u
        self.links[0].send(v1, w1)
        self.links[1].send(v2, w2)

    def stop(self, now_ns: int) -> None:
        for link in self.links:
            link.stop()

    def fault(self) -> str | None:
        for link in self.links:
            why = link.fault()
            if why is not None:
                return why
        return None

    def close(self) -> None:
        for link in self.links:
            link.close()
