"""Benchmark of the compiled 1 kHz loop (issue 18) against the Python loop and the physics floor.

One process, the paper's 60 s ``spiral`` in full mode (MPC every 50 ms, MRP PD + mixer at 1 kHz,
MuJoCo RK4 at 1 ms). Each repeat times, alternating on a shared machine: the physics floor (the
same number of bare ``mj_step`` calls from Python, as bench_cascade.py), the spiral with PIQP
through the Python loop and through the compiled one, the same with DAQP, and the spiral with
every condition on (bench_cascade.py's :data:`LOADED`) both ways. Every ratio is the median of
the per-repeat ratios to that repeat's floor. It also checks that the two loops agree: the 1 kHz
positions bit for bit and ``spiral-full-preview``'s rms after 20 s.

Usage: python bench/bench_jit.py [--out FILE.json] [--repeats R]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_cascade import LOADED, floor

from quadmpc.sim.run import jit, metrics, scenarios
from quadmpc.sim.run.cascade import RunSettings, run


def _timed(sc: scenarios.Scenario, settings: RunSettings, compiled: bool) -> tuple[float, object]:
    os.environ["QUADMPC_JIT"] = "1" if compiled else "0"
    res = run(sc, settings)
    return res.wall_s, res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("bench/results/jit.json"))
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    # start-up: numba's import and the cache's load (or the compile), once per process
    t0 = time.perf_counter()
    os.environ["QUADMPC_JIT"] = "1"
    if jit.kernels() is None:
        print("the compiled loop is not available here", file=sys.stderr)
        return 1
    startup_s = time.perf_counter() - t0
    sc = scenarios.spiral()
    cases = {
        "piqp": (sc, RunSettings(mode="full")),
        "daqp": (sc, RunSettings(mode="full", solver="daqp")),
        "conditions": (replace(sc, conditions=LOADED), RunSettings(mode="full")),
    }
    _timed(sc, RunSettings(mode="full"), True)  # warm both paths (imports, first solve)
    _timed(sc, RunSettings(mode="full"), False)
    walls: dict[str, list[float]] = {"floor": []}
    for name in cases:
        walls[f"{name}_python"], walls[f"{name}_compiled"] = [], []
    n_steps = int(sc.duration / 0.001)
    for _ in range(args.repeats):
        walls["floor"].append(floor(n_steps))
        for name, (s, st) in cases.items():
            walls[f"{name}_python"].append(_timed(s, st, False)[0])
            walls[f"{name}_compiled"].append(_timed(s, st, True)[0])
    f = np.asarray(walls["floor"])
    out: dict[str, object] = {
        "what": f"{sc.name} ({sc.duration:g} s) full mode: Python loop, compiled loop, floor",
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "mujoco": mujoco.__version__,
        "physics_steps": n_steps,
        "startup_s": startup_s,
        "wall_s": walls,
        "floor_median_s": float(np.median(f)),
    }
    lines = [f"physics floor: median {np.median(f):.3f} s ({sc.duration / np.median(f):.0f}x)"]
    for name in cases:
        for path in ("python", "compiled"):
            w = np.asarray(walls[f"{name}_{path}"])
            ratio = float(np.median(w / f))
            out[f"ratio_{name}_{path}"] = ratio
            out[f"real_time_factor_{name}_{path}"] = sc.duration / float(np.median(w))
        gain = float(np.median(np.asarray(walls[f"{name}_python"]) / walls[f"{name}_compiled"]))
        out[f"speedup_{name}"] = gain
        lines.append(
            f"{name:10s}: Python {out[f'ratio_{name}_python']:.2f}x the floor "
            f"({out[f'real_time_factor_{name}_python']:.0f}x real time), compiled "
            f"{out[f'ratio_{name}_compiled']:.2f}x ({out[f'real_time_factor_{name}_compiled']:.0f}x"
            f" real time), compiled {gain:.2f}x faster"
        )
    # agreement: the 1 kHz positions and spiral-full-preview's rms after 20 s
    pv = RunSettings(mode="full", preview=True)
    _, a = _timed(sc, pv, False)
    _, b = _timed(sc, pv, True)
    ra = metrics.compute(a)["rms_error_settled_m"]
    rb = metrics.compute(b)["rms_error_settled_m"]
    out["preview_rms_settled_m"] = {"python": ra, "compiled": rb, "difference": abs(ra - rb)}
    out["preview_pos_bit_identical"] = a.pos.tobytes() == b.pos.tobytes()
    lines.append(
        f"spiral-full-preview rms after 20 s: Python {ra!r} m, compiled {rb!r} m "
        f"(difference {abs(ra - rb):.1e}); 1 kHz positions bit-identical: "
        f"{out['preview_pos_bit_identical']}"
    )
    lines.append(f"start-up (numba import + cache load or compile): {startup_s:.2f} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
