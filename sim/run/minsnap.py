"""Minimum-snap trajectories through timed waypoints (pure numpy/scipy, no simulator).

D. Mellinger and V. Kumar, "Minimum snap trajectory generation and control for quadrotors",
IEEE ICRA 2011, pp. 2520-2525, Sec. IV: each axis is a piecewise polynomial of order 7 between
consecutive waypoints, and the coefficients minimise the integral of the squared snap (the 4th
time derivative of the position) subject to linear equality constraints: the position at every
waypoint, continuity of the derivatives 1 to 4 (velocity to snap) at the interior waypoints, and
here rest at both ends (zero velocity, acceleration and jerk at the first and the last waypoint).
The equality-constrained quadratic program is solved through its KKT system (eq. (8)-(9) of the
paper state the QP; its optimality conditions are the linear system below).

Each segment i (from t_i to t_{i+1}, duration T_i) is written in the normalised time
tau = (t - t_i) / T_i in [0, 1]: p_i(t) = sum_k c_ik tau^k, k = 0..7, so that the coefficients
stay of the size of the positions whatever the durations; the r-th time derivative is
d^r p_i / dt^r = T_i^-r sum_k k!/(k-r)! c_ik tau^(k-r).
"""

from __future__ import annotations

import math

import numpy as np

ORDER = 7
"""Polynomial order per segment (8 coefficients): the lowest that leaves the snap free while
the derivatives up to jerk are fixed at both ends of a rest-to-rest segment."""

_NC = ORDER + 1


def _falling(k: int, r: int) -> float:
    """k! / (k - r)!: the factor the r-th derivative of tau^k carries (0 when r > k)."""
    return float(math.perm(k, r)) if r <= k else 0.0


def snap_cost_matrix() -> np.ndarray:
    """Q0 (8, 8): integral over tau in [0, 1] of (d^4 p / d tau^4)^2 = c^T Q0 c.

    Q0[j, k] = j!/(j-4)! k!/(k-4)! / (j + k - 7) for j, k >= 4, else 0. A segment of duration T
    costs c^T Q0 c / T^7 in time units (snap = p''''(tau) / T^4, dt = T dtau).
    """
    q = np.zeros((_NC, _NC))
    for j in range(4, _NC):
        for k in range(4, _NC):
            q[j, k] = _falling(j, 4) * _falling(k, 4) / (j + k - 7)
    return q


def _row(r: int, tau: float) -> np.ndarray:
    """The 8 factors of d^r p / d tau^r at ``tau`` (normalised time)."""
    return np.array(
        [_falling(k, r) * tau ** (k - r) if k >= r else 0.0 for k in range(_NC)], dtype=float
    )


MAX_DURATION_RATIO = 100.0
"""Largest ratio of the longest to the shortest segment duration :func:`coefficients` accepts.

The snap cost of a segment scales as T^-7, so uneven durations make the KKT system badly
scaled: with the equilibration and refinement below, the solution agrees with an independent
one (the degree-7 interpolating spline, which is the same optimum) to about 2e-7 relative at a
ratio of 100 and only 1e-5 at 300 (measured on random waypoints)."""


def coefficients(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The minimum-snap coefficients through ``positions`` at ``times``, at rest at both ends.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Waypoint times [s], strictly increasing, n >= 2, with segment durations within a ratio
        of :data:`MAX_DURATION_RATIO` of each other (ValueError otherwise).
    positions : ndarray, shape (n, d)
        Waypoints [m] (d = 3 axes, world frame); the axes are independent problems sharing one
        KKT matrix.

    Returns
    -------
    ndarray, shape (n - 1, 8, d)
        c[i, k, axis]: coefficient of tau^k on segment i (see the module docstring).

    The unknowns are the 8 (n - 1) coefficients per axis; the constraints are the positions at
    both ends of every segment (2 (n - 1)), the continuity of the derivatives 1-4 at the n - 2
    interior waypoints (4 (n - 2)) and rest at the ends (3 + 3). The KKT system
    [[2 Q, A^T], [A, 0]] [c; lambda] = [0; b] is sparse and solved by LU (scipy.sparse) after a
    symmetric (Ruiz) equilibration, with three steps of iterative refinement; it is regular
    because a direction with zero snap on every segment is a cubic per segment, which the rest
    conditions and the continuity pin to zero.
    """
    # imported on use, for import cost: scipy
    from scipy.sparse import block_diag, bmat, coo_matrix, diags
    from scipy.sparse.linalg import splu

    t = np.asarray(times, dtype=float)
    p = np.asarray(positions, dtype=float)
    m = t.size - 1
    if m < 1 or p.ndim != 2 or p.shape[0] != t.size:
        raise ValueError("coefficients: need n >= 2 times and one position (row) per time")
    dur = np.diff(t)
    if not np.all(dur > 0):
        raise ValueError("coefficients: times must increase strictly")
    if dur.max() > MAX_DURATION_RATIO * dur.min():
        raise ValueError(
            f"coefficients: segment durations from {dur.min():g} s to {dur.max():g} s differ by "
            f"more than {MAX_DURATION_RATIO:g} times"
        )
    # the objective scaled by t_ref^7 (the same optimum): weights near 1 for typical segments
    t_ref = float(np.exp(np.mean(np.log(dur))))
    q0 = snap_cost_matrix()
    nv = _NC * m
    q = block_diag([2.0 * q0 * (t_ref / d) ** 7 for d in dur], format="csc")
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    rhs: list[np.ndarray] = []
    zero = np.zeros(p.shape[1])

    def add(entries: list[tuple[int, np.ndarray]], b: np.ndarray) -> None:
        r = len(rhs)
        for seg, coef in entries:
            nz = np.flatnonzero(coef)
            rows.append(np.full(nz.size, r))
            cols.append(_NC * seg + nz)
            vals.append(coef[nz])
        rhs.append(b)

    start, end = _row(0, 0.0), _row(0, 1.0)
    for i in range(m):
        add([(i, start)], p[i])
        add([(i, end)], p[i + 1])
    for i in range(m - 1):
        # d^r p_i/dt^r (t_i+1) = d^r p_i+1/dt^r (t_i+1), both sides times min(T_i, T_i+1)^r
        short = min(dur[i], dur[i + 1])
        for r in range(1, 5):
            left, right = (short / dur[i]) ** r, (short / dur[i + 1]) ** r
            add([(i, left * _row(r, 1.0)), (i + 1, -right * _row(r, 0.0))], zero)
    for r in range(1, 4):  # rest: velocity, acceleration, jerk zero at both ends
        add([(0, _row(r, 0.0))], zero)
        add([(m - 1, _row(r, 1.0))], zero)
    a = coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(len(rhs), nv),
    )
    kkt = bmat([[q, a.T], [a, None]], format="csc")
    b = np.vstack([np.zeros((nv, p.shape[1])), np.asarray(rhs)])
    d = np.ones(kkt.shape[0])  # Ruiz: D K D with every row's largest entry near 1
    for _ in range(20):
        scaled = diags(d) @ kkt @ diags(d)
        norm = np.sqrt(np.asarray(abs(scaled).max(axis=1).todense()).ravel())
        d /= np.where(norm > 0, norm, 1.0)
    lu = splu((diags(d) @ kkt @ diags(d)).tocsc())
    x = d[:, None] * lu.solve(d[:, None] * b)
    for _ in range(3):  # iterative refinement on the unscaled system
        x += d[:, None] * lu.solve(d[:, None] * (b - kkt @ x))
    return x[:nv].reshape(m, _NC, p.shape[1])


def evaluate(times: np.ndarray, coef: np.ndarray, t: np.ndarray, order: int = 0) -> np.ndarray:
    """The ``order``-th time derivative of the piecewise polynomial at times ``t``.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Waypoint times [s] (the segments' ends).
    coef : ndarray, shape (n - 1, 8, d)
        From :func:`coefficients`.
    t : ndarray, shape (k,)
        Query times [s].
    order : int
        0 position [m], 1 velocity [m/s], 2 acceleration [m/s^2], 3 jerk [m/s^3], 4 snap
        [m/s^4], ...

    Returns
    -------
    ndarray, shape (k, d)
        Outside [t_0, t_{n-1}] the first / last waypoint held: its position, zero derivatives.
    """
    ts = np.asarray(times, dtype=float)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    m = coef.shape[0]
    seg = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, m - 1)
    dur = np.diff(ts)
    tau = np.clip((t - ts[seg]) / dur[seg], 0.0, 1.0)
    c = coef[seg]  # (k, 8, d)
    out = np.zeros((t.size, coef.shape[2]))
    for k in range(ORDER, order - 1, -1):  # Horner in tau on the derivative's coefficients
        out = out * tau[:, None] + _falling(k, order) * c[:, k, :]
    out /= dur[seg][:, None] ** order
    if order > 0:
        out[(t < ts[0]) | (t > ts[-1])] = 0.0
    return out
