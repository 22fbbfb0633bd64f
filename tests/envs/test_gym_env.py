"""quadmpc/Cascade-v0: gymnasium's checker, the MPC through the env against cascade.run, seeds,
the end of an episode, the real-limit info against metrics, vector envs, bad input."""

import dataclasses
import gc
import math
import re
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import quadmpc.sim.envs  # noqa: F401  (registers the id)
from quadmpc.errors import ConfigError
from quadmpc.sim.conditions.vehicle import VehicleConfig
from quadmpc.sim.control import builtin
from quadmpc.sim.control.interface import Observation, Reference, State
from quadmpc.sim.envs.cascade_env import OBS_LAYOUT, CascadeEnv
from quadmpc.sim.run import cascade, config_file, parts, scenarios
from quadmpc.sim.run.cascade import RunSettings
from quadmpc.sim.run.metrics import compute

# make test, not make test-fast: builds, make, the lock, the plugin, the env
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
ID = "quadmpc/Cascade-v0"


def short_spiral(duration: float = 4.0) -> scenarios.Scenario:
    return dataclasses.replace(scenarios.spiral(), duration=duration, settle_time=0.0)


def interface_observation(vec: np.ndarray, env: CascadeEnv) -> Observation:
    """The controller interface's Observation rebuilt from the documented vector layout only."""
    L = OBS_LAYOUT
    N = env.sim.cfg.N
    t = float(vec[L["t"]][0])
    now = vec[L["reference_position"]]
    if env.settings.preview:
        pos = np.vstack([now, vec[L["window"]].reshape(-1, 3)])
    else:
        pos = np.broadcast_to(now, (N + 1, 3))
    ref = Reference(
        t=t + env.ts * np.arange(N + 1), position=pos, yaw=np.full(N + 1, vec[L["reference_yaw"]])
    )
    state = State(
        position=vec[L["position"]],
        velocity=vec[L["velocity"]],
        quaternion=vec[L["quaternion"]],
        body_rates=vec[L["body_rates"]],
    )
    return Observation(t=t, state=state, reference=ref, limits=env.limits, period=env.period)


def fly_mpc(env: CascadeEnv, **reset_kw):
    """The built-in MPC as the agent: its ThrustCommand's thrust is the action of every step."""
    ctrl = builtin.mpc()
    vec, info = env.reset(**reset_kw)
    ctrl.reset(parts.run_info(env.sim.cfg, env.settings))
    vecs, rewards, infos = [vec], [], [info]
    while True:
        action = ctrl.update(interface_observation(vec, env)).thrust
        vec, reward, terminated, truncated, info = env.step(action)
        vecs.append(vec)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            return np.array(vecs), np.array(rewards), infos, terminated, truncated


# ------------------------------------------------------------------ the user's path
def test_readme_example_runs_in_a_fresh_interpreter(tmp_path):
    page = (ROOT / "docs" / "gym.md").read_text()
    (code,) = [b for b in re.findall(r"```python\n(.*?)```", page, flags=re.S) if ID in b]
    res = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    t, *rest = res.stdout.split()
    assert float(t) == pytest.approx(1.0)
    # hovering at the origin for 1 s: the error is |r_d(1 s)| of the helix
    # [2 cos 0.2t, -2 sin 0.2t, 0.3t + 1] (Fig. 7); the default reward of a step survived with
    # error e is 1 - e / (e + 1 m)
    e = np.linalg.norm([2 * math.cos(0.2), -2 * math.sin(0.2), 1.3])
    assert float(rest[-2]) == pytest.approx(1 - e / (e + 1), abs=2e-3)
    assert rest[-1] == "running"


# ------------------------------------------------------------------ gymnasium's checks
EXPECTED_WARNINGS = (
    "A Box observation space minimum value is -infinity",
    "A Box observation space maximum value is infinity",
    "For Box action spaces, we recommend using a symmetric and normalized space",
)


@pytest.mark.parametrize(
    "kw",
    [
        {"level": "thrust"},
        {"level": "attitude"},
        {"level": "thrust", "mode": "ideal", "preview": True, "window": 5},
    ],
    ids=["thrust", "attitude", "ideal-window"],
)
def test_check_env_passes_with_no_unexpected_warning(kw):
    env = gymnasium.make(ID, scenario=short_spiral(1.0), **kw)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    others = [
        str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED_WARNINGS)
    ]
    assert others == []  # e.g. an observation outside its space is only a warning
    env.close()


def test_spaces_follow_the_limits_and_the_layout():
    # the spiral flies the paper's FAST set: f_max 13 N (decision 10)
    env = gymnasium.make(ID, scenario="spiral", level="thrust", window=4)
    a = env.action_space
    assert a.shape == (3,) and a.dtype == np.float64
    assert a.low.tolist() == [-13.0, -13.0, 0.0] and a.high.tolist() == [13.0, 13.0, 13.0]
    o = env.observation_space
    assert o.shape == (24 + 3 * 4,)
    assert o.low[OBS_LAYOUT["quaternion"]].tolist() == [-1.0] * 4
    assert o.high[OBS_LAYOUT["t"]].tolist() == [60.0]
    att = gymnasium.make(ID, scenario="spiral", level="attitude")
    assert att.action_space.low.tolist() == [0.0, -1.0, -1.0, -1.0, -1.0]
    assert att.action_space.high.tolist() == [13.0, 1.0, 1.0, 1.0, 1.0]
    # the vector at reset against the interface's Observation it flattens
    vec, _ = env.reset(seed=0)
    ob = env.unwrapped.observation
    assert np.array_equal(vec[OBS_LAYOUT["position"]], ob.state.position)
    assert np.array_equal(vec[OBS_LAYOUT["reference_velocity"]], ob.reference.velocity[0])
    assert np.array_equal(vec[OBS_LAYOUT["reference_acceleration"]], ob.reference.acceleration[0])
    # the helix at t = 0: [2, 0, 1], v = [0, -0.4, 0.3], a = [-0.08, 0, 0]
    assert np.allclose(vec[OBS_LAYOUT["reference_position"]], [2.0, 0.0, 1.0])
    assert np.allclose(vec[OBS_LAYOUT["reference_velocity"]], [0.0, -0.4, 0.3])
    assert np.allclose(vec[OBS_LAYOUT["reference_acceleration"]], [-0.08, 0.0, 0.0])
    # without --preview the window repeats the command now (decision 4)
    assert np.array_equal(vec[OBS_LAYOUT["window"]], np.tile(vec[13:16], 4))
    for _ in range(10):
        vec, *_ = env.step(np.array([0.0, 0.0, 9.81]))
    t = vec[OBS_LAYOUT["t"]][0]
    assert t == pytest.approx(0.5)
    wt = 0.2 * t  # the helix's derivatives (R = 2 m, w = 0.2 rad/s, climb 0.3 m/s)
    v = [-0.4 * math.sin(wt), -0.4 * math.cos(wt), 0.3]
    acc = [-0.08 * math.cos(wt), 0.08 * math.sin(wt), 0.0]
    assert np.allclose(vec[OBS_LAYOUT["reference_velocity"]], v, atol=1e-12)
    assert np.allclose(vec[OBS_LAYOUT["reference_acceleration"]], acc, atol=1e-12)
    assert np.allclose(vec[13:16], [2 * math.cos(wt), -2 * math.sin(wt), 0.3 * t + 1.0])
    env.close()
    att.close()


# ------------------------------------------------------------ the MPC through the env
@pytest.mark.parametrize(
    "mode, preview", [("full", False), ("full", True), ("ideal", False)], ids=str
)
def test_mpc_through_the_env_flies_the_run_trajectory(mode, preview):
    sc = short_spiral(4.0)
    settings = RunSettings(mode=mode, preview=preview)
    N = sc.mpc.N
    env = gymnasium.make(ID, scenario=sc, settings=settings, window=N if preview else 0)
    vecs, rewards, infos, terminated, truncated = fly_mpc(env.unwrapped, seed=3)
    ref = cascade.run(sc, settings)
    got = env.unwrapped.result()
    K = ref.t.size
    assert ref.status == got.status == "ok" and truncated and not terminated
    assert len(rewards) == K == round(sc.duration / sc.mpc.ts)
    assert got.pos.shape == ref.pos.shape
    assert np.abs(got.pos - ref.pos).max() <= 1e-9  # the whole 1 kHz trajectory
    assert np.abs(vecs[:K, 0:3] - ref.x[:, 0::2]).max() <= 1e-9  # what the agent was shown
    assert np.abs(got.f_cmd - ref.f_cmd).max() <= 1e-9
    # the reward: 1 - e / (e + 1 m) with e the distance to the command at the end of each
    # step, here from the run's own 1 kHz positions (rows: the state at the start of each step)
    spm = round(sc.mpc.ts / ref.dt)
    n_end = spm * np.arange(1, K)
    err = np.linalg.norm(ref.pos[n_end] - sc.reference(ref.t_phys[n_end]), axis=1)
    assert np.abs(rewards[:-1] - (1 - err / (err + 1.0))).max() <= 1e-9
    assert infos[-1]["status"] == "ok" and infos[-1]["t"] == pytest.approx(sc.duration)
    assert vecs[-1][OBS_LAYOUT["t"]][0] == pytest.approx(sc.duration)  # the end, observed
    env.close()


CONDITIONS = """
base = "spiral"
duration = 3.0
settle_time = 0.0

[wind]
mean = [1.0, 0.5, 0.0]
turbulence = "light"
seed = 3

[sensors]
position_noise_m = 0.01
velocity_noise_mps = 0.02
attitude_noise_deg = 0.5
gyro_noise_radps = 0.01
seed = 5

[run]
inner_dt = 0.002
"""


def test_conditions_apply_and_the_reset_seed_drives_them(tmp_path):
    path = tmp_path / "gusty.toml"
    path.write_text(CONDITIONS)
    sc, keys = config_file.load(path)
    settings = config_file.make_settings(keys)
    env = gymnasium.make(ID, scenario=str(path)).unwrapped
    assert env.settings == settings and env.settings.inner_dt == 0.002  # the file's [run]

    # the file's own seeds: quadmpc run's flight, noise and wind included
    vecs, *_ = fly_mpc(env, options={"scenario_seeds": True})
    ref = cascade.run(sc, settings)
    assert np.abs(env.result().pos - ref.pos).max() <= 1e-9
    assert np.abs(vecs[:-1, 0:3] - ref.x_est[:, 0::2]).max() <= 1e-9  # the measured state
    assert np.abs(ref.x_est - ref.x).max() > 1e-3  # ... which is noisy

    # reset(seed=7): [wind] and [sensors] seeds from SeedSequence(7)'s two children
    wind_ss, sensors_ss = np.random.SeedSequence(7).spawn(2)
    seeds = {
        "wind": int(wind_ss.generate_state(1)[0]),
        "sensors": int(sensors_ss.generate_state(1)[0]),
    }
    vecs7, _, infos7, *_ = fly_mpc(env, seed=7)
    assert infos7[0]["seeds"] == seeds
    c = sc.conditions
    sc7 = dataclasses.replace(
        sc,
        conditions=dataclasses.replace(
            c,
            wind=dataclasses.replace(c.wind, seed=seeds["wind"]),
            sensors=dataclasses.replace(c.sensors, seed=seeds["sensors"]),
        ),
    )
    ref7 = cascade.run(sc7, settings)
    assert np.abs(env.result().pos - ref7.pos).max() <= 1e-9
    assert np.abs(ref7.pos - ref.pos).max() > 1e-4  # other seeds, another flight

    # the same seed, the same episode; another seed, another
    again, *_ = fly_mpc(env, seed=7)
    assert np.array_equal(again, vecs7)
    other, *_ = fly_mpc(env, seed=8)
    assert not np.array_equal(other[:, 0:3], vecs7[:, 0:3])
    env.close()


def test_unseeded_resets_continue_the_seeded_stream():
    sc = dataclasses.replace(
        short_spiral(1.0),
        conditions=dataclasses.replace(
            short_spiral().conditions,
            sensors=dataclasses.replace(
                short_spiral().conditions.sensors, position_noise_m=0.05, seed=0
            ),
        ),
    )

    def first_observations(env: CascadeEnv, seed: int) -> list[np.ndarray]:
        out = [env.reset(seed=seed)[0]]
        out += [env.reset()[0] for _ in range(2)]
        return out

    a = first_observations(CascadeEnv(sc), 11)
    b = first_observations(CascadeEnv(sc), 11)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], a[1]) and not np.array_equal(a[1], a[2])


# ------------------------------------------------------------------ the end of an episode
def test_truncated_at_the_duration_with_the_true_final_state():
    sc = short_spiral(1.0)
    env = CascadeEnv(sc)
    env.reset(seed=0)
    hover = np.array([0.0, 0.0, env.limits.hover_thrust])
    flags = []
    while True:
        vec, _, terminated, truncated, info = env.step(hover)
        flags.append((terminated, truncated))
        if terminated or truncated:
            break
    assert flags == [(False, False)] * 19 + [(False, True)]  # 1 s = 20 periods of 50 ms
    assert info["status"] == "ok" and info["t"] == 1.0
    assert np.array_equal(vec[0:3], env.sim.plant.position())
    with pytest.raises(RuntimeError, match="reset"):
        env.step(hover)


def test_terminated_when_the_vehicle_flips():
    env = CascadeEnv(short_spiral(3.0), level="attitude")
    env.reset(seed=0)
    upside_down = np.array([13.0, 0.0, 1.0, 0.0, 0.0])  # 180 deg about x
    for _ in range(60):
        vec, reward, terminated, truncated, info = env.step(upside_down)
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert info["status"] == "diverged" and "flipped" in info["diverged_cause"]
    assert env.result().status == "diverged"
    assert env.result().divergence.t == info["diverged_at_s"]
    assert math.isfinite(reward) and vec in env.observation_space


def test_terminated_on_a_refused_command():
    env = CascadeEnv(short_spiral(1.0))
    env.reset(seed=0)
    before, *_ = env.step(np.array([0.0, 0.0, 9.81]))
    vec, _, terminated, truncated, info = env.step(np.array([0.0, np.nan, 9.81]))
    assert terminated and not truncated
    assert np.array_equal(vec, before) and info["t"] == 0.05  # the run ended where it was
    assert info["status"] == "error" and "non-finite" in info["error"]
    assert env.result().status == "error"
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(3,\)"):
        env.step(np.zeros(5))


def test_reset_and_close_end_a_run_in_progress():
    env = CascadeEnv(short_spiral(2.0))
    env.reset(seed=0)
    hover = np.array([0.0, 0.0, 9.81])
    for _ in range(5):
        env.step(hover)
        assert gc.isenabled()  # the run pauses the collector only inside each step
    first = env.sim
    vec, info = env.reset()
    assert info["status"] == "running" and first.done and first.result().status == "error"
    assert "reset" in first.result().error and first.result().t.size == 5
    assert vec[OBS_LAYOUT["t"]][0] == 0.0 and env.sim is not first
    env.step(hover)
    env.close()
    assert env.sim.done and "closed" in env.sim.result().error
    env.close()  # twice is fine
    assert gc.isenabled()


# ------------------------------------------------------------ info: the real limits
WEAK = VehicleConfig(rotor_thrust_scale=(0.8, 1.0, 1.0, 1.0))  # [vehicle]: one worn rotor


@pytest.mark.parametrize(
    "kw, vehicle",
    [
        ({"level": "attitude"}, None),
        ({"level": "attitude", "rotor_lag_tau": 0.03}, None),
        ({"level": "attitude"}, WEAK),
        ({"mode": "ideal"}, None),
    ],
    ids=["full", "full-lag", "full-weak-rotor", "ideal"],
)
def test_step_violations_add_up_to_the_run_metrics(kw, vehicle):
    sc = short_spiral(2.0)
    if vehicle is not None:
        sc = dataclasses.replace(sc, conditions=dataclasses.replace(sc.conditions, vehicle=vehicle))
    env = CascadeEnv(sc, floor_z=-math.inf, **kw)  # the weak thrust sinks it below 1 m
    env.reset(seed=0)
    if env.level == "attitude":  # 20 deg about x, beyond phi_max = 12 deg, then level again
        h = math.radians(20.0) / 2
        tilted = np.array([10.5, math.cos(h), math.sin(h), 0.0, 0.0])
        level = np.array([9.81, 1.0, 0.0, 0.0, 0.0])
        weak = np.array([1.5, 1.0, 0.0, 0.0, 0.0])  # |f| < f_min = 2 N
        actions = [tilted] * 10 + [level] * 10 + [weak] * 4 + [level] * 16
    else:  # |f| = 13.6 N > f_max = 13 N (and tilted 17 deg) from the Box's corner
        actions = [np.array([4.0, 0.0, 13.0])] * 10 + [np.array([0.0, 0.0, 9.81])] * 30
    infos = [env.step(a)[-1] for a in actions]
    m = compute(env.result())["violations_act"]
    count = sum(i["violations"]["count"] for i in infos)
    assert count == m["count"] > 20
    worst_tilt = max(i["violations"]["worst_tilt_deg"] for i in infos)
    worst_f = max(i["violations"]["worst_thrust_N"] for i in infos)
    assert worst_tilt == pytest.approx(m["worst_tilt_deg"], abs=1e-9)
    assert worst_f == pytest.approx(m["worst_thrust_N"], abs=1e-9)
    assert worst_tilt > 4.0 and worst_f > 0.3  # both kinds of violation happened
    metrics = compute(env.result())
    assert max(i["real_thrust"]["max_tilt_deg"] for i in infos) == pytest.approx(
        metrics["max_tilt_act_deg"], abs=1e-9
    )
    assert min(i["real_thrust"]["min_N"] for i in infos) == pytest.approx(
        metrics["min_f_act_N"], abs=1e-9
    )


MENAGERIE_CF2 = Path(__file__).parents[1] / "data" / "menagerie_cf2" / "cf2.xml"


def test_a_body_wrench_vehicles_real_thrust_is_its_thrust_actuators():
    """Menagerie's cf2 (a body thrust and three body moments): the step's real thrust is the
    thrust actuator's force, as the run's own f_act, not the sum of the four commands (three of
    them are moments in [-1, 1])."""
    vehicle = VehicleConfig(model=str(MENAGERIE_CF2))
    sc = short_spiral(1.0)
    sc = dataclasses.replace(sc, conditions=dataclasses.replace(sc.conditions, vehicle=vehicle))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the file's notice on its moments' reach
        env = CascadeEnv(sc, level="attitude", floor_z=-math.inf)
        env.reset(seed=0)
    w = env.sim.plant.params.mass * env.sim.plant.params.gravity
    h = math.radians(10.0) / 2
    actions = [np.array([1.1 * w, math.cos(h), math.sin(h), 0.0, 0.0])] * 8
    actions += [np.array([0.8 * w, 1.0, 0.0, 0.0, 0.0])] * 8
    infos = [env.step(a)[-1] for a in actions]
    metrics = compute(env.result())
    assert max(i["real_thrust"]["max_N"] for i in infos) == pytest.approx(
        metrics["max_f_act_N"], abs=1e-12
    )
    assert min(i["real_thrust"]["min_N"] for i in infos) == pytest.approx(
        metrics["min_f_act_N"], abs=1e-12
    )
    assert metrics["max_f_act_N"] == pytest.approx(1.1 * w, rel=1e-6)  # commanded, not clipped


def test_reward_fn_replaces_the_reward_and_sees_the_clipped_action():
    seen = []

    def reward_fn(obs, action, info):
        seen.append((obs, action, info))
        return info["t"] + action[2]

    env = CascadeEnv(short_spiral(1.0), reward_fn=reward_fn)
    env.reset(seed=0)
    vec, reward, *_, info = env.step(np.array([0.0, 0.0, 100.0]))
    assert info["action_clipped"] and seen[0][1].tolist() == [0.0, 0.0, 13.0]
    assert reward == pytest.approx(0.05 + 13.0)
    assert np.array_equal(seen[0][0], vec)
    _, reward, *_, info = env.step(np.array([0.0, 0.0, 9.81]))
    assert not info["action_clipped"] and reward == pytest.approx(0.1 + 9.81)


# ------------------------------------------------------------------ vector environments
def test_sync_and_async_vector_envs_step_alike():
    kw = {"scenario": "spiral", "level": "thrust"}
    hover = np.tile([0.0, 0.2, 9.9], (2, 1))
    sync = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make(ID, **kw)] * 2)
    obs_s, _ = sync.reset(seed=[1, 2])
    steps_s = [sync.step(hover)[0] for _ in range(3)]
    sync.close()
    spec = f"quadmpc.sim.envs:{ID}"  # importable in a fresh (spawned) interpreter
    aenv = gymnasium.vector.AsyncVectorEnv(
        [lambda: gymnasium.make(spec, **kw)] * 2, context="spawn"
    )
    try:
        aenv.reset_async(seed=[1, 2])
        obs_a, _ = aenv.reset_wait(timeout=120)
        steps_a = []
        for _ in range(3):
            aenv.step_async(hover)
            steps_a.append(aenv.step_wait(timeout=60)[0])
    finally:
        aenv.close(terminate=True)
    assert obs_s.shape == (2, 24) and np.array_equal(obs_a, obs_s)
    assert all(np.array_equal(a, s) for a, s in zip(steps_a, steps_s, strict=True))
    assert steps_s[-1][0, 23] == pytest.approx(0.15)
    assert steps_s[-1][0, 4] > 0.0  # pushed along +y by the action


def test_vector_env_resets_episodes_that_end():
    sc = short_spiral(0.2)  # 4 steps
    envs = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make(ID, scenario=sc)] * 2)
    envs.reset(seed=[1, 2])
    actions = np.array([[0.0, 0.0, 9.81], [0.0, np.nan, 9.81]])  # the second is refused
    t, ends = [], []
    for _ in range(6):
        obs, _, terminated, truncated, info = envs.step(actions)
        t.append(obs[:, 23].tolist())
        ends.append((terminated.tolist(), truncated.tolist(), info["status"].tolist()))
    envs.close()
    assert [row[0] for row in t] == pytest.approx([0.05, 0.1, 0.15, 0.2, 0.0, 0.05])
    assert ends[3] == ([False, False], [True, False], ["ok", "running"])  # env 0: the duration
    assert ends[0][0] == [False, True] and ends[0][2][1] == "error"  # env 1: refused at once
    assert ends[1][2][1] == "running"  # ... and reset on the next step (next-step autoreset)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "kw, match",
    [
        ({"level": "rates"}, r"level must be one of thrust, attitude, got 'rates'"),
        ({"scenario": "spiral2"}, r"scenario must be one of pulse, spiral, .*got 'spiral2'"),
        ({"scenario": "missing.toml"}, r"scenario: no scenario file missing.toml"),
        ({"window": 71}, r"window must be an integer in \[0, N = 70\], got 71"),
        ({"window": -1}, r"window must be an integer in \[0, N = 70\], got -1"),
        ({"modes": "full"}, r"unknown option 'modes'; the run options are .*mode"),
        ({"mode": "fast"}, r"mode must be one of ideal, full, got 'fast'"),
        ({"reward_fn": 3}, r"reward_fn must be a callable"),
        ({"settings": {"mode": "full"}}, r"settings must be a RunSettings or None"),
    ],
    ids=[
        "level",
        "scenario-name",
        "scenario-file",
        "window-high",
        "window-low",
        "option",
        "mode",
        "reward_fn",
        "settings",
    ],
)
def test_bad_input_names_the_parameter(kw, match, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=match):
        gymnasium.make(ID, **kw)


def test_a_bad_scenario_file_names_its_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('base = "spiral"\n[wind]\nseed = -1\n')
    with pytest.raises(ConfigError, match=r"wind.seed must be an integer >= 0, got -1"):
        CascadeEnv(p)
    with pytest.raises(ConfigError, match=r"render_mode must be None or one of human, rgb_array"):
        CascadeEnv("pulse", render_mode="video")
    env = CascadeEnv("pulse")
    with pytest.raises(ConfigError, match=r"reset options: unknown key 'seeds'"):
        env.reset(options={"seeds": 1})


# ------------------------------------------------------------------ the floor
G = 9.81  # the shipped model's gravity [m/s^2]


@pytest.mark.parametrize("mode", ["full", "ideal"])
def test_zero_thrust_falls_to_the_floor_and_terminates_there(mode):
    """The spiral starts at rest at the origin, its command never below z = 1 m: the default
    floor is 1 m below the start. In free fall z(t) = -g t^2 / 2 passes -1 m at 0.452 s, so the
    step ending at 0.5 s (the 10th of 50 ms) is the first to end below it, at z = -1.226 m."""
    env = CascadeEnv(short_spiral(4.0), mode=mode)
    assert env.floor_z == -1.0
    env.reset(seed=0)
    steps = []
    while True:
        vec, reward, terminated, truncated, info = env.step(np.zeros(3))
        steps.append((terminated, truncated, reward))
        if terminated or truncated:
            break
    assert len(steps) == 10 and terminated and not truncated
    assert info["status"] == "diverged" and "floor" in info["diverged_cause"]
    assert info["t"] == pytest.approx(0.5) and info["diverged_at_s"] == pytest.approx(0.5)
    assert vec[OBS_LAYOUT["position"]][2] == pytest.approx(-G * 0.5**2 / 2, abs=1e-6)
    assert vec[OBS_LAYOUT["t"]][0] == pytest.approx(0.5)
    res = env.result()
    assert res.status == "diverged" and res.divergence.t == pytest.approx(0.5)
    assert res.t_phys.size == 500  # the run's logs end where the episode did
    assert reward < 0 < min(r for *_, r in steps[:-1])  # the crash is penalised


def test_the_floor_can_be_set_or_removed_and_is_checked():
    sc = short_spiral(1.0)
    env = CascadeEnv(sc, floor_z=-0.5)  # crossed at sqrt(2 * 0.5 / g) = 0.319 s: step 7
    env.reset(seed=0)
    n = 0
    while True:
        n += 1
        *_, terminated, truncated, info = env.step(np.zeros(3))
        if terminated or truncated:
            break
    assert n == 7 and info["status"] == "diverged" and info["t"] == pytest.approx(0.35)
    free = CascadeEnv(sc, floor_z=-math.inf)  # no floor: the 1 s episode runs to its end
    free.reset(seed=0)
    for _ in range(20):
        vec, _, terminated, truncated, info = free.step(np.zeros(3))
    assert truncated and not terminated and info["status"] == "ok"
    assert vec[2] == pytest.approx(-G / 2, abs=1e-6)  # fell 4.9 m in 1 s
    # the pulse hovers at 10 m: its floor is 9 m
    assert CascadeEnv("pulse").floor_z == 9.0
    for bad in (0.0, 1.0, math.nan, math.inf, "low", True):
        with pytest.raises(ConfigError, match=r"floor_z must be a height \[m\] below the start's"):
            CascadeEnv(sc, floor_z=bad)


# ------------------------------------------------------------------ non-finite actions
@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan], ids=["inf", "-inf", "nan"])
@pytest.mark.parametrize("level, index", [("thrust", 0), ("thrust", 2), ("attitude", 0),
                                          ("attitude", 3)])  # fmt: skip
def test_a_non_finite_action_terminates_the_episode(level, index, bad):
    env = CascadeEnv(short_spiral(1.0), level=level)
    env.reset(seed=0)
    good = np.array([0.0, 0.0, 9.81]) if level == "thrust" else np.array([9.81, 1.0, 0, 0, 0])
    before, *_ = env.step(good)
    action = good.copy()
    action[index] = bad
    vec, reward, terminated, truncated, info = env.step(action)
    assert terminated and not truncated
    assert info["status"] == "error" and "non-finite" in info["error"]
    assert np.array_equal(vec, before) and info["t"] == 0.05  # not flown
    assert reward < 0
    assert env.result().status == "error"


# ------------------------------------------------------------------ the default reward
def episode_return(env: CascadeEnv, policy) -> tuple[float, int, str]:
    env.reset(seed=0)
    total, n = 0.0, 0
    while True:
        _, r, terminated, truncated, info = env.step(policy())
        total, n = total + r, n + 1
        if terminated or truncated:
            return total, n, info["status"]


def test_hovering_pays_more_than_crashing_early_under_the_default_reward():
    """The whole spiral (60 s): hovering at the start never tracks (the helix climbs to 19 m
    away) but survives; falling (zero thrust) or flipping ends the episode in under a second.
    Surviving must pay more (with -||e|| per step, crashing early paid more: issue 24)."""
    env = CascadeEnv("spiral")
    hover = np.array([0.0, 0.0, env.limits.hover_thrust])
    r_hover, n_hover, s_hover = episode_return(env, lambda: hover)
    r_fall, n_fall, s_fall = episode_return(env, lambda: np.zeros(3))
    assert (n_hover, s_hover) == (1200, "ok") and s_fall == "diverged" and n_fall == 10
    att = CascadeEnv("spiral", level="attitude")
    r_flip, _, s_flip = episode_return(att, lambda: np.array([13.0, 0.0, 1.0, 0.0, 0.0]))
    assert s_flip == "diverged"
    assert r_hover > max(r_fall, r_flip)
    assert r_fall < 0 and r_flip < 0 < r_hover


def test_tracking_reward_is_bounded_and_checks_its_constants():
    from quadmpc.sim.envs.cascade_env import TrackingReward

    rw = TrackingReward()
    running = {"status": "running"}
    for e in (0.0, 0.5, 1.0, 10.0, 1e3):
        r = rw(np.zeros(24), np.zeros(3), {**running, "tracking_error_m": e})
        assert 0.0 < r <= 1.0 and r == pytest.approx(1.0 / (1.0 + e))
    assert rw(None, None, {"status": "ok", "tracking_error_m": 0.0}) == 1.0  # the last step
    for status in ("diverged", "error"):
        assert rw(None, None, {"status": status, "tracking_error_m": 0.0}) == -10.0
    custom = TrackingReward(alive_bonus=2.0, error_scale_m=0.5, termination_penalty=np.float64(3))
    assert custom(None, None, {**running, "tracking_error_m": 0.5}) == pytest.approx(1.5)
    assert custom.termination_penalty == 3.0
    for kw, match in [
        ({"alive_bonus": 0.5}, r"alive_bonus must be a finite number >= 1, got 0.5"),
        ({"alive_bonus": math.inf}, r"alive_bonus must be a finite number >= 1"),
        ({"error_scale_m": 0.0}, r"error_scale_m must be a length > 0 m, got 0.0"),
        ({"error_scale_m": "1"}, r"error_scale_m must be a length > 0 m"),
        ({"termination_penalty": -1.0}, r"termination_penalty must be a finite number >= 0"),
    ]:
        with pytest.raises(ConfigError, match=match):
            TrackingReward(**kw)


# ------------------------------------------------------------------ rendering
def test_rgb_array_renders_the_current_instant_without_changing_the_flight():
    from quadmpc.sim.output.recorder import REFERENCE_COLOR, TRAJECTORY_COLOR

    assert CascadeEnv.metadata["render_modes"] == ["human", "rgb_array"]
    env = gymnasium.make(ID, scenario=short_spiral(2.0), render_mode="rgb_array")
    assert env.metadata["render_fps"] == pytest.approx(20.0)  # one frame per 50 ms step
    assert "rgb_array" in env.metadata["render_modes"]
    plain = CascadeEnv(short_spiral(2.0))
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.render()  # (gymnasium's OrderEnforcing says so first: ResetNeeded)
    env.reset(seed=0)
    plain.reset(seed=0)
    first = env.render()
    assert first.shape == (480, 640, 3) and first.dtype == np.uint8
    push = np.array([1.0, 0.5, 11.0])
    for _ in range(20):
        vec, *_ = env.step(push)
        ref, *_ = plain.step(push)
        frame = env.render()
        assert np.array_equal(vec, ref)  # rendering does not touch the simulation
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    assert np.abs(frame.astype(int) - first.astype(int)).max() > 50  # the view moved

    def near(img, rgb, tol=45):
        target = np.array([round(255 * c) for c in rgb])
        return int((np.abs(img.astype(int) - target).max(axis=2) <= tol).sum())

    assert near(frame, REFERENCE_COLOR) > 50 and near(frame, TRAJECTORY_COLOR) > 50
    assert CascadeEnv(short_spiral(1.0)).render() is None  # no render mode
    env.close()
    env.close()


def test_check_env_renders_rgb_array():
    env = gymnasium.make(ID, scenario=short_spiral(1.0), render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    others = [
        str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED_WARNINGS)
    ]
    assert others == []
    env.close()


def test_human_mode_without_a_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ConfigError, match=r"render_mode='human' needs a display.*rgb_array"):
        gymnasium.make(ID, scenario="pulse", render_mode="human")
    env = gymnasium.make(ID, scenario="pulse")  # the modes it can show here: not "human"
    assert env.metadata["render_modes"] == ["rgb_array"]
    assert CascadeEnv.metadata["render_modes"] == ["human", "rgb_array"]


def test_human_mode_shows_every_step_in_mujocos_viewer(monkeypatch):
    """Where a display and MuJoCo's viewer exist (here a stand-in for mujoco.viewer, which needs
    glfw and a window): reset and every step show the simulated pose; close closes it."""
    import types

    import mujoco

    shown, opened = [], []

    class Viewer:
        def __init__(self, model, data):
            self.m, self.d, self.closed = model, data, False
            opened.append(self)

        def lock(self):
            import contextlib

            return contextlib.nullcontext()

        def is_running(self):
            return not self.closed

        def sync(self):
            shown.append(self.d.qpos[:3].copy())

        def close(self):
            self.closed = True

    fake = types.ModuleType("mujoco.viewer")
    fake.launch_passive = Viewer
    monkeypatch.setitem(sys.modules, "mujoco.viewer", fake)
    monkeypatch.setattr(mujoco, "viewer", fake, raising=False)
    monkeypatch.setenv("DISPLAY", ":99")
    env = gymnasium.make(ID, scenario=short_spiral(1.0), render_mode="human")
    assert env.metadata["render_modes"] == ["human", "rgb_array"]
    env.reset(seed=0)
    positions = []
    for _ in range(3):
        vec, *_ = env.step(np.array([0.5, 0.0, 11.0]))
        positions.append(vec[0:3])
    assert len(shown) == 4 and np.array_equal(shown[0], [0.0, 0.0, 0.0])
    assert all(np.array_equal(a, b) for a, b in zip(shown[1:], positions, strict=True))
    assert env.render() is None and len(shown) == 5
    env.reset(seed=1)  # a new episode's model: a new window, the old one closed
    assert len(opened) == 2 and opened[0].closed and not opened[1].closed
    env.close()
    assert opened[1].closed
