"""Every class of bad input through the real command: a clear one-line error, a non-zero exit,
no traceback, and the data folder byte for byte as it was."""

from __future__ import annotations

import errno
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from study.subjects import add_subject, make_plan
from tests.study.conftest import run_study

ROOT = Path(__file__).resolve().parents[2]
PAPER = (ROOT / "protocols" / "paper.toml").read_text()
COURSE = str(ROOT / "protocols" / "courses" / "s-corridor.toml")


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def protocol(tmp: Path, old: str = "", new: str = "", raw: bytes | None = None) -> Path:
    """The paper's protocol with one edit (its course by absolute path)."""
    path = tmp / "p.toml"
    text = PAPER.replace('"courses/s-corridor.toml"', json.dumps(COURSE))
    assert old in text
    path.write_bytes(raw if raw is not None else text.replace(old, new, 1).encode())
    return path


def _not_utf8_protocol(tmp: Path) -> list[str]:
    return ["plan", "A", "--protocol", str(protocol(tmp, raw=PAPER.encode() + b"\n# \xff\n"))]


def _not_utf8_course(tmp: Path) -> list[str]:
    course = tmp / "c.toml"
    course.write_bytes(Path(COURSE).read_bytes() + b"\n# \xfe\n")
    p = protocol(tmp, json.dumps(COURSE), json.dumps(str(course)))
    text = PAPER.replace('"courses/s-corridor.toml"', json.dumps(str(course)))
    p.write_text(text)
    return ["plan", "A", "--protocol", str(p)]


def _not_utf8_rig(tmp: Path) -> list[str]:
    rig = tmp / "r.toml"
    rig.write_bytes(b'kind = "simulated"\nprofile = "lab"\nparticipant = "synthetic"\n# \xff\n')
    return ["run", "--subject", "A", "--rig", str(rig)]


def _edit(old: str, new: str) -> Callable[[Path], list[str]]:
    def make(tmp: Path) -> list[str]:
        return ["plan", "A", "--protocol", str(protocol(tmp, old, new))]

    return make


def _on_an_empty_folder(*command: str) -> Callable[[Path], list[str]]:
    def make(tmp: Path) -> list[str]:
        (tmp / "empty").mkdir()
        return [*command, "--data", str(tmp / "empty"), "--reports", str(tmp / "reports")]

    return make


CASES: dict[str, tuple[Callable[[Path], list[str]], int, str]] = {
    "protocol not UTF-8": (_not_utf8_protocol, 1, r"p.toml: not UTF-8 text \(byte \d+\)"),
    "course not UTF-8": (_not_utf8_course, 1, r"c.toml: not UTF-8 text"),
    "rig not UTF-8": (_not_utf8_rig, 1, r"r.toml: not UTF-8 text"),
    "data names a file": (
        lambda tmp: ["status", "--data", str(tmp / "afile")],
        2,
        r"--data.*afile is a file, not a folder",
    ),
    "closed-loop for 1e12 s": (
        lambda tmp: ["closed-loop", "--seconds", "1e12"],
        2,
        r"'--seconds': Input should be less than or equal to 3600",
    ),
    "negative haptic gain": (
        lambda tmp: ["closed-loop", "--kh", "-5"],
        2,
        r"'--kh': Input should be greater than or equal to 0",
    ),
    "misspelt protocol key": (_edit("window_s = 1.5", "windows = 1.5"), 1, r"gains.windows"),
    "booleans as gains": (
        _edit("high = [4.5, 0.0, 4.5]", "high = [true, false, true]"),
        1,
        r"gains.high: must be \[l11, l12, l22\]",
    ),
    "gains of 1e300": (
        _edit("high = [4.5, 0.0, 4.5]", "high = [1e300, 0.0, 1e300]"),
        1,
        r"gains.high: entries must be within \+-100 1/s",
    ),
    "zero window": (_edit("window_s = 1.5", "window_s = 0"), 1, r"gains.window_s: must be > 0"),
    "report of a folder with no sessions": (
        _on_an_empty_folder("report"),
        1,
        r"empty: no sessions in this folder",
    ),
    "export of a folder with no sessions": (
        _on_an_empty_folder("export", "--out", "rows.csv"),
        1,
        r"empty: no sessions in this folder",
    ),
    "not a consent record": (
        lambda tmp: ["status", "--data", str(tmp / "data"), "B"],
        1,
        r"B/subject.json: not a consent record for B",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_line_and_changes_nothing(tmp_path: Path, case: str) -> None:
    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    add_subject(data, "B", consent_given=True, form_version="v1")
    (data / "B" / "subject.json").chmod(0o644)
    (data / "B" / "subject.json").write_text('{"id": "B", "note": "no consent here"}\n')
    (tmp_path / "afile").write_text("not a folder")
    make_args, code, pattern = CASES[case]
    args = make_args(tmp_path)
    if "--data" not in args and args[0] in ("plan", "run", "status"):
        args += ["--data", str(data)]
    before = snapshot(data)
    r = run_study(*args)
    assert r.returncode == code, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ")
    assert re.search(pattern, lines[0]), lines[0]
    assert snapshot(data) == before


@pytest.mark.parametrize(
    ("err", "text"),
    [(errno.EROFS, "Read-only file system"), (errno.ENOSPC, "No space left on device")],
)
def test_a_read_only_folder_or_a_full_disk_is_one_line_and_keeps_the_records(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    err: int,
    text: str,
) -> None:
    """The data folder stops taking writes on resume (as root, which ignores permissions, the
    failure is injected where every record is written): one line, exit 1, the records already
    there untouched."""
    import study.store
    from study.cli import main
    from study.protocol import load_protocol

    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    make_plan(data, "A", load_protocol("paper"), seed=3)
    before = snapshot(data)

    def refuse(path: Path, record: object) -> None:
        raise OSError(err, text, str(path))

    monkeypatch.setattr(study.store, "write_new", refuse)
    monkeypatch.setattr("study.session.write_new", refuse)
    monkeypatch.setattr(sys, "argv", ["study", "run", "--subject", "A", "--data", str(data)])
    with pytest.raises(SystemExit) as exit_:
        main()
    assert exit_.value.code == 1
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert lines[-1].startswith("error: ")
    assert f"{text}; what was recorded before is kept" in lines[-1]
    assert "Traceback" not in out.err
    kept = snapshot(data)
    assert {k: v for k, v in kept.items() if k in before} == before
