"""``quadmpc/Cascade-v0``: the closed loop of Figure 1 with the outer loop left to an agent.

One :meth:`CascadeEnv.step` is one period of the outer controller (the scenario's Ts = 50 ms for
the paper's MPC): the action is held as the command of that period while the inner MRP loop,
the mixer and MuJoCo run underneath at their own rates, exactly as
:func:`quadmpc.sim.run.cascade.run` flies its controller (both drive a
:class:`~quadmpc.sim.run.simulation.Simulation`). Every condition of the scenario applies (vehicle
mismatch, wind, drag, sensors, the filter); the observation is what a controller would be told
(:class:`~quadmpc.sim.control.interface.Observation`), flattened.

Action (``level``), world frame, SI units, bounds from the run's limits
(:class:`~quadmpc.sim.control.interface.Limits`, the scenario's ``[mpc]`` set):

- ``"thrust"``: the thrust vector f [N], Box(3), ``[-f_max, f_max]`` in x and y and
  ``[0, f_max]`` in z; flown through the paper's set-point (Sec. 3.4, eq. 45-48) as a
  :class:`~quadmpc.sim.control.interface.ThrustCommand` (heading: the scenario's).
- ``"attitude"``: collective thrust [N] in ``[0, f_max]`` and the attitude set-point
  quaternion (w, x, y, z), each in ``[-1, 1]``, Box(5); the loop normalises the quaternion
  (an :class:`~quadmpc.sim.control.interface.AttitudeCommand`).

An action outside the Box is clipped to it (``info["action_clipped"]``); a non-finite one (NaN
or +-inf in any entry, which is not clipped) or a zero quaternion is a command the loop
refuses: the episode terminates with status ``"error"``.

Observation: float64, shape ``(24 + 3 window,)``, laid out as :data:`OBS_LAYOUT` says::

    [0:3]    position [m]            the state the controller sees: the true state, or the
    [3:6]    velocity [m/s]          measurement / the Kalman estimate with [sensors] /
    [6:10]   quaternion w x y z      [estimator]; quaternion body -> world, body rates in the
    [10:13]  body rates [rad/s]      body frame (the onboard, noisy ones with sensor noise)
    [13:16]  reference position r_d(t) [m]
    [16:19]  reference velocity [m/s]       (0 between the jumps of a step reference)
    [19:22]  reference acceleration [m/s^2]
    [22]     reference heading psi_d(t) [rad] (0 without [reference] yaw_deg)
    [23]     t [s]
    [24:]    the preview window's positions r_d(t + i Ts), i = 1..window, row after row
             (without ``preview`` the window repeats r_d(t), the paper's [r_d]_N)

The quaternion is bounded by [-1, 1], t by [0, duration], the rest is unbounded. The last
observation of an episode (after the final step, when no command follows) is the true state
at the end (a diverged vehicle's last finite observation if the state is no longer finite).

Reward (:class:`TrackingReward`, the default ``reward_fn``): with e = ``||p(t') - r_d(t')||``
[m] for the step from t to t' = t + period (the true position of the body origin at the end of
the step against the command then: the tracking error that :mod:`quadmpc.sim.run.metrics`
takes its rms of), a step the vehicle survives earns ``alive_bonus - e / (e + error_scale_m)``
(1 - e / (e + 1 m) by default: 1 on the reference, 0.5 at 1 m, above 0 however far), and the
step that terminates the episode earns ``-termination_penalty`` (-10). Every surviving step
pays more than 0 and the end of an episode by a crash pays less, so surviving always pays more
than crashing. ``reward_fn(obs, action, info) -> float`` replaces it (``obs`` the new
observation, ``action`` the one applied after clipping, ``info`` the step's info, which holds
the tracking error as ``tracking_error_m``).

``terminated``: the vehicle diverged (flipped, left the 1 km box, MuJoCo's instability, or went
below the floor: status ``"diverged"``) or the loop refused the command (status ``"error"``);
``truncated``: the scenario's duration is reached. The floor (``floor_z``, world z [m]) is by
default :data:`FLOOR_CLEARANCE_M` below the lowest of the start and the command over the
episode (-1 m for the spiral, which starts at the origin); it is tested on the true position at
the end of every step. ``info``:

- ``t`` [s] the new observation's time; ``status`` ``"running"``, then at the end ``"ok"``,
  ``"diverged"`` or ``"error"`` (:attr:`RunResult.status`), with ``error``,
  ``diverged_at_s`` and ``diverged_cause`` on that last step;
- ``tracking_error_m``, ``action_clipped``;
- ``real_thrust``: over the physics steps of the period, the largest tilt [deg] of the real
  thrust (what the rotors produce along the real body z; in ideal mode the applied force) and
  its smallest and largest magnitude [N] (None over a period with no physics step);
- ``violations``: how many physics steps of the period broke the limits of Problem 1 with the
  real thrust (tilt > phi_max, |f| < f_min or |f| > f_max, with metrics' round-off allowance)
  and by how much at worst: the ``violations_act`` entry of ``metrics.json`` for one period
  (the counts of an episode add up to it).

These are read from the loop's physics-rate logs (``Simulation.loop``: ``qlog``, ``flog``,
``laglog``), the ones :meth:`RunResult` is built from. ``reset(seed=s)`` draws the seeds of the
scenario's random streams, ``[wind] seed`` and ``[sensors] seed``, from
``numpy.random.SeedSequence(s)`` (its two spawned children); a reset without a seed takes the
next ones from the environment's generator (seeded by the last seed given), and
``reset(options={"scenario_seeds": True})`` keeps the scenario's own (what ``quadmpc run``
flies). The same seed gives the same episode, bit for bit.

:meth:`CascadeEnv.result` returns the episode's :class:`~quadmpc.sim.run.result.RunResult`
(for :func:`quadmpc.sim.run.metrics.compute`, the Rerun recorder, the figure writers).

Rendering (``render_mode``, Gymnasium's ``metadata["render_modes"]``; ``render_fps`` is 1 /
period, 20 for Ts = 50 ms): ``"rgb_array"``: ``render()`` returns the current instant as a
(480, 640, 3) uint8 RGB frame drawn as ``quadmpc run --video`` draws its frames
(:class:`quadmpc.sim.output.video.FrameRenderer`: the vehicle, the reference path, the path
flown so far), with MuJoCo's offscreen renderer (``MUJOCO_GL=egl`` renders on the CPU without a
display; importing :mod:`quadmpc.sim.envs` sets it on Linux unless it is set or MuJoCo is
already imported). The OpenGL context is made at the first ``render()``, so an environment
that is never rendered (Stable-Baselines3 asks for ``"rgb_array"`` by default) needs none.
``"human"``: MuJoCo's viewer window (``mujoco.viewer.launch_passive``), updated by every
``step`` and ``render()``; it needs a display (``DISPLAY`` or ``WAYLAND_DISPLAY``) and MuJoCo's
viewer (``glfw``: ``pip install mujoco``), and the environment refuses the mode at construction
with a one-line error naming what is missing (:func:`human_unavailable`). The class's
``metadata["render_modes"]`` lists both; an instance's lists the modes this machine can show
(``"human"`` only where it can), the ones gymnasium's ``check_env`` tries.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import numbers
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from quadmpc.errors import ConfigError
from quadmpc.sim.control.interface import (
    AttitudeCommand,
    Limits,
    Observation,
    ThrustCommand,
)
from quadmpc.sim.run import config_file, scenarios
from quadmpc.sim.run.metrics import THRUST_TOL_N, TILT_TOL_DEG
from quadmpc.sim.run.plant import BOX_M
from quadmpc.sim.run.result import RunResult
from quadmpc.sim.run.scenarios import Scenario
from quadmpc.sim.run.settings import RunSettings
from quadmpc.sim.run.simulation import Simulation
from quadmpc.sim.run.validate import validate

__all__ = [
    "FLOOR_CLEARANCE_M",
    "LEVELS",
    "OBS_LAYOUT",
    "RENDER_MODES",
    "CascadeEnv",
    "RewardFn",
    "TrackingReward",
    "human_unavailable",
]

LEVELS = ("thrust", "attitude")
"""Action levels: a world-frame thrust vector, or collective thrust + attitude quaternion."""

OBS_LAYOUT: dict[str, slice] = {
    "position": slice(0, 3),
    "velocity": slice(3, 6),
    "quaternion": slice(6, 10),
    "body_rates": slice(10, 13),
    "reference_position": slice(13, 16),
    "reference_velocity": slice(16, 19),
    "reference_acceleration": slice(19, 22),
    "reference_yaw": slice(22, 23),
    "t": slice(23, 24),
    "window": slice(24, None),
}
"""Where each piece of the observation sits (module docstring); ``window`` holds
``window`` rows of 3 positions."""

_BASE = 24  # entries before the window

RewardFn = Callable[[np.ndarray, np.ndarray, dict[str, Any]], float]
"""``reward_fn(obs, action, info) -> float``."""

_RUN_OPTIONS = frozenset(f.name for f in dataclasses.fields(RunSettings))

RENDER_MODES = ("human", "rgb_array")
"""``render_mode`` values (module docstring)."""

FLOOR_CLEARANCE_M = 1.0
"""How far [m] the default floor lies below the lowest of the start and the command."""

_TERMINAL = frozenset({"diverged", "error"})


def _real(name: str, v: object, lo: float, allowed: str) -> float:
    """``v`` as a float >= ``lo`` and finite, else a ConfigError naming ``name``."""
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (math.isfinite(v) and v >= lo):
        raise ConfigError(f"{name} must be {allowed}, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class TrackingReward:
    """The default reward (module docstring): a bonus for every step survived, less a bounded
    tracking cost, and a penalty for the step that ends the episode by a crash.

    Parameters
    ----------
    alive_bonus
        Earned by every step the vehicle survives, >= 1: the tracking cost is below 1, so a
        surviving step always earns more than 0.
    error_scale_m
        The tracking error [m] that costs half the bonus's unit: e / (e + error_scale_m), > 0.
    termination_penalty
        Paid (as ``-termination_penalty``) by the step that terminates the episode (status
        ``"diverged"`` or ``"error"``), >= 0.
    """

    alive_bonus: float = 1.0
    error_scale_m: float = 1.0
    termination_penalty: float = 10.0

    def __post_init__(self) -> None:
        for name, lo, allowed in (
            ("alive_bonus", 1.0, "a finite number >= 1"),
            ("termination_penalty", 0.0, "a finite number >= 0"),
        ):
            object.__setattr__(
                self, name, _real(f"TrackingReward {name}", getattr(self, name), lo, allowed)
            )
        e = self.error_scale_m
        if _real("TrackingReward error_scale_m", e, 0.0, "a length > 0 m") <= 0.0:
            raise ConfigError(f"TrackingReward error_scale_m must be a length > 0 m, got {e!r}")
        object.__setattr__(self, "error_scale_m", float(e))

    def __call__(self, obs: np.ndarray, action: np.ndarray, info: Mapping[str, Any]) -> float:
        """The step's reward from ``info``'s ``status`` and ``tracking_error_m``."""
        if info["status"] in _TERMINAL:
            return -self.termination_penalty
        e = info["tracking_error_m"]
        return self.alive_bonus - e / (e + self.error_scale_m)


def load_scenario(scenario: object) -> tuple[Scenario, dict[str, Any]]:
    """A scenario and the ``[run]`` / ``[attitude]`` keys its file gives (none for a built-in
    name or a :class:`Scenario`): ``scenario`` a paper scenario's name (``"spiral"``), a
    scenario file (``.toml``, as ``quadmpc run --config``) or a Scenario."""
    if isinstance(scenario, Scenario):
        return scenario, {}
    if isinstance(scenario, str) and scenario in scenarios.SCENARIOS:
        return scenarios.get(scenario), {}
    if isinstance(scenario, str | PathLike):
        path = Path(scenario)
        if path.suffix == ".toml" or path.exists():
            if not path.is_file():
                raise ConfigError(f"scenario: no scenario file {path}")
            return config_file.load(path)
    names = ", ".join(scenarios.SCENARIOS)
    raise ConfigError(
        f"scenario must be one of {names}, a scenario file (.toml) or a Scenario, got {scenario!r}"
    )


def _settings(
    base: RunSettings | None, file_keys: Mapping[str, Any], options: Mapping[str, Any]
) -> RunSettings:
    """The run's settings: ``base`` when given (else the scenario file's ``[run]`` keys), with
    ``options`` (RunSettings fields given as keywords) on top."""
    unknown = sorted(set(options) - _RUN_OPTIONS)
    if unknown:
        raise ConfigError(
            f"CascadeEnv: unknown option {unknown[0]!r}; the run options are "
            f"{', '.join(sorted(_RUN_OPTIONS))} (RunSettings fields)"
        )
    if base is None:
        return config_file.make_settings({**file_keys, **options})
    if not isinstance(base, RunSettings):
        raise ConfigError(f"settings must be a RunSettings or None, got {type(base).__name__}")
    return dataclasses.replace(base, **options) if options else base


def _seeded(sc: Scenario, wind_seed: int, sensors_seed: int) -> Scenario:
    """``sc`` with its random streams' seeds replaced (``[wind] seed``, ``[sensors] seed``)."""
    c = sc.conditions
    if c.wind.seed == wind_seed and c.sensors.seed == sensors_seed:
        return sc
    conditions = dataclasses.replace(
        c,
        wind=dataclasses.replace(c.wind, seed=wind_seed),
        sensors=dataclasses.replace(c.sensors, seed=sensors_seed),
    )
    return dataclasses.replace(sc, conditions=conditions)


def human_unavailable() -> str | None:
    """Why render_mode ``"human"`` cannot open MuJoCo's viewer here (one line), or None.

    Checked before the viewer is opened: without a display, ``mujoco.viewer.launch_passive``
    ends the whole process (it cannot be caught)."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return (
            "render_mode='human' needs a display, and neither DISPLAY nor WAYLAND_DISPLAY is "
            "set; use render_mode='rgb_array' (frames as arrays, no display needed)"
        )
    try:
        # imported on use, for import cost: mujoco
        import mujoco.viewer  # noqa: F401  (needs glfw, which mujoco-core does not install)
    except ImportError as exc:
        return (
            f"render_mode='human' needs MuJoCo's viewer ({exc}): pip install mujoco; or use "
            "render_mode='rgb_array'"
        )
    return None


class CascadeEnv(gymnasium.Env):
    """The MuJoCo cascade stepped one outer-loop period at a time (module docstring).

    Parameters
    ----------
    scenario : str, path or Scenario
        A paper scenario's name (``"spiral"``, ``"pulse"``, ...), a scenario file (its
        ``[run]`` and ``[attitude]`` tables give the settings, its conditions apply), or a
        :class:`~quadmpc.sim.run.scenarios.Scenario`.
    level : {"thrust", "attitude"}
        What an action is (module docstring).
    settings : RunSettings or None
        How the scenario is run (mode, preview, inner loop, rotor lag, ...); None: the
        scenario file's ``[run]`` keys, else RunSettings' defaults (full mode, no preview).
        The step period is the period of ``settings.controller`` (Ts for the default
        ``"mpc"``): the agent takes that controller's place.
    window : int
        Preview rows (positions r_d(t + i Ts), i = 1..window) in the observation, 0..N (the
        scenario's horizon).
    reward_fn : callable or None
        ``reward_fn(obs, action, info) -> float`` instead of :class:`TrackingReward`'s default
        (``TrackingReward(termination_penalty=...)`` changes its constants).
    render_mode : {None, "rgb_array", "human"}
        What ``render()`` does (module docstring). A whole episode is also recorded with
        ``quadmpc.sim.output.recorder.record(env.unwrapped.result(), path)``.
    floor_z : float or None
        The floor's height [m] (world z): the episode terminates (status ``"diverged"``) at
        the end of the step that leaves the vehicle below it. Below the start's z; ``-inf``:
        no floor; None: :data:`FLOOR_CLEARANCE_M` below the lowest of the start and the command.
    **run_options
        RunSettings fields as keywords (``mode="ideal"``, ``preview=True``, ...), applied on
        top of ``settings`` or the file's keys.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 20}  # noqa: RUF012 (gymnasium's)

    def __init__(
        self,
        scenario: str | PathLike[str] | Scenario = "spiral",
        level: str = "thrust",
        settings: RunSettings | None = None,
        window: int = 0,
        reward_fn: RewardFn | None = None,
        render_mode: str | None = None,
        floor_z: float | None = None,
        **run_options: Any,
    ) -> None:
        if level not in LEVELS:
            raise ConfigError(f"level must be one of {', '.join(LEVELS)}, got {level!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ConfigError(
                f"render_mode must be None or one of {', '.join(RENDER_MODES)}, got {render_mode!r}"
            )
        no_human = human_unavailable()
        if render_mode == "human" and no_human is not None:
            raise ConfigError(no_human)
        if reward_fn is not None and not callable(reward_fn):
            raise ConfigError(
                f"reward_fn must be a callable (obs, action, info) -> float, got {reward_fn!r}"
            )
        sc, file_keys = load_scenario(scenario)
        self.settings = _settings(settings, file_keys, run_options)
        plan = validate(sc, self.settings)  # a configuration the run refuses fails here
        # every episode flies this plan (its seeds are drawn per episode; they change no part
        # of it: the vehicle, the MPC's settings and limits, the step counts)
        self._plan = plan._replace(controller=None)  # the agent is the controller
        cfg = plan.cfg
        if isinstance(window, bool) or not isinstance(window, int) or not 0 <= window <= cfg.N:
            raise ConfigError(f"window must be an integer in [0, N = {cfg.N}], got {window!r}")
        self.scenario, self.level, self.window = sc, level, window
        self.reward_fn: RewardFn = TrackingReward() if reward_fn is None else reward_fn
        self.render_mode = render_mode
        self.limits = Limits(
            mass=cfg.mass, g=cfg.g, f_min=cfg.f_min, f_max=cfg.f_max, phi_max=cfg.phi_max
        )
        self.dt, self.cpp = plan.dt, plan.cpp
        self.period = plan.cpp * plan.dt
        """The step's period [s] (the outer controller's)."""
        self.ts = cfg.ts
        # this instance's modes: those this machine can show (check_env tries each)
        modes = [m for m in RENDER_MODES if m != "human" or no_human is None]
        self.metadata = {
            **type(self).metadata,
            "render_modes": modes,
            "render_fps": 1 / self.period,
        }
        f_max = cfg.f_max
        if level == "thrust":
            low, high = [-f_max, -f_max, 0.0], [f_max, f_max, f_max]
        else:
            low, high = [0.0, -1.0, -1.0, -1.0, -1.0], [f_max, 1.0, 1.0, 1.0, 1.0]
        self.action_space = spaces.Box(np.array(low), np.array(high), dtype=np.float64)
        n = _BASE + 3 * window
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        lo[OBS_LAYOUT["quaternion"]], hi[OBS_LAYOUT["quaternion"]] = -1.0, 1.0
        lo[OBS_LAYOUT["t"]], hi[OBS_LAYOUT["t"]] = 0.0, sc.duration
        self.observation_space = spaces.Box(lo, hi, dtype=np.float64)
        self._box = list(zip(low, high, strict=True))
        self._cos_tilt_tol = math.cos(math.radians(math.degrees(cfg.phi_max) + TILT_TOL_DEG))
        # the reference's derivatives at every controller step (the times the loop samples)
        n_ticks = -(-plan.K * plan.spm // plan.cpp)
        sp = sc.reference.setpoint(self.period * np.arange(n_ticks))
        self._tick_v, self._tick_a = sp.velocity.tolist(), sp.acceleration.tolist()
        z0 = sc.r0[2]
        if floor_z is None:
            floor_z = min(z0, float(sp.position[:, 2].min())) - FLOOR_CLEARANCE_M
        elif (
            isinstance(floor_z, bool)
            or not isinstance(floor_z, numbers.Real)
            or math.isnan(floor_z)
            or floor_z == math.inf
            or floor_z >= z0
        ):
            raise ConfigError(
                f"floor_z must be a height [m] below the start's z = {z0:g} m (-inf: no floor), "
                f"got {floor_z!r}"
            )
        self.floor_z = float(floor_z)
        """The floor's height [m] (world z)."""
        self._ref_path: np.ndarray | None = None  # the reference drawn by render()
        self._frames: Any = None  # the FrameRenderer, made at the first rgb_array render()
        self._viewer: Any = None  # MuJoCo's passive viewer (render_mode "human")
        self._viewer_model: Any = None  # the model it shows (a new episode's is another)
        self.sim: Simulation | None = None
        """The episode's Simulation (None before the first reset)."""
        self.observation: Observation | None = None
        """The controller interface's observation behind the last vector (None at the end)."""
        self._vec: np.ndarray | None = None
        self._episode: Scenario = sc
        self._running = False
        self._t_obs = 0.0
        self._scale = (1.0, 1.0, 1.0, 1.0)  # [vehicle] rotor_thrust_scale

    # ------------------------------------------------------------------ episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """A new episode (a run in progress is ended first): the first observation, and info
        with ``t``, ``status`` and the episode's ``seeds`` (``wind``, ``sensors``; module
        docstring). ``options``: ``{"scenario_seeds": True}`` keeps the scenario's own."""
        super().reset(seed=seed)
        self._stop("the environment was reset during the run")
        opts = dict(options or {})
        unknown = sorted(set(opts) - {"scenario_seeds"})
        if unknown:
            raise ConfigError(f"reset options: unknown key {unknown[0]!r}; known: scenario_seeds")
        sc = self.scenario
        if opts.get("scenario_seeds"):
            wind_seed, sensors_seed = sc.conditions.wind.seed, sc.conditions.sensors.seed
        else:
            root = np.random.SeedSequence(
                seed if seed is not None else int(self.np_random.integers(2**63))
            )
            wind_ss, sensors_ss = root.spawn(2)
            wind_seed = int(wind_ss.generate_state(1)[0])
            sensors_seed = int(sensors_ss.generate_state(1)[0])
        self._episode = _seeded(sc, wind_seed, sensors_seed)
        sim = Simulation(self._episode, self.settings, plan=self._plan)
        scale = sim.plant.real["rotor_thrust_scale"]
        if len(scale) != 4:
            raise ConfigError(
                f"the Gymnasium environment flies four-rotor vehicles only; vehicle "
                f"{sim.plant.params.label!r} has {len(scale)} rotors"
            )
        # what each actuator command adds to the collective thrust: a rotor's share
        # ([vehicle] rotor_thrust_scale: a weak rotor gives less), a body-wrench vehicle's
        # thrust actuator only (the others are moments), as the run's own log computes it
        row = sim.plant.params.effectiveness_matrix()[0] * np.asarray(scale, dtype=float)
        self._scale = tuple(float(s) for s in row)
        collecting = gc.isenabled()
        obs = sim.start()  # the Simulation pauses the garbage collector for the run ...
        if collecting:
            gc.enable()  # ... which the env narrows to the loop inside each step
        self.sim, self._running = sim, obs is not None
        if obs is None:  # cannot happen for a valid scenario (duration >= Ts)
            raise RuntimeError(f"the run ended before its first observation: {sim.result().status}")
        self.observation = obs
        self._vec = self._flatten(obs)
        info = {
            "t": obs.t,
            "status": "running",
            "seeds": {"wind": wind_seed, "sensors": sensors_seed},
        }
        if self.render_mode == "human":
            self._show()
        self._t_obs = time.perf_counter()
        return self._vec.copy(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``action`` for one period; the new observation, the reward, terminated,
        truncated and info (module docstring)."""
        sim = self.sim
        if sim is None or not self._running:
            raise RuntimeError("CascadeEnv.step: call reset() first (no episode in progress)")
        # logged as the controller's compute time (ctrl_us): the agent's time since the
        # observation was returned
        wall = time.perf_counter() - self._t_obs
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape} (level {self.level}), "
                f"got {a.shape}"
            )
        vals = a.tolist()
        # clipped to the Box in plain floats; a non-finite entry is passed on as it is (an
        # infinity is no number to clip to the bound), and the loop refuses the command
        box = self._box
        isfinite = math.isfinite
        clipped = any(v < lo or v > hi for v, (lo, hi) in zip(vals, box, strict=True))
        applied = np.array(
            [
                min(max(v, lo), hi) if isfinite(v) else v
                for v, (lo, hi) in zip(vals, box, strict=True)
            ]
        )
        if self.level == "thrust":
            cmd: ThrustCommand | AttitudeCommand = ThrustCommand(thrust=applied)
        else:
            cmd = AttitudeCommand(thrust=float(applied[0]), quaternion=applied[1:])
        loop = sim.loop
        n0 = loop.pending_n
        collecting = gc.isenabled()
        gc.disable()
        try:
            obs = sim.send(cmd, wall)
        finally:
            if collecting:
                gc.enable()
        info: dict[str, Any] = {}
        if obs is not None:
            z = sim.plant.qpos[sim.plant.params.qpos_adr + 2]
            if z < self.floor_z:  # the true height at the end of the step
                sim.diverge(f"below the floor: z = {z:.3f} m < floor_z = {self.floor_z:g} m")
                obs = None
        if obs is not None:
            t, n1 = obs.t, loop.pending_n
            info["t"], info["status"] = t, "running"
            vec = self._flatten(obs)
            terminated = truncated = False
        else:
            self._running = False
            n1 = min(len(loop.qlog) // 7, loop.n_keep)
            div = loop.divergence
            if loop.error is not None:
                status, t = "error", n0 * self.dt
            elif div is not None:
                status, t = "diverged", div.t
            else:
                status, t = "ok", self._episode.duration
            info["t"], info["status"] = t, status
            info["error"] = loop.error
            info["diverged_at_s"] = None if div is None else div.t
            info["diverged_cause"] = None if div is None else div.cause
            assert self._vec is not None
            vec = self._vec if status == "error" else self._final(t)
            terminated, truncated = status != "ok", status == "ok"
        self.observation = obs
        p = sim.plant.position().tolist()
        r = vec[OBS_LAYOUT["reference_position"]] if obs is not None else self._reference_at(t)
        err = math.dist(p, r.tolist())
        if not math.isfinite(err):
            err = BOX_M
        info["tracking_error_m"] = err
        info["action_clipped"] = clipped
        info.update(self._real_thrust(n0, n1))
        self._vec = vec
        out = vec.copy()
        reward = float(self.reward_fn(out.copy(), applied.copy(), info))
        if self.render_mode == "human":  # Gymnasium's convention: step shows the new state
            self._show()
        self._t_obs = time.perf_counter()
        return out, reward, terminated, truncated, info

    def close(self) -> None:
        """End a run in progress (its result says status ``"error"``, "closed"), and close the
        renderer or the viewer window; idempotent."""
        self._stop("the environment was closed during the run")
        frames, viewer, self._frames, self._viewer = self._frames, self._viewer, None, None
        if frames is not None:
            frames.close()
        if viewer is not None:
            viewer.close()

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """``"rgb_array"``: the current instant as a (480, 640, 3) uint8 RGB frame;
        ``"human"``: the viewer window updated (returns None); no render mode: None (module
        docstring)."""
        if self.render_mode is None:
            return None
        if self.sim is None:
            raise RuntimeError("CascadeEnv.render: call reset() first (no episode yet)")
        if self.render_mode == "human":
            self._show()
            return None
        # imported on use, for import cost: rerun, pyarrow
        from quadmpc.sim.output import video  # Rerun's colours and MuJoCo's renderer

        if self._frames is None:
            try:
                self._frames = video.FrameRenderer()
            except Exception as exc:
                why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                backend = os.environ.get("MUJOCO_GL", "") or "unset"
                raise ConfigError(
                    f"render_mode='rgb_array': no OpenGL backend for offscreen rendering "
                    f"(MUJOCO_GL={backend}: {why}); {video.GL_PACKAGES}, before mujoco is "
                    "imported"
                ) from None
        if self._ref_path is None:
            t = np.linspace(0.0, self.scenario.duration, video.MAX_SEGMENTS + 1)
            self._ref_path = self.scenario.reference(t)
        plant, q = self.sim.plant, self.sim.loop.qlog
        n = len(q) // 7
        flown = np.column_stack([q[0::7], q[1::7], q[2::7]]) if n else plant.position()[None]
        flown = np.vstack([video.subsampled(flown), plant.position()])
        return self._frames.frame(plant.position(), plant.quaternion(), self._ref_path, flown)

    def _show(self) -> None:
        """The viewer window shows the plant's state now (render_mode ``"human"``)."""
        # imported on use, for import cost: mujoco
        import mujoco
        import mujoco.viewer

        assert self.sim is not None
        model, data = self.sim.plant.model, self.sim.plant.data
        if self._viewer is not None and self._viewer_model is not model:  # a new episode
            self._viewer.close()
            self._viewer = None
        if self._viewer is None:
            self._viewer = mujoco.viewer.launch_passive(model, mujoco.MjData(model))
            self._viewer_model = model
        v = self._viewer
        if not v.is_running():  # the user closed the window
            return
        with v.lock():
            v.d.qpos[:] = data.qpos
            mujoco.mj_kinematics(model, v.d)
        v.sync()

    def result(self) -> RunResult:
        """The episode's RunResult (up to now, when it is still running: that ends it)."""
        if self.sim is None:
            raise RuntimeError("CascadeEnv.result: no episode yet (call reset())")
        self._stop("the episode was stopped before its end (CascadeEnv.result)")
        return self.sim.result()

    def _stop(self, why: str) -> None:
        if self.sim is not None and not self.sim.done:
            self.sim.fail(why)
        self._running = False

    # ------------------------------------------------------------ observation
    def _flatten(self, obs: Observation) -> np.ndarray:
        """The observation vector (module docstring) of an interface Observation."""
        st, ref = obs.state, obs.reference
        j = round(obs.t / self.period)
        row = st.position.tolist()
        row += st.velocity.tolist()
        row += [min(1.0, max(-1.0, c)) for c in st.quaternion.tolist()]  # round-off of |q| = 1
        row += st.body_rates.tolist()
        row += ref.position[0].tolist()
        row += self._tick_v[j]
        row += self._tick_a[j]
        row.append(float(ref.yaw[0]))
        row.append(obs.t)
        if self.window:
            row += ref.position[1 : self.window + 1].ravel().tolist()
        return np.array(row)

    def _reference_at(self, t: float) -> np.ndarray:
        return self._episode.reference(np.array([t]))[0]

    def _final(self, t: float) -> np.ndarray:
        """The last observation: the true state at ``t`` (the end) and the reference then."""
        assert self.sim is not None and self._vec is not None
        plant, sc = self.sim.plant, self._episode
        v = np.empty_like(self._vec)
        x = plant.state()
        v[0:3], v[3:6] = x[0::2], x[1::2]
        v[6:10] = np.clip(plant.quaternion(), -1.0, 1.0)
        v[10:13] = plant.body_rates()
        sp = sc.reference.setpoint(np.array([t]))
        v[13:16], v[16:19], v[19:22] = sp.position[0], sp.velocity[0], sp.acceleration[0]
        v[22] = sc.heading(np.array([t]))[0] if sc.heading is not None else 0.0
        v[23] = t
        if self.window:
            if self.settings.preview:
                ahead = sc.reference(t + self.ts * np.arange(1, self.window + 1))
            else:
                ahead = np.broadcast_to(sp.position[0], (self.window, 3))
            v[_BASE:] = ahead.ravel()
        if not np.all(np.isfinite(v)):
            return self._vec
        return v

    # -------------------------------------------------------------- real limits
    def _real_thrust(self, n0: int, n1: int) -> dict[str, Any]:
        """The real thrust over physics steps ``n0 .. n1-1`` against Problem 1's limits, from
        the loop's logs, as ``RunResult.f_act`` is built from them: f = R e_z (sum of the
        rotors' thrusts) in full mode, the applied force in ideal mode.

        In full mode the tilt of f is that of the body z axis, cos(tilt) = 1 - 2 (q_x^2 +
        q_y^2) (eq. 2 with R from the quaternion), and |f| is the rotors' sum: the same numbers
        as :func:`quadmpc.sim.run.metrics.tilt_deg` and the norm of f_act, without building f.
        Plain floats: for the 50 rows of a period they cost less than numpy's calls.
        """
        assert self.sim is not None
        loop, lim = self.sim.loop, self.limits
        if n1 <= n0:
            return {
                "real_thrust": {"max_tilt_deg": None, "min_N": None, "max_N": None},
                "violations": {"count": 0, "worst_tilt_deg": 0.0, "worst_thrust_N": 0.0},
            }
        # tilt > phi_max + allowance, as a cosine (the arccos is decreasing)
        c_tol, f_lo_tol, f_hi_tol = (
            self._cos_tilt_tol,
            lim.f_min - THRUST_TOL_N,
            lim.f_max + THRUST_TOL_N,
        )
        count, c_min, f_lo, f_hi = 0, 1.0, math.inf, -math.inf
        # slices of the array('d') logs are copies (the loop goes on extending them)
        if self.settings.mode == "ideal":
            f = loop.flog[3 * n0 : 3 * n1]
            rows: Any = zip(f[0::3], f[1::3], f[2::3], strict=True)
            for x, y, z in rows:
                m = math.sqrt(x * x + y * y + z * z)
                c = z / m if m > 0.0 else 1.0
                if c < c_min:
                    c_min = c
                if m < f_lo:
                    f_lo = m
                if m > f_hi:
                    f_hi = m
                if c < c_tol or m < f_lo_tol or m > f_hi_tol:
                    count += 1
        else:
            q = loop.qlog[7 * n0 : 7 * n1]
            if len(loop.laglog):  # the lagged rotors' real thrusts
                r, w = loop.laglog[4 * n0 : 4 * n1], 4
            else:  # the rotor commands (clamped by the mixer) and its saturation flag
                r, w = loop.flog[5 * n0 : 5 * n1], 5
            s0, s1, s2, s3 = self._scale  # each command's share of the collective (reset)
            rows = zip(q[4::7], q[5::7], r[0::w], r[1::w], r[2::w], r[3::w], strict=True)
            for x, y, a, b, c, d in rows:
                m = abs(s0 * a + s1 * b + s2 * c + s3 * d)
                c = 1.0 - 2.0 * (x * x + y * y) if m > 0.0 else 1.0  # no thrust: no tilt
                if c < c_min:
                    c_min = c
                if m < f_lo:
                    f_lo = m
                if m > f_hi:
                    f_hi = m
                if c < c_tol or m < f_lo_tol or m > f_hi_tol:
                    count += 1
        phi_deg = math.degrees(lim.phi_max)
        max_tilt = math.degrees(math.acos(max(-1.0, c_min)))
        return {
            "real_thrust": {"max_tilt_deg": max_tilt, "min_N": f_lo, "max_N": f_hi},
            "violations": {
                "count": count,
                "worst_tilt_deg": max(0.0, max_tilt - phi_deg),
                "worst_thrust_N": max(0.0, lim.f_min - f_lo, f_hi - lim.f_max),
            },
        }
