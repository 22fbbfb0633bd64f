"""Wind: Dryden turbulence statistics, exact discretisation, gusts, reproducibility, validation."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm, solve_discrete_lyapunov

from quadmpc.errors import ConfigError
from quadmpc.sim.conditions.wind import (
    KNOT,
    Gust,
    WindConfig,
    _chain_discretisation,
    _first_order,
    _second_order,
    dryden_intensities,
    dryden_scales,
    gust_series,
    wind_series,
)

CONDITIONS = Path(__file__).resolve().parents[2] / "sim" / "conditions"


def test_conditions_modules_import_neither_mujoco_nor_rerun():
    # ruff's banned-import rule exempts sim/**; these modules are pure math on purpose
    files = sorted(CONDITIONS.glob("*.py"))
    assert {"__init__.py", "aero.py", "estimator.py", "sensors.py", "wind.py"} <= {
        f.name for f in files
    }
    assert {"bundle.py", "vehicle.py"} <= {f.name for f in files}  # every file is checked
    for f in files:
        for node in ast.walk(ast.parse(f.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            for name in names:
                assert name.split(".")[0] not in {"mujoco", "rerun", "scipy"}, (f.name, name)


def test_default_is_no_wind():
    cfg = WindConfig()
    assert not cfg.enabled
    assert np.array_equal(wind_series(cfg, 0.001, 100), np.zeros((100, 3)))


def test_standard_scales_and_intensities():
    # MIL-F-8785C low altitude, h = 10 m = 32.81 ft
    h = 10.0 / 0.3048
    L_u, L_v, L_w = dryden_scales(10.0)
    assert L_u == L_v == pytest.approx(h / (0.177 + 0.000823 * h) ** 1.2 * 0.3048, rel=1e-12)
    assert L_w == pytest.approx(10.0)
    assert L_u == pytest.approx(67.366, abs=1e-3)
    s_u, s_v, s_w = dryden_intensities("moderate", 10.0)
    assert s_w == pytest.approx(0.1 * 30 * KNOT)  # 1.543 m/s
    assert s_u == s_v == pytest.approx(s_w / (0.177 + 0.000823 * h) ** 0.4)
    assert dryden_intensities("light", 10.0)[2] == pytest.approx(0.1 * 15 * KNOT)
    assert dryden_intensities("severe", 10.0)[2] == pytest.approx(0.1 * 45 * KNOT)
    assert dryden_intensities("none", 10.0) == (0.0, 0.0, 0.0)


def test_reference_speed_defaults_to_mean_wind_with_a_floor():
    assert WindConfig(turbulence="light").speed == 1.0
    assert WindConfig(turbulence="light", mean=(3.0, 4.0, 0.0)).speed == 5.0
    assert WindConfig(reference_speed_mps=2.5, mean=(3.0, 4.0, 0.0)).speed == 2.5
    T_u, _, T_w = WindConfig(mean=(3.0, 4.0, 0.0)).time_constants
    assert T_u == pytest.approx(dryden_scales(10.0)[0] / 5.0)
    assert T_w == pytest.approx(2.0)


@pytest.mark.parametrize("x", [1e-6, 1e-3, 0.05, 0.49, 0.51, 2.0])
def test_chain_discretisation_is_exact(x):
    # Van Loan: expm of [[-A, B B^T], [0, A^T]] x gives Phi and the noise covariance Q
    A = np.array([[-1.0, 0.0], [1.0, -1.0]])
    B = np.array([[1.0], [0.0]])
    M = np.zeros((4, 4))
    M[:2, :2], M[:2, 2:], M[2:, 2:] = -A, B @ B.T, A.T
    E = expm(M * x)
    Phi = E[2:, 2:].T
    Q = Phi @ E[:2, 2:]
    (p11, p21, p22), (l11, l21, l22) = _chain_discretisation(x)
    assert np.allclose(Phi, [[p11, 0.0], [p21, p22]], rtol=1e-13, atol=1e-15)
    L = np.array([[l11, 0.0], [l21, l22]])
    assert np.allclose(L @ L.T, Q, rtol=1e-9, atol=0)


def test_same_seed_is_bit_identical_and_another_seed_differs():
    cfg = WindConfig(turbulence="moderate", mean=(2.0, -1.0, 0.0), seed=7)
    a = wind_series(cfg, 0.001, 5000)
    b = wind_series(cfg, 0.001, 5000)
    assert a.tobytes() == b.tobytes()
    c = wind_series(WindConfig(turbulence="moderate", mean=(2.0, -1.0, 0.0), seed=8), 0.001, 5000)
    assert np.all(np.abs(a - c).max(axis=0) > 1e-3)
    # a generator passed in replaces the seed, reproducibly
    d = wind_series(cfg, 0.001, 5000, rng=np.random.default_rng(1))
    e = wind_series(cfg, 0.001, 5000, rng=np.random.default_rng(1))
    assert d.tobytes() == e.tobytes() and not np.array_equal(a, d)
    # a longer run extends the shorter one's series
    assert np.array_equal(wind_series(cfg, 0.001, 8000)[:5000], a)


def test_turbulence_axes_follow_the_mean_wind():
    # sigma only on u: the turbulence lies along the mean wind's direction
    cfg = WindConfig(mean=(3.0, 3.0, 0.0), sigma=(1.0, 0.0, 0.0), seed=3)
    w = wind_series(cfg, 0.01, 2000) - np.array([3.0, 3.0, 0.0])
    assert np.allclose(w[:, 0], w[:, 1], atol=1e-12)
    assert np.all(w[:, 2] == 0.0)
    assert w[:, 0].std() > 0.1


def _acf(x: np.ndarray, K: int) -> np.ndarray:
    x = x - x.mean()
    f = np.fft.rfft(x, 2 * len(x))
    r = np.fft.irfft(f * np.conj(f))[: K + 1] / len(x)
    return r / r[0]


@pytest.fixture(scope="module")
def long_series():
    # V = L_u makes T_u = T_v = 1 s and T_w = 10 m / 67.4 m/s = 0.148 s; 2e6 samples of 20 ms
    V = dryden_scales(10.0)[0]
    cfg = WindConfig(sigma=(1.0, 2.0, 0.5), reference_speed_mps=V, seed=11)
    dt = 0.02
    return cfg, dt, wind_series(cfg, dt, 2_000_000)


@pytest.mark.slow
def test_turbulence_variance_matches_sigma(long_series):
    cfg, _, W = long_series
    for k, s in enumerate(cfg.sigma):
        assert W[:, k].var() == pytest.approx(s**2, rel=0.10)
        assert abs(W[:, k].mean()) < 0.05 * s


@pytest.mark.slow
def test_turbulence_integral_time_scale(long_series):
    # integral time scale = int_0^inf rho: L_u / V for u, L / (2 V) for v and w (module docstring)
    cfg, dt, W = long_series
    T_u, T_v, T_w = cfg.time_constants
    for k, T, scale in ((0, T_u, T_u), (1, T_v, T_v / 2), (2, T_w, T_w / 2)):
        K = round(8 * T / dt)
        estimate = np.trapezoid(_acf(W[:, k], K), dx=dt)
        assert estimate == pytest.approx(scale, rel=0.10), k


@pytest.mark.slow
def test_turbulence_autocorrelation_shapes(long_series):
    cfg, dt, W = long_series
    T_u, T_v, _ = cfg.time_constants
    rho_u = _acf(W[:, 0], 200)
    rho_v = _acf(W[:, 1], 200)
    for tau in (0.1, 0.5, 1.0, 2.0):
        k = round(tau / dt)
        assert rho_u[k] == pytest.approx(math.exp(-tau / T_u), abs=0.03)
        assert rho_v[k] == pytest.approx((1 - tau / (2 * T_v)) * math.exp(-tau / T_v), abs=0.03)
    # the lateral form crosses zero at tau = 2 T_v; the longitudinal one never does
    assert rho_v[round(1.5 * T_v / dt)] > 0 > rho_v[round(3 * T_v / dt)]


def _van_loan(x: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition and one-step noise covariance of the normalised v/w chain over ``x = dt/T``."""
    A = np.array([[-1.0, 0.0], [1.0, -1.0]])
    B = np.array([[1.0], [0.0]])
    M = np.zeros((4, 4))
    M[:2, :2], M[:2, 2:], M[2:, 2:] = -A, B @ B.T, A.T
    E = expm(M * x)
    Phi = E[2:, 2:].T
    return Phi, Phi @ E[:2, 2:]


@pytest.mark.parametrize(("T", "dt"), [(67.37, 0.001), (10.0, 0.001), (1.0, 0.02), (0.148, 0.05)])
def test_v_and_w_start_stationary_by_the_discrete_lyapunov_equation(T, dt):
    """The seeding's covariance is the discretised chain's stationary one (scipy's solver)."""
    Phi, Q = _van_loan(dt / T)
    P = solve_discrete_lyapunov(Phi, Q)  # P = Phi P Phi^T + Q
    c = np.array([math.sqrt(3.0), 1.0 - math.sqrt(3.0)])  # output row (module docstring)
    sigma = 1.7
    # y_0 and y_1 are linear in the four normals of the first two columns: their variances are
    # the sums of squares of the responses to the unit vectors
    y = []
    for j in range(4):
        xi = np.zeros((2, 3))
        xi[j % 2, j // 2] = 1.0
        y.append(_second_order(sigma, T, dt, xi)[:2])
    y = np.array(y)
    var0, var1 = (y[:, 0] ** 2).sum(), (y[:, 1] ** 2).sum()
    assert c @ P @ c == pytest.approx(1.0, rel=1e-9)  # the spectrum integrates to sigma^2
    assert var0 == pytest.approx(sigma**2 * (c @ P @ c), rel=1e-9)
    assert var1 == pytest.approx(var0, rel=1e-9)  # and it stays there: stationary
    # y_0's response to the first column's two normals is c . L e_i, with L L^T = P
    np.testing.assert_allclose(y[:2, 0] / sigma, c @ np.linalg.cholesky(P), rtol=1e-9)


@pytest.mark.slow
def test_the_variance_at_t0_over_many_seeds_is_sigma_squared():
    """60,000 independent starts (the v of a hovering vehicle, V = 1 m/s: T_v = 67 s)."""
    rng = np.random.default_rng(2024)
    n = 60_000
    T_u, T_v, _ = WindConfig(turbulence="light").time_constants
    XI = rng.standard_normal((n, 2, 2))
    v0 = np.array([_second_order(1.0, T_v, 0.001, xi)[0] for xi in XI])
    u0 = np.array([_first_order(1.0, T_u, 0.001, xi[0])[0] for xi in XI])
    # the sample variance of n unit normals has a std of sqrt(2 / n) = 0.0058
    assert v0.var() == pytest.approx(1.0, abs=0.025)
    assert u0.var() == pytest.approx(1.0, abs=0.025)


def test_level_sets_the_intensity():
    cfg = WindConfig(turbulence="light", reference_speed_mps=200.0, seed=2)
    W = wind_series(cfg, 0.01, 400_000)
    s_u, _, s_w = dryden_intensities("light", 10.0)
    assert W[:, 0].std() == pytest.approx(s_u, rel=0.10)
    assert W[:, 2].std() == pytest.approx(s_w, rel=0.10)


def test_gust_shape():
    g = Gust(t_start=1.0, duration=2.0, amplitude=(3.0, -1.0, 0.5))
    dt = 0.001
    v = gust_series((g,), dt, 4001)
    t = dt * np.arange(4001)
    assert np.allclose(v[2000], [3.0, -1.0, 0.5], atol=1e-12)  # mid-duration, t = 2 s
    assert np.abs(v).max(axis=0) == pytest.approx([3.0, 1.0, 0.5])
    outside = (t < 1.0) | (t > 3.0)
    assert np.all(v[outside] == 0.0)
    assert np.allclose(v[1000], 0.0, atol=1e-12) and np.allclose(v[3000], 0.0, atol=1e-12)
    expected = 0.5 * (1 - np.cos(2 * np.pi * (t[1500] - 1.0) / 2.0)) * 3.0
    assert v[1500, 0] == pytest.approx(expected)
    # gusts add to the mean; gusts given as TOML tables
    cfg = WindConfig(
        mean=(1.0, 0.0, 0.0),
        gusts=({"t_start": 1.0, "duration": 2.0, "amplitude": [3.0, -1.0, 0.5]},),
    )
    assert cfg.gusts == (g,)
    assert np.allclose(wind_series(cfg, dt, 4001), v + np.array([1.0, 0.0, 0.0]))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"turbulence": "stormy"}, r"wind\.turbulence must be one of 'none', 'light'"),
        ({"turbulence": 1}, r"wind\.turbulence"),
        ({"sigma": (1.0, -0.5, 1.0)}, r"wind\.sigma\[1\] must be >= 0"),
        ({"sigma": (1.0, 1.0)}, r"wind\.sigma must have 3 entries"),
        ({"sigma": (1.0, math.nan, 1.0)}, r"wind\.sigma\[1\] must be a finite number"),
        ({"mean": (1.0, math.inf, 0.0)}, r"wind\.mean\[1\] must be a finite number"),
        ({"mean": 3.0}, r"wind\.mean must be 3 finite numbers"),
        ({"altitude_m": 1.0}, r"wind\.altitude_m must be in \[3.048, 304.8\] m"),
        ({"altitude_m": "10"}, r"wind\.altitude_m must be a finite number"),
        ({"reference_speed_mps": 0.0}, r"wind\.reference_speed_mps must be > 0"),
        ({"seed": -1}, r"wind\.seed must be an integer >= 0"),
        ({"seed": 1.5}, r"wind\.seed must be an integer >= 0"),
        (
            {"gusts": ({"t_start": 1.0, "duration": 0.0, "amplitude": (1, 0, 0)},)},
            r"wind\.gusts\[0\]: wind\.gusts\.duration must be > 0",
        ),
        (
            {"gusts": ({"t_start": 1.0, "duration": -1.0, "amplitude": (1, 0, 0)},)},
            r"wind\.gusts\[0\]: wind\.gusts\.duration must be > 0",
        ),
        (
            {"gusts": ({"t_start": -1.0, "duration": 1.0, "amplitude": (1, 0, 0)},)},
            r"wind\.gusts\[0\]: wind\.gusts\.t_start must be >= 0",
        ),
        (
            {"gusts": ({"t_start": 1.0, "duration": 1.0, "amplitude": (1, 0, math.nan)},)},
            r"wind\.gusts\[0\]: wind\.gusts\.amplitude\[2\] must be a finite number",
        ),
        ({"gusts": ({"t_start": 1.0, "duration": 1.0},)}, r"wind\.gusts\[0\]: .*amplitude"),
        (
            {"gusts": ({"t_start": 1.0, "duration": 1.0, "amplitude": (1, 0, 0), "x": 1},)},
            r"wind\.gusts\[0\]: unknown key",
        ),
        ({"gusts": "gust"}, r"wind\.gusts must be a list"),
    ],
)
def test_bad_values_raise_config_error_naming_the_key(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        WindConfig(**kwargs)


def test_bad_run_arguments():
    with pytest.raises(ConfigError, match=r"dt \(physics step\) must be > 0"):
        wind_series(WindConfig(), 0.0, 10)
    with pytest.raises(ConfigError, match=r"n \(number of physics steps\)"):
        wind_series(WindConfig(), 0.001, -1)
    with pytest.raises(ConfigError, match=r"rng must be a numpy\.random\.Generator"):
        wind_series(WindConfig(turbulence="light"), 0.001, 10, rng=3)
