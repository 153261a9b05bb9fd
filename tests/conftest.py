"""Settings for the whole suite."""

from hypothesis import settings

# The properties are checked for correctness, not speed: a per-example deadline only makes them
# flaky on a slow or busy machine (CI has two cores). Speed is measured by benchmarks/.
settings.register_profile("suite", deadline=None)
settings.load_profile("suite")
