"""PX4's multicopter position controller as a baseline for the MPC (issue 9), pure numpy.

Followed from PX4-Autopilot, ``src/modules/mc_pos_control/``:

- ``PositionControl/PositionControl.cpp`` (read at commit fa3a14d9; the later form of
  ``_velocityControl`` and ``_accelerationControl`` with ``MPC_ACC_DECOUPLE`` and the
  saturation-only horizontal anti-windup): ``_positionControl`` (position P, velocity limits),
  ``_velocityControl`` (velocity PID, vertical anti-windup, vertical-priority thrust limiting with
  the horizontal margin ``MPC_THR_XY_MARG``, tracking anti-windup of the horizontal integrator,
  the +-g clamp of the vertical integrator) and ``_accelerationControl`` (acceleration -> tilted,
  tilt-limited thrust vector);
- ``PositionControl/ControlMath.cpp``: ``limitTilt`` and ``constrainXY``;
- ``MulticopterPositionControl.cpp`` (read at commit 7f5a0c44): ``set_vehicle_states`` (the
  velocity derivative is a ``control::BlockDerivative``: a finite difference of the velocity
  through a first-order ``BlockLowPass`` with cut-off ``MPC_VELD_LP``) and ``Run``, which runs the
  controller on every new ``vehicle_local_position`` with
  ``dt = constrain(timestamp_sample - last, 0.002, 0.04)`` s (:func:`px4_dt`) and passes the
  ``trajectory_setpoint`` (position, velocity, acceleration) to ``setInputSetpoint``;
- defaults and ranges: ``multicopter_position_control_gain_params.yaml``,
  ``multicopter_position_control_limits_params.yaml``, ``multicopter_position_control_params.yaml``.

Frames and units (PX4 -> this project)
--------------------------------------
PX4 works in NED (z down) with thrust normalised to [0, 1]; the project in a world frame with z
up and thrust in newtons. The PX4 equations are kept in normalised thrust and only the sign of
every vertical quantity is flipped (the horizontal equations are norms and equal gains in x and
y, so they do not care whether y points east or north). The vehicle maps to PX4's parameters as

    MPC_THR_HOVER = m g / f_max     (hover thrust; PX4's CONSTANTS_ONE_G is replaced by g)
    MPC_THR_MIN   = max(f_min / f_max, 1e-3)   (PX4's floor, see below)
    MPC_THR_MAX   = 1               (normalised thrust 1 <-> f_max newtons)
    MPC_TILTMAX_AIR = phi_max

and the output is f = f_max * thr_sp [N], u = f / m - [0, 0, g] (eq. 4 of the paper).
PX4's limits give the round cone |tilt| <= phi_max cut by the sphere |f| <= f_max, with
|f| >= f_min; the paper's linear set (eq. 18-29) is the inscribed pyramid with f_z <= f_max cos
phi_max. The two sets differ on purpose: this is PX4's controller, not a re-tuned MPC.

The paper's vehicle is not one PX4 would accept as it is: its hover thrust is 0.981 of f_max on
the pulse (10 N) and 0.755 with 13 N, while PX4 allows MPC_THR_HOVER in [0.1, 0.8]
(``multicopter_position_control_params.yaml``). The port keeps the exact value, so that both
controllers fly under the paper's limits.

Simplifications and one deviation (why)
---------------------------------------
- Set-points: PX4's ``trajectory_setpoint`` carries a position, a velocity and an acceleration;
  ``_positionControl`` adds the velocity to the P term (``addIfNotNan``) and limits the sum with
  ``constrainXY(P term, feed-forward, MPC_XY_VEL_MAX)`` (the P term first), and
  ``_velocityControl`` adds the acceleration to the PID output. :meth:`PX4PositionControl.step`
  takes both as ``velocity`` and ``acceleration``; left out (None) they are PX4's NaN ("not set")
  and only the P and PID terms act, as before. Yaw is not controlled here.
- Rate: PX4 runs at its estimator's rate (``vehicle_local_position``, EKF2_PREDICT_US = 10 ms by
  default, i.e. 100 Hz; older versions polled it with a 20 ms timeout, at least 50 Hz) and clamps
  the measured period to [2, 40] ms. Given sample times (``t``), :meth:`PX4PositionControl.step`
  measures and clamps the period as PX4 does; without them it uses its fixed ``dt``.
- Thrust floor: ``PositionControl::setThrustLimits`` keeps MPC_THR_MIN at least 1e-3
  (``math::max(min, 10e-4f)``) so that the thrust vector always has a direction; so does
  :class:`PX4PositionControl` (it matters only for f_min < 1e-3 f_max, e.g. f_min = 0).
- MPC_ACC_DECOUPLE = 1 (PX4's default): the tilt is computed from g alone, not g + a_z.
- No takeoff ramp, land detector, hover-thrust estimator or EKF-reset handling: the vehicle
  starts in flight and its hover thrust is known exactly.
- Float64 instead of float32; ``acos`` in ``limit_tilt`` gets its argument clipped to [-1, 1]
  (float32 PX4 would return NaN for a unit vector whose dot product rounds above 1).
- Deviation: the horizontal margin is capped at ``sin(phi_max)`` (normalised), i.e. the margin
  used is min(MPC_THR_XY_MARG, sin phi_max). When the vertical thrust saturates, PX4 keeps
  |f_xy| = margin with |f| = f_max, a tilt of asin(margin): 17.5 deg for PX4's 0.3, harmless
  under PX4's 45 deg MPC_TILTMAX_AIR but above the paper's 10-12 deg phi_max. With the cap the
  output never leaves the tilt cone (see :func:`saturate_thrust`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.mpc.config import MPCConfig
from quadmpc.mpc.controller import MPCResult
from quadmpc.validate import as_float, finite_number, is_real

FLT_EPSILON = 1.1920929e-07
"""C's FLT_EPSILON, the threshold PX4 uses for "parallel" in limitTilt."""

DT_MIN = 0.002
DT_MAX = 0.04
"""PX4's clamp of the controller period [s]: MulticopterPositionControl::Run takes
``dt = math::constrain((timestamp_sample - _time_stamp_last_loop) * 1e-6f, 0.002f, 0.04f)``."""

THR_MIN_FLOOR = 1e-3
"""PositionControl::setThrustLimits: ``_lim_thr_min = math::max(min, 10e-4f)`` (normalised), "so
there's always enough thrust vector length to infer the attitude"."""

RATE_HZ = 50.0
"""Default rate of the port in the cascade [Hz]: the low end of what PX4's position loop sees
(its estimator publishes at 100 Hz by default, EKF2_PREDICT_US = 10 ms; mc_pos_control polled
it with a 20 ms timeout, i.e. ran at 50 Hz or more), inside the [2, 40] ms clamp, a whole
number of 1 ms physics steps, and 2.5 times the MPC's 20 Hz."""

RATE_RANGE = (20.0, 500.0)
"""Rates the cascade accepts [Hz]: from the MPC's own 20 Hz (Ts = 50 ms; PX4's clamp then
integrates 40 ms per 50 ms period, as PX4 itself would) to 500 Hz (PX4's 2 ms floor on dt)."""


def check_rate(rate: object) -> float:
    """PX4's rate [Hz] as a float, or a ConfigError naming ``px4_rate_hz`` and its range."""
    lo, hi = RATE_RANGE
    if not is_real(rate) or not lo <= rate <= hi:  # type: ignore[operator]  # NaN fails too
        allowed = f"[{lo:g}, {hi:g}] Hz"
        raise ConfigError(
            f"must be in {allowed}, got {rate!r}",
            field="px4_rate_hz",
            owner="run",
            value=rate,
            allowed=allowed,
        )
    return as_float(rate)  # type: ignore[arg-type]


def check_feedforward(ff: object) -> bool | None:
    """``px4_feedforward``: True, False or None (as the preview), else a ConfigError."""
    if ff is not None and not isinstance(ff, bool):
        raise ConfigError(
            f"must be true or false, got {ff!r}", field="px4_feedforward", owner="run", value=ff
        )
    return ff


def px4_dt(elapsed: float) -> float:
    """The period PX4 integrates with [s]: ``elapsed`` clamped to [DT_MIN, DT_MAX] (Run())."""
    return min(max(float(elapsed), DT_MIN), DT_MAX)


@dataclass(frozen=True)
class PX4Config:
    """Gains and limits of PX4's position controller, PX4's defaults and allowed ranges.

    Each field is one PX4 parameter (name in brackets, default and [min, max] from the
    ``mc_pos_control`` params yaml files); units as PX4 documents them.

    Parameters
    ----------
    xy_p : float
        [MPC_XY_P] horizontal position gain [1/s] (m/s per m), 0.95 in [0, 2].
    z_p : float
        [MPC_Z_P] vertical position gain [1/s], 1.0 in [0.1, 1.5].
    xy_vel_p : float
        [MPC_XY_VEL_P_ACC] horizontal velocity P gain [1/s] (m/s^2 per m/s), 1.8 in [1.2, 5].
    xy_vel_i : float
        [MPC_XY_VEL_I_ACC] horizontal velocity I gain [1/s^2], 0.4 in [0, 60].
    xy_vel_d : float
        [MPC_XY_VEL_D_ACC] horizontal velocity D gain [-] (m/s^2 per m/s^2), 0.2 in [0.1, 2].
    z_vel_p : float
        [MPC_Z_VEL_P_ACC] vertical velocity P gain [1/s], 4.0 in [2, 15].
    z_vel_i : float
        [MPC_Z_VEL_I_ACC] vertical velocity I gain [1/s^2], 2.0 in [0.2, 3].
    z_vel_d : float
        [MPC_Z_VEL_D_ACC] vertical velocity D gain [-], 0.0 in [0, 2].
    xy_vel_max : float
        [MPC_XY_VEL_MAX] horizontal speed limit [m/s], 12 in (0, 20].
    z_vel_max_up : float
        [MPC_Z_VEL_MAX_UP] climb-rate limit [m/s], 3.0 in [0.5, 8].
    z_vel_max_dn : float
        [MPC_Z_VEL_MAX_DN] descent-rate limit [m/s], 1.5 in [0.5, 4].
    thr_xy_marg : float
        [MPC_THR_XY_MARG] horizontal thrust margin [normalised], 0.3 in [0, 0.5].
    veld_lp : float
        [MPC_VELD_LP] cut-off of the velocity-derivative low-pass [Hz], 5.0 in (0, 50].
        (0 would freeze PX4's BlockLowPass output at zero, so it is refused.)
    anti_windup : bool
        True (PX4). False switches both anti-windup rules off; for tests only.
    """

    xy_p: float = 0.95
    z_p: float = 1.0
    xy_vel_p: float = 1.8
    xy_vel_i: float = 0.4
    xy_vel_d: float = 0.2
    z_vel_p: float = 4.0
    z_vel_i: float = 2.0
    z_vel_d: float = 0.0
    xy_vel_max: float = 12.0
    z_vel_max_up: float = 3.0
    z_vel_max_dn: float = 1.5
    thr_xy_marg: float = 0.3
    veld_lp: float = 5.0
    anti_windup: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "anti_windup":
                continue
            px4, lo, hi, lo_open = _RANGES[f.name]
            name = f"{f.name} ({px4})"
            v = finite_number(name, getattr(self, f.name))
            if not ((lo < v) if lo_open else (lo <= v)) or v > hi:
                left = "(" if lo_open else "["
                raise ConfigError(f"{name} must be in {left}{lo:g}, {hi:g}], got {v}")
            object.__setattr__(self, f.name, v)
        if not isinstance(self.anti_windup, bool):
            raise ConfigError(f"anti_windup must be true or false, got {self.anti_windup!r}")


# field -> (PX4 name, min, max, min excluded); PX4's ranges from the params yaml files.
_RANGES: dict[str, tuple[str, float, float, bool]] = {
    "xy_p": ("MPC_XY_P", 0.0, 2.0, False),
    "z_p": ("MPC_Z_P", 0.1, 1.5, False),
    "xy_vel_p": ("MPC_XY_VEL_P_ACC", 1.2, 5.0, False),
    "xy_vel_i": ("MPC_XY_VEL_I_ACC", 0.0, 60.0, False),
    "xy_vel_d": ("MPC_XY_VEL_D_ACC", 0.1, 2.0, False),
    "z_vel_p": ("MPC_Z_VEL_P_ACC", 2.0, 15.0, False),
    "z_vel_i": ("MPC_Z_VEL_I_ACC", 0.2, 3.0, False),
    "z_vel_d": ("MPC_Z_VEL_D_ACC", 0.0, 2.0, False),
    "xy_vel_max": ("MPC_XY_VEL_MAX", 0.0, 20.0, True),
    "z_vel_max_up": ("MPC_Z_VEL_MAX_UP", 0.5, 8.0, False),
    "z_vel_max_dn": ("MPC_Z_VEL_MAX_DN", 0.5, 4.0, False),
    "thr_xy_marg": ("MPC_THR_XY_MARG", 0.0, 0.5, False),
    "veld_lp": ("MPC_VELD_LP", 0.0, 50.0, True),
}


# ---------------------------------------------------------------- ControlMath free functions
def limit_tilt(body_unit: np.ndarray, world_unit: np.ndarray, max_angle: float) -> np.ndarray:
    """ControlMath::limitTilt: rotate ``body_unit`` towards ``world_unit`` to at most max_angle.

    Both are unit vectors, shape (3,); the result is a unit vector in the plane of the two whose
    angle to ``world_unit`` is min(angle, max_angle) [rad]. Exactly (anti)parallel input tilts
    towards +x (PX4 sets the rejection's x to 1).
    """
    dot = float(np.dot(body_unit, world_unit))
    angle = min(math.acos(min(1.0, max(-1.0, dot))), max_angle)
    rejection = np.asarray(body_unit, dtype=float) - dot * np.asarray(world_unit, dtype=float)
    if float(rejection @ rejection) < FLT_EPSILON:
        rejection[0] = 1.0
    return math.cos(angle) * np.asarray(world_unit, dtype=float) + math.sin(angle) * (
        rejection / np.linalg.norm(rejection)
    )


def constrain_xy(v0: np.ndarray, v1: np.ndarray, max_norm: float) -> np.ndarray:
    """ControlMath::constrainXY: v0 + v1 limited to ``max_norm``, v0 (shape (2,)) first.

    If |v0 + v1| <= max the sum; if |v0| >= max, v0 scaled to max; else v0 + s v1/|v1| with the
    s >= 0 that puts the sum on the circle of radius max.
    """
    v0 = np.asarray(v0, dtype=float)
    v1 = np.asarray(v1, dtype=float)
    s01 = v0 + v1
    n0 = float(np.linalg.norm(v0))
    if np.linalg.norm(s01) <= max_norm:
        return s01
    if n0 >= max_norm:
        return v0 / n0 * max_norm
    if np.linalg.norm(v1 - v0) < 0.001:
        return v0 / n0 * max_norm
    if n0 < 0.001:
        return v1 / np.linalg.norm(v1) * max_norm
    u1 = v1 / np.linalg.norm(v1)
    m = float(u1 @ v0)
    c = float(v0 @ v0) - max_norm * max_norm
    return v0 + u1 * (-m + math.sqrt(m * m - c))


# ------------------------------------------------------------ PositionControl, as functions
def position_control(
    pos_sp: np.ndarray,
    pos: np.ndarray,
    gains: PX4Config,
    vel_ff: np.ndarray | None = None,
) -> np.ndarray:
    """PositionControl::_positionControl: velocity set-point [m/s], (3,), z up.

    v_sp = v_ff + K_p (r_sp - r): the horizontal part is ``constrain_xy(K_p e_xy, v_ff,xy,
    MPC_XY_VEL_MAX)`` (the P term has priority over the feed-forward), the vertical part is
    limited to [-MPC_Z_VEL_MAX_DN, MPC_Z_VEL_MAX_UP] (PX4's NED [-up, down] with the sign of z
    flipped). ``vel_ff`` (3,) [m/s] is the trajectory set-point's velocity; None (PX4's NaN) is
    no feed-forward.
    """
    e = np.asarray(pos_sp, dtype=float) - np.asarray(pos, dtype=float)
    ff = np.zeros(3) if vel_ff is None else np.asarray(vel_ff, dtype=float)
    v = np.empty(3)
    v[:2] = constrain_xy(gains.xy_p * e[:2], ff[:2], gains.xy_vel_max)
    v[2] = min(max(gains.z_p * e[2] + ff[2], -gains.z_vel_max_dn), gains.z_vel_max_up)
    return v


def acceleration_control(
    acc_sp: np.ndarray, hover: float, thr_min: float, tilt_max: float, g: float
) -> np.ndarray:
    """PositionControl::_accelerationControl (MPC_ACC_DECOUPLE = 1): normalised thrust (3,), z up.

    The thrust direction is (a_x, a_y, g) normalised, tilt-limited by :func:`limit_tilt`; the
    vertical thrust hover (1 + a_z / g) (PX4: a_z * hover/g - hover in NED) is projected on
    that direction, and the collective thrust is at least MPC_THR_MIN.
    """
    body_z = np.array([acc_sp[0], acc_sp[1], g], dtype=float)
    body_z /= np.linalg.norm(body_z)
    body_z = limit_tilt(body_z, np.array([0.0, 0.0, 1.0]), tilt_max)
    thrust_z = hover * (1.0 + acc_sp[2] / g)
    collective = max(thrust_z / body_z[2], thr_min)
    return body_z * collective


def saturate_thrust(thr_sp: np.ndarray, thr_max: float, margin: float) -> np.ndarray:
    """The thrust limiting of PositionControl::_velocityControl: vertical first, with a margin.

    Of the maximal thrust thr_max, the vertical part may take all but ``margin`` (or all but
    |thr_xy| if that is smaller) horizontally: thr_z <= sqrt(thr_max^2 - min(|thr_xy|, margin)^2).
    The horizontal part then gets what is left, |thr_xy| <= sqrt(thr_max^2 - thr_z^2), its
    direction kept. Returns a new (3,) array (normalised thrust, z up).

    The output keeps |thr| <= thr_max. Its tilt exceeds the input's only when thr_z is cut, and
    then it is asin(min(|thr_xy|, margin) / thr_max): it stays within a cone of half-angle phi
    whenever margin <= thr_max sin(phi) (which :class:`PX4PositionControl` ensures).
    """
    out = np.array(thr_sp, dtype=float)
    xy_norm = math.hypot(out[0], out[1])
    thr_max_sq = thr_max * thr_max
    allocated_xy = min(xy_norm, margin)
    out[2] = min(out[2], math.sqrt(thr_max_sq - allocated_xy * allocated_xy))
    xy_max_sq = thr_max_sq - out[2] * out[2]
    xy_max = math.sqrt(xy_max_sq) if xy_max_sq > 0.0 else 0.0
    if xy_norm > xy_max:
        out[:2] *= xy_max / xy_norm
    return out


def vertical_anti_windup(vel_error_z: float, thr_z: float, thr_min: float, thr_max: float) -> float:
    """PX4's vertical anti-windup: the z velocity error fed to the integrator [m/s].

    Zero when the (unsaturated) vertical thrust is at or below MPC_THR_MIN and the error asks
    for less, or at or above the maximum and the error asks for more; else unchanged.
    """
    if (thr_z <= thr_min and vel_error_z <= 0.0) or (thr_z >= thr_max and vel_error_z >= 0.0):
        return 0.0
    return vel_error_z


def horizontal_anti_windup(
    vel_error_xy: np.ndarray, acc_sp_xy: np.ndarray, acc_xy_produced: np.ndarray, vel_p: float
) -> np.ndarray:
    """PX4's tracking anti-windup of the horizontal integrator (Rundqwist 1990), shape (2,).

    Only while saturated (|a_sp,xy| > |a_produced,xy|) the error fed to the integrator becomes
    e_xy - (2 / MPC_XY_VEL_P_ACC) (a_sp,xy - a_produced,xy): the integrator then works to
    unsaturate the output instead of winding up.
    """
    e = np.array(vel_error_xy, dtype=float)
    a_sp = np.asarray(acc_sp_xy, dtype=float)
    a_pr = np.asarray(acc_xy_produced, dtype=float)
    if float(a_sp @ a_sp) > float(a_pr @ a_pr):
        e -= (2.0 / vel_p) * (a_sp - a_pr)
    return e


def lowpass_alpha(f_cut: float, dt: float) -> float:
    """control::BlockLowPass's coefficient a = b / (1 + b), b = 2 pi f_cut dt."""
    b = 2.0 * math.pi * f_cut * dt
    return b / (1.0 + b)


# ------------------------------------------------------------------------------ controller
class PX4PositionControl:
    """PX4's position controller with the interface of :class:`quadmpc.mpc.controller.MPC`.

    Parameters
    ----------
    config : MPCConfig, optional
        Only the vehicle and its limits are used: mass, g, f_min, f_max, phi_max (see the module
        docstring for the mapping), and N for the shape of ``y_pred``. Default MPCConfig().
    gains : PX4Config, optional
        PX4's gains and limits; default PX4's defaults.
    dt : float, optional
        Controller period [s], > 0: the time between two calls of :meth:`step` (the integrator
        and the velocity derivative use it) when ``step`` is not given sample times. Default the
        MPC's Ts (``config.ts``). Given sample times, ``step`` measures the period and clamps it
        to [DT_MIN, DT_MAX] = [2, 40] ms as PX4 does (:func:`px4_dt`); the first call, which has
        no previous sample, takes px4_dt(dt).

    Attributes
    ----------
    config, gains, dt : as given.
    hover, thr_min, margin : float
        MPC_THR_HOVER = m g / f_max, MPC_THR_MIN = max(f_min / f_max, 1e-3) (PX4's floor,
        :data:`THR_MIN_FLOOR`), and the horizontal margin used, min(MPC_THR_XY_MARG, sin phi_max)
        (module docstring), all normalised.
    vel_int : (3,) array
        The velocity integrator [m/s^2], world frame, z up.
    last_dt : float
        The period [s] the last :meth:`step` integrated with.
    """

    def __init__(
        self,
        config: MPCConfig | None = None,
        gains: PX4Config | None = None,
        dt: float | None = None,
    ) -> None:
        cfg = config if config is not None else MPCConfig()
        if not isinstance(cfg, MPCConfig):
            raise ConfigError("config must be an MPCConfig")
        self.config = cfg
        self.gains = gains if gains is not None else PX4Config()
        if not isinstance(self.gains, PX4Config):
            raise ConfigError("gains must be a PX4Config")
        dt = cfg.ts if dt is None else finite_number("dt", dt, "s")
        if dt <= 0.0:
            raise ConfigError(f"dt must be > 0 s, got {dt}")
        self.dt = dt
        self.hover = cfg.mass * cfg.g / cfg.f_max
        self.thr_min = max(cfg.f_min / cfg.f_max, THR_MIN_FLOOR)
        self.margin = min(self.gains.thr_xy_marg, math.sin(cfg.phi_max))
        gn = self.gains
        self._vel_p = np.array([gn.xy_vel_p, gn.xy_vel_p, gn.z_vel_p])
        self._vel_i = np.array([gn.xy_vel_i, gn.xy_vel_i, gn.z_vel_i])
        self._vel_d = np.array([gn.xy_vel_d, gn.xy_vel_d, gn.z_vel_d])
        self.reset()

    def reset(self) -> None:
        """Forget the past: zero integrator, velocity derivative uninitialised, hover thrust,
        no previous sample time."""
        self.vel_int = np.zeros(3)
        self._vel_prev: np.ndarray | None = None
        self._vel_dot = np.zeros(3)
        self._t_prev: float | None = None
        self.last_dt = self.dt
        self.u_prev = np.zeros(3)

    def thrust(self, u: np.ndarray) -> np.ndarray:
        """Thrust vector f = m (u + [0, 0, g]) [N] (eq. 45), as MPC.thrust."""
        f = self.config.mass * np.asarray(u, dtype=float)
        f[2] += self.config.mass * self.config.g
        return f

    def _velocity_derivative(self, vel: np.ndarray, dt: float) -> np.ndarray:
        """control::BlockDerivative: low-passed finite difference; 0 on the first call.

        BlockLowPass's coefficient uses the block's current dt (PX4's ``setDt(dt)`` each run).
        """
        if self._vel_prev is None:
            self._vel_dot = np.zeros(3)
        else:
            raw = (vel - self._vel_prev) / dt
            a = lowpass_alpha(self.gains.veld_lp, dt)
            self._vel_dot = a * raw + (1.0 - a) * self._vel_dot
        self._vel_prev = vel.copy()
        return self._vel_dot

    def _period(self, t: float | None) -> float:
        """The dt of this step: the fixed ``dt``, or PX4's clamped time since the last sample."""
        if t is None:
            return self.dt
        t = finite_number("t", t, "s")
        dt = px4_dt(self.dt if self._t_prev is None else t - self._t_prev)
        self._t_prev = t
        return dt

    def step(
        self,
        x: np.ndarray,
        r_d: np.ndarray,
        *,
        velocity: np.ndarray | None = None,
        acceleration: np.ndarray | None = None,
        t: float | None = None,
    ) -> MPCResult:
        """One controller period: position P, velocity PID, thrust and PX4's limits.

        Parameters
        ----------
        x : (6,) array
            State [r_x, v_x, r_y, v_y, r_z, v_z] [m, m/s], world frame, z up (as MPC.step).
        r_d : (3,) or (N, 3) array
            The position set-point [m]; a preview window (N, 3) is accepted and its first row
            used (PX4 has no preview).
        velocity, acceleration : (3,) arrays, optional
            The trajectory set-point's velocity [m/s] and acceleration [m/s^2] (PX4's
            ``trajectory_setpoint.velocity`` / ``.acceleration``), world frame, z up: the
            feed-forwards of ``_positionControl`` and ``_velocityControl``. None: not set.
        t : float, optional
            The state's sample time [s] (PX4's ``timestamp_sample``): dt is then the time since
            the previous sample clamped to [2, 40] ms (:func:`px4_dt`). None: the fixed ``dt``.

        Returns
        -------
        MPCResult
            ``thrust`` [N] and ``u`` [m/s^2] as in MPC; ``ok`` True and ``status`` "solved"
            (``ok`` False, "non_finite_input" and the previous u for a non-finite x, r_d or
            feed-forward); ``iterations`` 0; ``solve_time`` the wall time of the step [s];
            ``y_pred`` (N, 3) the set-point repeated N times (PX4 predicts nothing; the shape
            is kept so that the cascade's and recorder's arrays fit).
        """
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float)
        r = np.asarray(r_d, dtype=float)
        N = self.config.N
        if x.shape != (6,):
            raise ValueError(f"x must have shape (6,), got {x.shape}")
        if r.shape == (N, 3):
            r = r[0]
        elif r.shape != (3,):
            raise ValueError(f"r_d must have shape (3,) or (N, 3) = ({N}, 3), got {r.shape}")
        ff = []
        for name, v in (("velocity", velocity), ("acceleration", acceleration)):
            if v is not None:
                v = np.asarray(v, dtype=float)
                if v.shape != (3,):
                    raise ValueError(f"{name} must have shape (3,), got {v.shape}")
            ff.append(v)
        vel_ff, acc_ff = ff
        dt = self._period(t)
        y_pred = np.tile(r, (N, 1))
        finite = np.all(np.isfinite(x)) and np.all(np.isfinite(r))
        finite = finite and all(v is None or np.all(np.isfinite(v)) for v in ff)
        if not finite:
            u = self.u_prev.copy()
            return MPCResult(
                u=u,
                thrust=self.thrust(u),
                ok=False,
                status="non_finite_input",
                iterations=0,
                solve_time=time.perf_counter() - t0,
                y_pred=y_pred,
            )
        self.last_dt = dt
        cfg, gn = self.config, self.gains
        pos, vel = x[0::2], x[1::2]
        vel_dot = self._velocity_derivative(vel, dt)

        # _positionControl (with the trajectory set-point's velocity as feed-forward)
        vel_sp = position_control(r, pos, gn, vel_ff)

        # _velocityControl: PID (+ acceleration feed-forward) -> thrust (_accelerationControl)
        vel_error = vel_sp - vel
        acc_sp = self._vel_p * vel_error + self.vel_int - self._vel_d * vel_dot
        if acc_ff is not None:
            acc_sp = acc_sp + acc_ff
        thr = acceleration_control(acc_sp, self.hover, self.thr_min, cfg.phi_max, cfg.g)
        err_int = vel_error.copy()
        if gn.anti_windup:
            err_int[2] = vertical_anti_windup(vel_error[2], thr[2], self.thr_min, 1.0)
        thr = saturate_thrust(thr, 1.0, self.margin)
        if gn.anti_windup:
            acc_xy_produced = thr[:2] * (cfg.g / self.hover)
            err_int[:2] = horizontal_anti_windup(
                vel_error[:2], acc_sp[:2], acc_xy_produced, gn.xy_vel_p
            )
        self.vel_int = self.vel_int + err_int * self._vel_i * dt
        self.vel_int[2] = min(max(self.vel_int[2], -cfg.g), cfg.g)  # limit thrust integral

        f = thr * cfg.f_max
        u = f / cfg.mass
        u[2] -= cfg.g
        self.u_prev = u
        return MPCResult(
            u=u,
            thrust=f,
            ok=True,
            status="solved",
            iterations=0,
            solve_time=time.perf_counter() - t0,
            y_pred=y_pred,
        )
