"""The seed's Tables 1 and 2 from the measured attempts, written as Markdown, LaTeX and CSV.

Definitions (the seed gives the row names; how it pools over subjects is read from its captions):

- Table 1 (performance experiment, Section 4.2) treats the measured runs of a condition as one
  signal: RMS is the RMS over all their samples, MAX the largest value. With the seed's single
  user these are that user's RMS and MAX.
- Table 2 (human-subject study, Section 4.3): RMS is the RMS over all subjects' samples of the
  degraded segment (each subject weighted by its samples, sqrt(sum n_i r_i^2 / sum n_i)); the
  AVE-MAX rows are the mean over subjects of each subject's maximum (the caption's definition);
  T is the completion time, with its mean, minimum, maximum and sample standard deviation
  (n - 1) over subjects.

Only measured attempts (the successful one per subject and condition) of subjects not excluded
enter; the tables say N per condition.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

CONDITIONS = ("NH/NV", "H/NV", "NH/V", "H/V")

#: (row label, metric, how): how is "rms" (pooled), "max" (largest), "avemax" (mean of maxima)
TABLE1_ROWS = (
    ("|eL|RMS (m)", "eL", "rms"),
    ("|eL|MAX (m)", "eL", "max"),
    ("|ev|RMS (m/s)", "ev", "rms"),
    ("|ev|MAX (m/s)", "ev", "max"),
    ("|ew|RMS (rad/s)", "ew", "rms"),
    ("|ew|MAX (rad/s)", "ew", "max"),
    ("||d||RMS (m)", "d", "rms"),
    ("||d||MAX (m)", "d", "max"),
)
TABLE2_ROWS = (
    ("|eL|RMS (m)", "eL", "rms"),
    ("|eL|AVE-MAX (m)", "eL", "avemax"),
    ("|ev|RMS (m/s)", "ev", "rms"),
    ("|ev|AVE-MAX (m/s)", "ev", "avemax"),
    ("|ew|RMS (rad/s)", "ew", "rms"),
    ("|ew|AVE-MAX (rad/s)", "ew", "avemax"),
    ("||d||RMS (m)", "d", "rms"),
    ("||d||AVE-MAX (m)", "d", "avemax"),
    ("TAVG (s)", "T", "mean"),
    ("TMIN (s)", "T", "min"),
    ("TMAX (s)", "T", "max"),
    ("TSTDV (s)", "T", "std"),
)


@dataclass(frozen=True)
class Table:
    """A table of numbers: row labels, column labels, values (nan where undefined)."""

    title: str
    rows: tuple[str, ...]
    columns: tuple[str, ...]
    values: tuple[tuple[float, ...], ...]
    n: tuple[int, ...]  #: subjects (Table 2) or runs (Table 1) per column
    n_label: str
    digits: tuple[int, ...]  #: decimals per row
    notes: str = ""

    def value(self, row: str, column: str) -> float:
        return self.values[self.rows.index(row)][self.columns.index(column)]


def cell_arrays(group: pd.DataFrame, metric: str, how: str) -> tuple[np.ndarray, np.ndarray]:
    """The values a cell pools over ``group``'s attempts and their weights: the completion times
    (``metric`` "T"), each attempt's RMS weighted by its samples (``how`` "rms"), or each
    attempt's maximum; weights 1 but for the RMS."""
    if metric == "T":
        values, weights = group["time_s"], None
    elif how == "rms":
        values, weights = group[f"{metric}_rms"], group["n"]
    else:
        values, weights = group[f"{metric}_max"], None
    v = values.to_numpy(dtype=float)
    return v, np.ones_like(v) if weights is None else weights.to_numpy(dtype=float)


def pool(values: np.ndarray, weights: np.ndarray, how: str) -> NDArray[np.float64]:
    """A cell from :func:`cell_arrays`, over the last axis (a batch in the leading axes, as the
    comparison's permutation test draws them): "rms" pooled (sqrt(sum n r^2 / sum n)), "mean"
    and "avemax" the mean, "max", "min", "std" (n - 1)."""
    if how == "rms":
        return np.asarray(
            np.sqrt(np.sum(weights * values * values, -1) / np.sum(weights, -1)), dtype=np.float64
        )
    if how in ("avemax", "mean"):
        return np.asarray(np.mean(values, -1), dtype=np.float64)
    if how == "max":
        return np.asarray(np.max(values, -1), dtype=np.float64)
    if how == "min":
        return np.asarray(np.min(values, -1), dtype=np.float64)
    if how == "std":
        return np.asarray(np.std(values, -1, ddof=1), dtype=np.float64)
    raise ValueError(f"pooling: unknown {how!r}")


def _pool(group: pd.DataFrame, metric: str, how: str) -> float:
    values, weights = cell_arrays(group, metric, how)
    if values.size < (2 if how == "std" else 1) or (how == "rms" and not np.sum(weights) > 0):
        return math.nan
    return float(pool(values, weights, how))


@dataclass(frozen=True)
class ProtocolAttempts:
    """One protocol's attempts in a study, as the report and the comparison take them."""

    protocol: str
    attempts: pd.DataFrame  #: every attempt of its subjects, excluded subjects left out
    measured: pd.DataFrame  #: those the table is made of
    conditions: list[str]  #: the conditions it has, in :data:`CONDITIONS` order
    which: int  #: 1 or 2 (:func:`table_kind`)

    @property
    def subjects(self) -> list[str]:
        return sorted(str(s) for s in self.attempts["subject"].unique())

    @property
    def failures(self) -> dict[str, float]:
        """Failed attempts per condition."""
        a = self.attempts
        return {c: float(a[a["condition"] == c]["failed"].sum()) for c in self.conditions}

    def table(self, title: str = "") -> Table:
        return make_table(self.measured, self.which, self.conditions, title)


def by_protocol(attempts: pd.DataFrame) -> list[ProtocolAttempts]:
    """A study's attempts (``collect(...).attempts``) split by protocol, sorted by name."""
    out = []
    for protocol in sorted(str(p) for p in attempts["protocol"].dropna().unique()):
        pa = attempts[(attempts["protocol"] == protocol) & ~attempts["excluded"]]
        measured = pa[pa["measured"]]
        conds = [c for c in CONDITIONS if c in set(pa["condition"])]
        out.append(ProtocolAttempts(protocol, pa, measured, conds, table_kind(measured)))
    return out


def table_kind(measured: pd.DataFrame) -> int:
    """The table a protocol's measured attempts make: 1 when each is measured over its whole run
    (the performance experiment, Section 4.2), 2 otherwise (the degraded segment, Section 4.3)."""
    return 1 if set(measured["segment"].dropna()) == {"whole"} else 2


def make_table(
    measured: pd.DataFrame,
    which: int,
    conditions: Sequence[str] = CONDITIONS,
    title: str = "",
) -> Table:
    """Table 1 or 2 from measured attempts (one row each, with the extract metrics)."""
    spec = TABLE1_ROWS if which == 1 else TABLE2_ROWS
    groups = {c: measured[measured["condition"] == c] for c in conditions}
    values = tuple(tuple(_pool(groups[c], m, how) for c in conditions) for _, m, how in spec)
    n = tuple(
        int(groups[c]["subject"].nunique()) if which == 2 else len(groups[c]) for c in conditions
    )
    digits = tuple(2 if m == "T" else 6 for _, m, _ in spec)
    return Table(
        title or f"Table {which}",
        tuple(label for label, _, _ in spec),
        tuple(conditions),
        values,
        n,
        "N (subjects)" if which == 2 else "N (runs)",
        digits,
    )


def _fmt(v: float, digits: int) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.{digits}f}"


def to_markdown(t: Table) -> str:
    head = ["Criteria", *t.columns]
    lines = [f"**{t.title}**", "", "| " + " | ".join(head) + " |"]
    lines.append("|" + "|".join([":---"] + ["---:"] * len(t.columns)) + "|")
    for label, row, d in zip(t.rows, t.values, t.digits, strict=True):
        cells = [label.replace("|", "\\|"), *(_fmt(v, d) for v in row)]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("| " + " | ".join([t.n_label, *map(str, t.n)]) + " |")
    if t.notes:
        lines += ["", t.notes]
    return "\n".join(lines) + "\n"


_LATEX_LABEL = {
    "|eL|": r"$|e_L|",
    "|ev|": r"$|e_v|",
    "|ew|": r"$|e_\omega|",
    "||d||": r"$\|d\|",
}


def _latex_row_label(label: str) -> str:
    if label.startswith("T"):
        stat, unit = label[1:].split(" ", 1)
        return f"$T_{{\\mathrm{{{stat}}}}}$ {unit}"
    for k, v in sorted(_LATEX_LABEL.items(), key=lambda kv: -len(kv[0])):
        if label.startswith(k):
            rest, unit = label[len(k) :].split(" ", 1)
            if rest == "AVE-MAX":
                return f"{v}^{{\\mathrm{{AVE}}}}_{{\\mathrm{{MAX}}}}$ {unit}"
            return f"{v}_{{\\mathrm{{{rest}}}}}$ {unit}"
    return label


def to_latex(t: Table) -> str:
    """A booktabs table (needs ``\\usepackage{booktabs}``)."""
    cols = " & ".join(c for c in t.columns)
    lines = [
        r"\begin{table}[t]",
        r"\centering",
        f"\\caption{{{t.title}}}",
        r"\begin{tabular}{l" + "r" * len(t.columns) + "}",
        r"\toprule",
        f"Criteria & {cols} \\\\",
        r"\midrule",
    ]
    for label, row, d in zip(t.rows, t.values, t.digits, strict=True):
        cells = " & ".join(_fmt(v, d) for v in row)
        lines.append(f"{_latex_row_label(label)} & {cells} \\\\")
    lines += [
        r"\midrule",
        f"{t.n_label} & " + " & ".join(map(str, t.n)) + r" \\",
        r"\bottomrule",
        r"\end{tabular}",
        r"\end{table}",
    ]
    return "\n".join(lines) + "\n"


def to_csv(t: Table) -> str:
    """Full precision (repr) values; an empty cell where undefined."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["criteria", *t.columns])
    for label, row in zip(t.rows, t.values, strict=True):
        w.writerow([label, *(repr(v) if math.isfinite(v) else "" for v in row)])
    w.writerow([t.n_label, *t.n])
    return buf.getvalue()
