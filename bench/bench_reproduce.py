"""Benchmark of ``quadmpc reproduce``'s paper part: serial in one process against the local engine.

Times the 20 runs of :func:`quadmpc.sim.run.reproduce.reproduce_plan` plus the paper's five
figures, end to end (runs, run folders, figures), two ways, alternating: ``serial`` (each run in
this process, one after the other, figures one after the other: what ``reproduce`` did before it
used the study engine) and ``local`` (the study engine's process pool, ``--jobs`` workers,
default the number of cores, and the figures drawn by as many forked processes). The target on
2 cores is local >= 1.6x faster. Medians of R alternating pairs.

Usage: python bench/bench_reproduce.py [--out FILE.json] [--repeats R] [--jobs J]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from quadmpc.sim.output.figures import paper_figures
from quadmpc.sim.run import execute, reproduce


def serial(out: Path) -> float:
    t0 = time.perf_counter()
    runs = {}
    for i, (sc, st) in enumerate(reproduce.reproduce_plan()):
        _, res = execute.run_one(sc, st, out, f"[{i + 1}]")
        runs[res.name] = res
    paper_figures(runs, out / "figures")
    return time.perf_counter() - t0


def local(out: Path, jobs: int | None) -> float:
    t0 = time.perf_counter()
    _, runs = reproduce.run_plan(reproduce.reproduce_plan(), out, jobs=jobs)
    reproduce.draw_figures(runs, [], out / "figures", jobs)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("bench/results/reproduce.json"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=None)
    args = ap.parse_args(argv)
    s_times, l_times = [], []
    devnull = open(os.devnull, "w")
    old_err, sys.stderr = sys.stderr, devnull
    try:
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as d:
                s_times.append(serial(Path(d) / "s"))
                l_times.append(local(Path(d) / "l", args.jobs))
    finally:
        sys.stderr = old_err
        devnull.close()
    s, loc = float(np.median(s_times)), float(np.median(l_times))
    out = {
        "what": "reproduce's 20 paper runs + 5 paper figures, end to end",
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "cores": os.cpu_count(),
        "jobs": args.jobs,
        "serial_s": s_times,
        "local_s": l_times,
        "serial_median_s": s,
        "local_median_s": loc,
        "speedup": s / loc,
        "speedup_pairs_median": float(np.median(np.asarray(s_times) / np.asarray(l_times))),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(
        f"reproduce (paper part): serial {s:.1f} s, local engine {loc:.1f} s: "
        f"{out['speedup_pairs_median']:.2f}x (target >= 1.6x on 2 cores)"
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
