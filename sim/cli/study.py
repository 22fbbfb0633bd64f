"""``quadmpc study``: the options, their checks and the final line; the study is
:func:`quadmpc._api.carry_out`'s, as for :func:`quadmpc.study`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from quadmpc import _api
from quadmpc.errors import QuadmpcError
from quadmpc.settings import add_arguments, declared
from quadmpc.sim.cli._common import (
    add_serve_options,
    add_video_options,
    announcer,
    keep_serving,
    serve_options_of,
    start_server,
    video_plan,
)
from quadmpc.sim.output.serve import check_ports
from quadmpc.sim.studies import spec
from quadmpc.sim.studies.builtin import BUILTIN
from quadmpc.sim.studies.options import StudyOptions


def add_parser(sub: Any) -> None:
    st = sub.add_parser(
        "study",
        help="many runs over a grid of settings and random draws (a study file or a built-in)",
        description="Run a study (FILE.toml, or a built-in NAME; 'quadmpc study list' lists "
        "them) and write OUT/<study>/: runs.parquet, summary.md, figures/.",
    )
    st.add_argument("study", metavar="FILE.toml|NAME|list", help="a study file, a name, or list")
    add_arguments(st, declared(StudyOptions))  # --out, --engine, --jobs, ... --run-timeout
    add_serve_options(
        st,
        "with --record: serve the worst runs' recordings in Rerun's web viewer on PORT "
        "(default: 9090) once the study is done, until Ctrl-C (or --serve-for)",
    )
    add_video_options(st, "with --record: also a video.mp4 in each worst run's folder")


def cmd_study(args: argparse.Namespace) -> int:
    """``quadmpc study list`` or ``quadmpc study FILE.toml|NAME [options]``."""
    # imported on use, for import cost: pyarrow (quadmpc --help stays cheap)
    from quadmpc.sim.studies import runner

    if args.study == "list":
        for name, text in BUILTIN.items():
            st = spec.loads(text, name, Path.cwd(), set(runner.metric_names()))
            print(f"{name:<12}{st.total:>5} runs  {st.description}")
        return 0
    if not args.record:
        for given, option in ((args.serve is not None, "--serve"), (args.video, "--video")):
            if given:
                raise QuadmpcError(f"{option} needs --record (it is about the worst runs)")
    serve = serve_options_of(args)
    video = video_plan(args, 0, isolated=True)  # the local engine forks workers after it
    if serve is not None:
        check_ports(serve)  # a taken port is bad input before the study, not after it
    opts = StudyOptions.given(vars(args))  # the options' one check (their declarations)
    # the same two calls as quadmpc.study (quadmpc/_api.py): load, then carry out
    study = _api.load_study(args.study)
    res = _api.carry_out(
        study,
        opts.out if opts.out is not None else Path("results"),
        **_api.study_keywords(opts),
        stream=sys.stderr,
        video=video,
    )
    rate = res.ran / res.wall_s if res.wall_s > 0 else 0.0
    skipped = f", {res.skipped} already done" if res.skipped else ""
    print(
        f"study {study.name}: {res.total} runs ({res.ran} run now{skipped}), {res.failed} failed, "
        f"{res.wall_s:.1f} s, {rate:.2f} runs/s on {opts.engine} ({res.workers} "
        f"worker{'s' * (res.workers > 1)}) -> {res.folder}/summary.md"
    )
    if res.unwritten:  # --keep-runs: the runs are in the table, some of their folders are not
        n = len(res.unwritten)
        first = next(iter(res.unwritten.values()))
        print(
            f"quadmpc: error: --keep-runs: {n} run folder{'s' * (n > 1)} could not be written "
            f"into {res.folder / 'runs'} ({first}); their rows and metrics are in runs.parquet, "
            "and --resume --keep-runs writes the missing folders",
            file=sys.stderr,
        )
        return 1
    if serve is None:
        return 0
    recordings = sorted((res.folder / "worst").glob("*/recording.rrd"))
    if not recordings:
        print("quadmpc: no worst run to serve (no run finished)", file=sys.stderr)
        return 0
    server = start_server(serve, recordings)
    try:
        what = f"{len(recordings)} worst runs"
        return keep_serving(server, serve, 0, what, announcer(serve))
    finally:
        server.stop()
