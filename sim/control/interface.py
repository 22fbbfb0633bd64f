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

The observation's arrays are read-only (numpy raises ``ValueError: assignment destination is
read-only`` on a write, which ends the run as a controller error): a controller reads the
simulation, it cannot change it or its logs; ``np.array(obs.state.position)`` is a copy to work
in.

What the loop accepts, checked once per command by :func:`check_command` (one check per field,
each error naming the field and its allowed range). A command that fails a check is a
controller error: the run ends there with status ``error`` (``quadmpc run`` exits 4, the files
up to then are written):

- ``ThrustCommand.thrust``: 3 finite real numbers [N] (ints or floats, numpy's too; not
  complex, not bool), ``|f| <=`` :data:`THRUST_FACTOR_MAX` ``* f_max``. A thrust beyond
  ``f_max`` is flown (and counted in the metrics' command violations); one a thousand times
  the vehicle's limit is a units mistake. A thrust pointing down is a valid vector.
- ``ThrustCommand.yaw``: None or a finite real number [rad].
- ``AttitudeCommand.thrust``: a finite real number in ``[0, THRUST_FACTOR_MAX * f_max]`` [N]
  (rotors do not pull: a negative collective thrust is refused).
- ``AttitudeCommand.quaternion``: 4 finite real numbers, not all (nearly) zero (norm > 1e-9);
  normalised by the loop (any finite scale, ``[1e300, 1e300, 0, 0]`` included).
- ``predicted_path``: None or an (H, 3) array of finite real numbers [m].
- ``status``: a str; ``ok``: a bool (numpy's too); ``solve_time``: None or a finite time
  >= 0 [s]; ``iterations``: a whole number >= 0.

The optional ``period`` [s] (:func:`check_period`) is read once, when the controller is
loaded: a finite real number > 0 (a whole multiple of the inner-loop period), else bad input
(exit 2 before anything runs), as is a ``period`` that raises.

Whatever the controller's code raises, ``sys.exit`` included
(:data:`quadmpc.sim.control.loader.USER_ERRORS`), is its failure: bad input at load (import,
factory, ``period``, ``reset``: exit 2), a controller error in ``update`` (status ``error``,
exit 4). Ctrl-C (KeyboardInterrupt) and SIGTERM still stop the command.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.validate import finite_float

__all__ = [
    "THRUST_FACTOR_MAX",
    "AttitudeCommand",
    "CheckedCommand",
    "Command",
    "CommandError",
    "Controller",
    "Limits",
    "Observation",
    "Reference",
    "RunInfo",
    "State",
    "ThrustCommand",
    "check_command",
    "check_period",
    "read_only",
]


def read_only(*arrays: np.ndarray) -> None:
    """Make the loop's own arrays read-only before a controller sees them (in place: a flag,
    no copy; a view taken afterwards is read-only too and cannot be made writeable)."""
    for a in arrays:
        a.flags.writeable = False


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


# --------------------------------------------------------------------------- what the loop accepts
THRUST_FACTOR_MAX = 1000.0
"""The largest thrust a command may ask for, in units of the vehicle's ``Limits.f_max``: beyond
it the command is a controller error (a unit mistake, or a value that overflows the set-point's
arithmetic), not a thrust to fly."""


class CommandError(ValueError):
    """A controller's command the loop cannot fly; the message names the field and its range."""


class CheckedCommand(NamedTuple):
    """A command as :func:`check_command` accepted it, in plain Python numbers.

    ``thrust`` the world-frame vector (ThrustCommand) or the collective (AttitudeCommand) [N];
    ``yaw`` [rad] or None (ThrustCommand); ``quaternion`` normalised (AttitudeCommand) or None.
    """

    thrust: tuple[float, float, float] | float
    yaw: float | None
    quaternion: tuple[float, float, float, float] | None
    predicted_path: np.ndarray | None
    status: str
    ok: bool
    solve_time: float | None
    iterations: int


def _reals(name: str, value: object, shape: tuple[int | None, ...], what: str) -> np.ndarray:
    """``value`` as a float64 array of ``shape`` (None: any length) of finite real numbers."""
    a = value
    if not (type(a) is np.ndarray and a.dtype == np.float64):
        try:
            a = np.asarray(value)
        except (TypeError, ValueError):  # ragged nestings
            raise CommandError(f"{name} must be {what}, got {value!r}") from None
        if a.dtype.kind not in "iuf":  # complex, bool, str, object (None, ragged): refused
            raise CommandError(f"{name} must be {what}, got {value!r} (not real numbers)")
        a = a.astype(np.float64)
    if a.ndim != len(shape) or any(
        s is not None and s != n for s, n in zip(shape, a.shape, strict=True)
    ):
        raise CommandError(f"{name} must be {what}, got shape {a.shape}")
    # a finite sum means every entry is finite (an inf or a NaN makes it inf or NaN); only a
    # sum that overflows needs the exact test
    if not math.isfinite(a.sum()) and not np.isfinite(a).all():
        raise CommandError(f"{name} must be {what}, got a non-finite {a.tolist()!r}")
    return a


def _thrust_range(limits: Limits) -> str:
    top = THRUST_FACTOR_MAX * limits.f_max
    return f"3 finite real numbers [N] with |f| <= {top:g} N ({THRUST_FACTOR_MAX:g} f_max)"


def _check_thrust_vector(value: object, limits: Limits) -> tuple[float, float, float]:
    """``ThrustCommand.thrust``: (3,) finite reals [N] with ``|f| <= THRUST_FACTOR_MAX f_max``."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (3,):
        fx, fy, fz = value.tolist()  # the common case, without an array operation
    else:
        fx, fy, fz = _reals("thrust", value, (3,), _thrust_range(limits)).tolist()
    size = math.hypot(fx, fy, fz)  # scaled internally: no overflow below 1.8e308; NaN stays NaN
    if not size <= THRUST_FACTOR_MAX * limits.f_max:
        if math.isnan(size) or math.isinf(fx) or math.isinf(fy) or math.isinf(fz):
            got = f"a non-finite {[fx, fy, fz]!r}"
        else:
            got = f"|f| = {size:.4g} N"
        raise CommandError(f"thrust must be {_thrust_range(limits)}, got {got}")
    return fx, fy, fz


def _check_collective(value: object, limits: Limits) -> float:
    """``AttitudeCommand.thrust``: a finite real in ``[0, THRUST_FACTOR_MAX f_max]`` [N]."""
    top = THRUST_FACTOR_MAX * limits.f_max
    f = finite_float(value)
    if f is not None and 0.0 <= f <= top:
        return f
    what = f"a collective thrust in [0, {top:g}] N ({THRUST_FACTOR_MAX:g} f_max; rotors push)"
    inf_or_nan = isinstance(value, float | np.floating) and not math.isfinite(value)
    raise CommandError(
        f"thrust must be {what}, got {'a non-finite ' if inf_or_nan else ''}{value!r}"
    )


def _check_quaternion(value: object) -> tuple[float, float, float, float]:
    """``AttitudeCommand.quaternion``: 4 finite reals, norm > 1e-9; returned normalised."""
    what = "4 finite real numbers (w, x, y, z) with norm > 1e-9"
    q = _reals("quaternion", value, (4,), what)
    qw, qx, qy, qz = q.tolist()
    norm = math.hypot(qw, qx, qy, qz)  # [1e300, 1e300, 0, 0] is 1.4e300, not inf
    if not norm > 1e-9:
        raise CommandError(f"quaternion must be {what}, got {q.tolist()!r}")
    return qw / norm, qx / norm, qy / norm, qz / norm


def _check_yaw(value: object) -> float | None:
    """``ThrustCommand.yaw``: None or a finite real [rad]."""
    if value is None:
        return None
    yaw = finite_float(value)
    if yaw is None:
        raise CommandError(f"yaw must be None or a finite angle in rad, got {value!r}")
    return yaw


def _check_predicted_path(value: object) -> np.ndarray | None:
    """``predicted_path``: None or (H, 3) finite reals [m]."""
    if value is None:
        return None
    return _reals("predicted_path", value, (None, 3), "an (H, 3) array of finite positions [m]")


def _check_status(value: object) -> str:
    """``status``: a str ("" means nothing to say)."""
    if not isinstance(value, str):
        raise CommandError(f"status must be a str, got {value!r}")
    return value


def _check_ok(value: object) -> bool:
    """``ok``: a bool (Python's or numpy's)."""
    if not isinstance(value, bool | np.bool_):
        raise CommandError(f"ok must be True or False, got {value!r}")
    return bool(value)


def _check_solve_time(value: object) -> float | None:
    """``solve_time``: None or a finite time >= 0 [s]."""
    if value is None:
        return None
    t = finite_float(value)
    if t is None or t < 0.0:
        raise CommandError(f"solve_time must be None or a finite time >= 0 s, got {value!r}")
    return t


def _check_iterations(value: object) -> int:
    """``iterations``: a whole number >= 0."""
    ok = type(value) is int or (
        isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)
    )
    if not ok or value < 0:  # type: ignore[operator]
        raise CommandError(f"iterations must be a whole number >= 0, got {value!r}")
    return int(value)  # type: ignore[call-overload]


def check_command(cmd: Any, limits: Limits) -> CheckedCommand:
    """The command a controller returned, checked field by field (module docstring), in plain
    numbers; :class:`CommandError` naming the first field that is wrong and its range, worded
    to follow "controller returned" (``a dict, expected ...``, ``a bad command: ...``)."""
    if isinstance(cmd, ThrustCommand):
        kind = "ThrustCommand"
    elif isinstance(cmd, AttitudeCommand):
        kind = "AttitudeCommand"
    else:
        raise CommandError(
            f"a {type(cmd).__name__}, expected a ThrustCommand or an AttitudeCommand"
        )
    try:
        if kind == "ThrustCommand":
            thrust: tuple[float, float, float] | float = _check_thrust_vector(cmd.thrust, limits)
            yaw, quat = _check_yaw(cmd.yaw), None
        else:
            thrust, yaw = _check_collective(cmd.thrust, limits), None
            quat = _check_quaternion(cmd.quaternion)
        return CheckedCommand(
            thrust=thrust,
            yaw=yaw,
            quaternion=quat,
            predicted_path=_check_predicted_path(cmd.predicted_path),
            status=_check_status(cmd.status),
            ok=_check_ok(cmd.ok),
            solve_time=_check_solve_time(cmd.solve_time),
            iterations=_check_iterations(cmd.iterations),
        )
    except CommandError as exc:
        raise CommandError(f"a bad {kind}: {exc}") from None


def check_period(value: object) -> float | None:
    """A controller's optional ``period`` [s]: None (the scenario's Ts) or a finite real
    number > 0; ConfigError otherwise (bad input, before anything runs)."""
    if value is None:
        return None
    period = finite_float(value)
    if period is None or period <= 0.0:
        raise ConfigError(f"period must be a finite time > 0 s, got {value!r}")
    return period
