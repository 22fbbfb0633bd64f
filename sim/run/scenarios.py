"""The paper's scenarios (Sec. 4), exactly as settled in the project's paper decisions 7-10.

A scenario is data: the start position, the command r_d(t), an external-force schedule, the
duration and the MPC settings it runs with. This module is pure numpy; the plant is elsewhere.
"""

from __future__ import annotations

import itertools
import math
import numbers
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple, Union

import numpy as np

from quadmpc.mpc.config import G_RANGE, MASS_RANGE, MPCConfig
from quadmpc.mpc.errors import ConfigError
from quadmpc.mpc.validate import finite_number
from quadmpc.sim.conditions.bundle import Conditions

MAX_DURATION = 3600.0
"""Longest run [s]: 3.6 million physics steps, about 2 GB of signals."""

MAX_POSITION = 1e6
"""Largest coordinate [m] a start or a command may have (1000 km: far beyond any multirotor
flight, yet small enough that squares of errors stay finite in double precision). A run is
separately ended as diverged when the vehicle leaves the 1 km box of the plant."""

_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]{0,99}")

Reference = Union["Pulse", "Helix", "Steps", "Waypoints"]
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
        if isinstance(f, str | bytes) or not isinstance(f, Sequence) or len(f) != 3:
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


def _vec3(name: str, v: object) -> tuple[float, float, float]:
    if isinstance(v, str | bytes) or not isinstance(v, Sequence) or len(v) != 3:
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
        t = np.atleast_1d(np.asarray(t, dtype=float))
        wt = self.omega * t
        y = -self.radius * (np.cos(wt) if self.printed else np.sin(wt))
        return np.column_stack([self.radius * np.cos(wt), y, self.climb * t + self.z0])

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
        ``times`` (the reference's steps or waypoints).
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
        if isinstance(ys, int | float) and not isinstance(ys, bool):
            ys = (ys,)
        if isinstance(ys, str | bytes) or not isinstance(ys, Sequence) or not ys:
            raise ConfigError(f"reference.yaw_deg must be a number or a list, got {ys!r}")
        ys = tuple(finite_number(f"reference.yaw_deg[{i}]", v, "deg") for i, v in enumerate(ys))
        if any(abs(v) > 3600.0 for v in ys):
            raise ConfigError(f"reference.yaw_deg must be within +-3600 deg, got {list(ys)!r}")
        ts = tuple(float(t) for t in self.times)
        if (len(ys) > 1 or ts) and len(ts) != len(ys):
            raise ConfigError(
                f"reference.yaw_deg: a list needs one value per step or waypoint, "
                f"{len(ts)} here, got {len(ys)} (one number holds one heading throughout)"
            )
        object.__setattr__(self, "yaw_deg", ys)
        object.__setattr__(self, "times", ts if len(ys) > 1 else ())

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """psi_d at times ``t`` [s] (n,), in radians (n,)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ys = np.radians(np.asarray(self.yaw_deg))
        if ys.size == 1:
            return np.full(t.size, ys[0])
        ts = np.asarray(self.times)
        if self.interpolate:
            return np.interp(t, ts, ys)
        return ys[np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ys.size - 1)]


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
