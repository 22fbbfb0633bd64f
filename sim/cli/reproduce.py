"""``quadmpc reproduce``: the options; the runs, figures and report are
:func:`quadmpc.sim.run.reproduce.reproduce`'s."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from quadmpc.sim.cli._common import (
    DIVERGED,
    add_video_options,
    check_out_folder,
    positive_int,
    video_plan,
)
from quadmpc.sim.control import loader
from quadmpc.sim.run import reproduce


def add_parser(sub: Any) -> None:
    """The ``reproduce`` command's parser."""
    rep = sub.add_parser(
        "reproduce",
        help="every paper scenario and sweep in both modes, then a summary table",
        description="Run every paper scenario and sweep in ideal and full mode (and the spiral "
        "with preview), write each run's files to OUT/, and print a summary table.",
    )
    rep.add_argument(
        "--out", type=Path, default=Path("results"), help="output folder (default: results)"
    )
    rep.add_argument(
        "--record",
        action="store_true",
        help="also save a Rerun recording per run (<run folder>/recording.rrd)",
    )
    rep.add_argument(
        "--jobs",
        type=positive_int("--jobs"),
        default=None,
        help="worker processes (default: the number of cores)",
    )
    add_video_options(rep, "also render a video.mp4 into every paper run's folder")
    rep.add_argument(
        "--controller",
        action="append",
        default=[],
        metavar="SPEC",
        help="add a controller (package.module:factory or path/to/file.py:factory) to the "
        "comparison table, on every scenario (repeatable)",
    )


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``quadmpc reproduce [options]``: check the options, run, print the summary table."""
    check_out_folder(args.out)
    specs = []
    for spec in args.controller:  # a controller that does not load is bad input, before any run
        resolved = loader.resolve_spec(spec)
        loader.make(resolved)
        specs.append(resolved)
    video = video_plan(args, 0, isolated=True)
    rows, extra, report, wall = reproduce.reproduce(
        args.out, tuple(specs), record=args.record, jobs=args.jobs, video=video
    )
    print(reproduce.summary_table(rows))
    print(
        f"\n{len(rows)} paper runs (and {len(extra)} more for the constraint-set comparison) in "
        f"{wall:.1f} s; rms over t >= settle time; "
        "viol c/a = samples outside the true limits, commanded / actual; files in "
        f"{args.out}/; figures and tables in {report}",
    )
    diverged = [m["name"] for m in rows if m["status"] == "diverged"]
    if diverged:
        print(f"quadmpc: {len(diverged)} run(s) diverged: {', '.join(diverged)}", file=sys.stderr)
        return DIVERGED
    return 0
