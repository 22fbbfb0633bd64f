"""Linear rotor drag: a world-frame force from the air-relative velocity.

Model (Faessler, Franchi, Scaramuzza, "Differential flatness of quadrotor dynamics subject to
rotor drag for accurate tracking of high-speed trajectories", IEEE RA-L 3(2), 2018, eq. 2-3:
the blade-flapping and induced drag of all rotors lumped into one force linear in the body-frame
velocity, ``F = -R D R^T v``)::

    F_drag = -R diag(k_x, k_y, k_z) R^T (v - v_wind)       [N], world frame

``R`` maps body to world vectors (body z along the thrust), ``v`` is the vehicle's velocity and
``v_wind`` the wind velocity, both world frame [m/s]; ``k_i`` [N/(m/s)] act along the body axes.
Faessler et al. write ``D`` mass-normalised [1/s]; here ``k = m D``. The force acts at the
centre of mass (MuJoCo: ``d.xfrc_applied[body, :3]``, world frame); the drag torque that a rotor
offset above the centre of mass would add is neglected, as in the paper cited.

Because ``R`` is orthonormal, ``R K R^T = k_x I + (k_y - k_x) y_B y_B^T + (k_z - k_x) z_B z_B^T``
with ``y_B``, ``z_B`` the body axes in the world frame (the 2nd and 3rd columns of ``R``); the
per-step functions use this form (two dot products) in plain floats.

Default coefficients, :data:`DEFAULT_DRAG` (not applied unless asked for; ``AeroConfig()`` has no
drag): RotorPy's rotor-drag model (``rotorpy/vehicles/multirotor.py``: per rotor
``H = -omega_i diag(k_d, k_d, k_z) v_body``) with its AscTec Hummingbird parameters
(``rotorpy/vehicles/hummingbird_params.py``: m = 0.500 kg, k_eta = 5.57e-6 N/(rad/s)^2,
k_d = 1.19e-4, k_z = 2.32e-4 N/(m/s)/(rad/s)), linearised at hover, ``omega_h = sqrt(m g /
(4 k_eta)) = 469.2 rad/s``, gives ``4 k_d omega_h = 0.223`` and ``4 k_z omega_h = 0.435``
N/(m/s), i.e. ``D = (0.447, 0.447, 0.871)`` 1/s mass-normalised. Rotor drag grows with rotor
speed, and at hover the total rotor speed grows with the weight, so the mass-normalised ``D``
is kept for the project's 1 kg, 450-class vehicle: ``k = 1 kg * D``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from quadmpc.settings import declare, owner
from quadmpc.sim.conditions import Vec3, vec3

__all__ = [
    "DEFAULT_DRAG",
    "AeroConfig",
    "drag_force_matrix",
    "drag_force_numpy",
    "drag_force_quat",
]

_HB_MASS, _HB_K_ETA, _HB_K_D, _HB_K_Z, _G = 0.500, 5.57e-6, 1.19e-4, 2.32e-4, 9.81
_HB_OMEGA = math.sqrt(_HB_MASS * _G / (4.0 * _HB_K_ETA))

DEFAULT_DRAG: Vec3 = (
    round(1.0 * 4.0 * _HB_K_D * _HB_OMEGA / _HB_MASS, 3),
    round(1.0 * 4.0 * _HB_K_D * _HB_OMEGA / _HB_MASS, 3),
    round(1.0 * 4.0 * _HB_K_Z * _HB_OMEGA / _HB_MASS, 3),
)
"""Rotor-drag coefficients (0.447, 0.447, 0.871) N/(m/s), body x, y, z, of a 1 kg vehicle:
RotorPy's Hummingbird rotor drag at hover, mass-normalised and scaled to 1 kg (module docstring)."""


@owner("aero")
@dataclass(frozen=True)
class AeroConfig:
    """Rotor drag of one run (TOML table ``[aero]``); the default is no drag.

    Parameters
    ----------
    drag : 3 floats
        ``(k_x, k_y, k_z)`` [N/(m/s)], body frame, each >= 0 (:data:`DEFAULT_DRAG` for the
        project's vehicle).
    """

    drag: Vec3 = declare(
        (0.0, 0.0, 0.0),
        doc="rotor drag coefficients (k_x, k_y, k_z), body frame",
        kind="vector",
        unit="N/(m/s)",
        range=">= 0 each",
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "drag", vec3("aero.drag", self.drag, "N/(m/s)", nonneg=True))

    @property
    def enabled(self) -> bool:
        """True when any coefficient is non-zero."""
        return any(self.drag)

    def force_function(self) -> Callable[..., Vec3]:
        """``f(qw, qx, qy, qz, ux, uy, uz) -> (fx, fy, fz)``: :func:`drag_force_quat` with the
        coefficients bound (``u = v - v_wind``, world frame)."""
        return functools.partial(drag_force_quat, *self.drag)


def drag_force_quat(
    kx: float,
    ky: float,
    kz: float,
    qw: float,
    qx: float,
    qy: float,
    qz: float,
    ux: float,
    uy: float,
    uz: float,
) -> Vec3:
    """Rotor drag [N], world frame, from a unit quaternion (w, x, y, z; body to world).

    ``u = v - v_wind`` [m/s], world frame. Plain floats, no numpy (for the 1 kHz loop).
    """
    dy, dz = ky - kx, kz - kx
    # 2nd and 3rd columns of R(q): body y and z axes in the world frame
    yx, yy, yz = (
        2.0 * (qx * qy - qw * qz),
        1.0 - 2.0 * (qx * qx + qz * qz),
        2.0 * (qy * qz + qw * qx),
    )
    zx, zy, zz = (
        2.0 * (qx * qz + qw * qy),
        2.0 * (qy * qz - qw * qx),
        1.0 - 2.0 * (qx * qx + qy * qy),
    )
    a = dy * (yx * ux + yy * uy + yz * uz)
    b = dz * (zx * ux + zy * uy + zz * uz)
    return (-kx * ux - a * yx - b * zx, -kx * uy - a * yy - b * zy, -kx * uz - a * yz - b * zz)


def drag_force_matrix(
    kx: float,
    ky: float,
    kz: float,
    r00: float,
    r01: float,
    r02: float,
    r10: float,
    r11: float,
    r12: float,
    r20: float,
    r21: float,
    r22: float,
    ux: float,
    uy: float,
    uz: float,
) -> Vec3:
    """Rotor drag [N], world frame, from the rotation matrix row by row (MuJoCo's ``xmat``).

    ``r_ij`` = R[i, j], R body to world; ``u = v - v_wind`` [m/s], world frame. Plain floats.
    """
    dy, dz = ky - kx, kz - kx
    a = dy * (r01 * ux + r11 * uy + r21 * uz)
    b = dz * (r02 * ux + r12 * uy + r22 * uz)
    return (
        -kx * ux - a * r01 - b * r02,
        -kx * uy - a * r11 - b * r12,
        -kx * uz - a * r21 - b * r22,
    )


def drag_force_numpy(
    drag: Vec3 | np.ndarray, R: np.ndarray, v: np.ndarray, v_wind: np.ndarray
) -> np.ndarray:
    """Reference form ``-R diag(drag) R^T (v - v_wind)`` [N], world frame, shape (3,) (tests)."""
    R = np.asarray(R, dtype=float)
    return -R @ np.diag(np.asarray(drag, dtype=float)) @ R.T @ (np.asarray(v) - np.asarray(v_wind))
