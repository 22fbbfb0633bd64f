"""Stable-Baselines3 on quadmpc/Cascade-v0, as its users call it: SB3's own env checker,
``make_vec_env`` with two environments and a short PPO run from the id (SB3 creates each env
with ``render_mode="rgb_array"`` and falls back only on ``TypeError``).

SB3 and torch come with the ``rl`` extra, which ``make test`` installs. Under CI (``CI=true``) a
missing SB3 FAILS these tests: they never pass by skipping.
"""

from __future__ import annotations

import dataclasses
import os
import warnings

import gymnasium
import numpy as np
import pytest

import quadmpc.sim.envs  # noqa: F401  (registers the id)
from quadmpc.sim.run import scenarios

try:
    import stable_baselines3  # noqa: F401
    import torch
except ModuleNotFoundError as exc:
    if os.environ.get("CI"):
        raise RuntimeError(
            f"{exc.name} is missing on CI: `make test` installs the rl extra (.[test,rl])"
        ) from None
    pytest.skip(f"needs the rl extra ({exc.name}): pip install -e '.[rl]'", allow_module_level=True)

from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.env_util import make_vec_env

# make test, not make test-fast: builds, make, the lock, the plugin, the env
pytestmark = pytest.mark.slow

ID = "quadmpc/Cascade-v0"
SHORT = dataclasses.replace(scenarios.spiral(), duration=2.0, settle_time=0.0)  # 40 steps

# SB3's checker recommends a symmetric, normalised float32 Box for the action (the env's is in
# N, from the limits, float64 as the simulation) and warns about the unbounded observations:
# documented choices (gymnasium's RescaleAction / SB3's VecNormalize adapt them)
EXPECTED = ("symmetric and normalized", "np.float32", "unbounded", "infinity")


@pytest.fixture(autouse=True)
def _one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # PPO's small MLP on a loaded 2-core machine: threads only contend
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("level", ["thrust", "attitude"])
def test_sb3_check_env_passes(level):
    env = gymnasium.make(ID, scenario=SHORT, level=level, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, warn=True, skip_render_check=False)
    others = [str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED)]
    assert others == []
    env.close()


def test_make_vec_env_with_two_envs_steps_and_renders():
    venv = make_vec_env(ID, n_envs=2, seed=3, env_kwargs={"scenario": SHORT})
    try:
        obs = venv.reset()
        assert obs.shape == (2, 24)
        assert venv.render_mode == "rgb_array"  # what SB3 asked each env for
        hover = np.array([[0.0, 0.0, 9.81], [0.0, 0.0, 0.0]])  # the second falls
        dones = []
        for _ in range(12):
            obs, rewards, done, _ = venv.step(hover)
            dones.append(done.tolist())
        # the falling one reaches the floor (1 m below the start) at its 10th step, 0.5 s,
        # and is reset by the VecEnv; the hovering one flies on
        assert [d[1] for d in dones].index(True) == 9 and not any(d[0] for d in dones)
        assert rewards[0] > 0
        frames = venv.get_images()
        assert [f.shape for f in frames] == [(480, 640, 3)] * 2
        assert all(f.dtype == np.uint8 for f in frames)
    finally:
        venv.close()


def test_a_short_ppo_run_from_the_id_runs_to_the_end():
    """PPO("MlpPolicy", id): SB3 makes the env itself (render_mode "rgb_array"); 512 steps in
    4 rollouts of 128 (pytest-timeout's 600 s bounds a hang; no wall-clock assertion)."""
    model = PPO(
        "MlpPolicy", ID, n_steps=128, batch_size=64, n_epochs=2, seed=0, device="cpu", verbose=0
    )
    model.learn(total_timesteps=512)
    assert model.num_timesteps == 512
    env = model.get_env()
    obs = env.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1, 3) and np.all(np.isfinite(action))
    env.close()
