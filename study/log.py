"""Writing a trial to MCAP: one file per attempt, off the loop's thread, crash tolerant.

The loop calls :meth:`TrialLog.signal` (and :meth:`event`, :meth:`transforms`); those only pack
bytes and append them to a list. Full batches go through a queue to a writer thread that owns the
``mcap`` writer, so chunk compression never runs inside a loop task. The writer thread flushes a
chunk to disk at least once a second (and fsyncs it), so a file cut off by a crash still reads up
to its last flushed chunk (``study recover`` rewrites such a file into a complete one).
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mcap.writer import CompressionType, Writer

if TYPE_CHECKING:
    from study.live import LiveView

from study.logformat import (
    CDR_LE,
    CLOCK_METADATA,
    EVENT_SCHEMA,
    EVENTS_TOPIC,
    FORMAT_METADATA,
    IMAGE_SCHEMA,
    IMAGE_SCHEMA_NAME,
    IMAGE_TOPIC,
    LOG_FORMAT,
    PROFILE,
    SCENE_SCHEMA,
    SCENE_TOPIC,
    SIGNALS,
    TF_SCHEMA,
    TF_TOPIC,
    encode_image,
)

_BATCH = 512  # messages per hand-over to the writer thread
_FLUSH_S = 1.0  # the writer flushes a chunk at least this often (wall clock)
CHUNK_SIZE = 512 * 1024  #: uncompressed bytes of messages per chunk


#: A channel of the log: topic, message encoding, (schema name, schema encoding, schema).
ChannelSpec = tuple[str, str, tuple[str, str, bytes]]


def log_channels(images: bool = False) -> list[ChannelSpec]:
    """Every channel of a trial log, in the order registered (ids 1, 2, ...); with the camera's
    when ``images``."""
    channels: list[ChannelSpec] = [
        (topic, "cdr", (ch.schema, "ros2msg", ch.schema_text)) for topic, ch in SIGNALS.items()
    ]
    channels += [
        (EVENTS_TOPIC, "json", ("teleop_study.Event", "jsonschema", EVENT_SCHEMA)),
        (SCENE_TOPIC, "json", ("foxglove.SceneUpdate", "jsonschema", SCENE_SCHEMA)),
        (TF_TOPIC, "json", ("foxglove.FrameTransforms", "jsonschema", TF_SCHEMA)),
    ]
    if images:
        channels.append((IMAGE_TOPIC, "cdr", (IMAGE_SCHEMA_NAME, "ros2msg", IMAGE_SCHEMA)))
    return channels


def log_metadata(metadata: dict[str, str], start_ns: int) -> list[tuple[str, dict[str, str]]]:
    """The log's metadata records: its format, the trial's ``metadata``, its clock."""
    clock = {
        "start_ns": str(start_ns),
        "log_time": "start_ns + trial time",
        "publish_time": "trial time",
    }
    return [(FORMAT_METADATA, {"format": str(LOG_FORMAT)}), ("trial", metadata),
            (CLOCK_METADATA, clock)]  # fmt: skip


class LogError(OSError):
    """A log file that cannot be written or read."""


class TrialLog:
    """An MCAP file being written. Use as a context manager or call :meth:`close`."""

    def __init__(
        self,
        path: str | Path,
        metadata: dict[str, str],
        *,
        flush_s: float = _FLUSH_S,
        on_flush: Callable[[int], None] | None = None,
        images: bool = False,
        start_ns: int | None = None,
        live: LiveView | None = None,
    ) -> None:
        """Create ``path`` (never overwriting) and start the writer thread.

        ``flush_s``: longest wall time between flushes to disk; ``on_flush`` is called from the
        writer thread with the number of messages on disk after each flush. ``images``: the
        log has the camera's channel (:data:`study.logformat.IMAGE_TOPIC`; the real rig's).
        ``start_ns``: the wall-clock time (ns since 1970) of trial time 0, now by default. The
        loop's tasks give trial times; every message's log time is ``start_ns`` plus its trial
        time, so the Foxglove app shows the real date, and its publish time is the trial time.
        ``live``: a :class:`study.live.LiveView` that the writer thread also feeds, after each
        batch is in the file (``--live``).
        """
        self.path = Path(path)
        if self.path.exists():
            raise LogError(f"{self.path}: already exists (logs are never overwritten)")
        try:
            self._file = open(self.path, "xb")  # noqa: SIM115 (owned by the writer thread)
        except OSError as exc:
            raise LogError(f"{self.path}: cannot create ({exc.strerror})") from None
        w = Writer(
            self._file,
            compression=CompressionType.ZSTD,
            chunk_size=CHUNK_SIZE,
            enable_data_crcs=True,  # the reader checks the whole data section, and each chunk
        )
        w.start(profile=PROFILE, library="teleop-study")
        self._ids: dict[str, int] = {}
        self._packers = {}
        channels = log_channels(images)
        self._live = live
        self._live_channels: dict[int, Any] = {}
        for topic, encoding, (name, schema_encoding, schema) in channels:
            sid = w.register_schema(name, schema_encoding, schema)
            cid = w.register_channel(topic, encoding, sid)
            self._ids[topic] = cid
            if live is not None:
                self._live_channels[cid] = live.channel(
                    topic, encoding, (name, schema_encoding, schema)
                )
        for topic, ch in SIGNALS.items():
            self._packers[topic] = ch.packer().pack
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        for name, record in log_metadata(metadata, self.start_ns):
            w.add_metadata(name, record)
        w.flush()
        self._writer = w
        self._pending: list[tuple[int, int, bytes]] = []
        self._queue: queue.SimpleQueue[list[tuple[int, int, bytes]] | None] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._flush_s = flush_s
        self._on_flush = on_flush
        self.messages = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    # --- loop side: cheap -------------------------------------------------------------------
    def signal(self, topic: str, t_ns: int, values: tuple[float, ...]) -> None:
        """One fixed-layout record (see :data:`study.logformat.SIGNALS`)."""
        pending = self._pending
        pending.append((self._ids[topic], t_ns, CDR_LE + self._packers[topic](*values)))
        if len(pending) >= _BATCH:
            self._hand_over()

    def json(self, topic: str, t_ns: int, data: dict[str, Any]) -> None:
        """One JSON message (events, scene, transforms)."""
        self._pending.append(
            (self._ids[topic], t_ns, json.dumps(data, separators=(",", ":")).encode())
        )
        if len(self._pending) >= _BATCH:
            self._hand_over()

    def image(self, t_ns: int, jpeg: bytes) -> None:
        """One camera picture (JPEG), stamped with its capture time; handed over at once (a
        picture is large: the writer compresses and writes it off the loop's thread)."""
        picture = encode_image(self.start_ns + t_ns, jpeg)
        self._pending.append((self._ids[IMAGE_TOPIC], t_ns, picture))
        self._hand_over()

    def event(self, t_ns: int, event: str, detail: str = "") -> None:
        """A task event (start, line2, success, collision, ...); handed over at once."""
        self.json(EVENTS_TOPIC, t_ns, {"event": event, "detail": detail})
        self._hand_over()

    def _hand_over(self) -> None:
        if self._pending:
            self._queue.put(self._pending)
            self._pending = []

    # --- writer thread ------------------------------------------------------------------------
    def _run(self) -> None:
        w = self._writer
        start = self.start_ns
        last_flush = time.monotonic()
        try:
            while True:
                try:
                    batch = self._queue.get(timeout=self._flush_s / 2)
                except queue.Empty:
                    batch = []
                if batch is None:
                    return
                for cid, t_ns, data in batch:
                    w.add_message(cid, start + t_ns, data, t_ns)
                self.messages += len(batch)
                if self._live is not None:
                    self._send_live(batch, start)
                now = time.monotonic()
                if now - last_flush >= self._flush_s:
                    w.flush()
                    os.fsync(self._file.fileno())
                    last_flush = now
                    if self._on_flush is not None:
                        self._on_flush(self.messages)
        except BaseException as exc:  # surfaced by close()
            self._error = exc

    def _send_live(self, batch: list[tuple[int, int, bytes]], start: int) -> None:
        """The batch just written, to the live view; a failure there never stops the log."""
        live, channels = self._live, self._live_channels
        assert live is not None
        try:
            for cid, t_ns, data in batch:
                live.publish(channels[cid], start + t_ns, data)
        except Exception:  # the viewer is a convenience: the file is what counts
            self._live = None

    def close(self) -> None:
        """Write what is pending, the summary and the indexes; the file is then complete."""
        if self._closed:
            return
        self._closed = True
        self._hand_over()
        self._queue.put(None)
        self._thread.join()
        try:
            if self._error is None:
                self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
        if self._error is not None:
            raise LogError(f"{self.path}: writing failed: {self._error}") from self._error

    def __enter__(self) -> TrialLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
