"""Reading a flight from a file: timed positions (and optionally their derivatives and yaw).

The file is CSV (read by ``pyarrow.csv``) or Parquet (``pyarrow.parquet``), chosen by its suffix
(``.csv``; ``.parquet`` or ``.pq``), with one row per sample and these columns (SI units, world
frame, z up; the header names them, in any order):

- ``t`` [s], ``x``, ``y``, ``z`` [m]: required;
- ``yaw_deg`` [deg]: optional, the heading (angle of the body x axis about world z);
- ``vx``, ``vy``, ``vz`` [m/s] and ``ax``, ``ay``, ``az`` [m/s^2]: optional, each group of three
  all together or not at all.

Every value must be a finite number; times must increase strictly, from 0 s to at most
:data:`~quadmpc.sim.run.scenarios.MAX_DURATION`, in steps of at least
:data:`~quadmpc.sim.run.scenarios.MIN_STEP` (the shortest physics step: no run samples its
reference more finely, and a shorter step is a clock in the wrong unit, whose spline would give
the controllers absurd velocities), without a gap (a step more than :data:`GAP_FACTOR` times the
file's median step: the spline through the samples would be unfounded there). At least 2 rows.
Errors name the row (the data rows are counted from 1, the header not counted; for CSV also the
line of the file) and the column.

Reading is vectorised (pyarrow's readers, numpy checks): a Python loop runs only to locate a bad
cell once the vectorised check has found that there is one.
"""

from __future__ import annotations

import csv
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadmpc.errors import ConfigError

REQUIRED = ("t", "x", "y", "z")
VELOCITY = ("vx", "vy", "vz")
ACCELERATION = ("ax", "ay", "az")
YAW = "yaw_deg"
COLUMNS = (*REQUIRED, YAW, *VELOCITY, *ACCELERATION)

GAP_FACTOR = 10.0
"""A time step more than this many times the median step of the file is a gap (an error)."""

MAX_YAW_DEG = 3600.0
"""Largest |yaw_deg| [deg], as for ``[reference] yaw_deg``."""

_SUFFIXES = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}


@dataclass(frozen=True)
class FlightSamples:
    """The validated samples of a flight file, arrays read-only.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Times [s], strictly increasing.
    position : ndarray, shape (n, 3)
        [m], world frame, z up.
    velocity, acceleration : ndarray, shape (n, 3), or None
        [m/s], [m/s^2], when the file has the columns.
    yaw_deg : ndarray, shape (n,), or None
        Heading [deg], when the file has the column.
    digest : str
        SHA-256 of the file's bytes.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray | None
    acceleration: np.ndarray | None
    yaw_deg: np.ndarray | None
    digest: str


class _Where:
    """Names a row of the file in messages: ``row 3 (line 4)`` for CSV, ``row 3`` otherwise."""

    def __init__(self, path: Path, kind: str) -> None:
        self.path, self.csv = path, kind == "csv"

    def row(self, i: int, column: str) -> str:
        """Data row ``i`` (0-based) and ``column``, as the message's prefix."""
        line = f" (line {i + 2})" if self.csv else ""
        return f"reference.path: {self.path}, row {i + 1}{line}, column {column}"

    def header(self) -> str:
        return f"reference.path: {self.path}, " + ("header (line 1)" if self.csv else "schema")


def _error(where: str, what: str) -> ConfigError:
    return ConfigError(f"{where}: {what}")


def _ragged_line(path: Path) -> tuple[int, int, int] | None:
    """(line, fields, header fields) of the first CSV line whose field count differs from the
    header's (only after pyarrow has refused the file), or None."""
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            head = next(reader, None)
            if head is None:
                return None
            for fields in reader:
                if fields and len(fields) != len(head):
                    return reader.line_num, len(fields), len(head)
    except (OSError, UnicodeDecodeError, csv.Error):
        return None
    return None


def _read_table(path: Path, kind: str) -> object:
    """The file as a pyarrow Table (CSV: empty lines kept as rows, so rows map to lines)."""
    # imported on use, for import cost: pyarrow
    import pyarrow as pa

    try:
        if kind == "csv":
            # imported on use, for import cost: pyarrow
            import pyarrow.csv as pacsv

            return pacsv.read_csv(
                path,
                parse_options=pacsv.ParseOptions(ignore_empty_lines=False),
                # only an empty cell is missing; "nan" is read as the number NaN (and refused)
                convert_options=pacsv.ConvertOptions(null_values=[""]),
            )
        # imported on use, for import cost: pyarrow
        import pyarrow.parquet as pq

        return pq.read_table(path)
    except FileNotFoundError:
        raise ConfigError(f"reference.path: no such file {path}") from None
    except OSError as exc:  # pyarrow raises OSError subclasses for unreadable files too
        if isinstance(exc, pa.ArrowException):
            raise ConfigError(f"reference.path: {path} is not a Parquet file ({exc})") from None
        raise ConfigError(f"reference.path: cannot read {path}: {exc.strerror or exc}") from None
    except pa.ArrowInvalid as exc:
        text = str(exc)
        if "Empty CSV file" in text:
            raise ConfigError(f"reference.path: {path} is empty (no header, no rows)") from None
        bad = _ragged_line(path) if kind == "csv" else None
        if bad is not None:
            line, got, want = bad
            raise ConfigError(
                f"reference.path: {path}, row {line - 1} (line {line}): {got} fields, the "
                f"header has {want} columns"
            ) from None
        first = text.splitlines()[0] if text else type(exc).__name__
        raise ConfigError(f"reference.path: {path} cannot be read as {kind}: {first}") from None


def _column(table: object, name: str, where: _Where) -> np.ndarray:
    """Column ``name`` as float64, every cell a finite number (else the first bad row)."""
    # imported on use, for import cost: pyarrow
    import pyarrow as pa
    import pyarrow.compute as pc

    col = table.column(name)  # type: ignore[attr-defined]
    typ = col.type
    if col.null_count:
        i = int(np.flatnonzero(pc.is_null(col).to_numpy(zero_copy_only=False))[0])
        raise _error(where.row(i, name), "empty cell (every value must be a number)")
    if pa.types.is_integer(typ) or pa.types.is_floating(typ):
        arr = col.to_numpy().astype(float, copy=False)
    elif pa.types.is_null(typ):  # a header only: no rows at all (caught before), or all empty
        raise _error(where.row(0, name), "empty cell (every value must be a number)")
    else:
        values = col.to_pylist()
        for i, v in enumerate(values):  # only to name the first cell that is not a number
            try:
                float(v)
            except (TypeError, ValueError):
                raise _error(where.row(i, name), f"{v!r} is not a number") from None
        raise _error(where.header(), f"column {name} holds {typ} values, not numbers")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise _error(where.row(i, name), f"{arr[i]} (every value must be a finite number)")
    return arr


def read(path: Path, max_time: float, max_position: float, min_step: float) -> FlightSamples:
    """Read and check a flight file (see the module docstring); a ConfigError naming the row
    and the column otherwise.

    Parameters
    ----------
    path : Path
        The file (.csv, .parquet or .pq).
    max_time : float
        Latest time [s] a sample may have.
    max_position : float
        Largest |coordinate| [m] a sample may have.
    min_step : float
        Shortest time step [s] between two rows.
    """
    path = Path(path)
    kind = _SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise ConfigError(
            f"reference.path: {path}: unknown file type {path.suffix!r}; use .csv, .parquet or .pq"
        )
    table = _read_table(path, kind)
    where = _Where(path, kind)
    names = [str(n).strip() for n in table.column_names]  # type: ignore[attr-defined]
    for n in names:
        if names.count(n) > 1:
            raise _error(where.header(), f"column {n!r} appears {names.count(n)} times")
    unknown = [n for n in names if n not in COLUMNS]
    if unknown:
        raise _error(
            where.header(),
            f"unknown column {unknown[0]!r}; the columns are {', '.join(COLUMNS)} "
            "(t, x, y, z required)",
        )
    missing = [n for n in REQUIRED if n not in names]
    if missing:
        raise _error(
            where.header(),
            f"no column {missing[0]!r}; needed: {', '.join(REQUIRED)} "
            f"(optional: {', '.join(COLUMNS[4:])})",
        )
    for group in (VELOCITY, ACCELERATION):
        have = [n for n in group if n in names]
        if have and len(have) < 3:
            lack = next(n for n in group if n not in names)
            raise _error(
                where.header(),
                f"no column {lack!r}: {', '.join(group)} come together (or none of them)",
            )
    table = table.rename_columns(names)  # type: ignore[attr-defined]
    n = table.num_rows  # type: ignore[attr-defined]
    if kind == "csv" and n:
        # blank lines at the end of a CSV file are not rows (empty lines are kept as rows,
        # all cells missing, so that row numbers match lines; only the trailing ones go)
        import pyarrow.compute as pc

        full = np.zeros(n, dtype=bool)
        for name in names:
            full |= pc.is_valid(table.column(name)).to_numpy(zero_copy_only=False)
        kept = np.flatnonzero(full)
        n = int(kept[-1]) + 1 if kept.size else 0
        table = table.slice(0, n)  # type: ignore[attr-defined]
    if n == 0:
        raise ConfigError(f"reference.path: {path} has no data rows (only a header)")
    if n < 2:
        raise ConfigError(f"reference.path: {path} has 1 data row; at least 2 are needed")
    cols = {name: _column(table, name, where) for name in names}
    t = cols["t"]
    if t[0] < 0:
        raise _error(where.row(0, "t"), f"{t[0]:g} s; times must be >= 0 s (the run starts at 0)")
    late = np.flatnonzero(t > max_time)
    if late.size:
        i = int(late[0])
        raise _error(
            where.row(i, "t"),
            f"{t[i]:g} s; times must be <= {max_time:g} s (the longest run); a log's clock "
            "needs its start time subtracted",
        )
    dt = np.diff(t)
    back = np.flatnonzero(dt <= 0)
    if back.size:
        i = int(back[0]) + 1
        what = (
            "repeats the previous row's time" if dt[i - 1] == 0 else "is before the previous row's"
        )
        raise _error(
            where.row(i, "t"),
            f"{t[i]:g} s {what} ({t[i - 1]:g} s); times must increase strictly",
        )
    median = float(np.median(dt))
    # (a relative allowance of 1e-6 for times written in decimal: a step of exactly min_step
    # comes out of np.diff up to about 1e-7 of it short at t = 3600 s)
    short = np.flatnonzero(dt < min_step * (1.0 - 1e-6))
    if short.size:
        i = int(short[0]) + 1
        raise _error(
            where.row(i, "t"),
            f"{t[i]:g} s, a step of {dt[i - 1]:g} s after the previous row ({t[i - 1]:g} s); "
            f"steps must be >= {min_step:g} s (the shortest physics step: no run samples its "
            "reference more finely); a log's clock must be in seconds",
        )
    gaps = np.flatnonzero(dt > GAP_FACTOR * median)
    if gaps.size:
        i = int(gaps[0]) + 1
        raise _error(
            where.row(i, "t"),
            f"a gap: {dt[i - 1]:g} s after the previous row ({t[i - 1]:g} s), more than "
            f"{GAP_FACTOR:g} times the file's median step of {median:g} s",
        )
    pos = np.column_stack([cols[c] for c in ("x", "y", "z")])
    far = np.argwhere(np.abs(pos) > max_position)
    if far.size:
        i, j = (int(v) for v in far[0])
        raise _error(
            where.row(i, "xyz"[j]),
            f"{pos[i, j]:g} m; positions must be within +-{max_position:g} m",
        )
    yaw = cols.get(YAW)
    if yaw is not None:
        big = np.flatnonzero(np.abs(yaw) > MAX_YAW_DEG)
        if big.size:
            i = int(big[0])
            raise _error(
                where.row(i, YAW), f"{yaw[i]:g} deg; yaw_deg must be within +-{MAX_YAW_DEG:g} deg"
            )
    vel = np.column_stack([cols[c] for c in VELOCITY]) if VELOCITY[0] in cols else None
    acc = np.column_stack([cols[c] for c in ACCELERATION]) if ACCELERATION[0] in cols else None
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    arrays = [a for a in (t, pos, vel, acc, yaw) if a is not None]
    for a in arrays:
        a.setflags(write=False)
    return FlightSamples(t, pos, vel, acc, yaw, digest)
