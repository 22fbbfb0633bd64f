"""The cone MPC (constraint="cone") against an SOCP written from scratch with cvxpy, and the
constraint-set options (circumscribed pyramid, tilt margin, solver choice, validation)."""

import math

import cvxpy as cp
import numpy as np
import pytest

from quadmpc.errors import ConfigError
from quadmpc.mpc.config import MPCConfig
from quadmpc.mpc.constraints import in_thrust_cone, largest_tilt, thrust_pyramid
from quadmpc.mpc.controller import MPC

PHI12 = math.radians(12.0)


class ReferenceSOCP:
    """The MPC of Sec. 3.3 on the exact cone, written out again in cvxpy for the tests.

    Not the project's matrices: the prediction is a numpy rollout of the incremental model
    (eq. 30) on the exact ZOH double integrator, Delta x(i+1) = Ad Delta x(i) + Bd Delta u(i),
    y(i+1) = y(i) + Cd Delta x(i+1), with Delta u(i) = 0 for i >= M, one unit input at a time;
    the cost is sum_i ||y(k+i) - r(k+i)||^2_Q + sum_j ||Delta u_j||^2_R (eq. 36-38, the same
    minimiser as eq. 39); the thrust of each move f_j = m (u(k-1) + sum_{i<=j} Delta u_i + g e_z)
    lies in ||f_xy|| <= tan(phi) f_z, ||f|| <= f_max, f_z >= f_min. Solved by SCS (a first-order
    splitting method, not Clarabel's interior point) at eps 1e-9.
    """

    def __init__(self, cfg: MPCConfig, phi: float | None = None) -> None:
        N, M, ts, m, g = cfg.N, cfg.M, cfg.ts, cfg.mass, cfg.g
        phi = cfg.phi_max if phi is None else phi
        a1 = np.array([[1.0, ts], [0.0, 1.0]])
        b1 = np.array([ts * ts / 2.0, ts])
        Ad = np.kron(np.eye(3), a1)
        Bd = np.kron(np.eye(3), b1.reshape(2, 1))
        Cd = np.kron(np.eye(3), np.array([[1.0, 0.0]]))

        def rollout(dx0, du):  # outputs y(k+1..k+N) - y(k), shape (N, 3)
            dx, y, out = dx0, np.zeros(3), []
            for i in range(N):
                dx = Ad @ dx + (Bd @ du[i] if i < M else 0.0)
                y = y + Cd @ dx
                out.append(y)
            return np.array(out).reshape(-1)

        Fy = np.column_stack([rollout(e, np.zeros((M, 3))) for e in np.eye(6)])
        Gy = np.column_stack([rollout(np.zeros(6), e.reshape(M, 3)) for e in np.eye(3 * M)])
        self.x = cp.Parameter(6)
        self.x_prev = cp.Parameter(6)
        self.u_prev = cp.Parameter(3)
        self.r = cp.Parameter(3 * N)
        self.du = cp.Variable(3 * M)
        y0 = np.tile(np.eye(3), (N, 1)) @ (Cd @ self.x)
        y = y0 + Fy @ (self.x - self.x_prev) + Gy @ self.du
        cost = cp.sum(cp.multiply(np.tile(cfg.mu, N), cp.square(y - self.r)))
        cost += cp.sum(cp.multiply(np.tile(cfg.rho, M), cp.square(self.du)))
        cons = []
        u = self.u_prev
        self.thrusts = []
        for j in range(M):
            u = u + self.du[3 * j : 3 * j + 3]
            f = m * (u + np.array([0.0, 0.0, g]))
            self.thrusts.append(f)
            cons += [
                cp.norm(f[:2]) <= math.tan(phi) * f[2],
                cp.norm(f) <= cfg.f_max,
                f[2] >= cfg.f_min,
            ]
        self.y = y
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        self.cfg, self.phi, self.N, self.M = cfg, phi, N, M

    def solve(self, x, x_prev, u_prev, r_N):
        self.x.value, self.x_prev.value, self.u_prev.value = x, x_prev, u_prev
        self.r.value = np.asarray(r_N).reshape(-1)
        self.problem.solve(solver=cp.SCS, eps_abs=1e-9, eps_rel=1e-9, max_iters=100_000)
        assert self.problem.status == cp.OPTIMAL, self.problem.status
        du = self.du.value.reshape(self.M, 3)
        thrust = np.array([f.value for f in self.thrusts])
        return du, thrust, self.y.value.reshape(self.N, 3)

    def active(self, thrust: np.ndarray, tol: float = 1e-6) -> tuple[bool, bool]:
        """Whether any tilt cone / any thrust ball is active at the reference optimum."""
        t = math.tan(self.phi)
        tilt = np.any(np.hypot(thrust[:, 0], thrust[:, 1]) > t * thrust[:, 2] - tol)
        ball = np.any(np.linalg.norm(thrust, axis=1) > self.cfg.f_max - tol)
        return bool(tilt), bool(ball)


@pytest.fixture(scope="module")
def fast_cone():
    cfg = MPCConfig(phi_max=PHI12, f_max=13.0, constraint="cone")
    return cfg, ReferenceSOCP(cfg)


def test_cone_steps_equal_an_independent_socp(fast_cone):
    """Two consecutive steps from random states and commands against cvxpy + Clarabel at
    tightened tolerances: u(k) and the predicted outputs (all of Delta u) to 1e-6."""
    cfg, ref = fast_cone
    rng = np.random.default_rng(2024)
    n_tilt = n_ball = fails = 0
    for _ in range(20):
        mpc = MPC(cfg)
        x0 = rng.normal(scale=[2, 1, 2, 1, 2, 1])
        r0 = rng.normal(scale=3.0, size=3)
        res0 = mpc.step(x0, r0)
        du0, f0, y0 = ref.solve(x0, x0, np.zeros(3), np.tile(r0, (cfg.N, 1)))
        # What matters, whatever Clarabel called its answer on this machine (Solved here,
        # AlmostSolved there): a solution, feasible, and the independent SOCP's optimum.
        assert res0.ok
        assert mpc.in_constraint_set(res0.thrust, tol=1e-6)
        np.testing.assert_allclose(res0.u, du0[0], atol=1e-6)
        np.testing.assert_allclose(res0.thrust, f0[0], atol=1e-6)
        np.testing.assert_allclose(res0.y_pred, y0, atol=1e-6)
        x1 = x0 + rng.normal(scale=0.05, size=6)
        r1 = r0 + rng.normal(scale=1.0, size=3)
        res1 = mpc.step(x1, r1)
        du1, f1, y1 = ref.solve(x1, x0, res0.u, np.tile(r1, (cfg.N, 1)))
        assert res1.ok
        np.testing.assert_allclose(res1.u, res0.u + du1[0], atol=1e-6)
        np.testing.assert_allclose(res1.y_pred, y1, atol=1e-6)
        assert mpc.in_constraint_set(res1.thrust, tol=1e-6)
        tilt, ball = ref.active(f1)
        n_tilt += tilt
        n_ball += ball
        fails += mpc.backend.polish_failures
    assert fails == 0, "every Clarabel answer should have been polished to the optimum"
    assert n_tilt >= 10, "most random cases should make a tilt cone active"
    assert n_ball >= 3, "some random cases should make the thrust ball active"


def test_cone_with_preview_and_margin_equals_the_independent_socp():
    """preview=True (future commands) and tilt_margin_deg on the cone, against cvxpy."""
    cfg = MPCConfig(phi_max=PHI12, f_max=13.0, constraint="cone", preview=True, tilt_margin_deg=3.0)
    ref = ReferenceSOCP(cfg, phi=math.radians(9.0))
    rng = np.random.default_rng(7)
    n_tilt = 0
    for _ in range(6):
        mpc = MPC(cfg)
        x0 = rng.normal(scale=[2, 1, 2, 1, 2, 1])
        t = cfg.ts * np.arange(1, cfg.N + 1)
        r_N = rng.normal(scale=2.0, size=3) + np.outer(t, rng.normal(scale=0.5, size=3))
        res = mpc.step(x0, r_N)
        du, f, y = ref.solve(x0, x0, np.zeros(3), r_N)
        assert res.ok
        np.testing.assert_allclose(res.u, du[0], atol=1e-6)
        np.testing.assert_allclose(res.y_pred, y, atol=1e-6)
        n_tilt += ref.active(f)[0]
    assert n_tilt >= 3


def test_cone_picks_clarabel_and_rejects_qp_only_solvers():
    cone = MPCConfig(constraint="cone")
    assert MPC(cone).backend.name == "clarabel"
    assert MPC(cone, solver="clarabel").backend.name == "clarabel"
    assert MPC(cone, solver="piqp").backend.name == "clarabel"  # the default name, documented
    assert MPC(MPCConfig()).backend.name == "piqp"
    with pytest.raises(ConfigError, match=r"solver 'daqp' cannot solve constraint='cone'"):
        MPC(cone, solver="daqp")
    with pytest.raises(ConfigError, match=r"solver 'clarabel' is for constraint='cone'"):
        MPC(MPCConfig(constraint="circumscribed", facets=16), solver="clarabel")
    with pytest.raises(ConfigError, match=r"solver must be one of 'piqp', 'daqp', 'clarabel'"):
        MPC(cone, solver="gurobi")


class _Relabelled:
    """A Clarabel solver whose answers carry another status (the point and duals unchanged, or
    the point moved by ``shift``): what another machine's Clarabel says of the same step."""

    def __init__(self, solver, status, shift=0.0):
        self._solver, self.status, self.shift = solver, status, shift

    def update(self, **kw):
        self._solver.update(**kw)

    def solve(self):
        sol = self._solver.solve()
        status, shift = self.status, self.shift

        class Answer:
            x = np.asarray(sol.x) + shift
            z = np.asarray(sol.z)
            s = np.asarray(sol.s)
            iterations = sol.iterations

        Answer.status = status
        return Answer


def _two_steps(mpc):
    x = np.array([0.3, -0.2, 0.0, 0.4, 3.0, 0.0])
    first = mpc.step(x, np.array([2.0, -1.0, 3.5]))
    return first, mpc.step(x + 0.01, np.array([4.0, 3.0, 6.0]))


@pytest.mark.parametrize("polish", [True, False])
def test_an_answer_called_almost_solved_that_is_optimal_is_a_solution(polish):
    """Clarabel's AlmostSolved (or MaxIterations) on an answer that is the optimum: accepted,
    by the polish's KKT check or (polish off) by the KKT check of Clarabel's point and duals; the
    step equals the one Clarabel calls Solved. Today's code applied Delta u = 0 instead."""
    import clarabel

    cfg = MPCConfig(phi_max=PHI12, f_max=13.0, constraint="cone")
    ref = MPC(cfg)
    ref.backend.polish = polish
    want = _two_steps(ref)
    assert all(r.ok for r in want)
    for status in (clarabel.SolverStatus.AlmostSolved, clarabel.SolverStatus.MaxIterations):
        mpc = MPC(cfg)
        mpc.backend.polish = polish
        mpc.backend._solver = _Relabelled(mpc.backend._solver, status)
        got = _two_steps(mpc)
        for g, w in zip(got, want, strict=True):
            assert g.ok and g.status == "solved"
            np.testing.assert_allclose(g.u, w.u, atol=1e-9)
            assert mpc.in_constraint_set(g.thrust, tol=1e-6)
        assert mpc.backend.polish_failures == 0


def test_an_almost_solved_answer_that_is_not_optimal_is_a_failure():
    """The same status on a point 1e-3 away from the optimum, polish off: the KKT check refuses
    it, the step falls back (Delta u = 0) and the failure keeps Clarabel's word."""
    import clarabel

    cfg = MPCConfig(phi_max=PHI12, f_max=13.0, constraint="cone")
    mpc = MPC(cfg)
    mpc.backend.polish = False
    first = mpc.step(np.array([0.3, -0.2, 0.0, 0.4, 3.0, 0.0]), np.array([2.0, -1.0, 3.5]))
    assert first.ok
    mpc.backend._solver = _Relabelled(
        mpc.backend._solver, clarabel.SolverStatus.AlmostSolved, shift=1e-3
    )
    res = mpc.step(np.array([0.31, -0.19, 0.01, 0.41, 3.01, 0.01]), np.array([4.0, 3.0, 6.0]))
    assert not res.ok and res.status == "almost_solved"
    np.testing.assert_array_equal(res.u, first.u)
    # An infeasibility certificate is never a solution, whatever its point.
    mpc.backend._solver = _Relabelled(
        mpc.backend._solver._solver, clarabel.SolverStatus.PrimalInfeasible
    )
    res = mpc.step(np.array([0.31, -0.19, 0.01, 0.41, 3.01, 0.01]), np.array([4.0, 3.0, 6.0]))
    assert not res.ok and res.status == "primal_infeasible"


def test_cone_failure_falls_back_to_the_previous_input():
    """A solver that stops early (2 iterations) and a non-finite state: Delta u = 0, ok False."""
    from quadmpc.mpc.solver_clarabel import ClarabelBackend

    cfg = MPCConfig(phi_max=PHI12, f_max=13.0, constraint="cone")
    mpc = MPC(cfg)
    x = np.array([0.0, 0.0, 0.0, 0.0, 3.0, 0.0])
    first = mpc.step(x, np.array([2.0, 0.0, 3.0]))
    assert first.ok
    mpc.backend = ClarabelBackend(mpc.Gamma, mpc.A_cone, mpc.b0_cone, mpc.cones, max_iter=2)
    res = mpc.step(x, np.array([-3.0, 1.0, 5.0]))
    assert not res.ok and res.status == "max_iter" and res.iterations == 2
    np.testing.assert_array_equal(res.u, first.u)
    res = mpc.step(np.full(6, np.nan), np.zeros(3))
    assert not res.ok and res.status == "non_finite_input"
    np.testing.assert_array_equal(res.u, first.u)


def test_membership_helpers_per_set():
    f_edge = np.array([math.tan(PHI12) * 9.0, 0.0, 9.0])  # on the tilt cone, |f| < 13
    f_diag = np.array([1.0, 1.0, 0.0]) * math.tan(PHI12) * 9.0 / math.sqrt(2) + [0, 0, 9.0]
    cone = MPC(MPCConfig(phi_max=PHI12, f_max=13.0, constraint="cone"))
    pyr = MPC(MPCConfig(phi_max=PHI12, f_max=13.0))
    circ = MPC(MPCConfig(phi_max=PHI12, f_max=13.0, constraint="circumscribed"))
    assert cone.in_constraint_set(f_edge, tol=1e-9) and cone.in_constraint_set(f_diag)
    assert not cone.in_constraint_set(f_edge * 1.001 - [0, 0, 0.009])  # tilted past phi_max
    assert not cone.in_constraint_set([0.0, 0.0, 13.01])  # |f| > f_max
    assert not cone.in_constraint_set([0.0, 0.0, 1.99])  # f_z < f_min
    assert not pyr.in_constraint_set(f_edge)  # the inscribed square is inside the cone
    assert circ.in_constraint_set(f_edge) and circ.in_constraint_set(f_diag)
    with pytest.raises(ValueError, match="in_constraint_set"):
        cone.in_linear_set(f_edge)
    assert pyr.in_linear_set([0.0, 0.0, 9.81]) == pyr.in_constraint_set([0.0, 0.0, 9.81])


@pytest.mark.parametrize("n", [3, 4, 5, 8, 16])
def test_circumscribed_pyramid_contains_the_cone_and_touches_it(n):
    """Every point of the cone's circle satisfies the side rows, each face's midpoint lies on
    the circle (tangent), the corners tilt by atan(tan(phi)/cos(pi/n)), and f_z is capped at
    f_max cos(corner tilt) so that |f| <= f_max on the whole set."""
    phi, f_max = PHI12, 13.0
    Lambda, lam = thrust_pyramid(phi, 2.0, f_max, n, circumscribed=True)
    side = Lambda[:n]
    fz = 7.0
    a = np.linspace(0, 2 * np.pi, 721)
    circle = np.column_stack([np.cos(a), np.sin(a), np.full(a.size, 1.0)]) * [
        math.tan(phi) * fz,
        math.tan(phi) * fz,
        fz,
    ]
    assert np.all(side @ circle.T <= 1e-12)
    # tangent: the face's most violated circle point sits exactly on the face
    assert np.allclose((side @ circle.T).max(axis=1), 0.0, atol=1e-4 * fz)
    corner_tilt = math.atan(math.tan(phi) / math.cos(math.pi / n))
    assert largest_tilt("circumscribed", phi, n) == pytest.approx(corner_tilt, rel=1e-15)
    # the corners: along the bisector of two neighbouring faces the tilt reaches corner_tilt
    ang = np.sort(np.arctan2(side[:, 1], side[:, 0]))
    mid = 0.5 * (ang[0] + ang[1])
    at = np.array([*(math.tan(corner_tilt) * fz * np.array([np.cos(mid), np.sin(mid)])), fz])
    assert np.all(side @ at <= 1e-9)
    assert np.sum(np.isclose(side @ at, 0.0, atol=1e-9)) == 2  # on two faces: a corner
    assert lam[n + 1] == pytest.approx(f_max * math.cos(corner_tilt), rel=1e-15)
    assert lam[n] == -2.0


def test_circumscribed_magnitude_cap_is_checked_against_hover():
    """With the paper's pulse settings (10 deg, 10 N) the cap f_max cos(corner tilt) = 9.70 N is
    below hover: a clear error. The cone accepts an f_max that the pyramid rejects."""
    with pytest.raises(ConfigError, match=r"f_max\*cos\(corner tilt\)"):
        MPCConfig(constraint="circumscribed")
    MPCConfig(constraint="circumscribed", facets=16)  # cos(pi/16) close to 1: 9.83 N >= 9.81
    with pytest.raises(ConfigError, match=r"f_max\*cos\(phi_max\)"):
        MPCConfig(f_max=9.9)
    MPCConfig(f_max=9.9, constraint="cone")  # hover 9.81 <= |f| <= 9.9
    with pytest.raises(ConfigError, match=r"mass\*g = 9.81 N must lie in \[f_min, f_max\]"):
        MPCConfig(f_max=9.8, constraint="cone")


@pytest.mark.parametrize("bad", ["Cone", "sphere", "", None, 3, ("cone",)])
def test_bad_constraint_names_raise(bad):
    with pytest.raises(
        ConfigError, match=r"constraint must be one of 'pyramid', 'circumscribed', 'cone'"
    ):
        MPCConfig(constraint=bad)


@pytest.mark.parametrize("bad", [-1.0, 12.0, 13.0, float("nan"), float("inf"), "2"])
def test_bad_tilt_margins_raise(bad):
    with pytest.raises(ConfigError, match=r"tilt_margin_deg"):
        MPCConfig(phi_max=PHI12, f_max=13.0, tilt_margin_deg=bad)


def test_tilt_margin_range_and_zero_tilt():
    cfg = MPCConfig(phi_max=PHI12, f_max=13.0, tilt_margin_deg=11.9)
    assert math.degrees(cfg.phi_lim) == pytest.approx(0.1)
    with pytest.raises(ConfigError, match=r"tilt_margin_deg must be in \[0, phi_max\) = \[0, 12"):
        MPCConfig(phi_max=PHI12, f_max=13.0, tilt_margin_deg=12.0)
    assert MPCConfig(phi_max=0.0).phi_lim == 0.0  # margin 0 is allowed even at phi_max = 0
    assert MPCConfig().phi_lim == MPCConfig().phi_max  # bit-identical default


def test_in_thrust_cone_tolerances():
    t = math.tan(PHI12)
    assert in_thrust_cone([t * 5, 0, 5], PHI12, 2.0, 13.0, tol=1e-9)
    assert not in_thrust_cone([t * 5 + 1e-6, 0, 5], PHI12, 2.0, 13.0, tol=1e-9)
    assert in_thrust_cone([t * 5 + 1e-6, 0, 5], PHI12, 2.0, 13.0, tol=1e-5)
