"""A person's whole session through the real ``study run`` in a pseudo-terminal: the participant's
window (SDL's dummy video driver) driven by a recorded mouse path fed through SDL events, the
experimenter's keys and answers, the TLX and the survey answered by key presses."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from study.record import verify
from study.subjects import add_subject
from tests.study.test_forms import ENTER, RIGHT, Pty, _answer_until, short_protocol

# The pad's centre is (800, 240) px; 0.08 m is 144 px: 20 mm forward is 36 px up.
DRIVE = [
    {"t": 0.1, "type": "mousedown", "pos": [800, 204]},
    {"t": 1.0, "type": "motion", "pos": [798, 200]},
]
CLOSE = [*DRIVE, {"t": 1.2, "type": "quit"}]


def _rig(tmp: Path, trials: list[list[dict[str, object]]] | None = None) -> Path:
    """A person's rig with a scripted mouse; by default trials 1-2 are the practice runs, 3 the
    first attempt (closed after 1.2 s), then driving."""
    trials = [DRIVE, DRIVE, CLOSE, DRIVE] if trials is None else trials
    (tmp / "path.json").write_text(json.dumps({"trials": trials}))
    rig = tmp / "person.toml"
    rig.write_text(
        'kind = "simulated"\nprofile = "lab"\nparticipant = "person"\ninput = "mouse"\n'
        'script = "path.json"\n'
    )
    return rig


def _form(t: Pty, items: int) -> None:
    """Answer every item 50 (Right), each confirmed with Enter, then review and save."""
    for _ in range(items):
        t.keys(RIGHT)
        t.keys(ENTER)
    t.keys(ENTER, settle="Save these answers")
    t.keys("y", settle="")
    t.pos = 0  # keys() starts each screen afresh


def _forms_to_the_end(t: Pty) -> None:
    """The two conditions' TLX and the survey answered, to the end of the session."""
    for _ in range(2):
        t.expect("NASA-TLX", timeout=60)
        t.pump(0.3)
        _form(t, 6)
    t.expect("Survey", timeout=60)
    t.pump(0.3)
    _form(t, 4)
    t.expect("session complete", timeout=60)


def test_a_person_runs_a_short_protocol_through_the_window(tmp_path: Path) -> None:
    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    os.environ["SDL_VIDEODRIVER"] = "dummy"
    os.environ["SDL_AUDIODRIVER"] = "dummy"
    args = ["--subject", "A", "--data", str(data), "--protocol", str(short_protocol(tmp_path))]
    t = Pty("run", *args, "--rig", str(_rig(tmp_path)))
    _answer_until(t, "attempt 2")  # the block of practice, the gain chosen, attempt 1 closed
    _forms_to_the_end(t)
    code, err = t.finish()
    assert code == 0, err
    sdir = data / "A"
    plan = json.loads((sdir / "plan.json").read_text())
    first = plan["order"][0].replace("/", "-")
    closed = json.loads((sdir / first / "attempt-01.json").read_text())
    assert (closed["outcome"], closed["reason"]) == ("aborted", "the participant closed the window")
    again = json.loads((sdir / first / "attempt-02.json").read_text())
    assert again["outcome"] == "timeout"
    assert again["counts"] == "measured"
    for cond in ("H-V", "NH-NV"):
        practice = json.loads((sdir / cond / "practice.json").read_text())
        assert practice["ended_by"] == "experimenter"
        for rec in sdir.glob(f"{cond}/*-0*.json"):
            r = json.loads(rec.read_text())
            assert (r["synthetic"], r["operator"], r["input"]) == (False, "person", "mouse"), rec
            assert r["haptic_display"] == "pull"
        tlx = json.loads((sdir / f"tlx-{cond}.json").read_text())
        assert tlx["synthetic"] is False
        assert set(tlx["ratings"].values()) == {50}
    assert json.loads((sdir / "H-V" / "haptic.json").read_text())["kh"] == 52.0
    survey = json.loads((sdir / "survey.json").read_text())
    assert survey["synthetic"] is False
    assert {v for c in survey["answers"].values() for v in c.values()} == {50}
    # the person's logs replay to the bit: the simulated lab is deterministic given the inputs,
    # the attempt aborted by the closed window as well
    for n in (1, 2):
        check = verify(sdir / first / f"attempt-0{n}.mcap")
        assert check.ok, check
    log = sdir / first / "attempt-02.mcap"
    from study.logread import read_log

    meta = read_log(log, ["/events"]).metadata["trial"]
    assert (meta["operator"], meta["input"], meta["haptic_display"]) == ("person", "mouse", "pull")
    cmd = read_log(log, ["/controller"]).signal("/controller")
    # the scripted pointer, 40 px = 22 mm of the handle forward after 1 s, in the protocol's
    # command space (the pull substitute moves the handle by tau_h / 300 N/m, under 1.5 mm here,
    # in H/V)
    from study.protocol import load_protocol

    scale = load_protocol("paper").controller.command_scale
    assert abs(float(cmd["yh"][len(cmd) // 2]) - scale * 40 / 1800) < scale * 0.0015


def test_a_window_that_cannot_open_is_refused_before_anything_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    before = sorted(p.name for p in (data / "A").iterdir())
    monkeypatch.setenv("SDL_VIDEODRIVER", "no-such-driver")
    args = ["--subject", "A", "--data", str(data), "--protocol", str(short_protocol(tmp_path))]
    t = Pty("run", *args, "--rig", str(_rig(tmp_path)))
    code, err = t.finish()
    assert code == 1
    assert err.count("\n") == 1
    assert err.startswith("error: the participant's window did not open")
    assert sorted(p.name for p in (data / "A").iterdir()) == before  # not even the plan


def test_a_person_needs_the_experimenters_console(tmp_path: Path) -> None:
    from tests.study.conftest import run_study

    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    args = ["--subject", "A", "--data", str(data), "--protocol", str(short_protocol(tmp_path))]
    r = run_study("run", *args, "--rig", str(_rig(tmp_path)))  # no terminal
    assert r.returncode == 1
    assert "needs the experimenter's console" in r.stderr
    assert not (data / "A" / "plan.json").exists()


def test_ctrl_c_in_a_persons_attempt_keeps_it_and_the_same_command_resumes(
    tmp_path: Path,
) -> None:
    import time

    from tests.study.conftest import run_study

    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    os.environ["SDL_VIDEODRIVER"] = "dummy"
    rig = _rig(tmp_path, [DRIVE])
    protocol = str(short_protocol(tmp_path))
    args = ["--subject", "A", "--data", str(data), "--protocol", protocol]
    t = Pty("run", *args, "--rig", str(rig))
    _answer_until(t, "attempt 1")
    t.expect("||d|| ")  # the attempt is live
    time.sleep(0.5)
    os.write(t.master, b"\x03")  # Ctrl-C on the terminal: the whole process group gets SIGINT
    code, err = t.finish()
    assert code == 130, err
    assert err.count("\n") == 1  # one line: no traceback from the window's process either
    # the hint is the whole command: without its rig it would not resume (below)
    again = f"study run --subject A --protocol {protocol} --rig {rig} --data {data}"
    assert err.strip() == f"error: interrupted; '{again}' resumes"
    plan = json.loads((data / "A" / "plan.json").read_text())
    first = data / "A" / plan["order"][0].replace("/", "-")
    rec = json.loads((first / "attempt-01.json").read_text())
    assert rec["outcome"] == "aborted"
    assert rec["reason"] == "interrupted"
    # resumed on the default rig, a synthetic participant would finish the person's session
    kept = {p: p.read_bytes() for p in (data / "A").rglob("*") if p.is_file()}
    other = run_study("run", *args)
    assert other.returncode == 1
    named = sorted((data / "A").glob("*/practice-*.json"))[0].relative_to(data / "A")
    assert other.stderr.strip() == (
        "error: subject A: the session was begun by a person on the simulated lab "
        f"({named}), and rig sim-lab seats a synthetic participant on the simulated lab: "
        "resume it on the rig it began on (--rig)"
    )
    assert {p: p.read_bytes() for p in (data / "A").rglob("*") if p.is_file()} == kept
    t = Pty("run", *args, "--rig", str(rig))  # the same command resumes: attempt 2, the forms
    _forms_to_the_end(t)
    code, err = t.finish()
    assert code == 0, err
    assert json.loads((first / "attempt-02.json").read_text())["outcome"] == "timeout"
    assert len(list((data / "A").glob("*/practice-01.json"))) == 2  # practice was not redone
    report = run_study("report", "--data", str(data), "--reports", str(tmp_path / "reports"))
    assert report.returncode == 0, report.stderr
    md = (tmp_path / "reports" / "report.md").read_text()
    assert "**Haptic substitute**" in md
    assert "`pull`" in md


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_the_window_never_outlives_its_session(tmp_path: Path, how: str) -> None:
    import signal
    import time

    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    os.environ["SDL_VIDEODRIVER"] = "dummy"
    args = ["--subject", "A", "--data", str(data), "--protocol", str(short_protocol(tmp_path))]
    t = Pty("run", *args, "--rig", str(_rig(tmp_path)))
    if t.expect("gain to try", "||d|| ", timeout=60) == "gain to try":  # H/V came first
        os.write(t.master, b"\r")
        t.expect("||d|| ")  # a practice run is live, the window open
    windows = [
        p for p in _children(t.proc.pid) if "spawn" in Path(f"/proc/{p}/cmdline").read_text()
    ]
    assert windows, "no window process"
    t.proc.send_signal(getattr(signal, how))
    code, err = t.finish()
    assert code == (130 if how == "SIGTERM" else -9), err
    deadline = time.monotonic() + 5
    while any(Path(f"/proc/{p}").exists() for p in windows):
        assert time.monotonic() < deadline, "the window's process outlived its session"
        time.sleep(0.05)
    # what was recorded is kept: the practice run's log, complete or recoverable
    assert list(data.glob("A/*/practice-01.mcap"))
