"""Thrust constraints: the pyramid of Sec. 3.2.1, eq. (18)-(29), its prediction form, and the
exact cone of Problem 1.

The true set of Problem 1 is the cone piece {phi <= phi_max, f_min <= |f| <= f_max}.
Eq. (19)-(23) inscribe a square in the cone's circular cross-section (decision 2: the paper
calls the pyramid "circumscribed", but its equations give the inscribed one), and eq. (18)
bounds f_z (decision 3), so the linear set lies inside the true set: it is conservative.

Three sets are offered (``MPCConfig.constraint``):

- ``"pyramid"``: the inscribed n-gon pyramid (n = 4: eq. 25-26), inside the cone;
- ``"circumscribed"``: the n-gon pyramid whose faces touch the cone from outside; its corners
  reach the tilt atan(tan(phi_max)/cos(pi/n)) > phi_max;
- ``"cone"``: the convex set ||f_xy|| <= tan(phi_max) f_z, ||f|| <= f_max, f_z >= f_min
  (eq. 15-18 without linearisation; f_min on f_z as in decision 3), solved as an SOCP.
"""

from __future__ import annotations

import math

import numpy as np

from quadmpc.errors import ConfigError

CONSTRAINT_SETS = ("pyramid", "circumscribed", "cone")
"""The thrust sets the MPC can enforce (``MPCConfig.constraint``)."""


def largest_tilt(constraint: str, phi_max: float, facets: int = 4) -> float:
    """Largest tilt [rad] of a thrust vector inside the set: phi_max for the inscribed pyramid
    and the cone, atan(tan(phi_max)/cos(pi/n)) in the corners of the circumscribed pyramid."""
    if constraint == "circumscribed":
        return math.atan(math.tan(phi_max) / math.cos(math.pi / facets))
    if constraint in ("pyramid", "cone"):
        return phi_max
    names = ", ".join(repr(c) for c in CONSTRAINT_SETS)
    raise ConfigError(f"constraint must be one of {names}, got {constraint!r}")


def tilt_towards(
    constraint: str, phi_max: float, facets: int, azimuth: np.ndarray | float
) -> np.ndarray:
    """Largest tilt [rad] of a thrust vector in the set towards ``azimuth`` [rad], any f_z.

    The polygons' side rows of eq. (24) are ``n . f_xy <= s f_z``; along a unit horizontal
    direction d the largest horizontal thrust per unit f_z is the minimum of s / (n . d) over
    the faces facing d, and the tilt its arctangent. The cone is a circle: phi_max everywhere.
    """
    az = np.atleast_1d(np.asarray(azimuth, dtype=float))
    if constraint == "cone":
        return np.full(az.shape, float(phi_max))
    # any valid thrust range: the side faces do not depend on it
    Lam, _ = thrust_pyramid(phi_max, 0.0, 1.0, facets, circumscribed=constraint == "circumscribed")
    side = Lam[:facets]
    d = np.column_stack([np.cos(az), np.sin(az)])
    dots = d @ side[:, :2].T  # (n_az, facets)
    facing = dots > 1e-12
    r = np.where(facing, -side[:, 2] / np.where(facing, dots, 1.0), np.inf)
    return np.arctan(r.min(axis=1))


def thrust_pyramid(
    phi_max: float, f_min: float, f_max: float, facets: int = 4, *, circumscribed: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Linear set Lambda f <= lambda on the thrust vector f [N]: eq. (24)-(26).

    With ``facets = 4`` the rows are exactly eq. (25)-(26): four side faces
    +-f_x, +-f_y <= (sqrt(2)/2) tan(phi_max) f_z (eq. 22-23), then -f_z <= -f_min and
    f_z <= f_max cos(phi_max) (eq. 18). With ``facets = n`` the side faces are those of the
    regular n-gon inscribed in the cone's circle of radius f_z tan(phi_max), with the first
    faces' normals along +-x and +-y when n is a multiple of 4 (so n = 4 is the paper's set);
    every n keeps the set inside the cone.

    With ``circumscribed=True`` the n-gon circumscribes the circle instead (apothem
    f_z tan(phi_max), faces tangent to the cone): +-f_x, +-f_y <= tan(phi_max) f_z for n = 4.
    The set then contains the cone and its corners tilt by phi_c = atan(tan(phi_max)/cos(pi/n)).
    The thrust magnitude is handled as eq. (18) does for the inscribed pyramid: f_z is capped
    at f_max cos(largest tilt of the set), here f_max cos(phi_c), so that every thrust of the
    set still has |f| <= f_max (the rotors' limit is not relaxed, only the tilt).

    Parameters
    ----------
    phi_max : float
        Maximum tilt [rad], 0 <= phi_max < pi/2.
    f_min, f_max : float
        Thrust bounds [N], 0 <= f_min <= f_max cos(phi_max).
    facets : int
        Number of side faces n >= 3.

    circumscribed : bool
        False: the inscribed pyramid (the paper's); True: the circumscribed one.

    Returns
    -------
    Lambda : (n + 2, 3) array, lam : (n + 2,) array
    """
    if not 0.0 <= phi_max < math.pi / 2:
        raise ConfigError(f"phi_max must be in [0, 90) deg, got {math.degrees(phi_max):.6g} deg")
    if int(facets) != facets or facets < 3:
        raise ConfigError(f"facets must be an integer >= 3, got {facets}")
    if f_min < 0.0 or f_min > f_max * math.cos(phi_max):
        raise ConfigError(
            f"f_min must be in [0, f_max*cos(phi_max)] = [0, {f_max * math.cos(phi_max):.6g}] N,"
            f" got {f_min}"
        )
    n = int(facets)
    # Inscribed regular n-gon of circumradius R = f_z tan(phi_max): apothem R cos(pi/n).
    # Face j has outward normal (cos a_j, sin a_j): c.f_xy <= cos(pi/n) tan(phi_max) f_z.
    # For n = 4 the apothem factor is cos(pi/4) = sqrt(2)/2, eq. (22)-(23).
    # Circumscribed: apothem R itself, c.f_xy <= tan(phi_max) f_z.
    if circumscribed:
        slope = math.tan(phi_max)
        top = f_max * math.cos(largest_tilt("circumscribed", phi_max, n))
        if f_min > top:
            raise ConfigError(
                f"f_min must be in [0, f_max*cos(corner tilt)] = [0, {top:.6g}] N, got {f_min}"
            )
    else:
        slope = math.cos(math.pi / n) * math.tan(phi_max)
        top = f_max * math.cos(phi_max)
    if n == 4:
        normals = [(-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)]  # row order of eq. (25)
    else:
        normals = [(math.cos(2 * math.pi * j / n), math.sin(2 * math.pi * j / n)) for j in range(n)]
    rows = [[cx, cy, -slope] for cx, cy in normals]
    rows += [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]
    Lambda = np.array(rows)
    lam = np.zeros(n + 2)
    lam[n] = -f_min
    lam[n + 1] = top
    return Lambda, lam


def in_thrust_cone(
    f: np.ndarray, phi_max: float, f_min: float, f_max: float, tol: float = 1e-9
) -> bool:
    """True when f [N] lies in the cone set ||f_xy|| <= tan(phi_max) f_z, ||f|| <= f_max,
    f_z >= f_min (Problem 1 with eq. 18's f_z bound), each within tol [N]."""
    fx, fy, fz = (float(c) for c in np.asarray(f, dtype=float))
    return (
        math.hypot(fx, fy) <= math.tan(phi_max) * fz + tol
        and math.sqrt(fx * fx + fy * fy + fz * fz) <= f_max + tol
        and fz >= f_min - tol
    )


def input_constraints(
    Lambda: np.ndarray, lam: np.ndarray, mass: float, g: float
) -> tuple[np.ndarray, np.ndarray]:
    """The thrust set in terms of u = f/m - [0, 0, g] (eq. 4): eq. (27)-(29).

    Lambda_bar = m Lambda (eq. 28), lam_bar = lam - m Lambda [0, 0, g] (eq. 29), so that
    Lambda f <= lam  <=>  Lambda_bar u <= lam_bar.
    """
    Lambda = np.asarray(Lambda, dtype=float)
    lam = np.asarray(lam, dtype=float)
    if Lambda.ndim != 2 or Lambda.shape[1] != 3 or lam.shape != (Lambda.shape[0],):
        raise ConfigError(f"Lambda must be (k, 3) and lam (k,), got {Lambda.shape}, {lam.shape}")
    Lambda_bar = mass * Lambda
    lam_bar = lam - mass * Lambda @ np.array([0.0, 0.0, g])
    return Lambda_bar, lam_bar


def stacked_constraints(
    Lambda_bar: np.ndarray, lam_bar: np.ndarray, M: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Prediction form of eq. (40)-(44): S Delta u_M <= lam_bar_M - L u(k-1).

    Returns
    -------
    S : (k M, 3 M) array
        Lambda_bar_bar T_M (eq. 43, 41, 44).
    lam_bar_M : (k M,) array
        [lam_bar]_M.
    L : (k M, 3) array
        Lambda_bar_bar [I_3]_M, so that the right-hand side of eq. (44) is lam_bar_M - L u(k-1).
    """
    k = Lambda_bar.shape[0]
    T_M = np.kron(np.tril(np.ones((M, M))), np.eye(3))  # eq. (41)
    Lbb = np.kron(np.eye(M), Lambda_bar)  # eq. (43)
    S = Lbb @ T_M
    L = np.tile(Lambda_bar, (M, 1))
    lam_bar_M = np.tile(lam_bar, M)
    assert S.shape == (k * M, 3 * M)
    return S, lam_bar_M, L


def stacked_cone(
    phi_max: float, f_min: float, f_max: float, mass: float, g: float, M: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[str, int]]]:
    """The cone set of Problem 1 on the M moves, in conic form A Du + s = b0 + L u(k-1), s in K.

    The thrust of move j (j = 0..M-1) is f_j = m (u(k-1) + sum_{i<=j} Du_i + [0, 0, g])
    (eq. 4 with u(k+j) = u(k-1) + T_M Du, eq. 41). Per move, in this row order:

    - f_z,j - f_min >= 0                                      (eq. 18; a nonnegative row)
    - (tan(phi_max) f_z,j, f_x,j, f_y,j) in SOC3, i.e. ||f_xy,j|| <= tan(phi_max) f_z,j (eq. 15)
    - (f_max, f_x,j, f_y,j, f_z,j) in SOC4, i.e. ||f_j|| <= f_max                       (eq. 16)

    Each block is s = a + W f_j with a constant a and a (d, 3) selector W, so
    A = -m W E_j (E_j = [I_3 ... I_3 0 ...], the first j+1 blocks: row j of T_M),
    b0 = a + m g W e_z and L = m W.

    Returns
    -------
    A : (8 M, 3 M) array
    b0 : (8 M,) array
    L : (8 M, 3) array
        b = b0 + L u(k-1).
    cones : list of (kind, dim)
        ("nonneg", 1), ("soc", 3), ("soc", 4) per move, in row order.
    """
    if not 0.0 <= phi_max < math.pi / 2:
        raise ConfigError(f"phi_max must be in [0, 90) deg, got {math.degrees(phi_max):.6g} deg")
    if not 0.0 <= f_min <= f_max:
        raise ConfigError(f"f_min must be in [0, f_max] = [0, {f_max:.6g}] N, got {f_min}")
    t = math.tan(phi_max)
    W = np.array(
        [
            [0.0, 0.0, 1.0],  # f_z - f_min >= 0
            [0.0, 0.0, t],  # SOC3: tan(phi) f_z >= ||(f_x, f_y)||
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0],  # SOC4: f_max >= ||(f_x, f_y, f_z)||
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ]
    )
    a = np.array([-f_min, 0.0, 0.0, 0.0, f_max, 0.0, 0.0, 0.0])
    d = W.shape[0]
    T_M = np.kron(np.tril(np.ones((M, M))), np.eye(3))  # eq. (41)
    A = -mass * np.kron(np.eye(M), W) @ T_M
    b0 = np.tile(a + mass * g * W[:, 2], M)
    L = np.tile(mass * W, (M, 1))
    cones = [("nonneg", 1), ("soc", 3), ("soc", 4)] * M
    assert A.shape == (d * M, 3 * M)
    return A, b0, L, cones
