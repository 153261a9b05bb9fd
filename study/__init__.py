"""teleop-study: run, log and analyse human-subject studies of semi-autonomous teleoperation."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("teleop-study")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"
