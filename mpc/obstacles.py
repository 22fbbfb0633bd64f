"""Obstacles and neighbours as linear rows on the MPC's predicted positions (issue 28).

Pure numpy, vectorised over points, no simulator import. Three convex shapes (:class:`Box`,
:class:`Cylinder`, :class:`Sphere`), their exact signed distance and nearest surface point, and
two ways of turning the world around a plan into half-spaces ``a . y <= b`` on the predicted
positions y(k+1..k+N) (eq. 31), so that the MPC's problem stays a QP:

* :func:`obstacle_halfspaces`: a separating hyperplane per obstacle and prediction step. For
  the step's point p of the previous plan, the shape's nearest surface point s and its outward
  normal n, the row keeps y on the far side of the plane tangent to the shape inflated by
  ``inflate`` at s + inflate n: n . y >= n . s + inflate. The shape is convex, so the plane
  through s with normal n supports it, and the inflated shape lies wholly on the other side:
  every y satisfying the row is at least ``inflate`` from the shape. The rows of one step
  together form a convex safe set around p (a convex safe corridor of one cell per step, as
  in Liu et al., "Planning dynamically feasible trajectories for quadrotors using safe flight
  corridors", RA-L 2017, with the cell built from the previous plan). Inside a shape (or
  within ``inflate`` of it) the normal is that of the face, or direction, of least
  penetration, so the row still bounds the shape and pushes the plan out the shortest way.
* :func:`separation_halfspaces`: buffered Voronoi cells (Zhou, Wang, Bandyopadhyay and
  Schwager, "Fast, on-line collision avoidance for dynamic vehicles using buffered Voronoi
  cells", IEEE RA-L 2(2), 2017): per step, each pair of vehicles is split by the bisecting
  plane of their planned positions, pulled back by half the separation on each side. If
  both vehicles keep to their rows they are at least the separation apart. The normal may
  be turned about world z by the right-hand rule of their section on deadlocks (every
  vehicle turns its normal the same way, so the two rows stay parallel planes and the
  guarantee holds); in a symmetric swap this makes every vehicle pass the others on its
  right instead of all stopping at the centre.

Unused rows are ``a = 0, b = FREE`` so that every step has the same number of rows and the
QP's shape never changes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

IDENTITY: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
"""The identity rotation, 9 floats row-major."""

FREE = 1e9
"""The b of an unused row (its a is 0): 0 . y <= FREE holds for every y."""


def _rotation(rotation: Sequence[float], what: str) -> np.ndarray:
    R = np.asarray(rotation, dtype=float)
    if R.shape != (9,) or not np.all(np.isfinite(R)):
        raise ValueError(f"{what}.rotation must be 9 finite floats (row-major 3x3), got {rotation}")
    R = R.reshape(3, 3)
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0:
        raise ValueError(f"{what}.rotation must be a rotation matrix (orthonormal, det +1)")
    return R


def _vec3(v: Sequence[float], name: str) -> None:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite floats, got {v}")


def _positive(v: float, name: str) -> None:
    if not (isinstance(v, int | float) and math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class Box:
    """A box: centre [m] (world), half extents [m] along its own axes, and its orientation.

    ``rotation`` is the body-to-world rotation matrix, 9 floats row-major: a point p_b in the
    box's frame is at ``center + R p_b`` in the world.
    """

    center: tuple[float, float, float]
    half_size: tuple[float, float, float]
    rotation: tuple[float, ...] = IDENTITY

    def __post_init__(self) -> None:
        _vec3(self.center, "Box.center")
        _vec3(self.half_size, "Box.half_size")
        for i, h in enumerate(self.half_size):
            _positive(float(h), f"Box.half_size[{i}]")
        _rotation(self.rotation, "Box")


@dataclass(frozen=True)
class Cylinder:
    """A solid cylinder: centre [m], radius [m], half height [m]; its axis is the rotation's
    third column (body-to-world, 9 floats row-major; identity: a vertical cylinder)."""

    center: tuple[float, float, float]
    radius: float
    half_height: float
    rotation: tuple[float, ...] = IDENTITY

    def __post_init__(self) -> None:
        _vec3(self.center, "Cylinder.center")
        _positive(self.radius, "Cylinder.radius")
        _positive(self.half_height, "Cylinder.half_height")
        _rotation(self.rotation, "Cylinder")


@dataclass(frozen=True)
class Sphere:
    """A solid sphere: centre [m] and radius [m]."""

    center: tuple[float, float, float]
    radius: float

    def __post_init__(self) -> None:
        _vec3(self.center, "Sphere.center")
        _positive(self.radius, "Sphere.radius")


Shape = Box | Cylinder | Sphere
"""The obstacle shapes."""


def _points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {p.shape}")
    return p


def _local(shape: Box | Cylinder, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points in the shape's frame, R' (p - c), and R."""
    R = np.asarray(shape.rotation, dtype=float).reshape(3, 3)
    return (p - np.asarray(shape.center, dtype=float)) @ R, R


def signed_distance(shape: Shape, points: np.ndarray) -> np.ndarray:
    """Euclidean signed distance [m] from each point to the shape's surface, < 0 inside.

    Parameters
    ----------
    shape : Box, Cylinder or Sphere
    points : (n, 3) array
        World positions [m].

    Returns
    -------
    (n,) array
        Outside: the distance to the nearest point of the shape; inside: minus the distance
        to the nearest point of its surface (the depth of penetration).
    """
    p = _points(points)
    if isinstance(shape, Sphere):
        return np.linalg.norm(p - np.asarray(shape.center, dtype=float), axis=1) - shape.radius
    q, _ = _local(shape, p)
    if isinstance(shape, Box):
        d = np.abs(q) - np.asarray(shape.half_size, dtype=float)
    elif isinstance(shape, Cylinder):
        d = np.stack(
            [np.hypot(q[:, 0], q[:, 1]) - shape.radius, np.abs(q[:, 2]) - shape.half_height],
            axis=1,
        )
    else:
        raise TypeError(f"shape must be a Box, Cylinder or Sphere, got {type(shape).__name__}")
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
    inside = np.minimum(d.max(axis=1), 0.0)
    return outside + inside


def nearest_surface(shape: Shape, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The surface point nearest each point and the shape's outward unit normal there.

    Outside the shape the normal is (p - s) / |p - s|, the direction from the surface to the
    point. Inside (or on the surface) it is the normal of the face, or the radial or axial
    direction, of least penetration: moving p along it by its depth reaches the surface the
    shortest way. At a point with no unique answer (a box's or cylinder's centre, a sphere's
    centre) the first candidate is taken (the box's lowest axis index, the cylinder's local
    x, the sphere's +z). Either way the plane through s with normal n supports the shape
    (the shape lies in n . (y - s) <= 0), which :func:`obstacle_halfspaces` relies on.

    Parameters
    ----------
    shape : Box, Cylinder or Sphere
    points : (n, 3) array
        World positions [m].

    Returns
    -------
    surface : (n, 3) array
        Nearest surface points [m], world frame.
    normal : (n, 3) array
        Outward unit normals, world frame.
    """
    p = _points(points)
    if isinstance(shape, Sphere):
        c = np.asarray(shape.center, dtype=float)
        d = p - c
        r = np.linalg.norm(d, axis=1)
        n = np.empty_like(d)
        big = r > 0.0
        n[big] = d[big] / r[big, None]
        n[~big] = (0.0, 0.0, 1.0)
        return c + shape.radius * n, n
    q, R = _local(shape, p)
    if isinstance(shape, Box):
        s_l, n_l = _box_nearest(np.asarray(shape.half_size, dtype=float), q)
    elif isinstance(shape, Cylinder):
        s_l, n_l = _cylinder_nearest(shape.radius, shape.half_height, q)
    else:
        raise TypeError(f"shape must be a Box, Cylinder or Sphere, got {type(shape).__name__}")
    return s_l @ R.T + np.asarray(shape.center, dtype=float), n_l @ R.T


def _sign(x: np.ndarray) -> np.ndarray:
    """+1 for x >= 0, -1 otherwise (a point on a symmetry plane takes the + side)."""
    return np.where(x >= 0.0, 1.0, -1.0)


def _box_nearest(h: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest surface points and normals of boxes of half extents h ((3,) or one row per
    point, (k, 3)) to the points q (k, 3), all in the box's frame."""
    h = np.broadcast_to(h, q.shape)
    d = np.abs(q) - h
    out = d.max(axis=1) > 0.0
    s = np.empty_like(q)
    n = np.zeros_like(q)
    # outside: the clamped point; the normal points from it to q
    qo = q[out]
    ho = h[out]
    so = np.clip(qo, -ho, ho)
    diff = qo - so
    s[out] = so
    n[out] = diff / np.linalg.norm(diff, axis=1, keepdims=True)
    # inside or on the surface: the face of least penetration (largest d)
    ins = ~out
    qi = q[ins]
    axis = d[ins].argmax(axis=1)
    rows = np.arange(qi.shape[0])
    sg = _sign(qi[rows, axis])
    si = qi.copy()
    si[rows, axis] = sg * h[ins][rows, axis]
    ni = np.zeros_like(qi)
    ni[rows, axis] = sg
    s[ins] = si
    n[ins] = ni
    return s, n


def _cylinder_nearest(
    radius: float | np.ndarray, half_height: float | np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest surface points and normals of cylinders (radius and half height: numbers or
    one per point, (k,)) to the points q (k, 3), all in the cylinder's frame."""
    radius = np.broadcast_to(np.asarray(radius, dtype=float), q.shape[:1])
    half_height = np.broadcast_to(np.asarray(half_height, dtype=float), q.shape[:1])
    r = np.hypot(q[:, 0], q[:, 1])
    u = np.zeros((q.shape[0], 2))
    big = r > 0.0
    u[big] = q[big, :2] / r[big, None]
    u[~big] = (1.0, 0.0)
    dr = r - radius
    dz = np.abs(q[:, 2]) - half_height
    out = np.maximum(dr, dz) > 0.0
    s = np.empty_like(q)
    n = np.empty_like(q)
    # outside: clamp in the (radial, axial) half-plane
    rc = np.minimum(r, radius)
    zc = np.clip(q[:, 2], -half_height, half_height)
    so = np.column_stack([rc[:, None] * u, zc])[out]
    diff = q[out] - so
    s[out] = so
    n[out] = diff / np.linalg.norm(diff, axis=1, keepdims=True)
    # inside or on the surface: the side (radial) or a cap (axial), whichever is nearer
    ins = ~out
    side = ins & (dr >= dz)
    cap = ins & ~side
    s[side] = np.column_stack([radius[side, None] * u[side], q[side, 2]])
    n[side] = np.column_stack([u[side], np.zeros(int(side.sum()))])
    sg = _sign(q[cap, 2])
    s[cap] = np.column_stack([q[cap, :2], sg * half_height[cap]])
    n[cap] = np.column_stack([np.zeros((int(cap.sum()), 2)), sg])
    return s, n


def _nearest_many(shapes: Sequence[Shape], p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`nearest_surface` of every shape at every point, (m, n, 3) each, computed per
    kind of shape at once (one pass of numpy for all cylinders, all boxes, all spheres)."""
    m, n_pts = len(shapes), p.shape[0]
    surf = np.empty((m, n_pts, 3))
    norm = np.empty((m, n_pts, 3))
    kinds: dict[type, list[int]] = {}
    for i, shape in enumerate(shapes):
        if not isinstance(shape, Box | Cylinder | Sphere):
            raise TypeError(f"shape must be a Box, Cylinder or Sphere, got {type(shape).__name__}")
        kinds.setdefault(type(shape), []).append(i)
    for kind, idx in kinds.items():
        group = [shapes[i] for i in idx]
        C = np.array([g.center for g in group], dtype=float)  # (g, 3)
        d = p[None, :, :] - C[:, None, :]  # (g, n, 3)
        if kind is Sphere:
            rad = np.array([g.radius for g in group], dtype=float)
            r = np.linalg.norm(d, axis=2)
            nn = np.empty_like(d)
            big = r > 0.0
            nn[big] = d[big] / r[big][:, None]
            nn[~big] = (0.0, 0.0, 1.0)
            surf[idx] = C[:, None, :] + rad[:, None, None] * nn
            norm[idx] = nn
            continue
        Rm = np.array([g.rotation for g in group], dtype=float).reshape(-1, 3, 3)
        q = np.matmul(d, Rm).reshape(-1, 3)  # (p - c) R, per shape
        if kind is Box:
            h = np.repeat(np.array([g.half_size for g in group], dtype=float), n_pts, axis=0)
            s_l, n_l = _box_nearest(h, q)
        else:
            rad = np.repeat(np.array([g.radius for g in group], dtype=float), n_pts)
            hh = np.repeat(np.array([g.half_height for g in group], dtype=float), n_pts)
            s_l, n_l = _cylinder_nearest(rad, hh, q)
        s_l = s_l.reshape(len(idx), n_pts, 3)
        n_l = n_l.reshape(len(idx), n_pts, 3)
        Rt = Rm.transpose(0, 2, 1)
        surf[idx] = np.matmul(s_l, Rt) + C[:, None, :]
        norm[idx] = np.matmul(n_l, Rt)
    return surf, norm


def _bounding_radius(shape: Shape) -> float:
    """The radius of the smallest sphere about the shape's centre that holds it [m]."""
    if isinstance(shape, Sphere):
        return float(shape.radius)
    if isinstance(shape, Box):
        return float(np.linalg.norm(shape.half_size))
    return math.hypot(shape.radius, shape.half_height)


def _check_rows(rows: int) -> None:
    if isinstance(rows, bool) or not isinstance(rows, int | np.integer) or rows < 0:
        raise ValueError(f"rows must be an integer >= 0, got {rows!r}")


def obstacle_halfspaces(
    shapes: Sequence[Shape],
    points: np.ndarray,
    inflate: float,
    rows: int,
    reach: float = math.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Per prediction step, one separating half-space for each of the nearest obstacles.

    For step j and a shape with nearest surface point s and outward normal n at points[j]
    (:func:`nearest_surface`), the row is -n . y <= -(n . s + inflate): the half-space beyond
    the plane tangent to the shape inflated by ``inflate`` at its point s + inflate n. The
    inflated shape lies wholly outside the half-space (the shape is convex, so the plane
    through s supports it), so any y in it keeps at least ``inflate`` from the shape; the
    point itself satisfies the row exactly when it is at least ``inflate`` from the shape.
    Inside the inflated shape n is the direction of least penetration and the row pushes
    the plan out that way.

    Parameters
    ----------
    shapes : sequence of Box, Cylinder, Sphere
        The obstacles.
    points : (N, 3) array
        The previous plan's positions for steps 1..N [m] (the rows are for the same steps).
    inflate : float
        The clearance to keep [m] (the vehicle's bounding radius plus a margin), >= 0.
    rows : int
        Rows per step: the ``rows`` shapes nearest points[j] (by signed distance, nearest
        first) are constrained.
    reach : float
        Only shapes whose signed distance from points[j] is at most ``reach`` [m] get a row
        (infinite: every shape, up to ``rows``). A finite reach also saves time: shapes whose
        bounding sphere is farther than ``reach`` from every point are not looked at.

    Returns
    -------
    A : (N, rows, 3) array
        Row normals; unused rows 0.
    b : (N, rows) array
        Bounds [m]; unused rows :data:`FREE`.
    """
    p = _points(points)
    _check_rows(rows)
    if not (math.isfinite(inflate) and inflate >= 0.0):
        raise ValueError(f"inflate must be a finite number >= 0, got {inflate!r}")
    n_pts = p.shape[0]
    A = np.zeros((n_pts, rows, 3))
    b = np.full((n_pts, rows), FREE)
    if rows == 0 or not shapes or n_pts == 0:
        return A, b
    if math.isfinite(reach):  # drop shapes whose bounding sphere is beyond reach of every point
        centres = np.array([sh.center for sh in shapes], dtype=float)
        bound = np.array([_bounding_radius(sh) for sh in shapes])
        gap = np.linalg.norm(p[None, :, :] - centres[:, None, :], axis=2).min(axis=1) - bound
        shapes = [sh for sh, g in zip(shapes, gap, strict=True) if g <= reach]
        if not shapes:
            return A, b
    surf, norm = _nearest_many(shapes, p)
    # p = s + sd n inside and outside (nearest_surface), so sd = n . (p - s)
    dist = (norm * (p[None, :, :] - surf)).sum(axis=2)
    order = np.argsort(dist, axis=0, kind="stable")[:rows]  # (k, N): nearest shapes per step
    k = order.shape[0]
    steps = np.arange(n_pts)
    for r in range(k):
        idx = order[r]
        d = dist[idx, steps]
        use = d <= reach
        nrm = norm[idx, steps]
        a_r = -nrm
        b_r = -(np.einsum("ij,ij->i", nrm, surf[idx, steps]) + inflate)
        A[use, r] = a_r[use]
        b[use, r] = b_r[use]
    return A, b


def separation_halfspaces(
    own: np.ndarray,
    others: Sequence[np.ndarray],
    distance: float | Sequence[float],
    rows: int,
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0),
    right_hand_deg: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Buffered Voronoi cells per prediction step (Zhou et al., RA-L 2017).

    In the scaled coordinates w = diag(scale)^-1 y, per step j and neighbour k, with
    e = (w_k - w_own) / |w_k - w_own| turned by ``right_hand_deg`` about world z, the row is
    e . w <= e . (w_own + w_k) / 2 - distance / 2, i.e. a = diag(scale)^-1 e on y. The
    neighbour's own call makes the row -e . w <= -e . (w_own + w_k) / 2 - distance / 2 (its
    normal is -e before the turn, and the same turn of -e is -e after it), so if both keep
    to their rows, e . (w_k - w_own) >= distance and so
    ``|| diag(scale)^-1 (y_own - y_k) || >= distance``. The turn (every vehicle the same way,
    counter-clockwise seen from above) is the right-hand rule of the paper's section on
    deadlocks: each vehicle gets more room on its right, so vehicles that meet head-on pass
    each other on their right. A scale such as (1, 1, 2) makes the kept set an ellipsoid
    taller than wide (room below and above for downwash).

    The ``rows`` neighbours nearest own[j] (scaled distance less the pair's ``distance``) are
    constrained at step j; a pair is guaranteed only where both vehicles constrain each other
    (each is among the other's nearest ``rows``). Neighbours with a non-finite position at a
    step are skipped; a neighbour at exactly the same point gets the normal +x (turned),
    which cannot separate the pair (no plane can), so the slack of the MPC takes it.

    Parameters
    ----------
    own : (N, 3) array
        This vehicle's plan for steps 1..N [m].
    others : sequence of (N, 3) arrays
        The other vehicles' plans for the same steps [m].
    distance : float or sequence of floats
        The smallest scaled centre distance to keep [m], > 0: one for every neighbour, or one
        per neighbour (the pair's, e.g. the sum of the two bounding radii and a margin; both
        vehicles of a pair must use the same).
    rows : int
        Rows per step: the neighbours nearest own[j] (by scaled distance less the pair's
        ``distance``, nearest first).
    scale : (3,) floats
        Per-axis scale of the kept ellipsoid, each > 0.
    right_hand_deg : float
        The turn of the normals about world z [deg], in [0, 90).

    Returns
    -------
    A : (N, rows, 3) array
        Row normals on y; unused rows 0.
    b : (N, rows) array
        Bounds [m]; unused rows :data:`FREE`.
    """
    y = _points(own)
    _check_rows(rows)
    dists = np.asarray(distance, dtype=float)
    if dists.ndim == 0:
        dists = np.full(len(others), float(dists))
    if dists.shape != (len(others),) or not np.all(np.isfinite(dists)) or np.any(dists <= 0.0):
        raise ValueError(
            f"distance must be a finite number > 0 (or one per other plan), got {distance!r}"
        )
    sc = np.asarray(scale, dtype=float)
    if sc.shape != (3,) or not np.all(np.isfinite(sc)) or np.any(sc <= 0.0):
        raise ValueError(f"scale must be 3 finite numbers > 0, got {scale!r}")
    if not (math.isfinite(right_hand_deg) and 0.0 <= right_hand_deg < 90.0):
        raise ValueError(f"right_hand_deg must be in [0, 90), got {right_hand_deg!r}")
    n_pts = y.shape[0]
    A = np.zeros((n_pts, rows, 3))
    b = np.full((n_pts, rows), FREE)
    if rows == 0 or not others or n_pts == 0:
        return A, b
    oth = np.stack([np.asarray(o, dtype=float) for o in others])
    if oth.shape[1:] != y.shape:
        raise ValueError(f"every plan in others must have shape {y.shape}, got {oth.shape[1:]}")
    inv = 1.0 / sc
    w = y * inv  # (N, 3)
    wo = oth * inv  # (K, N, 3)
    diff = wo - w  # (K, N, 3): own -> neighbour
    dist = np.linalg.norm(diff, axis=2)  # (K, N)
    valid = np.isfinite(dist)
    dist = np.where(valid, dist, np.inf)
    e = np.zeros_like(diff)
    pos = valid & (dist > 0.0)
    e[pos] = diff[pos] / dist[pos][:, None]
    e[valid & ~pos] = (1.0, 0.0, 0.0)
    if right_hand_deg:
        th = math.radians(right_hand_deg)
        c, s = math.cos(th), math.sin(th)
        ex, ey = e[..., 0].copy(), e[..., 1].copy()
        e[..., 0] = c * ex - s * ey
        e[..., 1] = s * ex + c * ey
    mid = 0.5 * (w + np.where(valid[..., None], wo, 0.0))  # (K, N, 3)
    bound = np.einsum("knj,knj->kn", e, mid) - 0.5 * dists[:, None]
    order = np.argsort(dist - dists[:, None], axis=0, kind="stable")[:rows]  # (k, N)
    steps = np.arange(n_pts)
    for r in range(order.shape[0]):
        idx = order[r]
        use = valid[idx, steps]
        A[use, r] = e[idx, steps][use] * inv
        b[use, r] = bound[idx, steps][use]
    return A, b
