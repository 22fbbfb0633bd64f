"""Write the expected ``summary.md`` of a few synthetic studies into ``tests/data/summary/``.

Each case is a study file (``study.toml``), a results table (``runs.parquet``: synthetic rows
with failures of several kinds, missing and NaN metrics, violations, ties in the worst metric),
the ``summary.md`` that the driver wrote for them and what its figures showed (``figures.json``:
texts, ticks, the boxes' lines, the scatter points, the bars). The ``summary.md`` and
``figures.json`` files in the repository were written by this script run ONCE on the
row-by-row summary (git commit e4c0443, before the summary was computed over Arrow columns);
``tests/studies/test_study_summary_columns.py`` checks that the current code writes the same text
byte for byte and draws the same figures. Running it again on newer code overwrites the files with
that code's output, which is only right if a change to them is meant (say so in the commit).

    .venv/bin/python tests/data/make_summary_expected.py
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from quadmpc.sim.studies import runner, spec, summary
from quadmpc.sim.studies.builtin import BUILTIN
from quadmpc.sim.studies.store import Table

HERE = Path(__file__).parent / "summary"

MIXED = """
name = "mixed"
base = "pulse"
seed = 2
runs = 15
[set]
duration = 1.0
"run.mode" = "ideal"
[grid]
"mpc.N" = [20, 40]
"run.preview" = [false, true]
[random]
"wind" = { choice = [{ mean = [1, 0, 0] }, { mean = [0, 1, 0] }] }
"initial_position" = { choice = [[0, 0, 10], [0.2, 0, 10]] }
"mpc.M" = { choice = [5, 10, 5] }
"mpc.phi_max_deg" = { uniform = [8, 10] }
[output]
metrics = ["rms_error_settled_m", "max_tilt_act_deg", "qp_median_us"]
worst = { by = "max_tilt_act_deg", count = 5 }
"""

ALLFAIL = """
name = "allfail"
base = "pulse"
seed = 3
runs = 125
[grid]
"mpc.N" = [20, 40]
[random]
"mpc.phi_max_deg" = { normal = { mean = 9, std = 0.5 } }
"""

NOGRID = """
name = "nogrid"
description = "No grid: strings, booleans and numbers drawn | a bar in the text."
base = "pulse"
seed = 4
runs = 40
[random]
"run.mode" = { choice = ["ideal", "full"] }
"run.preview" = { choice = [true, false] }
"mpc.M" = { choice = [3, 10.0] }
"mpc.phi_max_deg" = { uniform = [6, 6] }
[output]
metrics = ["rms_error_settled_m", "max_f_act_N"]
worst = { by = "rms_error_settled_m", count = 50 }
"""

CASES = {
    "mixed": MIXED,
    "allfail": ALLFAIL,
    "nogrid": NOGRID,
    "robustness": BUILTIN["robustness"],
}
"""Case name -> study file text."""

STATUSES = ("ok", "ok", "ok", "ok", "solver_failures", "error", "timeout", "killed")


def rows_of(name: str, st: spec.Study) -> tuple[list[dict], list[SimpleNamespace]]:
    """Synthetic engine rows of study ``st`` (deterministic: seeded by the case name)."""
    rng = np.random.default_rng(sum(map(ord, name)))
    rows, specs = [], []
    for i in range(st.total):
        point, draw = divmod(i, st.runs)
        specs.append(
            SimpleNamespace(
                index=i, point=point, draw=draw, seed=st.run_seed(draw), factors=st.factors(i)
            )
        )
        status = "error" if name == "allfail" else STATUSES[int(rng.integers(len(STATUSES)))]
        row = {"index": i, "status": status}
        if status in summary.FINISHED:
            row["error"] = ""
            for m in st.metrics:
                if name == "nogrid" and m == "max_f_act_N":
                    continue  # a metric that no run has
                v = float(np.round(rng.lognormal(0.0, 1.0), 2 if i % 3 else 6))
                row[f"metric.{m}"] = None if rng.random() < 0.1 else v
            if name == "mixed" and i == 7:
                row["metric.rms_error_settled_m"] = float("nan")
            row[f"metric.{spec.VIOLATION_METRIC}"] = int(rng.integers(0, 4)) * int(rng.integers(2))
        else:
            row["error"] = f"{status} at run {i}: |bad| thing" if i % 5 else ""
        rows.append(row)
    return rows, specs


def write_case(name: str, text: str, out: Path) -> None:
    """``study.toml``, ``runs.parquet`` and ``summary.md`` of case ``name`` into ``out``."""
    st = spec.loads(text, name, None, set(runner.metric_names()))
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / "study.toml").write_text(text)
    t = Table(out / "runs.parquet", "", list(st.metrics))
    t.add(*rows_of(name, st))
    t.write()
    back = Table(t.path, "", [])
    back.load()
    rows, fcols = runner._summary_rows(st, back)  # what the driver hands the summary
    (out / "summary.md").write_text(summary.markdown(st, rows, fcols))
    drawn = figure_data(lambda f: summary.figures(st, rows, fcols, f), out / "figures")
    shutil.rmtree(out / "figures")
    (out / "figures.json").write_text(json.dumps(drawn, indent=1, sort_keys=True) + "\n")


def figure_data(write: Callable[[Path], object], folder: Path) -> dict[str, Any]:
    """What each figure that ``write`` saves shows, by file name: per visible panel its
    texts, title, axis labels, tick labels, the y data of its lines (boxes, whiskers, medians),
    the points of its scatter and the heights of its bars, rounded to 9 digits."""
    from matplotlib.figure import Figure

    seen: dict[str, Any] = {}
    real = Figure.savefig

    def r(v: float) -> float | None:
        return None if not np.isfinite(v) else float(f"{v:.9g}")

    def savefig(self: Figure, fname: Any, *a: Any, **k: Any) -> Any:
        panels = []
        for ax in self.axes:
            if not ax.get_visible():
                continue
            pts = [o for c in ax.collections for o in np.asarray(c.get_offsets()).tolist()]
            panels.append(
                {
                    "texts": [t.get_text() for t in ax.texts],
                    "title": ax.get_title(),
                    "xlabel": ax.get_xlabel(),
                    "ylabel": ax.get_ylabel(),
                    "xticks": [t.get_text() for t in ax.get_xticklabels()],
                    "lines": [[r(y) for y in ln.get_ydata()] for ln in ax.lines],
                    "points": sorted([r(x), r(y)] for x, y in pts),
                    "bars": [r(p.get_height()) for p in ax.patches],
                }
            )
        sup = self._suptitle.get_text() if self._suptitle else ""
        seen[Path(fname).name] = {"suptitle": sup, "panels": panels}
        return real(self, fname, *a, **k)

    Figure.savefig = savefig  # type: ignore[method-assign]
    try:
        write(folder)
    finally:
        Figure.savefig = real  # type: ignore[method-assign]
    return seen


def main() -> None:
    for name, text in CASES.items():
        write_case(name, text, HERE / name)
        print(f"wrote {HERE / name}")


if __name__ == "__main__":
    main()
