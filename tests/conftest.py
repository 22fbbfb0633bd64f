"""Test configuration: hypothesis explores new examples locally and replays fixed ones in CI."""

import gc
import os
import sys

# MuJoCo picks its OpenGL backend once, at its first import, and a worker imports it with the
# first test file it runs: Mesa's EGL (the CPU renderer of --video and the env's rgb_array) for
# every file, whichever imports mujoco first, as `quadmpc` itself chooses on Linux.
if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
from hypothesis import settings

# CI (CI=true) runs a fixed, derandomized set of examples so a submission is judged on the same
# inputs every time; a local run draws new ones (and keeps failures in .hypothesis/).
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "default")


@pytest.fixture(autouse=True)
def _collector_left_on():
    """A run pauses Python's cyclic garbage collector only while its loop runs
    (``Simulation.start`` to its end): no test may leave it off for the tests after it."""
    yield
    if not gc.isenabled():
        gc.enable()
        pytest.fail("the test left Python's garbage collector disabled (a run not ended?)")
