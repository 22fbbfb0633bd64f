"""The vehicle and the scene a recording draws: the vehicle's geoms as compiled from the MJCF,
their Rerun archetypes, and the floor height (the shipped scene's read once per vehicle)."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Final

import mujoco
import numpy as np
import rerun as rr

from quadmpc.sim.output.recorder.entities import ENTITY_PATHS, FLOOR_GEOM
from quadmpc.sim.run.model import VEHICLE_BODY, load_model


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
