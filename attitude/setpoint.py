"""Thrust magnitude and attitude set-point from the MPC input (Sec. 3.4, eq. 45-48).

Conventions: world frame z up; body z along the rotor thrust; the attitude ``R`` maps body to
world vectors; MRP ``sigma = e tan(theta/4)`` of ``R`` (as scipy's ``Rotation.as_mrp``), see
:mod:`quadmpc.attitude.mrp`.

The MPC (Sec. 3.3) returns ``u = f/m - [0, 0, g]`` (eq. 4) every 50 ms. This module turns it into
the total thrust ``f`` (eq. 46) and the MRP attitude set-point ``m_ref`` (eq. 48) of the inner
loop: the tilt ``phi`` (eq. 2) about the principal Euler axis ``e`` (eq. 47), which puts the body
z axis along ``f`` with the smallest rotation (no heading change). Project decisions:

- 11: eq. (47) crosses ``Z_R'`` with ``f_xy = [f_x, f_y, 0]``, so ``e = [-f_y, f_x, 0]/|f_xy|``.
  When ``|f_xy| <= XY_EPS * f`` the axis is undefined; the set-point is then the identity
  (``m_ref = 0``, ``e = (0, 0, 0)``), which is also the limit of eq. (48) as ``f_xy -> 0`` with
  ``f_z > 0``. (In the degenerate case ``f_z < 0``, thrust straight down, ``phi = pi`` and the
  axis is taken as world x: ``e = (1, 0, 0)``, ``m_ref = (1, 0, 0)``. The MPC's constraint
  ``f_z >= f_min > 0`` (eq. 18) excludes it; it is handled only so that no input raises.)
- 12: an optional heading (yaw) ``psi`` is composed AFTER the tilt, about the tilted body z
  axis: ``R_ref = R(m_tilt) @ R_z(psi)``. Body z (the thrust direction) stays along ``f``; the
  body x axis turns by ``psi`` about ``f``. ``psi = 0`` returns eq. (48) exactly.

Runs at the MPC rate, with plain floats (``math`` only).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from quadmpc.attitude.mrp import Vec3, mrp_compose
from quadmpc.errors import ConfigError

__all__ = ["XY_EPS", "ThrustSetpoint", "force_setpoint", "thrust_setpoint"]

XY_EPS = 1e-12
"""Relative threshold on ``|f_xy| / f`` below which eq. (47) is treated as undefined (decision 11).

It only catches horizontal components at the level of floating-point round-off: above it the
normalisation ``f_xy / |f_xy|`` of a 2-vector is accurate, and the resulting tilt (< 1e-12 rad)
makes ``m_ref`` indistinguishable from zero anyway."""


class ThrustSetpoint(NamedTuple):
    """Thrust and attitude commands for the inner loop (Sec. 3.4).

    Attributes
    ----------
    f : float
        Total thrust magnitude [N], eq. (46).
    f_vec : tuple of 3 floats
        Thrust vector ``(f_x, f_y, f_z)`` [N], world frame, eq. (45).
    phi : float
        Tilt of the thrust from world z [rad], in [0, pi], eq. (2).
    e : tuple of 3 floats
        Principal Euler axis of the tilt, unit and horizontal, world frame (an axis of the
        rotation, so its body-frame coordinates are the same), eq. (47); ``(0, 0, 0)`` when
        undefined (decision 11).
    m_ref : tuple of 3 floats
        MRP attitude set-point (body -> world), eq. (48), composed with the heading when one is
        given (decision 12); ``|m_ref| <= 1``.
    """

    f: float
    f_vec: Vec3
    phi: float
    e: Vec3
    m_ref: Vec3


def thrust_setpoint(
    ux: float, uy: float, uz: float, mass: float, g: float, yaw: float = 0.0
) -> ThrustSetpoint:
    """Thrust magnitude and MRP attitude set-point from the MPC input (eq. 45-48).

    Parameters
    ----------
    ux, uy, uz : float
        MPC input ``u = f/m - [0, 0, g]`` [m/s^2], world frame, eq. (4).
    mass : float
        Vehicle mass m [kg], finite and > 0.
    g : float
        Gravitational acceleration [m/s^2], finite and > 0.
    yaw : float, optional
        Heading change psi [rad] about the tilted body z axis, composed after the tilt
        (decision 12). Default 0: the pure tilt of eq. (48). Any finite value (wrapped to
        (-pi, pi]).

    Returns
    -------
    ThrustSetpoint
        ``f`` (eq. 46), ``f_vec`` (eq. 45), ``phi`` (eq. 2), ``e`` (eq. 47), ``m_ref`` (eq. 48).

    Raises
    ------
    ConfigError
        If ``mass`` or ``g`` is not finite and > 0, or ``yaw`` is not finite.
    ValueError
        If ``ux``, ``uy`` or ``uz`` is not finite: a NaN or infinite input has no thrust
        direction, and must never turn into a valid-looking (identity) set-point.

    Notes
    -----
    ``phi`` is computed as ``atan2(|f_xy|, f_z)``, which equals ``acos(f_z / f)`` (eq. 2) for
    ``f > 0`` but keeps full precision at small tilts. When ``|f_xy| <= XY_EPS f`` the horizontal
    part is treated as zero, so ``phi`` is exactly 0 (or pi) and ``|m_ref| = tan(phi/4)`` still
    holds. When ``f = 0`` (``u = (0, 0, -g)``, free fall) the direction is undefined and the
    identity set-point with ``phi = 0`` is returned.
    """
    if not (math.isfinite(mass) and mass > 0.0):
        raise ConfigError(f"mass must be finite and > 0 kg, got {mass!r}")
    if not (math.isfinite(g) and g > 0.0):
        raise ConfigError(f"g must be finite and > 0 m/s^2, got {g!r}")
    if not math.isfinite(yaw):
        raise ConfigError(f"yaw must be a finite angle in rad, got {yaw!r}")
    if not (math.isfinite(ux) and math.isfinite(uy) and math.isfinite(uz)):
        raise ValueError(f"u must be finite [m/s^2], got ({ux!r}, {uy!r}, {uz!r})")
    fx = mass * ux
    fy = mass * uy
    fz = mass * (uz + g)  # eq. (45)
    if not math.isfinite(math.hypot(math.hypot(fx, fy), fz)):
        raise ValueError(f"the thrust m (u + g e_z) overflows for u = ({ux!r}, {uy!r}, {uz!r})")
    return force_setpoint(fx, fy, fz, yaw)


def force_setpoint(fx: float, fy: float, fz: float, yaw: float = 0.0) -> ThrustSetpoint:
    """Thrust magnitude and MRP attitude set-point from the thrust vector itself (eq. 46-48).

    What :func:`thrust_setpoint` does after eq. (45), for a controller that commands the
    world-frame thrust vector f [N] directly (the controller interface's ``ThrustCommand``).

    Raises
    ------
    ConfigError
        If ``yaw`` is not finite.
    ValueError
        If the thrust is not finite.
    """
    if not math.isfinite(yaw):
        raise ConfigError(f"yaw must be a finite angle in rad, got {yaw!r}")
    fxy = math.hypot(fx, fy)
    f = math.hypot(fxy, fz)  # eq. (46)
    if not math.isfinite(f):
        raise ValueError(f"the thrust must be finite [N], got ({fx!r}, {fy!r}, {fz!r})")
    phi = math.atan2(fxy, fz)  # eq. (2), see Notes
    if fxy > XY_EPS * f:
        e = (-fy / fxy, fx / fxy, 0.0)  # eq. (47): Z_R' x [f_x, f_y, 0], normalised
        t = math.tan(0.25 * phi)
        m_tilt = (t * e[0], t * e[1], 0.0)  # eq. (48)
    elif fz < 0.0:
        e = (1.0, 0.0, 0.0)  # thrust straight down: phi = pi about an arbitrary horizontal axis
        m_tilt = (1.0, 0.0, 0.0)
        phi = math.pi
    else:
        e = (0.0, 0.0, 0.0)  # decision 11: f_xy treated as zero, identity set-point
        m_tilt = (0.0, 0.0, 0.0)
        phi = 0.0
    if yaw == 0.0:
        m_ref = m_tilt
    else:
        psi = math.remainder(yaw, 2.0 * math.pi)  # in [-pi, pi]
        m_ref = mrp_compose((0.0, 0.0, math.tan(0.25 * psi)), m_tilt)  # R(m_tilt) @ R_z(psi)
    return ThrustSetpoint(f, (fx, fy, fz), phi, e, m_ref)
