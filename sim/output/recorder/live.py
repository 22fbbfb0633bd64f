"""Streaming a run to a live Rerun viewer while it runs (:class:`LiveRecorder`), and finding one:
a viewer URL is probed with a plain TCP connect before Rerun's gRPC sink is made."""

from __future__ import annotations

import functools
import math
import os
import shutil
import socket
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, Final
from urllib.parse import urlsplit

import mujoco
import numpy as np
import rerun as rr

from quadmpc.sim.output.recorder.blueprint import default_blueprint
from quadmpc.sim.output.recorder.columns import (
    _limits,
    _ns,
    _send_forces,
    _send_limits,
    _send_mpc,
    _send_pose,
    _send_scene,
    _send_static,
    _send_trajectory,
    _steps_per_mpc,
    _strict,
    _trajectory_rows,
)
from quadmpc.sim.output.recorder.entities import APP_ID
from quadmpc.sim.output.recorder.scene import _scene_of, _vehicle_of
from quadmpc.sim.output.recorder.sky import send_sky
from quadmpc.sim.output.recorder.writer import (
    DISCONNECT_TIMEOUT_S,
    _close_quietly,
    _disconnect_bounded,
    _temp_path,
    _wait_on_rerun,
    _write_error,
    _write_out,
    record,
)
from quadmpc.sim.run.result import MPCSample, RunResult
from quadmpc.sim.run.scenarios import Scenario

DEFAULT_VIEWER_URL: Final[str] = "rerun+http://127.0.0.1:9876/proxy"
"""Rerun's default gRPC URL (the one ``rerun`` listens on and ``connect_grpc()`` uses)."""


class ViewerUnavailableWarning(UserWarning):
    """A live viewer could not be spawned or reached; the run (and any file) goes on without it."""


# ----------------------------------------------------------------------------- live
def _viewer_address(url: str) -> tuple[str, int]:
    """Host and port of a Rerun gRPC URL (``rerun+http://host:port/proxy``)."""
    parts = urlsplit(url)
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not parts.hostname:
        raise ValueError(
            f"viewer URL must look like {DEFAULT_VIEWER_URL} (scheme rerun, rerun+http or "
            f"rerun+https), got {url!r}"
        )
    default = 443 if parts.scheme == "rerun+https" else 9876
    return parts.hostname, parts.port or default


def viewer_reachable(url: str, timeout_s: float = 0.5) -> bool:
    """Whether something accepts TCP connections at the host and port of a viewer URL.

    Rerun's own gRPC client would instead block ``connect_grpc``/``set_sinks`` for about 5 s
    and ``disconnect`` for 5 s more, logging errors, when nothing listens.
    """
    host, port = _viewer_address(url)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def _has_display() -> bool:
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def _viewer_executable() -> str | None:
    found = shutil.which("rerun")
    if found:
        return found
    beside = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    return str(beside) if beside.exists() else None


class LiveRecorder:
    """Stream a run to a Rerun viewer while it runs, optionally saving it to a file too.

    Use it as the observer of :func:`quadmpc.sim.run.cascade.run`, then hand it the result::

        with LiveRecorder(connect=True, path="run.rrd", scenario=sc) as live:
            result = run(sc, settings, observer=live.on_sample)
            live.finish(result)

    (Leaving the ``with`` block without :meth:`finish`, e.g. on an error in the run, closes the
    stream and removes the temporary file; an earlier file at ``path`` stays as it was.)

    During the run each MPC sample is buffered and sent with ``send_columns`` whenever
    ``latency_s`` of wall time has passed since the last send (``latency_s=0``: every sample
    at once). Sent live: the vehicle pose and ``plots/position/*`` at the MPC instants,
    reference, target, prediction, commanded thrust (arrow, magnitude, tilt), QP statistics,
    a coarse trajectory and, with ``scenario``, the limits, the reference path and the ground.
    :meth:`finish` sends the rest in bulk (the physics-rate rows, the real thrust, the rotors),
    so a saved file has the same rows as :func:`record` would write (module docstring).

    A viewer that cannot be spawned or reached gives one :class:`ViewerUnavailableWarning`;
    the recorder then carries on with the file alone (or does nothing without a file). It
    never raises into the control loop: an error while streaming is reported once and the
    missing rows are sent by :meth:`finish`.

    Parameters
    ----------
    spawn
        Start a viewer (``rerun`` next to this Python, or on PATH) listening on ``port`` and
        stream to it. Needs a display; without one (Linux: neither DISPLAY nor
        WAYLAND_DISPLAY) the warning is given and nothing is spawned.
    connect
        Stream to a running viewer: ``True`` for :data:`DEFAULT_VIEWER_URL`, or a URL
        ``rerun+http://host:port/proxy``. Ignored when ``spawn`` is true.
    path
        Also save the recording to this ``.rrd`` file (written to a temporary file next to
        it and renamed by :meth:`finish`). While streaming to a viewer, the file is written by
        :meth:`finish` with :func:`record` on a stream of its own, so that a viewer that
        stalls cannot leave it incomplete (its ``world/trajectory`` rows are then the
        physics-rate ones of :func:`record`).
    scenario
        The scenario being run, to draw the reference path, the ground and the limits from the
        start (otherwise they come with :meth:`finish`).
    latency_s
        Longest wall time [s] a sample waits in the buffer, >= 0. Each send costs about 5 ms
        of Python whatever its size (some 20 ``send_columns`` calls), so the default 0.1 s
        (the viewer updates at ~10 Hz of wall time) costs ~5 % of the run, while 0 (one send
        per MPC sample) costs ~4 ms per sample: ~5 s on the 60 s spiral.
    port
        Port of a spawned viewer.
    app_id
        Rerun application id.
    connect_timeout_s
        How long to wait for the viewer's TCP port [s].
    flush_timeout_s
        How long :meth:`finish` waits for the viewer to take the data [s]; then it warns and
        waits at most :data:`DISCONNECT_TIMEOUT_S` more for the connection to close.
    on_streaming
        Called (no arguments) once the viewer has taken the start of the recording (the static
        scene and the blueprint, flushed within ``flush_timeout_s``): from then on a viewer
        that connects to the same server shows this recording. Not called when no viewer was
        reached or it did not take them in time.
    model
        Compiled model whose vehicle geoms and floor are drawn; None: the shipped scene.

    Attributes
    ----------
    streaming : bool
        Whether a viewer was reached (spawned or connected).
    url : str or None
        The viewer's URL when streaming.
    path : Path or None
        The file being saved.
    rec : rerun.RecordingStream or None
        The stream; None without any sink, and after :meth:`finish` or :meth:`close`.
    """

    def __init__(
        self,
        *,
        spawn: bool = False,
        connect: bool | str = False,
        path: Path | str | None = None,
        scenario: Scenario | None = None,
        latency_s: float = 0.1,
        port: int = 9876,
        app_id: str = APP_ID,
        connect_timeout_s: float = 1.0,
        flush_timeout_s: float = 3.0,
        model: mujoco.MjModel | None = None,
        on_streaming: Callable[[], object] | None = None,
    ) -> None:
        if not (isinstance(latency_s, int | float) and math.isfinite(latency_s) and latency_s >= 0):
            raise ValueError(f"latency_s must be a finite time >= 0 s, got {latency_s!r}")
        self.path = Path(path) if path is not None else None
        self.latency_s = float(latency_s)
        self.flush_timeout_s = float(flush_timeout_s)
        self.url: str | None = None
        self.streaming = False
        self._warned = False
        self._tmp: Path | None = None
        self._buf: list[MPCSample] = []
        self._done: list[int] = []  # MPC indices sent live
        self._seg_done: list[int] = []  # trajectory rows sent live
        self._last: tuple[int, np.ndarray | None] = (-2, None)  # last sample sent: k, position
        self._last_send = time.perf_counter()
        self._limits = _limits(scenario.mpc) if scenario is not None else None
        self._scene_sent = False
        self._finished = False
        self._live = True  # False after a streaming error: finish() then sends the rest
        self._model, self._app_id = model, app_id
        geoms, self._floor_z = _scene_of(model if model is not None else _vehicle_of(scenario))

        # Rerun ignores spawn() without an enabled recording ("Rerun is disabled - spawn() call
        # ignored"): the stream exists before the viewer is spawned for it.
        stream = rr.RecordingStream(app_id)
        sinks: list[Any] = []
        if spawn:
            url = f"rerun+http://127.0.0.1:{port}/proxy"
            if self._spawn(stream, port, connect_timeout_s):
                sinks.append(rr.GrpcSink(url))
                self.url, self.streaming = url, True
        elif connect:
            url = DEFAULT_VIEWER_URL if connect is True else str(connect)
            _viewer_address(url)  # a malformed URL is the caller's error: raise now
            if viewer_reachable(url, connect_timeout_s):
                sinks.append(rr.GrpcSink(url))
                self.url, self.streaming = url, True
            else:
                self._warn(f"no Rerun viewer at {url} (nothing accepts connections there)")
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if not self.streaming:  # streaming: finish() writes the file on a stream of its own
                self._tmp = _temp_path(self.path)
                sinks.append(rr.FileSink(self._tmp))
        self.rec: rr.RecordingStream | None = None
        ref = None
        if scenario is not None:
            ts = scenario.mpc.ts
            ref = scenario.reference(ts * np.arange(round(scenario.duration / ts)))
        if sinks:
            self.rec = stream
            self.rec.set_sinks(*sinks, default_blueprint=default_blueprint(ref))
            if scenario is not None:
                self.rec.send_recording_name(scenario.name)
            with _strict():
                _send_static(self.rec, geoms)
                if scenario is not None:
                    _send_scene(self.rec, ref, np.asarray(scenario.r0, float), self._floor_z)
                    self._scene_sent = True
            if self.streaming and on_streaming is not None:
                t = self.flush_timeout_s
                try:
                    taken = _wait_on_rerun(
                        stream, functools.partial(stream.flush, timeout_sec=t), t + 1.0
                    )
                except Exception:  # a viewer that does not take data: finish() reports it
                    taken = False
                if taken:
                    on_streaming()

    # ---------------------------------------------------------------- helpers
    def _warn(self, what: str) -> None:
        if self._warned:
            return
        self._warned = True
        target = f"; the recording goes on to {self.path}" if self.path else ""
        warnings.warn(
            f"quadmpc recorder: {what}; live view off, the run continues{target}",
            ViewerUnavailableWarning,
            stacklevel=3,
        )

    def _spawn(self, stream: rr.RecordingStream, port: int, timeout_s: float) -> bool:
        if not _has_display():
            self._warn("cannot spawn a Rerun viewer: no display (DISPLAY/WAYLAND_DISPLAY unset)")
            return False
        exe = _viewer_executable()
        if exe is None:
            self._warn("cannot spawn a Rerun viewer: no `rerun` executable found")
            return False
        try:
            rr.spawn(port=port, connect=False, executable_path=exe, recording=stream)
        except Exception as e:  # the viewer is optional; say why and go on
            self._warn(f"cannot spawn a Rerun viewer ({e.__class__.__name__}: {e})")
            return False
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        if not viewer_reachable(url, timeout_s):
            self._warn(f"the spawned Rerun viewer does not listen at {url}")
            return False
        return True

    # ---------------------------------------------------------------- observer
    def on_sample(self, s: MPCSample) -> None:
        """Observer of :func:`quadmpc.sim.run.cascade.run`: buffer one MPC sample, send when due."""
        if self.rec is None or not self._live:
            return
        self._buf.append(
            s._replace(
                r_d=np.array(s.r_d, dtype=float),
                f_cmd=np.array(s.f_cmd, dtype=float),
                y_pred=np.array(s.y_pred, dtype=float),
            )
        )
        if time.perf_counter() - self._last_send >= self.latency_s:
            self.send_buffered()

    def send_buffered(self) -> None:
        """Send the buffered samples now (never raises; a failure is reported once)."""
        buf, self._buf = self._buf, []
        self._last_send = time.perf_counter()
        if not buf or self.rec is None or not self._live:
            return
        try:
            with _strict():
                self._send_samples(self.rec, buf)
        except Exception as e:  # never into the control loop; finish() sends what is missing
            self._live = False
            self._warn(f"live streaming failed ({e.__class__.__name__}: {e})")
            return
        self._done.extend(s.k for s in buf)

    def _send_samples(self, rec: rr.RecordingStream, buf: list[MPCSample]) -> None:
        t_ns = _ns([s.t for s in buf])
        pos = np.array([s.x[0::2] for s in buf], dtype=float)
        _send_pose(rec, t_ns, pos, np.array([s.quat for s in buf], dtype=float))
        _send_mpc(
            rec,
            t_ns,
            pos,
            np.array([s.r_d for s in buf]),
            np.array([s.f_cmd for s in buf]),
            np.array([s.y_pred for s in buf]),
            np.array([s.qp_iter for s in buf]),
            np.array([s.qp_time for s in buf]),
        )
        if self._limits is not None:
            _send_limits(rec, t_ns, self._limits)
        # coarse trail: a straight segment from sample k-1 to sample k wherever both were sent
        ks = [s.k for s in buf]
        prev_k, prev_pos = self._last
        rows, segments = [], []
        for j, k in enumerate(ks):
            if k == prev_k + 1 and prev_pos is not None:
                rows.append(j)
                segments.append(np.stack([prev_pos, pos[j]]))
            prev_k, prev_pos = k, pos[j]
        if rows:
            _send_trajectory(rec, t_ns[rows], segments)
        self._last = (prev_k, prev_pos)
        self._seg_done.extend(ks[j] for j in rows)

    # ---------------------------------------------------------------- end of run
    def finish(self, result: RunResult) -> Path | None:
        """Send the rest of the run in bulk, flush, close, and move the file into place.

        Parameters
        ----------
        result
            The run this recorder observed.

        Returns
        -------
        Path or None
            The saved file, or None without one.
        """
        if self._finished:
            raise RuntimeError("LiveRecorder.finish was already called")
        self._finished = True
        rec = self.rec
        if rec is None:
            return None
        self.send_buffered()
        try:
            with _strict():
                self._send_rest(rec, result)
        except BaseException:
            self.close()
            raise
        if self.streaming:
            wait_s = self.flush_timeout_s
            flush = functools.partial(rec.flush, timeout_sec=wait_s)
            try:
                if not _wait_on_rerun(rec, flush, wait_s + DISCONNECT_TIMEOUT_S):
                    raise RuntimeError(f"no answer in {wait_s:g} s")
            except Exception as e:
                self._warn(f"the viewer at {self.url} did not take all data ({e})")
                wait_s = DISCONNECT_TIMEOUT_S  # the peer is stuck: do not wait on it again
            self.rec = None  # (SIGINT/SIGTERM before here: __exit__ closes it, bounded)
            if not _disconnect_bounded(rec, wait_s):
                self._warn(f"the viewer at {self.url} does not close the connection")
            if self.path is None:
                return None
            # the file is not tied to the viewer's connection: written on a stream of its own
            return record(result, self.path, app_id=self._app_id, model=self._model)
        assert self.path is not None and self._tmp is not None  # no viewer: a file sink
        try:
            _write_out(rec, self._tmp)
        except RuntimeError as exc:  # the file sink failed: name the cause, not Rerun's
            err = _write_error(self.path, exc)  # probe while the partial file holds space
            self.close()
            raise err from exc
        self.rec = None
        os.replace(self._tmp, self.path)
        return self.path

    def _send_rest(self, rec: rr.RecordingStream, result: RunResult) -> None:
        spm, K = _steps_per_mpc(result), result.t.size
        if not self._scene_sent:
            _send_scene(rec, result.r_d, result.pos[0], self._floor_z)
            self._scene_sent = True
        rec.send_recording_name(result.name)
        done = np.zeros(K, dtype=bool)
        done[[k for k in self._done if k < K]] = True
        todo = np.flatnonzero(~done)
        t_ns = _ns(result.t)
        if todo.size:  # MPC rows the live stream did not send (a streaming error)
            _send_mpc(
                rec,
                t_ns[todo],
                result.pos[todo * spm],
                result.r_d[todo],
                result.f_cmd[todo],
                result.y_pred[todo],
                result.qp_iter[todo],
                result.qp_time[todo],
            )
        limits_todo = np.arange(K) if self._limits is None else todo
        if limits_todo.size:
            _send_limits(rec, t_ns[limits_todo], _limits(result.mpc_config))
        # physics rows: all but the MPC instants already sent live
        phys = np.ones(result.t_phys.size, dtype=bool)
        phys[np.flatnonzero(done) * spm] = False
        _send_pose(rec, _ns(result.t_phys[phys]), result.pos[phys], result.quat[phys])
        _send_forces(rec, _ns(result.t_phys), result.pos, result.rotor, result.f_act)
        # trajectory rows 1..K-1 the live stream missed, and the physics-rate last row
        live_seg = np.zeros(K + 1, dtype=bool)
        live_seg[[k for k in self._seg_done if 0 < k < K]] = True
        ks = np.flatnonzero(~live_seg[1:]) + 1
        _send_trajectory(rec, *_trajectory_rows(result, ks))
        if getattr(result, "sky", None) is not None:  # obstacles, other vehicles (sim/sky)
            send_sky(rec, result.sky)

    def close(self) -> None:
        """Close the stream without finishing: the temporary file is removed, nothing moved."""
        if self.rec is not None:
            rec, self.rec = self.rec, None
            _close_quietly(rec)
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> LiveRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.rec is not None:
            self.close()
