"""``study report`` and ``study export``: tables checked by hand on constructed logs, the real
command on a small synthetic study, the cache, and bad or missing files."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from study.analysis.collect import collect
from study.analysis.extract import TRUE_METRICS, summarize_log
from study.analysis.tables import make_table, to_csv, to_latex, to_markdown
from study.log import LogError, TrialLog
from study.logformat import SIGNALS
from study.record import trial_metadata
from study.trial import TrialSetup
from tests.study.conftest import DemoStudy, run_study

L = 0.575
CONTROLLER_FIELDS = SIGNALS["/controller"].fields


def _write_log(
    path: Path,
    *,
    subject: str,
    condition: str,
    e: float,
    ev: float,
    d: float,
    end_s: float,
    line2_s: float | None = 1.0,
    degrade: bool = True,
    outcome: str = "success",
    true_e: tuple[float, float] | None = None,
) -> None:
    """A constructed attempt at 500 Hz: before line 2 the errors are 10x larger, after it the
    grasp error is +-e (alternating), ev = ev, ew = 2 ev, ||d|| = d; xh = 0.01, yh = 0.03.
    ``true_e``: a ground truth (/sim/truth, 100 Hz) whose grasp error is the first value before
    line 2 and the second after it."""
    setup = TrialSetup(condition=condition, degrade=degrade)
    meta = trial_metadata(setup, subject=subject, attempt=1, protocol="paper")
    n = round(end_s * 500)
    with TrialLog(path, meta) as log:
        log.event(0, "start", "constructed")
        for k in range(n):
            t_ns = k * 2_000_000
            after = line2_s is None or t_ns * 1e-9 >= line2_s
            scale = 1.0 if after or not degrade else 10.0
            sign = 1.0 if k % 2 == 0 else -1.0
            ctl: dict[str, float] = {f: 0.0 for f in CONTROLLER_FIELDS}
            ctl |= {
                "x1": L + sign * e * scale,
                "ev": ev * scale,
                "ew": 2 * ev * scale,
                "dx": 0.6 * d * scale,
                "dy": 0.8 * d * scale,
                "xh": 0.01,
                "yh": 0.03,
            }
            row = tuple(ctl[f] for f in CONTROLLER_FIELDS)
            log.signal("/controller", t_ns, (*row[:-1], 0))  # mode (uint8) last
            if true_e is not None and t_ns % 10_000_000 == 0:
                e_true = true_e[1] if after else true_e[0]
                log.signal("/sim/truth", t_ns, (L + e_true, 0.0, 0.0, 0.0, 0.0, 0.0))
            if line2_s is not None and k == round(line2_s * 500):
                log.event(t_ns, "line2", "robot 1 crossed line 2")
        log.event(n * 2_000_000, outcome, "constructed end")


def test_the_true_grasp_error_is_summarised_beside_the_estimated_one(tmp_path: Path) -> None:
    path = tmp_path / "truth.mcap"
    _write_log(path, subject="A", condition="H/V", e=0.002, ev=0.01, d=0.005, end_s=3.0,
               true_e=(0.012, -0.003))  # fmt: skip
    m = summarize_log(path).metrics
    e32 = abs(float(np.float32(L - 0.003)) - L)  # robot 1's position as the log holds it
    assert m["eL_true_rms"] == pytest.approx(e32, rel=1e-12)  # the segment: after line 2
    assert m["eL_true_max"] == pytest.approx(e32, rel=1e-12)
    assert m["eL_true_max_run"] == pytest.approx(0.012, rel=1e-4)  # before line 2 too
    assert m["eL_max"] == pytest.approx(0.002, rel=1e-4)  # the estimate's, unchanged
    none = tmp_path / "no-truth.mcap"  # the real rig: no ground truth
    _write_log(none, subject="A", condition="H/V", e=0.002, ev=0.01, d=0.005, end_s=3.0)
    assert all(math.isnan(summarize_log(none).metrics[k]) for k in TRUE_METRICS)


def test_the_grasp_note_says_when_the_attempts_ran_on_different_labs() -> None:
    """A study whose attempts span a revision of the simulated lab says so, with each lab's
    count; one lab (or the real rig's logs, which name none) says nothing of it."""
    from study.analysis.report import _grasp_note

    def note(labs: list[str]) -> str:
        n = len(labs)
        frame = pd.DataFrame({"lab": labs, "eL_max": [0.008] * n, "eL_true_max_run": [0.009] * n})
        return _grasp_note(frame)

    mixed = note(["lab revision 1"] * 3 + ["lab revision 2"] * 5)
    assert (
        "ran on 2 versions of the simulated lab: lab revision 1 (3 attempts), lab revision 2 "
        "(5 attempts)" in mixed
    )
    assert "versions of the simulated lab" not in note(["lab revision 2"] * 8)
    assert "versions of the simulated lab" not in note([""] * 8)
    assert "as the rig changed it" not in note(["lab revision 2"] * 8)
    own = note(["lab revision 2 with robot.traction_std=0.04"] * 8)  # a rig's [lab.robot]
    assert "ran on the simulated lab as the rig changed it: lab revision 2 with robot." in own
    assert "largest true |eL| of a measured attempt is 9.0 mm" in mixed
    # All on one earlier revision (a session begun before an upgrade finishes on it): said.
    from devices.sim.profiles import PROFILE_REVISION

    old = note(["lab revision 1"] * 8)
    assert (
        f"They ran on revision 1 of the simulated lab, an earlier one than this version's "
        f"({PROFILE_REVISION};" in old
    )
    assert "an earlier one than" not in note([f"lab revision {PROFILE_REVISION}"] * 8)
    assert "an earlier one than" not in mixed  # said by the count of each lab instead
    assert "an earlier one than" not in note([""] * 8)
    assert "an earlier one than" not in note(["ideal revision 1"] * 8)  # unchanged since


def test_the_report_says_when_the_attempts_ran_on_versions_of_the_course() -> None:
    """Measured attempts whose logs name course files of different SHA-256 (a course edited
    between subjects, which a protocol's own hash does not see) are said to be pooled, with
    whose ran on which; one course (or logs that name none) says nothing."""
    from study.analysis.report import _courses

    one, two = "a" * 64, "b" * 64
    frame = pd.DataFrame(
        {"subject": ["S01", "S01", "S02", "S03"], "course_sha256": [one, one, two, one]}
    )
    n, text = _courses(frame)
    assert n == 2
    assert text == (
        "**2 versions of the course's file**: the measured attempts ran on course files of "
        f"different SHA-256 (S01, S03 on {one[:12]}; S02 on {two[:12]}). They are pooled in "
        "every table and test below; a changed course is best named by a new protocol."
    )
    assert _courses(frame.assign(course_sha256=one)) == (1, "")
    assert _courses(frame.assign(course_sha256="")) == (0, "")


def test_a_constructed_log_gives_the_hand_computed_metrics(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    _write_log(path, subject="A", condition="H/V", e=0.002, ev=0.01, d=0.005, end_s=3.0)
    s = summarize_log(path)
    assert (s.outcome, s.segment) == ("success", "degraded")
    assert s.time_s == pytest.approx(3.0)
    assert s.line2_s == pytest.approx(1.0)
    m = s.metrics
    assert m["n"] == 1000  # samples from 1 s to 3 s at 500 Hz
    # |eL| = e after line 2, alternating in sign, as the log holds it (float32 positions)
    e_plus, e_minus = float(np.float32(L + 0.002)) - L, float(np.float32(L - 0.002)) - L
    assert m["eL_rms"] == pytest.approx(math.sqrt((e_plus**2 + e_minus**2) / 2), rel=1e-12)
    assert m["eL_max"] == pytest.approx(max(abs(e_plus), abs(e_minus)), rel=1e-12)
    assert m["eL_rms"] == pytest.approx(0.002, rel=1e-4)
    assert m["ev_rms"] == pytest.approx(0.01)
    assert m["ew_max"] == pytest.approx(0.02)
    assert m["d_rms"] == pytest.approx(0.005)
    assert m["d_max"] == pytest.approx(0.005)
    assert m["xh_rms"] == pytest.approx(0.01)
    assert m["yh_rms"] == pytest.approx(0.03)
    # without the degradation (the performance experiment) the whole run counts
    whole = tmp_path / "b.mcap"
    _write_log(
        whole,
        subject="A",
        condition="H/V",
        e=0.002,
        ev=0.01,
        d=0.005,
        end_s=3.0,
        degrade=False,
        line2_s=None,
    )
    w = summarize_log(whole)
    assert w.segment == "whole"
    assert w.metrics["n"] == 1500


def _logged(e: float) -> tuple[float, float]:
    """(RMS, MAX) of |eL| for a constructed log's +-e: the grasp errors the log holds, with
    robot 1's position stored as float32."""
    a, b = float(np.float32(L + e)) - L, float(np.float32(L - e)) - L
    return math.sqrt((a * a + b * b) / 2), max(abs(a), abs(b))


def test_table_two_pools_rms_by_samples_and_averages_the_maxima(tmp_path: Path) -> None:
    rows = []
    spec = {
        ("A", "NH/NV"): (0.001, 2.0),
        ("B", "NH/NV"): (0.004, 4.0),
        ("A", "H/V"): (0.002, 3.0),
        ("B", "H/V"): (0.002, 5.0),
    }
    for (sid, cond), (e, end) in spec.items():
        path = tmp_path / f"{sid}-{cond.replace('/', '-')}.mcap"
        _write_log(path, subject=sid, condition=cond, e=e, ev=e * 5, d=e * 2, end_s=end)
        s = summarize_log(path)
        rows.append({"subject": sid, "condition": cond, "time_s": s.time_s, **s.metrics})
    frame = pd.DataFrame(rows)
    t2 = make_table(frame, 2, ["NH/NV", "H/V"])
    # NH/NV: A has 500 samples at 0.001 (1 s after line 2), B 1500 at 0.004
    (r1, m1), (r4, m4) = _logged(0.001), _logged(0.004)
    pooled = math.sqrt((500 * r1**2 + 1500 * r4**2) / 2000)
    assert t2.value("|eL|RMS (m)", "NH/NV") == pytest.approx(pooled, rel=1e-12)
    assert t2.value("|eL|AVE-MAX (m)", "NH/NV") == pytest.approx((m1 + m4) / 2, rel=1e-12)
    assert t2.value("||d||AVE-MAX (m)", "H/V") == pytest.approx(0.004)
    assert t2.value("TAVG (s)", "NH/NV") == pytest.approx(3.0)
    assert t2.value("TMIN (s)", "H/V") == pytest.approx(3.0)
    assert t2.value("TMAX (s)", "H/V") == pytest.approx(5.0)
    assert t2.value("TSTDV (s)", "NH/NV") == pytest.approx(math.sqrt(2.0))  # n - 1
    assert t2.n == (2, 2)
    t1 = make_table(frame, 1, ["NH/NV", "H/V"])
    assert t1.value("|eL|MAX (m)", "NH/NV") == pytest.approx(m4, rel=1e-12)  # the largest
    assert len(t1.rows) == 8
    assert len(t2.rows) == 12
    # every format carries the same numbers
    md, tex, csv = to_markdown(t2), to_latex(t2), to_csv(t2)
    assert "| \\|eL\\|AVE-MAX (m) | 0.002500 |" in md
    assert r"\toprule" in tex
    assert r"\bottomrule" in tex
    assert "0.002500" in tex
    back = pd.read_csv(__import__("io").StringIO(csv), index_col=0)
    assert back.loc["|eL|RMS (m)", "NH/NV"] == pytest.approx(pooled, rel=1e-12)
    assert back.loc["N (subjects)", "H/V"] == 2


@pytest.mark.parametrize(
    ("damage", "reason"),
    [("truncate", "cut off"), ("garbage", None), ("empty", None)],
)
def test_an_unusable_log_is_an_error_with_its_reason(
    tmp_path: Path, damage: str, reason: str | None
) -> None:
    path = tmp_path / "a.mcap"
    _write_log(path, subject="A", condition="H/V", e=0.002, ev=0.01, d=0.005, end_s=2.0)
    raw = path.read_bytes()
    path.unlink()
    path.write_bytes(
        {"truncate": raw[: len(raw) // 2], "garbage": b"not an mcap file" * 9, "empty": b""}[damage]
    )
    with pytest.raises(LogError, match=reason):
        summarize_log(path)


def test_the_report_through_the_real_command(demo_study: DemoStudy) -> None:
    reports = demo_study.reports
    md = (reports / "report.md").read_text()
    assert "Table 2: human-subject study (paper)" in md
    assert "smallest attainable p" in md
    assert "Greenhouse-Geisser" in md
    assert "eL in this table is computed from the pose estimate" in md
    assert "The simulated lab's ground truth (`/sim/truth`): the largest true |eL|" in md
    assert "versions of the simulated lab" not in md  # every attempt on the current lab
    assert "no pairwise difference can reach significance" in md  # N <= 4, 6 pairs
    assert "**Synthetic data**: every attempt comes from synthetic participants" in md
    # the condition orders, counted from the subjects' plans
    plans = [json.loads(p.read_text()) for p in sorted(demo_study.data.glob("S0*/plan.json"))]
    for cond in ("NH/NV", "H/NV", "NH/V", "H/V"):
        at = [sum(1 for plan in plans if plan["order"].index(cond) == i) for i in range(4)]
        assert f"| {cond} | {' | '.join(map(str, at))} |" in md
    # each subject's haptic gain, as its session recorded the one it chose (haptic.json)
    chosen = {
        p.parent.parent.name: json.loads(p.read_text())["kh"]
        for p in demo_study.data.glob("S0*/H-NV/haptic.json")
    }
    each = ", ".join(f"{s} {k:g}" for s, k in sorted(chosen.items()))
    assert f"Haptic gain kh in the H conditions (N/m, each subject's): {each}; mean " in md
    pdir = reports / "paper"
    for ext in ("md", "tex", "csv"):
        assert (pdir / f"table2.{ext}").stat().st_size > 0
    # Table 2's N and T rows against the session's own records (written as each trial ended)
    table = pd.read_csv(pdir / "table2.csv", index_col=0)
    ns = []
    for cond in ("NH/NV", "H/NV", "NH/V", "H/V"):
        slug = cond.replace("/", "-")
        times = []
        for rec_path in demo_study.data.glob(f"S0*/{slug}/attempt-*.json"):
            rec = json.loads(rec_path.read_text())
            if rec["counts"] == "measured":
                times.append(rec["time_s"])
        ns.append(len(times))
        assert table.loc["N (subjects)", cond] == len(times)
        assert table.loc["TAVG (s)", cond] == pytest.approx(np.mean(times), abs=1e-9)
        assert table.loc["TSTDV (s)", cond] == pytest.approx(np.std(times, ddof=1), abs=1e-9)
    assert "| N (subjects) | " + " | ".join(map(str, ns)) + " |" in md
    # the performance index: 20 per failure, 100 for an ultimate failure (Section 4.3)
    tlx = pd.read_csv(pdir / "tlx.csv")
    assert len(tlx) > 0
    for row in tlx.to_dict("records"):
        want = 100 if row["ultimate_failure"] else 20 * row["failures"]
        assert row["performance_index"] == want, row
    for name in ("anova_2x2", "anova_oneway", "friedman", "wilcoxon_holm", "mixed_model"):
        frame = pd.read_csv(pdir / "stats" / f"{name}.csv")
        assert len(frame) > 0
    fried = pd.read_csv(pdir / "stats" / "friedman.csv")
    assert set(fried["n"]) == {4}  # every subject filled every form
    figures = sorted(p.name for p in (pdir / "figures").iterdir())
    for stem in (
        "trajectories",
        "timeseries-eL",
        "timeseries-yh",
        "boxes-metrics",
        "tlx",
        "polygon",
    ):
        assert f"{stem}.png" in figures
        assert f"{stem}.pdf" in figures
        assert (pdir / "figures" / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (pdir / "figures" / f"{stem}.pdf").read_bytes()[:5] == b"%PDF-"


def test_the_report_leads_with_the_declared_primary_analysis_and_embeds_its_figures(
    demo_study: DemoStudy,
) -> None:
    import re

    reports = demo_study.reports
    md = (reports / "report.md").read_text()
    section = md[md.index("## Protocol `paper`") :]
    primary, statistics = section.index("### Primary analysis"), section.index("### Statistics")
    assert primary < statistics
    assert "### Statistics (exploratory)" in section
    assert "outcome **||d|| RMS**, test: 2 x 2 repeated-measures ANOVA" in section
    # the primary rows are the ANOVA's own numbers for ||d|| RMS
    anova = pd.read_csv(reports / "paper" / "stats" / "anova_2x2.csv")
    for rec in anova[anova["measure"] == "||d|| RMS"].to_dict("records"):
        verdict = "significant" if float(rec["p"]) < 0.05 else "not significant"
        effect = re.escape(str(rec["effect"]))
        pattern = rf"\| {effect} \| F\(1, \d+\) = [^|]+\| [^|]+ \| {verdict} \|"
        row = re.search(pattern, section[primary:statistics])
        assert row is not None, effect
    # every figure is embedded, with a relative link that resolves from report.md
    links = re.findall(r"!\[[^\]]+\]\(([^)]+\.png)\)", md)
    assert len(links) >= 10
    for link in links:
        assert not link.startswith("/")
        assert (reports / link).is_file(), link
    assert "error bars +-1 SD" in md  # each figure's caption says what it shows
    # the eL figure plots the signed error from the pose estimate (extract.py's series), not |eL|
    assert "eL (the robots' distance less L, signed, from the pose estimate)" in md


def test_a_mixed_model_that_did_not_converge_is_marked_where_its_numbers_stand() -> None:
    from study.analysis.report import _stats_markdown

    row = {"measure": "|eL| RMS", "n_attempts": 30, "n_subjects": 7, "term": "haptic",
           "estimate": 0.001, "se": 0.0005, "z": 2.0, "p": 0.045}  # fmt: skip
    md = "\n".join(_stats_markdown([], [], [], [], [{**row, "converged": False}], 4))
    assert "| 0.045 † |" in md
    assert "†: the fit did not converge" in md
    ok = "\n".join(_stats_markdown([], [], [], [], [{**row, "converged": True}], 4))
    assert "†" not in ok


def test_no_primary_analysis_without_the_protocol_that_ran(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from study.analysis.report import _declared_analysis
    from study.protocol import load_protocol

    monkeypatch.chdir(tmp_path)
    paper = load_protocol("paper")
    assert _declared_analysis("paper", {paper.sha256})[0] == paper.analysis
    none, why = _declared_analysis("paper", {"0" * 64})
    assert none is None
    assert "not the one its sessions were planned with" in why
    assert _declared_analysis("performance", set()) == (
        None,
        "the protocol declares no primary analysis (`[analysis]`)",
    )
    assert "is not here" in _declared_analysis("lost-protocol", set())[1]


def _measured_runs(demo_study: DemoStudy) -> tuple[Any, dict[str, dict[str, Any]]]:
    """The demo study collected, and its measured attempts' summaries by subject and condition."""
    study = collect(demo_study.data, None, 1)
    measured = study.attempts[study.attempts["measured"]]
    runs: dict[str, dict[str, Any]] = {}
    for r in measured.itertuples():
        runs.setdefault(str(r.subject), {})[str(r.condition)] = study.summaries[str(r.sha256)]
    return study, runs


def test_time_series_share_one_y_scale_across_conditions_in_mm(demo_study: DemoStudy) -> None:
    from study.analysis import figures

    _, runs = _measured_runs(demo_study)
    conds = ["NH/NV", "H/NV", "NH/V", "H/V"]
    fig = figures.fig_timeseries("d", "mismatch ||d|| (mm)", runs, conds, 1000.0)
    limits = {ax.get_ylim() for ax in fig.axes}
    assert len(limits) == 1  # one scale: a panel's small values are not blown up
    top = max(float(np.max(s.series["d"])) for by in runs.values() for s in by.values())
    assert limits.pop()[1] >= 1000.0 * top * 0.99  # drawn in mm


def test_no_legend_covers_a_panel_or_its_title(demo_study: DemoStudy) -> None:
    """The trajectories' legend sat over the top right panels' titles (subject, condition, T),
    the forms' over the top panel's bars and dots (which reach 100), the time series' over the
    top panel's traces."""
    import matplotlib.pyplot

    from study.analysis import figures

    study, runs = _measured_runs(demo_study)
    conds = ["NH/NV", "H/NV", "NH/V", "H/V"]
    one_row = dict(list(runs.items())[:1])
    drawn = [
        figures.fig_trajectories(one_row, conds, None),
        figures.fig_trajectories(runs, conds, None),
        figures.fig_tlx(study.tlx, study.survey, conds),
        figures.fig_timeseries("eL", "eL (mm)", runs, conds, 1000.0),
    ]
    for fig in drawn:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
        (legend,) = fig.legends
        box = legend.get_window_extent(renderer)
        assert fig.bbox.x0 - 0.5 <= box.x0  # on the figure
        assert box.x1 <= fig.bbox.x1 + 0.5
        assert box.y1 <= fig.bbox.y1 + 0.5
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent(renderer))
            if ax.get_title():
                assert not box.overlaps(ax.title.get_window_extent(renderer)), ax.get_title()
        suptitle = getattr(fig, "_suptitle", None)  # where matplotlib keeps the artist
        if suptitle is not None:
            assert not box.overlaps(suptitle.get_window_extent(renderer))
        matplotlib.pyplot.close(fig)
    titled = [ax for ax in drawn[1].axes if ax.get_title()]
    assert len(titled) == len(runs) * len(conds)  # every panel kept its title
    # the time series' legend names every subject, even one with no run in the top panel's
    # condition (it named only those that had one)
    (legend,) = drawn[3].legends
    assert [t.get_text() for t in legend.get_texts()] == list(runs)
    partial = {sid: {c: r for c, r in by.items() if c != conds[0]} for sid, by in runs.items()}
    first = next(iter(partial))
    partial[first] = runs[first]  # only the first subject has a run in the top panel's condition
    fig = figures.fig_timeseries("eL", "eL (mm)", partial, conds, 1000.0)
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == list(runs)
    matplotlib.pyplot.close(fig)


def test_the_forms_figure_names_each_item_as_the_forms_do(demo_study: DemoStudy) -> None:
    """The survey's items were labelled by their keys ("satisfaction") beside the TLX's names
    ("Mental Demand"), in the forms figure and the report's table (and the polygon, which takes
    its axes from the same SURVEY_ITEMS)."""
    import matplotlib.pyplot

    from study.analysis import figures
    from study.forms import SURVEY_ITEMS, TLX_ITEMS, TLX_SCORES

    study, _ = _measured_runs(demo_study)
    conds = ["NH/NV", "H/NV", "NH/V", "H/V"]
    fig = figures.fig_tlx(study.tlx, study.survey, conds)
    top, middle, bottom = fig.axes[:3]
    assert [t.get_text() for t in top.get_xticklabels()] == [n for _, n, *_ in TLX_ITEMS]
    scores = [t.get_text() for t in middle.get_xticklabels()]  # the scores the forms gave
    assert "performance index" in scores
    assert scores == [n for _, n in TLX_SCORES if n in scores]
    assert [t.get_text() for t in bottom.get_xticklabels()] == ["Satisfaction", "Helpfulness"]
    matplotlib.pyplot.close(fig)
    report = (demo_study.reports / "report.md").read_text()
    for _, name in SURVEY_ITEMS:
        assert f"| {name} |" in report


def test_the_degradation_line_only_where_the_trial_degraded(demo_study: DemoStudy) -> None:
    # the performance protocol (Section 4.2) crosses line 2 too, but does not degrade
    import dataclasses

    import matplotlib.pyplot

    from study.analysis import figures
    from study.analysis.collect import collect

    study = collect(demo_study.data, None, 1)
    measured = study.attempts[study.attempts["measured"]]
    conds = ["NH/NV", "H/NV", "NH/V", "H/V"]
    for segment, dashed in (("degraded", True), ("whole", False)):
        runs: dict[str, dict[str, object]] = {}
        for r in measured.itertuples():
            summary = dataclasses.replace(study.summaries[str(r.sha256)], segment=segment)
            runs.setdefault(str(r.subject), {})[str(r.condition)] = summary
        fig = figures.fig_timeseries("eL", "eL (mm)", runs, conds, 1000.0)  # type: ignore[arg-type]
        lines = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_linestyle() == "--"]
        assert len(lines) == (len(measured) if dashed else 0)
        assert ("gain degradation starts" in fig.get_suptitle()) == dashed
        matplotlib.pyplot.close(fig)


def test_metrics_from_the_logs_equal_the_sessions_own(demo_study: DemoStudy) -> None:
    study = collect(demo_study.data, None, jobs=1)
    a = study.attempts[study.attempts["measured"]]
    assert len(a) == len(list(demo_study.data.glob("S0*/tlx-*.json"))) - sum(
        json.loads(p.read_text())["ultimate_failure"] for p in demo_study.data.glob("S0*/tlx-*")
    )
    for row in a.itertuples():
        rec = json.loads((demo_study.data / str(row.log)).with_suffix(".json").read_text())
        # computed in the trial's memory from float64 outputs; the log holds them as float32
        # (the poses behind eL are the controller's float32 inputs in both: equal to the bit)
        for key, value in rec["metrics_degraded"].items():
            exact = key.startswith(("eL", "xh", "yh")) or key == "n"
            rel, tol = (1e-12, 1e-15) if exact else (2e-7, 1e-12)
            assert getattr(row, key) == pytest.approx(value, rel=rel, abs=tol), key


def _seconds(stdout: str) -> float:
    """The time the report says it took (its last line ends "; 7.4 s"; the demo's, which says
    after it how close the study comes to the seed, has it last but one)."""
    said = [m for line in stdout.splitlines() if (m := re.search(r"; ([0-9.]+) s$", line))]
    return float(said[-1].group(1))


def test_the_cache_serves_an_unchanged_study_and_notices_a_change(
    demo_study: DemoStudy, tmp_path: Path
) -> None:
    # the demo's own report was the cold one: every log read, none from the cache
    data = demo_study.copy(tmp_path)
    reports = tmp_path / "reports"
    shutil.copytree(demo_study.reports, reports)  # copied: the reports are rewritten below
    n_logs = sum(
        json.loads(p.read_text())["outcome"] != "aborted" for p in data.glob("S0*/*/attempt-*.json")
    )
    assert f"logs: {n_logs} read, 0 from the cache" in demo_study.result.stdout
    first = (reports / "paper" / "table2.csv").read_text()
    # the same inputs in another folder: every summary and figure of before serves, and the
    # report is written again to name its folder; then unchanged, it is the report of before
    moved = run_study("report", "--data", str(data), "--reports", str(reports))
    assert moved.returncode == 0, moved.stderr
    assert f"logs: 0 read, {n_logs} from the cache; figures: 0 drawn" in moved.stdout
    assert f"Data: `{data}`" in (reports / "report.md").read_text()
    warm = run_study("report", "--data", str(data), "--reports", str(reports))
    assert "unchanged since the last report" in warm.stdout
    assert _seconds(warm.stdout) < _seconds(moved.stdout) < _seconds(demo_study.result.stdout)
    # one form changed and one figure file gone: only the figures drawn from the forms and the
    # missing one are drawn again, the rest are the files of before (the figure cache keys each
    # figure by its inputs)
    figs = reports / "paper" / "figures"
    stamp = {p.name: p.stat().st_mtime_ns for p in figs.glob("*.png")}
    form = next((data / "S01").glob("tlx-*.json"))
    answers = json.loads(form.read_text())
    answers["ratings"]["mental"] = 10 if answers["ratings"]["mental"] == 5 else 5
    answers.pop("raw_score", None)  # recomputed from the ratings
    form.unlink()  # hard-linked to the shared study: replaced, never edited
    form.write_text(json.dumps(answers))
    (figs / "boxes-metrics.png").unlink()
    changed = run_study("report", "--data", str(data), "--reports", str(reports))
    assert changed.returncode == 0, changed.stderr
    assert f"logs: 0 read, {n_logs} from the cache" in changed.stdout
    assert f"figures: 3 drawn, {len(stamp) - 3} unchanged" in changed.stdout
    redrawn = {p.name for p in figs.glob("*.png") if p.stat().st_mtime_ns != stamp.get(p.name)}
    assert redrawn == {"tlx.png", "polygon.png", "boxes-metrics.png"}
    assert (figs / "boxes-metrics.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # exclude a subject: the same logs come from the cache, the tables change (the figures,
    # drawn from the same attempts as the tables, are left out here: the step above drew them)
    ex = run_study(
        "exclude", "S04", "--reason", "did not follow the instructions", "--data", str(data)
    )
    assert ex.returncode == 0, ex.stderr
    again = run_study("report", "--data", str(data), "--reports", str(reports), "--no-figures")
    assert f"logs: 0 read, {n_logs} from the cache" in again.stdout
    md = (reports / "report.md").read_text()
    assert "subject S04 excluded: did not follow the instructions" in md
    ns = [
        sum(
            any(
                json.loads(r.read_text())["counts"] == "measured"
                for r in (data / sid / c.replace("/", "-")).glob("attempt-*.json")
            )
            for sid in ("S01", "S02", "S03")  # S04 excluded
        )
        for c in ("NH/NV", "H/NV", "NH/V", "H/V")
    ]
    assert "| N (subjects) | " + " | ".join(map(str, ns)) + " |" in md
    assert (reports / "paper" / "table2.csv").read_text() != first


def _measured_log(data: Path, subject: str) -> Path:
    for rec in sorted((data / subject).glob("*/attempt-*.json")):
        if json.loads(rec.read_text())["counts"] == "measured":
            return rec.with_suffix(".mcap")
    raise AssertionError(f"{subject} has no measured attempt")


def test_bad_files_are_listed_and_left_out(demo_study: DemoStudy, tmp_path: Path) -> None:
    data = demo_study.copy(tmp_path)
    s1 = _measured_log(data, "S01")
    raw = s1.read_bytes()
    s1.unlink()
    s1.write_bytes(raw[: len(raw) // 3])  # cut off after it was recorded
    s2 = _measured_log(data, "S02")
    rec2 = s2.with_suffix(".json")
    rec = json.loads(rec2.read_text())
    del rec["log_sha256"]  # an older record without the log's hash
    rec2.unlink()
    rec2.write_text(json.dumps(rec))
    raw2 = s2.read_bytes()
    s2.unlink()
    s2.write_bytes(raw2[: len(raw2) // 2])
    tlx = next((data / "S03").glob("tlx-*.json"))
    tlx.unlink()
    (data / "S03" / "survey.json").unlink()
    (data / "S03" / "survey.json").write_text("{not json")
    r = run_study(  # the figures are left out: drawn from what is left, as any report's
        "report", "--data", str(data), "--reports", str(tmp_path / "reports"), "--no-figures"
    )
    assert r.returncode == 0, r.stderr
    assert f"left out {s1.relative_to(data)}: changed since it was recorded (SHA-256)" in r.stdout
    assert f"left out {s2.relative_to(data)}: cut off" in r.stdout
    assert "left out S03/survey.json: not valid JSON" in r.stdout
    md = (tmp_path / "reports" / "report.md").read_text()
    cond = tlx.stem.removeprefix("tlx-").replace("-", "/")
    assert f"missing form: S03: NASA-TLX for {cond}" in md
    table = pd.read_csv(tmp_path / "reports" / "paper" / "table2.csv", index_col=0)
    before = pd.read_csv(demo_study.reports / "paper" / "table2.csv", index_col=0)
    lost = table.loc["N (subjects)"] - before.loc["N (subjects)"]
    assert lost.sum() == -2  # the two damaged measured attempts are left out


def test_a_log_in_the_wrong_place_and_a_damaged_cache_are_handled(
    demo_study: DemoStudy, tmp_path: Path
) -> None:
    data = demo_study.copy(tmp_path)
    s1, s2 = _measured_log(data, "S01"), _measured_log(data, "S02")
    rec_path = s2.with_suffix(".json")
    rec = json.loads(rec_path.read_text())
    del rec["log_sha256"]
    rec_path.unlink()
    rec_path.write_text(json.dumps(rec))
    s2.unlink()
    shutil.copyfile(s1, s2)  # S01's log where S02's should be
    cache = tmp_path / "cache"
    first = collect(data, cache, jobs=1)
    [problem] = first.problems
    assert problem.path == str(s2.relative_to(data))
    assert problem.reason.startswith("belongs to S01 ")
    for npz in (cache / "logs").glob("*.npz"):  # damage every cache entry
        npz.unlink()
        npz.write_bytes(b"garbage")
    again = collect(data, cache, jobs=1)
    assert again.cache_hits == first.cache_misses  # the entries were found ...
    pd.testing.assert_frame_equal(again.attempts, first.attempts)  # ... and recomputed


def test_export_writes_one_tidy_row_per_attempt(demo_study: DemoStudy, tmp_path: Path) -> None:
    n_records = len(list(demo_study.data.glob("S0*/*/attempt-*.json")))
    for ext, read in ((".csv", pd.read_csv), (".parquet", pd.read_parquet)):
        out = tmp_path / f"attempts{ext}"
        r = run_study("export", "--out", str(out), "--data", str(demo_study.data))
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == f"{out}: {n_records} attempts"
        frame = read(out)
        assert len(frame) == n_records
        for col in (
            "subject",
            "condition",
            "outcome",
            "eL_rms",
            "d_max",
            "time_s",
            "tlx_mental",
            "tlx_performance_index",
            "survey_satisfaction",
        ):
            assert col in frame.columns
        one = frame[(frame["subject"] == "S02") & frame["measured"].astype(bool)].iloc[0]
        tlx = json.loads(
            (demo_study.data / "S02" / f"tlx-{one['condition'].replace('/', '-')}.json").read_text()
        )
        assert one["tlx_mental"] == tlx["ratings"]["mental"]
        from devices.sim.profiles import PROFILE_REVISION

        usable = frame[frame["usable"].astype(bool)]
        assert set(usable["lab"]) == {f"lab revision {PROFILE_REVISION}"}  # from each log
        from study.protocol import load_protocol

        course = load_protocol("paper").course.sha256
        assert set(usable["course_sha256"]) == {course}  # each log's course
        for sid, sha in frame.groupby("subject")["protocol_sha256"]:  # the plan's protocol file
            plan = json.loads((demo_study.data / str(sid) / "plan.json").read_text())
            assert set(sha) == {plan["protocol_sha256"]}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("report", "--data", "/nonexistent/x"), "no such data folder"),
        (("export", "--out", "x.txt"), "must end in .csv or .parquet"),
        (("exclude", "NOPE", "--reason", "r", "--data", "/nonexistent/x"), "not registered"),
        (("exclude", "S01", "--reason", "  "), ""),
    ],
)
def test_bad_report_input_is_one_line_and_a_non_zero_exit(
    args: tuple[str, ...], message: str, tmp_path: Path
) -> None:
    r = run_study(*args)
    assert r.returncode != 0
    assert message in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr


def test_an_exclusion_needs_a_reason_and_stands(demo_study: DemoStudy, tmp_path: Path) -> None:
    shared = (demo_study.data / "S01" / "manifest.jsonl").read_bytes()
    data = demo_study.copy(tmp_path)
    empty = run_study("exclude", "S01", "--reason", " ", "--data", str(data))
    assert empty.returncode == 1
    assert "needs a reason" in empty.stderr
    assert not (data / "S01" / "exclusion.json").exists()
    ok = run_study("exclude", "S01", "--reason", "equipment fault", "--data", str(data))
    assert ok.returncode == 0
    twice = run_study("exclude", "S01", "--reason", "other", "--data", str(data))
    assert twice.returncode == 1
    assert "already excluded (equipment fault)" in twice.stderr
    rec = json.loads((data / "S01" / "exclusion.json").read_text())
    assert rec["reason"] == "equipment fault"
    assert "exclusion.json" in (data / "S01" / "manifest.jsonl").read_text()
    # the copy's manifest is its own: the shared study (and every other test's copy) lists no
    # exclusion it does not have (a hard-linked manifest took the line along once)
    assert (demo_study.data / "S01" / "manifest.jsonl").read_bytes() == shared
    shutil.rmtree(data)


def test_the_performance_protocol_gives_table_one_over_the_whole_run(tmp_path: Path) -> None:
    data, reports = tmp_path / "data", tmp_path / "reports"
    r = run_study(
        "demo",
        "--protocol",
        "performance",
        "--subjects",
        "1",
        "--data",
        str(data),
        "--reports",
        str(reports),
    )
    assert r.returncode == 0, r.stderr
    assert "performance: Table 1 (NH/NV N=1, H/NV N=1, NH/V N=1, H/V N=1)" in r.stdout
    md = (reports / "report.md").read_text()
    assert "Metrics over the whole run (Section 4.2)" in md
    assert "Haptic gain kh in the H conditions: 52 N/m for every subject." in md  # fixed (4.2)
    table = pd.read_csv(reports / "performance" / "table1.csv", index_col=0)
    assert list(table.index) == [
        "|eL|RMS (m)",
        "|eL|MAX (m)",
        "|ev|RMS (m/s)",
        "|ev|MAX (m/s)",
        "|ew|RMS (rad/s)",
        "|ew|MAX (rad/s)",
        "||d||RMS (m)",
        "||d||MAX (m)",
        "N (runs)",
    ]
    study = collect(data, None, jobs=1)
    m = study.attempts[study.attempts["measured"]]
    assert set(m["segment"]) == {"whole"}
    from study.logread import read_log

    for row in m.itertuples():  # one run per condition: the table is that run's whole-run max
        est = read_log(data / str(row.log), ["/controller"]).signal("/controller")
        e_l = np.hypot(est["x1"] - est["x2"], est["y1"] - est["y2"]) - L  # from the raw log
        value = table.loc["|eL|MAX (m)", str(row.condition)]
        assert value == pytest.approx(float(np.max(np.abs(e_l))), rel=1e-12)
    assert not (reports / "performance" / "tlx.csv").exists()  # this protocol has no forms


def test_subjects_planned_with_two_versions_of_a_protocol_are_reported_as_pooled(
    tmp_path: Path,
) -> None:
    """A protocol file edited between two subjects keeps its name: its subjects' attempts are
    pooled in one table, which the report said nothing of."""
    import hashlib

    from protocols import ROOT
    from study.analysis.report import write_report
    from study.protocol import load_protocol
    from study.session import run_session
    from study.subjects import add_subject

    data = tmp_path / "data"
    shutil.copytree(Path(str(ROOT)) / "courses", tmp_path / "courses")
    shutil.copytree(Path(str(ROOT)) / "populations", tmp_path / "populations")
    proto = tmp_path / "performance.toml"
    text = (Path(str(ROOT)) / "performance.toml").read_text()
    shas = []
    for sid, version in (("A", text), ("B", text + "# edited after A\n"), ("C", text)):
        proto.write_text(version)
        shas.append(hashlib.sha256(version.encode()).hexdigest())
        add_subject(data, sid, consent_given=True, form_version="v1")
        run_session(data, sid, load_protocol(str(proto)))
    result = write_report(data, tmp_path / "reports", jobs=1, figures=False)
    assert "performance: 2 versions of this protocol's file, pooled" in result.lines
    md = (tmp_path / "reports" / "report.md").read_text()
    assert (
        f"**2 versions of this protocol's file**: its subjects were planned with files of "
        f"different SHA-256 (A, C with {shas[0][:12]}; B with {shas[1][:12]})."
    ) in md
    # one version for every subject: no such note
    shutil.rmtree(data / "B")
    again = write_report(data, tmp_path / "again", jobs=1, figures=False)
    assert "versions of this protocol" not in (tmp_path / "again" / "report.md").read_text()
    assert not any("versions" in line for line in again.lines)


def test_the_report_counts_the_demographics_answers_of_each_protocols_subjects(
    tmp_path: Path,
) -> None:
    from study.analysis.report import write_report
    from study.forms import DECLINED
    from study.protocol import load_protocol
    from study.session import run_session
    from study.subjects import add_subject, exclude_subject

    data = tmp_path / "data"
    answers = {
        "A": {
            "age_band": "20-29",
            "handedness": "right",
            "games": "weekly",
            "teleoperation": "never",
        },
        "B": {
            "age_band": "30-39",
            "handedness": "right",
            "games": DECLINED,
            "teleoperation": "never",
        },
        "C": None,  # registered without the form
        "D": {
            "age_band": "20-29",
            "handedness": "left",
            "games": "never",
            "teleoperation": "often",
        },
    }
    performance = load_protocol("performance")
    for sid, given in answers.items():
        add_subject(data, sid, consent_given=True, form_version="v1", demographics=given)
        run_session(data, sid, performance)
    exclude_subject(data, "D", "pilot")
    write_report(data, tmp_path / "reports", jobs=1, figures=False)
    md = (tmp_path / "reports" / "report.md").read_text()
    assert (
        "Participants (the demographics form, 2 of 3 subjects): age 20-29 1, 30-39 1; "
        "handedness right 2; video games weekly 1, prefer not to say 1; teleoperation never 2."
    ) in md  # D is excluded, C filled no form; in the form's order of choices


def test_the_report_says_which_subjects_are_synthetic_when_people_are_there_too() -> None:
    from study.analysis.report import _synthetic_note

    def attempts(*rows: tuple[str, bool]) -> pd.DataFrame:
        return pd.DataFrame({"subject": [r[0] for r in rows], "synthetic": [r[1] for r in rows]})

    assert _synthetic_note(attempts(("P1", False), ("P2", False))) == ""
    assert _synthetic_note(attempts()) == ""
    assert _synthetic_note(attempts(("S01", True), ("S02", True))).startswith(
        "**Synthetic data**: every attempt comes from synthetic participants"
    )
    mixed = _synthetic_note(attempts(("S01", True), ("S01", True), ("P1", False), ("S02", True)))
    assert mixed.startswith("**Synthetic data mixed with people's**: 3 of 4 attempts")
    assert "(subjects S01, S02), the rest from people (P1)" in mixed
    one = _synthetic_note(attempts(("S01", True), ("P1", False), ("P2", False)))
    assert "(subject S01), the rest from people (P1, P2)" in one


def test_a_statistic_that_fails_is_noted_not_fatal() -> None:
    from study.analysis.report import _try

    skipped: list[str] = []
    assert _try(skipped, "one-way ANOVA of T", lambda: 1 / 0) is None
    assert skipped == ["one-way ANOVA of T (ZeroDivisionError: division by zero)"]
    assert _try(skipped, "sum", sum, [1, 2]) == 3
    assert len(skipped) == 1


def test_a_figure_that_fails_is_listed_and_the_rest_is_written(
    demo_study: DemoStudy, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from study.analysis import figures
    from study.analysis.report import write_report

    def broken(*args: object) -> None:
        raise ValueError("no polygon today")

    monkeypatch.setattr(figures, "fig_polygon", broken)
    reports = tmp_path / "reports"
    result = write_report(demo_study.data, reports, jobs=1)
    assert "figure paper/figures/polygon not drawn: ValueError: no polygon today" in result.lines
    assert (reports / "paper" / "figures" / "tlx.png").is_file()
    assert not (reports / "paper" / "figures" / "polygon.png").exists()
    assert "## Figures not drawn" in (reports / "report.md").read_text()


def test_no_cache_draws_every_figure_and_new_analysis_code_remakes_the_report(
    demo_study: DemoStudy, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from study.analysis import report

    # jobs=1: a pool forked from this test process (which may hold other tests' threads) can
    # deadlock; the command forks from a fresh process
    reports = tmp_path / "reports"
    shutil.copytree(demo_study.reports, reports)  # the demo's report, its figures cached
    n = len(list((reports / "paper" / "figures").glob("*.png")))
    assert n > 0
    # nothing changed: the whole report is kept; without the cache every figure is drawn again
    assert (
        "unchanged since the last report"
        in report.write_report(demo_study.data, reports, jobs=1).lines[-1]
    )
    again = report.write_report(demo_study.data, reports, jobs=1, cache=False)
    assert (again.figures_drawn, again.figures_reused) == (n, 0)
    # the same inputs under other analysis code (an upgrade of this package): made again too
    code = report._analysis_code()
    assert len(code) == 64
    assert report._analysis_code() == code  # the same files, the same hash
    monkeypatch.setattr(report, "_analysis_code", lambda: "other code")
    upgraded = report.write_report(demo_study.data, reports, jobs=1)
    assert not any("unchanged since the last report" in line for line in upgraded.lines)
    assert (upgraded.figures_drawn, upgraded.figures_reused) == (n, 0)


def test_a_file_changed_since_its_manifest_is_said_even_when_the_inputs_are_the_same(
    demo_study: DemoStudy, tmp_path: Path
) -> None:
    """The report's cache key covers its inputs (logs, forms, exclusions); a file the manifest
    lists that no table reads (a condition's haptic.json) changed since must still be said, and
    a cached report from before it must not be passed off as this one (it once was, with the
    warning of an earlier state or none)."""
    from study.analysis.report import write_report

    data = demo_study.copy(tmp_path)
    reports = tmp_path / "reports"
    shutil.copytree(demo_study.reports, reports)  # its figures cached
    target = next(data.glob("S01/*/haptic.json"))
    name = f"{target.parent.parent.name}/{target.parent.name}/haptic.json"
    warning = f"manifest: {name}: changed or gone since the manifest listed it"
    original = target.read_bytes()
    first = write_report(data, reports, jobs=1)
    assert not any(line.startswith("manifest:") for line in first.lines)
    again = write_report(data, reports, jobs=1)
    assert "unchanged since the last report" in again.lines[-1]
    target.unlink()  # a hard link to the shared study: replaced, never edited
    target.write_bytes(original.replace(b"}", b', "edited": true}', 1))
    changed = write_report(data, reports, jobs=1)
    assert warning in changed.lines
    assert not any("unchanged since the last report" in line for line in changed.lines)
    assert (
        f"`{name}`: changed or gone since the manifest listed it"
        in (reports / "report.md").read_text()
    )
    target.unlink()
    target.write_bytes(original)  # as listed again: no warning, and not the changed report's
    restored = write_report(data, reports, jobs=1)
    assert warning not in restored.lines
    assert name not in (reports / "report.md").read_text()
    shutil.rmtree(data)


def test_the_code_that_makes_the_report_includes_what_it_draws_from_outside_analysis() -> None:
    # the forms figure's and tables' item names come from study/forms.py, the trajectories'
    # corridor from study/course.py and study/replay.py: a change there remakes the figures too
    from study import course, forms, replay
    from study.analysis import figures, report

    files = report._analysis_files()
    assert len(files) == len(set(files))
    for module in (forms, course, replay, report, figures):
        assert Path(str(module.__file__)) in files
    assert all(f.exists() for f in files)


def test_a_condition_without_a_measured_attempt_is_named_with_its_failures() -> None:
    from study.analysis.report import _unmeasured

    rows = [  # S03 failed NH/NV five times (an ultimate failure); S01 succeeded at the second
        *[("S03", "NH/NV", "timeout", True, False)] * 4,
        ("S03", "NH/NV", "collision", True, False),
        ("S03", "H/V", "success", False, True),
        ("S01", "NH/NV", "timeout", True, False),
        ("S01", "NH/NV", "success", False, True),
        ("S02", "H/NV", "aborted", False, False),  # a session stopped there: nothing failed
    ]
    a = pd.DataFrame(rows, columns=["subject", "condition", "outcome", "failed", "measured"])
    assert _unmeasured(a) == "S02 in H/NV (0 failed), S03 in NH/NV (5 failed)"
    assert _unmeasured(a[a["subject"] == "S01"]) == ""


def test_failures_are_counted_as_each_attempt_record_says(
    demo_study: DemoStudy, tmp_path: Path
) -> None:
    """A record's own ``failed`` (its protocol's ``trial.failure``) decides; a record without it
    (written before records carried it) counts the paper's failures."""
    data = demo_study.copy(tmp_path)
    failed = [
        p for p in sorted(data.glob("S0*/*/attempt-*.json")) if json.loads(p.read_text())["failed"]
    ]
    assert len(failed) >= 2, "the demo's study has too few failed attempts for this test"

    def rewrite(path: Path, value: bool | None) -> None:
        rec = json.loads(path.read_text())
        if value is None:
            del rec["failed"]
        else:
            rec["failed"] = value
        path.unlink()  # a hard link to the fixture's: replace it, never edit it
        path.write_text(json.dumps(rec))

    forgiven, *older = failed
    rewrite(forgiven, False)  # as a protocol that does not count this outcome writes it
    for path in older:
        rewrite(path, None)  # no "failed" at all
    a = collect(data, None, jobs=1).attempts.set_index("log")
    assert not a.loc[str(forgiven.relative_to(data).with_suffix(".mcap")), "failed"]
    for path in older:
        assert a.loc[str(path.relative_to(data).with_suffix(".mcap")), "failed"]
    assert int(a["failed"].sum()) == len(failed) - 1
    r = run_study(
        "report", "--data", str(data), "--reports", str(tmp_path / "reports"), "--no-figures"
    )
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "reports" / "report.md").read_text()
    assert f"failures {len(failed) - 1}," in md


def test_log_summaries_made_by_other_code_are_made_again(
    demo_study: DemoStudy, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The summaries' cache is keyed by the hash of the code that makes them (extract.py and
    what it reads and measures a log with), so new extraction code never serves old summaries;
    the same code serves them all."""
    from study.analysis import collect as c

    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    before = c.code_hash([a, b])
    assert c.code_hash([a, b]) == before
    b.write_text("y = 3\n")
    assert c.code_hash([a, b]) != before  # one file's content
    assert c.code_hash([b, a]) != c.code_hash([a, b])  # which file is which
    assert c.CACHE_VERSION.endswith(c._summary_code())
    cache = tmp_path / "cache"
    cold = c.collect(demo_study.data, cache, jobs=1)
    assert (cold.cache_misses, cold.cache_hits) == (len(cold.summaries), 0)
    warm = c.collect(demo_study.data, cache, jobs=1)
    assert (warm.cache_misses, warm.cache_hits) == (0, len(cold.summaries))
    monkeypatch.setattr(c, "CACHE_VERSION", "0.1.0-othercode")
    upgraded = c.collect(demo_study.data, cache, jobs=1)
    assert (upgraded.cache_misses, upgraded.cache_hits) == (len(cold.summaries), 0)


def test_the_time_robot_1_spent_turned_around_is_counted() -> None:
    """Hand-computed: each sample with robot 1 headed more than 90 degrees off the camera
    robot's (the relative heading wrapped to (-pi, pi]) counts until the next sample."""
    from hypothesis import given
    from hypothesis import strategies as st

    from study.analysis.extract import turned_around_s

    t = np.array([0.0, 1.0, 2.5, 3.0, 4.0])
    a = np.array([0.0, 2.0, -2.0, 2 * np.pi - 0.1, 3.0])  # the last sample counts for nothing
    assert turned_around_s(t, a, np.zeros(5)) == pytest.approx(1.5 + 0.5)
    assert turned_around_s(t[:1], a[:1], a[:1]) == 0.0

    @given(
        st.lists(st.floats(-10.0, 10.0), min_size=2, max_size=30),
        st.integers(-3, 3),
    )
    def properties(phis: list[float], turns: int) -> None:
        phi1 = np.array(phis)
        phi2 = np.linspace(-1.0, 1.0, phi1.size)
        t = np.arange(phi1.size) * 0.002
        s = turned_around_s(t, phi1, phi2)
        assert 0.0 <= s <= t[-1] + 1e-12
        one = 0.0021  # a sample exactly at 90 degrees may round either way
        assert turned_around_s(t, phi2, phi1) == pytest.approx(s, abs=one)  # either robot's view
        assert turned_around_s(t, phi1 + 2 * np.pi * turns, phi2) == pytest.approx(s, abs=one)

    properties()


def test_a_log_summary_and_the_report_say_when_robot_1_turned_around(tmp_path: Path) -> None:
    """A real recorded trial of the performance protocol's expert without its speed seen in the
    view's flow (the driver of before) turns robot 1 around in NH/NV; its summary's
    ``turned_around_s`` is the time the trial's own estimate says, and the note under the table
    names the attempt; with the flow it never turns around."""
    import dataclasses

    from study.analysis.extract import turned_around_s
    from study.analysis.report import _branch_note
    from study.protocol import load_protocol
    from study.record import record_trial
    from study.session import _setup

    protocol = load_protocol("performance")
    drawn = protocol.population.draw(np.random.default_rng([1, 1, 0]))
    seconds = {}
    for correction in (0.0, drawn.speed_correction):
        p = dataclasses.replace(drawn, speed_correction=correction)
        setup = _setup(protocol, "NH/NV", 1001, "lab", p, 52.0, False, 25.0)
        path = tmp_path / f"c{correction}.mcap"
        result = record_trial(setup, path)
        s = result.signals
        want = turned_around_s(s["t"], s["phi1_est"], s["phi2_est"])
        seconds[correction] = summarize_log(path).metrics["turned_around_s"]
        assert seconds[correction] == pytest.approx(want, abs=0.01)
    assert seconds[0.0] > 5.0  # from about 15 s on
    assert seconds[drawn.speed_correction] == 0.0
    frame = pd.DataFrame(
        {"subject": ["A", "B"], "condition": ["NH/NV", "H/V"], "attempt": [2, 1],
         "turned_around_s": [seconds[0.0], 0.0]}
    )  # fmt: skip
    note = _branch_note(frame)
    assert f"in 1 of 2 measured attempts: A NH/NV attempt 2 ({seconds[0.0]:.1f} s)" in note
    assert "never turned around" in _branch_note(frame.iloc[1:])
    assert _branch_note(frame.drop(columns="turned_around_s")) == ""  # logs of before


def test_a_process_with_other_threads_reads_and_draws_without_forking(
    demo_study: DemoStudy, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A fork while another thread holds a lock can leave the child waiting for ever (a test
    runner's or a notebook's threads); with another thread alive, the logs are read and the
    figures drawn in this process, to the same report."""
    import threading

    from study.analysis import collect as c
    from study.analysis import report

    def no_fork(method: str) -> None:
        raise AssertionError(f"forked a {method} pool beside another thread")

    release = threading.Event()
    other = threading.Thread(target=release.wait, daemon=True)
    other.start()
    try:
        assert not c.fork_is_safe()
        monkeypatch.setattr(c, "get_context", no_fork)
        monkeypatch.setattr(report, "get_context", no_fork)
        out = report.write_report(demo_study.data, tmp_path / "reports", jobs=2, cache=False)
    finally:
        release.set()
        other.join()
    assert out.figures_drawn > 0
    assert (tmp_path / "reports" / "paper" / "table2.csv").read_text() == (
        demo_study.reports / "paper" / "table2.csv"
    ).read_text()
