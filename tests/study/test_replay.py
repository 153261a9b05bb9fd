"""Replay: rendering a logged trial to a video without a display."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from study.log import LogError
from study.record import record_trial
from study.replay import frame_steps, load_replay, render
from study.trial import TrialSetup


@pytest.fixture(scope="module")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "short.mcap"
    record_trial(TrialSetup(condition="H/V", seed=1, time_limit=6.0), path)
    return path


def test_load_replay_follows_the_log(short_log: Path) -> None:
    data = load_replay(short_log)
    assert data.t[0] >= 0.0
    assert data.t[-1] == pytest.approx(6.0, abs=0.01)
    assert data.q.shape == (len(data.t), 6)
    assert data.title.startswith("H/V, seed 1")
    steps = frame_steps(data, fps=5, speed=2.0)
    span = data.t[-1] - data.t[0]
    assert len(steps) == int(span / 0.4) + 1  # 2 trial seconds a second at 5 frames a second
    assert steps == sorted(steps)


def test_render_gif_headless_shows_the_robots_moving(short_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "trial.gif"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    args = ["replay", str(short_log), "--out", str(out), "--speed", "3", "--fps", "4"]
    cli = subprocess.run(
        [sys.executable, "-m", "study", *args], capture_output=True, text=True, env=env
    )
    assert cli.returncode == 0, cli.stderr
    assert (
        "rendering [" not in cli.stderr
    )  # no progress bar into a pipe (tests/study/test_console.py)
    with Image.open(out) as im:
        frames = int(getattr(im, "n_frames", 1))
        assert frames == len(frame_steps(load_replay(short_log), 4, 3.0))
        assert frames >= 8
        im.seek(0)
        first = np.asarray(im.convert("RGB"), dtype=float)
        im.seek(frames - 1)
        last = np.asarray(im.convert("RGB"), dtype=float)
    assert first.shape[0] > 300
    assert np.abs(first - last).mean() > 0.05  # frames differ: the robots moved


def test_render_mp4(short_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "trial.mp4"
    assert render(short_log, out, fps=4, speed=6.0) == len(
        frame_steps(load_replay(short_log), 4, 6.0)
    )
    head = out.read_bytes()[:12]
    assert head[4:8] == b"ftyp"  # an MP4 container


def test_bad_replays(short_log: Path, tmp_path: Path) -> None:
    with pytest.raises(LogError, match=r"must end in \.mp4 or \.gif"):
        render(short_log, tmp_path / "x.avi")
    existing = tmp_path / "exists.gif"
    existing.write_bytes(b"keep")
    with pytest.raises(LogError, match="already exists"):
        render(short_log, existing)
    assert existing.read_bytes() == b"keep"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    cli = subprocess.run(
        [sys.executable, "-m", "study", "replay", str(short_log)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert cli.returncode == 1
    assert (
        cli.stderr.strip()
        == "error: no display: use --out trial.mp4 (or .gif) to render a video instead"
    )
    # a file that is not there, or not a log, is said first, display or not
    for bad in (tmp_path / "none.mcap", tmp_path):
        cli = subprocess.run(
            [sys.executable, "-m", "study", "replay", str(bad)],
            capture_output=True, text=True, env=env,
        )  # fmt: skip
        assert cli.returncode == 1
        assert cli.stderr.startswith(f"error: {bad}")
        assert "display" not in cli.stderr
        assert len(cli.stderr.strip().splitlines()) == 1


def test_the_device_panel_draws_the_handle_inside_its_workspace(short_log: Path) -> None:
    """The log's xh, yh are in the command space (the handle times ``command_scale``); the
    panel draws the handle's plane, as the participant's screen does, so the command point
    stays on the panel (it ran off its top at 2.5 times the handle)."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    from study.logread import read_log
    from study.replay import Viewer

    log = read_log(short_log)
    scale = json.loads(log.metadata["trial"]["controller"])["command_scale"]
    assert scale == 2.5  # the paper protocol's command space
    data = load_replay(short_log)
    assert data.scale == scale
    viewer = Viewer(data)
    dev = viewer.fig.axes[1]  # the device panel (the top-down view is the first)
    (x_hi, x_lo), (y_lo, y_hi) = dev.get_xlim(), dev.get_ylim()  # +xh drawn to the left
    assert np.max(np.abs(data.yh)) > y_hi  # the command itself leaves the panel's range
    for k in range(0, len(data.t), 50):
        viewer.draw(k)
        x, y = (float(np.asarray(v)[0]) for v in viewer.command.get_data())
        assert (x, y) == pytest.approx((data.xh[k] / scale, data.yh[k] / scale))
        assert x_lo <= x <= x_hi
        assert y_lo <= y <= y_hi
        mx, my = (np.asarray(v, dtype=float) for v in viewer.mismatch.get_data())  # d
        assert (mx[1], my[1]) == (x, y)
        assert np.hypot(mx[1] - mx[0], my[1] - my[0]) <= np.hypot(x, y) + 1e-12
    assert "the command is 2.5 x the handle" in dev.get_title()


def test_player_plays_pauses_and_changes_speed(short_log: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from study.replay import Player, Viewer

    player = Player(Viewer(load_replay(short_log)), speed=1.0, interval_ms=50)
    player.tick()
    assert player.k == pytest.approx(0.05 / player.dt)  # 50 ms of trial per 50 ms tick at 1x
    player.on_key("+")
    player.tick()
    assert player.k == pytest.approx(3 * 0.05 / player.dt)  # then 2x
    player.on_key(" ")
    before = player.k
    player.tick()
    assert player.k == before  # paused
    player.on_key(" ")
    player.on_key("-")
    player.on_key("-")
    player.tick()
    assert player.k == pytest.approx(before + 0.5 * 0.05 / player.dt)  # 0.5x
    for _ in range(1000):
        player.tick()
    assert player.k == len(player.viewer.data.t) - 1  # stops at the end
    player.on_key("home")
    assert player.k == 0.0
    artists = player.tick()
    assert artists


def test_info_says_what_the_log_says(short_log: Path, tmp_path: Path) -> None:
    from study.trial import participant_params

    def info(path: Path) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "study", "replay", str(path), "--info"],
            capture_output=True,
            text=True,
        )

    cli = info(short_log)
    assert cli.returncode == 0, cli.stderr
    lines = cli.stdout.splitlines()
    assert "condition: H/V" in lines
    assert "trial seed: 1" in lines
    assert "lab: lab" in lines
    from devices.sim.profiles import PROFILE_REVISION

    assert f"lab revision: {PROFILE_REVISION}" in lines
    assert "outcome: timeout at 6.00 s (over the 6 s limit)" in lines
    assert "the file is cut off (a crash): 'study recover' can salvage it" not in lines
    # the synthetic participant's parameters, as it was drawn (study sim's draw for seed 1)
    drawn = participant_params(1, 1).as_dict()
    start = lines.index("participant:")
    shown = dict(line.split() for line in lines[start + 1 : start + 1 + len(drawn)])
    assert shown.keys() == drawn.keys()
    for name, value in drawn.items():
        assert float(shown[name]) == pytest.approx(value, rel=1e-3), name
    # a file cut off by a crash: described as far as it goes, and said so
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(short_log.read_bytes()[: short_log.stat().st_size // 2])
    cli = info(cut)
    assert cli.returncode == 0, cli.stderr
    assert "the file is cut off (a crash): 'study recover' can salvage it" in cli.stdout
    assert "condition: H/V" in cli.stdout
    # not a log: one line, no traceback
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a log")
    cli = info(junk)
    assert cli.returncode != 0
    assert len(cli.stderr.strip().splitlines()) == 1, cli.stderr
    assert cli.stderr.startswith("error: ")
    assert "Traceback" not in cli.stderr
