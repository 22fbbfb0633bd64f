"""The shared sky in a recording (issue 28): the obstacles and gates, every other vehicle, each
vehicle's MPC horizon, the contact that ended a run.

Vehicle 0 is the run's own vehicle, recorded as every run is (``world/vehicle``,
``world/trajectory``, ``world/prediction``, the plots); this module adds, when the run's
:class:`~quadmpc.sim.run.result.RunResult` has a ``sky``:

=====================================  =========  ===============================================
Entity path                            Rate       Content
=====================================  =========  ===============================================
``world/obstacles/<name>``             static     each obstacle as its shape (box, cylinder,
                                                  sphere) in the world frame; a gate's four bars
                                                  as ``<gate>/left``, ``right``, ``top``,
                                                  ``bottom``
``world/sky/<vehicle>/body``           physics    Transform3D of vehicle 1.. (the geoms of its
                                                  MJCF under it, static)
``world/sky/<vehicle>/trajectory``     mpc        LineStrips3D: the path flown since the previous
                                                  MPC step (as ``world/trajectory``)
``world/sky/<vehicle>/prediction``     mpc        LineStrips3D: that vehicle's MPC prediction
``world/sky/<vehicle>/goal``           static     Points3D: where its reference ends
``world/sky/collision``                static     Points3D: the colliding vehicle's position at
                                                  the contact (only for status ``collision``)
=====================================  =========  ===============================================
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import rerun as rr

from quadmpc.sim.output.recorder.columns import _index, _ns, _strips
from quadmpc.sim.output.recorder.scene import GeomShape, _scene_of, geom_archetype, wxyz_to_xyzw

OBSTACLE_RGBA = (0.55, 0.55, 0.6, 0.85)
GATE_RGBA = (0.95, 0.55, 0.1, 0.9)
COLLISION_COLOR = (1.0, 0.0, 0.0)
_VEHICLE_COLORS = (
    (1.0, 0.55, 0.0),
    (0.2, 0.6, 1.0),
    (0.3, 0.8, 0.3),
    (0.9, 0.3, 0.6),
    (0.6, 0.4, 0.9),
    (0.9, 0.8, 0.2),
    (0.2, 0.8, 0.8),
    (0.8, 0.4, 0.3),
)


def vehicle_color(i: int) -> tuple[float, float, float]:
    """Vehicle ``i``'s colour in recordings and figures (vehicle 0: the flown path's orange)."""
    return _VEHICLE_COLORS[i % len(_VEHICLE_COLORS)]


def _yaw_quat_xyzw(yaw_deg: float) -> np.ndarray:
    h = math.radians(yaw_deg) / 2.0
    return np.array([0.0, 0.0, math.sin(h), math.cos(h)])


def obstacle_geom(ob: Any, name: str, rgba: tuple[float, ...]) -> GeomShape:
    """One obstacle (:class:`~quadmpc.sim.sky.world.Obstacle`) as a world-frame
    :class:`GeomShape`: a box's size its half-extents, a cylinder's (radius, half-height)
    along the world's z turned by its yaw, a sphere's its radius."""
    size = np.zeros(3)
    s = tuple(float(v) for v in ob.size)
    size[: len(s)] = s
    return GeomShape(
        name=name,
        kind=ob.kind,
        size=size,
        pos=np.array(ob.position, dtype=float),
        quat_xyzw=_yaw_quat_xyzw(ob.yaw_deg),
        rgba=np.array(rgba, dtype=float),
    )


def world_geoms(world: Any) -> tuple[GeomShape, ...]:
    """Every obstacle and every gate bar of a world, named by their entity path below
    ``world/obstacles``."""
    out = [
        obstacle_geom(ob, ob.name or f"obstacle-{i}", OBSTACLE_RGBA)
        for i, ob in enumerate(world.obstacles)
    ]
    for i, gate in enumerate(world.gates):
        gname = gate.name or f"gate-{i}"
        for j, part in enumerate(gate.parts()):
            pname = part.name.rsplit("/", 1)[-1] if part.name else f"bar-{j}"
            out.append(obstacle_geom(part, f"{gname}/{pname}", GATE_RGBA))
    return tuple(out)


def _segments(run: Any) -> tuple[np.ndarray, list[np.ndarray]]:
    """The flown path as one strip per MPC step (as ``world/trajectory``)."""
    k, n = run.t.size, run.t_phys.size
    ts = run.t[1] - run.t[0] if k > 1 else run.dt
    spm = max(round(ts / run.dt), 1)  # the last period may be partial (a contact ends it)
    ks = np.arange(1, k + 1)
    ends = np.minimum(ks * spm, n - 1)
    return run.t_phys[ends], [run.pos[(i - 1) * spm : e + 1] for i, e in zip(ks, ends, strict=True)]


def sky_trail_paths(sky: Any) -> list[str]:
    """The trajectory paths of vehicles 1.. (the blueprint shows them up to the time cursor)."""
    return [f"world/sky/{name}/trajectory" for name in sky.names[1:]]


def _models(sky: Any) -> dict[str, str | None]:
    """Each vehicle's MJCF model by name (None: the default quadrotor), for its geoms."""
    return {v.name: (v.model or None) for v in getattr(sky.world, "vehicles", ())}


def send_sky(rec: rr.RecordingStream, sky: Any) -> None:
    """Log the shared sky of a finished run: obstacles, other vehicles, horizons, the contact."""
    vehicles = _models(sky)
    for g in world_geoms(sky.world):
        rec.log(f"world/obstacles/{g.name}", geom_archetype(g), static=True, strict=True)
    for i, (name, run) in enumerate(zip(sky.names, sky.runs, strict=True)):
        color = vehicle_color(i)
        goal = np.asarray(sky.goals[i], dtype=float)[None, :]
        rec.log(
            f"world/sky/{name}/goal",
            rr.Points3D(goal, colors=[color], radii=[0.08]),
            static=True,
            strict=True,
        )
        if i == 0:  # the run's own vehicle: world/vehicle, world/trajectory, world/prediction
            continue
        for g in _scene_of(vehicles.get(name))[0]:
            rec.log(f"world/sky/{name}/body/{g.name}", geom_archetype(g), static=True, strict=True)
        rec.send_columns(
            f"world/sky/{name}/body",
            indexes=_index(_ns(run.t_phys)),
            columns=rr.Transform3D.columns(translation=run.pos, quaternion=wxyz_to_xyzw(run.quat)),
            strict=True,
        )
        rec.log(
            f"world/sky/{name}/trajectory",
            rr.LineStrips3D.from_fields(colors=[color], radii=[0.02]),
            static=True,
            strict=True,
        )
        t_seg, segs = _segments(run)
        if segs:
            rec.send_columns(
                f"world/sky/{name}/trajectory",
                indexes=_index(_ns(t_seg)),
                columns=rr.LineStrips3D.columns(strips=_strips(segs)),
                strict=True,
            )
        rec.log(
            f"world/sky/{name}/prediction",
            rr.LineStrips3D.from_fields(colors=[color], radii=[0.01]),
            static=True,
            strict=True,
        )
        ok = np.all(np.isfinite(run.y_pred.reshape(run.y_pred.shape[0], -1)), axis=1)
        if ok.any():
            rec.send_columns(
                f"world/sky/{name}/prediction",
                indexes=_index(_ns(run.t[ok])),
                columns=rr.LineStrips3D.columns(strips=np.asarray(run.y_pred[ok], dtype=float)),
                strict=True,
            )
    c = sky.collision
    if c is not None and c.vehicle in sky.names:
        run = sky.runs[sky.names.index(c.vehicle)]
        rec.log(
            "world/sky/collision",
            rr.Points3D(run.pos[-1:], colors=[COLLISION_COLOR], radii=[0.2]),
            static=True,
            strict=True,
        )
