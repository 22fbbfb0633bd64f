"""The lock (constraints.txt): every dependency of every extra pinned inside pyproject.toml's
ranges, the environment the suite runs in is exactly that set, and the Makefile installs from it."""

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

# make test, not make test-fast: builds, make, the lock, the plugin, the env
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
LOCK = ROOT / "constraints.txt"


def _pins() -> dict[str, list[Requirement]]:
    """name -> the lock's `name==version ; marker` lines (a name may be pinned per Python)."""
    pins: dict[str, list[Requirement]] = {}
    for line in LOCK.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        req = Requirement(line)
        (spec,) = req.specifier  # one exact pin per line
        assert spec.operator == "==", line
        pins.setdefault(canonicalize_name(req.name), []).append(req)
    return pins


def _applies(req: Requirement, env: dict[str, str]) -> bool:
    return req.marker is None or req.marker.evaluate(env)


def _project_requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in project["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra]
    return reqs


def test_every_dependency_of_every_extra_is_pinned_within_its_range():
    pins = _pins()
    env = default_environment()
    for req in _project_requirements():
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is not in constraints.txt: run `make lock`"
        here = [p for p in pins[name] if _applies(p, env)]
        assert len(here) == 1, f"{req.name}: {len(here)} pins apply to this Python"
        version = next(iter(here[0].specifier)).version
        assert req.specifier.contains(Version(version), prereleases=True), (
            f"constraints.txt pins {req.name}=={version}, outside pyproject.toml's {req}: "
            "run `make lock`"
        )


def test_the_environment_is_the_lock():
    """What the suite runs on is what a new user gets: each pinned package that is installed has
    exactly the lock's version, and nothing the project needs is missing."""
    env = default_environment()
    wrong, missing = [], []
    for name, reqs in _pins().items():
        here = [r for r in reqs if _applies(r, env)]
        if not here:
            continue
        want = next(iter(here[0].specifier)).version
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            missing.append(name)
            continue
        # a local build of the pinned release is that release (torch 2.13.0+cpu: the CPU wheel)
        if Version(Version(have).public) != Version(want):
            wrong.append(f"{name} {have} (lock: {want})")
    assert not wrong, "installed versions differ from constraints.txt: " + ", ".join(wrong)
    needed = {canonicalize_name(r.name) for r in _project_requirements()}
    # The test environment is `.[test,rl,docs]` (make setup): the core, the test, the rl and the
    # docs extras must be there.
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    core = project["dependencies"] + extras["test"] + extras["rl"] + extras["docs"]
    core_names = {canonicalize_name(Requirement(r).name) for r in core}
    assert not (set(missing) & core_names & needed), f"not installed: {sorted(missing)}"


def test_the_makefile_installs_from_the_lock():
    text = (ROOT / "Makefile").read_text()
    assert re.search(r"^LOCK := constraints\.txt$", text, re.M)
    # The venv is rebuilt when the lock changes, and pip (its isolated build environment
    # included) is held to the lock through PIP_CONSTRAINT.
    assert re.search(r"^\$\(STAMP\): pyproject\.toml \$\(LOCK\)$", text, re.M)
    assert re.search(r"^export PIP_CONSTRAINT := \$\(abspath \$\(LOCK\)\)$", text, re.M)
    assert re.search(r"^lock: ", text, re.M), "a make target refreshes the lock"
    assert "uv pip compile pyproject.toml --all-extras" in text
    header = LOCK.read_text().splitlines()[:2]
    assert "uv pip compile pyproject.toml --all-extras" in header[1]
