"""SPD gains and the gain schedule of Section 4.3."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.errors import ControllerConfigError
from controller.gains import SCHEDULE_SHARPNESS, SymmetricGain, gain_schedule
from tests.strategies import spd_gains

HIGH = SymmetricGain(12.0, 1.0, 8.0)
LOW = SymmetricGain(2.0, 0.5, 1.0)


@pytest.mark.parametrize(
    ("entries", "message"),
    [
        ((0.0, 0.0, 1.0), "positive definite"),
        ((1.0, 2.0, 1.0), "positive definite"),
        ((-1.0, 0.0, -1.0), "positive definite"),
        ((math.nan, 0.0, 1.0), "finite"),
    ],
)
def test_spd_validation(entries: tuple[float, float, float], message: str) -> None:
    with pytest.raises(ControllerConfigError, match=f"lam: .*{message}"):
        SymmetricGain.spd(*entries, name="lam")


@given(spd_gains())
def test_min_eigenvalue(K: SymmetricGain) -> None:
    assert math.isclose(K.min_eigenvalue(), float(np.linalg.eigvalsh(K.matrix())[0]), rel_tol=1e-9)


def test_schedule_ends() -> None:
    assert gain_schedule(-1.0, HIGH, LOW) == (HIGH, True)
    assert gain_schedule(0.0, HIGH, LOW) == (HIGH, True)
    assert gain_schedule(1.5, HIGH, LOW) == (LOW, False)
    assert gain_schedule(7.0, HIGH, LOW) == (LOW, False)
    just_before, ff = gain_schedule(1.5 - 1e-9, HIGH, LOW)
    assert ff
    assert np.allclose(just_before, LOW, atol=1e-7)  # continuous at the end of the window
    just_after, _ = gain_schedule(1e-9, HIGH, LOW)
    assert np.allclose(just_after, HIGH, atol=1e-7)  # and at its start


@given(st.floats(0.0, 1.5), spd_gains(), spd_gains())
def test_schedule_stays_spd_between_the_gains(
    t: float, high: SymmetricGain, low: SymmetricGain
) -> None:
    lam, _ = gain_schedule(t, high, low)
    eig = np.linalg.eigvalsh(lam.matrix())
    assert eig[0] > 0
    assert eig[0] >= min(high.min_eigenvalue(), low.min_eigenvalue()) * (1 - 1e-9)


def test_schedule_is_exponential_and_monotone() -> None:
    ts = np.linspace(0.0, 1.5, 301)[:-1]
    k11 = np.array([gain_schedule(float(t), HIGH, LOW)[0].k11 for t in ts])
    assert np.all(np.diff(k11) < 0)
    # k11(t) - k_inf decays with rate k/T, where k_inf = LOW - (HIGH - LOW) e^-k / (1 - e^-k).
    e = math.exp(-SCHEDULE_SHARPNESS)
    k_inf = LOW.k11 - (HIGH.k11 - LOW.k11) * e / (1 - e)
    slope = np.polyfit(ts, np.log(k11 - k_inf), 1)[0]
    assert math.isclose(slope, -SCHEDULE_SHARPNESS / 1.5, rel_tol=1e-6)
