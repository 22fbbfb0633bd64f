"""The ``ray`` engine: a study's runs as Ray tasks, on a local cluster or one it joins.

One run per task at most one task per CPU in flight (chunks of up to :data:`RAY_CHUNK_MAX` runs),
the same :func:`~quadmpc.sim.studies.engine.execute` on each run as every engine
(:mod:`quadmpc.sim.studies.engine` describes what the engines share: the rows, the failures,
the run timeout).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from typing import Any

from quadmpc.errors import QuadmpcError
from quadmpc.sim.run import jit
from quadmpc.sim.studies.engine import (
    ChunkQueue,
    Row,
    _expect,
    chunks,
    default_jobs,
    execute,
    killed_row,
    timeout_row,
)
from quadmpc.sim.studies.options import about
from quadmpc.sim.studies.spec import RunSpec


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
                **about("engine"),
            ) from None
        return
    where = f"join the Ray cluster at {address}"
    if address.startswith("ray://") and not ray_client_available():
        raise QuadmpcError(
            f"{address}: ray:// needs Ray Client, which is not installed; "
            "pip install 'quadmpc[ray]' (it brings ray[client])",
            **about("address"),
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
            f"ray: cannot {where}: {type(exc).__name__}: {msg}", **about("engine")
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
            f"must be auto, host:port or ray://host:port, got {address!r}", **about("address")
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
            **about("engine"),
        ) from None
    except OSError as exc:
        raise QuadmpcError(f"ray: cannot {where}: {exc}", **about("engine")) from None
    if len(answer) < 9 or answer[3] != 4:
        raise QuadmpcError(
            f"ray: cannot {where}: the server there is not a Ray cluster "
            "(it does not answer as gRPC)",
            **about("engine"),
        )
