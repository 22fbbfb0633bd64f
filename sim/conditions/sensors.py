"""Sensors: what the controllers see instead of the true state (noise, bias, latency, hold).

Two kinds of measurement, as on a vehicle flown in a motion-capture room:

- **Position and velocity** (world frame), from an external system such as motion capture:
  sampled every ``1 / rate_hz`` (a whole number ``H`` of physics steps), corrupted by white
  Gaussian noise of std ``position_noise_m`` / ``velocity_noise_mps`` per axis, held between
  samples (zero-order hold) and delivered ``latency_s`` (a whole number ``L`` of physics steps)
  late. At step ``i`` the controllers see the sample taken at step ``H floor((i - L) / H)``;
  before the first sample arrives (``i < L``) they see the step-0 sample (the delay line starts
  full of the initial measurement, as a filter initialised at rest would).
- **Attitude and body rates**, onboard (IMU / attitude estimator), every physics step, no delay:

  - attitude: ``q_meas = q ⊗ exp(delta / 2)``, a body-frame rotation vector ``delta`` with
    independent N(0, s^2) components, ``s = attitude_noise_deg`` (the small-angle error state of
    Sola, "Quaternion kinematics for the error-state Kalman filter", 2017, sec. 7; the rotation
    angle ``|delta|`` then has RMS ``sqrt(3) s``);
  - gyro: ``omega + b + n``, a constant bias ``b = gyro_bias_radps`` (body frame) and white
    noise ``n`` of std ``gyro_noise_radps`` per axis and per sample (the model of RotorPy's
    ``rotorpy/sensors/imu.py`` without bias drift; a noise density ``N`` [rad/s/sqrt(Hz)] at
    sample rate ``f`` corresponds to ``N sqrt(f)`` here, or ``N sqrt(f / 2)`` in RotorPy's
    convention).

Defaults: every std, the bias and the latency are 0 and ``rate_hz`` is None (a sample every
physics step): the ideal sensor of the paper, which feeds the MPC the true state.

All noise is drawn once per run (:class:`SensorModel`), four independent streams (position,
velocity, attitude, gyro) spawned from ``numpy.random.SeedSequence(seed)`` or from a Generator
passed in; the per-step methods only index plain Python lists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.settings import declare, owner
from quadmpc.sim.conditions import (
    Vec3,
    at_most,
    child_generators,
    nonnegative,
    positive,
    seed_value,
    steps_count,
    vec3,
    whole_steps,
)

__all__ = ["DelayLine", "SensorConfig", "SensorModel"]

Quat = tuple[float, float, float, float]
Six = tuple[float, float, float, float, float, float]


SENSOR_BOUNDS = (
    ("position_noise_m", 10.0, "m"),
    ("velocity_noise_mps", 10.0, "m/s"),
    ("attitude_noise_deg", 45.0, "deg"),
    ("gyro_noise_radps", 10.0, "rad/s"),
    ("gyro_bias_radps", 10.0, "rad/s"),
    ("latency_s", 1.0, "s"),
)
"""Upper bounds of the sensor settings (far beyond any real sensor; against absurd input)."""


@owner("sensors")
@dataclass(frozen=True)
class SensorConfig:
    """Sensor imperfections of one run (TOML table ``[sensors]``); defaults: ideal sensors.

    Parameters
    ----------
    position_noise_m : float
        Std of the position noise per world axis [m], >= 0.
    velocity_noise_mps : float
        Std of the velocity noise per world axis [m/s], >= 0.
    attitude_noise_deg : float
        Std of each component of the body-frame attitude error rotation vector [deg], >= 0.
    gyro_noise_radps : float
        Std of the gyro white noise per body axis and sample [rad/s], >= 0.
    gyro_bias_radps : 3 floats
        Constant gyro bias, body frame [rad/s].
    latency_s : float
        Delay of the position / velocity measurement [s], >= 0; a whole number of physics steps
        (:meth:`latency_steps`).
    rate_hz : None or float
        Position / velocity sample rate [Hz], > 0, e.g. 100 (motion capture); the physics
        rate must be a whole multiple (:meth:`hold_steps`). None: every physics step.
    seed : int
        Seed of the noise (>= 0); ignored when a Generator is passed to :class:`SensorModel`.
    """

    position_noise_m: float = declare(
        0.0, doc="std of the position noise per world axis", unit="m", range=">= 0"
    )
    velocity_noise_mps: float = declare(
        0.0, doc="std of the velocity noise per world axis", unit="m/s", range=">= 0"
    )
    attitude_noise_deg: float = declare(
        0.0, doc="std of the attitude error per axis (full mode)", unit="deg", range=">= 0"
    )
    gyro_noise_radps: float = declare(
        0.0, doc="std of the gyro's white noise per axis (full mode)", unit="rad/s", range=">= 0"
    )
    gyro_bias_radps: Vec3 = declare(
        (0.0, 0.0, 0.0),
        doc="constant gyro bias, body frame (full mode)",
        kind="vector",
        unit="rad/s",
    )
    latency_s: float = declare(
        0.0,
        doc="delay of the position / velocity measurement",
        unit="s",
        range=">= 0, whole physics steps",
    )
    rate_hz: float | None = declare(
        None,
        doc="position / velocity sample rate (None: every physics step)",
        unit="Hz",
        range="> 0",
    )
    seed: int = declare(0, doc="seed of the noise", kind="int", range=">= 0")

    def __post_init__(self) -> None:
        for name, unit in (
            ("position_noise_m", "m"),
            ("velocity_noise_mps", "m/s"),
            ("attitude_noise_deg", "deg"),
            ("gyro_noise_radps", "rad/s"),
            ("latency_s", "s"),
        ):
            object.__setattr__(
                self, name, nonnegative(f"sensors.{name}", getattr(self, name), unit)
            )
        object.__setattr__(
            self, "gyro_bias_radps", vec3("sensors.gyro_bias_radps", self.gyro_bias_radps, "rad/s")
        )
        if self.rate_hz is not None:
            object.__setattr__(self, "rate_hz", positive("sensors.rate_hz", self.rate_hz, "Hz"))
        for name, hi, unit in SENSOR_BOUNDS:
            at_most(f"sensors.{name}", getattr(self, name), hi, unit)
        object.__setattr__(self, "seed", seed_value("sensors.seed", self.seed))

    @property
    def enabled(self) -> bool:
        """False for the ideal sensor (the controllers may then read the true state)."""
        return bool(
            self.position_noise_m
            or self.velocity_noise_mps
            or self.attitude_noise_deg
            or self.gyro_noise_radps
            or any(self.gyro_bias_radps)
            or self.latency_s
            or self.rate_hz is not None
        )

    def latency_steps(self, dt: float) -> int:
        """``latency_s / dt`` as a whole number of physics steps, else a ConfigError."""
        return whole_steps("sensors.latency_s", self.latency_s, dt)

    def hold_steps(self, dt: float) -> int:
        """Physics steps per position sample, ``1 / (rate_hz dt)``, else a ConfigError."""
        if self.rate_hz is None:
            return 1
        period = 1.0 / self.rate_hz
        k = round(period / dt)
        if k < 1 or abs(k * dt - period) > 1e-9 * period:
            raise ConfigError(
                f"sensors.rate_hz = {self.rate_hz:g} Hz must divide the physics rate "
                f"{1.0 / dt:g} Hz (1 / rate_hz = {period:g} s is not a whole number of "
                f"{dt:g} s steps)"
            )
        return int(k)

    def sample_period(self, dt: float) -> float:
        """Time between position samples [s] (``hold_steps(dt) dt``), e.g. for the filter."""
        return self.hold_steps(dt) * dt


def _small_rotations(delta: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) ``exp(delta / 2)`` of rotation vectors ``delta`` (n, 3),
    shape (n, 4)."""
    angle = np.linalg.norm(delta, axis=1)
    half = 0.5 * angle
    # sin(half) / angle, with its limit 1/2 at angle = 0
    s = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 0, angle, 1.0), 0.5 - angle**2 / 48)
    return np.column_stack([np.cos(half), s[:, None] * delta])


class SensorModel:
    """The sensors of one run: every noise sample pre-drawn, cheap per-step corruption.

    Parameters
    ----------
    cfg : SensorConfig
    dt : float
        Physics step [s].
    n : int
        Number of physics steps of the run (steps ``i = 0 .. n-1``).
    rng : numpy.random.Generator, optional
        Replaces ``cfg.seed`` (four streams are spawned from it).

    Call :meth:`position_velocity` once per physics step, in order ``i = 0, 1, ...`` (it
    records the samples of the delay line); :meth:`attitude` and :meth:`gyro` may be called at
    any step. Inputs and outputs are plain floats.
    """

    __slots__ = (
        "_att",
        "_att_array",
        "_gyro",
        "_gyro_array",
        "_hold",
        "_latency",
        "_pos",
        "_samples",
        "_vel",
        "n",
    )

    def __init__(
        self, cfg: SensorConfig, dt: float, n: int, rng: np.random.Generator | None = None
    ) -> None:
        if not isinstance(cfg, SensorConfig):
            raise ConfigError(f"cfg must be a SensorConfig, got {cfg!r}")
        self.n = steps_count(n)
        self._latency = cfg.latency_steps(dt)
        self._hold = cfg.hold_steps(dt)
        n_samples = -(-self.n // self._hold)
        g_pos, g_vel, g_att, g_gyro = child_generators(cfg.seed, rng, 4)
        self._pos = [
            tuple(r)
            for r in (cfg.position_noise_m * g_pos.standard_normal((n_samples, 3))).tolist()
        ]
        self._vel = [
            tuple(r)
            for r in (cfg.velocity_noise_mps * g_vel.standard_normal((n_samples, 3))).tolist()
        ]
        s = math.radians(cfg.attitude_noise_deg)
        # each series twice: arrays for the compiled loop, tuples of floats for the Python one
        self._att_array = _small_rotations(s * g_att.standard_normal((self.n, 3)))
        self._att = [tuple(r) for r in self._att_array.tolist()]
        gyro = cfg.gyro_noise_radps * g_gyro.standard_normal((self.n, 3))
        self._gyro_array = gyro + np.asarray(cfg.gyro_bias_radps)
        self._gyro = [tuple(r) for r in self._gyro_array.tolist()]
        self._samples: list[Six] = []

    @property
    def latency(self) -> int:
        """Delay of the position / velocity measurement [physics steps]."""
        return self._latency

    @property
    def hold(self) -> int:
        """Physics steps between position / velocity samples."""
        return self._hold

    def fresh(self, i: int) -> bool:
        """True when a new position / velocity sample reaches the controllers at step ``i``."""
        k = i - self._latency
        return k >= 0 and k % self._hold == 0

    def position_velocity(
        self, i: int, px: float, py: float, pz: float, vx: float, vy: float, vz: float
    ) -> Six:
        """What the controllers see at step ``i``: ``(px, py, pz, vx, vy, vz)``, world frame.

        ``p``, ``v``: the true position [m] and velocity [m/s] at step ``i``. Must be called for
        every ``i`` in order (the samples taken at ``i = 0, H, 2H, ...`` feed the delay line).
        """
        H = self._hold
        if i % H == 0:
            j = i // H
            if j != len(self._samples):
                raise ConfigError(
                    f"SensorModel.position_velocity must be called at every step in order: got "
                    f"step {i}, expected the sample of step {len(self._samples) * H}"
                )
            e = self._pos[j]
            f = self._vel[j]
            self._samples.append((px + e[0], py + e[1], pz + e[2], vx + f[0], vy + f[1], vz + f[2]))
        k = i - self._latency
        return self._samples[k // H] if k >= 0 else self._samples[0]

    def attitude(self, i: int, qw: float, qx: float, qy: float, qz: float) -> Quat:
        """Measured attitude at step ``i``: ``q ⊗ dq_i`` (w, x, y, z), body-frame error."""
        dw, dx, dy, dz = self._att[i]
        return measured_attitude(qw, qx, qy, qz, dw, dx, dy, dz)

    def gyro(self, i: int, wx: float, wy: float, wz: float) -> Vec3:
        """Measured body rates at step ``i`` [rad/s]: true rates + bias + white noise."""
        o = self._gyro[i]
        return measured_rates(wx, wy, wz, o[0], o[1], o[2])

    def onboard_draws(self) -> tuple[np.ndarray, np.ndarray]:
        """The pre-drawn attitude errors ``dq_i`` (n, 4) and gyro offsets (bias + noise) (n, 3)
        as arrays (the compiled loop's copy of the same numbers)."""
        return self._att_array, self._gyro_array


def measured_attitude(
    qw: float, qx: float, qy: float, qz: float, dw: float, dx: float, dy: float, dz: float
) -> Quat:
    """``q ⊗ dq`` (w, x, y, z): the attitude ``q`` with the body-frame error ``dq``. Plain floats
    (the Python loop and the compiled one call this function)."""
    return (
        qw * dw - qx * dx - qy * dy - qz * dz,
        qw * dx + qx * dw + qy * dz - qz * dy,
        qw * dy - qx * dz + qy * dw + qz * dx,
        qw * dz + qx * dy - qy * dx + qz * dw,
    )


def measured_rates(wx: float, wy: float, wz: float, ox: float, oy: float, oz: float) -> Vec3:
    """Body rates ``w + o`` [rad/s]: the true rates plus the offset (bias + noise) ``o``."""
    return (wx + ox, wy + oy, wz + oz)


class DelayLine:
    """A fixed delay of ``steps`` calls for any value (plain Python; e.g. to delay the commanded
    acceleration fed to the filter by the sensor latency). Starts full of ``initial``."""

    __slots__ = ("_buf", "_k", "steps")

    def __init__(self, steps: int, initial: object) -> None:
        self.steps = steps_count(steps)
        self._buf = [initial] * (self.steps + 1)
        self._k = 0

    def __call__(self, value: object) -> object:
        """Push ``value``; return the one pushed ``steps`` calls ago (or ``initial``)."""
        buf = self._buf
        k = self._k
        buf[k] = value
        k += 1
        if k == len(buf):
            k = 0
        self._k = k
        return buf[k]
