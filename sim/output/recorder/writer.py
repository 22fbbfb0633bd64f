"""Writing a recording file: :func:`record` (atomic: a temporary file renamed over the target
once complete), and the stall guard every wait on Rerun goes through (a daemon thread, bounded
by the file's growth), with the disk's own error reported when Rerun's file writer dies."""

from __future__ import annotations

import errno
import os
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Final

import mujoco
import rerun as rr

from quadmpc.sim.output.recorder.blueprint import default_blueprint
from quadmpc.sim.output.recorder.columns import _send_result, _strict
from quadmpc.sim.output.recorder.entities import APP_ID
from quadmpc.sim.output.recorder.scene import _scene_of, _vehicle_of
from quadmpc.sim.output.recorder.sky import send_sky, sky_trail_paths
from quadmpc.sim.run.result import RunResult

DISCONNECT_TIMEOUT_S: Final[float] = 1.0
"""How long closing a live stream waits for Rerun's ``disconnect`` once a flush failed [s].

A peer that accepts the TCP connection and never answers makes ``disconnect`` block forever in
Rerun 0.41; it then runs on in a daemon thread and Rerun's at-exit flush is unregistered, so the
process can still end. (A file sink on the same stream would then never get its footer: while
streaming, :class:`LiveRecorder` writes its file with :func:`record` instead.)"""

WRITE_STALL_S: Final[float] = 15.0
"""How long writing a recording file may go without a byte written before it has failed [s].

Every wait on Rerun's file writer (``flush``, the closing ``disconnect``) runs in a daemon
thread and lasts as long as the file keeps growing; this long without growth, the write has
failed (then reported as the disk's error, e.g. ENOSPC naming the file). Rerun 0.41's file
writer can die on a full disk with a flush request still queued, and ``flush()`` (whose
``timeout_sec`` defaults to 1e38) would then wait forever. Waiting in a thread also leaves the
main thread free to take SIGINT and SIGTERM."""


def _temp_path(path: Path) -> Path:
    """``.<name>.<pid>.<random>.tmp`` beside ``path`` (the pid lets a later run clean it up)."""
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")


# ----------------------------------------------------------------------------- offline
def record(
    result: RunResult,
    path: Path | str,
    *,
    app_id: str = APP_ID,
    model: mujoco.MjModel | None = None,
) -> Path:
    """Write a finished run to an ``.rrd`` file with the default blueprint.

    Every series goes through ``send_columns`` (one call per entity, strict: a length mismatch
    raises); only static things use ``log``. The data are written to a temporary file next to
    ``path`` and renamed over it at the end, so a failure leaves an earlier file untouched.

    Parameters
    ----------
    result
        A finished run (:func:`quadmpc.sim.run.cascade.run`).
    path
        Target ``.rrd`` file; its folder is created if needed.
    app_id
        Rerun application id.
    model
        Compiled model whose vehicle geoms and floor are drawn; None (default) uses the
        shipped ``scene.xml``.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        If the run's arrays do not fit together (Rerun's strict mode is on while sending).
    OSError
        If the file cannot be written; an earlier file at ``path`` is left as it was. Rerun's
        file writer only says "File-writer thread shut down prematurely": the folder is then
        probed, and a full disk raises ``OSError(ENOSPC)`` naming ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_path(path)
    scene = _scene_of(model if model is not None else _vehicle_of(result.scenario))
    rec = rr.RecordingStream(app_id, send_properties=True)
    try:
        trails = ()
        if getattr(result, "sky", None) is not None:
            trails = tuple(sky_trail_paths(result.sky))
        rec.save(tmp, default_blueprint=default_blueprint(result.r_d, trails))
        rec.send_recording_name(result.name)
        with _strict():
            _send_result(rec, result, scene)
            if getattr(result, "sky", None) is not None:  # obstacles, other vehicles (sim/sky)
                send_sky(rec, result.sky)
        try:  # the file writer's errors surface here, as RuntimeError without the cause
            _write_out(rec, tmp)
            os.replace(tmp, path)
        except (RuntimeError, OSError) as exc:
            err = _write_error(path, exc)  # probe while the partial file holds its space
            raise err from exc
    except BaseException:
        _close_quietly(rec)
        tmp.unlink(missing_ok=True)
        raise
    return path


def _write_out(rec: rr.RecordingStream, tmp: Path) -> None:
    """Flush ``rec`` into its file sink ``tmp`` and close it, each wait bounded by
    :data:`WRITE_STALL_S` without growth of ``tmp``; RuntimeError if the writer stalled."""
    for what, call in (("flush", rec.flush), ("close", rec.disconnect)):
        if not _wait_on_rerun(rec, call, WRITE_STALL_S, watch=tmp):
            raise RuntimeError(
                f"Rerun's file writer stalled: no byte written for {WRITE_STALL_S:g} s ({what})"
            )


_probe_write = os.write  # module-level so that tests can make the disk look full


def _write_error(path: Path, exc: BaseException) -> BaseException:
    """The error to report for a failed write of the recording ``path``.

    Rerun's file sink reports I/O failures as ``RuntimeError("File-writer thread shut down
    prematurely")`` (the cause goes only to its own log): probe the folder with a small write
    and fsync, while the partial file still holds its space, and report that error instead
    (e.g. ENOSPC, "No space left on device"). A ``ValueError`` from strict mode, or a
    ``RuntimeError`` the probe cannot explain, is returned as it was (the latter as OSError).
    """
    if isinstance(exc, OSError):
        return exc if exc.filename else OSError(exc.errno, exc.strerror, str(path))
    if not isinstance(exc, RuntimeError):
        return exc
    probe = path.with_name(f".{path.name}.{os.getpid()}.probe.tmp")
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            _probe_write(fd, b"\0" * 65536)
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as probe_exc:
        code = probe_exc.errno or errno.EIO
        return OSError(code, os.strerror(code), str(path))
    finally:
        probe.unlink(missing_ok=True)
    return OSError(errno.EIO, str(exc), str(path))


def _close_quietly(rec: rr.RecordingStream) -> None:
    """Close ``rec`` after a failure, waiting at most :data:`DISCONNECT_TIMEOUT_S`; errors
    are ignored (the original error matters, not a second one while cleaning up)."""
    _disconnect_bounded(rec, DISCONNECT_TIMEOUT_S)


# ----------------------------------------------------------------------------- bounded waits
_STUCK: list[rr.RecordingStream] = []  # streams with a call that never returned (kept alive)


def _wait_on_rerun(
    rec: rr.RecordingStream,
    call: Callable[[], object],
    limit_s: float,
    watch: Path | None = None,
) -> bool:
    """Run a blocking Rerun call on ``rec`` in a daemon thread; whether it returned in time.

    It has ``limit_s`` [s] in all, or, with ``watch`` (the file being written), as long as that
    file grows, until ``limit_s`` pass without growth. The caller's thread waits on an event, so
    SIGINT/SIGTERM still reach it (a native call in the main thread would hold them back). If
    the call has not returned in time, ``rec`` is kept referenced (dropping it would run the
    same blocking close) and Rerun's at-exit handler, which would flush it forever, is
    unregistered, so the process can still end. An exception of the call is raised here.
    """
    done = threading.Event()
    error: list[BaseException] = []

    def target() -> None:
        try:
            call()
        except BaseException as exc:  # handed to the waiting thread
            error.append(exc)
        finally:
            done.set()

    threading.Thread(target=target, name="quadmpc-rerun-wait", daemon=True).start()
    size, since = _size(watch), time.monotonic()
    while not done.wait(min(0.2, limit_s)):
        now = _size(watch)
        if watch is not None and now != size:
            size, since = now, time.monotonic()
        elif time.monotonic() - since >= limit_s:
            _STUCK.append(rec)
            rr.unregister_shutdown()
            return False
    if error:
        raise error[0]
    return True


def _size(path: Path | None) -> int:
    """Size of ``path`` in bytes; -1 without a file."""
    try:
        return -1 if path is None else path.stat().st_size
    except OSError:
        return -1


def _disconnect_bounded(rec: rr.RecordingStream, timeout_s: float) -> bool:
    """``rec.disconnect()``, waited for at most ``timeout_s`` [s]; whether it returned.

    Rerun 0.41's ``disconnect`` blocks forever on a peer that accepted the connection and never
    answers, and on a file writer that stalled: see :func:`_wait_on_rerun`. Errors are ignored
    (the caller reports the failure once).
    """
    try:
        return _wait_on_rerun(rec, rec.disconnect, timeout_s)
    except Exception:  # reported by the caller as the viewer's (or the file's) failure
        return True
