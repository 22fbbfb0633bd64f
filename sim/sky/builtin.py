"""The shared sky's built-in scenarios: TOML files shipped in ``scenarios/`` next to this module.

Each is a scenario file like a user's (``quadmpc run --config``), named by its stem:
``corridor`` (pillars on the straight line between start and goal), ``gates`` (three gates on
waypoints), ``swap4`` and ``swap8`` (antipodal swaps of 4 and 8 vehicles on a circle), ``field``
(random pillars from a seed). A file or a study names one as ``base = "corridor"``: the built-in
table is read first, then the file's own keys over it (tables merged key by key, everything
else replaced; a ``[reference]`` with a ``shape`` replaces the built-in's), so ``base = "field"``
with ``[world.field] seed = 7`` changes the seed only.
"""

from __future__ import annotations

import copy
import functools
import tomllib
from pathlib import Path
from typing import Any

_FOLDER = Path(__file__).resolve().parent / "scenarios"

SKY_SCENARIOS: tuple[str, ...] = ("corridor", "gates", "swap4", "swap8", "field")
"""The built-in shared-sky scenarios by name (the stems of ``scenarios/*.toml``)."""


@functools.cache
def _table(name: str) -> dict[str, Any]:
    return tomllib.loads((_FOLDER / f"{name}.toml").read_text(encoding="utf-8"))


def table(name: str) -> dict[str, Any]:
    """The built-in scenario ``name``'s TOML table (a fresh copy)."""
    return copy.deepcopy(_table(name))


def merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over``'s keys written over it: tables merged key by key, recursively;
    any other value (numbers, strings, arrays, arrays of tables) replaced whole."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merged(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def expand(d: dict[str, Any]) -> dict[str, Any]:
    """A scenario table whose ``base`` names a built-in sky scenario, as the built-in's table
    with ``d``'s keys over it (``base`` dropped); any other table unchanged."""
    name = d.get("base")
    if not isinstance(name, str) or name not in SKY_SCENARIOS:
        return d
    base = table(name)
    ref = d.get("reference")
    if isinstance(ref, dict) and "shape" in ref:  # a new shape replaces the reference, as on
        base.pop("reference", None)  # a paper base (its keys would not fit the new shape)
    return merged(base, {k: v for k, v in d.items() if k != "base"})
