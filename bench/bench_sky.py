"""Whole runs in the shared sky (issue 28) and how their cost grows with the vehicles.

The cost of one MPC step with obstacle rows against without is ``bench/bench_avoid.py``'s; this
script times what a user runs (``quadmpc.run``, full mode, the built-in worlds): the corridor
with the rows and without (the paper's MPC, which ends at the contact), the gate course, and
antipodal swaps of 2, 4 and 8 vehicles on the same 4 m circle (``[world.swap]``, 1 m/s lines).
Per run: wall time, simulated time, wall per simulated second and per vehicle, status, minimum
clearance and separation, vehicles at their goals, vehicle 0's QP median and p99.

BLAS runs on one thread (``OPENBLAS_NUM_THREADS=1`` unless set), as in bench_avoid.py.

Usage:
  python bench/bench_sky.py [--out bench/results/sky.json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import platform
import time
from pathlib import Path

CASES: tuple[tuple[str, dict], ...] = (
    ("corridor", {"base": "corridor"}),
    ("corridor, rows off", {"base": "corridor", "avoid": {"enabled": False}}),
    ("gates", {"base": "gates"}),
    *(
        (
            f"swap of {n}",
            {
                "base": "swap8",
                "name": f"swap{n}",
                "duration": 14.0,
                "world": {"swap": {"count": n, "radius": 4.0}},
            },
        )
        for n in (2, 4, 8)
    ),
)


def main() -> None:
    import quadmpc

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("bench/results/sky.json"))
    a = ap.parse_args()
    rows = []
    for label, table in CASES:
        t0 = time.perf_counter()
        res = quadmpc.run(table)
        wall = time.perf_counter() - t0
        m = res.metrics
        sim_s = float(res.raw.t_phys[-1] + res.raw.dt) if res.raw.t_phys.size else 0.0
        v = int(m["vehicles"])
        row = {
            "case": label,
            "status": res.status,
            "vehicles": v,
            "wall_s": round(wall, 3),
            "simulated_s": round(sim_s, 3),
            "wall_per_simulated_s": round(wall / sim_s, 4) if sim_s else None,
            "wall_per_vehicle_second": round(wall / sim_s / v, 4) if sim_s else None,
            "reached_goals": m["reached_goals"],
            "min_clearance_m": m["min_clearance_m"],
            "min_separation_m": m["min_separation_m"],
            "max_slack_m": m["max_slack_m"],
            "qp_median_us": m["qp_median_us"],
            "qp_p99_us": m["qp_p99_us"],
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
    result = {
        "what": "whole runs in the shared sky (quadmpc.run, full mode, built-in worlds)",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "runs": rows,
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=2, allow_nan=False, default=str) + "\n")
    print(f"-> {a.out}")


if __name__ == "__main__":
    main()
