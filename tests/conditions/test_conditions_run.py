"""Conditions beyond the paper in the closed loop (issue 7): each one changes what it should.

Every test runs the real cascade in MuJoCo; the expected numbers come from the physics
(offset-free integral action of the incremental form, drag balance, a pure delay, the heading
composition) rather than from earlier runs of the code.
"""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import quadmpc
from quadmpc.attitude.mrp import mrp_to_dcm
from quadmpc.attitude.setpoint import thrust_setpoint
from quadmpc.sim.cli import main
from quadmpc.sim.conditions.bundle import Conditions
from quadmpc.sim.conditions.estimator import KalmanConfig
from quadmpc.sim.conditions.sensors import SensorConfig
from quadmpc.sim.conditions.vehicle import VehicleConfig
from quadmpc.sim.conditions.wind import Gust, WindConfig
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.cascade import RunSettings, run
from quadmpc.sim.run.metrics import compute, tilt_deg, yaw_deg
from quadmpc.sim.run.scenarios import Heading, Scenario, Steps

# make test, not make test-fast: closed-loop runs of whole scenarios
pytestmark = pytest.mark.slow


def _err(res, t0: float, t1: float) -> np.ndarray:
    t = res.t_phys
    e = np.linalg.norm(res.pos - res.scenario.reference(t), axis=1)
    return e[(t >= t0) & (t < t1)]


def _with(sc: Scenario, **conds) -> Scenario:
    return replace(sc, conditions=Conditions(**conds))


# a hover with the spiral's and abrupt run's limits (decision 10: 12 deg, 13 N): the pulse's
# f_max = 10 N leaves f_z <= 9.85 N, too little to also carry a tilt and the drag's z part
HOVER = Scenario(
    name="hover",
    duration=16.0,
    r0=(0.0, 0.0, 5.0),
    reference=Steps(((0.0, (0.0, 0.0, 5.0)),)),
    mpc=scenarios.FAST_MPC,
)


# ----------------------------------------------------------------------- the vehicle
@pytest.mark.slow
def test_a_heavier_vehicle_is_integrated_away_on_the_abrupt_run():
    """MPC mass 1 kg, vehicle 1.2 kg: the incremental form removes the offset (f_max = 13 N)."""
    res = run(_with(scenarios.get("abrupt"), vehicle=VehicleConfig(mass_kg=1.2)))
    m = compute(res)
    assert m["vehicle_mass_kg"] == 1.2 and m["mpc_mass_kg"] == 1.0
    assert m["vehicle_hover_feasible"]
    assert _err(res, 55.0, 60.0).max() < 0.01  # settled after the last step at 40 s
    assert _err(res, 17.0, 20.0).max() < 0.01  # and before the y step
    assert m["violations_cmd"]["count"] == 0  # the commanded thrust stays in the set
    # the MPC really carries 1.2 kg: its vertical thrust settles at 1.2 g less the 4 N that
    # push up from 30 s on (decision 9), not at 1.0 g - 4 N
    assert res.f_cmd[-1, 2] == pytest.approx(1.2 * 9.81 - 4.0, abs=0.01)


def test_a_vehicle_the_limits_cannot_carry_is_reported(tmp_path, capsys):
    """The pulse's f_max = 10 N (f_z <= 9.85 N) cannot hold 1.2 kg (11.77 N): said, not hidden."""
    toml = tmp_path / "heavy.toml"
    toml.write_text("base = 'pulse'\nduration = 3.0\n[vehicle]\nmass_kg = 1.2\n")
    assert main(["run", "--config", str(toml), "--out", str(tmp_path / "o")]) == 0
    m = json.loads((tmp_path / "o" / "heavy-full" / "metrics.json").read_text())
    assert m["vehicle_hover_feasible"] is False
    assert m["vehicle_hover_thrust_N"] == pytest.approx(1.2 * 9.81)
    assert "cannot carry it" in capsys.readouterr().err
    cfg = (tmp_path / "o" / "heavy-full" / "config.toml").read_text()
    assert "mass_kg = 1.2" in cfg and "mass = 1.0" in cfg  # both the vehicle and the MPC


def test_a_lighter_vehicle_on_the_pulse_has_no_offset():
    res = run(_with(scenarios.get("pulse"), vehicle=VehicleConfig(mass_kg=0.9)))
    assert _err(res, 8.0, 11.0).max() < 0.01
    assert _err(res, 18.0, 20.0).max() < 0.01
    assert res.f_cmd[-1, 2] == pytest.approx(0.9 * 9.81, abs=0.01)


@pytest.mark.slow
def test_a_weak_rotor_is_flown_without_offset():
    """Rotor 1 at 80 %: the attitude loop leans on it and the MPC integrates the loss away.

    On the pulse (f_max 10 N) the loss is more than its thrust margin (reported as not
    feasible, the next test); the abrupt run's 13 N carry it."""
    res = run(
        _with(scenarios.get("abrupt"), vehicle=VehicleConfig(rotor_thrust_scale=(0.8, 1, 1, 1)))
    )
    m = compute(res)
    assert m["vehicle_hover_feasible"] and res.status == "ok"
    assert _err(res, 55.0, 60.0).max() < 0.01
    assert m["violations_cmd"]["count"] == 0
    # the mixer commands the weak rotor harder, and it produces 0.8 of that (MuJoCo's gear):
    # the real thrusts balance the roll and pitch torques, so rotors 1 and 2 (opposite) match
    cmd = np.asarray(res.rotor[-1]) / np.array([0.8, 1, 1, 1])
    assert cmd[0] > cmd[1]
    assert res.rotor[-1, 0] == pytest.approx(res.rotor[-1, 1], rel=0.05)


def test_a_weak_rotor_on_the_pulse_is_reported_as_beyond_the_limits():
    res = run(
        _with(
            replace(scenarios.get("pulse"), duration=2.0),
            vehicle=VehicleConfig(rotor_thrust_scale=(0.8, 1, 1, 1)),
        )
    )
    m = compute(res)
    assert m["vehicle_hover_thrust_N"] == pytest.approx(9.81 / 0.95)
    assert not m["vehicle_hover_feasible"]


def test_com_offset_and_inertia_change_the_compiled_model_only():
    from quadmpc.sim.run.plant import Plant

    p = Plant(
        vehicle=VehicleConfig(mass_kg=1.3, inertia_scale=(2, 1, 1), com_offset_m=(0.01, 0, 0))
    )
    b = p.params.body_id
    assert p.params.mass == 1.0  # what the controllers know: the MJCF
    assert p.model.body_mass[b] == 1.3
    np.testing.assert_allclose(p.model.body_inertia[b], p.params.inertia * (2, 1, 1))
    np.testing.assert_allclose(p.model.body_ipos[b], (0.01, 0, 0))
    res = run(_with(HOVER, vehicle=VehicleConfig(com_offset_m=(0.01, 0.0, 0.0))))
    assert res.status == "ok" and _err(res, 10.0, 16.0).max() < 0.01


def test_position_is_the_body_origin_and_com_position_the_centre_of_mass():
    """With the centre of mass moved, the free joint's position is the body origin, not the CoM;
    MuJoCo's own ``xpos`` / ``xipos`` and scipy's rotation are the references."""
    import mujoco
    from scipy.spatial.transform import Rotation

    from quadmpc.sim.run.plant import Plant

    c = np.array([0.05, -0.02, 0.03])
    p = Plant(vehicle=VehicleConfig(com_offset_m=tuple(c)))
    b = p.params.body_id
    p.reset((1.0, 2.0, 3.0))
    rot = Rotation.from_rotvec([0.3, -0.4, 1.2])
    q0 = p.params.qpos_adr
    p.qpos[q0 + 3 : q0 + 7] = rot.as_quat(scalar_first=True)
    mujoco.mj_forward(p.model, p.data)
    np.testing.assert_allclose(p.position(), p.data.xpos[b], atol=1e-12)
    np.testing.assert_allclose(p.com_position(), p.data.xipos[b], atol=1e-12)
    np.testing.assert_allclose(p.com_position() - p.position(), rot.apply(c), atol=1e-12)
    assert np.linalg.norm(p.com_position() - p.position()) == pytest.approx(np.linalg.norm(c))
    # current after a step too (from qpos, where MuJoCo's xipos lags until mj_forward)
    p.step(20)
    q = Rotation.from_quat(p.quaternion(), scalar_first=True)
    np.testing.assert_allclose(p.com_position(), p.position() + q.apply(c), atol=1e-12)
    # the nominal vehicle's centre of mass is its origin
    n = Plant()
    n.reset((1.0, 2.0, 3.0))
    n.qpos[q0 + 3 : q0 + 7] = rot.as_quat(scalar_first=True)
    np.testing.assert_allclose(n.com_position(), n.position(), atol=1e-15)


# ----------------------------------------------------------------------- wind and drag
def test_a_steady_wind_is_held_without_offset_tilting_into_it():
    """2 m/s along +x: drag 0.447 * 2 = 0.89 N along +x, held by a 5.2 deg tilt towards -x."""
    res = run(_with(HOVER, wind=WindConfig(mean=(2.0, 0.0, 0.0))))
    m = compute(res)
    assert _err(res, 10.0, 16.0).max() < 0.02
    tilt = tilt_deg(res.f_act)[res.t_phys >= 10.0]
    assert tilt.min() > 0.5
    assert np.all(res.f_cmd[res.t >= 10.0, 0] < 0.0)  # thrust against the wind
    # balance: at rest the thrust's x part cancels the drag k_x v
    assert res.f_cmd[-1, 0] == pytest.approx(-res.f_drag[-1, 0], rel=0.01)
    assert m["wind_hold_tilt_deg"] == pytest.approx(math.degrees(math.atan(0.894 / 9.81)), rel=1e-3)
    assert m["wind_beyond_limits"] is False
    assert res.wind[-1].tolist() == [2.0, 0.0, 0.0]
    # drag of the tilted body (Faessler's -R K R^T v_air, the vehicle at rest, pitched by theta
    # about y): x part k_x cos^2 + k_z sin^2 times the wind, z part (k_x - k_z) sin cos times it
    th = math.radians(tilt_deg(res.f_act[-1:])[0])
    kx, kz = 0.447, 0.871
    fx = 2.0 * (kx * math.cos(th) ** 2 + kz * math.sin(th) ** 2)
    fz = 2.0 * (kx - kz) * math.sin(th) * math.cos(th)
    np.testing.assert_allclose(res.f_drag[-1], (fx, 0.0, fz), atol=2e-3)


def test_a_wind_the_limits_cannot_hold_is_reported():
    """6 m/s needs 15.3 deg; the square pyramid allows 8.5 deg along x at phi_max = 12 deg."""
    res = run(_with(replace(HOVER, duration=4.0), wind=WindConfig(mean=(6.0, 0.0, 0.0))))
    m = compute(res)
    assert m["wind_beyond_limits"] is True and m["wind_hold_tilt_deg"] > 12.0
    square = math.degrees(math.atan(math.tan(math.radians(12)) / math.sqrt(2)))  # decision 2
    assert m["max_tilt_cmd_deg"] <= square + 1e-6


def test_gusts_and_turbulence_are_reproducible_by_seed():
    def wind_of(seed: int) -> np.ndarray:
        w = WindConfig(turbulence="light", seed=seed, gusts=(Gust(1.0, 1.0, (2.0, 0.0, 0.0)),))
        return run(_with(replace(HOVER, duration=3.0), wind=w)).wind

    a, b, c = wind_of(1), wind_of(1), wind_of(2)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


# ----------------------------------------------------------------------- sensors
def _noisy_pulse(kalman: bool):
    sens = SensorConfig(position_noise_m=0.01, rate_hz=100.0, seed=3)
    return run(_with(scenarios.get("pulse"), sensors=sens, estimator=KalmanConfig(enabled=kalman)))


@pytest.mark.slow
def test_noisy_position_with_the_kalman_filter():
    """1 cm mocap noise at 100 Hz, the Kalman filter on: no solver failure, settled < 3 cm."""
    res = _noisy_pulse(True)
    m = compute(res)
    assert m["solver_failures"] == 0
    settled = np.concatenate([_err(res, 8.0, 11.0), _err(res, 18.0, 20.0)])
    assert np.sqrt(np.mean(settled**2)) < 0.03
    assert 0.002 < m["estimation_error_rms_m"] < 0.0173  # better than the raw 1 cm x sqrt(3)
    # without the filter the commanded thrust is visibly noisier
    raw = _noisy_pulse(False)
    assert np.std(np.diff(raw.f_cmd, axis=0)) > 1.5 * np.std(np.diff(res.f_cmd, axis=0))


def test_latency_shifts_what_the_controller_sees_by_exactly_the_stated_steps():
    lat = 0.02  # 20 physics steps
    res = run(
        _with(replace(scenarios.get("pulse"), duration=3.0), sensors=SensorConfig(latency_s=lat))
    )
    spm, L = 50, 20
    for k in range(1, res.t.size):
        n = k * spm - L
        np.testing.assert_array_equal(res.x_est[k, 0::2], res.pos[n])
    assert not np.array_equal(res.x_est[10:, 0::2], res.x[10:, 0::2])


def _rms_norm(a: np.ndarray) -> float:
    return float(np.sqrt((np.linalg.norm(a, axis=1) ** 2).mean()))


def test_with_latency_the_filter_gives_the_mpc_the_present_not_the_past():
    """20 ms latency, 1 mm noise at 100 Hz, the filter on: the state the MPC reads is the
    filter's estimate brought forward over the latency with the commands applied since, so it
    is the vehicle's position now, not 20 ms ago (independent reference: the true state)."""
    from quadmpc.sim.conditions.sensors import SensorModel

    L, spm = 20, 50
    sens = SensorConfig(position_noise_m=0.001, rate_hz=100.0, latency_s=0.02, seed=1)
    sc = _with(
        replace(scenarios.get("pulse"), duration=3.0),
        sensors=sens,
        estimator=KalmanConfig(enabled=True),
    )
    res = run(sc)
    k = np.arange(1, res.t.size)
    now, past, seen = res.x[k][:, 0::2], res.pos[k * spm - L], res.x_est[k][:, 0::2]
    moving = res.t[k] >= 1.0  # from the pulse's edge on
    delay = _rms_norm((past - now)[moving])  # what the pure delay is worth: about 1 cm
    assert delay > 0.005
    assert _rms_norm((seen - now)[moving]) < 0.15 * delay
    assert _rms_norm((seen - past)[moving]) > 0.8 * delay
    # before the first sample arrives (step L) the MPC sees what the sensor delivers, the
    # delay line's step-0 sample, not the true state
    m0 = SensorModel(sens, res.dt, 1).position_velocity(0, *res.pos[0], 0.0, 0.0, 0.0)
    np.testing.assert_array_equal(res.x_est[0], np.array(m0)[[0, 3, 1, 4, 2, 5]])
    assert not np.array_equal(res.x_est[0], res.x[0])


def test_the_attitude_lag_model_describes_the_cascade():
    """The filter's input model: in full mode the real horizontal acceleration is the command
    through ``1 / (1 + s / wn)^2`` (the attitude loop's critically damped response), not the
    command itself. Reference: the simulator's thrust (rotor sum along the real body z)."""
    from quadmpc.sim.conditions.estimator import lag_response

    res = run(replace(scenarios.get("pulse"), duration=3.0))
    m, g, spm, dt = res.mpc_config.mass, res.mpc_config.g, 50, res.dt
    a = res.f_act / m - np.array([0.0, 0.0, g])
    u = np.repeat(res.f_cmd / m - np.array([0.0, 0.0, g]), spm, axis=0)[: a.shape[0]]
    tau = 1.0 / RunSettings().gains.wn[0]
    lagged = np.empty_like(u)  # the model's mean acceleration over each physics step
    x1 = [0.0, 0.0, 0.0]
    x2 = [0.0, 0.0, 0.0]
    for i in range(u.shape[0]):
        for ax in range(3):
            dv, _, x1[ax], x2[ax] = lag_response(
                tau if ax < 2 else 0.0, dt, u[i, ax], x1[ax], x2[ax]
            )
            lagged[i, ax] = dv / dt
    err_u = np.sqrt(((a - u) ** 2).mean(axis=0))
    err_lag = np.sqrt(((a - lagged) ** 2).mean(axis=0))
    assert err_u[0] > 0.05  # the pulse's edge: the commanded tilt comes late
    assert err_lag[0] < 0.2 * err_u[0]
    assert err_lag[1] <= max(0.2 * err_u[1], 1e-3)
    assert err_lag[2] == pytest.approx(err_u[2])  # no lag on the thrust magnitude


def _kalman_example(seed: int, lag: float | None = None):
    sens = SensorConfig(position_noise_m=0.01, rate_hz=100.0, seed=seed)
    sc = _with(
        replace(scenarios.get("pulse"), duration=6.0),
        sensors=sens,
        estimator=KalmanConfig(enabled=True, attitude_lag_s=lag),
    )
    return run(sc)


def test_the_filter_covariance_is_honest_in_full_mode():
    """The README's kalman example: the NEES of (p, v) averages about 2 (chi-square, 2 degrees
    of freedom) with the attitude-lag model; the filter that takes u itself as the
    acceleration (``attitude_lag_s = 0``) is overconfident (NEES about 35)."""
    from quadmpc.sim.run.metrics import nees

    lagged = [_kalman_example(seed) for seed in range(3)]
    plain = [_kalman_example(seed, lag=0.0) for seed in range(3)]
    m_lag = [compute(r) for r in lagged]
    m_plain = [compute(r) for r in plain]
    assert 1.0 < np.mean([m["estimation_nees"] for m in m_lag]) < 3.0
    assert np.mean([m["estimation_nees"] for m in m_plain]) > 10.0
    err = [m["estimation_error_rms_m"] for m in m_lag]
    err_plain = [m["estimation_error_rms_m"] for m in m_plain]
    assert np.mean(err) < 0.6 * np.mean(err_plain)
    # the metric against a per-sample solve with the covariance the filter reported
    r = lagged[0]
    e = r.x_est - r.x
    ref = []
    for k in range(r.t.size):
        P11, P12, P22 = r.x_cov[k]
        P = np.array([[P11, P12], [P12, P22]])
        for ax in range(3):
            d = e[k, 2 * ax : 2 * ax + 2]
            ref.append(d @ np.linalg.solve(P, d))
    assert m_lag[0]["estimation_nees"] == pytest.approx(np.mean(ref), rel=1e-9)
    assert nees(r).shape == (r.t.size, 3)
    assert compute(run(replace(scenarios.get("pulse"), duration=0.5)))["estimation_nees"] is None


def test_the_readme_kalman_example_reports_an_honest_nees(tmp_path):
    """The user's path: the README's kalman example with ``quadmpc run --config`` in a fresh
    process; metrics.json says ``estimation_nees`` (about 2; 33 before the lag model)."""
    import re
    import subprocess
    import sys
    import tomllib
    from pathlib import Path

    page = (Path(__file__).resolve().parents[2] / "docs" / "conditions.md").read_text()
    (text,) = [
        t
        for t in re.findall(r"```toml\n(.*?)```", page, flags=re.S)
        if tomllib.loads(t).get("name") == "kalman"
    ]
    (tmp_path / "kalman.toml").write_text(text)
    exe = Path(sys.executable).parent / "quadmpc"
    res = subprocess.run(
        [str(exe), "run", "--config", "kalman.toml", "--out", "out"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "out" / "kalman-full" / "metrics.json").read_text())
    assert 1.0 < m["estimation_nees"] < 3.0


# ----------------------------------------------------------------------- heading
@settings(max_examples=200, deadline=None)
@given(
    ux=st.floats(-8, 8),
    uy=st.floats(-8, 8),
    uz=st.floats(-8, 8),
    yaw=st.floats(-7, 7),
)
def test_the_heading_never_moves_the_thrust_direction(ux, uy, uz, yaw):
    plain = thrust_setpoint(ux, uy, uz, 1.0, 9.81)
    turned = thrust_setpoint(ux, uy, uz, 1.0, 9.81, yaw)
    z0 = np.asarray(mrp_to_dcm(plain.m_ref))[:, 2]
    z1 = np.asarray(mrp_to_dcm(turned.m_ref))[:, 2]
    np.testing.assert_allclose(z1, z0, atol=1e-9)
    assert turned.f == plain.f


@pytest.mark.slow
def test_a_90_deg_heading_on_the_spiral_with_preview():
    sc = replace(scenarios.get("spiral"), heading=Heading((90.0,)))
    res = run(sc, RunSettings(preview=True))
    m = compute(res)
    yaw = yaw_deg(res.quat)
    late = res.t_phys >= 5.0
    assert np.abs(((yaw[late] - 90.0) + 180) % 360 - 180).max() < 2.0
    assert m["rms_error_settled_m"] < 0.03
    assert m["max_tilt_act_deg"] <= 12.0 + 0.5
    assert m["heading_error_max_deg"] < 2.0


def test_a_heading_per_step_is_held():
    sc = Scenario(
        name="turns",
        duration=6.0,
        r0=(0, 0, 1),
        reference=Steps(((0.0, (0, 0, 1.0)), (3.0, (0, 0, 1.0)))),
        heading=Heading((0.0, 45.0), (0.0, 3.0)),
    )
    res = run(sc)
    np.testing.assert_allclose(np.degrees(res.yaw_ref[res.t < 3.0]), 0.0)
    np.testing.assert_allclose(np.degrees(res.yaw_ref[res.t >= 3.0]), 45.0)
    assert abs(yaw_deg(res.quat[-1:])[0] - 45.0) < 2.0


# ----------------------------------------------------------------------- nominal, files, input
def test_every_condition_off_is_the_nominal_run_exactly():
    sc = replace(scenarios.get("pulse"), duration=3.0)
    a = run(sc)
    b = run(_with(sc, vehicle=VehicleConfig(), wind=WindConfig(), sensors=SensorConfig()))
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.x_est, a.x)  # the MPC read the true state


def test_timeseries_gets_the_condition_columns(tmp_path):
    toml = tmp_path / "w.toml"
    toml.write_text(
        "base = 'pulse'\nduration = 2.0\n[wind]\nmean = [1.0, 0, 0]\n"
        "[[wind.gust]]\nt_start = 0.5\nduration = 0.5\namplitude = [0, 1.0, 0]\n"
        "[sensors]\nposition_noise_m = 0.001\nseed = 4\n[estimator]\nkind = 'kalman'\n"
        "[reference]\nshape = 'pulse'\nyaw_deg = 30\n"
    )
    folder = quadmpc.run(toml).save(tmp_path / "o")
    assert folder == tmp_path / "o" / "w-full"
    head = (folder / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("x_est", "vz_est", "wind_x", "fx_drag", "yaw_ref_deg", "yaw_deg"):
        assert col in head
    m = json.loads((folder / "metrics.json").read_text())
    assert m["estimation_error_rms_m"] > 0 and m["heading_error_max_deg"] is not None
    # config.toml reruns the same conditions, bit for bit (but for the solver's timing)
    again = tmp_path / "again.toml"
    again.write_text((folder / "config.toml").read_text())
    quadmpc.run(again).save(tmp_path / "p")

    def table(path):
        rows = [r.split(",") for r in path.read_text().splitlines()]
        timing = {rows[0].index("qp_us"), rows[0].index("ctrl_us")}  # wall times differ
        return [[v for i, v in enumerate(r) if i not in timing] for r in rows]

    assert table(tmp_path / "p" / "w-full" / "timeseries.csv") == table(folder / "timeseries.csv")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[sensors]\nposition_noise_m = -0.01\n", r"sensors.position_noise_m must be >= 0"),
        ("[wind]\nturbulence = 'stormy'\n", r"wind.turbulence must be one of"),
        ("[vehicle]\nrotor_thrust_scale = [0, 1, 1, 1]\n", r"vehicle.rotor_thrust_scale\[0\]"),
        ("[vehicle]\ninertia_scale = 0\n", r"vehicle.inertia_scale\[0\] must be in"),
        ("[vehicle]\nmass_kg = -1\n", r"vehicle.mass_kg must be in"),
        ("[sensors]\nlatency_s = 0.0015\n", r"sensors.latency_s = 0.0015 s must be a whole"),
        ("[sensors]\nrate_hz = 300\n", r"sensors.rate_hz"),
        ("[estimator]\nkind = 'ekf'\n", r"estimator.kind must be one of"),
        (
            "[estimator]\nkind = 'kalman'\nattitude_lag_s = 5\n",
            r"^quadmpc: error: estimator.attitude_lag_s must be in \[0, 1\] s, got 5",
        ),
        ("[aero]\ndrag = [1, 2]\n", r"aero.drag must have 3 entries"),
        ("[wind]\nspeed = 3\n", r"\[wind\]: unknown key 'speed'"),
        ("[run]\nmode = 'ideal'\n[reference]\nshape = 'pulse'\nyaw_deg = 10\n", r"yaw_deg"),
        ("[reference]\nshape = 'pulse'\nyaw_deg = [0, 10]\n", r"reference.yaw_deg: a list needs"),
        ("[mpc]\nmass = 1e6\n", r"mpc.mass must be in \[0.01, 1000\] kg"),
        (
            "[estimator]\nkind = 'kalman'\naccel_noise_mps2 = 1e300\n",
            r"accel_noise_mps2 must be within",
        ),
        ("[sensors]\nposition_noise_m = 1e9\n", r"sensors.position_noise_m must be within \+-10 m"),
        ("[sensors]\nlatency_s = 100.0\n", r"sensors.latency_s must be within \+-1 s"),
        ("[wind]\nmean = [1000, 0, 0]\n", r"wind.mean must be within \+-100 m/s"),
        ("[mpc]\nfacets = 2\n", r"^quadmpc: error: mpc.facets must be in \[3, 64\]"),
        (
            "[[wind.gust]]\nt_start = 1\nduration = -1\namplitude = [1, 0, 0]\n",
            r"wind.gust\[0\]: wind.gust.duration must be > 0",
        ),
    ],
)
def test_bad_condition_values_exit_2_naming_the_key(text, match, tmp_path, capsys):
    import re

    toml = tmp_path / "bad.toml"
    toml.write_text("base = 'pulse'\nduration = 2.0\n" + text)
    assert main(["run", "--config", str(toml), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(match, err), err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


@pytest.mark.slow
def test_the_filter_bias_state_removes_the_offset_of_a_heavier_vehicle():
    """The filter's input is the MPC's command, computed for 1 kg; the vehicle is 1.2 kg. The
    bias state learns the difference; the two-state filter is pulled off by it."""
    sc = _with(
        scenarios.get("spiral"),
        vehicle=VehicleConfig(mass_kg=1.2),
        sensors=SensorConfig(position_noise_m=0.01, rate_hz=100.0),
        estimator=KalmanConfig(enabled=True),
    )
    res = run(sc, RunSettings(preview=True))
    m = compute(res)
    assert m["rms_error_settled_m"] < 0.03 and m["estimation_error_rms_m"] < 0.02
    plain = KalmanConfig(enabled=True, bias_drift_mps2=0.0, initial_bias_std_mps2=0.0)
    worse = compute(
        run(
            replace(sc, conditions=replace(sc.conditions, estimator=plain)),
            RunSettings(preview=True),
        )
    )
    assert worse["rms_error_settled_m"] > 5 * m["rms_error_settled_m"]


def test_the_readme_nees_study_file_is_valid_and_runs():
    """``docs/kalman_nees.toml`` (the README's NEES/tracking table) cannot rot: every run
    validates, and its first run reports the NEES (about 2) it tabulates."""
    from pathlib import Path

    from quadmpc.sim.studies import engine, runner, spec

    study = runner.load(str(Path(__file__).resolve().parents[2] / "docs" / "kalman_nees.toml"))
    assert study.total == 200 and "estimation_nees" in study.metrics
    assert study.grid["estimator.attitude_lag_s"] == [0.0, 0.04]
    assert 1.0 / RunSettings().gains.wn[0] == 0.04  # the grid's 0.04 is the default's lag
    specs = spec.expand(study)  # every run validated
    lagged = next(s for s in specs if s.factors["estimator.attitude_lag_s"] == 0.04)
    row = engine.execute(lagged)
    assert row["status"] == "ok" and 1.0 < row["metric.estimation_nees"] < 3.0
