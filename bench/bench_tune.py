"""Tunings on the figure eight: trials/s on 1 and 2 workers, and a trial's cost against a
study run of the same scenario.

The tuning: examples/figure_eight.toml (10 s, full mode, preview) with N = 20, M = 10 fixed
and the weights searched (``mpc.rho``, ``mpc.mu``, log ranges), so that every trial costs
about the same (the horizons, which set the QP's size, stay put); two training seeds per
trial, no held-out seeds. ``--engine local`` with 1 and 2 workers (a batch of ``jobs`` trials
at a time). The study: the same scenario, the same number of runs (trials x seeds), its
weights drawn at random, on the same engine and workers. "cost" = tuning wall / study wall
for the same runs: what Optuna (asking, telling, SQLite writes), the batches' worker start-up
and the report (held-out flights excluded: none) add.

    .venv/bin/python bench/bench_tune.py --out bench/results/tune.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

from quadmpc.sim.studies import runner, spec, tuner, tuning

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

TUNE = """
name = "bench-tune"
scenario = "{scenario}"
seed = 1
seed_path = "sensors.seed"
seeds = [1, 2]
trials = {trials}
[set]
duration = 10.0
settle_time = 3.0
"mpc.N" = 20
"mpc.M" = 10
[space]
"mpc.rho" = {{ float = [1e-3, 1], log = true }}
"mpc.mu" = {{ float = [0.3, 3], log = true }}
[objective]
metric = "rms_error_settled_m"
prune = false
"""

STUDY = """
name = "bench-study"
scenario = "{scenario}"
seed = 1
runs = {runs}
seed_path = "sensors.seed"
[set]
duration = 10.0
settle_time = 3.0
"mpc.N" = 20
"mpc.M" = 10
[random]
"mpc.rho" = {{ loguniform = [1e-3, 1] }}
"mpc.mu" = {{ loguniform = {{ low = [0.3, 0.3, 0.3], high = [3, 3, 3] }} }}
[output]
metrics = ["rms_error_settled_m"]
"""


def one_tune(jobs: int, trials: int, out: Path) -> dict:
    text = TUNE.format(scenario=EXAMPLES / "figure_eight.toml", trials=trials)
    t = tuning.loads(text, "bench", out)
    t0 = time.perf_counter()
    res = tuner.run(t, out, engine="local", jobs=jobs)
    wall = time.perf_counter() - t0
    runs = res.trials * t.runs_per_trial
    return {
        "kind": "tune",
        "workers": jobs,
        "trials": res.trials,
        "runs": runs,
        "failed": res.failed,
        "wall_s": wall,
        "trials_per_s": res.trials / wall,
        "runs_per_s": runs / wall,
    }


def one_study(jobs: int, runs: int, out: Path) -> dict:
    text = STUDY.format(scenario=EXAMPLES / "figure_eight.toml", runs=runs)
    st = spec.loads(text, "bench", out, set(runner.metric_names()))
    res = runner.run(st, out, engine="local", jobs=jobs)
    return {
        "kind": "study",
        "workers": jobs,
        "runs": res.total,
        "failed": res.failed,
        "wall_s": res.wall_s,
        "runs_per_s": res.total / res.wall_s,
        "summary_s": res.summary_s,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument("--repeat", type=int, default=2, help="rounds; medians are reported")
    ap.add_argument("--out", type=Path, default=None, help="JSON file for the numbers")
    args = ap.parse_args()
    runner.metric_names()  # the probe run, once
    samples: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        for k in range(args.repeat):  # alternate, so that load changes hit every case
            for jobs in (1, 2):
                r = one_tune(jobs, args.trials, t / f"tune-{jobs}-{k}")
                samples.setdefault(f"tune {jobs}", []).append(r)
                s = one_study(jobs, r["runs"], t / f"study-{jobs}-{k}")
                samples.setdefault(f"study {jobs}", []).append(s)
    rows = {}
    for name, rs in samples.items():
        med = dict(rs[0])
        for key in ("wall_s", "runs_per_s", "trials_per_s"):
            if key in med:
                med[key] = statistics.median(r[key] for r in rs)
        med["samples"] = rs
        rows[name] = med
    print(
        f"{'':<10}{'workers':>8}{'trials':>8}{'runs':>6}{'wall s':>8}{'trials/s':>10}{'runs/s':>8}"
    )
    for name, r in rows.items():
        tps = f"{r['trials_per_s']:>10.2f}" if "trials_per_s" in r else f"{'':>10}"
        print(
            f"{name:<10}{r['workers']:>8}{r.get('trials', ''):>8}{r['runs']:>6}"
            f"{r['wall_s']:>8.2f}{tps}{r['runs_per_s']:>8.2f}"
        )
    cost = {j: rows[f"tune {j}"]["wall_s"] / rows[f"study {j}"]["wall_s"] for j in (1, 2)}
    speedup = rows["tune 2"]["trials_per_s"] / rows["tune 1"]["trials_per_s"]
    for j in (1, 2):
        per_trial = (rows[f"tune {j}"]["wall_s"] - rows[f"study {j}"]["wall_s"]) / args.trials
        print(
            f"{j} worker(s): a tuning's runs cost {cost[j]:.2f}x a study's of the same runs "
            f"({per_trial * 1e3:+.0f} ms per trial)"
        )
    print(f"trials/s, 2 workers over 1: {speedup:.2f}x")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        doc = {
            "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
            "trials": args.trials,
            "runs_per_trial": 2,
            "tune_over_study_wall": cost,
            "two_over_one_worker": speedup,
            "results": rows,
        }
        args.out.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
