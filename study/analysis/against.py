"""One study's tables beside another study's, or the seed's (``study compare``).

A lab that describes its own participant pool (``[participants] population`` in its protocol,
docs/simulated-lab.md) rehearses its study with it and wants to know how close the rehearsal comes
to what people did: its pilot, or the seed's Table 1 and 2. :func:`compare_studies` reads both
studies from their logs and forms alone, as ``study report`` does, makes each protocol's table
(Table 1 over whole runs, Table 2 over the degraded segment), and puts each beside the
reference's with :func:`study.analysis.fidelity.compare`: every cell's ratio, the count within
the tolerance, and the orderings: the seed's stated ones, or a reference study's own (the
condition largest and smallest in each row, the condition with the most failures). Against
another study the forms are compared too: each NASA-TLX item, score and survey item's mean over
the protocol's subjects per condition (the seed prints its forms only as figures); and every
cell, of the table and of the forms, is tested for a difference beyond the two studies' subjects'
spread (:mod:`study.analysis.permute`: a permutation test, Holm over the table). A table
printed elsewhere (another lab's paper) can be the reference too, as a CSV in the report's own
table format (:func:`read_table_csv`).
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from study.analysis.collect import Study, collect
from study.analysis.fidelity import Comparison, compare, reference_from
from study.analysis.permute import CellTest, answer_samples, cell_tests, summary, table_samples
from study.analysis.tables import (
    CONDITIONS,
    TABLE1_ROWS,
    TABLE2_ROWS,
    Table,
    by_protocol,
)
from study.forms import SURVEY_ITEMS, TLX_ROWS


class CompareError(ValueError):
    """Two studies that cannot be compared; the message says why in one line."""


@dataclass(frozen=True)
class Side:
    """One protocol's attempts in one study, as its table."""

    folder: Path
    protocol: str
    which: int  #: 1: Table 1 (whole runs), 2: Table 2 (the degraded segment)
    table: Table
    failures: dict[str, float]  #: failed attempts per condition
    subjects: int
    attempts: int
    who: str  #: "synthetic participants", "people", or both mixed
    problems: int  #: the study's files that could not be read (``study report`` lists them)
    forms: Table | None = None  #: the mean answers per condition (:func:`forms_table`)
    #: the measured attempts its table is made of (for the tests against another study)
    measured: pd.DataFrame | None = field(default=None, compare=False, repr=False)
    #: its subjects' answers in the long form (:func:`forms_answers`)
    answers: pd.DataFrame | None = field(default=None, compare=False, repr=False)

    def describe(self) -> str:
        text = (
            f"{self.folder} (protocol {self.protocol}: {self.subjects} subject"
            f"{'s' if self.subjects != 1 else ''}, {self.attempts} attempts, {self.who}"
        )
        if self.problems:
            text += f"; {self.problems} unreadable files left out, see study report"
        return text + ")"


@dataclass(frozen=True)
class Paired:
    """One protocol of the compared study beside its reference (``theirs`` None: the seed)."""

    ours: Side
    theirs: Side | None
    comparison: Comparison
    forms: Comparison | None = None  #: against another study whose subjects answered forms
    table_file: Path | None = None  #: the reference is this table's CSV (``theirs`` None)
    #: against another study: each cell's permutation test (:mod:`study.analysis.permute`)
    tests: tuple[CellTest, ...] | None = None
    form_tests: tuple[CellTest, ...] | None = None  #: the same for the forms' cells

    @property
    def against(self) -> str:
        """The reference, as the CSV's ``against`` column names it."""
        if self.theirs is not None:
            return str(self.theirs.folder)
        return "seed" if self.table_file is None else str(self.table_file)

    def lines(self) -> list[str]:
        if self.theirs is not None:
            against = self.theirs.describe()
        elif self.table_file is not None:
            against = f"the table in {self.table_file}"
        else:
            against = f"the seed's Table {self.ours.which}"
        out = [f"== {self.ours.describe()} against {against}", *self.comparison.lines()]
        if self.tests is not None:
            out += summary(self.tests, _ratios(self.comparison))
        conds = [c for c in CONDITIONS if c in self.ours.table.columns]
        fails = ", ".join(f"{c} {self.ours.failures.get(c, 0):.0f}" for c in conds)
        if self.theirs is None:
            out.append(f"failures per condition: {fails}")  # a printed table has none
        else:
            ref = ", ".join(
                f"{c} {self.theirs.failures.get(c, 0):.0f}" for c in self.theirs.table.columns
            )
            out.append(f"failures per condition: ours {fails}; ref {ref}")
        if self.forms is not None:
            out += ["", *self.forms.lines()]
            if self.form_tests is not None:
                out += summary(self.form_tests, _ratios(self.forms))
        return out


def _ratios(comparison: Comparison) -> Callable[[str, str], float]:
    """Each cell's ratio by (row, condition)."""
    by = {(c.row, c.condition): c.ratio for c in comparison.cells}
    return lambda row, condition: by.get((row, condition), math.nan)


def forms_answers(study: Study, subjects: list[str]) -> pd.DataFrame:
    """The answers of ``subjects`` to each NASA-TLX item and score and each survey item (0-100,
    smaller is better) in the long form: a row per subject, condition and item (columns
    ``subject``, ``condition``, ``row``: the item as the report names it, ``value``); items
    nobody answered are left out."""
    parts = []
    for frame, items in ((study.tlx, TLX_ROWS), (study.survey, SURVEY_ITEMS)):
        if frame.empty:
            continue
        mine = frame[frame["subject"].isin(subjects)]
        for key, name in items:
            if key not in mine or mine[key].isna().all():
                continue
            got = mine[["subject", "condition"]].assign(
                row=name, value=pd.to_numeric(mine[key], errors="coerce")
            )
            parts.append(got.dropna(subset=["value"]))
    columns = ["subject", "condition", "row", "value"]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=columns)


def forms_table(study: Study, subjects: list[str], conds: list[str]) -> Table | None:
    """The mean answer of ``subjects`` per condition to each NASA-TLX item and score and each
    survey item (:func:`forms_answers`), as the report's forms tables give them; None when
    none of them answered any."""
    answers = forms_answers(study, subjects)
    if answers.empty:
        return None
    rows = tuple(dict.fromkeys(answers["row"]))
    means = answers.groupby(["row", "condition"])["value"].mean()
    values = tuple(tuple(float(means.get((r, c), math.nan)) for c in conds) for r in rows)
    answered = study.tlx[study.tlx["subject"].isin(subjects)] if not study.tlx.empty else None
    n = tuple(
        0 if answered is None else int(answered[answered["condition"] == c]["subject"].nunique())
        for c in conds
    )
    return Table("Forms", rows, tuple(conds), values, n, "N (subjects)", (1,) * len(rows))


def sides_of(study: Study, folder: Path) -> dict[str, Side]:
    """Every protocol of ``study`` (read from ``folder``) with a measured attempt, excluded
    subjects left out, as the report takes them (:func:`study.analysis.tables.by_protocol`)."""
    out: dict[str, Side] = {}
    if not len(study.attempts):
        return out
    for part in by_protocol(study.attempts):
        if not len(part.measured):
            continue
        synthetic = part.attempts["synthetic"].eq(True)
        who = (
            "synthetic participants"
            if synthetic.all()
            else "people"
            if not synthetic.any()
            else "synthetic participants and people"
        )
        out[part.protocol] = Side(
            folder,
            part.protocol,
            part.which,
            part.table(),
            part.failures,
            len(part.subjects),
            len(part.attempts),
            who,
            len(study.problems),
            forms_table(study, part.subjects, part.conditions),
            part.measured,
            forms_answers(study, part.subjects),
        )
    return out


def _sides(folder: Path, jobs: int, cache: Path | None = None) -> dict[str, Side]:
    """:func:`sides_of` the study in ``folder``, read with the logs' summaries cached in
    ``cache`` (a report's ``.cache``; None: none)."""
    return sides_of(collect(folder, cache, jobs=jobs), folder)


def against_the_seed(sides: dict[str, Side], tolerance: float = 0.30) -> list[Paired]:
    """Each protocol beside the seed's table of its kind."""
    return [
        Paired(side, None, compare(side.table, side.which, side.failures, tolerance))
        for side in sides.values()
    ]


def read_table_csv(path: Path) -> Table:
    """A table in the report's CSV format (``table2.csv``: a header ``criteria`` and the
    conditions, a row per criterion, an empty cell where undefined; a closing ``N (...)`` row is
    skipped). :class:`CompareError` names the first bad entry."""
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:  # a spreadsheet's BOM too
            rows = [r for r in csv.reader(f) if any(cell.strip() for cell in r)]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CompareError(f"{path}: cannot read it as a CSV table ({exc})") from None
    if len(rows) < 2:
        raise CompareError(f"{path}: want a header (criteria and conditions) and a row or more")
    conds = tuple(c.strip() for c in rows[0][1:])
    unknown = [c for c in conds if c not in CONDITIONS]
    if not conds or unknown or len(set(conds)) != len(conds):
        raise CompareError(
            f"{path}: the header's columns after the first must be conditions "
            f"({', '.join(CONDITIONS)}), each once; got {', '.join(conds) or 'none'}"
        )
    labels, values = [], []
    for i, r in enumerate(rows[1:], start=2):
        label = r[0].strip()
        if label.startswith("N ("):
            continue
        if len(r) != len(conds) + 1:
            raise CompareError(f"{path}, line {i}: {len(r) - 1} values for {len(conds)} conditions")
        try:
            got = tuple(float(v) if v.strip() else math.nan for v in r[1:])
        except ValueError:
            raise CompareError(
                f"{path}, line {i} ({label}): a value that is not a number"
            ) from None
        if label in labels:
            raise CompareError(f"{path}, line {i}: {label} a second time")
        labels.append(label)
        values.append(got)
    if not labels:
        raise CompareError(f"{path}: no criteria rows")
    return Table(
        path.name, tuple(labels), conds, tuple(values), (0,) * len(conds), "N", (6,) * len(labels)
    )


def compare_studies(
    data: Path,
    against: Path | None,
    tolerance: float = 0.30,
    jobs: int = 2,
    cache: Path | None = None,
) -> tuple[list[Paired], list[str]]:
    """Each protocol of the study in ``data`` beside the same protocol of the study in the
    folder ``against``, or the table in the CSV file ``against`` (:func:`read_table_csv`), or
    (None) the seed's table of its kind; and notes on what was left out (a protocol only one
    study has, a table of the other kind). Two studies with one protocol each, of different
    names and the same kind of table, are paired (a note says so). :class:`CompareError` when
    nothing can be compared. ``cache``: the summaries' cache of ``data``'s report, if any."""
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise CompareError(f"tolerance: must be a number > 0, got {tolerance}")
    printed: Table | None = None
    kind: int | None = None
    if against is not None and against.is_file():  # a bad table is said before any log is read
        printed = read_table_csv(against)
        kind = _kind_of_rows(against, printed.rows)
    ours = _sides(data, jobs, cache)
    if not ours:
        raise CompareError(f"{data}: no measured attempt to compare")
    if against is None:
        return against_the_seed(ours, tolerance), []
    if printed is not None:
        return _against_table(ours, against, printed, kind, tolerance)
    theirs = _sides(against, jobs)
    if not theirs:
        raise CompareError(f"{against}: no measured attempt to compare with")
    notes: list[str] = []
    matches = [(p, p) for p in ours if p in theirs]
    if not matches and len(ours) == len(theirs) == 1:
        (mine,), (other,) = list(ours), list(theirs)
        matches = [(mine, other)]
        notes.append(f"protocol {mine} of {data} paired with {other} of {against}, the only ones")
    paired_ours, paired_theirs = {m for m, _ in matches}, {o for _, o in matches}
    notes += [
        f"protocol {p} of {data}: not in {against}, left out"
        for p in sorted(ours.keys() - paired_ours)
    ]
    notes += [
        f"protocol {p} of {against}: not in {data}, left out"
        for p in sorted(theirs.keys() - paired_theirs)
    ]
    if not matches:
        raise CompareError(
            f"no protocol in both {data} ({', '.join(ours)}) and {against} ({', '.join(theirs)})"
        )
    pairs = []
    for mine, other in matches:
        a, b = ours[mine], theirs[other]
        if a.which != b.which:
            notes.append(
                f"protocol {mine}: Table {a.which} in {data} but Table {b.which} in {against} "
                "(whole runs against the degraded segment), left out"
            )
            continue
        source = f"the reference ({against})"
        ref = reference_from(b.table, b.failures, source)
        forms = form_tests = None
        if a.forms is not None and b.forms is not None:
            forms = compare(
                a.forms, a.which, None, tolerance, reference_from(b.forms, None, source)
            )
            forms = dataclasses.replace(forms, title="Forms (mean)")
            if a.answers is not None and b.answers is not None:
                form_tests = cell_tests(
                    answer_samples(a.answers), answer_samples(b.answers), _keys(forms)
                )
        table = compare(a.table, a.which, a.failures, tolerance, ref)
        tests = None
        if a.measured is not None and b.measured is not None:
            tests = cell_tests(
                table_samples(a.measured, a.which), table_samples(b.measured, b.which), _keys(table)
            )
        pairs.append(Paired(a, b, table, forms, tests=tests, form_tests=form_tests))
    if not pairs:
        raise CompareError(f"{data} and {against}: no protocol with the same kind of table")
    return pairs, notes


def _keys(comparison: Comparison) -> list[tuple[str, str]]:
    """The compared cells, (row, condition), in their order."""
    return [(c.row, c.condition) for c in comparison.cells]


def _against_table(
    ours: dict[str, Side], path: Path, printed: Table, kind: int | None, tolerance: float
) -> tuple[list[Paired], list[str]]:
    """Each protocol beside ``printed``, the table in the CSV at ``path`` (of Table ``kind``,
    None: either), on the rows both have; the reference's orderings are its own
    (:func:`reference_from`)."""
    ref = reference_from(printed, None, f"the table in {path}")
    pairs, notes = [], []
    for name, side in ours.items():
        shared = set(side.table.rows) & set(printed.rows)
        if kind is not None and kind != side.which:
            notes.append(
                f"protocol {name}: Table {side.which}, and {path} has Table {kind}'s rows "
                "(whole runs against the degraded segment), left out"
            )
            continue
        if not shared:
            notes.append(
                f"protocol {name}: its Table {side.which} has no row of {path} "
                f"({', '.join(printed.rows[:3])}...), left out"
            )
            continue
        result = compare(side.table, side.which, side.failures, tolerance, ref)
        pairs.append(Paired(side, None, result, table_file=path))
    unknown = sorted(set(printed.rows) - {r for s in ours.values() for r in s.table.rows})
    if unknown:
        notes.append(f"{path}: rows no table here has, left out: {', '.join(unknown)}")
    if not pairs and kind is not None and all(side.which != kind for side in ours.values()):
        raise CompareError(f"{path}: Table {kind}'s rows, and the study has no Table {kind}")
    if not pairs:
        raise CompareError(f"{path}: none of its rows is a row of a table in the study")
    return pairs, notes


def _kind_of_rows(path: Path, rows: tuple[str, ...]) -> int | None:
    """Which table a printed table's rows belong to: 1 or 2 by a row only that table has (its
    maxima, or Table 2's AVE-MAX and times), None when every row is in both (the RMS rows)."""
    only1 = {label for label, _, _ in TABLE1_ROWS} - {label for label, _, _ in TABLE2_ROWS}
    only2 = {label for label, _, _ in TABLE2_ROWS} - {label for label, _, _ in TABLE1_ROWS}
    one, two = only1 & set(rows), only2 & set(rows)
    if one and two:
        raise CompareError(
            f"{path}: rows of both tables ({sorted(one)[0]} of Table 1, {sorted(two)[0]} of "
            "Table 2); give one table"
        )
    return 1 if one else 2 if two else None


def cells_frame(pairs: list[Paired]) -> pd.DataFrame:
    """Every compared cell, a row each: protocol, table (1, 2 or forms), row, condition, value,
    reference, ratio, within (the tolerance), p and p_holm (its permutation test against another
    study, :mod:`study.analysis.permute`; empty against the seed or a printed table, or when it
    cannot be tested), against (the seed, the reference's folder or its table's file)."""
    rows = []
    for p in pairs:
        against = p.against
        for table, comparison, tests in (
            (str(p.ours.which), p.comparison, p.tests),
            ("forms", p.forms, p.form_tests),
        ):
            if comparison is None:
                continue
            tested = {(t.row, t.condition): t for t in tests or ()}
            for c in comparison.cells:
                t = tested.get((c.row, c.condition))
                rows.append(
                    {
                        "protocol": p.ours.protocol,
                        "table": table,
                        "row": c.row,
                        "condition": c.condition,
                        "value": c.value,
                        "reference": c.reference,
                        "ratio": c.ratio,
                        "within": c.within(comparison.tolerance),
                        "p": math.nan if t is None else t.p,
                        "p_holm": math.nan if t is None else t.p_holm,
                        "against": against,
                    }
                )
    columns = ["protocol", "table", "row", "condition", "value", "reference", "ratio", "within"]
    return pd.DataFrame(rows, columns=[*columns, "p", "p_holm", "against"])
