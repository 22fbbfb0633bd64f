"""MkDocs hook: let mkdocstrings find ``quadmpc.*`` through the package-dir mapping.

The checkout's folders are mapped to the package's names (``mpc/`` is ``quadmpc.mpc``, ``sim/``
``quadmpc.sim``: ``[tool.setuptools.package-dir]`` in pyproject.toml), which griffe, reading
the sources, cannot follow. At start-up this hook lays the package out as it is installed,
under ``build/docs-api/quadmpc/``: copies of ``quadmpc/``'s files and a symbolic link to each
mapped folder under its sub-package's name. mkdocs.yml gives that folder as the handler's ``paths``.
"""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
TREE = ROOT / "build" / "docs-api"


def layout(root: Path = ROOT, tree: Path = TREE) -> Path:
    """Lay the mapped package out under ``tree`` (replacing what is there); return ``tree``."""
    mapping = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-dir"
    ]
    if tree.exists():
        shutil.rmtree(tree)
    top = tree / "quadmpc"
    top.mkdir(parents=True)
    for entry in (root / mapping["quadmpc"]).iterdir():
        if entry.is_file():  # copied: griffe follows a link to its folder
            shutil.copy2(entry, top / entry.name)
    for name, folder in mapping.items():
        parts = name.split(".")
        if len(parts) == 2:  # quadmpc.mpc -> mpc/
            (top / parts[1]).symlink_to(root / folder, target_is_directory=True)
    return tree


# Laid out when MkDocs loads this hook, with the configuration: mkdocstrings' own on_config
# runs before a hook's (hooks come last among plugins) and drops a ``paths`` entry that does
# not exist yet, so a layout made in on_config came too late for a first build from a clean tree.
layout()


def on_config(config: Any, **kwargs: Any) -> Any:
    """Lay the package out again (from the current sources) before mkdocstrings loads it."""
    layout()
    return config
