"""One MuJoCo model for a world (:class:`~quadmpc.sim.sky.world.World`).

Each vehicle's own MJCF (the single source of truth, resolved by
:func:`~quadmpc.sim.run.vehicle_files.vehicle_files` as every run resolves it) is parsed into a
:class:`mujoco.MjSpec`, given the run's physics step and rotor lag exactly as
:func:`~quadmpc.sim.run.model.load_model` gives them, and attached to one world spec under the
prefix ``<name>/``. Its geoms are made to collide (``contype = conaffinity = 1``) with the
obstacles, the ground and the other vehicles, never with another body of the same vehicle
(MuJoCo never collides geoms of one body; an ``<exclude>`` per pair of the vehicle's bodies
covers vehicles of several bodies). Each obstacle and gate bar is a geom named after it, the
ground a plane named ``ground`` at z = 0. Each vehicle is attached at its start (the model's
``qpos0``). The world takes the first vehicle's step and integrator.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import mujoco

from quadmpc.errors import ConfigError
from quadmpc.sim.run.model import _free_body
from quadmpc.sim.sky.vehicle import _in_subtree, bounding_radius, vehicle_spec
from quadmpc.sim.sky.world import GROUND, Obstacle, SkyVehicle, World

__all__ = ["SkyModel", "bounding_radius", "build", "vehicle_spec"]

_GEOM = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
}
_OBSTACLE_RGBA = (0.55, 0.5, 0.45, 1.0)
_GATE_RGBA = (0.95, 0.55, 0.1, 1.0)


@dataclass(frozen=True, eq=False)
class SkyModel:
    """The compiled world and where each thing is in it.

    Attributes
    ----------
    model : mujoco.MjModel
    names : tuple of str
        The vehicles' names (their prefixes without the ``/``).
    bodies : tuple of int
        Each vehicle's free body id.
    vehicle_geoms : tuple of tuple of int
        Each vehicle's geoms.
    geom_owner : dict
        geom id -> the name of what it belongs to: a vehicle's name, an obstacle's (a gate
        bar's ``gate.top``), or ``"ground"``.
    geom_vehicle : dict
        geom id -> vehicle index, for the vehicles' geoms.
    obstacle_geoms : tuple of int
        The geoms of the obstacles, the gate bars and the ground (clearance is taken to these).
    """

    model: mujoco.MjModel
    names: tuple[str, ...]
    bodies: tuple[int, ...]
    vehicle_geoms: tuple[tuple[int, ...], ...]
    geom_owner: dict[int, str]
    geom_vehicle: dict[int, int]
    obstacle_geoms: tuple[int, ...]


def _quat_yaw(yaw_deg: float) -> list[float]:
    h = math.radians(yaw_deg) / 2.0
    return [math.cos(h), 0.0, 0.0, math.sin(h)]


def _add_obstacle(body: Any, o: Obstacle, rgba: tuple[float, ...]) -> None:
    body.add_geom(
        name=o.name,
        type=_GEOM[o.kind],
        size=list(o.size) + [0.0] * (3 - len(o.size)),
        pos=list(o.position),
        quat=_quat_yaw(o.yaw_deg),
        contype=1,
        conaffinity=1,
        rgba=list(rgba),
    )


def build(
    world: World,
    vehicles: tuple[SkyVehicle, ...],
    timestep: float | None = None,
    rotor_lag_tau: float | None = None,
) -> SkyModel:
    """The world's one MuJoCo model (the module's description) for ``vehicles`` (the world's,
    or the scenario's own one) at the physics step ``timestep`` (None: the first vehicle's)."""
    top = mujoco.MjSpec()
    top.modelname = "sky"
    top.compiler.degree = False
    first = None
    gate_parts = {p.name for g in world.gates for p in g.parts()}
    for o in world.parts():
        _add_obstacle(top.worldbody, o, _GATE_RGBA if o.name in gate_parts else _OBSTACLE_RGBA)
    if world.ground:
        top.worldbody.add_geom(
            name=GROUND,
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.0, 0.0, 1.0],
            contype=1,
            conaffinity=1,
            rgba=[0.3, 0.35, 0.3, 1.0],
        )
    for v in vehicles:
        spec = vehicle_spec(v.model, timestep, rotor_lag_tau)
        if first is None:
            first = spec
            top.option.timestep = spec.option.timestep
            top.option.integrator = spec.option.integrator
            top.option.gravity = spec.option.gravity
        body = _free_body(spec)
        for g in _subtree_geoms(body):
            g.contype, g.conaffinity = 1, 1
        bodies = [body, *_subtree_bodies(body)]
        frame = top.worldbody.add_frame(pos=list(v.start))  # qpos0: the start
        top.attach(spec, prefix=f"{v.name}/", frame=frame)
        for a, b in itertools.combinations(bodies, 2):
            top.add_exclude(bodyname1=f"{v.name}/{a.name}", bodyname2=f"{v.name}/{b.name}")
    top.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    try:
        m = top.compile()
    except ValueError as exc:
        raise ConfigError(
            f"world: MuJoCo cannot compile it: {' '.join(str(exc).split())}"
        ) from None
    return _index(m, world, vehicles)


def _subtree_geoms(body: Any) -> list[Any]:
    out = list(body.geoms)
    for b in body.bodies:
        out += _subtree_geoms(b)
    return out


def _subtree_bodies(body: Any) -> list[Any]:
    out = []
    for b in body.bodies:
        out += [b, *_subtree_bodies(b)]
    return out


def _index(m: mujoco.MjModel, world: World, vehicles: tuple[SkyVehicle, ...]) -> SkyModel:
    names = tuple(v.name for v in vehicles)
    roots = []
    for v in vehicles:
        root = None
        for j in range(m.njnt):
            jn = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or ""
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE and jn.startswith(f"{v.name}/"):
                root = int(m.jnt_bodyid[j])
                break
        if root is None:
            raise ConfigError(f"vehicle {v.name!r}: no free joint after attaching its MJCF")
        roots.append(root)
    owner: dict[int, str] = {}
    gv: dict[int, int] = {}
    vgeoms: list[list[int]] = [[] for _ in vehicles]
    obstacles = []
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        for i, root in enumerate(roots):
            if _in_subtree(m, b, root):
                owner[g], gv[g] = names[i], i
                vgeoms[i].append(g)
                break
        else:
            owner[g] = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            obstacles.append(g)
    return SkyModel(
        model=m,
        names=names,
        bodies=tuple(roots),
        vehicle_geoms=tuple(tuple(x) for x in vgeoms),
        geom_owner=owner,
        geom_vehicle=gv,
        obstacle_geoms=tuple(obstacles),
    )
