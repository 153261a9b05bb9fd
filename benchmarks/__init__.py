"""Benchmarks: scripts that print measured figures (run each as a script)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray


def expert_setup(
    protocol: Any,
    draw: int,
    condition: str,
    change: Callable[[Any], Any] | None = None,
    profile: str = "lab",
) -> Any:
    """The setting of ``benchmarks/expert_spread.py``, ``tails.py`` and ``expert_search.py``:
    the performance protocol's synthetic user of draw ``draw`` (its parameters passed through
    ``change`` if given) in ``condition``, with the protocol's controller, gains and fixed
    haptic gain, trial seed ``1000 + draw``, no practice, the whole run (the protocol's limit),
    on the simulated lab ``profile`` (a profile's name, with a rig's changes if any:
    ``devices.sim.profiles.changed_name``)."""
    from study.session import _setup

    p = protocol.population.draw(np.random.default_rng([draw, 1, 0]))
    if change is not None:
        p = change(p)
    kh = protocol.haptic_gain or protocol.haptic_default_gain
    return _setup(protocol, condition, 1000 + draw, profile, p, kh, False, protocol.time_limit_s)


def table1_ratios(
    results: Iterable[tuple[int, str, Sequence[float]]], draws: Sequence[int]
) -> NDArray[np.float64]:
    """Ours over the seed's Table 1, draws x Table 1's rows x conditions, from ``(draw,
    condition, metrics)`` rows (the metrics in Table 1's row order, as ``TrialMetrics`` is)."""
    from study.analysis.fidelity import SEED_TABLE1
    from study.trial import CONDITIONS

    seed = np.array(list(SEED_TABLE1.values()))
    conditions = list(CONDITIONS)
    out = np.zeros((len(draws), *seed.shape))
    for draw, condition, metrics in results:
        k = conditions.index(condition)
        out[list(draws).index(draw), :, k] = np.array(metrics) / seed[:, k]
    return out


def within(ratios: NDArray[np.float64], tolerance: float = 0.3) -> NDArray[np.bool_]:
    """Which cells of :func:`table1_ratios` are within +-``tolerance`` of the seed's."""
    return np.abs(ratios - 1.0) <= tolerance
