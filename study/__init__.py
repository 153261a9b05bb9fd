"""teleop-study: run, log and analyse human-subject studies of semi-autonomous teleoperation."""

from __future__ import annotations


def __getattr__(name: str) -> str:
    """``study.__version__``, looked up when first asked for: importlib.metadata takes tens of
    milliseconds to load, and the ``study`` command's entry point (:mod:`study.launch`) must
    load before anything slow (a Ctrl-C while loading says one line)."""
    if name != "__version__":
        raise AttributeError(f"module 'study' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        found = version("teleop-study")
    except PackageNotFoundError:  # running from a source tree that was not installed
        found = "0.0.0+unknown"
    globals()["__version__"] = found
    return found
