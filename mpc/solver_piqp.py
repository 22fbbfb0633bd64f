"""PIQP backend (the project's default solver): the only module that imports piqp.

PIQP 0.7 traps (see the project's notes): keywords only (the old positional order is accepted
with another meaning), shape errors do not raise but make the next ``solve`` segfault, and an
infeasible or NaN problem returns a status, never an exception. So every array is checked here,
in Python, before PIQP sees it.
"""

from __future__ import annotations

import math

import numpy as np
import piqp

from quadmpc.errors import SolverError
from quadmpc.mpc.qp import QPSolution, check_qp_data

_POLISH_TRIES = 4
SCREEN_EPS = 1e-3
"""PIQP's residual tolerance for the first solve of each QP when polishing (no duality-gap test): it
needs only to name the active set (see :class:`PiqpBackend`)."""
# Statuses that stopped short of a certificate but whose point may be polished to the optimum.
_CANDIDATES = frozenset({piqp.PIQP_MAX_ITER_REACHED, piqp.PIQP_NUMERICS})
_SOLVED = piqp.PIQP_SOLVED

_STATUS = {
    _SOLVED: "solved",
    piqp.PIQP_MAX_ITER_REACHED: "max_iter",
    piqp.PIQP_PRIMAL_INFEASIBLE: "primal_infeasible",
    piqp.PIQP_DUAL_INFEASIBLE: "dual_infeasible",
    piqp.PIQP_NUMERICS: "numerics",
    piqp.PIQP_UNSOLVED: "unsolved",
    piqp.PIQP_INVALID_SETTINGS: "invalid_settings",
}


def _word(status: object) -> str:
    """PIQP's status as the backends' word (``solver_status``)."""
    return _STATUS.get(status) or str(status)


class PiqpBackend:
    """Dense PIQP set up once on (P, A); each ``solve`` updates c, h_l, h_u only.

    An interior-point answer stops short of the optimum: on the paper's QP sequence, PIQP at
    its default tolerances was off by up to 7.5e-5 m/s^2 in Delta u (measured against two
    active-set solvers). With ``polish=True`` (the default) the active set read from PIQP's
    duals is solved exactly once more, as OSQP's polishing does: the equality-constrained KKT
    system [[P, A_a'], [A_a, 0]] [z; y] = [-c; b_a]. A wrong guess is corrected (violated rows
    added, wrong-sign multipliers dropped) a few times; the polished point is returned only
    if it is primal feasible with multipliers of the right signs, i.e. it satisfies the KKT
    conditions, so it is the exact optimum.

    Because the polish does the last digits, PIQP's own solve only has to name the active set:
    it runs without its Ruiz preconditioner, at :data:`SCREEN_EPS` (1e-3) for the residuals and
    without the duality-gap test (the polish's KKT check is the proof of optimality): 3
    interior-point iterations per solve on the spiral, 4 on the pulse (instead of 5 and 7.6 at
    1e-5, 8-12 at PIQP's defaults). Where PIQP calls its point solved but the polish fails,
    the QP is solved again by a second PIQP workspace at ``eps_abs`` / ``eps_rel`` (1e-5 /
    1e-6; these arguments set that workspace only) and polished again; only if that fails too
    is PIQP's own point returned (``polish_failures`` counts it), and ``iterations`` is the sum
    of both solves'. A screening solve that is not solved (infeasible, stopped short with no
    verified polish, not finite) is the answer, as a tight solve's would be. Measured on the
    pulse, spiral (with and without preview) and abrupt sequences (4,000 QPs): every polished
    answer bit-identical to the one at 1e-5, no second solve, no polish failure,
    and at 1e-5 every one within 1.3e-12 of quadprog's.

    A solution is what the answer is, not what PIQP calls it: an answer that stopped at the
    iteration limit or on numerics (``max_iter``, ``numerics``) is still a solution when its
    polish passes that KKT check (``ok``, status ``"solved"``, ``solver_status`` keeps PIQP's
    word); without a verified polish it is a failure, and the MPC applies Delta u = 0.
    ``polish=False`` gives plain PIQP at its default settings.
    """

    name = "piqp"

    def __init__(
        self,
        P: np.ndarray,
        A: np.ndarray,
        h_l: np.ndarray,
        h_u: np.ndarray,
        *,
        eps_abs: float | None = None,
        eps_rel: float | None = None,
        polish: bool = True,
        moving: bool = False,
    ) -> None:
        P = np.asfortranarray(P, dtype=np.float64)
        A = np.asfortranarray(A, dtype=np.float64)
        h_l = np.ascontiguousarray(h_l, dtype=np.float64)
        h_u = np.ascontiguousarray(h_u, dtype=np.float64)
        check_qp_data(P, A, h_l, h_u)
        self.n = P.shape[0]
        self.k = A.shape[0]
        self.polish = polish
        self.polish_failures = 0
        self._setup = (P, A, h_l, h_u)
        self._moving = moving
        if moving:
            # rows that move (a matrix per solve): PIQP's own settings, then the polish
            self._solver = self._workspace(eps_abs, eps_rel, plain=True)
        elif polish:
            self._tight = (
                1e-5 if eps_abs is None else eps_abs,
                1e-6 if eps_rel is None else eps_rel,
            )
            # the polish's KKT check proves optimality: the screen needs no duality-gap test
            self._solver = self._workspace(SCREEN_EPS, SCREEN_EPS / 10, gap=False)
        else:
            self._solver = self._workspace(eps_abs, eps_rel)
        self._fallback: piqp.DenseSolver | None = None  # the tight workspace, on first use
        self._A = np.ascontiguousarray(A)
        self._A_f = A
        self._dynamic = False  # True once solve() has been given a new matrix
        self._Pinv = np.linalg.inv(P)
        self._PinvAt = self._Pinv @ self._A.T
        self._APA = self._A @ self._PinvAt

    def _workspace(
        self, eps_abs: float | None, eps_rel: float | None, gap: bool = True, plain: bool = False
    ) -> piqp.DenseSolver:
        """A PIQP workspace on (P, A) at these tolerances (None: PIQP's own); with the polish
        (and not ``plain``), no preconditioner and the duality gap at the same tolerances
        (``gap=False``: no duality-gap test)."""
        P, A, h_l, h_u = self._setup
        solver = piqp.DenseSolver()
        s = solver.settings
        if eps_abs is not None:
            s.eps_abs = eps_abs
        if eps_rel is not None:
            s.eps_rel = eps_rel
        if self.polish and not plain:
            s.preconditioner_iter = 0
            s.eps_duality_gap_abs = s.eps_abs
            s.eps_duality_gap_rel = s.eps_rel
        s.check_duality_gap = gap
        s.compute_timings = False
        s.verbose = False
        solver.setup(P=P, c=np.zeros(self.n), G=A, h_l=h_l, h_u=h_u)
        return solver

    def solve(
        self, c: np.ndarray, h_l: np.ndarray, h_u: np.ndarray, A: np.ndarray | None = None
    ) -> QPSolution:
        """Solve with a new gradient c (n,) and bounds h_l, h_u (k,); never raises on failure.

        ``A`` (k, n), when given, replaces the constraint matrix from this solve on (PIQP's
        ``update(G=)``; the polish then builds its Schur complement from the active rows of the
        new matrix, see :meth:`_polish`). Rows whose both bounds are infinite must not be
        passed (PIQP zeroes such a row of its matrix and prints a warning).
        """
        if c.shape != (self.n,) or h_l.shape != (self.k,) or h_u.shape != (self.k,):
            raise SolverError(
                f"piqp: expected c ({self.n},), h_l/h_u ({self.k},), got "
                f"{c.shape}, {h_l.shape}, {h_u.shape}"
            )
        solver = self._solver
        if self._moving:
            return self._solve_moving(c, h_l, h_u, A)
        if A is not None:
            self._new_matrix(A)
            solver.update(G=self._A_f, c=c, h_l=h_l, h_u=h_u)
        else:
            solver.update(c=c, h_l=h_l, h_u=h_u)
        status = solver.solve()
        res = solver.result
        z = res.x
        iters = res.info.iter
        finite = math.isfinite(z @ z)
        if not self.polish:
            raw = _word(status)
            if status == _SOLVED and finite:
                return QPSolution(z, True, "solved", iters, raw)
            name = "non_finite" if status == _SOLVED else raw
            return QPSolution(z, False, name, iters, raw)
        if finite and (status == _SOLVED or status in _CANDIDATES):
            zp = self._polish(z, res.z_l, res.z_u, c, h_l, h_u, count_failure=status != _SOLVED)
            if zp is not None:
                return QPSolution(zp, True, "solved", iters, _word(status))
        if not (finite and status == _SOLVED):
            # infeasible, stopped short or not finite: the screening's word stands, as a tight
            # solve's would (a second solve would only double the worst case)
            raw = _word(status)
            name = "non_finite" if status == _SOLVED else raw
            return QPSolution(z, False, name, iters, raw)
        # solved, but its point did not name the active set: solve tightly, polish once more
        if self._fallback is None:
            self._fallback = self._workspace(*self._tight)
        solver = self._fallback
        if self._dynamic:
            solver.update(G=self._A_f, c=c, h_l=h_l, h_u=h_u)
        else:
            solver.update(c=c, h_l=h_l, h_u=h_u)
        status = solver.solve()
        res = solver.result
        z = res.x
        iters += res.info.iter
        raw = _word(status)
        finite = math.isfinite(z @ z)
        if finite and (status == _SOLVED or status in _CANDIDATES):
            zp = self._polish(z, res.z_l, res.z_u, c, h_l, h_u)
            if zp is not None:
                return QPSolution(zp, True, "solved", iters, raw)
            if status == _SOLVED:  # PIQP's own point at the tight tolerance
                return QPSolution(z, True, "solved", iters, raw)
        name = "non_finite" if status == _SOLVED else raw
        return QPSolution(z, False, name, iters, raw)

    def _solve_moving(
        self, c: np.ndarray, h_l: np.ndarray, h_u: np.ndarray, A: np.ndarray | None
    ) -> QPSolution:
        """A solve of a QP whose rows move (``moving=True``): PIQP at its own tolerances, then
        the polish; PIQP's point where the polish does not verify one (counted in
        ``polish_failures``).

        The screening solve at 1e-3 of the constant QP names the active set too poorly here
        (position rows with slacks: a penalty of 1e4 against gradients of 1e2), so a solve at
        PIQP's own tolerances (eps_abs 1e-8, eps_rel 1e-9) is needed anyway. Its point is the
        answer where the polish cannot verify one, which is the rule when a plan rests on an
        obstacle: position rows are then active in linearly dependent groups (a plan resting
        on a wall beyond the control horizon touches it along a straight line; 65 active rows
        of rank 6 were seen), the Schur system of the polish is singular, and the multipliers
        are not unique. Measured on a closed loop flying into a wall (80 steps), 46 of 80
        answers were PIQP's own, each keeping the rows to 4e-9 m.
        """
        solver = self._solver
        if A is not None:
            self._new_matrix(A)
            solver.update(G=self._A_f, c=c, h_l=h_l, h_u=h_u)
        else:
            solver.update(c=c, h_l=h_l, h_u=h_u)
        status = solver.solve()
        res = solver.result
        z = res.x
        iters = res.info.iter
        raw = _word(status)
        finite = math.isfinite(z @ z)
        if finite and (status == _SOLVED or status in _CANDIDATES) and self.polish:
            zp = self._polish(z, res.z_l, res.z_u, c, h_l, h_u)
            if zp is not None:
                return QPSolution(zp, True, "solved", iters, raw)
        if finite and status == _SOLVED:
            return QPSolution(z, True, "solved", iters, raw)
        name = "non_finite" if status == _SOLVED else raw
        return QPSolution(z, False, name, iters, raw)

    def _new_matrix(self, A: np.ndarray) -> None:
        """Take A (k, n) as the constraint matrix from now on (checked: shape, finite)."""
        if A.shape != (self.k, self.n):
            raise SolverError(f"piqp: A must have shape ({self.k}, {self.n}), got {A.shape}")
        if not np.isfinite(A).all():
            raise SolverError("piqp: A has non-finite entries")
        self._A_f = np.asfortranarray(A, dtype=np.float64)  # no copy when it is one already
        self._A = self._A_f  # the polish reads rows (take) and products: any order serves
        self._dynamic = True

    def _schur_rows(
        self, A_a: np.ndarray, z0: np.ndarray, ba: np.ndarray
    ) -> tuple[np.ndarray | None, np.ndarray]:
        """Multipliers y of the active rows A_a (the matrix given to ``solve``) from the Schur
        system (A_a P^-1 A_a') y = A_a z0 - b_a, and P^-1 A_a' (built per solve from the rows
        of the new matrix); y is None when the system is singular (a residual above 1e-9 of
        its right-hand side)."""
        PinvAt_a = self._Pinv @ A_a.T
        S = A_a @ PinvAt_a
        rhs = A_a @ z0 - ba
        try:
            y = np.linalg.solve(S, rhs)
        except np.linalg.LinAlgError:
            return None, PinvAt_a
        if np.abs(S @ y - rhs).max(initial=0.0) <= 1e-9 * (1.0 + np.abs(rhs).max(initial=0.0)):
            return y, PinvAt_a
        return None, PinvAt_a

    def _polish(
        self,
        z: np.ndarray,
        y_l: np.ndarray,
        y_u: np.ndarray,
        c: np.ndarray,
        h_l: np.ndarray,
        h_u: np.ndarray,
        count_failure: bool = True,
    ) -> np.ndarray | None:
        """Exact solution on the active set guessed from the duals; None if none is optimal.

        With P^-1 precomputed, the KKT system of an active set reduces to the Schur complement
        (A_a P^-1 A_a') y = A_a z_0 - b_a with z_0 = -P^-1 c, and z = z_0 - P^-1 A_a' y. If the
        guess was wrong (a violated row, or a multiplier of the wrong sign) the set is corrected
        and solved again, a few times at most, as a primal-dual active-set method would; if it
        still fails, None is returned (counted in ``polish_failures`` with
        ``count_failure``). A row counts as violated beyond 1e-9 (1 + |bound|).

        Written for numpy's per-call cost, which dominates at this size (30 variables, 50
        rows): ``np.count_nonzero`` instead of ``.any()``, ``take`` instead of fancy indexing,
        and the tolerance per row computed only when some row is beyond its bound by more than
        5e-10, less than any row's tolerance (1e-9 (1 + |bound|), with the rounding of either
        side far below the difference), so the rows found violated are the same.
        """
        A = self._A
        Az = A @ z
        act_u = y_u > (h_u - Az)  # multiplier larger than slack: the row is active
        act_l = y_l > (Az - h_l)
        z0 = self._Pinv @ -c
        count = np.count_nonzero
        for _ in range(_POLISH_TRIES):
            act = act_u | act_l
            if count(act):
                idx = act.nonzero()[0]
                if idx.size > self.n:
                    break
                up = act_u.take(idx)
                ba = np.where(up, h_u.take(idx), h_l.take(idx))
                if self._dynamic:  # the matrix moves: the Schur complement of these rows only
                    A_a = A.take(idx, 0)
                    y, PinvAt_a = self._schur_rows(A_a, z0, ba)
                    if y is None:  # dependent rows (see _solve_moving): PIQP's point
                        break
                else:
                    APA_a = self._APA.take(idx, 0).take(idx, 1)
                    PinvAt_a = self._PinvAt[:, idx]  # F-ordered (take: other bits)
                    try:
                        y = np.linalg.solve(APA_a, A.take(idx, 0) @ z0 - ba)
                    except np.linalg.LinAlgError:
                        break
                zp = z0 - PinvAt_a @ y
                # rows active at the upper bound need y >= 0, at the lower bound y <= 0
                wrong = np.where(up, y, -y) < -1e-9
                bad_dual = bool(count(wrong))
            else:
                zp = z0
                bad_dual = False
            Azp = A @ zp
            if self.k and not ((Azp - h_u).max() <= 5e-10 and (h_l - Azp).max() <= 5e-10):
                # (a NaN bound makes a max NaN: then every row is checked, as ever)
                over = Azp > h_u + 1e-9 * (1.0 + np.abs(h_u))
                under = Azp < h_l - 1e-9 * (1.0 + np.abs(h_l))
                infeasible = bool(count(over) or count(under))
            else:  # every row within 5e-10 of its bound (or no row): none is violated
                over = under = None
                infeasible = False
            if not bad_dual and not infeasible:
                return zp
            if bad_dual:
                drop = idx[wrong]
                act_u[drop] = False
                act_l[drop] = False
            if over is not None:
                act_u |= over
                act_l |= under
        if count_failure:
            self.polish_failures += 1
        return None
