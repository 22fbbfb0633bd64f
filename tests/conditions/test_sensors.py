"""Sensors: noise statistics, bias, exact latency, sample-and-hold, reproducibility, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadmpc.errors import ConfigError
from quadmpc.sim.conditions.sensors import DelayLine, SensorConfig, SensorModel

DT = 0.001


def _truth(n: int) -> np.ndarray:
    """A smooth true trajectory: positions (n, 3) and velocities (n, 3)."""
    t = DT * np.arange(n)
    p = np.column_stack([np.sin(t), np.cos(0.5 * t), 0.1 * t])
    v = np.column_stack([np.cos(t), -0.5 * np.sin(0.5 * t), 0.1 + 0 * t])
    return np.hstack([p, v])


def _run(model: SensorModel, X: np.ndarray) -> np.ndarray:
    return np.array([model.position_velocity(i, *x) for i, x in enumerate(X.tolist())])


def test_ideal_sensor_is_the_truth():
    cfg = SensorConfig()
    assert not cfg.enabled
    X = _truth(500)
    m = SensorModel(cfg, DT, 500)
    assert np.array_equal(_run(m, X), X)
    assert m.attitude(3, 0.5, 0.5, 0.5, 0.5) == (0.5, 0.5, 0.5, 0.5)
    assert m.gyro(3, 0.1, 0.2, 0.3) == (0.1, 0.2, 0.3)
    assert all(m.fresh(i) for i in range(10))


@pytest.mark.slow
def test_noise_std_and_bias():
    n = 100_000
    cfg = SensorConfig(
        position_noise_m=0.01,
        velocity_noise_mps=0.05,
        gyro_noise_radps=0.02,
        gyro_bias_radps=(0.01, -0.02, 0.005),
        seed=5,
    )
    X = _truth(n)
    m = SensorModel(cfg, DT, n)
    E = _run(m, X) - X
    for k in range(3):
        assert E[:, k].std() == pytest.approx(0.01, rel=0.02)
        assert E[:, 3 + k].std() == pytest.approx(0.05, rel=0.02)
        assert abs(E[:, k].mean()) < 4 * 0.01 / math.sqrt(n)
    G = np.array([m.gyro(i, 0.3, -0.1, 0.2) for i in range(n)]) - [0.3, -0.1, 0.2]
    assert G.mean(axis=0) == pytest.approx([0.01, -0.02, 0.005], abs=4 * 0.02 / math.sqrt(n))
    assert G.std(axis=0) == pytest.approx([0.02] * 3, rel=0.02)
    # position noise is white: no correlation between consecutive samples
    assert abs(np.corrcoef(E[:-1, 0], E[1:, 0])[0, 1]) < 0.01


@pytest.mark.slow
def test_attitude_noise_is_a_body_frame_rotation_vector_of_the_stated_std():
    n = 50_000
    m = SensorModel(SensorConfig(attitude_noise_deg=2.0, seed=9), DT, n)
    q_true = Rotation.from_euler("xyz", [0.4, -0.3, 2.0])
    qt = q_true.as_quat(scalar_first=True).tolist()
    Q = np.array([m.attitude(i, *qt) for i in range(n)])
    assert np.allclose(np.linalg.norm(Q, axis=1), 1.0, atol=1e-12)
    err = (q_true.inv() * Rotation.from_quat(Q, scalar_first=True)).as_rotvec()  # body frame
    assert np.degrees(err.std(axis=0)) == pytest.approx([2.0] * 3, rel=0.02)
    assert np.abs(np.degrees(err.mean(axis=0))).max() < 0.05
    rms_angle = np.degrees(np.sqrt((np.linalg.norm(err, axis=1) ** 2).mean()))
    assert rms_angle == pytest.approx(2.0 * math.sqrt(3), rel=0.02)


def test_latency_shifts_by_exactly_the_stated_steps():
    n = 3000
    X = _truth(n)
    for latency in (0.0, 0.001, 0.017):
        L = round(latency / DT)
        m = SensorModel(SensorConfig(latency_s=latency), DT, n)
        assert m.latency == L
        Y = _run(m, X)
        assert np.array_equal(Y[L:], X[: n - L])
        assert np.array_equal(Y[:L], np.repeat(X[:1], L, axis=0))  # the step-0 sample
    # with noise, the delayed signal is the undelayed one shifted (same draws)
    a = _run(SensorModel(SensorConfig(position_noise_m=0.1, seed=3), DT, n), X)
    b = _run(SensorModel(SensorConfig(position_noise_m=0.1, seed=3, latency_s=0.02), DT, n), X)
    assert np.array_equal(b[20:], a[:-20])


def test_sample_and_hold_at_rate_hz():
    n = 1000
    X = _truth(n)
    m = SensorModel(SensorConfig(rate_hz=100.0, latency_s=0.003), DT, n)
    assert (m.hold, m.latency) == (10, 3)
    Y = _run(m, X)
    for i in range(n):
        src = 10 * ((i - 3) // 10) if i >= 3 else 0
        assert np.array_equal(Y[i], X[src]), i
    fresh = [i for i in range(60) if m.fresh(i)]
    assert fresh == [3, 13, 23, 33, 43, 53]
    # held values change only on fresh steps
    changes = [i for i in range(1, n) if not np.array_equal(Y[i], Y[i - 1])]
    assert all(m.fresh(i) for i in changes) and len(changes) == 99


def test_same_seed_same_draws_other_seed_other_draws():
    n = 2000
    X = _truth(n)
    cfg = dict(position_noise_m=0.1, attitude_noise_deg=1.0, gyro_noise_radps=0.1)
    a = _run(SensorModel(SensorConfig(**cfg, seed=1), DT, n), X)
    b = _run(SensorModel(SensorConfig(**cfg, seed=1), DT, n), X)
    c = _run(SensorModel(SensorConfig(**cfg, seed=2), DT, n), X)
    assert a.tobytes() == b.tobytes()
    assert not np.allclose(a, c)
    g = np.random.default_rng(4)
    d = _run(SensorModel(SensorConfig(**cfg), DT, n, rng=g), X)
    e = _run(SensorModel(SensorConfig(**cfg), DT, n, rng=np.random.default_rng(4)), X)
    assert d.tobytes() == e.tobytes()
    # turning another channel on does not change the position draws
    f = _run(SensorModel(SensorConfig(position_noise_m=0.1, seed=1), DT, n), X)
    assert np.array_equal(a[:, :3], f[:, :3])


def test_out_of_order_calls_are_refused():
    m = SensorModel(SensorConfig(), DT, 10)
    m.position_velocity(0, 0, 0, 0, 0, 0, 0)
    with pytest.raises(ConfigError, match="every step in order"):
        m.position_velocity(2, 0, 0, 0, 0, 0, 0)


def test_delay_line():
    d = DelayLine(2, (0.0, 0.0))
    out = [d((float(k), 0.0)) for k in range(1, 6)]
    assert out == [(0.0, 0.0), (0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]
    d0 = DelayLine(0, None)
    assert d0(7) == 7


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"position_noise_m": -0.1}, r"sensors\.position_noise_m must be >= 0 \[m\]"),
        ({"velocity_noise_mps": math.nan}, r"sensors\.velocity_noise_mps must be a finite"),
        ({"attitude_noise_deg": "1"}, r"sensors\.attitude_noise_deg must be a finite"),
        ({"gyro_noise_radps": -1}, r"sensors\.gyro_noise_radps must be >= 0"),
        ({"gyro_bias_radps": (0.0, 0.0)}, r"sensors\.gyro_bias_radps must have 3 entries"),
        ({"gyro_bias_radps": (0, math.inf, 0)}, r"sensors\.gyro_bias_radps\[1\] must be a"),
        ({"latency_s": -0.01}, r"sensors\.latency_s must be >= 0"),
        ({"rate_hz": 0.0}, r"sensors\.rate_hz must be > 0"),
        ({"seed": -2}, r"sensors\.seed must be an integer >= 0"),
    ],
)
def test_bad_values_raise_config_error_naming_the_key(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        SensorConfig(**kwargs)


def test_rates_must_be_whole_numbers_of_physics_steps():
    assert SensorConfig(latency_s=0.02).latency_steps(0.001) == 20
    assert SensorConfig(rate_hz=250.0).hold_steps(0.001) == 4
    assert SensorConfig(rate_hz=100.0).sample_period(0.001) == pytest.approx(0.01)
    with pytest.raises(ConfigError, match=r"sensors\.latency_s = 0.0015 s must be a whole number"):
        SensorConfig(latency_s=0.0015).latency_steps(0.001)
    with pytest.raises(ConfigError, match=r"sensors\.rate_hz = 300 Hz must divide the physics"):
        SensorConfig(rate_hz=300.0).hold_steps(0.001)
    with pytest.raises(ConfigError, match=r"sensors\.rate_hz = 2000 Hz must divide"):
        SensorConfig(rate_hz=2000.0).hold_steps(0.001)
    with pytest.raises(ConfigError, match=r"sensors\.latency_s"):
        SensorModel(SensorConfig(latency_s=0.0005), 0.001, 10)
