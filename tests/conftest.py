"""Test-wide settings. On CI (CI set in the environment) hypothesis runs derandomized, so a
submission's result does not hang on which examples a run happened to draw; locally it keeps
exploring new ones."""

import os
import time

import pytest
from hypothesis import settings

from companion.core import compiled

# The core's compiled loops built (on a fresh clone: once, about 10 s) before any test starts a daemon
# process, which then only loads them.
compiled()

settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


class ManualClock:
    """A clock the test moves: ``clock()`` is monotonic time, ``clock.wall()`` wall time (a fixed offset on)."""

    WALL_OFFSET_S = 1.7e9

    def __init__(self, start_s: float = 1000.0):
        self.now = start_s

    def __call__(self) -> float:
        return self.now

    def wall(self) -> float:
        return self.now + self.WALL_OFFSET_S

    def advance(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def manual_clock() -> ManualClock:
    """Time that passes only when the test says so (no wall clock, no sleeps)."""
    return ManualClock()


def _wait_for(condition, timeout_s: float, what: str, interval_s: float = 0.01):
    """Poll ``condition`` until it is truthy (returned) or ``timeout_s`` of wall time passed (AssertionError)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(interval_s)


def _pause(seconds: float, why: str) -> None:
    """A sleep that is the point of the test (``why``: what must, or must not, happen meanwhile)."""
    time.sleep(seconds)


@pytest.fixture
def wait_for():
    """``wait_for(condition, timeout_s, what)``: poll a condition with a deadline instead of a fixed sleep."""
    return _wait_for


@pytest.fixture
def pause():
    """``pause(seconds, why)``: a named sleep, for a quiet spell that is what the test checks."""
    return _pause
