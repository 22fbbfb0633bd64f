"""The 1 kHz loop of a full-mode run in compiled code (issue 18), with the Python loop as the
reference and the fallback.

What is compiled: one controller period of
:meth:`quadmpc.sim.run.loop_full.FullLoops.run_full`, i.e.
per physics step the scenario force, the MRP PD law (:func:`quadmpc.attitude.inner_loop.pd_torque`),
the mixer (:func:`~quadmpc.attitude.inner_loop.quad_thrusts`, :func:`~quadmpc.attitude.mixer.mix4`,
:func:`~quadmpc.attitude.mixer.mix_into`), the rotor commands, ``mj_step`` and the 1 kHz logs. The
attitude functions are the same Python functions the Python path calls: numba compiles them
(``register_jitable``), there is no second copy of the math. The MPC, the observation and the
MPC-rate rows stay in Python, at their period.

MuJoCo's ``mj_step`` is called from the compiled loop through the C library the Python bindings
load (``libmujoco.so`` next to the ``mujoco`` package), with the model and data addresses of the
bindings' objects. No physics callback is installed (nothing process-global is changed), so there
is no RK4 stage to count and no field offset of ``mjData`` to trust: the loop reads and writes the
bindings' own numpy views (``qpos``, ``qvel``, ``ctrl``, ``actuator_force``, ``xfrc_applied``).
A start-up self-check steps a scratch model both ways and requires bit-identical states; if it
fails (or numba is missing), runs take the Python path, with one warning.

When: ``QUADMPC_JIT=1`` always, ``QUADMPC_JIT=0`` never, and by default (``auto``, also
``QUADMPC_JIT=auto``; any other value is a :class:`~quadmpc.errors.ConfigError`) once a
process has flown :data:`AUTO_STEPS` physics steps (``make run``, a long run), or from its first
run when it is told (:func:`expect`) that it will fly more than that (a study's worker, whose
share of the study the engines pass on): the start-up (about 0.5 s) is then paid back. A
single short run stays on the Python loop, which is faster for it overall. Controllers on their
own schedule (PX4 at its rate) and ideal mode always take the Python loop.

The compiled code is cached (numba ``cache=True``) in a folder named after the MuJoCo and numba
versions and a hash of the compiled sources: ``$QUADMPC_JIT_CACHE``, else
``$XDG_CACHE_HOME/quadmpc`` (``~/.cache/quadmpc``). The first use in a fresh environment prints
one line to stderr while it compiles (about 2 s). Each kernel is compiled, or loaded from the
cache, for a run's argument types before the run's clock starts (:func:`compile_for`), so a
run's ``wall_s`` never holds a compile. A cache that cannot be read (a file cut short or
overwritten) is rebuilt: its files are deleted and the kernel compiled into it again, with one
line to stderr; if that fails too, runs take the Python path with one warning naming the folder.
"""

from __future__ import annotations

import hashlib
import os
import sys
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

from quadmpc.errors import ConfigError

__all__ = ["AUTO_STEPS", "MODES", "cache_dir", "compile_for", "expect", "kernels", "mode", "wanted"]

_STATE: dict[str, object] = {}


AUTO_STEPS = 240_000
"""Physics steps (240 s of flight at 1 kHz) a process runs on the Python loop before ``auto``
turns the compiled loop on: numba's import, the cache's load and the self-check cost about 1 s
per process (about 2 s more the first time, to compile), which the compiled loop wins back in
about 4 minutes of flight (it saves about 0.25 s per 60 s spiral)."""


MODES = ("0", "1", "auto")
"""The values of ``QUADMPC_JIT`` (case and surrounding blanks aside; unset or empty: auto)."""


def mode() -> str:
    """``QUADMPC_JIT``: ``"0"`` (Python loop), ``"1"`` (compiled loop) or ``"auto"`` (the
    default: compiled once the process has flown :data:`AUTO_STEPS` physics steps). Read at
    every run, so a test or a user can switch it.

    Raises
    ------
    ConfigError
        For any other value (``on``, ``true``, ``2`` ...), naming the variable and its values.
    """
    given = os.environ.get("QUADMPC_JIT", "")
    v = given.strip().lower() or "auto"
    if v not in MODES:
        raise ConfigError(
            f"QUADMPC_JIT={given!r} is not a mode of the compiled 1 kHz loop; use 0 (the Python "
            "loop), 1 (the compiled loop) or auto (the default: compiled once a process flies "
            "long enough), or unset it"
        )
    return v


def expect(n_steps: int) -> int:
    """Tell ``auto`` that this process is about to fly about ``n_steps`` physics steps (a study
    worker's share of the study): with more than :data:`AUTO_STEPS`, the compiled loop is
    taken from the first run on (its start-up is won back within the share). A process-wide
    hint, as the flown count it adds to; ``expect(0)`` withdraws it. Returns the hint it
    replaces (to restore it)."""
    before = int(_STATE.get("expected", 0))  # type: ignore[call-overload]
    _STATE["expected"] = max(0, int(n_steps))
    return before


def wanted(n_steps: int = 0) -> bool:
    """Whether a run of ``n_steps`` physics steps should take the compiled loop (its start-up
    paid already, or worth paying: see :func:`mode` and :func:`expect`). Counts the steps of
    ``auto``'s budget."""
    m = mode()
    if m != "auto":
        return m == "1"
    if "kernels" in _STATE:
        return True
    flown = int(_STATE.get("flown", 0)) + n_steps  # type: ignore[call-overload]
    _STATE["flown"] = flown
    return flown > AUTO_STEPS or int(_STATE.get("expected", 0)) > AUTO_STEPS  # type: ignore[call-overload]


def _sources_hash() -> str:
    """A hash of the files whose code is compiled (the loop and the attitude functions): numba's
    cache checks only the calling file's time stamp, so the folder name carries the rest."""
    # imported on use, for import cost: numpy
    from quadmpc.attitude import inner_loop, mixer
    from quadmpc.sim.conditions import aero, sensors

    h = hashlib.sha256()
    here = Path(__file__).with_name("_jit_kernels.py")
    for mod in (inner_loop, mixer, aero, sensors):
        h.update(Path(mod.__file__).read_bytes())
    h.update(here.read_bytes())
    return h.hexdigest()[:12]


def cache_dir() -> Path:
    """Where the compiled code is cached (see the module docstring)."""
    # imported on use, for import cost: mujoco, numba
    import mujoco
    import numba

    base = os.environ.get("QUADMPC_JIT_CACHE")
    if base:
        root = Path(base)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = (Path(xdg) if xdg else Path.home() / ".cache") / "quadmpc"
    name = f"jit-mujoco{mujoco.__version__}-numba{numba.__version__}-{_sources_hash()}"
    return root / name


def _warn_once(why: str) -> None:
    if not _STATE.get("warned"):
        _STATE["warned"] = True
        warnings.warn(
            f"quadmpc: the compiled 1 kHz loop is off ({why}); runs take the Python path",
            RuntimeWarning,
            stacklevel=3,
        )


def _clear(where: Path) -> None:
    """Delete the files of the cache folder ``where`` (all numba's), keeping its folders (numba
    made them when the kernels were defined, and writes into them)."""
    for path in where.rglob("*"):
        if not path.is_dir():
            path.unlink(missing_ok=True)


def compile_for(kernel: Any, *args: Any) -> bool:
    """Have ``kernel`` (a numba dispatcher of the kernels) compiled for the types of ``args``:
    loaded from the cache, else compiled and cached. A call with such arguments then runs the
    compiled code at once: the compile is paid here, before a run's clock starts.

    A cache that cannot be read (numba raises on a file cut short or overwritten) is rebuilt:
    one line to stderr, the folder's files deleted, the kernel compiled into it again. If that
    fails too, the compiled loop is off for this process: one warning naming the folder, and
    False. Anything but a numba dispatcher (a test's wrapper around one) is taken as it is."""
    compile_ = getattr(kernel, "compile", None)
    typeof = getattr(kernel, "typeof_pyval", None)
    if compile_ is None or typeof is None:
        return True
    sig = tuple(typeof(a) for a in args)
    where = _STATE.get("cache")
    # imported on use, for import cost: numba
    from numba.core.errors import TypingError

    try:
        compile_(sig)
        return True
    except TypingError:  # the kernel or its argument types are wrong: no cache can mend that
        raise
    except Exception as exc:
        if not isinstance(where, Path):
            raise
        print(
            f"quadmpc: the compiled 1 kHz loop's cache in {where} cannot be read "
            f"({type(exc).__name__}: {exc}); rebuilding it (about 2 s)",
            file=sys.stderr,
            flush=True,
        )
    try:
        _clear(where)
        compile_(sig)
    except Exception as exc:
        _STATE["kernels"] = None
        _warn_once(
            f"{type(exc).__name__}: {exc}; its cache folder {where} could not be rebuilt: "
            "delete it, or point QUADMPC_JIT_CACHE elsewhere"
        )
        return False
    return True


def kernels(n_steps: int = 0) -> ModuleType | None:
    """The compiled kernels for a run of ``n_steps`` physics steps, or None when it takes the
    Python path (:func:`wanted` says no, numba is missing, the cache folder is unusable or the
    start-up check failed: one warning then)."""
    if not wanted(n_steps):
        return None
    if "kernels" in _STATE:
        return _STATE["kernels"]  # type: ignore[return-value]
    _STATE["kernels"] = None
    try:
        # imported on use, for import cost: numba
        import numba
    except ImportError:
        _warn_once("numba is not installed")
        return None
    where = None
    try:
        where = cache_dir()
        cold = not where.is_dir() or not any(where.rglob("*.nbi"))
        where.mkdir(parents=True, exist_ok=True)
        numba.config.CACHE_DIR = str(where)
        _STATE["cache"] = where
        if cold:
            print(
                "quadmpc: compiling the 1 kHz loop with numba "
                f"(once, about 2 s; cached in {where})",
                file=sys.stderr,
                flush=True,
            )
        # imported on use, for import cost: mujoco, numba, numpy
        from quadmpc.sim.run import _jit_kernels as k
    except Exception as exc:
        where_ = f"; cache folder {where}" if where is not None else ""
        _warn_once(f"{type(exc).__name__}: {exc}{where_}")
        return None
    if not compile_for(k.step_n, 0, 0, 1):  # the self-check's kernel (cache rebuilt if need be)
        return None
    try:
        k.self_check()
    except Exception as exc:
        _warn_once(f"{type(exc).__name__}: {exc}")
        return None
    _STATE["kernels"] = k
    return k
