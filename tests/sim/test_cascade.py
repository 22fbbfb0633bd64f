"""The paper's claims in MuJoCo, both plant modes (Sec. 4; paper decisions 7-13)."""

import math

import numpy as np
import pytest

from quadmpc.errors import ConfigError
from quadmpc.mpc.constraints import thrust_pyramid
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.cascade import RunSettings, run
from quadmpc.sim.run.double_integrator import propagate
from quadmpc.sim.run.metrics import compute, tilt_deg

# make test, not make test-fast: closed-loop runs of whole scenarios
pytestmark = pytest.mark.slow

PAPER = ["pulse", "spiral", "spiral-printed", "abrupt"]


@pytest.fixture(scope="module")
def runs():
    out = {}
    for mode in ("ideal", "full"):
        for name in PAPER:
            out[(name, mode)] = run(scenarios.get(name), RunSettings(mode=mode))
        for sc in (*scenarios.sweep("sweep-N"), *scenarios.sweep("sweep-M")):
            if (sc.mpc.N, sc.mpc.M) != (70, 10):  # keyed as the sweeps' runs are named
                out[(f"pulse-N{sc.mpc.N}-M{sc.mpc.M}", mode)] = run(sc, RunSettings(mode=mode))
    out[("spiral-preview", "full")] = run(
        scenarios.spiral(), RunSettings(mode="full", preview=True)
    )
    return out


def test_commanded_thrust_never_leaves_the_set(runs):
    for key, r in runs.items():
        cfg = r.mpc_config
        Lambda, lam = thrust_pyramid(cfg.phi_max, cfg.f_min, cfg.f_max, cfg.facets)
        assert np.all(r.f_cmd @ Lambda.T <= lam + 1e-7), key
        f = np.linalg.norm(r.f_cmd, axis=1)
        assert tilt_deg(r.f_cmd).max() <= math.degrees(cfg.phi_max) + 1e-6, key
        assert f.min() >= cfg.f_min - 1e-7 and f.max() <= cfg.f_max + 1e-7, key
        assert r.qp_ok.all(), key
        m = compute(r)
        assert m["violations_cmd"]["count"] == 0 and m["solver_failures"] == 0, key


def test_full_mode_real_vehicle_stays_near_the_limits(runs):
    for key, r in runs.items():
        if key[1] != "full":
            continue
        cfg = r.mpc_config
        f = np.linalg.norm(r.f_act, axis=1)
        assert tilt_deg(r.f_act).max() <= math.degrees(cfg.phi_max) + 0.5, key
        assert f.min() >= cfg.f_min - 0.1 and f.max() <= cfg.f_max + 0.1, key
        # the real vehicle tilts: body z differs from world z whenever the command tilts
        assert tilt_deg(r.f_act).max() > 1.0, key


@pytest.mark.parametrize("mode", ["ideal", "full"])
def test_pulse_settles_within_1cm(runs, mode):
    r = runs[("pulse", mode)]
    ref = r.scenario.reference(r.t_phys)
    e = np.linalg.norm(r.pos - ref, axis=1)
    assert e[(r.t_phys > 9.5) & (r.t_phys < 11.0)].max() < 0.01
    assert e[r.t_phys > 19.0].max() < 0.01


@pytest.mark.parametrize("mode", ["ideal", "full"])
def test_pulse_horizon_claims(runs, mode):
    x = {
        n: runs[(("pulse" if n == 70 else f"pulse-N{n}-M10"), mode)].pos[:, 0] for n in (20, 70, 80)
    }
    assert np.abs(x[70] - x[80]).max() < 0.05  # N = 70 and N = 80 differ little
    assert x[20].max() > 1.05  # a short horizon overshoots the 1 m pulse
    assert x[70].max() < 1.01

    def rise(name):  # time to 90 % of the pulse
        r = runs[(name, mode)]
        return r.t_phys[np.argmax(r.pos[:, 0] >= 0.9)]

    t10, t3, t5 = rise("pulse"), rise("pulse-N70-M3"), rise("pulse-N70-M5")
    assert t10 < t3 and t10 < t5


@pytest.mark.parametrize("mode", ["ideal", "full"])
def test_abrupt_offset_free_and_saturation_after_40s(runs, mode):
    r = runs[("abrupt", mode)]
    cfg = r.mpc_config
    ref = r.scenario.reference(r.t_phys)
    e = np.linalg.norm(r.pos - ref, axis=1)
    assert e[(r.t_phys >= 38.0) & (r.t_phys < 40.0)].max() < 0.01  # 4 N rejected, no offset
    after = r.t >= 40.0
    tilt = tilt_deg(r.f_cmd[after])
    assert tilt.max() == pytest.approx(math.degrees(cfg.phi_max), abs=0.05)
    assert r.f_cmd[after, 2].min() == pytest.approx(cfg.f_min, abs=1e-6)
    # and both constraints hold throughout (commanded)
    assert tilt.max() <= math.degrees(cfg.phi_max) + 1e-6
    assert r.f_cmd[after, 2].min() >= cfg.f_min - 1e-7

    # "forcing the controller to saturate phi and f": both sit on their bounds together for a
    # while (at least 5 MPC periods), not just at one sample
    def longest(mask):
        best = cur = 0
        for v in mask:
            cur = cur + 1 if v else 0
            best = max(best, cur)
        return best

    on_tilt = tilt >= math.degrees(cfg.phi_max) - 0.05
    on_fmin = r.f_cmd[after, 2] <= cfg.f_min + 1e-6
    assert longest(on_tilt) >= 20
    assert longest(on_tilt & on_fmin) >= 5


def test_spiral_preview_full_mode_tracks_within_3cm(runs):
    r = runs[("spiral-preview", "full")]
    ref = r.scenario.reference(r.t_phys)
    e = np.linalg.norm(r.pos - ref, axis=1)
    sel = r.t_phys >= 20.0
    assert math.sqrt(np.mean(e[sel] ** 2)) < 0.03


def test_ideal_mode_matches_the_analytic_double_integrator(runs):
    """The same thrust sequence, integrated exactly (eq. 1), against MuJoCo's ideal plant."""
    for name in ("pulse", "abrupt", "spiral"):
        r = runs[(name, "ideal")]
        sc, cfg = r.scenario, r.mpc_config
        x = np.zeros(6)
        x[0::2] = sc.r0
        spm = round(cfg.ts / r.dt)
        worst = 0.0
        for k in range(r.t.size):
            for i in range(spm):
                n = k * spm + i
                worst = max(worst, np.abs(x[0::2] - r.pos[n]).max())
                # the paper's schedules switch on whole periods: the force at the step's time
                accel = (r.f_cmd[k] + np.asarray(sc.disturbance(n * r.dt))) / cfg.mass
                accel[2] -= cfg.g
                x = propagate(x, accel, r.dt)
        assert worst < 1e-6, (name, worst)


def test_metrics_come_from_physics_rate_signals(runs):
    r = runs[("abrupt", "full")]
    m = compute(r)
    spm = r.t_phys.size // r.t.size
    # the MPC-rate samples are a subset of the physics-rate ones: physics max >= sampled max
    assert m["max_tilt_act_deg"] >= tilt_deg(r.f_act[::spm]).max()
    # the physics-rate error peak is at least the MPC-rate one (a superset of samples)
    e_mpc = np.linalg.norm(r.x[:, 0::2] - r.r_d, axis=1)
    assert m["max_error_m"] >= e_mpc.max() - 1e-12
    assert r.t_phys.size == round(r.scenario.duration / r.dt)
    assert 0.0 <= m["mixer_saturated_s"] <= r.scenario.duration


@pytest.mark.parametrize("mode", ["ideal", "full"])
@pytest.mark.parametrize(("t_start", "t_end"), [(0.5, 0.7), (0.5004, 0.7004), (0.4996, 0.6996)])
def test_disturbance_acts_exactly_on_its_physics_steps(mode, t_start, t_end):
    """A 1 N push in +x acts on steps round(t_start/dt) <= n < round(t_end/dt), also when the
    times are off the MPC and physics grids: the vehicle's x acceleration shows exactly when."""
    sc = scenarios.Scenario(
        name="push",
        duration=2.0,
        r0=(0.0, 0.0, 1.0),
        reference=scenarios.Steps(((0.0, (0.0, 0.0, 1.0)),)),
        disturbances=(scenarios.ForceStep(t_start, (1.0, 0.0, 0.0), t_end),),
    )
    r = run(sc, RunSettings(mode=mode))
    assert r.pos[r.t_phys <= 0.5, 0].max() < 1e-12  # nothing before the push
    n0, n1 = round(t_start / r.dt), round(t_end / r.dt)
    assert (n0, n1) == (500, 700)
    # x velocity by finite differences: it gains 1 N / 1 kg * 0.2 s = 0.2 m/s from the push
    # (minus what the MPC, which reacts from 0.55 s on, takes back), and the push ends at n1
    v = np.diff(r.pos[:, 0]) / r.dt
    assert v[n0 + 40] == pytest.approx(0.04, rel=0.05)  # 40 ms of 1 m/s^2, before the MPC acts
    assert r.pos[:, 0].max() > 0.005
    # the force did end: at the end the MPC no longer leans against 1 N (it would, offset-free)
    assert abs(r.f_cmd[-1, 0]) < 0.3  # about 1 N if the push had stayed on
    assert abs(r.f_cmd[r.t >= 0.6][0, 0] + 1.0) < 0.9  # while it acted, the MPC pushed back


def test_rotor_lag_option_changes_the_response_but_keeps_limits():
    sc = scenarios.pulse()
    a = run(sc, RunSettings(mode="full"))
    b = run(sc, RunSettings(mode="full", rotor_lag_tau=0.03))
    assert np.abs(a.pos - b.pos).max() > 1e-4
    assert tilt_deg(b.f_act).max() <= math.degrees(sc.mpc.phi_max) + 0.5
    # the lagged rotors start at hover thrust: nothing moves before the pulse at 1 s
    before = b.t_phys < 1.0
    assert np.abs(b.pos[before] - np.array(sc.r0)).max() < 1e-6
    np.testing.assert_allclose(b.rotor[0], sc.mpc.mass * sc.mpc.g / 4, rtol=1e-9)


def test_plant_reset_hovers_with_and_without_lag():
    from quadmpc.sim.run.plant import Plant

    for tau in (None, 0.05):
        p = Plant(rotor_lag_tau=tau)
        p.reset((0.3, -0.2, 2.0))
        hover = p.params.mass * p.params.gravity / 4
        np.testing.assert_allclose(p.ctrl[list(p.params.actuator_ids)], hover, rtol=1e-12)
        p.step(500)
        np.testing.assert_allclose(p.position(), (0.3, -0.2, 2.0), atol=1e-9)
        np.testing.assert_allclose(p.rotor_thrusts(), hover, rtol=1e-9)
        np.testing.assert_allclose(p.velocity(), 0.0, atol=1e-9)
        np.testing.assert_allclose(p.body_rates(), 0.0, atol=1e-9)
        np.testing.assert_allclose(p.quaternion(), (1.0, 0.0, 0.0, 0.0), atol=1e-12)
        np.testing.assert_allclose(p.state(), (0.3, 0.0, -0.2, 0.0, 2.0, 0.0), atol=1e-9)


def test_rotor_lag_is_checked_against_the_physics_step_in_use():
    with pytest.raises(ConfigError, match="rotor_lag_tau"):
        run(
            scenarios.pulse(),
            RunSettings(mode="full", physics_dt=0.01, inner_dt=0.01, rotor_lag_tau=0.002),
        )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(mode="perfect"), "mode must be one of ideal, full"),
        (dict(inner_dt=0.003), r"Ts / inner_dt: 0.05 s must be a whole multiple of 0.003 s"),
        (dict(inner_dt=0.0015, physics_dt=0.001), "inner_dt / physics_dt"),
        (dict(inner_dt=0.0), r"inner_dt must be in \[1e-05, 0.05\] s"),
        (dict(solver="gurobi"), "solver must be one of piqp, daqp"),
    ],
)
def test_bad_run_settings(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        run(scenarios.pulse(), RunSettings(**kwargs))


def test_observer_sees_every_mpc_step_in_order():
    seen = []
    sc = scenarios.Scenario(
        name="obs",
        duration=1.0,
        r0=(0.0, 0.0, 1.0),
        reference=scenarios.Steps(((0.0, (0.5, 0.0, 1.0)),)),
    )
    r = run(sc, RunSettings(mode="full"), observer=seen.append)
    assert [s.k for s in seen] == list(range(r.t.size))
    np.testing.assert_allclose([s.t for s in seen], r.t)
    np.testing.assert_allclose(np.array([s.f_cmd for s in seen]), r.f_cmd)
    np.testing.assert_allclose(np.array([s.y_pred for s in seen]), r.y_pred)
    spm = r.t_phys.size // r.t.size
    np.testing.assert_allclose(np.array([s.quat for s in seen]), r.quat[::spm])
