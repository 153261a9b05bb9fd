"""The compiled loop's building blocks give the Python loop's results to the bit."""

from __future__ import annotations

import math
import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import ControllerConfig, ControllerState, SymmetricGain, TrackingGains, numeric
from controller.step import controller_step
from study.kernel.jit import hypot_many
from study.kernel.loop import controller_step_compiled as jit_step
from tests.strategies import configurations, master, rates, spd_gains, states


def bits(value: object) -> object:
    """Every float as its 8 bytes (so -0.0 and 0.0 differ), nested tuples kept."""
    if isinstance(value, tuple):
        return tuple(bits(v) for v in value)
    if isinstance(value, float):
        return struct.pack("<d", value)
    return value


any_float = st.floats(allow_nan=True, allow_infinity=True)


@given(st.lists(st.tuples(any_float, any_float), min_size=1, max_size=50))
def test_the_compiled_hypot_is_cpythons_math_hypot(pairs: list[tuple[float, float]]) -> None:
    x = np.array([p[0] for p in pairs])
    y = np.array([p[1] for p in pairs])
    got = hypot_many(x, y).tolist()
    for (a, b), h in zip(pairs, got, strict=True):
        want = math.hypot(a, b)
        assert bits(h) == bits(want) or (math.isnan(h) and math.isnan(want)), (a, b, h, want)


def test_the_compiled_hypot_matches_on_a_million_pairs_across_magnitudes() -> None:
    # the C library's hypot (numba's math.hypot) differs from CPython's on 324 of these
    rng = np.random.default_rng(7)
    n = 1_000_000
    with np.errstate(over="ignore"):  # some products overflow to inf: those are cases too
        x = rng.standard_normal(n) * 10.0 ** rng.uniform(-300, 300, n)
        y = x * 10.0 ** rng.uniform(-20, 20, n)
    want = np.fromiter(map(math.hypot, x.tolist(), y.tolist()), float, n)
    assert np.array_equal(hypot_many(x, y), want)
    assert numeric.hypot(3.0, 4.0) == 5.0


@settings(max_examples=300)
@given(
    configurations,
    rates,
    master,
    master,
    spd_gains(),
    st.booleans(),
    st.floats(0.0, 200.0),
    st.sampled_from([0.0, 0.05]),
    st.sampled_from([1.0, 2.0]),
    st.sampled_from([0.0, 2.0]),
    states,
)
def test_the_compiled_controller_step_is_the_python_one(
    q: tuple[float, float, float, float, float, float],
    rate2: float,
    xh: float,
    yh: float,
    lam: SymmetricGain,
    ff: bool,
    kh: float,
    lag: float,
    centring: float,
    stiffening: float,
    state: ControllerState,
) -> None:
    cfg = ControllerConfig(
        eta1=1.6, eta2=1.2, command_scale=2.5, rate_filter=lag, centring_gain=centring,
        grasp_stiffening=stiffening, grasp_stiffening_length=0.03,
    )  # fmt: skip
    want = controller_step(q, rate2, xh, yh, TrackingGains(lam, ff, kh), cfg, state)
    got = jit_step(
        q, rate2, xh, yh, lam, ff, kh, cfg.L, cfg.dt, cfg.bootstrap_eps, cfg.eta1, cfg.eta2,
        cfg.grasp_gain, cfg.force_limit, cfg.max_turn_rate, cfg.rate_filter, cfg.centring_gain,
        cfg.grasp_stiffening, cfg.grasp_stiffening_length, state,
    )  # fmt: skip
    assert bits(tuple(got)) == bits(tuple(want))
    assert int(got.mode) == int(want.mode)
