"""``study report``: from a data folder to ``reports/`` (tables, statistics, figures, report.md).

Layout of ``reports/``: ``report.md`` (everything, readable on its own), and per protocol a
folder ``<protocol>/`` with ``table1`` or ``table2`` (``.md``, ``.tex``, ``.csv``), ``tlx.csv``,
``survey.csv``, ``stats/*.csv`` and ``figures/*.png|pdf``. ``.cache/`` holds the log summaries
(keyed by each log's SHA-256) and the key of every figure, so an unchanged study reports in a
fraction of the first run's time and a changed file is always re-read.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import re
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import partial
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import pandas as pd

from devices.sim.profiles import EARLIER_PROFILES, PROFILE_REVISION
from study import __version__
from study.analysis import stats
from study.analysis.collect import Study, code_hash, collect, fork_is_safe
from study.analysis.tables import (
    Table,
    by_protocol,
    to_csv,
    to_latex,
    to_markdown,
)
from study.forms import SURVEY_ITEMS, TLX_ITEMS, TLX_ROWS
from study.store import replace_whole

#: Dependent variables of the attempt-level analyses: (column, label, unit).
MEASURES = (
    ("eL_rms", "|eL| RMS", "m"),
    ("eL_max", "|eL| MAX", "m"),
    ("ev_rms", "|ev| RMS", "m/s"),
    ("ew_rms", "|ew| RMS", "rad/s"),
    ("d_rms", "||d|| RMS", "m"),
    ("d_max", "||d|| MAX", "m"),
    ("time_s", "T", "s"),
)
COMMANDS = (("xh_rms", "xh RMS", "m"), ("yh_rms", "yh RMS", "m"))
#: What each figure shows, under it in report.md.
FIGURE_CAPTIONS = {
    "trajectories": "Trajectories of both robots in the corridor, per subject and condition",
    "timeseries-eL": "Grasping distance error eL (the robots' distance less L, signed, from the "
    "pose estimate) against time (mm), per subject",
    "timeseries-ev": "Tracking error ev against time (m/s), per subject",
    "timeseries-ew": "Tracking error ew against time (rad/s), per subject",
    "timeseries-d": "Mismatch ||d|| against time (mm), per subject",
    "timeseries-xh": "Turning command xh against time (mm), per subject",
    "timeseries-yh": "Forward command yh against time (mm), per subject",
    "boxes-metrics": "Table 2's metrics per condition: boxes (median, quartiles, whiskers to "
    "1.5 IQR), one dot per subject, grey lines join a subject's conditions",
    "boxes-commands": "The master commands per condition (as the boxes above)",
    "tlx": "NASA-TLX and survey: bars are means over subjects, error bars +-1 SD, dots subjects",
    "polygon": "Mean score of each item per condition (smaller polygon: better)",
}


@dataclass
class ReportResult:
    out: Path
    lines: list[str]  #: the console summary
    files: list[Path] = field(default_factory=list)
    figures_drawn: int = 0
    figures_reused: int = 0
    seconds: float = 0.0
    study: Study | None = None


def _write(path: Path, text: str) -> Path:
    replace_whole(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return path


def _g(v: Any, digits: int = 4) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return "n/a"
    return f"{f:.{digits}g}" if abs(f) < 1e-3 or abs(f) >= 1e4 else f"{f:.{digits}f}"


def _p(v: float) -> str:
    return "n/a" if not math.isfinite(v) else ("< 0.001" if v < 0.001 else f"{v:.3f}")


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}{'' if count == 1 else 's'}"


def _md_table(head: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * len(head)) + "|"]
    out += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(out) + "\n"


# Figures are drawn in worker processes from a job list set up before the fork.
_FIGURE_JOBS: list[tuple[Path, Callable[[], Any]]] = []


def _draw(i: int) -> str | None:
    """Draw job ``i``; the reason if it could not be drawn (it must not stop the report)."""
    from study.analysis.figures import save

    stem, make = _FIGURE_JOBS[i]
    try:
        save(make(), stem)
    except Exception as exc:
        import matplotlib.pyplot as plt

        plt.close("all")
        return f"{type(exc).__name__}: {exc}"
    return None


#: Modules outside ``study/analysis`` whose code makes part of the report: the forms' item names
#: (its tables and the forms figures), the course and its drawing (the trajectories).
REPORT_MODULES = ("forms.py", "course.py", "replay.py")


def _analysis_files() -> list[Path]:
    here = Path(__file__).parent
    return [*sorted(here.glob("*.py")), *(here.parent / name for name in REPORT_MODULES)]


@functools.cache
def _analysis_code() -> str:
    """The hash of the code that makes the report (``study/analysis/*.py`` and
    :data:`REPORT_MODULES`): a report or figure made by other code is made again, released
    version or not."""
    return code_hash(_analysis_files())


def _key(*parts: Any) -> str:
    return hashlib.sha256(
        json.dumps([__version__, _analysis_code(), *parts], default=str).encode()
    ).hexdigest()


def write_report(
    data: Path, reports: Path, *, jobs: int = 2, cache: bool = True, figures: bool = True
) -> ReportResult:
    """Collect the study in ``data`` and write its report to ``reports``."""
    t0 = time.perf_counter()
    reports.mkdir(parents=True, exist_ok=True)
    cache_dir = reports / ".cache"
    study = collect(data, cache_dir if cache else None, jobs)
    report_key = _key(
        str(data),  # the report names its folder: a moved study's report is made again
        sorted(study.hashes.items()),
        sorted(study.exclusions.items()),
        [(p.path, p.reason) for p in study.problems],
        # files the manifests do not list or that changed since: a report whose inputs are the
        # same must still say so (the report's hashes cover its inputs, not every file listed)
        [(p.path, p.reason) for p in study.manifest],
        study.missing_forms,
        figures,
    )
    if cache:
        previous = _unchanged_report(cache_dir, reports, report_key)
        if previous is not None:
            old_lines, old_files = previous
            seconds = time.perf_counter() - t0
            note = f"unchanged since the last report (same SHA-256 of every input); {seconds:.1f} s"
            return ReportResult(reports, [*old_lines, note], old_files, 0, 0, seconds, study)
    a = study.attempts
    md: list[str] = [
        "# Study report",
        "",
        f"Data: `{data}` · {_n(len(study.subjects), 'subject')} registered · "
        f"{_n(len(a), 'attempt')} · "
        f"teleop-study {__version__}",
        "",
    ]
    note = _synthetic_note(a)
    if note:
        md += [note, ""]
    if "haptic_display" in a and len(a):
        shown = a[a["haptic"].astype(bool)]
        for display in sorted(set(shown["haptic_display"]) - {"device"}):
            n = int((shown["haptic_display"] == display).sum())
            md += [
                f"**Haptic substitute**: {_n(n, 'attempt')} in H conditions displayed the haptic "
                f"force as `{display}` (an input without force display; see docs/participant.md).",
                "",
            ]
    md += ["## Exclusions and problems", ""]
    if study.exclusions:
        md += [f"- subject {s} excluded: {r}" for s, r in sorted(study.exclusions.items())]
    else:
        md.append("- no subject excluded")
    if study.problems:
        md += [f"- left out `{p.path}`: {p.reason}" for p in study.problems]
    else:
        md.append("- every log and form could be read")
    md += [f"- missing form: {m}" for m in study.missing_forms]
    md += [f"- `{p.path}`: {p.reason}" for p in study.manifest]
    md.append("")

    files: list[Path] = []
    jobs_list: list[tuple[Path, Callable[[], Any], str]] = []
    console: list[str] = []
    for part in by_protocol(a):
        protocol, pa, measured, conds, which = (
            part.protocol, part.attempts, part.measured, part.conditions, part.which
        )  # fmt: skip
        pdir = reports / (protocol or "unnamed")
        subjects = part.subjects
        md += [f"## Protocol `{protocol}`", ""]
        failures = int(pa["failed"].sum())
        md.append(
            f"{_n(len(subjects), 'subject')} ({', '.join(subjects)}), {_n(len(pa), 'attempt')}, "
            f"{len(measured)} measured; failures {failures}, "
            f"aborted {int((pa['outcome'] == 'aborted').sum())}. Metrics over "
            + (
                "the whole run (Section 4.2)."
                if which == 1
                else "the degraded segment, from line 2 to the end (Section 4.3)."
            )
        )
        unmeasured = _unmeasured(pa)
        n_versions, versions = _versions(subjects, study.planned_with)
        if n_versions > 1:
            console.append(f"{protocol}: {n_versions} versions of this protocol's file, pooled")
        n_courses, courses = _courses(measured)
        if n_courses > 1:
            console.append(f"{protocol}: {n_courses} versions of its course's file, pooled")
        notes = [
            f"No measured attempt (left out of that condition's table): {unmeasured}."
            if unmeasured
            else "",
            _kh_line(measured),
            _demographics_line(subjects, study.demographics),
            versions,
            courses,
        ]
        for note in filter(None, notes):  # each its own paragraph
            md += ["", note]
        md.append("")
        title = (
            f"Table {which}: {'performance experiment' if which == 1 else 'human-subject study'} "
            f"({protocol})"
        )
        table = part.table(title)
        stem = pdir / f"table{which}"
        files += [
            _write(stem.with_suffix(".md"), to_markdown(table)),
            _write(stem.with_suffix(".tex"), to_latex(table)),
            _write(stem.with_suffix(".csv"), to_csv(table)),
        ]
        md += [to_markdown(table), "", _grasp_note(measured) + _branch_note(measured), ""]
        orders = _orders_table(pa, conds)
        if orders:
            md += [
                "Condition order (how many subjects met each condition at each position; a "
                "balanced design has the same count everywhere):",
                "",
                orders,
                "",
            ]
        console.append(
            f"{protocol}: Table {which} ("
            + ", ".join(f"{c} N={n}" for c, n in zip(table.columns, table.n, strict=True))
            + ")"
        )

        # Forms
        tlx = study.tlx[study.tlx["subject"].isin(subjects)]
        survey = study.survey[study.survey["subject"].isin(subjects)]
        if not tlx.empty:
            files.append(_write(pdir / "tlx.csv", tlx.to_csv(index=False)))
            md += ["### NASA-TLX (mean ± SD over subjects; smaller is better)", ""]
            md.append(_forms_table(tlx, TLX_ROWS, conds))
        if not survey.empty:
            files.append(_write(pdir / "survey.csv", survey.to_csv(index=False)))
            md += ["### Survey (mean ± SD; smaller is better)", ""]
            md.append(_forms_table(survey, SURVEY_ITEMS, conds))

        # Statistics
        sdir = pdir / "stats"
        analysis, why = _declared_analysis(
            str(protocol), study.protocol_sha256.get(protocol, set())
        )
        primary_at = len(md)
        md += ["### Statistics" + (" (exploratory)" if analysis is not None else ""), ""]
        skipped: list[str] = []
        anova2: list[dict[str, Any]] = []
        oneway: list[dict[str, Any]] = []
        nonpar: list[dict[str, Any]] = []
        pairs: list[dict[str, Any]] = []
        mixed: list[dict[str, Any]] = []
        full = len(conds) == 4
        for col, label, _unit in (*MEASURES, *COMMANDS):
            wide = stats.complete_wide(measured, col, conds)
            if full:
                rows2 = _try(skipped, f"2 x 2 ANOVA of {label}", stats.rm_anova_2x2, wide)
                anova2 += [{"measure": label, **r} for r in rows2 or []]
            one = _try(skipped, f"one-way ANOVA of {label}", stats.rm_anova_oneway, wide)
            if one is not None:
                oneway.append({"measure": label, **one})
            attempts = pa[pa["usable"].eq(True) & pa["outcome"].ne("aborted")]
            if col == "time_s":
                attempts = attempts[attempts["outcome"] == "success"]
            if full:
                mm = _try(skipped, f"mixed model of {label}", stats.mixed_model, attempts, col)
                if mm is not None and "coefficients" in mm:
                    for c in mm["coefficients"]:
                        mixed.append(
                            {
                                "measure": label,
                                "n_attempts": mm["n_attempts"],
                                "n_subjects": mm["n_subjects"],
                                "converged": mm["converged"],
                                **c,
                            }
                        )
        for frame, items in ((tlx, TLX_ROWS), (survey, SURVEY_ITEMS)):
            for col, label in items:
                if frame.empty or col not in frame or frame[col].isna().all():
                    continue
                wide = stats.complete_wide(frame, col, conds)
                fr = _try(skipped, f"Friedman test of {label}", stats.friedman, wide)
                if fr is not None:
                    nonpar.append({"item": label, **fr})
                rows_w = _try(skipped, f"Wilcoxon tests of {label}", stats.pairwise_wilcoxon, wide)
                pairs += [{"item": label, **r} for r in rows_w or []]
        for name, rows in (
            ("anova_2x2", anova2),
            ("anova_oneway", oneway),
            ("friedman", nonpar),
            ("wilcoxon_holm", pairs),
            ("mixed_model", mixed),
        ):
            if rows:
                files.append(_write(sdir / f"{name}.csv", pd.DataFrame(rows).to_csv(index=False)))
        md += _stats_markdown(anova2, oneway, nonpar, pairs, mixed, len(conds))
        md += [f"- not computed: {s}" for s in skipped] + ([""] if skipped else [])
        md[primary_at:primary_at] = _primary_markdown(analysis, why, anova2, oneway, mixed)

        # Figures
        if figures:
            drawings = _figure_jobs(pdir / "figures", measured, tlx, survey, conds, study)
            jobs_list += drawings
            md += ["### Figures", ""]
            for stem, _, _ in drawings:
                rel = stem.relative_to(reports).as_posix()
                caption = FIGURE_CAPTIONS.get(stem.name, stem.name)
                md += [f"![{caption}]({rel}.png)", "", f"*{caption}* ([PDF]({rel}.pdf))", ""]

    drawn, reused, failed = _render_figures(jobs_list, cache_dir, jobs, reuse=cache)
    files += [
        s.with_suffix(e) for s, _, _ in jobs_list if s not in failed for e in (".png", ".pdf")
    ]
    if failed:
        md += ["## Figures not drawn", ""]
        md += [f"- `{s.relative_to(reports)}`: {why}" for s, why in failed.items()] + [""]
    md_path = _write(reports / "report.md", "\n".join(md) + "\n")
    files.insert(0, md_path)
    seconds = time.perf_counter() - t0
    lines = [
        f"report: {md_path}",
        *console,
        f"{_n(len(study.subjects), 'subject')}, {_n(len(a), 'attempt')}; "
        f"{len(study.exclusions)} excluded, {len(study.problems)} files left out, "
        f"{len(study.missing_forms)} forms missing",
        f"logs: {study.cache_misses} read, {study.cache_hits} from the cache; figures: "
        f"{drawn} drawn, {reused} unchanged"
        + (f", {len(failed)} not drawn" if failed else "")
        + f"; {seconds:.1f} s",
    ]
    lines += [f"left out {p.path}: {p.reason}" for p in study.problems]
    lines += [f"manifest: {p.path}: {p.reason}" for p in study.manifest]
    lines += [f"figure {s.relative_to(reports)} not drawn: {why}" for s, why in failed.items()]
    if cache:
        from study.store import sha256_file

        record = {
            "key": report_key,
            "lines": [x for x in lines if not x.startswith("logs: ")],
            "files": {str(f.relative_to(reports)): sha256_file(f) for f in files},
        }
        _write(cache_dir / "report.json", json.dumps(record, indent=1))
    return ReportResult(reports, lines, files, drawn, reused, seconds, study)


def _unchanged_report(
    cache_dir: Path, reports: Path, key: str
) -> tuple[list[str], list[Path]] | None:
    """The last report's summary and files if its inputs' key is ``key`` and every file it
    wrote is still there, unchanged."""
    from study.store import sha256_file

    try:
        record = json.loads((cache_dir / "report.json").read_text())
        if record["key"] != key:
            return None
        files = [reports / name for name in record["files"]]
        for f, sha in zip(files, record["files"].values(), strict=True):
            if not f.is_file() or sha256_file(f) != sha:
                return None
        return list(record["lines"]), files
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _try(skipped: list[str], what: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, or None with a note when these data do not allow the statistic (a
    degenerate table must not stop the report)."""
    try:
        return fn(*args)
    except Exception as exc:
        skipped.append(f"{what} ({type(exc).__name__}: {exc})")
        return None


def _figure_jobs(
    fdir: Path,
    measured: pd.DataFrame,
    tlx: pd.DataFrame,
    survey: pd.DataFrame,
    conds: list[str],
    study: Study,
) -> list[tuple[Path, Callable[[], Any], str]]:
    """What to draw for one protocol: (file stem, drawing call, key of its inputs)."""
    from study.analysis import figures as figs
    from study.course import CourseError, parse_course

    jobs: list[tuple[Path, Callable[[], Any], str]] = []
    runs: dict[str, dict[str, Any]] = {}
    for r in measured.sort_values(["subject"]).itertuples():
        summary = study.summaries.get(str(r.sha256))
        if summary is not None:
            runs.setdefault(str(r.subject), {})[str(r.condition)] = summary
    if runs:
        key = _key(sorted(measured["sha256"].astype(str)))
        text = next(iter(next(iter(runs.values())).values())).course
        try:
            course = parse_course(text) if text else None
        except CourseError:
            course = None
        jobs.append(
            (fdir / "trajectories", partial(figs.fig_trajectories, runs, conds, course), key)
        )
        for name, label, scale in figs.SERIES_PANELS:
            call = partial(figs.fig_timeseries, name, label, runs, conds, scale)
            jobs.append((fdir / f"timeseries-{name}", call, key))
    if not measured.empty:
        key = _key(measured[["sha256", "subject", "condition"]].to_numpy().tolist())
        for stem, measures, ncols in (
            ("boxes-metrics", MEASURES, 3),
            ("boxes-commands", COMMANDS, 2),
        ):
            panels = [
                _in_mm(stats.complete_wide(measured, c, conds), lbl, u) for c, lbl, u in measures
            ]
            jobs.append((fdir / stem, partial(figs.fig_boxes, panels, ncols), key))
    if not tlx.empty:
        key = _key(tlx.to_numpy().tolist(), survey.to_numpy().tolist())
        jobs.append((fdir / "tlx", partial(figs.fig_tlx, tlx, survey, conds), key))
        means = pd.DataFrame(index=conds)
        for k, n, *_ in TLX_ITEMS:
            means[n] = [tlx[tlx["condition"] == c][k].astype(float).mean() for c in conds]
        if not survey.empty:
            for k, n in SURVEY_ITEMS:
                means[n] = [survey[survey["condition"] == c][k].astype(float).mean() for c in conds]
        jobs.append((fdir / "polygon", partial(figs.fig_polygon, means), key))
    return jobs


def _in_mm(wide: pd.DataFrame, label: str, unit: str) -> tuple[pd.DataFrame, str, str]:
    """A figure's panel with lengths in mm (the tables keep the seed's metres)."""
    return (wide * 1000.0, label, "mm") if unit == "m" else (wide, label, unit)


def _render_figures(
    jobs_list: list[tuple[Path, Callable[[], Any], str]],
    cache_dir: Path,
    jobs: int,
    reuse: bool = True,
) -> tuple[int, int, dict[Path, str]]:
    """Draw the figures whose inputs (or drawing code) changed, or every one without ``reuse``;
    (drawn, reused, {stem: why not drawn})."""
    index_path = cache_dir / "figures.json"
    try:
        index: dict[str, str] = json.loads(index_path.read_text())
    except (OSError, ValueError):
        index = {}

    def name(stem: Path) -> str:  # within the reports folder: a moved folder's figures serve
        return stem.relative_to(cache_dir.parent).as_posix()

    todo = [
        (stem, make, key)
        for stem, make, key in jobs_list
        if not reuse
        or index.get(name(stem)) != key
        or not all(stem.with_suffix(e).exists() for e in (".png", ".pdf"))
    ]
    global _FIGURE_JOBS
    _FIGURE_JOBS = [(stem, make) for stem, make, _ in todo]
    if jobs > 1 and len(todo) > 1 and fork_is_safe():
        with get_context("fork").Pool(min(jobs, len(todo))) as pool:
            errors = pool.map(_draw, range(len(todo)), chunksize=1)
    else:
        errors = [_draw(i) for i in range(len(todo))]
    _FIGURE_JOBS = []
    failed = {}
    for (stem, _, key), err in zip(todo, errors, strict=True):
        if err is None:
            index[name(stem)] = key
        else:
            failed[stem] = err
            index.pop(name(stem), None)
    cache_dir.mkdir(parents=True, exist_ok=True)
    _write(index_path, json.dumps(index, indent=0, sort_keys=True))
    return len(todo) - len(failed), len(jobs_list) - len(todo), failed


def _forms_table(frame: pd.DataFrame, items: Any, conds: list[str]) -> str:
    rows = []
    for col, label in items:
        if col not in frame or frame[col].isna().all():
            continue
        cells = [label]
        for c in conds:
            v = frame[frame["condition"] == c][col].astype(float).dropna()
            sd = f" ± {v.std(ddof=1):.1f}" if len(v) > 1 else ""
            cells.append(f"{v.mean():.1f}{sd}" if len(v) else "n/a")
        rows.append(cells)
    ns = [str(frame[frame["condition"] == c]["subject"].nunique()) for c in conds]
    rows.append(["N (subjects)", *ns])
    return _md_table(["item", *conds], rows)


def _orders_table(attempts: pd.DataFrame, conds: list[str]) -> str:
    """Subjects per condition and position in their planned order (a Latin square balances
    them); "" with fewer than two subjects or no positions recorded."""
    known = attempts.dropna(subset=["position"])
    per = known.drop_duplicates(["subject", "condition"])
    if per["subject"].nunique() < 2:
        return ""
    positions = sorted({int(p) for p in per["position"]})
    rows = []
    for c in conds:
        mine = per[per["condition"] == c]["position"].astype(int)
        rows.append([c, *(str(int((mine == p).sum())) for p in positions)])
    return _md_table(["condition", *(f"position {p}" for p in positions)], rows)


def _grasp_note(measured: pd.DataFrame) -> str:
    """Where the table's eL comes from, and the ground truth beside it when the logs have one
    (the simulated lab's ``/sim/truth``)."""
    text = (
        "eL in this table is computed from the pose estimate the controller used (motion "
        "capture, as the experimenter has it on hardware)."
    )
    labs = measured.get("lab", pd.Series(dtype=str)).fillna("").astype(str)
    counts = labs[labs != ""].value_counts().sort_index()
    if len(counts) > 1:  # a study run across a change of the simulated lab
        each = ", ".join(f"{lab} ({n} attempts)" for lab, n in counts.items())
        text += (
            f" The measured attempts ran on {len(counts)} versions of the simulated lab: {each};"
            " the lab changed between them (docs/simulated-lab.md, Profile revisions), so their"
            " errors are not one population."
        )
    elif len(counts) == 1 and " with " in counts.index[0]:  # a rig's own lab ([lab.*] changes)
        text += (
            f" The attempts ran on the simulated lab as the rig changed it: {counts.index[0]}"
            " (docs/protocols.md, the rig)."
        )
    if len(counts) == 1:  # one lab, changed since (one unchanged since ran as it is now)
        found = re.match(r"(\S+) revision (\d+)", counts.index[0])
        if found is not None and (found.group(1), int(found.group(2))) in EARLIER_PROFILES:
            text += (
                f" They ran on revision {found.group(2)} of the simulated lab, an earlier one "
                f"than this version's ({PROFILE_REVISION}; docs/simulated-lab.md, Profile "
                "revisions): a study run now would not draw the same lab."
            )
    true_run = measured.get("eL_true_max_run", pd.Series(dtype=float)).dropna()
    if true_run.empty:
        return text + " These logs hold no ground truth."
    est = measured.loc[true_run.index, "eL_max"].abs()
    over = int((true_run > 0.01).sum())
    return (
        text + " The simulated lab's ground truth (`/sim/truth`): the largest true |eL| of a "
        f"measured attempt is {1000 * true_run.max():.1f} mm over its whole run "
        f"(the estimate's largest in the analysed segments: {1000 * est.max():.1f} mm); "
        f"{over} of {len(true_run)} measured attempts exceed 1 cm at some time. Per attempt: "
        "`eL_true_rms`, `eL_true_max` (segment) and `eL_true_max_run` in `study export`."
    )


def _branch_note(measured: pd.DataFrame) -> str:
    """Whether robot 1 was ever turned around (the tracking control's other branch) in a
    measured attempt: the seed's robots never were."""
    turned = measured.get("turned_around_s", pd.Series(dtype=float)).dropna()
    if turned.empty:
        return ""
    hit = turned[turned > 0.0]
    if hit.empty:
        return " Robot 1 never turned around (more than 90 degrees off the camera robot's)."
    rows = measured.loc[hit.index, ["subject", "condition", "attempt"]].astype(str).to_numpy()
    which = ", ".join(
        f"{subject} {condition} attempt {attempt} ({seconds:.1f} s)"
        for (subject, condition, attempt), seconds in zip(rows, hit.to_numpy(), strict=True)
    )
    return (
        f" Robot 1 turned around (more than 90 degrees from the camera robot's heading: the "
        f"tracking control's other branch, docs/controller.md) in {len(hit)} of {len(turned)} "
        f"measured attempts: {which}."
    )


def _kh_line(measured: pd.DataFrame) -> str:
    """The haptic gain the measured attempts of the H conditions ran with (each log's ``kh``):
    one for everybody, or each subject's (the seed's subjects chose theirs, Section 4.3)."""
    h = measured[measured["haptic"].eq(True) & measured["kh"].notna()]
    if h.empty:
        return ""
    by = {str(s): sorted({float(k) for k in g["kh"]}) for s, g in h.groupby("subject")}
    values = [k for ks in by.values() for k in ks]  # each subject's gains, once each
    if len(set(values)) == 1:
        return f"Haptic gain kh in the H conditions: {values[0]:g} N/m for every subject."
    each = ", ".join(f"{s} {'/'.join(f'{k:g}' for k in ks)}" for s, ks in sorted(by.items()))
    return (
        f"Haptic gain kh in the H conditions (N/m, each subject's): {each}; mean "
        f"{sum(values) / len(values):.1f}, range {min(values):g}-{max(values):g}."
    )


def _demographics_line(subjects: list[str], answers: dict[str, dict[str, str]]) -> str:
    """The demographics form's answers of these subjects, counted per choice in the form's order
    (the seed describes its subjects so: "all aged between 20 and 39"); "" if none filled it."""
    from study.forms import DEMOGRAPHICS

    filled = [answers[s] for s in subjects if s in answers]
    if not filled:
        return ""
    parts = []
    for item in DEMOGRAPHICS:
        given = [a[item.key] for a in filled if item.key in a]
        counts = [f"{o} {given.count(o)}" for o in item.options if given.count(o)]
        counts += [f"{o} {given.count(o)}" for o in sorted(set(given) - set(item.options))]
        if counts:
            parts.append(f"{item.label.lower()} {', '.join(counts)}")
    return (
        f"Participants (the demographics form, {len(filled)} of {len(subjects)} subjects): "
        + "; ".join(parts)
        + "."
    )


def _synthetic_note(a: pd.DataFrame) -> str:
    """Whether the attempts come from synthetic participants: all of them, or which subjects
    when the data mix them with people's (every table pools the two)."""
    synthetic = a["synthetic"].eq(True)
    if not synthetic.any():
        return ""
    if synthetic.all():
        return (
            "**Synthetic data**: every attempt comes from synthetic participants on the "
            "simulated lab."
        )
    who = sorted(set(a.loc[synthetic, "subject"].astype(str)))
    people = sorted(set(a.loc[~synthetic, "subject"].astype(str)))
    return (
        f"**Synthetic data mixed with people's**: {int(synthetic.sum())} of {len(a)} attempts "
        f"come from synthetic participants (subject{'s' if len(who) > 1 else ''} "
        f"{', '.join(who)}), the rest from people ({', '.join(people)}). Every table and test "
        "below pools them; `study exclude` leaves the synthetic ones out of a study of people."
    )


def _versions(subjects: list[str], planned_with: dict[str, tuple[str, str]]) -> tuple[int, str]:
    """How many versions of a protocol's file its subjects were planned with (its name kept, its
    text changed between them), and when more than one, the warning that says which."""
    n, parts = _by_sha(((planned_with[s][1], s) for s in subjects if s in planned_with), "with")
    return n, (
        f"**{n} versions of this protocol's file**: its subjects were planned with files of "
        f"different SHA-256 ({parts}). Their attempts are pooled in every table and test below; "
        "a changed protocol is best saved under another name."
        if n > 1
        else ""
    )


def _courses(measured: pd.DataFrame) -> tuple[int, str]:
    """How many versions of the course file the measured attempts ran on (their logs' SHA-256;
    a protocol's own hash does not cover the course it names), and when more than one, the
    warning that says whose attempts ran on which."""
    shas = measured.get("course_sha256", pd.Series(dtype=str)).fillna("").astype(str)
    n, parts = _by_sha(zip(shas, measured["subject"], strict=True), "on")
    return n, (
        f"**{n} versions of the course's file**: the measured attempts ran on course files of "
        f"different SHA-256 ({parts}). They are pooled in every table and test below; a changed "
        "course is best named by a new protocol."
        if n > 1
        else ""
    )


def _by_sha(pairs: Iterable[tuple[str, str]], word: str) -> tuple[int, str]:
    """How many SHA-256 the (SHA-256, subject) pairs hold (an empty one counts for none), and
    whose is which: ``S01, S03 {word} 0123456789ab; S02 {word} ...``, in order of subject."""
    by: dict[str, list[str]] = {}
    for sha, subject in pairs:
        if sha and subject not in by.setdefault(sha, []):
            by[sha].append(subject)
    listed = sorted(by.items(), key=lambda kv: kv[1])
    return len(by), "; ".join(f"{', '.join(ss)} {word} {sha[:12]}" for sha, ss in listed)


def _declared_analysis(name: str, planned: set[str]) -> tuple[Any, str]:
    """The protocol's declared primary analysis, if the protocol file the sessions ran is here
    (found by name as every command finds it, and with the SHA-256 the plans recorded)."""
    from study.protocol import ProtocolError, load_protocol

    try:
        proto = load_protocol(name)
    except ProtocolError:
        return None, f"the protocol file `{name}` is not here, so its primary analysis is unknown"
    if planned and proto.sha256 not in planned:
        return None, (
            f"the protocol file found for `{name}` is not the one its sessions were planned with "
            "(another SHA-256), so its primary analysis is not taken from it"
        )
    if proto.analysis is None:
        return None, "the protocol declares no primary analysis (`[analysis]`)"
    return proto.analysis, ""


def _verdict(p: float, alpha: float) -> str:
    return "significant" if p < alpha else "not significant"


def _primary_markdown(
    analysis: Any,
    why: str,
    anova2: list[dict[str, Any]],
    oneway: list[dict[str, Any]],
    mixed: list[dict[str, Any]],
) -> list[str]:
    """The primary analysis first, as the protocol declared it; everything after is exploratory."""
    if analysis is None:
        return ["### Primary analysis", "", f"None: {why}. Every test below is exploratory.", ""]
    label = next(lbl for col, lbl, _ in MEASURES if col == analysis.primary)
    test = {
        "anova_2x2": "2 x 2 repeated-measures ANOVA (haptic x visual)",
        "anova_oneway": "one-way repeated-measures ANOVA over the conditions (Greenhouse-Geisser)",
        "mixed_model": "linear mixed model y ~ haptic * visual + (1 | subject)",
    }[analysis.test]
    md = [
        "### Primary analysis",
        "",
        f"Declared in the protocol before the data: outcome **{label}**, test: {test}, "
        f"alpha = {analysis.alpha:g}. Every other test in this report is exploratory.",
        "",
    ]
    rows: list[list[str]] = []
    if analysis.test == "anova_2x2":
        for r in (r for r in anova2 if r["measure"] == label):
            verdict = _verdict(r["p"], analysis.alpha)
            rows.append([r["effect"], f"F({r['df1']:g}, {r['df2']:g}) = {_g(r['F'], 3)}",
                         _p(r["p"]), verdict])  # fmt: skip
    elif analysis.test == "anova_oneway":
        for r in (r for r in oneway if r["measure"] == label):
            verdict = _verdict(r["p_gg"], analysis.alpha)
            rows.append(["conditions", f"F({r['df1']:g}, {r['df2']:g}) = {_g(r['F'], 3)}, "
                         f"ε = {_g(r['gg_epsilon'], 3)}", _p(r["p_gg"]), verdict])  # fmt: skip
    else:
        for r in (r for r in mixed if r["measure"] == label and r["term"] != "Intercept"):
            verdict = _verdict(r["p"], analysis.alpha)
            if not r["converged"]:
                verdict = "the fit did not converge: not interpretable"
            rows.append([r["term"], f"{_g(r['estimate'])} (SE {_g(r['se'])})", _p(r["p"]),
                         verdict])  # fmt: skip
    if rows:
        md += [_md_table(["effect", "statistic", "p", f"at alpha = {analysis.alpha:g}"], rows), ""]
    else:
        md += ["Not computed: not enough complete subjects (see below).", ""]
    return md


def _stats_markdown(
    anova2: list[dict[str, Any]],
    oneway: list[dict[str, Any]],
    nonpar: list[dict[str, Any]],
    pairs: list[dict[str, Any]],
    mixed: list[dict[str, Any]],
    k: int,
) -> list[str]:
    md: list[str] = []
    if anova2:
        md += [
            "Repeated-measures ANOVA, haptic x visual, on the measured attempts "
            "(complete subjects only; two-level factors, so sphericity holds).",
            "",
        ]
        md.append(
            _md_table(
                ["measure", "effect", "N", "F", "df", "p", "partial η²", "generalised η²"],
                [
                    [
                        r["measure"],
                        r["effect"],
                        str(r["n"]),
                        _g(r["F"], 3),
                        f"{r['df1']:g}, {r['df2']:g}",
                        _p(r["p"]),
                        _g(r["partial_eta2"], 3),
                        _g(r["generalized_eta2"], 3),
                    ]
                    for r in anova2
                ],
            )
        )
    if oneway:
        md += [
            f"One-way repeated-measures ANOVA over the {k} conditions, Mauchly's test of "
            "sphericity (n/a with fewer subjects than conditions, where W = 0 whatever the data) "
            "and the Greenhouse-Geisser correction.",
            "",
        ]
        md.append(
            _md_table(
                [
                    "measure",
                    "N",
                    "F",
                    "df",
                    "p",
                    "Mauchly W",
                    "p (Mauchly)",
                    "ε (GG)",
                    "p (GG)",
                    "partial η²",
                ],
                [
                    [
                        r["measure"],
                        str(r["n"]),
                        _g(r["F"], 3),
                        f"{r['df1']:g}, {r['df2']:g}",
                        _p(r["p"]),
                        _g(r["mauchly_W"], 3),
                        _p(r["mauchly_p"]),
                        _g(r["gg_epsilon"], 3),
                        _p(r["p_gg"]),
                        _g(r["partial_eta2"], 3),
                    ]
                    for r in oneway
                ],
            )
        )
    if anova2 and not oneway:
        n = min(r["n"] for r in anova2)
        md += [
            f"One-way ANOVA with Mauchly's test: not computed, it needs at least 3 subjects "
            f"with every condition (N = {n}).",
            "",
        ]
    if mixed:
        md += [
            "Linear mixed model on every attempt that reached line 2 (measured and failed; "
            "T on successful ones only): y ~ haptic * visual + (1 | subject), REML."
            + (
                " **†: the fit did not converge; its estimates and p-values are not "
                "interpretable.**"
                if any(not r["converged"] for r in mixed)
                else ""
            ),
            "",
        ]
        md.append(
            _md_table(
                ["measure", "term", "estimate", "SE", "z", "p", "attempts", "subjects"],
                [
                    [
                        r["measure"],
                        r["term"],
                        _g(r["estimate"]),
                        _g(r["se"]),
                        _g(r["z"], 3),
                        _p(r["p"]) + ("" if r["converged"] else " †"),
                        str(r["n_attempts"]),
                        str(r["n_subjects"]),
                    ]
                    for r in mixed
                ],
            )
        )
    if nonpar:
        md += [
            "Friedman's test over the conditions (chi-squared approximation, tie-corrected) "
            "with Kendall's W, for the forms.",
            "",
        ]
        md.append(
            _md_table(
                ["item", "N", "Q", "df", "p", "Kendall's W", "smallest attainable p"],
                [
                    [
                        r["item"],
                        str(r["n"]),
                        _g(r["Q"], 3),
                        str(r["df"]),
                        _p(r["p"]),
                        _g(r["kendall_W"], 3),
                        _p(r["min_p"]),
                    ]
                    for r in nonpar
                ],
            )
        )
    if pairs:
        m = len({(r["a"], r["b"]) for r in pairs})
        n = max(r["n"] for r in pairs)
        floor = stats.min_holm_wilcoxon_p(n, m)
        md += [
            f"Pairwise Wilcoxon signed-rank tests, Holm-corrected over the {m} pairs; method: "
            f"{pairs[0]['method'].split(' (')[0]} permutation distribution where at most "
            f"{stats.EXACT_MAX_PAIRS} non-zero differences, else the normal approximation.",
            "",
        ]
        if floor > stats.ALPHA:
            md += [
                f"**With N = {_n(n, 'subject')} and {m} Holm-corrected comparisons the "
                f"smallest attainable p is {floor:.3f} > {stats.ALPHA}: no pairwise difference can "
                "reach significance, whatever the data.**",
                "",
            ]
        md.append(
            _md_table(
                [
                    "item",
                    "pair",
                    "N (non-zero)",
                    "W",
                    "p",
                    "p (Holm)",
                    "rank-biserial r",
                    "median diff",
                ],
                [
                    [
                        r["item"],
                        f"{r['a']} vs {r['b']}",
                        f"{r['n']} ({r['n_nonzero']})",
                        _g(r["W"], 3),
                        _p(r["p"]),
                        _p(r["p_holm"]),
                        _g(r["r_rb"], 3),
                        _g(r["median_diff"], 3),
                    ]
                    for r in pairs
                ],
            )
        )
    if not md:
        md += ["Not enough complete subjects for inferential statistics.", ""]
    return md


def export(data: Path, out: Path, reports: Path | None = None, jobs: int = 2) -> int:
    """One tidy row per attempt with every metric, outcome and answer; CSV or Parquet by suffix.
    Returns the number of rows."""
    study = collect(data, (reports / ".cache") if reports is not None else None, jobs)
    rows = study.attempts.drop(columns=["sha256"])
    tlx = study.tlx.drop(columns=["synthetic"]).add_prefix("tlx_")
    tlx = tlx.rename(columns={"tlx_subject": "subject", "tlx_condition": "condition"})
    survey = study.survey.add_prefix("survey_")
    survey = survey.rename(columns={"survey_subject": "subject", "survey_condition": "condition"})
    tidy = rows.merge(tlx, on=["subject", "condition"], how="left").merge(
        survey, on=["subject", "condition"], how="left"
    )
    tidy = tidy.sort_values(["protocol", "subject", "condition", "attempt"], kind="stable")
    if out.suffix == ".parquet":
        replace_whole(out, lambda tmp: tidy.to_parquet(tmp, index=False))
    else:
        replace_whole(out, lambda tmp: tidy.to_csv(tmp, index=False))
    return len(tidy)


def _unmeasured(attempts: pd.DataFrame) -> str:
    """The subjects and conditions with attempts but none measured (an ultimate failure, or a
    session stopped there), with their failed attempts: "S03 in NH/NV (5 failed)"; "" if none."""
    by = attempts.groupby(["subject", "condition"], sort=True)
    rows = by.agg(measured=("measured", "any"), failed=("failed", "sum"))
    rows = rows[~rows["measured"]]
    names = [f"{sid} in {cond}" for sid, cond in rows.index]
    return ", ".join(f"{n} ({int(k)} failed)" for n, k in zip(names, rows["failed"], strict=True))


__all__ = ["ReportResult", "Table", "export", "write_report"]
