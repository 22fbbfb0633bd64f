"""Eq. (10)-(12) and (30)-(33): the prediction model against the paper and a direct simulation."""

import numpy as np
import pytest

from quadmpc.errors import ConfigError
from quadmpc.mpc.model import discrete_model, incremental_model, prediction_matrices

# eq. (11) and (12) as printed (4 decimals for Bd)
AD_PRINTED = np.array(
    [
        [1, 0.05, 0, 0, 0, 0],
        [0, 1, 0, 0, 0, 0],
        [0, 0, 1, 0.05, 0, 0],
        [0, 0, 0, 1, 0, 0],
        [0, 0, 0, 0, 1, 0.05],
        [0, 0, 0, 0, 0, 1],
    ]
)
BD_PRINTED = np.array(
    [[0.0013, 0, 0], [0.05, 0, 0], [0, 0.0013, 0], [0, 0.05, 0], [0, 0, 0.0013], [0, 0, 0.05]]
)
C_PAPER = np.array([[1, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 1, 0]])


def test_discrete_model_matches_printed_eq_11_12():
    Ad, Bd, Cd = discrete_model(0.05)
    np.testing.assert_array_equal(Ad, AD_PRINTED)
    # printed to 4 decimals: Ts^2/2 = 0.00125 prints as 0.0013 (decision 1)
    np.testing.assert_allclose(Bd, BD_PRINTED, atol=0.5e-4 + 1e-12)
    np.testing.assert_array_equal(Cd, C_PAPER)


@pytest.mark.parametrize("ts", [0.001, 0.05, 0.3])
def test_discrete_model_is_exact_zoh(ts):
    """Against the matrix exponential of the continuous model (eq. 5-7), independent of ours."""
    from scipy.linalg import expm

    A = np.kron(np.eye(3), np.array([[0.0, 1.0], [0.0, 0.0]]))
    B = np.kron(np.eye(3), np.array([[0.0], [1.0]]))
    E = expm(np.block([[A, B], [np.zeros((3, 9))]]) * ts)
    Ad, Bd, _ = discrete_model(ts)
    np.testing.assert_allclose(Ad, E[:6, :6], atol=1e-13)
    np.testing.assert_allclose(Bd, E[:6, 6:], atol=1e-13)


@pytest.mark.parametrize("ts", [0.0, -0.05, float("nan")])
def test_discrete_model_rejects_bad_ts(ts):
    with pytest.raises(ConfigError, match="ts"):
        discrete_model(ts)


def test_incremental_model_shapes_and_blocks():
    Ad, Bd, Cd = discrete_model(0.05)
    A_t, B_t, C_t = incremental_model(Ad, Bd, Cd)
    assert A_t.shape == (9, 9) and B_t.shape == (9, 3) and C_t.shape == (3, 9)
    np.testing.assert_array_equal(A_t[:6, :6], Ad)
    np.testing.assert_array_equal(A_t[6:, :6], Cd @ Ad)
    np.testing.assert_array_equal(A_t[6:, 6:], np.eye(3))
    np.testing.assert_array_equal(C_t[:, 6:], np.eye(3))


@pytest.mark.parametrize(("N", "M"), [(1, 1), (5, 2), (20, 10), (70, 10), (12, 12)])
def test_prediction_matrices_match_step_by_step_simulation(N, M):
    """y_N = G Du_M + Phi xi(k) (eq. 31) against simulating the augmented model (eq. 30)."""
    rng = np.random.default_rng(N * 100 + M)
    A_t, B_t, C_t = incremental_model(*discrete_model(0.05))
    G, Phi = prediction_matrices(A_t, B_t, C_t, N, M)
    assert G.shape == (3 * N, 3 * M) and Phi.shape == (3 * N, 9)
    for _ in range(3):
        xi = rng.normal(size=9)
        du = rng.normal(size=(M, 3))
        ys = []
        state = xi.copy()
        for i in range(N):
            state = A_t @ state + B_t @ (du[i] if i < M else np.zeros(3))
            ys.append(C_t @ state)
        np.testing.assert_allclose(G @ du.reshape(-1) + Phi @ xi, np.concatenate(ys), atol=1e-9)


def test_prediction_on_the_plant_itself():
    """The incremental predictor reproduces the double integrator driven by u = u_prev + cumsum."""
    rng = np.random.default_rng(7)
    Ad, Bd, Cd = discrete_model(0.05)
    A_t, B_t, C_t = incremental_model(Ad, Bd, Cd)
    N, M = 15, 4
    G, Phi = prediction_matrices(A_t, B_t, C_t, N, M)
    x_prev, u_prev = rng.normal(size=6), rng.normal(size=3)
    x = Ad @ x_prev + Bd @ u_prev
    du = rng.normal(size=(M, 3))
    u = u_prev + np.cumsum(du, axis=0)
    ys, state = [], x.copy()
    for i in range(N):
        state = Ad @ state + Bd @ u[min(i, M - 1)]
        ys.append(Cd @ state)
    xi = np.concatenate([x - x_prev, Cd @ x])
    np.testing.assert_allclose(G @ du.reshape(-1) + Phi @ xi, np.concatenate(ys), atol=1e-9)


@pytest.mark.parametrize(("N", "M"), [(5, 6), (0, 0), (10, 0)])
def test_prediction_matrices_reject_bad_horizons(N, M):
    A_t, B_t, C_t = incremental_model(*discrete_model(0.05))
    with pytest.raises(ConfigError, match="N >= M >= 1"):
        prediction_matrices(A_t, B_t, C_t, N, M)
