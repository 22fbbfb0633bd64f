"""The geometric tracking controller on SE(3) as a baseline, written against the public
controller interface only (:mod:`quadmpc.sim.control.interface`), as a user would write it.

After T. Lee, M. Leok and N. H. McClamroch, "Geometric tracking control of a quadrotor UAV on
SE(3)", 49th IEEE CDC, 2010, eq. (11)-(14) (the position part), in the form of RotorPy's
``SE3Control`` (z up, gains per unit mass):

    e_x = x - x_d,  e_v = v - v_d                                    (Lee eq. 6-7)
    F_d = m (-k_x e_x - k_v e_v + a_d + g e_3)                        (Lee eq. 11, z up)
    b_3d = F_d / |F_d|,  b_1d = [cos psi_d, sin psi_d, 0]
    b_2d = b_3d x b_1d / |b_3d x b_1d|,  R_d = [b_2d x b_3d, b_2d, b_3d]   (Lee eq. 12-13)
    f = F_d . R e_3                                                    (Lee eq. 11)

The attitude part of Lee et al. (the moment from e_R, e_Omega, eq. 12) is not used: the command
is attitude level (an :class:`AttitudeCommand`), and the testbed's MRP PD loop and mixer fly it,
so every controller meets the same inner loop.

Limits, applied as a user of the interface would (from ``obs.limits``; the paper's set, with the
exact cone rather than its pyramid): the desired force is clipped before R_d is built, with
vertical priority as PX4 does: f_z into [f_min, f_max cos phi_max ... f_max], then the horizontal
part scaled down to the smaller of tan(phi_max) f_z and sqrt(f_max^2 - f_z^2), its direction
kept. The collective thrust (the projection on the current body z) is clamped to [0, f_max].

Gains default to RotorPy's SE3Control for the Crazyflie (kp_pos = (6.5, 6.5, 15), kd_pos =
(4, 4, 9), per unit mass; natural frequency 2.5 rad/s and damping 0.78 horizontally), which scale
to any mass because F_d is m times an acceleration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.sim.control.interface import AttitudeCommand, Observation


def _gains(name: str, v: object) -> tuple[float, float, float]:
    try:
        t = tuple(float(x) for x in v)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        t = ()
    if len(t) != 3 or not all(math.isfinite(x) and 0.0 <= x <= 1e4 for x in t):
        raise ConfigError(
            f"controller.{name} must be 3 gains in [0, 1e4] (per unit mass), got {v!r}"
        )
    return t  # type: ignore[return-value]


@dataclass(frozen=True)
class SE3Gains:
    """Position and velocity gains per unit mass [1/s^2], [1/s] (x, y, z)."""

    kp: tuple[float, float, float] = (6.5, 6.5, 15.0)
    kd: tuple[float, float, float] = (4.0, 4.0, 9.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", _gains("kp", self.kp))
        object.__setattr__(self, "kd", _gains("kd", self.kd))


def limit_force(f: np.ndarray, f_min: float, f_max: float, phi_max: float) -> np.ndarray:
    """The desired force clipped into the thrust cone with vertical priority (module docstring)."""
    fz = min(max(float(f[2]), f_min), f_max)
    h = math.hypot(float(f[0]), float(f[1]))
    h_max = min(math.tan(phi_max) * fz, math.sqrt(max(f_max * f_max - fz * fz, 0.0)))
    s = 1.0 if h <= h_max or h == 0.0 else h_max / h
    return np.array([f[0] * s, f[1] * s, fz])


def attitude_from_force(f: np.ndarray, yaw: float) -> np.ndarray:
    """R_d = [b_2d x b_3d, b_2d, b_3d] (Lee eq. 12-13) as a quaternion (w, x, y, z)."""
    b3 = f / np.linalg.norm(f)
    b1d = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b2 = np.cross(b3, b1d)
    b2 /= np.linalg.norm(b2)
    b1 = np.cross(b2, b3)
    return quat_from_matrix(np.column_stack([b1, b2, b3]))


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z), w >= 0 (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    return out if out[0] >= 0.0 else -out


def body_z_axis(q: np.ndarray) -> np.ndarray:
    """R e_3 for a quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


class SE3Control:
    """Lee-Leok-McClamroch's geometric position controller at attitude level (module docstring).

    Parameters
    ----------
    kp, kd : 3 floats each
        Gains per unit mass (x, y, z); defaults RotorPy's Crazyflie values.
    """

    name = "se3"

    def __init__(
        self,
        kp: tuple[float, float, float] = SE3Gains.kp,
        kd: tuple[float, float, float] = SE3Gains.kd,
    ) -> None:
        self.gains = SE3Gains(kp=kp, kd=kd)
        self._kp = np.array(self.gains.kp)
        self._kd = np.array(self.gains.kd)

    def update(self, obs: Observation) -> AttitudeCommand:
        """F_d from the position and velocity errors and the reference's acceleration."""
        lim, s, ref = obs.limits, obs.state, obs.reference
        e_x = s.position - ref.position[0]
        e_v = s.velocity - ref.velocity[0]
        acc = -self._kp * e_x - self._kd * e_v + ref.acceleration[0]
        acc[2] += lim.g
        f_d = limit_force(lim.mass * acc, lim.f_min, lim.f_max, lim.phi_max)
        q_d = attitude_from_force(f_d, float(ref.yaw[0]))
        f = float(f_d @ body_z_axis(s.quaternion))
        return AttitudeCommand(thrust=min(max(f, 0.0), lim.f_max), quaternion=q_d)
