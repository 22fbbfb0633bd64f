"""The built-in controllers as implementations of the controller interface: the factories that
``[run] controller = "mpc" | "px4" | "se3"`` names (:data:`quadmpc.sim.control.loader.BUILTIN`).

They go through the same door as a user's controller: the loop sees only
:class:`~quadmpc.sim.control.interface.Controller` objects, ``update(observation) -> command``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from quadmpc.errors import ConfigError
from quadmpc.mpc.config import MPCConfig
from quadmpc.mpc.controller import MPC, SOLVERS, MPCResult
from quadmpc.sim.baselines import px4 as px4_port
from quadmpc.sim.baselines.se3 import SE3Control
from quadmpc.sim.control.interface import Observation, RunInfo, ThrustCommand

__all__ = ["MPCController", "PX4Controller", "mpc", "px4", "se3"]


def _thrust_command(res: MPCResult) -> ThrustCommand:
    """An MPC or PX4 step's result as the interface's command."""
    return ThrustCommand(
        thrust=res.thrust,
        predicted_path=res.y_pred,
        status=res.status,
        ok=res.ok,
        solve_time=res.solve_time,
        iterations=res.iterations,
    )


def _limited(cfg: MPCConfig, info: RunInfo) -> MPCConfig:
    """The MPC's settings with the run's limits (``cfg`` itself when they are its own)."""
    lim = info.limits
    if (cfg.mass, cfg.g, cfg.preview) == (lim.mass, lim.g, info.preview):
        return cfg
    return replace(cfg, mass=lim.mass, g=lim.g, preview=info.preview)


class MPCController:
    """The paper's MPC (Sec. 3.3) behind the interface: the state x (eq. 5) and the command
    (the current one, or the preview window r_d(k+1..k+N) with ``--preview``, decision 4) in,
    the thrust f = m (u + g e_z) (eq. 45) and the predicted outputs y(k+1..k+N) (eq. 31) out."""

    name = "mpc"

    def __init__(self, solver: str | None = None) -> None:
        if solver is not None and solver not in SOLVERS:
            raise ConfigError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
        self.solver = solver
        self.mpc: MPC | None = None
        self.preview = False

    def reset(self, info: RunInfo) -> None:
        """A new MPC for the run: the scenario's ``[mpc]`` settings and the vehicle's model."""
        if not isinstance(info.mpc, MPCConfig):
            raise ConfigError("the built-in MPC needs the scenario's [mpc] settings")
        self.mpc = MPC(_limited(info.mpc, info), solver=self.solver)
        self.preview = info.preview

    def update(self, obs: Observation) -> ThrustCommand:
        if self.mpc is None:
            raise RuntimeError("MPCController.update before reset")
        ref = obs.reference.position
        res = self.mpc.step(obs.state.x, ref[1:] if self.preview else ref[0])
        return _thrust_command(res)


class PX4Controller:
    """PX4's multicopter position controller (:mod:`quadmpc.sim.baselines.px4`) behind the
    interface, at its own rate, with the reference's velocity and acceleration as PX4's
    ``trajectory_setpoint`` feed-forward when ``feedforward`` (None: with ``--preview``)."""

    name = "px4"

    def __init__(self, rate_hz: float | None = None, feedforward: bool | None = None) -> None:
        rate = px4_port.RATE_HZ if rate_hz is None else px4_port.check_rate(rate_hz)
        px4_port.check_feedforward(feedforward)
        self.rate_hz = float(rate)
        self.period = 1.0 / self.rate_hz
        self.feedforward = feedforward
        self.port: px4_port.PX4PositionControl | None = None
        self._ff = False

    def reset(self, info: RunInfo) -> None:
        if not isinstance(info.mpc, MPCConfig):
            raise ConfigError("px4 needs the scenario's limits ([mpc] settings)")
        self.port = px4_port.PX4PositionControl(_limited(info.mpc, info), dt=self.period)
        self._ff = info.preview if self.feedforward is None else self.feedforward

    def update(self, obs: Observation) -> ThrustCommand:
        if self.port is None:
            raise RuntimeError("PX4Controller.update before reset")
        ref = obs.reference
        res = self.port.step(
            obs.state.x,
            ref.position[0],
            velocity=ref.velocity[0] if self._ff else None,
            acceleration=ref.acceleration[0] if self._ff else None,
            t=obs.t,
        )
        return _thrust_command(res)


def mpc(solver: str | None = None) -> MPCController:
    """The paper's MPC; ``solver`` piqp (default for the pyramids), daqp, or clarabel (the
    cone's, chosen by itself)."""
    return MPCController(solver=solver)


def px4(rate_hz: float | None = None, feedforward: bool | None = None) -> PX4Controller:
    """PX4's position controller at ``rate_hz`` (50 Hz), with or without feed-forward."""
    return PX4Controller(rate_hz=rate_hz, feedforward=feedforward)


def se3(kp: Any = (6.5, 6.5, 15.0), kd: Any = (4.0, 4.0, 9.0)) -> SE3Control:
    """Lee-Leok-McClamroch's geometric controller at attitude level (RotorPy's gains)."""
    return SE3Control(kp=tuple(kp), kd=tuple(kd))
