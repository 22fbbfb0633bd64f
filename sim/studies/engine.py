"""Engines that carry out a study's runs: ``serial``, ``local`` (a process pool) and ``ray``.

Every engine calls the same :func:`execute` on each :class:`~quadmpc.sim.studies.spec.RunSpec`
and yields the results in batches (one batch per chunk of runs as it finishes). A run depends only
on its RunSpec, so the results are the same on every engine and any number of workers.

What a worker sends back is one small row per run: status, error and the run's metrics (no time
series; the full 1 kHz signals are written to disk only with ``keep_dir``).

Failures never stop a study: an exception in a run, a diverged run, and a worker process that
dies (killed, ``os._exit``, a segfault in a solver) each give a row with a status and a message.
"""

from __future__ import annotations

import math
import os
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from quadmpc.mpc.errors import SimulationError
from quadmpc.sim.studies.spec import RunSpec

ENGINES = ("local", "serial", "ray")

Row = dict[str, Any]
"""What a run gives back: index, status, error, run_wall_s and ``metric.<name>`` values (and
``write_error`` when its folder could not be written)."""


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
    from quadmpc.sim.run.cascade import run

    return run(spec.scenario, spec.settings)


def run_folder_name(index: int) -> str:
    """The name of run ``index``'s folder in ``runs/`` (``keep_dir``) and ``worst/``."""
    return f"run-{index:06d}"


def execute(spec: RunSpec, keep_dir: str | None = None) -> Row:
    """Run ``spec`` and return its row; never raises for a failing run (only for Ctrl-C).

    With ``keep_dir`` the run's folder is written there; if that write fails, the row keeps
    the run's status and metrics and says why in ``write_error`` (the study reports it).
    """
    from quadmpc.sim.run.metrics import compute

    t0 = time.perf_counter()
    row: Row = {"index": spec.index, "status": "ok", "error": ""}
    try:
        res = simulate(spec)
        m = None
        if keep_dir is not None:
            from quadmpc.sim.output.folders import write_run

            try:
                _, m = write_run(res, Path(keep_dir), name=run_folder_name(spec.index))
            except OSError as exc:  # the run is done: its row keeps the metrics
                row["write_error"] = f"{run_folder_name(spec.index)}: {_one_line(exc)}"
        if m is None:
            m = compute(res)
        if m.get("status") == "diverged":  # the run ended early: a failure row with the cause
            row["status"] = "diverged"
            row["error"] = f"at t = {m['diverged_at_s']:.3f} s: {m['diverged_cause']}"
        elif m.get("solver_failures", 0):
            row["status"] = "solver_failures"
            row["error"] = f"{m['solver_failures']} QP solves failed"
        # the run's own status is the row's status column (a metric of the same name would
        # overwrite it in the table)
        m = {k: v for k, v in m.items() if k not in ("status", "diverged_cause")}
        row.update({f"metric.{k}": v for k, v in flatten(m).items()})
    except SimulationError as exc:
        row.update(status="diverged", error=_one_line(exc))
    except Exception as exc:  # any failure of one run is a row, not a crash; Ctrl-C, SIGTERM
        # (the CLI's _Terminated) and SystemExit are BaseExceptions and end the study
        where = traceback.extract_tb(exc.__traceback__)[-1:]
        at = f" (at {Path(where[0].filename).name}:{where[0].lineno})" if where else ""
        row.update(status="error", error=f"{type(exc).__name__}: {_one_line(exc)}{at}")
    row["run_wall_s"] = time.perf_counter() - t0
    return row


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def killed_row(spec: RunSpec, why: str) -> Row:
    return {"index": spec.index, "status": "killed", "error": why, "run_wall_s": math.nan}


def chunks(specs: list[RunSpec], workers: int, max_size: int = 8) -> list[list[RunSpec]]:
    """Split the runs into chunks that shrink towards the end (guided scheduling): each takes
    a quarter of the remaining runs per worker, at most ``max_size`` (a crash loses few runs) and
    at least one, so that the workers finish together. Results do not depend on the split."""
    out, i, n = [], 0, len(specs)
    while i < n:
        size = max(1, min(max_size, (n - i) // (4 * max(1, workers))))
        out.append(specs[i : i + size])
        i += size
    return out


# --------------------------------------------------------------------------- serial
def run_serial(specs: list[RunSpec], keep_dir: str | None = None, **_: Any) -> Iterator[list[Row]]:
    """One run after the other in this process (one batch per chunk)."""
    for chunk in chunks(specs, 1):
        yield [execute(s, keep_dir) for s in chunk]


# --------------------------------------------------------------------------- local pool
def _worker_main(
    conn: Any,
    keep_dir: str | None,
    task: Callable[..., Row] | None = None,
    parent_pid: int | None = None,
) -> None:
    import signal

    task = task or execute
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's SIGTERM handler is not ours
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
    **_: Any,
) -> Iterator[list[Row]]:
    """Runs in ``jobs`` worker processes (fork where the platform has it), at most one per run.

    A worker that dies is replaced: its current run gets a ``killed`` row, the rest of its chunk
    goes back into the queue. ``task(spec, keep_dir) -> row`` is what a worker does with each
    run (default :func:`execute`; ``quadmpc reproduce`` passes one that also writes the run's
    folder and sends the whole result back for the paper's figures).
    """
    import multiprocessing as mp
    from multiprocessing.connection import wait

    jobs = max(1, min(jobs or default_jobs(), len(specs)))  # no idle worker processes
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    queue = deque(chunks(specs, jobs))
    workers: dict[Any, dict[str, Any]] = {}  # conn -> {proc, chunk, got}

    def start() -> None:
        parent, child = ctx.Pipe()
        proc = ctx.Process(
            target=_worker_main, args=(child, keep_dir, task, os.getpid()), daemon=True
        )
        proc.start()
        child.close()
        workers[parent] = {"proc": proc, "chunk": None, "got": []}

    def feed(conn: Any) -> bool:
        w = workers[conn]
        if queue:
            w["chunk"], w["got"] = queue.popleft(), []
            conn.send(w["chunk"])
            return True
        conn.send(None)
        w["proc"].join()
        conn.close()
        del workers[conn]
        return False

    try:
        for _ in range(min(jobs, len(queue))):
            start()
        for conn in list(workers):
            feed(conn)
        while workers:
            sentinels = {w["proc"].sentinel: c for c, w in workers.items()}
            ready = wait(list(workers) + list(sentinels))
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
                    else:
                        if r is conn or w["proc"].is_alive():
                            continue
                        raise EOFError
                except (EOFError, OSError):
                    # the worker died: its current run is a failure, the rest are run again
                    w["proc"].join()
                    chunk, got = w["chunk"] or [], w["got"]
                    conn.close()
                    del workers[conn]
                    if len(got) < len(chunk):
                        victim = chunk[len(got)]
                        rest = chunk[len(got) + 1 :]
                        if rest:
                            queue.appendleft(rest)
                        got = [*got, killed_row(victim, _death(w["proc"].exitcode))]
                    if queue:
                        start()
                        feed(next(reversed(workers)))
                    yield got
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
def _ray_chunk(specs: list[RunSpec], keep_dir: str | None) -> list[Row]:
    return [execute(s, keep_dir) for s in specs]


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def run_ray(
    specs: list[RunSpec],
    keep_dir: str | None = None,
    jobs: int | None = None,
    address: str | None = None,
    **_: Any,
) -> Iterator[list[Row]]:
    """Runs as Ray tasks of a few runs each (``address``: join a cluster; None: start one here).

    A task whose worker dies is split into one task per run, so that only the run that killed
    it becomes a ``killed`` row. Tasks are not retried by Ray (``max_retries=0``): a run that
    kills its worker would kill the next one too.
    """
    import ray

    started = False
    if not ray.is_initialized():
        start_ray(jobs, address)
        started = True
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_chunk)
        queue = deque(chunks(specs, jobs or cpus))
        pending: dict[Any, list[RunSpec]] = {}
        limit = 2 * max(1, jobs or cpus)
        while queue or pending:
            while queue and len(pending) < limit:
                chunk = queue.popleft()
                pending[remote.remote(chunk, keep_dir)] = chunk
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                chunk = pending.pop(ref)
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
    from quadmpc.mpc.errors import QuadmpcError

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
    import ray

    from quadmpc.mpc.errors import QuadmpcError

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
                f"--engine ray: cannot start a local Ray cluster: {type(exc).__name__}: {msg}"
            ) from None
        return
    where = f"join the Ray cluster at {address}"
    if address.startswith("ray://") and not ray_client_available():
        raise QuadmpcError(
            f"--address {address}: ray:// needs Ray Client, which is not installed; "
            "pip install 'quadmpc[ray]' (it brings ray[client])"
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
        raise QuadmpcError(f"--engine ray: cannot {where}: {type(exc).__name__}: {msg}") from None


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

    from quadmpc.mpc.errors import QuadmpcError

    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise QuadmpcError(f"--address must be auto, host:port or ray://host:port, got {address!r}")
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
            f"--engine ray: cannot {where}: no answer within {timeout:g} s (is it a Ray cluster?)"
        ) from None
    except OSError as exc:
        raise QuadmpcError(f"--engine ray: cannot {where}: {exc}") from None
    if len(answer) < 9 or answer[3] != 4:
        raise QuadmpcError(
            f"--engine ray: cannot {where}: the server there is not a Ray cluster "
            "(it does not answer as gRPC)"
        )


def engine(name: str) -> Callable[..., Iterator[list[Row]]]:
    return {"serial": run_serial, "local": run_local, "ray": run_ray}[name]
