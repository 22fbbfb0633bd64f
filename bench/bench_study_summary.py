"""summary.md and the figures of a study at 10^6 rows whose metrics and factors vary (issue 19).

``bench_study_scale.py`` times the summary on stub rows that are all alike (every metric the
same in every run: each figure is one sentence). Here the table is synthetic but varied, as a
real study's: the study of ``bench_study_scale.py`` (a grid over ``mpc.N``, a uniform
``mpc.phi_max_deg``, a choice of ``mpc.M``), its metrics drawn lognormal, 2 % of the runs failed
with an error, 1 % with solver failures, 10 % with real-limit violations. So the box plots and
scatter plots hold every finished run. Timed, in this process: reading the columns the summary
uses from ``runs.parquet`` (``runner._summary_rows``), ``summary.md``, the figures, the worst
runs; and the growth of peak resident memory over that (``ru_maxrss``).

    .venv/bin/python bench/bench_study_summary.py                 # 10^6 rows
    .venv/bin/python bench/bench_study_summary.py --rows 100000

Prints JSON; with the default size writes ``bench/results/study_summary.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_study_scale import _study


def table(n: int, folder: Path) -> Path:
    """A synthetic, varied ``runs.parquet`` of ``n`` rows of the scale study in ``folder``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    st = _study(n, folder)
    rng = np.random.default_rng(19)
    index = np.arange(n)
    point, draw = np.divmod(index, st.runs)
    status = np.where(rng.random(n) < 0.02, "error", "ok").astype(object)
    status[(status == "ok") & (rng.random(n) < 0.01)] = "solver_failures"
    failed = status == "error"
    cols: dict[str, object] = {
        "index": index,
        "point": point,
        "draw": draw,
        "seed": draw.astype(np.int64) * 7919 % (2**32),
        "mpc.N": np.asarray(st.grid["mpc.N"])[point],
        "mpc.phi_max_deg": rng.uniform(6, 10, n),
        "mpc.M": rng.choice([5, 10], n),
        "status": pa.array(status.tolist(), pa.string()),
        "error": pa.array(np.where(failed, "PlantError: diverged", "").tolist(), pa.string()),
    }
    for m in sorted({*st.metrics, st.worst_by}):
        v = rng.lognormal(0.0, 0.5, n)
        cols[m] = pa.array(v, mask=failed)
    viol = rng.integers(1, 40, n) * (rng.random(n) < 0.1)
    cols["violations_act.count"] = pa.array(viol, mask=failed)
    path = folder / "runs.parquet"
    pq.write_table(pa.table(cols), path)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--out", type=Path, default=None, help="JSON file (default: bench/results/)")
    args = ap.parse_args()
    if args.rows < 1:
        ap.error(f"--rows must be an integer >= 1, got {args.rows}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # its import is not the summary's cost

    from quadmpc.sim.studies import runner, summary
    from quadmpc.sim.studies.store import Table

    def rss() -> float:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        st = _study(args.rows, folder)
        t = Table(table(args.rows, folder), "", [])
        t.load()
        m0, t0, c0 = rss(), time.perf_counter(), time.process_time()
        rows, fcols = runner._summary_rows(st, t)
        t1 = time.perf_counter()
        md = summary.markdown(st, rows, fcols)
        t2 = time.perf_counter()
        written = summary.figures(st, rows, fcols, folder / "figures")
        t3 = time.perf_counter()
        worst = summary.worst(st, rows)
        t4 = time.perf_counter()
        cpu = time.process_time() - c0
    out = {
        "machine": f"{platform.machine()} {platform.python_version()}",
        "rows": args.rows,
        "read_columns_s": round(t1 - t0, 3),
        "markdown_s": round(t2 - t1, 3),
        "figures_s": round(t3 - t2, 3),
        "worst_s": round(t4 - t3, 3),
        "summary_and_figures_s": round(t3 - t0, 3),
        "cpu_s": round(cpu, 3),
        "peak_rss_growth_mb": round(rss() - m0, 1),
        "summary_md_lines": md.count("\n"),
        "figures": len(written),
        "worst_runs": len(worst),
    }
    text = json.dumps(out, indent=2)
    print(text)
    path = args.out or (
        Path(__file__).parent / "results" / "study_summary.json" if args.rows == 1_000_000 else None
    )
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")


if __name__ == "__main__":
    main()
