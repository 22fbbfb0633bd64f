"""Engines that carry out a study's runs: ``serial``, ``local`` (a process pool) and ``ray``
(:mod:`quadmpc.sim.studies.ray_engine`).

Every engine calls the same :func:`execute` on each :class:`~quadmpc.sim.studies.spec.RunSpec`
(or :class:`~quadmpc.sim.studies.spec.RunRef`: a study's run named by its index, built and
checked in the worker, so that the driver draws nothing) and yields the results in batches (one
batch per chunk of runs as it finishes). The runs may be a lazy sequence (a length and an
order): chunks are taken from it as workers need them. A run depends only
on its RunSpec, so the results are the same on every engine and any number of workers.

What a worker sends back is one small row per run: status, error and the run's metrics (no time
series; the full 1 kHz signals are written to disk only with ``keep_dir``).

Failures never stop a study: an exception in a run, a controller that raises or returns a bad
command (``RunResult.status == "error"``), a diverged run, a worker process that dies (killed,
``os._exit``, a segfault in a solver) and, with a run timeout, a run past it each give a row
with a status and a message.

Run timeout (``quadmpc study --run-timeout S``, :func:`check_run_timeout`): a run that takes
longer than S seconds of wall time is a ``timeout`` row (no metrics, ``error`` "timed out after
S s") and the study goes on.

- ``local``: the driver kills the worker process (SIGKILL) and starts a new one; the rest of its
  chunk goes back into the queue. The time counts from the moment the worker was handed the run
  (the chunk, or the previous run's row).
- ``ray``: one run per task and at most one task per CPU in flight; ``ray.wait`` with a timeout,
  then ``ray.cancel(force=True)``, which ends the task's worker process (Ray starts another).
  The time counts from the task's submission: the run plus Ray's scheduling (and a new
  worker's start-up).
- ``serial``: a SIGALRM timer in this process (:func:`_execute_within`, main thread only). A
  Python signal handler runs between bytecodes, so it interrupts Python code (a
  ``time.sleep``, a loop) but not a C call that never returns (a solver stuck in C): such a
  run holds the study until it returns. Use ``local`` to be sure.
"""

from __future__ import annotations

import itertools
import math
import os
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from quadmpc.errors import SimulationError
from quadmpc.sim.run import jit
from quadmpc.sim.studies.options import (  # noqa: F401 (the engines' names, here too)
    ENGINES,
    RUN_TIMEOUT_MAX_S,
    check_jobs,
    check_run_timeout,
    option_error,
)
from quadmpc.sim.studies.spec import RunRef, RunSpec

Row = dict[str, Any]
"""What a run gives back: index, status, error, run_wall_s and ``metric.<name>`` values (and
``write_error`` when its folder could not be written); from :func:`execute` also the run's
``point``, ``draw``, ``seed`` and ``factors`` (so that the driver need not draw them)."""


def flatten(metrics: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested metric dicts as dotted names (``violations_act.count``)."""
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def simulate(spec: RunSpec) -> Any:
    """Run one configuration (the engine's only call into the simulator); a RunResult.

    Tests replace this module attribute to inject faults (it is looked up at call time, also in
    forked workers).
    """
    # imported on use, for import cost: mujoco
    from quadmpc.sim.run.cascade import run

    return run(spec.scenario, spec.settings, plan=getattr(spec, "plan", None))


def run_folder_name(index: int) -> str:
    """The name of run ``index``'s folder in ``runs/`` (``keep_dir``) and ``worst/``."""
    return f"run-{index:06d}"


def execute(spec: RunSpec | RunRef, keep_dir: str | None = None) -> Row:
    """Run ``spec`` and return its row; never raises for a failing run (only for Ctrl-C).

    A :class:`RunRef` is built first (its draws and checks, here); a run whose configuration
    is not valid is an ``invalid`` row.

    With ``keep_dir`` the run's folder is written there; if that write fails, the row keeps
    the run's status and metrics and says why in ``write_error`` (the study reports it).
    """
    # imported on use, for import cost: mujoco
    from quadmpc.sim.run.metrics import compute

    t0 = time.perf_counter()
    if isinstance(spec, RunRef):  # named by index only: built (and checked) here, in the worker
        spec = spec.build()
    row: Row = {"index": spec.index, "status": "ok", "error": ""}
    row.update(point=spec.point, draw=spec.draw, seed=spec.seed, factors=spec.factors)
    if spec.invalid:  # a configuration found bad during the study
        row.update(status="invalid", error=spec.invalid, run_wall_s=0.0)
        return row
    try:
        res = simulate(spec)
        m = None
        if keep_dir is not None:
            # imported on use, for import cost: mujoco, tomli_w
            from quadmpc.sim.output.folders import write_run

            try:
                _, m = write_run(res, Path(keep_dir), name=run_folder_name(spec.index))
            except OSError as exc:  # the run is done: its row keeps the metrics
                row["write_error"] = f"{run_folder_name(spec.index)}: {_one_line(exc)}"
        if m is None:
            m = compute(res)
        if m.get("status") == "error":  # the controller raised or returned a bad command:
            row["status"] = "error"  # the run ended there (RunResult.error says how)
            row["error"] = _one_line_text(m.get("error") or "controller failed")
        elif m.get("status") == "collision":  # a vehicle of the shared sky touched something
            row["status"] = "collision"  # the run ended there (SkyResult.collision)
            row["error"] = res.sky.describe() if res.sky is not None else "collision"
        elif m.get("status") == "diverged":  # the run ended early: a failure row with the cause
            row["status"] = "diverged"
            row["error"] = f"at t = {m['diverged_at_s']:.3f} s: {m['diverged_cause']}"
        elif m.get("solver_failures", 0):
            row["status"] = "solver_failures"
            row["error"] = f"{m['solver_failures']} QP solves failed"
        # the run's own status and error are the row's columns of those names (a metric of the
        # same name would overwrite them in the table)
        m = {k: v for k, v in m.items() if k not in ("status", "error", "diverged_cause")}
        row.update({f"metric.{k}": v for k, v in flatten(m).items()})
    except SimulationError as exc:
        row.update(status="diverged", error=_one_line(exc))
    except Exception as exc:  # any failure of one run is a row, not a crash; Ctrl-C and SIGTERM
        # (the CLI's _Terminated) are BaseExceptions and end the study (a controller's SystemExit
        # is its failure already: the run's status error, loader.USER_ERRORS)
        where = traceback.extract_tb(exc.__traceback__)[-1:]
        at = f" (at {Path(where[0].filename).name}:{where[0].lineno})" if where else ""
        row.update(status="error", error=f"{type(exc).__name__}: {_one_line(exc)}{at}")
    row["run_wall_s"] = time.perf_counter() - t0
    return row


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _one_line_text(text: str) -> str:
    return " ".join(str(text).split())


def killed_row(spec: RunSpec, why: str) -> Row:
    return {"index": spec.index, "status": "killed", "error": why, "run_wall_s": math.nan}


def timeout_row(spec: RunSpec, seconds: float, wall_s: float) -> Row:
    """The row of a run stopped at the run timeout: no metrics, the timeout in ``error``."""
    return {
        "index": spec.index,
        "status": "timeout",
        "error": f"timed out after {seconds:g} s",
        "run_wall_s": wall_s,
    }


def chunks(specs: Sequence[RunSpec], workers: int, max_size: int = 8) -> Iterator[list[RunSpec]]:
    """Split the runs into chunks that shrink towards the end (guided scheduling): each takes
    a quarter of the remaining runs per worker, at most ``max_size`` (a crash loses few runs) and
    at least one, so that the workers finish together. Results do not depend on the split.

    ``specs`` needs only a length and an iteration order (a lazy sequence of runs, built as
    the chunks are taken: :class:`quadmpc.sim.studies.spec.Runs`)."""
    n, i = len(specs), 0
    it = iter(specs)
    while i < n:
        size = max(1, min(max_size, (n - i) // (4 * max(1, workers))))
        chunk = list(itertools.islice(it, size))
        if not chunk:
            return
        yield chunk
        i += len(chunk)


class ChunkQueue:
    """The chunks still to hand out: taken lazily from :func:`chunks`, with chunks put back
    at the front (a dead worker's rest) served first."""

    def __init__(self, source: Iterator[list[RunSpec]]) -> None:
        self.front: deque[list[RunSpec]] = deque()
        self.source = source
        self._peek: list[RunSpec] | None = None

    def __bool__(self) -> bool:
        if self.front or self._peek is not None:
            return True
        self._peek = next(self.source, None)
        return self._peek is not None

    def popleft(self) -> list[RunSpec]:
        if self.front:
            return self.front.popleft()
        if not self:
            raise IndexError("no chunk left")
        chunk, self._peek = self._peek, None
        assert chunk is not None
        return chunk

    def appendleft(self, chunk: list[RunSpec]) -> None:
        self.front.appendleft(chunk)

    def extendleft(self, chunks: Iterable[list[RunSpec]]) -> None:
        self.front.extendleft(chunks)


# --------------------------------------------------------------------------- serial
class _RunTimeout(BaseException):
    """Raised by the SIGALRM handler in a serial run past its timeout. A BaseException, as
    KeyboardInterrupt: the loop's ``except Exception`` around a controller must not turn it
    into an ``error`` row."""


def _execute_within(spec: RunSpec, keep_dir: str | None, seconds: float) -> Row:
    """:func:`execute` under a SIGALRM timer of ``seconds`` (``setitimer(ITIMER_REAL)``); a
    :func:`timeout_row` when it fires. Interrupts Python code only (module docstring)."""
    import signal

    armed = [True]

    def on_alarm(signum: int, frame: Any) -> None:
        if armed[0]:
            raise _RunTimeout

    previous = signal.signal(signal.SIGALRM, on_alarm)
    t0 = time.perf_counter()
    try:
        try:
            signal.setitimer(signal.ITIMER_REAL, seconds)
            return execute(spec, keep_dir)
        finally:
            armed[0] = False
            signal.setitimer(signal.ITIMER_REAL, 0.0)
    except _RunTimeout:
        return timeout_row(spec, seconds, time.perf_counter() - t0)
    finally:
        signal.signal(signal.SIGALRM, previous)


def run_serial(
    specs: list[RunSpec],
    keep_dir: str | None = None,
    run_timeout: float | None = None,
    run_steps: int = 0,
    **_: Any,
) -> Iterator[list[Row]]:
    """One run after the other in this process (one batch per chunk); with ``run_timeout``
    each under a SIGALRM timer (:func:`_execute_within`), which needs the main thread."""
    import threading

    if run_timeout is not None and threading.current_thread() is not threading.main_thread():
        raise option_error(
            "run_timeout",
            "with --engine serial needs the main thread (it uses SIGALRM); use --engine local",
        )

    before = jit.expect(_expect(run_steps, len(specs), 1))  # this process flies the study
    try:
        for chunk in chunks(specs, 1):
            if run_timeout is None:
                yield [execute(s, keep_dir) for s in chunk]
            else:
                yield [_execute_within(s, keep_dir, run_timeout) for s in chunk]
    finally:
        jit.expect(before)


def physics_steps(spec: RunSpec) -> int:
    """Physics steps of a full-mode run (0 for an ideal or invalid one): the engines' measure of
    a run for the compiled loop's ``auto`` (:func:`quadmpc.sim.run.jit.expect`). Where
    ``physics_dt`` is unset the MJCF's step is taken as 1 ms, as on every built-in vehicle."""
    if spec.invalid or spec.settings is None or spec.settings.mode != "full":
        return 0
    return round(spec.scenario.duration / (spec.settings.physics_dt or 0.001))


# --------------------------------------------------------------------------- local pool
def _expect(run_steps: int, runs: int, workers: int) -> int:
    """A worker's share of the study's physics steps (for :func:`quadmpc.sim.run.jit.expect`)."""
    return run_steps * runs // max(1, min(workers, runs)) if runs else 0


def worker_signals() -> None:
    """Signal handling for a forked worker process (the study's and ``reproduce``'s pools, the
    figure pool): Ctrl-C (SIGINT) is the parent's to handle, and SIGTERM (how a pool ends its
    workers) ends it quietly, with the default action. A fork inherits the parent's handlers:
    the CLI's SIGTERM handler would raise in the worker, which then prints a traceback."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _worker_main(
    conn: Any,
    keep_dir: str | None,
    task: Callable[..., Row] | None = None,
    parent_pid: int | None = None,
    expect: int = 0,
) -> None:

    jit.expect(expect)  # this worker's share of the study: the compiled loop's start-up pays
    task = task or execute
    worker_signals()
    while True:
        # A forked worker also holds the parent's ends of the pipes (its own and its
        # siblings'), so a parent killed with SIGKILL never gives it EOF: it watches the
        # parent's pid instead and ends when the parent is gone.
        while not conn.poll(0.5):
            if parent_pid is not None and os.getppid() != parent_pid:
                return
        try:
            chunk = conn.recv()
        except EOFError:
            return
        if chunk is None:
            return
        for spec in chunk:
            conn.send(task(spec, keep_dir))
        conn.send(None)  # the chunk is done


def _death(exitcode: int | None) -> str:
    import signal

    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = str(-exitcode)
        return f"worker process killed by {name} during this run"
    return f"worker process exited (code {exitcode}) during this run"


def run_local(
    specs: list[RunSpec],
    keep_dir: str | None = None,
    jobs: int | None = None,
    task: Callable[..., Row] | None = None,
    run_timeout: float | None = None,
    run_steps: int = 0,
    **_: Any,
) -> Iterator[list[Row]]:
    """Runs in ``jobs`` worker processes (fork where the platform has it), at most one per run.

    A worker that dies is replaced: its current run gets a ``killed`` row, the rest of its chunk
    goes back into the queue. With ``run_timeout`` [s] a worker whose current run has taken
    longer (since it was handed that run) is killed and replaced the same way, and the run gets
    a ``timeout`` row. ``run_steps``: the physics steps of one run (0: unknown), from which
    each worker is told its share of the study (:func:`quadmpc.sim.run.jit.expect`).
    ``task(spec, keep_dir) -> row`` is what a worker does with each
    run (default :func:`execute`; ``quadmpc reproduce`` passes one that also writes the run's
    folder and sends the whole result back for the paper's figures).
    """
    import multiprocessing as mp
    from multiprocessing.connection import wait

    jobs = max(1, min(jobs or default_jobs(), len(specs)))  # no idle worker processes
    expect = _expect(run_steps, len(specs), jobs)
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    queue = ChunkQueue(chunks(specs, jobs))
    # conn -> {proc, chunk, got, since}: ``since`` is when the worker was handed its current
    # run (the chunk sent, or the previous run's row received), time.monotonic()
    workers: dict[Any, dict[str, Any]] = {}

    def start() -> None:
        parent, child = ctx.Pipe()
        proc = ctx.Process(
            target=_worker_main, args=(child, keep_dir, task, os.getpid(), expect), daemon=True
        )
        proc.start()
        child.close()
        workers[parent] = {"proc": proc, "chunk": None, "got": [], "since": time.monotonic()}

    def feed(conn: Any) -> bool:
        w = workers[conn]
        if queue:
            w["chunk"], w["got"] = queue.popleft(), []
            w["since"] = time.monotonic()
            conn.send(w["chunk"])
            return True
        conn.send(None)
        w["proc"].join()
        conn.close()
        del workers[conn]
        return False

    def lost(conn: Any, victim_row: Callable[[RunSpec], Row]) -> list[Row]:
        """The worker of ``conn`` is gone (died, or killed here): its rows so far, a row for
        its current run, the rest of its chunk back in the queue, a new worker if needed."""
        w = workers.pop(conn)
        w["proc"].join()
        conn.close()
        chunk, got = w["chunk"] or [], w["got"]
        if len(got) < len(chunk):
            victim = chunk[len(got)]
            rest = chunk[len(got) + 1 :]
            if rest:
                queue.appendleft(rest)
            got = [*got, victim_row(victim)]
        if queue:
            start()
            feed(next(reversed(workers)))
        return got

    def overdue() -> list[Any]:
        """The workers whose current run is past ``run_timeout`` (and sent nothing since)."""
        if run_timeout is None:
            return []
        now = time.monotonic()
        return [
            c
            for c, w in workers.items()
            if w["chunk"] is not None and now - w["since"] >= run_timeout and not c.poll()
        ]

    def next_deadline() -> float | None:
        """Seconds until the first busy worker's run reaches ``run_timeout`` (None: none)."""
        if run_timeout is None:
            return None
        busy = [w["since"] for w in workers.values() if w["chunk"] is not None]
        if not busy:
            return None
        return max(0.0, min(busy) + run_timeout - time.monotonic())

    try:
        for _ in range(min(jobs, len(specs))):
            start()
        for conn in list(workers):
            feed(conn)
        while workers:
            sentinels = {w["proc"].sentinel: c for c, w in workers.items()}
            ready = wait(list(workers) + list(sentinels), timeout=next_deadline())
            for r in ready:
                conn = sentinels.get(r, r)
                if conn not in workers:
                    continue
                w = workers[conn]
                try:
                    while conn.poll():
                        msg = conn.recv()
                        if msg is None:
                            batch = w["got"]
                            w["chunk"] = None
                            feed(conn)
                            yield batch
                            break
                        w["got"].append(msg)
                        w["since"] = time.monotonic()  # the next run of the chunk starts now
                    else:
                        if r is conn or w["proc"].is_alive():
                            continue
                        raise EOFError
                except (EOFError, OSError):
                    # the worker died: its current run is a failure, the rest are run again
                    code = w["proc"]
                    yield lost(conn, lambda v, p=code: killed_row(v, _death(p.exitcode)))
            for conn in overdue():
                w = workers[conn]
                wall = time.monotonic() - w["since"]
                w["proc"].kill()  # a run that never returns: its worker goes, a new one comes
                limit = float(run_timeout or 0.0)
                yield lost(conn, lambda v, t=limit, s=wall: timeout_row(v, t, s))
    finally:
        for conn, w in list(workers.items()):
            w["proc"].kill()
            w["proc"].join()
            conn.close()


def default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1
