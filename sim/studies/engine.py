"""Engines that carry out a study's runs: ``serial``, ``local`` (a process pool) and ``ray``.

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

from quadmpc.errors import ConfigError, QuadmpcError, SimulationError
from quadmpc.sim.run import jit
from quadmpc.sim.studies.spec import RunRef, RunSpec
from quadmpc.validate import whole_number

ENGINES = ("local", "serial", "ray")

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


def check_jobs(value: Any) -> int | None:
    """``--jobs`` (``jobs=`` from Python): None (the cores) or an integer >= 1 (numpy's too),
    else a QuadmpcError naming the option; the command line's parser applies the same rule
    (:func:`quadmpc.validate.whole_number`)."""
    if value is None:
        return None
    try:
        return whole_number("--jobs", value, lo=1)
    except ConfigError as exc:  # the same error, as the engines' other option errors
        raise QuadmpcError(
            exc.detail, field=exc.field, value=exc.value, allowed=exc.allowed
        ) from None


RUN_TIMEOUT_MAX_S = 86_400.0
"""The longest ``--run-timeout`` [s] (a day); the range is (0, RUN_TIMEOUT_MAX_S]."""


def check_run_timeout(value: Any) -> float | None:
    """``--run-timeout`` as seconds (None: no timeout), or a QuadmpcError naming the option
    and its range (0, :data:`RUN_TIMEOUT_MAX_S`] s."""
    if value is None:
        return None
    ok = not isinstance(value, bool) and isinstance(value, int | float)
    if not ok or not 0.0 < value <= RUN_TIMEOUT_MAX_S:  # NaN fails the comparison too
        raise QuadmpcError(
            f"must be a number of seconds in (0, {RUN_TIMEOUT_MAX_S:g}], got {value!r}",
            field="--run-timeout",
        )
    return float(value)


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
        raise QuadmpcError(
            "with --engine serial needs the main thread (it uses SIGALRM); use --engine local",
            field="--run-timeout",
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


# --------------------------------------------------------------------------- ray
def _ray_chunk(specs: list[RunSpec], keep_dir: str | None, expect: int = 0) -> list[Row]:

    jit.expect(expect)  # the worker's share of the study (Ray reuses its worker processes)
    return [execute(s, keep_dir) for s in specs]


def ray_available() -> bool:
    try:
        # imported on use, for import cost: ray
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def run_ray(
    specs: list[RunSpec],
    keep_dir: str | None = None,
    jobs: int | None = None,
    address: str | None = None,
    run_timeout: float | None = None,
    run_steps: int = 0,
    **_: Any,
) -> Iterator[list[Row]]:
    """Runs as Ray tasks of a few runs each (``address``: join a cluster; None: start one here).

    A task whose worker dies is split into one task per run, so that only the run that killed
    it becomes a ``killed`` row. Tasks are not retried by Ray (``max_retries=0``): a run that
    kills its worker would kill the next one too.

    With ``run_timeout`` [s] each task is one run, at most one per CPU (or ``jobs``) is in
    flight, and a task not done ``run_timeout`` after its submission is cancelled with
    ``ray.cancel(force=True)`` (its worker process ends; Ray starts another): a ``timeout`` row.
    """
    # imported on use, for import cost: ray
    import ray

    started = False
    if not ray.is_initialized():
        start_ray(jobs, address)
        started = True
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_chunk)
        slots = max(1, jobs or cpus)
        expect = _expect(run_steps, len(specs), slots)
        if run_timeout is None:
            queue = ChunkQueue(chunks(specs, slots, max_size=RAY_CHUNK_MAX))
            limit = 2 * slots  # one task running and one queued per CPU: no CPU waits
        else:  # a deadline per run: one run per task, each started when submitted
            queue = ChunkQueue([s] for s in specs)
            limit = slots
        pending: dict[Any, list[RunSpec]] = {}
        submitted: dict[Any, float] = {}  # ref -> time.monotonic() of its submission
        while queue or pending:
            while queue and len(pending) < limit:
                chunk = queue.popleft()
                ref = remote.remote(chunk, keep_dir, expect)
                pending[ref], submitted[ref] = chunk, time.monotonic()
            wait_s = None
            if run_timeout is not None:
                first = min(submitted[r] for r in pending)
                wait_s = max(0.0, first + run_timeout - time.monotonic())
            done, _ = ray.wait(list(pending), num_returns=1, timeout=wait_s)
            if done:  # every other task already finished too, without waiting
                more, _ = ray.wait(list(pending), num_returns=len(pending), timeout=0)
                done = list(dict.fromkeys([*done, *more]))
            if run_timeout is not None and not done:
                now = time.monotonic()
                for ref in [r for r in pending if now - submitted[r] >= run_timeout]:
                    ray.cancel(ref, force=True)  # ends the worker process running it
                    chunk = pending.pop(ref)
                    wall = now - submitted.pop(ref)
                    yield [timeout_row(chunk[0], run_timeout, wall)]
                continue
            for ref in done:
                chunk = pending.pop(ref)
                submitted.pop(ref, None)
                try:
                    rows = ray.get(ref)
                except (ray.exceptions.RayError, OSError) as exc:
                    if len(chunk) > 1:
                        queue.extendleft([s] for s in reversed(chunk))
                        continue
                    msg = " ".join(str(exc).split())[:300]
                    rows = [killed_row(chunk[0], f"Ray task failed: {type(exc).__name__}: {msg}")]
                yield rows
    finally:
        if started:
            ray.shutdown()


RAY_CHUNK_MAX = 64
"""Runs per Ray task at most (guided: fewer towards the end). A task costs Ray a few ms of
scheduling and a round trip to the driver; 64 runs of a second make that negligible, and a
task whose worker dies is split into single runs, so a big task loses nothing."""

RAY_JOIN_TIMEOUT_S = 60.0
"""How long joining a running Ray cluster may take [s] (env QUADMPC_RAY_JOIN_TIMEOUT)."""

RAY_PROBE_TIMEOUT_S = 5.0
"""How long the address check before joining waits for a connection and an answer [s]."""


def ray_client_available() -> bool:
    """Whether Ray Client (``ray://``) can be used: it needs ``grpcio``, which ``ray[client]``
    installs and a plain ``ray`` does not (Ray's own check, ``get_ray_client_dependency_error``,
    is this import)."""
    try:
        import grpc  # noqa: F401
    except ImportError:
        return False
    return True


def _join_timeout() -> float:

    text = os.environ.get("QUADMPC_RAY_JOIN_TIMEOUT")
    if text is None:
        return RAY_JOIN_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0 or math.isinf(value):
        raise QuadmpcError(
            f"QUADMPC_RAY_JOIN_TIMEOUT must be a number of seconds > 0, got {text!r}"
        )
    return value


def start_ray(jobs: int | None, address: str | None) -> None:
    """Join the Ray cluster at ``address``, or start a local one with ``jobs`` CPUs.

    A cluster that cannot be joined or started is a QuadmpcError (one line), raised before the
    study writes anything.

    - ``address`` None: ``ray.init(address="local")`` starts a new cluster in this process, from
      the calling (main) thread. Ray cannot start one from another thread: it fails after about
      64 s with "Failed to connect to GCS within 60 seconds" and ends the process.
    - ``host:port`` or ``ray://host:port``: :func:`_check_reachable` first (a TCP connection and
      an HTTP/2 answer within :data:`RAY_PROBE_TIMEOUT_S`), so that a port with no server or a
      server that is not gRPC (hence not Ray) fails in seconds, before Ray prints anything of
      its own; then ``ray.init(address=...)`` in a daemon thread with a bounded join
      (:data:`RAY_JOIN_TIMEOUT_S`; joining, unlike starting, works from a thread).
    - ``auto``: the bounded join only (Ray finds the running cluster itself).
    """
    # imported on use, for import cost: ray
    import ray

    if address is None:
        try:
            ray.init(
                address="local",  # a new cluster for the study, even if another one runs here
                num_cpus=jobs or default_jobs(),
                include_dashboard=False,
                log_to_driver=False,
                logging_level="ERROR",
            )
        except Exception as exc:  # Ray raises ConnectionError, RuntimeError, ValueError, ...
            msg = " ".join(str(exc).split())[:300]
            raise QuadmpcError(
                f"ray: cannot start a local Ray cluster: {type(exc).__name__}: {msg}",
                field="--engine",
            ) from None
        return
    where = f"join the Ray cluster at {address}"
    if address.startswith("ray://") and not ray_client_available():
        raise QuadmpcError(
            f"{address}: ray:// needs Ray Client, which is not installed; "
            "pip install 'quadmpc[ray]' (it brings ray[client])",
            field="--address",
        )
    timeout = _join_timeout()
    if address != "auto":
        _check_reachable(address, where, timeout=min(RAY_PROBE_TIMEOUT_S, timeout))
    import sys
    import threading

    failure: list[BaseException] = []

    def init() -> None:
        try:
            ray.init(address=address, log_to_driver=False, logging_level="ERROR")
        except Exception as exc:  # Ray raises ConnectionError, RuntimeError, ValueError, ...
            failure.append(exc)

    # A gRPC server that is no Ray cluster makes ray.init retry for minutes: it gets a bounded
    # time, then the study ends with one line. Nothing has been written yet, and Ray's own
    # threads may still be stuck, so the process exits at once.
    t = threading.Thread(target=init, daemon=True)
    t.start()
    t.join(timeout)
    if t.is_alive():
        print(
            f"quadmpc: error: --engine ray: cannot {where}: no answer within {timeout:g} s "
            "(is it a Ray cluster?)",
            file=sys.stderr,
            flush=True,
        )
        os._exit(2)
    if failure:
        exc = failure[0]
        msg = " ".join(str(exc).split())[:300]
        raise QuadmpcError(
            f"ray: cannot {where}: {type(exc).__name__}: {msg}", field="--engine"
        ) from None


_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
"""The HTTP/2 client connection preface and an empty SETTINGS frame (RFC 9113, sec. 3.4)."""


def _check_reachable(address: str, where: str, timeout: float = RAY_PROBE_TIMEOUT_S) -> None:
    """A Ray cluster seems to answer at ``host:port`` (or ``ray://host:port``) within
    ``timeout`` seconds: a TCP connection, then an HTTP/2 answer to the client preface.

    Ray's head (GCS) and its client server are gRPC servers, and a gRPC server answers the
    HTTP/2 preface with a SETTINGS frame (frame type 4 on stream 0, RFC 9113 sec. 3.4 and 6.5).
    Anything else (an HTTP/1 server's reply, a closed connection, silence) is not Ray. Ray
    itself retries such an address for minutes, printing its own log lines meanwhile; this
    fails in seconds instead. With ``RAY_USE_TLS`` set the answer is encrypted: only the TCP
    connection is checked.
    """
    import socket

    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise QuadmpcError(
            f"must be auto, host:port or ray://host:port, got {address!r}", field="--address"
        )
    try:
        with socket.create_connection((host, int(port)), timeout=timeout) as sock:
            if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
                return
            sock.sendall(_H2_PREFACE)
            answer = b""
            while len(answer) < 9:
                part = sock.recv(9 - len(answer))
                if not part:
                    break
                answer += part
    except TimeoutError:
        raise QuadmpcError(
            f"ray: cannot {where}: no answer within {timeout:g} s (is it a Ray cluster?)",
            field="--engine",
        ) from None
    except OSError as exc:
        raise QuadmpcError(f"ray: cannot {where}: {exc}", field="--engine") from None
    if len(answer) < 9 or answer[3] != 4:
        raise QuadmpcError(
            f"ray: cannot {where}: the server there is not a Ray cluster "
            "(it does not answer as gRPC)",
            field="--engine",
        )


def engine(name: str) -> Callable[..., Iterator[list[Row]]]:
    return {"serial": run_serial, "local": run_local, "ray": run_ray}[name]
