"""The incremental-input state-space MPC of Sec. 3.3, eq. (30)-(44), on a thrust set.

Per sample k: xi(k) = [x(k) - x(k-1); C x(k)] (eq. 30), then

    minimise   0.5 Du' Gamma Du + Psi' Du                                  (eq. 39)
    subject to S Du <= [lam_bar]_M - Lambda_bar_bar [u(k-1)]_M             (eq. 44)

with Gamma = 2 (G'QG + R) and Psi = 2 G'Q (Phi xi(k) - r_N), and u(k) = u(k-1) + Du[0:3]
(the Remark after eq. 44). Gamma and S are built once; per step only Psi and the bounds move.

The two rows of eq. (18) per block (-f_z <= -f_min and f_z <= f_max cos phi_max) have opposite
normals; they are passed to the solver as one two-sided row f_min <= f_z <= f_max cos phi_max.
This is the same feasible set, with one row fewer per block for the solver to carry.

With ``constraint = "cone"`` the same cost and variable are kept and the M blocks of eq. (44)
become the exact set of Problem 1 per move (a tilt cone SOC3, a thrust ball SOC4 and
f_z >= f_min), solved as a second-order-cone program by Clarabel; per step only the gradient
Psi and the cones' offsets b (which move with u(k-1)) change.

Position rows (issue 28: obstacles and other vehicles, :mod:`quadmpc.mpc.obstacles`). With
``position_rows = R > 0`` the decision variable becomes z = [Du; s] with one slack s_j >= 0 per
constrained prediction step j = 1..S (``row_steps = S``, at most N; N by default), and each of
those steps carries R rows on the predicted position y(k+j) = G_j Du + Phi_j xi(k) (eq. 31,
block row j):

    a_jr' G_j Du - s_j <= b_jr - a_jr' Phi_j xi(k),      r = 1..R,

with the cost 0.5 Du' Gamma Du + Psi' Du + penalty sum_j s_j + 0.5 w sum_j s_j^2. Steps past S
carry no row and no slack: the same optimum as zero rows there (their slacks would be 0), in
a QP of 3M + S variables and S (R + 1) more rows instead of 3M + N and N (R + 1), which the
dense backends' cost per iteration grows with. This is
an exact L1 penalty (Fletcher, Practical Methods of Optimization, 2nd ed., Sec. 12.3; the
soft constraints of Kerrigan and Maciejowski, 2000): when the hard rows are feasible and
``penalty`` exceeds, at every step j, the sum of the hard rows' Lagrange multipliers at that
step, the soft problem's solution is the hard problem's, with s = 0 (the tiny quadratic has
zero gradient at s = 0, so it does not change that condition). When the rows cannot all hold
(the vehicle is already inside an inflated obstacle), the solve still succeeds and s_j is
the least violation the thrust set allows, weighed against the tracking cost. w =
:data:`SLACK_QUADRATIC` x penalty keeps the Hessian positive definite (DAQP factors it) and
PIQP convergent; its effect on a violation of s metres is a relative 0.01 s. The rows'
normals change each step (a_jr' G_j), so the backends are given the new constraint matrix
each step; with ``position_rows = 0`` none of this exists and the QP is the paper's, bit for
bit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.mpc.config import MPCConfig
from quadmpc.mpc.constraints import (
    in_thrust_cone,
    input_constraints,
    stacked_cone,
    stacked_constraints,
    thrust_pyramid,
)
from quadmpc.mpc.model import discrete_model, incremental_model, prediction_matrices
from quadmpc.mpc.obstacles import FREE
from quadmpc.mpc.qp import (
    QP_SOLVERS,
    ConeBackend,
    QPBackend,
    QPSolution,
    make_backend,
    make_cone_backend,
)

SOLVERS = (*QP_SOLVERS, "clarabel")
"""Backend names: PIQP and DAQP solve the pyramids' QPs, Clarabel the cone's SOCP."""


def _pick_solver(constraint: str, solver: str | None) -> str:
    """The backend for a thrust set: None picks PIQP for the pyramids and Clarabel for the cone.

    With the cone, "piqp" (the project's default, which callers such as the simulator pass
    through unchanged) also picks Clarabel: the cone is an SOCP, which only Clarabel solves here.
    "daqp" is an explicit choice of a QP-only solver and raises, as does "clarabel" with a
    pyramid (the pyramids' QPs are PIQP's and DAQP's).
    """
    if solver is not None and solver not in SOLVERS:
        names = ", ".join(repr(s) for s in SOLVERS)
        if constraint == "cone":
            raise ConfigError(f"solver must be one of {names} (or None), got {solver!r}")
        return solver  # make_backend names the QP backends in its error
    if constraint == "cone":
        if solver == "daqp":
            raise ConfigError(
                "solver 'daqp' cannot solve constraint='cone' (a second-order-cone program): "
                "use solver='clarabel' or None, or a pyramid constraint"
            )
        return "clarabel"
    if solver == "clarabel":
        raise ConfigError(
            f"solver 'clarabel' is for constraint='cone'; constraint={constraint!r} is a QP "
            "for solver 'piqp' or 'daqp'"
        )
    return "piqp" if solver is None else solver


SLACK_QUADRATIC = 1e-2
"""The slacks' quadratic weight w relative to the penalty (w = 0.01 penalty per m^2).

It keeps the Hessian positive definite (DAQP factors it) and the interior-point solvers
convergent: on bench/bench_avoid.py's closed loops (960 steps with rows, PIQP) 1e-6 left 5
steps at PIQP's iteration limit (250), 1e-2 none (at most 80 iterations). It does not touch
exactness (its gradient is zero at s = 0) and weighs a violation of s metres differently
by a relative 0.01 s (1e-5 for a millimetre)."""
POSITION_ROWS_MAX = 64
"""Largest number of position rows per prediction step."""
PENALTY_RANGE = (0.0, 1e8)
"""Allowed exact-penalty weights: (0, 1e8]."""
_UNUSED_BOUND = 1.0
"""The bound of an unused row (a = 0, b = FREE), whose matrix row is all zero (0 <= 1): finite
(PIQP zeroes a row whose both bounds are infinite, and says so; Clarabel takes finite
offsets)."""

INPUT_LIMIT = 1e6
"""Largest state or command entry [m, m/s] a step accepts; beyond it (finite, but absurd for a
multirotor) the step falls back with status ``"input_out_of_range"``."""


@dataclass(frozen=True)
class MPCResult:
    """What one MPC step returns.

    Attributes
    ----------
    u : (3,) array
        u(k) = f/m - [0, 0, g] [m/s^2] (eq. 4), the input to apply until the next sample.
    thrust : (3,) array
        The thrust vector f = m (u + [0, 0, g]) [N], world frame (eq. 45).
    ok : bool
        True when the QP was solved; False when the step fell back to Delta u = 0.
    status : str
        "solved", or the reason of the fallback ("max_iter", "primal_infeasible",
        "non_finite_input" (NaN or inf in x or r_d), "input_out_of_range" (an entry beyond
        INPUT_LIMIT), ...).
    iterations : int
        Solver iterations (0 when the solver did not run).
    solve_time : float
        Wall time [s] of the bound/gradient update, the solve and reading u.
    y_pred : (N, 3) array
        Predicted outputs y(k+1..k+N) [m] (eq. 31) for the applied increments.
    slack : float
        With position rows: the largest slack max_j s_j, the most a row of the plan is
        violated, in the rows' units (metres for the unit normals of obstacle rows and of
        buffered Voronoi cells with scale 1); 0 without rows or when the step fell back.
    """

    u: np.ndarray
    thrust: np.ndarray
    ok: bool
    status: str
    iterations: int
    solve_time: float
    y_pred: np.ndarray
    slack: float = 0.0


class MPC:
    """Constrained incremental-input MPC (Sec. 3.3) for the translational double integrator.

    Parameters
    ----------
    config : MPCConfig
        Horizons, weights, limits, thrust set (``constraint``) and mode.
    solver : {None, "piqp", "daqp", "clarabel"}
        Backend. None: PIQP for the pyramids (the user's choice), Clarabel for the cone.
        DAQP is an optional extra for the pyramids. With ``constraint = "cone"``, "piqp" is
        taken as "the default" and also gives Clarabel; "daqp" raises ConfigError.
        ``backend.name`` says which solver runs.
    position_rows : int
        Rows per prediction step on the predicted positions (obstacles, other vehicles), in
        [0, POSITION_ROWS_MAX]; 0: the paper's QP, unchanged. ``step(..., halfspaces=(A, b))``
        passes them, A (S, R, 3) and b (S, R): a . y(k+j) <= b per row (unused rows a = 0,
        b = :data:`~quadmpc.mpc.obstacles.FREE`). Soft, with one slack per step and an exact
        penalty (module docstring).
    penalty : float
        The exact-penalty weight on the slacks [cost per metre], in (0, 1e8].
    row_steps : int or None
        S: the prediction steps 1 .. S that carry the position rows, in [1, N]; None: all N.
        Only with ``position_rows`` > 0.
    """

    def __init__(
        self,
        config: MPCConfig | None = None,
        solver: str | None = None,
        position_rows: int = 0,
        penalty: float = 1e4,
        row_steps: int | None = None,
    ) -> None:
        cfg = config if config is not None else MPCConfig()
        self.config = cfg
        if (
            isinstance(position_rows, bool)
            or not isinstance(position_rows, int | np.integer)
            or not 0 <= position_rows <= POSITION_ROWS_MAX
        ):
            raise ConfigError(
                f"position_rows must be an integer in [0, {POSITION_ROWS_MAX}], "
                f"got {position_rows!r}"
            )
        if (
            isinstance(penalty, bool)
            or not isinstance(penalty, int | float)
            or not PENALTY_RANGE[0] < penalty <= PENALTY_RANGE[1]
        ):
            raise ConfigError(f"penalty must be a number in (0, 1e8], got {penalty!r}")
        if row_steps is not None and (
            isinstance(row_steps, bool)
            or not isinstance(row_steps, int | np.integer)
            or not 1 <= row_steps <= cfg.N
        ):
            raise ConfigError(
                f"row_steps must be None or an integer in [1, N] = [1, {cfg.N}], got {row_steps!r}"
            )
        if row_steps is not None and not position_rows:
            raise ConfigError("row_steps applies only with position_rows > 0")
        self.position_rows = int(position_rows)
        self.penalty = float(penalty)
        self.row_steps = cfg.N if row_steps is None else int(row_steps)
        N, M = cfg.N, cfg.M
        self.Ad, self.Bd, self.Cd = discrete_model(cfg.ts)
        self.A_t, self.B_t, self.C_t = incremental_model(self.Ad, self.Bd, self.Cd)
        self.G, self.Phi = prediction_matrices(self.A_t, self.B_t, self.C_t, N, M)
        Qd = np.tile(np.asarray(cfg.mu, dtype=float), N)  # diag of Q, eq. (37)
        Rd = np.tile(np.asarray(cfg.rho, dtype=float), M)  # diag of R, eq. (38)
        GtQ = self.G.T * Qd
        self.Gamma = 2.0 * (GtQ @ self.G + np.diag(Rd))  # eq. (39)
        self.Gamma = 0.5 * (self.Gamma + self.Gamma.T)
        self._Psi_r = 2.0 * GtQ  # Psi's reference term: -2 G'Q r_N, r_N flattened (3N,)
        Psi_xi = 2.0 * GtQ @ self.Phi  # Psi's state term: 2 G'Q Phi xi
        Psi_dx, Psi_y = Psi_xi[:, :6], Psi_xi[:, 6:]

        self.Psi_x = Psi_dx + Psi_y @ self.Cd  # Psi's terms in x(k) and x(k-1), (3M, 6)
        self.Psi_xprev = -Psi_dx
        self.Psi_r3 = self._Psi_r @ np.tile(np.eye(3), (N, 1))  # [r_d]_N term, (3M, 3)
        solver = _pick_solver(cfg.constraint, solver)
        if cfg.constraint == "cone":
            self._setup_cone(solver)
        else:
            self._setup_pyramid(solver)
        self.reset()

    def _setup_pyramid(self, solver: str) -> None:
        """The linear set (eq. 24-29, 40-44) for "pyramid" and "circumscribed", on a QP backend."""
        cfg = self.config
        M = cfg.M
        self.Lambda, self.lam = thrust_pyramid(
            cfg.phi_lim,
            cfg.f_min,
            cfg.f_max,
            cfg.facets,
            circumscribed=cfg.constraint == "circumscribed",
        )
        self.Lambda_bar, self.lam_bar = input_constraints(self.Lambda, self.lam, cfg.mass, cfg.g)
        self.S, self.lam_bar_M, self.L = stacked_constraints(self.Lambda_bar, self.lam_bar, M)

        # Solver rows: per block the n side faces (one-sided) and one two-sided z row (eq. 18).
        nf = cfg.facets
        k = nf + 2
        side = np.concatenate([np.arange(j * k, j * k + nf) for j in range(M)])
        zlo = np.arange(M) * k + nf  # -f_z <= -f_min
        zhi = zlo + 1  # f_z <= f_max cos(phi_max)
        rows = np.concatenate([side, zhi])
        A_qp = self.S[rows]
        n, n_qp = A_qp.shape[1], A_qp.shape[0]

        # Everything that moves per step is one product K v with v = [x, x_prev, r_d, u(k-1), 1]:
        #   Psi  = 2 G'Q (Phi xi - [r_d]_N),  xi = [x - x_prev; Cd x]     (eq. 30, 39)
        #   b    = [lam_bar]_M - Lambda_bar_bar [u(k-1)]_M                (eq. 44)
        # for the solver rows (upper bounds h_u), then the -f_z rows, negated, which are the
        # lower bounds h_l of the two-sided z rows (-S_lo Du <= b_lo with S_lo = -S_hi means
        # S_hi Du >= -b_lo).
        K = np.zeros((n + n_qp + zlo.size, 19))
        K[:n, 0:6] = self.Psi_x
        K[:n, 6:12] = self.Psi_xprev
        K[:n, 12:15] = -self.Psi_r3
        K[n : n + n_qp, 15:18] = -self.L[rows]
        K[n : n + n_qp, 18] = self.lam_bar_M[rows]
        K[n + n_qp :, 15:18] = self.L[zlo]
        K[n + n_qp :, 18] = -self.lam_bar_M[zlo]
        self._K = K
        self._v = np.zeros(19)
        self._v[18] = 1.0
        self._xi = np.zeros(9)
        self._n = n
        self._n_qp = n_qp
        self._n_side = side.size
        self._h_l = np.full(n_qp, -np.inf)
        self._bounds = self._split
        h_l0, h_u0 = self._split(K @ self._v)
        if self.position_rows:
            self._setup_rows(solver, A_qp, h_l0, h_u0)
            return
        self.backend: QPBackend | ConeBackend = make_backend(solver, self.Gamma, A_qp, h_l0, h_u0)

    def _setup_cone(self, solver: str) -> None:
        """The exact cone of Problem 1 on each of the M moves, an SOCP on Clarabel.

        Same cost (Gamma, Psi, eq. 39) and the same variable Du as the pyramid; the M blocks
        of eq. (44) are replaced by A_c Du + s = b0 + L_c u(k-1), s in K (see
        :func:`~quadmpc.mpc.constraints.stacked_cone`). Per step only q = Psi and b move.
        """
        cfg = self.config
        A_c, b0, L_c, cones = stacked_cone(
            cfg.phi_lim, cfg.f_min, cfg.f_max, cfg.mass, cfg.g, cfg.M
        )
        self.A_cone, self.b0_cone, self.L_cone, self.cones = A_c, b0, L_c, cones
        n = A_c.shape[1]
        K = np.zeros((n + A_c.shape[0], 19))
        K[:n, 0:6] = self.Psi_x
        K[:n, 6:12] = self.Psi_xprev
        K[:n, 12:15] = -self.Psi_r3
        K[n:, 15:18] = L_c
        K[n:, 18] = b0
        self._K = K
        self._v = np.zeros(19)
        self._v[18] = 1.0
        self._xi = np.zeros(9)
        self._n = n
        self._bounds = self._cone_offsets
        b_init = self._cone_offsets(K @ self._v)[0]
        if self.position_rows:
            self._setup_rows(solver, A_c, None, b_init, cones)
            return
        self.backend = make_cone_backend(solver, self.Gamma, A_c, b_init, cones)

    def _setup_rows(
        self,
        solver: str,
        A_thrust: np.ndarray,
        lower: np.ndarray | None,
        upper: np.ndarray,
        cones: list[tuple[str, int]] | None = None,
    ) -> None:
        """The QP (or SOCP) with position rows and slacks, z = [Du; s] (module docstring).

        Rows in order: the thrust set's (as without position rows), the N R position rows
        (step-major), then the N slack rows s_j >= 0. For the QP backends every row is
        two-sided, h_l <= A z <= h_u; for Clarabel, A z + s = b with the position and slack
        rows one nonnegative cone after the thrust set's cones.
        """
        cfg = self.config
        N, R = self.row_steps, self.position_rows  # N here: the S steps with rows
        n_du = 3 * cfg.M
        n = n_du + N
        k_t = A_thrust.shape[0]
        n_pos = N * R
        P = np.zeros((n, n))
        P[:n_du, :n_du] = self.Gamma
        P[n_du:, n_du:] = np.eye(N) * (SLACK_QUADRATIC * self.penalty)
        A = np.zeros((k_t + n_pos + N, n), order="F")
        A[:k_t, :n_du] = A_thrust
        steps = np.repeat(np.arange(N), R)
        # a used row's slack entry is -1, an unused row is all zero (0 <= 1): set per step
        self._rows_slack = (k_t + np.arange(n_pos), n_du + steps)
        cone = cones is not None
        A[k_t + n_pos + np.arange(N), n_du + np.arange(N)] = -1.0 if cone else 1.0
        self._rows_A = A
        self._rows_k = k_t
        self._rows_n_du = n_du
        self._rows_G = self.G.reshape(cfg.N, 3, n_du)[:N]
        self._rows_c = np.full(n, self.penalty)
        self._rows_active = False  # whether A holds rows (else every row is unused)
        if cone:
            b = np.concatenate([upper, np.full(n_pos, _UNUSED_BOUND), np.zeros(N)])
            pattern = np.zeros(A.shape, dtype=bool)
            pattern[k_t : k_t + n_pos, :n_du] = True
            pattern[self._rows_slack] = True
            self._rows_b = b
            self.backend = make_cone_backend(
                solver, P, A, b, [*cones, ("nonneg", n_pos + N)], pattern=pattern
            )
        else:
            h_l = np.concatenate([lower, np.full(n_pos, -np.inf), np.zeros(N)])
            h_u = np.concatenate([upper, np.full(n_pos, _UNUSED_BOUND), np.full(N, np.inf)])
            self._rows_h_l, self._rows_h_u = h_l, h_u
            self.backend = make_backend(solver, P, A, h_l, h_u, moving=True)

    def _solve_rows(
        self, c: np.ndarray, cb: np.ndarray, xi: np.ndarray, rows: tuple | None
    ) -> QPSolution:
        """One solve of the problem with position rows (``_setup_rows``): the thrust set's
        bounds from K v, the position rows' normals a' G_j and bounds b - a' Phi_j xi."""
        k_t, n_du = self._rows_k, self._rows_n_du
        n_pos = self.row_steps * self.position_rows
        A = self._rows_A
        zc = self._rows_c
        zc[:n_du] = c
        if rows is None:
            new_A = self._rows_active
            if new_A:
                A[k_t : k_t + n_pos, :n_du] = 0.0
                A[self._rows_slack] = 0.0
            bound = _UNUSED_BOUND
            self._rows_active = False
        else:
            a, b = rows
            aG = np.einsum("jra,jam->jrm", a, self._rows_G)
            A[k_t : k_t + n_pos, :n_du] = aG.reshape(n_pos, n_du)
            free = ((b >= FREE) & ~a.any(axis=2)).reshape(-1)
            A[self._rows_slack] = np.where(free, 0.0, -1.0)
            y0 = (self.Phi @ xi).reshape(-1, 3)[: self.row_steps]
            bound = np.where(free, _UNUSED_BOUND, (b - np.einsum("jra,ja->jr", a, y0)).reshape(-1))
            new_A = True
            self._rows_active = True
        if self.config.constraint == "cone":
            zb = self._rows_b
            zb[:k_t] = self._cone_offsets(cb)[0]
            zb[k_t : k_t + n_pos] = bound
            return self.backend.solve(zc, zb, A=A if new_A else None)  # type: ignore[call-arg]
        h_l, h_u = self._rows_h_l, self._rows_h_u
        lo, up = self._split(cb)
        h_l[:k_t] = lo
        h_u[:k_t] = up
        h_u[k_t : k_t + n_pos] = bound
        return self.backend.solve(zc, h_l, h_u, A=A if new_A else None)  # type: ignore[call-arg]

    def _check_rows(self, halfspaces: object) -> tuple[np.ndarray, np.ndarray] | None:
        """``halfspaces`` as (A (S, R, 3), b (S, R)) float arrays, or None (no rows this step)."""
        if halfspaces is None:
            return None
        try:
            a, b = halfspaces  # type: ignore[misc]
        except (TypeError, ValueError):
            raise ValueError("halfspaces must be None or a pair (A, b)") from None
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        S, R = self.row_steps, self.position_rows
        if a.shape != (S, R, 3) or b.shape != (S, R):
            raise ValueError(
                f"halfspaces must be A of shape (S, R, 3) = ({S}, {R}, 3) and b of shape "
                f"({S}, {R}) (S = row_steps, R = position_rows), got {a.shape} and {b.shape}"
            )
        if R == 0:
            return None
        return a, b

    def _cone_offsets(self, cb: np.ndarray) -> tuple[np.ndarray]:
        """The cones' offsets b from the rows of K v past the gradient."""
        return (cb[self._n :],)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the past: u(-1) = 0 (hover) and Delta x(0) = 0 (decision 6)."""
        self.u_prev = np.zeros(3)
        self.x_prev: np.ndarray | None = None

    def _split(self, cb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Solver bounds (h_l, h_u) from the rows of K v past the gradient."""
        n, n_qp = self._n, self._n_qp
        h_l = self._h_l
        h_l[self._n_side :] = cb[n + n_qp :]
        return h_l, cb[n : n + n_qp]

    # ------------------------------------------------------------------- step
    def step(
        self,
        x: np.ndarray,
        r_d: np.ndarray,
        halfspaces: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> MPCResult:
        """One MPC sample: solve the QP of eq. (39), (44) and return u(k).

        Parameters
        ----------
        x : (6,) array
            Measured state [r_x, v_x, r_y, v_y, r_z, v_z] (eq. 5), m and m/s.
        r_d : (3,) or (N, 3) array
            The current command r_d(k) [m] (paper mode, stacked N times as in eq. 36), or,
            with ``preview=True``, the future commands r_d(k+1..k+N).
        halfspaces : None or (A (S, R, 3), b (S, R))
            With ``position_rows = R`` and ``row_steps = S``: the rows a . y(k+j) <= b on the
            predicted positions y(k+1..k+S) [m] (from :mod:`quadmpc.mpc.obstacles`; unused
            rows a = 0, b = FREE); None: every row unused. A non-finite entry falls back with status
            ``"non_finite_input"``.

        A failed solve (any status but solved, or a non-finite state, command or solution)
        never raises: Delta u = 0 is applied, so u(k) = u(k-1), which satisfies the
        constraints already, and the result says why.
        """
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float)
        r_d = np.asarray(r_d, dtype=float)
        if x.shape != (6,):
            raise ValueError(f"x must have shape (6,), got {x.shape}")
        rows = self._check_rows(halfspaces) if halfspaces is not None else None
        v = self._v  # [x, x_prev, r_d, u(k-1), 1]; x_prev was written by the last step
        v[:6] = x
        if self.x_prev is None:
            v[6:12] = x  # Delta x(0) = 0 (decision 6)
        v[15:18] = self.u_prev
        if r_d.shape == (3,):
            v[12:15] = r_d
            preview = None
        elif r_d.shape == (self.config.N, 3):
            if not self.config.preview:
                raise ValueError(
                    "r_d of shape (N, 3) needs preview=True; paper mode takes the current "
                    "command, shape (3,)"
                )
            v[12:15] = 0.0
            preview = r_d.reshape(-1)
        else:
            raise ValueError(
                f"r_d must have shape (3,) or (N, 3) = ({self.config.N}, 3), got {r_d.shape}"
            )
        big = (
            float(np.abs(v).max())
            if preview is None
            else max(float(np.abs(v).max()), float(np.abs(preview).max()))
        )
        if not math.isfinite(big):
            return self._fallback(None, "non_finite_input", 0, t0)
        if big > INPUT_LIMIT:
            return self._fallback(None, "input_out_of_range", 0, t0)
        if rows is not None and not (np.isfinite(rows[0]).all() and np.isfinite(rows[1]).all()):
            return self._fallback(None, "non_finite_input", 0, t0)
        cb = self._K @ v
        c = cb[: self._n]
        if preview is not None:
            c -= self._Psi_r @ preview
        slack = 0.0
        if self.position_rows:
            xi_now = np.concatenate([x - v[6:12], self.Cd @ x])
            sol = self._solve_rows(c, cb, xi_now, rows)
            if sol.ok:
                slack = max(float(sol.z[self._rows_n_du :].max()), 0.0)
                sol = sol._replace(z=sol.z[: self._rows_n_du])
        else:
            sol = self.backend.solve(c, *self._bounds(cb))
        if not sol.ok:
            return self._fallback(self._store_x(x), sol.status, sol.iterations, t0)
        du = sol.z
        u = self.u_prev + du[:3]
        self.u_prev = u
        elapsed = time.perf_counter() - t0
        xi = self._xi  # [Delta x(k); C x(k)] (eq. 30), written in place
        xi[:6] = self._store_x(x)
        np.matmul(self.Cd, x, out=xi[6:])
        return MPCResult(
            u=u,
            thrust=self.thrust(u),
            ok=True,
            status=sol.status,
            iterations=sol.iterations,
            solve_time=elapsed,
            y_pred=(self.G @ du + self.Phi @ xi).reshape(self.config.N, 3),
            slack=slack,
        )

    def _store_x(self, x: np.ndarray) -> np.ndarray:
        """Keep x as the next step's x(k-1); return Delta x(k) = x(k) - x(k-1)."""
        v = self._v
        dx = x - v[6:12]
        v[6:12] = x
        self.x_prev = v[6:12]
        return dx

    def _fallback(self, xi_dx: np.ndarray | None, status: str, iters: int, t0: float) -> MPCResult:
        u = self.u_prev.copy()
        elapsed = time.perf_counter() - t0
        if xi_dx is None:
            y_pred = np.full((self.config.N, 3), np.nan)
        else:
            xi = np.concatenate([xi_dx, self.Cd @ self._v[:6]])
            y_pred = (self.Phi @ xi).reshape(self.config.N, 3)
        return MPCResult(
            u=u,
            thrust=self.thrust(u),
            ok=False,
            status=status,
            iterations=iters,
            solve_time=elapsed,
            y_pred=y_pred,
        )

    def thrust(self, u: np.ndarray) -> np.ndarray:
        """Thrust vector f = m (u + [0, 0, g]) [N] (eq. 45)."""
        f = self.config.mass * np.asarray(u, dtype=float)
        f[2] += self.config.mass * self.config.g
        return f

    def in_linear_set(self, f: np.ndarray, tol: float = 1e-9) -> bool:
        """True when the thrust f [N] satisfies Lambda f <= lambda (eq. 24) within tol.

        Only for the polyhedral sets ("pyramid", "circumscribed"); the cone has no Lambda:
        use :meth:`in_constraint_set`, which works for every set.
        """
        if self.config.constraint == "cone":
            raise ValueError(
                "in_linear_set: constraint='cone' has no linear set Lambda f <= lambda; "
                "use in_constraint_set"
            )
        return bool(np.all(self.Lambda @ np.asarray(f, dtype=float) <= self.lam + tol))

    def in_constraint_set(self, f: np.ndarray, tol: float = 1e-9) -> bool:
        """True when the thrust f [N] lies in the set this MPC enforces, within tol [N].

        "pyramid" and "circumscribed": Lambda f <= lambda (eq. 24); "cone": ||f_xy|| <=
        tan(phi_lim) f_z, ||f|| <= f_max, f_z >= f_min (Problem 1, eq. 18), phi_lim =
        phi_max - tilt_margin_deg.
        """
        cfg = self.config
        if cfg.constraint == "cone":
            return in_thrust_cone(f, cfg.phi_lim, cfg.f_min, cfg.f_max, tol)
        return self.in_linear_set(f, tol)
