"""Benchmark of one MPC step with obstacle rows (issue 28) against the same step without.

A closed loop on the exact double integrator flies from (0, 0, 1) m to (6, 0, 1) m through a
field of vertical cylinders (and, in the second world, at a wall it must stop before). Each
step the rows come from :func:`quadmpc.mpc.obstacles.obstacle_halfspaces` on the previous plan
(its predicted positions shifted by one step; the start position on the first), inflated by
0.3 m, R rows per prediction step on the steps 1 .. S; R = 0 is the paper's MPC
(``position_rows = 0``), which flies through the obstacles. S = N (keys ``.../R{R}``) puts rows
and slacks on every step; S = 2M = 20 (keys ``.../R{R}/S20``, the MPC's ``row_steps``) is what
the shared sky flies (``quadmpc.sim.sky.run.ROW_REACH``): a QP of 3M + S variables instead of
3M + N. Timed per step: the MPC's own ``solve_time`` (gradient, bounds,
the rows' matrix and the solve) and the whole ``MPC.step`` call; the rows' construction
(``obstacle_halfspaces``) is timed apart. Also reported: iterations, failed steps, PIQP's and
Clarabel's unpolished answers, the largest slack and the plan's largest row violation.

Each configuration flies its own closed loop (the rows change the flight), so the QPs differ
between R; N = 70 and N = 40 with M = 10 (the paper's horizons and a shorter one). BLAS runs on
one thread (``OPENBLAS_NUM_THREADS=1`` unless set): on a loaded 2-core machine numpy's threads
made the same steps up to 50 times slower.

Usage: python bench/bench_avoid.py [--out FILE.json] [--steps K] [--repeats R]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from quadmpc.mpc.config import MPCConfig
from quadmpc.mpc.controller import MPC
from quadmpc.mpc.obstacles import Box, Cylinder, obstacle_halfspaces

START = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0])
GOAL = np.array([6.0, 0.0, 1.0])
INFLATE = 0.3
WORLDS = {
    "field": (
        Cylinder((1.5, 0.15, 1.0), 0.25, 1.5),
        Cylinder((2.5, -0.4, 1.0), 0.3, 1.5),
        Cylinder((3.5, 0.3, 1.0), 0.25, 1.5),
        Cylinder((4.5, -0.1, 1.0), 0.3, 1.5),
    ),
    "wall": (Box((3.0, 0.0, 1.0), (0.1, 5.0, 5.0)),),
}
BACKENDS = (("pyramid", "piqp"), ("pyramid", "daqp"), ("cone", "clarabel"))


def fly(
    world: str, constraint: str, solver: str, N: int, R: int, steps: int, S: int | None = None
) -> dict:
    cfg = MPCConfig(constraint=constraint, N=N)
    S = N if S is None else S
    shapes = WORLDS[world]
    ts = cfg.ts
    Ad = np.kron(np.eye(3), np.array([[1.0, ts], [0.0, 1.0]]))
    Bd = np.kron(np.eye(3), np.array([[ts * ts / 2.0], [ts]]))
    mpc = MPC(cfg, solver=solver, position_rows=R, row_steps=S) if R else MPC(cfg, solver=solver)
    x = START.copy()
    plan = np.tile(x[0::2], (N, 1))
    solve, call, rows_t, iters = [], [], [], []
    fails, slack, viol = 0, 0.0, 0.0
    for _ in range(steps):
        rows = None
        if R:
            t0 = time.perf_counter()
            rows = obstacle_halfspaces(shapes, plan[:S], INFLATE, R)
            rows_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = mpc.step(x, GOAL, rows)
        call.append(time.perf_counter() - t0)
        solve.append(res.solve_time)
        iters.append(res.iterations)
        fails += not res.ok
        if res.ok:
            slack = max(slack, res.slack)
            if rows is not None:
                A, b = rows
                v = np.einsum("jra,ja->jr", A, res.y_pred[:S]) - b
                viol = max(viol, float(np.maximum(v, 0.0).max()))
            plan = np.vstack([res.y_pred[1:], res.y_pred[-1:]])
        x = Ad @ x + Bd @ res.u
    us = 1e6
    out = {
        "steps": steps,
        "step_median_us": float(np.median(solve) * us),
        "step_p90_us": float(np.percentile(solve, 90) * us),
        "step_max_us": float(np.max(solve) * us),
        "call_median_us": float(np.median(call) * us),
        "iterations_median": float(np.median(iters)),
        "iterations_max": int(np.max(iters)),
        "failed_steps": int(fails),
        "unpolished": int(getattr(mpc.backend, "polish_failures", 0)),
        "max_slack_m": slack,
        "max_row_violation_m": viol,
        "final_x_m": float(x[0]),
    }
    if rows_t:
        out["rows_median_us"] = float(np.median(rows_t) * us)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("bench/results/avoid.json"))
    ap.add_argument("--steps", type=int, default=120, help="closed-loop steps per run (6 s)")
    ap.add_argument("--repeats", type=int, default=1, help="runs per configuration (medians)")
    args = ap.parse_args(argv)
    out: dict = {
        "what": (
            "MPC.step with R obstacle rows per prediction step (M=10) on every step or on the "
            "first S, closed loop through a cylinder field and at a wall; R=0 is the paper's QP"
        ),
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS", ""),
        "runs": {},
    }
    for world in WORLDS:
        for constraint, solver in BACKENDS:
            for N in (70, 40):
                for R, S in ((0, None), (4, None), (8, None), (4, 20), (8, 20)):
                    reps = [
                        fly(world, constraint, solver, N, R, args.steps, S)
                        for _ in range(args.repeats)
                    ]
                    best = min(reps, key=lambda d: d["step_median_us"])
                    key = f"{world}/{solver}/N{N}/R{R}" + (f"/S{S}" if S else "")
                    out["runs"][key] = best
                    print(
                        f"{key:28s} step median {best['step_median_us']:9.1f} us  "
                        f"p90 {best['step_p90_us']:9.1f}  iters {best['iterations_median']:4.1f}"
                        f"  failed {best['failed_steps']}  unpolished {best['unpolished']:3d}  "
                        f"slack {best['max_slack_m']:.1e}  viol {best['max_row_violation_m']:.1e}"
                        f"  x_end {best['final_x_m']:.3f}",
                        flush=True,
                    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
