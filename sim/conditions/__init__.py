"""Run conditions: wind, rotor drag, sensor imperfections and a position estimator (issue 7).

Pure numpy / plain-float math, fed by the plant; nothing here imports mujoco or rerun (a test
parses these files and checks). Every component is off by default, has one frozen, validated
dataclass of parameters, and takes its randomness as a seed or a ``numpy.random.Generator``.

Modules (import them directly, e.g. ``from quadmpc.sim.conditions.wind import WindConfig``):

- :mod:`~quadmpc.sim.conditions.wind`: mean wind + Dryden turbulence (MIL-F-8785C) + 1-cosine
  gusts, generated once per run at the physics step: ``wind_series(cfg, dt, n) -> (n, 3)``.
- :mod:`~quadmpc.sim.conditions.aero`: linear rotor drag (Faessler, Franchi, Scaramuzza, RA-L
  2018) as a world-frame force from the air-relative velocity, plain floats per step.
- :mod:`~quadmpc.sim.conditions.sensors`: noise, bias, latency and sample-and-hold of what the
  controllers see, all noise drawn once per run.
- :mod:`~quadmpc.sim.conditions.estimator`: a per-axis linear Kalman filter on the double
  integrator of eq. (1), run at the position-measurement rate.

Order of calls in the 1 kHz cascade, per physics step ``i`` (``t = i dt``)::

    # once per run
    W   = wind_series(wind_cfg, dt, n).tolist()          # list of [wx, wy, wz], world frame
    drag = aero_cfg.force_function()                     # or None when aero_cfg.enabled is False
    sm  = SensorModel(sensor_cfg, dt, n)                 # pre-draws every noise sample
    kf  = KalmanFilter(kalman_cfg, sensor_cfg.sample_period(dt), sigma_p, lag_s)  # if enabled
    # each physics step i, before mj_step
    wx, wy, wz = W[i]
    fx, fy, fz = drag(qw, qx, qy, qz, vx - wx, vy - wy, vz - wz)  # -> d.xfrc_applied[body, :3]
    # (the caller adds this to any scenario force of its own)
    # each physics step i, where the controllers read the state (after mj_step / mj_forward)
    mp = sm.position_velocity(i, px, py, pz, vx, vy, vz)  # mocap-like, delayed and held
    mq = sm.attitude(i, qw, qx, qy, qz)                   # inner loop's attitude (onboard)
    mw = sm.gyro(i, wx_b, wy_b, wz_b)                     # inner loop's body rates (onboard)
    if kf is not None and sm.fresh(i):                    # a new position sample arrived
        kf.step_over(mp[0], mp[1], mp[2], pieces)         # the commands (eq. 4) since the last
    # each MPC step (every Ts): the MPC's state = kf.predict_over(the commands since the
    # latest sample's step), the estimate brought to now (or mp when the filter is off)
"""

from __future__ import annotations

import numbers

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.validate import finite_number

Vec3 = tuple[float, float, float]


def _parts(name: str, owner: str | None) -> tuple[str, str, str, str | None]:
    """``name`` (a TOML key path, ``wind.sigma[1]``) as ``(path, index, field, owner)``:
    ``("wind.sigma", "[1]", "sigma", "wind")``; ``owner`` given: the owner's table instead of
    the path's head (a gust's ``wind.gusts.t_start`` is a field of ``wind.gust``)."""
    path, bracket, rest = name.partition("[")
    head, _, field = path.rpartition(".")
    return path, bracket + rest, field, owner if owner is not None else (head or None)


def bad(name: str, detail: str, value: object = None, owner: str | None = None) -> ConfigError:
    """The error about the field ``name`` names (``wind.sigma[1]``: the entry 1 of field
    ``sigma`` of ``[wind]``), ``detail`` what follows the name: the message reads ``name
    detail`` and the error carries the field, so that the edge can name it in its caller's
    words (:func:`quadmpc.settings.reworded`)."""
    path, index, field, own = _parts(name, owner)
    return ConfigError(detail, field=field, owner=own, index=index, value=value, name=path)


def _finite(name: str, value: object, unit: str = "", owner: str | None = None) -> float:
    """:func:`quadmpc.validate.finite_number`, its error about the field ``name`` names."""
    path, index, field, own = _parts(name, owner)
    try:
        return finite_number(field, value, unit, owner=own, index=index)
    except ConfigError as exc:
        raise exc.named(path) from None


def nonnegative(name: str, value: object, unit: str = "", owner: str | None = None) -> float:
    """A finite number >= 0, or a ConfigError naming ``name`` (a TOML key path) and the range
    (about the field it names, of ``owner``'s table when given: :func:`bad`)."""
    x = _finite(name, value, unit, owner)
    if x < 0.0:
        raise bad(name, "must be >= 0" + (f" [{unit}]" if unit else "") + f", got {x!r}", x, owner)
    return x


def at_most(
    name: str,
    value: float | tuple[float, ...],
    hi: float,
    unit: str = "",
    owner: str | None = None,
) -> None:
    """ConfigError naming ``name`` unless every entry of ``value`` lies within +-``hi``.

    The conditions' bounds are wide (no real vehicle, sensor or wind comes near them); they
    exist so that an absurd value is bad input, not an overflow deep in a run.
    """
    for v in value if isinstance(value, tuple) else (value,):
        if abs(v) > hi:
            u = f" {unit}" if unit else ""
            raise bad(name, f"must be within +-{hi:g}{u}, got {value!r}", value, owner)


def positive(name: str, value: object, unit: str = "", owner: str | None = None) -> float:
    """A finite number > 0, or a ConfigError naming ``name`` and the range."""
    x = _finite(name, value, unit, owner)
    if not x > 0.0:
        raise bad(name, "must be > 0" + (f" [{unit}]" if unit else "") + f", got {x!r}", x, owner)
    return x


def vec3(
    name: str, value: object, unit: str = "", *, nonneg: bool = False, owner: str | None = None
) -> Vec3:
    """Three finite numbers (x, y, z) as a tuple of floats; ``nonneg`` also asks each >= 0."""
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        raise bad(name, f"must be 3 finite numbers (x, y, z) [{unit}], got {value!r}", value, owner)
    items = tuple(value)  # type: ignore[call-overload]
    if len(items) != 3:
        raise bad(name, f"must have 3 entries (x, y, z), got {len(items)}: {value!r}", value, owner)
    check = nonnegative if nonneg else _finite
    a, b, c = (check(f"{name}[{i}]", v, unit, owner) for i, v in enumerate(items))
    return (a, b, c)


def seed_value(name: str, value: object) -> int:
    """A seed for ``numpy.random.SeedSequence``: an integer >= 0 (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
        raise bad(name, f"must be an integer >= 0, got {value!r}", value)
    return int(value)


def whole_steps(name: str, seconds: float, dt: float) -> int:
    """``seconds / dt`` as an int >= 0 if it is a whole number of steps, else a ConfigError."""
    dt = positive("dt (physics step)", dt, "s")
    k = round(seconds / dt)
    if abs(k * dt - seconds) > 1e-9 * max(dt, abs(seconds)):
        raise bad(
            name,
            f"= {seconds:g} s must be a whole number of physics steps of {dt:g} s "
            f"(nearest: {k} steps = {k * dt:g} s)",
            seconds,
        )
    return int(k)


def child_generators(seed: int, rng: np.random.Generator | None, k: int) -> list:
    """``k`` independent generators: spawned from ``rng`` if given, else from ``seed``.

    One stream per channel keeps each channel's draws independent of the others and of the run
    length (a longer run extends, and does not reshuffle, a shorter one's series).
    """
    if rng is None:
        return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(k)]
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"rng must be a numpy.random.Generator or None, got {rng!r}")
    return rng.spawn(k)


def steps_count(n: object) -> int:
    """A number of physics steps: an integer >= 0."""
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 0:
        raise ConfigError(f"n (number of physics steps) must be an integer >= 0, got {n!r}")
    return int(n)


__all__ = [
    "Vec3",
    "at_most",
    "bad",
    "child_generators",
    "nonnegative",
    "positive",
    "seed_value",
    "steps_count",
    "vec3",
    "whole_steps",
]
