"""Writing a whole trial's log at once, from arrays: the compiled trial loop's log.

:class:`study.log.TrialLog` streams a trial to disk while it runs, one message at a time through
the ``mcap`` writer (about 16 us a message in Python: a 100 s trial's 100 000 messages cost 1.6 s,
ten times the compiled trial itself). A trial that runs compiled is over in a fraction of a
second, so nothing is gained by streaming it: :class:`BulkLog` takes each channel's messages as
arrays and writes the file in one go, with the message records built by numpy. The file is the
same MCAP as TrialLog's: the same header, channels, schemas and metadata, zstd chunks of 512 KiB
with their CRCs and message indexes, the data section's CRC, and the summary (schemas, channels,
statistics, chunk and metadata indexes, summary offsets, its CRC), every record but the messages
and their indexes written by ``mcap``'s own record classes. The messages are in the order a
streaming log would have them (each carries an emission key), and
``tests/study/test_logbulk.py`` checks the files against TrialLog's message by message.
"""

from __future__ import annotations

import json
import os
import struct
import time
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from numpy.typing import NDArray

from study.log import CHUNK_SIZE, LogError, log_channels, log_metadata
from study.logformat import CDR_LE, EVENTS_TOPIC, PROFILE, SIGNALS

MAGIC = b"\x89MCAP0\r\n"
#: A message record's head: opcode, record length, channel id, sequence, log and publish time.
_HEAD = 1 + 8 + 2 + 4 + 8 + 8
#: numpy type of each ros2msg primitive letter of :class:`study.logformat.SignalChannel`.
_NUMPY = {"d": "<f8", "f": "<f4", "B": "u1"}
#: zstd's level 1: twice as fast as the mcap writer's 3 on these logs, for 1.6 % more bytes.
ZSTD_LEVEL = 1
#: The emission key of messages given without one: after everything else, in the order given.
LAST = 1 << 62


def payload_type(topic: str) -> np.dtype[Any]:
    """The numpy record type of one message of signal channel ``topic``: the CDR header, then
    each field at its ros2msg type (packed: the channel's fields need no padding)."""
    spec = SIGNALS[topic]
    fields = [("cdr", "V4")] + [
        (name, _NUMPY[code]) for name, code in zip(spec.fields, spec.types, strict=True)
    ]
    dtype = np.dtype(fields)
    assert dtype.itemsize == spec.size
    return dtype


def pack_signals(topic: str, values: NDArray[Any]) -> NDArray[np.uint8]:
    """``values`` (one row of fields per message) as the channel's CDR payloads, one row of
    bytes each: what :meth:`study.log.TrialLog.signal` packs, for a whole channel at once (the
    same float32 rounding: both are C's conversion; a value beyond float32's range, which
    TrialLog's ``struct`` refuses, becomes an infinity here)."""
    dtype = payload_type(topic)
    rows = np.asarray(values)
    out = np.zeros(len(rows), dtype=dtype)
    out["cdr"] = np.void(CDR_LE)
    for i, name in enumerate(SIGNALS[topic].fields):
        out[name] = rows[:, i]
    return out.view(np.uint8).reshape(len(rows), dtype.itemsize)


class BulkLog:
    """A trial log written whole by :meth:`close`. Use as a context manager.

    :meth:`signals` adds a whole channel (or part of one) from arrays, :meth:`json` and
    :meth:`event` one message. Every message has an emission key (int64): the file holds the
    messages in the order of their keys (a streaming log's order), those without one last."""

    def __init__(
        self, path: str | Path, metadata: dict[str, str], *, start_ns: int | None = None
    ) -> None:
        """Create ``path`` now (never overwriting, as TrialLog); it is written by close()."""
        self.path = Path(path)
        if self.path.exists():
            raise LogError(f"{self.path}: already exists (logs are never overwritten)")
        try:
            self._file = open(self.path, "xb")  # noqa: SIM115 (written and closed by close())
        except OSError as exc:
            raise LogError(f"{self.path}: cannot create ({exc.strerror})") from None
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        self._metadata = metadata
        self._fixed: list[tuple[str, NDArray[np.int64], NDArray[np.int64], NDArray[np.uint8]]] = []
        self._loose: list[tuple[str, int, int, bytes]] = []
        self._closed = False
        self.messages = 0

    def signals(
        self, topic: str, emit: NDArray[np.int64], t_ns: NDArray[np.int64], values: NDArray[Any]
    ) -> None:
        """Messages of signal channel ``topic``: trial times ``t_ns``, one row of ``values``
        (the channel's fields) each, emission keys ``emit``."""
        if len(t_ns):
            payload = pack_signals(topic, values)
            self._fixed.append(
                (topic, np.asarray(emit, np.int64), np.asarray(t_ns, np.int64), payload)
            )

    def json(self, topic: str, t_ns: int, data: dict[str, Any], emit: int | None = None) -> None:
        """One JSON message (events, scene, transforms)."""
        self.raw(topic, t_ns, json.dumps(data, separators=(",", ":")).encode(), emit)

    def raw(self, topic: str, t_ns: int, payload: bytes, emit: int | None = None) -> None:
        """One message already encoded."""
        key = LAST + len(self._loose) if emit is None else emit
        self._loose.append((topic, key, t_ns, payload))

    def event(self, t_ns: int, event: str, detail: str = "", emit: int | None = None) -> None:
        """A task event (start, line2, success, collision, ...)."""
        self.json(EVENTS_TOPIC, t_ns, {"event": event, "detail": detail}, emit)

    def discard(self) -> None:
        """Forget every message given so far."""
        self._fixed, self._loose = [], []

    def close(self) -> None:
        """Write the whole file and sync it; it is then complete."""
        if self._closed:
            return
        self._closed = True
        try:
            self.messages = write_mcap(
                self._file, self._metadata, self.start_ns, self._fixed, self._loose
            )
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as exc:
            raise LogError(f"{self.path}: writing failed: {exc}") from exc
        finally:
            self._file.close()

    def __enter__(self) -> BulkLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_mcap(
    out: Any,
    metadata: dict[str, str],
    start_ns: int,
    fixed: Sequence[tuple[str, NDArray[np.int64], NDArray[np.int64], NDArray[np.uint8]]],
    loose: Sequence[tuple[str, int, int, bytes]],
    chunk_size: int = CHUNK_SIZE,
) -> int:
    """Write a complete trial log to the binary file ``out``; returns the number of messages.

    ``fixed``: (topic, emission keys, trial times ns, payload rows), ``loose``: (topic, emission
    key, trial time ns, payload) one message each. Log time is ``start_ns`` plus the trial time,
    publish time the trial time, as TrialLog writes them."""
    from study.kernel.records import scatter  # compiled (numba loads with it)

    compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
    channels = log_channels()
    ids = {topic: i + 1 for i, (topic, _, _) in enumerate(channels)}
    rb = RecordBuilder()
    crc = zlib.crc32(MAGIC)
    pos = len(MAGIC)
    out.write(MAGIC)

    def flush() -> bytes:
        nonlocal crc, pos
        data = _end(rb)
        crc = zlib.crc32(data, crc)
        out.write(data)
        pos += len(data)
        return data

    Header(PROFILE, "teleop-study").write(rb)
    schemas, chans = [], []
    for i, (topic, encoding, (name, schema_encoding, schema)) in enumerate(channels):
        schemas.append(Schema(id=i + 1, data=schema, encoding=schema_encoding, name=name))
        chans.append(
            Channel(id=i + 1, topic=topic, message_encoding=encoding, metadata={}, schema_id=i + 1)
        )
        schemas[-1].write(rb)
        chans[-1].write(rb)
    flush()
    meta_index = []
    for name, record in log_metadata(metadata, start_ns):
        offset = pos
        Metadata(name=name, metadata=record).write(rb)
        meta_index.append(MetadataIndex(offset=offset, length=len(flush()), name=name))

    # Every message's record, in emission order, in one buffer. A part is one channel's
    # messages: emission keys, trial times, and their payloads end to end with each one's size.
    parts = [
        (ids[topic], emit, t, rows.reshape(-1), np.full(len(t), rows.shape[1]))
        for topic, emit, t, rows in fixed
    ]
    for topic in dict.fromkeys(m[0] for m in loose):
        mine = [m for m in loose if m[0] == topic]
        payload = np.frombuffer(b"".join(m[3] for m in mine), np.uint8)
        emit = np.array([m[1] for m in mine], np.int64)
        t = np.array([m[2] for m in mine], np.int64)
        parts.append((ids[topic], emit, t, payload, np.array([len(m[3]) for m in mine])))
    empty = np.zeros(0, np.int64)
    keys = np.concatenate([empty] + [p[1] for p in parts])
    order = np.argsort(keys, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    sizes = np.concatenate([empty] + [_HEAD + p[4] for p in parts])[order]
    ends = np.cumsum(sizes)
    starts = ends - sizes
    buf = np.zeros(int(ends[-1]) if len(ends) else 0, np.uint8)
    cid = np.empty(len(keys), np.int64)
    log_time = np.empty(len(keys), np.int64)
    k = 0
    for channel, _, t, payload, size in parts:
        n = len(t)
        head = np.zeros(n, dtype=_RECORD_HEAD)
        head["op"] = Opcode.MESSAGE
        head["length"] = _HEAD - 9 + size
        head["channel"] = channel
        head["log_time"] = start_ns + t
        head["publish_time"] = t
        at = starts[rank[k : k + n]]
        scatter(buf, at, head.view(np.uint8).reshape(n, _HEAD), payload, size)
        cid[k : k + n] = channel
        log_time[k : k + n] = start_ns + t
        k += n
    cid, log_time = cid[order], log_time[order]

    # Chunks of about chunk_size: each ends with the message that takes it past chunk_size
    # (as the mcap writer cuts them), followed by its message indexes.
    chunk_index = []
    first = 0
    while first < len(order):
        base = int(starts[first])
        last = int(np.searchsorted(ends, base + chunk_size, side="right"))
        last = min(last + 1, len(order))  # through the message that passes the size
        body = buf[base : int(ends[last - 1])].tobytes()
        packed = compressor.compress(body)
        lt = log_time[first:last]
        chunk = Chunk(
            compression="zstd",
            data=packed,
            message_start_time=int(lt.min()),
            message_end_time=int(lt.max()),
            uncompressed_crc=zlib.crc32(body),
            uncompressed_size=len(body),
        )
        chunk_start = pos
        chunk.write(rb)
        chunk_length = len(flush())
        index_start = pos
        offsets: dict[int, int] = {}
        ch = cid[first:last]
        inside = starts[first:last] - base
        for c in dict.fromkeys(ch.tolist()):  # channels in order of first appearance
            mine = ch == c
            pairs = np.column_stack([lt[mine], inside[mine]]).astype("<u8").tobytes()
            offsets[c] = index_start + rb.count
            rb.write(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(pairs), c, len(pairs)))
            rb.write(pairs)
        index_length = len(flush())
        chunk_index.append(
            ChunkIndex(
                message_start_time=chunk.message_start_time,
                message_end_time=chunk.message_end_time,
                chunk_start_offset=chunk_start,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=index_length,
                compression="zstd",
                compressed_size=len(packed),
                uncompressed_size=len(body),
            )
        )
        first = last

    DataEnd(crc).write(rb)
    flush()

    # The summary: as the mcap writer writes it.
    summary_start = pos
    sb = RecordBuilder()
    groups: list[SummaryOffset] = []

    def group(opcode: int, records: Sequence[Any]) -> None:
        start = sb.count
        for r in records:
            r.write(sb)
        groups.append(SummaryOffset(opcode, summary_start + start, sb.count - start))

    counts = {c: int(n) for c, n in zip(*np.unique(cid, return_counts=True), strict=True)}
    stats = Statistics(
        attachment_count=0,
        channel_count=len(chans),
        channel_message_counts={c: counts.get(c, 0) for c in ids.values() if c in counts},
        chunk_count=len(chunk_index),
        message_count=len(order),
        message_end_time=int(log_time.max()) if len(order) else 0,
        message_start_time=int(log_time.min()) if len(order) else 0,
        metadata_count=len(meta_index),
        schema_count=len(schemas),
    )
    group(Opcode.SCHEMA, schemas)
    group(Opcode.CHANNEL, chans)
    group(Opcode.STATISTICS, [stats])
    group(Opcode.CHUNK_INDEX, chunk_index)
    group(Opcode.ATTACHMENT_INDEX, [])
    group(Opcode.METADATA_INDEX, meta_index)
    offset_start = summary_start + sb.count
    for g in groups:
        g.write(sb)
    summary = _end(sb)
    summary_crc = zlib.crc32(summary)
    summary_crc = zlib.crc32(
        struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start), summary_crc
    )
    out.write(summary)
    Footer(summary_start=summary_start, summary_offset_start=offset_start,
           summary_crc=summary_crc).write(rb)  # fmt: skip
    out.write(_end(rb))
    out.write(MAGIC)
    return len(order)


def _end(builder: RecordBuilder) -> bytes:
    """The builder's bytes so far (it starts again empty)."""
    data: bytes = builder.end()  # type: ignore[no-untyped-call]
    return data


_RECORD_HEAD = np.dtype(
    [("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
     ("log_time", "<u8"), ("publish_time", "<u8")]
)  # fmt: skip
