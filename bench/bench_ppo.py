"""What Stable-Baselines3's PPO learns on ``quadmpc/Cascade-v0`` with the default reward.

Trains ``PPO("MlpPolicy", env)`` (SB3's default hyperparameters: n_steps 2048, batch 64,
10 epochs, lr 3e-4) for ``--steps`` environment steps on the spiral (thrust level, full mode,
the default :class:`~quadmpc.sim.envs.cascade_env.TrackingReward`), then flies one deterministic
episode of the trained policy, and the same episode with three fixed policies for scale: zero
thrust (the vehicle falls to the floor), hovering at the start (m g up), and the built-in MPC
through the env (the paper's controller: about the best return there is). Prints and writes
each policy's return, episode length (steps of 50 ms; 1200 is the whole 60 s spiral), status and
rms tracking error, with the training's wall time.

``--normalize`` wraps the env in gymnasium's ``RescaleAction`` to [-1, 1] and SB3's
``VecNormalize`` (observations and rewards), the usual set-up for PPO on continuous control.

Usage: python bench/bench_ppo.py [--steps N] [--seed S] [--normalize] [--alive-bonus B]
[--threads T] [--out FILE.json]
(needs the rl extra: pip install -e '.[gym,rl]')
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

import quadmpc.sim.envs  # noqa: F401  (registers the id)
from quadmpc.sim.control import builtin
from quadmpc.sim.control.interface import Observation, Reference, State
from quadmpc.sim.envs.cascade_env import OBS_LAYOUT, CascadeEnv, TrackingReward
from quadmpc.sim.run import parts

ID = "quadmpc/Cascade-v0"
KW: dict[str, Any] = {"scenario": "spiral", "level": "thrust", "mode": "full"}


def episode(env: CascadeEnv, policy: Any, seed: int = 0) -> dict[str, Any]:
    """One episode of ``policy(obs) -> action``: return, length, status, rms error."""
    obs, _ = env.reset(seed=seed)
    ret, n, errs = 0.0, 0, []
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs))
        ret, n = ret + r, n + 1
        errs.append(info["tracking_error_m"])
        if terminated or truncated:
            break
    return {
        "return": ret,
        "steps": n,
        "status": info["status"],
        "cause": info.get("diverged_cause") or info.get("error"),
        "rms_error_m": math.sqrt(float(np.mean(np.square(errs)))),
    }


def mpc_policy(env: CascadeEnv) -> Any:
    """The built-in MPC as a policy of the observation vector (no preview)."""
    ctrl = builtin.mpc()
    started = []

    def policy(vec: np.ndarray) -> np.ndarray:
        if not started:
            ctrl.reset(parts.run_info(env.sim.cfg, env.settings))
            started.append(True)
        L, N = OBS_LAYOUT, env.sim.cfg.N
        t = float(vec[L["t"]][0])
        ref = Reference(
            t=t + env.ts * np.arange(N + 1),
            position=np.broadcast_to(vec[L["reference_position"]], (N + 1, 3)),
            yaw=np.full(N + 1, vec[L["reference_yaw"]]),
        )
        st = State(
            position=vec[L["position"]],
            velocity=vec[L["velocity"]],
            quaternion=vec[L["quaternion"]],
            body_rates=vec[L["body_rates"]],
        )
        ob = Observation(t=t, state=st, reference=ref, limits=env.limits, period=env.period)
        return ctrl.update(ob).thrust

    return policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--normalize", action="store_true")
    ap.add_argument("--alive-bonus", type=float, default=None, help="TrackingReward alive_bonus")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: fastest here)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)  # PPO's small MLP: more threads only contend

    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import VecNormalize

    if args.alive_bonus is not None:
        KW["reward_fn"] = TrackingReward(alive_bonus=args.alive_bonus)
    wrapper = (lambda e: gymnasium.wrappers.RescaleAction(e, -1.0, 1.0)) if args.normalize else None
    venv = make_vec_env(ID, n_envs=1, seed=args.seed, env_kwargs=KW, wrapper_class=wrapper)
    if args.normalize:
        venv = VecNormalize(venv)
    model = PPO("MlpPolicy", venv, seed=args.seed, verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    wall = time.perf_counter() - t0
    mon = (venv.venv if args.normalize else venv).envs[0]
    while not isinstance(mon, Monitor):  # make_vec_env wraps Monitor, then wrapper_class
        mon = mon.env
    rewards, lengths = mon.get_episode_rewards(), mon.get_episode_lengths()

    env = CascadeEnv(**KW)
    if args.normalize:
        venv.training = False
        lo, hi = env.action_space.low, env.action_space.high

        def ppo(obs: np.ndarray) -> np.ndarray:
            a, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
            return lo + (np.clip(a, -1.0, 1.0) + 1.0) * (hi - lo) / 2.0
    else:

        def ppo(obs: np.ndarray) -> np.ndarray:
            return model.predict(obs, deterministic=True)[0]

    hover = np.array([0.0, 0.0, env.limits.hover_thrust])
    out = {
        "steps": args.steps,
        "seed": args.seed,
        "normalize": args.normalize,
        "alive_bonus": args.alive_bonus,
        "torch_threads": args.threads,
        "train_wall_s": wall,
        "train_episodes": len(rewards),
        "train_last10_return": float(np.mean(rewards[-10:])) if rewards else None,
        "train_last10_steps": float(np.mean(lengths[-10:])) if lengths else None,
        "ppo": episode(env, ppo, args.seed),
        "zero_thrust": episode(env, lambda o: np.zeros(3), args.seed),
        "hover": episode(env, lambda o: hover, args.seed),
        "mpc": episode(env, mpc_policy(env), args.seed),
        "machine": {
            "cpus": os.cpu_count(),
            "load": os.getloadavg(),
            "python": platform.python_version(),
        },
    }
    print(json.dumps(out, indent=2))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
