"""Metrics on runs with known errors, violations and saturation (built by editing a real run),
and step-response metrics on analytic signals (first- and second-order responses, a hand-built
piecewise-linear one) whose rise time, overshoot and settling time are known in closed form."""

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from quadmpc.sim.run import scenarios
from quadmpc.sim.run.cascade import RunSettings, run
from quadmpc.sim.run.metrics import compute, step_edges, step_response, tilt_deg, worst_step
from quadmpc.sim.run.scenarios import Helix, Pulse, Steps, Waypoints

DT = 1e-3  # the physics rate of the runs


@pytest.fixture(scope="module")
def base():
    sc = dataclasses.replace(scenarios.pulse(), duration=2.0, settle_time=1.0)
    return run(sc, RunSettings(mode="ideal"))


def _thrust(f: float, tilt_deg_: float) -> np.ndarray:
    a = math.radians(tilt_deg_)
    return np.array([f * math.sin(a), 0.0, f * math.cos(a)])


def test_known_position_error(base):
    ref = base.scenario.reference(base.t_phys)
    offset = np.zeros_like(ref)
    offset[:, 1] = 0.03
    offset[base.t_phys < 1.0, 1] = 0.10  # larger before the settle time
    m = compute(dataclasses.replace(base, pos=ref + offset))
    assert m["max_error_m"] == pytest.approx(0.10)
    assert m["max_error_settled_m"] == pytest.approx(0.03)
    assert m["rms_error_settled_m"] == pytest.approx(0.03)
    assert m["rms_error_m"] == pytest.approx(math.sqrt((0.1**2 + 0.03**2) / 2), rel=1e-3)


def test_known_violations(base):
    cfg = base.mpc_config
    phi = math.degrees(cfg.phi_max)
    f_cmd = base.f_cmd.copy()
    f_cmd[3] = _thrust(9.81, phi + 2.0)  # 2 deg too much tilt
    f_cmd[7] = _thrust(cfg.f_max + 0.5, 0.0)  # 0.5 N too much thrust
    f_act = base.f_act.copy()
    f_act[100:110] = _thrust(cfg.f_min - 0.25, 1.0)  # 0.25 N too little, 10 steps
    f_act[500] = _thrust(9.81, phi + 0.3)
    saturated = np.zeros_like(base.saturated)
    saturated[:250] = True
    # every command the controller gave (f_cmd_ctrl; at the MPC rate, the rows of f_cmd)
    m = compute(
        dataclasses.replace(base, f_cmd=f_cmd, f_cmd_ctrl=f_cmd, f_act=f_act, saturated=saturated)
    )
    assert m["violations_cmd"] == {
        "count": 2,
        "worst_tilt_deg": pytest.approx(2.0),
        "worst_thrust_N": pytest.approx(0.5),
    }
    assert m["violations_act"]["count"] == 11
    assert m["violations_act"]["worst_tilt_deg"] == pytest.approx(0.3)
    assert m["violations_act"]["worst_thrust_N"] == pytest.approx(0.25)
    assert m["max_tilt_cmd_deg"] == pytest.approx(phi + 2.0)
    assert m["min_f_act_N"] == pytest.approx(cfg.f_min - 0.25)
    assert m["mixer_saturated_s"] == pytest.approx(0.25)


def test_no_violation_at_the_limit_itself(base):
    cfg = base.mpc_config
    f_cmd = base.f_cmd.copy()
    f_cmd[3] = _thrust(9.81, math.degrees(cfg.phi_max))  # exactly at phi_max
    f_cmd[4] = _thrust(cfg.f_max, 0.0)
    m = compute(dataclasses.replace(base, f_cmd=f_cmd))
    assert m["violations_cmd"]["count"] == 0


def test_tilt_of_known_vectors():
    f = np.array([[0, 0, 1.0], [1.0, 0, 1.0], [0, -1.0, 0], [0, 0, -2.0], [0, 0, 0]])
    np.testing.assert_allclose(tilt_deg(f), [0, 45, 90, 180, 0], atol=1e-12)


# ---------------------------------------------------------------------------------------------
# step-response metrics on analytic signals
# ---------------------------------------------------------------------------------------------


def _grid(t_end: float) -> np.ndarray:
    return np.arange(round(t_end / DT) + 1) * DT


def test_first_order_step_has_closed_form_rise_and_settling():
    # y = 1 - exp(-(t - t0)/tau): 10 % at tau ln(10/9), 90 % at tau ln 10, 2 % band at tau ln 50
    tau, t0 = 0.4, 1.0
    t = _grid(8.0)
    y = np.where(t >= t0, 1.0 - np.exp(-(t - t0) / tau), 0.0)
    m = step_response(t, y, t0, 0.0, 1.0, 8.0)
    assert m["rise_time_s"] == pytest.approx(tau * math.log(9.0), abs=1e-5)
    assert m["overshoot_pct"] == 0.0
    assert m["settling_time_s"] == pytest.approx(tau * math.log(50.0), abs=1e-5)


def _second_order(t, zeta, wn):
    wd = wn * math.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * wn * t) / math.sqrt(1 - zeta**2) * np.sin(wd * t + math.acos(zeta))


def test_second_order_step_matches_the_analytic_response():
    zeta, wn, t0 = 0.5, 4.0, 2.0
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)

    def y(tau):
        return float(_second_order(np.array([tau]), zeta, wn)[0])

    # rise: y is monotone up to the first peak pi/wd
    t10 = brentq(lambda x: y(x) - 0.1, 0.0, math.pi / wd)
    t90 = brentq(lambda x: y(x) - 0.9, 0.0, math.pi / wd)
    # settling: the last extremum k pi/wd outside the 2 % band, then where |y - 1| falls to 2 %
    # before the next zero of y - 1, ((k + 1) pi - phi)/wd
    k = max(k for k in range(1, 50) if math.exp(-zeta * wn * k * math.pi / wd) > 0.02)
    t_s = brentq(lambda x: abs(y(x) - 1) - 0.02, k * math.pi / wd, ((k + 1) * math.pi - phi) / wd)
    t = _grid(10.0)
    sig = np.where(t >= t0, _second_order(np.clip(t - t0, 0, None), zeta, wn), 0.0)
    # a step of -0.5 m from 3 m: the same response scaled and mirrored
    m = step_response(t, 3.0 - 0.5 * sig, t0, 3.0, 2.5, 10.0)
    assert m["rise_time_s"] == pytest.approx(t90 - t10, abs=1e-5)
    overshoot = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))  # 16.3 %
    assert m["overshoot_pct"] == pytest.approx(overshoot, rel=1e-4)
    assert m["settling_time_s"] == pytest.approx(t_s, abs=1e-5)


def test_hand_built_step_with_known_rise_overshoot_and_settling():
    # 0 until 1 s, a ramp to 1.2 m at 2 s, back down to 1 m at 3 s, held
    t = _grid(6.0)
    y = np.interp(t, [0.0, 1.0, 2.0, 3.0, 6.0], [0.0, 0.0, 1.2, 1.0, 1.0])
    m = step_response(t, y, 1.0, 0.0, 1.0, 6.0)
    assert m["rise_time_s"] == pytest.approx(0.8 / 1.2, abs=1e-9)  # 0.1 to 0.9 on a 1.2 m/s ramp
    assert m["overshoot_pct"] == pytest.approx(20.0, abs=1e-9)
    assert m["settling_time_s"] == pytest.approx(1.9, abs=1e-9)  # 1.2 - 0.2 (t - 2) = 1.02 at 2.9 s


def test_a_response_that_never_settles_or_rises_gives_none():
    t = _grid(4.0)
    slow = np.where(t >= 1.0, 0.5 * (1 - np.exp(-(t - 1.0))), 0.0)  # stops at half the step
    m = step_response(t, slow, 1.0, 0.0, 1.0, 4.0)
    assert m["rise_time_s"] is None and m["settling_time_s"] is None
    assert m["overshoot_pct"] == 0.0
    ringing = np.where(t >= 1.0, 1.0 + 0.1 * np.sin(20 * t), 0.0)  # +-10 % to the end
    m = step_response(t, ringing, 1.0, 0.0, 1.0, 4.0)
    assert m["settling_time_s"] is None
    assert m["overshoot_pct"] == pytest.approx(10.0, rel=1e-3)
    with pytest.raises(ValueError, match="zero size"):
        step_response(t, slow, 1.0, 1.0, 1.0, 4.0)


def test_only_the_window_of_the_step_is_used():
    # the response settles inside [1, 3) s and is disturbed after 3 s (the next step)
    t = _grid(6.0)
    y = np.where(t >= 1.0, 1.0 - np.exp(-(t - 1.0) / 0.2), 0.0)
    y[t >= 3.0] += 0.5
    m = step_response(t, y, 1.0, 0.0, 1.0, 3.0)
    assert m["settling_time_s"] == pytest.approx(0.2 * math.log(50.0), abs=1e-5)
    assert m["overshoot_pct"] == 0.0


def test_step_edges_of_the_references():
    assert step_edges(Pulse(), 20.0) == [
        (1.0, (0.0, 0.0, 10.0), (1.0, 0.0, 10.0)),
        (11.0, (1.0, 0.0, 10.0), (0.0, 0.0, 10.0)),
    ]
    assert step_edges(Pulse(), 5.0) == [(1.0, (0.0, 0.0, 10.0), (1.0, 0.0, 10.0))]
    abrupt = step_edges(scenarios.abrupt().reference, 60.0)
    assert [e[0] for e in abrupt] == [10.0, 20.0, 40.0]
    assert abrupt[2] == (40.0, (2.0, 2.0, 3.0), (0.0, 0.0, 0.0))
    same = Steps(((0.0, (0, 0, 1)), (1.0, (0, 0, 1)), (2.0, (0, 0, 2))))
    assert [e[0] for e in step_edges(same)] == [2.0]  # a "step" to the same point is none
    assert step_edges(Helix()) == []
    assert step_edges(Waypoints(((0.0, (0, 0, 0)), (1.0, (1, 0, 0))))) == []


def test_step_metrics_of_a_run_with_a_known_response(base):
    # the 2 s pulse run steps x from 0 to 1 m at 1 s (the pulse ends after the run)
    tau = 0.1
    t = base.t_phys
    pos = base.pos.copy()
    pos[:, 0] = np.where(t >= 1.0, 1.0 - np.exp(-(t - 1.0) / tau), 0.0)
    m = compute(dataclasses.replace(base, pos=pos))
    (step,) = m["steps"]
    assert step["t_s"] == 1.0 and step["axis"] == "x"
    assert (step["from_m"], step["to_m"], step["window_s"]) == (0.0, 1.0, 1.0)
    assert step["rise_time_s"] == pytest.approx(tau * math.log(9.0), abs=1e-5)
    assert step["overshoot_pct"] == 0.0
    assert step["settling_time_s"] == pytest.approx(tau * math.log(50.0), abs=1e-5)


def test_metrics_are_strict_json_when_a_step_never_settles(base):
    pos = base.pos.copy()
    pos[:, 0] = 0.0  # never moves: no rise, no settling
    m = compute(dataclasses.replace(base, pos=pos))
    assert m["steps"][0]["rise_time_s"] is None
    assert m["steps"][0]["settling_time_s"] is None
    text = json.dumps(m, allow_nan=False)  # raises on NaN or Infinity
    assert json.loads(text)["steps"][0]["settling_time_s"] is None


def test_a_continuous_command_has_no_step_metrics():
    sc = dataclasses.replace(scenarios.spiral(), duration=1.0, settle_time=0.5)
    assert compute(run(sc, RunSettings(mode="ideal")))["steps"] == []


def test_worst_step_metrics_are_the_analytic_response_or_none(base):
    """The study's one-number step metrics: the known first-order response's values (tau ln 9,
    0 %, tau ln 50); None when the step never rises or settles, and for a continuous command."""
    tau = 0.1
    t = base.t_phys
    pos = base.pos.copy()
    pos[:, 0] = np.where(t >= 1.0, 1.0 - np.exp(-(t - 1.0) / tau), 0.0)
    m = compute(dataclasses.replace(base, pos=pos))
    assert m["step_rise_time_max_s"] == pytest.approx(tau * math.log(9.0), abs=1e-5)
    assert m["step_overshoot_max_pct"] == 0.0
    assert m["step_settling_time_max_s"] == pytest.approx(tau * math.log(50.0), abs=1e-5)
    pos[:, 0] = 0.0  # never moves
    m = compute(dataclasses.replace(base, pos=pos))
    assert m["step_rise_time_max_s"] is None and m["step_settling_time_max_s"] is None
    assert m["step_overshoot_max_pct"] == 0.0
    steps = [
        {"rise_time_s": 0.2, "overshoot_pct": 5.0, "settling_time_s": 1.0},
        {"rise_time_s": 0.3, "overshoot_pct": 2.0, "settling_time_s": None},
    ]
    assert worst_step(steps) == {
        "step_rise_time_max_s": 0.3,
        "step_overshoot_max_pct": 5.0,
        "step_settling_time_max_s": None,
    }
    assert set(worst_step([]).values()) == {None}


_CONDITIONS = {  # every condition metric defined: wind, the Kalman filter, a heading command
    "base": "pulse",
    "duration": 0.6,
    "wind": {"mean": [1.0, 0, 0]},
    "sensors": {"position_noise_m": 0.001, "seed": 4},
    "estimator": {"kind": "kalman"},
    "reference": {"shape": "pulse", "yaw_deg": 30},
}


@pytest.mark.parametrize(
    "table",
    [
        {"base": "pulse", "duration": 0.3, "run": {"mode": "ideal"}},
        {"base": "pulse", "duration": 0.3, "run": {"mode": "ideal", "controller": "px4"}},
        _CONDITIONS,
        {  # diverged: most metrics cover the run up to that moment, some have no value
            "base": "pulse",
            "duration": 1.0,
            "disturbance": [{"t_start": 0.05, "force": [2e10, 0, 0]}],
            "run": {"mode": "full"},
        },
    ],
    ids=["ideal", "px4", "conditions", "diverged"],
)
def test_every_metric_is_declared_with_its_type(table):
    """quadmpc.sim.run.metrics.Metrics declares every metric compute() gives and its type (a
    study's table takes its schema from it): each value given is of the declared type, or None
    where the declaration allows it, and only metrics marked NotRequired may be missing."""
    import typing

    from quadmpc.sim.run.config_file import from_dict, make_settings
    from quadmpc.sim.run.metrics import Metrics, metric_types
    from quadmpc.sim.studies.engine import flatten

    sc, over = from_dict(table, "test", "t")
    m = compute(run(sc, make_settings(over)))
    declared = metric_types()
    got = flatten(m)
    assert list(got) == [k for k in declared if k in got], "compute's order"
    optional = {
        k
        for k, v in typing.get_type_hints(Metrics, include_extras=True).items()
        if typing.get_origin(v) is typing.NotRequired
    }
    assert set(declared) - set(got) <= optional
    nullable = {
        k for k, v in typing.get_type_hints(Metrics).items() if type(None) in typing.get_args(v)
    }
    for k, v in got.items():
        kind = declared[k]
        if v is None:
            assert k in nullable, k
        elif kind is float:
            assert isinstance(v, float | int) and not isinstance(v, bool), (k, v)
        elif typing.get_origin(kind) is list:
            assert isinstance(v, list) and all(isinstance(s, dict) for s in v), (k, v)
        else:
            assert type(v) is kind, (k, v)
    if table is _CONDITIONS:
        assert all(v is not None for k, v in got.items() if k.startswith(("wind", "heading")))
        assert got["estimation_nees"] is not None
