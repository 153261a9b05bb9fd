"""One attempt's log, summarised: how it ended, the Table 1/2 metrics, and thinned signals.

Everything comes from the MCAP file alone: the ``trial`` metadata record (subject, condition,
attempt, protocol, gains, L, the course), the ``/events`` channel (line 2, the end) and the
``/controller`` channel (the poses the controller used, ev, ew, the mismatch d, the master
command; format-1 logs keep the poses in ``/estimate``). The metrics use the estimated poses,
as the experimenter sees them on hardware, where no ground truth exists.

The analysed segment follows the seed: for a protocol that degrades the gains at line 2 (the
study, Section 4.3) it runs from robot 1 crossing line 2 to the end; otherwise (the performance
experiment, Section 4.2) it is the whole run.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.metrics import grasp_distance_error, rms, trial_metrics
from devices.sim.profiles import lab_label, logged_revision, same_as_revision
from study.log import LogError
from study.logread import read_log
from study.store import replace_whole

#: Outcomes an attempt's log can end with (the last of these events is the end).
END_EVENTS = ("success", "collision", "timeout", "abort", "failure")
#: Thinned time series kept for the figures: rate (Hz) and names.
SERIES_HZ = 20
SERIES = ("t", "eL", "ev", "ew", "d", "xh", "yh")
TRACK_HZ = 10
TRACK = ("t", "x1", "y1", "phi1", "x2", "y2", "phi2")
#: The metric columns of an attempt, in table order (m, m/s, rad/s; n = samples).
METRICS = (
    "eL_rms",
    "eL_max",
    "ev_rms",
    "ev_max",
    "ew_rms",
    "ew_max",
    "d_rms",
    "d_max",
    "xh_rms",
    "yh_rms",
    "n",
    "eL_true_rms",
    "eL_true_max",
    "eL_true_max_run",
    "turned_around_s",
)
#: The true grasp error (the simulated lab's ground truth, ``/sim/truth``; nan on the real rig,
#: where none exists): RMS and MAX over the analysed segment, and MAX over the whole run. The
#: tables' eL comes from the pose estimate, as on hardware; these say how far that is from the
#: truth (the estimate follows motion capture, which drops frames).
TRUE_METRICS = ("eL_true_rms", "eL_true_max", "eL_true_max_run")


@dataclass
class LogSummary:
    """What the report needs of one attempt's log."""

    #: subject, condition, attempt, protocol, kh, L, degrade, course_sha256, lab
    meta: dict[str, Any]
    outcome: str
    reason: str
    time_s: float  #: completion time T (s from the start to the end event)
    line2_s: float | None  #: gain degradation start (robot 1 crossed line 2)
    segment: str  #: "degraded" (from line 2 on) or "whole"
    metrics: dict[str, float]
    series: dict[str, NDArray[np.floating[Any]]] = field(default_factory=dict)
    track: dict[str, NDArray[np.floating[Any]]] = field(default_factory=dict)
    course: str = ""  #: the course file's text, from the log

    def to_npz(self, path: Path) -> None:
        """Write the summary as one .npz (arrays plus a JSON header; no pickles)."""
        head = {
            "meta": self.meta,
            "outcome": self.outcome,
            "reason": self.reason,
            "time_s": self.time_s,
            "line2_s": self.line2_s,
            "segment": self.segment,
            "metrics": self.metrics,
            "course": self.course,
        }
        arrays: dict[str, Any] = {"head": np.array(json.dumps(head))}
        arrays |= {f"series.{k}": v for k, v in self.series.items()}
        arrays |= {f"track.{k}": v for k, v in self.track.items()}
        replace_whole(path, lambda tmp: np.savez(tmp, **arrays), suffix=".npz")

    @classmethod
    def from_npz(cls, path: Path) -> LogSummary:
        with np.load(path, allow_pickle=False) as z:
            head = json.loads(str(z["head"]))
            series = {k[7:]: z[k] for k in z.files if k.startswith("series.")}
            track = {k[6:]: z[k] for k in z.files if k.startswith("track.")}
        return cls(
            head["meta"],
            head["outcome"],
            head["reason"],
            head["time_s"],
            head["line2_s"],
            head["segment"],
            head["metrics"],
            series,
            track,
            head["course"],
        )


def segment_metrics(
    eL: NDArray[np.float64],
    ev: NDArray[np.float64],
    ew: NDArray[np.float64],
    d: NDArray[np.float64],
    xh: NDArray[np.float64],
    yh: NDArray[np.float64],
) -> dict[str, float]:
    """The Table 1 metrics (controller.metrics), the RMS command, and the sample count."""
    table = trial_metrics(eL, ev, ew, d)._asdict()
    return {**table, "xh_rms": rms(xh), "yh_rms": rms(yh), "n": float(eL.size)}


def _true_grasp_error(truth: Any, L: float, segment_start_s: float | None) -> dict[str, float]:
    """:data:`TRUE_METRICS` from the ground truth (all nan without one; the segment's nan when
    it is empty, as when line 2 was never reached)."""
    nan = {k: math.nan for k in TRUE_METRICS}
    if truth is None or not len(truth):
        return nan
    e = np.abs(grasp_distance_error(truth["x1"], truth["y1"], truth["x2"], truth["y2"], L))
    out = nan | {"eL_true_max_run": float(np.max(e))}
    if segment_start_s is not None:
        seg = e[truth.t_ns * 1e-9 >= segment_start_s]
        if seg.size:
            out |= {"eL_true_rms": rms(seg), "eL_true_max": float(np.max(seg))}
    return out


def turned_around_s(
    t: NDArray[np.floating[Any]], phi1: NDArray[np.floating[Any]], phi2: NDArray[np.floating[Any]]
) -> float:
    """Seconds of the run with robot 1 turned around: headed more than 90 degrees away from the
    camera robot, the tracking control's other branch (docs/controller.md, eq 14's claim), which
    the seed's robots never were. Each sample counts until the next."""
    if t.size < 2:
        return 0.0
    a = np.abs((phi1 - phi2 + math.pi) % (2.0 * math.pi) - math.pi)
    return float(np.sum(np.diff(t)[a[:-1] > 0.5 * math.pi]))


def _thin(t: NDArray[np.floating[Any]], rate_hz: float) -> NDArray[np.intp]:
    if t.size < 2:
        return np.arange(t.size)
    dt = float(np.median(np.diff(t)))
    step = max(1, round(1.0 / (rate_hz * dt))) if dt > 0 else 1
    return np.arange(0, t.size, step)


def summarize_log(path: Path) -> LogSummary:
    """Summarise one attempt's log; :class:`LogError` (with the reason) for a log that cannot
    be used: unreadable, cut off, without trial metadata, channels or an end."""
    log = read_log(path, ["/estimate", "/controller", "/events", "/sim/truth"])
    if not log.complete:
        raise LogError("cut off (the file was not finished); 'study recover' can salvage it")
    meta = log.metadata.get("trial")
    if meta is None:
        raise LogError("no trial metadata record")
    try:
        L = float(json.loads(meta["controller"])["L"])
        degrade = bool(json.loads(meta["degrade"]))
        info = {
            "subject": meta["subject"],
            "condition": meta["condition"],
            "attempt": int(meta["attempt"]),
            "protocol": meta.get("protocol", ""),
            "protocol_sha256": meta.get("protocol_sha256", ""),
            "kh": float(meta["kh"]),
            "L": L,
            "degrade": degrade,
            "kind": meta.get("kind", ""),
            "course_sha256": meta.get("course_sha256", ""),
            # which simulated lab it ran on (a log from before revisions: revision 1)
            "lab": (
                lab_label(
                    meta.get("profile", ""),
                    same_as_revision(meta.get("profile", ""), logged_revision(meta)),
                )
                if meta.get("kind", "") == "simulation"
                else ""
            ),
        }
    except (KeyError, ValueError, TypeError) as exc:
        raise LogError(f"trial metadata incomplete or invalid: {exc}") from None
    ends = [(t, e, d) for t, e, d in log.events() if e in END_EVENTS]
    if not ends:
        raise LogError("no end event (the trial's outcome is not in the log)")
    end_ns, outcome, reason = ends[-1]
    line2 = [t for t, e, _ in log.events() if e == "line2"]
    est, ctl = log.estimate(), log.signal("/controller")
    n = min(len(est), len(ctl))
    if n == 0:
        raise LogError("no controller samples")
    if not np.array_equal(est.t_ns[:n], ctl.t_ns[:n]):
        raise LogError("the estimate and /controller samples are not aligned")
    t = est.t_ns[:n] * 1e-9
    eL = grasp_distance_error(est["x1"][:n], est["y1"][:n], est["x2"][:n], est["y2"][:n], L)
    ev, ew = ctl["ev"][:n], ctl["ew"][:n]
    d = np.hypot(ctl["dx"][:n], ctl["dy"][:n])
    xh, yh = ctl["xh"][:n], ctl["yh"][:n]
    line2_s = line2[0] * 1e-9 if line2 else None
    if degrade:
        segment = "degraded"
        mask = t >= line2_s if line2_s is not None else np.zeros(n, dtype=bool)
    else:
        segment, mask = "whole", np.ones(n, dtype=bool)
    metrics = segment_metrics(eL[mask], ev[mask], ew[mask], d[mask], xh[mask], yh[mask])
    metrics |= _true_grasp_error(log.signals.get("/sim/truth"), L, line2_s if degrade else 0.0)
    metrics["turned_around_s"] = turned_around_s(t, est["phi1"][:n], est["phi2"][:n])
    k = _thin(t, SERIES_HZ)
    series = dict(zip(SERIES, (t[k], eL[k], ev[k], ew[k], d[k], xh[k], yh[k]), strict=True))
    j = _thin(t, TRACK_HZ)
    track = {"t": t[j]} | {name: est[name][:n][j] for name in TRACK[1:]}
    time_s = end_ns * 1e-9
    if not math.isfinite(time_s):
        raise LogError("end time is not finite")
    return LogSummary(
        info,
        outcome,
        reason,
        time_s,
        line2_s,
        segment,
        metrics,
        series,
        track,
        meta.get("course", ""),
    )
