"""Whole sessions on the simulated lab: order, redo, ultimate failure, forms, interruption."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from study.logread import read_log
from study.protocol import load_protocol
from study.session import run_session, synthetic_params
from study.subjects import add_subject, load_plan, make_plan, status
from tests.study.conftest import DemoStudy, run_study


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    data = tmp_path_factory.mktemp("session") / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    events: list[str] = []
    make_plan(data, "A", load_protocol("paper"), seed=1)  # reproducible trials
    run_session(data, "A", load_protocol("paper"), on_event=events.append)
    return data, events


def test_a_whole_session_follows_the_plan(session) -> None:  # type: ignore[no-untyped-def]
    data, events = session
    plan = load_plan(data, "A")
    started = [e.split(":")[0] for e in events if e.endswith("attempt 1")]
    assert tuple(started) == plan.order  # conditions in the planned order
    # a synthetic participant's practice runs to its practice time, not to a failure
    practised = [e for e in events if e.startswith(tuple(plan.order)) and "practice run 1:" in e]
    assert [e.split(":")[0] for e in practised] == list(plan.order)
    assert all(e.endswith(": its 20 s of practice done") for e in practised), practised
    for name in plan.order:  # the count in English: "1 run", "2 runs"
        runs = len(list((data / "A" / name.replace("/", "-")).glob("practice-*.json")))
        word = "run" if runs == 1 else "runs"
        assert f"{name}: practice over after {runs} {word}, ended by the" in "\n".join(events)
    (line,) = status(data, "A")
    for name in plan.order:
        n = len(list((data / "A" / name.replace("/", "-")).glob("attempt-*.json")))
        assert f"{name} done ({n} attempt{'' if n == 1 else 's'}, " in line, line
    for name in plan.order:
        slug = name.replace("/", "-")
        rec = json.loads((data / "A" / slug / "attempt-01.json").read_text())
        log = read_log(data / "A" / slug / rec["log"])
        assert log.complete
        assert log.metadata["trial"]["condition"] == name
        tlx = json.loads((data / "A" / f"tlx-{slug}.json").read_text())
        assert tlx["synthetic"] is True
        assert set(tlx["ratings"]) == {
            "mental",
            "physical",
            "temporal",
            "performance",
            "effort",
            "frustration",
        }
        assert all(v % 5 == 0 for v in tlx["ratings"].values())
    kh = {
        n: json.loads((data / "A" / n.replace("/", "-") / "haptic.json").read_text())["kh"]
        for n in plan.order
    }
    assert kh["NH/NV"] == kh["NH/V"] == 0.0
    assert kh["H/NV"] == kh["H/V"] >= 42.0  # chosen once, used for both haptic conditions
    survey = json.loads((data / "A" / "survey.json").read_text())
    assert set(survey["answers"]) == set(plan.order)
    # The manifest lists every attempt log, record and form with its SHA-256, and they match.
    import hashlib

    entries = [
        json.loads(line) for line in (data / "A" / "manifest.jsonl").read_text().splitlines()
    ]
    files = {e["file"] for e in entries}
    assert "survey.json" in files
    logs = {str(p.relative_to(data / "A")) for p in (data / "A").glob("*/*.mcap")}
    assert len(logs) >= 8  # a practice run and at least one attempt per condition
    assert {f for f in files if f.endswith(".mcap")} == logs
    for e in entries:
        assert hashlib.sha256((data / "A" / e["file"]).read_bytes()).hexdigest() == e["sha256"]


def test_resuming_a_finished_session_changes_nothing(session) -> None:  # type: ignore[no-untyped-def]
    data, _ = session
    before = _tree(data)
    run_session(data, "A", load_protocol("paper"))
    assert _tree(data) == before


def test_a_synthetic_session_is_not_resumed_by_a_person_nor_on_the_real_rig(session) -> None:  # type: ignore[no-untyped-def]
    """Its records say a synthetic participant ran it on the simulated lab: a rig that seats a
    person, or the real rig, would make one session of two (refused before anything is
    written; the CLI says it in one line). The rig it ran on is accepted."""
    from study.rig import RigError, load_rig
    from study.session import _same_participant

    data, _ = session
    _same_participant(data / "A", "A", load_rig("sim-lab"))
    first = sorted((data / "A").glob("*/practice-*.json"))[0].relative_to(data / "A")
    for rig, seats in (("sim-person", "a person on the simulated lab"),
                       ("lab-hardware", "a person on the real rig")):  # fmt: skip
        with pytest.raises(RigError) as caught:
            _same_participant(data / "A", "A", load_rig(rig))
        assert str(caught.value) == (
            f"subject A: the session was begun by a synthetic participant on the simulated lab "
            f"({first}), and rig {rig} seats {seats}: resume it on the rig it began on (--rig)"
        )


def test_a_persons_session_is_not_resumed_with_another_input(tmp_path: Path) -> None:
    """A person's runs recorded with the mouse: the rig with the mouse resumes them, one with
    the Omega 3 (or another input at the screen) is refused in one line, naming both."""
    from study.rig import RigError, load_rig
    from study.session import _same_participant

    sdir = tmp_path / "data" / "P"
    (sdir / "H-V").mkdir(parents=True)
    record = {"condition": "H/V", "run": 1, "outcome": "aborted", "synthetic": False,
              "operator": "person", "input": "mouse", "haptic_display": "pad-spring",
              "rig": "simulated"}  # fmt: skip
    (sdir / "H-V" / "practice-01.json").write_text(json.dumps(record))
    _same_participant(sdir, "P", load_rig("sim-person"))  # the mouse: resumed
    with pytest.raises(RigError) as caught:
        _same_participant(sdir, "P", load_rig("sim-omega"))
    assert str(caught.value) == (
        "subject P: the session was begun with input mouse (H-V/practice-01.json), and rig "
        "sim-omega takes omega: resume it on the rig it began on (--rig)"
    )
    gamepad = tmp_path / "pad.toml"
    gamepad.write_text('kind = "simulated"\nprofile = "lab"\nparticipant = "person"\n'
                       'input = "gamepad"\n')  # fmt: skip
    with pytest.raises(RigError, match="rig pad takes gamepad: resume it on the rig"):
        _same_participant(sdir, "P", load_rig(gamepad))


def test_failures_are_redone_until_the_ultimate_failure(tmp_path: Path) -> None:
    proto = dataclasses.replace(load_protocol("paper"), time_limit_s=4.0)  # nobody finishes in 4 s
    data = tmp_path / "data"
    add_subject(data, "F", consent_given=True, form_version="v1")
    run_session(data, "F", proto)
    for name in ("NH/NV", "H/NV", "NH/V", "H/V"):
        slug = name.replace("/", "-")
        recs = sorted((data / "F" / slug).glob("attempt-*.json"))
        assert len(recs) == 5  # five consecutive failures end the condition
        assert all(json.loads(r.read_text())["outcome"] == "timeout" for r in recs)
        assert all(json.loads(r.read_text())["counts"] == "practice" for r in recs)
        tlx = json.loads((data / "F" / f"tlx-{slug}.json").read_text())
        assert tlx["ultimate_failure"] is True
        assert tlx["performance_index"] == 100
    # Meanwhile the participant learned (the default pool's [learning]): its steering gains rose
    # with every run it completed (the four practice runs first, then the attempts in the
    # planned order), and each timeout in a condition made it faster in that condition's next;
    # a practice run that collided (the subject is drawn anew each run: its plan's seed is
    # random) made it slower in that condition.
    plan = load_plan(data, "F")
    drawn = synthetic_params(plan, proto.population)
    learning = proto.population.learning
    for j, name in enumerate(plan.order):
        slug = name.replace("/", "-")
        practice = read_log(data / "F" / slug / "practice-01.mcap").metadata["trial"]
        assert json.loads(practice["participant_params"]) == learning.practised(drawn, j).as_dict()
        hit = json.loads((data / "F" / slug / "practice-01.json").read_text())["outcome"]
        hits = int(hit == "collision")
        for k in range(1, 6):
            meta = read_log(data / "F" / slug / f"attempt-{k:02d}.mcap").metadata["trial"]
            now = json.loads(meta["participant_params"])
            runs = len(plan.order) + 5 * j + k - 1
            assert now == learning.practised(drawn, runs, hits, k - 1).as_dict()
            g = 1 + learning.skill_gain * (1 - (1 + runs) ** -learning.exponent)
            assert now["k_near"] == pytest.approx(g * drawn.k_near, rel=1e-12)
            fast = (1 + learning.timeout_speedup) ** (k - 1)
            slow = (1 - learning.collision_slowdown) ** hits
            want = fast * slow * drawn.preferred_speed
            assert now["preferred_speed"] == pytest.approx(want, rel=1e-12)


def test_an_interrupted_attempt_is_kept_marked_aborted_and_run_again(tmp_path: Path) -> None:
    data = tmp_path / "data"
    add_subject(data, "R", consent_given=True, form_version="v1")
    proto = load_protocol("paper")
    make_plan(data, "R", proto, seed=11)  # reproducible trials
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "study", "run", "--subject", "R", "--data", str(data)]
    child = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    first = None
    while first is None:  # interrupt the first attempt as soon as its log exists (the log
        # appears as its trial starts: a simulated trial then runs compiled, a few tenths of a s)
        assert child.poll() is None, child.communicate()
        logs = list(data.glob("R/*/attempt-01.mcap"))
        first = logs[0] if logs else None
        time.sleep(0.005)
    child.send_signal(signal.SIGTERM)
    out, err = child.communicate(timeout=60)
    assert child.returncode == 130, (out, err)
    hint = f"error: interrupted; 'study run --subject R --data {data}' resumes"
    assert err.strip().splitlines()[-1] == hint
    assert err.count("error: interrupted") == 1  # said once, not again by the entry point
    rec = json.loads(first.with_suffix(".json").read_text())
    assert rec["outcome"] == "aborted"
    assert read_log(first).complete  # the interrupted attempt's log was finished, not lost
    kept = first.read_bytes()
    run_session(data, "R", proto)  # resume
    assert first.read_bytes() == kept  # nothing overwritten
    second = json.loads(first.with_name("attempt-02.json").read_text())
    assert second["outcome"] in ("success", "collision", "timeout")  # the attempt ran again
    assert len(list(data.glob("R/tlx-*.json"))) == 4


def test_an_interrupted_practice_run_is_kept_and_practice_resumes(tmp_path: Path) -> None:
    data = tmp_path / "data"
    add_subject(data, "P", consent_given=True, form_version="v1")
    proto = load_protocol("paper")
    plan = make_plan(data, "P", proto, seed=12)
    slug = plan.order[0].replace("/", "-")
    cmd = [sys.executable, "-m", "study", "run", "--subject", "P", "--data", str(data)]
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = data / "P" / slug / "practice-01.mcap"
    while not log.exists():  # interrupt the first practice run as soon as its log exists
        assert child.poll() is None, child.communicate()
        time.sleep(0.005)
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=60)
    assert child.returncode == 130, err
    assert err.strip() == f"error: interrupted; 'study run --subject P --data {data}' resumes"
    assert not (data / "P" / slug / "practice.json").exists()
    kept = log.read_bytes()
    run_session(data, "P", proto)  # resume
    assert log.read_bytes() == kept
    first = json.loads(log.with_suffix(".json").read_text())
    assert first["reason"].startswith("interrupted")
    second = json.loads((data / "P" / slug / "practice-02.json").read_text())
    assert not second["reason"].startswith("interrupted")  # practice ran again after resuming
    done = json.loads((data / "P" / slug / "practice.json").read_text())
    assert done["runs"] == 2
    assert len(list(data.glob("P/*/practice.json"))) == 4


def test_study_demo_runs_a_synthetic_study_writes_its_report_and_resumes(
    demo_study: DemoStudy,
) -> None:
    data, r = demo_study.data, demo_study.result
    assert "sessions" not in r.stderr  # no progress bar into a pipe, only on a terminal
    lines = r.stdout.strip().splitlines()
    assert lines[0].startswith("S01: consent")
    assert lines[0].endswith("; complete")
    assert lines[1].startswith("S02: consent")
    for sid in ("S01", "S02", "S03", "S04"):
        rec = json.loads((data / sid / "subject.json").read_text())
        assert rec["synthetic"] is True
        assert len(list((data / sid).glob("tlx-*.json"))) == 4
    assert f"report: {demo_study.reports / 'report.md'}" in lines
    assert (demo_study.reports / "paper" / "table2.md").is_file()
    before = _tree(data)
    again = run_study(
        "demo",
        "--subjects",
        "4",
        "--seed",
        "6",
        "--data",
        str(data),
        "--reports",
        str(demo_study.reports),
    )
    assert again.returncode == 0
    assert _tree(data) == before  # a finished study is left as it is
    assert "unchanged since the last report" in again.stdout


class ScriptedConsole:
    """An experimenter who, in practice, lets the participant try two haptic gains (after a
    mistyped one), aborts the first practice run and ends the practice during the second; then
    aborts the first attempt and marks the second a failure."""

    def __init__(self, answers: list[str]) -> None:
        self.answers = list(answers)
        self.questions: list[str] = []
        self.run = 0  # which practice run or attempt is running, from 1
        self.practice = False
        self.polls = 0
        self.statuses: list[dict[str, float]] = []
        self.titles: list[str] = []

    def start(self, title: str, practice: bool = False) -> None:
        self.titles.append(title)
        self.practice = practice
        self.run = sum(("practice" in t) == practice for t in self.titles)  # n-th of its kind
        self.polls = 0

    def status(self, info: dict[str, float]) -> None:
        self.statuses.append(info)

    def poll(self) -> object:
        self.polls += 1
        if self.practice and self.run == 1 and self.polls == 200:
            return "aborted by the experimenter"
        if self.practice and self.run == 2 and self.polls == 150:
            return ("practice-end", "practice ended by the experimenter")
        if not self.practice and self.run == 1 and self.polls == 300:  # 3 s into attempt 1
            return "aborted by the experimenter"
        if not self.practice and self.run == 2 and self.polls == 500:
            return ("failure", "failure marked by the experimenter")
        return None

    def stop(self) -> None:
        pass

    def ask(self, question: str, default: str) -> str:
        self.questions.append(f"{question} [{default}]")
        answer = self.answers.pop(0)
        return answer or default


def test_the_experimenter_runs_practice_picks_the_gain_aborts_and_marks_a_failure(
    tmp_path: Path,
) -> None:
    data = tmp_path / "data"
    add_subject(data, "E", consent_given=True, form_version="v1")
    import re

    from protocols import ROOT
    from study.population import parse_population

    # H/V, with a synthetic driver whose attention never lapses: it does not fail on its own
    text = (Path(str(ROOT)) / "populations" / "default.toml").read_text()
    attentive = parse_population(
        re.sub(
            r"(?m)^lapse_rate = .*$", 'lapse_rate = { distribution = "fixed", value = 0.0 }', text
        )
    )
    proto = dataclasses.replace(
        load_protocol("paper"), conditions=load_protocol("paper").conditions[3:],
        population=attentive,
    )  # fmt: skip
    # gain to try: "30" (below 42: asked again), "45"; another run: Enter; gain to try: "60";
    # (the experimenter ends practice with "e" during run 2); gain chosen: Enter (the last tried)
    console = ScriptedConsole(["30", "45", "", "60", ""])
    make_plan(data, "E", proto, seed=2)  # reproducible trials
    run_session(data, "E", proto, console=console)
    cdir = data / "E" / "H-V"
    assert "'30' is not a number >= 42 N/m" in console.questions[1]
    practice = [json.loads(p.read_text()) for p in sorted(cdir.glob("practice-*.json"))]
    assert [(r["outcome"], r["kh"]) for r in practice] == [("abort", 45.0), ("practice-end", 60.0)]
    assert practice[1]["time_s"] == pytest.approx(1.5, abs=0.011)  # the 150th poll at 100 Hz
    done = json.loads((cdir / "practice.json").read_text())
    assert (done["runs"], done["ended_by"]) == (2, "experimenter")
    haptic = json.loads((cdir / "haptic.json").read_text())
    assert haptic["kh"] == 60.0
    assert haptic["tried"] == [45.0, 60.0]
    assert haptic["chosen_by"].startswith("participant")
    meta = read_log(cdir / "practice-02.mcap").metadata["trial"]
    assert (meta["phase"], meta["degrade"], meta["kh"]) == ("practice", "false", "60.0")
    recs = [json.loads(p.read_text()) for p in sorted(cdir.glob("attempt-*.json"))]
    assert [r["outcome"] for r in recs] == ["aborted", "failure", "success"]
    assert recs[0]["reason"] == "aborted by the experimenter"
    assert recs[0]["time_s"] == pytest.approx(3.0, abs=0.011)  # the 300th poll at 100 Hz
    assert recs[1]["reason"] == "failure marked by the experimenter"
    assert read_log(cdir / "attempt-01.mcap").events()[-1][1:] == (
        "abort",
        "aborted by the experimenter",
    )
    assert read_log(cdir / "attempt-03.mcap").metadata["trial"]["kh"] == "60.0"
    tlx = json.loads((data / "E" / "tlx-H-V.json").read_text())
    assert tlx["failures"] == 1  # the aborted attempt is not a failure; the marked one is
    assert tlx["performance_index"] == 20
    assert console.titles == [
        "H/V, practice 1 (kh 45 N/m)",
        "H/V, practice 2 (kh 60 N/m)",
        "H/V, attempt 1",
        "H/V, attempt 2",
        "H/V, attempt 3",
    ]
    # The live status: trial time, progress along the course, eL and ||d||, twice a second.
    last = console.statuses[-1]
    assert set(last) == {"t", "progress", "eL", "d"}
    assert 0.9 < last["progress"] <= 1.01
    assert abs(last["eL"]) < 0.01


def test_a_second_session_on_the_same_subject_is_refused_and_a_killed_one_frees_it(
    tmp_path: Path,
) -> None:
    """One session per subject at a time: the second says who holds the subject and exits 1,
    changing nothing; kill -9 of the holder releases the lock (the kernel's), so the same
    command then resumes."""
    from study.store import LOCK_NAME, SubjectLock

    data = tmp_path / "data"
    add_subject(data, "L", consent_given=True, form_version="v1")
    make_plan(data, "L", load_protocol("paper"), seed=11)
    cmd = [sys.executable, "-m", "study", "run", "--subject", "L", "--data", str(data)]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lock = data / "L" / LOCK_NAME
    while not (lock.exists() and lock.read_text().startswith("study run")):
        assert first.poll() is None, first.communicate()
        time.sleep(0.02)
    before = sorted(
        (p.relative_to(data), p.stat().st_size)
        for p in data.rglob("*")
        if p.is_file() and p.name != LOCK_NAME
    )
    second = run_study("run", "--subject", "L", "--data", str(data))
    assert second.returncode == 1
    err = second.stderr.strip()
    assert err.startswith("error: L: another session holds this subject (study run, pid ")
    assert f"pid {first.pid} on " in err
    assert "\n" not in err
    assert "Traceback" not in second.stderr
    first.kill()  # kill -9: no chance to release anything
    first.communicate(timeout=30)
    after = {p.relative_to(data) for p in data.rglob("*") if p.is_file()}
    assert {f for f, _ in before} <= after  # the second run took nothing away
    with SubjectLock(data / "L", "test"):  # free again
        pass


def test_kill_9_at_random_moments_then_resume_loses_nothing_and_lists_everything(
    tmp_path: Path,
) -> None:
    """``study run`` killed with SIGKILL at (seeded) random moments, three times (the second
    in the middle of a trial, whose log is then created and not yet written), then run to the
    end: every file the project wrote is in the subject's manifest with its SHA-256 (the
    cut-off logs, their recovered copies and the aborted records written on resume too), none
    listed is gone or changed, and ``study status`` says so."""
    import random

    from study.store import manifest_files, unlisted

    def listed_names(folder: Path) -> list[str]:
        return sorted(manifest_files(folder))

    data = tmp_path / "data"
    add_subject(data, "K", consent_given=True, form_version="v1")
    make_plan(data, "K", load_protocol("paper"), seed=5)
    cmd = [sys.executable, "-m", "study", "run", "--subject", "K", "--data", str(data)]
    rng = random.Random(9)
    seen: dict[str, str] = {}  # every file listed so far, and its digest

    def logs() -> set[Path]:
        return set((data / "K").glob("*/*.mcap"))

    for kill in range(3):
        before = logs()
        child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        # Moments within the session (a fixed delay may fall after its end on a fast machine):
        # once this run has started its first or second trial, a random fraction of a second on;
        # the second kill at once, while that trial's log is created and not yet written (a
        # compiled trial's log is written whole at its end, a fraction of a second later).
        wanted = 1 if kill == 1 else rng.randint(1, 2)
        deadline = time.monotonic() + 60.0
        while len(new := logs() - before) < wanted or (
            kill == 1 and not any(f.stat().st_size == 0 for f in new)
        ):
            assert time.monotonic() < deadline, "no trial started within 60 s"
            assert child.poll() is None, child.communicate()
            time.sleep(0.002)
        if kill != 1:
            time.sleep(rng.uniform(0.0, 0.5))
        child.kill()
        child.communicate(timeout=30)
        listed = manifest_files(data / "K")
        for name, digest in seen.items():
            assert listed.get(name) == digest, f"{name} lost or changed after a kill"
        seen = listed
    done = run_study("run", "--subject", "K", "--data", str(data))
    assert done.returncode == 0, done.stderr
    missing, changed = unlisted(data / "K")
    assert (missing, changed) == ([], [])
    listed = manifest_files(data / "K")
    # The kills landed in trials: each such attempt is recorded as interrupted on resume, its
    # log kept and listed (cut off and recovered, or empty: a simulated trial runs compiled and
    # its log is written whole at its end).
    runs = [n for n in listed if n.endswith(".json") and ("/attempt-" in n or "/practice-" in n)]
    records = [json.loads((data / "K" / n).read_text()) for n in runs]
    cut = [r for r in records if str(r.get("reason", "")).startswith("interrupted")]
    assert cut, records
    for r in cut:
        folder = data / "K" / r["condition"].replace("/", "-")
        log = (folder / r["log"]).relative_to(data / "K")
        assert str(log) in listed
        recovered = log.with_name(log.stem + ".recovered.mcap")
        assert "recovered" not in r["reason"] or str(recovered) in listed
    assert all(listed.get(n) == d for n, d in seen.items())
    assert any(n.endswith(".json") and "attempt" in n for n in listed)
    status = run_study("status", "K", "--data", str(data))
    assert "complete" in status.stdout
    assert "MANIFEST" not in status.stdout
    (data / "K" / "stray.txt").write_text("x")
    (data / "K" / "survey.json").write_text("{}")
    status = run_study("status", "K", "--data", str(data))
    assert "NOT IN THE MANIFEST: stray.txt" in status.stdout
    assert "CHANGED OR GONE SINCE RECORDED: survey.json" in status.stdout


def test_study_demo_stops_within_2_s_on_sigterm_in_one_line_and_resumes(tmp_path: Path) -> None:
    """SIGTERM to the main process, then (started again) to its whole process group: each
    time it ends within 2 s, in one line, exit 130, its workers gone; the third run resumes."""
    data, reports = tmp_path / "data", tmp_path / "reports"
    cmd = [sys.executable, "-m", "study", "demo", "--subjects", "2", "--data", str(data)]
    cmd += ["--reports", str(reports)]
    for whom in ("the main process", "the process group"):
        logs = set(data.glob("S0*/*/*.mcap"))
        child = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
        )
        children = Path(f"/proc/{child.pid}/task/{child.pid}/children")
        workers: list[int] = []
        while not workers or set(data.glob("S0*/*/*.mcap")) <= logs:  # a new trial is running
            assert child.poll() is None, child.communicate()
            time.sleep(0.05)
            workers = [int(p) for p in children.read_text().split()]
        t0 = time.monotonic()
        if whom == "the main process":
            child.send_signal(signal.SIGTERM)
        else:
            os.killpg(child.pid, signal.SIGTERM)
        _, err = child.communicate(timeout=30)
        assert time.monotonic() - t0 < 2.0, whom
        assert child.returncode == 130
        assert "Traceback" not in err
        last = err.strip().splitlines()[-1]
        resume = f"study demo --subjects 2 --seed 1 --data {data}"
        assert last == f"error: interrupted; '{resume}' resumes"
        assert err.count("error: interrupted") == 1
        for pid in workers:  # every worker gone (or a zombie nobody waits for)
            status = Path(f"/proc/{pid}/status")
            assert not status.exists() or "zombie" in status.read_text()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert "2 synthetic sessions" in again.stdout
    # the folder holds seed 1's study: another seed is not passed off as resumed in it
    before = {p: p.read_bytes() for p in data.rglob("*") if p.is_file()}
    other = subprocess.run([*cmd, "--seed", "2"], capture_output=True, text=True, timeout=60)
    assert other.returncode == 1
    assert other.stderr.strip() == (
        f"error: {data}: S01's plan is not this demo's (--seed 2; it was made with --seed 1): "
        "give another --data for this seed, or its own seed to resume it"
    )
    assert {p: p.read_bytes() for p in data.rglob("*") if p.is_file()} == before


def test_a_rig_that_ends_every_attempt_stops_the_session_and_the_same_command_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A device that faults at the start of every attempt (the stand-ins on a starved machine
    did: 100 attempts aborted at 0.0 s) stops the session after three in a row, in one line,
    each kept; the experimenter's own aborts do not count; a rerun gets three tries again."""
    import study.session as session
    from controller.metrics import TrialMetrics
    from study.rig import RigError
    from study.trial import TrialResult

    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    make_plan(data, "A", load_protocol("paper"), seed=2)
    real_run = session._run
    reasons = iter(["aborted by the experimenter"] + ["robot 1: no acknowledgement for 300 ms"] * 9)

    def faulty(setup, log, seat, title, practice, identity):  # type: ignore[no-untyped-def]
        if practice:
            return real_run(setup, log, seat, title, practice, identity)
        zero = TrialMetrics(*[0.0] * 8)
        return TrialResult("abort", next(reasons), 0.0, None, zero, None, None, {})

    monkeypatch.setattr(session, "_run", faulty)
    said: list[str] = []
    with pytest.raises(RigError, match=r"^\S+: 3 attempts in a row ended by the rig \(robot 1: "):
        run_session(data, "A", load_protocol("paper"), on_event=said.append)
    first = load_plan(data, "A").order[0].replace("/", "-")
    kept = sorted((data / "A" / first).glob("attempt-*.json"))
    assert len(kept) == 4  # the experimenter's abort, then three by the rig
    assert any("(robot 1: no acknowledgement for 300 ms); it runs again" in s for s in said)
    with pytest.raises(RigError, match="3 attempts in a row"):
        run_session(data, "A", load_protocol("paper"))  # the rerun resumes: three more tries
    assert len(list((data / "A" / first).glob("attempt-*.json"))) == 7


class _StopError(Exception):
    """Ends a session in the middle (as a crash would), once its first attempt is recorded."""


def _begun(data: Path, subject: str, profile: str | None = None) -> None:
    """A session of ``subject`` stopped after its first attempt's record: on ``profile`` (the
    lab as an earlier version of the software ran it) or the rig's."""
    import study.session as session_module

    add_subject(data, subject, consent_given=True, form_version="v1")
    make_plan(data, subject, load_protocol("paper"), seed=3)

    def stop(msg: str) -> None:
        if ": attempt 1: " in msg:
            raise _StopError

    real = session_module._same_lab
    if profile is not None:
        session_module._same_lab = lambda *_args: profile
    try:
        with pytest.raises(_StopError):
            run_session(data, subject, load_protocol("paper"), on_event=stop)
    finally:
        session_module._same_lab = real


def test_a_session_begun_on_an_earlier_lab_finishes_on_it(tmp_path: Path) -> None:
    """A subject begun on the lab as an earlier revision had it (here revision 2, its traction
    6 % where this version's is 6.5 %) runs its remaining trials on that revision, not on this
    version's, and says so: one subject, one lab. Each run's record names its lab."""
    from devices.sim.profiles import PROFILE_REVISION

    data = tmp_path / "data"
    _begun(data, "E", profile="lab@2")
    before = len(list((data / "E").glob("*/*-*.json")))
    said: list[str] = []
    run_session(data, "E", load_protocol("paper"), on_event=said.append)
    assert said[0] == (
        f"subject E: resumed on lab revision 2, the lab it began on (this version's is "
        f"revision {PROFILE_REVISION})"
    )
    runs = sorted((data / "E").glob("*/attempt-*.json")) + sorted(
        (data / "E").glob("*/practice-*.json")
    )
    assert len(runs) > before  # the session went on
    for rec_path in runs:
        rec = json.loads(rec_path.read_text())
        assert (rec["lab"], rec["lab_revision"]) == ("lab@2", 2), rec_path
        meta = read_log(rec_path.with_name(rec["log"]), channels=()).metadata["trial"]
        assert (meta["profile"], meta["profile_revision"]) == ("lab@2", "2"), rec_path


def test_a_lab_unchanged_since_the_session_began_runs_as_it_is(tmp_path: Path) -> None:
    """The ideal lab has not changed with the revisions: a session begun on it at revision 2
    goes on on it without a word."""
    from devices.sim.profiles import PROFILE_REVISION
    from study.rig import load_rig
    from study.session import _same_lab

    sdir = tmp_path / "data" / "I"
    (sdir / "NH-NV").mkdir(parents=True)
    record = {"condition": "NH/NV", "run": 1, "synthetic": True, "lab": "ideal", "lab_revision": 2}
    (sdir / "NH-NV" / "practice-01.json").write_text(json.dumps(record))
    said: list[str] = []
    assert _same_lab(sdir, "I", load_rig("sim-ideal"), said.append) == "ideal"
    assert said == []
    record = {**record, "lab": "lab@2"}  # the lab has: said, and run as it was
    (sdir / "NH-NV" / "practice-01.json").write_text(json.dumps(record))
    assert _same_lab(sdir, "I", load_rig("sim-lab"), said.append) == "lab@2"
    assert said == [
        "subject I: resumed on lab revision 2, the lab it began on (this version's is revision "
        f"{PROFILE_REVISION})"
    ]


def test_a_session_is_not_resumed_on_another_simulated_lab(tmp_path: Path) -> None:
    """A session begun on the rig's lab and resumed on a rig that changes the lab (or on the
    ideal one) would be one subject on two labs: refused in one line before anything is
    written, from the CLI with exit 1. An earlier version's records, which do not name their
    lab, are read by their logs' metadata; a lab this version cannot simulate is refused."""
    from devices.sim.profiles import PROFILE_REVISION
    from study.rig import RigError, load_rig
    from study.session import _same_lab

    data = tmp_path / "data"
    _begun(data, "S")
    rig = tmp_path / "dry.toml"
    rig.write_text(
        'kind = "simulated"\nprofile = "lab"\nparticipant = "synthetic"\n'
        "[lab.robot]\ntraction_std = 0.0\n"
    )
    first = sorted((data / "S").glob("*/practice-*.json"))[0].relative_to(data / "S")
    before = _tree(data)
    result = run_study("run", "--subject", "S", "--data", str(data), "--rig", str(rig))
    assert result.returncode == 1, result
    rev = PROFILE_REVISION
    assert result.stderr.strip() == (
        f"error: subject S: the session was begun on the simulated lab as lab revision {rev} "
        f"({first}), and rig dry runs lab revision {rev} with robot.traction_std=0.0: resume it "
        "on the rig it began on (--rig)"
    )
    result = run_study("run", "--subject", "S", "--data", str(data), "--rig", "sim-ideal")
    assert result.returncode == 1, result
    assert f"and rig sim-ideal runs ideal revision {rev}: resume it on" in result.stderr
    assert _tree(data) == before  # nothing written
    assert _same_lab(data / "S", "S", load_rig("sim-lab"), print) == "lab"
    # An earlier version's records, without "lab": their logs say which.
    for rec_path in (data / "S").glob("*/*-*.json"):
        rec = json.loads(rec_path.read_text())
        del rec["lab"], rec["lab_revision"]
        rec_path.write_text(json.dumps(rec))
    with pytest.raises(RigError, match=f"and rig dry runs lab revision {rev} with"):
        _same_lab(data / "S", "S", load_rig(rig), print)
    assert _same_lab(data / "S", "S", load_rig("sim-lab"), print) == "lab"
    # A record edited by hand: its log says too.
    rec_path = data / "S" / first
    rec_path.write_text(json.dumps({**json.loads(rec_path.read_text()), "lab_revision": "x"}))
    assert _same_lab(data / "S", "S", load_rig("sim-lab"), print) == "lab"
    # A revision this version does not know (a later version's).
    rec_path = data / "S" / first
    rec = {**json.loads(rec_path.read_text()), "lab": "lab", "lab_revision": 9}
    rec_path.write_text(json.dumps(rec))
    with pytest.raises(RigError) as caught:
        _same_lab(data / "S", "S", load_rig("sim-lab"), print)
    assert str(caught.value) == (
        f"subject S: the session was begun on the simulated lab as lab revision 9 ({first}), "
        "which this version of the software cannot simulate: finish it with the version that "
        "began it"
    )
