"""MkDocs hook: the benchmark tables, generated at build time from ``bench/results/*.json``.

A page holds a marker line ``<!-- quadmpc:bench NAME -->``; the hook replaces it with the
numbers of ``bench/results/NAME.json`` as Markdown tables (``bench_tables``), so that no number
on the page is typed by hand: rerunning a benchmark and rebuilding the site updates the page.
Samples (lists of numbers) are shown as their count; keys that describe how a file was made
for a comparison with another checkout (``baseline*``, ``*_commit``, ``against_*``) and
pass/fail targets are left out: the page describes what this tree measures.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "bench" / "results"
MARKER = re.compile(r"^<!-- quadmpc:bench (\S+) -->$", re.M)
META = ("python", "machine", "mujoco", "rerun", "cores")
"""Keys that say where a file was measured: one line above its tables."""
LEFT_OUT = re.compile(
    r"^(baseline.*|.*_commit|against_.*|target.*|.*meets_target|ratio_to_baseline)$"
)


def _value(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return str(v).lower() if v is not None else "null"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return f"{len(v)} samples"
        return ", ".join(_value(x) for x in v)
    if isinstance(v, dict):
        return ", ".join(f"{k} {_value(x)}" for k, x in v.items())
    return str(v).replace("|", "\\|")


def _flat(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for k, v in d.items():
        if LEFT_OUT.match(k):
            continue
        if isinstance(v, dict) and not _is_grid(v):
            rows += _flat(v, f"{prefix}{k}.")
        else:
            rows.append((prefix + k, v))
    return rows


def _is_grid(v: Any) -> bool:
    """A dict of dicts of scalars (a row per key): one table."""
    return (
        isinstance(v, dict)
        and len(v) > 0
        and all(isinstance(x, dict) for x in v.values())
        and all(not isinstance(y, dict) for x in v.values() for y in x.values())
    )


def _grid_table(name: str, v: dict[str, dict[str, Any]]) -> str:
    cols: list[str] = []
    for row in v.values():
        cols += [c for c in row if c not in cols and not LEFT_OUT.match(c)]
    head = f"| {name} | " + " | ".join(cols) + " |\n| --- |" + " --- |" * len(cols)
    body = [
        f"| {k} | " + " | ".join(_value(row.get(c, "")) for c in cols) + " |"
        for k, row in v.items()
    ]
    return "\n".join([head, *body])


def _list_table(name: str, v: list[dict[str, Any]]) -> str:
    return _grid_table(name, {str(i): row for i, row in enumerate(v)})


def bench_tables(name: str, results: Path = RESULTS) -> str:
    """The Markdown tables of ``results/NAME.json``: its scalars, then a table per grid."""
    d = json.loads((results / f"{name}.json").read_text())
    meta = [f"{k} {_value(d.pop(k))}" for k in META if isinstance(d.get(k), (str, int))]
    what = d.pop("what", None)
    scalars, tables = [], []
    for key, v in _flat(d):
        if _is_grid(v):
            tables.append(_grid_table(key, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append(_list_table(key, v))
        else:
            scalars.append(f"| `{key}` | {_value(v)} |")
    head = f"*From `bench/results/{name}.json`" + (f": {what}" if what else "")
    out = [head + (f" ({', '.join(meta)})" if meta else "") + ".*\n"]
    if scalars:
        out.append("| key | value |\n| --- | --- |\n" + "\n".join(scalars))
    out += tables
    return "\n\n".join(out) + "\n"


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    """Replace each marker by the tables of its JSON file."""
    return MARKER.sub(lambda m: bench_tables(m.group(1)), markdown)
