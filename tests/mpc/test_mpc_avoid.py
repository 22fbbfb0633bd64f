"""The MPC with position rows (issue 28) against QPs written again from scratch.

The reference shares no matrix with the MPC: the prediction is a numpy rollout of the
incremental double integrator (eq. 30), one unit input at a time; the cost is
sum ||y - r||^2_Q + sum ||Du||^2_R (eq. 36-38); the rows are a . y(k+j) <= b (+ s_j). The
pyramid's QPs are solved by quadprog (an exact active-set method), the cone's SOCP by cvxpy
with SCS (a first-order splitting method).
"""

import math

import cvxpy as cp
import numpy as np
import pytest
import quadprog

from quadmpc.errors import ConfigError
from quadmpc.mpc.config import MPCConfig
from quadmpc.mpc.constraints import thrust_pyramid
from quadmpc.mpc.controller import MPC, SLACK_QUADRATIC
from quadmpc.mpc.obstacles import FREE, Box, Cylinder, Sphere, obstacle_halfspaces

BACKENDS = [("pyramid", "piqp"), ("pyramid", "daqp"), ("cone", "clarabel")]
IDS = ["pyramid-piqp", "pyramid-daqp", "cone-clarabel"]
HOVER = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0])
WALL = Box((1.5, 0.0, 1.0), (0.1, 5.0, 5.0))  # its -x face at x = 1.4


def rollout_matrices(cfg: MPCConfig):
    """y(k+1..k+N) = y(k) + Fy Delta x(k) + Gy Du, by simulating the incremental model."""
    N, M, ts = cfg.N, cfg.M, cfg.ts
    a1 = np.array([[1.0, ts], [0.0, 1.0]])
    b1 = np.array([ts * ts / 2.0, ts])
    Ad = np.kron(np.eye(3), a1)
    Bd = np.kron(np.eye(3), b1.reshape(2, 1))
    Cd = np.kron(np.eye(3), np.array([[1.0, 0.0]]))

    def roll(dx0, du):
        dx, y, out = dx0, np.zeros(3), []
        for i in range(N):
            dx = Ad @ dx + (Bd @ du[i] if i < M else 0.0)
            y = y + Cd @ dx
            out.append(y)
        return np.array(out).reshape(-1)

    Fy = np.column_stack([roll(e, np.zeros((M, 3))) for e in np.eye(6)])
    Gy = np.column_stack([roll(np.zeros(6), e.reshape(M, 3)) for e in np.eye(3 * M)])
    return Fy, Gy, Cd


def reference(cfg, x, x_prev, u_prev, r, rows=None, penalty=None):
    """The step's optimum, from scratch. ``rows`` (A (N, R, 3), b (N, R)): hard rows
    (``penalty`` None) or soft with one slack per step, cost + penalty sum s +
    0.5 w sum s^2 (w = SLACK_QUADRATIC penalty, the MPC's documented formulation).
    Returns (Du (M, 3), slack (N,), y (N, 3))."""
    N, M = cfg.N, cfg.M
    Fy, Gy, Cd = rollout_matrices(cfg)
    y_free = np.tile(Cd @ x, N) + Fy @ (x - x_prev)
    Q = np.tile(cfg.mu, N)
    Rw = np.tile(cfg.rho, M)
    r_N = np.tile(r, N)
    used = []
    if rows is not None:
        A, b = rows
        for j in range(N):
            for k in range(A.shape[1]):
                if np.any(A[j, k]) or b[j, k] < FREE:
                    used.append((j, A[j, k], b[j, k]))
    soft = penalty is not None and bool(used)
    n_s = N if soft else 0
    m = cfg.mass
    T = np.kron(np.tril(np.ones((M, M))), np.eye(3))  # u(k+j) - u(k-1) = T Du
    if cfg.constraint == "cone":
        du = cp.Variable(3 * M)
        s = cp.Variable(N) if soft else None
        y = y_free + Gy @ du
        cost = cp.sum(cp.multiply(Q, cp.square(y - r_N))) + cp.sum(cp.multiply(Rw, cp.square(du)))
        cons = []
        for j in range(M):
            f = m * (u_prev + T[3 * j : 3 * j + 3] @ du + np.array([0.0, 0.0, cfg.g]))
            cons += [
                cp.norm(f[:2]) <= math.tan(cfg.phi_max) * f[2],
                cp.norm(f) <= cfg.f_max,
                f[2] >= cfg.f_min,
            ]
        for j, a, bb in used:
            lhs = a @ y[3 * j : 3 * j + 3]
            cons.append(lhs <= bb + s[j] if soft else lhs <= bb)
        if soft:
            cons.append(s >= 0)
            cost += penalty * cp.sum(s) + 0.5 * SLACK_QUADRATIC * penalty * cp.sum_squares(s)
        prob = cp.Problem(cp.Minimize(cost), cons)
        prob.solve(solver=cp.SCS, eps_abs=1e-9, eps_rel=1e-9, max_iters=200_000)
        assert prob.status == cp.OPTIMAL, prob.status
        sv = s.value if soft else np.zeros(N)
        return du.value.reshape(M, 3), sv, y.value.reshape(N, 3)
    # pyramid: quadprog, min 1/2 z'Hz - a'z s.t. C'z >= b0
    Lam, lam = thrust_pyramid(cfg.phi_max, cfg.f_min, cfg.f_max, cfg.facets)
    n = 3 * M + n_s
    H = np.zeros((n, n))
    H[: 3 * M, : 3 * M] = 2.0 * (Gy.T @ (Q[:, None] * Gy) + np.diag(Rw))
    lin = np.zeros(n)
    lin[: 3 * M] = 2.0 * Gy.T @ (Q * (y_free - r_N))
    if soft:
        H[3 * M :, 3 * M :] = SLACK_QUADRATIC * penalty * np.eye(N)
        lin[3 * M :] = penalty
    Crows, brows = [], []
    for j in range(M):  # Lam m (u_prev + T_j Du + g e_z) <= lam
        f0 = m * (u_prev + np.array([0.0, 0.0, cfg.g]))
        row = np.zeros((Lam.shape[0], n))
        row[:, : 3 * M] = m * Lam @ T[3 * j : 3 * j + 3]
        Crows.append(row)
        brows.append(lam - Lam @ f0)
    for j, a, bb in used:
        row = np.zeros((1, n))
        row[0, : 3 * M] = a @ Gy[3 * j : 3 * j + 3]
        if soft:
            row[0, 3 * M + j] = -1.0
        Crows.append(row)
        brows.append(np.array([bb - a @ y_free[3 * j : 3 * j + 3]]))
    if soft:
        Crows.append(np.hstack([np.zeros((N, 3 * M)), -np.eye(N)]))
        brows.append(np.zeros(N))
    C = np.vstack(Crows)
    bc = np.concatenate(brows)
    z = quadprog.solve_qp(H, -lin, -C.T, -bc)[0]
    du = z[: 3 * M]
    sv = z[3 * M :] if soft else np.zeros(N)
    return du.reshape(M, 3), sv, (y_free + Gy @ du).reshape(N, 3)


def row_violation(rows, y):
    """Per step, the most a row is violated by the positions y (N, 3) (0 when none)."""
    A, b = rows
    return np.maximum(np.einsum("jra,ja->jr", A, y) - b, 0.0).max(axis=1)


def wall_rows(cfg, pos, inflate=0.3, R=4):
    return obstacle_halfspaces([WALL], np.tile(pos, (cfg.N, 1)), inflate, R)


# ---------------------------------------------------------------------------------- tests
@pytest.mark.parametrize("constraint, solver", BACKENDS, ids=IDS)
def test_rows_give_the_hard_qps_optimum_when_it_is_feasible(constraint, solver):
    """Obstacles around the path, rows from the unconstrained plan (two shapes in four rows:
    padded rows too): the soft QP's answer is the hard-constrained QP's, with zero slack."""
    cfg = MPCConfig(constraint=constraint)
    shapes = [Sphere((1.2, 0.5, 1.3), 0.4), Cylinder((2.0, -0.4, 1.0), 0.3, 2.0)]
    r = np.array([3.0, 0.0, 1.0])
    checked = 0
    for x in (HOVER, HOVER + np.array([0.2, 0.3, -0.1, 0.1, 0.05, 0.0])):
        plain = MPC(cfg, solver=solver).step(x, r)
        rows = obstacle_halfspaces(shapes, plain.y_pred, 0.25, 4)
        assert np.any(rows[0][:, 3] == 0.0)  # some padded rows
        mpc = MPC(cfg, solver=solver, position_rows=4)
        res = mpc.step(x, r, rows)
        du, _, y = reference(cfg, x, x, np.zeros(3), r, rows)
        assert res.ok and res.status == "solved"
        assert res.slack <= 1e-7
        atol = 1e-6 if constraint == "cone" else 1e-8
        np.testing.assert_allclose(res.u, du[0], atol=atol)
        np.testing.assert_allclose(res.y_pred, y, atol=10 * atol)
        assert row_violation(rows, y).max() <= 1e-6  # the reference keeps the rows
        assert np.abs(res.y_pred - plain.y_pred).max() > 0.05  # and they changed the plan
        assert getattr(mpc.backend, "polish_failures", 0) == 0  # exact optimum, verified
        checked += 1
    assert checked == 2


@pytest.mark.parametrize("constraint, solver", BACKENDS, ids=IDS)
def test_rows_on_the_first_steps_only_are_zero_rows_after(constraint, solver):
    """``row_steps = S``: the QP with rows and slacks on steps 1..S only has the optimum of the
    QP with rows on all N steps whose rows past S are unused (a = 0, b = FREE; their slacks
    are 0 at the optimum), and of the reference written from scratch with those rows; with
    rows that can be met (zero slack) and with a wall the vehicle is already inside (slack)."""
    cfg = MPCConfig(constraint=constraint)
    S = 2 * cfg.M
    r = np.array([3.0, 0.0, 1.0])
    shapes = [Sphere((1.2, 0.5, 1.3), 0.4), Cylinder((2.0, -0.4, 1.0), 0.3, 2.0)]
    inside = HOVER + np.array([1.3, 0.0, 0.0, 0.0, 0.0, 0.0])  # 0.1 m from the wall's face
    checked = 0
    for x, world, inflate in ((HOVER, shapes, 0.25), (inside, [WALL], 0.3)):
        plain = MPC(cfg, solver=solver).step(x, r)
        A, b = obstacle_halfspaces(world, plain.y_pred[:S], inflate, 4)
        A_n = np.concatenate([A, np.zeros((cfg.N - S, 4, 3))])
        b_n = np.concatenate([b, np.full((cfg.N - S, 4), FREE)])
        short = MPC(cfg, solver=solver, position_rows=4, row_steps=S).step(x, r, (A, b))
        whole = MPC(cfg, solver=solver, position_rows=4).step(x, r, (A_n, b_n))
        du, slack, y = reference(cfg, x, x, np.zeros(3), r, (A_n, b_n), penalty=1e4)
        assert short.ok and whole.ok
        atol = 1e-5 if constraint == "cone" else 1e-8
        np.testing.assert_allclose(short.u, whole.u, atol=atol)
        np.testing.assert_allclose(short.u, du[0], atol=atol)
        np.testing.assert_allclose(short.y_pred, y, atol=10 * atol)
        assert short.slack == pytest.approx(slack.max(), abs=10 * atol)
        assert short.slack == pytest.approx(whole.slack, abs=10 * atol)
        checked += 1
    assert checked == 2 and short.slack > 0.01  # the second case needed slack


@pytest.mark.parametrize("constraint, solver", BACKENDS, ids=IDS)
def test_a_wall_the_plan_must_not_cross(constraint, solver):
    """Flying at a wall: without rows the predicted path goes through it; with them every
    predicted position keeps the rows (x <= 1.4 - 0.3) within 1e-6, over a closed loop of
    steps, and the thrust set still holds."""
    cfg = MPCConfig(constraint=constraint)
    r = np.array([3.0, 0.0, 1.0])
    plain = MPC(cfg, solver=solver).step(HOVER, r)
    assert plain.y_pred[:, 0].max() > WALL.center[0] + 0.1  # the paper's MPC flies through
    mpc = MPC(cfg, solver=solver, position_rows=4)
    x = x_prev = HOVER.copy()
    u_prev = np.zeros(3)
    Ad = np.kron(np.eye(3), np.array([[1.0, cfg.ts], [0.0, 1.0]]))
    Bd = np.kron(np.eye(3), np.array([[cfg.ts**2 / 2], [cfg.ts]]))
    checked = 0
    for k in range(40):
        rows = wall_rows(cfg, x[0::2])
        res = mpc.step(x, r, rows)
        assert res.ok
        assert row_violation(rows, res.y_pred).max() <= 1e-6
        assert res.y_pred[:, 0].max() <= 1.1 + 1e-6
        assert res.slack <= 1e-7
        assert mpc.in_constraint_set(res.thrust, tol=1e-7)
        # on the way and resting on the wall: the hard QP's optimum (SCS, the cone's
        # reference, does not converge on the degenerate resting set: the first two only).
        # PIQP's answer where its polish cannot verify one (dependent active rows, resting)
        # is its own at 1e-8 residuals: 4e-6 m/s^2 from quadprog's was seen.
        if k % 8 == 7 and (constraint != "cone" or k < 20):
            du, _, _ = reference(cfg, x, x_prev, u_prev, r, rows)
            tol = {"piqp": 2e-5, "daqp": 1e-7, "clarabel": 1e-5}[solver]
            np.testing.assert_allclose(res.u, u_prev + du[0], atol=tol)
            checked += 1
        x_prev, u_prev = x, res.u
        x = Ad @ x + Bd @ res.u
    assert 0.9 < x[0] <= 1.1 + 1e-6  # it came up to the wall and stopped there
    assert checked == (2 if constraint == "cone" else 5)


@pytest.mark.parametrize("constraint, solver", BACKENDS, ids=IDS)
def test_an_infeasible_set_still_solves_with_the_least_violation(constraint, solver):
    """Already inside the inflated wall and moving into it: no plan keeps the rows. The step
    still solves, its slack is positive, equals the plan's largest violation, and the answer
    is the soft QP's written from scratch (the least violation the thrust set allows, weighed
    by the penalty)."""
    cfg = MPCConfig(constraint=constraint)
    # 0.1 past x = 1.1 at 1 m/s towards the wall, seen over two samples (Delta x != 0)
    x0 = np.array([1.15, 1.0, 0.0, 0.0, 1.0, 0.0])
    x = np.array([1.2, 1.0, 0.0, 0.0, 1.0, 0.0])
    r = np.array([3.0, 0.0, 1.0])
    mpc = MPC(cfg, solver=solver, position_rows=4)
    first = mpc.step(x0, r, wall_rows(cfg, x0[0::2]))
    assert first.ok
    rows = wall_rows(cfg, x[0::2])
    res = mpc.step(x, r, rows)
    assert res.ok and res.status == "solved"
    viol = row_violation(rows, res.y_pred)
    assert res.slack > 0.1
    assert res.slack == pytest.approx(viol.max(), abs=1e-6)  # metres past the row
    du, s, y = reference(cfg, x, x0, first.u, r, rows, penalty=mpc.penalty)
    atol = 1e-5 if constraint == "cone" else 1e-8
    np.testing.assert_allclose(res.u, first.u + du[0], atol=atol)
    np.testing.assert_allclose(res.y_pred, y, atol=100 * atol)
    assert res.slack == pytest.approx(s.max(), abs=100 * atol)
    # the least violation: it brakes as hard as the thrust set allows, against the x face
    assert mpc.in_constraint_set(res.thrust, tol=1e-7)
    assert res.u[0] < -0.5


@pytest.mark.parametrize("constraint, solver", BACKENDS, ids=IDS)
def test_no_halfspaces_is_the_paper_qp(constraint, solver):
    """halfspaces=None (every row unused) and explicitly unused rows give position_rows=0's
    solution over a closed loop (to the solvers' precision, the same QP), with zero slack."""
    cfg = MPCConfig(constraint=constraint)
    rng = np.random.default_rng(5)
    a, b = MPC(cfg, solver=solver), MPC(cfg, solver=solver, position_rows=3)
    c = MPC(cfg, solver=solver, position_rows=2)
    unused = (np.zeros((cfg.N, 2, 3)), np.full((cfg.N, 2), FREE))
    x = HOVER.copy()
    for _ in range(15):
        r = np.array([2.0, -1.0, 1.5]) + rng.normal(scale=0.3, size=3)
        ra, rb, rc = a.step(x, r), b.step(x, r), c.step(x, r, unused)
        assert ra.ok and rb.ok and rc.ok
        for other in (rb, rc):
            np.testing.assert_allclose(other.u, ra.u, atol=1e-7)
            np.testing.assert_allclose(other.y_pred, ra.y_pred, atol=1e-6)
            assert other.slack <= 1e-9
        assert ra.slack == 0.0
        x = x + rng.normal(scale=0.02, size=6)
    # rows on one step, none on the next: the rows are cleared again
    d = MPC(cfg, solver=solver, position_rows=4)
    assert d.step(HOVER, np.array([3.0, 0.0, 1.0]), wall_rows(cfg, HOVER[0::2])).slack <= 1e-7
    d.reset()
    r = np.array([3.0, 0.0, 1.0])
    np.testing.assert_allclose(
        d.step(HOVER, r).u, MPC(cfg, solver=solver).step(HOVER, r).u, atol=1e-7
    )


def test_a_small_penalty_is_not_exact():
    """The penalty must exceed the rows' multipliers: with 1e-3 the plan crosses the wall
    (the rows are then only a cost), with the default it does not."""
    cfg = MPCConfig()
    r = np.array([3.0, 0.0, 1.0])
    rows = wall_rows(cfg, HOVER[0::2])
    weak = MPC(cfg, position_rows=4, penalty=1e-3).step(HOVER, r, rows)
    exact = MPC(cfg, position_rows=4).step(HOVER, r, rows)
    assert weak.ok and exact.ok
    assert weak.slack > 0.5 and exact.slack <= 1e-7


def test_bad_rows_and_settings_are_refused():
    cfg = MPCConfig()
    for bad in (-1, 65, 2.5, True):
        with pytest.raises(ConfigError, match="position_rows"):
            MPC(cfg, position_rows=bad)
    for bad in (0.0, -1.0, 2e8, float("nan")):
        with pytest.raises(ConfigError, match=r"penalty must be a number in \(0, 1e8\]"):
            MPC(cfg, position_rows=1, penalty=bad)
    for bad in (0, cfg.N + 1, 2.5, True):
        says = rf"row_steps must be None or an integer in \[1, N\] = \[1, {cfg.N}\]"
        with pytest.raises(ConfigError, match=says):
            MPC(cfg, position_rows=2, row_steps=bad)
    with pytest.raises(ConfigError, match="row_steps applies only with position_rows > 0"):
        MPC(cfg, row_steps=5)
    mpc = MPC(cfg, position_rows=2)
    says = r"halfspaces must be A of shape \(S, R, 3\) = \(70, 2, 3\)"
    with pytest.raises(ValueError, match=says):
        mpc.step(HOVER, HOVER[0::2], (np.zeros((cfg.N, 3, 3)), np.zeros((cfg.N, 3))))
    with pytest.raises(ValueError, match=r"\(S, R, 3\) = \(20, 2, 3\)"):  # S = row_steps
        MPC(cfg, position_rows=2, row_steps=20).step(
            HOVER, HOVER[0::2], wall_rows(cfg, HOVER[0::2], R=2)
        )
    with pytest.raises(ValueError, match="pair"):
        mpc.step(HOVER, HOVER[0::2], np.zeros(3))
    with pytest.raises(ValueError, match="halfspaces must be A of shape"):
        MPC(cfg).step(HOVER, HOVER[0::2], wall_rows(cfg, HOVER[0::2], R=2))
    A, b = wall_rows(cfg, HOVER[0::2], R=2)
    A[3, 0, 0] = np.nan
    res = mpc.step(HOVER, HOVER[0::2], (A, b))
    assert not res.ok and res.status == "non_finite_input"


def test_eight_vehicles_swap_through_their_buffered_voronoi_cells():
    """Eight double integrators on a circle fly to the antipodes, each MPC with the buffered
    Voronoi cells of its neighbours' previous plans (every vehicle knows every other's plan of
    the last sample) and the right-hand rule: every one arrives, and at every sample every pair
    is at least the separation apart (the cells' guarantee, with the plans kept to their
    rows). Without the turn (right_hand_deg = 0) this swap was seen to stop short at the
    centre for more than 50 s."""
    from quadmpc.mpc.obstacles import separation_halfspaces

    cfg = MPCConfig(N=40)
    ts, n_veh, d, rows = cfg.ts, 8, 0.6, 4
    Ad = np.kron(np.eye(3), np.array([[1.0, ts], [0.0, 1.0]]))
    Bd = np.kron(np.eye(3), np.array([[ts * ts / 2.0], [ts]]))
    ang = 2 * np.pi * np.arange(n_veh) / n_veh
    starts = np.column_stack([2 * np.cos(ang), 2 * np.sin(ang), np.ones(n_veh)])
    goals = starts * [-1.0, -1.0, 1.0]
    mpcs = [MPC(cfg, solver="daqp", position_rows=rows) for _ in range(n_veh)]
    xs = [np.array([s[0], 0.0, s[1], 0.0, s[2], 0.0]) for s in starts]
    plans = [np.tile(s, (cfg.N, 1)) for s in starts]
    closest, arrived = np.inf, None
    for k in range(800):  # 40 s
        results = []
        for i in range(n_veh):
            others = [plans[j] for j in range(n_veh) if j != i]
            cell = separation_halfspaces(plans[i], others, d, rows, right_hand_deg=10.0)
            res = mpcs[i].step(xs[i], goals[i], cell)
            assert res.ok and res.slack <= 1e-6
            assert row_violation(cell, res.y_pred).max() <= 1e-6
            results.append(res)
        for i, res in enumerate(results):
            xs[i] = Ad @ xs[i] + Bd @ res.u
            plans[i] = np.vstack([res.y_pred[1:], res.y_pred[-1:]])
        pos = np.array([x[0::2] for x in xs])
        gaps = np.linalg.norm(pos[:, None] - pos[None], axis=2) + 1e9 * np.eye(n_veh)
        closest = min(closest, gaps.min())
        if np.linalg.norm(pos - goals, axis=1).max() < 0.2:
            arrived = (k + 1) * ts
            break
    assert closest >= d - 1e-5  # (each plan keeps its rows to the solver's 1e-6)
    assert arrived is not None and arrived < 40.0
