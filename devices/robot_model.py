"""Differential-drive conversions shared by the simulated robots and the real robot driver."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class DriveGeometry:
    """Wheel radius and track width of one robot (m) and its wheel-speed limit (rad/s)."""

    wheel_radius: float
    track: float
    wheel_speed_limit: float

    def wheel_speeds(self, v: float, w: float) -> tuple[float, float]:
        """(left, right) wheel speeds in rad/s for forward speed v (m/s) and turn rate w (rad/s),
        each clipped to the limit as the motor controller does."""
        half = 0.5 * self.track
        r = self.wheel_radius
        lim = self.wheel_speed_limit
        left = (v - half * w) / r
        right = (v + half * w) / r
        left = lim if left > lim else -lim if left < -lim else left
        right = lim if right > lim else -lim if right < -lim else right
        return left, right

    def body_speeds(self, left: float, right: float) -> tuple[float, float]:
        """(v m/s, w rad/s) from (left, right) wheel speeds in rad/s."""
        r = self.wheel_radius
        return 0.5 * r * (left + right), r * (right - left) / self.track

    @property
    def max_speed(self) -> float:
        """Largest forward speed, m/s."""
        return self.wheel_radius * self.wheel_speed_limit

    @property
    def max_turn_rate(self) -> float:
        """Largest turning rate on the spot, rad/s."""
        return 2.0 * self.wheel_radius * self.wheel_speed_limit / self.track


def quantise(value: float, limit: float, levels: int) -> float:
    """``value`` in [-limit, limit] rounded to the nearest of ``levels`` evenly spaced steps
    from -limit to +limit (an 8-bit PWM duty cycle spanning both directions, say)."""
    if levels < 2:
        return value
    step = 2.0 * limit / (levels - 1)
    k = int((value + limit) / step + 0.5)  # value + limit >= 0 after clipping: rounds half up
    k = 0 if k < 0 else levels - 1 if k > levels - 1 else k
    return -limit + k * step
