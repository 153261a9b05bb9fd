"""Symmetric positive-definite 2x2 gains and the gain schedule of seed Section 4.3."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from controller.errors import ControllerConfigError
from controller.kinematics import Vector


class SymmetricGain(NamedTuple):
    """Symmetric 2x2 gain ``[[k11, k12], [k12, k22]]``.

    Build one with :meth:`spd` (validated) or :meth:`diagonal`; the tuple form keeps the 500 Hz
    step free of numpy.
    """

    k11: float
    k12: float
    k22: float

    @classmethod
    def spd(cls, k11: float, k12: float, k22: float, *, name: str = "gain") -> SymmetricGain:
        """Validated gain: raises :class:`ControllerConfigError` unless positive definite."""
        values = (k11, k12, k22)
        if not all(math.isfinite(v) for v in values):
            raise ControllerConfigError(f"{name}: entries must be finite, got {values}")
        if k11 <= 0.0 or k11 * k22 - k12 * k12 <= 0.0:
            raise ControllerConfigError(
                f"{name}: must be symmetric positive definite, got [[{k11}, {k12}], [{k12}, {k22}]]"
            )
        return cls(float(k11), float(k12), float(k22))

    @classmethod
    def diagonal(cls, k1: float, k2: float, *, name: str = "gain") -> SymmetricGain:
        """Validated diagonal gain ``diag(k1, k2)``."""
        return cls.spd(k1, 0.0, k2, name=name)

    def matrix(self) -> Vector:
        """The gain as a 2x2 numpy array."""
        return np.array([[self.k11, self.k12], [self.k12, self.k22]])

    def apply(self, x1: float, x2: float) -> tuple[float, float]:
        """The product ``K @ (x1, x2)``."""
        return (self.k11 * x1 + self.k12 * x2, self.k12 * x1 + self.k22 * x2)

    def min_eigenvalue(self) -> float:
        """Smallest eigenvalue, the guaranteed exponential rate of eq 20 in 1/s."""
        mean = 0.5 * (self.k11 + self.k22)
        return mean - math.hypot(0.5 * (self.k11 - self.k22), self.k12)


#: Shape of the exponential blend: the remaining gain difference falls by ``e**-5`` (to 0.7 %)
#: over the window before the blend lands exactly on the low gain. Chosen; the seed says only
#: "exponentially within 1.5 s".
SCHEDULE_SHARPNESS = 5.0


def gain_schedule(
    t_since_degradation: float,
    high: SymmetricGain,
    low: SymmetricGain,
    window: float = 1.5,
    sharpness: float = SCHEDULE_SHARPNESS,
) -> tuple[SymmetricGain, bool]:
    r"""Tracking gain and feedforward switch at ``t`` s after the gain degradation started.

    Notes
    -----
    With :math:`s = t/T` for the window :math:`T` and sharpness :math:`k`,

    .. math:: \Lambda(t) = \Lambda_{LG} + (\Lambda_{HG} - \Lambda_{LG})
              \frac{e^{-k s} - e^{-k}}{1 - e^{-k}},\qquad 0 \le s \le 1

    which starts at :math:`\Lambda_{HG}`, falls exponentially and reaches :math:`\Lambda_{LG}`
    exactly at :math:`t = T`. Being a convex combination of two SPD matrices it is SPD
    throughout. Before the degradation (``t < 0``) the gain is :math:`\Lambda_{HG}`; the
    feedforward of eq 20 is on for ``t < T`` and off from ``t >= T``.

    Returns
    -------
    (gain, feedforward_on)

    References
    ----------
    Seed paper, Section 4.3 ("we degrade ... from Lambda_HG to Lambda_LG exponentially within
    1.5 s, with the feedforward action ... deactivated at the end of this time window").
    """
    if t_since_degradation <= 0.0:
        return high, True
    if t_since_degradation >= window:
        return low, False
    e_end = math.exp(-sharpness)
    w = (math.exp(-sharpness * t_since_degradation / window) - e_end) / (1.0 - e_end)
    return (
        SymmetricGain(
            low.k11 + w * (high.k11 - low.k11),
            low.k12 + w * (high.k12 - low.k12),
            low.k22 + w * (high.k22 - low.k22),
        ),
        True,
    )
