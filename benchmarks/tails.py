"""Where the expert's Table 1 maxima come from: the tails of its errors (prints; asserts nothing).

Run: ``.venv/bin/python benchmarks/tails.py [--draws 12] [--traction PART]``. Table 1's MAX
rows over its RMS rows say how heavy each error's tails are in one attempt: the seed's are
3.3-3.7 for |eL|, 4.0-5.3 for |ev| and 2.7-3.5 for |ew|. This draws the performance protocol's
synthetic expert as ``benchmarks/expert_spread.py`` does (the protocol's controller, gains and
fixed haptic gain, the whole run, no practice) and prints per condition and error, as medians
over the draws:

- MAX/RMS, ours and the seed's;
- the same for a Gaussian process with our error's own power spectrum (the error's Fourier
  phases drawn at random: a surrogate; Theiler et al. 1992): where ours is above it, the tails
  come from events (bends, saturations), not from how fast the error varies; where the two agree
  and the seed's is lower, ours varies too fast (more independent excursions in a run);
- the kurtosis (3 for a Gaussian);
- for ev and ew, the share of the error's power in the bands below 0.5 Hz, 0.5-2 Hz, 2-6 Hz and
  above 6 Hz;
- for eL, where its largest sample falls: the largest |eL| of the first 5 s (the start from
  rest) and of the rest of the run, and where in the run (a fraction of it) each draw's is;
- the weave on the first straight (1-12 s): the RMS of the handle's sideways position in
  0.5-1.2 Hz, where the driver and the robots hunt about the straight line without the visual
  cue, and robot 1's relative heading's RMS there (the grasp's error grows with it);
- the grasp error as a product: eL against ``lat sin(a)`` (``lat`` robot 1's offset across the
  camera robot's heading, the centring error; ``a`` the relative heading), the least-squares
  coefficient through 0 and the share of eL's variance it explains; the correlation of
  ``|lat|`` with ``|sin a|``; and the MAX/RMS of that product as it is and with ``sin a``
  shifted by half the run (the same two processes, their timing made independent).

``--traction robot1|robot2|common|differential`` keeps the lab's traction variation on part of
the wheels only (the lab's random numbers as they are, the other wheels' variation set to 0, or
each robot's two wheels given its left wheel's variation, alike or opposite), to see which
wheels' variation makes the grasp error.
"""

from __future__ import annotations

import argparse
import sys
from multiprocessing import get_context
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]
sys.path.insert(0, str(_here.parent))

import numpy as np
from scipy.stats import kurtosis

from benchmarks import expert_setup
from controller.metrics import grasp_distance_error
from study.analysis.fidelity import SEED_TABLE1
from study.protocol import load_protocol
from study.trial import CONDITIONS, run_trial

ERRORS = ("eL", "ev", "ew")
BANDS = ((0.0, 0.5), (0.5, 2.0), (2.0, 6.0), (6.0, np.inf))
START_S = 5.0  # s: the start from rest, for where eL's largest sample falls
STRAIGHT_S = (1.0, 12.0)  # s: the first straight, for the weave
WEAVE_HZ = (0.5, 1.2)
SEED_ROWS = {
    "eL": ("|eL|RMS (m)", "|eL|MAX (m)"),
    "ev": ("|ev|RMS (m/s)", "|ev|MAX (m/s)"),
    "ew": ("|ew|RMS (rad/s)", "|ew|MAX (rad/s)"),
}


def peak_ratio(x: np.ndarray) -> float:
    """Largest |x| over its RMS."""
    return float(np.max(np.abs(x)) / np.sqrt(np.mean(x**2)))


def surrogate(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A Gaussian process with the power spectrum of ``x`` (and its mean): its Fourier
    amplitudes kept, its phases drawn uniformly."""
    spectrum = np.fft.rfft(x - x.mean())
    phases = rng.uniform(0.0, 2.0 * np.pi, spectrum.size)
    phases[0] = 0.0
    if x.size % 2 == 0:
        phases[-1] = 0.0  # the Nyquist term stays real
    drawn: np.ndarray = np.fft.irfft(np.abs(spectrum) * np.exp(1j * phases), n=x.size)
    return np.asarray(drawn + float(x.mean()), dtype=float)


def band_shares(x: np.ndarray, dt: float) -> list[float]:
    """Shares of the power of ``x`` (its mean removed) in :data:`BANDS`."""
    power = np.abs(np.fft.rfft(x - x.mean())) ** 2
    f = np.fft.rfftfreq(x.size, dt)
    total = power[1:].sum()
    return [float(power[(f >= lo) & (f < hi)].sum() / total) for lo, hi in BANDS]


def weave(t: np.ndarray, dt: float, xh: np.ndarray, a: np.ndarray) -> tuple[float, float]:
    """The RMS (m) of ``xh``'s part in :data:`WEAVE_HZ` over :data:`STRAIGHT_S` (samples ``dt``
    apart; Parseval: the square root of twice its one-sided power there, over the samples; a
    sine's amplitude over the square root of 2), and the RMS of ``a`` there."""
    k = (t >= STRAIGHT_S[0]) & (t < STRAIGHT_S[1])
    x = xh[k] - xh[k].mean()
    power = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, dt)
    band = (f >= WEAVE_HZ[0]) & (f < WEAVE_HZ[1])
    return float(np.sqrt(2.0 * power[band].sum()) / x.size), float(np.sqrt(np.mean(a[k] ** 2)))


TRACTION = ("all", "robot1", "robot2", "common", "differential")


def _keep_traction(part: str) -> None:
    """Make the lab's traction variation (``devices.sim.robots.traction``, wheels l1, r1, l2,
    r2) act on ``part`` of the wheels only (:data:`TRACTION`; this process's trials)."""
    import devices.sim.robots as robots

    drawn = robots.traction

    def kept(*args: object, **kwargs: object) -> np.ndarray:
        w = drawn(*args, **kwargs)  # type: ignore[arg-type]
        if part == "robot1":
            w[:, 2:] = 0.0
        elif part == "robot2":
            w[:, :2] = 0.0
        elif part == "common":
            w[:, 1], w[:, 3] = w[:, 0], w[:, 2]
        elif part == "differential":
            w[:, 1], w[:, 3] = -w[:, 0], -w[:, 2]
        return w

    robots.traction = kept


def product(el: np.ndarray, lat: np.ndarray, a: np.ndarray) -> list[float]:
    """eL as ``k lat sin(a)``: ``[eL's RMS, k, R^2, corr(|lat|, |sin a|), MAX/RMS of k lat sin
    a, the same with sin a shifted by half the run]`` (k by least squares through 0;
    ``R^2 = 1 - var(eL - k lat sin a) / var(eL)``)."""
    x = lat * np.sin(a)
    k = float(x @ el / (x @ x))
    r2 = 1.0 - float(np.var(el - k * x) / np.var(el))
    corr = float(np.corrcoef(np.abs(lat), np.abs(np.sin(a)))[0, 1])
    shifted = lat * np.roll(np.sin(a), a.size // 2)
    return [float(np.sqrt(np.mean(el**2))), k, r2, corr, peak_ratio(x), peak_ratio(shifted)]


def _one(job: tuple[int, str, str]) -> tuple[str, dict[str, list[float]]]:
    seed, condition, part = job
    if part != "all":
        _keep_traction(part)
    protocol = load_protocol("performance")
    setup = expert_setup(protocol, seed, condition)
    s = run_trial(setup).signals
    L = protocol.controller.L
    series = {
        "eL": grasp_distance_error(s["x1"], s["y1"], s["x2"], s["y2"], L),
        "ev": s["ev"],
        "ew": s["ew"],
    }
    dt = float(np.median(np.diff(s["t"])))
    rng = np.random.default_rng([seed, 7])
    t = np.asarray(s["t"], dtype=float) - float(s["t"][0])
    el = np.abs(np.asarray(series["eL"], dtype=float))
    start = t < START_S
    out: dict[str, list[float]] = {
        "where": [float(el[start].max()), float(el[~start].max()), t[el.argmax()] / t[-1]]
    }
    a = np.angle(np.exp(1j * (np.asarray(s["phi1"], float) - np.asarray(s["phi2"], float))))
    out["weave"] = list(weave(t, dt, np.asarray(s["xh"], dtype=float), a))
    dx = np.asarray(s["x1"], dtype=float) - np.asarray(s["x2"], dtype=float)
    dy = np.asarray(s["y1"], dtype=float) - np.asarray(s["y2"], dtype=float)
    phi2 = np.asarray(s["phi2"], dtype=float)
    lat = -np.sin(phi2) * dx + np.cos(phi2) * dy
    out["product"] = product(np.asarray(series["eL"], dtype=float), lat, a)
    for name, x in series.items():
        x = np.asarray(x, dtype=float)
        out[name] = [
            peak_ratio(x),
            peak_ratio(surrogate(x, rng)),
            float(kurtosis(x, fisher=False)),
            *band_shares(x, dt),
        ]
    return condition, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=12)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--traction", choices=TRACTION, default="all")
    args = ap.parse_args()
    jobs = [(s, c, args.traction) for s in range(1, args.draws + 1) for c in CONDITIONS]
    with get_context("spawn").Pool(args.jobs) as pool:
        results = pool.map(_one, jobs)
    kept = "" if args.traction == "all" else f", the traction variation on {args.traction} only"
    print(f"performance protocol's expert, {args.draws} draws{kept}, medians (the whole run)")
    print("error  condition   MAX/RMS ours  same spectrum, Gaussian  seed's   kurtosis   power")
    print(f"{'':58s}<0.5 0.5-2 2-6 >6 Hz")
    for name in ERRORS:
        rms_row, max_row = SEED_ROWS[name]
        for k, c in enumerate(CONDITIONS):
            v = np.median(np.array([r[1][name] for r in results if r[0] == c]), axis=0)
            seed_ratio = SEED_TABLE1[max_row][k] / SEED_TABLE1[rms_row][k]
            bands = " ".join(f"{b:4.2f}" for b in v[3:]) if name != "eL" else ""
            print(
                f"{name:5s}  {c:6s}      {v[0]:5.2f}         {v[1]:5.2f}               "
                f"{seed_ratio:5.2f}    {v[2]:5.2f}    {bands}"
            )
    print(f"|eL|'s largest sample: medians of the first {START_S:g} s's and the rest's (mm); where")
    print("in the run each draw's falls (fraction of the run)")
    for c in CONDITIONS:
        w = np.array([r[1]["where"] for r in results if r[0] == c])
        start, rest = 1000 * np.median(w[:, 0]), 1000 * np.median(w[:, 1])
        where = " ".join(f"{f:.2f}" for f in w[:, 2])
        print(f"  {c:6s}  first {start:4.1f}  rest {rest:4.1f}   {where}")
    lo, hi = STRAIGHT_S
    print(f"the weave on the first straight ({lo:g}-{hi:g} s), medians: the RMS of the handle's")
    print(
        f"sideways position in {WEAVE_HZ[0]:g}-{WEAVE_HZ[1]:g} Hz; of robot 1's angle a, all of it"
    )
    for c in CONDITIONS:
        w = np.array([r[1]["weave"] for r in results if r[0] == c])
        band_rms, a_rms = np.median(w, axis=0)
        print(f"  {c:6s}  {1000 * band_rms:4.1f} mm   a RMS {a_rms:.2f} rad")
    print(
        "the grasp error as a product, eL = k lat sin(a), medians: eL's RMS, k, the share of eL's"
    )
    print("variance it explains, corr(|lat|, |sin a|), MAX/RMS of lat sin a, and of it with")
    print("sin a shifted by half the run (independent timing); eL's own MAX/RMS above")
    for c in CONDITIONS:
        rms, k, r2, corr, tail, shifted = np.median(
            np.array([r[1]["product"] for r in results if r[0] == c]), axis=0
        )
        print(
            f"  {c:6s}  eL RMS {1000 * rms:4.2f} mm  k {k:5.2f}  R^2 {r2:.2f}  corr {corr:+.2f}  "
            f"MAX/RMS {tail:.2f}, shifted {shifted:.2f}"
        )


if __name__ == "__main__":
    main()
