"""Subjects, consent records, plans and status, through the real command line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from study.protocol import load_protocol
from study.store import StoreError, write_new
from study.subjects import SubjectError, add_subject, check_id, load_plan, make_plan


def study(tmp: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "study", *args, "--data", str(tmp / "data")],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.mark.parametrize("bad", ["John Smith", "", "-x", "a/b", "\u00e9", "x" * 33, "../A"])
def test_bad_ids_are_refused(bad: str) -> None:
    with pytest.raises(SubjectError, match="not a pseudonymous ID"):
        check_id(bad)


@pytest.mark.parametrize("good", ["A", "P01", "s-7_b", "x" * 32])
def test_good_ids(good: str) -> None:
    assert check_id(good) == good


def test_status_without_subjects_says_whether_the_folder_is_there(tmp_path: Path) -> None:
    # a mistyped --data must not read as a study whose subjects are gone
    r = study(tmp_path, "status")
    assert (r.returncode, r.stderr) == (0, "")
    data = tmp_path / "data"
    missing = f"no subjects registered: {data} does not exist (yet)"
    assert r.stdout == missing + "\n"
    assert not data.exists()  # asking makes nothing
    listed = study(tmp_path, "subjects", "list")  # the list stays empty; the note is on stderr
    assert (listed.returncode, listed.stdout, listed.stderr) == (0, "", missing + "\n")
    data.mkdir()
    r = study(tmp_path, "status")
    assert (r.returncode, r.stdout) == (0, f"no subjects registered in {data}\n")
    listed = study(tmp_path, "subjects", "list")
    assert (listed.stdout, listed.stderr) == ("", f"no subjects registered in {data}\n")


def test_register_plan_and_status(tmp_path: Path) -> None:
    args = (
        "subjects",
        "add",
        "A",
        "--consent-given",
        "--consent-form",
        "v1.2",
        "--consent-date",
        "2026-12-01",
        "--no-demographics",
    )
    r = study(tmp_path, *args)
    assert r.returncode == 0, r.stderr
    rec = json.loads((tmp_path / "data" / "A" / "subject.json").read_text())
    assert rec["consent"] == {"given": True, "date": "2026-12-01", "form_version": "v1.2"}
    assert set(rec) == {"id", "consent", "registered_with", "synthetic", "demographics"}
    assert rec["demographics"] is None  # nothing that could identify a person
    r = study(tmp_path, "plan", "A")
    assert r.returncode == 0, r.stderr
    plan = json.loads((tmp_path / "data" / "A" / "plan.json").read_text())
    assert sorted(plan["order"]) == sorted(["NH/NV", "H/NV", "NH/V", "H/V"])
    assert plan["order_policy"] == "random"
    assert isinstance(plan["order_seed"], int)
    before = _tree(tmp_path / "data")
    again = study(tmp_path, "plan", "A")  # the plan is never rewritten
    assert again.returncode == 0
    assert again.stdout == r.stdout
    assert _tree(tmp_path / "data") == before
    st = study(tmp_path, "status")
    assert st.returncode == 0
    assert st.stdout.startswith("A: consent 2026-12-01 (form v1.2); protocol paper, order ")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ("subjects", "add", "John Smith", "--consent-given", "--consent-form", "v1"),
            "not a pseudonymous ID",
        ),
        (("subjects", "add", "B", "--consent-form", "v1"), "only after informed consent"),
        (("subjects", "add", "B", "--consent-given"), "consent form's version is required"),
        (
            (
                "subjects",
                "add",
                "B",
                "--consent-given",
                "--consent-form",
                "v1",
                "--consent-date",
                "1 May",
            ),
            "YYYY-MM-DD",
        ),
        (("subjects", "add", "A", "--consent-given", "--consent-form", "v9"), "already registered"),
        (("plan", "Z"), "Z is not registered"),
        (("plan", "A", "--protocol", "nope"), "nope: no such file, nor a built-in protocol"),
        (("status", "Q"), "Q is not registered"),
        (
            ("subjects", "add", "C", "--consent-given", "--consent-form", "v1"),
            "run in a terminal or pass --no-demographics",
        ),
    ],
)
def test_bad_input_changes_nothing(tmp_path: Path, args: tuple[str, ...], message: str) -> None:
    assert (
        study(
            tmp_path,
            "subjects",
            "add",
            "A",
            "--consent-given",
            "--consent-form",
            "v1",
            "--no-demographics",
        ).returncode
        == 0
    )
    before = _tree(tmp_path / "data")
    r = study(tmp_path, *args)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1
    assert message in lines[0]
    assert _tree(tmp_path / "data") == before


def test_latin_square_plans_take_rows_in_turn(tmp_path: Path) -> None:
    proto = load_protocol("performance")
    data = tmp_path / "data"
    orders = []
    for s in ("A", "B", "C", "D", "E"):
        add_subject(data, s, consent_given=True, form_version="v1")
        orders.append(make_plan(data, s, proto).order)
    assert orders[0] == ("NH/NV", "H/NV", "H/V", "NH/V")  # rows of the Williams square
    assert orders[1] == ("H/NV", "NH/V", "NH/NV", "H/V")
    assert orders[4] == orders[0]
    first_pairs = {(o[i], o[i + 1]) for o in orders[:4] for i in range(3)}
    assert len(first_pairs) == 12  # every ordered pair once across the four rows


def test_a_plan_is_tied_to_its_protocol(tmp_path: Path) -> None:
    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    paper = load_protocol("paper")
    make_plan(data, "A", paper)
    with pytest.raises(SubjectError) as err:  # another protocol (or the default one) given
        make_plan(data, "A", load_protocol("performance"))
    assert str(err.value) == (
        "plan: A was planned with protocol paper, not performance: give it (--protocol paper, "
        "the file or the name)"
    )
    edited = tmp_path / "paper.toml"  # the same protocol's file, changed since
    text = paper.source_text.replace("time_limit_s = 100.0", "time_limit_s = 90.0")
    assert paper.path is not None
    edited.write_text(text.replace('"courses/', f'"{paper.path.resolve().parent}/courses/'))
    with pytest.raises(SubjectError, match="was planned with protocol paper") as err:
        make_plan(data, "A", load_protocol(edited))
    assert "put the file back as it was, or save the change as a new protocol" in str(err.value)
    # a subject planned with another version's built-in protocol (as this software had paper.toml
    # before an update, here the edited file), resumed with this version's: not the user's edit
    add_subject(data, "B", consent_given=True, form_version="v1")
    make_plan(data, "B", load_protocol(edited))
    with pytest.raises(SubjectError) as err:
        make_plan(data, "B", paper)
    assert str(err.value) == (
        f"plan: B was planned with protocol paper ({load_protocol(edited).sha256[:12]}) as "
        f"another version of this software had it, not as this one has it "
        f"({paper.sha256[:12]}): a subject's protocol does not change; finish the subject with "
        "that version, or plan new subjects in another data folder (--data)"
    )


def test_a_plan_is_tied_to_its_course_and_pool(tmp_path: Path) -> None:
    """A study folder's protocol names its course and pool by path; the protocol's hash does
    not cover them. A plan records theirs: a subject resumed after the course file changed is
    refused, as is a synthetic participant's after its pool file changed (it would be another
    participant), before anything is written (a person's session, which does not use the pool,
    is not checked for it)."""
    import shutil

    from study.session import run_session

    data = tmp_path / "data"
    folder = tmp_path / "study1"
    (folder / "courses").mkdir(parents=True)
    (folder / "populations").mkdir()
    paper = load_protocol("paper")
    assert paper.path is not None
    built = paper.path.resolve().parent
    shutil.copy(built / "courses" / "s-corridor.toml", folder / "courses" / "s-corridor.toml")
    shutil.copy(built / "populations" / "default.toml", folder / "populations" / "pool.toml")
    pool_table = '\n[participants]\npopulation = "populations/pool.toml"\n'
    (folder / "paper.toml").write_text(paper.source_text + pool_table)
    proto = load_protocol(folder / "paper.toml")
    assert proto.population.path is not None
    assert proto.population.path.parent == folder / "populations"
    add_subject(data, "A", consent_given=True, form_version="v1")
    plan = make_plan(data, "A", proto)
    saved = json.loads((data / "A" / "plan.json").read_text())
    assert saved["course_sha256"] == proto.course.sha256 == plan.course_sha256
    assert saved["population_sha256"] == proto.population.sha256
    assert load_plan(data, "A") == plan
    course = folder / "courses" / "s-corridor.toml"
    course.write_text(course.read_text() + "\n# moved nothing, but changed\n")
    changed = load_protocol(folder / "paper.toml")
    assert changed.sha256 == proto.sha256  # the protocol's own file is unchanged
    before = _tree(data)
    with pytest.raises(SubjectError) as err:
        make_plan(data, "A", changed)
    assert str(err.value) == (
        f"plan: A was planned with protocol paper's course ({proto.course.sha256[:12]}), not "
        f"this one ({changed.course.sha256[:12]}): a subject's course does not change; put the "
        "course file back as it was, or name the changed one in a new protocol (another file "
        "and name) for new subjects"
    )
    shutil.copy(built / "courses" / "s-corridor.toml", course)  # put back
    pool = folder / "populations" / "pool.toml"
    pool.write_text(pool.read_text() + "\n# changed\n")
    with pytest.raises(SubjectError, match=r"planned with protocol paper's pool \("):
        run_session(data, "A", load_protocol(folder / "paper.toml"))
    assert _tree(data) == before
    # the built-in protocol's course as another version of the software had it
    add_subject(data, "B", consent_given=True, form_version="v1")
    make_plan(data, "B", paper)
    other = {**json.loads((data / "B" / "plan.json").read_text()), "course_sha256": "ab" * 32}
    (data / "B" / "plan.json").write_text(json.dumps(other))
    with pytest.raises(SubjectError) as err:
        make_plan(data, "B", paper)
    assert str(err.value) == (
        f"plan: B was planned with protocol paper's course (abababababab) as another version of "
        f"this software had it, not as this one has it ({paper.course.sha256[:12]}): a "
        "subject's course does not change; finish the subject with that version, or plan new "
        "subjects in another data folder (--data)"
    )
    # a plan written before plans recorded them is not checked (the course changed again)
    del saved["course_sha256"], saved["population_sha256"]
    (data / "A" / "plan.json").write_text(json.dumps(saved))
    course.write_text(course.read_text() + "\n# changed again\n")
    assert make_plan(data, "A", load_protocol(folder / "paper.toml")).course_sha256 is None


def test_records_are_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "r.json"
    write_new(path, {"a": 1})
    with pytest.raises(StoreError, match="never overwritten"):
        write_new(path, {"a": 2})
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]  # no temp files left behind


def test_a_running_sessions_unlisted_file_is_no_alarm_and_is_one_after(tmp_path: Path) -> None:
    """While a session runs it writes its attempt's log before it lists it: the status and the
    report say a session is running (who, from its lock) instead of 'not in the manifest', and
    once it ends the same unlisted file is flagged again."""
    from study.analysis.collect import collect
    from study.store import SubjectLock
    from study.subjects import status

    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    make_plan(data, "A", load_protocol("paper"), seed=2)
    (data / "A" / "H-V").mkdir()
    (data / "A" / "H-V" / "attempt-01.mcap").write_bytes(b"being written")
    lock = SubjectLock(data / "A", "study run")  # as the session holds it (another open file)
    try:
        line = status(data, "A")[0]
        assert "; session running (study run, pid " in line
        assert "files it has not listed yet are not checked" in line
        assert "NOT IN THE MANIFEST" not in line
        study = collect(data)
        assert [p.path for p in study.manifest] == ["A"]
        assert study.manifest[0].reason.startswith("a session is running (study run, pid ")
    finally:
        lock.release()
    assert status(data, "A")[0].endswith("; NOT IN THE MANIFEST: H-V/attempt-01.mcap")
    assert [(p.path, p.reason) for p in collect(data).manifest] == [
        ("A/H-V/attempt-01.mcap", "not in the subject's manifest")
    ]
