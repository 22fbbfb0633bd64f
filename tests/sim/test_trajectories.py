"""User trajectories (issue "Your controller in the loop", part 3): minimum snap through timed
waypoints, a Lissajous figure, and a flight read from a CSV or Parquet file.

References are independent of the code under test: the closed-form rest-to-rest polynomial, the
degree-7 interpolating spline with the same end conditions (which minimises the same snap
integral), a QP of the snap integral built from scratch (cvxpy, Gauss-Legendre quadrature in
physical time), central finite differences, analytic circles.
"""

import math
import pickle
import time
import tomllib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from scipy.interpolate import make_interp_spline

import quadmpc
from quadmpc.errors import ConfigError
from quadmpc.sim.run import config_file, minsnap
from quadmpc.sim.run.cascade import RunSettings
from quadmpc.sim.run.scenarios import (
    MIN_STEP,
    FileTrajectory,
    Lissajous,
    MinSnap,
    Scenario,
    Steps,
    Waypoints,
)

WAYPOINTS = (
    (0.0, (0.0, 0.0, 1.0)),
    (2.0, (1.0, 0.5, 1.5)),
    (3.5, (2.0, -1.0, 1.0)),
    (6.0, (0.0, 0.0, 2.0)),
)


# --------------------------------------------------------------------------- minimum snap
def _segment_derivative(ref: MinSnap, seg: int, tau: float, r: int) -> np.ndarray:
    """d^r/dt^r of segment ``seg``'s polynomials at normalised time ``tau`` (one-sided limits
    at the waypoints), from its coefficients."""
    ts = np.array([t for t, _ in ref.points])
    dur = ts[seg + 1] - ts[seg]
    c = ref.coef[seg]  # (8, 3)
    out = np.zeros(3)
    for k in range(r, 8):
        out += math.perm(k, r) * c[k] * tau ** (k - r)
    return out / dur**r


def test_minsnap_passes_through_every_waypoint_at_its_time():
    ref = MinSnap(WAYPOINTS)
    ts = np.array([t for t, _ in WAYPOINTS])
    ps = np.array([p for _, p in WAYPOINTS])
    np.testing.assert_allclose(ref(ts), ps, rtol=0, atol=1e-12)


def test_minsnap_derivatives_to_snap_are_continuous_at_interior_waypoints():
    ref = MinSnap(WAYPOINTS)
    for i in range(1, len(WAYPOINTS) - 1):
        for r in range(1, 5):
            left = _segment_derivative(ref, i - 1, 1.0, r)
            right = _segment_derivative(ref, i, 0.0, r)
            scale = max(1.0, float(np.max(np.abs(left))))
            assert np.max(np.abs(left - right)) <= 1e-6 * scale, (i, r, left, right)


def test_minsnap_is_at_rest_at_both_ends_and_held_outside():
    ref = MinSnap(WAYPOINTS)
    t0, t1 = WAYPOINTS[0][0], WAYPOINTS[-1][0]
    for r in (1, 2, 3):
        np.testing.assert_allclose(ref.derivative(np.array([t0, t1]), r), 0.0, atol=1e-9)
    sp = ref.setpoint(np.array([-1.0, 7.0, 100.0]))
    np.testing.assert_array_equal(sp.position[0], WAYPOINTS[0][1])
    np.testing.assert_allclose(sp.position[1:], [WAYPOINTS[-1][1]] * 2, atol=1e-12)
    assert not sp.velocity.any() and not sp.acceleration.any()


def test_minsnap_derivatives_equal_central_finite_differences_of_the_position():
    ref = MinSnap(WAYPOINTS)
    t = np.linspace(0.05, 5.95, 97)  # across the interior waypoints too (the optimum is C^6)
    p = ref

    def fd(h, coeffs):  # sum_j w_j p(t + j h) over j = -2..2
        return sum(w * p(t + j * h) for j, w in zip(range(-2, 3), coeffs, strict=True))

    h = 1e-3
    v_fd = fd(h, (0, -0.5, 0, 0.5, 0)) / h
    a_fd = fd(h, (0, 1, -2, 1, 0)) / h**2
    h = 5e-3
    j_fd = fd(h, (-0.5, 1, 0, -1, 0.5)) / h**3
    s_fd = fd(h, (1, -4, 6, -4, 1)) / h**4
    for r, approx, tol in ((1, v_fd, 1e-6), (2, a_fd, 1e-5), (3, j_fd, 1e-3), (4, s_fd, 1e-3)):
        exact = ref.derivative(t, r)
        scale = float(np.max(np.abs(exact)))
        assert np.max(np.abs(exact - approx)) <= tol * scale, (r, np.max(np.abs(exact - approx)))
    sp = ref.setpoint(t)
    np.testing.assert_array_equal(sp.velocity, ref.derivative(t, 1))
    np.testing.assert_array_equal(sp.acceleration, ref.derivative(t, 2))


def test_two_waypoints_give_the_rest_to_rest_septic():
    """Closed form: p = p0 + (p1 - p0) (35 s^4 - 84 s^5 + 70 s^6 - 20 s^7), s = t / T."""
    p0, p1, T = np.array([1.0, -2.0, 0.5]), np.array([3.0, 1.0, 2.5]), 4.0
    ref = MinSnap(((0.0, tuple(p0)), (T, tuple(p1))))
    t = np.linspace(0, T, 41)
    s = t / T
    shape = 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7
    np.testing.assert_allclose(ref(t), p0 + np.outer(shape, p1 - p0), atol=1e-12)


def test_minsnap_equals_the_septic_interpolating_spline():
    """The degree-7 spline through the waypoints, C^6, with zero velocity, acceleration and jerk
    at the ends, minimises the snap integral among all interpolants with those end conditions
    (de Boor, A Practical Guide to Splines, ch. XIII): the same optimum, computed by scipy's
    B-spline collocation instead of a KKT system."""
    rng = np.random.default_rng(3)
    ts = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 5.0, 9))])
    ps = rng.normal(0.0, 2.0, (10, 3))
    ref = MinSnap(tuple((float(t), tuple(p)) for t, p in zip(ts, ps, strict=True)))
    end = [(1, 0.0), (2, 0.0), (3, 0.0)]
    spline = make_interp_spline(ts, ps, k=7, bc_type=(end, end))
    t = np.linspace(ts[0], ts[-1], 3001)
    for r in range(5):
        exact = spline.derivative(r)(t) if r else spline(t)
        scale = max(1.0, float(np.max(np.abs(exact))))
        assert np.max(np.abs(ref.derivative(t, r) - exact)) <= 1e-8 * scale, r


def _snap_cost(ref: MinSnap) -> float:
    """The snap integral of ``ref`` by Gauss-Legendre quadrature (exact for degree <= 11)."""
    x, w = np.polynomial.legendre.leggauss(8)
    total = 0.0
    for (ta, _), (tb, _) in zip(ref.points, ref.points[1:], strict=False):
        tq = 0.5 * (tb - ta) * x + 0.5 * (ta + tb)
        total += 0.5 * (tb - ta) * float(w @ np.sum(ref.derivative(tq, 4) ** 2, axis=1))
    return total


def test_minsnap_is_optimal_against_a_qp_built_from_scratch():
    """cvxpy on the same problem in physical time: p_i(t) = sum_k a_ik (t - t_i)^k, the snap
    integral by quadrature, the same constraints written with numpy's polynomial derivatives.
    The KKT solution's cost is not above the QP's, and the two trajectories agree."""
    import cvxpy as cp

    ts = np.array([t for t, _ in WAYPOINTS])
    ps = np.array([p for _, p in WAYPOINTS])
    m = ts.size - 1
    x, w = np.polynomial.legendre.leggauss(8)

    def basis(tau: float, r: int) -> np.ndarray:  # d^r/dt^r of (t - t_i)^k at t - t_i = tau
        return np.array(
            [
                np.polynomial.polynomial.polyval(
                    tau, np.polynomial.polynomial.polyder(np.eye(8)[k], r)
                )
                for k in range(8)
            ]
        )

    ref = MinSnap(WAYPOINTS)
    qp_cost = 0.0
    qp_traj = []
    for axis in range(3):
        a = cp.Variable((m, 8))
        cons, cost = [], 0
        for i in range(m):
            T = ts[i + 1] - ts[i]
            rows = np.array([basis(0.5 * T * (xi + 1), 4) for xi in x])  # (8 nodes, 8 coefs)
            cost += 0.5 * T * cp.sum(cp.multiply(w, cp.square(rows @ a[i])))
            cons += [basis(0.0, 0) @ a[i] == ps[i, axis], basis(T, 0) @ a[i] == ps[i + 1, axis]]
            if i < m - 1:
                cons += [basis(T, r) @ a[i] == basis(0.0, r) @ a[i + 1] for r in range(1, 5)]
        T_last = ts[-1] - ts[-2]
        cons += [basis(0.0, r) @ a[0] == 0 for r in (1, 2, 3)]
        cons += [basis(T_last, r) @ a[m - 1] == 0 for r in (1, 2, 3)]
        prob = cp.Problem(cp.Minimize(cost), cons)
        prob.solve(solver=cp.CLARABEL)
        assert prob.status == "optimal"
        qp_cost += prob.value
        qp_traj.append(a.value)
    assert _snap_cost(ref) <= qp_cost * (1 + 1e-6)
    t = np.linspace(0, ts[-1], 301)
    seg = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, m - 1)
    for axis in range(3):
        mine = ref(t)[:, axis]
        theirs = [
            np.polynomial.polynomial.polyval(tk - ts[s], qp_traj[axis][s])
            for tk, s in zip(t, seg, strict=True)
        ]
        np.testing.assert_allclose(mine, theirs, atol=1e-4)


def test_minsnap_cost_matrix_is_the_integral_of_the_squared_fourth_derivative():
    rng = np.random.default_rng(0)
    c = rng.normal(size=8)
    x, w = np.polynomial.legendre.leggauss(8)
    tau = 0.5 * (x + 1)
    d4 = np.polynomial.polynomial.polyval(tau, np.polynomial.polynomial.polyder(c, 4))
    assert c @ minsnap.snap_cost_matrix() @ c == pytest.approx(0.5 * w @ d4**2, rel=1e-12)


@pytest.mark.parametrize(
    ("points", "match"),
    [
        (((0.0, (0, 0, 1)),), "needs 2 to 10000 waypoints, got 1"),
        (((0.0, (0, 0, 1)), (1.0, (1, 0, 1)), (201.0, (0, 0, 1))), "more than 100 times longer"),
        (((0.0, (0, 0, 1)), (2.0, (1, 0, 1)), (1.0, (0, 0, 1))), "increase strictly"),
        (((0.0, (0, 0, 1)), (4000.0, (1, 0, 1))), r"<= 3600 s"),
        (((0.0, (0, 0, 1)), (1.0, (1, 0))), r"reference.waypoints\[1\].position"),
    ],
)
def test_minsnap_refuses_bad_waypoints_naming_them(points, match):
    with pytest.raises(ConfigError, match=match):
        MinSnap(points)


# --------------------------------------------------------------------------- Lissajous
def test_lissajous_derivatives_equal_finite_differences():
    ref = Lissajous(amplitude=(1.5, 0.7, 0.3), frequency=(0.13, 0.27, 0.4), phase=(0.3, -1.0, 2.0))
    t = np.linspace(0.0, 20.0, 201)
    h = 1e-4
    sp = ref.setpoint(t)
    v_fd = (ref(t + h) - ref(t - h)) / (2 * h)
    a_fd = (ref(t + h) - 2 * ref(t) + ref(t - h)) / h**2
    np.testing.assert_allclose(sp.velocity, v_fd, atol=1e-7)
    np.testing.assert_allclose(sp.acceleration, a_fd, atol=1e-5)
    np.testing.assert_array_equal(sp.position, ref(t))


def test_lissajous_default_is_a_figure_eight_one_metre_up():
    ref = Lissajous()
    t = np.linspace(0.0, 10.0, 1001)
    p = ref(t)
    np.testing.assert_allclose(p[:, 2], 1.0)
    assert np.max(p[:, 0]) == pytest.approx(1.0) and np.max(p[:, 1]) == pytest.approx(1.0)
    # it crosses itself at the center (t = 0 and t = 5 s) in two different directions
    sp = ref.setpoint(np.array([0.0, 5.0]))
    np.testing.assert_allclose(sp.position, [[0, 0, 1], [0, 0, 1]], atol=1e-12)
    v0, v5 = sp.velocity
    assert v0[0] * v5[0] < 0 and v0[1] * v5[1] > 0  # mirrored in x: the two lobes of an eight
    np.testing.assert_allclose(p[1000], p[0], atol=1e-12)  # closed after 10 s


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"frequency": (6.0, 0.2, 0.0)}, r"reference.frequency\[0\] must be in \[0, 5\] Hz"),
        ({"amplitude": (-1.0, 1.0, 0.0)}, r"reference.amplitude\[0\] must be in \[0, 1e\+06\] m"),
        ({"phase": (0.0, 90.0, 0.0)}, r"reference.phase\[1\] must be in \[-6.28319, 6.28319\] rad"),
        ({"center": (0.0, 0.0)}, "reference.center must be 3 finite numbers"),
        ({"frequency": (0.1, "x", 0.0)}, r"reference.frequency\[1\] must be a finite number"),
    ],
)
def test_lissajous_ranges_are_named(kw, match):
    with pytest.raises(ConfigError, match=match):
        Lissajous(**kw)


# --------------------------------------------------------------------------- files
R, W, Z = 2.0, 0.5, 1.5


def _circle(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c, s = np.cos(W * t), np.sin(W * t)
    z = np.zeros_like(t)
    pos = np.column_stack([R * c, R * s, z + Z])
    vel = np.column_stack([-R * W * s, R * W * c, z])
    acc = np.column_stack([-R * W * W * c, -R * W * W * s, z])
    return pos, vel, acc


def _write_csv(path: Path, columns: dict[str, np.ndarray]) -> Path:
    """A CSV with every float written exactly (repr round-trips)."""
    names = list(columns)
    rows = zip(*(columns[n].tolist() for n in names), strict=True)
    path.write_text(",".join(names) + "\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows))
    return path


def _circle_columns(dt: float = 0.05, t_end: float = 20.0) -> dict[str, np.ndarray]:
    t = np.arange(0.0, t_end + 1e-9, dt)
    pos, _, _ = _circle(t)
    return {"t": t, "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2]}


def test_a_circle_without_derivatives_gets_them_from_the_spline(tmp_path):
    """Samples every 50 ms of a circle (2 m, 0.5 rad/s): between the samples, the spline's
    velocity is within 1e-7 m/s of the analytic one and its acceleration within 1e-5 m/s^2
    (measured: 1e-9 and 1e-7)."""
    ref = FileTrajectory(str(_write_csv(tmp_path / "c.csv", _circle_columns())))
    t = np.linspace(0.0, 20.0, 7777)
    pos, vel, acc = _circle(t)
    sp = ref.setpoint(t)
    np.testing.assert_allclose(sp.position, pos, atol=1e-9)
    np.testing.assert_allclose(sp.velocity, vel, atol=1e-7)
    np.testing.assert_allclose(sp.acceleration, acc, atol=1e-5)
    np.testing.assert_array_equal(ref(t), sp.position)


def test_before_the_first_and_after_the_last_sample_the_end_is_held(tmp_path):
    cols = _circle_columns()
    cols["t"] = cols["t"] + 1.0  # from 1 s to 21 s
    ref = FileTrajectory(str(_write_csv(tmp_path / "c.csv", cols)))
    sp = ref.setpoint(np.array([0.0, 0.5, 21.5, 30.0]))
    first = [cols[c][0] for c in "xyz"]
    last = [cols[c][-1] for c in "xyz"]
    np.testing.assert_allclose(sp.position, [first, first, last, last], atol=1e-12)
    assert not sp.velocity.any() and not sp.acceleration.any()


def test_derivative_columns_are_used_as_given(tmp_path):
    """Velocity and acceleration columns that are NOT the position's derivatives: the set-point
    carries them (linear between samples), not the spline's."""
    cols = _circle_columns(dt=0.5, t_end=10.0)
    n = cols["t"].size
    cols |= {"vx": np.full(n, 1.0), "vy": np.arange(n, dtype=float), "vz": np.full(n, -3.0)}
    cols |= {"ax": np.full(n, 0.25), "ay": np.zeros(n), "az": -np.arange(n, dtype=float)}
    ref = FileTrajectory(str(_write_csv(tmp_path / "d.csv", cols)))
    t = np.array([0.0, 0.25, 3.0, 9.75])
    sp = ref.setpoint(t)
    np.testing.assert_allclose(sp.velocity, [[1, 0, -3], [1, 0.5, -3], [1, 6, -3], [1, 19.5, -3]])
    np.testing.assert_allclose(
        sp.acceleration, [[0.25, 0, 0], [0.25, 0, -0.5], [0.25, 0, -6], [0.25, 0, -19.5]]
    )


def test_parquet_and_csv_give_the_same_trajectory(tmp_path):
    cols = _circle_columns(dt=0.1)
    cols["yaw_deg"] = np.degrees(W * cols["t"])
    a = FileTrajectory(str(_write_csv(tmp_path / "f.csv", cols)))
    pq.write_table(pa.table(cols), tmp_path / "f.parquet")
    b = FileTrajectory(str(tmp_path / "f.parquet"))
    t = np.linspace(-1.0, 25.0, 1001)
    for x, y in zip(a.setpoint(t), b.setpoint(t), strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.heading()(t), b.heading()(t))


def test_the_yaw_column_is_the_heading_interpolated(tmp_path):
    cols = _circle_columns(dt=1.0, t_end=4.0)
    cols["yaw_deg"] = np.array([0.0, 90.0, 90.0, 180.0, 360.0])
    _write_csv(tmp_path / "f.csv", cols)
    sc, _ = config_file.from_dict(
        {"duration": 5.0, "reference": {"shape": "file", "path": "f.csv"}}, "s.toml", "s", tmp_path
    )
    got = np.degrees(sc.heading(np.array([0.0, 0.5, 1.5, 3.25, 4.0, 6.0])))
    np.testing.assert_allclose(got, [0.0, 45.0, 90.0, 225.0, 360.0, 360.0])
    with pytest.raises(ConfigError, match="has a yaw_deg column"):
        config_file.from_dict(
            {"duration": 5.0, "reference": {"shape": "file", "path": "f.csv", "yaw_deg": 10}},
            "s.toml",
            "s",
            tmp_path,
        )


def test_smoothing_tames_a_noisy_recording(tmp_path):
    """1 mm of noise at 100 Hz: the interpolating spline's acceleration is off by metres per
    second squared; with smoothing_m = 0.001 it is within 0.05 m/s^2 of the circle's."""
    cols = _circle_columns(dt=0.01, t_end=20.0)
    rng = np.random.default_rng(7)
    for c in "xyz":
        cols[c] = cols[c] + rng.normal(0.0, 1e-3, cols[c].size)
    path = str(_write_csv(tmp_path / "n.csv", cols))
    t = np.linspace(1.0, 19.0, 3001)  # away from the ends, where any smoother is one-sided
    _, _, acc = _circle(t)
    raw = np.max(np.abs(FileTrajectory(path).setpoint(t).acceleration - acc))
    smooth = np.max(np.abs(FileTrajectory(path, smoothing_m=1e-3).setpoint(t).acceleration - acc))
    assert raw > 1.0 and smooth < 0.05, (raw, smooth)


@pytest.mark.slow
def test_a_file_of_more_than_a_million_rows_is_read(tmp_path):
    n = 1_000_001
    t = np.arange(n) * 1e-3
    pos, _, _ = _circle(t)
    table = pa.table({"t": t, "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2]})
    pacsv.write_csv(table, tmp_path / "big.csv")
    start = time.perf_counter()
    ref = FileTrajectory(str(tmp_path / "big.csv"))
    took = time.perf_counter() - start
    assert took < 30.0  # measured 2.0-2.3 s here: vectorised, not a loop per row
    tq = np.linspace(0.0, 1000.0, 10_001)
    p, v, _ = _circle(tq)
    sp = ref.setpoint(tq)
    np.testing.assert_allclose(sp.position, p, atol=1e-9)
    np.testing.assert_allclose(sp.velocity, v, atol=1e-6)
    assert len(pickle.dumps(ref)) < 50e6  # its samples (40 MB), not its splines


def test_a_file_trajectory_pickles_to_the_same_reference(tmp_path):
    ref = FileTrajectory(str(_write_csv(tmp_path / "c.csv", _circle_columns())))
    again = pickle.loads(pickle.dumps(ref))
    assert again == ref
    t = np.linspace(-1, 21, 101)
    for x, y in zip(again.setpoint(t), ref.setpoint(t), strict=True):
        np.testing.assert_array_equal(x, y)


# --------------------------------------------------------------------------- bad files, CLI
_OK = "t,x,y,z\n0,0,0,1\n0.1,0,0,1\n0.2,0,0,1\n0.3,0,0,1\n"
BAD_FILES = {
    "unsorted": ("t,x,y,z\n0,0,0,1\n0.2,0,0,1\n0.1,0,0,1\n0.3,0,0,1\n", "row 3 (line 4), column t"),
    "repeated": ("t,x,y,z\n0,0,0,1\n0.1,0,0,1\n0.1,0,0,1\n0.2,0,0,1\n", "row 3 (line 4), column t"),
    "gap": (
        "t,x,y,z\n0,0,0,1\n0.1,0,0,1\n0.2,0,0,1\n5.0,0,0,1\n5.1,0,0,1\n",
        "row 4 (line 5), column t",
    ),
    "nan": ("t,x,y,z\n0,0,0,1\n0.1,nan,0,1\n0.2,0,0,1\n", "row 2 (line 3), column x"),
    "empty-cell": ("t,x,y,z\n0,0,0,1\n0.1,0,,1\n0.2,0,0,1\n", "row 2 (line 3), column y"),
    "word": ("t,x,y,z\n0,0,0,1\n0.1,0,0,one\n0.2,0,0,1\n", "row 2 (line 3), column z"),
    "missing-column": ("t,x,z\n0,0,1\n0.1,0,1\n", "header (line 1): no column 'y'"),
    "header-only": ("t,x,y,z\n", "no data rows"),
    "one-row": ("t,x,y,z\n0,0,0,1\n", "1 data row; at least 2"),
    "half-velocity": (
        "t,x,y,z,vx,vy\n0,0,0,1,0,0\n0.1,0,0,1,0,0\n",
        "header (line 1): no column 'vz'",
    ),
    "unknown-column": (
        "t,x,y,z,yaw\n0,0,0,1,0\n0.1,0,0,1,0\n",
        "header (line 1): unknown column 'yaw'",
    ),
    "ragged": ("t,x,y,z\n0,0,0,1\n0.1,0,0\n0.2,0,0,1\n", "row 2 (line 3): 3 fields"),
    "late": ("t,x,y,z\n0,0,0,1\n4000,0,0,1\n", "row 2 (line 3), column t"),
    "far": ("t,x,y,z\n0,0,0,1\n0.1,2e6,0,1\n", "row 2 (line 3), column x"),
}


@pytest.mark.slow
def test_bad_files_are_exit_2_naming_the_row_and_the_column(tmp_path, run_cli):
    """Each bad file, through ``quadmpc run --config F`` in a fresh process: exit 2, one line on
    stderr that names the key, the file, the row and the column, no traceback, and the results
    already on disk under the run's name untouched."""
    out = tmp_path / "out"
    earlier = out / "flight-full"
    earlier.mkdir(parents=True)
    (earlier / "metrics.json").write_text('{"earlier": true}')
    for name, (text, where) in BAD_FILES.items():
        (tmp_path / f"{name}.csv").write_text(text)
        scn = tmp_path / "flight.toml"
        scn.write_text(f'duration = 1.0\n[reference]\nshape = "file"\npath = "{name}.csv"\n')
        res = run_cli("run", "--config", str(scn), "--out", str(out), cwd=tmp_path)
        err = res.stderr.strip()
        assert res.returncode == 2, (name, err)
        assert "\n" not in err and "Traceback" not in err, (name, err)
        assert err.startswith("quadmpc: error: reference.path: "), (name, err)
        assert f"{name}.csv" in err and where in err, (name, err)
    assert sorted(p.name for p in out.iterdir()) == ["flight-full"]
    assert (earlier / "metrics.json").read_text() == '{"earlier": true}'


def test_a_step_below_the_shortest_physics_step_is_refused_naming_row_and_range(tmp_path):
    """Rows 1e-12 s apart (a clock in the wrong unit) once gave the controllers a reference
    velocity of 2e12 m/s. The least step is the shortest physics step a run may have (the finest
    the cascade ever samples its reference): below it refused naming the row, the column and the
    bound; at it accepted, even at the end of the longest run (times written in decimal)."""
    (tmp_path / "ns.csv").write_text("t,x,y,z\n0,0,0,1\n1e-12,2,0,1\n2e-12,4,0,1\n")
    with pytest.raises(ConfigError) as err:
        FileTrajectory(str(tmp_path / "ns.csv"))
    msg = str(err.value)
    assert "ns.csv, row 2 (line 3), column t: 1e-12 s, a step of 1e-12 s" in msg, msg
    assert "steps must be >= 1e-05 s" in msg, msg
    # the bound is the least physics step RunSettings takes, and no less
    assert MIN_STEP == 1e-5
    RunSettings(physics_dt=MIN_STEP, inner_dt=MIN_STEP)
    with pytest.raises(ConfigError, match=r"physics_dt must be in \[1e-05, 0.05\] s"):
        RunSettings(physics_dt=MIN_STEP * 0.99)
    # steps of exactly 1e-5 s near t = 3600 s (np.diff of decimal times is ~1e-8 of them off)
    t = 3599.9999 + MIN_STEP * np.arange(10)
    lines = "".join(f"{v!r},{0.001 * i},0,1\n" for i, v in enumerate(t.tolist()))
    (tmp_path / "fine.csv").write_text("t,x,y,z\n" + lines)
    ref = FileTrajectory(str(tmp_path / "fine.csv"))
    sp = ref.setpoint(np.array([t[4] + 0.5 * MIN_STEP]))
    np.testing.assert_allclose(sp.velocity[0], [100.0, 0.0, 0.0], atol=1e-3)  # 1 mm per 10 us


def test_a_2_khz_motion_capture_log_is_a_flight_file(tmp_path):
    """A step of 0.5 ms (a 2 kHz motion-capture log) is above the bound: read, and the spline's
    velocity is the circle's (2 m, 0.5 rad/s: 1 m/s)."""
    cols = _circle_columns(dt=0.0005, t_end=2.0)
    ref = FileTrajectory(str(_write_csv(tmp_path / "mocap.csv", cols)))
    t = np.linspace(0.1, 1.9, 37)
    _, v, _ = _circle(t)
    np.testing.assert_allclose(ref.setpoint(t).velocity, v, atol=1e-6)


@pytest.mark.parametrize("shape", ["waypoints", "steps", "minsnap"])
def test_timed_points_closer_than_the_shortest_physics_step_are_refused(shape):
    """The same bound for every reference of timed points: two waypoints 1e-12 s apart gave a
    slope of 2e12 m/s as well."""
    points = ((0.0, (0.0, 0.0, 1.0)), (1e-12, (2.0, 0.0, 1.0)), (1.0, (2.0, 0.0, 1.0)))
    key = "steps" if shape == "steps" else "waypoints"
    cls = {"waypoints": Waypoints, "steps": Steps, "minsnap": MinSnap}[shape]
    with pytest.raises(ConfigError) as err:
        cls(points)
    msg = str(err.value)
    assert msg.startswith(f"reference.{key}[1].t: 1e-12 s is 1e-12 s after"), msg
    assert "points must be >= 1e-05 s apart" in msg, msg
    ok = ((0.0, (0.0, 0.0, 1.0)), (MIN_STEP, (2e-5, 0.0, 1.0)), (2 * MIN_STEP, (4e-5, 0.0, 1.0)))
    if shape == "waypoints":
        vel = Waypoints(ok).setpoint(np.array([0.5 * MIN_STEP])).velocity[0]
        np.testing.assert_allclose(vel, [2.0, 0.0, 0.0])
    elif shape == "steps":
        Steps(ok)


@pytest.mark.slow
def test_a_flight_file_in_the_wrong_time_unit_is_exit_2_in_a_fresh_process(tmp_path, run_cli):
    """``quadmpc run --config`` on rows 1e-12 s apart: exit 2, one line naming the key, the
    file, the row, the column and the bound, no traceback; the results on disk untouched."""
    out = tmp_path / "out"
    earlier = out / "flight-full"
    earlier.mkdir(parents=True)
    (earlier / "metrics.json").write_text('{"earlier": true}')
    (tmp_path / "ns.csv").write_text("t,x,y,z\n0,0,0,1\n1e-12,2,0,1\n2e-12,4,0,1\n")
    (tmp_path / "flight.toml").write_text(
        'duration = 1.0\n[reference]\nshape = "file"\npath = "ns.csv"\n'
    )
    res = run_cli("run", "--config", "flight.toml", "--out", str(out), cwd=tmp_path)
    err = res.stderr.strip()
    assert res.returncode == 2, err
    assert "\n" not in err and "Traceback" not in err, err
    assert err.startswith(f"quadmpc: error: reference.path: {tmp_path / 'ns.csv'}, row 2 (line 3)")
    assert "column t: 1e-12 s, a step of 1e-12 s" in err and ">= 1e-05 s" in err, err
    assert sorted(p.name for p in out.iterdir()) == ["flight-full"]
    assert (earlier / "metrics.json").read_text() == '{"earlier": true}'


@pytest.mark.parametrize("smoothing_m", [0.0, 0.01])
def test_two_rows_are_a_line_at_constant_velocity(tmp_path, smoothing_m):
    """Fewer rows than a quintic needs: the spline's degree drops (2 rows: a line)."""
    (tmp_path / "two.csv").write_text("t,x,y,z\n1,0,0,1\n3,1,-2,1\n")
    sp = FileTrajectory(str(tmp_path / "two.csv"), smoothing_m).setpoint(np.array([0.0, 2.0, 4.0]))
    np.testing.assert_allclose(sp.position, [[0, 0, 1], [0.5, -1, 1], [1, -2, 1]], atol=1e-12)
    np.testing.assert_allclose(sp.velocity, [[0, 0, 0], [0.5, -1, 0], [0, 0, 0]], atol=1e-12)
    assert not sp.acceleration.any()


def test_good_file_with_trailing_blank_lines_is_read(tmp_path):
    (tmp_path / "f.csv").write_text(_OK + "\n\n")
    ref = FileTrajectory(str(tmp_path / "f.csv"))
    assert ref.samples.t.size == 4


# --------------------------------------------------------------------------- paths
def test_the_path_is_taken_from_the_scenario_files_folder(tmp_path, monkeypatch):
    """``path = "flight.csv"`` next to the TOML: found whatever the working folder, and the
    run's config.toml names the resolved path and re-reads to the same reference."""
    scn_dir = tmp_path / "scn"
    scn_dir.mkdir()
    _write_csv(scn_dir / "flight.csv", _circle_columns(dt=0.1, t_end=3.0))
    (scn_dir / "circle.toml").write_text(
        'duration = 2.0\ninitial_position = [2, 0, 1.5]\n[reference]\nshape = "file"\n'
        'path = "flight.csv"\n[run]\nmode = "ideal"\n'
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    quadmpc.run(scn_dir / "circle.toml").save("out")
    written = elsewhere / "out" / "circle-ideal" / "config.toml"
    table = tomllib.loads(written.read_text())
    assert table["reference"]["path"] == str((scn_dir / "flight.csv").resolve())
    again, _ = config_file.load(written)
    first, _ = config_file.load(scn_dir / "circle.toml")
    assert again.reference == first.reference
    assert again.reference.digest == first.reference.digest != ""


def test_a_study_finds_the_file_next_to_its_scenario_file(tmp_path):
    """A study's ``scenario = "scn/circle.toml"`` whose ``path = "flight.csv"`` lies next to
    circle.toml; a ``[grid]`` of paths is taken from the study file's folder."""
    from quadmpc.sim.studies import runner, spec

    (tmp_path / "scn").mkdir()
    (tmp_path / "flights").mkdir()
    _write_csv(tmp_path / "scn" / "flight.csv", _circle_columns(dt=0.1, t_end=3.0))
    _write_csv(tmp_path / "flights" / "b.csv", _circle_columns(dt=0.2, t_end=3.0))
    (tmp_path / "scn" / "circle.toml").write_text(
        'duration = 2.0\n[reference]\nshape = "file"\npath = "flight.csv"\n[run]\nmode = "ideal"\n'
    )
    study_file = tmp_path / "study.toml"
    study_file.write_text('name = "files"\nscenario = "scn/circle.toml"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    import os

    cwd = os.getcwd()
    os.chdir(elsewhere)
    try:
        metrics = set(runner.metric_names())
        (run,) = spec.expand(spec.read(study_file, metrics))
        assert run.scenario.reference.path == str((tmp_path / "scn" / "flight.csv").resolve())
        study_file.write_text(
            'name = "files"\nscenario = "scn/circle.toml"\n'
            '[grid]\n"reference.path" = ["scn/flight.csv", "flights/b.csv"]\n'
        )
        runs = spec.expand(spec.read(study_file, metrics))
    finally:
        os.chdir(cwd)
    assert [r.scenario.reference.path for r in runs] == [
        str((tmp_path / "scn" / "flight.csv").resolve()),
        str((tmp_path / "flights" / "b.csv").resolve()),
    ]


# --------------------------------------------------------------------------- end to end
@pytest.mark.slow
def test_a_csv_flight_flies_with_preview_and_tracks(tmp_path):
    """``quadmpc run --config circle.toml --preview``, full mode, 8 s of a 1 m circle at
    0.6 rad/s from a CSV without derivatives: measured rms error after 2 s 7.6 cm (bound 10 cm),
    under 10 deg of tilt (the limit is 12)."""
    t = np.arange(0.0, 10.0 + 1e-9, 0.02)
    cols = {"t": t, "x": np.cos(0.6 * t), "y": np.sin(0.6 * t), "z": np.full(t.size, 1.0)}
    _write_csv(tmp_path / "flight.csv", cols)
    (tmp_path / "circle.toml").write_text(
        'name = "circle"\nduration = 8.0\ninitial_position = [1, 0, 1]\nsettle_time = 2.0\n'
        '[reference]\nshape = "file"\npath = "flight.csv"\n'
        "[mpc]\nphi_max_deg = 12\nf_max = 13.0\n"
        '[run]\nmode = "full"\n'
    )
    res = quadmpc.run(tmp_path / "circle.toml", preview=True)
    assert res.name == "circle-full-preview"
    m = res.metrics
    assert m["status"] == "ok" and m["solver_failures"] == 0
    assert m["rms_error_settled_m"] < 0.10, m["rms_error_settled_m"]
    assert m["max_tilt_cmd_deg"] < 12.0 + 1e-6


@pytest.mark.slow
def test_a_minsnap_path_flies_with_preview_and_tracks(tmp_path):
    """A min-snap TOML with a heading per waypoint, full mode, 8 s, ``--preview``: measured rms
    error 10.6 cm over the whole run (bound 14 cm; with the preview the vehicle leads the path by
    up to 15 cm), 1.1 mm at the end, held at the last waypoint (bound 1 cm); heading rms error
    2.9 deg (bound 4 deg)."""
    (tmp_path / "ms.toml").write_text(
        'name = "ms"\nduration = 8.0\ninitial_position = [0, 0, 1]\n'
        '[reference]\nshape = "minsnap"\n'
        "waypoints = [\n"
        "  { t = 0, position = [0, 0, 1] },\n"
        "  { t = 3, position = [1, 0, 1.5] },\n"
        "  { t = 6, position = [1, 1, 1] },\n"
        "]\nyaw_deg = [0, 45, 90]\n"
        "[mpc]\nphi_max_deg = 12\nf_max = 13.0\n"
        '[run]\nmode = "full"\n'
    )
    res = quadmpc.run(tmp_path / "ms.toml", preview=True)
    assert res.name == "ms-full-preview"
    m = res.metrics
    assert m["status"] == "ok" and m["solver_failures"] == 0
    assert m["rms_error_m"] < 0.14, m["rms_error_m"]
    assert m["final_error_m"] < 0.01, m["final_error_m"]
    assert m["heading_error_rms_deg"] < 4.0, m["heading_error_rms_deg"]
    again, _ = config_file.load(res.save(tmp_path / "out") / "config.toml")
    first, _ = config_file.load(tmp_path / "ms.toml")
    assert again.reference == first.reference and again.heading == first.heading
    assert isinstance(again.reference, MinSnap) and again.heading.interpolate


def test_a_scenario_checks_every_shape_against_max_position(tmp_path):
    with pytest.raises(ConfigError, match=r"positions must stay within"):
        Scenario(
            name="far",
            duration=10.0,
            r0=(0.0, 0.0, 0.0),
            reference=Lissajous(amplitude=(9e5, 0.0, 0.0), center=(9e5, 0.0, 0.0)),
        )
