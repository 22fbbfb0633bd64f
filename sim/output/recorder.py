"""Rerun recordings of a closed-loop run: offline ``.rrd`` files and live streaming to a viewer.

Runs return data; this module only consumes it (a finished
:class:`~quadmpc.sim.run.result.RunResult`, or the :class:`~quadmpc.sim.run.result.MPCSample`
stream of the ``observer`` hook of :func:`quadmpc.sim.run.cascade.run`).

- :func:`record` writes a finished run to an ``.rrd`` file, every series through
  ``send_columns`` (one call per entity, no loop over samples), atomically: the data go to a
  temporary file next to the target, renamed over it only once complete.
- :class:`LiveRecorder` streams a run while it runs (``observer=rec.on_sample``) to a viewer it
  spawns or connects to, optionally saving to a file too; ``finish(result)`` then adds the
  physics-rate data in bulk. A viewer that cannot be reached costs one warning, never the run.

All data are in the world frame (z up), SI units unless the path says otherwise, on the
timeline ``sim_time`` (a duration, seconds from the start of the run). Rates: ``physics`` = one
row per physics step (``result.t_phys``), ``mpc`` = one row per MPC step (``result.t``),
``static`` = logged once, without time.

=============================  =========  ========================================================
Entity path                    Rate       Content
=============================  =========  ========================================================
``world``                      static     view coordinates: right-handed, z up
``world/ground``               static     line grid (1 m) on the MJCF's ``floor`` plane, covering
                                          the reference path and the start position
``world/vehicle``              physics    Transform3D: position [m] and attitude (Rerun's x y z w
                                          order; MuJoCo's w x y z is converted here)
``world/vehicle/<geom>``       static     the geoms of body ``quadrotor`` as compiled from the
                                          MJCF (``frame`` box, ``arm1..4`` capsules, ``rotor1..4``
                                          cylinders): type, size, pos, quat and rgba of the model
``world/reference``            static     LineStrips3D: the command r_d at the MPC samples
``world/reference/marks``      static     Points3D: every :data:`REFERENCE_MARK_EVERY`-th of them
``world/target``               mpc        Points3D: the current command r_d(t_k)
``world/trajectory``           mpc        LineStrips3D: the path flown since the previous MPC
                                          step, at physics rate (row k at t_k, k = 1..K-1, covers
                                          [t_k-1, t_k]; the last row, at the final physics time,
                                          covers [t_K-1, end]); the blueprint shows every row up
                                          to the time cursor, so the path grows with the replay
``world/prediction``           mpc        LineStrips3D: the MPC's predicted positions r(k+1..k+N)
                                          (``y_pred[k]``, N points) [m]
``world/thrust_cmd``           mpc        Arrows3D from the vehicle position: the commanded thrust
                                          vector f_cmd times :data:`THRUST_ARROW_SCALE` [m/N]
``world/thrust_act``           physics    Arrows3D from the vehicle position: the real thrust
                                          vector f_act times :data:`THRUST_ARROW_SCALE`
``plots/position/{x,y,z}``     physics    Scalars: position [m]
``plots/reference/{x,y,z}``    mpc        Scalars: command r_d [m]
``plots/error/{x,y,z}``        mpc        Scalars: position error p - r_d per axis [m], at the
                                          MPC instants (p = the vehicle position then)
``plots/error/norm``           mpc        Scalars: \\|p - r_d\\| [m]
``plots/tilt/cmd``             mpc        Scalars: tilt of f_cmd [deg] (eq. 2)
``plots/tilt/act``             physics    Scalars: tilt of f_act (real body z) [deg]
``plots/tilt/limit``           mpc        Scalars: phi_max [deg]
``plots/thrust/cmd``           mpc        Scalars: \\|f_cmd\\| [N]
``plots/thrust/act``           physics    Scalars: \\|f_act\\| [N]
``plots/thrust/{f_min,f_max}`` mpc        Scalars: the thrust limits of Problem 1 [N]
``plots/rotors/{1..n}``         physics    Scalars: rotor thrusts [N], one per rotor (0 in ideal)
``plots/qp/solve_us``          mpc        Scalars: QP solve time [us]
``plots/qp/iterations``        mpc        Scalars: QP iterations
=============================  =========  ========================================================

Every plot entity also carries a static ``SeriesLines`` (name, colour). :data:`ENTITY_PATHS`
holds the table's paths and rates; :func:`entity_paths` adds the geom paths of a model.

In a live recording (:class:`LiveRecorder`) every path has the same rows, with one difference:
``world/trajectory`` rows logged during the run are straight segments between consecutive MPC
samples (the physics-rate positions exist only after the run); its last row is physics-rate.
(A file saved while streaming to a viewer is written by :func:`record` at the end.)

The default blueprint (:func:`default_blueprint`) puts the 3D scene beside stacked time series.
A viewer URL is probed with a plain TCP connect before Rerun's gRPC sink is made: with nothing
listening, Rerun 0.41 would block ~5 s in ``connect_grpc``/``set_sinks`` and ~5 s more on
``disconnect``, printing errors; the probe turns that into one warning in well under a second.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import math
import os
import shutil
import socket
import sys
import threading
import time
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final
from urllib.parse import urlsplit

import mujoco
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.components import LineStrip3DBatch
from rerun.encodings import Vec3DBatch

from quadmpc.sim.run.metrics import tilt_deg
from quadmpc.sim.run.model import VEHICLE_BODY, load_model
from quadmpc.sim.run.result import MPCSample, RunResult
from quadmpc.sim.run.scenarios import Scenario

APP_ID: Final[str] = "quadmpc"
"""Rerun application id of every recording (the viewer groups recordings by it)."""

TIMELINE: Final[str] = "sim_time"
"""The one timeline: simulated time since the start of the run, a duration in seconds."""

DEFAULT_VIEWER_URL: Final[str] = "rerun+http://127.0.0.1:9876/proxy"
"""Rerun's default gRPC URL (the one ``rerun`` listens on and ``connect_grpc()`` uses)."""

THRUST_ARROW_SCALE: Final[float] = 0.1
"""Length of the thrust arrows per newton [m/N]: hover (~9.8 N) draws a ~1 m arrow."""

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

FLOOR_GEOM: Final[str] = "floor"
"""Name of the floor plane in ``scene.xml``; ``world/ground`` is drawn at its height."""

_AXES: Final[tuple[str, ...]] = ("x", "y", "z")
_ROTORS: Final[tuple[str, ...]] = ("1", "2", "3", "4")

ENTITY_PATHS: Final[Mapping[str, str]] = MappingProxyType(
    {
        "world": "static",
        "world/ground": "static",
        "world/vehicle": "physics",
        "world/reference": "static",
        "world/reference/marks": "static",
        "world/target": "mpc",
        "world/trajectory": "mpc",
        "world/prediction": "mpc",
        "world/thrust_cmd": "mpc",
        "world/thrust_act": "physics",
        **{f"plots/position/{a}": "physics" for a in _AXES},
        **{f"plots/reference/{a}": "mpc" for a in _AXES},
        **{f"plots/error/{a}": "mpc" for a in _AXES},
        "plots/error/norm": "mpc",
        "plots/tilt/cmd": "mpc",
        "plots/tilt/act": "physics",
        "plots/tilt/limit": "mpc",
        "plots/thrust/cmd": "mpc",
        "plots/thrust/act": "physics",
        "plots/thrust/f_min": "mpc",
        "plots/thrust/f_max": "mpc",
        **{f"plots/rotors/{i}": "physics" for i in _ROTORS},
        "plots/qp/solve_us": "mpc",
        "plots/qp/iterations": "mpc",
    }
)
"""Stable entity paths (without the leading ``/``) -> rate (``static``, ``mpc`` or ``physics``).

The geoms under ``world/vehicle`` depend on the model: see :func:`entity_paths`."""

# Display choices only (no vehicle numbers): RGB(A) in [0, 1].
_AXIS_COLORS = ((0.85, 0.2, 0.2), (0.2, 0.7, 0.25), (0.2, 0.4, 0.9))
_REF_COLORS = ((1.0, 0.6, 0.6), (0.6, 0.9, 0.6), (0.6, 0.75, 1.0))
_ROTOR_COLORS = ((0.9, 0.5, 0.1), (0.6, 0.3, 0.8), (0.1, 0.7, 0.7), (0.7, 0.7, 0.2))
_CMD, _ACT, _LIMIT = (0.95, 0.6, 0.1), (0.2, 0.5, 0.95), (0.85, 0.15, 0.15)
_GROUND_COLOR = (0.55, 0.6, 0.65, 0.5)
# the 3D scene: the reference a thin pale-blue line with beads (visible where the flown path
# covers it), the flown path a thicker orange line, the prediction and the target apart
REFERENCE_COLOR: Final = (0.55, 0.75, 1.0)
TRAJECTORY_COLOR: Final = (1.0, 0.55, 0.0)
PREDICTION_COLOR: Final = (0.85, 0.25, 0.85)
TARGET_COLOR: Final = (0.95, 0.15, 0.15)
_ERROR_NORM_COLOR = (0.95, 0.95, 0.95)
REFERENCE_MARK_EVERY: Final[int] = 20
"""``world/reference/marks``: one bead every this many reference samples (1 s at 50 ms)."""
_GROUND_MARGIN_M = 1.0
_SERIES: Final[dict[str, tuple[str, tuple[float, ...]]]] = {
    **{f"plots/position/{a}": (a, c) for a, c in zip(_AXES, _AXIS_COLORS, strict=True)},
    **{f"plots/reference/{a}": (f"{a} ref", c) for a, c in zip(_AXES, _REF_COLORS, strict=True)},
    **{f"plots/error/{a}": (f"{a} - {a} ref", c) for a, c in zip(_AXES, _AXIS_COLORS, strict=True)},
    "plots/error/norm": ("|p - r_d|", _ERROR_NORM_COLOR),
    "plots/tilt/cmd": ("commanded", _CMD),
    "plots/tilt/act": ("real", _ACT),
    "plots/tilt/limit": ("phi_max", _LIMIT),
    "plots/thrust/cmd": ("|f_cmd|", _CMD),
    "plots/thrust/act": ("|f_act|", _ACT),
    "plots/thrust/f_min": ("f_min", _LIMIT),
    "plots/thrust/f_max": ("f_max", _LIMIT),
    **{f"plots/rotors/{i}": (f"rotor {i}", c) for i, c in zip(_ROTORS, _ROTOR_COLORS, strict=True)},
    "plots/qp/solve_us": ("solve time [us]", _CMD),
    "plots/qp/iterations": ("iterations", _ACT),
}


class ViewerUnavailableWarning(UserWarning):
    """A live viewer could not be spawned or reached; the run (and any file) goes on without it."""


# ----------------------------------------------------------------------------- the vehicle
@dataclass(frozen=True, eq=False)
class GeomShape:
    """One visual geom of the vehicle, read from the compiled model (body frame, SI units).

    Attributes
    ----------
    name
        Geom name in the MJCF (``world/vehicle/<name>``).
    kind
        ``"box"``, ``"capsule"``, ``"cylinder"``, ``"sphere"``, ``"ellipsoid"`` or ``"mesh"``.
    size
        MuJoCo ``geom_size`` [m], shape (3,): half sizes (box, ellipsoid); radius and half length
        along the geom's z (capsule, cylinder); radius (sphere).
    pos
        Geom centre in the body frame [m], shape (3,).
    quat_xyzw
        Geom orientation relative to the body, Rerun's (x, y, z, w) order, shape (4,).
    rgba
        Colour in [0, 1], shape (4,) (a mesh's: its material's when it has one).
    vertices, faces
        A mesh's vertices in the body frame [m], shape (v, 3), and its triangles (f, 3) (the
        compiled model's ``mesh_vert``/``mesh_face``, placed by the geom's pose); None else.
    """

    name: str
    kind: str
    size: np.ndarray
    pos: np.ndarray
    quat_xyzw: np.ndarray
    rgba: np.ndarray
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None


_GEOM_KINDS: Final[dict[int, str]] = {
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
}


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """MuJoCo quaternions (w, x, y, z) -> Rerun's (x, y, z, w), shape (..., 4)."""
    q = np.asarray(q, dtype=float)
    return q[..., [1, 2, 3, 0]]


def vehicle_geoms(model: mujoco.MjModel) -> tuple[GeomShape, ...]:
    """The visible geoms of the vehicle (the free body of the model) in a compiled model, in
    model order, in its frame: primitives, and meshes as triangle meshes.

    Parameters
    ----------
    model
        A compiled quadrotor model (:func:`quadmpc.sim.run.model.load_model`).

    Returns
    -------
    tuple of GeomShape

    Raises
    ------
    ValueError
        If the body is missing, has no geoms, or has a geom type Rerun has no primitive for
        here (mesh, plane, height field, SDF).
    """
    free = [j for j in range(model.njnt) if int(model.jnt_type[j]) == mujoco.mjtJoint.mjJNT_FREE]
    if not free:
        raise ValueError("model has no free-floating body (the vehicle)")
    body = int(model.jnt_bodyid[free[0]])
    vehicle_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or VEHICLE_BODY
    out = []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != body or _rgba(model, g)[3] <= 0:
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
        if int(model.geom_type[g]) == mujoco.mjtGeom.mjGEOM_MESH:
            out.append(_mesh_shape(model, g, name))
            continue
        kind = _GEOM_KINDS.get(int(model.geom_type[g]))
        if kind is None:
            raise ValueError(
                f"geom {name!r} of {vehicle_name!r} has type {int(model.geom_type[g])}; the "
                f"recorder draws {', '.join(_GEOM_KINDS.values())}"
            )
        out.append(
            GeomShape(
                name=name,
                kind=kind,
                size=np.array(model.geom_size[g], dtype=float),
                pos=np.array(model.geom_pos[g], dtype=float),
                quat_xyzw=wxyz_to_xyzw(model.geom_quat[g]),
                rgba=_rgba(model, g),
            )
        )
    if not out:
        raise ValueError(f"body {vehicle_name!r} has no visible geoms")
    return tuple(out)


def _rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """A geom's colour: its material's when it has one (as MuJoCo renders it), else its own."""
    mat = int(model.geom_matid[g])
    return np.array(model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g], dtype=float)


def _mesh_shape(model: mujoco.MjModel, g: int, name: str) -> GeomShape:
    """A mesh geom as a :class:`GeomShape` with its triangles in the body frame."""
    mesh = int(model.geom_dataid[g])
    va, vn = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
    fa, fn = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, model.geom_quat[g])
    verts = np.asarray(model.mesh_vert[va : va + vn], dtype=float) @ R.reshape(3, 3).T
    return GeomShape(
        name=name,
        kind="mesh",
        size=np.array(model.geom_size[g], dtype=float),
        pos=np.array(model.geom_pos[g], dtype=float),
        quat_xyzw=wxyz_to_xyzw(model.geom_quat[g]),
        rgba=_rgba(model, g),
        vertices=verts + model.geom_pos[g],
        faces=np.array(model.mesh_face[fa : fa + fn], dtype=np.uint32),
    )


def _rotate(q_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate the 3-vector v by the unit quaternion q (x, y, z, w)."""
    u, w = q_xyzw[:3], q_xyzw[3]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def geom_archetype(g: GeomShape) -> Any:
    """The Rerun archetype drawing one geom in the body frame (its parent entity's frame).

    MuJoCo capsules and cylinders lie along the geom's z axis, centred on ``pos``. Rerun's
    cylinders are centred too; Rerun's capsules start at their translation and extend along
    +z, so the translation is moved back by half the length along the geom's axis.
    """
    color = [g.rgba]
    q = [g.quat_xyzw]
    if g.kind == "mesh":
        return rr.Mesh3D(
            vertex_positions=g.vertices, triangle_indices=g.faces, albedo_factor=g.rgba
        )
    if g.kind == "box":
        return rr.Boxes3D(
            half_sizes=[g.size], centers=[g.pos], quaternions=q, colors=color, fill_mode="solid"
        )
    if g.kind in ("sphere", "ellipsoid"):
        half = [g.size[0]] * 3 if g.kind == "sphere" else g.size
        return rr.Ellipsoids3D(
            half_sizes=[half], centers=[g.pos], quaternions=q, colors=color, fill_mode="solid"
        )
    radius, half_length = float(g.size[0]), float(g.size[1])
    if g.kind == "cylinder":
        return rr.Cylinders3D(
            lengths=[2 * half_length],
            radii=[radius],
            centers=[g.pos],
            quaternions=q,
            colors=color,
            fill_mode="solid",
        )
    start = g.pos - _rotate(g.quat_xyzw, np.array([0.0, 0.0, half_length]))
    return rr.Capsules3D(
        lengths=[2 * half_length],
        radii=[radius],
        translations=[start],
        quaternions=q,
        colors=color,
        fill_mode="solid",
    )


def entity_paths(model: mujoco.MjModel | None = None) -> dict[str, str]:
    """Every entity path a recording holds -> its rate: :data:`ENTITY_PATHS` plus the geoms.

    Parameters
    ----------
    model
        Compiled model whose vehicle geoms are drawn; None loads the shipped scene.
    """
    out = dict(ENTITY_PATHS)
    for g in _scene_of(model)[0]:
        out[f"world/vehicle/{g.name}"] = "static"
    return out


# ----------------------------------------------------------------------------- blueprint
def scene_eye(reference: np.ndarray) -> rrb.EyeControls3D:
    """A camera that frames the whole reference path: from the south-west, above, looking at the
    centre of its bounding box, far enough for the bounding sphere to fit (Rerun's 3D views
    open with a vertical field of view of about 60 deg).

    Parameters
    ----------
    reference
        Reference positions r_d [m], world frame, shape (K, 3).
    """
    ref = np.asarray(reference, dtype=float).reshape(-1, 3)
    lo, hi = ref.min(axis=0), ref.max(axis=0)
    centre = (lo + hi) / 2.0
    radius = max(float(np.linalg.norm(hi - lo)) / 2.0, 1.0)
    direction = np.array([-1.0, -1.6, 0.9])
    direction /= np.linalg.norm(direction)
    return rrb.EyeControls3D(
        position=centre + 2.4 * radius * direction,
        look_target=centre,
        eye_up=[0.0, 0.0, 1.0],
    )


def default_blueprint(reference: np.ndarray | None = None) -> rrb.Blueprint:
    """The default layout: the 3D scene (left, 1/2 of the width) beside stacked time series.

    Right column, top to bottom: position with the reference [m]; the position error
    p - r_d per axis and its norm [m]; tilt commanded / real / phi_max [deg]; thrust
    magnitude commanded / real / limits [N]; the four rotor thrusts [N]; QP solve time [us]
    next to QP iterations. Legends sit in the right-hand corners, clear of the start of the
    run. The 3D view shows ``world/trajectory`` from the start up to the time cursor (the
    flown path grows) and everything else at the cursor; with ``reference`` its camera frames
    the whole path (:func:`scene_eye`). The time panel follows the newest data, so a file
    opens at the end of the run with the whole flown path drawn.
    """
    trail = rrb.VisibleTimeRanges(
        rrb.VisibleTimeRange(
            TIMELINE,
            start=rrb.TimeRangeBoundary.infinite(),
            end=rrb.TimeRangeBoundary.cursor_relative(),
        )
    )
    scene = rrb.Spatial3DView(
        name="scene: flown path (orange), reference (pale blue), MPC prediction (magenta)",
        origin="world",
        overrides={"world/trajectory": trail},
        eye_controls=scene_eye(reference) if reference is not None else None,
    )
    right_bottom = rrb.PlotLegend(corner=rrb.Corner2D.RightBottom)
    right_top = rrb.PlotLegend(corner=rrb.Corner2D.RightTop)
    plots = rrb.Vertical(
        rrb.TimeSeriesView(
            name="position [m]",
            origin="plots",
            contents=["plots/position/**", "plots/reference/**"],
            plot_legend=right_bottom,
        ),
        rrb.TimeSeriesView(
            name="position error p - r_d [m]", origin="plots/error", plot_legend=right_top
        ),
        rrb.TimeSeriesView(name="tilt [deg]", origin="plots/tilt", plot_legend=right_bottom),
        rrb.TimeSeriesView(name="thrust [N]", origin="plots/thrust", plot_legend=right_bottom),
        rrb.TimeSeriesView(
            name="rotor thrusts [N]", origin="plots/rotors", plot_legend=right_bottom
        ),
        rrb.Horizontal(
            rrb.TimeSeriesView(
                name="QP solve [us]", origin="plots/qp/solve_us", plot_legend=right_top
            ),
            rrb.TimeSeriesView(
                name="QP iterations", origin="plots/qp/iterations", plot_legend=right_top
            ),
        ),
        row_shares=[4, 3, 2, 2, 2, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(scene, plots, column_shares=[1, 1]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="following"),
    )


# ----------------------------------------------------------------------------- senders
def _ns(t: np.ndarray | Iterable[float]) -> np.ndarray:
    """Seconds -> rounded nanoseconds (Rerun truncates float seconds: 0.15 s -> 149999999 ns)."""
    return np.rint(np.asarray(t, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


_STRIP_TYPE: Final = LineStrip3DBatch([]).as_arrow_array().type


def _strips(segments: list[np.ndarray]) -> pa.Array:
    """Line strips of different lengths as one Arrow array (Rerun converts them one by one)."""
    lengths = np.fromiter((len(s) for s in segments), dtype=np.int32, count=len(segments))
    offsets = np.zeros(len(segments) + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    points = np.concatenate(segments) if segments else np.zeros((0, 3))
    inner = Vec3DBatch(points).as_arrow_array()
    return pa.ListArray.from_arrays(pa.array(offsets), inner, type=_STRIP_TYPE)


@contextlib.contextmanager
def _strict() -> Iterator[None]:
    """Rerun's strict mode for a block: bad data raise instead of being dropped with a warning.

    Rerun has no per-stream strict mode; ``strict=True`` on ``send_columns``/``log`` covers the
    call itself but not building the archetype before it, so the process-wide flag is set here
    and restored on exit.
    """
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    try:
        yield
    finally:
        rr.set_strict_mode(before)


def _index(t_ns: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(TIMELINE, duration=t_ns)]


def _scalars(rec: rr.RecordingStream, path: str, idx: list[rr.TimeColumn], v: Any) -> None:
    rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=v), strict=True)


def _send_static(rec: rr.RecordingStream, geoms: tuple[GeomShape, ...]) -> None:
    """Frame convention, vehicle geoms and series styles (everything that needs no run)."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, strict=True)
    for g in geoms:
        rec.log(f"world/vehicle/{g.name}", geom_archetype(g), static=True, strict=True)
    for path, (name, color) in _SERIES.items():
        rec.log(path, rr.SeriesLines(names=[name], colors=[color]), static=True, strict=True)
    # colours and widths of the temporal 3D entities, static (their geometry is temporal)
    styles = {
        "world/trajectory": rr.LineStrips3D.from_fields(colors=[TRAJECTORY_COLOR], radii=[0.025]),
        "world/prediction": rr.LineStrips3D.from_fields(colors=[PREDICTION_COLOR], radii=[0.015]),
        "world/target": rr.Points3D.from_fields(colors=[TARGET_COLOR], radii=[0.06]),
    }
    for path, style in styles.items():
        rec.log(path, style, static=True, strict=True)


def _send_scene(
    rec: rr.RecordingStream, reference: np.ndarray, start: np.ndarray, floor_z: float
) -> None:
    """The static reference path and the ground grid under it."""
    rec.log(
        "world/reference",
        rr.LineStrips3D([reference], colors=[REFERENCE_COLOR], radii=[0.006]),
        static=True,
        strict=True,
    )
    rec.log(
        "world/reference/marks",
        rr.Points3D(reference[::REFERENCE_MARK_EVERY], colors=[REFERENCE_COLOR], radii=[0.045]),
        static=True,
        strict=True,
    )
    xy = np.vstack([reference[:, :2], start[None, :2]])
    lo = np.floor(xy.min(axis=0) - _GROUND_MARGIN_M)
    hi = np.ceil(xy.max(axis=0) + _GROUND_MARGIN_M)
    xs, ys = np.arange(lo[0], hi[0] + 0.5), np.arange(lo[1], hi[1] + 0.5)
    lines = [[[x, lo[1], floor_z], [x, hi[1], floor_z]] for x in xs]
    lines += [[[lo[0], y, floor_z], [hi[0], y, floor_z]] for y in ys]
    rec.log(
        "world/ground",
        rr.LineStrips3D(lines, colors=[_GROUND_COLOR], radii=[0.005]),
        static=True,
        strict=True,
    )


def _send_limits(
    rec: rr.RecordingStream, t_ns: np.ndarray, limits: tuple[float, float, float]
) -> None:
    """``plots/tilt/limit`` [deg], ``plots/thrust/f_min`` and ``f_max`` [N] at the MPC rows."""
    idx = _index(t_ns)
    for path, value in zip(
        ("plots/tilt/limit", "plots/thrust/f_min", "plots/thrust/f_max"), limits, strict=True
    ):
        _scalars(rec, path, idx, np.full(t_ns.size, value))


def _send_mpc(
    rec: rr.RecordingStream,
    t_ns: np.ndarray,
    pos: np.ndarray,
    r_d: np.ndarray,
    f_cmd: np.ndarray,
    y_pred: np.ndarray,
    qp_iter: np.ndarray,
    qp_time: np.ndarray,
) -> None:
    """Every MPC-rate entity but the limits and the trajectory, one ``send_columns`` each.

    ``pos`` (k, 3) is the vehicle position at those rows (origin of the thrust arrows, and p of
    the position error p - r_d).
    """
    idx = _index(t_ns)
    err = np.asarray(pos, dtype=float) - r_d
    for i, a in enumerate(_AXES):
        _scalars(rec, f"plots/reference/{a}", idx, r_d[:, i])
        _scalars(rec, f"plots/error/{a}", idx, err[:, i])
    _scalars(rec, "plots/error/norm", idx, np.linalg.norm(err, axis=1))
    rec.send_columns(
        "world/target",
        indexes=idx,
        columns=rr.Points3D.columns(positions=r_d),
        strict=True,
    )
    rec.send_columns(
        "world/prediction",
        indexes=idx,
        columns=rr.LineStrips3D.columns(strips=np.asarray(y_pred, dtype=float)),
        strict=True,
    )
    rec.send_columns(
        "world/thrust_cmd",
        indexes=idx,
        columns=rr.Arrows3D.columns(origins=pos, vectors=f_cmd * THRUST_ARROW_SCALE),
        strict=True,
    )
    _scalars(rec, "plots/thrust/cmd", idx, np.linalg.norm(f_cmd, axis=1))
    _scalars(rec, "plots/tilt/cmd", idx, tilt_deg(f_cmd))
    _scalars(rec, "plots/qp/solve_us", idx, np.asarray(qp_time, dtype=float) * 1e6)
    _scalars(rec, "plots/qp/iterations", idx, np.asarray(qp_iter, dtype=float))


def _send_pose(
    rec: rr.RecordingStream, t_ns: np.ndarray, pos: np.ndarray, quat: np.ndarray
) -> None:
    """``world/vehicle`` (translation + xyzw quaternion) and ``plots/position/*``."""
    idx = _index(t_ns)
    rec.send_columns(
        "world/vehicle",
        indexes=idx,
        columns=rr.Transform3D.columns(translation=pos, quaternion=wxyz_to_xyzw(quat)),
        strict=True,
    )
    for i, a in enumerate(_AXES):
        _scalars(rec, f"plots/position/{a}", idx, pos[:, i])


def _send_forces(
    rec: rr.RecordingStream,
    t_ns: np.ndarray,
    pos: np.ndarray,
    rotor: np.ndarray,
    f_act: np.ndarray,
) -> None:
    """The physics-rate force entities: real thrust arrow, tilt and magnitude; rotor thrusts."""
    idx = _index(t_ns)
    rec.send_columns(
        "world/thrust_act",
        indexes=idx,
        columns=rr.Arrows3D.columns(origins=pos, vectors=f_act * THRUST_ARROW_SCALE),
        strict=True,
    )
    _scalars(rec, "plots/tilt/act", idx, tilt_deg(f_act))
    _scalars(rec, "plots/thrust/act", idx, np.linalg.norm(f_act, axis=1))
    for i in range(rotor.shape[1]):  # n rotors: plots/rotors/1..n
        _scalars(rec, f"plots/rotors/{i + 1}", idx, rotor[:, i])


def _send_trajectory(rec: rr.RecordingStream, t_ns: np.ndarray, segments: list[np.ndarray]) -> None:
    rec.send_columns(
        "world/trajectory",
        indexes=_index(t_ns),
        columns=rr.LineStrips3D.columns(strips=_strips(segments)),
        strict=True,
    )


def _steps_per_mpc(result: RunResult) -> int:
    spm, rest = divmod(result.t_phys.size, result.t.size)
    if rest or spm < 1:
        raise ValueError(
            f"run has {result.t_phys.size} physics rows for {result.t.size} MPC rows; expected a "
            "whole number of physics steps per MPC step"
        )
    return spm


def _trajectory_rows(result: RunResult, ks: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Physics-rate trajectory rows for MPC indices ``ks`` (1..K, K meaning the final row)."""
    spm, n = _steps_per_mpc(result), result.t_phys.size
    ends = np.minimum(np.asarray(ks, dtype=int) * spm, n - 1)
    segments = [result.pos[(k - 1) * spm : e + 1] for k, e in zip(ks, ends, strict=True)]
    return _ns(result.t_phys[ends]), segments


def _limits(cfg: Any) -> tuple[float, float, float]:
    return (math.degrees(cfg.phi_max), float(cfg.f_min), float(cfg.f_max))


def _floor_z(model: mujoco.MjModel) -> float:
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM)
    return float(model.geom_pos[g, 2]) if g >= 0 else 0.0


_Scene = tuple[tuple[GeomShape, ...], float]


@functools.lru_cache(maxsize=8)
def _shipped_scene(vehicle: str | None = None) -> _Scene:
    """Vehicle geoms and floor height of a vehicle's scene (compiled once, ~30 ms): the
    shipped ``scene.xml`` for None, else the vehicle named (``[vehicle] model``)."""
    model = load_model(scene=True, model=vehicle)
    return vehicle_geoms(model), _floor_z(model)


def _scene_of(model: mujoco.MjModel | str | None) -> _Scene:
    if model is None or isinstance(model, str):
        return _shipped_scene(model)
    return vehicle_geoms(model), _floor_z(model)


def _vehicle_of(scenario: Any) -> str | None:
    """The ``[vehicle] model`` of a scenario (None: the default quadrotor)."""
    return getattr(getattr(getattr(scenario, "conditions", None), "vehicle", None), "model", None)


def _send_result(rec: rr.RecordingStream, result: RunResult, scene: _Scene) -> None:
    """A whole finished run: static parts, then every series in bulk."""
    geoms, floor_z = scene
    _send_static(rec, geoms)
    _send_scene(rec, result.r_d, result.pos[0], floor_z)
    spm = _steps_per_mpc(result)
    t_ns = _ns(result.t)
    _send_mpc(
        rec,
        t_ns,
        result.pos[::spm],
        result.r_d,
        result.f_cmd,
        result.y_pred,
        result.qp_iter,
        result.qp_time,
    )
    _send_limits(rec, t_ns, _limits(result.mpc_config))
    tp_ns = _ns(result.t_phys)
    _send_pose(rec, tp_ns, result.pos, result.quat)
    _send_forces(rec, tp_ns, result.pos, result.rotor, result.f_act)
    _send_trajectory(rec, *_trajectory_rows(result, np.arange(1, result.t.size + 1)))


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
        rec.save(tmp, default_blueprint=default_blueprint(result.r_d))
        rec.send_recording_name(result.name)
        with _strict():
            _send_result(rec, result, scene)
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
