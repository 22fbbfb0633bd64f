"""Closed loop on the exact double integrator (eq. 1, thrust held for 50 ms): the paper's claims."""

import math

import numpy as np
import pytest

from quadmpc.mpc.constraints import thrust_pyramid
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.double_integrator import simulate


def _in_set(run, cfg, tol=1e-7):
    Lambda, lam = thrust_pyramid(cfg.phi_max, cfg.f_min, cfg.f_max, cfg.facets)
    return np.all(run.thrust @ Lambda.T <= lam + tol)


def _true_limits(run, cfg, tol=1e-7):
    f = np.linalg.norm(run.thrust, axis=1)
    tilt = np.arccos(np.clip(run.thrust[:, 2] / f, -1, 1))
    return (
        np.all(tilt <= cfg.phi_max + tol)
        and np.all(f >= cfg.f_min - tol)
        and np.all(f <= cfg.f_max + tol)
    )


@pytest.fixture(scope="module")
def runs():
    out = {}
    for sc in [*scenarios.sweep("sweep-N"), *scenarios.sweep("sweep-M")[:2]]:
        out[(sc.mpc.N, sc.mpc.M)] = (sc, simulate(sc))
    for name in ("spiral", "spiral-printed", "abrupt"):
        sc = scenarios.get(name)
        out[name] = (sc, simulate(sc))
    sc = scenarios.spiral()
    out["spiral-preview"] = (sc, simulate(sc, preview=True))
    return out


def test_commanded_thrust_never_leaves_the_set(runs):
    for key, (sc, run) in runs.items():
        assert run.ok.all(), key
        assert _in_set(run, sc.mpc), key
        assert _true_limits(run, sc.mpc), key


def test_pulse_N70_does_not_overshoot_but_N20_does(runs):
    x70 = runs[(70, 10)][1].position[:, 0]
    x20 = runs[(20, 10)][1].position[:, 0]
    assert x70.max() <= 1.0 + 1e-3
    assert x20.max() > 1.05


def test_pulse_N70_and_N80_are_nearly_the_same(runs):
    a = runs[(70, 10)][1].position
    b = runs[(80, 10)][1].position
    assert np.abs(a - b).max() < 0.05


def test_pulse_M10_rises_faster_than_M3_and_M5(runs):
    def rise(run):  # time to 90 % of the 1 m step that starts at 1 s
        return run.t[np.argmax(run.position[:, 0] >= 0.9)]

    t10, t3, t5 = (rise(runs[(70, m)][1]) for m in (10, 3, 5))
    assert t10 < t3 and t10 < t5


def test_pulse_settles_to_the_command(runs):
    run = runs[(70, 10)][1]
    at = (run.t > 9.0) & (run.t < 11.0)
    assert np.abs(run.position[at] - run.r_d[at]).max() < 0.01
    assert np.abs(run.position[-1] - run.r_d[-1]).max() < 0.01


def test_disturbance_is_rejected_without_offset(runs):
    sc, run = runs["abrupt"]
    e = np.linalg.norm(run.position - run.r_d, axis=1)
    before_40 = (run.t >= 37.0) & (run.t < 40.0)
    assert e[before_40].max() < 0.01
    # the controller lowers f_z by the 4 N it no longer has to produce (paper Sec. 4)
    hold = (run.t >= 38.0) & (run.t < 40.0)
    np.testing.assert_allclose(run.thrust[hold, 2], sc.mpc.mass * sc.mpc.g - 4.0, atol=0.01)
    assert np.linalg.norm(run.position[-1] - run.r_d[-1]) < 0.01


def test_abrupt_40s_saturates_tilt_and_lower_thrust(runs):
    sc, run = runs["abrupt"]
    after = run.t >= 40.0
    f = np.linalg.norm(run.thrust[after], axis=1)
    tilt = np.arccos(run.thrust[after, 2] / f)
    assert math.degrees(tilt.max()) == pytest.approx(12.0, abs=0.05)
    assert run.thrust[after, 2].min() == pytest.approx(sc.mpc.f_min, abs=1e-6)


def test_preview_tracks_the_spiral_far_closer_than_paper_mode(runs):
    def rms_after(run, t0=20.0):
        sel = run.t >= t0
        return float(np.sqrt(np.mean(np.sum((run.position[sel] - run.r_d[sel]) ** 2, axis=1))))

    paper = rms_after(runs["spiral"][1])
    preview = rms_after(runs["spiral-preview"][1])
    assert preview < 0.02
    assert preview < paper / 10
