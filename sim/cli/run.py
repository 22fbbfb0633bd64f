"""``quadmpc run``: one scenario or sweep, its folder, recording, live viewer and video."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

from quadmpc import _api
from quadmpc.errors import QuadmpcError
from quadmpc.settings import add_arguments, keyword_of, run_options
from quadmpc.sim.cli._common import (
    COLLIDED,
    CONTROLLER_FAILED,
    DIVERGED,
    add_serve_options,
    add_video_options,
    announcer,
    check_out_folder,
    check_writable,
    keep_serving,
    serve_options_of,
    start_server,
    video_plan,
)
from quadmpc.sim.run import execute
from quadmpc.sim.run.naming import run_name
from quadmpc.sim.run.reproduce import PAPER, SWEEPS
from quadmpc.sim.run.scenarios import Scenario
from quadmpc.sim.sky.builtin import SKY_SCENARIOS


def add_parser(sub: Any) -> None:
    """The ``run`` command's parser."""
    run = sub.add_parser(
        "run",
        help="run one scenario or sweep",
        description="Run a paper scenario or sweep, or a user scenario from a TOML file, and "
        "write timeseries.csv, metrics.json and config.toml to OUT/<run-name>/.",
    )
    run.add_argument(
        "scenario",
        nargs="?",
        help="one of: " + ", ".join(PAPER + SWEEPS + SKY_SCENARIOS) + " (optional with --config)",
    )
    # the run options, from the settings' declarations (quadmpc.settings); None defaults: the
    # TOML file's [run] value wins over the built-in default, the command line over both; the
    # help shows the built-in default
    add_arguments(run, _api.run_settings())
    run.add_argument("--config", type=Path, help="user scenario (TOML)")
    run.add_argument(
        "--out", type=Path, default=Path("results"), help="output folder (default: results)"
    )
    run.add_argument(
        "--plot", action="store_true", help="also write figures (PNG) into the run folder"
    )
    run.add_argument(
        "--record", type=Path, metavar="FILE.rrd", help="save a Rerun recording of the run"
    )
    live = run.add_mutually_exclusive_group()
    live.add_argument(
        "--spawn", action="store_true", help="open a Rerun viewer and stream the run to it"
    )
    live.add_argument(
        "--connect",
        nargs="?",
        const=True,
        default=None,
        metavar="URL",
        help="stream to a running Rerun viewer (default: Rerun's default address)",
    )
    add_serve_options(
        run,
        "serve Rerun's web viewer on PORT (default: 9090), stream the run to it and keep "
        "serving the finished recording until Ctrl-C (or --serve-for); prints the URL to open",
        live,
    )
    add_video_options(run)


def plan_run(args: argparse.Namespace) -> _api.RunPlan:
    """The runs of ``quadmpc run`` and their settings, resolved from the scenario (or file) and
    the options, and validated, without running anything; QuadmpcError (exit 2) for bad input.
    The third item: one warning line per setting of a scenario file that the run ignores.

    The options go to :func:`quadmpc._api.plan` as the keywords of :func:`quadmpc.run` do (one
    path for both). An option that does not apply to the run is refused (MPC options with
    ``--controller px4``, ``--facets`` and ``--solver`` with the cone), so that it cannot look
    as if it had an effect; the same setting from a scenario file is a warning (the file may
    serve both controllers). Run names come from the result (:mod:`quadmpc.sim.run.naming`),
    never from the options.
    """
    if args.config is not None:
        if args.scenario is not None:
            raise QuadmpcError("give either a scenario name or --config, not both")
        source: Any = Path(args.config)
    elif args.scenario is None:
        raise QuadmpcError("give a scenario name (see 'quadmpc list') or --config FILE.toml")
    elif args.scenario not in PAPER + SWEEPS + SKY_SCENARIOS:
        names = ", ".join(PAPER + SWEEPS + SKY_SCENARIOS)
        raise QuadmpcError(f"unknown scenario {args.scenario!r}; choose one of {names}")
    else:
        source = args.scenario
    given = {s.key: getattr(args, keyword_of(s)) for s in run_options(_api.run_settings())}
    return _api.plan(source, given, "cli")


def cmd_run(args: argparse.Namespace) -> int:
    check_out_folder(args.out)
    # every configuration validated before running anything (what each run checks first)
    todo, settings, ignored, plans = plan_run(args)
    for line in ignored:
        warnings.warn(line, stacklevel=1)
    serve = serve_options_of(args)
    video = video_plan(args, len(todo))
    live = None
    announce = None if serve is None else announcer(serve)
    if serve is not None:
        # the URL is announced once the server holds the run's start (or when serving it)
        live = {"connect": serve.local_grpc_url, "on_streaming": announce}
    elif args.spawn:
        live = {"spawn": True}
    elif args.connect is not None:
        if args.connect is not True:
            # imported on use, for import cost: mujoco, rerun
            from quadmpc.sim.output.recorder import _viewer_address

            try:
                _viewer_address(args.connect)
            except ValueError as exc:
                raise QuadmpcError(f"--connect: {exc}") from None
        live = {"connect": args.connect}
    if args.record is not None:
        if args.record.suffix != ".rrd":
            raise QuadmpcError(f"--record: the file must end in .rrd, got {args.record}")
        check_writable(args.record.parent)  # before the run, not after it
        # imported on use, for import cost: mujoco, tomli_w
        from quadmpc.sim.output.folders import remove_stale_temps

        remove_stale_temps(args.record.parent)
    server = None if serve is None else start_server(serve)
    try:
        code = _run_all(args, todo, settings, live, video, plans)
        if server is None:
            return code
        return keep_serving(server, serve, code, "the finished run", announce)
    finally:
        if server is not None:
            server.stop()


def _run_all(
    args: argparse.Namespace,
    todo: tuple[Scenario, ...],
    settings: Any,
    live: dict[str, Any] | None,
    video: Any,
    plans: tuple[Any, ...],
) -> int:
    """The runs of ``quadmpc run`` (each with its Plan, resolved once by :func:`plan_run`):
    each run's folder, recording and video; the exit code."""
    diverged = failed = collided = 0
    done = {}
    for i, (s, plan) in enumerate(zip(todo, plans, strict=True)):
        record_to = args.record
        if record_to is not None and len(todo) > 1:  # a sweep: one file per run
            record_to = record_to.with_name(
                f"{record_to.stem}-{run_name(s, settings)}{record_to.suffix}"
            )
        metrics, res = execute.run_one(
            s,
            settings,
            args.out,
            f"[{i + 1}/{len(todo)}]",
            plot=args.plot,
            record_to=record_to,
            live=live,
            plan=plan,
        )
        if video is not None:
            execute.write_video(res, video, len(todo) > 1, Path(metrics["folder"]))
        diverged += metrics["status"] == "diverged"
        failed += metrics["status"] == "error"
        collided += metrics["status"] == "collision"
        done[res.name] = res
    if args.plot and args.scenario in SWEEPS:
        _sweep_figure(args.scenario, done, args.out)
    if failed:
        return CONTROLLER_FAILED
    return DIVERGED if diverged else COLLIDED if collided else 0


SWEEP_FIGURES = {"sweep-N": "fig6a", "sweep-M": "fig6b"}
"""The paper figure that compares the runs of each sweep."""


def _sweep_figure(sweep: str, runs: dict[str, Any], out: Path) -> Path | None:
    """``--plot`` on a sweep: its comparison figure (Fig. 6a / 6b) in ``out/figures/``."""
    # imported on use, for import cost: mujoco, matplotlib
    from quadmpc.sim.output.figures import save_paper_figure

    key = SWEEP_FIGURES[sweep]
    path = save_paper_figure(key, runs, out / "figures")
    if path is None:
        warnings.warn(
            f"{sweep}: no {key}.png: it compares the paper's pulse runs (M = 10 / N = 70, no "
            "preview), and these runs are named otherwise",
            stacklevel=1,
        )
    else:
        print(f"{sweep}: comparison figure -> {path}", file=sys.stderr, flush=True)
    return path
