"""The report's figures (PNG and PDF), after the seed's Figures 10-26.

Each ``fig_*`` function takes plain data and returns a matplotlib Figure; ``save`` writes both
formats. Every box plot shows every subject's point and joins each subject's points across the
conditions (paired lines), so a within-subject effect is visible as parallel lines.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from study.analysis.extract import LogSummary
from study.course import Course
from study.forms import SURVEY_ITEMS, TLX_ITEMS, TLX_SCORES
from study.replay import draw_course
from study.store import replace_whole

COLOURS = {"NH/NV": "tab:gray", "H/NV": "tab:red", "NH/V": "tab:blue", "H/V": "tab:purple"}


def save(fig: Figure, stem: Path) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf``; returns both paths."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for ext in ("png", "pdf"):
        path = stem.with_suffix(f".{ext}")
        replace_whole(path, functools.partial(_savefig, fig, ext))
        out.append(path)
    plt.close(fig)
    return out


def _savefig(fig: Figure, ext: str, path: Path) -> None:
    fig.savefig(path, format=ext, dpi=110)


def fig_trajectories(
    runs: Mapping[str, Mapping[str, LogSummary]],
    conditions: Sequence[str],
    course: Course | None,
) -> Figure:
    """Figure 10: both robots' paths, one row per subject and one column per condition, with the
    grasp (the segment between the robots) drawn every 3 s."""
    subjects = list(runs)
    nrow, ncol = max(1, len(subjects)), max(1, len(conditions))
    fig, axes = plt.subplots(
        nrow, ncol, figsize=(2.6 * ncol, 2.8 * nrow), squeeze=False, sharex=True, sharey=True
    )
    for i, sid in enumerate(subjects):
        for j, c in enumerate(conditions):
            ax = axes[i, j]
            ax.tick_params(labelsize=7)
            if course is not None:
                draw_course(ax, course, wall=("0.35", 1.2), obstacle="0.7", line_width=1.5)
            run = runs[sid].get(c)
            if run is None:
                ax.set_title(f"{sid} {c}: no measured run", fontsize=8)
                continue
            s = run.track
            ax.plot(s["x1"], s["y1"], color="tab:blue", lw=0.8, label="robot 1 (fore)")
            ax.plot(s["x2"], s["y2"], color="tab:orange", lw=0.8, label="robot 2 (camera)")
            t = s["t"]
            ks = np.searchsorted(t, np.arange(t[0], t[-1], 3.0)) if t.size else np.arange(0)
            grasp = np.stack(  # one segment per 3 s, drawn as one artist
                [np.column_stack([s["x1"][ks], s["y1"][ks]]),
                 np.column_stack([s["x2"][ks], s["y2"][ks]])], axis=1,
            )  # fmt: skip
            ax.add_collection(
                LineCollection(list(grasp), colors="k", linewidths=1.4, alpha=0.6, capstyle="round")
            )
            ax.set_title(f"{sid} {c}: T = {run.time_s:.1f} s", fontsize=8)
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color="tab:blue", lw=0.8, label="robot 1 (fore)"),
        Line2D([], [], color="tab:orange", lw=0.8, label="robot 2 (camera)"),
        Line2D([], [], color="k", lw=1.4, alpha=0.6, label="grasp, every 3 s"),
    ]
    height = 2.8 * nrow  # inches; 0.45 in above the first row of panels: their titles, and above
    # them the legend
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 1.0), fontsize=7, ncol=3)
    fig.supxlabel("x (m)")
    fig.supylabel("y (m)")
    fig.subplots_adjust(
        left=0.07,
        right=0.99,
        bottom=0.06 / max(1, nrow / 2),
        top=1.0 - 0.45 / height,
        wspace=0.1,
        hspace=0.25,
    )
    return fig


#: The time series of Figures 11-22: (signal, label, factor from the log's unit to the label's).
SERIES_PANELS = (
    ("eL", "grasping distance error eL (mm)", 1000.0),
    ("ev", "tracking error ev (m/s)", 1.0),
    ("ew", "tracking error ew (rad/s)", 1.0),
    ("d", "mismatch ||d|| (mm)", 1000.0),
    ("xh", "turning command xh (mm)", 1000.0),
    ("yh", "forward command yh (mm)", 1000.0),
)


def fig_timeseries(
    key: str,
    label: str,
    runs: Mapping[str, Mapping[str, LogSummary]],
    conditions: Sequence[str],
    scale: float = 1.0,
) -> Figure:
    """Figures 11-22: one signal of every subject against time, one panel per condition (top to
    bottom), with a dashed line in the subject's colour where its gain degradation starts (in a
    trial that degrades: not in the performance protocol's, Section 4.2). Every panel has the
    same y scale, so the conditions compare at a glance; ``scale`` converts the log's unit to
    the label's (m to mm)."""
    from matplotlib.lines import Line2D

    ncol = min(8, max(1, len(runs)))
    rows = -(-max(1, len(runs)) // ncol)
    head = 0.32 + 0.25 * rows  # inches above the panels: the title, then the legend's rows
    height = 2.0 * len(conditions) + 0.3 + head
    fig, axes = plt.subplots(
        len(conditions),
        1,
        figsize=(9, height),
        sharex=True,
        sharey=True,
        squeeze=False,
    )
    colours = plt.get_cmap("tab10")
    degraded = False
    for j, c in enumerate(conditions):
        ax = axes[j, 0]
        for i, (sid, by_cond) in enumerate(runs.items()):
            run = by_cond.get(c)
            if run is None:
                continue
            colour = colours(i % 10)
            ax.plot(run.series["t"], scale * run.series[key], color=colour, lw=0.6, label=sid)
            if run.line2_s is not None and run.segment == "degraded":
                ax.axvline(run.line2_s, color=colour, lw=0.8, ls="--")
                degraded = True
        ax.set_ylabel(c)
        ax.tick_params(labelsize=8)
    note = " (dashed: gain degradation starts)" if degraded else ""
    title = f"{label}, per subject; one y scale for every condition{note}"
    fig.suptitle(title, fontsize=10, y=1.0 - 0.05 / height, va="top")
    # every subject, in its colour, whether or not the top panel's condition has its run
    handles = [Line2D([], [], color=colours(i % 10), lw=0.8) for i in range(len(runs))]
    top = 1.0 - 0.27 / height
    fig.legend(handles, list(runs), ncol=ncol, fontsize=7, loc="upper center",
               bbox_to_anchor=(0.5, top), frameon=False)  # fmt: skip
    axes[-1, 0].set_xlabel("t (s)")
    fig.subplots_adjust(
        left=0.09, right=0.99, bottom=0.4 / height, top=1.0 - head / height, hspace=0.12
    )
    return fig


def _paired_boxes(ax: Any, wide: pd.DataFrame, title: str, ylabel: str) -> None:
    conds = list(wide.columns)
    data = [wide[c].to_numpy(dtype=float) for c in conds]
    ax.boxplot(data, widths=0.5, showfliers=False)
    ax.set_xticks(range(1, len(conds) + 1), conds)
    x = np.arange(1, len(conds) + 1, dtype=float)
    pairs = [np.column_stack([x, row]) for row in wide.to_numpy(dtype=float)]  # one per subject
    ax.add_collection(LineCollection(pairs, colors="0.6", linewidths=0.7, zorder=1))
    for j, c in enumerate(conds):
        ax.scatter(np.full(len(wide), j + 1), wide[c], color=COLOURS.get(c, "k"), s=14, zorder=3)
    ax.set_title(f"{title} (N = {len(wide)})", fontsize=9)
    ax.set_ylabel(ylabel)


def fig_boxes(panels: Sequence[tuple[pd.DataFrame, str, str]], ncols: int = 3) -> Figure:
    """Figures 25/26: one box plot per (subjects x conditions table, title, unit)."""
    n = max(1, len(panels))
    rows = math.ceil(n / ncols)
    fig, axes = plt.subplots(rows, ncols, figsize=(4.2 * ncols, 3.4 * rows), squeeze=False)
    for ax, (wide, title, unit) in zip(axes.flat, panels, strict=False):
        _paired_boxes(ax, wide, title, unit)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    fig.tight_layout()
    return fig


def fig_tlx(tlx: pd.DataFrame, survey: pd.DataFrame, conditions: Sequence[str]) -> Figure:
    """Figure 23: NASA-TLX subscales (top), overall and performance index (middle), survey
    (bottom): mean over subjects with +-1 SD error bars and every subject's answer."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 9.5))
    groups = (
        [(k, name) for k, name, *_ in TLX_ITEMS],
        list(TLX_SCORES),
        list(SURVEY_ITEMS),
    )
    for ax, items, frame in zip(axes, groups, (tlx, tlx, survey), strict=True):
        items = [(k, n) for k, n in items if k in frame and frame[k].notna().any()]
        width = 0.8 / max(1, len(conditions))
        for j, c in enumerate(conditions):
            sub = frame[frame["condition"] == c]
            x = np.arange(len(items)) + (j - (len(conditions) - 1) / 2) * width
            means = [float(sub[k].astype(float).mean()) for k, _ in items]
            sds = [
                float(sub[k].astype(float).std(ddof=1)) if len(sub) > 1 else 0.0 for k, _ in items
            ]
            ax.bar(
                x,
                means,
                width,
                yerr=sds,
                capsize=2,
                color=COLOURS.get(c),
                alpha=0.75,
                label=f"{c} (N = {sub['subject'].nunique()})",
            )
            for i, (k, _) in enumerate(items):
                vals = sub[k].astype(float).to_numpy()
                ax.scatter(np.full(vals.size, x[i]), vals, s=6, color="k", zorder=3)
        ax.set_xticks(np.arange(len(items)), [n for _, n in items])
        ax.set_ylim(0, 105)
        ax.set_ylabel("score (smaller is better)")
    # above the panels, not over the top one's bars, which reach 100
    fig.suptitle("bars: mean over subjects; error bars: ±1 SD; dots: each subject", fontsize=9)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, ncol=4, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, 0.97))
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.965))
    return fig


def fig_polygon(means: pd.DataFrame) -> Figure:
    """Figure 24: polygon (radar) plot of the mean score of each item (rows: conditions,
    columns: items); the smaller the polygon, the better."""
    items = list(means.columns)
    angles = np.linspace(0, 2 * np.pi, len(items), endpoint=False)
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="polar")
    for c, row in means.iterrows():
        v = row.to_numpy(dtype=float)
        ax.plot(
            np.append(angles, angles[0]),
            np.append(v, v[0]),
            color=COLOURS.get(str(c)),
            label=str(c),
        )
        ax.fill(angles, v, color=COLOURS.get(str(c)), alpha=0.08)
    ax.set_xticks(angles, items)
    ax.set_ylim(0, 100)
    ax.legend(loc="upper right", bbox_to_anchor=(1.25, 1.1), fontsize=8)
    fig.tight_layout()
    return fig
