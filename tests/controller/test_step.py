"""The semi-autonomous controller step against the literal matrix version and its rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.decomposition import decode
from controller.errors import ControllerConfigError
from controller.gains import SymmetricGain
from controller.grasping import grasping_control
from controller.reference import reference_step
from controller.step import (
    ControllerConfig,
    ControllerState,
    Mode,
    TrackingGains,
    controller_step,
)
from tests.strategies import configurations, master, rates, spd_gains, states

CONFIG = ControllerConfig(max_turn_rate=math.inf)
GAINS = TrackingGains(SymmetricGain(10.0, 0.0, 10.0), True, 52.0)
REST = (0.575, 0.0, 0.0, 0.0, 0.0, 0.0)


@given(
    configurations,
    rates,
    master,
    master,
    spd_gains(),
    st.booleans(),
    st.floats(0.0, 200.0),
    states,
    st.sampled_from(
        [
            CONFIG,
            ControllerConfig(),
            ControllerConfig(force_limit=0.5, L=0.3),
            ControllerConfig(rate_filter=0.05),
            ControllerConfig(rate_filter=1e-4, max_turn_rate=math.inf),
        ]
    ),
)
def test_fast_step_equals_the_matrix_version(
    q: tuple[float, float, float, float, float, float],
    phi2_rate: float,
    xh: float,
    yh: float,
    lam: SymmetricGain,
    ff: bool,
    kh: float,
    state: ControllerState,
    config: ControllerConfig,
) -> None:
    gains = TrackingGains(lam, ff, kh)
    fast = controller_step(q, phi2_rate, xh, yh, gains, config, state)
    ref = reference_step(np.array(q), phi2_rate, xh, yh, gains, config, state)
    assert fast.mode == ref.mode
    pairs = [
        (fast.uL, ref.uL),
        (fast.uC, ref.uC),
        (fast.u, ref.u),
        ((fast.ev, fast.ew), (ref.ev, ref.ew)),
        (fast.d, ref.d),
        (fast.ef, ref.ef),
        (fast.tau_h, ref.tau_h),
        (fast.state[:3], ref.state[:3]),
        (fast.state[4:], ref.state[4:]),
    ]
    for got, want in pairs:
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-9, atol=1e-9)
    assert fast.state.primed


def test_the_rate_filter_is_a_first_order_lag_of_the_command_rate() -> None:
    # A command rising at a constant rate r: the plain differences give r from the second step
    # on; the filter with time constant tau gives r (1 - c^k) after k of them, c = tau/(tau + dt).
    tau, r = 0.05, 0.4  # s, m/s^2
    config = ControllerConfig(rate_filter=tau)
    c = tau / (tau + config.dt)
    state = ControllerState()
    for k in range(200):
        yh = r * k * config.dt / config.eta1  # vd = r t
        out = controller_step(REST, 0.0, 0.0, yh, GAINS, config, state)
        state = out.state
        assert state.vd_rate == pytest.approx(r * (1.0 - c**k), rel=1e-9, abs=1e-12)
        assert state.wd_rate == 0.0
    # with the feedforward off the filter keeps up, so switching it on resumes from r
    off = GAINS._replace(feedforward=False)
    for k in range(200, 400):
        state = controller_step(
            REST, 0.0, 0.0, r * k * config.dt / config.eta1, off, config, state
        ).state
    assert state.vd_rate == pytest.approx(r, rel=1e-6)
    # tau = 0 is the plain difference, bit for bit
    plain = controller_step(
        REST, 0.0, 0.0, 0.02, GAINS, CONFIG, ControllerState(0.2, 0.1, 0.0, True)
    )
    assert plain.state.vd_rate == (CONFIG.eta1 * 0.02 - 0.1) / CONFIG.dt


@pytest.mark.parametrize("bad", [-0.01, math.nan, math.inf])
def test_a_bad_rate_filter_is_refused(bad: float) -> None:
    with pytest.raises(ControllerConfigError, match="rate_filter"):
        ControllerConfig(rate_filter=bad)


def test_bootstrapping_starts_from_rest() -> None:
    out = controller_step(REST, 0.0, 0.0, 0.05, GAINS, CONFIG, ControllerState())
    assert out.mode is Mode.BOOTSTRAPPED
    # At phi1 = phi2 the feasible component of (vd, L wd) is vd = eta1 * yh.
    assert out.uL[0] == CONFIG.eta1 * 0.05
    assert out.u[0] > 0  # both robots drive forward
    assert out.u[2] > 0
    assert out.ev == 0.0  # the bootstrapped speed matches the forward command at once


def test_zero_command_at_rest_stops() -> None:
    q = (0.58, 0.003, 0.2, 0.0, 0.0, 0.1)  # a small grasp error, to see the grasp control act
    out = controller_step(q, 0.0, 0.0, 0.0, GAINS, CONFIG, ControllerState(0.0, 0.0, 0.0, True))
    assert out.mode is Mode.STOPPED
    assert out.uL == (0.0, 0.0)
    assert out.state.u1L == 0.0
    a = q[2] - q[5]
    uC = grasping_control(q, CONFIG.grasp_gain, CONFIG.L)
    np.testing.assert_allclose(
        out.u, decode(0.0, 0.0, *uC, math.cos(a), math.sin(a), CONFIG.L), rtol=1e-12
    )


def test_completely_infeasible_command_stops() -> None:
    # Pure turning at phi1 = phi2: the feasible line is the forward axis, the feasible part is 0.
    out = controller_step(REST, 0.0, 0.05, 0.0, GAINS, CONFIG, ControllerState())
    assert out.mode is Mode.STOPPED
    assert out.uL == (0.0, 0.0)
    assert math.isclose(math.hypot(*out.d), 0.05)  # the whole command is mismatch
    assert np.allclose(out.tau_h, (-52.0 * 0.05, 0.0))


def test_crossing_zero_lands_on_zero_then_bootstraps_backwards() -> None:
    gains = TrackingGains(SymmetricGain(400.0, 0.0, 400.0), False, 0.0)
    state = ControllerState(0.01, -0.2, 0.0, True)
    # Robot moving forward slowly, command straight back: one step would carry u1L below zero.
    out = controller_step(REST, 0.0, 0.0, -0.05, gains, CONFIG, state)
    assert out.mode is Mode.TRACKING
    assert out.state.u1L == 0.0
    nxt = controller_step(REST, 0.0, 0.0, -0.05, gains, CONFIG, out.state)
    assert nxt.mode is Mode.BOOTSTRAPPED
    assert nxt.uL[0] == pytest.approx(-0.2)


def test_feedforward_off_ignores_the_command_rate() -> None:
    state = ControllerState(0.2, 0.0, 0.0, True)
    on = controller_step(REST, 0.0, 0.0, 0.05, GAINS, CONFIG, state)
    off = controller_step(REST, 0.0, 0.0, 0.05, GAINS._replace(feedforward=False), CONFIG, state)
    # The command rose by 0.2 m/s in one 2 ms step: 100 m/s^2 of feedforward on u1L (c = 1).
    assert on.state.u1L - off.state.u1L == pytest.approx(CONFIG.dt * 100.0)
    unprimed = controller_step(REST, 0.0, 0.0, 0.05, GAINS, CONFIG, state._replace(primed=False))
    assert unprimed.state.u1L == off.state.u1L


@pytest.mark.parametrize("a", [0.0, math.pi / 2, -math.pi / 2, math.pi - 1e-9, 1e-300])
@pytest.mark.parametrize("u1L", [0.0, 1e-3, -1e-3, 1.0000001e-3, 5e-324, 0.3])
@pytest.mark.parametrize(
    "command", [(0.0, 0.0), (0.08, 0.0), (0.0, -0.08), (0.08, 0.08), (1e-9, 0.0)]
)
def test_singular_configurations_are_finite(
    a: float, u1L: float, command: tuple[float, float]
) -> None:
    q = (0.575 * math.cos(-a), 0.575 * math.sin(-a), 0.0, 0.0, 0.0, -a)
    for config in (CONFIG, ControllerConfig()):
        out = controller_step(
            q, 0.1, *command, GAINS, config, ControllerState(u1L, 0.1, -0.1, True)
        )
        values = [*out.u, *out.uL, *out.uC, out.ev, out.ew, *out.d, *out.tau_h, *out.state[:3]]
        assert all(math.isfinite(v) for v in values), values


def test_turn_rate_limit() -> None:
    state = ControllerState(0.002, 0.0, 0.0, True)  # slow, and a command far off the feasible line
    free = controller_step(REST, 0.0, 0.08, 0.01, GAINS, CONFIG, state)
    limited = controller_step(
        REST, 0.0, 0.08, 0.01, GAINS, ControllerConfig(max_turn_rate=4.0), state
    )
    assert abs(free.uL[1]) > 100.0
    assert limited.uL[1] == math.copysign(4.0, free.uL[1])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"L": 0.0}, "L: must be a positive"),
        ({"eta1": -1.0}, "eta1: must be a positive"),
        ({"dt": math.nan}, "dt: must be a positive"),
        ({"force_limit": math.inf}, "force_limit: must be a positive"),
        ({"bootstrap_eps": 0.0}, "bootstrap_eps"),
        ({"max_turn_rate": 0.0}, "max_turn_rate"),
        ({"grasp_gain": SymmetricGain(1.0, 2.0, 1.0)}, "grasp_gain: must be symmetric positive"),
    ],
)
def test_config_validation(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ControllerConfigError, match=message):
        ControllerConfig(**kwargs)  # type: ignore[arg-type]
