"""Reading trial logs back: chosen channels of an MCAP file into numpy arrays, fast.

The reader walks the file's records front to back (it needs no index, so it also reads a file
cut off by a crash, up to its last complete chunk), decompresses each chunk once, finds the
messages of the wanted channels with a light record scan, and decodes every fixed-layout signal
channel of a chunk in one numpy gather: all its messages have the same size.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lz4.frame
import numpy as np
import zstandard
from numpy.typing import NDArray

from study.log import LogError
from study.logformat import (
    CLOCK_METADATA,
    CONTROLLER_INPUTS,
    FORMAT_METADATA,
    IMAGE_TOPIC,
    PRIMITIVES,
    decode_image,
)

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
    """One signal channel: log times (int64 ns) and one float64 array per field (``types``:
    each field's type in the file, ``float32`` for most)."""

    topic: str
    t_ns: NDArray[np.int64]
    fields: dict[str, NDArray[np.float64]]
    types: dict[str, str] = field(default_factory=dict)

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
    #: wall-clock ns of trial time 0 (every time above is trial time: log time minus this)
    start_ns: int = 0
    message_count: int = 0  #: messages decoded (of the chosen channels)
    format: int = 1  #: the log format (docs/log-format.md; 1 for files without the record)

    def signal(self, topic: str) -> SignalData:
        """A signal channel, or :class:`LogError` naming what the file has."""
        if topic not in self.signals:
            raise LogError(
                f"{self.path}: no channel {topic} (has: {', '.join(sorted(self.topics))})"
            )
        return self.signals[topic]

    def estimate(self) -> SignalData:
        """The pose estimate the controller used at each of its steps (``x1 y1 phi1 x2 y2 phi2
        phi2_rate``): in ``/controller`` (format 2), or ``/estimate`` (format 1)."""
        if self.format < 2:
            return self.signal("/estimate")
        ctl = self.signal("/controller")
        names = CONTROLLER_INPUTS[:7]
        return SignalData(
            "/controller", ctl.t_ns, {f: ctl[f] for f in names}, {f: ctl.types[f] for f in names}
        )

    def events(self) -> list[tuple[int, str, str]]:
        """(t_ns, event, detail) of the task events."""
        return [
            (t, m.get("event", ""), m.get("detail", ""))
            for t, m in self.messages.get("/events", [])
        ]


#: numpy's type for each ros2msg primitive a signal channel may use.
_NUMPY = {name: np.dtype("<" + code) for name, (code, _) in PRIMITIVES.items()}


def _layout(encoding: str, data: bytes) -> np.dtype | None:
    """The record type of a flat ros2msg schema (one primitive per line, no padding needed),
    or None for any other schema. Logs say their own layout, so every format reads."""
    if encoding != "ros2msg":
        return None
    try:
        lines = [line.split() for line in data.decode().splitlines() if line.strip()]
    except UnicodeDecodeError:
        return None
    if not lines or any(len(w) != 2 or w[0] not in _NUMPY for w in lines):
        return None
    offset, names, types = 0, [], []
    for kind, name in lines:
        t = _NUMPY[kind]
        if offset % t.itemsize:
            return None  # CDR would pad here: not a layout the project writes
        names.append(name)
        types.append(t)
        offset += t.itemsize
    if len(set(names)) != len(names):
        return None
    return np.dtype({"names": names, "formats": types})


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        return bytes(lz4.frame.decompress(data))
    raise LogError(f"unsupported chunk compression {compression!r}")


class _DamageError(Exception):
    """Raised inside the walk: what is wrong, at which byte of the file."""

    def __init__(self, offset: int, what: str) -> None:
        super().__init__(what)
        self.offset, self.what = offset, what


#: Walk each chunk's records compiled (:func:`study.kernel.records.scan`); False walks them in
#: Python, one record at a time (the reference the tests hold the compiled walk to).
COMPILED_WALK = True

#: The record kinds of MCAP version 0 (any other opcode in one of the project's logs is damage).
_KNOWN = frozenset(range(0x01, 0x10))
_FOOTER_SIZE = 9 + 20  # opcode, length, summary start, summary offset start, summary CRC


def read_log(path: str | Path, channels: Iterable[str] | None = None) -> LogData:
    """Read a log; ``channels`` limits which topics are decoded (all by default).

    Every check MCAP offers is made: each chunk's CRC and size after decompression, the data
    section's CRC and the summary's CRC when the file is finished, every record inside its
    bounds, known kinds only, messages of registered channels of the right size. Any damage is
    a :class:`LogError` naming the file, the byte offset and what is wrong, never numbers. A
    file cut off by a crash (it lacks the closing magic) reads up to its last complete record
    and says so (``complete`` False)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise LogError(f"{p}: cannot read ({exc.strerror})") from None
    if not raw.startswith(MAGIC):
        raise LogError(f"{p}: not an MCAP file")
    try:
        return _read(p, raw, set(channels) if channels is not None else None)
    except _DamageError as d:
        raise LogError(f"{p}: damaged at byte {d.offset}: {d.what}") from None


def _read(p: Path, raw: bytes, wanted: set[str] | None) -> LogData:
    out = LogData(p)
    finished = len(raw) >= len(MAGIC) * 2 + _FOOTER_SIZE and raw.endswith(MAGIC)
    chan_topic: dict[int, str] = {}
    chan_schema: dict[int, int] = {}
    schema_names: dict[int, str] = {}
    schema_layouts: dict[int, np.dtype | None] = {}
    layouts: dict[int, np.dtype] = {}  # channel -> record type, for the signal channels
    parts: dict[str, list[tuple[NDArray[np.int64], NDArray[Any]]]] = {}
    data_end: list[int] = []  # the DataEnd record's offset and CRC, once found

    def text(buf: bytes | memoryview, pos: int, end: int, base: int) -> tuple[str, int]:
        if pos + 4 > end:
            raise _DamageError(base + pos, "a string runs past its record")
        n = _U32.unpack_from(buf, pos)[0]
        if pos + 4 + n > end:
            raise _DamageError(base + pos, "a string runs past its record")
        try:
            return bytes(buf[pos + 4 : pos + 4 + n]).decode(), pos + 4 + n
        except UnicodeDecodeError:
            raise _DamageError(base + pos, "a string that is not UTF-8") from None

    def records(buf: bytes, start: int, top: bool, base: int) -> None:
        """Walk the records of ``buf`` from ``start`` (the file itself, or a chunk's records
        whose first byte is at file offset ``base``)."""
        pos, n = start, len(buf)
        picks: dict[int, list[int]] = {}
        mv = memoryview(buf)
        first = top
        while pos < n:
            if pos + 9 > n:
                if top and not finished:
                    return  # cut off inside a record's head
                raise _DamageError(base + pos, "a record cut short")
            op = buf[pos]
            length = _U64.unpack_from(buf, pos + 1)[0]
            body = pos + 9
            end = body + length
            if op not in _KNOWN:
                raise _DamageError(base + pos, f"unknown record kind 0x{op:02x}")
            if first and op != _OP_HEADER:
                raise _DamageError(base + pos, "the file does not start with a header")
            first = False
            if end > n:
                if top and not finished:
                    break  # cut off by a crash: stop at the last complete record
                raise _DamageError(base + pos, f"a record (kind 0x{op:02x}) runs past its end")
            if op == _OP_MESSAGE:
                if length < 22:
                    raise _DamageError(base + pos, "a message record too short")
                cid = _U16.unpack_from(buf, body)[0]
                if cid not in chan_topic:
                    raise _DamageError(base + pos, f"a message of unknown channel {cid}")
                lst = picks.get(cid)
                if lst is None:
                    lst = picks[cid] = []
                lst.append(body)
            elif handle(buf, mv, op, pos, body, end, length, top, base):
                break
            pos = end
        if picks:
            decode(buf, picks, base)

    def chunk_records(buf: bytes, base: int) -> None:
        """:func:`records` of a chunk's bytes, the same checks in the same order, with the walk
        compiled (a chunk holds thousands of message records, and little else): the scan
        finds every record, the messages are checked and gathered with numpy, and the other
        records (schemas, channels: they may define the channels of later messages) go
        through :func:`handle` in their place."""
        from study.kernel.records import SCAN_CUT, SCAN_OK, SCAN_UNKNOWN, scan

        u8 = np.frombuffer(buf, dtype=np.uint8)
        ops, body, size, code, k = scan(u8)
        mv = memoryview(buf)
        is_msg = ops[:k] == _OP_MESSAGE
        picks: dict[int, list[NDArray[np.int64]]] = {}

        def messages(lo: int, hi: int) -> None:  # those among records lo..hi-1, in order
            at = np.flatnonzero(is_msg[lo:hi]) + lo
            if not at.size:
                return
            b = body[at]
            last = len(u8) - 1  # (a record too short for its channel id may end the chunk)
            low, high = u8[np.minimum(b, last)], u8[np.minimum(b + 1, last)]
            cid = low.astype(np.int64) | (high.astype(np.int64) << 8)
            short = size[at] < 22
            unknown = ~np.isin(cid, np.array(list(chan_topic), dtype=np.int64))
            bad = np.flatnonzero(short | unknown)
            if bad.size:
                j = int(bad[0])
                where = base + int(b[j]) - 9
                if short[j]:
                    raise _DamageError(where, "a message record too short")
                raise _DamageError(where, f"a message of unknown channel {int(cid[j])}")
            for c in np.unique(cid).tolist():
                picks.setdefault(c, []).append(b[cid == c])

        lo = 0
        for i in np.flatnonzero(~is_msg).tolist():
            messages(lo, i)
            start, length = int(body[i]), int(size[i])
            handle(buf, mv, int(ops[i]), start - 9, start, start + length, length, False, base)
            lo = i + 1
        messages(lo, k)
        if code != SCAN_OK:
            if code == SCAN_CUT:
                pos = int(body[k - 1] + size[k - 1]) if k else 0
                raise _DamageError(base + pos, "a record cut short")
            op, pos = int(ops[k]), int(body[k]) - 9
            if code == SCAN_UNKNOWN:
                raise _DamageError(base + pos, f"unknown record kind 0x{op:02x}")
            raise _DamageError(base + pos, f"a record (kind 0x{op:02x}) runs past its end")
        if picks:
            decode(buf, {c: np.concatenate(v) for c, v in picks.items()}, base)

    def handle(
        buf: bytes, mv: memoryview, op: int, pos: int, body: int, end: int, length: int,
        top: bool, base: int,
    ) -> bool:  # fmt: skip
        """One record other than a message, at ``pos``; True at the data-end record."""
        if op == _OP_CHUNK:
            chunk(buf, mv, body, end, base + pos)
        elif op == _OP_SCHEMA:
            if length < 2:
                raise _DamageError(base + pos, "a schema record too short")
            sid = _U16.unpack_from(buf, body)[0]
            schema_names[sid], q = text(mv, body + 2, end, base)
            encoding, q = text(mv, q, end, base)
            if q + 4 > end or q + 4 + _U32.unpack_from(buf, q)[0] > end:
                raise _DamageError(base + pos, "a schema's data runs past its record")
            schema_layouts[sid] = _layout(encoding, bytes(mv[q + 4 : end]))
        elif op == _OP_CHANNEL:
            if length < 4:
                raise _DamageError(base + pos, "a channel record too short")
            cid, sid = _U16.unpack_from(buf, body)[0], _U16.unpack_from(buf, body + 2)[0]
            if sid not in schema_names:
                raise _DamageError(base + pos, f"channel {cid} names unknown schema {sid}")
            topic, q = text(mv, body + 4, end, base)
            message_encoding, _ = text(mv, q, end, base)
            chan_topic[cid], chan_schema[cid] = topic, sid
            layout = schema_layouts.get(sid)
            if layout is not None and message_encoding == "cdr" and topic != IMAGE_TOPIC:
                layouts[cid] = layout
        elif op == _OP_METADATA:
            name, q = text(mv, body, end, base)
            out.metadata[name] = meta_map(mv, q, end, base)
        elif op == _OP_DATA_END:
            if not top:
                raise _DamageError(base + pos, "a data-end record inside a chunk")
            if length < 4:
                raise _DamageError(base + pos, "a data-end record too short")
            data_end[:] = [pos, _U32.unpack_from(buf, body)[0]]
            return True
        elif op in (_OP_HEADER, _OP_FOOTER) and not top:
            raise _DamageError(base + pos, f"a record of kind 0x{op:02x} inside a chunk")
        return False

    def meta_map(buf: memoryview, pos: int, end: int, base: int) -> dict[str, str]:
        if pos + 4 > end:
            raise _DamageError(base + pos, "a metadata map runs past its record")
        size = _U32.unpack_from(buf, pos)[0]
        stop = pos + 4 + size
        if stop > end:
            raise _DamageError(base + pos, "a metadata map runs past its record")
        pos += 4
        out_map = {}
        while pos < stop:
            k, pos = text(buf, pos, stop, base)
            v, pos = text(buf, pos, stop, base)
            out_map[k] = v
        return out_map

    def chunk(buf: bytes, mv: memoryview, body: int, end: int, at: int) -> None:
        if end - body < 32:
            raise _DamageError(at, "a chunk record too short")
        size = _U64.unpack_from(buf, body + 16)[0]
        crc = _U32.unpack_from(buf, body + 24)[0]
        compression, q = text(mv, body + 28, end, 0)
        if q + 8 > end:
            raise _DamageError(at, "a chunk's data length runs past its record")
        dlen = _U64.unpack_from(buf, q)[0]
        if q + 8 + dlen != end:
            raise _DamageError(at, "a chunk's data length disagrees with its record")
        try:
            data = _decompress(compression, bytes(mv[q + 8 : q + 8 + dlen]), size)
        except LogError as exc:
            raise _DamageError(at, str(exc)) from None
        except Exception as exc:  # the decompressors' own errors
            raise _DamageError(at, f"a chunk that does not decompress ({exc})") from None
        if len(data) != size:
            raise _DamageError(at, f"a chunk of {len(data)} bytes, its record says {size}")
        if crc and zlib.crc32(data) != crc:
            raise _DamageError(at, "a chunk whose CRC does not match its data")
        if COMPILED_WALK:  # offsets inside a chunk are reported at the chunk
            chunk_records(data, at)
        else:
            records(data, 0, False, at)

    def decode(buf: bytes, picks: dict[int, Any], base: int) -> None:
        from study.kernel.records import gather

        u8 = np.frombuffer(buf, dtype=np.uint8)
        for cid, offsets in picks.items():
            topic = chan_topic[cid]
            if wanted is not None and topic not in wanted:
                continue
            layout = layouts.get(cid)
            out.message_count += len(offsets)
            o = np.asarray(offsets, dtype=np.int64)
            lengths = gather(u8, o - 8, 8).view("<u8").ravel()
            if layout is not None:
                wrong = np.flatnonzero(lengths != 26 + layout.itemsize)
                if wrong.size:
                    at = base + int(o[wrong[0]]) - 9
                    raise _DamageError(at, f"a {topic} message of the wrong size")
                t = gather(u8, o + 6, 8).view("<i8").ravel()
                vals = gather(u8, o + 26, layout.itemsize).view(layout).ravel()
                parts.setdefault(topic, []).append((t, vals))
            elif topic == IMAGE_TOPIC:
                for b, length in zip(o.tolist(), lengths.tolist(), strict=True):
                    try:
                        stamp, _, jpeg, _ = decode_image(bytes(buf[b + 22 : b + length]))
                    except (ValueError, struct.error):
                        raise _DamageError(base + b - 9, "a damaged camera picture") from None
                    out.images.append((stamp, jpeg))
            else:
                lst = out.messages.setdefault(topic, [])
                for b, length in zip(o.tolist(), lengths.tolist(), strict=True):
                    t = _U64.unpack_from(buf, b + 6)[0]
                    try:
                        lst.append((t, json.loads(bytes(buf[b + 22 : b + length]))))
                    except (UnicodeDecodeError, json.JSONDecodeError):
                        raise _DamageError(
                            base + b - 9, f"a {topic} message that is not JSON"
                        ) from None

    records(raw, len(MAGIC), True, 0)
    if data_end:
        at, crc = data_end
        if crc and zlib.crc32(raw[:at]) != crc:
            raise _DamageError(at, "the data section's CRC does not match its bytes")
        if finished:
            _check_summary(raw, at)
        out.complete = finished
    elif finished:
        raise _DamageError(len(raw) - len(MAGIC), "a closing magic but no data-end record")
    for cid, topic in chan_topic.items():
        out.topics[topic] = schema_names.get(chan_schema[cid], "")
    start = _start_ns(out.metadata.get(CLOCK_METADATA))
    if start is None:
        raise _DamageError(0, f"the {CLOCK_METADATA} metadata has no whole start_ns")
    out.start_ns = start
    if start:
        out.images = [(t - start, jpeg) for t, jpeg in out.images]
        out.messages = {k: [(t - start, m) for t, m in v] for k, v in out.messages.items()}
    out.format = _format(out.metadata.get(FORMAT_METADATA))
    for cid, layout in layouts.items():
        topic = chan_topic[cid]
        if wanted is not None and topic not in wanted:
            continue
        chunks = parts.get(topic, [])
        t = np.concatenate([c[0] for c in chunks]) - start if chunks else np.zeros(0, np.int64)
        v = np.concatenate([c[1] for c in chunks]) if chunks else np.zeros(0, layout)
        names = layout.names or ()
        kinds = {f: _PRIMITIVE_OF[layout[f].char] for f in names}
        # A float32 field's bytes can be a signalling NaN (a damaged or hand-made file): widening
        # one sets the FPU's invalid flag, which numpy reports as a warning; the value is NaN all
        # the same, as the file says.
        with np.errstate(invalid="ignore"):
            fields = {f: v[f].astype(np.float64) for f in names}
        out.signals[topic] = SignalData(topic, t, fields, kinds)
    return out


_PRIMITIVE_OF = {code: name for name, (code, _) in PRIMITIVES.items()}


def _format(record: dict[str, str] | None) -> int:
    """The log format a file says it has (1: written before the record existed)."""
    if record is None:
        return 1
    text = record.get("format", "")
    if not text.isdigit() or len(text) > 3:
        raise _DamageError(0, f"the {FORMAT_METADATA} metadata has no format number")
    return int(text)


def _start_ns(clock: dict[str, str] | None) -> int | None:
    """Trial time 0 on the wall clock (0 for logs written before it was recorded)."""
    if clock is None:
        return 0
    text = clock.get("start_ns", "")
    return int(text) if text.isdigit() and len(text) <= 19 else None


def _check_summary(raw: bytes, data_end_at: int) -> None:
    """The footer of a finished file: where it says, and the summary's CRC."""
    foot = len(raw) - len(MAGIC) - _FOOTER_SIZE
    if raw[foot] != _OP_FOOTER or _U64.unpack_from(raw, foot + 1)[0] != 20:
        raise _DamageError(foot, "no footer before the closing magic")
    summary_start, offsets_start = (
        _U64.unpack_from(raw, foot + 9)[0],
        _U64.unpack_from(raw, foot + 17)[0],
    )
    crc = _U32.unpack_from(raw, foot + 25)[0]
    data_end_stop = data_end_at + 9 + _U64.unpack_from(raw, data_end_at + 1)[0]
    if summary_start and not data_end_stop <= summary_start <= foot:
        raise _DamageError(foot, "the footer's summary offset is outside the file's summary")
    if offsets_start and not data_end_stop <= offsets_start <= foot:
        raise _DamageError(foot, "the footer's summary-offset start is outside the file's summary")
    if crc:
        start = summary_start or foot
        if zlib.crc32(raw[start : foot + 9 + 16]) != crc:
            raise _DamageError(foot, "the summary's CRC does not match its bytes")
