"""Hypothesis strategies shared by the tests: configurations, commands and gains."""

from __future__ import annotations

import math

from hypothesis import strategies as st

from controller.gains import SymmetricGain
from controller.step import ControllerState

angles = st.floats(-math.pi, math.pi, allow_nan=False)
positions = st.floats(-10.0, 10.0, allow_nan=False)
lengths = st.floats(0.1, 2.0, allow_nan=False)
speeds = st.floats(-1.0, 1.0, allow_nan=False)
rates = st.floats(-3.0, 3.0, allow_nan=False)
# (no subnormals: eta x 5e-324 underflows to 0, a handle position no device gives)
master = st.floats(-0.1, 0.1, allow_nan=False, allow_subnormal=False)
scalings = st.floats(0.5, 30.0, allow_nan=False)

configurations = st.tuples(positions, positions, angles, positions, positions, angles)
#: the controller's carried state (u1L, previous command, primed, filtered rates)
states = st.builds(ControllerState, speeds, speeds, rates, st.booleans(), rates, rates)


@st.composite
def spd_gains(draw: st.DrawFn, low: float = 0.5, high: float = 50.0) -> SymmetricGain:
    """Random symmetric positive-definite 2x2 gains with eigenvalues in [low, high]."""
    l1 = draw(st.floats(low, high))
    l2 = draw(st.floats(low, high))
    theta = draw(angles)
    c, s = math.cos(theta), math.sin(theta)
    return SymmetricGain(l1 * c * c + l2 * s * s, (l1 - l2) * c * s, l1 * s * s + l2 * c * c)
