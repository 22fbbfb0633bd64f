"""The ``quadmpc`` command: list the paper's scenarios, run one, reproduce them all, or view a
recording (native viewer, or Rerun's web viewer served to a browser).

Exit codes: 0 done; 1 results could not be written; 2 bad input (an unknown scenario, a horizon
out of range, a bad TOML file: one line naming the problem, nothing is written and earlier
results stay intact, and a controller that does not load is bad input too); 3 a run diverged
(its files are written up to that moment, and one line says when and why); 4 a controller
failed during a run (it raised, or returned something that is not a finite command: the run
ends there with status "error", its files are written up to then, and one line names the
exception, file and line); 130 interrupted, 143 terminated (also how ``--serve`` and ``view
--serve`` end on Ctrl-C / SIGTERM, with their files complete).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from quadmpc.mpc.errors import ConfigError, QuadmpcError, SimulationError
from quadmpc.sim.output.serve import DEFAULT_BIND, DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.scenarios import Scenario

PAPER = ("pulse", "spiral", "spiral-printed", "abrupt")
SWEEPS = ("sweep-N", "sweep-M")


class OutputError(Exception):
    """A result file could not be written; the message says which and why (exit code 1)."""


def _positive_int(name: str):
    """An option that is an integer >= 1 (the rule of :func:`quadmpc.mpc.validate.whole_number`,
    which ``quadmpc.study(jobs=...)`` applies too)."""
    from quadmpc.mpc.validate import whole_number

    def conv(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        try:
            return whole_number(name, v, lo=1)
        except QuadmpcError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return conv


def _int_in(name: str, lo: int, hi: int):
    """An argparse type: an integer in [lo, hi], else a message naming the option and range."""

    def conv(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{name} must be in [{lo}, {hi}], got {v}")
        return v

    return conv


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (exit code 2) instead of a usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="quadmpc",
        description="Multirotor position tracking with the paper's constrained linear MPC, "
        "closed in MuJoCo (ideal point-mass plant or the full attitude/rotor cascade).",
    )
    from importlib.metadata import version

    ap.add_argument("--version", action="version", version=f"quadmpc {version('quadmpc')}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser("list", help="list the paper's scenarios and sweeps")
    veh = sub.add_parser(
        "vehicle",
        help="print what the vehicle contract reads from a vehicle (a built-in or an MJCF file)",
        description="Read a vehicle as the runs do (mass, inertia, rotors, limits, allocation) "
        "and print it; a file that breaks the vehicle contract is one line, exit 2.",
    )
    veh.add_argument(
        "vehicle", metavar="NAME|FILE.xml", help="quadrotor, x2, cf2, hexa, or an MJCF file"
    )

    run = sub.add_parser(
        "run",
        help="run one scenario or sweep",
        description="Run a paper scenario or sweep, or a user scenario from a TOML file, and "
        "write timeseries.csv, metrics.json and config.toml to OUT/<run-name>/.",
    )
    run.add_argument(
        "scenario",
        nargs="?",
        help="one of: " + ", ".join(PAPER + SWEEPS) + " (optional with --config)",
    )
    # the run options, from the settings' declarations (quadmpc.settings); None defaults: the
    # TOML file's [run] value wins over the built-in default, the command line over both; the
    # help shows the built-in default
    from quadmpc import _api
    from quadmpc.settings import add_arguments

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
    _serve_options(
        run,
        "serve Rerun's web viewer on PORT (default: 9090), stream the run to it and keep "
        "serving the finished recording until Ctrl-C (or --serve-for); prints the URL to open",
        live,
    )
    _video_options(run)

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
        type=_positive_int("--jobs"),
        default=None,
        help="worker processes (default: the number of cores)",
    )
    _video_options(rep, "also render a video.mp4 into every paper run's folder")
    rep.add_argument(
        "--controller",
        action="append",
        default=[],
        metavar="SPEC",
        help="add a controller (package.module:factory or path/to/file.py:factory) to the "
        "comparison table, on every scenario (repeatable)",
    )
    _study_parser(sub)
    view = sub.add_parser(
        "view",
        help="open a saved recording (.rrd) in Rerun's viewer, or serve it to a browser",
        description="Open FILE.rrd in Rerun's native viewer, or with --serve host Rerun's web "
        "viewer for it until Ctrl-C (or --serve-for) and print the URL to open.",
    )
    view.add_argument("file", type=Path, metavar="FILE.rrd", help="a Rerun recording")
    _serve_options(view, "serve the web viewer on PORT (default: 9090) instead of opening a window")
    return ap


def _serve_options(p: argparse.ArgumentParser, serve_help: str, group: Any = None) -> None:
    """--serve [PORT] (its help ``serve_help``, in ``group`` if given: run's live-viewer
    options, which exclude each other) and --grpc-port, --bind, --serve-for (run, view, study)."""
    (group if group is not None else p).add_argument(
        "--serve",
        nargs="?",
        const=DEFAULT_WEB_PORT,
        default=None,
        type=_int_in("--serve", 1, 65535),
        metavar="PORT",
        help=serve_help,
    )
    p.add_argument(
        "--grpc-port",
        type=_int_in("--grpc-port", 1, 65535),
        default=DEFAULT_GRPC_PORT,
        metavar="PORT",
        help="with --serve: port of the recording server the viewer reads from (default: 9876)",
    )
    p.add_argument(
        "--bind",
        default=DEFAULT_BIND,
        metavar="ADDRESS",
        help="with --serve: address to listen on (default: 127.0.0.1, this machine only; the "
        "viewer has no authentication)",
    )
    p.add_argument(
        "--serve-for",
        type=float,
        default=None,
        metavar="SECONDS",
        help="with --serve: stop serving after SECONDS (default: until Ctrl-C)",
    )


def _video_options(p: argparse.ArgumentParser, flag: str | None = None) -> None:
    """--video and its settings: ``--video FILE.mp4`` (run), or a flag whose help is ``flag``
    (reproduce, study: a video.mp4 in each run folder)."""
    if flag is None:
        p.add_argument(
            "--video",
            type=Path,
            metavar="FILE.mp4",
            help="render the run offscreen (MuJoCo) into an H.264 video; needs quadmpc[video]",
        )
    else:
        p.add_argument("--video", action="store_true", help=flag)
    p.add_argument(
        "--video-fps",
        type=float,
        default=None,
        metavar="FPS",
        help="frames per second of the video, 1-120 (default: 30)",
    )
    p.add_argument(
        "--video-speed",
        type=float,
        default=None,
        metavar="X",
        help="simulated seconds per second of video, 0.05-100 (default: 1, real time)",
    )
    p.add_argument(
        "--video-size",
        default=None,
        metavar="WxH",
        help="frame size in pixels, even numbers, 32x32 to 3840x2160 (default: 640x480)",
    )


def _study_parser(sub: Any) -> None:
    st = sub.add_parser(
        "study",
        help="many runs over a grid of settings and random draws (a study file or a built-in)",
        description="Run a study (FILE.toml, or a built-in NAME; 'quadmpc study list' lists "
        "them) and write OUT/<study>/: runs.parquet, summary.md, figures/.",
    )
    st.add_argument("study", metavar="FILE.toml|NAME|list", help="a study file, a name, or list")
    st.add_argument(
        "--out", type=Path, default=Path("results"), help="output folder (default: results)"
    )
    st.add_argument(
        "--engine",
        choices=("local", "serial", "ray"),
        default="local",
        help="where runs run (default: local, a process pool)",
    )
    st.add_argument("--jobs", type=_positive_int("--jobs"), help="workers (default: cores)")
    st.add_argument(
        "--address",
        help="Ray cluster to join: auto, host:port or ray://host:port (default: start a local one)",
    )
    st.add_argument("--resume", action="store_true", help="continue a study; skip runs done")
    st.add_argument(
        "--keep-runs", action="store_true", help="also write every run's folder (time series)"
    )
    st.add_argument(
        "--record", action="store_true", help="rerun the worst runs in full into worst/"
    )
    _serve_options(
        st,
        "with --record: serve the worst runs' recordings in Rerun's web viewer on PORT "
        "(default: 9090) once the study is done, until Ctrl-C (or --serve-for)",
    )
    _video_options(st, "with --record: also a video.mp4 in each worst run's folder")
    from quadmpc.sim.studies.cli import run_timeout_arg

    st.add_argument(
        "--run-timeout",
        type=run_timeout_arg,
        metavar="SECONDS",
        help="a run that takes longer (wall time) is a 'timeout' row, (0, 86400] s (default: none)",
    )


def _check_out(out: Path) -> None:
    from quadmpc.sim.output.folders import remove_stale_temps
    from quadmpc.sim.run.paths import check_out

    check_out(out)  # a folder, or nothing yet (not a file, not a loop of links)

    remove_stale_temps(out)  # left by a killed run; a live run's are kept


def _check_writable(folder: Path) -> None:
    """Create ``folder`` if needed and write and remove a probe file; OSError if it cannot."""
    import tempfile

    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=folder, prefix=".quadmpc-probe-"):
        pass


def _run_one(
    sc: Scenario,
    settings: Any,
    out: Path,
    label: str,
    plot: bool = False,
    record_to: Path | None = None,
    record_in_folder: bool = False,
    live: dict[str, Any] | None = None,
    quiet: bool = False,
) -> tuple[dict[str, Any], Any]:
    """Run, write the run folder (and figures) in one atomic step, then the recording.

    ``quiet``: no line per run (``reproduce`` shows progress instead); warnings still go out.

    ``record_to``: save a Rerun recording there; ``record_in_folder``: save it as
    ``recording.rrd`` inside the run folder; ``live``: keyword arguments of
    :class:`quadmpc.sim.output.recorder.LiveRecorder` (spawn / connect) to stream the run while it
    runs. The recording is a separate artefact: it is written after the run folder, so a
    recording that does not fit (a full disk) costs the recording, not the run's results; its
    failure is then raised as :class:`OutputError`.
    """
    from quadmpc._api import simulate

    recording_error: tuple[Path, BaseException] | None = None
    if live is not None:
        from quadmpc.sim.output.recorder import LiveRecorder

        with LiveRecorder(scenario=sc, path=record_to, **live) as rec:
            result = simulate(sc, settings, observer=rec.on_sample)
            res = result.raw
            try:
                rec.finish(res)
            except (OSError, RuntimeError) as exc:
                if isinstance(exc, QuadmpcError) or record_to is None:
                    raise
                recording_error = (record_to, exc)
    else:
        result = simulate(sc, settings)
        res = result.raw
    folder = result.save(out, plot=plot)
    metrics = dict(result.metrics)
    if res.error is not None:
        line = (
            f"{label} {res.name}: the controller failed at t = {res.t_phys.size * res.dt:.3f} s "
            f"({res.error}); files up to then -> {folder}"
        )
    elif res.divergence is not None:
        line = (
            f"{label} {res.name}: diverged at t = {res.divergence.t:.3f} s "
            f"({res.divergence.cause}); files up to then -> {folder}"
        )
    else:
        line = (
            f"{label} {res.name}: rms {_f(metrics['rms_error_settled_m'], '.2f', 100)} cm, max "
            f"tilt cmd/act {_f(metrics['max_tilt_cmd_deg'], '.2f')}/"
            f"{_f(metrics['max_tilt_act_deg'], '.2f')} deg, "
            f"{_f(metrics['real_time_factor'], '.0f')}x real time -> {folder}"
        )
    if not quiet:
        print(line, file=sys.stderr, flush=True)
    if metrics["solver_failures"]:
        why = sorted({str(x) for x in res.qp_status} - {"solved"})
        warnings.warn(
            f"{res.name}: {metrics['solver_failures']} of {res.t.size} MPC steps fell back to "
            f"the previous input ({', '.join(why)}); see qp_status in timeseries.csv",
            stacklevel=1,
        )
    if not metrics["vehicle_hover_feasible"]:
        warnings.warn(
            f"{res.name}: the real vehicle needs {metrics['vehicle_hover_thrust_N']:.2f} N to "
            f"hover, outside the thrust the MPC may command vertically (f_min "
            f"{metrics['f_min_N']:g} N to the set's top): its limits cannot carry it",
            stacklevel=1,
        )
    if metrics["wind_beyond_limits"]:
        warnings.warn(
            f"{res.name}: holding against the mean wind needs "
            f"{metrics['wind_hold_tilt_deg']:.1f} deg of tilt, more than the MPC's thrust set "
            "allows in that direction",
            stacklevel=1,
        )
    targets = [record_to] if live is None and record_to is not None else []
    if record_in_folder:
        targets.append(folder / "recording.rrd")
    for target in targets:
        try:
            result.record(target)
        except (OSError, RuntimeError) as exc:
            if isinstance(exc, QuadmpcError):
                raise
            recording_error = (target, exc)
            break
    if recording_error is not None:
        target, exc = recording_error
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise OutputError(
            f"cannot write the recording {target}: {why}; the run's results are in {folder}"
        ) from exc
    metrics["name"] = res.name
    metrics["folder"] = str(folder)
    return metrics, res


def _f(v: float | None, spec: str, scale: float = 1.0) -> str:
    """A metric for a terminal line: ``n/a`` where it has no value (None)."""
    return "n/a" if v is None else format(v * scale, spec)


DIVERGED = 3
"""Exit code of a command in which a run diverged (its files are written)."""

CONTROLLER_FAILED = 4
"""Exit code of a command in which a controller failed during a run (its files are written)."""


def cmd_vehicle(args: argparse.Namespace) -> int:
    """``quadmpc vehicle NAME|FILE.xml``: the vehicle as the contract reads it (stdout), its
    notices as warnings (stderr)."""
    from quadmpc.sim.conditions.vehicle import VehicleConfig
    from quadmpc.sim.run.model import nominal_params

    try:
        model = VehicleConfig(model=args.vehicle).model
    except ConfigError as exc:  # name the command's argument, not the scenario key
        raise (exc.named("the vehicle") if exc.field == "vehicle.model" else exc) from None
    vp = nominal_params(model=model)
    for line in vp.notices:
        warnings.warn(line, stacklevel=1)
    print(vehicle_report(vp))
    return 0


def vehicle_report(vp: Any) -> str:
    """The text ``quadmpc vehicle`` prints for :class:`VehicleParams` ``vp``."""
    import numpy as np

    from quadmpc.sim.run.cascade import mixer_for

    E = vp.effectiveness_matrix()
    rank = int(np.linalg.matrix_rank(E, tol=1e-9))
    mixer = mixer_for(vp)
    weight = vp.mass * vp.gravity
    *hover, _ = mixer.mix(weight, 0.0, 0.0, 0.0)
    J = vp.inertia_tensor
    what = "a body thrust and three body moments" if vp.body_wrench else f"{vp.n_rotors} rotors"
    lines = [
        f"vehicle        {vp.label} (body {vp.body_name!r}, {what})",
        f"mass           {vp.mass:.6g} kg (weight {weight:.6g} N, g = {vp.gravity:g} m/s^2)",
        f"centre of mass {_vec(vp.com)} m from the body origin, body frame",
        "inertia        about the centre of mass, body axes [kg m^2]:",
        *(f"               {_vec(row)}" for row in J),
        f"thrust range   [{vp.thrust_min:g}, {vp.thrust_max:g}] N "
        + ("(the body thrust)" if vp.body_wrench else "per rotor")
        + (f", lag tau = {vp.rotor_lag_tau:g} s" if vp.rotor_lag_tau else ", no lag"),
        f"hover          {_vec(hover)} N per rotor (sum {sum(hover):.9g} N)",
        f"thrust/weight  {vp.thrust_to_weight:.4g}",
        f"drag           {_vec(vp.rotor_drag)} N/(m/s), body x, y, z",
        f"physics step   {vp.timestep:g} s",
    ]
    if vp.body_wrench:
        kept = [ln for ln in lines if not ln.startswith(("hover", "drag", "physics step"))]
        return "\n".join(kept + _wrench_lines(vp, mixer, hover))
    lines.append("rotors         #  actuator      x [m]      y [m]      z [m]     k [m]  spin")
    rows = zip(vp.actuator_names, vp.rotor_pos, vp.yaw_coeff, strict=True)
    for i, (name, p, k) in enumerate(rows, 1):
        spin = "CCW" if k < 0 else "CW" if k > 0 else "-"
        lines.append(
            f"               {i:<2} {name or '-':<10} {p[0]:>+9.4f}  {p[1]:>+9.4f}  {p[2]:>+9.4f} "
            f" {k:>+8.5f}  {spin}"
        )
    lines.append(f"allocation     rank {rank} of 4 (thrust, roll, pitch, yaw)")
    _, rx, ry, rz = mixer.coefficients
    for axis, col in (("roll  tau_x", rx), ("pitch tau_y", ry), ("yaw   tau_z", rz)):
        margin = _margin(hover, col, vp)
        lines.append(f"margin {axis}  +-{margin:.4g} N m at hover (along the mixer pattern)")
    return "\n".join(lines)


def _wrench_lines(vp: Any, mixer: Any, hover: list[float]) -> list[str]:
    """``quadmpc vehicle``'s lines for a body thrust and three body moments: each actuator's
    component, gear and ctrlrange, and each component's range."""
    import numpy as np

    lines = [
        f"hover          {_vec(hover)} ctrl (the body thrust {vp.mass * vp.gravity:.9g} N)",
        f"physics step   {vp.timestep:g} s",
        f"drag           {_vec(vp.rotor_drag)} N/(m/s), body x, y, z",
        "actuators      #  actuator      makes           gear      ctrlrange",
    ]
    made = ("thrust f [N]", "tau_x [N m]", "tau_y [N m]", "tau_z [N m]")
    A = vp.effectiveness_matrix()
    for a, name in enumerate(vp.actuator_names):
        r = int(np.flatnonzero(A[:, a])[0])
        lo, hi = vp.ctrl_range[a]
        lines.append(
            f"               {a + 1:<2} {name or '-':<12} {made[r]:<13} {A[r, a]:>+9.3g}  "
            f"[{lo:g}, {hi:g}]"
        )
    for label, (lo, hi) in zip(("thrust", "roll", "pitch", "yaw"), mixer.wrench_range, strict=True):
        lines.append(f"range {label:<6}   [{lo:.4g}, {hi:.4g}] (ctrlrange x gear)")
    return lines


def _vec(v: Any) -> str:
    return "(" + ", ".join(f"{float(x):.6g}" for x in v) + ")"


def _margin(hover: list[float], col: tuple[float, ...], vp: Any) -> float:
    """Largest torque of either sign about one axis that fits the rotors' range at hover."""
    best = float("inf")
    for h, r in zip(hover, col, strict=True):
        if r:
            best = min(best, (vp.thrust_max - h) / abs(r), (h - vp.thrust_min) / abs(r))
    return best


def cmd_list() -> int:
    for name in PAPER:
        sc = scenarios.get(name)
        print(f"{name:<16}{sc.duration:>5.0f} s  {sc.description}")
    print(f"{'sweep-N':<16}{'':>7}  the pulse for N = 20, 40, 70, 80 (M = 10), Fig. 6a")
    print(f"{'sweep-M':<16}{'':>7}  the pulse for M = 3, 5, 10 (N = 70), Fig. 6b")
    return 0


def plan_run(args: argparse.Namespace) -> tuple[tuple[Scenario, ...], Any, list[str]]:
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
    from quadmpc import _api
    from quadmpc.settings import keyword_of, run_options

    if args.config is not None:
        if args.scenario is not None:
            raise QuadmpcError("give either a scenario name or --config, not both")
        source: Any = Path(args.config)
    elif args.scenario is None:
        raise QuadmpcError("give a scenario name (see 'quadmpc list') or --config FILE.toml")
    elif args.scenario not in PAPER + SWEEPS:
        raise QuadmpcError(
            f"unknown scenario {args.scenario!r}; choose one of {', '.join(PAPER + SWEEPS)}"
        )
    else:
        source = args.scenario
    given = {s.key: getattr(args, keyword_of(s)) for s in run_options(_api.run_settings())}
    return _api.plan(source, given, "cli")


def cmd_run(args: argparse.Namespace) -> int:
    _check_out(args.out)
    # every configuration validated before running anything (what each run checks first)
    todo, settings, ignored = plan_run(args)
    for line in ignored:
        warnings.warn(line, stacklevel=1)
    serve = _serve_options_of(args)
    video = _video_plan(args, len(todo))
    live = None
    announce = None if serve is None else _announcer(serve)
    if serve is not None:
        # the URL is announced once the server holds the run's start (or when serving it)
        live = {"connect": serve.local_grpc_url, "on_streaming": announce}
    elif args.spawn:
        live = {"spawn": True}
    elif args.connect is not None:
        if args.connect is not True:
            from quadmpc.sim.output.recorder import _viewer_address

            try:
                _viewer_address(args.connect)
            except ValueError as exc:
                raise QuadmpcError(f"--connect: {exc}") from None
        live = {"connect": args.connect}
    if args.record is not None:
        if args.record.suffix != ".rrd":
            raise QuadmpcError(f"--record: the file must end in .rrd, got {args.record}")
        _check_writable(args.record.parent)  # before the run, not after it
        from quadmpc.sim.output.folders import remove_stale_temps

        remove_stale_temps(args.record.parent)
    server = None if serve is None else _start_server(serve)
    try:
        code = _run_all(args, todo, settings, live, video)
        if server is None:
            return code
        return _keep_serving(server, serve, code, "the finished run", announce)
    finally:
        if server is not None:
            server.stop()


def _run_all(
    args: argparse.Namespace,
    todo: tuple[Scenario, ...],
    settings: Any,
    live: dict[str, Any] | None,
    video: Any,
) -> int:
    """The runs of ``quadmpc run``: each run's folder, recording and video; the exit code."""
    diverged = failed = 0
    done = {}
    for i, s in enumerate(todo):
        record_to = args.record
        if record_to is not None and len(todo) > 1:  # a sweep: one file per run
            record_to = record_to.with_name(
                f"{record_to.stem}-{_run_name(s, settings)}{record_to.suffix}"
            )
        metrics, res = _run_one(
            s,
            settings,
            args.out,
            f"[{i + 1}/{len(todo)}]",
            plot=args.plot,
            record_to=record_to,
            live=live,
        )
        if video is not None:
            _write_video(res, video, len(todo) > 1, Path(metrics["folder"]))
        diverged += metrics["status"] == "diverged"
        failed += metrics["status"] == "error"
        done[res.name] = res
    if args.plot and args.scenario in SWEEPS:
        _sweep_figure(args.scenario, done, args.out)
    return CONTROLLER_FAILED if failed else DIVERGED if diverged else 0


def _serve_options_of(args: argparse.Namespace) -> Any:
    """The :class:`ServeOptions` of ``--serve`` (None without it); the other serve options
    without ``--serve`` are bad input. Warns (one line) about an address beyond this machine."""
    from quadmpc.sim.output.serve import ServeOptions

    if args.serve is None:
        for given, option in (
            (args.bind != DEFAULT_BIND, "--bind"),
            (args.grpc_port != DEFAULT_GRPC_PORT, "--grpc-port"),
            (args.serve_for is not None, "--serve-for"),
        ):
            if given:
                raise QuadmpcError(f"{option} applies only with --serve")
        return None
    opts = ServeOptions(
        web_port=args.serve, grpc_port=args.grpc_port, bind=args.bind, serve_for_s=args.serve_for
    )
    return opts


def _start_server(serve: Any, recording: Path | list[Path] | None = None) -> Any:
    """Start the web viewer; once it listens, warn (one line) about an address beyond this
    machine. The URL line is :func:`_announcer`'s."""
    from quadmpc.sim.output.serve import WebViewer

    server = WebViewer(serve, recording=recording).start()
    line = serve.warning()
    if line is not None:
        warnings.warn(line, stacklevel=1)
    return server


def _announcer(serve: Any) -> Callable[[], None]:
    """A function that prints the one line with the URL (standard output), the first time it
    is called: once the server holds a recording, so that a browser opened at once shows it
    (a viewer that finds the server empty shows Rerun's welcome page until data come)."""
    said: list[bool] = []

    def announce() -> None:
        if not said:
            said.append(True)
            print(f"quadmpc: web viewer at {serve.url}", flush=True)

    return announce


def _keep_serving(
    server: Any, serve: Any, code: int, what: str, announce: Callable[[], None]
) -> int:
    """Serve until Ctrl-C (130), SIGTERM (143) or ``--serve-for``; then ``code``. The URL line
    is printed by then (``announce``); the status line on standard error does not repeat it."""
    announce()
    how = "until Ctrl-C" if serve.serve_for_s is None else f"for {serve.serve_for_s:g} s"
    print(f"quadmpc: serving {what} {how}", file=sys.stderr, flush=True)
    try:
        ended = not server.wait(serve.serve_for_s)
    except KeyboardInterrupt:
        server.stop()
        print("quadmpc: stopped serving (interrupted); files are complete", file=sys.stderr)
        return 130
    except _Terminated:
        server.stop()
        print("quadmpc: stopped serving (SIGTERM); files are complete", file=sys.stderr)
        return 128 + signal.SIGTERM
    if ended:
        raise SimulationError(f"the Rerun server ended by itself ({server.last_error()})")
    return code


def _video_plan(args: argparse.Namespace, runs: int, isolated: bool = False) -> Any:
    """The :class:`VideoOptions` of ``--video`` (None without it), with the encoder, the
    OpenGL backend (``isolated``: probed in a fresh process, for commands that fork workers)
    and the folder checked before any run starts."""
    given = [
        o
        for o, v in (
            ("--video-fps", args.video_fps),
            ("--video-speed", args.video_speed),
            ("--video-size", args.video_size),
        )
        if v is not None
    ]
    if not args.video:
        if given:
            raise QuadmpcError(f"{given[0]} applies only with --video")
        return None
    if isinstance(args.video, Path) and args.video.suffix != ".mp4":
        raise QuadmpcError(f"--video: the file must end in .mp4, got {args.video}")
    from quadmpc.sim.output import video

    size = video.parse_size(args.video_size) if args.video_size is not None else (640, 480)
    opts = video.VideoOptions(
        fps=30.0 if args.video_fps is None else args.video_fps,
        speed=1.0 if args.video_speed is None else args.video_speed,
        width=size[0],
        height=size[1],
    )
    video.check_encoder()
    video.check_gl(isolated)
    if not isinstance(args.video, Path):
        return opts
    _check_writable(args.video.parent)
    return (args.video, opts)


def _write_video(
    res: Any, plan: tuple[Path, Any], per_run: bool, folder: Path, quiet: bool = False
) -> Path:
    """Render one run's video (after its folder is written); OutputError naming the video."""
    from quadmpc.sim.output import video

    target, opts = plan
    if per_run:  # a sweep: one file per run
        target = target.with_name(f"{target.stem}-{res.name}{target.suffix}")
    if res.t_phys.size == 0:  # a controller that failed at once: nothing to film
        warnings.warn(f"{res.name}: no video ({target}): the run has no samples", stacklevel=1)
        return target
    try:
        video.write_video(res, target, opts)
    except (KeyboardInterrupt, _Terminated):
        print(
            f"quadmpc: no video written ({target}, stopped while encoding); the run's results "
            f"are in {folder}",
            file=sys.stderr,
        )
        raise
    except OSError as exc:
        why = exc.strerror or str(exc)
        raise OutputError(
            f"cannot write the video {target}: {why}; the run's results are in {folder}"
        ) from exc
    if not quiet:
        print(f"{res.name}: video -> {target}", file=sys.stderr, flush=True)
    return target


def cmd_view(args: argparse.Namespace) -> int:
    """``quadmpc view FILE.rrd [--serve PORT]``: the native viewer, or the web viewer."""
    from quadmpc.sim.output.serve import check_recording, rerun_executable

    check_recording(args.file)
    serve = _serve_options_of(args)
    if serve is None:
        import subprocess

        from quadmpc.sim.output.recorder import _has_display

        if not _has_display():
            raise QuadmpcError(
                "view: no display (DISPLAY/WAYLAND_DISPLAY unset) for the native viewer; "
                "use --serve to watch it in a browser"
            )
        return subprocess.call([str(rerun_executable()), str(args.file)])
    server = _start_server(serve, args.file)
    try:
        return _keep_serving(server, serve, 0, str(args.file), _announcer(serve))
    finally:
        server.stop()


SWEEP_FIGURES = {"sweep-N": "fig6a", "sweep-M": "fig6b"}
"""The paper figure that compares the runs of each sweep."""


def _sweep_figure(sweep: str, runs: dict[str, Any], out: Path) -> Path | None:
    """``--plot`` on a sweep: its comparison figure (Fig. 6a / 6b) in ``out/figures/``."""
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


def _run_name(sc: Scenario, settings: Any) -> str:
    from quadmpc.sim.run.naming import run_name

    return run_name(sc, settings)


def reproduce_plan() -> list[tuple[Scenario, Any]]:
    """Every paper scenario and sweep in both modes, plus the spiral with preview."""
    from quadmpc.sim.run.cascade import RunSettings

    unique: dict[str, Scenario] = {}  # by ideal-mode run name: the sweeps' N = 70, M = 10 is pulse
    for sc in [scenarios.get(name) for name in PAPER] + [
        sc for name in SWEEPS for sc in scenarios.sweep(name)
    ]:
        unique.setdefault(_run_name(sc, RunSettings(mode="ideal")), sc)
    plan = []
    for mode in ("ideal", "full"):
        for sc in unique.values():
            plan.append((sc, RunSettings(mode=mode)))
        plan.append((scenarios.spiral(), RunSettings(mode=mode, preview=True)))
    return plan


def reproduce_runs(
    controllers: tuple[str, ...] = (),
) -> tuple[list[tuple[Scenario, Any]], list[Any], list[tuple[Scenario, Any]]]:
    """What ``quadmpc reproduce`` runs: the paper's plan (:func:`reproduce_plan`), the
    constraint-set comparison's cases (:func:`comparison_plan`, with the users' controllers)
    and the comparison's runs that the paper's plan does not hold already (run after it)."""
    plan = reproduce_plan()
    cases = comparison_plan(controllers)
    names = {_run_name(sc, st) for sc, st in plan}
    extra = [c.run for c in cases if c.run is not None and _run_name(*c.run) not in names]
    return plan, cases, extra


def comparison_plan(controllers: tuple[str, ...] = ()) -> list[Any]:
    """The constraint-set comparison of ``reproduce`` (:mod:`quadmpc.sim.output.comparison`),
    with the users' ``--controller`` specs."""
    from quadmpc.sim.output.comparison import comparison_plan as plan

    return plan(controllers)


def summary_table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'run':<24}{'rms':>8}{'max err':>9}{'tilt cmd':>9}{'tilt act':>9}{'phi_max':>8}"
        f"{'f_cmd [N]':>13}{'f_act [N]':>13}{'viol c/a':>9}{'fail':>5}{'RTF':>6}"
    )
    lines = [head, "-" * len(head)]
    for m in rows:
        lines.append(
            f"{m['name']:<24}{_f(m['rms_error_settled_m'], '.2f', 100):>6}cm"
            # a step's max error is the step size: step runs show (steps), see report.md
            + (f"{'(steps)':>8} " if m.get("steps") else f"{_f(m['max_error_m'], '.2f'):>7}m ")
            + f"{_f(m['max_tilt_cmd_deg'], '.2f'):>8}{_f(m['max_tilt_act_deg'], '.2f'):>9}"
            f"{m['phi_max_deg']:>8.1f}"
            f"{_f(m['min_f_cmd_N'], '.2f'):>6}-{_f(m['max_f_cmd_N'], '.2f'):<6}"
            f"{_f(m['min_f_act_N'], '.2f'):>6}-{_f(m['max_f_act_N'], '.2f'):<6}"
            f"{m['violations_cmd']['count']:>4}/{m['violations_act']['count']:<4}"
            f"{m['solver_failures']:>5}{_f(m['real_time_factor'], '.0f'):>6}"
            + ("  DIVERGED" if m["status"] == "diverged" else "")
        )
    return "\n".join(lines)


def _reproduce_task(
    spec: Any,
    keep_dir: str | None,
    out: Path,
    record: bool,
    total: int,
    video: Any = None,
    videos: int = 0,
) -> dict:
    """One run of ``reproduce`` in a worker: run, write its folder, send the result back.

    ``video`` (VideoOptions): also a ``video.mp4`` in the folder of each of the first
    ``videos`` runs of the plan (the paper's runs). A failure is sent back as a row (``status``
    "error", ``output`` True when a file could not be written) so that the parent can report it
    as the CLI does for a single run."""
    try:
        metrics, res = _run_one(
            spec.scenario,
            spec.settings,
            out,
            f"[{spec.index + 1}/{total}]",
            record_in_folder=record,
            quiet=True,
        )
        if video is not None and spec.index < videos:
            folder = Path(metrics["folder"])
            _write_video(res, (folder / "video.mp4", video), False, folder, quiet=True)
    except (OutputError, OSError) as exc:
        msg = str(exc) if isinstance(exc, OutputError) else f"cannot write results: {exc}"
        return {"index": spec.index, "status": "error", "error": msg, "output": True}
    except Exception as exc:  # reported by the parent, naming the run
        return {"index": spec.index, "status": "error", "error": f"{type(exc).__name__}: {exc}"}
    return {"index": spec.index, "status": "ok", "metrics": metrics, "result": res}


BAD_STATUS = ("diverged", "error")
"""Run statuses that ``reproduce``'s progress line counts as failures."""


def run_plan(
    plan: list[tuple[Scenario, Any]],
    out: Path,
    record: bool = False,
    jobs: int | None = None,
    video: Any = None,
    videos: int = 0,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run ``plan`` through the study engine's local pool (one worker per core by default);
    each worker writes its runs' folders (and with ``video`` a video.mp4 in those of the first
    ``videos`` runs). On a terminal one progress line (runs done / total, failures, ETA, as
    ``study`` shows it) replaces the line per run; otherwise nothing is printed while it runs.
    Returns the metrics rows in plan order and the results by run name. A run that fails in its
    worker is a SimulationError naming it."""
    import functools

    from quadmpc.sim.studies.engine import physics_steps, run_local
    from quadmpc.sim.studies.spec import RunSpec

    specs = [
        RunSpec(index=i, point=i, draw=0, seed=0, factors={}, scenario=sc, settings=st)
        for i, (sc, st) in enumerate(plan)
    ]
    task = functools.partial(
        _reproduce_task, out=out, record=record, total=len(plan), video=video, videos=videos
    )
    from quadmpc.sim.studies.runner import Progress

    got: dict[int, dict[str, Any]] = {}
    progress = Progress(len(specs), 0, sys.stderr)  # on a terminal only
    failed = 0
    try:
        # physics steps per run (an ideal run counts 0): each worker is told its share, so the
        # compiled loop's auto mode starts at the first run where the share pays for it
        run_steps = sum(map(physics_steps, specs)) // len(specs) if specs else 0
        for batch in run_local(specs, jobs=jobs, task=task, run_steps=run_steps):
            for row in batch:
                got[row["index"]] = row
                metrics = row.get("metrics") or {}
                failed += row.get("status") != "ok" or metrics.get("status") in BAD_STATUS
            progress.update(len(got), failed)
    finally:
        progress.close()
    bad = [(i, r) for i, r in sorted(got.items()) if r.get("status") != "ok"]
    if bad or len(got) != len(specs):
        i, r = bad[0] if bad else (min(set(range(len(specs))) - set(got)), {"error": "lost"})
        if r.get("output"):
            raise OutputError(r["error"])
        sc, st = plan[i]
        raise SimulationError(
            f"run {_run_name(sc, st)} failed in its worker: {r.get('error', 'no result')}"
        )
    rows = [got[i]["metrics"] for i in range(len(specs))]
    return rows, {got[i]["result"].name: got[i]["result"] for i in range(len(specs))}


_FIG_RUNS: dict[str, Any] = {}
_FIG_CASES: list[Any] = []


def _draw_figure(job: tuple[str, str]) -> tuple[str, str | None]:
    """Draw one figure of ``reproduce`` (in a forked worker: the runs are inherited, not sent)."""
    from quadmpc.sim.output import comparison
    from quadmpc.sim.output.figures import save_paper_figure

    key, folder = job
    if key == "constraint_sets":
        path = comparison.comparison_figure(_FIG_CASES, _FIG_RUNS, Path(folder) / f"{key}.png")
    else:
        path = save_paper_figure(key, _FIG_RUNS, Path(folder))
    return key, None if path is None else str(path)


def draw_figures(
    runs: dict[str, Any], cases: list[Any], folder: Path, jobs: int | None = None
) -> dict[str, Path]:
    """The paper's figures and the comparison figure, drawn by ``jobs`` forked processes (each
    figure takes 0.3-1.5 s of matplotlib; the runs are shared by fork, never pickled)."""
    import multiprocessing as mp

    from quadmpc.sim.output.figures import PAPER_FIGURES
    from quadmpc.sim.studies.engine import default_jobs, worker_signals

    keys = list(PAPER_FIGURES) + (["constraint_sets"] if cases else [])
    _FIG_RUNS.clear()
    _FIG_RUNS.update(runs)
    _FIG_CASES[:] = cases
    jobs = jobs or default_jobs()
    try:
        if jobs > 1 and "fork" in mp.get_all_start_methods():
            # the workers leave the CLI's SIGTERM handler (worker_signals): the pool ends them
            # with SIGTERM when it is left early (an error, SIGTERM or Ctrl-C in this process);
            # done, they are told to exit (close, join) and end by themselves
            with mp.get_context("fork").Pool(
                min(jobs, len(keys)), initializer=worker_signals
            ) as pool:
                done = pool.map(_draw_figure, [(k, str(folder)) for k in keys])
                pool.close()
                pool.join()
        else:
            done = [_draw_figure((k, str(folder))) for k in keys]
    finally:
        _FIG_RUNS.clear()
        _FIG_CASES.clear()
    return {k: Path(p) for k, p in done if p is not None}


def cmd_reproduce(args: argparse.Namespace) -> int:
    from quadmpc.sim.output import comparison
    from quadmpc.sim.output.folders import write_atomically
    from quadmpc.sim.output.report import write_report

    _check_out(args.out)
    from quadmpc.sim.control import loader

    specs = []
    for spec in args.controller:  # a controller that does not load is bad input, before any run
        resolved = loader.resolve_spec(spec)
        loader.make(resolved)
        specs.append(resolved)
    video = _video_plan(args, 0, isolated=True)
    plan, cases, extra = reproduce_runs(tuple(specs))
    t0 = time.perf_counter()
    rows, runs = run_plan(
        plan + extra, args.out, record=args.record, jobs=args.jobs, video=video, videos=len(plan)
    )
    paper_rows = rows[: len(plan)]
    by_name = {m["name"]: m for m in rows}
    # figures and report only once every run is done; each replaces its predecessor atomically
    figures: dict[str, Path] = {}

    def draw(folder: Path) -> None:
        figures.update(draw_figures(runs, cases, folder, args.jobs))

    fig_dir = write_atomically(args.out / "figures", draw)
    figures = {k: fig_dir / p.name for k, p in figures.items()}
    report = write_report(
        paper_rows, figures, args.out, comparison=comparison.markdown_table(cases, by_name)
    )
    rows = paper_rows
    print(summary_table(rows))
    print(
        f"\n{len(rows)} paper runs (and {len(extra)} more for the constraint-set comparison) in "
        f"{time.perf_counter() - t0:.1f} s; rms over t >= settle time; "
        "viol c/a = samples outside the true limits, commanded / actual; files in "
        f"{args.out}/; figures and tables in {report}",
    )
    diverged = [m["name"] for m in rows if m["status"] == "diverged"]
    if diverged:
        print(f"quadmpc: {len(diverged)} run(s) diverged: {', '.join(diverged)}", file=sys.stderr)
        return DIVERGED
    return 0


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"quadmpc: warning: {message}", file=sys.stderr if file is None else file)


class _Terminated(BaseException):
    """Raised in the main thread by SIGTERM, so that it unwinds like KeyboardInterrupt (SIGINT):
    every temporary folder and file is removed by the ``except BaseException`` that made it."""


class _StdoutError(Exception):
    """Writing to standard output failed (the OSError is ``__cause__``); not a result file."""


class _Stdout:
    """``sys.stdout`` whose write errors are :class:`_StdoutError`, never a results OSError."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            raise _StdoutError() from exc

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            raise _StdoutError() from exc

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _drop_stdout(stream: Any) -> None:
    """Point the stdout descriptor at /dev/null, so that the unwritten buffer cannot fail again
    when Python flushes it at exit ("Exception ignored ... BrokenPipeError")."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, stream.fileno())
        os.close(null)
    except (OSError, AttributeError, ValueError):
        pass  # not a real file (e.g. a test's capture): nothing will flush it at exit


BROKEN_PIPE_EXIT = 128 + 13
"""Exit code when the reader of standard output went away (``quadmpc list | head -1``): 141,
what a shell reports for a Unix tool ended by SIGPIPE; nothing is printed."""


def _on_sigterm(signum: int, frame: object) -> NoReturn:
    raise _Terminated(signum)


def _quiet_rust_log() -> None:
    """Turn Rerun's own Rust log off unless the user set ``RUST_LOG``.

    Rerun's SDK threads print coloured ``ERROR``/``WARN`` lines straight to the terminal (a
    viewer that goes away, a peer that is not a viewer); the recorder already reports each such
    failure as one warning carrying Rerun's message. ``RUST_LOG`` is read once, when ``rerun``
    is first imported, so this runs before any import of it. ``RUST_LOG=warn quadmpc ...``
    brings Rerun's log back.
    """
    os.environ.setdefault("RUST_LOG", "off")


MUJOCO_GL_VALUES = ("egl", "osmesa", "glx", "glfw", "disabled")
"""Values of ``MUJOCO_GL`` that MuJoCo accepts on Linux (it also takes on/off spellings)."""

_MUJOCO_GL_OK = (*MUJOCO_GL_VALUES, "", "enable", "enabled", "on", "true", "1", "disable")
_MUJOCO_GL_OK += ("off", "false", "0", "wgl", "cgl")


def _offscreen_gl() -> str | None:
    """``MUJOCO_GL=egl`` on Linux, unless the user set ``MUJOCO_GL``; the one-line error for a
    value MuJoCo refuses (its ``import mujoco`` would raise), else None.

    MuJoCo reads it once, at its first import; ``--video`` renders offscreen, and EGL (Mesa's
    renders on the CPU) needs no display or GPU. MuJoCo's default, GLFW, would need a display
    and the ``glfw`` package, which ``mujoco-core`` does not install, so EGL is chosen with a
    display too.
    """
    given = os.environ.get("MUJOCO_GL")
    if given is not None:
        if given.lower().strip() not in _MUJOCO_GL_OK:
            return (
                f"MUJOCO_GL={given!r} is not an OpenGL backend MuJoCo knows; use one of "
                f"{', '.join(MUJOCO_GL_VALUES)}, or unset it"
            )
        return None
    if sys.platform.startswith("linux"):
        os.environ["MUJOCO_GL"] = "egl"
    return None


def _jit_mode_error() -> str | None:
    """The one-line error for a ``QUADMPC_JIT`` that is not a mode of the compiled loop
    (:func:`quadmpc.sim.run.jit.mode`), else None: refused before any command runs, so that
    ideal-mode runs and a study's workers never meet it one run at a time."""
    from quadmpc.sim.run import jit

    try:
        jit.mode()
    except QuadmpcError as exc:
        return str(exc)
    return None


def main(argv: list[str] | None = None) -> int:
    """Run the command; returns the exit code.

    Exit codes: 0 done; 1 a run failed or a file could not be written (standard output
    included: one line naming it); 2 bad input; 130 SIGINT; 143 SIGTERM; 141
    (:data:`BROKEN_PIPE_EXIT`) the reader of standard output went away, silently.
    """
    _quiet_rust_log()
    bad_env = _offscreen_gl() or _jit_mode_error()
    if bad_env is not None:
        print(f"quadmpc: error: {bad_env}", file=sys.stderr)
        return 2
    stdout = sys.stdout
    sys.stdout = _Stdout(stdout)
    previous = None
    try:
        try:
            args = _parser().parse_args(argv)  # --help writes to stdout too
            warnings.showwarning = _one_line_warning
            if hasattr(signal, "SIGTERM") and threading.current_thread() is threading.main_thread():
                previous = signal.signal(signal.SIGTERM, _on_sigterm)
            code = _main(args)
            sys.stdout.flush()
            return code
        except _StdoutError as exc:
            _drop_stdout(stdout)
            cause = exc.__cause__
            if isinstance(cause, BrokenPipeError):
                return BROKEN_PIPE_EXIT
            why = cause.strerror if isinstance(cause, OSError) and cause.strerror else cause
            print(f"quadmpc: error: cannot write to standard output: {why}", file=sys.stderr)
            return 1
    finally:
        sys.stdout = stdout
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(args: argparse.Namespace) -> int:
    try:
        if args.command == "list":
            return cmd_list()
        if args.command == "run":
            return cmd_run(args)
        if args.command == "vehicle":
            return cmd_vehicle(args)
        if args.command == "view":
            return cmd_view(args)
        if args.command == "study":
            from quadmpc.sim.studies.cli import cmd_study

            return cmd_study(args)
        return cmd_reproduce(args)
    except SimulationError as exc:
        print(f"quadmpc: error: {exc}", file=sys.stderr)
        return 1
    except QuadmpcError as exc:
        print(f"quadmpc: error: {exc}", file=sys.stderr)
        return 2
    except OutputError as exc:
        print(f"quadmpc: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"quadmpc: error: cannot write results: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("quadmpc: interrupted; runs not finished were not written", file=sys.stderr)
        return 130
    except _Terminated:
        print("quadmpc: terminated (SIGTERM); runs not finished were not written", file=sys.stderr)
        return 128 + signal.SIGTERM


if __name__ == "__main__":
    sys.exit(main())
