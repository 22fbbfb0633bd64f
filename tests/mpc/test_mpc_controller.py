"""The MPC step (eq. 36-44) against the closed form and against a second, independent QP solver."""

import math

import numpy as np
import pytest
import quadprog

from quadmpc.errors import ConfigError
from quadmpc.mpc.config import MPCConfig
from quadmpc.mpc.constraints import input_constraints, thrust_pyramid
from quadmpc.mpc.controller import MPC
from quadmpc.mpc.model import discrete_model, incremental_model, prediction_matrices


def paper_qp(cfg: MPCConfig, x, x_prev, u_prev, r_N):
    """Gamma, Psi, S, b of eq. (39)-(44), written out again from the paper for the tests."""
    Ad, Bd, Cd = discrete_model(cfg.ts)
    G, Phi = prediction_matrices(*incremental_model(Ad, Bd, Cd), cfg.N, cfg.M)
    Q = np.kron(np.eye(cfg.N), np.diag(cfg.mu))
    R = np.kron(np.eye(cfg.M), np.diag(cfg.rho))
    xi = np.concatenate([x - x_prev, Cd @ x])
    F = Phi @ xi
    Gamma = 2 * (G.T @ Q @ G + R)
    Psi = 2 * G.T @ Q @ (F - r_N)
    Lb, lb = input_constraints(
        *thrust_pyramid(cfg.phi_max, cfg.f_min, cfg.f_max, cfg.facets), cfg.mass, cfg.g
    )
    T_M = np.kron(np.tril(np.ones((cfg.M, cfg.M))), np.eye(3))
    Lbb = np.kron(np.eye(cfg.M), Lb)
    S = Lbb @ T_M
    b = np.tile(lb, cfg.M) - Lbb @ np.tile(u_prev, cfg.M)
    return Gamma, Psi, S, b


def quadprog_solve(Gamma, Psi, S, b):
    # quadprog: min 1/2 x'Gx - a'x s.t. C'x >= b
    return quadprog.solve_qp(Gamma, -Psi, -S.T, -b)[0]


@pytest.mark.parametrize("solver", ["piqp", "daqp"])
def test_unconstrained_steps_equal_closed_form(solver):
    """Near hover with small offsets the constraints are inactive: Du = -Gamma^-1 Psi, for the
    first step (Delta x = 0, u(-1) = 0) and a second one (Delta x and u(k-1) nonzero)."""
    rng = np.random.default_rng(17)
    cfg = MPCConfig()
    n_checked = 0
    for _ in range(20):
        mpc = MPC(cfg, solver=solver)
        x0 = np.array([0.0, 0.0, 0.0, 0.0, 10.0, 0.0]) + rng.normal(scale=0.005, size=6)
        r = x0[0::2] + rng.normal(scale=0.01, size=3)
        Gamma, Psi, S, b = paper_qp(cfg, x0, x0, np.zeros(3), np.tile(r, cfg.N))
        du0 = -np.linalg.solve(Gamma, Psi)
        if not np.all(S @ du0 < b):
            continue  # this draw touches a constraint: not a test of the closed form
        res0 = mpc.step(x0, r)
        assert res0.ok and res0.status == "solved"
        np.testing.assert_allclose(res0.u, du0[:3], atol=1e-9)
        np.testing.assert_allclose(
            res0.thrust, cfg.mass * (du0[:3] + np.array([0, 0, cfg.g])), atol=1e-9
        )
        x1 = x0 + rng.normal(scale=0.002, size=6)
        Gamma, Psi, S, b = paper_qp(cfg, x1, x0, res0.u, np.tile(r, cfg.N))
        du1 = -np.linalg.solve(Gamma, Psi)
        if not np.all(S @ du1 < b):
            continue
        res1 = mpc.step(x1, r)
        np.testing.assert_allclose(res1.u, res0.u + du1[:3], atol=1e-9)
        n_checked += 1
    assert n_checked >= 10


@pytest.mark.parametrize("solver", ["piqp", "daqp"])
@pytest.mark.parametrize("facets", [4, 8])
def test_constrained_steps_equal_an_independent_qp_solution(solver, facets):
    """Two consecutive steps from random states and commands, against quadprog to 1e-6."""
    rng = np.random.default_rng(100 + facets)
    cfg = MPCConfig(phi_max=math.radians(12), f_max=13.0, facets=facets)
    n_active = 0
    for _ in range(25):
        mpc = MPC(cfg, solver=solver)
        x0 = rng.normal(scale=[2, 1, 2, 1, 2, 1])
        r0 = rng.normal(scale=3.0, size=3)
        res0 = mpc.step(x0, r0)
        G0, P0, S0, b0 = paper_qp(cfg, x0, x0, np.zeros(3), np.tile(r0, cfg.N))
        du0 = quadprog_solve(G0, P0, S0, b0)
        assert res0.ok
        np.testing.assert_allclose(res0.u, du0[:3], atol=1e-6)
        # second step: Delta x and u(k-1) now matter
        x1 = x0 + rng.normal(scale=0.05, size=6)
        r1 = r0 + rng.normal(scale=1.0, size=3)
        res1 = mpc.step(x1, r1)
        G1, P1, S1, b1 = paper_qp(cfg, x1, x0, res0.u, np.tile(r1, cfg.N))
        du1 = quadprog_solve(G1, P1, S1, b1)
        assert res1.ok
        np.testing.assert_allclose(res1.u, res0.u + du1[:3], atol=1e-6)
        n_active += int(np.any(S1 @ du1 > b1 - 1e-7))
        assert mpc.in_linear_set(res1.thrust, tol=1e-7)
    assert n_active >= 15, "most random cases should hit a constraint"


def test_preview_uses_the_future_reference():
    cfg = MPCConfig(preview=True)
    rng = np.random.default_rng(5)
    mpc = MPC(cfg)
    x = np.array([0.0, 0.0, 0.0, 0.0, 10.0, 0.0])
    r_N = np.column_stack(
        [np.linspace(0, 0.5, cfg.N), np.zeros(cfg.N), 10 + rng.normal(0, 0.01, cfg.N)]
    )
    res = mpc.step(x, r_N)
    Gamma, Psi, S, b = paper_qp(cfg, x, x, np.zeros(3), r_N.reshape(-1))
    np.testing.assert_allclose(res.u, quadprog_solve(Gamma, Psi, S, b)[:3], atol=1e-6)
    # a constant window equals paper mode
    r = np.array([0.2, 0.1, 10.1])
    a = MPC(cfg).step(x, np.tile(r, (cfg.N, 1)))
    b_ = MPC(MPCConfig()).step(x, r)
    np.testing.assert_allclose(a.u, b_.u, atol=1e-9)


def test_reference_shape_errors():
    mpc = MPC(MPCConfig())
    x = np.zeros(6)
    with pytest.raises(ValueError, match="preview=True"):
        mpc.step(x, np.zeros((70, 3)))
    with pytest.raises(ValueError, match=r"shape \(3,\) or \(N, 3\)"):
        mpc.step(x, np.zeros(4))
    with pytest.raises(ValueError, match=r"x must have shape \(6,\)"):
        mpc.step(np.zeros(5), np.zeros(3))


def test_y_pred_is_the_prediction_of_eq_31():
    cfg = MPCConfig(N=30, M=5)
    mpc = MPC(cfg)
    Ad, Bd, Cd = discrete_model(cfg.ts)
    x0 = np.array([0.3, 0.0, -0.2, 0.0, 5.0, 0.0])
    r = np.array([1.0, 0.0, 5.5])
    first = mpc.step(x0, r)
    # from the second sample on, Delta x is consistent with eq. (10) and the prediction exact
    x1 = Ad @ x0 + Bd @ first.u
    res = mpc.step(x1, r)
    assert res.y_pred.shape == (30, 3)
    # the first predicted output is one step of eq. (10) under the applied u(k)
    np.testing.assert_allclose(res.y_pred[0], Cd @ (Ad @ x1 + Bd @ res.u), atol=1e-9)
    # and the last ones converge to the command (the QP's terminal behaviour)
    assert np.linalg.norm(res.y_pred[-1] - r) < np.linalg.norm(x1[0::2] - r)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_state_returns_a_failure_result(bad):
    mpc = MPC(MPCConfig())
    ok = mpc.step(np.array([0, 0, 0, 0, 10.0, 0]), np.array([1.0, 0, 10]))
    x = np.array([0, 0, bad, 0, 10.0, 0])
    res = mpc.step(x, np.array([1.0, 0, 10]))
    assert not res.ok and res.status == "non_finite_input"
    np.testing.assert_array_equal(res.u, ok.u)  # Delta u = 0
    res2 = mpc.step(np.array([0, 0, 0, 0, 10.0, 0]), np.array([np.nan, 0, 10]))
    assert not res2.ok
    # and it recovers on the next finite sample
    assert mpc.step(np.array([0, 0, 0, 0, 10.0, 0]), np.array([1.0, 0, 10])).ok


@pytest.mark.parametrize("big", [1e200, -1e300, 2e6])
def test_finite_but_absurd_input_is_out_of_range_not_non_finite(big):
    """Audit defect 4: a finite 1e300 was labelled non_finite_input (its square overflowed)."""
    mpc = MPC(MPCConfig())
    ok = mpc.step(np.array([0, 0, 0, 0, 10.0, 0]), np.array([1.0, 0, 10]))
    res = mpc.step(np.array([0, 0, 0, 0, 10.0, 0]), np.array([big, 0, 10]))
    assert not res.ok and res.status == "input_out_of_range"
    np.testing.assert_array_equal(res.u, ok.u)  # Delta u = 0
    res = mpc.step(np.array([big, 0, 0, 0, 10.0, 0]), np.array([1.0, 0, 10]))
    assert res.status == "input_out_of_range"
    assert mpc.step(np.array([1e5, 0, 0, 0, 10.0, 0]), np.array([1e5, 0, 10])).ok  # in range


def test_out_of_range_config_values_name_the_range():
    for kw, match in (
        ({"ts": 1e-9}, r"ts must be in \[0.001, 1\] s"),
        ({"ts": 1e6}, r"ts must be in \[0.001, 1\] s"),
        ({"mass": 1e4}, r"mass must be in \[0.01, 1000\] kg"),
        ({"g": 1e-3}, r"g must be in \[0.1, 100\] m/s\^2"),
        ({"mu": 1e7}, r"mu\[0\] must be <= 1e\+06"),
    ):
        with pytest.raises(ConfigError, match=match):
            MPCConfig(**kw)


def _random_paper_qps(cfg: MPCConfig, seed: int, count: int):
    """``count`` random states and commands with the paper's QP at each (from rest, u(-1) = 0)
    and quadprog's optimum of it: (x, r, Gamma, Psi, S, b, optimum)."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        x = rng.normal(scale=[2, 1, 2, 1, 2, 1])
        r = rng.normal(scale=3.0, size=3)
        Gamma, Psi, S, b = paper_qp(cfg, x, x, np.zeros(3), np.tile(r, cfg.N))
        yield x, r, Gamma, Psi, S, b, quadprog_solve(Gamma, Psi, S, b)


def test_solver_failure_applies_zero_increment():
    mpc = MPC(MPCConfig())
    first = mpc.step(np.array([0, 0, 0, 0, 10.0, 0]), np.array([1.0, 0, 10]))
    be = mpc.backend
    be._solver.settings.max_iter = 1  # force PIQP to stop early
    res = mpc.step(np.array([0.0, 0.1, 0, 0, 10.0, 0]), np.array([5.0, 0, 10]))
    assert not res.ok and res.status == "max_iter"
    assert be._fallback is None  # stopped short: the answer, with no second solve
    np.testing.assert_array_equal(res.u, first.u)
    assert mpc.in_linear_set(res.thrust)


def test_piqp_screening_that_misses_the_active_set_is_solved_again_tightly():
    """PIQP's first solve runs at a loose tolerance (SCREEN_EPS) only to name the active set;
    where PIQP calls its point solved but it does not (here: the screen's tolerance raised to
    10, so it stops after a step or two), the tight workspace solves the QP again and its
    polished answer is quadprog's optimum, counted as no failure."""
    cfg = MPCConfig(phi_max=math.radians(12), f_max=13.0)
    mpc = MPC(cfg)
    be = mpc.backend
    s = be._solver.settings
    s.eps_abs = s.eps_rel = 10.0
    active = again = 0
    for x, r, _, _, S, b, ref in _random_paper_qps(cfg, 5, 12):
        active += int(np.any(S @ ref > b - 1e-9))
        mpc.reset()
        res = mpc.step(x, r)
        assert res.ok
        again += res.iterations > 2  # a screening step or two, then the tight solve
        np.testing.assert_allclose(res.u, ref[:3], atol=1e-9)
    assert again >= 3 and be.polish_failures == 0
    assert active >= 6  # the checks covered QPs with active constraints


class _Relabelled:
    """A PIQP solver that reports the iteration limit (or numerics) on answers it solved."""

    def __init__(self, solver, status):
        self._solver, self._status = solver, status

    def update(self, **kw):
        self._solver.update(**kw)

    def solve(self):
        self._solver.solve()
        return self._status

    @property
    def result(self):
        return self._solver.result


def test_piqp_answer_stopped_short_but_polished_to_the_optimum_is_a_solution():
    """The status is not the answer: PIQP's point labelled max_iter or numerics, polished and
    KKT-checked, is the same step as the one it calls solved (today it fell back to Delta u = 0);
    without the polish the label stands and the step falls back."""
    import piqp

    x = np.array([0.0, 0.1, 0.0, 0.0, 10.0, 0.0])
    ref = MPC(MPCConfig())
    ref.step(np.array([0, 0, 0, 0, 10.0, 0]), np.array([1.0, 0, 10]))
    want = ref.step(x, np.array([5.0, 0, 10]))
    for status, name in (
        (piqp.PIQP_MAX_ITER_REACHED, "max_iter"),
        (piqp.PIQP_NUMERICS, "numerics"),
    ):
        mpc = MPC(MPCConfig())
        first = mpc.step(np.array([0, 0, 0, 0, 10.0, 0]), np.array([1.0, 0, 10]))
        mpc.backend._solver = _Relabelled(mpc.backend._solver, status)
        res = mpc.step(x, np.array([5.0, 0, 10]))
        assert res.ok and res.status == "solved"
        np.testing.assert_allclose(res.u, want.u, atol=1e-9)
        mpc.backend.polish = False
        res = mpc.step(x, np.array([5.0, 0, 10]))
        assert not res.ok and res.status == name
        assert mpc.in_linear_set(res.thrust)
        assert first.ok


def test_unknown_solver_is_an_error():
    from quadmpc.errors import SolverError

    with pytest.raises(SolverError, match="solver must be one of"):
        MPC(MPCConfig(), solver="gurobi")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(ts=0.0), r"ts must be in \[0.001, 1\] s"),
        (dict(ts=-1.0), r"ts must be in \[0.001, 1\] s"),
        (dict(ts=float("nan")), r"ts must be a finite number"),
        (dict(M=0), r"M \(control horizon\) must be >= 1"),
        (dict(N=5, M=10), r"N \(prediction horizon\) must be >= M"),
        (dict(N=2.5), r"N must be an integer"),
        (dict(phi_max=math.radians(90)), r"phi_max must be in \[0, 90\) deg"),
        (dict(phi_max=-0.01), r"phi_max must be in \[0, 90\) deg"),
        (dict(f_min=-1.0), r"f_min must be >= 0"),
        (dict(f_min=9.9), r"f_min must be <= f_max\*cos\(phi_max\)"),
        (dict(f_max=9.0), r"mass\*g = 9.81 N must lie in \[f_min, f_max\*cos\(phi_max\)\]"),
        (dict(mu=(1, -1, 1)), r"mu\[1\] must be >= 0"),
        (dict(rho=(0.5, 0.5, 0.0)), r"rho\[2\] must be > 0"),
        (dict(rho=(0.5, 0.5)), r"rho must have 3 entries"),
        (dict(mass=0.0), r"mass must be in \[0.01, 1000\] kg"),
        (dict(g=float("inf")), r"g must be a finite number"),
        (dict(facets=2), r"facets must be in \[3, 64\]"),
        (dict(preview="yes"), r"preview must be true or false"),
    ],
)
def test_bad_configuration_raises_config_error(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        MPCConfig(**kwargs)


def test_config_is_frozen_and_has_paper_defaults():
    cfg = MPCConfig()
    assert (cfg.ts, cfg.N, cfg.M, cfg.mass, cfg.g) == (0.05, 70, 10, 1.0, 9.81)
    assert math.degrees(cfg.phi_max) == pytest.approx(10.0)
    assert (cfg.f_min, cfg.f_max, cfg.mu, cfg.rho) == (2.0, 10.0, (1, 1, 1), (0.5, 0.5, 0.5))
    assert cfg.facets == 4 and cfg.preview is False
    with pytest.raises(AttributeError):
        cfg.N = 20  # type: ignore[misc]


def test_piqp_polish_is_exact_and_plain_piqp_is_not():
    """The polish step makes PIQP's answer the exact QP optimum (quadprog to 1e-9)."""
    from quadmpc.mpc.solver_piqp import PiqpBackend

    cfg = MPCConfig(phi_max=math.radians(12), f_max=13.0)
    mpc = MPC(cfg)
    A = mpc.backend._A
    plain = PiqpBackend(mpc.Gamma, A, *mpc._split(mpc._K @ mpc._v), polish=False)
    worst_plain = worst_polished = 0.0
    for x, r, _, Psi, _, _, ref in _random_paper_qps(cfg, 9, 30):
        mpc.reset()
        worst_polished = max(worst_polished, np.abs(mpc.step(x, r).u - ref[:3]).max())
        h_l, h_u = mpc._split(mpc._K @ mpc._v)
        worst_plain = max(worst_plain, np.abs(plain.solve(Psi, h_l, h_u).z - ref).max())
    assert worst_polished < 1e-9
    assert mpc.backend.polish_failures == 0
    assert worst_plain > worst_polished  # an interior point stops short of the optimum


def test_polish_corrects_a_wrong_active_set_guess():
    """Given PIQP's point with its duals thrown away, the active-set correction still ends at
    the exact optimum, or returns None (no verified optimum) and counts a failure."""
    cfg = MPCConfig(phi_max=math.radians(12), f_max=13.0)
    mpc = MPC(cfg)
    be = mpc.backend
    exact = 0
    for x, r, _, Psi, _, _, ref in _random_paper_qps(cfg, 12, 20):
        mpc.reset()
        mpc.step(x, r)
        h_l, h_u = (v.copy() for v in mpc._split(mpc._K @ mpc._v))
        k = be.k
        start = np.zeros(be.n)  # a poor guess: the origin, no duals
        before = be.polish_failures
        z = be._polish(start, np.zeros(k), np.zeros(k), Psi, h_l, h_u)
        if be.polish_failures == before:
            np.testing.assert_allclose(z, ref, atol=1e-9)
            exact += 1
        else:
            assert z is None
    assert exact >= 10


def test_piqp_backend_without_rows_and_with_a_nan_bound():
    """Two inputs the MPC never builds but a direct PiqpBackend user may: no constraint row
    (the unconstrained optimum -P^-1 c, no exception), and a NaN bound, which must not switch
    off the feasibility check of the other rows (the polish keeps checking every row)."""
    from quadmpc.mpc.solver_piqp import PiqpBackend

    be = PiqpBackend(np.eye(4), np.zeros((0, 4)), np.zeros(0), np.zeros(0))
    sol = be.solve(np.ones(4), np.zeros(0), np.zeros(0))
    assert sol.ok and sol.status == "solved"
    np.testing.assert_allclose(sol.z, -np.ones(4), atol=1e-12)
    be = PiqpBackend(np.eye(2), np.eye(2), np.full(2, -np.inf), np.array([1.0, 5.0]))
    # duals of zero: no row guessed active; row 0 (z0 <= 1) is violated by the unconstrained
    # point (10, 0) and row 1's bound is NaN
    z = be._polish(
        np.zeros(2), np.zeros(2), np.zeros(2), np.array([-10.0, 0.0]),
        np.full(2, -np.inf), np.array([1.0, np.nan]),
    )  # fmt: skip
    assert z is not None and z[0] <= 1.0 + 1e-9, z
