"""Trial logs: round trip, writer thread, flushing, crashes, recovery and verification."""

from __future__ import annotations

import json
import os
import random
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from study.log import LogError, TrialLog
from study.logformat import SIGNALS
from study.logread import read_log
from study.record import record_trial, recover, trial_metadata, verify
from study.trial import TrialSetup
from tests.realtime import realtime

SETUP = TrialSetup(condition="H/V", seed=2, participant=1, time_limit=4.0)


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    path = tmp_path_factory.mktemp("log") / "trial.mcap"
    result = record_trial(SETUP, path)
    return path, result


def _official(path: Path, publish: bool = False) -> dict[str, list[tuple[int, bytes]]]:
    """Every message through the mcap package's own seeking reader (independent of ours):
    (log time, or publish time, and the bytes)."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            t = message.publish_time if publish else message.log_time
            out.setdefault(channel.topic, []).append((t, message.data))
    return out


def test_every_channel_round_trips(logged) -> None:  # type: ignore[no-untyped-def]
    path, result = logged
    data = read_log(path)
    assert data.complete
    official = _official(path)
    for topic, spec in SIGNALS.items():
        sig = data.signal(topic)
        ref = official.get(topic, [])
        assert len(sig) == len(ref), topic
        if not ref:
            continue
        assert (sig.t_ns + data.start_ns).tolist() == [t for t, _ in ref]
        assert all(len(d) == spec.size for _, d in ref), topic
        values = np.array([struct.unpack("<" + spec.types, d[4:]) for _, d in ref])
        assert all(d[:4] == b"\x00\x01\x00\x00" for _, d in ref)  # CDR little-endian header
        for i, name in enumerate(spec.fields):
            assert np.array_equal(sig[name], values[:, i]), (topic, name)
    # The controller channel holds exactly what the trial computed: its inputs as they were
    # (rounded to float32 before it ran), its outputs rounded to float32.
    ctl, s = data.signal("/controller"), result.signals
    for name in ("xh", "yh", "mode"):
        assert np.array_equal(ctl[name], s[name]), name
    assert np.array_equal(ctl["x1"], s["x1_est"])
    assert np.array_equal(ctl["phi2"], s["phi2_est"])
    for name in ("v1", "w1", "v2", "w2", "ev", "ew", "dx", "dy"):
        assert np.array_equal(ctl[name], s[name].astype(np.float32)), name
        assert not np.array_equal(ctl[name], s[name]), name  # float32 indeed
    assert np.array_equal(ctl.t_ns, np.round(s["t"] * 1e9).astype(np.int64))
    # /controller/detail at the steps on each 10 ms; the gains at the first step and on change
    detail = data.signal("/controller/detail")
    assert detail.t_ns.tolist() == [t for t in ctl.t_ns.tolist() if t % 10_000_000 == 0]
    gains = data.signal("/controller/gains")
    assert gains.t_ns[0] == ctl.t_ns[0]
    at = np.searchsorted(gains.t_ns, ctl.t_ns, side="right") - 1
    for name in ("lam11", "lam12", "lam22", "feedforward"):
        assert np.array_equal(gains[name][at], s[name]), name
    # The thinned channels: 100 Hz of the 1 kHz truth and master; one frame of both robots
    truth = data.signal("/sim/truth")
    assert truth.t_ns.tolist() == list(range(10_000_000, truth.t_ns[-1] + 1, 10_000_000))
    assert abs(truth.t_ns[-1] - result.time * 1e9) <= 10_000_000
    master = data.signal("/master")
    assert master.t_ns.tolist() == list(range(0, master.t_ns[-1] + 1, 10_000_000))
    assert len(data.signal("/mocap/frame")) == round(result.time * 240) + 1
    # Events, scene, transforms and metadata.
    assert [e[1] for e in data.events()] == ["start", "timeout"]
    scene = data.messages["/foxglove/scene"][0][1]
    assert {e["id"] for e in scene["entities"]} == {"course", "robot1", "robot2"}
    tf = data.messages["/tf"]
    assert len(tf) == round(result.time * 25)  # the monitor ends the last instant before /tf
    assert tf[-1][1]["transforms"][1]["child_frame_id"] == "robot2"
    assert data.topics["/foxglove/scene"] == "foxglove.SceneUpdate"
    assert data.topics["/tf"] == "foxglove.FrameTransforms"
    meta = data.metadata["trial"]
    assert meta == trial_metadata(SETUP)
    assert meta["course_sha256"] == SETUP.course.sha256


def test_log_times_are_on_the_wall_clock_and_publish_times_are_trial_times(
    logged: tuple[Path, object],
) -> None:
    import time

    path, _ = logged
    data = read_log(path)
    assert abs(data.start_ns - time.time_ns()) < 3600e9  # written by this test run: 2026, not 1970
    assert data.metadata["clock"]["start_ns"] == str(data.start_ns)
    published = _official(path, publish=True)
    for topic, sig in data.signals.items():
        assert sig.t_ns.tolist() == [t for t, _ in published.get(topic, [])], topic
    assert 0 <= data.signal("/controller").t_ns[0] < 10**8  # trial time, not wall time
    # the Foxglove messages' own stamps are wall-clock times too
    first_tf = data.messages["/tf"][0]
    stamp = first_tf[1]["transforms"][0]["timestamp"]
    assert stamp["sec"] * 10**9 + stamp["nsec"] == data.start_ns + first_tf[0]
    scene_stamp = data.messages["/foxglove/scene"][0][1]["entities"][0]["timestamp"]
    assert scene_stamp["sec"] * 10**9 + scene_stamp["nsec"] == data.start_ns


def test_chosen_channels_only(logged) -> None:  # type: ignore[no-untyped-def]
    path, _ = logged
    data = read_log(path, ["/controller"])
    assert set(data.signals) == {"/controller"}
    with pytest.raises(LogError, match="no channel /master"):
        data.signal("/master")


def test_writing_happens_off_the_callers_thread(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    threads: set[str] = set()
    original = Writer.add_message

    def spy(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        threads.add(threading.current_thread().name)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Writer, "add_message", spy)
    with TrialLog(tmp_path / "a.mcap", {"k": "v"}) as log:
        for k in range(2000):
            log.signal("/timing", k, (1.0, 0.0, 0.0, 0.0, 0.0, 1.0))
    assert threads == {"mcap-writer"}


def test_flushed_at_least_once_a_second(tmp_path: Path) -> None:
    path = tmp_path / "slow.mcap"
    log = TrialLog(path, {"k": "v"})
    try:
        for k in range(30):  # 1.5 s of slow writing, small batches
            log.signal("/timing", k * 50_000_000, (float(k), 0, 0, 0, 0, 1))
            log.event(k * 50_000_000, "tick")
            time.sleep(0.05)
        on_disk = read_log(path)  # while still open
        assert not on_disk.complete
        assert len(on_disk.signal("/timing")) >= 10  # everything older than ~1 s is on disk
    finally:
        log.close()
    assert read_log(path).complete


def test_logs_are_never_overwritten(logged) -> None:  # type: ignore[no-untyped-def]
    path, _ = logged
    before = path.read_bytes()
    with pytest.raises(LogError, match="already exists"):
        TrialLog(path, {})
    assert path.read_bytes() == before


CHILD = textwrap.dedent(
    """
    import sys, time
    from study.log import TrialLog
    log = TrialLog(sys.argv[1], {"kind": "test"}, flush_s=0.05,
                   on_flush=lambda n: print(n, flush=True))
    k = 0
    while True:
        log.signal("/timing", k, (float(k), 0.0, 0.0, 0.0, 0.0, 1.0))
        k += 1
        if k % 200 == 0:
            time.sleep(0.002)
    """
)


@pytest.mark.parametrize("seed", range(4))
def test_sigkill_leaves_a_readable_prefix_that_recover_completes(tmp_path: Path, seed: int) -> None:
    rng = random.Random(seed)
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True
    )
    assert child.stdout is not None
    flushed = 0
    while flushed == 0:  # the child is up and has flushed once (its start-up varies with load)
        line = child.stdout.readline()
        assert line, "the writer ended before its first flush"
        flushed = int(line)
    deadline = time.monotonic() + rng.uniform(0.0, 1.2)
    while time.monotonic() < deadline:
        line = child.stdout.readline()
        if line:
            flushed = int(line)
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    assert flushed > 0
    partial = read_log(path)
    assert not partial.complete
    values = partial.signal("/timing")["instants"]
    assert len(values) >= flushed  # at least everything acknowledged as flushed
    assert np.array_equal(values, np.arange(len(values), dtype=float))  # a clean prefix
    fixed, count = recover(path)
    assert count == len(values)
    again = read_log(fixed)
    assert again.complete
    assert np.array_equal(again.signal("/timing")["instants"], values)
    assert again.metadata["trial"] == {"kind": "test"}
    with fixed.open("rb") as f:  # the seeking reader accepts the recovered file (it has a summary)
        summary = make_reader(f).get_summary()
        assert summary is not None
        assert summary.statistics is not None
        assert summary.statistics.message_count == count
    with pytest.raises(LogError, match="already exists"):
        recover(path)
    with pytest.raises(LogError, match="complete already, nothing to recover"):
        recover(fixed)  # a complete file: nothing written beside it
    assert not fixed.with_name(fixed.stem + ".recovered.mcap").exists()


def test_recover_refuses_what_is_not_mcap(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello")
    with pytest.raises(LogError, match="not an MCAP file"):
        recover(bad)
    assert not (tmp_path / "x.recovered.mcap").exists()


def test_recover_refuses_a_cut_before_the_first_message(
    logged: tuple[Path, object], tmp_path: Path
) -> None:
    """A crash before the first chunk was flushed leaves the header, schemas and channels:
    nothing a re-read could use, so nothing is written and the command says so."""
    path, _ = logged
    raw = path.read_bytes()
    cut = tmp_path / "early.mcap"
    cut.write_bytes(raw[: len(raw) // 50])  # inside the first chunk
    early = read_log(cut)
    assert not early.complete
    assert early.message_count == 0
    with pytest.raises(LogError, match="before its first complete chunk: no message to recover"):
        recover(cut)
    assert not (tmp_path / "early.recovered.mcap").exists()
    cli = subprocess.run(
        [sys.executable, "-m", "study", "recover", str(cut)], capture_output=True, text=True
    )
    assert cli.returncode == 1
    assert cli.stderr.strip() == (
        f"error: {cut}: cut off before its first complete chunk: no message to recover"
    )


_STREAMING = """
import sys
from study.cli import _terminate_as_interrupt
from study.record import record_trial
from study.trial import TrialSetup
with _terminate_as_interrupt():
    r = record_trial(TrialSetup(seed=1), sys.argv[1], trial_options={"compiled": False})
print("outcome:", r.outcome, r.reason)
"""


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_sigterm_finishes_the_file(tmp_path: Path, loop: str) -> None:
    """A trial stopped by SIGTERM leaves a complete log ending in its abort: the Python loop's
    streaming log (stopped mid-trial), and the compiled loop's written whole (`study sim`)."""
    path = tmp_path / "term.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    if loop == "python":
        command = [sys.executable, "-c", _STREAMING, str(path)]
    else:
        command = [sys.executable, "-m", "study", "sim", "--seed", "1", "--out", str(path)]
    child = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )  # fmt: skip
    while not path.exists():  # created just before the trial starts
        time.sleep(0.005)
        assert child.poll() is None, child.communicate()
    # the Python loop's trial then takes seconds; the compiled one a few tenths
    time.sleep(0.3 if loop == "python" else 0.0)
    child.send_signal(signal.SIGTERM)
    out, err = child.communicate(timeout=60)
    assert "Traceback" not in err
    data = read_log(path)
    assert data.complete  # finished, with its summary and indexes
    assert data.events()[-1][1] == "abort"
    assert "outcome: abort" in out
    if loop == "python":  # what ran before the signal is kept
        assert len(data.signal("/controller")) > 0


_STOP_AT_CREATION = """
import os, signal, sys
import study.record as record
from study.cli import _terminate_as_interrupt
from study.trial import TrialSetup
name, path = sys.argv[1], sys.argv[2]
made = getattr(record, name)
class Stopped(made):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)  # the instant after the file is created
setattr(record, name, Stopped)
options = {} if name == "BulkLog" else {"compiled": False}
try:
    with _terminate_as_interrupt():
        r = record.record_trial(TrialSetup(seed=1), path, trial_options=options)
    print("outcome:", r.outcome, r.reason, r.time)
except KeyboardInterrupt:
    print("interrupted")
"""


@pytest.mark.parametrize("made", ["BulkLog", "TrialLog"])
def test_a_stop_as_the_file_is_created_finishes_it(tmp_path: Path, made: str) -> None:
    """SIGTERM landing just after the log's file is created (before the trial's own handling:
    the window a CI run once hit) waits until the file is sure to be finished: the file is
    complete and ends in its abort, the compiled trial returns its interrupted abort, and the
    Python loop's record_trial passes the interrupt on."""
    path = tmp_path / "t.mcap"
    run = subprocess.run(
        [sys.executable, "-c", _STOP_AT_CREATION, made, str(path)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert "Traceback" not in run.stderr, run.stderr
    data = read_log(path)
    assert data.complete
    assert [e[1] for e in data.events()] == ["abort"]
    if made == "BulkLog":
        assert run.stdout.strip() == "outcome: abort interrupted 0.0"
    else:
        assert run.stdout.strip() == "interrupted"
        assert data.events()[0][2] == "interrupted before the trial started"


def _rewrite(
    src: Path,
    dst: Path,
    message: Callable[[str, Message], bytes | None],
    metadata: Callable[[dict[str, str]], dict[str, str]] = dict,
) -> None:
    """Copy a log record by record (valid CRCs: the mcap package writes it): each message's data
    as ``message(topic, record)`` gives it (None: left out), each metadata record's as
    ``metadata`` gives it."""
    with src.open("rb") as f, dst.open("wb") as g:
        w = Writer(g)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        topics: dict[int, str] = {}
        for rec in StreamReader(f).records:
            if isinstance(rec, Header):
                w.start(rec.profile, rec.library)
            elif isinstance(rec, Schema):
                schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                channels[rec.id] = w.register_channel(
                    rec.topic, rec.message_encoding, schemas[rec.schema_id]
                )
                topics[rec.id] = rec.topic
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, metadata(dict(rec.metadata)))
            elif isinstance(rec, Message):
                data = message(topics[rec.channel_id], rec)
                if data is not None:
                    cid = channels[rec.channel_id]
                    w.add_message(cid, rec.log_time, data, rec.publish_time, rec.sequence)
        w.finish()


def _alter_one_command(
    src: Path,
    dst: Path,
    alter: bool = True,
    kind: str | None = None,
    topic: str = "/controller",
    meta: dict[str, str] | None = None,
    after: int = 10**9,
    drop: tuple[str, ...] = (),
) -> None:
    """Copy a log, changing the first field of one ``topic`` message after ``after`` ns by 1e-6
    (and the metadata's kind and ``meta``, without the metadata keys ``drop``)."""
    done = False

    def message(name: str, rec: Message) -> bytes:
        nonlocal done
        data = rec.data
        if alter and not done and name == topic and rec.publish_time > after:
            first = "<" + SIGNALS[topic].types[0]  # the first field, as the file has it
            size = struct.calcsize(first)
            value = struct.unpack_from(first, data, 4)[0]
            data = data[:4] + struct.pack(first, value + 1e-6) + data[4 + size :]
            done = True
        return data

    def metadata(record: dict[str, str]) -> dict[str, str]:
        if kind is not None:
            record["kind"] = kind
        record.update(meta or {})
        for key in drop:
            record.pop(key, None)
        return record

    _rewrite(src, dst, message, metadata)
    assert done or not alter


def test_verify_passes_on_a_simulated_trial_and_fails_on_an_altered_command(
    logged: tuple[Path, object], tmp_path: Path
) -> None:
    path, _ = logged
    good = verify(path)
    assert good.ok
    assert good.max_trajectory_diff == 0.0
    assert good.max_command_diff == 0.0
    assert good.steps > 1000
    altered = tmp_path / "altered.mcap"
    _alter_one_command(path, altered)
    bad = verify(altered)
    assert not bad.ok
    assert bad.max_command_diff > 0.0
    cli = subprocess.run(
        [sys.executable, "-m", "study", "replay", str(altered), "--verify"],
        capture_output=True,
        text=True,
    )
    assert cli.returncode == 1
    assert "does not reproduce" in cli.stderr
    cli = subprocess.run(
        [sys.executable, "-m", "study", "replay", str(path), "--verify"],
        capture_output=True,
        text=True,
    )
    assert cli.returncode == 0, cli.stderr
    assert "verified: identical" in cli.stdout
    json.dumps(good.__dict__)  # plain data


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        ({"topic": "/master"}, "/master"),  # the hand's side, re-run with the participant
        ({"topic": "/cue"}, "/cue"),
        ({"topic": "/timing", "alter": True}, "/timing"),
        (
            {"alter": False, "meta": {"course": "# edited\n"}},
            "the course text does not match its recorded SHA-256",
        ),
    ],
)
def test_verify_compares_every_channel_and_the_hashes(
    logged: tuple[Path, object], tmp_path: Path, change: dict[str, Any], problem: str
) -> None:
    path, _ = logged
    altered = tmp_path / "altered.mcap"
    if "meta" in change:  # the course text edited, its hash kept: the re-run is of another course
        text = read_log(path).metadata["trial"]["course"]
        change = {**change, "meta": {"course": text + "# edited\n"}}
    _alter_one_command(path, altered, **change)
    bad = verify(altered)
    assert not bad.ok
    assert any(problem in p for p in bad.problems) or bad.max_trajectory_diff, bad


def test_a_log_of_an_earlier_lab_revision_re_runs_on_the_lab_as_it_was(tmp_path: Path) -> None:
    """The lab profile's traction variation was revised (normal, 6 %, to bounded): a log that
    names "lab" without a ``profile_revision`` (as every log before it did) re-runs on the lab
    of revision 1 and verifies; the same log claiming the current revision does not."""
    from devices.sim.profiles import PROFILE_REVISION, PROFILES, profile_named

    then, now = profile_named("lab@1"), PROFILES["lab"]
    assert then is not None
    assert then.robot.traction_shape == "normal"
    assert then.robot != now.robot
    assert then.master == now.master
    path = tmp_path / "then.mcap"
    record_trial(TrialSetup(condition="NH/NV", seed=4, profile="lab@1", time_limit=3.0), path)
    assert read_log(path).metadata["trial"]["profile_revision"] == "1"
    old = tmp_path / "old.mcap"  # as the software before the revision wrote it
    _alter_one_command(path, old, alter=False, meta={"profile": "lab"}, drop=("profile_revision",))
    assert "profile_revision" not in read_log(old).metadata["trial"]
    assert verify(old).ok
    from study.analysis.extract import summarize_log

    assert summarize_log(old).meta["lab"] == "lab revision 1"  # what the report groups by
    assert summarize_log(path).meta["lab"] == "lab revision 1"  # the same lab, named as a re-run
    claimed = tmp_path / "claimed.mcap"
    current = {"profile": "lab", "profile_revision": str(PROFILE_REVISION)}
    _alter_one_command(path, claimed, alter=False, meta=current)
    assert not verify(claimed).ok


def test_a_profile_unchanged_since_a_revision_is_named_as_today(tmp_path: Path) -> None:
    """The ideal lab has not changed with the revisions: a log of it from revision 1 is the
    same lab as today's, and the report's label says so (no "2 versions of the simulated lab"
    for ideal logs of two revisions); the lab of revision 1 keeps its own."""
    from devices.sim.profiles import PROFILE_REVISION, same_as_revision
    from study.analysis.extract import summarize_log

    path = tmp_path / "now.mcap"
    record_trial(TrialSetup(condition="H/V", seed=2, profile="ideal", time_limit=2.0), path)
    old = tmp_path / "old.mcap"
    _alter_one_command(path, old, alter=False, meta={"profile_revision": "1"})
    assert verify(old).ok  # it re-runs on today's ideal lab: the same
    label = f"ideal revision {PROFILE_REVISION}"
    assert summarize_log(old).meta["lab"] == summarize_log(path).meta["lab"] == label
    assert same_as_revision("lab", 1) == 1  # changed since: its own
    assert same_as_revision("lab+robot.mass=2.0", 2) == 2
    assert same_as_revision("ideal+robot.mass=2.0", 2) == PROFILE_REVISION
    assert same_as_revision("lab", PROFILE_REVISION + 1) == PROFILE_REVISION + 1  # a later one's


def test_a_log_of_revision_2_re_runs_on_the_traction_it_had(tmp_path: Path) -> None:
    """Revision 3 raised the lab's traction variation (6 % to 6.5 %): a log of revision 2 says so
    in its metadata, re-runs on revision 2's lab and verifies; claiming the current revision, it
    does not."""
    from devices.sim.profiles import PROFILE_REVISION, PROFILES, logged_revision, profile_named

    def logged_revision_of(log: Path) -> int:
        return logged_revision(read_log(log).metadata["trial"])

    then, now = profile_named("lab@2"), PROFILES["lab"]
    assert then is not None
    assert PROFILE_REVISION == 3
    assert (then.robot.traction_std, now.robot.traction_std) == (0.06, 0.065)
    assert then.robot.traction_shape == now.robot.traction_shape == "uniform"
    path = tmp_path / "then.mcap"
    record_trial(TrialSetup(condition="H/V", seed=5, profile="lab@2", time_limit=3.0), path)
    assert read_log(path).metadata["trial"]["profile_revision"] == "2"
    old = tmp_path / "old.mcap"  # as the software of revision 2 wrote it: "lab", revision 2
    _alter_one_command(path, old, alter=False, meta={"profile": "lab"})
    assert (read_log(old).metadata["trial"]["profile"], logged_revision_of(old)) == ("lab", 2)
    assert verify(old).ok
    claimed = tmp_path / "claimed.mcap"
    current = {"profile": "lab", "profile_revision": str(PROFILE_REVISION)}
    _alter_one_command(path, claimed, alter=False, meta=current)
    assert not verify(claimed).ok


@pytest.mark.parametrize(
    ("key", "pools"),
    [
        ("activation_time", 0.04),
        ("speed_correction", 2.0),
        ("felt_line", 0.05),
        ("predict_ahead", 0.3),
    ],
)
def test_a_log_from_before_a_parameter_re_runs_without_it(
    tmp_path: Path, key: str, pools: float
) -> None:
    """Logs recorded before a participant parameter existed (the hand's activation, the speed
    seen in the view's flow, the line read off the force) have no such key in their participant
    parameters; they re-run with the driver of then (the parameter's default, 0) and verify, and
    the same log claiming a pool's value does not."""
    import dataclasses
    import json

    from study.trial import participant_params

    p = dataclasses.replace(participant_params(4, 1), **{key: 0.0})
    p = dataclasses.replace(p, hand_drift=max(p.hand_drift, 0.008))  # a drift to correct
    if key == "felt_line":  # a driver that steers onto any line it knows (the expert's)
        p = dataclasses.replace(p, cue_threshold=0.002, visual_compliance=6.0)
    path = tmp_path / "then.mcap"
    record_trial(TrialSetup(condition="H/NV", seed=4, participant=1, participant_params=p,
                            time_limit=3.0), path)  # fmt: skip
    params = json.loads(read_log(path).metadata["trial"]["participant_params"])
    del params[key]  # as the software before it wrote it
    old = tmp_path / "old.mcap"
    _alter_one_command(path, old, alter=False, meta={"participant_params": json.dumps(params)})
    assert key not in read_log(old).metadata["trial"]["participant_params"]
    assert verify(old).ok
    params[key] = pools
    claimed = tmp_path / "claimed.mcap"
    _alter_one_command(path, claimed, alter=False, meta={"participant_params": json.dumps(params)})
    assert not verify(claimed).ok


def test_a_persons_master_channel_must_be_what_the_controller_read(
    logged: tuple[Path, object], tmp_path: Path
) -> None:
    """A person's /master cannot be re-derived by a re-run; at each controller step it must hold
    the position the controller read (the input is sampled once per instant)."""
    path, _ = logged
    person = {"participant_params": "null", "operator": "person", "input": "mouse"}
    same = tmp_path / "person.mcap"
    _alter_one_command(path, same, alter=False, meta=person)
    good = verify(same)
    assert good.ok, good
    assert "/master" not in good.compared  # not re-run: the person's side
    changed = tmp_path / "person-changed.mcap"
    _alter_one_command(path, changed, topic="/master", meta=person, after=10**9 + 1_000_000)
    bad = verify(changed)
    assert not bad.ok
    assert bad.problems == ("/master: the handle differs from what the controller read at 1 steps",)


def test_a_cut_off_log_is_never_identical(tmp_path: Path) -> None:
    """kill -9 during a trial leaves a file without its end: verify compares what there is, says
    how far, and exits 1."""
    path = tmp_path / "chunks.mcap"
    record_trial(SETUP, path, flush_s=0.0)  # a chunk per batch, as a slower (real-time) trial
    raw = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: len(raw) * 2 // 3])
    v = verify(cut)
    assert not v.complete
    assert not v.ok
    assert v.problems[0] == "the log is cut off (no end record)"
    assert v.problems[1:] == ()  # what there is reproduces
    assert v.max_trajectory_diff == 0.0
    assert 0.0 < v.verified_s < SETUP.time_limit
    cli = subprocess.run(
        [sys.executable, "-m", "study", "replay", str(cut), "--verify"],
        capture_output=True,
        text=True,
    )
    assert cli.returncode == 1
    assert cli.stderr.strip() == "error: not verified: the log is cut off (no end record)"
    assert f"({v.verified_s:.2f} s)" in cli.stdout


def _cut_after(src: Path, dst: Path, at_ns: int, lose_ns: int | None = None) -> None:
    """A copy of ``src`` as a crash would leave it just after every message of the instant
    ``at_ns`` was written: complete chunks up to there, no end record (and, to see it found,
    without the /tf message of ``lose_ns``)."""

    def message(name: str, rec: Message) -> bytes | None:
        late = rec.log_time > at_ns or (rec.log_time == lose_ns and name == "/tf")
        return None if late else rec.data

    _rewrite(src, dst, message)
    raw = dst.read_bytes()
    # the footer (opcode, length, summary start, summary offset start, CRC) before the magic
    summary_start = struct.unpack_from("<Q", raw, len(raw) - 8 - 29 + 9)[0]
    dst.write_bytes(raw[: summary_start - 13])  # less the data end record (13 bytes) too


def test_a_log_cut_just_after_an_instants_scene_reproduces_as_far_as_it_goes(
    logged: tuple[Path, object], tmp_path: Path
) -> None:
    """A crash can fall after the messages of a controller step's instant that the re-run
    (which ends at that step's input) never publishes: those are the cut's, not differences.
    Found on a session's log cut in half: '/tf: the messages differ from the re-run's'."""
    path, _ = logged
    whole = read_log(path)
    at = whole.messages["/tf"][len(whole.messages["/tf"]) // 2][0]
    assert at in set(whole.signal("/controller").t_ns.tolist())  # an instant with both
    cut = tmp_path / "cut.mcap"
    _cut_after(path, cut, whole.start_ns + at)  # the records hold wall-clock stamps
    log = read_log(cut)
    assert not log.complete
    assert log.messages["/tf"][-1][0] == at == int(log.signal("/controller").t_ns[-1])
    v = verify(cut)
    assert v.problems == ("the log is cut off (no end record)",)
    assert v.max_trajectory_diff == 0.0
    assert v.verified_s == pytest.approx(at * 1e-9)
    # what the re-run does publish is still compared: an earlier /tf missing is found
    earlier = whole.messages["/tf"][len(whole.messages["/tf"]) // 4][0]
    lost = tmp_path / "lost.mcap"
    _cut_after(path, lost, whole.start_ns + at, lose_ns=whole.start_ns + earlier)
    assert verify(lost).problems[1:] == ("/tf: the messages differ from the re-run's",)


@realtime
def test_wall_clock_trial_logs_deadline_statistics_each_second(tmp_path: Path) -> None:
    from study.log import TrialLog
    from study.trial import run_trial

    path = tmp_path / "wall.mcap"
    setup = TrialSetup(condition="NH/NV", seed=1, time_limit=2.5)
    with TrialLog(path, trial_metadata(setup)) as log:
        result = run_trial(setup, log=log, wall_clock=True)
    assert result.outcome == "timeout"
    timing = read_log(path).signal("/timing")
    assert len(timing) == 2  # after the first and the second second
    assert np.all(timing["virtual"] == 0.0)
    assert np.all(timing["instants"] > 1100)  # ~1200 instants a second for these rates
    assert np.all(timing["max_lateness_s"] >= timing["p99_lateness_s"])


def test_verify_a_hardware_log_rechecks_the_controller(logged, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, _ = logged
    hw = tmp_path / "hardware.mcap"
    _alter_one_command(path, hw, alter=False, kind="hardware")
    good = verify(hw)
    assert good.kind == "hardware"
    assert good.max_trajectory_diff is None  # nothing to re-simulate
    assert good.ok
    bad_path = tmp_path / "hardware-altered.mcap"
    _alter_one_command(path, bad_path, alter=True, kind="hardware")
    bad = verify(bad_path)
    assert not bad.ok
    assert bad.max_command_diff > 0


def test_a_synthetic_trial_ended_by_the_experimenter_verifies(tmp_path: Path) -> None:
    """An attempt the experimenter aborted (or a signal interrupted) ended at a moment no
    re-run of the participant reproduces: it is re-run from the controller's inputs, and the
    master channel must be what the controller read."""
    polls = [0]

    def abort() -> object:
        polls[0] += 1
        return "aborted by the experimenter" if polls[0] > 150 else None

    path = tmp_path / "aborted.mcap"
    setup = TrialSetup(condition="H/V", seed=2, time_limit=10.0)
    result = record_trial(setup, path, trial_options={"abort": abort})
    assert result.outcome == "abort"
    v = verify(path)
    assert v.ok, v
    assert "/master" not in v.compared


FORMAT1 = Path(__file__).parent.parent / "data" / "format1.mcap"


def test_a_format_1_log_still_reads_rechecks_and_says_why_it_is_not_re_run() -> None:
    """tests/data/format1.mcap was recorded by the code of 34e3e46 (the last to write format 1):
    ``record_trial(TrialSetup(condition="H/V", seed=3, participant=2, time_limit=2.0), path)``.
    It reads with the layouts its own schemas give, its controller steps re-check exactly, and
    verify says why it cannot be re-run."""
    from controller import ControllerConfig
    from study.analysis.extract import summarize_log
    from study.record import recheck_controller
    from study.replay import load_replay

    log = read_log(FORMAT1)
    assert log.format == 1
    assert {"/estimate", "/controller", "/sim/truth", "/master"} <= set(log.signals)
    est, ctl = log.estimate(), log.signal("/controller")
    assert est.topic == "/estimate"
    assert len(est) == len(ctl) > 900
    assert set(ctl.types.values()) == {"float64"}
    assert len(log.signal("/sim/truth")) == 2001  # the 1 kHz of format 1
    assert {"lam11", "next_u1_l"} <= set(ctl.fields)
    cfg = json.loads(log.metadata["trial"]["controller"])
    cfg["grasp_gain"] = __import__("controller").SymmetricGain(*cfg["grasp_gain"])
    assert recheck_controller(log, ControllerConfig(**cfg)) == (len(ctl), 0.0)
    v = verify(FORMAT1)
    assert (v.max_command_diff, v.compared) == (0.0, ("/estimate", "/controller"))
    assert not v.ok
    assert len(v.problems) == 1
    assert "log format 1" in v.problems[0]
    s = summarize_log(FORMAT1)
    assert s.outcome == "timeout"
    assert s.time_s == pytest.approx(2.0)
    assert len(s.track["x1"]) > 10
    assert np.isin(s.track["x1"], est["x1"]).all()
    replay = load_replay(FORMAT1)
    assert replay.q.shape == (len(ctl), 6)
    assert np.array_equal(replay.efx, ctl["efx"])  # format 1 had e_f at every step


def test_the_gains_channel_follows_the_ramp_after_line_2(tmp_path: Path) -> None:
    """Across line 2 the gains change at every step of the 1.5 s ramp and once more when the
    feedforward goes off: /controller/gains holds a message exactly where they change, and held
    from step to step it gives the gains the trial used (its in-memory record); verify agrees."""
    path = tmp_path / "ramp.mcap"
    result = record_trial(TrialSetup(condition="H/V", seed=2, participant=1, time_limit=13.0), path)
    assert result.line2_time is not None
    assert result.line2_time < 11.0
    data = read_log(path)
    gains, ctl, s = data.signal("/controller/gains"), data.signal("/controller"), result.signals
    names = ("lam11", "lam12", "lam22", "feedforward")
    used = np.column_stack([s[f] for f in names])  # the gains of each step, from memory
    changes = np.flatnonzero(np.any(np.diff(used, axis=0) != 0, axis=1)) + 1
    assert gains.t_ns.tolist() == [int(ctl.t_ns[0]), *ctl.t_ns[changes].tolist()]
    assert 700 <= len(gains) <= 800  # about 1.5 s at 500 Hz
    at = np.searchsorted(gains.t_ns, ctl.t_ns, side="right") - 1
    assert np.array_equal(np.column_stack([gains[f] for f in names])[at], used)
    assert set(gains["kh"]) == {52.0}
    assert verify(path).ok


def test_a_trial_in_a_scaled_command_space_logs_and_verifies(tmp_path: Path) -> None:
    """With the paper protocol's command space (2.5 x the handle), the log holds the commands
    the controller read, its settings reproduce them, and the re-run from the recorded commands
    (which serves them as they are, unscaled) is identical."""
    import dataclasses

    from controller.step import ControllerConfig
    from study.logread import read_log
    from study.protocol import load_protocol

    cfg = load_protocol("paper").controller
    assert cfg.command_scale == 2.5
    setup = dataclasses.replace(SETUP, controller=cfg, time_limit=12.0)
    path = tmp_path / "scaled.mcap"
    record_trial(setup, path)
    log = read_log(path)
    meta = json.loads(log.metadata["trial"]["controller"])
    assert ControllerConfig(**{**meta, "grasp_gain": cfg.grasp_gain}) == cfg
    ctl, master = log.signals["/controller"], log.signals["/master"]
    # the command reaches past the handle's 8 cm reach, as only a scaled space can
    assert np.max(np.hypot(ctl["xh"], ctl["yh"])) > 0.08
    assert np.max(np.hypot(master["xh"], master["yh"])) <= 2.5 * 0.08 + 0.01
    result = verify(path)
    assert result.ok, result.problems
    assert result.max_trajectory_diff == 0.0
    assert result.max_command_diff == 0.0


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_the_line_2_event_says_whether_the_gains_degrade(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, compiled: bool
) -> None:
    """The line-2 event's detail says whether the trial degrades its gains there; a log of
    before, whose line-2 event said so in every trial, still verifies identical, and a line-2
    event with any other detail does not."""
    from study import logformat

    def line2(path: Path, degrade: bool) -> str:
        record_trial(
            TrialSetup(condition="H/V", seed=2, participant=1, degrade=degrade, time_limit=11.0),
            path,
            trial_options={"compiled": compiled},
        )
        return next(d for _, e, d in read_log(path).events() if e == "line2")

    assert line2(tmp_path / "degrades.mcap", True) == logformat.LEGACY_LINE2_DETAIL
    keeps = line2(tmp_path / "keeps.mcap", False)
    assert "no gain degradation" in keeps
    assert "degradation starts" not in keeps
    for name in ("degrades.mcap", "keeps.mcap"):
        assert verify(tmp_path / name).ok, name
    with monkeypatch.context() as m:
        m.setattr(logformat, "line2_detail", lambda degrade: logformat.LEGACY_LINE2_DETAIL)
        assert line2(tmp_path / "before.mcap", False) == logformat.LEGACY_LINE2_DETAIL
        m.setattr(logformat, "line2_detail", lambda degrade: "robot 1 crossed line 2")
        line2(tmp_path / "other.mcap", False)
    before = verify(tmp_path / "before.mcap")
    assert before.ok, before.problems
    other = verify(tmp_path / "other.mcap")
    assert "/events: the messages differ from the re-run's" in other.problems
