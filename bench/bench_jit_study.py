"""The compiled 1 kHz loop (issue 18) through the study engines: the per-run gain on the local
engine and on Ray, each worker process's start-up included.

The study: the paper's 60 s ``spiral`` in full mode, ``--runs`` runs (16) with a random start
(1 cm), on 2 workers. Each engine runs it three times, ``QUADMPC_JIT=0`` (the Python loop), ``1``
(compiled from the first run) and ``auto`` (the default: compiled once a worker has flown 240 s),
every time in a fresh driver process started by this script, so that every worker pays its own
start-up (numba's import and the cache's load, in its first run; Ray also starts its cluster and
its workers). The numba cache is warm (the first use on a machine adds a ~2 s compile, once).

Reported per engine and mode: the study's wall time, the mean run time (``run_wall_s``: the whole
run, set-up and the worker's start-up included) and the mean loop time (``wall_s``), and the gain
of ``1`` and ``auto`` over ``0``, next to the single-process gain of ``bench_jit.py``.

Usage: python bench/bench_jit_study.py [--out FILE.json] [--runs R] [--jobs J]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STUDY = """
name = "jit"
base = "spiral"
seed = 3
runs = {runs}
[set]
"run.mode" = "full"
[random]
"initial_position" = {{ normal = {{ mean = [0, 0, 0], std = [0.01, 0.01, 0.01] }} }}
[output]
metrics = ["rms_error_settled_m"]
"""

MODES = ("0", "1", "auto")


def one(engine: str, runs: int, jobs: int) -> dict:
    """One study in this process (the driver); its numbers as a dict."""
    import pyarrow.parquet as pq

    from quadmpc.sim.studies import runner, spec

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        study = spec.loads(STUDY.format(runs=runs), "jit", out, set(runner.metric_names()))
        res = runner.run(study, out, engine=engine, jobs=jobs)
        table = pq.read_table(
            res.folder / "runs.parquet", columns=["index", "wall_s", "run_wall_s"]
        )
        rows = sorted(zip(*(table.column(c).to_pylist() for c in table.column_names), strict=True))
    loop = [r[1] for r in rows]
    whole = [r[2] for r in rows]
    return {
        "study_wall_s": res.wall_s,
        "runs": res.total,
        "failed": res.failed,
        "mean_run_wall_s": sum(whole) / len(whole),
        "mean_loop_s": sum(loop) / len(loop),
        "run_wall_s": whole,
        "loop_s": loop,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("bench/results/jit_study.json"))
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--engines", default="local,ray")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)  # the child: one engine
    args = ap.parse_args(argv)
    if args.one is not None:
        print(json.dumps(one(args.one, args.runs, args.jobs)))
        return 0
    results: dict[str, dict[str, dict]] = {}
    for engine in args.engines.split(","):
        for mode in MODES:
            env = dict(os.environ, QUADMPC_JIT=mode)
            t0 = time.perf_counter()
            cmd = [sys.executable, __file__, "--one", engine]
            cmd += ["--runs", str(args.runs), "--jobs", str(args.jobs)]
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
            if proc.returncode != 0:
                print(proc.stderr[-2000:], file=sys.stderr)
                return 1
            r = json.loads(proc.stdout.strip().splitlines()[-1])
            r["process_wall_s"] = time.perf_counter() - t0
            results.setdefault(engine, {})[mode] = r
    lines = [
        f"{'engine':<7}{'QUADMPC_JIT':>12}{'study s':>9}{'run s':>8}{'loop s':>8}"
        f"{'per-run gain':>13}{'study gain':>11}"
    ]
    for engine, by in results.items():
        base = by["0"]
        for mode, r in by.items():
            r["run_gain"] = base["mean_run_wall_s"] / r["mean_run_wall_s"]
            r["study_gain"] = base["study_wall_s"] / r["study_wall_s"]
            lines.append(
                f"{engine:<7}{mode:>12}{r['study_wall_s']:>9.2f}{r['mean_run_wall_s']:>8.3f}"
                f"{r['mean_loop_s']:>8.3f}{r['run_gain']:>12.2f}x{r['study_gain']:>10.2f}x"
            )
    doc = {
        "what": f"{args.runs} runs of the 60 s spiral, full mode, {args.jobs} workers",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print("\n".join(lines))
    print("run s: a run's whole wall time in its worker (set-up and start-up included)")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
