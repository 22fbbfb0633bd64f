"""Videos of a finished run: MuJoCo's offscreen renderer, encoded to H.264 MP4 with PyAV.

Runs return data; this module only consumes a finished
:class:`~quadmpc.sim.run.result.RunResult`. Each frame puts the vehicle of the shipped
``scene.xml`` at the run's pose (``result.pos``, ``result.quat``) at that instant, looks at it
with a camera that follows the vehicle (MuJoCo's tracking camera), and draws into the scene,
with the colours of the Rerun recording (:mod:`quadmpc.sim.output.recorder`):

- the reference path r_d (the whole run, pale blue),
- the flown path up to that instant (orange),
- the MPC's predicted horizon r(k+1..k+N) of the MPC step in force (magenta).

Frame i shows simulated time ``i * speed / fps`` (``speed`` 1 = real time), up to the end of
the run. The file is written to a temporary file beside the target and renamed over it only
when complete: a failure (a full disk) leaves no partial video and an earlier one intact.

Encoder: PyAV (the ``video`` extra). It links FFmpeg's libraries (with libx264) into the
process, so an I/O error of the encoder is a Python ``OSError`` with its errno (a full disk is
ENOSPC, reported naming the video), there is no ffmpeg child process to leave behind on Ctrl-C
or SIGTERM, and the same package decodes the file in the tests. (imageio-ffmpeg pipes frames to
an ffmpeg executable instead: its errors arrive as text on the child's stderr.)

Offscreen OpenGL: ``MUJOCO_GL`` must name a backend before ``mujoco`` is first imported; the
command sets ``egl`` on Linux unless the user set it (Mesa's EGL renders on the CPU). Sizes above
the model's ``<visual><global offwidth offheight>`` would raise, so the model copy used here
is given the requested size.
"""

from __future__ import annotations

import itertools
import math
import os
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Final

import mujoco
import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.sim.output.recorder import PREDICTION_COLOR, REFERENCE_COLOR, TRAJECTORY_COLOR
from quadmpc.sim.run.model import load_model, vehicle_params
from quadmpc.sim.run.result import RunResult

FPS_RANGE: Final[tuple[float, float]] = (1.0, 120.0)
"""Allowed frames per second."""

SPEED_RANGE: Final[tuple[float, float]] = (0.05, 100.0)
"""Allowed simulated seconds per second of video."""

SIZE_RANGE: Final[tuple[tuple[int, int], tuple[int, int]]] = ((32, 32), (3840, 2160))
"""Smallest and largest frame size (width, height) [px]."""

GL_PACKAGES: Final[str] = (
    "install Debian's libegl1 and libgl1-mesa-dri and set MUJOCO_GL=egl (or libosmesa6 with "
    "MUJOCO_GL=osmesa)"
)
"""What the one-line error of a machine without an OpenGL backend tells the user to do."""

REFERENCE_WIDTH_PX: Final[float] = 1.5
"""Line width of the reference [px]: thinner than the flown path and the prediction, which
lie on it when the tracking is good; their wider lines then still show their own colour
around it, whichever wins the depth test where they coincide."""

PATH_WIDTH_PX: Final[float] = 4.0
"""Line width of the flown path and of the prediction [px]."""

MAX_SEGMENTS: Final[int] = 600
"""Most line segments drawn for the reference and for the flown path (subsampled evenly)."""


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); :class:`ConfigError` naming ``--video-size`` otherwise."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--video-size must look like 640x480 (WxH), got {text!r}") from None
    return w, h


@dataclass(frozen=True)
class VideoOptions:
    """How a run is filmed.

    Parameters
    ----------
    fps
        Frames per second of the video, in :data:`FPS_RANGE`.
    speed
        Simulated seconds per second of video (1: real time), in :data:`SPEED_RANGE`.
    width, height
        Frame size [px], even numbers (H.264's 4:2:0 sampling) in :data:`SIZE_RANGE`.
    distance
        Distance of the camera from the vehicle [m], > 0.
    elevation, azimuth
        Camera angles [deg] (MuJoCo's ``mjvCamera`` convention).
    """

    fps: float = 30.0
    speed: float = 1.0
    width: int = 640
    height: int = 480
    distance: float = 4.0
    elevation: float = -20.0
    azimuth: float = 135.0

    def __post_init__(self) -> None:
        for name, v, (lo, hi) in (
            ("--video-fps", self.fps, FPS_RANGE),
            ("--video-speed", self.speed, SPEED_RANGE),
        ):
            if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"{name} must be in [{lo:g}, {hi:g}], got {v!r}")
        (w0, h0), (w1, h1) = SIZE_RANGE
        w, h = self.width, self.height
        if not (isinstance(w, int) and isinstance(h, int) and w0 <= w <= w1 and h0 <= h <= h1) or (
            w % 2 or h % 2
        ):
            raise ConfigError(
                f"--video-size must be even numbers from {w0}x{h0} to {w1}x{h1}, got {w}x{h}"
            )
        if not (math.isfinite(self.distance) and self.distance > 0):
            raise ConfigError(f"distance must be a finite length > 0 m, got {self.distance!r}")

    def frame_times(self, t_end: float) -> np.ndarray:
        """Simulated time of every frame [s]: ``i * speed / fps`` for i = 0.. up to ``t_end``."""
        n = math.floor(t_end * self.fps / self.speed + 1e-9) + 1
        return np.arange(n) * (self.speed / self.fps)


def check_encoder() -> None:
    """PyAV with an H.264 encoder, and PyOpenGL, are installed; else :class:`ConfigError`."""
    try:
        # imported on use, for import cost: av
        import av
        import OpenGL  # noqa: F401  (mujoco.Renderer's EGL/OSMesa bindings)
    except ImportError as exc:
        raise ConfigError(
            f"--video needs the optional extra: pip install 'quadmpc[video]' (missing: {exc.name})"
        ) from None
    if "libx264" not in av.codecs_available:
        raise ConfigError("--video: this PyAV build has no libx264 (H.264) encoder")


_PROBE = """
import mujoco
with mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 32, 32):
    pass
"""


def check_gl(isolated: bool = False) -> None:
    """An offscreen OpenGL context can be made; else one-line :class:`ConfigError` naming the
    Debian packages and ``MUJOCO_GL``. Runs before the run starts: in this process (about
    0.1 s), or with ``isolated`` in a fresh Python (about 1 s) for a process that forks workers
    afterwards (an EGL context made before ``fork`` makes the children's renderers hang)."""
    backend = os.environ.get("MUJOCO_GL", "") or "default"
    try:
        if isolated:
            import subprocess
            import sys

            r = subprocess.run(
                [sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=60
            )
            if r.returncode != 0:
                lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
                raise RuntimeError(lines[-1].split(": ", 1)[-1] if lines else "probe failed")
        else:
            with mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 32, 32):
                pass
    except Exception as exc:
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(
            f"--video: no OpenGL backend for offscreen rendering (MUJOCO_GL={backend}: {why}); "
            f"{GL_PACKAGES}"
        ) from None


_OFF: Final = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION)
"""Render flags turned off: shadows and floor reflections cost most of a CPU-rendered frame."""


def _subsample(n: int, most: int) -> np.ndarray:
    """Indices 0..n-1, at most ``most + 1`` of them, first and last kept."""
    if n <= most + 1:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, most + 1).round().astype(int))


def _add_polyline(scn: Any, points: np.ndarray, rgb: tuple[float, ...], width: float) -> None:
    """Append line segments through ``points`` (m, 3) to the scene, as room allows."""
    rgba = np.array([*rgb, 1.0], dtype=np.float32)
    eye = np.eye(3).ravel()
    for a, b in itertools.pairwise(points):
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), eye, rgba)
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)
        g.emission = 1.0  # the path's own colour, not shaded by the scene's lights
        scn.ngeom += 1


class FrameRenderer:
    """Frames of the shipped ``scene.xml``'s vehicle at given poses, with the paths drawn into
    the scene (the module docstring): what :func:`frames` films a finished run with, and what
    the Gymnasium environment's ``render()`` draws the current instant with.

    The OpenGL context (MuJoCo's offscreen :class:`mujoco.Renderer`) is made here: build it in
    the process that renders (a context made before ``fork`` makes the children's renderers
    hang). :meth:`close` frees it.
    """

    def __init__(self, options: VideoOptions | None = None) -> None:
        o = self.options = options or VideoOptions()
        model = load_model(scene=True)
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), o.width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), o.height)
        model.vis.quality.offsamples = 0  # no multisampling: 4x MSAA costs ~2.5x per CPU frame
        self.model = model
        self._q = vehicle_params(model).qpos_adr
        self._data = mujoco.MjData(model)
        cam = self._cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE  # its lookat is set to the vehicle every frame
        cam.distance, cam.elevation, cam.azimuth = o.distance, o.elevation, o.azimuth
        self._renderer = mujoco.Renderer(model, o.height, o.width)

    def frame(
        self,
        position: np.ndarray,
        quaternion: np.ndarray,
        reference: np.ndarray,
        flown: np.ndarray,
        prediction: np.ndarray | None = None,
    ) -> np.ndarray:
        """One (height, width, 3) uint8 RGB frame: the vehicle at ``position`` [m] with
        ``quaternion`` (w, x, y, z), the camera looking at it; the ``reference`` path, the
        ``flown`` path and the ``prediction`` (each (m, 3) [m], drawn as given)."""
        model, data, cam, q = self.model, self._data, self._cam, self._q
        data.qpos[q : q + 3] = position
        data.qpos[q + 3 : q + 7] = quaternion
        mujoco.mj_kinematics(model, data)
        cam.lookat[:] = position
        renderer = self._renderer
        renderer.update_scene(data, camera=cam)
        scn = renderer.scene
        for flag in _OFF:
            scn.flags[flag] = False
        _add_polyline(scn, reference, REFERENCE_COLOR, REFERENCE_WIDTH_PX)
        _add_polyline(scn, flown, TRAJECTORY_COLOR, PATH_WIDTH_PX)
        if prediction is not None:
            _add_polyline(scn, prediction, PREDICTION_COLOR, PATH_WIDTH_PX)
        return renderer.render()

    def close(self) -> None:
        """Free the OpenGL context (idempotent)."""
        self._renderer.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def subsampled(points: np.ndarray, most: int = MAX_SEGMENTS) -> np.ndarray:
    """``points`` (n, 3) with at most ``most + 1`` rows kept evenly, first and last kept."""
    return points[_subsample(len(points), most)]


def frames(result: RunResult, options: VideoOptions) -> Iterator[np.ndarray]:
    """The video's frames, (height, width, 3) uint8 RGB each (see the module docstring)."""
    o = options
    ref = subsampled(result.r_d)
    n_phys = result.t_phys.size
    spm = max(1, round(result.mpc_config.ts / result.dt))
    with FrameRenderer(o) as fr:
        for t in o.frame_times(float(result.t_phys[-1]) if n_phys else 0.0):
            i = min(int(np.searchsorted(result.t_phys, t + 1e-9, side="right")) - 1, n_phys - 1)
            i = max(i, 0)
            k = min(i // spm, len(result.y_pred) - 1)
            yield fr.frame(
                result.pos[i],
                result.quat[i],
                ref,
                subsampled(result.pos[: i + 1]),
                result.y_pred[k] if k >= 0 else None,
            )


def _temp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")


def _open_container(path: Path) -> Any:
    # imported on use, for import cost: av
    import av

    return av.open(str(path), mode="w", format="mp4")


def write_video(
    result: RunResult,
    path: Path | str,
    options: VideoOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Render ``result`` and encode it to ``path`` (H.264, yuv420p, MP4); returns ``path``.

    Parameters
    ----------
    result
        A finished run.
    path
        Target ``.mp4``; written to a temporary file beside it and renamed when complete.
    options
        Frame rate, speed, size and camera (default :class:`VideoOptions`).
    progress
        Called with (frames done, frames in all) after each frame.

    Raises
    ------
    OSError
        If the file cannot be written (ENOSPC for a full disk), naming ``path``; the temporary
        file is removed and an earlier file at ``path`` is left as it was.
    """
    # imported on use, for import cost: av
    import av

    o = options or VideoOptions()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_path(path)
    total = o.frame_times(float(result.t_phys[-1]) if result.t_phys.size else 0.0).size
    container = None
    try:
        container = _open_container(tmp)
        stream = container.add_stream("libx264", rate=Fraction(o.fps).limit_denominator(1001))
        stream.width, stream.height, stream.pix_fmt = o.width, o.height, "yuv420p"
        stream.options = {"crf": "23", "preset": "veryfast"}
        for j, rgb in enumerate(frames(result, o)):
            for packet in stream.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                container.mux(packet)
            if progress is not None:
                progress(j + 1, total)
        for packet in stream.encode():
            container.mux(packet)
        container.close()
        container = None
        os.replace(tmp, path)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
    finally:
        if container is not None:
            try:
                container.close()
            except Exception:  # the first error matters
                pass
        tmp.unlink(missing_ok=True)
    return path
