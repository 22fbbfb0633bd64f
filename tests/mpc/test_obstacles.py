"""Obstacle geometry and the half-spaces of mpc/obstacles.py against brute force and scipy.

References that share no code with the module: dense samples of each shape's surface (distances
by scipy's cdist), scipy.optimize for the nearest point of a shape, inside tests written out
from each shape's definition, and an optimiser for the closest pair of plans in two buffered
Voronoi cells.
"""

import math

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from quadmpc.mpc.obstacles import (
    FREE,
    Box,
    Cylinder,
    Sphere,
    nearest_surface,
    obstacle_halfspaces,
    separation_halfspaces,
    signed_distance,
)


def _rot(seed: int) -> tuple[float, ...]:
    return tuple(Rotation.random(random_state=seed).as_matrix().reshape(-1))


def _R(shape) -> np.ndarray:
    return np.asarray(getattr(shape, "rotation", np.eye(3).reshape(-1))).reshape(3, 3)


# ----------------------------------------------------------- independent references
def surface_samples(shape, step: float = 0.01) -> np.ndarray:
    """Points on the shape's surface, at most ``step`` apart, world frame."""
    if isinstance(shape, Sphere):
        n = int(4 * math.pi * shape.radius**2 / step**2) + 1
        i = np.arange(n) + 0.5  # Fibonacci lattice
        z = 1 - 2 * i / n
        th = math.pi * (1 + 5**0.5) * i
        r = np.sqrt(1 - z * z)
        u = np.column_stack([r * np.cos(th), r * np.sin(th), z])
        return np.asarray(shape.center) + shape.radius * u
    pts = []
    if isinstance(shape, Box):
        h = np.asarray(shape.half_size)
        for ax in range(3):
            o = [a for a in range(3) if a != ax]
            g0 = np.linspace(-h[o[0]], h[o[0]], int(2 * h[o[0]] / step) + 2)
            g1 = np.linspace(-h[o[1]], h[o[1]], int(2 * h[o[1]] / step) + 2)
            m0, m1 = np.meshgrid(g0, g1)
            for sgn in (-1.0, 1.0):
                p = np.zeros((m0.size, 3))
                p[:, o[0]], p[:, o[1]], p[:, ax] = m0.ravel(), m1.ravel(), sgn * h[ax]
                pts.append(p)
    else:
        r, hh = shape.radius, shape.half_height
        na = int(2 * math.pi * r / step) + 2
        th = np.linspace(0, 2 * math.pi, na, endpoint=False)
        zs = np.linspace(-hh, hh, int(2 * hh / step) + 2)
        T, Z = np.meshgrid(th, zs)
        pts.append(np.column_stack([r * np.cos(T.ravel()), r * np.sin(T.ravel()), Z.ravel()]))
        for rr in np.linspace(0, r, int(r / step) + 2):
            nt = max(1, int(2 * math.pi * rr / step) + 2)
            t = np.linspace(0, 2 * math.pi, nt, endpoint=False)
            for sgn in (-1.0, 1.0):
                pts.append(np.column_stack([rr * np.cos(t), rr * np.sin(t), np.full(nt, sgn * hh)]))
    local = np.concatenate(pts)
    return local @ _R(shape).T + np.asarray(shape.center)


def inside(shape, p: np.ndarray) -> np.ndarray:
    """Membership from the shape's definition (closed set)."""
    if isinstance(shape, Sphere):
        return np.sum((p - shape.center) ** 2, axis=1) <= shape.radius**2
    q = (p - np.asarray(shape.center)) @ _R(shape)
    if isinstance(shape, Box):
        return np.all(np.abs(q) <= np.asarray(shape.half_size), axis=1)
    return (q[:, 0] ** 2 + q[:, 1] ** 2 <= shape.radius**2) & (np.abs(q[:, 2]) <= shape.half_height)


def volume_samples(shape, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform random points of the shape (rejection from its bounding box)."""
    ext = (
        np.asarray(shape.half_size)
        if isinstance(shape, Box)
        else np.full(3, shape.radius)
        if isinstance(shape, Sphere)
        else np.array([shape.radius, shape.radius, shape.half_height])
    )
    out = []
    while sum(len(o) for o in out) < n:
        q = rng.uniform(-ext, ext, size=(4 * n, 3))
        p = q @ _R(shape).T + np.asarray(shape.center)
        out.append(p[inside(shape, p)])
    return np.concatenate(out)[:n]


def scipy_outside_distance(shape, p: np.ndarray) -> float:
    """Distance from an outside point to the shape, by SLSQP on its defining inequalities."""
    R, c = _R(shape), np.asarray(shape.center)
    ql = R.T @ (p - c)
    if isinstance(shape, Box):
        h = np.asarray(shape.half_size)
        res = minimize(
            lambda x: np.sum((x - ql) ** 2), np.zeros(3), bounds=list(zip(-h, h, strict=True))
        )
    else:
        cons = [{"type": "ineq", "fun": lambda x: shape.radius**2 - x[0] ** 2 - x[1] ** 2}]
        res = minimize(
            lambda x: np.sum((x - ql) ** 2),
            np.zeros(3),
            method="SLSQP",
            bounds=[(None, None), (None, None), (-shape.half_height, shape.half_height)],
            constraints=cons,
            options={"ftol": 1e-14, "maxiter": 500},
        )
    return float(np.sqrt(res.fun))


SHAPES = [
    Box((0.3, -0.2, 1.0), (0.5, 0.2, 0.8)),
    Box((1.0, 2.0, -0.5), (0.3, 0.6, 0.25), _rot(1)),
    Cylinder((0.0, 0.5, 1.0), 0.4, 0.7),
    Cylinder((-1.0, 0.0, 2.0), 0.25, 0.5, _rot(2)),
    Sphere((0.5, 0.5, 0.5), 0.6),
]
IDS = ["box", "box_rot", "cyl", "cyl_rot", "sphere"]


def near_points(shape, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.asarray(shape.center) + rng.uniform(-1.5, 1.5, size=(n, 3))


# ---------------------------------------------------------------- signed distance
@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_signed_distance_against_dense_surface_samples(shape):
    """|sd| is the distance to the surface (within the sampling's half-diagonal), the sign is
    the definition's inside test."""
    step = 0.01
    surf = surface_samples(shape, step)
    p = near_points(shape, 300, 7)
    sd = signed_distance(shape, p)
    brute = cdist(p, surf).min(axis=1)
    # the nearest sample is at most a cell's half-diagonal beyond the true nearest point
    assert np.all(np.abs(sd) <= brute + 1e-12)
    np.testing.assert_allclose(np.abs(sd), brute, atol=step)
    ins = inside(shape, p)
    assert ins.any() and (~ins).any()
    np.testing.assert_array_equal(sd < 0, ins)


@pytest.mark.parametrize("shape", [s for s in SHAPES if not isinstance(s, Sphere)], ids=IDS[:4])
def test_signed_distance_outside_against_scipy_minimize(shape):
    p = near_points(shape, 60, 8)
    p = p[~inside(shape, p)][:25]
    sd = signed_distance(shape, p)
    ref = np.array([scipy_outside_distance(shape, q) for q in p])
    np.testing.assert_allclose(sd, ref, atol=2e-6)


@pytest.mark.parametrize("seed", range(4))
def test_rotated_shapes_equal_the_same_shape_in_its_own_frame(seed):
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=seed).as_matrix()
    c = rng.normal(size=3)
    p = c + rng.uniform(-2, 2, size=(200, 3))
    q = (p - c) @ R  # the points in the shape's frame
    pairs = [
        (Box(tuple(c), (0.4, 0.9, 0.3), tuple(R.ravel())), Box((0, 0, 0), (0.4, 0.9, 0.3))),
        (Cylinder(tuple(c), 0.5, 0.8, tuple(R.ravel())), Cylinder((0, 0, 0), 0.5, 0.8)),
    ]
    for rotated, own in pairs:
        np.testing.assert_allclose(signed_distance(rotated, p), signed_distance(own, q), atol=1e-12)
        s_r, n_r = nearest_surface(rotated, p)
        s_o, n_o = nearest_surface(own, q)
        np.testing.assert_allclose(s_r, s_o @ R.T + c, atol=1e-12)
        np.testing.assert_allclose(n_r, n_o @ R.T, atol=1e-12)


@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
def test_nearest_surface_is_on_the_surface_and_supports_the_shape(shape):
    p = near_points(shape, 300, 9)
    sd = signed_distance(shape, p)
    s, n = nearest_surface(shape, p)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(signed_distance(shape, s), 0.0, atol=1e-12)
    # p = s + sd n: outside along the outward normal, inside the depth back along it
    np.testing.assert_allclose(p, s + sd[:, None] * n, atol=1e-12)
    # the plane through s with normal n supports the shape (every surface sample behind it)
    surf = surface_samples(shape, 0.05)
    worst = np.einsum("pqj,pj->pq", surf[None, :, :] - s[:, None, :], n).max()
    assert worst <= 1e-9


def test_inside_a_box_the_normal_is_the_face_of_least_penetration():
    box = Box((0.0, 0.0, 0.0), (1.0, 2.0, 3.0))
    p = np.array([[0.9, 0.0, 0.0], [0.0, -1.8, 0.5], [0.1, 0.2, 2.95], [-0.95, 1.0, -2.0]])
    _, n = nearest_surface(box, p)
    np.testing.assert_array_equal(n, [[1, 0, 0], [0, -1, 0], [0, 0, 1], [-1, 0, 0]])
    np.testing.assert_allclose(signed_distance(box, p), [-0.1, -0.2, -0.05, -0.05], atol=1e-12)


# --------------------------------------------------------------- obstacle half-spaces
@pytest.mark.parametrize("shape", SHAPES, ids=IDS)
@pytest.mark.parametrize("inflate", [0.0, 0.3])
def test_obstacle_row_separates_the_inflated_shape(shape, inflate):
    """Every point of the inflated shape violates (or lies on) the row; the plan's point
    satisfies it exactly when it is at least ``inflate`` from the shape."""
    rng = np.random.default_rng(10)
    p = near_points(shape, 200, 11)
    A, b = obstacle_halfspaces([shape], p, inflate, rows=1)
    assert A.shape == (200, 1, 3) and b.shape == (200, 1)
    # points of the inflated shape: the shape's volume plus a ball of radius inflate
    vol = volume_samples(shape, 2000, rng)
    ball = rng.normal(size=(2000, 3))
    ball *= (inflate * rng.uniform(0, 1, 2000) ** (1 / 3) / np.linalg.norm(ball, axis=1))[:, None]
    surf = surface_samples(shape, 0.05)
    bdir = rng.normal(size=(surf.shape[0], 3))
    bdir *= inflate / np.linalg.norm(bdir, axis=1, keepdims=True)
    infl = np.concatenate([vol + ball, surf + bdir])
    lhs = infl @ A[:, 0, :].T  # (n_inflated, n_points)
    assert np.all(lhs >= b[:, 0] - 1e-9)
    sd = signed_distance(shape, p)
    ok = np.einsum("ij,ij->i", A[:, 0, :], p) <= b[:, 0] + 1e-12
    np.testing.assert_array_equal(ok, sd >= inflate - 1e-12)


def test_obstacle_row_inside_pushes_out_through_the_nearest_face():
    wall = Box((0.0, 0.0, 1.0), (0.1, 5.0, 5.0))
    p = np.array([[0.05, 0.0, 1.0], [-0.02, 1.0, 1.0]])
    A, b = obstacle_halfspaces([wall], p, inflate=0.2, rows=1)
    # the first point is nearer the +x face: keep x >= 0.1 + 0.2; the second the -x face
    np.testing.assert_allclose(A[:, 0], [[-1, 0, 0], [1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(b[:, 0], [-0.3, -0.3], atol=1e-15)


def test_obstacle_rows_are_the_nearest_first_and_padded():
    shapes = [
        Sphere((5.0, 0.0, 0.0), 1.0),  # 4 from the origin
        Sphere((0.0, 2.0, 0.0), 0.5),  # 1.5
        Box((0.0, 0.0, -3.0), (1.0, 1.0, 0.5)),  # 2.5
    ]
    p = np.zeros((3, 3))
    A, b = obstacle_halfspaces(shapes, p, inflate=0.1, rows=5)
    assert A.shape == (3, 5, 3) and b.shape == (3, 5)
    # y_y <= 1.5 - 0.1, z >= -2.5 + 0.1, x <= 4 - 0.1: each plane 0.1 short of its shape
    np.testing.assert_allclose(A[0, :3], [[0, 1, 0], [0, 0, -1], [1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(b[0, :3], [1.4, 2.4, 3.9], atol=1e-12)
    np.testing.assert_array_equal(A[:, 3:], 0.0)
    np.testing.assert_array_equal(b[:, 3:], FREE)
    # fewer rows than shapes: the nearest ones only
    A2, b2 = obstacle_halfspaces(shapes, p, inflate=0.1, rows=2)
    np.testing.assert_array_equal(A2, A[:, :2])
    np.testing.assert_array_equal(b2, b[:, :2])
    # reach: shapes farther than reach are left out (padded)
    A3, b3 = obstacle_halfspaces(shapes, p, inflate=0.1, rows=3, reach=2.0)
    np.testing.assert_array_equal(A3[:, 0], A[:, 0])
    np.testing.assert_array_equal(A3[:, 1:], 0.0)
    np.testing.assert_array_equal(b3[:, 1:], FREE)
    # no shapes or no rows
    A4, b4 = obstacle_halfspaces([], p, 0.1, rows=2)
    assert np.all(A4 == 0.0) and np.all(b4 == FREE)
    assert obstacle_halfspaces(shapes, p, 0.1, rows=0)[0].shape == (3, 0, 3)


def test_obstacle_halfspaces_refuse_bad_input():
    s = [Sphere((0, 0, 0), 1.0)]
    with pytest.raises(ValueError, match="points must have shape"):
        obstacle_halfspaces(s, np.zeros(3), 0.1, 1)
    with pytest.raises(ValueError, match="inflate"):
        obstacle_halfspaces(s, np.zeros((2, 3)), -0.1, 1)
    with pytest.raises(ValueError, match="rows"):
        obstacle_halfspaces(s, np.zeros((2, 3)), 0.1, -1)
    with pytest.raises(ValueError, match="rotation"):
        Box((0, 0, 0), (1, 1, 1), (2, 0, 0, 0, 1, 0, 0, 0, 1))
    with pytest.raises(ValueError, match=r"half_size\[1\]"):
        Box((0, 0, 0), (1, 0, 1))
    with pytest.raises(ValueError, match="radius"):
        Cylinder((0, 0, 0), -1.0, 1.0)


# ------------------------------------------------------------- buffered Voronoi cells
def closest_pair(Ai, bi, Aj, bj, scale, yi0, yj0) -> float:
    """min || diag(scale)^-1 (y_i - y_j) || over y_i, y_j in their rows (SLSQP)."""
    inv = 1.0 / np.asarray(scale)

    def f(z):
        d = (z[:3] - z[3:]) * inv
        return d @ d

    cons = [
        {"type": "ineq", "fun": lambda z: bi - Ai @ z[:3]},
        {"type": "ineq", "fun": lambda z: bj - Aj @ z[3:]},
    ]
    res = minimize(
        f,
        np.concatenate([yi0, yj0]),
        method="SLSQP",
        constraints=cons,
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert res.success
    return math.sqrt(res.fun)


@pytest.mark.parametrize("scale", [(1.0, 1.0, 1.0), (1.0, 1.0, 2.5)])
@pytest.mark.parametrize("right_hand_deg", [0.0, 10.0, 30.0])
def test_bvc_rows_keep_the_pair_apart(scale, right_hand_deg):
    """Any pair of positions satisfying both vehicles' rows is at least `distance` apart
    (scaled); the closest such pair (an optimiser's answer) is exactly `distance` apart."""
    rng = np.random.default_rng(12)
    d = 0.6
    N = 8
    for _ in range(5):
        yi = rng.uniform(-2, 2, size=(N, 3))
        yj = rng.uniform(-2, 2, size=(N, 3))
        kw = {"rows": 1, "scale": scale, "right_hand_deg": right_hand_deg}
        Ai, bi = separation_halfspaces(yi, [yj], d, **kw)
        Aj, bj = separation_halfspaces(yj, [yi], d, **kw)
        for k in range(N):
            dmin = closest_pair(Ai[k], bi[k], Aj[k], bj[k], scale, yi[k], yj[k])
            assert dmin >= d - 1e-6
            assert dmin == pytest.approx(d, abs=1e-5)
        # random pairs of points in the cells
        zi = yi[:, None, :] + rng.uniform(-3, 3, size=(N, 4000, 3))
        zj = yj[:, None, :] + rng.uniform(-3, 3, size=(N, 4000, 3))
        ok = (np.einsum("nrj,nsj->nsr", Ai, zi) <= bi[:, None, :]).all(axis=2) & (
            np.einsum("nrj,nsj->nsr", Aj, zj) <= bj[:, None, :]
        ).all(axis=2)
        assert ok.sum() > 1000
        dist = np.linalg.norm((zi - zj) / np.asarray(scale), axis=2)
        assert dist[ok].min() >= d - 1e-12


def test_bvc_right_hand_rule_keeps_one_plane_and_turns_right():
    d, th = 0.5, 20.0
    yi = np.array([[0.0, 0.0, 1.0]])
    yj = np.array([[3.0, 0.0, 1.0]])
    Ai, bi = separation_halfspaces(yi, [yj], d, rows=1, right_hand_deg=th)
    Aj, bj = separation_halfspaces(yj, [yi], d, rows=1, right_hand_deg=th)
    t = math.radians(th)
    # the normal from i to j (+x) turned counter-clockwise seen from above
    np.testing.assert_allclose(Ai[0, 0], [math.cos(t), math.sin(t), 0.0], atol=1e-15)
    # the two rows are one plane: opposite normals, the gap between them the distance
    np.testing.assert_allclose(Aj[0, 0], -Ai[0, 0], atol=1e-15)
    assert bi[0, 0] + bj[0, 0] == pytest.approx(-d, abs=1e-12)
    # vehicle i, flying +x towards j, gets more room on its right (-y) than on its left
    right = np.array([1.0, -1.0, 0.0]) / math.sqrt(2)
    left = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    reach = lambda u: (bi[0, 0] - Ai[0, 0] @ yi[0]) / (Ai[0, 0] @ u)  # noqa: E731
    assert reach(right) > reach(left) > 0
    # and j, flying -x, on its right (+y)
    reach_j = lambda u: (bj[0, 0] - Aj[0, 0] @ yj[0]) / (Aj[0, 0] @ u)  # noqa: E731
    assert reach_j(np.array([-1.0, 1.0, 0.0])) > reach_j(np.array([-1.0, -1.0, 0.0])) > 0
    # without the turn the plane is the bisector pulled back by d/2 on each side
    A0, b0 = separation_halfspaces(yi, [yj], d, rows=1)
    np.testing.assert_allclose(A0[0, 0], [1, 0, 0], atol=1e-15)
    assert b0[0, 0] == pytest.approx(1.5 - d / 2)


def test_bvc_rows_nearest_neighbours_and_padding():
    own = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    far = np.array([[5.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # far at step 0, nearest at step 1
    near = np.array([[0.0, 2.0, 0.0], [0.0, 0.0, 3.0]])
    mid = np.array([[0.0, 0.0, -3.0], [-2.0, 0.0, 0.0]])
    A, b = separation_halfspaces(own, [far, near, mid], 1.0, rows=2)
    assert A.shape == (2, 2, 3)
    np.testing.assert_allclose(A[0], [[0, 1, 0], [0, 0, -1]], atol=1e-15)
    np.testing.assert_allclose(A[1], [[0, 1, 0], [-1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(b[0], [0.5, 1.0], atol=1e-15)
    A5, b5 = separation_halfspaces(own, [far], 1.0, rows=3)
    np.testing.assert_array_equal(A5[:, 1:], 0.0)
    np.testing.assert_array_equal(b5[:, 1:], FREE)
    A0, b0 = separation_halfspaces(own, [], 1.0, rows=2)
    assert np.all(A0 == 0.0) and np.all(b0 == FREE)
    # a neighbour whose plan is unknown at a step (NaN) is skipped there
    gap = far.copy()
    gap[1] = np.nan
    Ag, bg = separation_halfspaces(own, [gap], 1.0, rows=1)
    np.testing.assert_allclose(Ag[0, 0], [1, 0, 0])
    assert np.all(Ag[1] == 0.0) and bg[1, 0] == FREE
    with pytest.raises(ValueError, match="distance"):
        separation_halfspaces(own, [far], 0.0, rows=1)
    with pytest.raises(ValueError, match="right_hand_deg"):
        separation_halfspaces(own, [far], 1.0, rows=1, right_hand_deg=90.0)
    with pytest.raises(ValueError, match="scale"):
        separation_halfspaces(own, [far], 1.0, rows=1, scale=(1.0, 0.0, 1.0))


def test_many_mixed_shapes_give_the_rows_built_shape_by_shape():
    """obstacle_halfspaces over a field of mixed, rotated shapes (each kind computed at once)
    against rows written out from nearest_surface and signed_distance, one shape at a time:
    the nearest `rows` shapes within reach, nearest first."""
    rng = np.random.default_rng(21)
    shapes = []
    for i in range(30):
        c = tuple(rng.uniform(-4, 4, 3))
        if i % 3 == 0:
            shapes.append(
                Cylinder(c, float(rng.uniform(0.1, 0.5)), float(rng.uniform(0.2, 2)), _rot(i))
            )
        elif i % 3 == 1:
            shapes.append(Box(c, tuple(rng.uniform(0.1, 0.8, 3)), _rot(i)))
        else:
            shapes.append(Sphere(c, float(rng.uniform(0.1, 0.6))))
    p = rng.uniform(-4, 4, size=(25, 3))
    inflate, rows, reach = 0.2, 5, 1.5
    A, b = obstacle_halfspaces(shapes, p, inflate, rows, reach=reach)
    for j in range(p.shape[0]):
        sd = np.array([signed_distance(s, p[j : j + 1])[0] for s in shapes])
        order = [i for i in np.argsort(sd, kind="stable") if sd[i] <= reach][:rows]
        for r in range(rows):
            if r < len(order):
                s, n = nearest_surface(shapes[order[r]], p[j : j + 1])
                np.testing.assert_allclose(A[j, r], -n[0], atol=1e-12)
                assert b[j, r] == pytest.approx(-(n[0] @ s[0] + inflate), abs=1e-12)
            else:
                assert np.all(A[j, r] == 0.0) and b[j, r] == FREE
    assert np.any(b < FREE) and np.any(b == FREE)  # both used and padded rows were checked


def test_bvc_distance_per_neighbour_and_nearest_by_the_gap():
    """One distance per neighbour (the pair's): each row is pulled back by half its pair's
    distance, and the nearest rows are those with the least gap (distance apart less the
    pair's distance)."""
    own = np.zeros((1, 3))
    a = np.array([[1.0, 0.0, 0.0]])  # 1.0 apart, keep 0.5: gap 0.5
    b = np.array([[0.0, 2.5, 0.0]])  # 2.5 apart, keep 2.4: gap 0.1
    A, bb = separation_halfspaces(own, [a, b], [0.5, 2.4], rows=2)
    np.testing.assert_allclose(A[0], [[0, 1, 0], [1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(bb[0], [1.25 - 1.2, 0.5 - 0.25], atol=1e-15)
    A1, _ = separation_halfspaces(own, [a, b], [0.5, 2.4], rows=1)
    np.testing.assert_allclose(A1[0, 0], [0, 1, 0], atol=1e-15)
    with pytest.raises(ValueError, match="one per other plan"):
        separation_halfspaces(own, [a, b], [0.5], rows=1)
