"""MRP algebra of attitude/mrp.py against scipy's Rotation and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quadmpc.attitude.mrp import (
    mrp_compose,
    mrp_error,
    mrp_from_quat,
    mrp_kinematics,
    mrp_shadow,
    mrp_to_dcm,
    quat_from_mrp,
)

N_RANDOM = 300
finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
mrp_any = st.tuples(finite, finite, finite)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


def random_rotations(rng: np.random.Generator, n: int = N_RANDOM) -> Rotation:
    return Rotation.random(n, rng=rng)


def assert_same_mrp(a, b, atol: float = 1e-10) -> None:
    """Equal MRPs; on the switching surface |b| = 1 the two sets are both valid (a = -b)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    if abs(np.linalg.norm(b) - 1.0) < 1e-8 and np.allclose(a, -b, atol=atol):
        return
    np.testing.assert_allclose(a, b, atol=atol, rtol=0)


def assert_same_rotation(s_a, s_b, atol: float = 1e-10) -> None:
    np.testing.assert_allclose(
        Rotation.from_mrp(s_a).as_matrix(), Rotation.from_mrp(s_b).as_matrix(), atol=atol, rtol=0
    )


# --- quaternion <-> MRP -----------------------------------------------------------------------


def test_mrp_from_quat_matches_scipy(rng):
    for r in random_rotations(rng):
        q = r.as_quat(scalar_first=True)
        s = mrp_from_quat(*q)
        assert_same_mrp(s, r.as_mrp())
        # q and -q are the same rotation; the result is on the |sigma| <= 1 set either way.
        assert_same_mrp(mrp_from_quat(*(-q)), r.as_mrp())
        assert math.sqrt(sum(v * v for v in s)) <= 1.0 + 1e-15


def test_mrp_from_quat_needs_no_normalisation(rng):
    for r, k in zip(random_rotations(rng, 50), rng.uniform(0.01, 100.0, 50), strict=True):
        q = r.as_quat(scalar_first=True) * k
        assert_same_mrp(mrp_from_quat(*q), r.as_mrp())


def test_mrp_from_quat_analytic():
    # 90 deg about +z: q = (cos 45, 0, 0, sin 45), sigma = (0, 0, tan 22.5 deg).
    h = math.sqrt(0.5)
    np.testing.assert_allclose(mrp_from_quat(h, 0, 0, h), (0, 0, math.tan(math.pi / 8)))
    assert mrp_from_quat(1, 0, 0, 0) == (0.0, 0.0, 0.0)
    # 180 deg about x: |sigma| = 1 exactly.
    np.testing.assert_allclose(mrp_from_quat(0, 1, 0, 0), (1, 0, 0))


def test_mrp_from_quat_shadow_switch_at_w_negative():
    # A 200 deg rotation about +y: the 160 deg rotation about -y is the short set.
    q = (math.cos(math.radians(100)), 0.0, math.sin(math.radians(100)), 0.0)
    s = mrp_from_quat(*q)
    np.testing.assert_allclose(s, (0.0, -math.tan(math.radians(40)), 0.0), atol=1e-15)


def test_mrp_from_quat_zero_raises():
    with pytest.raises(ValueError, match="non-zero"):
        mrp_from_quat(0.0, 0.0, 0.0, 0.0)


@settings(max_examples=200, deadline=None)
@given(mrp_any)
def test_quat_from_mrp_matches_scipy(s):
    q = np.array(quat_from_mrp(s))
    q_ref = Rotation.from_mrp(s).as_quat(scalar_first=True)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    # Same rotation: q = +-q_ref.
    assert min(np.abs(q - q_ref).max(), np.abs(q + q_ref).max()) < 1e-10


def test_round_trip_quat_mrp_quat(rng):
    for r in random_rotations(rng):
        q = r.as_quat(scalar_first=True)
        q2 = np.array(quat_from_mrp(mrp_from_quat(*q)))
        assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-12
        assert q2[0] >= -1e-15  # from the |sigma| <= 1 set: w >= 0


@settings(max_examples=200, deadline=None)
@given(mrp_any)
def test_round_trip_mrp_quat_mrp(s):
    n = math.sqrt(sum(v * v for v in s))
    assume(abs(n - 1.0) > 1e-6)
    back = mrp_from_quat(*quat_from_mrp(s))
    expected = s if n < 1.0 else tuple(-v / (n * n) for v in s)
    np.testing.assert_allclose(back, expected, atol=1e-12 * max(1.0, 1.0 / max(n, 1e-300)))


# --- shadow set -------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(mrp_any)
def test_shadow_same_rotation(s):
    n = math.sqrt(sum(v * v for v in s))
    assume(n > 1e-3)
    sh = mrp_shadow(s)
    assert math.isclose(math.sqrt(sum(v * v for v in sh)), 1.0 / n, rel_tol=1e-12)
    assert_same_rotation(sh, s, atol=1e-9)
    np.testing.assert_allclose(mrp_shadow(sh), s, rtol=1e-12, atol=1e-15)


def test_shadow_of_zero_raises():
    with pytest.raises(ValueError, match="zero MRP"):
        mrp_shadow((0.0, 0.0, 0.0))


# --- DCM --------------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(mrp_any)
def test_dcm_matches_scipy_and_is_orthonormal(s):
    R = np.array(mrp_to_dcm(s))
    np.testing.assert_allclose(R, Rotation.from_mrp(s).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(R) - 1.0) < 1e-12


def test_dcm_maps_body_to_world():
    # 90 deg about world/body z: body x -> world y, body y -> world -x (v_world = R v_body).
    R = np.array(mrp_to_dcm((0.0, 0.0, math.tan(math.pi / 8))))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(R @ [0, 1, 0], [-1, 0, 0], atol=1e-15)
    # Tilt 30 deg about +y: body z (the thrust) leans towards world +x.
    R = np.array(mrp_to_dcm((0.0, math.tan(math.radians(30) / 4), 0.0)))
    np.testing.assert_allclose(R[:, 2], [0.5, 0.0, math.sqrt(3) / 2], atol=1e-15)


# --- composition and error --------------------------------------------------------------------


def test_compose_matches_scipy(rng):
    r1 = random_rotations(rng)
    r2 = random_rotations(rng)
    for a, b in zip(r1, r2, strict=True):
        s = mrp_compose(a.as_mrp(), b.as_mrp())
        assert_same_mrp(s, (b * a).as_mrp())  # a applied first, then b
        assert math.sqrt(sum(v * v for v in s)) <= 1.0 + 1e-14


@settings(max_examples=300, deadline=None)
@given(mrp_any, mrp_any)
def test_compose_any_sets_matches_scipy(a, b):
    s = mrp_compose(a, b)
    assert math.sqrt(sum(v * v for v in s)) <= 1.0 + 1e-12
    assert_same_rotation(s, (Rotation.from_mrp(b) * Rotation.from_mrp(a)).as_mrp(), atol=1e-9)


def test_compose_order_is_first_then_second():
    # First 90 deg about z, then 90 deg about x: body x -> y -> z.
    qz = (0.0, 0.0, math.tan(math.pi / 8))
    qx = (math.tan(math.pi / 8), 0.0, 0.0)
    R = np.array(mrp_to_dcm(mrp_compose(qz, qx)))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 0, 1], atol=1e-15)
    R_other = np.array(mrp_to_dcm(mrp_compose(qx, qz)))
    np.testing.assert_allclose(R_other @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_compose_singular_cases():
    # Two half turns about the same axis: identity (the direct formula is 0/0 there).
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    half = tuple(axis)  # |sigma| = 1: 180 deg
    np.testing.assert_allclose(mrp_compose(half, half), (0, 0, 0), atol=1e-15)
    # 179.9 deg twice: 359.8 deg = -0.2 deg about the axis.
    s = tuple(axis * math.tan(math.radians(179.9) / 4))
    np.testing.assert_allclose(
        mrp_compose(s, s), -axis * math.tan(math.radians(0.2) / 4), rtol=1e-9, atol=1e-15
    )
    # Identity leaves a rotation unchanged; a long rotation comes back as its short set.
    np.testing.assert_allclose(mrp_compose((0, 0, 0), (0.1, -0.2, 0.3)), (0.1, -0.2, 0.3))
    np.testing.assert_allclose(mrp_compose((2.0, 0, 0), (0, 0, 0)), (-0.5, 0, 0))


def test_error_matches_scipy(rng):
    r = random_rotations(rng)
    r_ref = random_rotations(rng)
    for a, b in zip(r, r_ref, strict=True):
        e = mrp_error(a.as_mrp(), b.as_mrp())
        assert_same_mrp(e, (b.inv() * a).as_mrp())
        # R_ref R_e = R
        np.testing.assert_allclose(
            b.as_matrix() @ np.array(mrp_to_dcm(e)), a.as_matrix(), atol=1e-12
        )
        assert math.sqrt(sum(v * v for v in e)) <= 1.0 + 1e-14


def test_error_zero_for_same_rotation_in_either_set(rng):
    for r in random_rotations(rng, 50):
        s = tuple(r.as_mrp())
        np.testing.assert_allclose(mrp_error(s, s), (0, 0, 0), atol=1e-15)
        np.testing.assert_allclose(mrp_error(mrp_shadow(s), s), (0, 0, 0), atol=1e-12)
        np.testing.assert_allclose(mrp_error(s, mrp_shadow(s)), (0, 0, 0), atol=1e-12)


def test_error_is_in_body_axes():
    # Body yawed by 90 deg, reference = body rolled additionally by 10 deg about the body x
    # axis: the error is -10 deg about body x (world y), not about world x.
    yaw = (0.0, 0.0, math.tan(math.pi / 8))
    roll = (math.tan(math.radians(10) / 4), 0.0, 0.0)
    ref = mrp_compose(roll, yaw)  # R_ref = R_yaw R_roll: roll about the body x
    e = mrp_error(yaw, ref)
    np.testing.assert_allclose(e, (-math.tan(math.radians(10) / 4), 0, 0), atol=1e-15)


# --- kinematics -------------------------------------------------------------------------------


def test_kinematics_matches_finite_difference(rng):
    h = 1e-6
    checked = 0
    for r0, w in zip(random_rotations(rng, 200), rng.normal(0, 3, (200, 3)), strict=True):
        s0 = r0.as_mrp()
        if np.linalg.norm(s0) > 0.95:  # keep clear of the shadow switch within +-h
            continue
        # Constant body rate: R(t) = R0 exp([w x] t), i.e. dR/dt = R [w x].
        s_plus = (r0 * Rotation.from_rotvec(w * h)).as_mrp()
        s_minus = (r0 * Rotation.from_rotvec(-w * h)).as_mrp()
        fd = (s_plus - s_minus) / (2 * h)
        np.testing.assert_allclose(mrp_kinematics(s0, w), fd, rtol=1e-6, atol=1e-7)
        checked += 1
    assert checked > 100


def test_kinematics_small_angle_and_shadow_consistency(rng):
    w = (0.3, -1.2, 2.0)
    # At the identity, sigma_dot = omega / 4.
    np.testing.assert_allclose(mrp_kinematics((0, 0, 0), w), np.array(w) / 4)
    # The shadow set obeys the same equation: d/dt of -s/|s|^2 from the chain rule.
    s = np.array([0.2, -0.4, 0.1])
    sd = np.array(mrp_kinematics(s, w))
    n2 = s @ s
    shadow_dot = -sd / n2 + 2 * (s @ sd) * s / n2**2
    np.testing.assert_allclose(mrp_kinematics(mrp_shadow(s), w), shadow_dot, rtol=1e-12)
