"""Mixer (attitude/mixer.py): allocation against rigid-body statics, desaturation against LPs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from quadmpc.attitude.mixer import Mixer, MixerGeometry
from quadmpc.errors import ConfigError

ARM = 0.225  # m, 450-class frame
A45 = ARM / math.sqrt(2.0)
K = 0.0383  # m
T_MIN, T_MAX = 0.0, 5.886  # N
G = 9.81


def x_geometry(offset=(0.0, 0.0), k_scale=(1.0, 1.0, 1.0, 1.0), t_min=T_MIN, t_max=T_MAX):
    """X quad, rotors at 45/135/225/315 deg, yaw coefficients alternating +K, -K."""
    ox, oy = offset
    xy = [
        (A45 - ox, A45 - oy),
        (-A45 - ox, A45 - oy),
        (-A45 - ox, -A45 - oy),
        (A45 - ox, -A45 - oy),
    ]
    ks = [K * k_scale[0], -K * k_scale[1], K * k_scale[2], -K * k_scale[3]]
    return MixerGeometry(rotor_xy=tuple(xy), yaw_coefficients=tuple(ks), t_min=t_min, t_max=t_max)


SYMMETRIC = x_geometry()
# Centre of mass off the middle and unequal yaw coefficients: collective shares are unequal.
SKEWED = x_geometry(offset=(0.012, -0.02), k_scale=(1.0, 0.9, 1.1, 1.05), t_min=0.2)
GEOMETRIES = {"symmetric": SYMMETRIC, "skewed": SKEWED}


def statics_matrix(geom: MixerGeometry) -> np.ndarray:
    """Columns: (f, tau) of a unit thrust of each rotor, from r x F + k F z (independent of A)."""
    cols = []
    for (x, y), k in zip(geom.rotor_xy, geom.yaw_coefficients, strict=True):
        force = np.array([0.0, 0.0, 1.0])
        tau = np.cross([x, y, 0.0], force) + k * force
        cols.append([force[2], *tau])
    return np.array(cols).T


def lp_max(objective, A_eq, b_eq, bounds, A_ub=None, b_ub=None):
    """max objective @ v subject to A_eq v = b_eq, A_ub v <= b_ub and bounds (scipy HiGHS).

    Solved at 1e-10 first. The mixer's output can sit exactly on a face of the feasible set (it
    is the optimum of the step before), where 1e-10 of round-off decides feasibility: then the
    LP is solved again at HiGHS's default tolerance (1e-7), still far below the assertions'.
    """
    tight = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
    for options in (tight, None):
        res = linprog(
            -np.asarray(objective),
            A_ub=A_ub,
            b_ub=b_ub,
            A_eq=A_eq,
            b_eq=b_eq,
            bounds=bounds,
            method="highs",
            options=options,
        )
        if res.status != 2:  # 2: infeasible
            break
    assert res.status == 0, res.message
    return -res.fun


# --- geometry ---------------------------------------------------------------------------------


def test_allocation_matrix_matches_statics():
    for geom in GEOMETRIES.values():
        np.testing.assert_allclose(geom.allocation_matrix(), statics_matrix(geom), atol=1e-15)


def test_geometry_is_frozen_and_normalised():
    g = MixerGeometry(
        rotor_xy=[[0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1], [0.1, -0.1]],
        yaw_coefficients=[0.01, -0.01, 0.01, -0.01],
        t_min=0,
        t_max=5,
    )
    assert g.rotor_xy == ((0.1, 0.1), (-0.1, 0.1), (-0.1, -0.1), (0.1, -0.1))
    assert g.yaw_coefficients == (0.01, -0.01, 0.01, -0.01)
    assert isinstance(g.t_min, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.t_max = 6.0  # type: ignore[misc]


GOOD_XY = SYMMETRIC.rotor_xy
GOOD_K = SYMMETRIC.yaw_coefficients


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rotor_xy": GOOD_XY[:3]}, r"rotor_xy must be 4 to 64 \(x, y\) pairs in m"),
        ({"rotor_xy": (*GOOD_XY[:3], (0.1,))}, r"rotor_xy must be 4 to 64 \(x, y\) pairs in m"),
        ({"rotor_xy": 3.0}, r"rotor_xy must be 4 to 64 \(x, y\) pairs in m"),
        (
            {"rotor_xy": (*GOOD_XY[:3], (0.1, math.nan))},
            r"rotor_xy\[3\]\[1\] must be a finite number \[m\]",
        ),
        ({"yaw_coefficients": GOOD_K[:3]}, r"yaw_coefficients must have 4 entries"),
        ({"yaw_coefficients": (*GOOD_K[:3], math.inf)}, r"yaw_coefficients\[3\] must be a finite"),
        ({"t_min": 5.886}, r"t_max must be > t_min"),
        ({"t_max": -1.0}, r"t_max must be > t_min"),
        ({"t_min": math.nan}, r"t_min must be a finite number \[N\]"),
        # Equal yaw coefficients: the yaw row is a multiple of the thrust row.
        ({"yaw_coefficients": (K, K, K, K)}, r"allocation matrix must have rank 4"),
        # All four rotors on one line: no pitch authority.
        ({"rotor_xy": ((0.1, 0.1), (0.1, -0.1), (0.1, 0.2), (0.1, -0.2))}, r"rank 4"),
        # Centre of mass outside the rotor square: some rotor must pull down to hover.
        (
            {"rotor_xy": tuple((x + 0.3, y) for x, y in GOOD_XY)},
            r"share of the collective thrust .* must be > 0",
        ),
    ],
)
def test_geometry_validation(kwargs, match):
    args = {"rotor_xy": GOOD_XY, "yaw_coefficients": GOOD_K, "t_min": T_MIN, "t_max": T_MAX}
    with pytest.raises(ConfigError, match=match):
        MixerGeometry(**(args | kwargs))


def test_geometry_validation_empty_collective_range():
    # Unequal shares and a narrow thrust band: no collective gives zero torque.
    with pytest.raises(ConfigError, match=r"t_min, t_max: no collective thrust gives zero torque"):
        x_geometry(offset=(0.03, 0.0), t_min=5.5, t_max=5.886)


def test_mixer_needs_a_geometry():
    with pytest.raises(ConfigError, match="geometry must be a MixerGeometry"):
        Mixer({"t_min": 0.0})  # type: ignore[arg-type]


# --- unsaturated ------------------------------------------------------------------------------


def test_hover_gives_equal_thrusts():
    t1, t2, t3, t4, sat = Mixer(SYMMETRIC).mix(G, 0.0, 0.0, 0.0)
    assert not sat
    np.testing.assert_allclose((t1, t2, t3, t4), [G / 4] * 4, rtol=1e-15)


def test_torque_signs_on_the_x_quad():
    # Positive roll torque: the rotors at +y (1, 2) push harder; positive pitch: those at -x.
    mixer = Mixer(SYMMETRIC)
    t = np.array(mixer.mix(G, 0.2, 0.0, 0.0)[:4])
    assert t[0] > G / 4 and t[1] > G / 4 and t[2] < G / 4 and t[3] < G / 4
    t = np.array(mixer.mix(G, 0.0, 0.2, 0.0)[:4])
    assert t[1] > G / 4 and t[2] > G / 4 and t[0] < G / 4 and t[3] < G / 4
    t = np.array(mixer.mix(G, 0.0, 0.0, 0.05)[:4])
    assert t[0] > G / 4 and t[2] > G / 4  # k > 0 rotors


@pytest.mark.parametrize("name", GEOMETRIES)
def test_round_trip_within_limits(name):
    geom = GEOMETRIES[name]
    mixer = Mixer(geom)
    A = statics_matrix(geom)
    rng = np.random.default_rng(3)
    for t in rng.uniform(geom.t_min + 1e-6, geom.t_max - 1e-6, (500, 4)):
        demand = A @ t
        *out, sat = mixer.mix(*demand)
        assert not sat
        np.testing.assert_allclose(out, t, atol=1e-12)
        np.testing.assert_allclose(mixer.unmix(*out), demand, atol=1e-12)


# --- saturation -------------------------------------------------------------------------------


def test_yaw_is_cut_first_and_roll_pitch_thrust_kept_exactly():
    mixer = Mixer(SYMMETRIC)
    f, tx, ty, tz = G, 0.5, -0.2, 0.5  # yaw alone needs 3.3 N per rotor on top of hover
    *t, sat = mixer.mix(f, tx, ty, tz)
    assert sat
    assert all(T_MIN <= ti <= T_MAX for ti in t)
    f2, tx2, ty2, tz2 = mixer.unmix(*t)
    assert (f2, tx2, ty2) == pytest.approx((f, tx, ty), abs=1e-12)
    assert 0.0 < tz2 < tz
    # The yaw kept is the most the limits allow with (f, tau_x, tau_y) fixed.
    A = statics_matrix(SYMMETRIC)
    best = lp_max(
        [0, 0, 0, 0, 1],
        np.vstack([np.hstack([A[:3], np.zeros((3, 1))]), np.hstack([A[3:], [[-1.0]]])]),
        [f, tx, ty, 0.0],
        [(T_MIN, T_MAX)] * 4 + [(None, None)],
    )
    assert tz2 == pytest.approx(best, abs=1e-9)


def test_yaw_cut_alone_when_zero_yaw_would_not_fit():
    # Three rotors at t_max, one at 0: on the boundary of the feasible set. Its roll/pitch/
    # collective part fits only together with some yaw torque, so a little more yaw must be cut
    # back to the boundary, not replanned with zero yaw (which would jump by ~1.5 N per rotor).
    mixer = Mixer(SYMMETRIC)
    t_corner = np.array([T_MAX, T_MAX, T_MAX, 0.0])
    f, tx, ty, tz = statics_matrix(SYMMETRIC) @ t_corner
    zero_yaw = np.linalg.solve(statics_matrix(SYMMETRIC), [f, tx, ty, 0.0])
    assert zero_yaw.max() > T_MAX + 1.0  # the zero-yaw part alone does not fit
    *t, sat = mixer.mix(f, tx, ty, tz * 1.001)
    assert sat
    np.testing.assert_allclose(t, t_corner, atol=1e-9)
    np.testing.assert_allclose(mixer.unmix(*t), (f, tx, ty, tz), atol=1e-9)


def test_roll_pitch_scaled_keeps_direction_and_is_maximal():
    mixer = Mixer(SYMMETRIC)
    tx, ty = 3.0, -2.0  # beyond the ~1.5 N m authority
    *t, sat = mixer.mix(G, tx, ty, 0.1)
    assert sat
    assert all(T_MIN <= ti <= T_MAX for ti in t)
    _, tx2, ty2, _ = mixer.unmix(*t)
    s = tx2 / tx
    assert 0.0 < s < 1.0
    assert ty2 == pytest.approx(s * ty, abs=1e-12)  # same direction
    A = statics_matrix(SYMMETRIC)
    # Largest s for which some collective carries s (tau_x, tau_y) with no yaw torque (yaw
    # comes last, so it is not used to buy roll/pitch authority).
    s_best = lp_max(
        [0, 0, 0, 0, 1],
        np.hstack([A[1:], -np.array([[tx], [ty], [0.0]])]),
        [0.0, 0.0, 0.0],
        [(T_MIN, T_MAX)] * 4 + [(0.0, 1.0)],
    )
    assert s == pytest.approx(s_best, abs=1e-9)


def test_collective_shifts_to_make_room_for_roll_pitch():
    mixer = Mixer(SYMMETRIC)
    f, tx, ty = 22.5, 0.5, 0.3  # near 4 t_max = 23.5 N: collective must give way
    *t, sat = mixer.mix(f, tx, ty, 0.0)
    assert sat
    f2, tx2, ty2, tz2 = mixer.unmix(*t)
    assert (tx2, ty2, tz2) == pytest.approx((tx, ty, 0.0), abs=1e-12)
    A = statics_matrix(SYMMETRIC)
    # The most collective that still carries the roll/pitch torque (with zero yaw torque).
    f_best = lp_max([1, 1, 1, 1], A[1:], [tx, ty, 0.0], [(T_MIN, T_MAX)] * 4)
    assert f2 == pytest.approx(f_best, abs=1e-9)
    assert f2 < f
    # And from below: a collective under what the torque needs is raised (f >= 0 demand).
    *t, sat = mixer.mix(0.3, tx, ty, 0.0)
    assert sat
    f3, tx3, ty3, _ = mixer.unmix(*t)
    assert (tx3, ty3) == pytest.approx((tx, ty), abs=1e-12)
    assert f3 > 0.3


def test_non_finite_demand_raises():
    with pytest.raises(ValueError, match="must be finite"):
        Mixer(SYMMETRIC).mix(math.nan, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="must be finite"):
        Mixer(SYMMETRIC).mix(G, math.inf, 0.0, 0.0)


demand_f = st.floats(-5.0, 30.0, allow_nan=False)
demand_rp = st.floats(-3.0, 3.0, allow_nan=False)
demand_yaw = st.floats(-1.0, 1.0, allow_nan=False)


@pytest.mark.parametrize("name", GEOMETRIES)
@settings(max_examples=300, deadline=None)
@given(f=demand_f, tx=demand_rp, ty=demand_rp, tz=demand_yaw)
def test_property_limits_and_flag(name, f, tx, ty, tz):
    geom = GEOMETRIES[name]
    mixer = Mixer(geom)
    demand = np.array([f, tx, ty, tz])
    raw = np.linalg.solve(statics_matrix(geom), demand)
    margin = min(raw.min() - geom.t_min, geom.t_max - raw.max())
    assume(abs(margin) > 1e-9)  # not on the boundary, where round-off decides
    *t, sat = mixer.mix(f, tx, ty, tz)
    assert all(geom.t_min <= ti <= geom.t_max for ti in t)
    back = np.array(mixer.unmix(*t))
    assert sat == (margin < 0.0)
    if sat:
        assert np.abs(back - demand).max() > 1e-10
    else:
        np.testing.assert_allclose(back, demand, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("name", GEOMETRIES)
@settings(max_examples=150, deadline=None)
@given(f=demand_f, tx=demand_rp, ty=demand_rp, tz=demand_yaw)
@example(f=0.0, tx=1.0, ty=-2.0, tz=7.93521597659316e-09)  # an output on a face of the LP
def test_property_priorities_are_optimal(name, f, tx, ty, tz):
    """Each step of the saturation policy gives the LP optimum of that step, given the last."""
    geom = GEOMETRIES[name]
    A = statics_matrix(geom)
    bounds = [(geom.t_min, geom.t_max)] * 4
    yaw_row = np.vstack([np.hstack([A[:3], np.zeros((3, 1))]), np.hstack([A[3:], [[-tz]]])])
    # Largest rotor margin with the full (f, tau_x, tau_y) and a yaw factor y in [0, 1]:
    # > 0 means that cutting only yaw is enough (step 2 of the policy, or step 1 when y = 1).
    eye = np.eye(4)
    margin = lp_max(
        [0, 0, 0, 0, 0, 1],
        np.hstack([yaw_row, np.zeros((4, 1))]),
        [f, tx, ty, 0.0],
        [(None, None)] * 4 + [(0.0, 1.0), (None, None)],
        A_ub=np.vstack(
            [
                np.hstack([-eye, np.zeros((4, 1)), np.ones((4, 1))]),
                np.hstack([eye, np.zeros((4, 1)), np.ones((4, 1))]),
            ]
        ),
        b_ub=[-geom.t_min] * 4 + [geom.t_max] * 4,
    )
    assume(abs(margin) > 1e-9)  # not on the boundary between the cases, where round-off decides
    mixer = Mixer(geom)
    *t, _ = mixer.mix(f, tx, ty, tz)
    f2, tx2, ty2, tz2 = mixer.unmix(*t)
    # Yaw: same sign as demanded and no more than demanded, in every case.
    assert tz2 * tz >= -1e-15
    assert abs(tz2) <= abs(tz) + 1e-12
    if margin > 0.0:
        # Steps 1-2: roll/pitch and collective exact, yaw the most that fits.
        np.testing.assert_allclose((f2, tx2, ty2), (f, tx, ty), atol=1e-12)
        y_best = lp_max([0, 0, 0, 0, 1], yaw_row, [f, tx, ty, 0.0], [*bounds, (0.0, 1.0)])
        assert tz2 == pytest.approx(y_best * tz, abs=1e-8)
        return
    # Step 3. roll/pitch: the demand scaled (same direction) by the largest factor that fits
    # with zero yaw torque.
    s_best = lp_max(
        [0, 0, 0, 0, 1],
        np.hstack([A[1:], -np.array([[tx], [ty], [0.0]])]),
        [0.0, 0.0, 0.0],
        [*bounds, (0.0, 1.0)],
    )
    np.testing.assert_allclose((tx2, ty2), (s_best * tx, s_best * ty), atol=1e-8)
    # Step 4. collective: the demand clipped to what the kept roll/pitch torque allows.
    f_hi = lp_max([1, 1, 1, 1], A[1:], [tx2, ty2, 0.0], bounds)
    f_lo = -lp_max([-1, -1, -1, -1], A[1:], [tx2, ty2, 0.0], bounds)
    assert f2 == pytest.approx(min(max(f, f_lo), f_hi), abs=1e-7)
    # Step 5. yaw: the largest the rest leaves room for.
    y_best = lp_max([0, 0, 0, 0, 1], yaw_row, [f2, tx2, ty2, 0.0], [*bounds, (0.0, 1.0)])
    assert tz2 == pytest.approx(y_best * tz, abs=1e-8)
