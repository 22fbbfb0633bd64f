"""The make targets as the README gives them, and pytest's settings in a user's environment.

``make setup`` is the set-up alone (the environment of ``make run`` and ``make test``, nothing
run); ``make test`` runs pytest with pytest-timeout's 600 s (thread method); and pytest, run in
the repository from a venv without pytest-timeout, says nothing about the project's settings.
Each ``make`` here is a dry run (``-n``): the commands it would run, none run.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

needs_make = pytest.mark.skipif(shutil.which("make") is None, reason="needs make")


def _dry_run(*targets: str) -> str:
    """What ``make -n -B TARGET`` would run (every prerequisite remade, nothing run)."""
    p = subprocess.run(
        ["make", "-n", "-B", *targets],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env={k: v for k, v in os.environ.items() if not k.startswith("MAKE")},
    )
    assert p.returncode == 0, p.stderr
    return p.stdout


@needs_make
def test_make_setup_installs_the_locked_environment_and_runs_nothing():
    """``make setup`` makes what ``make run`` and ``make test`` need (the venv from the lock, the
    test extra that the suite and every extra need, the system packages the browser and video
    tests need) and runs none of them: no reproduction, no suite."""
    setup = _dry_run("setup")
    assert "-m venv .venv" in setup
    assert "pip install --quiet -e '.[test,rl]'" in setup  # the suite's SB3 test
    # make run installs no torch (the rl extra is the suite's only)
    assert not any("rl]" in line for line in _dry_run("run").splitlines()), _dry_run("run")
    assert "chromium" in setup and "libegl1" in setup  # make test's system-deps
    assert "reproduce" not in setup and "pytest" not in setup and "ruff" not in setup
    # everything run and test install, setup installs (their recipes add only what they run)
    for target in ("run", "test"):
        text = _dry_run(target)
        installs = [line for line in text.splitlines() if "install" in line]
        assert all(line in setup for line in installs), (target, installs)


@needs_make
def test_make_test_runs_pytest_with_a_600_s_thread_timeout():
    """The suite's per-test timeout: 600 s, by pytest-timeout's thread method (the signal method
    cannot interrupt a thread blocked in a native call), given on make test's pytest line."""
    (line,) = [x for x in _dry_run("test").splitlines() if "-m pytest" in x]
    args = line.split()
    assert args[args.index("--timeout") + 1] == "600", line
    assert args[args.index("--timeout-method") + 1] == "thread", line


def test_pytest_without_pytest_timeout_does_not_warn_about_the_projects_settings():
    """pytest in the repository from an environment without pytest-timeout (a user's venv with
    pytest alone: ``-p no:timeout`` here, and without xdist) reads pyproject.toml's pytest
    settings without a warning; ``timeout = 600`` there gave "Unknown config option: timeout".
    In a fresh process, as the user runs it (the README's example test)."""
    plain = ["-p", "no:timeout", "-p", "no:xdist", "-p", "no:cacheprovider", "--collect-only"]
    p = subprocess.run(
        [sys.executable, "-m", "pytest", *plain, "-q", "examples/test_my_tuning.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={k: v for k, v in os.environ.items() if not k.startswith("PYTEST")},
    )
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    assert "tests collected" in out or "test collected" in out, out
    assert "Unknown config option" not in out and "PytestConfigWarning" not in out, out
