"""PX4's position controller baseline (sim/baselines/px4.py): PX4's equations and invariants.

Expected values are derived by hand from PX4's rules (ControlMath::limitTilt, the vertical-priority
thrust limiting of PositionControl::_velocityControl, its anti-windup), never read back from a run.
"""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quadmpc.errors import ConfigError
from quadmpc.mpc.config import MPCConfig
from quadmpc.sim.baselines.px4 import (
    DT_MAX,
    DT_MIN,
    THR_MIN_FLOOR,
    PX4Config,
    PX4PositionControl,
    acceleration_control,
    constrain_xy,
    horizontal_anti_windup,
    limit_tilt,
    position_control,
    px4_dt,
    saturate_thrust,
    vertical_anti_windup,
)
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.double_integrator import propagate
from quadmpc.sim.run.scenarios import PULSE_MPC, Scenario, Steps

# make test, not make test-fast: closed-loop runs of whole scenarios
pytestmark = pytest.mark.slow

UP = np.array([0.0, 0.0, 1.0])
D10 = math.radians(10.0)


def _tilt(f: np.ndarray) -> np.ndarray:
    f = np.atleast_2d(f)
    return np.arctan2(np.hypot(f[:, 0], f[:, 1]), f[:, 2])


def _run(sc: Scenario, gains: PX4Config | None = None, dt: float | None = None):
    """Close PX4's loop on eq. (1) (thrust held for dt, exact propagation), like simulate()."""
    cfg = sc.mpc
    ctl = PX4PositionControl(cfg, gains, dt)
    h = ctl.dt
    K = round(sc.duration / h)
    t = h * np.arange(K)
    r = sc.reference(t)
    x = np.zeros(6)
    x[0::2] = sc.r0
    xs, f, vint = np.empty((K, 6)), np.empty((K, 3)), np.empty((K, 3))
    for k in range(K):
        xs[k] = x
        res = ctl.step(x, r[k])
        assert res.ok
        f[k], vint[k] = res.thrust, ctl.vel_int
        a = (res.thrust + np.asarray(sc.disturbance(t[k]))) / cfg.mass
        a[2] -= cfg.g
        x = propagate(x, a, h)
    return t, xs[:, 0::2], r, f, vint


# ---------------------------------------------------------------------------- limitTilt
def test_limit_tilt_clamps_to_the_cone_and_keeps_the_azimuth():
    az = math.radians(40.0)
    body = np.array(
        [math.sin(math.radians(30)) * math.cos(az), math.sin(math.radians(30)) * math.sin(az), 0.0]
    )
    body[2] = math.cos(math.radians(30))
    out = limit_tilt(body, UP, D10)
    # the unit vector at 10 deg from up in the same vertical plane as the input
    expected = np.array([math.sin(D10) * math.cos(az), math.sin(D10) * math.sin(az), math.cos(D10)])
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_limit_tilt_leaves_a_vector_inside_the_cone_alone():
    body = np.array([math.sin(0.1), 0.0, math.cos(0.1)])
    np.testing.assert_allclose(limit_tilt(body, UP, D10), body, atol=1e-12)


def test_limit_tilt_of_antiparallel_and_parallel_vectors():
    # straight down: no rejection direction, PX4 takes +x
    np.testing.assert_allclose(
        limit_tilt(-UP, UP, D10), [math.sin(D10), 0.0, math.cos(D10)], atol=1e-12
    )
    np.testing.assert_allclose(limit_tilt(UP, UP, D10), UP, atol=1e-12)


def test_constrain_xy_gives_priority_to_the_first_vector():
    # |v0| = 5 > 3: v0 scaled to 3, v1 ignored
    np.testing.assert_allclose(constrain_xy([3.0, 4.0], [1.0, 0.0], 3.0), [1.8, 2.4])
    # v0 = (1, 0), v1 along +y: the sum is put on the circle, (1, sqrt(3)) for max 2
    np.testing.assert_allclose(constrain_xy([1.0, 0.0], [0.0, 5.0], 2.0), [1.0, math.sqrt(3.0)])
    np.testing.assert_allclose(constrain_xy([1.0, 0.0], [0.5, 0.0], 2.0), [1.5, 0.0])


def test_position_control_limits_the_velocity_set_point():
    g = PX4Config()
    v = position_control([100.0, 0.0, 0.0], [0.0, 0.0, 0.0], g)
    np.testing.assert_allclose(v, [g.xy_vel_max, 0.0, 0.0])
    v = position_control([0.0, 0.0, 100.0], [0.0, 0.0, 0.0], g)
    assert v[2] == g.z_vel_max_up
    v = position_control([0.0, 0.0, -100.0], [0.0, 0.0, 0.0], g)
    assert v[2] == -g.z_vel_max_dn
    v = position_control([0.5, -0.2, 0.1], [0.0, 0.0, 0.0], g)
    np.testing.assert_allclose(v, [0.5 * g.xy_p, -0.2 * g.xy_p, 0.1 * g.z_p])


# ----------------------------------------------------------------- acceleration -> thrust
def test_acceleration_control_maps_acceleration_to_newtons_through_the_hover_thrust():
    m, g, f_max = 1.0, 9.81, 10.0
    hover = m * g / f_max
    a = np.array([0.5, -0.3, 0.0])
    thr = acceleration_control(a, hover, 0.2, D10, g)
    # a_z = 0 (decoupled tilt): f = m (a_x, a_y, g) exactly
    np.testing.assert_allclose(thr * f_max, [0.5, -0.3, g], atol=1e-12)
    thr = acceleration_control(np.array([0.0, 0.0, 1.0]), hover, 0.2, D10, g)
    np.testing.assert_allclose(thr * f_max, [0.0, 0.0, m * (g + 1.0)], atol=1e-12)


def test_acceleration_control_tilt_limit_and_minimum_thrust():
    hover, thr_min = 0.981, 0.2
    thr = acceleration_control(np.array([50.0, 0.0, 0.0]), hover, thr_min, D10, 9.81)
    assert _tilt(thr)[0] == pytest.approx(D10, abs=1e-12)
    assert thr[2] == pytest.approx(hover, abs=1e-12)  # vertical thrust kept, projected
    thr = acceleration_control(np.array([0.0, 0.0, -30.0]), hover, thr_min, D10, 9.81)
    np.testing.assert_allclose(thr, [0.0, 0.0, thr_min])


def test_velocity_pid_uses_px4s_low_passed_velocity_derivative():
    """a_sp = K_p e + int - K_d vdot, vdot = BlockLowPass(BlockDerivative(v)) (MPC_VELD_LP)."""
    cfg, gains = MPCConfig(), PX4Config()
    ctl = PX4PositionControl(cfg, gains)
    r = np.array([0.0, 0.0, 10.0])
    first = ctl.step(np.array([0.0, 0.0, 0.0, 0.0, 10.0, 0.0]), r)
    np.testing.assert_allclose(first.thrust, [0.0, 0.0, cfg.mass * cfg.g], atol=1e-12)
    res = ctl.step(np.array([0.0, 0.1, 0.0, 0.0, 10.0, 0.0]), r)
    b = 2.0 * math.pi * gains.veld_lp * cfg.ts
    vdot = b / (1.0 + b) * (0.1 / cfg.ts)  # first derivative sample through the low-pass
    a_x = gains.xy_vel_p * (0.0 - 0.1) - gains.xy_vel_d * vdot  # integrator still 0
    # unsaturated and a_z = 0: f_x = m a_x exactly (decoupled tilt)
    assert res.thrust[0] == pytest.approx(cfg.mass * a_x, abs=1e-12)


# ------------------------------------------------- thrust limiting: vertical priority, margin
def test_saturation_keeps_the_vertical_thrust_first():
    out = saturate_thrust(np.array([0.9 * 0.6, 0.9 * 0.8, 0.5]), 1.0, 0.3)
    assert out[2] == 0.5  # vertical untouched
    xy = math.sqrt(1.0 - 0.25)  # the horizontal part gets what is left of |f| = 1
    np.testing.assert_allclose(out[:2], [xy * 0.6, xy * 0.8], atol=1e-12)
    assert np.linalg.norm(out) == pytest.approx(1.0)


def test_saturation_keeps_the_horizontal_margin():
    # both saturate: vertical is cut to sqrt(1 - margin^2), horizontal keeps exactly the margin
    out = saturate_thrust(np.array([0.8, 0.0, 1.5]), 1.0, 0.3)
    np.testing.assert_allclose(out, [0.3, 0.0, math.sqrt(1.0 - 0.09)], atol=1e-12)
    # no margin: vertical takes everything, horizontal is starved
    np.testing.assert_allclose(saturate_thrust(np.array([0.8, 0.0, 1.5]), 1.0, 0.0), UP)
    # a horizontal demand below the margin is kept whole
    out = saturate_thrust(np.array([0.1, 0.0, 1.5]), 1.0, 0.3)
    np.testing.assert_allclose(out, [0.1, 0.0, math.sqrt(1.0 - 0.01)], atol=1e-12)
    # nothing saturated: unchanged
    np.testing.assert_array_equal(
        saturate_thrust(np.array([0.1, 0.2, 0.5]), 1.0, 0.3), [0.1, 0.2, 0.5]
    )


def test_margin_is_capped_so_that_saturation_stays_in_the_tilt_cone():
    cfg = MPCConfig()  # phi_max 10 deg
    ctl = PX4PositionControl(cfg)
    assert ctl.margin == pytest.approx(math.sin(cfg.phi_max))
    # a large demand at the tilt limit: the vertical cut would tilt it to asin(margin)
    demand = 3.0 * np.array([math.sin(D10), 0.0, math.cos(D10)])
    assert _tilt(saturate_thrust(demand, 1.0, 0.3))[0] == pytest.approx(math.asin(0.3))
    assert _tilt(saturate_thrust(demand, 1.0, ctl.margin))[0] <= D10 + 1e-12
    assert PX4PositionControl(cfg, PX4Config(thr_xy_marg=0.05)).margin == 0.05


# ----------------------------------------------------------------------------- anti-windup
def test_vertical_anti_windup_freezes_the_integrator_only_into_the_limit():
    assert vertical_anti_windup(-0.5, 0.2, 0.2, 1.0) == 0.0  # at minimum, asking for less
    assert vertical_anti_windup(0.5, 1.2, 0.2, 1.0) == 0.0  # above maximum, asking for more
    assert vertical_anti_windup(0.5, 0.2, 0.2, 1.0) == 0.5  # at minimum, asking for more
    assert vertical_anti_windup(-0.5, 1.2, 0.2, 1.0) == -0.5
    assert vertical_anti_windup(0.3, 0.6, 0.2, 1.0) == 0.3


def test_horizontal_anti_windup_only_while_saturated():
    e = np.array([2.0, -1.0])
    np.testing.assert_array_equal(horizontal_anti_windup(e, [1.0, 0.0], [1.0, 0.0], 1.8), e)
    out = horizontal_anti_windup(e, [5.0, 0.0], [1.5, 0.0], 1.8)
    np.testing.assert_allclose(out, [2.0 - (2.0 / 1.8) * 3.5, -1.0])


def test_saturated_integrator_converges_with_anti_windup_and_grows_without():
    """A constant velocity error against a saturated output (a_produced fixed).

    PX4's rule gives int' = K_i (e - 2/K_p (K_p e + int - a_pr)), whose fixed point is
    int* = a_pr - K_p e / 2; without anti-windup int grows as K_i e t.
    """
    kp, ki, dt, e, a_pr = 1.8, 0.4, 0.05, 3.0, 1.7
    vint, vint_off = 0.0, 0.0
    for _ in range(2000):  # 100 s
        a_sp = kp * e + vint
        ee = horizontal_anti_windup([e, 0.0], [a_sp, 0.0], [a_pr, 0.0], kp)[0]
        vint += ki * ee * dt
        vint_off += ki * e * dt
    assert vint == pytest.approx(a_pr - kp * e / 2.0, abs=1e-6)
    assert vint_off == pytest.approx(ki * e * 100.0)


def test_anti_windup_prevents_the_far_step_overshoot():
    """A 10 m step in x with phi_max = 10 deg: the tilt saturates for seconds."""
    sc = Scenario(
        name="far-step",
        duration=40.0,
        r0=(0.0, 0.0, 10.0),
        reference=Steps(((0.0, (0.0, 0.0, 10.0)), (1.0, (10.0, 0.0, 10.0)))),
        mpc=PULSE_MPC,
    )
    _, p, _, _, vint = _run(sc)
    _, p_off, _, _, vint_off = _run(sc, PX4Config(anti_windup=False))
    assert p[:, 0].max() - 10.0 < 0.05
    assert p_off[:, 0].max() - 10.0 > 1.0
    assert np.abs(vint[:, 0]).max() < np.abs(vint_off[:, 0]).max()


# ------------------------------------------------------------------------------ closed loop
@pytest.mark.parametrize("name", ["pulse", "spiral", "abrupt"])
def test_closed_loop_thrust_stays_in_px4s_limits(name):
    sc = scenarios.get(name)
    cfg = sc.mpc
    _, _, _, f, _ = _run(sc)
    assert _tilt(f).max() <= cfg.phi_max + 1e-9
    n = np.linalg.norm(f, axis=1)
    assert n.min() >= cfg.f_min - 1e-9
    assert n.max() <= cfg.f_max + 1e-9


def test_abrupt_reaches_the_tilt_limit_and_the_minimum_thrust():
    sc = scenarios.abrupt()
    _, _, _, f, _ = _run(sc)
    assert _tilt(f).max() == pytest.approx(sc.mpc.phi_max, abs=1e-9)
    assert np.linalg.norm(f, axis=1).min() == pytest.approx(sc.mpc.f_min, abs=1e-9)


@pytest.mark.parametrize("dt", [None, 0.01])
def test_pulse_settles_within_1cm_8s_after_each_edge(dt):
    t, p, r, f, _ = _run(scenarios.pulse(), dt=dt)
    for t0, t1 in ((9.0, 11.0), (19.0, 20.0)):
        m = (t >= t0) & (t < t1)
        assert np.abs(p[m] - r[m]).max() < 0.01
    assert _tilt(f).max() <= D10 + 1e-9


# -------------------------------------------------------------------------------- interface
def test_step_result_matches_the_mpc_interface():
    cfg = MPCConfig()
    ctl = PX4PositionControl(cfg)
    x = np.array([0.0, 0.1, 0.0, 0.0, 10.0, 0.0])
    res = ctl.step(x, np.array([1.0, 0.0, 10.0]))
    assert res.ok and res.status == "solved" and res.iterations == 0 and res.solve_time >= 0.0
    assert res.thrust.shape == res.u.shape == (3,)
    np.testing.assert_allclose(res.u, res.thrust / cfg.mass - [0.0, 0.0, cfg.g])
    np.testing.assert_allclose(ctl.thrust(res.u), res.thrust)
    np.testing.assert_array_equal(res.y_pred, np.tile([1.0, 0.0, 10.0], (cfg.N, 1)))
    assert ctl.config is cfg and ctl.dt == cfg.ts
    # a preview window: its first row is the command
    window = np.tile([1.0, 0.0, 10.0], (cfg.N, 1))
    ctl.reset()
    np.testing.assert_allclose(ctl.step(x, window).thrust, res.thrust)


def test_reset_forgets_the_integrator_and_the_derivative():
    ctl = PX4PositionControl()
    x = np.array([0.0, 0.0, 0.0, 0.0, 10.0, 0.0])
    r = np.array([1.0, 0.0, 10.0])
    first = ctl.step(x, r).thrust
    for _ in range(5):
        ctl.step(x + 0.1, r)
    assert np.any(ctl.vel_int != 0.0)
    ctl.reset()
    np.testing.assert_array_equal(ctl.vel_int, 0.0)
    np.testing.assert_array_equal(ctl.step(x, r).thrust, first)


def test_bad_input_shapes_raise_and_non_finite_input_falls_back():
    ctl = PX4PositionControl()
    with pytest.raises(ValueError, match="x must have shape"):
        ctl.step(np.zeros(4), np.zeros(3))
    with pytest.raises(ValueError, match="r_d must have shape"):
        ctl.step(np.zeros(6), np.zeros((5, 3)))
    res = ctl.step(np.full(6, np.nan), np.zeros(3))
    assert not res.ok and res.status == "non_finite_input"
    np.testing.assert_allclose(res.u, 0.0)  # hover, u(-1) = 0 as in MPC


# ---------------------------------------------------------------------------- validation
def test_defaults_are_px4s():
    g = PX4Config()
    assert (g.xy_p, g.z_p, g.xy_vel_p, g.xy_vel_i, g.xy_vel_d) == (0.95, 1.0, 1.8, 0.4, 0.2)
    assert (g.z_vel_p, g.z_vel_i, g.z_vel_d) == (4.0, 2.0, 0.0)
    assert (g.xy_vel_max, g.z_vel_max_up, g.z_vel_max_dn, g.thr_xy_marg) == (12.0, 3.0, 1.5, 0.3)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("xy_p", 2.5, r"xy_p \(MPC_XY_P\) must be in \[0, 2\]"),
        ("z_p", 0.0, r"z_p \(MPC_Z_P\) must be in \[0.1, 1.5\]"),
        ("xy_vel_p", 1.0, r"MPC_XY_VEL_P_ACC\) must be in \[1.2, 5\]"),
        ("xy_vel_i", -0.1, r"MPC_XY_VEL_I_ACC\) must be in \[0, 60\]"),
        ("xy_vel_d", 3.0, r"MPC_XY_VEL_D_ACC"),
        ("z_vel_p", 20.0, r"MPC_Z_VEL_P_ACC"),
        ("z_vel_i", 0.1, r"MPC_Z_VEL_I_ACC"),
        ("z_vel_d", -1.0, r"MPC_Z_VEL_D_ACC"),
        ("xy_vel_max", 0.0, r"xy_vel_max \(MPC_XY_VEL_MAX\) must be in \(0, 20\]"),
        ("z_vel_max_up", 9.0, r"MPC_Z_VEL_MAX_UP"),
        ("z_vel_max_dn", 0.1, r"MPC_Z_VEL_MAX_DN"),
        ("thr_xy_marg", 0.6, r"thr_xy_marg \(MPC_THR_XY_MARG\) must be in \[0, 0.5\]"),
        ("veld_lp", 0.0, r"MPC_VELD_LP"),
        ("xy_p", float("nan"), r"xy_p \(MPC_XY_P\) must be a finite number"),
        ("z_p", "1", r"z_p \(MPC_Z_P\) must be a finite number"),
        ("anti_windup", 1, r"anti_windup must be true or false"),
    ],
)
def test_bad_gains_raise_config_error_naming_the_parameter(field, value, match):
    with pytest.raises(ConfigError, match=match):
        replace(PX4Config(), **{field: value})


@pytest.mark.parametrize("dt", [0.0, -0.01, float("inf")])
def test_bad_dt_raises(dt):
    with pytest.raises(ConfigError, match="dt must be"):
        PX4PositionControl(dt=dt)


# --------------------------------------------------------------- in the MuJoCo cascade
@pytest.mark.slow
@pytest.mark.parametrize("mode", ["ideal", "full"])
@pytest.mark.parametrize("name", ["pulse", "spiral", "abrupt"])
def test_px4_in_the_cascade_holds_the_true_limits(name, mode):
    """The baseline flies the paper's scenarios in MuJoCo with the MPC's limits (Problem 1)."""
    from quadmpc.sim.run.cascade import RunSettings, run
    from quadmpc.sim.run.metrics import compute

    res = run(scenarios.get(name), RunSettings(mode=mode, controller="px4"))
    m = compute(res)
    assert res.status == "ok" and m["controller"] == "px4"
    assert m["violations_cmd"]["count"] == 0
    assert m["max_tilt_cmd_deg"] <= m["phi_max_deg"] + 1e-6
    assert m["f_min_N"] - 1e-6 <= m["min_f_cmd_N"] and m["max_f_cmd_N"] <= m["f_max_N"] + 1e-6
    if name == "pulse":
        t = res.t_phys
        err = np.linalg.norm(res.pos - res.scenario.reference(t), axis=1)
        assert err[(t >= 9.0) & (t < 11.0)].max() < 0.01  # settled within 1 cm before the edge


def test_controller_is_a_run_setting_in_toml_and_cli(tmp_path):
    import json

    from quadmpc.sim.cli import main

    toml = tmp_path / "b.toml"
    toml.write_text("base = 'pulse'\nduration = 2.0\n[run]\ncontroller = 'px4'\n")
    assert main(["run", "--config", str(toml), "--out", str(tmp_path / "o")]) == 0
    folder = tmp_path / "o" / "b-full-px4"
    assert json.loads((folder / "metrics.json").read_text())["controller"] == "px4"
    assert 'controller = "px4"' in (folder / "config.toml").read_text()
    # config.toml reruns the same controller
    again = tmp_path / "again.toml"
    again.write_text((folder / "config.toml").read_text())
    assert main(["run", "--config", str(again), "--out", str(tmp_path / "p")]) == 0
    assert (tmp_path / "p" / "b-full-px4").is_dir()
    toml.write_text("base = 'pulse'\n[run]\ncontroller = 'pid'\n")
    assert main(["run", "--config", str(toml), "--out", str(tmp_path / "o")]) == 2


# ------------------------------------------- trajectory set-point: velocity and acceleration
def test_velocity_feed_forward_is_added_to_the_p_term_which_keeps_priority():
    """_positionControl: v_sp = v_ff + K_p e, horizontally constrainXY(K_p e, v_ff, max)."""
    g = PX4Config()
    v = position_control([0.5, -0.2, 0.1], [0.0, 0.0, 0.0], g, vel_ff=[0.3, 0.4, -0.2])
    np.testing.assert_allclose(v, [0.5 * g.xy_p + 0.3, -0.2 * g.xy_p + 0.4, 0.1 * g.z_p - 0.2])
    # a feed-forward beyond MPC_XY_VEL_MAX: the P term is kept whole, the feed-forward fills
    # the rest of the circle: P = (3, 0) with max 12 leaves sqrt(144 - 9) along y
    v = position_control([3.0 / g.xy_p, 0.0, 0.0], [0.0, 0.0, 0.0], g, vel_ff=[0.0, 50.0, 0.0])
    np.testing.assert_allclose(v[:2], [3.0, math.sqrt(g.xy_vel_max**2 - 9.0)])
    # the vertical sum is clamped to [-MPC_Z_VEL_MAX_DN, MPC_Z_VEL_MAX_UP]
    assert position_control(np.zeros(3), np.zeros(3), g, [0, 0, 10.0])[2] == g.z_vel_max_up
    assert position_control(np.zeros(3), np.zeros(3), g, [0, 0, -10.0])[2] == -g.z_vel_max_dn


def test_acceleration_feed_forward_is_added_to_the_pid_output():
    """At the set-point, at rest, first call (integrator and derivative 0): a_sp = a_ff, and
    with the decoupled tilt f_z = m (g + a_z), f_xy = f_z a_xy / g."""
    cfg = MPCConfig()
    a = np.array([0.3, -0.2, -0.5])  # |f| = 9.32 N: inside f_max = 10 N
    ctl = PX4PositionControl(cfg)
    res = ctl.step(np.array([1.0, 0.0, 2.0, 0.0, 3.0, 0.0]), [1.0, 2.0, 3.0], acceleration=a)
    f_z = cfg.mass * (cfg.g + a[2])
    np.testing.assert_allclose(res.thrust, [f_z * a[0] / cfg.g, f_z * a[1] / cfg.g, f_z])
    # the velocity feed-forward alone: a_sp = K_p,vel (v_ff - v)
    ctl.reset()
    res = ctl.step(np.zeros(6), np.zeros(3), velocity=[0.1, 0.0, 0.0])
    assert res.thrust[0] == pytest.approx(cfg.mass * PX4Config().xy_vel_p * 0.1)


def test_zero_feed_forward_is_no_feed_forward():
    """PX4's NaN (not set) and a zero set-point derivative give the same commands."""
    sc = scenarios.abrupt()
    a, b = PX4PositionControl(sc.mpc), PX4PositionControl(sc.mpc)
    x = np.array([0.3, -0.1, 0.2, 0.05, 2.5, 0.2])
    for r in ([2.0, 0.0, 3.0], [2.0, 2.0, 3.0], [0.0, 0.0, 0.0]):
        ra = a.step(x, r)
        rb = b.step(x, r, velocity=np.zeros(3), acceleration=np.zeros(3))
        np.testing.assert_array_equal(ra.thrust, rb.thrust)
        np.testing.assert_array_equal(a.vel_int, b.vel_int)


def _track(sc: Scenario, feedforward: bool, h: float) -> np.ndarray:
    """PX4 on eq. (1) at period h, its set-point the reference (and its derivatives) at t_k:
    the position errors [m] after the settle time."""
    cfg = sc.mpc
    ctl = PX4PositionControl(cfg, dt=h)
    K = round(sc.duration / h)
    t = h * np.arange(K)
    sp = sc.reference.setpoint(t)
    x = np.zeros(6)
    x[0::2] = sc.r0
    pos = np.empty((K, 3))
    for k in range(K):
        pos[k] = x[0::2]
        ff = {"velocity": sp.velocity[k], "acceleration": sp.acceleration[k]}
        res = ctl.step(x, sp.position[k], **(ff if feedforward else {}))
        a = res.thrust / cfg.mass
        a[2] -= cfg.g
        x = propagate(x, a, h)
    return np.linalg.norm(pos - sp.position, axis=1)[t >= sc.settle_time]


def test_feed_forward_removes_the_lag_on_the_spiral():
    """Without the set-point's velocity PX4's P loop lags the helix: K_p/(s + K_p) leaves
    R w / sqrt(w^2 + K_p^2) across and c / K_p,z along z (first-order estimate); with it the
    error is what the D term on the measured acceleration leaves (6 mm measured)."""
    sc = scenarios.spiral()
    g, hx = PX4Config(), sc.reference
    lag = math.hypot(
        hx.radius * hx.omega / math.hypot(hx.omega, g.xy_p), hx.climb / g.z_p
    )  # 0.51 m
    for h in (0.05, 0.02):
        free = _track(sc, False, h)
        ff = _track(sc, True, h)
        assert np.sqrt(np.mean(free**2)) == pytest.approx(lag, rel=0.1)
        assert ff.max() < 0.01 and np.sqrt(np.mean(ff**2)) < np.sqrt(np.mean(free**2)) / 40


# ----------------------------------------------------------- PX4's dt clamp, thrust floor
def test_sample_times_give_px4s_clamped_period():
    """MulticopterPositionControl::Run: dt = constrain(t - t_last, 0.002, 0.04)."""
    assert px4_dt(0.02) == 0.02 and px4_dt(0.05) == DT_MAX == 0.04
    assert px4_dt(0.0005) == DT_MIN == 0.002
    cfg = MPCConfig()
    x = np.array([0.0, 0.1, 0.0, 0.0, 10.0, 0.0])  # at the set-point, moving at 0.1 m/s in x
    r = np.array([0.0, 0.0, 10.0])
    # inside [2, 40] ms the measured period is the fixed one: the same commands (to the
    # round-off of 0.02 k - 0.02 (k - 1))
    timed, fixed = PX4PositionControl(cfg, dt=0.02), PX4PositionControl(cfg, dt=0.02)
    for k in range(20):
        xk = x + 0.01 * k
        u = timed.step(xk, r, t=0.02 * k).u
        np.testing.assert_allclose(u, fixed.step(xk, r).u, rtol=1e-12, atol=1e-15)
    # the first call has no previous sample: PX4's clamp of the nominal period (50 ms -> 40 ms)
    ctl = PX4PositionControl(cfg)  # dt = Ts = 50 ms
    ctl.step(x, r, t=1.0)
    assert ctl.last_dt == 0.04
    # first call: no P term (at the set-point), derivative 0, so int_x = K_i (0 - v_x) dt
    assert ctl.vel_int[0] == pytest.approx(-0.1 * PX4Config().xy_vel_i * 0.04)
    t = 1.0
    for gap, used in ((0.1, 0.04), (0.0005, 0.002), (0.01, 0.01), (0.04, 0.04)):
        t += gap
        ctl.step(x, r, t=t)
        assert ctl.last_dt == pytest.approx(used)
    # without sample times the fixed dt is used, even outside PX4's clamp (the unit tests above)
    free = PX4PositionControl(cfg)
    free.step(x, r)
    assert free.last_dt == cfg.ts == 0.05


def test_minimum_thrust_has_px4s_floor():
    """setThrustLimits: _lim_thr_min = max(MPC_THR_MIN, 1e-3), so f_min = 0 still leaves a
    thrust vector (a direction for the attitude set-point) when PX4 asks for none."""
    cfg = MPCConfig(f_min=0.0)
    ctl = PX4PositionControl(cfg)
    assert ctl.thr_min == THR_MIN_FLOOR == 1e-3
    assert PX4PositionControl(MPCConfig()).thr_min == pytest.approx(0.2)  # 2 N / 10 N: above
    # far above the set-point and climbing at 5 m/s, moving in x: a_z = 4 (-1.5 - 5) << -g
    res = ctl.step(np.array([0.0, -0.5, 0.0, 0.0, 50.0, 5.0]), [0.0, 0.0, 0.0])
    f = np.linalg.norm(res.thrust)
    assert f == pytest.approx(1e-3 * cfg.f_max)
    assert _tilt(res.thrust)[0] <= cfg.phi_max + 1e-12 and res.thrust[2] > 0.0


# ------------------------------------------------- PX4 at its own rate in the MuJoCo cascade
def _cascade(sc: Scenario, **settings):
    from quadmpc.sim.run.cascade import RunSettings, run

    return run(sc, RunSettings(controller="px4", **settings))


def test_px4_steps_at_its_own_rate_and_every_command_is_kept():
    """50 Hz (default) on the 1 ms physics steps: a new command every 20 physics steps, held in
    between; the 20 Hz MPC-rate rows hold the command in force at t_k (PX4 steps at 0, 20, 40
    ms, the row at 50 ms holds the one of 40 ms)."""
    sc = replace(scenarios.pulse(), duration=3.0)
    res = _cascade(sc, mode="ideal")
    n = np.arange(res.t_phys.size)
    assert res.f_cmd_ctrl.shape == (3.0 * 50, 3)
    # ideal mode applies the command as the world force at each physics step
    np.testing.assert_array_equal(res.f_act, res.f_cmd_ctrl[n // 20])
    np.testing.assert_array_equal(res.f_cmd, res.f_cmd_ctrl[(50 * np.arange(res.t.size)) // 20])
    assert len({tuple(f) for f in res.f_cmd_ctrl[50:60]}) == 10  # it moves at every step
    # full mode: the mixer's collective (rotor sum, where it is not saturated) is |f| of the
    # PX4 command in force
    res = _cascade(sc, mode="full")
    n = np.arange(res.t_phys.size)
    ok = ~res.saturated
    np.testing.assert_allclose(
        res.rotor.sum(axis=1)[ok], np.linalg.norm(res.f_cmd_ctrl[n // 20], axis=1)[ok], rtol=1e-9
    )
    # at 20 Hz, the MPC's rate, every PX4 step is a row
    res = _cascade(sc, mode="ideal", px4_rate_hz=20.0)
    np.testing.assert_array_equal(res.f_cmd_ctrl, res.f_cmd)


def test_metrics_check_every_px4_command_not_only_the_rows():
    from quadmpc.sim.run.metrics import compute

    res = _cascade(replace(scenarios.pulse(), duration=1.0), mode="ideal")
    m = compute(res)
    assert m["violations_cmd"]["count"] == 0
    assert m["max_tilt_cmd_deg"] == pytest.approx(np.degrees(_tilt(res.f_cmd_ctrl).max()))
    # a command between two rows (PX4's step at 20 ms) tilted to 30 deg and at 12 N
    bad = res.f_cmd_ctrl.copy()
    bad[1] = 12.0 * np.array([math.sin(math.radians(30.0)), 0.0, math.cos(math.radians(30.0))])
    m = compute(replace(res, f_cmd_ctrl=bad))
    assert m["violations_cmd"]["count"] == 1 and m["max_f_cmd_N"] == pytest.approx(12.0)
    assert m["violations_cmd"]["worst_tilt_deg"] == pytest.approx(20.0)


def test_px4_at_its_own_rate_feeds_the_estimator_the_command_in_force():
    """The Kalman filter's input is the acceleration applied before each sample: with PX4 at
    50 Hz that is PX4's latest command, not the MPC-rate row's (1 cm noise at 100 Hz)."""
    from quadmpc.sim.conditions.estimator import KalmanConfig
    from quadmpc.sim.conditions.sensors import SensorConfig
    from quadmpc.sim.run.metrics import compute

    ab = scenarios.abrupt()
    sensed = replace(
        ab.conditions,
        sensors=SensorConfig(position_noise_m=0.01, rate_hz=100.0),
        estimator=KalmanConfig(enabled=True),
    )
    sc = replace(ab, duration=20.0, conditions=sensed)
    slow = compute(_cascade(sc, px4_rate_hz=20.0))["estimation_error_rms_m"]
    fast = compute(_cascade(sc))["estimation_error_rms_m"]
    assert fast < 0.01 and fast < 1.5 * slow  # 5.9 mm and 5.8 mm measured


def _quadmpc(*argv: str) -> subprocess.CompletedProcess:
    """The console script, as the README runs it, in a fresh process."""
    exe = Path(sys.executable).parent / "quadmpc"
    return subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_feed_forward_tracks_the_spiral_from_the_command_line(tmp_path):
    """``quadmpc run spiral --controller px4 [--px4-feedforward]``: the P loop's lag
    (first-order estimate 0.51 m, 49 cm measured) against 0.6 cm with the set-point's
    velocity and acceleration, PX4 at 50 Hz, full mode."""
    import json

    g, hx = PX4Config(), scenarios.spiral().reference
    lag = math.hypot(hx.radius * hx.omega / math.hypot(hx.omega, g.xy_p), hx.climb / g.z_p)
    rms = {}
    for flags, name in (([], "spiral-full-px4"), (["--px4-feedforward"], "spiral-full-px4-ff")):
        p = _quadmpc("run", "spiral", "--controller", "px4", *flags, "--out", str(tmp_path))
        assert p.returncode == 0, p.stderr
        m = json.loads((tmp_path / name / "metrics.json").read_text())
        assert m["px4_rate_hz"] == 50.0 and m["px4_feedforward"] == bool(flags)
        assert m["violations_cmd"]["count"] == 0 and m["max_tilt_cmd_deg"] <= 12.0 + 1e-6
        rms[name] = m["rms_error_settled_m"]
    assert rms["spiral-full-px4"] == pytest.approx(lag, rel=0.1)
    assert rms["spiral-full-px4-ff"] < 0.02
    assert rms["spiral-full-px4-ff"] < rms["spiral-full-px4"] / 20
    cfg = (tmp_path / "spiral-full-px4-ff" / "config.toml").read_text()
    assert "px4_feedforward = true" in cfg


def test_px4_rate_and_feed_forward_in_toml_and_cli(tmp_path, capsys):
    import json

    from quadmpc.sim.cli import main

    toml = tmp_path / "h.toml"
    toml.write_text(
        "base = 'spiral'\nduration = 1.0\nsettle_time = 0.0\n"
        "[run]\ncontroller = 'px4'\npx4_rate_hz = 100\npx4_feedforward = true\n"
    )
    out = tmp_path / "o"
    assert main(["run", "--config", str(toml), "--out", str(out)]) == 0
    folder = out / "h-full-px4-100hz-ff"
    m = json.loads((folder / "metrics.json").read_text())
    assert (m["px4_rate_hz"], m["px4_feedforward"]) == (100.0, True)
    text = (folder / "config.toml").read_text()
    assert "px4_rate_hz = 100.0" in text and "px4_feedforward = true" in text
    # the command line wins over the file; --no-px4-feedforward with --preview
    argv = ["run", "--config", str(toml), "--px4-rate", "25", "--no-px4-feedforward"]
    assert main([*argv, "--preview", "--out", str(out)]) == 0
    assert (out / "h-full-preview-px4-25hz-noff" / "metrics.json").exists()
    capsys.readouterr()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--px4-rate", "600"], "--px4-rate must be in [20, 500] Hz, got 600.0"),
        (["--px4-rate", "nan"], "--px4-rate must be in [20, 500] Hz, got nan"),
        (["--px4-rate", "30"], "--px4-rate = 30 Hz: its period 0.0333333 s must"),
        (["--px4-rate", "fast"], "argument --px4-rate: --px4-rate must be a number, got 'fast'"),
    ],
)
def test_bad_px4_rate_is_one_line_exit_2_and_keeps_earlier_results(tmp_path, argv, message):
    """From the console script: one line naming the option and its range, exit 2, no traceback,
    and an earlier run's folder of the same name untouched."""
    out = tmp_path / "o"
    toml = tmp_path / "s.toml"
    toml.write_text("base = 'pulse'\nduration = 0.5\n[run]\ncontroller = 'px4'\n")
    assert _quadmpc("run", "--config", str(toml), "--out", str(out)).returncode == 0
    before = {p: p.read_bytes() for p in (out / "s-full-px4").iterdir()}
    p = _quadmpc("run", "--config", str(toml), *argv, "--out", str(out))
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and message in p.stderr and "Traceback" not in p.stderr
    assert {q: q.read_bytes() for q in (out / "s-full-px4").iterdir()} == before
    assert sorted(q.name for q in out.iterdir()) == ["s-full-px4"]


@pytest.mark.parametrize(
    ("run_table", "message"),
    [
        ("controller = 'px4'\npx4_rate_hz = 1000", "run.px4_rate_hz must be in [20, 500]"),
        ("controller = 'px4'\npx4_rate_hz = '50'", "run.px4_rate_hz must be in [20, 500]"),
        ("controller = 'px4'\npx4_feedforward = 1", "run.px4_feedforward must be true or false"),
        ("px4_rate_hz = 100", "run.px4_rate_hz applies to controller px4 only"),
        ("px4_feedforward = true", "run.px4_feedforward applies to controller px4 only"),
        ("controller = 'px4'\ninner_dt = 0.025\npx4_rate_hz = 50", "whole multiple of the inner"),
    ],
)
def test_bad_px4_settings_in_toml_name_the_key(tmp_path, capsys, run_table, message):
    from quadmpc.sim.cli import main

    toml = tmp_path / "b.toml"
    toml.write_text(f"base = 'pulse'\nduration = 0.6\n[run]\n{run_table}\n")
    assert main(["run", "--config", str(toml), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_commands_csv_holds_every_px4_command_at_its_own_rate(tmp_path):
    """``commands.csv`` keeps every command of PX4 at 50 Hz (t_j = 20 ms j), which
    timeseries.csv cannot (one row per 50 ms MPC step): each timeseries row's command is the
    one in force at t_k, the latest t_j <= t_k; the MPC's commands.csv is its timeseries."""
    import csv

    def read(path):
        rows = list(csv.DictReader(path.open()))
        return {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k != "qp_status"}

    import quadmpc

    cfg = tmp_path / "short.toml"
    cfg.write_text('base = "pulse"\nduration = 3.0\nsettle_time = 1.0\n')
    for controller, name in (("px4", "short-full-px4"), ("mpc", "short-full")):
        folder = quadmpc.run(cfg, controller=controller).save(tmp_path)
        assert folder == tmp_path / name
        ts = read(folder / "timeseries.csv")
        cm = read(folder / "commands.csv")
        period = 0.02 if controller == "px4" else 0.05
        assert cm["t"].size == round(3.0 / period)
        np.testing.assert_allclose(cm["t"], period * np.arange(cm["t"].size), atol=1e-12)
        j = np.floor(ts["t"] / period + 1e-9).astype(int)
        for c in ("fx_cmd", "fy_cmd", "fz_cmd", "f_cmd", "tilt_cmd_deg"):
            np.testing.assert_array_equal(cm[c][j], ts[c])
        assert np.all(cm["ctrl_us"] > 0)
