"""A study's ``summary.md`` and ``figures/`` from its table, over its Arrow columns (no row
by row loop, no pandas).

Per grid point (all runs without a grid), then per level of each grid and ``choice`` factor
(whatever the value: a number, a vector, a table; a run's level comes from its index): the
count, mean, median, p95 and max of each chosen metric over the runs that finished, the share of
runs with a real-limit violation (``violations_act.count > 0``: the rotors' real thrust outside
the true tilt/thrust limits), the failures; then the worst runs with their factors.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadmpc.sim.studies.spec import VIOLATION_METRIC, Study, value_text

FINISHED = ("ok", "solver_failures")
"""Statuses whose rows carry metrics."""


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.4g}"
    return str(v)


Rows = Any
"""The rows the summary reads: a :class:`pyarrow.Table` (what the driver hands it), or a list
of dicts as :meth:`pyarrow.Table.to_pylist` gives them (turned into a table first)."""


class _Columns:
    """The columns of the results table that the summary reads, as numpy arrays (no Python
    object per row): run index, grid point, finished mask, real-limit violations, metrics."""

    def __init__(self, rows: Rows) -> None:
        # imported on use, for import cost: pyarrow
        import pyarrow as pa
        import pyarrow.compute as pc

        if isinstance(rows, pa.Table):
            t = rows
        else:  # every key of any row a column (a failed run's row has no metrics)
            rows = list(rows)
            keys = dict.fromkeys(k for r in rows for k in r)
            t = pa.table({k: [r.get(k) for r in rows] for k in keys})
        self.table = t
        self.n = t.num_rows
        self.names = set(t.column_names)
        self._metrics: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.index = self._ints("index")
        self.point = self._ints("point")
        if "status" in self.names:
            fin = pc.is_in(t.column("status"), value_set=pa.array(FINISHED))
            self.finished = fin.fill_null(False).to_numpy(zero_copy_only=False).astype(bool)
        else:
            self.finished = np.zeros(self.n, dtype=bool)
        # a run violated a real limit when its count is there and not 0 (NaN counts too)
        count, there = self.metric(VIOLATION_METRIC)
        self.violated = there & (count != 0)
        self.violations = np.where(there & ~np.isnan(count), count, 0.0)
        self.by_index = np.argsort(self.index, kind="stable")
        """Row numbers in the order of the run index (a level's runs are listed so)."""

    def _ints(self, name: str) -> np.ndarray:
        if name not in self.names:
            return np.zeros(self.n, dtype=np.int64)
        col = self.table.column(name).fill_null(-1)
        return col.to_numpy().astype(np.int64, copy=False)

    def metric(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Column ``name`` as floats (NaN where missing) and where it has a value."""
        if name not in self._metrics:
            # imported on use, for import cost: pyarrow
            import pyarrow as pa

            if name not in self.names or pa.types.is_null(self.table.column(name).type):
                vals, there = np.full(self.n, math.nan), np.zeros(self.n, dtype=bool)
            else:
                col = self.table.column(name)
                there = col.is_valid().to_numpy(zero_copy_only=False).astype(bool)
                vals = col.cast(pa.float64()).fill_null(math.nan).to_numpy()
            self._metrics[name] = (vals, there)
        return self._metrics[name]

    def numbers(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Column ``name`` as floats and where it holds a finite number (not a boolean)."""
        # imported on use, for import cost: pyarrow
        import pyarrow as pa

        vals, there = self.metric(name)
        if name in self.names and pa.types.is_boolean(self.table.column(name).type):
            return vals, np.zeros(self.n, dtype=bool)
        return vals, there & np.isfinite(vals)

    def rows(self, at: np.ndarray) -> list[dict[str, Any]]:
        """Rows ``at`` (row numbers) as dicts, for the few that are printed."""
        return self.table.take(np.asarray(at, dtype=np.int64)).to_pylist()


def stats_of(a: np.ndarray) -> dict[str, float]:
    """Count, mean, median, p95 and max of the values ``a`` (NaN stays in: a NaN metric makes
    them NaN)."""
    if a.size == 0:
        return {"n": 0, "mean": math.nan, "median": math.nan, "p95": math.nan, "max": math.nan}
    return {
        "n": int(a.size),
        "mean": float(a.mean()),
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
    }


def stats(values: list[float]) -> dict[str, float]:
    """:func:`stats_of` the values that are not None."""
    return stats_of(np.asarray([v for v in values if v is not None], dtype=float))


def factor_levels(study: Study) -> list[tuple[str, list[tuple[Any, list[int]]]]]:
    """Per grid or ``choice`` factor, its distinct values in the file's order, each with the
    positions in the factor's list that give it (a value listed twice is one level)."""
    out = []
    for path, values in study.level_factors().items():
        levels: dict[str, tuple[Any, list[int]]] = {}
        for i, v in enumerate(values):
            key = json.dumps(v, sort_keys=True)  # 1 and 1.0 stay apart, as TOML keeps them
            levels.setdefault(key, (v, []))[1].append(i)
        out.append((path, list(levels.values())))
    return out


def _level_text(v: Any) -> str:
    """A level as the study file writes it (``true``, ``[0, 0, 1]``, ``{ mean = ... }``), but
    strings bare and numbers to 4 digits, as the tables print them."""
    return value_text(v) if isinstance(v, bool | list | dict) else _fmt(v)


def _positions(
    study: Study, cols: _Columns, path: str, levels: list[tuple[Any, list[int]]]
) -> np.ndarray:
    """Per row, the position in factor ``path``'s list of the run's value (:meth:`Study.level`).

    A grid factor's position follows from the grid point (``index // runs``), by integer
    arithmetic on the whole column. A ``choice`` is read from the row's own columns, which hold
    the value drawn (:func:`_matches`: one comparison per level); a choice whose levels its
    columns cannot tell apart, and any row whose columns hold none of the values, from its
    draw: :meth:`Study.level` once per distinct draw (about 30 us each), not once per row."""

    if path in study.grid:
        point = cols.index // study.runs
        stride = 1
        for k in reversed(study.grid):
            if k == path:
                return (point // stride) % len(study.grid[k])
            stride *= len(study.grid[k])
    out = np.full(cols.n, -1, dtype=np.int64)
    dist = study.random.get(path)
    if dist is not None and dist.kind == "choice":
        listed = study.level_factors()[path]
        for hit, pos in _matches(cols, path, levels, listed):
            out[hit & (out < 0)] = pos
    rest = np.flatnonzero(out < 0)
    if rest.size:
        draws, inverse = np.unique(cols.index[rest] % study.runs, return_inverse=True)
        level = np.array([study.level(path, int(d)) for d in draws], dtype=np.int64)
        out[rest] = level[inverse]
    return out


def _matches(
    cols: _Columns, path: str, levels: list[tuple[Any, list[int]]], listed: list[Any]
) -> list[tuple[np.ndarray, int]]:
    """(rows whose columns hold the value, its position) per level of choice ``path``, as the
    store lays a value out (:func:`.store.factor_columns`): a plain value in column ``path``,
    a vector of numbers over ``path[i]``, any other list or a table as its JSON text in
    ``path``. Only when every level has the same layout (plain values of one kind, or vectors
    of one length) and no two levels look alike in it (1 and 1.0, [1, 0] and [1.0, 0]);
    otherwise none (the caller draws the levels again)."""
    # imported on use, for import cost: pyarrow
    import pyarrow as pa
    import pyarrow.compute as pc

    def mask(hit: Any) -> np.ndarray:
        return hit.fill_null(False).to_numpy(zero_copy_only=False).astype(bool)

    def number(x: Any) -> bool:
        return isinstance(x, int | float)

    values = [v for v, _ in levels]
    if all(isinstance(v, list) and v and all(map(number, v)) for v in values):
        size = len(values[0])
        names = [f"{path}[{i}]" for i in range(size)]
        keys = {tuple(float(x) for x in v) for v in values}
        if any(len(v) != size for v in values) or len(keys) != len(values):
            return []
        if not all(n in cols.names for n in names) or f"{path}[{size}]" in cols.names:
            return []
        typ = [cols.table.column(n).type for n in names]
        if not all(pa.types.is_integer(t) or pa.types.is_floating(t) for t in typ):
            return []
        comp = [cols.table.column(n).cast(pa.float64()) for n in names]
        return [
            (
                np.logical_and.reduce(
                    [mask(pc.equal(c, float(x))) for c, x in zip(comp, v, strict=True)]
                ),
                pos[0],
            )
            for v, pos in levels
        ]
    if path not in cols.names:
        return []
    col = cols.table.column(path)
    typ = col.type
    text = pa.types.is_string(typ) or pa.types.is_large_string(typ)
    if all(isinstance(v, list | dict) for v in values):  # JSON text, per listed position
        if not text:
            return []
        return [
            (mask(pc.equal(col, json.dumps(listed[p]))), pos[0]) for _, pos in levels for p in pos
        ]
    kinds = {bool if isinstance(v, bool) else str if isinstance(v, str) else float for v in values}
    plain = all(isinstance(v, bool | str | int | float) for v in values)
    if not plain or len(kinds) != 1 or len(set(values)) != len(values):
        return []
    kind = next(iter(kinds))
    same = {
        str: text,
        bool: pa.types.is_boolean(typ),
        float: pa.types.is_integer(typ) or pa.types.is_floating(typ),
    }[kind]
    if not same:
        return []
    if kind is float:
        col = col.cast(pa.float64())
    return [
        (mask(pc.equal(col, pa.scalar(float(v) if kind is float else v, col.type))), pos[0])
        for v, pos in levels
    ]


def _point_groups(study: Study, cols: _Columns) -> list[tuple[str, np.ndarray]]:
    """(label, row numbers in the table's order) per grid point; ``all runs`` without a grid."""
    if not study.grid:
        return [("all runs", np.arange(cols.n))]
    order = np.argsort(cols.point, kind="stable")
    bounds = np.searchsorted(cols.point[order], np.arange(study.npoints + 1))
    out = []
    for p in range(study.npoints):
        label = ", ".join(f"{k} = {_level_text(v)}" for k, v in study.point(p).items())
        out.append((label, order[bounds[p] : bounds[p + 1]]))
    return out


def _level_groups(
    study: Study, cols: _Columns, skip: tuple[str, ...] = ()
) -> list[tuple[str, np.ndarray]]:
    """(``path = value``, row numbers in the order of the run index) for every level of every
    grid and ``choice`` factor (but those in ``skip``).

    A row's level comes from its run index (:meth:`Study.level`), not from its factor
    columns: a vector spreads over ``path[i]`` columns and a table is stored as JSON, and
    either is a level like a number.
    """
    out = []
    for path, levels in factor_levels(study):
        if path in skip:
            continue
        at = _positions(study, cols, path, levels)[cols.by_index]
        for value, positions in levels:
            rows = cols.by_index[np.isin(at, positions)]
            out.append((f"{path} = {_level_text(value)}", rows))
    return out


def _groups(study: Study, cols: _Columns) -> list[tuple[str, np.ndarray]]:
    """:func:`_point_groups`, then :func:`_level_groups` (a grid of one factor has its levels
    as its points already)."""
    single = tuple(study.grid) if len(study.grid) == 1 else ()
    return _point_groups(study, cols) + _level_groups(study, cols, skip=single)


def _group_stats(
    study: Study, cols: _Columns, grp: np.ndarray
) -> tuple[int, int, str, list[dict[str, float]]]:
    """Runs, failed runs, the share of finished runs with a real violation, and per metric
    :func:`stats_of` over the finished runs of group ``grp`` (row numbers)."""
    fin = grp[cols.finished[grp]]
    share = f"{np.count_nonzero(cols.violated[fin]) / fin.size:.0%}" if fin.size else "-"
    per = []
    for m in study.metrics:
        vals, there = cols.metric(m)
        per.append(stats_of(vals[fin][there[fin]]))
    return grp.size, grp.size - fin.size, share, per


def _overview(study: Study, what: str, table: list[tuple[str, tuple[Any, ...]]]) -> list[str]:
    head = " | ".join(f"{m} (median)" for m in study.metrics)
    lines = [f"| {what} | runs | failed | real viol. | {head} |"]
    lines.append("|---" * (4 + len(study.metrics)) + "|")
    for label, (n, nfail, share, per) in table:
        meds = " | ".join(_fmt(s["median"]) for s in per)
        lines.append(f"| {_cell(label)} | {n} | {nfail} | {share} | {meds} |")
    return [*lines, ""]


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _worst_rows(study: Study, cols: _Columns) -> np.ndarray:
    """Row numbers of the ``count`` finished runs with the largest ``by`` metric (ties by
    index; a NaN value last)."""
    vals, there = cols.metric(study.worst_by)
    ok = np.flatnonzero(cols.finished & there)
    order = np.lexsort((cols.index[ok], -vals[ok]))
    return ok[order[: study.worst_count]]


def worst(study: Study, rows: Rows) -> list[dict[str, Any]]:
    """The ``count`` finished runs with the largest ``by`` metric (ties by index), as dicts."""
    cols = _Columns(rows)
    return cols.rows(_worst_rows(study, cols))


def markdown(study: Study, rows: Rows, factor_cols: list[str]) -> str:
    """``summary.md``: the overview per grid point and per factor level, a section per group,
    the failures (the first 200) and the worst runs, from the table's columns."""
    cols = _Columns(rows)
    failed = np.flatnonzero(~cols.finished)
    lines = [f"# Study {study.name}", ""]
    if study.description:
        lines += [study.description, ""]
    lines += [
        f"{cols.n} of {study.total} runs in the table, {failed.size} failed; seed {study.seed}, "
        f"{study.runs} draw(s) per grid point. Statistics over the runs that finished; "
        "'real viol.' = share of runs whose real thrust left the true limits (tilt, f_min, "
        "f_max) at least once.",
        "",
    ]
    grouped = [(label, _group_stats(study, cols, g)) for label, g in _groups(study, cols)]
    npoints = study.npoints if study.grid else 1
    points, levels = grouped[:npoints], grouped[npoints:]
    lines += ["## Overview", "", *_overview(study, "group", points)]
    if levels:
        lines += ["## By factor level", "", *_overview(study, "level", levels)]
    for label, (n, nfail, share, per) in grouped:
        lines += [f"## {label}", "", f"{n} runs, {nfail} failed, real viol. {share}", ""]
        lines += ["| metric | n | mean | median | p95 | max |", "|---|---|---|---|---|---|"]
        for m, s in zip(study.metrics, per, strict=True):
            lines.append(
                f"| {m} | {s['n']} | {_fmt(s['mean'])} | {_fmt(s['median'])} | "
                f"{_fmt(s['p95'])} | {_fmt(s['max'])} |"
            )
        lines.append("")
    lines += ["## Failures", ""]
    if failed.size:
        lines += ["| run | status | error | factors |", "|---|---|---|---|"]
        for r in cols.rows(failed[:200]):
            fac = ", ".join(f"{c} = {_fmt(r.get(c))}" for c in factor_cols)
            err = str(r.get("error", "")).replace("|", "\\|")
            lines.append(f"| {r['index']} | {r['status']} | {err} | {fac} |")
        if failed.size > 200:
            lines.append(f"| ... | {failed.size - 200} more in runs.parquet | | |")
    else:
        lines.append("none")
    lines += ["", f"## Worst {study.worst_count} by {study.worst_by}", ""]
    w = cols.rows(_worst_rows(study, cols))
    if w:
        lines += [f"| run | {study.worst_by} | seed | factors |", "|---|---|---|---|"]
        for r in w:
            fac = ", ".join(f"{c} = {_fmt(r.get(c))}" for c in factor_cols)
            lines.append(f"| {r['index']} | {_fmt(r[study.worst_by])} | {r['seed']} | {fac} |")
    else:
        lines.append("none")
    return "\n".join(lines) + "\n"


PANEL_IN = (4.2, 3.4)
"""Size of one panel of a study figure [in]."""
FIGURE_MAX_COLS = 3
"""Panels per row; more factors make more rows, never a wider figure."""
FIGURE_DPI = 90
FEW_RUNS = 12
"""Up to this many violating runs, violations.png has a bar per run instead of a histogram."""
CONSTANT_RTOL = 1e-4
"""A metric whose values all agree to this share of their size (the 4 digits summary.md
prints) is one sentence, not its round-off magnified to fill the axes."""


def figures(study: Study, rows: Rows, factor_cols: list[str], folder: Path) -> list[Path]:
    """Per metric: box plots per level of each grid and ``choice`` factor (``box-<metric>.png``)
    and scatter plots against each continuous random factor (``scatter-<metric>.png``); a
    histogram of real-limit violations (``violations.png``).

    Panels are laid out at most :data:`FIGURE_MAX_COLS` to a row. A factor with a single value
    in the study has no panel; the figure's title names it. What has nothing to show says so
    in words: no finished run, no value of a metric, a level without values, no violation.
    """
    # imported on use, for import cost: matplotlib
    import matplotlib

    matplotlib.use("Agg")
    # imported on use, for import cost: matplotlib
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    cols = _Columns(rows)
    nrows, fin = cols.n, cols.finished
    nfin = int(np.count_nonzero(fin))
    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        p = folder / name
        fig.tight_layout()
        fig.savefig(p, dpi=FIGURE_DPI)
        plt.close(fig)
        written.append(p)

    cats: list[tuple[str, list[tuple[Any, list[int]]]]] = []
    constant: list[str] = []
    for path, levels in factor_levels(study):
        if len(levels) > 1:
            cats.append((path, levels))
        else:
            constant.append(f"{path} = {_level_text(levels[0][0])}")
    conts: list[str] = []
    for c in factor_cols:
        dist = study.random.get(_base(c))
        if dist is None or dist.kind == "choice" or not _numeric(cols, c):
            continue
        seen = _distinct(cols, c)
        if seen > 1:
            conts.append(c)
        elif seen:
            first = cols.table.column(c).drop_null()[0].as_py()
            constant.append(f"{c} = {_fmt(first)}")
    note = f"\n(one value, no panel: {', '.join(constant)})" if constant else ""
    at = {path: _positions(study, cols, path, levels) for path, levels in cats}

    for m in study.metrics:
        vals, number = cols.numbers(m)
        use = fin & number  # the finished runs with a number, in the table's order
        values = vals[use]
        title = f"{m}: {values.size} values from {nrows} runs{note}"
        kinds = [k for k, panels in (("box", cats), ("scatter", conts)) if panels]
        if not values.size or _constant(values):  # one panel that says so, not a grid of them
            what = (
                _nothing(m, nrows, nfin)
                if not values.size
                else f"{m} is the same in all {values.size} values (to 4 digits): "
                f"{_fmt(values[0])}, whatever the factors"
            )
            for kind in kinds:
                fig, (ax,) = _panels(plt, 1, PANEL_IN[0] * 1.5)
                _say(ax, what)
                fig.suptitle(title, fontsize=9)
                save(fig, f"{kind}-{_safe(m)}.png")
            continue
        if cats:
            width = max(_box_width([_tick(v) for v, _ in lv]) for _, lv in cats)
            fig, axes = _panels(plt, len(cats), width)
            for ax, (path, levels) in zip(axes, cats, strict=True):
                data = [vals[use & np.isin(at[path], positions)] for _, positions in levels]
                _box(ax, data, [_tick(v) for v, _ in levels])
                _tidy_y(ax, values)
                ax.set_xlabel(path)
                ax.set_ylabel(m)
            fig.suptitle(title, fontsize=9)
            save(fig, f"box-{_safe(m)}.png")
        if conts:
            fig, axes = _panels(plt, len(conts), PANEL_IN[0])
            for ax, c in zip(axes, conts, strict=True):
                x, _ = cols.metric(c)
                ax.scatter(x[use], values, s=10, alpha=0.7)
                _tidy_y(ax, values)
                ax.set_xlabel(c)
                ax.set_ylabel(m)
            fig.suptitle(title, fontsize=9)
            save(fig, f"scatter-{_safe(m)}.png")

    counts = cols.violations.astype(np.int64)
    runs_hit = np.flatnonzero(fin & (counts > 0))  # in the table's order
    hit_index, hit = cols.index[runs_hit], counts[runs_hit]
    few = hit.size <= FEW_RUNS
    fig, (ax,) = _panels(plt, 1, 5.0 if not few else max(5.0, 1.0 + 0.45 * hit.size))
    if not nfin:
        _say(ax, _nothing(VIOLATION_METRIC, nrows, nfin))
    elif not hit.size:
        _say(
            ax,
            f"no run violated a real limit: in all {nfin} finished runs the real thrust "
            "stayed within the tilt limit, f_min and f_max at every physics step",
        )
    elif few:  # a bar per run: a histogram of a few counts is one or two blocks
        ax.bar(range(hit.size), hit)
        ax.set_xticks(range(hit.size), [f"run {i}" for i in hit_index.tolist()])
        ax.tick_params(axis="x", labelsize=8, labelrotation=30 if hit.size > 6 else 0)
        ax.set_ylabel("samples outside the true limits")
        ax.set_xlabel("violating runs (real thrust)")
    else:
        # imported on use, for import cost: matplotlib
        from matplotlib.ticker import MaxNLocator

        ax.hist(hit, bins=min(30, np.unique(hit).size), edgecolor="white")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("samples outside the true limits (real thrust), per violating run")
        ax.set_ylabel("runs")
    if nfin:
        ax.set_title(f"{hit.size} of {nfin} finished runs violated a real limit", fontsize=9)
    save(fig, "violations.png")
    return written


def _panels(plt: Any, n: int, width: float) -> tuple[Any, list[Any]]:
    """A figure of ``n`` panels, at most :data:`FIGURE_MAX_COLS` (and 12.6 in) to a row; the
    unused cells of the last row are hidden."""
    ncols = max(1, min(n, FIGURE_MAX_COLS, int(FIGURE_MAX_COLS * PANEL_IN[0] // width)))
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(width * ncols, PANEL_IN[1] * nrows), squeeze=False
    )
    flat = list(axes.flat)
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _say(ax: Any, text: str) -> None:
    """Write ``text`` across an empty panel (instead of empty axes)."""
    import textwrap

    ax.text(0.5, 0.5, textwrap.fill(text, 40), ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def _nothing(m: str, nrows: int, nfin: int) -> str:
    if not nfin:
        return f"no run finished ({nrows} of {nrows} failed, see summary.md): no values"
    return f"no value of {m} in the {nfin} finished runs"


def _box(ax: Any, data: list[np.ndarray], labels: list[str]) -> None:
    """Boxes per level, the number of values under each label; a level without values says so."""
    pos = list(range(1, len(data) + 1))
    filled = [(p, d) for p, d in zip(pos, data, strict=True) if len(d)]
    if filled:
        ax.boxplot([d for _, d in filled], positions=[p for p, _ in filled])
    for p, d in zip(pos, data, strict=True):
        if not len(d):
            ax.text(
                p,
                0.5,
                "no values",
                rotation=90,
                ha="center",
                va="center",
                transform=ax.get_xaxis_transform(),
                fontsize=8,
                color="0.4",
            )
    step = max(1, math.ceil(len(labels) / 24))  # at most about 24 labels on an axis
    slanted = max(len(t) for t in labels) > SHORT_LABEL
    sep = " " if slanted else "\n"
    ticks = [f"{lab}{sep}({len(d)})" for lab, d in zip(labels, data, strict=True)]
    ax.set_xticks(pos[::step], ticks[::step])
    ax.set_xlim(0.5, len(data) + 0.5)
    if slanted:
        ax.tick_params(axis="x", labelsize=8)
        for t in ax.get_xticklabels():
            t.set_rotation(30)
            t.set_horizontalalignment("right")


SHORT_LABEL = 6
"""Tick labels longer than this many characters are slanted."""


def _box_width(labels: list[str]) -> float:
    """Panel width [in] for boxes with these labels: room per label, within one to three
    panel widths."""
    per = 0.4 if max(len(t) for t in labels) <= SHORT_LABEL else 0.75
    return min(FIGURE_MAX_COLS * PANEL_IN[0], max(PANEL_IN[0], 1.0 + per * len(labels)))


def _constant(values: np.ndarray) -> bool:
    """All values agree to :data:`CONSTANT_RTOL` of their size (or are all equal)."""
    lo, hi = float(values.min()), float(values.max())
    return hi == lo or hi - lo <= CONSTANT_RTOL * max(abs(lo), abs(hi))


def _tidy_y(ax: Any, values: np.ndarray) -> None:
    """Plain tick values, no offset (a small spread about a large value stays readable)."""
    ax.ticklabel_format(axis="y", useOffset=False, style="plain")


def _tick(v: Any) -> str:
    """A level as a short tick label: a table's values only (``pyramid 4``)."""
    if isinstance(v, dict):
        return " ".join(_tick(x) for x in v.values())
    return _level_text(v)


def _base(col: str) -> str:
    return col.split("[", 1)[0]


def _numeric(cols: _Columns, col: str) -> bool:
    """Column ``col`` holds numbers (not booleans), at least one."""
    # imported on use, for import cost: pyarrow
    import pyarrow as pa

    if col not in cols.names:
        return False
    c = cols.table.column(col)
    typ = c.type
    return (pa.types.is_integer(typ) or pa.types.is_floating(typ)) and c.null_count < len(c)


def _distinct(cols: _Columns, col: str) -> int:
    """How many distinct values column ``col`` holds (nulls not counted)."""
    # imported on use, for import cost: pyarrow
    import pyarrow.compute as pc

    return int(pc.count_distinct(cols.table.column(col), mode="only_valid").as_py())


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in name)


Writer = Callable[[Path], None]
