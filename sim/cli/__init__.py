"""The ``quadmpc`` command: list the paper's scenarios, run one, reproduce them all, view a
recording (native viewer, or Rerun's web viewer served to a browser), or generate a scenario's
MPC as C (``codegen``).

Exit codes: 0 done; 1 results could not be written; 2 bad input (an unknown scenario, a horizon
out of range, a bad TOML file: one line naming the problem, nothing is written and earlier
results stay intact, and a controller that does not load is bad input too); 3 a run diverged
(its files are written up to that moment, and one line says when and why); 4 a controller
failed during a run (it raised, or returned something that is not a finite command: the run
ends there with status "error", its files are written up to then, and one line names the
exception, file and line); 130 interrupted, 143 terminated (also how ``--serve`` and ``view
--serve`` end on Ctrl-C / SIGTERM, with their files complete).

The commands are one module each (:mod:`.run`, :mod:`.study`, :mod:`.tune`, :mod:`.reproduce`,
:mod:`.view`, :mod:`.vehicle`, :mod:`.listing`, :mod:`.codegen`), each with its
``add_parser``; what they share is in :mod:`._common`. This module assembles the parser and
holds :func:`main` (the entry point).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import warnings
from typing import Any, NoReturn

from quadmpc.errors import OutputError, QuadmpcError, SimulationError, Terminated
from quadmpc.sim.cli import codegen, listing, reproduce, run, study, tune, vehicle, view
from quadmpc.sim.cli._common import COLLIDED, CONTROLLER_FAILED, DIVERGED, Parser
from quadmpc.sim.run import jit

__all__ = ["BROKEN_PIPE_EXIT", "COLLIDED", "CONTROLLER_FAILED", "DIVERGED", "main"]


def _parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog="quadmpc",
        description="Multirotor position tracking with the paper's constrained linear MPC, "
        "closed in MuJoCo (ideal point-mass plant or the full attitude/rotor cascade).",
    )
    from importlib.metadata import version

    ap.add_argument("--version", action="version", version=f"quadmpc {version('quadmpc')}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in (listing, vehicle, run, reproduce, study, tune, view, codegen):
        command.add_parser(sub)
    return ap


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"quadmpc: warning: {message}", file=sys.stderr if file is None else file)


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
    raise Terminated(signum)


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
            return listing.cmd_list()
        if args.command == "run":
            return run.cmd_run(args)
        if args.command == "vehicle":
            return vehicle.cmd_vehicle(args)
        if args.command == "view":
            return view.cmd_view(args)
        if args.command == "study":
            return study.cmd_study(args)
        if args.command == "tune":
            return tune.cmd_tune(args)
        if args.command == "codegen":
            return codegen.cmd_codegen(args)
        return reproduce.cmd_reproduce(args)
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
    except Terminated:
        print("quadmpc: terminated (SIGTERM); runs not finished were not written", file=sys.stderr)
        return 128 + signal.SIGTERM


if __name__ == "__main__":
    sys.exit(main())
