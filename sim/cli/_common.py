"""What the commands of ``quadmpc`` share: argparse types and the one-line parser, the serve
and video options, the output folder's checks, the exit codes."""

from __future__ import annotations

import argparse
import signal
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from quadmpc.errors import QuadmpcError, SimulationError
from quadmpc.sim.output.serve import (
    DEFAULT_BIND,
    DEFAULT_GRPC_PORT,
    DEFAULT_WEB_PORT,
    ServeOptions,
    WebViewer,
)
from quadmpc.sim.run.paths import check_out
from quadmpc.validate import whole_number


def positive_int(name: str):
    """An option that is an integer >= 1 (the rule of :func:`quadmpc.validate.whole_number`,
    which ``quadmpc.study(jobs=...)`` applies too)."""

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


def int_in(name: str, lo: int, hi: int):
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


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (exit code 2) instead of a usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def add_serve_options(p: argparse.ArgumentParser, serve_help: str, group: Any = None) -> None:
    """--serve [PORT] (its help ``serve_help``, in ``group`` if given: run's live-viewer
    options, which exclude each other) and --grpc-port, --bind, --serve-for (run, view, study)."""
    (group if group is not None else p).add_argument(
        "--serve",
        nargs="?",
        const=DEFAULT_WEB_PORT,
        default=None,
        type=int_in("--serve", 1, 65535),
        metavar="PORT",
        help=serve_help,
    )
    p.add_argument(
        "--grpc-port",
        type=int_in("--grpc-port", 1, 65535),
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


def add_video_options(p: argparse.ArgumentParser, flag: str | None = None) -> None:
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


def check_out_folder(out: Path) -> None:
    # imported on use, for import cost: mujoco, tomli_w
    from quadmpc.sim.output.folders import remove_stale_temps

    check_out(out)  # a folder, or nothing yet (not a file, not a loop of links)

    remove_stale_temps(out)  # left by a killed run; a live run's are kept


def check_writable(folder: Path) -> None:
    """Create ``folder`` if needed and write and remove a probe file; OSError if it cannot."""
    import tempfile

    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=folder, prefix=".quadmpc-probe-"):
        pass


DIVERGED = 3
"""Exit code of a command in which a run diverged (its files are written)."""

CONTROLLER_FAILED = 4
"""Exit code of a command in which a controller failed during a run (its files are written)."""

COLLIDED = 5
"""Exit code of a command in which a vehicle touched an obstacle, the ground or another vehicle
(status ``collision``; its files are written, up to the contact)."""


def serve_options_of(args: argparse.Namespace) -> Any:
    """The :class:`ServeOptions` of ``--serve`` (None without it); the other serve options
    without ``--serve`` are bad input. Warns (one line) about an address beyond this machine."""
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


def start_server(serve: Any, recording: Path | list[Path] | None = None) -> Any:
    """Start the web viewer; once it listens, warn (one line) about an address beyond this
    machine. The URL line is :func:`announcer`'s."""
    server = WebViewer(serve, recording=recording).start()
    line = serve.warning()
    if line is not None:
        warnings.warn(line, stacklevel=1)
    return server


def announcer(serve: Any) -> Callable[[], None]:
    """A function that prints the one line with the URL (standard output), the first time it
    is called: once the server holds a recording, so that a browser opened at once shows it
    (a viewer that finds the server empty shows Rerun's welcome page until data come)."""
    said: list[bool] = []

    def announce() -> None:
        if not said:
            said.append(True)
            print(f"quadmpc: web viewer at {serve.url}", flush=True)

    return announce


def keep_serving(
    server: Any, serve: Any, code: int, what: str, announce: Callable[[], None]
) -> int:
    """Serve until Ctrl-C (130), SIGTERM (143) or ``--serve-for``; then ``code``. The URL line
    is printed by then (``announce``); the status line on standard error does not repeat it.

    While serving, Ctrl-C and SIGTERM only note themselves (a handler that raises can lose its
    exception: one that lands in a finalizer or a weakref callback is printed and dropped, and
    the server would be served on); the wait loop sees the note within 0.2 s."""
    announce()
    how = "until Ctrl-C" if serve.serve_for_s is None else f"for {serve.serve_for_s:g} s"
    print(f"quadmpc: serving {what} {how}", file=sys.stderr, flush=True)
    got: list[int] = []
    olds = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        olds[sig] = signal.signal(sig, lambda signum, _frame: got.append(signum))
    try:
        ended = not server.wait(serve.serve_for_s, until=lambda: bool(got))
    finally:
        for sig, old in olds.items():
            signal.signal(sig, old)
    if got:
        server.stop()
        if got[0] == signal.SIGINT:
            print("quadmpc: stopped serving (interrupted); files are complete", file=sys.stderr)
            return 130
        print("quadmpc: stopped serving (SIGTERM); files are complete", file=sys.stderr)
        return 128 + signal.SIGTERM
    if ended:
        raise SimulationError(f"the Rerun server ended by itself ({server.last_error()})")
    return code


def video_plan(args: argparse.Namespace, runs: int, isolated: bool = False) -> Any:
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
    # imported on use, for import cost: mujoco, rerun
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
    check_writable(args.video.parent)
    return (args.video, opts)
