"""Domain errors of the control layer."""


class ControllerConfigError(ValueError):
    """A controller parameter or gain is outside the range the control law is defined for."""
