"""Numerical helpers the control laws share with the compiled trial loop.

:func:`hypot` is :func:`math.hypot`: CPython's correctly rounded algorithm, not the C
library's. The compiled loop (:mod:`study.kernel`) swaps in a port of that same algorithm, so
the laws that call it give the same bits in both.
"""

from __future__ import annotations

import math


def hypot(x: float, y: float) -> float:
    """``math.hypot(x, y)``; compiled code gets a port of CPython's algorithm (same bits)."""
    return math.hypot(x, y)
