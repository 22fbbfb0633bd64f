"""Rotor drag: plain-float paths against the numpy reference, and the model's invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadmpc.errors import ConfigError
from quadmpc.sim.conditions.aero import (
    DEFAULT_DRAG,
    AeroConfig,
    drag_force_matrix,
    drag_force_numpy,
    drag_force_quat,
)

RNG = np.random.default_rng(20180220)
K = (0.3, 0.5, 0.9)


def _random_cases(n: int):
    qs = Rotation.random(n, random_state=1).as_quat(scalar_first=True)
    return qs, RNG.normal(scale=5.0, size=(n, 3)), RNG.normal(scale=3.0, size=(n, 3))


def test_plain_float_paths_agree_with_numpy():
    qs, vs, ws = _random_cases(200)
    f_bound = AeroConfig(drag=K).force_function()
    for q, v, w in zip(qs, vs, ws, strict=True):
        R = Rotation.from_quat(q, scalar_first=True).as_matrix()
        ref = drag_force_numpy(K, R, v, w)
        u = (v - w).tolist()
        got_q = drag_force_quat(*K, *q.tolist(), *u)
        got_m = drag_force_matrix(*K, *R.ravel().tolist(), *u)
        got_b = f_bound(*q.tolist(), *u)
        assert all(type(x) is float for x in got_q + got_m + got_b)
        for got in (got_q, got_m, got_b):
            assert np.allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_identity_attitude_gives_minus_k_v():
    f = drag_force_quat(*K, 1.0, 0.0, 0.0, 0.0, 2.0, -3.0, 0.5)
    assert f == pytest.approx((-K[0] * 2.0, K[1] * 3.0, -K[2] * 0.5))
    # no relative air velocity: no drag (the vehicle moves with the wind)
    assert drag_force_quat(*K, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) == (0.0, 0.0, 0.0)


def test_drag_opposes_the_air_relative_velocity():
    qs, vs, ws = _random_cases(500)
    for q, v, w in zip(qs, vs, ws, strict=True):
        u = v - w
        f = np.array(drag_force_quat(*K, *q, *u))
        power = f @ u  # = -u^T R K R^T u
        assert power < 0.0
        assert -power <= max(K) * (u @ u) * (1 + 1e-12)
        assert -power >= min(K) * (u @ u) * (1 - 1e-12)


def test_rotation_invariance():
    # rotating the vehicle and the velocity together rotates the force
    qs, vs, _ = _random_cases(100)
    for q, v, g in zip(qs, vs, Rotation.random(100, random_state=2), strict=True):
        R = Rotation.from_quat(q, scalar_first=True)
        f = np.array(drag_force_quat(*K, *q, *v))
        q2 = (g * R).as_quat(scalar_first=True)
        f2 = np.array(drag_force_quat(*K, *q2, *g.apply(v)))
        assert np.allclose(f2, g.apply(f), atol=1e-12)


def test_isotropic_drag_ignores_attitude():
    q = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_quat(scalar_first=True)
    assert drag_force_quat(0.4, 0.4, 0.4, *q, 1.0, 2.0, 3.0) == pytest.approx((-0.4, -0.8, -1.2))


def test_default_drag_is_rotorpy_hummingbird_at_hover_scaled_to_1_kg():
    m, k_eta, k_d, k_z = 0.5, 5.57e-6, 1.19e-4, 2.32e-4  # rotorpy/vehicles/hummingbird_params.py
    omega = math.sqrt(m * 9.81 / (4 * k_eta))
    assert omega == pytest.approx(469.2, abs=0.1)
    expected = (4 * k_d * omega / m, 4 * k_d * omega / m, 4 * k_z * omega / m)
    assert DEFAULT_DRAG == pytest.approx(expected, abs=5e-4)
    assert DEFAULT_DRAG == (0.447, 0.447, 0.871)


def test_config_defaults_off_and_validation():
    assert not AeroConfig().enabled
    assert AeroConfig(drag=DEFAULT_DRAG).enabled
    assert AeroConfig(drag=[1, 2, 3]).drag == (1.0, 2.0, 3.0)
    with pytest.raises(ConfigError, match=r"aero\.drag\[2\] must be >= 0"):
        AeroConfig(drag=(0.1, 0.1, -0.1))
    with pytest.raises(ConfigError, match=r"aero\.drag\[0\] must be a finite number"):
        AeroConfig(drag=(math.nan, 0.1, 0.1))
    with pytest.raises(ConfigError, match=r"aero\.drag must have 3 entries"):
        AeroConfig(drag=(0.1, 0.1))
    with pytest.raises(ConfigError, match=r"aero\.drag must be 3 finite numbers"):
        AeroConfig(drag=0.4)
