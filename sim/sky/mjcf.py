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

import functools
import itertools
import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.sim.run.model import (
    CONTRACT_TIMESTEP,
    _add_rotor_lag,
    _check_rotor_lag_tau,
    _compile,
    _free_body,
    _spec,
)
from quadmpc.sim.run.vehicle_files import DEFAULT_VEHICLE, vehicle_files
from quadmpc.sim.sky.world import GROUND, Obstacle, SkyVehicle, World

_GEOM = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
}
_OBSTACLE_RGBA = (0.55, 0.5, 0.45, 1.0)
_GATE_RGBA = (0.95, 0.55, 0.1, 1.0)


def vehicle_spec(
    model: str | None, timestep: float | None = None, rotor_lag_tau: float | None = None
) -> mujoco.MjSpec:
    """A vehicle's MJCF as a spec (the vehicle alone, no scene), with the run's physics step
    (None: the file's; a user's file: the contract's 1 ms) and RK4 for a user's file, and the
    rotor lag ``rotor_lag_tau`` [s] when given: what :func:`~quadmpc.sim.run.model.load_model`
    compiles."""
    vxml = vehicle_files(model)[0]
    own = model in (None, DEFAULT_VEHICLE)
    spec = _spec(vxml)
    if timestep is not None:
        spec.option.timestep = float(timestep)
    elif not own:
        spec.option.timestep = CONTRACT_TIMESTEP
    if not own:
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    if rotor_lag_tau is not None:
        _add_rotor_lag(spec, _check_rotor_lag_tau(rotor_lag_tau, spec.option.timestep))
    return spec


@functools.lru_cache(maxsize=32)
def bounding_radius(model: str | None) -> float:
    """The radius [m] of the ball about the vehicle's body origin that holds all its geoms:
    max over the geoms of the free body's subtree of |geom centre - origin| + ``geom_rbound``
    (at the model's rest pose; about 0.354 m for the default quadrotor: rotor centres at
    0.227 m plus the rotor disc's bound 0.127 m)."""
    spec = vehicle_spec(model)
    m = _compile(spec, vehicle_files(model)[0])
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    root = _root_body(m)
    geoms = [g for g in range(m.ngeom) if _in_subtree(m, int(m.geom_bodyid[g]), root)]
    if not geoms:
        raise ConfigError(f"vehicle {model!r}: its free body has no geoms (nothing to collide)")
    origin = d.xpos[root]
    return float(max(np.linalg.norm(d.geom_xpos[g] - origin) + m.geom_rbound[g] for g in geoms))


def _root_body(m: mujoco.MjModel) -> int:
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            return int(m.jnt_bodyid[j])
    raise ConfigError("vehicle: the model has no free-floating body (a body with a freejoint)")


def _in_subtree(m: mujoco.MjModel, b: int, root: int) -> bool:
    while b > 0:
        if b == root:
            return True
        b = int(m.body_parentid[b])
    return False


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
