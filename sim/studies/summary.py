"""A study's ``summary.md`` and ``figures/`` from its table (rows as dicts; no pandas).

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


def stats(values: list[float]) -> dict[str, float]:
    a = np.asarray([v for v in values if v is not None], dtype=float)
    if a.size == 0:
        return {"n": 0, "mean": math.nan, "median": math.nan, "p95": math.nan, "max": math.nan}
    return {
        "n": int(a.size),
        "mean": float(a.mean()),
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
    }


def _violated(r: dict[str, Any]) -> bool:
    return bool(r.get(VIOLATION_METRIC) or 0)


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


def level_groups(
    study: Study, rows: list[dict[str, Any]], skip: tuple[str, ...] = ()
) -> list[tuple[str, list[dict[str, Any]]]]:
    """(``path = value``, rows) for every level of every grid and ``choice`` factor (but those
    in ``skip``).

    A row's level comes from its run index (:meth:`Study.level`), not from its factor
    columns: a vector spreads over ``path[i]`` columns and a table is stored as JSON, and
    either is a level like a number.
    """
    out = []
    for path, levels in factor_levels(study):
        if path in skip:
            continue
        at: dict[int, list[dict[str, Any]]] = {}
        level_of = _level_of(study, path, levels)
        for r in rows:
            at.setdefault(level_of(r), []).append(r)
        for value, positions in levels:
            grp = sorted((r for pos in positions for r in at.get(pos, [])), key=_index)
            out.append((f"{path} = {_level_text(value)}", grp))
    return out


def _level_of(
    study: Study, path: str, levels: list[tuple[Any, list[int]]]
) -> Callable[[dict[str, Any]], int]:
    """How to find a row's level of factor ``path``: :meth:`Study.level` from its index (a
    choice's draw again, about 30 us), or, for a ``choice`` of plain values of one kind (all
    strings, all numbers, all booleans) that no two levels share, from the row's own column
    (a dict look-up), which gives the same level: the column holds the value drawn."""
    dist = study.random.get(path)

    def by_index(r: dict[str, Any]) -> int:
        return study.level(path, int(r["index"]))

    if dist is None or dist.kind != "choice":
        return by_index
    values = [v for v, _ in levels]
    kinds = {bool if isinstance(v, bool) else str if isinstance(v, str) else float for v in values}
    plain = all(isinstance(v, bool | str | int | float) for v in values)
    if not plain or len(kinds) != 1 or len(set(values)) != len(values):
        return by_index
    first = {v: positions[0] for v, positions in levels}

    def by_value(r: dict[str, Any]) -> int:
        v = r.get(path)
        if v is None or isinstance(v, bool) != (kinds == {bool}) or v not in first:
            return by_index(r)
        return first[v]

    return by_value


def _index(r: dict[str, Any]) -> int:
    return int(r["index"])


def point_groups(
    study: Study, rows: list[dict[str, Any]]
) -> list[tuple[str, list[dict[str, Any]]]]:
    """(label, rows) per grid point; ``all runs`` without a grid."""
    if not study.grid:
        return [("all runs", rows)]
    by_point: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        by_point.setdefault(int(r["point"]), []).append(r)
    out = []
    for p in range(study.npoints):
        label = ", ".join(f"{k} = {_level_text(v)}" for k, v in study.point(p).items())
        out.append((label, by_point.get(p, [])))
    return out


def groups(study: Study, rows: list[dict[str, Any]]) -> list[tuple[str, list[dict[str, Any]]]]:
    """:func:`point_groups`, then :func:`level_groups` (a grid of one factor has its levels
    as its points already)."""
    single = tuple(study.grid) if len(study.grid) == 1 else ()
    return point_groups(study, rows) + level_groups(study, rows, skip=single)


def _overview(
    study: Study, what: str, grouped: list[tuple[str, list[dict[str, Any]]]]
) -> list[str]:
    head = " | ".join(f"{m} (median)" for m in study.metrics)
    lines = [f"| {what} | runs | failed | real viol. | {head} |"]
    lines.append("|---" * (4 + len(study.metrics)) + "|")
    for label, grp in grouped:
        fin = [r for r in grp if r["status"] in FINISHED]
        share = f"{sum(_violated(r) for r in fin) / len(fin):.0%}" if fin else "-"
        meds = " | ".join(_fmt(stats([r.get(m) for r in fin])["median"]) for m in study.metrics)
        lines.append(f"| {_cell(label)} | {len(grp)} | {len(grp) - len(fin)} | {share} | {meds} |")
    return [*lines, ""]


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def worst(study: Study, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The ``count`` finished runs with the largest ``by`` metric (ties by index)."""
    ok = [r for r in rows if r["status"] in FINISHED and r.get(study.worst_by) is not None]
    ok.sort(key=lambda r: (-r[study.worst_by], r["index"]))
    return ok[: study.worst_count]


def markdown(study: Study, rows: list[dict[str, Any]], factor_cols: list[str]) -> str:
    total = len(rows)
    failed = [r for r in rows if r["status"] not in FINISHED]
    lines = [f"# Study {study.name}", ""]
    if study.description:
        lines += [study.description, ""]
    lines += [
        f"{total} of {study.total} runs in the table, {len(failed)} failed; seed {study.seed}, "
        f"{study.runs} draw(s) per grid point. Statistics over the runs that finished; "
        "'real viol.' = share of runs whose real thrust left the true limits (tilt, f_min, "
        "f_max) at least once.",
        "",
    ]
    grouped = groups(study, rows)
    npoints = study.npoints if study.grid else 1
    points, levels = grouped[:npoints], grouped[npoints:]
    lines += ["## Overview", "", *_overview(study, "group", points)]
    if levels:
        lines += ["## By factor level", "", *_overview(study, "level", levels)]
    for label, grp in grouped:
        fin = [r for r in grp if r["status"] in FINISHED]
        nviol = sum(_violated(r) for r in fin)
        nfail = len(grp) - len(fin)
        share = f"{nviol / len(fin):.0%}" if fin else "-"
        lines += [f"## {label}", "", f"{len(grp)} runs, {nfail} failed, real viol. {share}", ""]
        lines += ["| metric | n | mean | median | p95 | max |", "|---|---|---|---|---|---|"]
        for m in study.metrics:
            s = stats([r.get(m) for r in fin])
            lines.append(
                f"| {m} | {s['n']} | {_fmt(s['mean'])} | {_fmt(s['median'])} | "
                f"{_fmt(s['p95'])} | {_fmt(s['max'])} |"
            )
        lines.append("")
    lines += ["## Failures", ""]
    if failed:
        lines += ["| run | status | error | factors |", "|---|---|---|---|"]
        for r in failed[:200]:
            fac = ", ".join(f"{c} = {_fmt(r.get(c))}" for c in factor_cols)
            err = str(r.get("error", "")).replace("|", "\\|")
            lines.append(f"| {r['index']} | {r['status']} | {err} | {fac} |")
        if len(failed) > 200:
            lines.append(f"| ... | {len(failed) - 200} more in runs.parquet | | |")
    else:
        lines.append("none")
    lines += ["", f"## Worst {study.worst_count} by {study.worst_by}", ""]
    w = worst(study, rows)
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


def figures(
    study: Study, rows: list[dict[str, Any]], factor_cols: list[str], folder: Path
) -> list[Path]:
    """Per metric: box plots per level of each grid and ``choice`` factor (``box-<metric>.png``)
    and scatter plots against each continuous random factor (``scatter-<metric>.png``); a
    histogram of real-limit violations (``violations.png``).

    Panels are laid out at most :data:`FIGURE_MAX_COLS` to a row. A factor with a single value
    in the study has no panel; the figure's title names it. What has nothing to show says so
    in words: no finished run, no value of a metric, a level without values, no violation.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    fin = [r for r in rows if r["status"] in FINISHED]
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
        if dist is None or dist.kind == "choice" or not _numeric(rows, c):
            continue
        seen = {r[c] for r in rows if r.get(c) is not None}
        if len(seen) > 1:
            conts.append(c)
        elif seen:
            constant.append(f"{c} = {_fmt(next(iter(seen)))}")
    note = f"\n(one value, no panel: {', '.join(constant)})" if constant else ""
    at = {}
    for path, levels in cats:
        level_of = _level_of(study, path, levels)
        at[path] = {int(r["index"]): level_of(r) for r in fin}

    for m in study.metrics:
        values = [float(r[m]) for r in fin if _is_number(r.get(m))]
        title = f"{m}: {len(values)} values from {len(rows)} runs{note}"
        kinds = [k for k, panels in (("box", cats), ("scatter", conts)) if panels]
        if not values or _constant(values):  # one panel that says so, not a grid of them
            what = (
                _nothing(m, rows, fin)
                if not values
                else f"{m} is the same in all {len(values)} values (to 4 digits): "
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
                data = [
                    [
                        float(r[m])
                        for r in fin
                        if at[path][int(r["index"])] in positions and _is_number(r.get(m))
                    ]
                    for _, positions in levels
                ]
                _box(ax, data, [_tick(v) for v, _ in levels])
                _tidy_y(ax, values)
                ax.set_xlabel(path)
                ax.set_ylabel(m)
            fig.suptitle(title, fontsize=9)
            save(fig, f"box-{_safe(m)}.png")
        if conts:
            fig, axes = _panels(plt, len(conts), PANEL_IN[0])
            for ax, c in zip(axes, conts, strict=True):
                pts = [(r[c], float(r[m])) for r in fin if _is_number(r.get(m))]
                x, y = zip(*pts, strict=True)
                ax.scatter(x, y, s=10, alpha=0.7)
                _tidy_y(ax, values)
                ax.set_xlabel(c)
                ax.set_ylabel(m)
            fig.suptitle(title, fontsize=9)
            save(fig, f"scatter-{_safe(m)}.png")

    hit_runs = [(int(r["index"]), int(r.get(VIOLATION_METRIC) or 0)) for r in fin]
    hit_runs = [(i, c) for i, c in hit_runs if c > 0]
    hit = [c for _, c in hit_runs]
    few = len(hit) <= FEW_RUNS
    fig, (ax,) = _panels(plt, 1, 5.0 if not few else max(5.0, 1.0 + 0.45 * len(hit)))
    if not fin:
        _say(ax, _nothing(VIOLATION_METRIC, rows, fin))
    elif not hit:
        _say(
            ax,
            f"no run violated a real limit: in all {len(fin)} finished runs the real thrust "
            "stayed within the tilt limit, f_min and f_max at every physics step",
        )
    elif few:  # a bar per run: a histogram of a few counts is one or two blocks
        ax.bar(range(len(hit)), hit)
        ax.set_xticks(range(len(hit)), [f"run {i}" for i, _ in hit_runs])
        ax.tick_params(axis="x", labelsize=8, labelrotation=30 if len(hit) > 6 else 0)
        ax.set_ylabel("samples outside the true limits")
        ax.set_xlabel("violating runs (real thrust)")
    else:
        from matplotlib.ticker import MaxNLocator

        ax.hist(hit, bins=min(30, len(set(hit))), edgecolor="white")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("samples outside the true limits (real thrust), per violating run")
        ax.set_ylabel("runs")
    if fin:
        ax.set_title(f"{len(hit)} of {len(fin)} finished runs violated a real limit", fontsize=9)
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


def _nothing(m: str, rows: list[dict[str, Any]], fin: list[dict[str, Any]]) -> str:
    if not fin:
        return f"no run finished ({len(rows)} of {len(rows)} failed, see summary.md): no values"
    return f"no value of {m} in the {len(fin)} finished runs"


def _box(ax: Any, data: list[list[float]], labels: list[str]) -> None:
    """Boxes per level, the number of values under each label; a level without values says so."""
    pos = list(range(1, len(data) + 1))
    filled = [(p, d) for p, d in zip(pos, data, strict=True) if d]
    if filled:
        ax.boxplot([d for _, d in filled], positions=[p for p, _ in filled])
    for p, d in zip(pos, data, strict=True):
        if not d:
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


def _constant(values: list[float]) -> bool:
    """All values agree to :data:`CONSTANT_RTOL` of their size (or are all equal)."""
    lo, hi = min(values), max(values)
    return hi == lo or hi - lo <= CONSTANT_RTOL * max(abs(lo), abs(hi))


def _tidy_y(ax: Any, values: list[float]) -> None:
    """Plain tick values, no offset (a small spread about a large value stays readable)."""
    ax.ticklabel_format(axis="y", useOffset=False, style="plain")


def _tick(v: Any) -> str:
    """A level as a short tick label: a table's values only (``pyramid 4``)."""
    if isinstance(v, dict):
        return " ".join(_tick(x) for x in v.values())
    return _level_text(v)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _base(col: str) -> str:
    return col.split("[", 1)[0]


def _numeric(rows: list[dict[str, Any]], col: str) -> bool:
    vals = [r.get(col) for r in rows if r.get(col) is not None]
    return bool(vals) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in name)


Writer = Callable[[Path], None]
