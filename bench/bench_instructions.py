"""Instruction count of the cascade per simulated second, under valgrind's callgrind.

Wall-clock benchmarks (``bench_cascade.py``) move by +-5 % between identical runs on a shared
machine, too much to show a 3 % difference. ``valgrind --tool=callgrind`` counts the
instructions a process executes instead: the same code on the same inputs gives the same count
(to a few parts in 10^5 here) whatever else the machine is doing.

A process's count includes Python's start-up and the imports, so each tree is measured twice, with
a short and a long run of the same scenario, each after the same warm-up run; the difference
divided by the difference in simulated time is the cost of one simulated second of the loop
(the MPC, the inner loop, MuJoCo, the logs), and nothing else.

Two interpreters can be compared (``--python`` for this tree, ``--baseline-python`` for another
checkout's virtual environment, e.g. a clone of an earlier commit): the JSON keeps both counts
and their ratio.

Usage:
  python bench/bench_instructions.py [--scenario spiral] [--mode full] [--preview]
      [--short 2] [--long 12] [--baseline-python OTHER/.venv/bin/python] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_COLLECTED = re.compile(r"Collected\s*:\s*(\d+)")


def _child(scenario: str, mode: str, preview: bool, duration: float) -> None:
    """The measured process: a warm-up run of 1 s, then one run of ``duration`` s."""
    from dataclasses import replace

    from quadmpc.sim.run import scenarios
    from quadmpc.sim.run.cascade import RunSettings, run

    sc = scenarios.get(scenario)
    settings = RunSettings(mode=mode, preview=preview)
    run(replace(sc, duration=1.0, settle_time=0.0), settings)
    res = run(replace(sc, duration=duration, settle_time=0.0), settings)
    print(f"steps {res.t_phys.size}")


def count(python: str, scenario: str, mode: str, preview: bool, duration: float) -> int:
    """Instructions executed by one child process (callgrind's 'Collected' total)."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        raise SystemExit("bench_instructions: valgrind is not installed (apt-get install valgrind)")
    env = dict(os.environ, PYTHONHASHSEED="0", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            valgrind,
            "--tool=callgrind",
            f"--callgrind-out-file={Path(tmp) / 'cg.out'}",
            python,
            str(Path(__file__).resolve()),
            "--child",
            "--scenario",
            scenario,
            "--mode",
            mode,
            "--duration",
            repr(duration),
        ] + (["--preview"] if preview else [])
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    found = _COLLECTED.findall(proc.stderr)
    if proc.returncode != 0 or not found:
        raise SystemExit(f"bench_instructions: the child failed:\n{proc.stderr[-2000:]}")
    return int(found[-1])


def per_second(python: str, args: argparse.Namespace) -> dict:
    short = count(python, args.scenario, args.mode, args.preview, args.short)
    long = count(python, args.scenario, args.mode, args.preview, args.long)
    return {
        "instructions_short": short,
        "instructions_long": long,
        "instructions_per_sim_second": (long - short) / (args.long - args.short),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="spiral")
    ap.add_argument("--mode", default="full", choices=("full", "ideal"))
    ap.add_argument("--preview", action="store_true")
    ap.add_argument("--short", type=float, default=2.0, help="simulated seconds of the short run")
    ap.add_argument("--long", type=float, default=12.0, help="simulated seconds of the long run")
    ap.add_argument("--python", default=sys.executable, help="the interpreter of this tree")
    ap.add_argument("--baseline-python", default=None, help="another tree's interpreter")
    ap.add_argument("--out", type=Path, default=Path("bench/results/instructions.json"))
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--duration", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(args.scenario, args.mode, args.preview, args.duration)
        return 0
    if not 0 < args.short < args.long:
        ap.error(f"--short and --long must satisfy 0 < short < long, got {args.short}, {args.long}")
    what = f"{args.scenario} {args.mode}{' preview' if args.preview else ''}"
    out: dict = {"what": what, "short_s": args.short, "long_s": args.long}
    out["baseline_given"] = args.baseline_python is not None
    out["tree"] = per_second(args.python, args)
    line = f"{what}: {out['tree']['instructions_per_sim_second'] / 1e6:.1f} M instructions/sim s"
    if args.baseline_python:
        out["baseline"] = per_second(args.baseline_python, args)
        ratio = (
            out["tree"]["instructions_per_sim_second"]
            / (out["baseline"]["instructions_per_sim_second"])
        )
        out["ratio_to_baseline"] = ratio
        line += (
            f"; baseline {out['baseline']['instructions_per_sim_second'] / 1e6:.1f} M"
            f" -> ratio {ratio:.4f} ({(ratio - 1) * 100:+.2f} %)"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(line)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
