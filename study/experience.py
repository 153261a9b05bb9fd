"""What a participant lived through in a trial, and a synthetic participant's forms from it.

The seed asks its subjects to rate the NASA-TLX for the degraded segment only (Section 4.3), and
explains the ratings by what that segment was like: a command the robots cannot follow, seen only
through the camera, "may cause more confusion and frustration as the system cannot track the
command without their knowing why" (Section 4.2). A synthetic participant answers its forms from
the same things, measured in its own trial (:func:`experience_of`), never from the condition's
name or whether a cue was on:

- the **mismatch** between its command and what the robots can do (||d|| RMS, m), and the
  **tracking error** of the view it watched (|ew| RMS, rad/s);
- the **force** the device put on its hand (RMS, N) and the force its own hand exerted (RMS, N);
- its **corrections**: steering reversals per minute of the handle's sideways position (McLean and
  Hoffmann 1975; Macdonald and Hoffmann 1980 show the reversal rate rising with workload), counted
  as Markkula and Engstrom (2006) do: low-passed at 0.6 Hz (2nd-order Butterworth, forward and
  backward), a 2 mm gap;
- **time pressure**: the time used over the time limit; its **lapses** of attention; and the
  **failures** of the condition (collisions, time-outs) before its measured attempt.

:func:`synthetic_tlx` and :func:`synthetic_survey` turn them into ratings; docs/simulated-lab.md
gives the functions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: The handle's sideways change (m) that counts as a steering reversal (a gap in the sense of
#: McLean and Hoffmann 1975; 2 mm is a turning-rate step of eta2 x 2 mm).
REVERSAL_GAP = 0.002
#: Low-pass cut-off (Hz) before counting reversals (Markkula and Engstrom 2006).
REVERSAL_CUTOFF_HZ = 0.6
#: The scales that map each experience onto the rating scale (chosen: a value of 1 is a
#: "large" experience, from the seed's Table 2: ||d|| RMS of 4-5 cm, |ew| RMS of 0.06 rad/s).
SCALES = {
    "mismatch_rms": 0.04,  # m
    "tracking_rms": 0.06,  # rad/s
    "felt_force_rms": 2.0,  # N
    "hand_force_rms": 3.0,  # N
    "reversal_rate": 30.0,  # per minute
}


def reversals(x: NDArray[np.float64], gap: float = REVERSAL_GAP) -> int:
    """Reversals of direction of ``x``: a change of direction counts once the signal has come
    back ``gap`` from its last extreme (the hysteresis of McLean and Hoffmann's count)."""
    count, direction = 0, 0
    ref = float(x[0]) if len(x) else 0.0
    for v in np.asarray(x, dtype=float).tolist():
        if direction == 0:
            if abs(v - ref) >= gap:
                direction, ref = (1 if v > ref else -1), v
        elif direction * (v - ref) > 0:
            ref = v  # further the same way: a new extreme
        elif abs(v - ref) >= gap:
            count, direction, ref = count + 1, -direction, v
    return count


def _lowpass(x: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """``x`` low-passed at :data:`REVERSAL_CUTOFF_HZ` without phase lag: block means down to
    about 10 Hz, then a 2nd-order Butterworth (bilinear transform) forward and backward, each
    pass started at rest on its first sample. Too short a signal is returned as it is."""
    if len(x) < 30:
        return x
    rate = (len(t) - 1) / max(float(t[-1] - t[0]), 1e-9)
    every = max(1, int(rate // 10.0))
    k = len(x) // every
    if k < 8:
        return x
    xs = np.asarray(x[: k * every], dtype=float).reshape(k, every).mean(axis=1)
    fs = rate / every
    w = math.tan(math.pi * REVERSAL_CUTOFF_HZ / fs)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * w + w * w)
    b0 = w * w * norm
    b1, b2 = 2.0 * b0, b0
    a1 = 2.0 * (w * w - 1.0) * norm
    a2 = (1.0 - math.sqrt(2.0) * w + w * w) * norm

    def one_pass(v: list[float]) -> list[float]:
        x1 = x2 = y1 = y2 = v[0]
        out = []
        for x0 in v:
            y0 = b0 * x0 + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2
            x2, x1, y2, y1 = x1, x0, y1, y0
            out.append(y0)
        return out

    return np.array(one_pass(one_pass(xs.tolist())[::-1])[::-1])


def experience_of(
    signals: Mapping[str, NDArray[np.float64]],
    since: float,
    time_s: float,
    time_limit: float,
    felt: Mapping[str, float] | None = None,
) -> dict[str, float]:
    """What the trial of ``signals`` (controller-rate, as :class:`study.trial.TrialResult`
    holds them) was like from ``since`` (s: line 2, where the forms' segment starts) on;
    ``felt`` adds what only the participant knows (forces on its hand, lapses)."""
    t = signals["t"]
    seg = t >= since
    if not seg.any():
        seg = np.ones_like(t, dtype=bool)
    d = np.hypot(signals["dx"][seg], signals["dy"][seg])
    ew = signals["ew"][seg]
    xh = _lowpass(signals["xh"][seg], t[seg])
    minutes = max(float(t[seg][-1] - t[seg][0]), 1e-9) / 60.0 if seg.sum() > 1 else math.inf
    out = {
        "mismatch_rms": float(np.sqrt(np.mean(d * d))) if d.size else 0.0,
        "mismatch_max": float(np.max(d)) if d.size else 0.0,
        "tracking_rms": float(np.sqrt(np.mean(ew * ew))) if ew.size else 0.0,
        "reversal_rate": reversals(xh) / minutes if xh.size else 0.0,
        "time_pressure": time_s / time_limit if time_limit > 0 else 0.0,
    }
    out.update(felt or {})
    return out


def _level(exp: Mapping[str, Any], key: str, cap: float = 2.0) -> float:
    """Experience ``key`` on its scale (0: none, 1: large), capped at ``cap``."""
    v = float(exp.get(key, 0.0) or 0.0)
    return min(cap, max(0.0, v / SCALES[key])) if math.isfinite(v) else 0.0


def tlx_from_experience(exp: Mapping[str, Any], failures: int) -> dict[str, float]:
    """The six TLX ratings (0-100, before the participant's own bias and noise) of a segment
    lived as ``exp``, with ``failures`` failed attempts in the condition before it.

    mental      = 20 + 25 mismatch + 15 reversals + 10 lapses + 5 failures
    physical    = 5 + 15 hand force + 10 felt force + 5 reversals
    temporal    = 10 + 45 time pressure + 5 failures
    performance = 10 + 20 mismatch + 15 tracking + 15 failures
    effort      = 15 + 15 hand force + 15 reversals + 15 mismatch + 5 failures
    frustration = 10 + 25 mismatch + 15 tracking + 10 felt force + 10 failures

    where each term is the experience on its scale (:data:`SCALES`, capped at 2) and lapses is
    the number of lapses (capped at 2)."""
    m, e = _level(exp, "mismatch_rms"), _level(exp, "tracking_rms")
    f, h = _level(exp, "felt_force_rms"), _level(exp, "hand_force_rms")
    r = _level(exp, "reversal_rate")
    lapses = min(2.0, float(exp.get("lapses", 0.0) or 0.0))
    p = min(1.5, float(exp.get("time_pressure", 0.0) or 0.0))
    k = float(failures)
    return {
        "mental": 20 + 25 * m + 15 * r + 10 * lapses + 5 * k,
        "physical": 5 + 15 * h + 10 * f + 5 * r,
        "temporal": 10 + 45 * p + 5 * k,
        "performance": 10 + 20 * m + 15 * e + 15 * k,
        "effort": 15 + 15 * h + 15 * r + 15 * m + 5 * k,
        "frustration": 10 + 25 * m + 15 * e + 10 * f + 10 * k,
    }


def to_step(value: float) -> int:
    """A rating on the form's scale: 0-100 in steps of 5."""
    return int(5 * round(min(100.0, max(0.0, value)) / 5))


def synthetic_tlx(
    rng: np.random.Generator, exp: Mapping[str, Any], failures: int, bias: float
) -> dict[str, int]:
    """A synthetic participant's TLX ratings: :func:`tlx_from_experience`, plus its own response
    bias (the same in every condition: people use the scale differently) and noise (sd 5)."""
    base = tlx_from_experience(exp, failures)
    return {k: to_step(v + bias + rng.normal(0.0, 5.0)) for k, v in base.items()}


def synthetic_survey(
    rng: np.random.Generator,
    lived: Mapping[str, tuple[Mapping[str, Any], int]],
    bias: float,
) -> dict[str, dict[str, int]]:
    """A synthetic participant's closing survey (smaller is better) over its conditions,
    ``lived``: condition -> (experience of its measured attempt, failures). Satisfaction grows
    with what went wrong in the condition; helpfulness is judged against the participant's own
    other conditions (a condition where its mismatch and corrections were below its own average
    is rated more helpful):

    satisfaction = 20 + 25 mismatch + 15 tracking + 10 failures
    helpfulness  = 45 + 30 (mismatch - mean mismatch) + 15 (reversals - mean reversals)
                   + 10 failures
    """
    levels = {
        c: (_level(e, "mismatch_rms"), _level(e, "tracking_rms"), _level(e, "reversal_rate"), k)
        for c, (e, k) in lived.items()
    }
    mean_m = float(np.mean([v[0] for v in levels.values()])) if levels else 0.0
    mean_r = float(np.mean([v[2] for v in levels.values()])) if levels else 0.0
    out: dict[str, dict[str, int]] = {}
    for c, (m, e, r, k) in levels.items():
        sat = 20 + 25 * m + 15 * e + 10 * k
        helpful = 45 + 30 * (m - mean_m) + 15 * (r - mean_r) + 10 * k
        out[c] = {
            "satisfaction": to_step(sat + bias + rng.normal(0.0, 5.0)),
            "helpfulness": to_step(helpful + bias + rng.normal(0.0, 5.0)),
        }
    return out


def from_record(rec: Mapping[str, Any]) -> dict[str, float]:
    """The experience an attempt record carries (records of before it did: from their metrics,
    without the forces)."""
    exp = rec.get("experience")
    if isinstance(exp, Mapping):
        return dict(exp)
    m = rec.get("metrics_degraded") or {}
    return {"mismatch_rms": m.get("d_rms", 0.0), "tracking_rms": m.get("ew_rms", 0.0)}


def respondent_bias(rng: np.random.Generator) -> float:
    """A participant's own offset on every rating scale (sd 8 points)."""
    return float(rng.normal(0.0, 8.0))
