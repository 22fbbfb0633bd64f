"""The shared sky's cost: the MPC step with obstacle rows against without, and whole runs.

1. Per MPC step (``quadmpc.mpc.controller.MPC.step``), on the corridor's closed loop flown on
   the paper's double integrator (eq. 1) for 200 samples: the step's wall time (median, p99,
   max) with position rows R = 0 (today's QP), 4 and 8 per prediction step, for the paper's
   N = 70, M = 10 and for N = 40, on PIQP and DAQP (pyramid) and Clarabel (cone); the time
   to build the rows (``obstacle_halfspaces``) is reported apart.
2. How building the rows grows with the world: 10, 100, 1,000 obstacles (random pillars), N = 70.
3. Whole runs in MuJoCo (``quadmpc.run``): corridor with avoidance on and off, swap4, swap8:
   wall time, real-time factor, status, minimum clearance and separation.

Usage:
  python bench/bench_sky.py [--samples 200] [--no-runs] [--out bench/results/sky.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from quadmpc.mpc.config import MPCConfig
from quadmpc.mpc.controller import MPC
from quadmpc.mpc.obstacles import Cylinder, obstacle_halfspaces

CORRIDOR = (Cylinder((3.0, 0.15, 1.5), 0.25, 1.5), Cylinder((5.5, -0.6, 1.5), 0.25, 1.5))
GOAL = np.array([8.0, 0.0, 1.5])
INFLATE = 0.35 + 0.1  # the default quadrotor's bounding radius plus the default margin [m]


def _fly(mpc: MPC, shapes: tuple, rows: int, samples: int) -> dict[str, float]:
    """The corridor's loop on eq. (1): u held for Ts, the plan shifted each step."""
    cfg = mpc.config
    A, B = mpc.Ad, mpc.Bd
    x = np.array([0.0, 0.0, 0.0, 0.0, 1.5, 0.0])
    r = np.tile(GOAL, (cfg.N, 1)) if cfg.preview else GOAL
    plan = np.tile(x[[0, 2, 4]], (cfg.N, 1))
    step_t, row_t, slack = [], [], 0.0
    for _ in range(samples):
        t0 = time.perf_counter()
        hs = obstacle_halfspaces(shapes, plan, INFLATE, rows) if rows else None
        t1 = time.perf_counter()
        res = mpc.step(x, r, halfspaces=hs) if rows else mpc.step(x, r)
        t2 = time.perf_counter()
        row_t.append(t1 - t0)
        step_t.append(t2 - t1)
        slack = max(slack, float(getattr(res, "slack", 0.0)))
        x = A @ x + B @ res.u
        if res.ok:
            plan = np.vstack([res.y_pred[1:], res.y_pred[-1:]])
    s, h = np.array(step_t) * 1e6, np.array(row_t) * 1e6
    return {
        "step_median_us": float(np.median(s)),
        "step_p99_us": float(np.percentile(s, 99)),
        "step_max_us": float(s.max()),
        "rows_median_us": float(np.median(h)) if rows else 0.0,
        "final_distance_to_goal_m": float(np.linalg.norm(x[[0, 2, 4]] - GOAL)),
        "max_slack_m": slack,
    }


def bench_steps(samples: int) -> list[dict]:
    out = []
    for N, M in ((70, 10), (40, 10)):
        for constraint, solver in (("pyramid", "piqp"), ("pyramid", "daqp"), ("cone", "clarabel")):
            cfg = replace(MPCConfig(), N=N, M=M, constraint=constraint)
            for rows in (0, 4, 8):
                mpc = MPC(cfg, solver=solver, position_rows=rows)
                row = {"N": N, "M": M, "constraint": constraint, "solver": solver, "rows": rows}
                row |= _fly(mpc, CORRIDOR, rows, samples)
                print(json.dumps(row), flush=True)
                out.append(row)
    return out


def bench_world_size() -> list[dict]:
    rng = np.random.default_rng(0)
    plan = np.column_stack([np.linspace(0, 8, 70), np.zeros(70), np.full(70, 1.5)])
    out = []
    for n in (10, 100, 1000):
        shapes = tuple(
            Cylinder((float(x), float(y), 1.5), float(r), 2.0)
            for x, y, r in zip(
                rng.uniform(0, 50, n),
                rng.uniform(-25, 25, n),
                rng.uniform(0.1, 0.5, n),
                strict=True,
            )
        )
        reps = 20
        t0 = time.perf_counter()
        for _ in range(reps):
            obstacle_halfspaces(shapes, plan, INFLATE, 4)
        us = (time.perf_counter() - t0) / reps * 1e6
        row = {"obstacles": n, "N": 70, "rows": 4, "halfspaces_us": us}
        print(json.dumps(row), flush=True)
        out.append(row)
    return out


def bench_runs() -> list[dict]:
    import quadmpc

    out = []
    cases = (
        ("corridor", {}),
        ("corridor", {"avoid": {"enabled": False}}),
        ("swap4", {}),
        ("swap8", {}),
    )
    for name, extra in cases:
        t0 = time.perf_counter()
        res = quadmpc.run({"base": name, **extra})
        wall = time.perf_counter() - t0
        m = res.metrics
        row = {
            "scenario": name,
            "avoid": extra.get("avoid", {}).get("enabled", True),
            "status": res.status,
            "wall_s": wall,
            "simulated_s": float(res.raw.t_phys[-1]) if res.raw.t_phys.size else 0.0,
            "vehicles": m.get("vehicles"),
            "min_clearance_m": m.get("min_clearance_m"),
            "min_separation_m": m.get("min_separation_m"),
            "reached_goals": m.get("reached_goals"),
            "qp_median_us": m.get("qp_time_median_us", m.get("solve_time_median_us")),
        }
        print(json.dumps(row), flush=True)
        out.append(row)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--no-runs", action="store_true", help="only the MPC step and the rows")
    ap.add_argument("--out", type=Path, default=Path("bench/results/sky.json"))
    a = ap.parse_args()
    result = {
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "mpc_step": bench_steps(a.samples),
        "halfspaces_vs_world_size": bench_world_size(),
        "runs": [] if a.no_runs else bench_runs(),
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"-> {a.out}")


if __name__ == "__main__":
    main()
