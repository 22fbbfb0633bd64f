"""The make targets as the README gives them, and pytest's settings in a user's environment.

``make setup`` is the set-up alone (the environment of ``make run`` and ``make test``, nothing
run); ``make test`` runs pytest with pytest-timeout's 600 s (thread method), every test;
``make test-fast`` the tests not marked slow; and pytest, run in the repository from a venv
without pytest-timeout, says nothing about the project's settings.
Each ``make`` here is a dry run (``-n``): the commands it would run, none run.
"""

from __future__ import annotations

import ast
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

# make test, not make test-fast: builds, make, the lock, the plugin, the env
pytestmark = pytest.mark.slow

ROOT = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").is_file())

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


def _pytest_line(target: str) -> list[str]:
    (line,) = [x for x in _dry_run(target).splitlines() if "-m pytest" in x]
    return shlex.split(line)


@needs_make
def test_make_test_runs_every_test_and_test_fast_those_not_marked_slow():
    """``make test`` selects nothing away (no -m, no -k: the slow tests run there, none is left
    out of the full suite); ``make test-fast`` is ``-m "not slow"`` on the same environment, with
    the 25 slowest durations printed to keep the tier honest."""
    full = _pytest_line("test")
    assert "-m" not in full[full.index("pytest") :] and "-k" not in full, full
    fast = _pytest_line("test-fast")
    after = fast[fast.index("pytest") :]
    assert "-m" in after and after[after.index("-m") + 1] == "not slow", fast
    assert "--durations=25" in fast, fast
    assert fast[0] == full[0]  # the same venv's python


PURE = ("quadmpc.mpc", "quadmpc.attitude", "quadmpc.errors", "quadmpc.validate")
"""What the pure-math core is (``mpc/`` and ``attitude/``, and the errors and validators they
share): a test module that imports nothing else of quadmpc tests it alone."""


def _quadmpc_imports(tree: ast.Module) -> set[str]:
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return {n for n in names if n == "quadmpc" or n.startswith("quadmpc.")}


def test_the_tests_of_the_pure_math_are_in_the_fast_tier():
    """Every test module of the pure-math core alone (it imports quadmpc.mpc, quadmpc.attitude
    or the shared errors only) runs in ``make test-fast``: no module-wide slow mark. There are
    such modules (the MPC's, the MRP's, the mixer's ...)."""
    pure = []
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        tree = ast.parse(path.read_text())
        used = _quadmpc_imports(tree)
        if not used or any(not n.startswith(PURE) for n in used):
            continue
        pure.append(path.name)
        for node in tree.body:
            if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "pytestmark" for t in node.targets
            ):
                assert "slow" not in ast.unparse(node.value), f"{path.name} is marked slow"
    assert {"test_mpc_controller.py", "test_mrp.py", "test_mixer.py"} <= set(pure), pure
