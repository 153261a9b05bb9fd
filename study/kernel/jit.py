"""numba set-up: the compile decorator and the port of CPython's ``math.hypot``."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import numba
import numpy as np
from numba.extending import overload

from controller import numeric

F = TypeVar("F", bound=Callable[..., Any])

#: IEEE arithmetic as written: no fast-math (no reassociation, no fused multiply-add), so the
#: compiled code computes what the Python source computes, operation by operation. Cached on disk
#: next to the sources (numba's __pycache__), so a second process loads it in milliseconds.
_OPTIONS: dict[str, Any] = {"cache": True, "fastmath": False, "error_model": "python"}


def compiled(fn: F) -> F:
    """``fn`` compiled in nopython mode with the options above."""
    return numba.njit(**_OPTIONS)(fn)  # type: ignore[no-any-return]


_SPLIT = 134217729.0  # 2**27 + 1, Veltkamp's splitter for doubles
_DBL_MIN = 2.2250738585072014e-308


@compiled
def _two_product(a: float, b: float) -> tuple[float, float]:
    """``(p, e)`` with ``p = fl(a b)`` and ``p + e = a b`` exactly (Dekker 1971); for the
    magnitudes below 2 that :func:`_vector_norm2` gives it, nothing overflows."""
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@compiled
def _vector_norm2(x: float, y: float) -> float:
    """CPython's ``vector_norm`` (Modules/mathmodule.c) for two values: scaling by a power of
    two, exact squares, compensated sums and one differential correction of the square root.
    The exact products are Dekker's here where CPython uses ``fma``; both are exact, so the
    result is the same."""
    x = abs(x)
    y = abs(y)
    big = x if x > y else y
    if math.isinf(x) or math.isinf(y):
        return math.inf
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if big == 0.0:
        return big
    _, e = math.frexp(big)
    if e < -1023:  # ldexp(1, -e) would overflow: subnormals to normals first
        return _DBL_MIN * _vector_norm2(x / _DBL_MIN, y / _DBL_MIN)
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (x, y):
        hi, lo = _two_product(v * scale, v * scale)
        s = csum + hi  # fast two-sum: |csum| >= |hi|
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _two_product(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return h / scale


@overload(numeric.hypot, jit_options=_OPTIONS)  # type: ignore[arg-type]
def _hypot_overload(x, y):  # type: ignore[no-untyped-def]
    # (no annotations: numba wants the overload's and the implementation's signatures alike)
    def impl(x, y):  # type: ignore[no-untyped-def]
        return _vector_norm2(x, y)

    return impl


def shared(*fns: Callable[..., Any]) -> None:
    """Let compiled code call these plain Python functions (compiling their own source): the
    Python loop keeps calling them as they are."""
    for fn in fns:  # (not cached by themselves: they are cached inside their compiled callers)
        numba.extending.register_jitable(fastmath=False, error_model="python")(fn)


@compiled
def hypot_many(x: Any, y: Any) -> Any:
    """:func:`controller.numeric.hypot` of two float arrays, compiled (for the tests)."""
    out = np.empty(x.size)
    for i in range(x.size):
        out[i] = numeric.hypot(x[i], y[i])
    return out
