"""The quadmpc pytest plugin (entry point ``pytest11``: found once quadmpc is installed).

Fixtures
--------
``quadmpc_run(scenario, **settings)``
    :func:`quadmpc.run`, cached for the test session: a configuration asked for twice (the
    same resolved scenario and settings) runs once.
``quadmpc_study(study, **options)``
    :func:`quadmpc.study` (no ``out``: the table only), cached the same way by the study's
    digest and options.

Failures
--------
When an assertion of :mod:`quadmpc.testing` fails in a test, the runs it was given are
written, each as the CLI writes it (``<run-name>/`` with timeseries.csv, metrics.json,
config.toml and a recording, ``recording.rrd``), under ``<basetemp>/quadmpc/`` (pytest's
temporary folder) or ``--quadmpc-keep DIR``, in a folder named after the test's node id: its
file's path, class, name and parameters, one folder each (``tests/test_a.py/TestX/test_f-p1``;
a part that is not plain letters, digits, ``_ . -``, or longer than 100 characters, is
shortened and made safe, with a hash of the original for uniqueness). Under pytest-xdist the
folder is the same as without it (the session's basetemp, not a worker's ``popen-gwN``). The
assertion's message ends with the path. A test that fails otherwise (its own ``assert``) gets
the same files for the runs its fixtures gave, and a report section saying where. Passing
tests, and tests marked ``xfail`` (unless run with ``--runxfail``), write nothing.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

from quadmpc import _api
from quadmpc.errors import ConfigError
from quadmpc.sim.run.paths import resolve_path

if TYPE_CHECKING:
    from quadmpc._api import Result, StudyResult

_USED = pytest.StashKey[list]()
_WRITTEN = pytest.StashKey[dict]()
_FACTORY = pytest.StashKey[pytest.TempPathFactory]()
_RUNS: dict[Any, Result] = {}
_STUDIES: dict[Any, StudyResult] = {}


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--quadmpc-keep DIR``: where failing tests' run files go."""
    group = parser.getgroup("quadmpc")
    group.addoption(
        "--quadmpc-keep",
        metavar="DIR",
        default=None,
        help="write the files and recordings of failing quadmpc tests under DIR "
        "(default: pytest's temporary folder)",
    )


_PLAIN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}")
"""A part of a node id kept as it is: filesystem-safe on every system, not hidden, no option."""


def _part(text: str) -> str:
    """One folder name for one part of a node id: the part itself when plain (:data:`_PLAIN`),
    else its plain characters (at most 60) and 10 hex digits of its SHA-256, so that two parts
    never share a folder."""
    if _PLAIN.fullmatch(text):
        return text
    short = re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._-")[:60]
    digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:10]
    return f"{short}-{digest}" if short else digest


def _folder(item: pytest.Item) -> Path:
    """The test's folder, relative: one folder per part of its node id, ``path/to/test_a.py``
    (its file, from the rootdir), each class, then ``name`` or ``name-<parameters id>``."""
    nodeid, name = item.nodeid, item.name
    parents = nodeid[: -len(name) - 2] if nodeid.endswith(f"::{name}") else ""
    if not parents:  # an item whose id is not "<parent>::<name>": the id is the one part
        return Path(_part(nodeid or name))
    file, *classes = parents.split("::")
    callspec = getattr(item, "callspec", None)
    func = getattr(item, "originalname", name)
    if callspec is not None and name == f"{func}[{callspec.id}]":
        name = f"{func}-{callspec.id}"  # unique: a Python name holds no "-"
    parts = [*(p for p in file.split("/") if p), *classes, name]
    return Path(*(_part(p) for p in parts))


def _basetemp(item: pytest.Item) -> Path:
    """The session's basetemp: under pytest-xdist a worker's is ``<basetemp>/popen-gwN``, and its
    parent is the one without xdist (so that a test's folder does not depend on the worker)."""
    base = item.stash[_FACTORY].getbasetemp()
    worker = getattr(item.config, "workerinput", {}).get("workerid")
    return base.parent if worker and base.name == f"popen-{worker}" else base


def _write(item: pytest.Item, results: Sequence[Result]) -> str | None:
    """Write ``results`` for the failing ``item``; the line saying where (None: nothing)."""
    if item.get_closest_marker("xfail") is not None and not item.config.option.runxfail:
        return None  # an expected failure is not one to look into
    written: dict[int, Path] = item.stash.setdefault(_WRITTEN, {})
    keep = item.config.getoption("--quadmpc-keep")
    try:  # (absolute, as it is printed; a loop of links is named, not an internal error)
        root = resolve_path("--quadmpc-keep", keep) if keep else _basetemp(item) / "quadmpc"
    except ConfigError as exc:
        return f"run files: could not be written: {exc}"
    base = root / _folder(item)
    folders = []
    for res in results:
        if id(res) not in written:
            try:
                folder = res.save(base)
                res.record(folder / "recording.rrd")
            except Exception as exc:  # the test's failure matters more than its files
                return f"run files: could not be written under {base}: {exc}"
            written[id(res)] = folder
        folders.append(written[id(res)])
    if not folders:
        return None
    return "run files: " + ", ".join(str(f) for f in folders) + " (each with recording.rrd)"


@pytest.fixture(autouse=True)
def _quadmpc_failure_files(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[None]:
    """Lets :mod:`quadmpc.testing` write a failing test's runs (see the module docstring)."""
    # imported on use, for import cost: numpy
    from quadmpc import testing

    item = request.node
    item.stash[_FACTORY] = tmp_path_factory
    previous = testing.reporter
    testing.reporter = lambda results: _write(item, results)
    try:
        yield
    finally:
        testing.reporter = previous


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Any:
    """A test that failed without a quadmpc assertion: write the runs its fixtures gave and
    add a report section saying where."""
    report = yield
    if report.when == "call" and report.failed:
        used = item.stash.get(_USED, [])
        written = item.stash.get(_WRITTEN, {})
        todo = [r for r in used if id(r) not in written]
        if todo and _FACTORY in item.stash:
            line = _write(item, todo)
            if line:
                report.sections.append(("quadmpc", line))
    return report


def _key(todo: tuple[Any, ...], settings: Any) -> Any:
    try:
        key = (todo, settings)
        hash(key)
        return key
    except TypeError:  # a scenario holding something unhashable: its written configuration
        # imported on use, for import cost: mujoco, numpy, tomli_w
        from quadmpc.sim.run.config_file import dump

        return tuple(dump(s, settings, s.name) for s in todo)


@pytest.fixture
def quadmpc_run(request: pytest.FixtureRequest) -> Callable[..., Result]:
    """:func:`quadmpc.run`, cached per test session by the resolved configuration."""

    def run(scenario: Any, **settings: Any) -> Result:
        __tracebackhide__ = True
        sc, resolved, plan = _api.resolve_one(scenario, settings)
        key = _key((sc,), resolved)
        res = _RUNS.get(key)
        if res is None:
            res = _api.simulate(sc, resolved, plan=plan)
            _RUNS[key] = res
        request.node.stash.setdefault(_USED, []).append(res)
        return res

    return run


@pytest.fixture
def quadmpc_study(request: pytest.FixtureRequest) -> Callable[..., StudyResult]:
    """:func:`quadmpc.study` (the table, no files), cached per test session by the study's
    digest and options."""

    def study(spec: Any, **options: Any) -> StudyResult:
        __tracebackhide__ = True
        if "out" in options:
            raise _api.ConfigError("quadmpc_study keeps no files: call quadmpc.study for out=")
        st = _api.load_study(spec)
        key = (st.digest, tuple(sorted(options.items())))
        res = _STUDIES.get(key)
        if res is None:
            res = _api.study(st, **options)
            _STUDIES[key] = res
        return res

    return study
