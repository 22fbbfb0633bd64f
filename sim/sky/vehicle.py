"""A vehicle of the shared sky on its own: its MJCF as a spec with the run's step and rotor lag
(:func:`vehicle_spec`) and the ball that holds its geoms (:func:`bounding_radius`), which the
world's checks (:mod:`quadmpc.sim.sky.world`) and the world's model
(:mod:`quadmpc.sim.sky.mjcf`) both use."""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.sim.run.model import (
    CONTRACT_TIMESTEP,
    _add_rotor_lag,
    _check_rotor_lag_tau,
    _compile,
    _spec,
)
from quadmpc.sim.run.vehicle_files import DEFAULT_VEHICLE, vehicle_files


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
