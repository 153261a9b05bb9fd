"""Benchmarks: scripts that print measured figures (run each as a script)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def expert_setup(
    protocol: Any, draw: int, condition: str, change: Callable[[Any], Any] | None = None
) -> Any:
    """The setting of ``benchmarks/expert_spread.py``, ``tails.py`` and ``expert_search.py``:
    the performance protocol's synthetic user of draw ``draw`` (its parameters passed through
    ``change`` if given) in ``condition``, with the protocol's controller, gains and fixed
    haptic gain, trial seed ``1000 + draw``, no practice, the whole run (the protocol's limit)."""
    from study.session import _setup

    p = protocol.population.draw(np.random.default_rng([draw, 1, 0]))
    if change is not None:
        p = change(p)
    kh = protocol.haptic_gain or protocol.haptic_default_gain
    return _setup(protocol, condition, 1000 + draw, "lab", p, kh, False, protocol.time_limit_s)
