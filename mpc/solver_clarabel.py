"""Clarabel backend for the exact thrust cone (``constraint = "cone"``): the only module that
imports clarabel.

The problem is the MPC's QP (eq. 39) with conic instead of linear constraints:

    minimise 0.5 z' P z + q' z   subject to   A z + s = b,   s in K

where K is a product of cones in row order (Clarabel's standard form). P and A are fixed at
set-up; per solve only q (the gradient Psi) and b (the cones' offsets, which move with u(k-1))
change, through ``DefaultSolver.update(q=, b=)``: no new factorisation pattern, no new set-up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import clarabel
import numpy as np
import scipy.sparse as sp

from quadmpc.errors import SolverError
from quadmpc.mpc.qp import QPSolution

_S = clarabel.SolverStatus
_STATUS = {
    _S.Solved: "solved",
    _S.AlmostSolved: "almost_solved",
    _S.PrimalInfeasible: "primal_infeasible",
    _S.DualInfeasible: "dual_infeasible",
    _S.AlmostPrimalInfeasible: "almost_primal_infeasible",
    _S.AlmostDualInfeasible: "almost_dual_infeasible",
    _S.MaxIterations: "max_iter",
    _S.MaxTime: "max_time",
    _S.NumericalError: "numerics",
    _S.InsufficientProgress: "insufficient_progress",
    _S.Unsolved: "unsolved",
}
# Statuses whose point may be the optimum: accepted when it passes the checks (class docstring).
_CANDIDATES = frozenset(
    {
        _S.Solved,
        _S.AlmostSolved,
        _S.MaxIterations,
        _S.MaxTime,
        _S.InsufficientProgress,
        _S.NumericalError,
    }
)


def _cone(kind: str, dim: int):
    if kind == "nonneg":
        return clarabel.NonnegativeConeT(dim)
    if kind == "soc":
        return clarabel.SecondOrderConeT(dim)
    raise SolverError(f"clarabel: cone kind must be 'nonneg' or 'soc', got {kind!r}")


def _csc_with_pattern(
    A: np.ndarray, pattern: np.ndarray
) -> tuple[sp.csc_matrix, tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
    """A as a CSC matrix storing every entry of ``pattern`` (zeros too), and where its stored
    entries are: (rows, cols) in CSC order, and the flat indices of the entries outside the
    pattern (None when there are none), which must stay zero."""
    cols, rows = np.nonzero(pattern.T)  # column-major order: CSC's
    k, n = A.shape
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(cols, minlength=n), out=indptr[1:])
    csc = sp.csc_matrix((A[rows, cols], rows, indptr), shape=(k, n))
    outside = np.flatnonzero(~pattern.ravel())
    return csc, (rows, cols, outside if outside.size else None)


class ClarabelBackend:
    """Clarabel set up once on (P, A, cones); each ``solve`` updates q and b only.

    Parameters
    ----------
    P : (n, n) array
        Positive definite Hessian (only its upper triangle is passed to Clarabel).
    A : (k, n) array
        Constraint matrix of A z + s = b.
    b : (k,) array
        Offsets at set-up (any finite values; every ``solve`` passes its own).
    cones : sequence of (kind, dim)
        ("nonneg", d) or ("soc", d) blocks in row order; the dims must add up to k.
    max_iter : int, optional
        Clarabel's iteration limit (default 200).
    polish : bool
        Refine Clarabel's point to the exact optimum on its active cones (see above).
    pattern : (k, n) bool array, optional
        The entries of A that a later ``solve(c, b, A=...)`` may change (stored in Clarabel's
        matrix even where zero now); None: A stays as set up.

    Presolve is turned off so that no row is ever removed and ``update(b=)`` stays allowed
    (checked once at set-up with ``is_data_update_allowed``). Clarabel has no warm start.

    Polish (``polish=True``, the default): an interior point stops short of the optimum, and on
    the MPC's SOCPs (cond(Gamma) about 8e3, gradients of order 1e3) Clarabel's Delta u was off
    by up to 2e-4 m/s^2 at its default tolerances and did not get better at tighter ones
    (measured against each other down to 1e-14, where it ends "AlmostSolved"). So the cones
    that Clarabel's point leaves active are taken as smooth equalities h_i(z) = 0
    (||s_1:|| - s_0 = 0 for a second-order cone block s = b - A z, -s = 0 for a nonnegative
    row) and the KKT system P z + c + sum_i lambda_i grad h_i = 0, h_i(z) = 0 is solved by
    Newton's method from Clarabel's point. The answer is kept only if it is feasible for every
    cone and every lambda_i >= 0 (then it satisfies the KKT conditions of the convex problem,
    so it is the exact optimum); a wrong guess is corrected a few times, else Clarabel's own
    point is returned and ``polish_failures`` counts it.

    What counts as a solution is what the answer is, not what Clarabel calls it (its status on
    borderline numerics differs between machines: the same step is ``Solved`` on one and
    ``AlmostSolved`` on another). An answer is accepted (``ok``, status ``"solved"``) when

    - the polish verified it: the KKT conditions above hold, primal feasibility to
      ``1e-9 * (1 + max|b|)``, multipliers >= -1e-9 and stationarity to
      ``1e-11 * (1 + max|b|)``; or
    - Clarabel says ``Solved`` (its full-accuracy certificate, tol_feas = tol_gap = 1e-8 in its
      own scaling), as before; or
    - Clarabel's point with its duals y passes a KKT check at ``KKT_TOL`` = 1e-8 (the
      tolerance of ``Solved``, in this scaling): s = b - A z in K and y in K (both cones are
      self-dual) to ``KKT_TOL * (1 + max|b|)`` and ``KKT_TOL``, stationarity
      ``max|P z + q + A' y| <= KKT_TOL * (1 + max|q|)``, complementarity
      ``|s' y| <= KKT_TOL * (1 + |q' z|)``.

    This is tried for ``Solved``, ``AlmostSolved``, ``MaxIterations``, ``MaxTime``,
    ``InsufficientProgress`` and ``NumericalError``; an infeasibility certificate, a non-finite
    point or a point that passes neither check is a failure (``ok`` False, the status is
    Clarabel's, and the MPC applies Delta u = 0). ``QPSolution.solver_status`` keeps Clarabel's
    own word either way.
    """

    #: Relative tolerance of the KKT check of an unpolished answer that Clarabel did not call
    #: ``Solved`` (the value of its own tol_feas, tol_gap_abs and tol_gap_rel).
    KKT_TOL = 1e-8

    name = "clarabel"

    def __init__(
        self,
        P: np.ndarray,
        A: np.ndarray,
        b: np.ndarray,
        cones: Sequence[tuple[str, int]],
        *,
        max_iter: int | None = None,
        polish: bool = True,
        pattern: np.ndarray | None = None,
    ) -> None:
        P = np.asarray(P, dtype=np.float64)
        A = np.asarray(A, dtype=np.float64)
        b = np.ascontiguousarray(b, dtype=np.float64)
        n = P.shape[0] if P.ndim == 2 else -1
        if P.ndim != 2 or P.shape != (n, n):
            raise SolverError(f"clarabel: P must be square, got shape {P.shape}")
        if A.ndim != 2 or A.shape[1] != n:
            raise SolverError(f"clarabel: A must have {n} columns, got shape {A.shape}")
        k = A.shape[0]
        if b.shape != (k,):
            raise SolverError(f"clarabel: b must have shape ({k},), got {b.shape}")
        dims = sum(d for _, d in cones)
        if dims != k:
            raise SolverError(f"clarabel: the cones have {dims} rows, A has {k}")
        for name, v in (("P", P), ("A", A), ("b", b)):
            if not np.all(np.isfinite(v)):
                raise SolverError(f"clarabel: {name} has non-finite entries")
        self.n, self.k = n, k
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        if max_iter is not None:
            settings.max_iter = int(max_iter)
        if pattern is None:
            A_csc = sp.csc_matrix(A)
            self._where = None
        else:  # every entry that may change later is stored, zero or not
            A_csc, self._where = _csc_with_pattern(A, np.asarray(pattern, dtype=bool) | (A != 0))
        self._solver = clarabel.DefaultSolver(
            sp.csc_matrix(np.triu(P)),
            np.zeros(n),
            A_csc,
            b,
            [_cone(kind, d) for kind, d in cones],
            settings,
        )
        if not self._solver.is_data_update_allowed():
            raise SolverError("clarabel: data updates are not allowed on this problem")
        self.polish = polish
        self.polish_failures = 0
        self._P = np.ascontiguousarray(P)
        self._A = np.ascontiguousarray(A)
        # Cone blocks grouped by kind and size, as row-index arrays, for vectorised margins,
        # gradients and Hessians: soc[d] is (blocks, d), nonneg rows one per block.
        self._groups: list[tuple[str, np.ndarray]] = []
        row = 0
        soc: dict[int, list[list[int]]] = {}
        nonneg: list[int] = []
        for kind, d in cones:
            if kind == "soc":
                soc.setdefault(d, []).append(list(range(row, row + d)))
            else:
                nonneg.extend(range(row, row + d))
            row += d
        if nonneg:
            self._groups.append(("nonneg", np.array(nonneg).reshape(-1, 1)))
        for rows in soc.values():
            self._groups.append(("soc", np.array(rows)))

    def solve(self, c: np.ndarray, b: np.ndarray, A: np.ndarray | None = None) -> QPSolution:
        """Solve with a new gradient c (n,) and offsets b (k,); never raises on failure.

        ``A`` (k, n), when given, replaces the constraint matrix; it may differ from the last
        only in the entries of ``pattern`` given at set-up (Clarabel keeps its sparsity
        pattern: ``update(A=values)``).
        """
        if c.shape != (self.n,) or b.shape != (self.k,):
            raise SolverError(
                f"clarabel: expected q ({self.n},), b ({self.k},), got {c.shape}, {b.shape}"
            )
        if A is not None:
            if self._where is None:
                raise SolverError("clarabel: a new A needs the pattern of its entries at set-up")
            if A.shape != (self.k, self.n) or not np.isfinite(A).all():
                raise SolverError(f"clarabel: A must be finite of shape ({self.k}, {self.n})")
            rows, cols, outside = self._where
            if outside is not None and np.any(A.ravel().take(outside)):
                raise SolverError("clarabel: A has entries outside the pattern given at set-up")
            self._A = np.ascontiguousarray(A, dtype=np.float64)
            self._solver.update(q=c, b=b, A=self._A[rows, cols])
        else:
            self._solver.update(q=c, b=b)
        sol = self._solver.solve()
        z = np.asarray(sol.x, dtype=np.float64)
        raw = _STATUS.get(sol.status, str(sol.status))
        iters = int(sol.iterations)
        finite = z.shape == (self.n,) and math.isfinite(z @ z)
        if sol.status not in _CANDIDATES or not finite:
            name = "non_finite" if sol.status in _CANDIDATES else raw
            return QPSolution(z=z, ok=False, status=name, iterations=iters, solver_status=raw)
        if self.polish:
            zp = self._polish(z, c, b)
            if zp is not None:
                return QPSolution(
                    z=zp, ok=True, status="solved", iterations=iters, solver_status=raw
                )
        y = np.asarray(sol.z, dtype=np.float64)
        if sol.status == _S.Solved or self.kkt_ok(z, y, c, b):
            return QPSolution(z=z, ok=True, status="solved", iterations=iters, solver_status=raw)
        return QPSolution(z=z, ok=False, status=raw, iterations=iters, solver_status=raw)

    def _in_cones(self, v: np.ndarray, tol: float) -> bool:
        """Whether v (k,) lies in the product cone K to ``tol`` (both cone kinds are self-dual)."""
        for kind, rows in self._groups:
            vb = v[rows]
            if kind == "soc":
                margin = vb[:, 0] - np.linalg.norm(vb[:, 1:], axis=1)
            else:
                margin = vb[:, 0]
            if margin.size and margin.min() < -tol:
                return False
        return True

    def kkt_ok(self, z: np.ndarray, y: np.ndarray, c: np.ndarray, b: np.ndarray) -> bool:
        """The KKT check of a primal-dual pair (z, y) at relative tolerance ``KKT_TOL``.

        Primal: s = b - A z in K; dual: y in K* = K; stationarity: P z + c + A' y = 0;
        complementarity: s' y = 0 (see the class docstring for the scaling of each part).
        """
        tol = self.KKT_TOL
        if y.shape != (self.k,) or not np.all(np.isfinite(y)):
            return False
        s = b - self._A @ z
        if not (self._in_cones(s, tol * (1.0 + np.abs(b).max())) and self._in_cones(y, tol)):
            return False
        r = self._P @ z + c + self._A.T @ y
        if np.abs(r).max() > tol * (1.0 + np.abs(c).max()):
            return False
        return abs(s @ y) <= tol * (1.0 + abs(c @ z))

    def _margins(self, z: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
        """Per group, how far s = b - A z lies inside each block: s_0 - ||s_1:|| or s (>= 0)."""
        s = b - self._A @ z
        out = []
        for kind, rows in self._groups:
            sb = s[rows]
            out.append(sb[:, 0] - np.linalg.norm(sb[:, 1:], axis=1) if kind == "soc" else sb[:, 0])
        return out

    def _polish(self, z: np.ndarray, c: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """Newton's method on the KKT system of the active cones: the verified optimum, or None
        (counted in ``polish_failures``) when no active set passed the check."""
        scale = 1.0 + np.abs(b).max()
        active = [m < 1e-6 * scale for m in self._margins(z, b)]
        for _ in range(3):
            zk = self._newton(z, c, b, active, scale)
            if zk is None:
                break
            zk, lams = zk
            done = True
            for g, m in enumerate(self._margins(zk, b)):
                violated = (m < -1e-9 * scale) & ~active[g]
                wrong = np.zeros_like(active[g])
                wrong[np.flatnonzero(active[g])] = lams[g] < -1e-9
                if violated.any() or wrong.any():
                    done = False
                    active[g] = (active[g] & ~wrong) | violated
            if done:
                return zk
        self.polish_failures += 1
        return None

    def _newton(
        self, z: np.ndarray, c: np.ndarray, b: np.ndarray, active: list[np.ndarray], scale: float
    ) -> tuple[np.ndarray, list[np.ndarray]] | None:
        """Solve P z + c + J' lam = 0, h(z) = 0 on the active blocks from z; None if it fails.

        Each active block gives one equality h(s) = 0 with s = b - A z: ||s_1:|| - s_0 for a
        second-order cone (grad_z h = A_0 - e' A_1:, e = s_1:/||s_1:||, Hessian
        A_1:' (I - e e') A_1: / ||s_1:||), -s for a nonnegative row (grad_z h = A_row).
        """
        P, A, n = self._P, self._A, self.n
        sel = [(kind, rows[act]) for (kind, rows), act in zip(self._groups, active, strict=True)]
        k = sum(r.shape[0] for _, r in sel)
        lam = None
        zk = z.copy()
        for _ in range(8):
            s = b - A @ zk
            J = np.empty((k, n))
            h = np.empty(k)
            H = np.zeros((n, n))
            i = 0
            for kind, rows in sel:
                m = rows.shape[0]
                if m == 0:
                    continue
                if kind == "nonneg":
                    h[i : i + m] = -s[rows[:, 0]]
                    J[i : i + m] = A[rows[:, 0]]
                else:
                    v = s[rows[:, 1:]]
                    nv = np.linalg.norm(v, axis=1)
                    if nv.min() < 1e-9 * scale:
                        return None  # the apex: h is not smooth there
                    e = v / nv[:, None]
                    A1 = A[rows[:, 1:]]  # (m, d-1, n)
                    ga = np.einsum("bk,bkn->bn", e, A1)
                    h[i : i + m] = nv - s[rows[:, 0]]
                    J[i : i + m] = A[rows[:, 0]] - ga
                    if lam is not None:
                        w = lam[i : i + m] / nv
                        H += np.einsum("b,bkn,bkm->nm", w, A1, A1) - (ga.T * w) @ ga
                i += m
            grad = P @ zk + c
            if lam is None:  # multipliers from stationarity, least squares
                lam = np.linalg.lstsq(J.T, -grad, rcond=None)[0] if k else np.zeros(0)
                continue
            r_d = grad + J.T @ lam
            if max(np.abs(r_d).max(initial=0.0), np.abs(h).max(initial=0.0)) < 1e-11 * scale:
                out, i = [], 0
                for _kind, rows in sel:
                    out.append(lam[i : i + rows.shape[0]])
                    i += rows.shape[0]
                return zk, out
            K = np.zeros((n + k, n + k))
            K[:n, :n] = P + H
            K[:n, n:] = J.T
            K[n:, :n] = J
            try:
                step = np.linalg.solve(K, -np.concatenate([r_d, h]))
            except np.linalg.LinAlgError:
                return None
            zk = zk + step[:n]
            lam = lam + step[n:]
        return None
