"""Kalman filter: against a textbook numpy filter and scipy's DARE, consistency, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from quadmpc.errors import ConfigError
from quadmpc.sim.conditions.estimator import KalmanConfig, KalmanFilter, steady_state

T = 0.01  # 100 Hz samples
SIG_A, SIG_P = 1.0, 0.01


def PLAIN(**kw) -> KalmanConfig:
    """The two-state filter: no bias state (zero initial spread, zero drift)."""
    return KalmanConfig(enabled=True, bias_drift_mps2=0.0, initial_bias_std_mps2=0.0, **kw)


def _simulate(n: int, sig_a: float, sig_p: float, seed: int, v0=(0.5, -0.3, 0.2)):
    """Truth of the DWNA model, a known command, and the position samples (all (n, 3))."""
    rng = np.random.default_rng(seed)
    t = T * np.arange(n)
    u = np.column_stack([np.sin(0.5 * t), np.cos(0.3 * t), 0.2 * np.sin(t)])
    w = sig_a * rng.standard_normal((n, 3))
    p = np.zeros((n, 3))
    v = np.zeros((n, 3))
    v[0] = v0
    for k in range(n - 1):
        a = u[k] + w[k]
        p[k + 1] = p[k] + T * v[k] + 0.5 * T * T * a
        v[k + 1] = v[k] + T * a
    z = p + sig_p * rng.standard_normal((n, 3))
    return p, v, u, z


def _run(kf: KalmanFilter, z: np.ndarray, u: np.ndarray):
    """Estimates (n, 6): sample k is taken with the command applied over (k-1, k]."""
    out = [kf.step(*z[0], 0.0, 0.0, 0.0)]
    covs = [kf.covariance]
    for k in range(1, len(z)):
        out.append(kf.step(*z[k], *u[k - 1]))
        covs.append(kf.covariance)
    return np.array(out), np.array(covs)


def _textbook(z, u, sig_a, sig_p, v0_std):
    """The matrix Kalman filter of any textbook, one axis at a time, in numpy."""
    F = np.array([[1.0, T], [0.0, 1.0]])
    G = np.array([[T * T / 2], [T]])
    H = np.array([[1.0, 0.0]])
    Q = sig_a**2 * G @ G.T
    R = np.array([[sig_p**2]])
    out = np.zeros((len(z), 6))
    for ax in range(3):
        x = np.array([[z[0, ax]], [0.0]])
        P = np.diag([sig_p**2, v0_std**2])
        out[0, ax], out[0, 3 + ax] = x[0, 0], x[1, 0]
        for k in range(1, len(z)):
            x = F @ x + G * u[k - 1, ax]
            P = F @ P @ F.T + Q
            S = H @ P @ H.T + R
            K = P @ H.T @ np.linalg.inv(S)
            x = x + K @ (z[k : k + 1, ax : ax + 1] - H @ x)
            P = (np.eye(2) - K @ H) @ P
            out[k, ax], out[k, 3 + ax] = x[0, 0], x[1, 0]
    return out


def test_matches_a_textbook_matrix_filter():
    _, _, u, z = _simulate(2000, SIG_A, SIG_P, seed=1)
    kf = KalmanFilter(PLAIN(accel_noise_mps2=SIG_A), T, SIG_P)
    est, _ = _run(kf, z, u)
    ref = _textbook(z, u, SIG_A, SIG_P, 1.0)
    assert np.allclose(est, ref, rtol=0, atol=1e-10)


def test_steady_state_gain_matches_scipy_dare():
    for sig_a, sig_p, period in ((1.0, 0.01, 0.01), (0.3, 0.05, 0.05), (2.0, 0.002, 0.001)):
        F = np.array([[1.0, period], [0.0, 1.0]])
        G = np.array([[period**2 / 2], [period]])
        H = np.array([[1.0, 0.0]])
        P = solve_discrete_are(F.T, H.T, sig_a**2 * G @ G.T, np.array([[sig_p**2]]))
        K = P @ H.T / (H @ P @ H.T + sig_p**2)
        (k1, k2), (a, b, c) = steady_state(sig_a, period, sig_p)
        assert (k1, k2) == pytest.approx(K.ravel().tolist(), rel=1e-8)
        assert (a, b, c) == pytest.approx([P[0, 0], P[0, 1], P[1, 1]], rel=1e-8)
    # and the running filter converges to it
    _, _, u, z = _simulate(3000, SIG_A, SIG_P, seed=2)
    kf = KalmanFilter(PLAIN(accel_noise_mps2=SIG_A), T, SIG_P)
    _run(kf, z, u)
    (k1, k2), (a, b, c) = steady_state(SIG_A, T, SIG_P)
    assert kf.covariance[0] == pytest.approx((1 - k1) * a, rel=1e-9)


def test_error_well_below_the_measurement_noise_and_consistent():
    n = 20_000
    p, v, u, z = _simulate(n, SIG_A, SIG_P, seed=3)
    kf = KalmanFilter(PLAIN(accel_noise_mps2=SIG_A), T, SIG_P)
    est, covs = _run(kf, z, u)
    burn = 500
    ep = est[burn:, :3] - p[burn:]
    ev = est[burn:, 3:] - v[burn:]
    rms_p = np.sqrt((ep**2).mean())
    assert rms_p < 0.7 * SIG_P
    assert np.sqrt(((z[burn:] - p[burn:]) ** 2).mean()) == pytest.approx(SIG_P, rel=0.03)
    # the error's spread matches the filter's own covariance ...
    a, b, c = covs[burn:].T
    assert rms_p == pytest.approx(math.sqrt(a.mean()), rel=0.1)
    assert np.sqrt((ev**2).mean()) == pytest.approx(math.sqrt(c.mean()), rel=0.1)
    # ... and the normalised estimation error squared averages 2 (two states per axis)
    det = a * c - b * b
    nees = (ep**2 * c[:, None] - 2 * ep * ev * b[:, None] + ev**2 * a[:, None]) / det[:, None]
    assert nees.mean() == pytest.approx(2.0, abs=0.2)
    assert np.abs(nees.mean(axis=0) - 2.0).max() < 0.3


def test_velocity_estimate_converges_from_rest():
    # the truth moves at 0.5 m/s from the start; the filter starts at v = 0
    _, v, u, z = _simulate(1000, 0.0, SIG_P, seed=4, v0=(0.5, 0.0, -0.5))
    kf = KalmanFilter(KalmanConfig(enabled=True, accel_noise_mps2=0.2), T, SIG_P)
    est, covs = _run(kf, z, u)
    err = np.abs(est[:, 3:] - v).max(axis=1)
    assert err[0] == pytest.approx(0.5)
    sigma_v = math.sqrt(covs[-1, 2])  # the filter's own velocity std, about 0.013 m/s here
    assert err[200:].max() < 5 * sigma_v  # from 2 s on
    assert np.sqrt((err[500:] ** 2).mean()) < 2 * sigma_v


def test_zero_noise_is_handled_without_nan():
    p, v, u, z = _simulate(500, 0.0, 0.0, seed=5, v0=(0.0, 0.0, 0.0))
    # nothing uncertain at all (the filter's prior v = 0 is exact): the update is skipped
    kf = KalmanFilter(
        KalmanConfig(enabled=True, accel_noise_mps2=0.0, initial_velocity_std_mps=0.0), T, 0.0
    )
    est, covs = _run(kf, z, u)
    assert np.all(np.isfinite(est)) and np.all(np.isfinite(covs))
    assert np.allclose(est[:, :3], p, atol=1e-12)  # the estimate follows the exact samples
    assert np.allclose(est[:, 3:], v, atol=1e-12)
    # exact measurements but process noise: position = sample, velocity from the samples
    p, v, u, z = _simulate(500, 0.0, 0.0, seed=5)
    kf = KalmanFilter(KalmanConfig(enabled=True), T, 0.0)
    est, covs = _run(kf, z, u)
    assert np.all(np.isfinite(est)) and np.all(np.isfinite(covs))
    assert np.array_equal(est[:, :3], z)
    err_v = np.abs(est[:, 3:] - v).max(axis=1)
    assert err_v[0] == pytest.approx(0.5) and err_v[5] < 1e-5 and err_v[-1] < 1e-7


def test_predict_ahead_and_estimate():
    kf = KalmanFilter(PLAIN(accel_noise_mps2=SIG_A), T, SIG_P)
    kf.step(1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
    assert kf.estimate() == (1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
    assert kf.predict_ahead(0.1, 1.0, 0.0, -2.0) == pytest.approx(
        (1.005, 2.0, 2.99, 0.1, 0.0, -0.2)
    )
    assert kf.estimate() == (1.0, 2.0, 3.0, 0.0, 0.0, 0.0)


def test_filter_position_noise_override():
    kf = KalmanFilter(KalmanConfig(position_noise_m=0.2), T, 0.01)
    assert kf.covariance[0] == pytest.approx(0.04)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"enabled": 1}, r"estimator\.enabled must be true or false"),
        ({"accel_noise_mps2": -1.0}, r"estimator\.accel_noise_mps2 must be >= 0"),
        ({"accel_noise_mps2": math.inf}, r"estimator\.accel_noise_mps2 must be a finite"),
        ({"position_noise_m": -0.1}, r"estimator\.position_noise_m must be >= 0"),
        ({"initial_velocity_std_mps": "1"}, r"estimator\.initial_velocity_std_mps must be a"),
    ],
)
def test_bad_values_raise_config_error_naming_the_key(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        KalmanConfig(**kwargs)


def test_bad_filter_arguments():
    with pytest.raises(ConfigError, match=r"period_s"):
        KalmanFilter(KalmanConfig(), 0.0, 0.01)
    with pytest.raises(ConfigError, match=r"sensors\.position_noise_m must be >= 0"):
        KalmanFilter(KalmanConfig(), 0.01, -1.0)
    with pytest.raises(ConfigError, match=r"position_noise_m must be > 0"):
        steady_state(1.0, 0.01, 0.0)


def _textbook_bias(z, u, sig_a, sig_p, v0_std, sig_b, b0_std):
    """The three-state (p, v, b) matrix Kalman filter, one axis at a time, in numpy."""
    F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    G = np.array([[T * T / 2], [T], [0.0]])
    H = np.array([[1.0, 0.0, 0.0]])
    Q = sig_a**2 * G @ G.T + np.diag([0.0, 0.0, sig_b**2 * T])
    R = np.array([[sig_p**2]])
    out = np.zeros((len(z), 9))
    for ax in range(3):
        x = np.array([[z[0, ax]], [0.0], [0.0]])
        P = np.diag([sig_p**2, v0_std**2, b0_std**2])
        out[0, ax] = x[0, 0]
        for k in range(1, len(z)):
            x = F @ x + G * u[k - 1, ax]
            P = F @ P @ F.T + Q
            K = P @ H.T / (H @ P @ H.T + R)
            x = x + K @ (z[k : k + 1, ax : ax + 1] - H @ x)
            P = (np.eye(3) - K @ H) @ P
            out[k, ax], out[k, 3 + ax], out[k, 6 + ax] = x[:, 0]
    return out


def _simulate_biased(n, bias, sig_p, seed):
    """A double integrator whose real acceleration is the command plus a constant bias."""
    rng = np.random.default_rng(seed)
    t = T * np.arange(n)
    u = np.column_stack([np.sin(0.5 * t), np.cos(0.3 * t), 0.2 * np.sin(t)])
    p = np.zeros((n, 3))
    v = np.zeros((n, 3))
    for k in range(n - 1):
        a = u[k] + bias
        p[k + 1] = p[k] + T * v[k] + 0.5 * T * T * a
        v[k + 1] = v[k] + T * a
    return p, v, u, p + sig_p * rng.standard_normal((n, 3))


def test_the_bias_filter_matches_a_textbook_matrix_filter():
    bias = np.array([0.3, -1.6, 0.8])
    _, _, u, z = _simulate_biased(1500, bias, SIG_P, seed=2)
    cfg = KalmanConfig(enabled=True)
    kf = KalmanFilter(cfg, T, SIG_P)
    est = [kf.step(*z[0], 0.0, 0.0, 0.0)]
    biases = [kf.bias()]
    for k in range(1, len(z)):
        est.append(kf.step(*z[k], *u[k - 1]))
        biases.append(kf.bias())
    ref = _textbook_bias(
        z,
        u,
        cfg.accel_noise_mps2,
        SIG_P,
        cfg.initial_velocity_std_mps,
        cfg.bias_drift_mps2,
        cfg.initial_bias_std_mps2,
    )
    np.testing.assert_allclose(np.array(est), ref[:, :6], atol=1e-9)
    np.testing.assert_allclose(np.array(biases), ref[:, 6:], atol=1e-9)


def test_a_constant_acceleration_bias_is_estimated_and_leaves_no_position_offset():
    """The real acceleration is the command plus a bias (a wrong mass, a steady push): the
    bias state learns it; the two-state filter trusts the command and lags behind."""
    bias = np.array([0.3, -1.6, 0.8])  # e.g. -1.6 m/s^2: a 1.2 kg vehicle flown as 1 kg
    p, _v, u, z = _simulate_biased(3000, bias, SIG_P, seed=3)
    late = slice(1500, None)
    for cfg, ok in ((KalmanConfig(enabled=True), True), (PLAIN(), False)):
        kf = KalmanFilter(cfg, T, SIG_P)
        est = [kf.step(*z[0], 0.0, 0.0, 0.0)]
        biases = [kf.bias()]
        for k in range(1, len(z)):
            est.append(kf.step(*z[k], *u[k - 1]))
            biases.append(kf.bias())
        err = np.array(est)[:, :3] - p
        offset = np.abs(err[late].mean(axis=0)).max()
        if ok:  # the bias estimate wanders (it may drift by design) about the true bias
            np.testing.assert_allclose(np.mean(biases[1500:], axis=0), bias, atol=0.05)
            assert offset < 0.2 * SIG_P  # no offset beyond a fraction of the noise
        else:
            assert offset > SIG_P  # the plain filter is pulled off by the unmodelled bias


# ------------------------------------------------------------ the input lag and the latency
def _augmented(tau: float) -> tuple[np.ndarray, np.ndarray]:
    """``s' = A s + B u`` for ``s = (x1, x2, v, p)``: the lag chain, then two integrators."""
    A = np.array(
        [
            [-1 / tau, 0.0, 0.0, 0.0],
            [1 / tau, -1 / tau, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )
    return A, np.array([1 / tau, 0.0, 0.0, 0.0])


@pytest.mark.parametrize(("tau", "h"), [(0.04, 0.001), (0.04, 0.01), (0.04, 0.05), (0.3, 2.0)])
def test_lag_response_is_the_exact_solution_of_the_lag_chain(tau, h):
    """Against scipy's matrix exponential of the chain with its integrals (Van Loan's trick)."""
    from scipy.linalg import expm

    from quadmpc.sim.conditions.estimator import lag_response

    rng = np.random.default_rng(7)
    A, B = _augmented(tau)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A, B  # the input as a fifth, constant state
    E = expm(M * h)
    for _ in range(5):
        x1, x2, u = rng.normal(size=3)
        s = E @ np.array([x1, x2, 0.0, 0.0, u])
        first, second, y1, y2 = lag_response(tau, h, u, x1, x2)
        np.testing.assert_allclose([y1, y2, first, second], s[:4], rtol=1e-10, atol=1e-15)
    assert lag_response(0.0, h, 2.0, 5.0, 7.0) == (2.0 * h, h * h, 2.0, 2.0)  # no lag: a = u


def test_predict_over_pieces_is_the_double_integrator_of_the_commands():
    """A command that changes inside the window: each piece integrated in turn, analytically."""
    kf = KalmanFilter(PLAIN(accel_noise_mps2=0.1), T, SIG_P)
    kf.step(1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
    kf.step(1.0 + 0.5 * T, 2.0, 3.0, 0.0, 0.0, 0.0)  # starts moving along x
    p0, v0 = np.array(kf.estimate()[:3]), np.array(kf.estimate()[3:])
    pieces = [(0.007, 1.0, 0.0, -2.0), (0.013, -0.5, 0.3, 0.0)]
    p, v = p0.copy(), v0.copy()
    for h, *u in pieces:
        p, v = p + h * v + 0.5 * h * h * np.array(u), v + h * np.array(u)
    np.testing.assert_allclose(kf.predict_over(pieces), [*p, *v], rtol=0, atol=1e-14)
    assert kf.predict_over([]) == kf.estimate()
    # with the bias state and a lag on x: the bias adds b t, b t^2 / 2; the lag is lag_response
    from quadmpc.sim.conditions.estimator import lag_response

    kf = KalmanFilter(KalmanConfig(enabled=True), T, SIG_P, lag_s=(0.04, 0.0, 0.0))
    kf.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(1, 30):
        kf.step(0.01 * k * k * T * T, 0.0, 0.0, 1.0, 0.0, 0.0)  # u_x = 1 from the start
    x, b = kf.estimate(), kf.bias()
    # the filter's lag state after 29 periods under u_x = 1, from rest
    y1 = y2 = 0.0
    for _ in range(29):
        _, _, y1, y2 = lag_response(0.04, T, 1.0, y1, y2)
    tau_total, dp, dv, a1, a2 = 0.0, 0.0, 0.0, y1, y2
    for h, ux, _, _ in pieces:
        first, second, a1, a2 = lag_response(0.04, h, ux, a1, a2)
        dp, dv = dp + h * dv + second, dv + first
        tau_total += h
    want_px = x[0] + tau_total * x[3] + 0.5 * tau_total**2 * b[0] + dp
    want_vx = x[3] + tau_total * b[0] + dv
    got = kf.predict_over(pieces)
    assert got[0] == pytest.approx(want_px, abs=1e-14) and got[3] == pytest.approx(want_vx)
    assert kf.estimate() == x  # the state is unchanged


def test_covariance_ahead_is_the_matrix_propagation():
    cfg = KalmanConfig(enabled=True, accel_noise_mps2=0.3, bias_drift_mps2=0.05)
    kf = KalmanFilter(cfg, T, SIG_P)
    rng = np.random.default_rng(1)
    for _ in range(40):
        kf.step(*rng.normal(0, SIG_P, 3), 0.1, 0.0, 0.0)
    p = kf._P  # the full (p, v, b) posterior
    P = np.array([[p[0], p[1], p[2]], [p[1], p[3], p[4]], [p[2], p[4], p[5]]])
    tau = 0.023
    F = np.array([[1.0, tau, tau * tau / 2], [0.0, 1.0, tau], [0.0, 0.0, 1.0]])
    G = np.array([[tau * tau / 2], [tau], [0.0]])
    Q = 0.3**2 * G @ G.T + np.diag([0.0, 0.0, 0.05**2 * tau])
    Pa = F @ P @ F.T + Q
    assert kf.covariance_ahead(tau) == pytest.approx([Pa[0, 0], Pa[0, 1], Pa[1, 1]], rel=1e-12)
    assert kf.covariance_ahead(0.0) == kf.covariance


def _simulate_lagged(n: int, tau: float, sig_a: float, seed: int):
    """Truth whose acceleration is the command through ``1 / (1 + tau s)^2`` plus DWNA noise
    (the full cascade's horizontal axes), integrated exactly by the matrix exponential."""
    from scipy.linalg import expm

    rng = np.random.default_rng(seed)
    t = T * np.arange(n)
    u = np.column_stack([np.sign(np.sin(2.0 * t)), np.sin(3.0 * t), 0.5 * np.cos(t)])
    A, B = _augmented(tau)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A, B
    E = expm(M * T)
    s = np.zeros((3, 4))  # per axis (x1, x2, v, p)
    p, v = np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(n - 1):
        for ax in range(3):
            s[ax] = (E @ np.r_[s[ax], u[k, ax]])[:4]
        w = sig_a * rng.standard_normal(3)
        s[:, 3] += 0.5 * T * T * w
        s[:, 2] += T * w
        p[k + 1], v[k + 1] = s[:, 3], s[:, 2]
    z = p + SIG_P * rng.standard_normal((n, 3))
    return p, v, u, z


def test_the_lag_model_makes_the_filter_consistent_where_the_plain_one_is_not():
    """Lagged truth: with ``lag_s`` the NEES of (p, v) averages 2; without, far above it."""
    tau, sig_a, n, burn = 0.04, 0.1, 6000, 300
    p, v, u, z = _simulate_lagged(n, tau, sig_a, seed=8)
    out = {}
    for lag in (tau, 0.0):
        kf = KalmanFilter(PLAIN(accel_noise_mps2=sig_a), T, SIG_P, lag_s=(lag, lag, lag))
        est, covs = _run(kf, z, u)
        ep, ev = est[burn:, :3] - p[burn:], est[burn:, 3:] - v[burn:]
        a, b, c = (covs[burn:, i : i + 1] for i in range(3))
        out[lag] = ((ep**2 * c - 2 * ep * ev * b + ev**2 * a) / (a * c - b * b)).mean()
    assert out[tau] == pytest.approx(2.0, abs=0.25)
    assert out[0.0] > 10.0


def test_bad_lag_values():
    with pytest.raises(ConfigError, match=r"estimator\.attitude_lag_s must be >= 0"):
        KalmanConfig(attitude_lag_s=-0.01)
    with pytest.raises(ConfigError, match=r"estimator\.attitude_lag_s must be in \[0, 1\] s"):
        KalmanConfig(attitude_lag_s=2.0)
    with pytest.raises(ConfigError, match=r"lag_s must be 3 times in \[0, 1\] s"):
        KalmanFilter(KalmanConfig(), T, SIG_P, lag_s=(0.1, 0.1))
