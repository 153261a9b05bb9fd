"""Reading trial logs back: chosen channels of an MCAP file into numpy arrays, fast.

The reader walks the file's records front to back (it needs no index, so it also reads a file
cut off by a crash, up to its last complete chunk), decompresses each chunk once, finds the
messages of the wanted channels with a light record scan, and decodes every fixed-layout signal
channel of a chunk in one numpy gather: all its messages have the same size.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lz4.frame
import numpy as np
import zstandard
from numpy.typing import NDArray

from study.log import LogError
from study.logformat import IMAGE_TOPIC, SIGNALS, decode_image

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_METADATA, _OP_DATA_END = 0x06, 0x0C, 0x0F
_U8, _U16, _U32, _U64 = (
    struct.Struct("<B"),
    struct.Struct("<H"),
    struct.Struct("<I"),
    struct.Struct("<Q"),
)


@dataclass
class SignalData:
    """One signal channel: log times (int64 ns) and one float64 array per field."""

    topic: str
    t_ns: NDArray[np.int64]
    fields: dict[str, NDArray[np.float64]]

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        return self.fields[name]

    def __len__(self) -> int:
        return int(self.t_ns.size)


@dataclass
class LogData:
    """What :func:`read_log` found."""

    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)  #: topic -> schema name
    signals: dict[str, SignalData] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)  #: JSON channels
    images: list[tuple[int, bytes]] = field(default_factory=list)  #: camera: (capture ns, JPEG)
    complete: bool = False  #: the data section ended properly (the file was finished)
    message_count: int = 0  #: messages decoded (of the chosen channels)

    def signal(self, topic: str) -> SignalData:
        """A signal channel, or :class:`LogError` naming what the file has."""
        if topic not in self.signals:
            raise LogError(
                f"{self.path}: no channel {topic} (has: {', '.join(sorted(self.topics))})"
            )
        return self.signals[topic]

    def events(self) -> list[tuple[int, str, str]]:
        """(t_ns, event, detail) of the task events."""
        return [
            (t, m.get("event", ""), m.get("detail", ""))
            for t, m in self.messages.get("/events", [])
        ]


def _string(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    n = _U32.unpack_from(buf, pos)[0]
    return bytes(buf[pos + 4 : pos + 4 + n]).decode(), pos + 4 + n


def _map(buf: bytes | memoryview, pos: int) -> tuple[dict[str, str], int]:
    n = _U32.unpack_from(buf, pos)[0]
    end = pos + 4 + n
    pos += 4
    out = {}
    while pos < end:
        k, pos = _string(buf, pos)
        v, pos = _string(buf, pos)
        out[k] = v
    return out, end


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        return bytes(lz4.frame.decompress(data))
    raise LogError(f"unsupported chunk compression {compression!r}")


def read_log(path: str | Path, channels: Iterable[str] | None = None) -> LogData:
    """Read a log; ``channels`` limits which topics are decoded (all by default)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise LogError(f"{p}: cannot read ({exc.strerror})") from None
    if not raw.startswith(MAGIC):
        raise LogError(f"{p}: not an MCAP file")
    wanted = set(channels) if channels is not None else None
    out = LogData(p)
    chan_topic: dict[int, str] = {}
    chan_schema: dict[int, int] = {}
    schema_names: dict[int, str] = {}
    parts: dict[str, list[tuple[NDArray[np.int64], NDArray[np.float64]]]] = {}

    def records(buf: bytes, start: int, top: bool) -> None:
        pos, n = start, len(buf)
        picks: dict[int, list[int]] = {}
        mv = memoryview(buf)
        while pos + 9 <= n:
            op = buf[pos]
            length = _U64.unpack_from(buf, pos + 1)[0]
            body = pos + 9
            if body + length > n:
                break  # cut off: stop at the last complete record
            if op == _OP_MESSAGE:
                cid = _U16.unpack_from(buf, body)[0]
                lst = picks.get(cid)
                if lst is None:
                    lst = picks[cid] = []
                lst.append(body)
            elif op == _OP_CHUNK:
                q = body + 24
                size = _U64.unpack_from(buf, body + 16)[0]
                compression, q = _string(mv, q + 4)
                dlen = _U64.unpack_from(buf, q)[0]
                data = _decompress(compression, bytes(mv[q + 8 : q + 8 + dlen]), size)
                records(data, 0, False)
            elif op == _OP_SCHEMA:
                sid = _U16.unpack_from(buf, body)[0]
                schema_names[sid], _ = _string(mv, body + 2)
            elif op == _OP_CHANNEL:
                cid, sid = _U16.unpack_from(buf, body)[0], _U16.unpack_from(buf, body + 2)[0]
                topic, _ = _string(mv, body + 4)
                chan_topic[cid], chan_schema[cid] = topic, sid
            elif op == _OP_METADATA:
                name, q = _string(mv, body)
                out.metadata[name], _ = _map(mv, q)
            elif op == _OP_DATA_END and top:
                out.complete = True
                return
            pos = body + length
        if picks:
            decode(buf, picks)

    def decode(buf: bytes, picks: dict[int, list[int]]) -> None:
        u8 = np.frombuffer(buf, dtype=np.uint8)
        for cid, offsets in picks.items():
            topic = chan_topic.get(cid)
            if topic is None or (wanted is not None and topic not in wanted):
                continue
            spec = SIGNALS.get(topic)
            out.message_count += len(offsets)
            if spec is not None:
                o = np.asarray(offsets, dtype=np.int64)[:, None]
                t = u8[o + np.arange(6, 14)].copy().view("<i8").ravel()
                k = len(spec.fields)
                vals = u8[o + np.arange(26, 26 + 8 * k)].copy().view("<f8").reshape(-1, k)
                parts.setdefault(topic, []).append((t, vals))
            elif topic == IMAGE_TOPIC:
                for b in offsets:
                    length = _U64.unpack_from(buf, b - 8)[0]
                    try:
                        stamp, _, jpeg, _ = decode_image(bytes(buf[b + 22 : b + length]))
                    except (ValueError, struct.error):
                        raise LogError(f"{p}: a damaged camera picture") from None
                    out.images.append((stamp, jpeg))
            else:
                lst = out.messages.setdefault(topic, [])
                for b in offsets:
                    length = _U64.unpack_from(buf, b - 8)[0]
                    t = _U64.unpack_from(buf, b + 6)[0]
                    lst.append((t, json.loads(bytes(buf[b + 22 : b + length]))))

    records(raw, len(MAGIC), True)
    for cid, topic in chan_topic.items():
        out.topics[topic] = schema_names.get(chan_schema[cid], "")
    for topic, chunks in parts.items():
        spec = SIGNALS[topic]
        t = np.concatenate([c[0] for c in chunks])
        v = np.concatenate([c[1] for c in chunks])
        out.signals[topic] = SignalData(
            topic, t, {f: v[:, i].copy() for i, f in enumerate(spec.fields)}
        )
    for topic in SIGNALS:
        if topic in out.topics and topic not in out.signals and (wanted is None or topic in wanted):
            k = len(SIGNALS[topic].fields)
            out.signals[topic] = SignalData(
                topic, np.zeros(0, np.int64), {f: np.zeros(0) for f in SIGNALS[topic].fields[:k]}
            )
    return out
