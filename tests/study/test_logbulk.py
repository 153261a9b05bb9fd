"""A log written whole (study.logbulk) is the streaming log's file: the compiled loop's logs hold
the Python loop's messages in the same order, and the files read in every MCAP reader."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from study.log import LogError, TrialLog
from study.logbulk import BulkLog, pack_signals, write_mcap
from study.logformat import CDR_LE, SIGNALS, frame_transforms, frame_transforms_json
from study.logread import read_log
from study.record import record_trial
from study.trial import TrialResult, TrialSetup, run_trial
from study.trial import participant_params as drawn

START = 1_700_000_000_000_000_000  # the wall clock of trial time 0 in both logs


def messages(path: Path) -> tuple[list[tuple[str, int, int, int, bytes]], Any]:
    """Every message in file order (topic, log time, publish time, sequence, data), each CRC
    checked by the mcap reader, and the file's summary."""
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        found = [
            (ch.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, ch, m in reader.iter_messages(log_time_order=False)
        ]
        return found, reader.get_summary()


def logged_both_ways(tmp: Path, setup: TrialSetup) -> tuple[Path, Path, TrialResult, TrialResult]:
    streamed, whole = tmp / "streamed.mcap", tmp / "whole.mcap"
    with TrialLog(streamed, {"case": "a"}, start_ns=START) as log:
        python = run_trial(setup, log=log, compiled=False)
    with BulkLog(whole, {"case": "a"}, start_ns=START) as bulk:
        compiled = run_trial(setup, log=bulk)
    return streamed, whole, python, compiled


def assert_same_files(streamed: Path, whole: Path) -> None:
    a, sa = messages(streamed)
    b, sb = messages(whole)
    assert len(a) == len(b)
    assert a == b  # every message, byte for byte, in the same order
    assert sa.statistics.message_count == sb.statistics.message_count == len(a)
    assert sa.statistics.channel_message_counts == sb.statistics.channel_message_counts
    assert [c.topic for c in sa.channels.values()] == [c.topic for c in sb.channels.values()]
    ra, rb = read_log(streamed), read_log(whole)
    assert ra.metadata == rb.metadata
    assert rb.complete


@pytest.mark.parametrize(
    ("condition", "limit"), [("NH/NV", 4.0), ("H/NV", 6.5), ("NH/V", 3.0), ("H/V", 5.0)]
)
def test_a_compiled_trials_log_is_the_python_loops(
    tmp_path: Path, condition: str, limit: float
) -> None:
    setup = TrialSetup(condition=condition, seed=11, participant=3, time_limit=limit)
    streamed, whole, python, compiled = logged_both_ways(tmp_path, setup)
    assert python.summary() == compiled.summary()
    assert_same_files(streamed, whole)


def test_a_whole_trial_with_the_gain_ramp_logs_as_the_python_loop(tmp_path: Path) -> None:
    """Line 2 crossed: the line2 event and the ramp's /controller/gains at each step."""
    streamed, whole, python, _ = logged_both_ways(tmp_path, TrialSetup(seed=3, participant=2))
    assert python.outcome == "success"
    assert python.line2_time is not None
    assert_same_files(streamed, whole)
    data = read_log(whole)
    assert [e for _, e, _ in data.events()] == ["start", "line2", "success"]
    assert len(data.signal("/controller/gains")) > 100  # the 1.5 s ramp at 500 Hz, and the ends


def test_a_collision_logs_as_the_python_loop(tmp_path: Path) -> None:
    p = dataclasses.replace(drawn(5, 1), lapse_rate=30.0, lapse_duration=4.0)
    setup = TrialSetup(condition="NH/NV", seed=5, participant=1, participant_params=p)
    streamed, whole, python, _ = logged_both_ways(tmp_path, setup)
    assert python.outcome == "collision"
    assert_same_files(streamed, whole)


def test_record_trial_writes_a_plain_trial_whole_and_others_streaming(tmp_path: Path) -> None:
    setup = TrialSetup(seed=2, time_limit=2.0)
    plain = record_trial(setup, tmp_path / "a.mcap", start_ns=START)
    python = record_trial(
        setup, tmp_path / "b.mcap", trial_options={"compiled": False}, start_ns=START
    )
    assert plain.summary() == python.summary()
    assert_same_files(tmp_path / "b.mcap", tmp_path / "a.mcap")
    chunks = messages(tmp_path / "a.mcap")[1].chunk_indexes
    assert all(c.compression == "zstd" for c in chunks)


# --- the writer itself -------------------------------------------------------------------------


@st.composite
def streams(draw: st.DrawFn) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """A few signal channels with random messages and emission keys (ties too)."""
    topics = draw(st.lists(st.sampled_from(sorted(SIGNALS)), min_size=1, max_size=4, unique=True))
    out = []
    for topic in topics:
        n = draw(st.integers(0, 3000))
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        t = np.sort(rng.integers(0, 10**11, n))
        emit = np.sort(rng.integers(-5, 50, n)) * 10**9 + t % 7
        values = rng.normal(size=(n, len(SIGNALS[topic].fields)))
        values[:, -1] = rng.integers(0, 2, n)  # a uint8 field last, in some channels
        out.append((topic, emit, t, values))
    return out


@settings(max_examples=25, deadline=None)
@given(streams(), st.sampled_from([600, 4096, 512 * 1024]))
def test_the_whole_file_holds_what_was_given_in_key_order(
    tmp_path_factory: pytest.TempPathFactory, given_streams: list[Any], chunk: int
) -> None:
    path = tmp_path_factory.mktemp("bulk") / "w.mcap"
    fixed = [
        (topic, emit, t, pack_signals(topic, values)) for topic, emit, t, values in given_streams
    ]
    loose = [("/events", 3 * 10**9, 5, b'{"event":"start","detail":""}')]
    with path.open("xb") as f:
        count = write_mcap(f, {"k": "v"}, START, fixed, loose, chunk_size=chunk)
    expected = [
        (int(key), i, topic, int(t[j]), bytes(rows[j]))
        for i, (topic, emit, t, rows) in enumerate(fixed)
        for j, key in enumerate(emit)
    ]
    expected.append((3 * 10**9, len(fixed), "/events", 5, loose[0][3]))
    expected.sort(key=lambda m: (m[0], m[1]))  # by key; ties in the order given
    found, summary = messages(path)
    assert count == len(found) == len(expected)
    assert found == [(topic, START + t, t, 0, data) for _, _, topic, t, data in expected]
    # chunks: each ends with the message that takes it past the size, and is indexed
    for index in summary.chunk_indexes:
        assert index.uncompressed_size <= chunk + 200
    assert sum(1 for _ in summary.chunk_indexes) == summary.statistics.chunk_count
    with path.open("rb") as f:  # the indexed reader, in log-time order
        times = [m.log_time for _, _, m in make_reader(f).iter_messages()]
    assert times == sorted(START + t for _, _, _, t, _ in expected)
    data = read_log(path)  # the project's reader: every CRC, every record's bounds
    assert data.complete
    for topic, _, _, _ in given_streams:  # each channel's messages in the file's order
        in_order = [t for _, _, name, t, _ in expected if name == topic]
        assert data.signal(topic).t_ns.tolist() == in_order


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=1, max_size=40),
    st.sampled_from(sorted(SIGNALS)),
)
def test_packing_a_channel_is_packing_each_message(values: list[float], topic: str) -> None:
    """numpy's packing of a whole channel is TrialLog's struct packing of each message."""
    spec = SIGNALS[topic]
    width = len(spec.fields)
    rows = np.resize(np.array(values), (max(1, len(values) // width), width))
    for i, code in enumerate(spec.types):
        if code == "B":
            rows[:, i] = np.abs(rows[:, i]) % 256 // 1
        elif code == "f":
            rows[:, i] = np.clip(rows[:, i], -3e38, 3e38)  # struct refuses what float32 cannot
    packed = pack_signals(topic, rows)
    pack = spec.packer().pack
    for row, got in zip(rows, packed, strict=True):
        fields = [int(v) if c == "B" else float(v) for v, c in zip(row, spec.types, strict=True)]
        assert bytes(got) == CDR_LE + pack(*fields)


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**63 - 1),
    st.lists(st.floats(width=64), min_size=6, max_size=6),
)
def test_the_transforms_json_is_json_dumps(t_ns: int, q: list[float]) -> None:
    if math.isinf(q[2]) or math.isinf(q[5]):  # no rotation of an infinite yaw
        with pytest.raises(ValueError, match="math domain error"):
            frame_transforms(t_ns, q)
        with pytest.raises(ValueError, match="math domain error"):
            frame_transforms_json(t_ns, q)
        return
    expected = json.dumps(frame_transforms(t_ns, q), separators=(",", ":")).encode()
    assert frame_transforms_json(t_ns, q) == expected
    if all(map(math.isfinite, q)):
        assert json.loads(expected)["transforms"][1]["translation"]["x"] == q[3]


def test_a_whole_log_never_overwrites_and_can_drop_what_it_was_given(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with BulkLog(path, {}, start_ns=START) as log:
        log.signals("/timing", np.array([0]), np.array([0]), np.zeros((1, 6)))
        log.discard()
        log.event(0, "abort", "interrupted")
    data = read_log(path)
    assert data.events() == [(0, "abort", "interrupted")]
    assert len(data.signal("/timing")) == 0
    with pytest.raises(LogError, match="already exists"):
        BulkLog(path, {})


def test_the_mcap_writer_and_the_whole_writer_agree_on_the_same_messages(tmp_path: Path) -> None:
    """The same messages through the mcap package's writer and through write_mcap read back the
    same (a cross-check of the records write_mcap builds itself)."""
    rng = np.random.default_rng(7)
    t = np.arange(5000) * 2_000_000
    rows = pack_signals("/controller", rng.normal(size=(5000, len(SIGNALS["/controller"].fields))))
    ours = tmp_path / "ours.mcap"
    with ours.open("xb") as f:
        write_mcap(f, {}, START, [("/controller", t, t, rows)], [])
    theirs = tmp_path / "theirs.mcap"
    with theirs.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, enable_data_crcs=True)
        w.start()
        sid = w.register_schema("s", "ros2msg", SIGNALS["/controller"].schema_text)
        cid = w.register_channel("/controller", "cdr", sid)
        for ti, row in zip(t.tolist(), rows, strict=True):
            w.add_message(cid, START + ti, bytes(row), ti)
        w.finish()  # type: ignore[no-untyped-call]
    a = [(m.log_time, m.publish_time, m.data) for m in _messages_of(ours)]
    b = [(m.log_time, m.publish_time, m.data) for m in _messages_of(theirs)]
    assert a == b


def _messages_of(path: Path) -> list[Any]:
    with path.open("rb") as f:
        return [m for _, _, m in make_reader(f, validate_crcs=True).iter_messages()]


# --- the reader's compiled walk of a chunk -----------------------------------------------------


def _file_with_chunk(records: bytes) -> bytes:
    """A finished MCAP file: a header, the /controller schema and channel (id 1), one zstd chunk
    holding ``records`` (its CRC right, whatever they are), the data end and the footer."""
    import struct
    import zlib

    import zstandard
    from mcap.data_stream import RecordBuilder
    from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Schema

    rb = RecordBuilder()
    Header("teleop-study", "test").write(rb)
    Schema(id=1, data=SIGNALS["/controller"].schema_text, encoding="ros2msg", name="c").write(rb)
    Channel(id=1, topic="/controller", message_encoding="cdr", metadata={}, schema_id=1).write(rb)
    Chunk(
        compression="zstd", data=zstandard.compress(records), message_start_time=0,
        message_end_time=0, uncompressed_crc=zlib.crc32(records), uncompressed_size=len(records),
    ).write(rb)  # fmt: skip
    meta = b"".join(struct.pack("<I", len(x)) + x for x in (b"clock",))
    clock = b"".join(struct.pack("<I", len(x)) + x for x in (b"start_ns", b"0"))
    rb.write(struct.pack("<BQ", 0x0C, len(meta) + 4 + len(clock)) + meta)
    rb.write(struct.pack("<I", len(clock)) + clock)
    DataEnd(0).write(rb)
    Footer(0, 0, 0).write(rb)
    body: bytes = rb.end()  # type: ignore[no-untyped-call]
    return b"\x89MCAP0\r\n" + body + b"\x89MCAP0\r\n"


def _read_both(path: Path, monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """read_log with the compiled walk and with the Python one: the error or the data."""
    import study.logread as reader

    seen: list[Any] = []
    for compiled in (True, False):
        monkeypatch.setattr(reader, "COMPILED_WALK", compiled)
        try:
            data = read_log(path)
        except LogError as exc:
            seen.append(str(exc))
            continue
        sig = data.signals.get("/controller")
        seen.append(
            (data.message_count, None if sig is None else (sig.t_ns.tolist(),
             {k: v.tobytes() for k, v in sig.fields.items()}))
        )  # fmt: skip
    return seen


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_the_compiled_walk_of_a_chunk_finds_what_the_python_walk_finds(
    tmp_path_factory: pytest.TempPathFactory, data: st.DataObject
) -> None:
    """Chunks whose CRC is right but whose records are not (crafted: bytes changed, lengths,
    kinds and channel ids broken, a channel record among the messages, cut short): the compiled
    walk raises the Python walk's error at the same byte, or reads the same messages."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    n = data.draw(st.integers(1, 40))
    t = np.arange(n, dtype=np.int64) * 2_000_000
    rows = pack_signals("/controller", rng.normal(size=(n, len(SIGNALS["/controller"].fields))))
    head = np.zeros(
        n,
        dtype=[
            ("op", "u1"),
            ("length", "<u8"),
            ("channel", "<u2"),
            ("sequence", "<u4"),
            ("log_time", "<u8"),
            ("publish_time", "<u8"),
        ],
    )
    head["op"], head["length"], head["channel"] = 5, 22 + rows.shape[1], 1
    head["log_time"] = head["publish_time"] = t
    records = bytearray(np.hstack([head.view(np.uint8).reshape(n, -1), rows]).tobytes())
    for _ in range(data.draw(st.integers(0, 3))):
        how = data.draw(st.sampled_from(["byte", "kind", "length", "channel", "insert", "cut"]))
        size = 31 + rows.shape[1]
        at = data.draw(st.integers(0, max(0, len(records) - 1)))
        k = data.draw(st.integers(0, n - 1)) * size
        if how == "byte" and records:
            records[at] = data.draw(st.integers(0, 255))
        elif how == "kind" and k < len(records):
            records[k] = data.draw(st.sampled_from([0, 1, 2, 3, 4, 6, 0x0F, 0x10, 0xFF]))
        elif how == "length" and k + 9 <= len(records):
            records[k + 1 : k + 9] = data.draw(
                st.sampled_from([0, 5, 21, 22, 300, 2**40, 2**64 - 1])
            ).to_bytes(8, "little")
        elif how == "channel" and k + 11 <= len(records):
            records[k + 9 : k + 11] = data.draw(st.sampled_from([0, 2, 7])).to_bytes(2, "little")
        elif how == "insert":  # a channel 2 record in the middle: later messages may name it
            topic = b"/controller2"
            body = (2).to_bytes(2, "little") + (1).to_bytes(2, "little")
            body += len(topic).to_bytes(4, "little") + topic + (3).to_bytes(4, "little") + b"cdr"
            body += (0).to_bytes(4, "little")
            rec = bytes([4]) + len(body).to_bytes(8, "little") + body
            records[k:k] = rec
        elif how == "cut":
            del records[at:]
    path = tmp_path_factory.mktemp("walk") / "w.mcap"
    path.write_bytes(_file_with_chunk(bytes(records)))
    with pytest.MonkeyPatch.context() as mp:
        compiled, python = _read_both(path, mp)
    assert compiled == python


def test_a_signalling_nan_in_a_float32_field_reads_as_nan_without_a_warning(
    tmp_path: Path, recwarn: pytest.WarningsRecorder
) -> None:
    """The bytes 0x7fa00001 are a float32 signalling NaN: widening it to float64 raises the FPU's
    invalid flag (numpy's "invalid value encountered in cast"); the reader gives NaN, quietly,
    and every other field as written."""
    fields = SIGNALS["/controller"].fields
    values = np.arange(1.0, 1.0 + len(fields))[None, :]
    rows = pack_signals("/controller", values)
    first = SIGNALS["/controller"].types.index("f")  # the first float32 field
    at = 4 + 8 * first  # after the CDR header and the float64 fields
    rows[0, at : at + 4] = np.frombuffer(bytes.fromhex("0100a07f"), np.uint8)
    head = bytes([5]) + (22 + rows.shape[1]).to_bytes(8, "little") + (1).to_bytes(2, "little")
    head += bytes(4) + (2_000_000).to_bytes(8, "little") * 2
    path = tmp_path / "snan.mcap"
    path.write_bytes(_file_with_chunk(head + rows.tobytes()))
    with pytest.MonkeyPatch.context() as mp:
        for found in _read_both(path, mp):
            assert not isinstance(found, str), found
    sig = read_log(path).signals["/controller"]
    got = [float(sig.fields[f][0]) for f in fields]
    assert math.isnan(got[first])
    written = [float(x) for i, x in enumerate(values[0]) if i != first]
    assert got[:first] + got[first + 1 :] == written
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


@pytest.mark.parametrize("length", [0, 1, 2])
def test_a_message_too_short_for_its_channel_at_a_chunks_end_is_damage(
    tmp_path: Path, length: int
) -> None:
    """A message record whose body ends the chunk before its channel id: an error naming the
    byte in both walks (never an index error)."""
    records = bytes([5]) + length.to_bytes(8, "little") + b"\x01" * length
    path = tmp_path / "short.mcap"
    path.write_bytes(_file_with_chunk(records))
    with pytest.MonkeyPatch.context() as mp:
        compiled, python = _read_both(path, mp)
    assert compiled == python
    assert str(compiled).endswith("a message record too short")
