"""The results table of a study: append-only part files while it runs, ``runs.parquet`` after.

One row per run: ``index``, ``point`` (grid point), ``draw``, ``seed``, each factor value as its
own column (named by its path; a list of numbers gets one column per entry, ``path[i]``),
``status``, ``error``, every metric of :func:`quadmpc.sim.run.metrics.compute` (nested ones with
dotted names, ``violations_act.count``) and ``run_wall_s`` (the whole run, set-up included).
Every part and ``runs.parquet`` have one schema: each column has one type whatever its rows
hold (a metric's as :class:`quadmpc.sim.run.metrics.Metrics` declares it, a factor's from every
value it can take), so that readers can read the parts, or several studies, as one table.

Why part files (a Parquet dataset folder, ``runs.parts/``) and not one file rewritten per
batch: a batch then costs time in proportion to its own rows, not to the rows so far (a study
used to cost time quadratic in its runs), and pyarrow, DuckDB and polars all read a folder of
Parquet files as one table without any server or extra dependency (SQLite or DuckDB as the
store would add a dependency, a single writer process and a format the other readers do not
open directly). How it works:

- Rows arrive from the engine as small dicts and are turned into Arrow record batches at once
  (:meth:`Table.add`); nothing keeps a dict per row. The pending batches are written as one
  part file when :data:`FLUSH_INTERVAL_S` has passed since the last write (or
  :data:`FLUSH_ROWS` rows are pending), and always at the end and when the study stops on an
  exception (Ctrl-C, SIGTERM, a write error).
- A part is written atomically: a temporary sibling ``.runs.part-*.parquet.tmp`` in the study
  folder (outside ``runs.parts/``, so that no glob of that folder sees it), fsync, then
  ``os.replace`` into ``runs.parts/``. A reader sees whole parts only, hence whole rows.
- Parts are merged as they accumulate (:data:`MERGE_FANIN` parts of one tier into one of the
  next, so a row is rewritten O(log n) times and the folder holds a few dozen files). A merged
  part names the parts it replaces in its metadata; they are removed right after it is in
  place, and a loader ignores any that a crash left.
- While ``runs.parts/`` holds parts it holds ALL the rows of the study: when a study is
  resumed, the existing ``runs.parquet`` is hard-linked (or copied) into it as the first part.
- At the end (and at the start of ``--resume``) the parts are compacted: read, sorted by
  ``index``, written atomically as ``runs.parquet``, then removed. A crash at any point leaves
  either the parts (the rows in them are the table) or ``runs.parquet`` alone.
- SIGKILL loses the runs in flight and the rows still pending (at most the last
  :data:`FLUSH_INTERVAL_S` of results).

Every file carries the study's digest in its Parquet metadata (:data:`DIGEST_KEY`): ``--resume``
refuses a table, or a part, that is another study's.

How a row's values become columns is :mod:`quadmpc.sim.studies.columns`'s; the atomic and the
sorted writes of a file are :mod:`quadmpc.sim.studies.parquet_files`'s.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from quadmpc.errors import QuadmpcError
from quadmpc.sim.studies.columns import _column, factor_columns
from quadmpc.sim.studies.options import about
from quadmpc.sim.studies.parquet_files import (
    _concat,
    _remove_folder,
    _write_atomically,
    _write_sorted,
)
from quadmpc.sim.studies.summary import FINISHED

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

REPLACES_KEY = b"quadmpc.replaces"
"""The metadata key of a merged part: a JSON list of the part file names it replaces."""

PARTS_DIR = "runs.parts"
"""The study folder's dataset folder of part files while a study runs."""

FLUSH_INTERVAL_S = 1.0
"""Pending rows are written as a part at most this long after the previous part [s]."""

FLUSH_ROWS = 50_000
"""... or as soon as this many rows are pending."""

BATCH_ROWS = 512
"""Rows from the engine become one Arrow record batch per this many (or at a flush)."""

MERGE_FANIN = 8
"""This many parts of one tier are merged into one part of the next tier."""

MAX_WRITES_QUEUED = 2
"""Parts handed to the writer thread and not yet written, at most (then the driver waits)."""

_PART = re.compile(r"part-(\d{8})-t(\d+)\.parquet")


class TableError(QuadmpcError):
    """``runs.parquet`` cannot be read, or its rows are not this study's (``--resume``)."""


class Table:
    """The rows of a study: part files while it runs (:mod:`this module's docstring <.store>`),
    ``runs.parquet`` once compacted. Only the set of indices done is kept in memory."""

    def __init__(
        self,
        path: Path,
        digest: str,
        metric_names: list[str],
        types: dict[str, pa.DataType] | None = None,
    ) -> None:
        self.path = Path(path)
        self.digest = digest
        self.metric_names = list(metric_names)
        self.types: dict[str, pa.DataType] = dict(types or {})
        self.factor_names: list[str] = []
        self.done: set[int] = set()
        """Indices with a row (a set of ints: about 60 bytes per run)."""
        self.with_result: set[int] = set()
        """Indices of the rows loaded whose run finished with a result (``scenario`` set)."""
        self.failed = 0
        self.pending: list[pa.RecordBatch] = []
        self._rows: list[dict[str, Any]] = []  # at most BATCH_ROWS, then a record batch
        self.pending_rows = 0
        self._last_flush = time.monotonic()
        self._seq = 0
        self._writes: list[Any] = []  # futures of the writer thread, oldest first
        self._writer: Any = None

    @property
    def parts(self) -> Path:
        """The parts folder, beside ``runs.parquet``."""
        return self.path.parent / PARTS_DIR

    # ------------------------------------------------------------------ reading
    def _files(self) -> tuple[list[Path], set[str]]:
        """The part files to read (in order) and those that a merged part replaces."""
        try:
            names = sorted(e.name for e in self.parts.iterdir() if _PART.fullmatch(e.name))
        except OSError:
            return [], set()
        replaced: set[str] = set()
        for n in names:
            meta = _read(pq.read_schema, self.parts / n).metadata or {}
            try:
                replaced |= set(json.loads(meta.get(REPLACES_KEY, b"[]")))
            except (ValueError, TypeError) as exc:
                raise _DamagedError(self.parts / n, exc) from None
        return [self.parts / n for n in names if n not in replaced], replaced

    def read(self, check_digest: bool = False, columns: list[str] | None = None) -> pa.Table:
        """Every row (of ``columns`` that exist; None: all): the parts when there are any, else
        ``runs.parquet`` (empty if none)."""
        files, _ = self._files()
        if not files:
            files = [self.path] if self.path.exists() else []
        tables = []
        for f in files:
            if columns is None:
                t = _read(pq.read_table, f)
            else:
                have = _read(pq.read_schema, f).names
                t = _read(pq.read_table, f, columns=[c for c in columns if c in have])
            if check_digest:
                digest = (t.schema.metadata or {}).get(DIGEST_KEY, b"").decode(errors="replace")
                if digest != self.digest:
                    raise _ForeignError(f)
            tables.append(t)
        if not tables:
            return self.empty()
        return _concat(tables)

    def load(self, total: int | None = None) -> None:
        """Read which rows are done (for --resume).

        With ``total`` (the study's number of runs) the table must belong to this study: the
        digest in every file's metadata is :attr:`digest`, and every ``index`` is in
        ``0..total-1`` and appears once. A file that cannot be read, or fails these checks, is
        a :class:`TableError` (one line naming the file and what to do); nothing is loaded then.
        """
        what = "move it away (or restore it) to run the study again, or give another --out"
        where = self.path
        try:
            files = self._files()[0]
            if not self.path.exists() and not files:
                return
            where = self.parts if files else self.path
            cols = _read(pq.read_schema, files[0] if files else self.path).names
            wanted = [*ID_COLUMNS, "status", "scenario"]  # not every metric of 10^6 rows
            t = self.read(check_digest=total is not None, columns=wanted)
            missing = [c for c in (*ID_COLUMNS, "status") if c not in cols]
            if missing:
                raise ValueError(f"no column {missing[0]!r}")
            indices = t.column("index")
        except _ForeignError as exc:
            raise TableError(
                f": {exc.file} holds the rows of another study (its digest is not "
                f"this study's, which study.json names); {what}",
                **about("resume"),
            ) from None
        except _DamagedError as exc:
            why = " ".join(str(exc.error).split())[:200] or type(exc.error).__name__
            if exc.file.parent == self.parts:
                todo = (
                    f"move it out of {PARTS_DIR}/ (--resume then runs its runs again), or give "
                    "another --out"
                )
            else:
                todo = what
            raise TableError(
                f": cannot read {exc.file} ({why}): it is damaged or not a part of a "
                f"study table; {todo}",
                **about("resume"),
            ) from None
        except (pa.ArrowException, OSError, ValueError) as exc:
            why = " ".join(str(exc).split())[:200] or type(exc).__name__
            raise TableError(
                f": cannot read {where} ({why}): it is damaged or not a study table; {what}",
                **about("resume"),
            ) from None
        idx = np.asarray(indices.fill_null(-1).to_numpy(zero_copy_only=False))
        if total is not None and len(idx):
            bad = idx[(idx < 0) | (idx >= total)]
            if len(bad):
                raise TableError(
                    f": {where} has a row with index {int(bad[0])!r}, outside this "
                    f"study's 0..{total - 1}; {what}",
                    **about("resume"),
                )
            u, counts = np.unique(idx, return_counts=True)
            if np.any(counts > 1):
                raise TableError(
                    f": {where} has two rows with index {int(u[counts > 1][0])}; {what}",
                    **about("resume"),
                )
        self.done = set(idx.tolist())
        if "scenario" in cols:
            has = pc.is_valid(t.column("scenario")).to_numpy(zero_copy_only=False)
            self.with_result = set(idx[has].tolist())

        fin = pc.is_in(t.column("status"), pa.array(FINISHED)).to_numpy(zero_copy_only=False)
        self.failed = int(len(fin) - np.count_nonzero(fin))
        first = cols.index("seed") + 1
        self.factor_names = list(cols[first : cols.index("status")])
        schema = pq.read_schema(files[0] if files else self.path)
        for name in cols:
            if schema.field(name).type != pa.null():
                self.types.setdefault(name, schema.field(name).type)

    # ------------------------------------------------------------------ writing
    def add_factor_names(self, factors: dict[str, Any]) -> None:
        """Register factor columns (in the study's order) before any row arrives."""
        for k in factor_columns(factors):
            if k not in self.factor_names:
                self.factor_names.append(k)

    def columns(self, extra: Iterable[str] = ()) -> list[str]:
        names = [*ID_COLUMNS, *self.factor_names, "status", "error", *self.metric_names]
        names = [n for n in dict.fromkeys(names) if n != "run_wall_s"]
        seen = set(names)
        for k in extra:  # metrics that the probe run did not have
            if k not in seen and k != "run_wall_s":
                names.append(k)
                seen.add(k)
        return [*names, "run_wall_s"]

    def empty(self) -> pa.Table:
        cols = self.columns()
        t = pa.table({c: pa.array([], self.types.get(c, pa.null())) for c in cols})
        return t.replace_schema_metadata({DIGEST_KEY: self.digest})

    def add(self, rows: list[dict[str, Any]], specs: list[Any] | None = None) -> None:
        """Rows from the engine, written by :meth:`maybe_flush`. They are turned into one
        record batch (column by column) per :data:`BATCH_ROWS` rows: until then at most that
        many small dicts wait (one Arrow array per column per batch of 8 rows cost 60 % of the
        driver's time). The identity and factor columns come from ``specs`` (objects with
        ``index, point, draw, seed, factors``), or without them from each row's own ``point``,
        ``draw``, ``seed`` and ``factors`` (what :func:`.engine.execute` returns)."""
        if not rows:
            return

        if specs is not None:
            rows = [
                {**r, **{k: getattr(s, k) for k in ID_COLUMNS}, "factors": s.factors}
                for r, s in zip(rows, specs, strict=True)
            ]
        self._rows.extend(rows)
        self.pending_rows += len(rows)
        for r in rows:
            self.done.add(r["index"])
        self.failed += sum(r["status"] not in FINISHED for r in rows)
        if len(self._rows) >= BATCH_ROWS:
            self._batch()

    def _batch(self) -> None:
        """The waiting rows as one record batch in :attr:`pending`."""
        rows, self._rows = self._rows, []
        if not rows:
            return
        data: dict[str, list[Any]] = {k: [r[k] for r in rows] for k in ID_COLUMNS}
        fcs = [factor_columns(r["factors"]) for r in rows]
        for fc in fcs:
            for k in fc:
                if k not in self.factor_names:
                    self.factor_names.append(k)
        for k in self.factor_names:
            data[k] = [fc.get(k) for fc in fcs]
        data["status"] = [r["status"] for r in rows]
        data["error"] = [r.get("error", "") for r in rows]
        keys: dict[str, None] = {}
        for r in rows:
            keys.update(dict.fromkeys(r))
        cols = self.columns(k[7:] for k in keys if k.startswith("metric."))
        for k in cols:
            if k not in data and k != "run_wall_s":
                data[k] = [r.get("metric." + k) for r in rows]
        data["run_wall_s"] = [r.get("run_wall_s", math.nan) for r in rows]
        arrays = []
        for c in cols:
            a = _column(data[c], self.types.get(c))
            known = self.types.get(c)
            if known is None or known == pa.null():
                if a.type != pa.null():
                    self.types[c] = a.type
            elif a.type != known:  # a wider type than seen before (int -> float)
                self.types[c] = a.type
            arrays.append(a)
        self.pending.append(pa.RecordBatch.from_arrays(arrays, names=cols))

    def maybe_flush(self) -> bool:
        """Write the pending rows if :data:`FLUSH_INTERVAL_S` has passed or
        :data:`FLUSH_ROWS` are pending; whether a part was written."""
        due = time.monotonic() - self._last_flush >= FLUSH_INTERVAL_S
        if self.pending_rows and (due or self.pending_rows >= FLUSH_ROWS):
            self.flush()
            return True
        return False

    def _pending_table(self) -> pa.Table:
        cols = self.columns(c for b in self.pending for c in b.schema.names)
        tables = []
        for b in self.pending:
            t = pa.Table.from_batches([b])
            if b.schema.names != cols:  # a column that came later (a new metric): nulls here
                have = set(b.schema.names)
                for c in cols:
                    if c not in have:
                        t = t.append_column(c, pa.nulls(len(t), self.types.get(c, pa.null())))
                t = t.select(cols)
            tables.append(t)
        t = _concat(tables)
        # one type per column in every part (a column all null so far gets its known type)
        schema = pa.schema([(c, self.types.get(c, t.schema.field(c).type)) for c in cols])
        if schema != t.schema:
            try:
                t = t.cast(schema)
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                pass
        return t.replace_schema_metadata({DIGEST_KEY: self.digest})

    def _next_name(self, tier: int) -> str:
        if self._seq == 0:
            try:
                found = (_PART.fullmatch(e.name) for e in self.parts.iterdir())
                seqs = [int(m.group(1)) for m in found if m]
            except OSError:
                seqs = []
            self._seq = max(seqs, default=0)
        self._seq += 1
        return f"part-{self._seq:08d}-t{tier}.parquet"

    def flush(self, wait: bool = False) -> None:
        """Hand the pending rows to the writer thread, which writes them as one part file
        (atomically) and merges parts if due; ``wait``: until every write is done.

        The writes (Parquet encoding, fsync, rename) run on one thread of their own, so that
        the driver goes on collecting rows while the disk syncs (an fsync took 0.3-0.8 s on a
        busy disk here); at most :data:`MAX_WRITES_QUEUED` parts wait, then the driver waits.
        A write error is raised here, at the next flush."""
        self._last_flush = time.monotonic()
        self._raise_failed()
        self._batch()
        if self.pending:
            t = self._pending_table()
            self.pending, self.pending_rows = [], 0
            if self._writer is None:
                from concurrent.futures import ThreadPoolExecutor

                self._writer = ThreadPoolExecutor(1, thread_name_prefix="quadmpc-parts")
            self._writes.append(self._writer.submit(self._write_part, t))
        while self._writes and (wait or len(self._writes) > MAX_WRITES_QUEUED):
            self._writes.pop(0).result()  # raises the write's error
        self._raise_failed()

    def _raise_failed(self) -> None:
        while self._writes and self._writes[0].done():
            self._writes.pop(0).result()

    def _write_part(self, t: pa.Table) -> None:
        self.parts.mkdir(parents=True, exist_ok=True)
        _write_atomically(t, self.parts / self._next_name(0), self.path.parent)
        self._merge()

    def close(self) -> None:
        """Wait for the writes in progress (their errors are not raised) and end the thread."""
        for f in self._writes:
            f.exception()
        self._writes = []
        if self._writer is not None:
            self._writer.shutdown(wait=True)
            self._writer = None

    def _merge(self) -> None:
        """Merge :data:`MERGE_FANIN` parts of the lowest full tier into one of the next tier."""
        files, replaced = self._files()
        for n in replaced:  # what a crash between a merge and its clean-up left
            (self.parts / n).unlink(missing_ok=True)
        by_tier: dict[int, list[Path]] = {}
        for f in files:
            m = _PART.fullmatch(f.name)
            if m and int(m.group(1)) > 0:  # part 0 (a resumed study's table) stays
                by_tier.setdefault(int(m.group(2)), []).append(f)
        for tier in sorted(by_tier):
            group = by_tier[tier]
            if len(group) < MERGE_FANIN:
                continue
            t = _concat([pq.read_table(f) for f in group])
            meta = {DIGEST_KEY: self.digest, REPLACES_KEY: json.dumps([f.name for f in group])}
            _write_atomically(
                t.replace_schema_metadata(meta),
                self.parts / self._next_name(tier + 1),
                self.path.parent,
            )
            for f in group:
                f.unlink(missing_ok=True)
            return self._merge()
        return None

    def start(self) -> None:
        """Before the first new row: compact leftover parts into ``runs.parquet``, then (when
        it exists) link it into the parts folder as part 0, so that the parts hold every row
        while the study runs. A fresh study writes nothing here."""
        if self._files()[0]:
            self.compact()
        if self.path.exists():
            self.parts.mkdir(parents=True, exist_ok=True)
            first = self.parts / "part-00000000-t0.parquet"
            try:
                os.link(self.path, first)
            except OSError:  # no hard links here: a copy, atomically
                _write_atomically(pq.read_table(self.path), first, self.path.parent)
        self._last_flush = time.monotonic()

    def compact(self, write_empty: bool = True) -> None:
        """The parts (if any) as ``runs.parquet``, sorted by ``index``; the parts removed.
        Without parts and without ``runs.parquet``: an empty table is written with
        ``write_empty`` (a study that ended), nothing without (a study stopped before its first
        row: its folder is then one that holds nothing computed)."""
        try:
            self.flush(wait=True)
        finally:
            self.close()
        files, replaced = self._files()
        if not files:
            for n in replaced:
                (self.parts / n).unlink(missing_ok=True)
            _remove_folder(self.parts)
            if write_empty and not self.path.exists():
                self.path.parent.mkdir(parents=True, exist_ok=True)
                _write_atomically(self.empty(), self.path, self.path.parent)
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        meta = {DIGEST_KEY: self.digest}
        _write_sorted(files, self.path, self.path.parent, meta, self.types)
        for f in [*files, *(self.parts / n for n in replaced)]:
            f.unlink(missing_ok=True)
        _remove_folder(self.parts)
        pa.default_memory_pool().release_unused()  # the chunks' memory back to the system

    def write(self) -> None:
        """Flush and compact: ``runs.parquet`` holds every row."""
        self.compact()


class _ForeignError(Exception):
    def __init__(self, file: Path) -> None:
        self.file = file


class _DamagedError(OSError):
    """A file of the table that cannot be read: which one, and the reader's error (an
    OSError: found while the study writes, it stops it as a write error does, exit 1)."""

    def __init__(self, file: Path, error: BaseException) -> None:
        super().__init__(f"{file}: {error}")
        self.file, self.error = file, error


def _read(reader: Any, f: Path, **kw: Any) -> Any:
    """``reader(f, **kw)`` (a pyarrow reader); a file it cannot read is a :class:`_DamagedError`
    naming it."""
    try:
        return reader(f, **kw)
    except (pa.ArrowException, OSError) as exc:
        raise _DamagedError(f, exc) from None


def read_table(folder: Path) -> pa.Table:
    """``runs.parquet`` of a study folder."""
    return pq.read_table(Path(folder) / "runs.parquet")


READ_ATTEMPTS = 50
""":func:`read_partial` lists and reads the parts again at most this many times."""


def read_partial(folder: Path) -> pa.Table:
    """Every row a study has written so far, while it runs or after (the parts, or
    ``runs.parquet``), read as a reader outside the study can read them safely: the parts
    listed, those that a merged part replaces left out (so no row twice: a merge adds its part
    before it removes the parts it replaces), all read as one dataset; listed and read again
    when a part was merged away between the two (``FileNotFoundError``); ``runs.parquet`` when
    there are no parts (the study ended, also meanwhile)."""
    # imported on use, for import cost: pyarrow
    import pyarrow.dataset as ds

    folder = Path(folder)
    parts = folder / PARTS_DIR
    attempt = 0
    while True:
        try:
            names = sorted(e.name for e in parts.iterdir() if _PART.fullmatch(e.name))
        except FileNotFoundError:
            names = []
        if not names:
            return pq.read_table(folder / "runs.parquet")
        try:
            replaced: set[str] = set()
            for n in names:
                meta = pq.read_schema(parts / n).metadata or {}
                replaced |= set(json.loads(meta.get(REPLACES_KEY, b"[]")))
            files = [str(parts / n) for n in names if n not in replaced]
            return ds.dataset(files, format="parquet").to_table()
        except FileNotFoundError:
            attempt += 1
            if attempt >= READ_ATTEMPTS:
                raise
            time.sleep(0.02)
