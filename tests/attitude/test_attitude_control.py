"""MRP PD attitude loop (attitude/control.py) in closed loop with an independent rigid body.

The plant here is the test's own: quaternion kinematics ``q_dot = q (x) (0, omega) / 2`` and
Euler's equation ``J omega_dot = tau - omega x (J omega)``, RK4 with 0.25 ms steps; the
controller runs at 1 kHz with its torque held between samples, as in the simulator. The
controller sees the MRP from scipy (``Rotation.as_mrp``), not from the package.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadmpc.attitude.control import AttitudeController, AttitudeGains
from quadmpc.errors import ConfigError

J = (0.0082, 0.0095, 0.0149)  # kg m^2, a 1 kg 450-class frame (slightly asymmetric on purpose)
DT_CTRL = 1e-3
SUBSTEPS = 4


def _deriv(x, tau, Jv):
    """Rigid body: q_dot = q (x) (0, omega) / 2, J omega_dot = tau - omega x (J omega)."""
    qw, qx, qy, qz, wx, wy, wz = x
    jx, jy, jz = Jv
    return (
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        (tau[0] - (wy * jz * wz - wz * jy * wy)) / jx,
        (tau[1] - (wz * jx * wx - wx * jz * wz)) / jy,
        (tau[2] - (wx * jy * wy - wy * jx * wx)) / jz,
    )


def _axpy(x, a, d):
    return tuple(xi + a * di for xi, di in zip(x, d, strict=True))


def simulate(ctrl, ref_at, T, q0=(1.0, 0.0, 0.0, 0.0), w0=(0.0, 0.0, 0.0), inertia=J):
    """Closed loop; returns times [s], quaternions (w, x, y, z) and body rates, after each step."""
    x = (*map(float, q0), *map(float, w0))
    h = DT_CTRL / SUBSTEPS
    n = round(T / DT_CTRL)
    ts, qs, ws = np.empty(n), np.empty((n, 4)), np.empty((n, 3))
    for k in range(n):
        sigma = tuple(Rotation.from_quat(x[:4], scalar_first=True).as_mrp())
        tau = ctrl.torque(sigma, x[4:], ref_at(k * DT_CTRL))
        for _ in range(SUBSTEPS):
            k1 = _deriv(x, tau, inertia)
            k2 = _deriv(_axpy(x, 0.5 * h, k1), tau, inertia)
            k3 = _deriv(_axpy(x, 0.5 * h, k2), tau, inertia)
            k4 = _deriv(_axpy(x, h, k3), tau, inertia)
            x = tuple(
                xi + h / 6 * (a + 2 * b + 2 * c + d)
                for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)
            )
            nq = math.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2 + x[3] ** 2)
            x = (x[0] / nq, x[1] / nq, x[2] / nq, x[3] / nq, *x[4:])
        ts[k], qs[k], ws[k] = (k + 1) * DT_CTRL, x[:4], x[4:]
    return ts, qs, ws


def tilt_deg(qs: np.ndarray) -> np.ndarray:
    """Angle between body z and world z [deg]: R_zz = 1 - 2 (x^2 + y^2)."""
    rzz = 1.0 - 2.0 * (qs[:, 1] ** 2 + qs[:, 2] ** 2)
    return np.degrees(np.arccos(np.clip(rzz, -1.0, 1.0)))


def tilt_mrp(phi_deg: float, azimuth: float) -> tuple[float, float, float]:
    """MRP of a pure tilt by phi about the horizontal axis at `azimuth` (eq. 48)."""
    t = math.tan(math.radians(phi_deg) / 4)
    return (t * math.cos(azimuth), t * math.sin(azimuth), 0.0)


def settling_time(ts, y, target, band):
    outside = np.nonzero(np.abs(y - target) > band)[0]
    return 0.0 if outside.size == 0 else ts[outside[-1]]


# --- closed loop ------------------------------------------------------------------------------


def test_step_10deg_no_overshoot_and_settles():
    ctrl = AttitudeController(AttitudeGains(), J)
    ref = tilt_mrp(10.0, math.radians(30))
    ts, qs, _ = simulate(ctrl, lambda t: ref, 0.6)
    tilt = tilt_deg(qs)
    assert tilt.max() <= 10.0 + 0.05
    assert settling_time(ts, tilt, 10.0, 0.02 * 10.0) < 0.3
    # Converged onto the set-point, not only onto its tilt.
    err = Rotation.from_mrp(ref).inv() * Rotation.from_quat(qs[-1], scalar_first=True)
    assert err.magnitude() < math.radians(0.01)


def test_small_step_is_the_critically_damped_second_order_response():
    # Linear regime: theta(t) = theta_ref (1 - (1 + wn t) exp(-wn t)) for zeta = 1.
    wn = 25.0
    ctrl = AttitudeController(AttitudeGains(wn=wn, zeta=1.0), J)
    ref = tilt_mrp(1.0, 0.0)
    ts, qs, _ = simulate(ctrl, lambda t: ref, 0.4)
    analytic = 1.0 * (1.0 - (1.0 + wn * ts) * np.exp(-wn * ts))
    # Torque held over 1 ms lags the continuous law by ~0.5 ms: a few 1e-3 deg.
    np.testing.assert_allclose(tilt_deg(qs), analytic, atol=0.01)


def test_underdamped_gains_overshoot_as_predicted():
    # The no-overshoot claim relies on zeta >= 1; zeta = 0.5 overshoots a step by the
    # textbook exp(-pi zeta / sqrt(1 - zeta^2)) = 16.3 %.
    zeta = 0.5
    ctrl = AttitudeController(AttitudeGains(wn=25.0, zeta=zeta), J)
    ref = tilt_mrp(2.0, 1.0)
    _, qs, _ = simulate(ctrl, lambda t: ref, 0.5)
    expected = 2.0 * (1.0 + math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)))
    assert tilt_deg(qs).max() == pytest.approx(expected, abs=0.03)


def test_staircase_set_points_never_exceed_their_bound():
    # The MPC steps the set-point every 50 ms; with zeta = 1 the tilt is an average of past
    # set-points, so it must stay below phi_max (here 10 deg) however the steps go, also with
    # a heading that changes at the same time (yaw composed after the tilt, decision 12).
    rng = np.random.default_rng(7)
    ctrl = AttitudeController(AttitudeGains(), J)
    n_steps, period = 20, 0.05
    worst = 0.0
    for _ in range(8):
        phis = np.where(rng.random(n_steps) < 0.6, 10.0, rng.uniform(0.0, 10.0, n_steps))
        azs = rng.uniform(0.0, 2 * math.pi, n_steps)
        yaws = rng.uniform(-0.3, 0.3, n_steps)
        refs = [
            tuple((Rotation.from_mrp(tilt_mrp(p, a)) * Rotation.from_euler("z", y)).as_mrp())
            for p, a, y in zip(phis, azs, yaws, strict=True)
        ]

        def ref_at(t, refs=refs):
            return refs[min(int(t / period), n_steps - 1)]

        _, qs, _ = simulate(ctrl, ref_at, n_steps * period)
        worst = max(worst, tilt_deg(qs).max())
    assert worst <= 10.0 + 0.05
    assert worst > 8.0  # the staircase did push the tilt towards the bound


def test_large_angle_error_converges_via_shadow_set():
    axis = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    ref = tuple(axis * math.tan(math.radians(170) / 4))
    for gains in (AttitudeGains(), AttitudeGains(wn=25.0, gyro_compensation=False)):
        ctrl = AttitudeController(gains, J)
        _, qs, ws = simulate(ctrl, lambda t: ref, 3.0, w0=(3.0, -2.0, 5.0))
        err = Rotation.from_mrp(ref).inv() * Rotation.from_quat(qs[-1], scalar_first=True)
        assert err.magnitude() < 1e-6
        assert np.abs(ws[-1]).max() < 1e-5


def test_turns_the_short_way_round():
    # A 190 deg set-point about a is a 170 deg turn about -a: the first torque points along -a.
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    ref = tuple(axis * math.tan(math.radians(190) / 4))  # the long (|sigma| > 1) set
    ctrl = AttitudeController(AttitudeGains(wn=20.0, gyro_compensation=False), (0.01,) * 3)
    tau = np.array(ctrl.torque((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), ref))
    np.testing.assert_allclose(tau / np.linalg.norm(tau), -axis, atol=1e-12)


# --- the law itself ---------------------------------------------------------------------------


def test_zero_error_and_zero_rate_give_zero_torque():
    ctrl = AttitudeController(AttitudeGains(gyro_compensation=False), J)
    assert ctrl.torque((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)
    s = Rotation.from_euler("xyz", [0.4, -0.2, 1.0]).as_mrp()
    tau = ctrl.torque(tuple(s), (0.0, 0.0, 0.0), tuple(s))
    np.testing.assert_allclose(tau, (0, 0, 0), atol=1e-15)
    # The same rotation given as the shadow set is no error either.
    shadow = tuple(-s / (s @ s))
    np.testing.assert_allclose(ctrl.torque(tuple(s), (0, 0, 0), shadow), (0, 0, 0), atol=1e-13)


def test_pd_and_gyro_terms():
    wn, zeta = (20.0, 22.0, 9.0), 1.2
    on = AttitudeController(AttitudeGains(wn=wn, zeta=zeta), J)
    off = AttitudeController(AttitudeGains(wn=wn, zeta=zeta, gyro_compensation=False), J)
    Jv, wv = np.array(J), np.array(wn)
    # Error of a small rotation about body x: tau = -4 wn^2 J tan(theta/4) on x only.
    th = math.radians(3)
    tau = off.torque((math.tan(th / 4), 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(tau, (-4 * wn[0] ** 2 * J[0] * math.tan(th / 4), 0, 0), rtol=1e-14)
    # Rate damping and the gyroscopic term.
    omega = np.array([1.5, -2.0, 4.0])
    tau_off = np.array(off.torque((0, 0, 0), tuple(omega), (0, 0, 0)))
    np.testing.assert_allclose(tau_off, -2 * zeta * wv * Jv * omega, rtol=1e-14)
    tau_on = np.array(on.torque((0, 0, 0), tuple(omega), (0, 0, 0)))
    np.testing.assert_allclose(tau_on - tau_off, np.cross(omega, Jv * omega), rtol=1e-12)


# --- parameters -------------------------------------------------------------------------------


def test_gains_defaults_and_normalisation():
    g = AttitudeGains()
    assert g.wn == (25.0, 25.0, 10.0)
    assert g.zeta == (1.0, 1.0, 1.0)
    assert g.gyro_compensation is True
    assert AttitudeGains(wn=30, zeta=[1, 1.5, 2]).wn == (30.0, 30.0, 30.0)
    assert AttitudeGains(wn=30, zeta=[1, 1.5, 2]).zeta == (1.0, 1.5, 2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.wn = (1.0, 1.0, 1.0)  # type: ignore[misc]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"wn": 0.0}, r"wn\[0\] must be finite and > 0 rad/s"),
        ({"wn": (25.0, -1.0, 10.0)}, r"wn\[1\] must be finite and > 0 rad/s"),
        ({"wn": (25.0, 25.0, math.inf)}, r"wn\[2\] must be finite and > 0 rad/s"),
        ({"wn": (25.0, 25.0)}, r"wn must have 1 or 3 entries"),
        ({"wn": "fast"}, r"wn must be a finite number > 0 rad/s"),
        ({"wn": None}, r"wn must be a finite number > 0 rad/s"),
        ({"zeta": math.nan}, r"zeta\[0\] must be finite and > 0"),
        ({"zeta": -0.5}, r"zeta\[0\] must be finite and > 0"),
        ({"zeta": True}, r"zeta must be a finite number > 0"),
        ({"gyro_compensation": 1}, r"gyro_compensation must be a bool"),
    ],
)
def test_gains_validation(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        AttitudeGains(**kwargs)


@pytest.mark.parametrize(
    ("inertia", "match"),
    [
        ((0.01, 0.01), r"inertia must have 3 entries"),
        (0.01, r"inertia must be 3 principal moments"),
        ((0.01, 0.0, 0.02), r"inertia\[1\] must be finite and > 0 kg m\^2"),
        ((0.01, math.nan, 0.02), r"inertia\[1\] must be finite and > 0 kg m\^2"),
        ((0.01, 0.01, 0.03), r"inertia must satisfy the triangle inequality"),
    ],
)
def test_inertia_validation(inertia, match):
    with pytest.raises(ConfigError, match=match):
        AttitudeController(AttitudeGains(), inertia)


def test_gains_type_is_checked():
    with pytest.raises(ConfigError, match="gains must be an AttitudeGains"):
        AttitudeController({"wn": 25.0}, J)  # type: ignore[arg-type]
