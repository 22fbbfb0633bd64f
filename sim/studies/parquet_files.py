"""The Parquet files of a study's table: written atomically (a temporary sibling, fsync,
rename), and merged sorted by ``index`` one range of indices at a time
(:mod:`quadmpc.sim.studies.store`)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


SORT_CHUNK_ROWS = 65_536
"""A table is written sorted this many rows at a time (one row group each): the sorted copy
is never whole in memory."""


def _write_atomically(
    table: pa.Table, path: Path, tmp_dir: Path, sort_by: str | None = None
) -> None:
    """Write ``table`` to ``path`` through a temporary file in ``tmp_dir``, fsync, rename;
    with ``sort_by`` its rows in the order of that column."""
    fd, tmp = tempfile.mkstemp(prefix=".runs.", suffix=".parquet.tmp", dir=tmp_dir)
    try:
        with os.fdopen(fd, "wb") as fh:
            if sort_by is None or table.num_rows == 0:
                # row groups of SORT_CHUNK_ROWS: their index statistics let compact() read
                # one range of indices at a time
                pq.write_table(table, fh, row_group_size=SORT_CHUNK_ROWS)
            else:
                order = pc.sort_indices(table[sort_by])
                with pq.ParquetWriter(fh, table.schema) as w:
                    for k in range(0, table.num_rows, SORT_CHUNK_ROWS):
                        w.write_table(table.take(order[k : k + SORT_CHUNK_ROWS]))
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _concat(tables: list[pa.Table]) -> pa.Table:
    return pa.concat_tables(tables, promote_options="permissive")


def _write_sorted(
    files: list[Path],
    path: Path,
    tmp_dir: Path,
    meta: dict[str, str],
    types: dict[str, pa.DataType] | None = None,
) -> None:
    """The rows of ``files`` as one Parquet file at ``path``, sorted by ``index``, written
    atomically (as :func:`_write_atomically`) one range of SORT_CHUNK_ROWS index values at a
    time: each range is read from the files through their row groups' statistics, so the whole
    table is never in memory (a 10^6-run study's table is several hundred MB). A column that
    is null-typed in every file (a part written before its type was declared) gets its type
    from ``types``."""
    schema = _concat([pq.read_schema(f).empty_table() for f in files]).schema
    known = types or {}
    schema = pa.schema(
        [
            f.with_type(known[f.name]) if f.type == pa.null() and f.name in known else f
            for f in schema
        ],
        metadata=meta,
    )
    bounds = [pq.read_table(f, columns=["index"])["index"] for f in files]
    lows = [pc.min(b).as_py() for b in bounds if len(b)]
    highs = [pc.max(b).as_py() for b in bounds if len(b)]
    del bounds
    fd, tmp = tempfile.mkstemp(prefix=".runs.", suffix=".parquet.tmp", dir=tmp_dir)
    try:
        with os.fdopen(fd, "wb") as fh:
            with pq.ParquetWriter(fh, schema) as w:
                if not lows:
                    w.write_table(schema.empty_table())
                a, top = (min(lows), max(highs)) if lows else (0, -1)
                while a <= top:
                    b = a + SORT_CHUNK_ROWS
                    window = [("index", ">=", a), ("index", "<", b)]
                    pieces = [pq.read_table(f, filters=window) for f in files]
                    t = _concat([schema.empty_table(), *pieces]).select(schema.names)
                    t = t.cast(schema).take(pc.sort_indices(t["index"]))
                    if t.num_rows:
                        w.write_table(t)
                    a = b
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _remove_folder(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:  # absent, or holds something else
        pass
