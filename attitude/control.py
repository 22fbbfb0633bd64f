"""MRP-based PD attitude loop: body torques that track the set-point of eq. (48).

Conventions: world frame z up; body z along the rotor thrust; the attitude ``R`` maps body to
world vectors; MRP ``sigma = e tan(theta/4)`` of ``R`` (as scipy's ``Rotation.as_mrp``); body
rates ``omega`` [rad/s] and torques [N m] in the body frame (see :mod:`quadmpc.attitude.mrp`).

Control law (per body axis ``i``, reference held constant between MPC updates)::

    sigma_e = mrp_error(sigma, sigma_ref)                  # MRP of R_ref^T R, |sigma_e| <= 1
    tau_i   = J_i (-4 wn_i^2 sigma_e_i - 2 zeta_i wn_i omega_i) + [omega x (J omega)]_i

The last term (``gyro_compensation``) cancels the gyroscopic torque of the rigid body
``J omega_dot = tau - omega x (J omega)``, leaving ``omega_dot_i = -4 wn_i^2 sigma_e_i -
2 zeta_i wn_i omega_i``. Near the set-point ``sigma_e ~ theta_e / 4`` and ``sigma_e_dot ~
omega / 4``, so each axis is ``theta_e'' + 2 zeta wn theta_e' + wn^2 theta_e = 0``: a second-order
loop with natural frequency ``wn`` and damping ``zeta``. The damping acts on the measured rate,
not on the error rate, so a step of the set-point gives no derivative kick.

Large angles: with the gyroscopic term, ``V = sum_i omega_i^2 / (2 K_i) + 2 ln(1 + |sigma_e|^2)``
(``K_i = 4 wn_i^2``) has ``dV/dt = -sum_i (2 zeta_i wn_i / K_i) omega_i^2 <= 0`` for a constant
reference (because ``sigma^T B(sigma) = (1 + |sigma|^2) sigma^T``), and the shadow switch at
``|sigma_e| = 1`` leaves ``V`` unchanged; so every error, up to 180 deg, converges (LaSalle).
Without the gyroscopic term this argument (with ``V = omega^T J omega / (2 c) + 2 ln(1 +
|sigma_e|^2)``) needs the same torque stiffness ``J_i wn_i^2 = c / 4`` on every axis; otherwise
convergence from large errors is not proven here, only observed in the tests.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass

from quadmpc.attitude.mrp import Vec3, mrp_error
from quadmpc.errors import ConfigError
from quadmpc.settings import declare, owner
from quadmpc.validate import finite_float

__all__ = ["WN_MAX", "ZETA_MAX", "AttitudeController", "AttitudeGains"]

WN_MAX = 300.0
"""Largest natural frequency [rad/s]: wn dt = 0.3 at the 1 kHz inner-loop rate."""
ZETA_MAX = 10.0
"""Largest damping ratio."""


def _bad(name: str, detail: str, index: str = "", value: object = None) -> ConfigError:
    """The error about AttitudeGains' field ``name`` (its entry ``index``, ``"[1]"``): ``detail``
    follows the name; the edge names the field in its caller's words (``attitude.wn``)."""
    return ConfigError(detail, field=name, owner="attitude", index=index, value=value)


def _per_axis(name: str, value: object, unit: str) -> tuple[float, float, float]:
    """One finite positive value or three (body x, y, z), as a tuple of 3 floats."""
    if isinstance(value, bool | str | bytes):
        raise _bad(name, f"must be a finite number > 0 {unit} (or 3 of them), got {value!r}")
    if isinstance(value, numbers.Real):
        items: tuple[object, ...] = (value,) * 3
    else:
        try:
            items = tuple(value)  # type: ignore[call-overload]
        except TypeError:
            raise _bad(
                name, f"must be a finite number > 0 {unit} (or 3 of them), got {value!r}"
            ) from None
        if len(items) != 3:
            raise _bad(name, f"must have 1 or 3 entries (body x, y, z), got {len(items)}")
    a, b, c = (_positive(name, v, unit, f"[{i}]") for i, v in enumerate(items))
    return (a, b, c)


def _positive(name: str, value: object, unit: str, index: str = "") -> float:
    """A finite number > 0, or a ConfigError about field ``name`` (entry ``index``) and the
    range."""
    x = finite_float(value)
    if x is None or not x > 0.0:
        raise _bad(name, f"must be finite and > 0 {unit}, got {value!r}", index, value)
    return x


@owner("attitude")
@dataclass(frozen=True)
class AttitudeGains:
    """Gains of the MRP PD attitude loop.

    Parameters
    ----------
    wn : float or tuple of 3 floats
        Closed-loop natural frequency per body axis (x, y, z) [rad/s], finite and > 0; one value
        is used for all three axes. Stored as a tuple of 3 floats.
    zeta : float or tuple of 3 floats
        Damping ratio per body axis, finite and > 0 (one value for all three). ``zeta < 1``
        overshoots a step; stored as a tuple of 3 floats.
    gyro_compensation : bool
        Add ``omega x (J omega)`` to the torque (exact cancellation of the gyroscopic term).

    Notes
    -----
    Defaults: ``wn = (25, 25, 10)`` rad/s, ``zeta = 1``, compensation on. Why:

    - The MPC changes the tilt set-point every 50 ms in steps, and in the full cascade the real
      tilt must not exceed the commanded tilt limit ``phi_max`` by more than 0.5 deg. With
      ``zeta >= 1`` the impulse response of the (linearised) loop, ``wn^2 t exp(-wn t)`` at
      ``zeta = 1``, is non-negative with unit area, so the tilt is a weighted *average* of past
      set-points and can never exceed their bound, however they are stepped. Any ``zeta < 1``
      gives a negative lobe and overshoot (16 % at ``zeta = 0.5``). Roll and pitch share ``wn``
      and ``zeta`` so that the averaging holds for the tilt vector, hence for its norm.
    - ``wn = 25`` rad/s: the critically damped step response ``1 - (1 + wn t) exp(-wn t)`` is
      at 90 % after 3.9/wn = 0.16 s and within 2 % after 5.8/wn = 0.23 s; its lag to a ramp is
      2/wn = 80 ms, under two MPC periods, so the attitude loop keeps up with the thrust
      direction the MPC (which assumes an ideal attitude, decision 13) commands. A 12 deg
      (``phi_max`` of the spiral and abrupt runs) step asks ``J wn^2 phi`` ~ 1.4 N m on the
      project's 1 kg, 450-class model (``J_xx`` = 0.0104 kg m^2), within the ~1.56 N m roll
      authority of four 0-5.9 N rotors at hover; ``wn = 30`` would need 2.0 N m and saturate
      the mixer on every large step (the MPC moves the set-point in smaller steps, 50 ms
      apart, so in the cascade the demand stays well below this), and settling within one 50 ms
      period (wn ~ 120 rad/s) would saturate the rotors on every step and sit close to the
      motor and 1 kHz sampling bandwidths.
    - ``wn_z = 10`` rad/s: the yaw torque arm (``k`` ~ 0.038 m) is about 4x shorter than the
      roll/pitch arm, and the heading does not enter the position loop.
    """

    wn: float | tuple[float, float, float] = declare(
        (25.0, 25.0, 10.0),
        doc="natural frequency of the attitude loop per body axis (one value: all three)",
        kind="vector",
        unit="rad/s",
        range=f"(0, {WN_MAX:g}] each",
    )
    zeta: float | tuple[float, float, float] = declare(
        1.0,
        doc="damping ratio of the attitude loop per body axis (one value: all three)",
        kind="vector",
        range=f"(0, {ZETA_MAX:g}] each",
    )
    gyro_compensation: bool = declare(
        True, doc="cancel the gyroscopic torque omega x (J omega)", kind="bool"
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "wn", _per_axis("wn", self.wn, "rad/s"))
        object.__setattr__(self, "zeta", _per_axis("zeta", self.zeta, "(dimensionless)"))
        for name, top, why in (
            ("wn", WN_MAX, "a loop sampled at 1 kHz cannot realise faster dynamics"),
            ("zeta", ZETA_MAX, "more damping only slows the loop"),
        ):
            for i, v in enumerate(getattr(self, name)):
                if v > top:
                    raise _bad(name, f"must be <= {top:g} ({why}), got {v!r}", f"[{i}]", v)
        if not isinstance(self.gyro_compensation, bool):
            g = self.gyro_compensation
            raise _bad("gyro_compensation", f"must be a bool (True or False), got {g!r}", value=g)


def _inertia(value: object) -> tuple[float, float, float]:
    try:
        items = tuple(value)  # type: ignore[call-overload]
    except TypeError:
        raise ConfigError(
            f"inertia must be 3 principal moments (J_xx, J_yy, J_zz) in kg m^2, got {value!r}"
        ) from None
    if len(items) != 3:
        raise ConfigError(f"inertia must have 3 entries (J_xx, J_yy, J_zz), got {len(items)}")
    jx, jy, jz = (_moment(f"inertia[{i}]", v) for i, v in enumerate(items))
    tol = 1e-9 * (jx + jy + jz)
    if jx + jy < jz - tol or jy + jz < jx - tol or jz + jx < jy - tol:
        raise ConfigError(
            "inertia must satisfy the triangle inequality of principal moments "
            f"(J_a + J_b >= J_c for every axis), got {(jx, jy, jz)}"
        )
    return (jx, jy, jz)


def _moment(name: str, value: object) -> float:
    """A principal moment of inertia: a finite number > 0 [kg m^2], or a ConfigError naming
    ``name`` (an argument of :class:`AttitudeController`, not a setting)."""
    x = finite_float(value)
    if x is None or not x > 0.0:
        raise ConfigError(f"{name} must be finite and > 0 kg m^2, got {value!r}")
    return x


class AttitudeController:
    """MRP PD attitude controller (see the module docstring for the law).

    Parameters
    ----------
    gains : AttitudeGains
        Natural frequencies, damping ratios and the gyroscopic-compensation switch.
    inertia : sequence of 3 floats
        Principal moments of inertia ``(J_xx, J_yy, J_zz)`` about the body axes [kg m^2],
        finite, > 0 and satisfying the triangle inequality.

    Raises
    ------
    ConfigError
        If ``gains`` is not an :class:`AttitudeGains` or ``inertia`` is invalid.
    """

    __slots__ = ("_gyro", "_jd", "_kd", "_kp", "gains", "inertia")

    def __init__(self, gains: AttitudeGains, inertia: Sequence[float]) -> None:
        if not isinstance(gains, AttitudeGains):
            raise ConfigError(f"gains must be an AttitudeGains, got {type(gains).__name__}")
        self.gains = gains
        self.inertia = _inertia(inertia)
        wn = gains.wn
        zeta = gains.zeta
        j = self.inertia
        # Precomputed per-axis gains: tau_i = -kp_i sigma_e_i - kd_i omega_i (+ gyro term).
        self._kp = tuple(4.0 * wn[i] * wn[i] * j[i] for i in range(3))  # [N m]
        self._kd = tuple(2.0 * zeta[i] * wn[i] * j[i] for i in range(3))  # [N m s]
        # omega x (J omega) = ((Jz - Jy) wy wz, (Jx - Jz) wz wx, (Jy - Jx) wx wy)
        self._jd = (j[2] - j[1], j[0] - j[2], j[1] - j[0])
        self._gyro = gains.gyro_compensation

    @property
    def coefficients(
        self,
    ) -> tuple[Vec3, Vec3, Vec3, bool]:
        """``(kp, kd, jd, gyro)``: the per-axis gains of the law in the module docstring,
        ``tau_i = -kp_i sigma_e,i - kd_i omega_i (+ jd_i omega_j omega_k if gyro)``, with
        ``kp = 4 wn^2 J`` [N m], ``kd = 2 zeta wn J`` [N m s] and ``jd = (Jz - Jy, Jx - Jz,
        Jy - Jx)`` [kg m^2]; for code that fuses this law with others
        (``quadmpc.attitude.inner_loop``).
        """
        return self._kp, self._kd, self._jd, self._gyro  # type: ignore[return-value]

    def torque(
        self, sigma: Sequence[float], omega: Sequence[float], sigma_ref: Sequence[float]
    ) -> Vec3:
        """Body torque command for one inner-loop step.

        Parameters
        ----------
        sigma : sequence of 3 floats
            MRP of the body attitude ``R`` (body -> world), e.g. from ``mrp_from_quat``.
        omega : sequence of 3 floats
            Body angular velocity [rad/s], body frame (MuJoCo free joint ``qvel[3:6]``).
        sigma_ref : sequence of 3 floats
            MRP attitude set-point (body -> world), eq. (48); its rate is taken as zero.

        Returns
        -------
        tuple of 3 floats
            ``(tau_x, tau_y, tau_z)`` [N m], body frame.
        """
        e1, e2, e3 = mrp_error(sigma, sigma_ref)
        w1, w2, w3 = omega
        kp1, kp2, kp3 = self._kp
        kd1, kd2, kd3 = self._kd
        t1 = -kp1 * e1 - kd1 * w1
        t2 = -kp2 * e2 - kd2 * w2
        t3 = -kp3 * e3 - kd3 * w3
        if self._gyro:
            d1, d2, d3 = self._jd
            t1 += d1 * w2 * w3
            t2 += d2 * w3 * w1
            t3 += d3 * w1 * w2
        return (t1, t2, t3)
