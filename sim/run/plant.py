"""The MuJoCo plant: one quadrotor with named accessors (after dm_control's ``Physics``).

Every index into ``qpos``/``qvel``/``ctrl`` lives here; the rest of the project asks for
position, velocity, attitude, body rates and rotor thrusts by name. Quaternions leave this
module in MuJoCo's (w, x, y, z) order, which is also the order of :mod:`attitude`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.sim.conditions.vehicle import VehicleConfig
from quadmpc.sim.run.model import VehicleParams, load_model, vehicle_params

BOX_M = 1000.0
"""Half-width [m] of the box around the current command a run must stay in: a vehicle farther
than this from where it is told to be has diverged."""

_LOG = logging.getLogger("quadmpc.mujoco")
logging.getLogger("quadmpc").addHandler(logging.NullHandler())  # a library logs, users choose


def _mujoco_warning(text: str) -> None:
    """MuJoCo's warnings go to the ``quadmpc.mujoco`` logger, not to stderr or MUJOCO_LOG.TXT.

    Without a user callback MuJoCo prints the warning and appends it to ``MUJOCO_LOG.TXT`` in the
    working folder. The plant turns the instability warning into a ``diverged`` run
    (:meth:`Plant.divergence`), so the text itself is only logged.
    """
    _LOG.warning("MuJoCo: %s", text.strip())


mujoco.set_mju_user_warning(_mujoco_warning)


class Plant:
    """The compiled quadrotor model and its data.

    Parameters
    ----------
    rotor_lag_tau : float or None
        First-order rotor time constant [s] (MuJoCo actuator dynamics), off by default.
    timestep : float or None
        Physics step [s]; None keeps the model's (1 ms, RK4).
    vehicle : VehicleConfig or None
        How the simulated vehicle differs from the MJCF (mass, inertia, centre of mass, rotor
        strength), applied to the compiled model (the MJCF file is never edited). ``params``
        stays the *nominal* vehicle, what the controllers know; ``real`` describes the
        simulated one.
    """

    def __init__(
        self,
        rotor_lag_tau: float | None = None,
        timestep: float | None = None,
        vehicle: VehicleConfig | None = None,
    ) -> None:
        vehicle = vehicle or VehicleConfig()
        self.model = load_model(
            rotor_lag_tau=rotor_lag_tau, scene=True, timestep=timestep, vehicle=vehicle
        )
        # The vehicle's geoms never collide (models/quadrotor/README.md) and the loops read the
        # state directly, so the collision and sensor stages of mj_step only cost time here.
        # The sensors stay in the MJCF for users who turn them back on.
        self.model.opt.disableflags |= int(
            mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_SENSOR
        )
        self._flags = int(self.model.opt.disableflags)  # the vehicle as compiled (reset)
        # what the controllers know: the nominal vehicle of the MJCF
        nominal = (
            load_model(
                rotor_lag_tau=rotor_lag_tau, scene=True, timestep=timestep, model=vehicle.model
            )
            if vehicle.enabled
            else self.model
        )
        self.params: VehicleParams = vehicle_params(nominal, model=vehicle.model)
        p = self.params
        self.real = self._real_vehicle(vehicle)
        self.data = mujoco.MjData(self.model)
        self._q = p.qpos_adr
        self._v = p.dof_adr
        self._body = p.body_id
        self._act = list(p.actuator_ids)
        # Views into MjData stay valid for the life of self.data: the hot loop uses them.
        self.qpos = self.data.qpos
        self.qvel = self.data.qvel
        self.ctrl = self.data.ctrl
        self.actuator_force = self.data.actuator_force
        self.xfrc = self.data.xfrc_applied[self._body]
        self._badqacc = self.data.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)]

    def _real_vehicle(self, v: VehicleConfig) -> dict[str, Any]:
        """What the simulated vehicle is (for metrics and config.toml)."""
        m, b = self.model, self.params.body_id
        return {
            "mass": float(m.body_mass[b]),
            "inertia": [float(x) for x in m.body_inertia[b]],
            "com_offset": [float(x) for x in m.body_ipos[b]],
            "rotor_thrust_scale": list(v.scales(self.params.n_rotors)),
        }

    @property
    def timestep(self) -> float:
        """Physics step [s]."""
        return float(self.model.opt.timestep)

    def reset(self, position: tuple[float, float, float]) -> None:
        """At rest, level, at ``position`` [m]; rotors at their hover thrusts (m g / n each for a
        symmetric layout; and so their lag)."""
        self.model.opt.disableflags = self._flags  # the rotors act (undoes rotors_off)
        mujoco.mj_resetData(self.model, self.data)
        q = self._q
        self.qpos[q : q + 3] = position
        self.qpos[q + 3 : q + 7] = (1.0, 0.0, 0.0, 0.0)
        hover = self.params.hover_thrusts
        self.ctrl[self._act] = hover
        if self.model.na:
            self.data.act[:] = hover
        mujoco.mj_forward(self.model, self.data)

    def unstable(self) -> bool:
        """Has MuJoCo raised its instability warning (``mjWARN_BADQACC``) since the reset? The
        one test of :meth:`divergence` that the compiled loop leaves to the MPC rate."""
        return self._badqacc.number > 0

    def divergence(
        self, center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> tuple[int, str] | None:
        """Has the run diverged? ``None``, or ``(steps_ago, cause)``.

        Three causes (checked at the MPC rate by the cascade, so they cost nothing at 1 kHz):

        - MuJoCo's instability warning (``mjWARN_BADQACC``: NaN, Inf or huge accelerations).
          MuJoCo then *resets* the state to the model's defaults and carries on, so the run
          would look normal afterwards. ``mj_resetData`` also zeroes ``data.time``, so the
          reset happened ``round(time / timestep)`` steps ago;
        - the vehicle flipped: its body z axis points below the horizon (real tilt > 90 deg);
        - the vehicle left the box of half-width ``BOX_M`` around ``center`` (the cascade passes
          the current command; the start and the commands may lie anywhere within +-1e6 m),
          or its state is not finite.

        ``steps_ago`` is how many of the last physics steps already belong to the diverged run
        (0 for a flip or the box, seen now).
        """
        if self.unstable():
            ago = round(self.data.time / self.timestep)
            return ago, "MuJoCo instability (NaN, Inf or huge acceleration; MuJoCo reset the state)"
        q = self._q
        x, y, z, _, qx, qy, _ = self.qpos[q : q + 7].tolist()
        cx, cy, cz = center
        far = max(abs(x - cx), abs(y - cy), abs(z - cz))
        if not all(math.isfinite(c) for c in (x, y, z)) or far > BOX_M:
            return 0, f"left the {BOX_M:g} m box around the command"
        if 1.0 - 2.0 * (qx * qx + qy * qy) < 0.0:  # z of the body z axis, world frame
            return 0, "flipped (real tilt above 90 deg)"
        return None

    # --------------------------------------------------------------- state
    def position(self) -> np.ndarray:
        """Position of the body frame's origin [m], world frame, shape (3,).

        The free joint's position (``qpos[0:3]``): the point a motion-capture system tracks and
        the one the controllers are given (:meth:`state`). It is the centre of mass only while
        the centre of mass sits at the origin, as in the MJCF; ``[vehicle] com_offset_m`` moves
        the centre of mass away from it (:meth:`com_position`).
        """
        return self.qpos[self._q : self._q + 3].copy()

    def com_position(self) -> np.ndarray:
        """Centre-of-mass position [m], world frame, shape (3,): ``p + R c``.

        ``p`` the body origin (:meth:`position`), ``R`` the attitude (body -> world), ``c`` the
        centre of mass in the body frame (the compiled model's ``body_ipos``: zero for the MJCF,
        ``com_offset_m`` for a :class:`VehicleConfig` that moves it). Computed from ``qpos``, so
        it is current right after :meth:`step` (MuJoCo's ``xipos`` is not until ``mj_forward``).
        """
        q = self._q
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, self.qpos[q + 3 : q + 7])
        return self.qpos[q : q + 3] + R.reshape(3, 3) @ self.model.body_ipos[self._body]

    def velocity(self) -> np.ndarray:
        """Linear velocity of the body frame's origin [m/s], world frame, shape (3,) (the free
        joint's ``qvel[0:3]``; the centre of mass moves at it plus ``omega x R c``)."""
        return self.qvel[self._v : self._v + 3].copy()

    def quaternion(self) -> np.ndarray:
        """Attitude quaternion (w, x, y, z), body -> world, shape (4,)."""
        return self.qpos[self._q + 3 : self._q + 7].copy()

    def body_rates(self) -> np.ndarray:
        """Angular velocity [rad/s], body frame, shape (3,)."""
        return self.qvel[self._v + 3 : self._v + 6].copy()

    def state(self) -> np.ndarray:
        """The paper's x = [r_x, v_x, r_y, v_y, r_z, v_z] (eq. 5), shape (6,), with r and v
        those of the body origin (:meth:`position`, :meth:`velocity`): the paper's r is the
        centre of mass, which is the origin for the MJCF's vehicle."""
        x = np.empty(6)
        x[0::2] = self.qpos[self._q : self._q + 3]
        x[1::2] = self.qvel[self._v : self._v + 3]
        return x

    def rotor_thrusts(self) -> np.ndarray:
        """Thrust each rotor produced over the last step [N], shape (n,)."""
        return self.actuator_force[self._act].copy()

    def fast_io(
        self,
    ) -> tuple[
        Callable[[], list[float]], Callable[[], list[float]], np.ndarray, Callable[[], list[float]]
    ]:
        """Readers and a writer for the 1 kHz loop, with the indices kept here.

        Returns ``(read_pose, read_rates, rotor_ctrl, read_rotor_force)``: ``read_pose()`` gives
        ``[x, y, z, qw, qx, qy, qz]`` and ``read_rates()`` the body rates ``[wx, wy, wz]`` as
        plain floats (one call each, bound ``tolist`` of views into MjData); ``rotor_ctrl`` is the
        view of the n rotor commands (write ``rotor_ctrl[i] = t``); ``read_rotor_force()``
        gives the thrust each rotor produced over the last step.
        """
        a0, n = self._act[0], len(self._act)
        if self._act != list(range(a0, a0 + n)):
            raise ConfigError("model: the rotor actuators must have consecutive ids")
        q, v = self._q, self._v
        return (
            self.qpos[q : q + 7].tolist,
            self.qvel[v + 3 : v + 6].tolist,
            self.ctrl[a0 : a0 + n],
            self.actuator_force[a0 : a0 + n].tolist,
        )

    def fast_velocity(self) -> Callable[[], list[float]]:
        """Reader of the linear velocity ``[vx, vy, vz]`` [m/s], world frame, as plain floats
        (for the conditions that act on the air-relative velocity or measure the state)."""
        v = self._v
        return self.qvel[v : v + 3].tolist

    # ------------------------------------------------------------- inputs
    def set_rotor_thrusts(self, thrusts: tuple[float, ...]) -> None:
        """Command the n rotors [N] (clamped to ctrlrange by MuJoCo)."""
        self.ctrl[self._act] = thrusts

    def rotors_off(self) -> None:
        """No actuator acts until the next :meth:`reset` (ideal mode: the thrust vector is an
        external force, :meth:`set_world_force`): every command zeroed and MuJoCo's actuation
        disabled, so that neither the rotor count nor a ``ctrlrange`` that starts above 0 N
        (which would clamp a zero command up to it) leaves a force on the vehicle."""
        self.ctrl[:] = 0.0
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)

    def set_world_force(self, force: tuple[float, float, float]) -> None:
        """External force [N] on the CoM, world frame (``xfrc_applied``), held until changed."""
        self.xfrc[0:3] = force
        self.xfrc[3:6] = 0.0

    def step(self, n: int = 1) -> None:
        """Advance n physics steps (in C for n > 1)."""
        if n == 1:
            mujoco.mj_step(self.model, self.data)
        else:
            mujoco.mj_step(self.model, self.data, nstep=n)
