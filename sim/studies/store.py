"""The results table of a study: ``runs.parquet``, rewritten through a rename after every batch.

One row per run: ``index``, ``point`` (grid point), ``draw``, ``seed``, each factor value as its
own column (named by its path; a list of numbers gets one column per entry, ``path[i]``),
``status``, ``error``, every metric of :func:`quadmpc.sim.run.metrics.compute` (nested ones with
dotted names, ``violations_act.count``) and ``run_wall_s`` (the whole run, set-up included).

The file is replaced atomically (a temporary sibling, fsync, ``os.replace``), so a reader, and a
study resumed after a crash, always sees a complete table: a crash loses only the runs of batches
not yet written. The study file's digest is kept in ``study.json`` and in the parquet metadata.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

TIMING_COLUMNS = ("wall_s", "real_time_factor", "qp_median_us", "qp_p99_us", "run_wall_s")
"""Columns that measure time: they differ between two runs of the same study."""

ID_COLUMNS = ("index", "point", "draw", "seed")


def factor_columns(factors: dict[str, Any]) -> dict[str, Any]:
    """Factor values as table columns (lists of numbers spread over ``path[i]``)."""
    out: dict[str, Any] = {}
    for k, v in factors.items():
        if isinstance(v, list) and v and all(isinstance(x, int | float) for x in v):
            out.update({f"{k}[{i}]": x for i, x in enumerate(v)})
        elif isinstance(v, list | dict):
            out[k] = json.dumps(v)
        else:
            out[k] = v
    return out


def _column(values: list[Any]) -> pa.Array:
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed types, e.g. a choice of str and numbers
        return pa.array([None if v is None else json.dumps(v) for v in values])


class Table:
    """All rows of a study in memory (small: metrics only), written as one parquet file."""

    def __init__(self, path: Path, digest: str, metric_names: list[str]) -> None:
        self.path = Path(path)
        self.digest = digest
        self.metric_names = metric_names
        self.rows: dict[int, dict[str, Any]] = {}
        self.factor_names: list[str] = []

    def load(self) -> None:
        """Read the rows already on disk (for --resume)."""
        if not self.path.exists():
            return
        t = pq.read_table(self.path)
        for r in t.to_pylist():
            self.rows[int(r["index"])] = r
        cols = t.column_names
        first = cols.index("seed") + 1
        self.factor_names = list(cols[first : cols.index("status")])

    def add_factor_names(self, factors: dict[str, Any]) -> None:
        """Register factor columns (in the study's order) before any row arrives."""
        for k in factor_columns(factors):
            if k not in self.factor_names:
                self.factor_names.append(k)

    def add(self, row: dict[str, Any], spec: Any) -> None:
        """A row from the engine, with the identity and factor columns of its RunSpec."""
        fc = factor_columns(spec.factors)
        for k in fc:
            if k not in self.factor_names:
                self.factor_names.append(k)
        metrics = {k[len("metric.") :]: v for k, v in row.items() if k.startswith("metric.")}
        self.rows[row["index"]] = {
            **{k: getattr(spec, k) for k in ID_COLUMNS},
            **fc,
            "status": row["status"],
            "error": row.get("error", ""),
            **metrics,
            "run_wall_s": row.get("run_wall_s", math.nan),
        }

    def columns(self) -> list[str]:
        names = [*ID_COLUMNS, *self.factor_names, "status", "error", *self.metric_names]
        seen = set(names)
        for r in self.rows.values():  # metrics that the probe run did not have
            for k in r:
                if k not in seen and k != "run_wall_s":
                    names.append(k)
                    seen.add(k)
        return [*names, "run_wall_s"]

    def arrow(self) -> pa.Table:
        rows = [self.rows[i] for i in sorted(self.rows)]
        cols = self.columns()
        data = {c: _column([r.get(c) for r in rows]) for c in cols}
        t = pa.table(data) if rows else pa.table({c: pa.array([], pa.null()) for c in cols})
        return t.replace_schema_metadata({"quadmpc.study_digest": self.digest})

    def write(self) -> None:
        """Replace runs.parquet with the current rows (atomically)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".runs.", suffix=".parquet.tmp", dir=self.path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                pq.write_table(self.arrow(), fh)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
            os.replace(tmp, self.path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def read_table(folder: Path) -> pa.Table:
    """``runs.parquet`` of a study folder."""
    return pq.read_table(Path(folder) / "runs.parquet")
