"""``--live``: Foxglove's WebSocket server (foxglove-sdk) fed by the log writer's thread, checked
with a WebSocket client on loopback speaking the Foxglove protocol (subprotocol
``foxglove.sdk.v1``: a JSON ``advertise`` of the channels, a ``subscribe``, then binary
message-data frames: opcode 1, subscription id u32, log time u64, the message)."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
from websockets.sync.client import ClientConnection, connect

from study.live import LiveError, LiveView
from study.log import TrialLog
from study.logformat import SIGNALS
from study.logread import read_log
from study.record import record_trial
from study.trial import TrialSetup


def _advertised(ws: ClientConnection, wanted: set[str]) -> dict[str, dict[str, Any]]:
    """Read text frames until every wanted topic has been advertised."""
    channels: dict[str, dict[str, Any]] = {}
    while not wanted <= set(channels):
        frame = ws.recv(timeout=10)
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == "advertise":
                channels |= {c["topic"]: c for c in msg["channels"]}
    return channels


def _messages(ws: ClientConnection, count: int) -> list[tuple[int, int, bytes]]:
    out: list[tuple[int, int, bytes]] = []
    while len(out) < count:
        frame = ws.recv(timeout=20)
        if isinstance(frame, bytes) and frame[0] == 1:
            sub, t = struct.unpack_from("<IQ", frame, 1)
            out.append((sub, t, frame[13:]))
    return out


def test_a_recorded_trial_reaches_a_foxglove_client_as_it_is_written(tmp_path: Path) -> None:
    view = LiveView(port=0)
    try:
        with connect(view.url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:  # type: ignore[list-item]
            info = json.loads(str(ws.recv(timeout=10)))
            assert info["op"] == "serverInfo"
            path = tmp_path / "trial.mcap"
            ready = threading.Event()
            go = threading.Event()
            published: set[str] = set()
            original = view.publish

            def spy(channel: Any, log_time: int, data: bytes) -> None:
                published.add(threading.current_thread().name)
                original(channel, log_time, data)

            view.publish = spy  # type: ignore[method-assign]

            def trial() -> None:
                setup = TrialSetup(condition="H/V", seed=3, participant=1, time_limit=1.0)
                ready.set()
                go.wait(20)
                record_trial(setup, path, live=view)

            # the channels are advertised once the log registers them; subscribe, then run
            with TrialLog(tmp_path / "first.mcap", {"k": "v"}, live=view):
                pass
            chans = _advertised(ws, {"/controller", "/controller/detail", "/tf", "/events"})
            assert chans["/controller"]["schemaName"] == "teleop_study/msg/ControllerStep"
            assert chans["/controller"]["encoding"] == "cdr"
            assert "float32 phi2_rate" in chans["/controller"]["schema"]
            assert "float32 u1_l" in chans["/controller/detail"]["schema"]
            assert chans["/tf"]["schemaEncoding"] == "jsonschema"
            subs = {"/controller": 1, "/events": 2}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": sid, "channelId": chans[t]["id"]} for t, sid in subs.items()]}))  # fmt: skip
            worker = threading.Thread(target=trial)
            worker.start()
            ready.wait(20)
            go.set()
            worker.join(60)
            data = read_log(path)
            ctl, events = data.signal("/controller"), data.events()
            got = _messages(ws, len(ctl) + len(events))
    finally:
        view.close()
    assert published == {"mcap-writer"}  # fed by the writer's thread, never the loop's
    by_sub: dict[int, list[tuple[int, bytes]]] = {}
    for sub, t, payload in got:
        by_sub.setdefault(sub, []).append((t, payload))
    live_ctl = by_sub[1]
    assert [t for t, _ in live_ctl] == (ctl.t_ns + data.start_ns).tolist()  # the log's times
    spec = SIGNALS["/controller"]
    for k in (0, len(ctl) // 2, len(ctl) - 1):  # the bytes the file has, field by field
        values = struct.unpack_from("<" + spec.types, live_ctl[k][1], 4)
        assert values == tuple(float(ctl[f][k]) for f in spec.fields)
    assert [json.loads(p)["event"] for _, p in by_sub[2]] == [e for _, e, _ in events]


def test_a_live_view_that_fails_never_costs_the_log(tmp_path: Path) -> None:
    view = LiveView(port=0)

    def broken(channel: Any, log_time: int, data: bytes) -> None:
        raise RuntimeError("viewer gone")

    view.publish = broken  # type: ignore[method-assign]
    try:
        path = tmp_path / "t.mcap"
        record_trial(TrialSetup(condition="NH/V", seed=1, participant=1, time_limit=1.0), path,
                     live=view)  # fmt: skip
    finally:
        view.close()
    data = read_log(path)
    assert data.complete
    assert len(data.signal("/controller")) > 400


def test_without_the_extra_the_error_says_which_to_install() -> None:
    code = (
        "import sys; sys.modules['foxglove'] = None\n"
        "from study.live import LiveError, LiveView\n"
        "try:\n    LiveView(0)\nexcept LiveError as e:\n    print(e)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=60)  # fmt: skip
    assert done.stdout.strip() == "--live needs foxglove-sdk: pip install 'teleop-study[live]'"


def test_a_taken_port_is_one_line() -> None:
    first = LiveView(port=0)
    try:
        with pytest.raises(LiveError, match=r"--live: cannot serve on 127.0.0.1:\d+"):
            LiveView(port=first.port)
    finally:
        first.close()
