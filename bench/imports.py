"""The import graph of ``quadmpc.*``: its cycles and its function-level imports.

Reads the package's source files with :mod:`ast` (nothing is imported), maps each file to its
installed name through ``[tool.setuptools.package-dir]`` of pyproject.toml (the folders ``mpc/``,
``attitude/``, ``sim/`` install as ``quadmpc.mpc``, ``quadmpc.attitude``, ``quadmpc.sim``), and
prints JSON:

- ``cycles_all``: the strongly connected components of more than one module of the module import
  graph, every import counted (top level, inside a function, under ``if TYPE_CHECKING:``);
- ``cycles_top_level``: the same over the imports executed at import time only (module level,
  outside ``if TYPE_CHECKING:``), the cycles that can break an import;
- ``function_level_imports``: the number of import statements inside a ``def``, per package
  (the module's parent) and in total, and how many of them import a ``quadmpc.*`` module (the
  others import a third-party or standard-library module, mostly for import cost).

An import ``from quadmpc.a import b`` counts as an edge to ``quadmpc.a.b`` when that is a module,
else to ``quadmpc.a``; an edge to a package is an edge to its ``__init__``.

Usage::

    python bench/imports.py [ROOT]

ROOT is the checkout (default: the one this file is in).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
import tomllib
from pathlib import Path


def module_files(root: Path) -> dict[str, Path]:
    """Map each installed module name of ``quadmpc.*`` to its source file.

    Parameters
    ----------
    root : Path
        The checkout (holds pyproject.toml).

    Returns
    -------
    dict[str, Path]
        Dotted module name (a package by its own name) to its ``.py`` file.
    """
    project = tomllib.loads((root / "pyproject.toml").read_text())
    mapping = project["tool"]["setuptools"]["package-dir"]
    files: dict[str, Path] = {}
    for prefix, folder in mapping.items():
        base = root / folder
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            name = ".".join([prefix, *parts])
            files.setdefault(name, path)
    return files


def _resolve(module: str, level: int, current: str, is_package: bool) -> str:
    if level == 0:
        return module
    base = current.split(".")
    if not is_package:
        base = base[:-1]
    if level > 1:
        base = base[: -(level - 1)]
    return ".".join([*base, module] if module else base)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_of(name: str, path: Path, known: set[str]) -> tuple[set[str], set[str], list[int]]:
    """The modules one file imports.

    Parameters
    ----------
    name : str
        The file's module name.
    path : Path
        Its source.
    known : set[str]
        Every module name of the package (edges go to these only).

    Returns
    -------
    tuple[set[str], set[str], list[int]]
        The imported modules (every import), those imported at import time, and the number of
        import statements inside a function: of ``quadmpc.*`` modules, of other modules.
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    all_edges: set[str] = set()
    top_edges: set[str] = set()
    in_function = [0, 0]  # of quadmpc.* modules, of other modules

    def targets(node: ast.Import | ast.ImportFrom) -> set[str]:
        found: set[str] = set()
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            base = _resolve(node.module or "", node.level, name, is_package)
            names = []
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                names.append(sub if sub in known else base)
        for target in names:
            # the longest known prefix (import a.b.c of a module a.b)
            parts = target.split(".")
            while parts and ".".join(parts) not in known:
                parts.pop()
            if parts and ".".join(parts) != name:
                found.add(".".join(parts))
        return found

    def walk(node: ast.AST, in_def: bool, type_checking: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import | ast.ImportFrom):
                found = targets(child)
                all_edges.update(found)
                if in_def:
                    in_function[0 if found else 1] += 1
                elif not type_checking:
                    top_edges.update(found)
            elif isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
                walk(child, True, type_checking)
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for stmt in child.body:
                    walk(ast.Module(body=[stmt], type_ignores=[]), in_def, True)
                for stmt in child.orelse:
                    walk(ast.Module(body=[stmt], type_ignores=[]), in_def, type_checking)
            else:
                walk(child, in_def, type_checking)

    walk(tree, False, False)
    return all_edges, top_edges, in_function


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one node, each sorted.

    Parameters
    ----------
    graph : dict[str, set[str]]
        Node to the nodes it points to.

    Returns
    -------
    list[list[str]]
        The components of two or more nodes, sorted.
    """
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    result: list[list[str]] = []
    counter = 0
    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                result.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(result)


def measure(root: Path) -> dict:
    """The cycles and function-level imports of the checkout at ``root``.

    Parameters
    ----------
    root : Path
        The checkout.

    Returns
    -------
    dict
        See the module's docstring.
    """
    files = module_files(root)
    known = set(files)
    graph_all: dict[str, set[str]] = {}
    graph_top: dict[str, set[str]] = {}
    per_package: dict[str, list[int]] = {}
    for name, path in files.items():
        all_edges, top_edges, in_function = imports_of(name, path, known)
        graph_all[name] = all_edges
        graph_top[name] = top_edges
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        counts = per_package.setdefault(package, [0, 0])
        counts[0] += in_function[0]
        counts[1] += in_function[1]
    cycles_all = strongly_connected(graph_all)
    cycles_top = strongly_connected(graph_top)
    return {
        "modules": len(files),
        "cycles_all": {"count": len(cycles_all), "components": cycles_all},
        "cycles_top_level": {"count": len(cycles_top), "components": cycles_top},
        "function_level_imports": {
            "total": sum(a + b for a, b in per_package.values()),
            "of_quadmpc": sum(a for a, _ in per_package.values()),
            "of_other_packages": sum(b for _, b in per_package.values()),
            "per_package": {
                k: {"total": a + b, "of_quadmpc": a}
                for k, (a, b) in sorted(per_package.items())
                if a + b
            },
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="?", type=Path, default=Path(__file__).resolve().parents[1])
    args = parser.parse_args()
    json.dump(measure(args.root), sys.stdout, indent=2)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
