"""The quadrotor MJCF: where it lives, how to load it, and the vehicle parameters it defines.

The MJCF in ``models/quadrotor`` is the source of truth for the vehicle. Nothing here repeats a
number from it: :func:`vehicle_params` reads mass, inertia, rotor geometry, yaw coefficients and
thrust limits from the *compiled* model, and checks the assumptions the rest of the project makes
(principal axes aligned with the body frame, thrust along body +z, force = ctrl in newtons).

Frames: the body frame is x forward, y left, z up (the thrust direction, ``Z_B`` of the paper) with
its origin at the centre of mass. Rotor numbering follows PX4's "Quadrotor X" (see the README):
1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW.
"""

from __future__ import annotations

import copy
import functools
import importlib.resources
import math
import numbers
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Final

import mujoco
import numpy as np

from quadmpc.mpc.errors import ConfigError
from quadmpc.sim.conditions.vehicle import VehicleConfig

MODEL_DIR: Final[Path] = Path(str(importlib.resources.files("quadmpc.models"))) / "quadrotor"
"""Directory of the quadrotor MJCF (``models/quadrotor`` in the repository, installed as the
package data of ``quadmpc.models``)."""

VEHICLE_XML: Final[Path] = MODEL_DIR / "quadrotor.xml"
"""The vehicle alone (no floor, light or camera)."""

SCENE_XML: Final[Path] = MODEL_DIR / "scene.xml"
"""The vehicle plus a visual floor, a light and the ``track`` camera."""

# Names are the model's interface; the numbers behind them live only in the MJCF.
VEHICLE_BODY: Final[str] = "quadrotor"
ROOT_JOINT: Final[str] = "root"
ROTOR_ACTUATORS: Final[tuple[str, ...]] = ("thrust1", "thrust2", "thrust3", "thrust4")
ROTOR_FORCE_SENSORS: Final[tuple[str, ...]] = (
    "thrust1_force",
    "thrust2_force",
    "thrust3_force",
    "thrust4_force",
)
IMU_SITE: Final[str] = "imu"
ROTOR_DRAG: Final[str] = "rotor_drag"
GYRO_SENSOR: Final[str] = "imu_gyro"
ACCEL_SENSOR: Final[str] = "imu_accel"
QUAT_SENSOR: Final[str] = "imu_quat"
HOVER_KEY: Final[str] = "hover"
TRACK_CAMERA: Final[str] = "track"

_ATOL: Final[float] = 1e-9
# Note: in mujoco 4.0.1 `enum == numpy.int32` is False even when the values match (the reverse
# order is True), so integer fields of the model are converted with int() before comparing.


def load_model(
    rotor_lag_tau: float | None = None,
    scene: bool = True,
    timestep: float | None = None,
    vehicle: VehicleConfig | None = None,
) -> mujoco.MjModel:
    """Compile the quadrotor model, optionally with a first-order lag on the four rotors.

    Parameters
    ----------
    rotor_lag_tau
        Rotor time constant [s], or ``None`` (default) for no lag: each rotor's thrust then equals
        its (clamped) ``ctrl`` at once, as in the paper. With a value, each rotor becomes
        ``thrust_dot = (ctrl - thrust) / tau`` through MuJoCo actuator dynamics on the same site
        and gear (edited with :class:`mujoco.MjSpec` before compiling). Must be finite and at
        least one physics timestep (1 ms in the shipped model, or ``timestep``).
    scene
        ``True`` (default) loads ``scene.xml`` (floor, light, ``track`` camera); ``False`` loads
        the vehicle alone (``quadrotor.xml``). The physics is the same.
    timestep
        Physics step [s] to compile with instead of the MJCF's (1 ms); None keeps the MJCF's.
    vehicle
        How the simulated vehicle differs from the MJCF (:class:`VehicleConfig`: mass, inertia,
        centre of mass, rotor strength), applied to the spec before compiling; None or the
        default: the MJCF as it is. The file is never edited.

    Returns
    -------
    mujoco.MjModel
        The compiled model.

    Raises
    ------
    ConfigError
        If ``rotor_lag_tau`` is not ``None`` and not a finite number >= the physics timestep.

    Notes
    -----
    The dynamics type depends on the integrator. Under RK4 (the shipped model) the lag uses
    ``dyntype="filter"``: RK4 integrates the linear filter ODE to about 1e-9. ``filterexact`` is
    exact only under Euler/implicit; combined with RK4 in MuJoCo 4.0.1 it behaves like a time
    constant of about ``tau + timestep/2`` (measured: 3.7e-3 of the step size off at t = tau for
    tau = 50 ms). Under the other integrators ``filterexact`` is used. The ``hover`` keyframe
    gets the matching activation (thrust = its ctrl), so a reset to it starts in equilibrium.
    """
    # A study or a sweep compiles the same model again and again (about 20 ms each time); the
    # compiled model is cached per set of arguments and every caller gets its own copy.
    args = (rotor_lag_tau, scene, timestep, vehicle)
    try:
        hash(args)
    except TypeError:  # a bad (unhashable) value: validated, and refused, uncached
        return _compiled.__wrapped__(*args)
    return copy.copy(_compiled(*args))


@functools.lru_cache(maxsize=16)
def _compiled(
    rotor_lag_tau: float | None,
    scene: bool,
    timestep: float | None,
    vehicle: VehicleConfig | None,
) -> mujoco.MjModel:
    """:func:`load_model`'s work, once per set of arguments (never hand out this instance)."""
    path = SCENE_XML if scene else VEHICLE_XML
    spec = mujoco.MjSpec.from_file(str(path))
    if timestep is not None:
        if (
            isinstance(timestep, bool)
            or not isinstance(timestep, numbers.Real)
            or not (math.isfinite(timestep) and timestep > 0)
        ):
            raise ConfigError(f"physics timestep must be a finite time > 0 s, got {timestep!r}")
        spec.option.timestep = float(timestep)  # before the lag check: tau >= this step
    if rotor_lag_tau is not None:
        tau = _check_rotor_lag_tau(rotor_lag_tau, spec.option.timestep)
        _add_rotor_lag(spec, tau)
    if vehicle is not None and vehicle.enabled:
        _apply_vehicle(spec, vehicle)
    return spec.compile()


def _apply_vehicle(spec: mujoco.MjSpec, v: VehicleConfig) -> None:
    """The real vehicle: the body's mass, inertia and centre of mass, each rotor's strength."""
    body = spec.body(VEHICLE_BODY)
    if body is None:
        raise ConfigError(f"model: body {VEHICLE_BODY!r} not found")
    if v.mass_kg is not None:
        body.mass = v.mass_kg
    body.inertia = [float(i) * s for i, s in zip(body.inertia, v.inertia_scale, strict=True)]
    body.ipos = list(v.com_offset_m)  # the MJCF's centre of mass is the body origin
    for name, scale in zip(ROTOR_ACTUATORS, v.rotor_thrust_scale, strict=True):
        actuator = spec.actuator(name)
        actuator.gear = [float(g) * scale for g in actuator.gear]  # thrust and yaw torque


ROTOR_LAG_MAX = 1.0
"""Longest rotor time constant [s] accepted: real motors and ESCs are 10-100 ms; at 1 s a
multirotor cannot be flown at all (a lag of 0.3 s already makes the cascade diverge), so
anything longer is a typo rather than an experiment."""


def nominal_params(
    rotor_lag_tau: float | None = None, timestep: float | None = None
) -> VehicleParams:
    """``vehicle_params(load_model(rotor_lag_tau, timestep=timestep))`` without compiling a model
    per time constant: the MJCF's parameters at ``timestep`` (compiled once per step and kept),
    with ``rotor_lag_tau`` checked as :func:`load_model` checks it and set in the result.

    The rotor lag changes only the actuators' dynamics, not what :class:`VehicleParams` reads
    (mass, inertia, geometry, limits); a study whose runs each draw their own lag validates
    them all on one compiled model (issue 9). Raises ConfigError as :func:`load_model` does.
    """
    try:
        vp = _nominal(timestep)
    except TypeError:  # an unhashable timestep: load_model refuses it with its own message
        vp = vehicle_params(load_model(timestep=timestep))
    if rotor_lag_tau is None:
        return vp
    return replace(vp, rotor_lag_tau=_check_rotor_lag_tau(rotor_lag_tau, vp.timestep))


@functools.lru_cache(maxsize=16)
def _nominal(timestep: float | None) -> VehicleParams:
    return vehicle_params(load_model(timestep=timestep))


def _check_rotor_lag_tau(rotor_lag_tau: object, timestep: float) -> float:
    """Return ``rotor_lag_tau`` as a float, or raise ConfigError naming the allowed range."""
    allowed = (
        f"rotor_lag_tau must be None (no rotor lag) or a time constant in "
        f"[{timestep:g}, {ROTOR_LAG_MAX:g}] s (the physics timestep to {ROTOR_LAG_MAX:g} s)"
    )
    if isinstance(rotor_lag_tau, bool) or not isinstance(rotor_lag_tau, numbers.Real):
        raise ConfigError(f"{allowed}; got {rotor_lag_tau!r}")
    tau = float(rotor_lag_tau)
    if not math.isfinite(tau) or not timestep <= tau <= ROTOR_LAG_MAX:
        raise ConfigError(f"{allowed}; got {rotor_lag_tau!r}")
    return tau


def _add_rotor_lag(spec: mujoco.MjSpec, tau: float) -> None:
    """Give the rotor actuators in ``spec`` first-order dynamics with time constant ``tau``."""
    if spec.option.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        dyntype = mujoco.mjtDyn.mjDYN_FILTER
    else:
        dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
    for name in ROTOR_ACTUATORS:
        actuator = spec.actuator(name)
        if actuator is None:
            raise ConfigError(f"model: rotor actuator {name!r} not found")
        actuator.dyntype = dyntype
        actuator.dynprm[0] = tau

    # Keyframes store one activation per stateful actuator, in actuator order. Start every key
    # with each lagged rotor already at its commanded thrust (hover stays an equilibrium).
    actuators = list(spec.actuators)
    stateful = [i for i, a in enumerate(actuators) if a.dyntype != mujoco.mjtDyn.mjDYN_NONE]
    for key in spec.keys:
        ctrl = list(key.ctrl)
        if len(ctrl) == len(actuators):
            key.act = [ctrl[i] for i in stateful]


@dataclass(frozen=True, eq=False)
class VehicleParams:
    """Vehicle parameters read from a compiled model by :func:`vehicle_params`.

    Arrays are read-only copies. ``eq=False``: instances compare (and hash) by identity.

    Attributes
    ----------
    mass
        Total mass of the vehicle subtree [kg] (``body_subtreemass``).
    inertia
        Principal moments of inertia about the centre of mass, body axes [kg m^2], shape (3,).
    gravity
        Magnitude of ``model.opt.gravity`` [m/s^2].
    rotor_pos
        Thrust points relative to the centre of mass, body frame [m], shape (4, 3). Only x and y
        enter the torques (the thrust is along body z).
    yaw_coeff
        Signed yaw-torque coefficients k_i [m], shape (4,): rotor i adds ``k_i * thrust_i`` about
        body +z (negative for CCW rotors, seen from above).
    thrust_min, thrust_max
        Per-rotor thrust limits [N] (``actuator_ctrlrange``, equal for the four rotors).
    rotor_lag_tau
        Rotor time constant [s], or ``None`` when the thrust follows ``ctrl`` at once.
    timestep
        Physics timestep [s].
    body_id
        Id of the vehicle body.
    qpos_adr, dof_adr
        Address of the free joint in ``qpos`` (position 3, quaternion w x y z 4) and in ``qvel``
        (world-frame linear velocity 3, body-frame angular velocity 3).
    actuator_ids
        Ids of the four rotor actuators, in rotor order 1..4 (``ctrl`` = thrust [N]).
    imu_site_id
        Id of the ``imu`` site (at the centre of mass, axes = body axes).
    gyro_adr, accel_adr, quat_adr
        ``sensordata`` addresses of the IMU gyro (3, body frame [rad/s]), accelerometer (3,
        specific force in the body frame [m/s^2]) and orientation (4, w x y z, body to world).
    rotor_force_adr
        ``sensordata`` addresses of the four rotors' ``actuatorfrc`` sensors (thrust [N]).
    rotor_drag
        Linear rotor-drag coefficients (k_x, k_y, k_z) [N/(m/s)], body axes, from the MJCF's
        ``<numeric name="rotor_drag">`` (used only by runs with wind or aerodynamics).
    """

    mass: float
    inertia: np.ndarray
    gravity: float
    rotor_pos: np.ndarray
    yaw_coeff: np.ndarray
    thrust_min: float
    thrust_max: float
    rotor_lag_tau: float | None
    timestep: float
    body_id: int
    qpos_adr: int
    dof_adr: int
    actuator_ids: tuple[int, ...]
    imu_site_id: int
    gyro_adr: int
    accel_adr: int
    quat_adr: int
    rotor_force_adr: tuple[int, ...]
    rotor_drag: tuple[float, float, float]

    def __post_init__(self) -> None:
        n = len(self.actuator_ids)
        for name, shape in (("inertia", (3,)), ("rotor_pos", (n, 3)), ("yaw_coeff", (n,))):
            value = np.array(getattr(self, name), dtype=float)
            if value.shape != shape:
                raise ConfigError(
                    f"VehicleParams.{name} must have shape {shape}, got {value.shape}"
                )
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if len(self.rotor_force_adr) != n:
            raise ConfigError(f"VehicleParams.rotor_force_adr must have {n} entries")
        if not (self.mass > 0 and self.gravity > 0 and self.timestep > 0):
            raise ConfigError("VehicleParams.mass, gravity and timestep must be > 0")
        if not 0 <= self.thrust_min < self.thrust_max:
            raise ConfigError(
                "VehicleParams thrust limits must satisfy 0 <= thrust_min < thrust_max, "
                f"got ({self.thrust_min}, {self.thrust_max})"
            )

    @property
    def n_rotors(self) -> int:
        """Number of rotors (4)."""
        return len(self.actuator_ids)

    @property
    def rotor_xy(self) -> np.ndarray:
        """Rotor positions (x_i, y_i) relative to the centre of mass, body frame [m], (4, 2)."""
        return self.rotor_pos[:, :2]

    @property
    def hover_thrust_per_rotor(self) -> float:
        """Per-rotor thrust that balances gravity, m g / n [N]."""
        return self.mass * self.gravity / self.n_rotors

    @property
    def thrust_to_weight(self) -> float:
        """Maximum total thrust over weight, n t_max / (m g) [-]."""
        return self.n_rotors * self.thrust_max / (self.mass * self.gravity)

    def effectiveness_matrix(self) -> np.ndarray:
        """Map rotor thrusts to the body wrench: ``[f, tau_x, tau_y, tau_z] = E @ t``.

        ``f`` [N] is the total thrust along body +z and ``tau`` [N m] the torque about the centre
        of mass in body axes: ``tau_x = sum(y_i t_i)``, ``tau_y = -sum(x_i t_i)``,
        ``tau_z = sum(k_i t_i)``. Shape (4, n_rotors).
        """
        x, y = self.rotor_pos[:, 0], self.rotor_pos[:, 1]
        return np.vstack([np.ones(self.n_rotors), y, -x, self.yaw_coeff])


def vehicle_params(model: mujoco.MjModel) -> VehicleParams:
    """Read the vehicle parameters from a compiled quadrotor model.

    Parameters
    ----------
    model
        A model from :func:`load_model` (or any model with the same names).

    Returns
    -------
    VehicleParams

    Raises
    ------
    ConfigError
        If the model breaks an assumption the project relies on; the message names the model
        field and what it must be.
    """
    body_id = _id(model, mujoco.mjtObj.mjOBJ_BODY, VEHICLE_BODY)
    joint_id = _id(model, mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
    if int(model.jnt_type[joint_id]) != mujoco.mjtJoint.mjJNT_FREE or model.jnt_bodyid[
        joint_id
    ] != (body_id):
        raise ConfigError(f"model: joint {ROOT_JOINT!r} must be a free joint of {VEHICLE_BODY!r}")

    mass = float(model.body_subtreemass[body_id])
    if abs(mass - float(model.body_mass[body_id])) > _ATOL:
        raise ConfigError(
            f"model: body {VEHICLE_BODY!r} must carry all the vehicle's mass (no massive child "
            f"bodies); body_mass={model.body_mass[body_id]}, body_subtreemass={mass}"
        )
    iquat = np.asarray(model.body_iquat[body_id])
    if not np.allclose(iquat, [1.0, 0.0, 0.0, 0.0], atol=_ATOL):
        raise ConfigError(
            f"model: body_iquat of {VEHICLE_BODY!r} must be the identity (principal axes of "
            f"inertia aligned with the body frame), got {iquat}"
        )
    com = np.asarray(model.body_ipos[body_id])

    actuator_ids = tuple(_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ROTOR_ACTUATORS)
    rotor_pos, yaw_coeff, ranges, taus = [], [], [], []
    for name, a in zip(ROTOR_ACTUATORS, actuator_ids, strict=True):
        rotor_pos.append(_rotor_site_pos(model, name, a, body_id) - com)
        gear = np.asarray(model.actuator_gear[a])
        if not np.allclose(gear[:5], [0.0, 0.0, 1.0, 0.0, 0.0], atol=_ATOL):
            raise ConfigError(
                f"model: actuator_gear of {name!r} must be (0, 0, 1, 0, 0, k) (thrust along the "
                f"site's +z), got {gear}"
            )
        yaw_coeff.append(float(gear[5]))
        _check_force_is_ctrl(model, name, a)
        if not model.actuator_ctrllimited[a]:
            raise ConfigError(f"model: actuator {name!r} must be ctrllimited")
        ranges.append(tuple(float(v) for v in model.actuator_ctrlrange[a]))
        taus.append(_rotor_tau(model, name, a))
    if len(set(ranges)) != 1:
        raise ConfigError(f"model: actuator_ctrlrange must be equal for the rotors, got {ranges}")
    if len(set(taus)) != 1:
        raise ConfigError(f"model: the rotors must share one time constant, got {taus}")
    thrust_min, thrust_max = ranges[0]

    imu_site_id = _id(model, mujoco.mjtObj.mjOBJ_SITE, IMU_SITE)
    if model.site_bodyid[imu_site_id] != body_id:
        raise ConfigError(f"model: site {IMU_SITE!r} must belong to body {VEHICLE_BODY!r}")

    site = mujoco.mjtObj.mjOBJ_SITE
    gyro_adr = _sensor_adr(model, GYRO_SENSOR, mujoco.mjtSensor.mjSENS_GYRO, site, imu_site_id)
    accel_adr = _sensor_adr(
        model, ACCEL_SENSOR, mujoco.mjtSensor.mjSENS_ACCELEROMETER, site, imu_site_id
    )
    quat_adr = _sensor_adr(model, QUAT_SENSOR, mujoco.mjtSensor.mjSENS_FRAMEQUAT, site, imu_site_id)
    rotor_force_adr = tuple(
        _sensor_adr(model, s, mujoco.mjtSensor.mjSENS_ACTUATORFRC, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        for s, a in zip(ROTOR_FORCE_SENSORS, actuator_ids, strict=True)
    )

    drag_id = _id(model, mujoco.mjtObj.mjOBJ_NUMERIC, ROTOR_DRAG)
    adr, size = int(model.numeric_adr[drag_id]), int(model.numeric_size[drag_id])
    if size != 3:
        raise ConfigError(f"model: numeric {ROTOR_DRAG!r} must have 3 values, got {size}")
    kx, ky, kz = (float(v) for v in model.numeric_data[adr : adr + 3])
    if min(kx, ky, kz) < 0.0:
        raise ConfigError(f"model: numeric {ROTOR_DRAG!r} must be >= 0, got {(kx, ky, kz)}")

    return VehicleParams(
        mass=mass,
        inertia=np.array(model.body_inertia[body_id]),
        gravity=float(np.linalg.norm(model.opt.gravity)),
        rotor_pos=np.array(rotor_pos),
        yaw_coeff=np.array(yaw_coeff),
        thrust_min=thrust_min,
        thrust_max=thrust_max,
        rotor_lag_tau=taus[0],
        timestep=float(model.opt.timestep),
        body_id=body_id,
        qpos_adr=int(model.jnt_qposadr[joint_id]),
        dof_adr=int(model.jnt_dofadr[joint_id]),
        actuator_ids=actuator_ids,
        imu_site_id=imu_site_id,
        gyro_adr=gyro_adr,
        accel_adr=accel_adr,
        quat_adr=quat_adr,
        rotor_force_adr=rotor_force_adr,
        rotor_drag=(kx, ky, kz),
    )


def _id(model: mujoco.MjModel, objtype: mujoco.mjtObj, name: str) -> int:
    """Id of the named object, or ConfigError if the model has none."""
    i = mujoco.mj_name2id(model, objtype, name)
    if i < 0:
        kind = objtype.name.removeprefix("mjOBJ_").lower()
        raise ConfigError(f"model: no {kind} named {name!r}")
    return int(i)


def _rotor_site_pos(model: mujoco.MjModel, name: str, a: int, body_id: int) -> np.ndarray:
    """Position of rotor actuator ``a``'s site in the body frame; checks its axes are the body's."""
    if int(model.actuator_trntype[a]) != mujoco.mjtTrn.mjTRN_SITE:
        raise ConfigError(f"model: actuator {name!r} must act on a site (trntype site)")
    s = int(model.actuator_trnid[a, 0])
    if model.site_bodyid[s] != body_id:
        raise ConfigError(f"model: the site of actuator {name!r} must belong to {VEHICLE_BODY!r}")
    quat = np.asarray(model.site_quat[s])
    if not np.allclose(quat, [1.0, 0.0, 0.0, 0.0], atol=_ATOL):
        raise ConfigError(
            f"model: site_quat of the site of {name!r} must be the identity (thrust along body "
            f"+z), got {quat}"
        )
    return np.array(model.site_pos[s])


def _check_force_is_ctrl(model: mujoco.MjModel, name: str, a: int) -> None:
    """Require force = 1 * (ctrl or activation): fixed unit gain, no bias."""
    if (
        int(model.actuator_gaintype[a]) != mujoco.mjtGain.mjGAIN_FIXED
        or abs(model.actuator_gainprm[a, 0] - 1.0) > _ATOL
        or int(model.actuator_biastype[a]) != mujoco.mjtBias.mjBIAS_NONE
    ):
        raise ConfigError(
            f"model: actuator {name!r} must have a fixed gain of 1 and no bias (force = ctrl [N])"
        )


def _rotor_tau(model: mujoco.MjModel, name: str, a: int) -> float | None:
    """Rotor time constant [s] from the actuator dynamics, or None without dynamics."""
    dyntype = int(model.actuator_dyntype[a])
    if dyntype == mujoco.mjtDyn.mjDYN_NONE:
        return None
    if dyntype in (mujoco.mjtDyn.mjDYN_FILTER, mujoco.mjtDyn.mjDYN_FILTEREXACT):
        return float(model.actuator_dynprm[a, 0])
    raise ConfigError(f"model: actuator {name!r} dyntype must be none, filter or filterexact")


def _sensor_adr(
    model: mujoco.MjModel,
    name: str,
    sensor_type: mujoco.mjtSensor,
    objtype: mujoco.mjtObj,
    objid: int,
) -> int:
    """``sensordata`` address of the named sensor; checks its type and the object it reads."""
    i = _id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    if (
        int(model.sensor_type[i]) != sensor_type
        or int(model.sensor_objtype[i]) != objtype
        or model.sensor_objid[i] != objid
    ):
        raise ConfigError(
            f"model: sensor {name!r} must be a {sensor_type.name} of {objtype.name} {objid}"
        )
    return int(model.sensor_adr[i])
