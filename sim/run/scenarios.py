"""The paper's scenarios (Sec. 4), exactly as settled in the project's paper decisions 7-10.

A scenario is data: the start position, the command r_d(t), an external-force schedule, the
duration and the MPC settings it runs with. This module is pure numpy; the plant is elsewhere.
"""

from __future__ import annotations

import functools
import itertools
import math
import numbers
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple, Union

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.mpc.config import G_RANGE, MASS_RANGE, MPCConfig
from quadmpc.sim.conditions.bundle import Conditions
from quadmpc.sim.run import flight_file, minsnap
from quadmpc.sim.run.paths import resolve_path
from quadmpc.validate import finite_number

MAX_DURATION = 3600.0
"""Longest run [s]: 3.6 million physics steps, about 2 GB of signals."""

MIN_STEP = 1e-5
"""Shortest time step [s] of a run: the least physics step and inner-loop period it may have
(``RunSettings``), so the finest any run samples its reference; a flight file's rows must be at
least this far apart (closer rows are a clock in the wrong unit, whose spline would hand the
controllers velocities of 10^12 m/s)."""

MAX_POSITION = 1e6
"""Largest coordinate [m] a start or a command may have (1000 km: far beyond any multirotor
flight, yet small enough that squares of errors stay finite in double precision). A run is
separately ended as diverged when the vehicle leaves the 1 km box of the plant."""

_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]{0,99}")

Reference = Union["Pulse", "Helix", "Steps", "Waypoints", "MinSnap", "Lissajous", "FileTrajectory"]
"""A command r_d(t): called with times [s], shape (n,), it returns commands [m], shape (n, 3),
world frame; ``setpoint(t)`` gives the position with its velocity and acceleration
(:class:`TrajectorySetpoint`); ``kind`` and ``params()`` describe it for a configuration file."""


class TrajectorySetpoint(NamedTuple):
    """A reference and its derivatives at n times, each (n, 3), world frame, z up.

    What PX4's ``trajectory_setpoint`` message carries (it also has jerk and yaw, which a later
    field can add): ``position`` [m], ``velocity`` [m/s], ``acceleration`` [m/s^2].
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def _held(position: np.ndarray) -> TrajectorySetpoint:
    """A piecewise-constant command: zero velocity and acceleration between its jumps.

    The derivative of a jump is an impulse, which no set-point can carry; a PX4 position
    set-point that jumps carries no velocity or acceleration either.
    """
    return TrajectorySetpoint(position, np.zeros_like(position), np.zeros_like(position))


@dataclass(frozen=True)
class ForceStep:
    """A constant external force [N] (world frame, at the CoM) on t_start <= t < t_end [s]."""

    t_start: float
    force: tuple[float, float, float]
    t_end: float = math.inf

    def __post_init__(self) -> None:
        t0 = finite_number("disturbance t_start", self.t_start)
        if t0 < 0:
            raise ConfigError(f"disturbance t_start must be a time >= 0 s, got {t0}")
        t1 = self.t_end
        if isinstance(t1, bool) or not isinstance(t1, numbers.Real) or not t1 > t0:
            raise ConfigError(f"disturbance t_end must be > t_start = {t0} s, got {t1!r}")
        f = self.force
        if not _three(f):
            raise ConfigError(f"disturbance force must be 3 finite numbers [N], got {f!r}")
        object.__setattr__(self, "t_start", t0)
        object.__setattr__(self, "t_end", float(t1))
        object.__setattr__(self, "force", tuple(finite_number("disturbance force", c) for c in f))


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment: start, command, disturbances, duration, MPC settings.

    Attributes
    ----------
    name : str
    duration : float
        Simulated time [s].
    r0 : tuple of 3 floats
        Start position [m]; the vehicle starts at rest, level.
    reference : Reference
        Command r_d(t).
    disturbances : tuple of ForceStep
        External forces; they add up where they overlap.
    mpc : MPCConfig
        Settings of the outer loop.
    settle_time : float
        Time [s] after which "settled" error metrics are taken.
    description : str
        One line for listings and reports.
    conditions : Conditions
        What the run meets beyond the paper (vehicle mismatch, wind, drag, sensors, estimator);
        all off by default.
    heading : Heading or None
        Heading command psi_d(t) (full mode only); None: no heading change (decision 12).
    world : World or None
        The shared sky (:class:`quadmpc.sim.sky.world.World`: obstacles, gates, a ground,
        several vehicles); None: one vehicle in empty space. A run with one flies
        :func:`quadmpc.sim.sky.run.run_sky`.
    mpc_limits_given : bool
        The scenario gives its own thrust limits (a file's ``[mpc] f_min`` / ``f_max``): they
        are used as they are on every vehicle; otherwise the limits, newtons for the paper's
        1 kg vehicle, scale with the vehicle's weight
        (:func:`quadmpc.sim.run.validate.vehicle_limits`).
    mpc_mass, mpc_g : float or None
        The MPC's own model of the vehicle [kg], [m/s^2] (TOML ``[mpc] mass``, ``g``); None:
        the MJCF's nominal values. ``conditions.vehicle.mass_kg`` is the real vehicle's.
    """

    name: str
    duration: float
    r0: tuple[float, float, float]
    reference: Reference
    disturbances: tuple[ForceStep, ...] = ()
    mpc: MPCConfig = field(default_factory=MPCConfig)
    settle_time: float = 0.0
    description: str = ""
    conditions: Conditions = field(default_factory=Conditions)
    heading: Heading | None = None
    mpc_mass: float | None = None
    mpc_g: float | None = None
    mpc_limits_given: bool = False
    world: Any = None

    def __post_init__(self) -> None:
        duration = finite_number("duration", self.duration)
        if not 0 < duration <= MAX_DURATION:
            raise ConfigError(
                f"duration must be a time in (0, {MAX_DURATION:g}] s (a run keeps its 1 kHz "
                f"signals in memory), got {duration}"
            )
        steps = duration / self.mpc.ts
        if abs(steps - round(steps)) > 1e-9 * steps:
            raise ConfigError(
                f"duration must be a whole multiple of the MPC period Ts = {self.mpc.ts} s, "
                f"got {duration} s"
            )
        settle = finite_number("settle_time", self.settle_time)
        last = duration - self.mpc.ts
        if not 0 <= settle <= last:
            raise ConfigError(
                f"settle_time must be in [0, duration - Ts = {last:g}] s (so that samples remain "
                f"after it), got {settle}"
            )
        if not _NAME.fullmatch(str(self.name)):
            raise ConfigError(
                f"name must be letters, digits, '.', '_' or '-' (a folder name, not starting "
                f"with '.' or '-'), got {self.name!r}"
            )
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "settle_time", settle)
        object.__setattr__(self, "r0", _vec3("initial position", self.r0))
        if not isinstance(self.conditions, Conditions):
            raise ConfigError("conditions must be a Conditions")
        if self.heading is not None and not isinstance(self.heading, Heading):
            raise ConfigError("heading must be a Heading or None")
        # a World by what it has (quadmpc.sim.sky.world imports this module: no import back)
        if self.world is not None and not all(
            callable(getattr(self.world, a, None)) for a in ("parts", "shapes", "to_tables")
        ):
            raise ConfigError("world must be a World (quadmpc.sim.sky.world) or None")
        for name, (lo, hi), unit in (("mpc_mass", MASS_RANGE, "kg"), ("mpc_g", G_RANGE, "m/s^2")):
            v = getattr(self, name)
            if v is not None:
                v = finite_number(f"mpc.{name[4:]}", v, unit)
                if not lo <= v <= hi:
                    raise ConfigError(f"mpc.{name[4:]} must be in [{lo:g}, {hi:g}] {unit}, got {v}")
                object.__setattr__(self, name, v)
        # every command the run will use, sampled at the MPC times (any shape: a helix can
        # climb out of range even though each of its parameters is modest)
        t = self.mpc.ts * np.arange(round(steps))
        worst = float(np.max(np.abs(self.reference(t)))) if t.size else 0.0
        if not worst <= MAX_POSITION:
            raise ConfigError(
                f"reference: the command reaches {worst:.3g} m; positions must stay within "
                f"+-{MAX_POSITION:g} m"
            )

    def disturbance(self, t: float) -> tuple[float, float, float]:
        """Sum of the external forces [N] acting at time t [s]."""
        fx = fy = fz = 0.0
        for d in self.disturbances:
            if d.t_start <= t < d.t_end:
                fx += d.force[0]
                fy += d.force[1]
                fz += d.force[2]
        return fx, fy, fz

    def window(self, t_k: float) -> np.ndarray:
        """The future commands r_d(t_k + Ts .. t_k + N Ts), shape (N, 3), for ``preview``."""
        return self.reference(t_k + self.mpc.ts * np.arange(1, self.mpc.N + 1))

    def force_schedule(self, dt: float, n_steps: int) -> dict[int, tuple[float, float, float]]:
        """The total external force by physics step: {step index: force from that step on}.

        Each force acts on the steps n with round(t_start/dt) <= n < round(t_end/dt), i.e. its
        switch times are rounded to the nearest physics step; index 0 is always present.
        """
        bounds = []
        for d in self.disturbances:
            n0 = round(d.t_start / dt)
            n1 = round(d.t_end / dt) if math.isfinite(d.t_end) else max(n0 + 1, n_steps)
            if n1 <= n0:
                raise ConfigError(
                    f"disturbance from {d.t_start} s to {d.t_end} s is shorter than half a "
                    f"physics step ({dt:g} s): it would never act"
                )
            bounds.append((n0, n1, d.force))
        edges = sorted({0, *(b[0] for b in bounds), *(b[1] for b in bounds)})
        out = {}
        for n in edges:
            if n >= n_steps:
                continue
            f = [0.0, 0.0, 0.0]
            for n0, n1, force in bounds:
                if n0 <= n < n1:
                    f = [f[i] + force[i] for i in range(3)]
            out[n] = (f[0], f[1], f[2])
        return out

    def with_mpc(self, **changes: object) -> Scenario:
        """The same scenario with some MPC settings changed (validated by MPCConfig)."""
        return replace(self, mpc=replace(self.mpc, **changes))


def _three(v: object) -> bool:
    """A sequence of three entries: a list, a tuple or a 1-D numpy array (not a str)."""
    if isinstance(v, np.ndarray):
        return v.shape == (3,)
    return not isinstance(v, str | bytes) and isinstance(v, Sequence) and len(v) == 3


def _vec3(name: str, v: object) -> tuple[float, float, float]:
    if not _three(v):
        raise ConfigError(f"{name} must be 3 finite numbers [m], got {v!r}")
    x, y, z = (finite_number(f"{name}[{i}]", c) for i, c in enumerate(v))
    if max(abs(x), abs(y), abs(z)) > MAX_POSITION:
        raise ConfigError(f"{name} must be within +-{MAX_POSITION:g} m, got {list(v)!r}")
    return (x, y, z)


@dataclass(frozen=True)
class Pulse:
    """A rectangular pulse on one axis: base + amplitude e_axis for t_on <= t < t_off.

    Decision 7 (Fig. 6): amplitude 1 m in x from 1 s to 11 s about [0, 0, 10].
    """

    amplitude: float = 1.0
    t_on: float = 1.0
    t_off: float = 11.0
    axis: str = "x"
    base: tuple[float, float, float] = (0.0, 0.0, 10.0)
    kind: str = field(default="pulse", init=False)

    def __post_init__(self) -> None:
        if self.axis not in ("x", "y", "z"):
            raise ConfigError(f"reference.axis must be one of x, y, z, got {self.axis!r}")
        for name in ("amplitude", "t_on", "t_off"):
            object.__setattr__(self, name, finite_number(f"reference.{name}", getattr(self, name)))
        if not self.t_off > self.t_on:
            raise ConfigError(f"reference.t_off must be > t_on = {self.t_on} s, got {self.t_off}")
        object.__setattr__(self, "base", _vec3("reference.base", self.base))

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.tile(np.asarray(self.base), (t.size, 1))
        on = (t >= self.t_on) & (t < self.t_off)
        out[on, "xyz".index(self.axis)] += self.amplitude
        return out

    def setpoint(self, t: np.ndarray) -> TrajectorySetpoint:
        """Position, velocity and acceleration at times ``t`` [s]: zero derivatives (a jump)."""
        return _held(self(t))

    def params(self) -> dict[str, Any]:
        return {
            "amplitude": self.amplitude,
            "t_on": self.t_on,
            "t_off": self.t_off,
            "axis": self.axis,
            "base": list(self.base),
        }


@dataclass(frozen=True)
class Helix:
    """r_d = [R cos wt, -R sin wt, c t + z0] (decision 8, what Fig. 7 shows).

    ``printed=True`` gives the formula exactly as the paper prints it,
    r_d = [R cos wt, -R cos wt, c t + z0], a straight line in x = -y.
    """

    radius: float = 2.0
    omega: float = 0.2
    climb: float = 0.3
    z0: float = 1.0
    printed: bool = False
    kind: str = field(default="helix", init=False)

    def __post_init__(self) -> None:
        for name in ("radius", "omega", "climb", "z0"):
            object.__setattr__(self, name, finite_number(f"reference.{name}", getattr(self, name)))
        if not isinstance(self.printed, bool):
            raise ConfigError(f"reference.printed must be true or false, got {self.printed!r}")

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if t.ndim != 1:
            t = np.atleast_1d(t)
        wt = self.omega * t
        c = np.cos(wt)
        out = np.empty((t.size, 3))  # (the MPC's preview calls this every step: no stacking)
        out[:, 0] = self.radius * c
        out[:, 1] = -self.radius * (c if self.printed else np.sin(wt))
        out[:, 2] = self.climb * t + self.z0
        return out

    def setpoint(self, t: np.ndarray) -> TrajectorySetpoint:
        """Position, velocity and acceleration at times ``t`` [s], analytic:
        v = [-R w sin wt, -R w cos wt, c], a = [-R w^2 cos wt, R w^2 sin wt, 0]
        (printed: v_y = R w sin wt, a_y = R w^2 cos wt)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        R, w = self.radius, self.omega
        c, s = np.cos(w * t), np.sin(w * t)
        vy, ay = (R * w * s, R * w * w * c) if self.printed else (-R * w * c, R * w * w * s)
        zero = np.zeros(t.size)
        return TrajectorySetpoint(
            self(t),
            np.column_stack([-R * w * s, vy, np.full(t.size, self.climb)]),
            np.column_stack([-R * w * w * c, ay, zero]),
        )

    def params(self) -> dict[str, Any]:
        return {
            "radius": self.radius,
            "omega": self.omega,
            "climb": self.climb,
            "z0": self.z0,
            "printed": self.printed,
        }


def _timed_points(
    name: str, points: object
) -> tuple[tuple[float, tuple[float, float, float]], ...]:
    try:
        pairs = list(points)  # type: ignore[call-overload]
        items = [
            (finite_number(f"{name}[{i}].t", t), _vec3(f"{name}[{i}].position", p))
            for i, (t, p) in enumerate(pairs)
        ]
    except ConfigError:
        raise
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a list of (t, [x, y, z]) pairs") from None
    if not items:
        raise ConfigError(f"{name} must have at least one point")
    ts = [t for t, _ in items]
    if ts[0] < 0:
        raise ConfigError(f"{name} times must be >= 0 s, got {ts[0]}")
    if any(b <= a for a, b in itertools.pairwise(ts)):
        raise ConfigError(f"{name} times must increase strictly, got {ts}")
    for i, (a, b) in enumerate(itertools.pairwise(ts), start=1):
        if b - a < MIN_STEP * (1.0 - 1e-6):  # (the allowance of flight_file.read)
            raise ConfigError(
                f"{name}[{i}].t: {b:g} s is {b - a:g} s after {name}[{i - 1}].t; points must be "
                f">= {MIN_STEP:g} s apart (the shortest physics step: no run samples its "
                "reference more finely)"
            )
    return tuple(items)


@dataclass(frozen=True)
class Steps:
    """Piecewise-constant command: position p_i from t_i until the next step (held at the end).

    Before the first step the first position is held. Decision 9 (Figs. 8-9) is
    [(0, [0, 0, 3]), (10, [2, 0, 3]), (20, [2, 2, 3]), (40, [0, 0, 0])].
    """

    steps: tuple[tuple[float, tuple[float, float, float]], ...]
    kind: str = field(default="steps", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "steps", _timed_points("reference.steps", self.steps))

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ts = np.array([s[0] for s in self.steps])
        ps = np.array([s[1] for s in self.steps])
        idx = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1)
        return ps[idx]

    def setpoint(self, t: np.ndarray) -> TrajectorySetpoint:
        """Position, velocity and acceleration at times ``t`` [s]: zero between the steps."""
        return _held(self(t))

    def params(self) -> dict[str, Any]:
        return {"steps": [{"t": t, "position": list(p)} for t, p in self.steps]}


@dataclass(frozen=True)
class Waypoints:
    """Linear interpolation between timed waypoints, held before the first and after the last."""

    points: tuple[tuple[float, tuple[float, float, float]], ...]
    kind: str = field(default="waypoints", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", _timed_points("reference.waypoints", self.points))

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ts = np.array([s[0] for s in self.points])
        ps = np.array([s[1] for s in self.points])
        return np.column_stack([np.interp(t, ts, ps[:, i]) for i in range(3)])

    def setpoint(self, t: np.ndarray) -> TrajectorySetpoint:
        """Position, velocity and acceleration at times ``t`` [s], exact for the lines: the
        velocity is the slope of the segment t lies on (of the one that starts at t, at a
        waypoint), zero before the first and from the last waypoint on; the acceleration is zero
        (the corners' impulses are left out, as for :class:`Steps`)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ts = np.array([s[0] for s in self.points])
        ps = np.array([s[1] for s in self.points])
        vel = np.zeros((t.size, 3))
        if ts.size > 1:
            slope = np.diff(ps, axis=0) / np.diff(ts)[:, None]
            seg = np.searchsorted(ts, t, side="right") - 1
            on = (seg >= 0) & (seg < ts.size - 1)
            vel[on] = slope[seg[on]]
        return TrajectorySetpoint(self(t), vel, np.zeros((t.size, 3)))

    def params(self) -> dict[str, Any]:
        return {"waypoints": [{"t": t, "position": list(p)} for t, p in self.points]}


MAX_MINSNAP_WAYPOINTS = 10_000
"""Most waypoints a :class:`MinSnap` takes (its sparse KKT solve takes about 4 s at 10^4)."""


@dataclass(frozen=True)
class MinSnap:
    """The minimum-snap trajectory through timed waypoints (Mellinger and Kumar, ICRA 2011).

    Per axis a polynomial of order 7 between consecutive waypoints, through every waypoint at its
    time, with continuous velocity, acceleration, jerk and snap at the interior waypoints and at
    rest (zero velocity, acceleration and jerk) at the first and the last; among those, the one of
    least integral of the squared snap (the QP of D. Mellinger and V. Kumar, "Minimum snap
    trajectory generation and control for quadrotors", ICRA 2011, Sec. IV, solved through its
    KKT system: :func:`quadmpc.sim.run.minsnap.coefficients`). The first waypoint is held before
    its time and the last after its time (zero derivatives).

    Parameters
    ----------
    points : tuple of (t, (x, y, z))
        At least 2 waypoints, times [s] strictly increasing from >= 0, positions [m] world frame;
        the longest segment at most :data:`~quadmpc.sim.run.minsnap.MAX_DURATION_RATIO` times
        the shortest.
    """

    points: tuple[tuple[float, tuple[float, float, float]], ...]
    kind: str = field(default="minsnap", init=False)
    coef: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:

        pts = _timed_points("reference.waypoints", self.points)
        if not 2 <= len(pts) <= MAX_MINSNAP_WAYPOINTS:
            raise ConfigError(
                f"reference.waypoints: a minsnap reference needs 2 to {MAX_MINSNAP_WAYPOINTS} "
                f"waypoints, got {len(pts)}"
            )
        ts = np.array([t for t, _ in pts])
        if ts[-1] > MAX_DURATION:
            raise ConfigError(
                f"reference.waypoints times must be <= {MAX_DURATION:g} s (the longest run), "
                f"got {ts[-1]:g}"
            )
        dur = np.diff(ts)
        if dur.max() > minsnap.MAX_DURATION_RATIO * dur.min():
            i, j = int(np.argmin(dur)), int(np.argmax(dur))
            raise ConfigError(
                f"reference.waypoints: the segment from waypoint {j} to {j + 1} ({dur[j]:g} s) "
                f"is more than {minsnap.MAX_DURATION_RATIO:g} times longer than the one from "
                f"{i} to {i + 1} ({dur[i]:g} s); the minimum-snap solve is unreliable beyond "
                "that ratio: add waypoints to the long segment"
            )
        coef = minsnap.coefficients(ts, np.array([p for _, p in pts]))
        coef.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "coef", coef)
        object.__setattr__(self, "_ts", ts)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        return self.derivative(t, 0)

    def derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        """The ``order``-th time derivative at times ``t`` [s], shape (n, 3), world frame:
        0 position [m], 1 velocity [m/s], 2 acceleration [m/s^2], 3 jerk, 4 snap, ...
        (analytic, from the polynomials)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return minsnap.evaluate(self._ts, self.coef, t, order)  # type: ignore[attr-defined]

    def setpoint(self, t: np.ndarray) -> TrajectorySetpoint:
        """Position, velocity and acceleration at times ``t`` [s], analytic (the polynomials'
        derivatives); held (zero derivatives) before the first and after the last waypoint."""
        return TrajectorySetpoint(*(self.derivative(t, r) for r in range(3)))

    def params(self) -> dict[str, Any]:
        return {"waypoints": [{"t": t, "position": list(p)} for t, p in self.points]}


MAX_LISSAJOUS_HZ = 5.0
"""Highest Lissajous frequency [Hz]: the Nyquist frequency of the paper's MPC period (0.1 s)."""


def _vec3_range(name: str, v: object, lo: float, hi: float, unit: str) -> tuple[float, ...]:
    if isinstance(v, str | bytes) or not isinstance(v, Sequence) or len(v) != 3:
        raise ConfigError(f"{name} must be 3 numbers in [{lo:g}, {hi:g}] {unit}, got {v!r}")
    out = tuple(finite_number(f"{name}[{i}]", c, unit) for i, c in enumerate(v))
    for i, c in enumerate(out):
        if not lo <= c <= hi:
            raise ConfigError(f"{name}[{i}] must be in [{lo:g}, {hi:g}] {unit}, got {c:g}")
    return out


@dataclass(frozen=True)
class Lissajous:
    """r_d = center + A sin(2 pi f t + phase), per axis (a figure-eight by default).

    The defaults, A = [1, 1, 0] m and f = [0.1, 0.2, 0] Hz about [0, 0, 1] m, trace a figure
    eight in the horizontal plane 1 m up: y at twice the frequency of x, one loop every 10 s,
    passing through the center at t = 0 with velocity 2 pi [0.1, 0.2, 0] m/s.

    Parameters
    ----------
    amplitude : 3 floats
        A [m], each in [0, MAX_POSITION].
    frequency : 3 floats
        f [Hz], each in [0, MAX_LISSAJOUS_HZ].
    phase : 3 floats
        [rad], each in [-2 pi, 2 pi] (radians, not degrees).
    center : 3 floats
        [m], world frame.
    """

    amplitude: tuple[float, float, float] = (1.0, 1.0, 0.0)
    frequency: tuple[float, float, float] = (0.1, 0.2, 0.0)
    phase: tuple[float, float, float] = (0.0, 0.0, 0.0)
    center: tuple[float, float, float] = (0.0, 0.0, 1.0)
    kind: str = field(default="lissajous", init=False)

    def __post_init__(self) -> None:
        two_pi = 2.0 * math.pi
        checks = (
            ("amplitude", 0.0, MAX_POSITION, "m"),
            ("frequency", 0.0, MAX_LISSAJOUS_HZ, "Hz"),
            ("phase", -two_pi, two_pi, "rad"),
        )
        for name, lo, hi, unit in checks:
            v = _vec3_range(f"reference.{name}", getattr(self, name), lo, hi, unit)
            object.__setattr__(self, name, v)
        object.__setattr__(self, "center", _vec3("reference.center", self.center))

    def _angle(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = 2.0 * math.pi * np.asarray(self.frequency)
        return w, t[:, None] * w + np.asarray(self.phase)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        _, ang = self._angle(t)
        return np.asarray(self.center) + np.asarray(self.amplitude) * np.sin(ang)

    def setpoint(self, t: np.ndarray) -> TrajectorySetpoint:
        """Position, velocity and acceleration at times ``t`` [s], analytic, w = 2 pi f:
        v = A w cos(w t + phase), a = -A w^2 sin(w t + phase)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w, ang = self._angle(t)
        a = np.asarray(self.amplitude)
        return TrajectorySetpoint(
            np.asarray(self.center) + a * np.sin(ang),
            a * w * np.cos(ang),
            -a * w * w * np.sin(ang),
        )

    def params(self) -> dict[str, Any]:
        return {
            "amplitude": list(self.amplitude),
            "frequency": list(self.frequency),
            "phase": list(self.phase),
            "center": list(self.center),
        }


MAX_SMOOTHING_M = 10.0
"""Largest ``smoothing_m`` [m] of a :class:`FileTrajectory`."""


@dataclass(frozen=True)
class FileTrajectory:
    """A flight read from a CSV or Parquet file (:mod:`quadmpc.sim.run.flight_file` says what
    the file holds and what is refused).

    Between the samples the position is a quintic spline through them (scipy's
    ``make_interp_spline``, k = 5; fewer than 6 rows: of degree rows - 1), or, with
    ``smoothing_m`` = sigma > 0, FITPACK's smoothing spline (``splrep``, k = 5,
    s = n sigma^2: at most sigma rms from the samples, for a noisy recording). The
    velocity and acceleration are the file's columns when it has them (linear between samples),
    otherwise the spline's derivatives. Before the first sample and after the last the
    first / last position of the spline is held with zero velocity and acceleration. The
    ``yaw_deg`` column, if any, is :meth:`heading` (linear between samples).

    Parameters
    ----------
    path : str or PathLike
        The file; a relative path is taken from the working folder (``[reference] path`` in a
        scenario file is taken from the file's folder by the reader). Kept resolved (absolute).
    smoothing_m : float
        sigma [m] in [0, MAX_SMOOTHING_M]; 0 (the default): the spline interpolates.
    """

    path: str
    smoothing_m: float = 0.0
    kind: str = field(default="file", init=False)
    digest: str = field(default="", init=False, repr=False)
    samples: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        import os

        if not isinstance(self.path, str | os.PathLike):
            raise ConfigError(f"reference.path must be a file path (a string), got {self.path!r}")
        sigma = finite_number("reference.smoothing_m", self.smoothing_m, "m")
        if not 0.0 <= sigma <= MAX_SMOOTHING_M:
            raise ConfigError(
                f"reference.smoothing_m must be in [0, {MAX_SMOOTHING_M:g}] m, got {sigma}"
            )
        path = resolve_path("reference.path", self.path)
        loaded = _load_flight(str(path), sigma, *_stamp(path))
        object.__setattr__(self, "path", str(path))
        object.__setattr__(self, "smoothing_m", sigma)
        object.__setattr__(self, "digest", loaded.samples.digest)
        object.__setattr__(self, "samples", loaded.samples)
        object.__setattr__(self, "_fit", loaded)

    @property
    def has_yaw(self) -> bool:
        """Whether the file has a ``yaw_deg`` column."""
        return self.samples.yaw_deg is not None

    def heading(self) -> Heading | None:
        """The file's ``yaw_deg`` column as a heading (linear between the samples, held before
        the first and after the last), or None without the column."""
        s = self.samples
        if s.yaw_deg is None:
            return None
        return Heading(s.yaw_deg, s.t, interpolate=True)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        return self._fit.position(np.atleast_1d(np.asarray(t, dtype=float)))  # type: ignore[attr-defined]

    def setpoint(self, t: np.ndarray) -> TrajectorySetpoint:
        """Position, velocity and acceleration at times ``t`` [s] (see the class docstring)."""
        return self._fit.setpoint(np.atleast_1d(np.asarray(t, dtype=float)))  # type: ignore[attr-defined]

    def params(self) -> dict[str, Any]:
        return {"path": self.path, "smoothing_m": self.smoothing_m}

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickled as its samples, not its splines (a study sends every run's scenario to its
        workers): a worker fits them again, once per file (:func:`_fit`)."""
        return (_unpickle_file_trajectory, (self.path, self.smoothing_m, self.samples))


def _unpickle_file_trajectory(path: str, sigma: float, samples: Any) -> FileTrajectory:
    out = object.__new__(FileTrajectory)
    for name, value in (("path", path), ("smoothing_m", sigma), ("kind", "file")):
        object.__setattr__(out, name, value)
    object.__setattr__(out, "digest", samples.digest)
    object.__setattr__(out, "samples", samples)
    object.__setattr__(out, "_fit", _fit(samples, sigma))
    return out


def _stamp(path: Any) -> tuple[int, int]:
    """(mtime_ns, size) of the file, or (-1, -1) when it cannot be seen (the reader says why)."""
    try:
        st = path.stat()
    except OSError:
        return -1, -1
    return st.st_mtime_ns, st.st_size


class _FlightFit:
    """The splines of a flight file and their evaluation (vectorised: numpy, scipy)."""

    def __init__(self, samples: Any, sigma: float) -> None:
        # imported on use, for import cost: scipy
        from scipy.interpolate import BSpline, make_interp_spline, splrep

        self.samples = s = samples
        t, p = s.t, s.position
        k = min(5, t.size - 1)  # 2 rows: a line (its acceleration zero)
        if sigma > 0.0:
            self.splines = tuple(
                BSpline(*splrep(t, p[:, i], k=k, s=t.size * sigma**2)) for i in range(3)
            )
        else:
            self.splines = (make_interp_spline(t, p, k=k),)
        self.deriv = [
            tuple(b.derivative(r) for b in self.splines) if r <= k else None for r in (1, 2)
        ]
        self.t0, self.t1 = float(t[0]), float(t[-1])

    @staticmethod
    def _eval(splines: tuple[Any, ...], t: np.ndarray) -> np.ndarray:
        if len(splines) == 1:
            return splines[0](t)
        return np.column_stack([b(t) for b in splines])

    def position(self, t: np.ndarray) -> np.ndarray:
        return self._eval(self.splines, np.clip(t, self.t0, self.t1))

    def setpoint(self, t: np.ndarray) -> TrajectorySetpoint:
        inside = ((t >= self.t0) & (t <= self.t1))[:, None]
        tc = np.clip(t, self.t0, self.t1)
        s = self.samples
        out = []
        for r, given in ((1, s.velocity), (2, s.acceleration)):
            spline = self.deriv[r - 1]
            if given is not None:
                d = np.column_stack([np.interp(tc, s.t, given[:, i]) for i in range(3)])
            elif spline is None:  # a derivative of higher order than the spline
                d = np.zeros((t.size, 3))
            else:
                d = self._eval(spline, tc)
            out.append(np.where(inside, d, 0.0))
        return TrajectorySetpoint(self.position(t), out[0], out[1])


_FITS: dict[tuple[str, float], _FlightFit] = {}
"""The splines of the last few files fitted, by (SHA-256 of the file, smoothing_m)."""


def _fit(samples: Any, sigma: float) -> _FlightFit:
    """The splines of ``samples``, fitted once per file content and smoothing."""
    key = (samples.digest, sigma)
    fit = _FITS.get(key)
    if fit is None:
        fit = _FlightFit(samples, sigma)
        if len(_FITS) >= 4:
            _FITS.pop(next(iter(_FITS)))
        _FITS[key] = fit
    return fit


@functools.lru_cache(maxsize=4)
def _load_flight(path: str, sigma: float, mtime_ns: int, size: int) -> _FlightFit:
    """A flight file read and fitted once per (path, smoothing, modification time, size): a
    study reads the same file for each of its configurations."""
    from pathlib import Path

    return _fit(flight_file.read(Path(path), MAX_DURATION, MAX_POSITION, MIN_STEP), sigma)


@dataclass(frozen=True)
class Heading:
    """A heading command psi_d(t): one value, or one per step / waypoint of the reference.

    The heading is the angle of the body x axis about world z (yaw, ZYX convention). It is
    composed with the tilt of Sec. 3.4 so that the thrust direction is unchanged
    (:func:`quadmpc.attitude.setpoint.thrust_setpoint`): the MPC, its thrust set and so the
    tilt constraint never see it.

    Parameters
    ----------
    yaw_deg : tuple of floats
        Heading(s) [deg]; one value: held for the whole run. Several: one per point of
        ``times`` (the reference's steps or waypoints, or a file's samples). An ndarray (a
        file's column, :meth:`FileTrajectory.heading`) is checked vectorised; kept as a tuple.
    times : tuple of floats
        The times [s] of the values; empty for a constant heading.
    interpolate : bool
        False: each value is held from its time until the next (like ``Steps``); True: linear
        interpolation between the values (like ``Waypoints``, in degrees as given, so a user who
        wants to turn through 180 deg writes 0, 90, 180 rather than relying on wrapping).
    """

    yaw_deg: tuple[float, ...]
    times: tuple[float, ...] = ()
    interpolate: bool = False

    def __post_init__(self) -> None:
        ys = self.yaw_deg
        if isinstance(ys, np.ndarray):  # a file's column (FileTrajectory.heading): vectorised
            ys = _finite_array("reference.yaw_deg", ys, "deg")
        elif isinstance(ys, int | float) and not isinstance(ys, bool):
            ys = (ys,)
        if isinstance(ys, str | bytes) or not isinstance(ys, Sequence | np.ndarray) or not len(ys):
            raise ConfigError(f"reference.yaw_deg must be a number or a list, got {ys!r}")
        if not isinstance(ys, np.ndarray):
            ys = np.array(
                [finite_number(f"reference.yaw_deg[{i}]", v, "deg") for i, v in enumerate(ys)]
            )
        if np.any(np.abs(ys) > 3600.0):
            raise ConfigError(f"reference.yaw_deg must be within +-3600 deg, got {ys.tolist()!r}")
        times = self.times
        ts = _finite_array("heading times", np.asarray(times, dtype=float).ravel(), "s")
        if (ys.size > 1 or ts.size) and ts.size != ys.size:
            raise ConfigError(
                f"reference.yaw_deg: a list needs one value per step or waypoint, "
                f"{ts.size} here, got {ys.size} (one number holds one heading throughout)"
            )
        object.__setattr__(self, "yaw_deg", tuple(ys.tolist()))
        object.__setattr__(self, "times", tuple(ts.tolist()) if ys.size > 1 else ())
        # the arrays __call__ uses (not fields: equality and the TOML are the tuples)
        object.__setattr__(self, "_rad", np.radians(ys))
        object.__setattr__(self, "_ts", ts if ys.size > 1 else ts[:0])

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """psi_d at times ``t`` [s] (n,), in radians (n,)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ys: np.ndarray = self._rad  # type: ignore[attr-defined]
        if ys.size == 1:
            return np.full(t.size, ys[0])
        ts: np.ndarray = self._ts  # type: ignore[attr-defined]
        if self.interpolate:
            return np.interp(t, ts, ys)
        return ys[np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ys.size - 1)]


def _finite_array(name: str, values: np.ndarray, unit: str) -> np.ndarray:
    """``values`` as a float array if every entry is finite, else a ConfigError naming the first
    bad index (the vectorised counterpart of ``finite_number``)."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be finite numbers [{unit}]") from None
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise ConfigError(f"{name}[{i}] must be a finite number [{unit}], got {arr[i]}")
    return arr


def pulse_reference(t: np.ndarray) -> np.ndarray:
    """Decision 7: r_d,x = 1 m for 1 s <= t < 11 s, else 0; r_d,y = 0; r_d,z = 10 m."""
    return Pulse()(t)


def spiral_reference(t: np.ndarray) -> np.ndarray:
    """Decision 8: the helix r_d = [2 cos 0.2t, -2 sin 0.2t, 0.3t + 1] (what Fig. 7 shows)."""
    return Helix()(t)


def spiral_printed_reference(t: np.ndarray) -> np.ndarray:
    """Decision 8: the formula as printed, r_d = [2 cos 0.2t, -2 cos 0.2t, 0.3t + 1]."""
    return Helix(printed=True)(t)


ABRUPT_STEPS = Steps(
    (
        (0.0, (0.0, 0.0, 3.0)),
        (10.0, (2.0, 0.0, 3.0)),
        (20.0, (2.0, 2.0, 3.0)),
        (40.0, (0.0, 0.0, 0.0)),
    )
)


def abrupt_reference(t: np.ndarray) -> np.ndarray:
    """Decision 9: from [0, 0, 3]: x -> 2 m at 10 s, y -> 2 m at 20 s, all -> 0 at 40 s."""
    return ABRUPT_STEPS(t)


PULSE_MPC = MPCConfig()  # Sec. 4: phi_max 10 deg, f_max 10 N, f_min 2 N, N 70, M 10
FAST_MPC = replace(PULSE_MPC, phi_max=math.radians(12.0), f_max=13.0)  # decision 10


def pulse(N: int = 70, M: int = 10) -> Scenario:
    """Fig. 6: the pulse in x from [0, 0, 10] for 20 s (decision 7).

    Named ``pulse`` whatever the horizons: a run's name adds them (``pulse-N20-M10-full``,
    :mod:`quadmpc.sim.run.naming`) when they differ from the paper's N = 70, M = 10.
    """
    return Scenario(
        name="pulse",
        duration=20.0,
        r0=(0.0, 0.0, 10.0),
        reference=Pulse(),
        mpc=replace(PULSE_MPC, N=N, M=M),
        description="Fig. 6: 1 m pulse in x, 1 s to 11 s, from [0, 0, 10]",
    )


def spiral() -> Scenario:
    """Fig. 7: the helix from the origin for 60 s, phi_max 12 deg, f_max 13 N (decisions 8, 10)."""
    return Scenario(
        name="spiral",
        duration=60.0,
        r0=(0.0, 0.0, 0.0),
        reference=Helix(),
        mpc=FAST_MPC,
        settle_time=20.0,
        description="Fig. 7: helix [2cos0.2t, -2sin0.2t, 0.3t+1] from the origin",
    )


def spiral_printed() -> Scenario:
    """Fig. 7 with the reference exactly as printed (x and y move together, decision 8)."""
    return replace(
        spiral(),
        name="spiral-printed",
        reference=Helix(printed=True),
        description="Fig. 7 as printed: [2cos0.2t, -2cos0.2t, 0.3t+1] from the origin",
    )


def abrupt() -> Scenario:
    """Figs. 8-9: steps at 10, 20 and 40 s and +4 N along +z from 30 s (decision 9)."""
    return Scenario(
        name="abrupt",
        duration=60.0,
        r0=(0.0, 0.0, 3.0),
        reference=ABRUPT_STEPS,
        disturbances=(ForceStep(30.0, (0.0, 0.0, 4.0)),),
        mpc=FAST_MPC,
        settle_time=0.0,
        description="Figs. 8-9: steps in x (10 s), y (20 s), 4 N up (30 s), all to 0 (40 s)",
    )


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "pulse": pulse,
    "spiral": spiral,
    "spiral-printed": spiral_printed,
    "abrupt": abrupt,
}
"""The paper's single scenarios by name."""


def sweep(name: str) -> tuple[Scenario, ...]:
    """The paper's horizon sweeps: ``sweep-N`` (N = 20, 40, 70, 80; M = 10) and ``sweep-M``
    (M = 3, 5, 10; N = 70), both on the pulse (Fig. 6a, 6b)."""
    if name == "sweep-N":
        return tuple(pulse(N=n, M=10) for n in (20, 40, 70, 80))
    if name == "sweep-M":
        return tuple(pulse(N=70, M=m) for m in (3, 5, 10))
    raise ConfigError(f"unknown sweep {name!r}; choose one of sweep-N, sweep-M")


def get(name: str) -> Scenario:
    """A paper scenario by name; a clear error lists the names otherwise."""
    try:
        return SCENARIOS[name]()
    except (KeyError, TypeError):
        names = ", ".join(SCENARIOS)
        raise ConfigError(f"unknown scenario {name!r}; choose one of {names}") from None
