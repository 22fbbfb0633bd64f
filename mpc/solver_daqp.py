"""DAQP backend (optional extra ``quadmpc[daqp]``): the only module that imports daqp.

DAQP is an exact dual active-set solver written for MPC. Its workspace (``daqp.Model``) is set
up once, the Hessian factorised once; each solve updates f and the bounds and starts from the
previous active set (warm start).
"""

from __future__ import annotations

import math

import daqp
import numpy as np

from quadmpc.errors import SolverError
from quadmpc.mpc.qp import QPSolution, check_qp_data

_STATUS = {
    1: "solved",
    2: "solved",  # soft optimal
    -1: "primal_infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "max_iter",
    -5: "nonconvex",
    -6: "overdetermined",
}


class DaqpBackend:
    """DAQP set up once on (P, A); each ``solve`` updates f, bupper, blower and warm starts."""

    name = "daqp"

    def __init__(self, P: np.ndarray, A: np.ndarray, h_l: np.ndarray, h_u: np.ndarray) -> None:
        P = np.ascontiguousarray(P, dtype=np.float64)
        A = np.ascontiguousarray(A, dtype=np.float64)
        h_l = np.ascontiguousarray(h_l, dtype=np.float64)
        h_u = np.ascontiguousarray(h_u, dtype=np.float64)
        check_qp_data(P, A, h_l, h_u)
        self.n = P.shape[0]
        self.k = A.shape[0]
        self._shape_c = (self.n,)
        self._shape_h = (self.k,)
        self._model = daqp.Model()
        self._model.setup(P, np.zeros(self.n), A, h_u, h_l, np.zeros(self.k, dtype=np.int32))

    def solve(
        self, c: np.ndarray, h_l: np.ndarray, h_u: np.ndarray, A: np.ndarray | None = None
    ) -> QPSolution:
        """Solve with a new gradient c (n,) and bounds h_l, h_u (k,); never raises on failure.

        ``A`` (k, n), when given, replaces the constraint matrix (DAQP's ``update(A=)``, which
        recomputes its factor of the rows; the warm start keeps the last active set).
        """
        if c.shape != self._shape_c or h_l.shape != self._shape_h or h_u.shape != self._shape_h:
            raise SolverError(
                f"daqp: expected c ({self.n},), h_l/h_u ({self.k},), got "
                f"{c.shape}, {h_l.shape}, {h_u.shape}"
            )
        model = self._model
        if A is not None:
            if A.shape != (self.k, self.n) or not np.isfinite(A).all():
                raise SolverError(f"daqp: A must be finite of shape ({self.k}, {self.n})")
            model.update(A=np.ascontiguousarray(A, dtype=np.float64), f=c, bupper=h_u, blower=h_l)
        else:
            model.update(f=c, bupper=h_u, blower=h_l)
        z, _fval, flag, info = model.solve()
        if flag == 1 or flag == 2:
            if math.isfinite(z @ z):
                return QPSolution(z, True, "solved", info["iterations"])
            return QPSolution(z, False, "non_finite", info["iterations"])
        return QPSolution(z, False, _STATUS.get(int(flag), f"status_{flag}"), info["iterations"])
