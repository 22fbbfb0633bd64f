"""The controller interface: what the loop tells an outer-loop controller, and what it gets back.

Any object with ``update(observation) -> command`` flies the cascade (a :class:`Controller`; a
protocol, not a base class to subclass, as RotorPy's ``update(t, state, flat_output)`` or
gymnasium's ``Env``). The paper's MPC, the PX4 baseline and the SE(3) baseline are
implementations of it, loaded through the same door as a user's (``[run] controller = "spec"``,
:mod:`quadmpc.sim.control.loader`).

The loop calls ``update`` once per controller period (:attr:`Controller.period`, default the
scenario's Ts = 50 ms) with an :class:`Observation`; the command is held until the next call.
Two command levels:

- :class:`ThrustCommand`: a world-frame thrust vector f [N] (and optionally a heading). The
  cascade turns it into the paper's set-point (Sec. 3.4: |f| and the principal axis/angle, then
  the MRP, eq. 45-48) and flies it through the MRP PD loop and the mixer, as the MPC does.
- :class:`AttitudeCommand`: a collective thrust [N] and an attitude set-point (a quaternion,
  w x y z, body to world), bypassing Sec. 3.4 (what geometric and most learned controllers
  produce). The PD loop tracks that attitude; the mixer produces that collective thrust.

Frames and units everywhere: world frame x, y horizontal, z up; SI units; quaternions in
MuJoCo's order (w, x, y, z), body to world; body rates in the body frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "AttitudeCommand",
    "Command",
    "Controller",
    "Limits",
    "Observation",
    "Reference",
    "RunInfo",
    "State",
    "ThrustCommand",
]


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Limits:
    """The vehicle the controller is told about, and the limits it must respect.

    Attributes
    ----------
    mass : float
        The controller's model of the vehicle's mass [kg] (the MJCF's, or ``[mpc] mass``).
    g : float
        Gravity [m/s^2].
    f_min, f_max : float
        Thrust bounds [N] of the paper's constraint set: f_z >= f_min (eq. 18), |f| <= f_max.
    phi_max : float
        Largest tilt of the thrust from the vertical [rad] (Sec. 3.2).
    """

    mass: float
    g: float
    f_min: float
    f_max: float
    phi_max: float

    @property
    def hover_thrust(self) -> float:
        """m g [N]."""
        return self.mass * self.g


@dataclass(frozen=True)
class State:
    """The state the controller may see: the true state, or the measurement / the estimate when
    ``[sensors]`` or ``[estimator]`` are on.

    Attributes
    ----------
    position : (3,) array
        [m], world frame (the vehicle body's origin, where a motion-capture marker sits).
    velocity : (3,) array
        [m/s], world frame.
    quaternion : (4,) array
        Attitude (w, x, y, z), body to world (the onboard attitude: noisy with
        ``sensors.attitude_noise_deg``).
    body_rates : (3,) array
        Angular velocity [rad/s], body frame (the gyro's, with its noise and bias).
    """

    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    body_rates: np.ndarray
    x: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    """The paper's state [r_x, v_x, r_y, v_y, r_z, v_z] (eq. 5), shape (6,); built from
    position and velocity when not given."""

    def __post_init__(self) -> None:
        if self.x is None:
            p, v = self.position, self.velocity
            object.__setattr__(self, "x", np.array([p[0], v[0], p[1], v[1], p[2], v[2]]))


class Reference:
    """The reference now (row 0) and over the preview window (rows 1..P).

    Attributes
    ----------
    t : (P + 1,) array
        Times [s]: t_now, t_now + Ts, ..., t_now + P Ts (Ts the scenario's MPC period).
    position : (P + 1, 3) array
        r_d(t) [m], world frame. Without ``--preview`` rows 1..P repeat row 0 (the paper's
        [r_d]_N, decision 4: the controller is not told the future).
    velocity, acceleration : (P + 1, 3) arrays
        The first and second derivatives of r_d [m/s], [m/s^2], world frame: row 0 always (the
        reference now, what PX4's ``trajectory_setpoint`` carries); rows 1..P with
        ``--preview``, zeros without it (a held command). Where a shape has no derivative (a
        step), it is 0 between its jumps. Computed on first access.
    yaw : (P + 1,) array
        Heading command psi_d(t) [rad] (zeros without ``[reference] yaw_deg``).
    """

    __slots__ = ("_derivatives", "_fill", "position", "t", "yaw")

    def __init__(
        self,
        t: np.ndarray,
        position: np.ndarray,
        yaw: np.ndarray,
        velocity: np.ndarray | None = None,
        acceleration: np.ndarray | None = None,
        fill: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> None:
        self.t, self.position, self.yaw = t, position, yaw
        if velocity is not None and acceleration is not None:
            self._derivatives: tuple[np.ndarray, np.ndarray] | None = (velocity, acceleration)
        elif fill is None:
            zero = np.zeros_like(position)
            self._derivatives = (zero, zero)
        else:
            self._derivatives = None
        self._fill = fill

    def _get(self) -> tuple[np.ndarray, np.ndarray]:
        if self._derivatives is None:
            assert self._fill is not None
            self._derivatives = self._fill()
        return self._derivatives

    @property
    def velocity(self) -> np.ndarray:
        return self._get()[0]

    @property
    def acceleration(self) -> np.ndarray:
        return self._get()[1]

    @property
    def horizon(self) -> int:
        """P, the number of future samples (rows 1..P)."""
        return int(self.t.shape[0]) - 1

    def __repr__(self) -> str:
        return f"Reference(t={self.t[0]:g}..{self.t[-1]:g} s, P={self.horizon})"


@dataclass(frozen=True)
class Observation:
    """What the loop passes to :meth:`Controller.update` at every controller period.

    Attributes
    ----------
    t : float
        Time [s].
    state : State
    reference : Reference
    limits : Limits
    period : float
        The controller's period [s] (its own ``period``, or the scenario's Ts).
    """

    t: float
    state: State
    reference: Reference
    limits: Limits
    period: float


@dataclass(frozen=True)
class _CommandExtras:
    """Optional fields of both commands (keyword-only)."""

    predicted_path: np.ndarray | None = field(default=None, kw_only=True)
    """(H, 3) positions [m] the controller predicts (drawn in Rerun like the MPC's horizon)."""
    status: str = field(default="", kw_only=True)
    """A short word on the step ("solved", "max_iter", ...); "" means nothing to say."""
    ok: bool = field(default=True, kw_only=True)
    """False when the controller could not do its job this step (a solver failure): counted in
    ``solver_failures``, the command is still applied."""
    solve_time: float | None = field(default=None, kw_only=True)
    """The controller's own compute time [s] (a solver's); None: the loop's measurement of
    ``update`` (which is logged as ``ctrl_us`` either way)."""
    iterations: int = field(default=0, kw_only=True)
    """Solver iterations, where the controller has a solver (0 otherwise)."""


@dataclass(frozen=True)
class ThrustCommand(_CommandExtras):
    """A world-frame thrust vector, flown through the paper's Sec. 3.4 set-point.

    Attributes
    ----------
    thrust : (3,) array
        f [N], world frame, z up (hover: [0, 0, m g]).
    yaw : float or None
        Heading [rad]; None: the scenario's heading command (zero heading change without one).
    """

    thrust: np.ndarray
    yaw: float | None = None


@dataclass(frozen=True)
class AttitudeCommand(_CommandExtras):
    """A collective thrust and an attitude set-point (Sec. 3.4 bypassed).

    Attributes
    ----------
    thrust : float
        Collective thrust [N] along body z.
    quaternion : (4,) array
        Attitude set-point (w, x, y, z), body to world; normalised by the loop.
    """

    thrust: float
    quaternion: np.ndarray


Command = ThrustCommand | AttitudeCommand


@dataclass(frozen=True)
class RunInfo:
    """What a controller is told once, before the first update (:meth:`Controller.reset`).

    Attributes
    ----------
    limits : Limits
    ts : float
        The scenario's MPC period [s] (the preview window's spacing).
    horizon : int
        P, the preview samples each observation carries (the scenario's N).
    preview : bool
        Whether the run gives the future reference (``--preview``); without it the window
        repeats the current command (the paper's [r_d]_N, decision 4), derivatives 0.
    mpc : object
        The scenario's ``[mpc]`` settings (:class:`quadmpc.mpc.config.MPCConfig`: horizons,
        weights, thrust set), for controllers that use them (the built-in MPC does).
    seed : int
        A seed for the controller's own randomness (0 unless a study draws one).
    """

    limits: Limits
    ts: float
    horizon: int
    preview: bool
    mpc: object
    seed: int = 0


@runtime_checkable
class Controller(Protocol):
    """An outer-loop controller: ``update(observation) -> ThrustCommand | AttitudeCommand``.

    Optional members (looked up with ``getattr``): ``period`` [s], a whole multiple of the
    inner-loop period, default the scenario's Ts; ``reset(info: RunInfo)``, called once before
    the first update; ``name``, a short label for tables (default the spec).
    """

    def update(self, obs: Observation) -> ThrustCommand | AttitudeCommand:
        """One step: read the observation, return the command to hold until the next call."""
        ...
