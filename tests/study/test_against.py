"""``study compare``: a study's tables beside the seed's or another study's, through the real
command on real logs (the shared demo study, a performance session run here), read back from
its CSV and checked against the report's own table and the seed's printed values."""

from __future__ import annotations

import csv
import math
import os
import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path

import pytest

from study.analysis.fidelity import SEED_TABLE1, SEED_TABLE2
from study.analysis.tables import CONDITIONS
from study.forms import SURVEY_ITEMS, TLX_ROWS
from tests.study.conftest import DemoStudy, run_study


def _compare(*args: str) -> subprocess.CompletedProcess[str]:
    """``study compare`` with ``args``; without a ``--reports`` of the test's, one that does not
    exist, so that no report cache in the folder the tests run from is read or written."""
    if "--reports" not in args:
        args = (*args, "--reports", os.path.join(tempfile.gettempdir(), "no-such-reports-folder"))
    return run_study("compare", *args)


def _cells(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _report_table(path: Path) -> dict[tuple[str, str], float]:
    """A report's table CSV (criteria x conditions; an empty cell where undefined)."""
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0][1:]
    return {(r[0], c): float(v) for r in rows[1:-1] for c, v in zip(head, r[1:], strict=True) if v}


def test_against_the_seed_every_cell_is_the_reports_value_over_the_seeds(
    demo_study: DemoStudy, tmp_path: Path
) -> None:
    out = tmp_path / "cells.csv"
    run = _compare("--data", str(demo_study.data), "--out", str(out))
    assert run.returncode == 0, run.stderr
    assert "against the seed's Table 2" in run.stdout
    report = _report_table(demo_study.reports / "paper" / "table2.csv")
    cells = _cells(out)
    assert {c["protocol"] for c in cells} == {"paper"}
    assert {c["against"] for c in cells} == {"seed"}
    assert len(cells) == 48  # every row of Table 2 in every condition, even an undefined one
    for c in cells:
        seed = SEED_TABLE2[c["row"]][CONDITIONS.index(c["condition"])]
        assert float(c["reference"]) == seed
        value = float(c["value"])
        if (c["row"], c["condition"]) not in report:
            assert math.isnan(value)
            assert c["within"] == "False"
            continue
        assert value == report[(c["row"], c["condition"])]
        assert float(c["ratio"]) == pytest.approx(value / seed, rel=1e-12)
        assert c["p"] == c["p_holm"] == ""  # the seed's subjects are not in its table
        assert c["within"] == str(abs(value / seed - 1.0) <= 0.30)
    within = sum(c["within"] == "True" for c in cells)
    assert f"within +-30%: {within} of 48 cells" in run.stdout
    assert "4.3: ||d||AVE-MAX maximum for NH/NV" in run.stdout
    assert f"{out}: 48 cells" in run.stdout
    # the demo ends with the same count, from the summaries its report cached
    assert (
        f"paper: against the seed's Table 2, {within} of 48 cells within +-30 %, 2 of 2 "
        "orderings it states hold"
    ) in demo_study.result.stdout
    # from the report's cache of the logs' summaries: the same cells
    cached = tmp_path / "cached.csv"
    again = _compare(
        "--data", str(demo_study.data), "--reports", str(demo_study.reports), "--out", str(cached)
    )
    assert again.returncode == 0, again.stderr
    assert cached.read_text() == out.read_text()
    # a wider tolerance counts more
    wide = _compare("--data", str(demo_study.data), "--tolerance", "5")
    assert "within +-500%: 48 of 48 cells" in wide.stdout


def test_a_study_against_its_own_copy_matches_in_every_cell_and_ordering(
    demo_study: DemoStudy, tmp_path: Path
) -> None:
    other = demo_study.copy(tmp_path)
    out = tmp_path / "self.csv"
    run = _compare("--data", str(demo_study.data), "--against", str(other), "--out", str(out))
    assert run.returncode == 0, run.stderr
    cells = [c for c in _cells(out) if math.isfinite(float(c["value"]))]
    assert cells
    assert all(float(c["ratio"]) == 1.0 for c in cells)
    assert all(c["within"] == "True" for c in cells)
    assert {c["against"] for c in cells} == {str(other)}
    assert "ours / ref = ratio" in run.stdout
    # the reference's orderings are what its values show, not claims: "same", never "differs"
    assert "ordering same   the reference" in run.stdout
    assert "differs" not in run.stdout
    assert "FAILS" not in run.stdout
    table = [c for c in cells if c["table"] == "2"]
    assert f"within +-30%: {len(table)} of {len(table)} cells" in run.stdout
    # each cell's permutation test over the two studies' subjects: the same subjects on both
    # sides differ by nothing any split of them would not (p = 1); with four subjects a side
    # no cell could differ after Holm over the table (study.analysis.permute; test_permute.py)
    assert all(float(c["p"]) == 1.0 == float(c["p_holm"]) for c in cells)
    assert f"beyond the subjects' spread: 0 of {len(table)} cells" in run.stdout
    assert "no cell can: the smallest p a cell can reach is 0.029" in run.stdout
    # the forms: each item's mean over the subjects per condition, as the report's tlx.csv and
    # survey.csv give each subject's answers
    forms = {(c["row"], c["condition"]): float(c["value"]) for c in cells if c["table"] == "forms"}
    answers: dict[tuple[str, str], list[float]] = {}
    for name, columns in (("tlx.csv", TLX_ROWS), ("survey.csv", SURVEY_ITEMS)):
        with (demo_study.reports / "paper" / name).open(newline="") as f:
            for r in csv.DictReader(f):
                for key, label in columns:
                    if r.get(key):
                        answers.setdefault((label, r["condition"]), []).append(float(r[key]))
    assert set(forms) == set(answers)
    assert len({row for row, _ in forms}) >= 8  # six items, a score or more, the survey's two
    for cell, got in forms.items():
        assert got == pytest.approx(sum(answers[cell]) / len(answers[cell]), rel=1e-12)
    assert "Forms (mean)" in run.stdout


@pytest.fixture(scope="module")
def performance_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One synthetic user's session of the performance protocol (Table 1)."""
    data = tmp_path_factory.mktemp("performance") / "data"
    add = run_study(
        "subjects", "add", "P01", "--data", str(data), "--consent-given", "--consent-form", "v1",
        "--no-demographics",
    )  # fmt: skip
    assert add.returncode == 0, add.stderr
    run = run_study("run", "--subject", "P01", "--protocol", "performance", "--data", str(data))
    assert run.returncode == 0, run.stderr
    return data


def test_a_performance_session_against_the_seed_is_table_1(
    performance_study: Path, tmp_path: Path
) -> None:
    out = tmp_path / "t1.csv"
    run = _compare("--data", str(performance_study), "--out", str(out))
    assert run.returncode == 0, run.stderr
    assert "against the seed's Table 1" in run.stdout
    cells = _cells(out)
    assert len(cells) == 32
    assert {c["table"] for c in cells} == {"1"}
    for c in cells:
        assert float(c["reference"]) == SEED_TABLE1[c["row"]][CONDITIONS.index(c["condition"])]
        assert 0.0 < float(c["ratio"]) < 10.0  # one run per condition: every cell defined
    # the seed's Table 1 written out as a printed table: the same cells, its kind recognised
    printed = _write_table(tmp_path / "table1.csv", SEED_TABLE1, list(CONDITIONS))
    again = tmp_path / "again.csv"
    run = _compare("--data", str(performance_study), "--against", str(printed), "--out", str(again))
    assert run.returncode == 0, run.stderr
    assert [(c["row"], c["condition"], c["ratio"]) for c in _cells(again)] == [
        (c["row"], c["condition"], c["ratio"]) for c in cells
    ]


def test_tables_of_different_kinds_are_not_compared(
    demo_study: DemoStudy, performance_study: Path
) -> None:
    # one protocol each, of different names: paired, then refused for their tables' kinds
    run = _compare("--data", str(demo_study.data), "--against", str(performance_study))
    assert run.returncode == 1
    assert run.stderr.strip().splitlines() == [
        f"error: {demo_study.data} and {performance_study}: no protocol with the same kind of table"
    ]


def test_bad_input_is_one_line_and_a_non_zero_exit(demo_study: DemoStudy, tmp_path: Path) -> None:
    a_file = tmp_path / "notes.txt"
    a_file.write_text("not a study\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    data = str(demo_study.data)
    cases = {
        ("--against", str(tmp_path / "nowhere")): "no such data folder",
        ("--against", str(a_file)): "is a file, not a folder",
        ("--against", str(empty)): "no sessions in this folder",
        ("--out", str(tmp_path / "cells.txt")): "out: must end in .csv",
        ("--tolerance", "0"): "tolerance: must be a number > 0",
        ("--tolerance", "nan"): "tolerance: must be a number > 0",
        ("--out", str(a_file / "x.csv")): "notes.txt",
    }
    for args, words in cases.items():
        run = _compare("--data", data, *args)
        assert run.returncode == 1, (args, run.stdout, run.stderr)
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1, (args, run.stderr)
        assert lines[0].startswith("error: ")
        assert words in lines[0], (args, lines)
    run = _compare("--data", str(empty))
    assert run.returncode == 1
    assert "no sessions in this folder" in run.stderr
    assert not (tmp_path / "cells.txt").exists()


def _write_table(path: Path, rows: Mapping[str, tuple[float, ...]], header: list[str]) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["criteria", *header])
        for label, values in rows.items():
            w.writerow([label, *(repr(v) for v in values)])
        w.writerow(["N (subjects)", *(7 for _ in header)])
    return path


def test_a_printed_table_as_csv_is_a_reference_like_the_seed(
    demo_study: DemoStudy, tmp_path: Path
) -> None:
    # the seed's Table 2 written out in the report's own CSV format gives the seed's cells
    printed = _write_table(tmp_path / "seed-table2.csv", SEED_TABLE2, list(CONDITIONS))
    printed.write_bytes(b"\xef\xbb\xbf" + printed.read_bytes())  # as a spreadsheet saves it
    seed_cells, table_cells = tmp_path / "seed.csv", tmp_path / "table.csv"
    data = str(demo_study.data)
    run = _compare("--data", data, "--against", str(printed), "--out", str(table_cells))
    assert run.returncode == 0, run.stderr
    assert _compare("--data", data, "--out", str(seed_cells)).returncode == 0
    a, b = _cells(table_cells), _cells(seed_cells)
    assert len(a) == len(b) == 48
    for x, y in zip(a, b, strict=True):
        assert (x["row"], x["condition"], x["value"], x["reference"], x["within"]) == (
            y["row"], y["condition"], y["value"], y["reference"], y["within"]
        )  # fmt: skip
    assert {x["against"] for x in a} == {str(printed)}
    assert f"against the table in {printed}" in run.stdout
    # its orderings are its own: ||d||AVE-MAX largest in NH/NV and smallest in H/V, as stated
    assert f"the table in {printed}: ||d||AVE-MAX (m) largest in NH/NV, smallest in H/V" in (
        run.stdout
    )
    # a table of two rows and two conditions: only those cells, the rest named in a note
    part = {"||d||RMS (m)": (0.05, 0.04), "no such row": (1.0, 2.0)}
    small = _write_table(tmp_path / "part.csv", part, ["NH/NV", "H/V"])
    run = _compare("--data", data, "--against", str(small), "--out", str(table_cells))
    assert run.returncode == 0, run.stderr
    assert [(c["row"], c["condition"]) for c in _cells(table_cells)] == [
        ("||d||RMS (m)", "NH/NV"), ("||d||RMS (m)", "H/V"),
    ]  # fmt: skip
    assert "rows no table here has, left out: no such row" in run.stdout


def test_a_bad_table_is_named_in_one_line(demo_study: DemoStudy, tmp_path: Path) -> None:
    good = {"||d||RMS (m)": (0.05, 0.04)}
    cases = {
        "conditions.csv": (
            _write_table(tmp_path / "conditions.csv", good, ["NH/NV", "X/Y"]),
            "the header's columns after the first must be conditions",
        ),
        "text.csv": (tmp_path / "text.csv", "line 2 (||d||RMS (m)): a value that is not a number"),
        "short.csv": (tmp_path / "short.csv", "line 2: 1 values for 2 conditions"),
        "empty.csv": (tmp_path / "empty.csv", "want a header"),
        "twice.csv": (tmp_path / "twice.csv", "line 3: ||d||RMS (m) a second time"),
        "table1.csv": (  # Table 1's rows against a study of Table 2
            _write_table(
                tmp_path / "table1.csv",
                {"||d||RMS (m)": (0.006, 0.004), "||d||MAX (m)": (0.03, 0.02)},
                ["NH/NV", "H/V"],
            ),
            "Table 1's rows, and the study has no Table 1",
        ),
        "both.csv": (
            _write_table(
                tmp_path / "both.csv",
                {"||d||MAX (m)": (0.03, 0.02), "TAVG (s)": (70.0, 60.0)},
                ["NH/NV", "H/V"],
            ),
            "rows of both tables (||d||MAX (m) of Table 1, TAVG (s) of Table 2)",
        ),
        "unknown.csv": (
            _write_table(tmp_path / "unknown.csv", {"speed": (0.1, 0.2)}, ["NH/NV", "H/V"]),
            "none of its rows is a row of a table in the study",
        ),
        "notes.txt": (tmp_path / "notes.txt", "is a file, not a folder or a table's .csv"),
    }
    (tmp_path / "text.csv").write_text("criteria,NH/NV,H/V\n||d||RMS (m),0.05,high\n")
    (tmp_path / "short.csv").write_text("criteria,NH/NV,H/V\n||d||RMS (m),0.05\n")
    (tmp_path / "empty.csv").write_text("")
    (tmp_path / "twice.csv").write_text("criteria,H/V\n||d||RMS (m),0.05\n||d||RMS (m),0.04\n")
    (tmp_path / "notes.txt").write_text("criteria,NH/NV\n")
    for name, (path, words) in cases.items():
        run = _compare("--data", str(demo_study.data), "--against", str(path))
        assert run.returncode == 1, (name, run.stdout)
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1, (name, run.stderr)
        assert words in lines[0], (name, lines)
