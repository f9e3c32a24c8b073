"""Test-wide settings. On CI (CI set in the environment) hypothesis runs derandomized, so a
submission's result does not hang on which examples a run happened to draw; locally it keeps
exploring new ones."""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
