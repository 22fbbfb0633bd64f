"""The QP every backend solves, and the small result it returns (after qpsolvers' Problem/Solution).

    minimise 0.5 z' P z + c' z   subject to   h_l <= A z <= h_u

P and A are fixed at set-up; per solve only c, h_l and h_u change (eq. 39 and 44 of the paper:
the Hessian Gamma and the constraint matrix S are constant, the gradient Psi and the bound b move).
With position rows (obstacles, other vehicles: ``MPC(position_rows=R)``) the rows' normals move
too, and ``solve`` is given the new A (same shape) as well.
Each backend lives in its own module (``quadmpc.mpc.solver_piqp``, ``quadmpc.mpc.solver_daqp``)
and is the only place that imports its solver.

The exact thrust cone (``constraint = "cone"``) is the same problem with conic rows,
A z + s = b, s in K (a product of nonnegative and second-order cones): a ``ConeBackend``
(``quadmpc.mpc.solver_clarabel``) solves it with a new c and b per step and returns the same
``QPSolution``.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from quadmpc.errors import SolverError


class QPSolution(NamedTuple):
    """Result of one solve. ``ok`` is True only for an optimal, finite solution.

    ``status`` is ``"solved"`` when ``ok``, else the failure; ``solver_status`` is the solver's
    own word for the same answer (it may say ``"almost_solved"`` of an answer the backend has
    checked and accepted), or ``""`` where the backend does not report it separately.
    """

    z: np.ndarray
    ok: bool
    status: str
    iterations: int
    solver_status: str = ""


class QPBackend(Protocol):
    """What the MPC needs from a solver: set up once, then solve with new c and bounds."""

    name: str

    def solve(
        self, c: np.ndarray, h_l: np.ndarray, h_u: np.ndarray, A: np.ndarray | None = None
    ) -> QPSolution: ...


class ConeBackend(Protocol):
    """What the MPC needs from a conic solver: set up once, then solve with new c and b."""

    name: str

    def solve(self, c: np.ndarray, b: np.ndarray, A: np.ndarray | None = None) -> QPSolution: ...


def check_qp_data(P: np.ndarray, A: np.ndarray, h_l: np.ndarray, h_u: np.ndarray) -> None:
    """Validate shapes, dtypes and contiguity in Python before any solver sees the data.

    Some solvers (PIQP 0.7) print a message on a shape error and segfault on the next solve.
    """
    n = P.shape[0] if P.ndim == 2 else -1
    if P.ndim != 2 or P.shape != (n, n):
        raise SolverError(f"P must be square, got shape {P.shape}")
    if A.ndim != 2 or A.shape[1] != n:
        raise SolverError(f"A must have {n} columns, got shape {A.shape}")
    k = A.shape[0]
    for name, v in (("h_l", h_l), ("h_u", h_u)):
        if v.shape != (k,):
            raise SolverError(f"{name} must have shape ({k},), got {v.shape}")
        if v.dtype != np.float64:
            raise SolverError(f"{name} must be a float64 array, got {v.dtype}")
    for name, v in (("P", P), ("A", A)):
        if v.dtype != np.float64:
            raise SolverError(f"{name} must be a float64 array, got {v.dtype}")
        if not np.all(np.isfinite(v)):
            raise SolverError(f"{name} has non-finite entries")


QP_SOLVERS = ("piqp", "daqp")
"""The QP backends (the pyramids' solvers): the run's ``solver`` choices."""


def make_backend(
    name: str,
    P: np.ndarray,
    A: np.ndarray,
    h_l: np.ndarray,
    h_u: np.ndarray,
    moving: bool = False,
) -> QPBackend:
    """Set up the named backend ("piqp" or "daqp") on the QP data; ``moving``: A changes
    between solves (``solve(..., A=)``), which PIQP solves at its own tolerances before its
    polish (:class:`~quadmpc.mpc.solver_piqp.PiqpBackend`)."""
    if name == "piqp":
        from quadmpc.mpc.solver_piqp import PiqpBackend

        if moving:
            return PiqpBackend(P, A, h_l, h_u, moving=True)
        return PiqpBackend(P, A, h_l, h_u)
    if name == "daqp":
        try:
            from quadmpc.mpc.solver_daqp import DaqpBackend
        except ImportError as exc:  # optional extra
            raise SolverError(
                "solver 'daqp' needs the optional package daqp: pip install 'quadmpc[daqp]'"
            ) from exc
        return DaqpBackend(P, A, h_l, h_u)
    names = ", ".join(repr(n) for n in QP_SOLVERS)
    raise SolverError(f"solver must be one of {names}, got {name!r}")


def make_cone_backend(
    name: str,
    P: np.ndarray,
    A: np.ndarray,
    b: np.ndarray,
    cones: list[tuple[str, int]],
    pattern: np.ndarray | None = None,
) -> ConeBackend:
    """Set up the named conic backend (only "clarabel") on the SOCP data; ``pattern`` (k, n
    bools): the entries of A a later solve may change (None: A is constant)."""
    if name == "clarabel":
        from quadmpc.mpc.solver_clarabel import ClarabelBackend

        if pattern is None:
            return ClarabelBackend(P, A, b, cones)
        return ClarabelBackend(P, A, b, cones, pattern=pattern)
    raise SolverError(f"cone solver must be 'clarabel', got {name!r}")
