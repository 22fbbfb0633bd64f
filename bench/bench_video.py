"""Benchmark of ``--video``: wall seconds of rendering and encoding per simulated second.

Runs the paper's spiral (with preview) for ``--duration`` simulated seconds once, then films it
with :func:`quadmpc.sim.output.video.write_video` at each size (30 fps, real time: 30 frames per
simulated second), ``--repeats`` times alternating the sizes, and reports the median wall time
per simulated second, and per frame, with the CPU time of the process (all its threads: on a
shared machine the wall time grows with the neighbours' load, which the JSON records). MuJoCo
renders on the CPU here (``MUJOCO_GL=egl``, Mesa's llvmpipe); PyAV encodes H.264 (libx264,
preset veryfast, crf 23).

Usage: python bench/bench_video.py [--out FILE.json] [--duration S] [--repeats R]
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import argparse
import dataclasses
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import mujoco

from quadmpc.sim.output.video import VideoOptions, write_video
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.cascade import RunSettings, run

SIZES = ((640, 480), (1280, 720))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sc = dataclasses.replace(scenarios.spiral(), duration=args.duration, settle_time=1.0)
    res = run(sc, RunSettings(mode="full", preview=True))
    times: dict[str, list[float]] = {f"{w}x{h}": [] for w, h in SIZES}
    cpu: dict[str, list[float]] = {k: [] for k in times}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for w, h in SIZES:
                t0, c0 = time.perf_counter(), time.process_time()
                write_video(res, Path(tmp) / f"{w}x{h}.mp4", VideoOptions(width=w, height=h))
                times[f"{w}x{h}"].append(time.perf_counter() - t0)
                cpu[f"{w}x{h}"].append(time.process_time() - c0)
        sizes_bytes = {k: (Path(tmp) / f"{k}.mp4").stat().st_size for k in times}
    frames = VideoOptions().frame_times(float(res.t_phys[-1])).size
    report = {
        "simulated_s": args.duration,
        "frames": frames,
        "fps": 30,
        "per_size": {
            k: {
                "wall_s": v,
                "median_s_per_sim_s": statistics.median(v) / args.duration,
                "median_ms_per_frame": 1e3 * statistics.median(v) / frames,
                "cpu_s": cpu[k],
                "median_cpu_s_per_sim_s": statistics.median(cpu[k]) / args.duration,
                "file_bytes": sizes_bytes[k],
            }
            for k, v in times.items()
        },
        "mujoco": mujoco.__version__,
        "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
    }
    for k, v in report["per_size"].items():
        print(
            f"{k}: {v['median_s_per_sim_s']:.2f} s per simulated second "
            f"({v['median_ms_per_frame']:.1f} ms per frame; CPU "
            f"{v['median_cpu_s_per_sim_s']:.2f} s per simulated second; "
            f"{v['file_bytes'] / 1e3:.0f} kB)"
        )
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
