"""A study's driver at scale: its own cost per run at 10^3..10^6 runs, its peak memory, and a
real 30,000-run study against a 3,000-run one (issue 19).

Stub runs: ``engine.execute`` is replaced by a function that returns a realistic row (the row of
one real 1-step run, with the run's index, point and draw; its factor values are run 0's), so
that what is timed is the driver alone: handing out the runs, turning rows into record batches,
writing the part files, merging them, the progress line, the final compaction into
``runs.parquet``. Each size runs in a fresh process (``--child``), which reports its peak
resident memory (``resource.getrusage(RUSAGE_SELF).ru_maxrss``, the driver process only: with
the serial engine the stub runs in it). ``overhead_ms_per_run`` = (wall - validation -
summary) / runs, in wall time; summary.md and the figures are timed apart (``summary_s``);
``first_run_after_s``: from the call to the first run. ``cpu_ms_per_run_all``: the driver
process's CPU time (all its threads, validation and summary included) per run, which a machine
shared with other work does not inflate.

Real runs: 1-step ideal-mode runs (``duration = 0.05``) of the pulse on ``local --jobs 2``,
3,000 then 30,000, each a fresh ``quadmpc study`` process; runs/s over the whole study.

    .venv/bin/python bench/bench_study_scale.py            # all (several minutes)
    .venv/bin/python bench/bench_study_scale.py --quick    # stub runs up to 10^5 only

Prints JSON and writes ``bench/results/study_scale.json``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STUDY = """
name = "scale"
base = "pulse"
seed = 1
runs = {runs}
[set]
duration = 0.05
settle_time = 0.0
"run.mode" = "ideal"
[grid]
"mpc.N" = [20, 40]
[random]
"mpc.phi_max_deg" = {{ uniform = [6, 10] }}
"mpc.M" = {{ choice = [5, 10] }}
[output]
metrics = ["rms_error_settled_m", "max_tilt_act_deg"]
"""


def _study(total: int, folder: Path):
    from quadmpc.sim.studies import runner, spec

    text = STUDY.format(runs=max(1, total // 2))
    return spec.loads(text, "scale", folder, set(runner.metric_names()))


def child(total: int, engine_name: str, jobs: int | None) -> dict:
    """One stub study of ``total`` runs in this process; its numbers."""
    from quadmpc.sim.studies import engine, runner

    with tempfile.TemporaryDirectory() as tmp:
        study = _study(total, Path(tmp))
        real = engine.execute
        row0 = real(next(iter(runner.specs_mod.Runs(study, range(1)))).build())
        per = study.runs

        first: list[float] = []

        def stub(ref, keep_dir=None):
            if not first:
                first.append(time.perf_counter())
            point, draw = divmod(ref.index, per)
            return {**row0, "index": ref.index, "point": point, "draw": draw}

        engine.execute = stub
        try:
            t0, c0 = time.perf_counter(), time.process_time()
            res = runner.run(study, Path(tmp) / "o", engine=engine_name, jobs=jobs)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        finally:
            engine.execute = real
        import pyarrow.parquet as pq

        rows = pq.read_metadata(res.folder / "runs.parquet").num_rows
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    loop = wall - res.validate_s - res.summary_s
    return {
        "runs": res.total,
        "rows_in_runs_parquet": rows,
        "engine": engine_name,
        "wall_s": round(wall, 3),
        "validate_s": round(res.validate_s, 3),
        "first_run_after_s": round(first[0] - t0, 3) if first else None,  # None: in workers
        "write_s": round(res.write_s, 3),
        "summary_s": round(res.summary_s, 3),
        "overhead_ms_per_run": round(1e3 * loop / res.total, 4),
        "cpu_s": round(cpu, 3),
        "cpu_ms_per_run_all": round(1e3 * cpu / res.total, 4),
        "peak_rss_mb": round(peak, 1),
    }


def _in_child(total: int, engine_name: str = "serial", jobs: int | None = None) -> dict:
    cmd = [sys.executable, __file__, "--child", str(total), "--engine", engine_name]
    if jobs:
        cmd += ["--jobs", str(jobs)]
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if r.returncode:
        raise SystemExit(f"child {total} failed: {r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def real(total: int) -> dict:
    """A real study of ``total`` 1-step runs on local --jobs 2 (in a fresh process)."""
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "scale.toml"
        p.write_text(STUDY.format(runs=total // 2))
        quadmpc = Path(sys.executable).with_name("quadmpc")
        cmd = [str(quadmpc), "study", str(p), "--out", str(Path(tmp) / "o")]
        t0 = time.perf_counter()
        r = subprocess.run([*cmd, "--jobs", "2"], capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        if r.returncode:
            raise SystemExit(f"real study of {total} runs failed: {r.stderr[-2000:]}")
        import pyarrow.parquet as pq

        t = pq.read_table(Path(tmp) / "o" / "scale" / "runs.parquet", columns=["status"])
    return {
        "runs": total,
        "rows": t.num_rows,
        "engine": "local --jobs 2",
        "wall_s": round(wall, 2),
        "runs_per_s": round(total / wall, 1),
        "final_line": r.stdout.strip().splitlines()[-1].replace(tmp, "<tmp>"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--engine", default="serial", help=argparse.SUPPRESS)
    ap.add_argument("--jobs", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="stub runs up to 10^5 only, no real runs")
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "study_scale.json"
    )
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child, args.engine, args.jobs)))
        return
    sizes = [1_000, 10_000, 100_000] + ([] if args.quick else [1_000_000])
    stub = [_in_child(n) for n in sizes]
    for s in stub:
        print(json.dumps(s), file=sys.stderr, flush=True)
    per = [s["overhead_ms_per_run"] for s in stub]
    # The cost of each further run: the driver's time between two sizes over the runs between
    # them (a study's fixed cost, about 30-45 ms of compaction and thread start-up, cancels).
    loop = [s["wall_s"] - s["validate_s"] - s["summary_s"] for s in stub]
    marginal = [
        round(1e3 * (loop[i + 1] - loop[i]) / (sizes[i + 1] - sizes[i]), 4)
        for i in range(len(sizes) - 1)
    ]
    out: dict = {
        "machine": f"{platform.machine()} {platform.python_version()}",
        "stub_serial": stub,
        "overhead_flatness": round(max(per) / min(per), 3),
        "overhead_max_ms_per_run": max(per),
        "marginal_ms_per_run": dict(
            zip([f"{a}-{b}" for a, b in itertools.pairwise(sizes)], marginal, strict=True)
        ),
        "marginal_flatness": round(max(marginal) / min(marginal), 3),
        "stub_local_jobs2_1e5": _in_child(100_000, "local", 2),
    }
    if not args.quick:
        small, big = real(3_000), real(30_000)
        out["real_local_jobs2"] = [small, big]
        out["real_rate_ratio_30k_over_3k"] = round(big["runs_per_s"] / small["runs_per_s"], 3)
        out["peak_rss_mb_1e6"] = stub[-1]["peak_rss_mb"]
    text = json.dumps(out, indent=2)
    print(text)
    if not args.quick:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
