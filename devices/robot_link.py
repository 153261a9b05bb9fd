"""The radio link to one robot: the command frame, its acknowledgement, and the PWM levels.

One robot per serial port (an XBee PRO in transparent mode at 57600 baud 8N1: 5760 bytes/s,
11.5 bytes per 2 ms). A command frame is 7 bytes: 7 x 10 bits / 57600 baud = 1.215 ms, 61 % of a
2 ms cycle at 500 Hz:

    offset  size  field
    0       1     START = 0xA5
    1       1     sequence number, 0-255, wrapping
    2       2     left wheel level, int16 little-endian, -1000..1000 (per mille of full speed)
    4       2     right wheel level, int16 little-endian
    6       1     CRC-8 (polynomial 0x07, initial 0x00, no reflection) of bytes 1-5

The firmware answers every valid frame with a 3-byte acknowledgement ``ACK = 0x5A, sequence,
CRC-8 of the sequence``, drives each motor amplifier's PWM duty from its level (50 % is standing
still, 10 % and 90 % are full speed backwards and forwards: the amplifiers' velocity mode), and
stops both motors (50 %) when no valid frame has come for 100 ms. See docs/robot-link.md.
"""

from __future__ import annotations

import math
import struct

START = 0xA5
ACK = 0x5A
FRAME_SIZE = 7
ACK_SIZE = 3
LEVEL_MAX = 1000  #: a level of 1000 is the wheel-speed limit
BAUD = 57600
BITS_PER_BYTE = 10  #: 8N1: start bit, 8 data bits, stop bit

_FRAME = struct.Struct("<BBhhB")


def _table() -> tuple[int, ...]:
    out = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        out.append(crc)
    return tuple(out)


CRC8_TABLE = _table()


def crc8(data: bytes) -> int:
    """CRC-8 (polynomial x^8 + x^2 + x + 1, 0x07; initial value 0; MSB first)."""
    crc = 0
    for b in data:
        crc = CRC8_TABLE[crc ^ b]
    return crc


def level(wheel_speed: float, limit: float) -> int:
    """A wheel speed (rad/s) as a level, -1000..1000 of ``limit`` (clipped; nan is 0)."""
    if not math.isfinite(wheel_speed):
        return 0
    k = round(LEVEL_MAX * wheel_speed / limit)
    return LEVEL_MAX if k > LEVEL_MAX else -LEVEL_MAX if k < -LEVEL_MAX else k


def encode(seq: int, left: int, right: int) -> bytes:
    """The 7-byte command frame."""
    body = _FRAME.pack(START, seq & 0xFF, left, right, 0)[1:6]
    return bytes((START,)) + body + bytes((crc8(body),))


def decode(frame: bytes) -> tuple[int, int, int] | None:
    """(sequence, left, right) of a 7-byte frame, or None if it is not one (start byte, CRC)."""
    if len(frame) != FRAME_SIZE or frame[0] != START or crc8(frame[1:6]) != frame[6]:
        return None
    _, seq, left, right, _ = _FRAME.unpack(frame)
    return seq, left, right


def ack(seq: int) -> bytes:
    """The acknowledgement of frame ``seq``."""
    return bytes((ACK, seq & 0xFF, crc8(bytes((seq & 0xFF,)))))


class AckReader:
    """Finds acknowledgements in the bytes coming back from a robot (resynchronising after
    garbage): :meth:`feed` returns the sequence numbers acknowledged."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[int]:
        buf = self._buf
        buf += data
        seen = []
        while len(buf) >= ACK_SIZE:
            if buf[0] == ACK and crc8(bytes((buf[1],))) == buf[2]:
                seen.append(buf[1])
                del buf[:ACK_SIZE]
            else:
                del buf[0]
        return seen


NEUTRAL = 128  #: compare value of a standing motor (50 % duty)


def duty(level_value: int) -> int:
    """The 8-bit PWM compare value the firmware sets for a level: 128 + 102 level / 1000 with C's
    integer division (towards zero), so 26 (10 %) to 230 (90 %), 128 standing still."""
    magnitude = abs(level_value) * 102 // 1000
    return NEUTRAL + (magnitude if level_value >= 0 else -magnitude)


def link_share(rate_hz: float, baud: int = BAUD) -> float:
    """Share of the link's capacity the command frames use at ``rate_hz``."""
    return rate_hz * FRAME_SIZE * BITS_PER_BYTE / baud
