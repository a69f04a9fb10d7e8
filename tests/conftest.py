"""Test-suite configuration shared by every package's tests."""

from __future__ import annotations

import os

from hypothesis import settings

# CI runs the property tests with a fixed seed so that a green main stays green; locally they
# draw fresh examples every run (and keep failures in .hypothesis/ to replay them).
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
