"""Test-wide settings: property-based tests draw the same examples on every run.

Hypothesis would otherwise pick new random examples each run; derandomised, a
CI result is reproducible (the examples depend only on the test's code).
"""

from hypothesis import settings

settings.register_profile("reproducible", derandomize=True, print_blob=True)
settings.load_profile("reproducible")
