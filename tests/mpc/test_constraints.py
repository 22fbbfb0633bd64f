"""The thrust pyramid of Sec. 3.2.1, eq. (18)-(29), against the paper and the true cone."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadmpc.errors import ConfigError
from quadmpc.mpc.constraints import input_constraints, stacked_constraints, thrust_pyramid

PHI, FMIN, FMAX = math.radians(10.0), 2.0, 10.0


def test_pyramid_equals_eq_25_26():
    Lambda, lam = thrust_pyramid(PHI, FMIN, FMAX)
    c = math.sqrt(2) / 2 * math.tan(PHI)
    expected = np.array(
        [[-1, 0, -c], [1, 0, -c], [0, -1, -c], [0, 1, -c], [0, 0, -1], [0, 0, 1]], dtype=float
    )
    np.testing.assert_allclose(Lambda, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(lam, [0, 0, 0, 0, -FMIN, FMAX * math.cos(PHI)], atol=1e-15)


def test_input_constraints_eq_27_29_are_the_same_set():
    rng = np.random.default_rng(3)
    Lambda, lam = thrust_pyramid(PHI, FMIN, FMAX)
    m, g = 1.3, 9.81
    Lb, lb = input_constraints(Lambda, lam, m, g)
    np.testing.assert_allclose(Lb, m * Lambda)
    for u in rng.normal(scale=3.0, size=(500, 3)):
        f = m * (u + np.array([0, 0, g]))
        assert np.all(Lambda @ f <= lam) == np.all(Lb @ u <= lb)


def test_stacked_constraints_eq_44():
    """S Du <= lam_bar_M - L u(k-1) holds iff every predicted u(k+j) is in the set (eq. 40-42)."""
    rng = np.random.default_rng(4)
    Lb, lb = input_constraints(*thrust_pyramid(PHI, FMIN, FMAX), 1.0, 9.81)
    M = 5
    S, lbM, L = stacked_constraints(Lb, lb, M)
    for _ in range(200):
        u_prev, du = rng.normal(scale=0.5, size=3), rng.normal(scale=0.5, size=(M, 3))
        u = u_prev + np.cumsum(du, axis=0)
        lhs = S @ du.reshape(-1) <= lbM - L @ u_prev
        rhs = np.concatenate([Lb @ uj <= lb for uj in u])
        np.testing.assert_array_equal(lhs, rhs)


def _true_constraints_hold(f, phi_max, f_min, f_max, tol=1e-9):
    # math.hypot scales: np.linalg.norm([0, 0, 1.6e-162]) is 2.2e-162 (x^2 is subnormal there),
    # which made a hypothesis example near f = 0 fail on the reference, not on the pyramid
    n = math.hypot(*(float(v) for v in f))
    return (
        n >= f_min - tol and n <= f_max + tol and f[2] >= (math.cos(phi_max) - tol) * n
    )  # eq. (14), (16)


@settings(max_examples=300, deadline=None)
@given(
    facets=st.sampled_from([4, 6, 8, 16]),
    phi_deg=st.floats(1.0, 60.0),
    f_min=st.floats(0.0, 5.0),
    span=st.floats(1.0, 20.0),
    a=st.floats(0.0, 1.0),
    b=st.floats(0.0, 1.0),
    c=st.floats(0.0, 1.0),
)
def test_every_thrust_in_linear_set_satisfies_problem_1(facets, phi_deg, f_min, span, a, b, c):
    """Any point of the pyramid meets tilt <= phi_max and f_min <= |f| <= f_max (Problem 1)."""
    phi = math.radians(phi_deg)
    f_max = (f_min + span) / math.cos(phi)
    Lambda, lam = thrust_pyramid(phi, f_min, f_max, facets)
    # a point of the set: f_z in [f_min, f_max cos phi], horizontal part scaled into the polygon
    fz = f_min + a * (f_max * math.cos(phi) - f_min)
    ang = 2 * math.pi * b
    d = np.array([math.cos(ang), math.sin(ang), 0.0])
    # largest horizontal radius along d that stays in the polygon at this f_z
    side = Lambda[:facets]
    dots = side[:, :2] @ d[:2]
    slope = -side[0, 2]
    rmax = min(slope * fz / dd for dd in dots if dd > 1e-12)
    f = np.array([c * rmax * d[0], c * rmax * d[1], fz])
    assert np.all(Lambda @ f <= lam + 1e-9)
    assert _true_constraints_hold(f, phi, f_min, f_max)


@settings(max_examples=200, deadline=None)
@given(
    facets=st.sampled_from([4, 6, 8, 16]),
    fx=st.floats(-10, 10),
    fy=st.floats(-10, 10),
    fz=st.floats(-2, 15),
)
def test_random_thrust_inside_linear_set_is_inside_the_cone(facets, fx, fy, fz):
    f = np.array([fx, fy, fz])
    Lambda, lam = thrust_pyramid(PHI, FMIN, FMAX, facets)
    if np.all(Lambda @ f <= lam):
        assert _true_constraints_hold(f, PHI, FMIN, FMAX)


def test_usable_share_of_cone_grows_with_facets():
    """Monte Carlo share of the true cone piece that the linear set keeps, per facet count."""
    rng = np.random.default_rng(11)
    phi, f_min, f_max = math.radians(12.0), 2.0, 13.0
    # sample the true set: uniform in a box, keep those meeting Problem 1 with f_z <= f_max cos
    pts = rng.uniform([-3, -3, f_min], [3, 3, f_max], size=(200_000, 3))
    n = np.linalg.norm(pts, axis=1)
    true = (n >= f_min) & (n <= f_max) & (pts[:, 2] >= math.cos(phi) * n)
    shares = []
    for facets in (4, 6, 8, 16):
        Lambda, lam = thrust_pyramid(phi, f_min, f_max, facets)
        inside = np.all(pts @ Lambda.T <= lam, axis=1)
        assert not np.any(inside & ~true), "the linear set left the true set"
        shares.append(inside.sum() / true.sum())
    assert all(b > a for a, b in itertools.pairwise(shares)), shares
    # the square keeps 2/pi of each cross-section disc at most
    assert shares[0] < 2 / math.pi + 0.01


def test_single_axis_tilt_cap_of_the_square():
    """Decision 2: along one axis the square caps the tilt at atan(tan(phi_max)/sqrt(2))."""
    Lambda, lam = thrust_pyramid(PHI, FMIN, FMAX)
    fz = 9.81
    fx = math.sqrt(2) / 2 * math.tan(PHI) * fz
    assert np.all(Lambda @ np.array([fx, 0, fz]) <= lam + 1e-12)
    assert not np.all(Lambda @ np.array([fx * 1.001, 0, fz]) <= lam)
    assert math.degrees(math.atan2(fx, fz)) == pytest.approx(7.1, abs=0.05)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(phi_max=math.radians(90)), "phi_max"),
        (dict(phi_max=-0.1), "phi_max"),
        (dict(f_min=-1.0), "f_min"),
        (dict(f_min=9.9), "f_min"),
        (dict(facets=2), "facets"),
    ],
)
def test_pyramid_rejects_bad_arguments(kwargs, match):
    args = dict(phi_max=PHI, f_min=FMIN, f_max=FMAX, facets=4) | kwargs
    with pytest.raises(ConfigError, match=match):
        thrust_pyramid(**args)
