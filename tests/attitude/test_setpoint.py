"""Thrust and attitude set-point of Sec. 3.4 (eq. 45-48) against scipy and analytic facts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quadmpc.attitude.setpoint import XY_EPS, ThrustSetpoint, thrust_setpoint
from quadmpc.errors import ConfigError

M, G = 1.0, 9.81
acc = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)
up = st.floats(-9.0, 20.0, allow_nan=False, allow_infinity=False)  # uz + g > 0
yaw_angle = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


def body_axes(m_ref) -> np.ndarray:
    """Columns: body x, y, z in the world frame (scipy's reading of the MRP)."""
    return Rotation.from_mrp(m_ref).as_matrix()


def test_hover_is_identity():
    sp = thrust_setpoint(0.0, 0.0, 0.0, M, G)
    assert isinstance(sp, ThrustSetpoint)
    assert sp.f == pytest.approx(M * G)
    assert sp.f_vec == (0.0, 0.0, M * G)
    assert sp.phi == 0.0
    assert sp.e == (0.0, 0.0, 0.0)
    assert sp.m_ref == (0.0, 0.0, 0.0)


def test_eq45_46_thrust_vector_and_magnitude():
    sp = thrust_setpoint(1.0, -2.0, 0.5, 1.5, G)
    np.testing.assert_allclose(sp.f_vec, (1.5, -3.0, 1.5 * (0.5 + G)), rtol=1e-15)
    assert sp.f == pytest.approx(1.5 * math.sqrt(1 + 4 + (0.5 + G) ** 2), rel=1e-15)


@settings(max_examples=300, deadline=None)
@given(acc, acc, up, st.floats(0.1, 5.0))
def test_body_z_along_thrust_and_phi_eq2(ux, uy, uz, mass):
    sp = thrust_setpoint(ux, uy, uz, mass, G)
    f = np.array(sp.f_vec)
    R = body_axes(sp.m_ref)
    np.testing.assert_allclose(R[:, 2], f / np.linalg.norm(f), atol=1e-12)
    assert sp.phi == pytest.approx(np.arccos(np.clip(f[2] / np.linalg.norm(f), -1, 1)), abs=1e-7)
    # eq. (48): the rotation angle of m_ref is phi, so |m_ref| = tan(phi/4) <= 1.
    assert np.linalg.norm(sp.m_ref) == pytest.approx(math.tan(sp.phi / 4), abs=1e-15)
    assert Rotation.from_mrp(sp.m_ref).magnitude() == pytest.approx(sp.phi, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(acc, acc, up)
def test_eq47_axis_is_horizontal_and_perpendicular(ux, uy, uz):
    sp = thrust_setpoint(ux, uy, uz, M, G)
    if math.hypot(sp.f_vec[0], sp.f_vec[1]) <= XY_EPS * sp.f:
        assert sp.e == (0.0, 0.0, 0.0)
        return
    e = np.array(sp.e)
    assert e[2] == 0.0
    assert np.linalg.norm(e) == pytest.approx(1.0, abs=1e-15)
    assert e @ np.array(sp.f_vec) == pytest.approx(0.0, abs=1e-12)
    # e = z x f_xy (right-handed), hence e x z = f_xy / |f_xy|.
    fxy = np.array([sp.f_vec[0], sp.f_vec[1], 0.0])
    assert np.cross(e, [0, 0, 1]) @ fxy > 0


def test_tilt_towards_positive_x():
    # u = (g tan 10deg, 0, 0): thrust leans 10 deg towards +x, a rotation about +y (eq. 47).
    sp = thrust_setpoint(G * math.tan(math.radians(10)), 0.0, 0.0, M, G)
    assert sp.phi == pytest.approx(math.radians(10), abs=1e-15)
    np.testing.assert_allclose(sp.e, (0.0, 1.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(sp.m_ref, (0.0, math.tan(math.radians(10) / 4), 0.0), atol=1e-16)


def test_tilt_is_the_smallest_rotation():
    # Pure tilt (decision 12): the rotation axis is horizontal (no heading component).
    sp = thrust_setpoint(3.0, 4.0, 1.0, M, G)
    assert sp.m_ref[2] == 0.0
    rv = Rotation.from_mrp(sp.m_ref).as_rotvec()
    assert rv[2] == pytest.approx(0.0, abs=1e-15)


def test_fxy_zero_gives_identity_decision_11():
    for uz in (-5.0, 0.0, 3.0):
        sp = thrust_setpoint(0.0, 0.0, uz, M, G)
        assert sp.m_ref == (0.0, 0.0, 0.0)
        assert sp.e == (0.0, 0.0, 0.0)
        assert sp.phi == 0.0
    # Below the threshold (round-off level), still the identity, and continuous with above.
    f = M * G
    tiny = 0.5 * XY_EPS * f
    sp = thrust_setpoint(tiny, 0.0, 0.0, M, G)
    assert sp.m_ref == (0.0, 0.0, 0.0)
    above = thrust_setpoint(4 * XY_EPS * f, 0.0, 0.0, M, G)
    assert np.linalg.norm(above.m_ref) < 1e-11


def test_thrust_pointing_down_and_free_fall_do_not_raise():
    sp = thrust_setpoint(0.0, 0.0, -2 * G, M, G)  # f_z = -g: thrust straight down
    assert sp.phi == pytest.approx(math.pi)
    np.testing.assert_allclose(body_axes(sp.m_ref)[:, 2], (0, 0, -1), atol=1e-15)
    sp = thrust_setpoint(0.0, 0.0, -G, M, G)  # f = 0
    assert sp.f == 0.0
    assert sp.phi == 0.0
    assert sp.m_ref == (0.0, 0.0, 0.0)


@settings(max_examples=200, deadline=None)
@given(acc, acc, up, yaw_angle)
def test_yaw_keeps_body_z_and_turns_heading_decision_12(ux, uy, uz, psi):
    tilt = thrust_setpoint(ux, uy, uz, M, G)
    yawed = thrust_setpoint(ux, uy, uz, M, G, yaw=psi)
    R_t = body_axes(tilt.m_ref)
    R_y = body_axes(yawed.m_ref)
    assert np.linalg.norm(yawed.m_ref) <= 1.0 + 1e-12
    np.testing.assert_allclose(R_y[:, 2], R_t[:, 2], atol=1e-10)
    # Body x turned by psi about the thrust axis: R_y = R_t R_z(psi).
    np.testing.assert_allclose(R_y, R_t @ Rotation.from_euler("z", psi).as_matrix(), atol=1e-10)
    assert (yawed.f, yawed.phi, yawed.e) == (tilt.f, tilt.phi, tilt.e)


def test_yaw_at_hover_is_a_heading():
    sp = thrust_setpoint(0.0, 0.0, 0.0, M, G, yaw=math.radians(30))
    R = body_axes(sp.m_ref)
    np.testing.assert_allclose(
        R[:, 0], (math.cos(math.pi / 6), math.sin(math.pi / 6), 0), atol=1e-15
    )


def test_zero_yaw_is_exactly_eq48():
    ux, uy, uz = 1.3, -0.7, 0.4
    a = thrust_setpoint(ux, uy, uz, M, G)
    b = thrust_setpoint(ux, uy, uz, M, G, yaw=0.0)
    assert a.m_ref == b.m_ref
    t = math.tan(a.phi / 4)
    assert a.m_ref == (t * a.e[0], t * a.e[1], 0.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mass": 0.0}, r"mass must be finite and > 0 kg"),
        ({"mass": -1.0}, r"mass must be finite and > 0 kg"),
        ({"mass": math.nan}, r"mass must be finite and > 0 kg"),
        ({"g": 0.0}, r"g must be finite and > 0 m/s\^2"),
        ({"g": math.inf}, r"g must be finite and > 0 m/s\^2"),
        ({"yaw": math.nan}, r"yaw must be a finite angle"),
    ],
)
def test_validation(kwargs, match):
    args = {"mass": M, "g": G, "yaw": 0.0} | kwargs
    with pytest.raises(ConfigError, match=match):
        thrust_setpoint(0.1, 0.2, 0.3, **args)


@pytest.mark.parametrize(
    "u",
    [
        (math.nan, 0.0, 0.0),
        (0.0, math.nan, 0.0),
        (0.0, 0.0, math.nan),
        (math.inf, 0.0, 0.0),
        (0.0, -math.inf, 0.0),
        (0.0, 0.0, math.inf),
        (1e308, 1e308, 0.0),  # finite, but m u overflows
    ],
)
def test_non_finite_input_never_becomes_a_valid_setpoint(u):
    """Audit defect 9: thrust_setpoint(nan, 0, 0, 1, 9.81) returned the identity (phi = 0)."""
    with pytest.raises(ValueError, match=r"u must be finite|overflows"):
        thrust_setpoint(*u, 2.0, 9.81)
