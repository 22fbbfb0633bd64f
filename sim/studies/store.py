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

from quadmpc.mpc.errors import QuadmpcError

TIMING_COLUMNS = (
    "wall_s",
    "real_time_factor",
    "qp_median_us",
    "qp_p99_us",
    "controller_median_us",
    "controller_p99_us",
    "run_wall_s",
)
"""Columns that measure time: they differ between two runs of the same study."""

ID_COLUMNS = ("index", "point", "draw", "seed")

DIGEST_KEY = b"quadmpc.study_digest"
"""The parquet metadata key that holds the digest of the study that wrote the table."""


class TableError(QuadmpcError):
    """``runs.parquet`` cannot be read, or its rows are not this study's (``--resume``)."""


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

    def load(self, total: int | None = None) -> None:
        """Read the rows already on disk (for --resume).

        With ``total`` (the study's number of runs) the table must belong to this study: the
        digest in its metadata is :attr:`digest`, and every ``index`` is in ``0..total-1`` and
        appears once. A file that cannot be read, or fails these checks, is a :class:`TableError`
        (one line naming the file and what to do); nothing is loaded then.
        """
        if not self.path.exists():
            return
        what = "move it away (or restore it) to run the study again, or give another --out"
        try:
            t = pq.read_table(self.path)
            cols = t.column_names
            missing = [c for c in (*ID_COLUMNS, "status") if c not in cols]
            if missing:
                raise ValueError(f"no column {missing[0]!r}")
            indices = t.column("index").to_pylist()
        except (pa.ArrowException, OSError, ValueError) as exc:
            why = " ".join(str(exc).split())[:200] or type(exc).__name__
            raise TableError(
                f"--resume: cannot read {self.path} ({why}): it is damaged or not a study "
                f"table; {what}"
            ) from None
        if total is not None:
            digest = (t.schema.metadata or {}).get(DIGEST_KEY, b"").decode(errors="replace")
            if digest != self.digest:
                raise TableError(
                    f"--resume: {self.path} holds the rows of another study (its digest is not "
                    f"this study's, which study.json names); {what}"
                )
            seen: set[int] = set()
            for i in indices:
                if not isinstance(i, int) or not 0 <= i < total:
                    raise TableError(
                        f"--resume: {self.path} has a row with index {i!r}, outside this "
                        f"study's 0..{total - 1}; {what}"
                    )
                if i in seen:
                    raise TableError(f"--resume: {self.path} has two rows with index {i}; {what}")
                seen.add(i)
        for r in t.to_pylist():
            self.rows[int(r["index"])] = r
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
        return t.replace_schema_metadata({DIGEST_KEY: self.digest})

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
