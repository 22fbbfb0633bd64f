"""Test configuration and the fixtures shared by the suite's folders.

- hypothesis explores new examples locally and replays fixed ones in CI;
- ``short_scenario`` / ``short_toml``: the short user scenario (a 2 s waypoint climb) several
  files run, as a dict in the TOML's shape and as a file;
- ``quadmpc_cli`` / ``run_cli``: the ``quadmpc`` command in a fresh process (the user's path);
- ``pulse_3s_ideal``: one short pulse in ideal mode, run once per session (a result is read,
  never changed, by the tests that take it).

The fast tier (``make test-fast``) is ``-m "not slow"``: a test or module marked ``slow`` runs
in ``make test`` only.
"""

import copy
import gc
import os
import subprocess
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

# MuJoCo picks its OpenGL backend once, at its first import, and a worker imports it with the
# first test file it runs: Mesa's EGL (the CPU renderer of --video and the env's rgb_array) for
# every file, whichever imports mujoco first, as `quadmpc` itself chooses on Linux.
if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
import tomli_w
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


# ------------------------------------------------------------------ the short user scenario
SHORT: dict[str, Any] = {
    "name": "short",
    "duration": 2.0,
    "initial_position": [0, 0, 1],
    "reference": {
        "shape": "waypoints",
        "waypoints": [
            {"t": 0.0, "position": [0, 0, 1]},
            {"t": 1.5, "position": [0.3, 0.2, 1.2]},
        ],
    },
    "mpc": {"N": 30},
    "run": {"mode": "full"},
}
"""A user's scenario file of 2 s (40 MPC steps): a climb between two waypoints, N = 30, full
mode. Its run folder is ``short-N30-M10-full`` (N = 30 is not the default, so the name says
so); the tests that read the folder state that name themselves."""


@pytest.fixture()
def short_scenario() -> dict[str, Any]:
    """The short scenario as a fresh dict in the TOML's shape (a test may change its copy):
    ``quadmpc.run(short_scenario)`` runs it, ``short_toml`` is it as a file."""
    return copy.deepcopy(SHORT)


def _write_toml(path: Path, table: Mapping[str, Any]) -> Path:
    """Write ``table`` as a TOML file at ``path``; returns the path."""
    path.write_text(tomli_w.dumps(dict(table)))
    return path


@pytest.fixture()
def short_toml(tmp_path: Path, short_scenario: dict[str, Any]) -> Path:
    """The short scenario as the file ``tmp_path/short.toml``."""
    return _write_toml(tmp_path / "short.toml", short_scenario)


# ------------------------------------------------------------------ the command in a process
@pytest.fixture(scope="session")
def quadmpc_cli() -> list[str]:
    """The ``quadmpc`` console script of this environment (what a user types), or, where it is
    not installed next to this Python, the module that script runs."""
    exe = Path(sys.executable).with_name("quadmpc")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "quadmpc.sim.cli"]


@pytest.fixture(scope="session")
def run_cli(quadmpc_cli: list[str]) -> Callable[..., subprocess.CompletedProcess[str]]:
    """``run_cli(*args, cwd=..., timeout=300, env=None)``: ``quadmpc ARGS`` in a fresh process,
    its output captured as text (``cwd`` is made if missing)."""

    def run(
        *args: str, cwd: Path, timeout: float = 300, env: Mapping[str, str] | None = None
    ) -> subprocess.CompletedProcess[str]:
        cwd.mkdir(parents=True, exist_ok=True)
        return subprocess.run(
            [*quadmpc_cli, *args],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=timeout,
            env=None if env is None else dict(env),
        )

    return run


# ------------------------------------------------------------------ runs shared by files
@pytest.fixture(scope="session")
def pulse_3s_ideal():
    """``quadmpc.run({"base": "pulse", "duration": 3.0}, mode="ideal")``: the default quadrotor's
    pulse, 3 s, the paper's point-mass plant. Shared: read it, do not change it."""
    import quadmpc

    return quadmpc.run({"base": "pulse", "duration": 3.0}, mode="ideal")
