"""Why the grasp error has tails, and why a larger grasp gain does not remove them (prints;
asserts nothing).

Run: ``.venv/bin/python benchmarks/grasp_gain.py [drivers]``.

1. The grasp loop's two rates. Along the closed loop of eq 14 the shape error obeys
   ``dh/dt = -J D_c D_c^T J^T K h`` (J = dh/dq, D_c the quotient distribution). With an
   isotropic ``K = k I`` the rates are ``k`` times the eigenvalues of ``M = J D_c D_c^T J^T``:
   printed for relative headings ``a`` from 0 to 1.2 rad. At ``a = 0`` they are ``4k`` along
   the camera robot's heading (the distance) and ``k L^4`` across it (camera centring); as ``a``
   grows the slow direction takes a share of the distance.
2. The grasp error of the performance protocol's expert (several drivers, NH/NV and H/V, whole
   trials) for grasp gains k of 5 to 30, on the ``lab`` profile and on it without the traction
   variation: |eL| RMS, the median of each trial's largest |eL|, the lateral error's RMS and the
   grasp error's RMS above 5 Hz (the distance loop ringing).
3. How the lab's grasp error depends on the relative heading: |eL| RMS and its 99th percentile
   by bins of |a| (k = 10), and the error's kurtosis (3 for a Gaussian).
4. The weight gamma on eq 14's centring (``centring_gain``, 1 as printed) at k = 10 on the lab:
   the centring's rate with the robots on one heading (gamma k L^4) and the same figures as 2.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

import numpy as np
from numpy.typing import NDArray

from controller import ControllerConfig
from controller.decomposition import quotient_distribution, shape_jacobian
from controller.gains import SymmetricGain
from controller.metrics import grasp_distance_error
from devices.sim.profiles import PROFILES
from study.protocol import load_protocol
from study.trial import TrialSetup, run_trial


def rates(a: float, L: float) -> tuple[float, float]:
    """Eigenvalues of ``J D_c D_c^T J^T`` at relative heading ``a`` (per unit of k, 1/s)."""
    q = np.array([L, 0.0, a, 0.0, 0.0, 0.0])  # robot 2 at the origin, heading 0
    J = shape_jacobian(q, L)
    D = quotient_distribution(q, L)
    lo, hi = np.linalg.eigvalsh(J @ D @ D.T @ J.T)
    return float(lo), float(hi)


Array = NDArray[np.float64]


def errors(s: dict[str, Array], L: float) -> tuple[Array, Array, Array]:
    """True grasp distance error, lateral shape error (across robot 2's heading) and ``a``."""
    eL = grasp_distance_error(s["x1"], s["y1"], s["x2"], s["y2"], L)
    hx = s["x1"] - s["x2"] - L * np.cos(s["phi2"])
    hy = s["y1"] - s["y2"] - L * np.sin(s["phi2"])
    lat = -np.sin(s["phi2"]) * hx + np.cos(s["phi2"]) * hy
    a: Array = np.angle(np.exp(1j * (s["phi1"] - s["phi2"])))
    return eL, lat, a


def main() -> None:
    drivers = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    perf = load_protocol("performance")
    L = perf.controller.L
    k0 = perf.controller.grasp_gain.k11
    print(f"1. grasp loop rates per unit of k (L = {L} m); at k = {k0:g}: along, across")
    for angle in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2):
        lo, hi = rates(angle, L)
        print(f"   a = {angle:.1f} rad: {hi:.3f}, {lo:.3f}  ->  {k0 * hi:5.1f}/s, {k0 * lo:4.2f}/s")
    expert = perf.population
    lab = PROFILES["lab"]
    PROFILES["lab without traction"] = dataclasses.replace(
        lab, robot=dataclasses.replace(lab.robot, traction_std=0.0)
    )
    people = [
        expert.learning.practised(expert.draw(np.random.default_rng([9, d, 0])), 6)
        for d in range(drivers)
    ]
    pooled: list[tuple[Array, Array]] = []

    def measure(profile: str, ctrl: ControllerConfig, pool: bool = False) -> str:
        """The figures of 2 over every driver and condition (``pool``: keep eL and a for 3)."""
        rms, top, lats, peaks, outcomes = [], [], [], [], set()
        for d, p in enumerate(people):
            for cond in ("NH/NV", "H/V"):
                setup = TrialSetup(
                    condition=cond, seed=200 + d, participant=d, participant_params=p,
                    profile=profile, controller=ctrl, high_gain=perf.high_gain,
                    low_gain=perf.low_gain, degrade=False, kh=52.0,
                )  # fmt: skip
                r = run_trial(setup)
                outcomes.add(r.outcome)
                eL, lat, a = errors(r.signals, L)
                if pool:
                    pooled.append((eL, a))
                rms.append(np.sqrt(np.mean(eL**2)))
                top.append(np.max(np.abs(eL)))
                lats.append(np.sqrt(np.mean(lat**2)))
                spectrum = np.fft.rfft(eL)
                f = np.fft.rfftfreq(eL.size, float(np.median(np.diff(r.signals["t"]))))
                fast = np.abs(spectrum[f > 5.0]) ** 2  # Parseval: its share of the RMS
                peaks.append(np.sqrt(2.0 * fast.sum()) / eL.size)
        return (
            f"|eL| RMS {np.mean(rms) * 1e3:5.2f} mm, largest (median) {np.median(top) * 1e3:5.1f}"
            f" mm, lateral RMS {np.mean(lats) * 1e3:5.1f} mm, above 5 Hz "
            f"{np.mean(peaks) * 1e3:4.2f} mm RMS ({', '.join(sorted(outcomes))})"
        )

    print(f"2. the expert, {drivers} drivers x NH/NV and H/V, whole trials")
    for profile in ("lab", "lab without traction"):
        for k in (5.0, 10.0, 15.0, 20.0, 30.0):
            ctrl = dataclasses.replace(perf.controller, grasp_gain=SymmetricGain(k, 0.0, k))
            figures = measure(profile, ctrl, pool=profile == "lab" and k == k0)
            print(f"   {profile:21s} k {k:4.0f}: {figures}")
    eL = np.concatenate([e for e, _ in pooled])
    a = np.abs(np.concatenate([x for _, x in pooled]))
    print(f"3. the lab at k = {k0:g}: |eL| by |a|")
    for lo, hi in ((0.0, 0.2), (0.2, 0.4), (0.4, 0.6), (0.6, 0.8), (0.8, 1.0), (1.0, np.pi)):
        m = (a >= lo) & (a < hi)
        if m.any():
            print(
                f"   |a| {lo:.1f}-{hi:.1f} rad ({m.mean():4.0%} of the time): |eL| RMS "
                f"{np.sqrt(np.mean(eL[m] ** 2)) * 1e3:.2f} mm, 99th percentile "
                f"{np.percentile(np.abs(eL[m]), 99) * 1e3:.1f} mm"
            )
    print(f"   kurtosis of eL: {np.mean(eL**4) / np.mean(eL**2) ** 2:.1f} (Gaussian: 3)")
    print(f"4. the centring weight gamma on the lab at k = {k0:g}")
    for gamma in (1.0, 1.25, 1.5, 2.0):
        ctrl = dataclasses.replace(perf.controller, centring_gain=gamma)
        print(f"   gamma {gamma:4.2f} (centring {gamma * k0 * L**4:.1f}/s): {measure('lab', ctrl)}")


if __name__ == "__main__":
    main()
