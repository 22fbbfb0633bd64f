"""``quadmpc tune``: search a scenario's settings with Optuna, the trials flown on the study
engines; the tuning is :func:`quadmpc._api.tune`'s, as for :func:`quadmpc.tune`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from quadmpc import _api
from quadmpc.settings import add_arguments, declared
from quadmpc.sim.cli._common import positive_int
from quadmpc.sim.studies.options import StudyOptions

SHARED = ("out", "engine", "jobs", "address", "resume")
"""The study's options a tuning takes (their declarations: :class:`StudyOptions`)."""


def add_parser(sub: Any) -> None:
    tp = sub.add_parser(
        "tune",
        help="search horizons, weights, thrust sets ... with Optuna (a tune file)",
        description="Tune a scenario's settings (FILE.toml: a study file's shape with a [space] "
        "and an [objective]) and write OUT/<name>/: tune.db, trials.csv, best.toml, report.md, "
        "figures/. Trials run on the study engines; --resume continues a stopped tuning.",
    )
    tp.add_argument("tune", metavar="FILE.toml", help="a tune file")
    add_arguments(tp, [s for s in declared(StudyOptions) if s.name in SHARED])
    tp.add_argument(
        "--trials",
        type=positive_int("--trials"),
        default=None,
        metavar="N",
        help="trials in all, trial 0 the file's own configuration (default: the file's trials)",
    )
    tp.add_argument(
        "--storage",
        default=None,
        metavar="URL",
        help="Optuna storage URL (default: sqlite:///OUT/<name>/tune.db)",
    )


def cmd_tune(args: argparse.Namespace) -> int:
    """``quadmpc tune FILE.toml [options]``."""
    opts = StudyOptions.given({k: v for k, v in vars(args).items() if k in SHARED})
    res = _api.tune(
        args.tune,
        opts.out if opts.out is not None else Path("results"),
        engine=opts.engine,
        jobs=opts.jobs,
        address=opts.address,
        resume=opts.resume,
        storage=args.storage,
        trials=args.trials,
        stream=sys.stderr,
    )
    best = res.best
    what = "no trial meets the constraints"
    if best is not None:
        what = f"best trial {best['number']}: " + ", ".join(
            f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
            for k, v in best["params"].items()
        )
        what += f" -> {best['values'][0]:.4g}"
    print(
        f"tune {res.name}: {res.trials} trials ({res.ran} run now, {res.failed} failed, "
        f"{res.pruned} pruned), {res.wall_s:.1f} s on {opts.engine} ({res.workers} "
        f"worker{'s' * (res.workers > 1)}); {what} -> {res.folder}/report.md"
    )
    return 0
