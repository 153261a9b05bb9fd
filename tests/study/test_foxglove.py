"""Every channel of a trial log decodes with Foxglove's own parsers (Node packages).

``tests/foxglove/check.mjs`` reads the file with ``@mcap/core``'s indexed reader (the Foxglove
app's), decodes each ros2msg/cdr channel with ``@foxglove/rosmsg`` and
``@foxglove/rosmsg2-serialization`` from the schema text in the file, and validates each JSON
message with ajv against the JSON schema in the file, which must be the official one from
``@foxglove/schemas``. The packages are installed here with ``npm ci`` from the committed lock
file (the test command needs Node and npm, as the machine has; no skip).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from study.log import TrialLog
from study.logformat import IMAGE_SCHEMA, IMAGE_TOPIC, ROS2_FIELD, SIGNALS
from study.logread import read_log
from study.record import record_trial
from study.trial import TrialSetup

NODE_DIR = Path(__file__).resolve().parents[1] / "foxglove"
EVERY = 7  # the Node side returns every 7th message of each channel, decoded


@pytest.fixture(scope="session")
def node_parsers() -> Path:
    """``tests/foxglove`` with its node_modules installed from the lock file."""
    npm = shutil.which("npm")
    assert npm is not None, "the Foxglove checks need npm"
    assert shutil.which("node") is not None, "the Foxglove checks need Node"
    stamp = NODE_DIR / "node_modules" / ".package-lock.json"
    lock = NODE_DIR / "package-lock.json"
    if not stamp.exists() or stamp.stat().st_mtime < lock.stat().st_mtime:
        subprocess.run(
            [npm, "ci", "--no-audit", "--no-fund", "--silent"], cwd=NODE_DIR, check=True,
            timeout=600,
        )  # fmt: skip
    return NODE_DIR


def _foxglove(node_dir: Path, path: Path, every: int = EVERY) -> dict[str, Any]:
    done = subprocess.run(
        ["node", "check.mjs", str(path), str(every)], cwd=node_dir, capture_output=True,
        text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result: dict[str, Any] = json.loads(done.stdout)
    return result


@pytest.fixture(scope="module", params=["whole", "streamed"])
def trial_log(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest) -> Path:
    """A simulated trial's log as `study sim --out` writes it (compiled, the file written whole),
    and as the Python loop streams it (every other trial: people, hardware, --live)."""
    path = tmp_path_factory.mktemp("fox") / "trial.mcap"
    options = {"compiled": False} if request.param == "streamed" else {}
    setup = TrialSetup(condition="H/V", seed=4, participant=2, time_limit=3.0)
    record_trial(setup, path, trial_options=options)
    return path


def _same(ours: float, theirs: float | None) -> bool:
    return (theirs is None and math.isnan(ours)) or ours == theirs  # JSON writes NaN as null


def test_every_channel_of_a_trial_decodes_in_foxglove_to_the_logged_values(
    node_parsers: Path, trial_log: Path
) -> None:
    found = _foxglove(node_parsers, trial_log)
    data = read_log(trial_log)
    assert set(found["topics"]) == set(data.topics)
    for topic, entry in found["topics"].items():
        assert entry["errors"] == [], (topic, entry["errors"])
    for topic, spec in SIGNALS.items():
        entry, sig = found["topics"][topic], data.signal(topic)
        assert entry["fields"] == list(spec.fields), topic
        assert entry["count"] == len(sig) > 0, topic
        for k, (log_time, publish_time, value) in zip(
            range(0, len(sig), EVERY), entry["samples"], strict=True
        ):
            assert int(publish_time) == sig.t_ns[k], topic  # trial time
            assert int(log_time) == data.start_ns + sig.t_ns[k], topic  # the wall clock
            for name in spec.fields:
                assert _same(float(sig[name][k]), value[name]), (topic, name, k)
    for topic in ("/foxglove/scene", "/tf"):
        entry = found["topics"][topic]
        assert entry["official"], topic
        assert entry["same_as_official"], topic
        ours = data.messages[topic]
        assert entry["count"] == len(ours)
        assert [v for _, _, v in entry["samples"]] == [m for _, m in ours[::EVERY]]
    events = found["topics"]["/events"]
    assert [v["event"] for _, _, v in events["samples"]] == [e for _, e, _ in data.events()][
        ::EVERY
    ]
    assert found["metadata"]["clock"]["start_ns"] == str(data.start_ns)
    assert found["metadata"]["trial"] == data.metadata["trial"]


def test_the_cameras_pictures_decode_in_foxglove(node_parsers: Path, tmp_path: Path) -> None:
    path = tmp_path / "rig.mcap"
    jpegs = [bytes([0xFF, 0xD8]) + bytes(range(n)) + bytes([0xFF, 0xD9]) for n in (0, 3, 250)]
    with TrialLog(path, {"kind": "hardware"}, images=True) as log:
        for k, jpeg in enumerate(jpegs):
            log.image(k * 33_000_000, jpeg)
    found = _foxglove(node_parsers, path, every=1)["topics"][IMAGE_TOPIC]
    assert found["errors"] == []
    assert found["schema"] == "foxglove_msgs/msg/CompressedImage"
    start = read_log(path).start_ns
    assert found["count"] == len(found["samples"]) == len(jpegs)
    for k, (_, _, value) in enumerate(found["samples"]):
        stamp = value["timestamp"]
        assert stamp["sec"] * 10**9 + stamp["nanosec"] == start + k * 33_000_000
        size = len(jpegs[k])
        assert (value["frame_id"], value["format"], value["data"]) == ("camera", "jpeg", size)


def test_every_field_name_follows_the_ros2_rule_the_parser_enforces(node_parsers: Path) -> None:
    names = [f for spec in SIGNALS.values() for f in spec.fields]
    lines = IMAGE_SCHEMA.decode().splitlines()
    names += [ln.split()[1] for ln in lines if " " in ln and not ln.startswith("MSG:")]
    assert all(ROS2_FIELD.fullmatch(n) for n in names), [
        n for n in names if not ROS2_FIELD.fullmatch(n)
    ]
    # the rule is Foxglove's: its parser rejects the names the log had before (u1L)
    script = (
        'import { parse } from "@foxglove/rosmsg";'
        "for (const t of ['float64 u1_l', 'float64 u1L']) {"
        "  try { parse(t, { ros2: true }); console.log('ok'); }"
        "  catch { console.log('rejected'); } }"
    )
    done = subprocess.run(
        ["node", "--input-type=module", "-e", script], cwd=node_parsers, capture_output=True,
        text=True, timeout=60, check=True,
    )  # fmt: skip
    assert done.stdout.split() == ["ok", "rejected"]
    assert not ROS2_FIELD.fullmatch("u1L")
    assert all(ROS2_FIELD.fullmatch(n) for n in ("x1", "tau_x", "next_u1_l", "phi2_rate"))
