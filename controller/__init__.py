"""Control laws of the seed paper: pure numerics, no I/O, no clock reads.

The 500 Hz entry point is :func:`controller_step`; the modules hold one law per function:
``kinematics`` (eqs 1-3), ``decomposition`` (4-13), ``grasping`` (14), ``tracking`` (15-20),
``feedback`` (21-24), ``gains`` (Section 4.3 schedule), ``metrics`` (Tables 1-2).
"""

from controller.errors import ControllerConfigError
from controller.gains import SymmetricGain, gain_schedule
from controller.step import (
    ControllerConfig,
    ControllerOutput,
    ControllerState,
    Mode,
    TrackingGains,
    controller_step,
)

__all__ = [
    "ControllerConfig",
    "ControllerConfigError",
    "ControllerOutput",
    "ControllerState",
    "Mode",
    "SymmetricGain",
    "TrackingGains",
    "controller_step",
    "gain_schedule",
]
