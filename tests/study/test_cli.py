"""The ``study`` command line through its real entry point (a subprocess)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from study import __version__
from study.logread import read_log

ROOT = Path(__file__).resolve().parents[2]


def study(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "study", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_version() -> None:
    result = study("--version")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"teleop-study {__version__}"
    assert re.fullmatch(r"\d+\.\d+\.\d+.*", __version__)


def test_help_lists_the_commands() -> None:
    for args in (("--help",), ()):
        result = study(*args)
        assert result.returncode == 0, result.stderr
        assert "Usage" in result.stdout
        assert "demo" in result.stdout


def test_demo_prints_table_1_metrics_and_the_degradation_shows() -> None:
    result = study("closed-loop", "--seconds", "12", "--degrade-at", "6")
    assert result.returncode == 0, result.stderr
    rows = {}
    for line in result.stdout.splitlines():
        m = re.match(r"(\S.*?\))\s+([0-9.]+)\s+([0-9.]+)$", line)
        if m:
            rows[m.group(1)] = (float(m.group(2)), float(m.group(3)))
    assert len(rows) == 8, result.stdout
    high, low = rows["|ew| RMS (rad/s)"]
    assert low > 10 * high  # degrading the gain and dropping the feedforward costs tracking
    assert rows["|eL| MAX (m)"][1] < 0.01  # the grasp holds (seed: below 1 cm)


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (("closed-loop", "--seconds", "abc"), 2, "Invalid value for '--seconds'"),
        (("closed-loop", "--bogus"), 2, "No such option: --bogus"),
        (("nope",), 2, "No such command 'nope'"),
        (("closed-loop", "--seconds", "0"), 2, "'--seconds': must be > 0, got 0"),
        (("closed-loop", "--seconds", "5", "--degrade-at", "9"), 1, "degrade-at: must be in"),
    ],
)
def test_bad_input_is_one_line_and_non_zero(args: tuple[str, ...], code: int, message: str) -> None:
    result = study(*args)
    assert result.returncode == code
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    assert message in lines[0]
    assert "Traceback" not in result.stderr + result.stdout


def test_ci_runs_exactly_the_readme_test_command() -> None:
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)\n```", readme, flags=re.S)
    assert len(blocks) >= 2
    assert "study demo" in blocks[0]
    test_command = blocks[1].strip()
    assert "pytest" in test_command
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == test_command


def test_sim_prints_outcome_and_table_1_metrics() -> None:
    result = study("sim", "--condition", "H/V", "--seed", "1")
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "outcome: success" in out
    assert "||d|| MAX (m)" in out
    assert "after line 2" in out
    assert "(gain degradation starts)" in out


def test_sim_makes_the_folders_of_its_out_file(tmp_path: Path) -> None:
    """--out in a folder that does not exist yet: made, as compare's and export's are; one under
    a file cannot be, and says so in one line (exit 1)."""
    out = tmp_path / "new" / "deeper" / "t.mcap"
    result = study("sim", "--seed", "2", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert read_log(out).complete
    (tmp_path / "file").write_text("x")
    bad = tmp_path / "file" / "t.mcap"
    result = study("sim", "--seed", "2", "--out", str(bad))
    assert result.returncode == 1
    assert result.stderr.strip() == f"error: {bad}: {bad.parent} is a file, not a folder"
    deeper = tmp_path / "file" / "x" / "t.mcap"
    result = study("sim", "--seed", "2", "--out", str(deeper))
    assert result.returncode == 1
    assert result.stderr.strip() == f"error: {deeper}: cannot create its folder (Not a directory)"


def test_sim_text_says_when_a_trial_does_not_degrade() -> None:
    import dataclasses

    from study.sim import format_text, simulate
    from study.trial import run_trial

    setup, _ = simulate("H/V", 1, "lab", 1)
    whole = dataclasses.replace(setup, degrade=False)
    text = format_text(whole, run_trial(whole))
    assert "(no degradation in this trial)" in text
    assert "gain degradation starts" not in text


def test_sim_text_says_when_robot_1_turned_around() -> None:
    """The performance protocol's expert without its speed seen in the view's flow (the driver
    of before) turns robot 1 around in NH/NV; the text says for how long; with it, nothing."""
    import dataclasses

    import numpy as np

    from study.protocol import load_protocol
    from study.session import _setup
    from study.sim import format_text
    from study.trial import run_trial

    protocol = load_protocol("performance")
    drawn = protocol.population.draw(np.random.default_rng([1, 1, 0]))
    texts = []
    for correction in (0.0, drawn.speed_correction):
        p = dataclasses.replace(drawn, speed_correction=correction)
        setup = _setup(protocol, "NH/NV", 1001, "lab", p, 52.0, False, 25.0)
        texts.append(format_text(setup, run_trial(setup)))
    assert "robot 1 turned around for " in texts[0]
    assert "turned around" not in texts[1]


def test_sim_json_depends_only_on_the_inputs() -> None:
    import json

    args = (
        "sim",
        "--condition",
        "nh/nv",
        "--seed",
        "3",
        "--participant",
        "2",
        "--profile",
        "lab",
        "--json",
    )
    first, second = study(*args), study(*args)
    assert first.returncode == 0, first.stderr
    assert first.stdout == second.stdout
    data = json.loads(first.stdout)
    assert data["condition"] == "NH/NV"
    assert data["outcome"] in {"success", "collision", "timeout"}
    assert set(data["metrics"]) == {
        "eL_rms", "eL_max", "ev_rms", "ev_max", "ew_rms", "ew_max", "d_rms", "d_max"
    }  # fmt: skip
    assert 0 < data["time_s"] <= 100.0
    other = study("sim", "--condition", "nh/nv", "--seed", "4", "--participant", "2", "--json")
    assert json.loads(other.stdout)["metrics"] != data["metrics"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("sim", "--condition", "HV"), "'--condition': must be one of NH/NV, H/NV, NH/V, H/V"),
        (("sim", "--condition", "X/Y"), "'--condition': must be one of NH/NV, H/NV, NH/V, H/V"),
        (("sim", "--profile", "moon"), "'--profile': must be one of ideal, lab"),
        (("sim", "--seed", "-1"), "'--seed': Input should be greater than or equal to 0"),
        (("sim", "--participant", "0"), "'--participant': Input should be greater than or equal"),
        (("sim", "--seed", "x"), "Invalid value for '--seed'"),
        (("demo", "--seed", "-1"), "'--seed'"),
        (("demo", "--jobs", "0"), "'--jobs'"),
        (("demo", "--subjects", "0"), "'--subjects'"),
        (("report", "--jobs", "0"), "'--jobs'"),
        (("closed-loop", "--seconds", "0"), "'--seconds': must be > 0"),
        (("closed-loop", "--kh", "-1"), "'--kh'"),
        (("replay", "x.mcap", "--speed", "0"), "'--speed': must be > 0"),
        (("replay", "x.mcap", "--fps", "0"), "'--fps'"),
        (("tlx", "A", "--condition", "X/Y"), "'--condition': must be one of"),
        (("tlx", "A", "--condition", "H/V", "--failures", "-1"), "'--failures'"),
    ],
)
def test_bad_option_values_are_usage_errors(args: tuple[str, ...], message: str) -> None:
    result = study(*args)
    assert result.returncode == 2, result.stderr  # like every other usage error
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: Invalid value for ")
    assert message in lines[0]


def test_help_offers_completion_and_shows_no_type_for_flags() -> None:
    top = study("--help").stdout
    assert "--install-completion" in top
    assert "--show-completion" in top
    for command in ("sim", "report", "replay", "tlx"):
        out = study(command, "--help").stdout
        assert "<bool>" not in out, command
        assert "--help" in out
    # from bash, as a user would: the completion detects the shell it is run from. (A lone
    # command in 'bash -c' is exec'd in bash's place, and its parent would be this test's
    # process: the command substitution keeps a bash between them.)
    shown = subprocess.run(
        ["bash", "-c", f'out="$({sys.executable} -m study --show-completion)" && echo "$out"'],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert shown.returncode == 0, shown.stderr
    assert "complete" in shown.stdout


def test_study_check_opens_the_simulated_devices_and_says_what_it_found() -> None:
    r = study("check")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert [ln.split()[:2] for ln in lines[:4]] == [
        ["ok", "mocap"],
        ["ok", "robots"],
        ["ok", "master"],
        ["ok", "camera"],
    ]
    assert "driven then stopped: standing" in r.stdout
    assert lines[-1] == "rig sim-lab: every device works"


def test_study_check_on_a_persons_rig_opens_the_window_or_fails_in_one_line(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    r = study("check", "--rig", "sim-person")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("ok   screen  participant's window up")
    monkeypatch.setenv("SDL_VIDEODRIVER", "no-such-driver")
    r = study("check", "--rig", "sim-person")
    assert r.returncode == 1
    assert r.stderr.count("\n") == 1
    assert r.stderr.startswith(
        "error: rig sim-person: screen: the participant's window did not open"
    )


def test_each_commands_summary_reads_as_one_line() -> None:
    """The command list shows each docstring's first paragraph as running text: on a terminal
    wide enough, every command's summary is on its one row (typer's rich help kept the
    docstring's line breaks, mid-sentence)."""
    import inspect
    import os

    from study.cli import app

    wide = {**os.environ, "COLUMNS": "400", "TERM": "dumb"}
    for group, args in (
        (app, ("--help",)),
        (app.registered_groups[0].typer_instance, ("subjects", "--help")),
    ):
        assert group is not None
        r = subprocess.run(
            [sys.executable, "-m", "study", *args], capture_output=True, text=True, env=wide,
            timeout=60, check=False,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        for info in group.registered_commands:
            assert info.callback is not None
            name = info.name or info.callback.__name__.replace("_", "-")
            summary = " ".join(
                inspect.cleandoc(info.callback.__doc__ or "").split("\n\n")[0].split()
            )
            rows = [line for line in r.stdout.splitlines() if f" {name} " in line]
            assert any(summary in " ".join(row.split()) for row in rows), (name, summary, rows)


def test_every_one_subject_command_takes_the_subject_either_way(tmp_path: Path) -> None:
    """``study run --subject A`` is how a session is started, so the other commands that take
    one subject take ``--subject A`` as well as ``A``; naming two, or none, is a usage error."""
    data = str(tmp_path / "data")
    for sid in ("A", "B"):
        add = study("subjects", "add", sid, "--consent-given", "--consent-form", "v1",
                    "--no-demographics", "--data", data)  # fmt: skip
        assert add.returncode == 0, add.stderr
    for command in ("plan", "status"):
        positional, flagged = (
            study(command, *s, "--data", data) for s in (["A"], ["--subject", "A"])
        )
        assert positional.returncode == flagged.returncode == 0, flagged.stderr
        assert positional.stdout == flagged.stdout
        assert flagged.stdout.startswith("A: ")
        assert "B:" not in flagged.stdout  # the one subject, not all
    done = study("run", "B", "--protocol", "performance", "--data", data)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().endswith("B: session complete")
    again = study("run", "--subject", "B", "--protocol", "performance", "--data", data)
    assert again.returncode == 0, again.stderr
    assert again.stdout.strip().endswith("B: session complete")  # resumed: nothing left to do
    out = study("exclude", "--subject", "B", "--reason", "pilot", "--data", data)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "data" / "B" / "exclusion.json").is_file()
    for command in ("plan", "run", "tlx", "survey", "exclude"):
        extra = {"tlx": ["--condition", "H/V"], "exclude": ["--reason", "x"]}.get(command, [])
        cases: tuple[tuple[list[str], str], ...] = (
            (["A", "--subject", "B"], "two subjects, A and --subject B"),
            ([], f"which subject? study {command} A (or --subject A)"),
        )
        for names, said in cases:
            bad = study(command, *names, *extra, "--data", data)
            assert bad.returncode == 2, (command, bad.stderr)
            (line,) = bad.stderr.strip().splitlines()
            assert line.startswith(f"error: {said}"), line
    same = study("plan", "A", "--subject", "A", "--data", data)  # the same one twice is one
    assert same.returncode == 0, same.stderr
