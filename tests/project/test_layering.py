"""The import graph of ``quadmpc.*`` has no cycle but the solver registry.

A cycle is a set of modules each of which imports (at its top or inside a function) a module
that leads back to it: the strongly connected components of grimp's graph, the graph
import-linter checks the contracts of pyproject.toml on (``make test``). The one cycle allowed
is the solver registry: ``quadmpc.mpc.qp`` names its backends inside ``make_solver`` (each
imported when chosen), and each backend imports the types of ``qp``.

grimp finds a package where Python finds it, and the editable install's finder that maps
``mpc/``, ``attitude/`` and ``sim/`` onto ``quadmpc.*`` is not followed, so the graph is built
from a copy of the sources laid out as installed (``[tool.setuptools.package-dir]``), in a
fresh interpreter.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

pytest.importorskip("grimp")

ROOT = Path(__file__).resolve().parents[2]

SOLVER_REGISTRY = [
    "quadmpc.mpc.qp",
    "quadmpc.mpc.solver_clarabel",
    "quadmpc.mpc.solver_daqp",
    "quadmpc.mpc.solver_piqp",
]

_GRAPH = """
import json, grimp
g = grimp.build_graph("quadmpc", cache_dir=None)
print(json.dumps({m: sorted(g.find_modules_directly_imported_by(m)) for m in g.modules}))
"""


def installed_layout(dest: Path) -> Path:
    """The package's Python sources under ``dest/quadmpc/`` as the wheel installs them."""
    mapping = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-dir"
    ]
    for name, folder in mapping.items():
        target = dest.joinpath(*name.split("."))
        for src in (ROOT / folder).rglob("*.py"):
            out = target / src.relative_to(ROOT / folder)
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, out)
    return dest


def import_graph(dest: Path) -> dict[str, list[str]]:
    """grimp's graph of the copy in ``dest``: each module and the modules it imports."""
    res = subprocess.run(
        [sys.executable, "-c", _GRAPH],
        cwd=dest,  # the copy first on sys.path ('' in -c), before the editable finder
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return json.loads(res.stdout)


def _bench_imports():
    """bench/imports.py as a module (its Tarjan's components: one implementation for both)."""
    spec = importlib.util.spec_from_file_location("bench_imports", ROOT / "bench" / "imports.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def cycles(graph: dict[str, list[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    return _bench_imports().strongly_connected(graph)


def test_cycles_finds_a_cycle_and_only_cycles():
    """The check itself, on a small graph: a -> b -> c -> a is one cycle, d -> a none."""
    graph = {"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"], "e": []}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": ["b"], "b": []}) == []


@pytest.fixture(scope="module")
def graph(tmp_path_factory) -> dict[str, list[str]]:
    return import_graph(installed_layout(tmp_path_factory.mktemp("installed")))


def test_the_graph_holds_the_mapped_packages(graph):
    """The graph sees the folders mapped onto quadmpc.* (else every contract holds vacuously)."""
    for name in ("quadmpc.mpc.controller", "quadmpc.attitude.mixer", "quadmpc.sim.cli",
                 "quadmpc.sim.run.cascade", "quadmpc.errors"):  # fmt: skip
        assert name in graph, name
    assert "quadmpc.errors" in graph["quadmpc.mpc.config"]


def test_no_import_cycle_but_the_solver_registry(graph):
    """Every import counted, function-level ones too: the only cycle is the solver registry."""
    assert cycles(graph) == [SOLVER_REGISTRY]
