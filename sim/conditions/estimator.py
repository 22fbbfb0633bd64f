"""A linear Kalman filter for position and velocity from noisy position samples.

Model: the translational double integrator of eq. (1) per world axis, driven by the
acceleration the paper's input of eq. (4), ``u = f / m - g e_z`` (the commanded acceleration),
gives through the attitude loop (``a_m``, below), plus an acceleration bias ``b`` (the
input-disturbance state of an offset-free estimator), ``x = [p, v, b]``::

    x_{k+1} = F x_k + G (a_m,k + w_k) + [0, 0, w_b], F = [[1, T, T^2/2], [0, 1, T], [0, 0, 1]],
    z_k     = p_k + n_k,  n_k ~ N(0, sigma_p^2),     G = [T^2 / 2, T, 0],  w_b ~ N(0, sigma_b^2 T)

(``G a_m,k`` stands for the exact double integral of ``a_m`` over the period,
:func:`lag_response`.)

The attitude lag. The cascade does not produce ``u`` at once: the thrust magnitude follows the
command (the mixer sets it every inner step), but its direction, so the horizontal
acceleration, follows the tilt, and the MRP PD loop makes the tilt a critically damped
``wn^2 / (s + wn)^2`` of its set-point (:mod:`quadmpc.attitude.control`, default ``wn = 25``
rad/s, ``zeta = 1``). So the filter's input is the known command through that lag,
``a_m = u / (1 + tau s)^2`` on x and y with ``tau = 1 / wn`` (40 ms), and ``a_m = u`` on z
(``attitude_lag_s``; 0 turns it off, ideal mode has none). It is a deterministic function of the
commands, so it adds no state to the covariance. Measured on the nominal pulse in full mode
(``tests/conditions/test_conditions_run.py``): the real x acceleration differs from ``u`` by
0.26 m/s^2 RMS and from the lagged ``u`` by 0.002 m/s^2. Without it (``attitude_lag_s = 0``) that
mismatch, far above ``sigma_a = 0.1``, made the filter overconfident: on the README's kalman
example (1 cm noise at 100 Hz, full mode, 20 seeds) the NEES of (p, v) averaged 34 instead of 2,
with it 1.6 (ideal mode 1.1), and the filter's own position error fell from 11.9 to 4.8 mm.

The bias is what the command does not explain for long: the MPC computes ``u`` with *its* mass, so
a heavier vehicle ([vehicle] mass_kg) or a steady push (wind, a disturbance force) accelerates it
differently from ``u``, and a filter that trusts ``u`` (the two-state filter,
``bias_drift_mps2 = initial_bias_std_mps2 = 0``) then carries a position offset that the MPC
cannot see. Measured (``tests/conditions/test_conditions_run.py`` settings; 1 cm noise at 100 Hz,
RMS error): the spiral with preview and a 1.2 kg vehicle gave 19 cm with the two-state filter
and 0.8 cm with the bias state. ``sigma_b`` (``bias_drift_mps2``) trades noise against how fast a
*new* bias is learnt: on the abrupt run (the 4 N step at 30 s) and the pulse, sigma_b = 0 /
0.01 / 0.03 / 0.1 m/s^2/sqrt(s) gave a pulse error of 0.8 / 1.3 / 2.7 / 8.6 cm and, after the
4 N step, a worst altitude error of 0.86 (never settling: 20 cm at 55-60 s) / 0.66 / 0.51 m
(settled to under 2 cm) (measured before the attitude-lag model). The default is 0.01; a run
with gusts or changing loads wants more.

with ``T`` the time between position samples. ``w_k ~ N(0, sigma_a^2)`` is the discrete white
noise acceleration (DWNA, piecewise constant over a period) model of Bar-Shalom, Li and
Kirubarajan, *Estimation with Applications to Tracking and Navigation* (Wiley 2001), sec.
6.3.3: ``Q = sigma_a^2 G G^T``. It stands for what the model leaves out: the real acceleration
differs from ``a_m`` because the attitude loop is not exactly linear, the rotors lag (``[run]
rotor_lag_tau`` is not in the model), and wind and drag push the vehicle (the slow part of that
is the bias).

Rate: one predict + update per position sample that reaches the controllers
(:meth:`SensorModel.fresh`), i.e. at ``rate_hz`` (``T = 1 / rate_hz``), not at the MPC rate:
every sample is used, and the MPC reads the latest estimate every ``Ts``. With a latency ``L``
the sample that arrives at step ``i`` describes step ``s = i - L``, so the estimate is that of
step ``s``. The commands the MPC applied since are known, so at each MPC step the cascade
brings the estimate to the present: :meth:`KalmanFilter.predict_over` integrates the modelled
acceleration of those commands (one piece per MPC period touched) plus the bias from ``s`` to
now, and :meth:`KalmanFilter.covariance_ahead` propagates the covariance over the same time
(also over the hold between samples when the sample rate does not divide the MPC rate). Before
the first sample arrives the MPC sees the sensor's delay line (the step-0 sample). Measured on
the pulse (full mode, 20 ms latency, 1 mm noise at 100 Hz, 1-3 s): the MPC's position was
0.7 mm RMS from the vehicle's present one, against 10 mm (17 mm at worst) for the delayed
sample itself. Without the filter nothing is extrapolated: the MPC sees the delayed
measurement as it is.

Tuning (:class:`KalmanConfig`):

- ``accel_noise_mps2`` default 0.1 m/s^2. Bar-Shalom's rule for the DWNA model is
  ``0.5 a_M <= sigma_a <= a_M`` with ``a_M`` the largest acceleration (change) the model does
  not predict. The filter is given the commanded acceleration through the attitude lag, so
  ``a_M`` is only what that model misses (0.002 m/s^2 RMS on the nominal pulse; more with rotor
  lag, wind or a noisy start). A small value is also what the estimate's user wants: the
  incremental MPC builds its state from the *difference* of successive positions (Delta x of
  eq. 30), so position noise that the filter lets through becomes a velocity-like noise that
  the MPC amplifies. The trade-off, measured with ``docs/kalman_nees.toml`` (``quadmpc study
  docs/kalman_nees.toml``: the pulse, full mode, 1 cm noise at 100 Hz, 20 noise draws, medians;
  NEES over 0-11 s, tracking the RMS error over 8-11 s), sigma_a = 0.05 / 0.1 / 0.2 / 0.5 / 1.0:
  with the lag model NEES 1.49 / 1.31 / 1.18 / 1.06 / 1.05 and tracking 0.96 / 1.27 / 2.27 /
  5.91 / 12.0 cm; without it (``attitude_lag_s = 0``) NEES 39 / 18 / 6.8 / 2.1 / 1.4 and
  tracking 1.13 / 1.32 / 2.55 / 7.09 / 12.3 cm. Without the lag model only a sigma_a of about
  0.5 is honest, at 5x the tracking error; with it every value is (NEES <= 2: a little
  conservative), and the default stays 0.1, which leaves room for what the model leaves out
  (0.05 tracks the pulse a little better). A run whose real accelerations differ more from
  the model (wind gusts, a weak rotor, rotor lag) may want a larger value: it is a setting.
- ``attitude_lag_s`` None: ``1 / wn`` of the run's roll/pitch gains in full mode, 0 in ideal
  mode (above).
- ``position_noise_m``: None uses the sensor's ``position_noise_m`` (the filter then knows the
  true measurement noise).
- ``initial_velocity_std_mps`` 1.0 m/s: the filter starts at the first sample with ``v = 0``
  and covariance ``diag(sigma_p^2, 1.0^2)``; the scenarios start at rest, so this is generous.
  So generous that on the pulse (whose 10 N leave 0.04 N of climb above hover) the first
  noisy velocity estimates can make the MPC command ``f_min`` and the vehicle sink for the
  rest of the run: of 10 noise draws at 1 cm and 100 Hz, 2 were more than 10 cm off over
  8-11 s (1 with ``initial_velocity_std_mps = 0.1``, none with 0.01). The default is kept.

Zero measurement noise is allowed: the gain is ``[1, P12 / P11]``, the position estimate is the
sample itself and the velocity follows from successive samples; when the predicted position
variance is zero too (no process or measurement noise), the update is skipped instead of
dividing by zero. No NaN can arise.

The three axes share one covariance (same model, noise and sample times on every axis), so the
per-step work is one 2x2 Riccati step and three scalar state updates, in plain floats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from quadmpc.errors import ConfigError
from quadmpc.settings import declare, owner
from quadmpc.sim.conditions import at_most, nonnegative, positive

__all__ = ["ATTITUDE_LAG_MAX", "KalmanConfig", "KalmanFilter", "lag_response", "steady_state"]

Six = tuple[float, float, float, float, float, float]
Piece = tuple[float, float, float, float]
"""``(h, ux, uy, uz)``: the command ``u`` [m/s^2], world frame, held for ``h`` [s]."""

ATTITUDE_LAG_MAX = 1.0
"""Largest ``attitude_lag_s`` [s] accepted (the default loop's is 0.04 s)."""


@owner("estimator")
@dataclass(frozen=True)
class KalmanConfig:
    """The position/velocity Kalman filter (TOML table ``[estimator]``); off by default.

    Parameters
    ----------
    enabled : bool
        Feed the MPC the filter's estimate (True) or the measured state (False, default).
    accel_noise_mps2 : float
        ``sigma_a``, std of the white acceleration noise per axis [m/s^2], >= 0.
    position_noise_m : None or float
        Measurement noise std assumed by the filter [m], >= 0; None: the sensor's.
    initial_velocity_std_mps : float
        Std of the initial velocity (0 at the first sample) [m/s], >= 0.
    bias_drift_mps2 : float
        ``sigma_b``: how fast the acceleration bias may wander, the std of its random walk
        per square-root second [m/s^2 / sqrt(s)], >= 0 (module docstring). 0 with
        ``initial_bias_std_mps2 = 0`` is the plain two-state filter.
    initial_bias_std_mps2 : float
        Std of the initial acceleration bias (0 at the first sample) [m/s^2], >= 0.
    attitude_lag_s : None or float
        Time constant ``tau`` [s] of the lag ``1 / (1 + tau s)^2`` through which the filter
        passes the commanded horizontal acceleration (module docstring), in [0, 1]; 0: the
        filter takes ``u`` itself as the acceleration. None (default): the run's attitude
        loop, ``1 / wn`` of its roll/pitch gains in full mode (40 ms by default), 0 in ideal
        mode (the thrust acts directly).
    """

    enabled: bool = declare(
        False,
        doc='feed the MPC the filter\'s estimate (a file says kind = "kalman")',
        kind="bool",
        toml=None,
    )
    accel_noise_mps2: float = declare(
        0.1,
        doc="sigma_a, std of the white acceleration noise per axis",
        unit="m/s^2",
        range=">= 0",
    )
    position_noise_m: float | None = declare(
        None,
        doc="measurement noise std the filter assumes (None: the sensor's)",
        unit="m",
        range=">= 0",
    )
    initial_velocity_std_mps: float = declare(
        1.0, doc="std of the initial velocity", unit="m/s", range=">= 0"
    )
    bias_drift_mps2: float = declare(
        0.01,
        doc="sigma_b, the acceleration bias's random walk",
        unit="m/s^2/sqrt(s)",
        range=">= 0",
    )
    initial_bias_std_mps2: float = declare(
        2.0, doc="std of the initial acceleration bias", unit="m/s^2", range=">= 0"
    )
    attitude_lag_s: float | None = declare(
        None,
        doc="lag of the commanded acceleration (None: the attitude loop's)",
        unit="s",
        range="[0, 1]",
    )

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"estimator.enabled must be true or false, got {self.enabled!r}")
        for name, unit in (
            ("accel_noise_mps2", "m/s^2"),
            ("initial_velocity_std_mps", "m/s"),
            ("bias_drift_mps2", "m/s^2/sqrt(s)"),
            ("initial_bias_std_mps2", "m/s^2"),
        ):
            object.__setattr__(
                self, name, nonnegative(f"estimator.{name}", getattr(self, name), unit)
            )
        for name in (
            "accel_noise_mps2",
            "initial_velocity_std_mps",
            "bias_drift_mps2",
            "initial_bias_std_mps2",
        ):
            at_most(f"estimator.{name}", getattr(self, name), 100.0)
        if self.attitude_lag_s is not None:
            lag = nonnegative("estimator.attitude_lag_s", self.attitude_lag_s, "s")
            if lag > ATTITUDE_LAG_MAX:
                raise ConfigError(
                    f"estimator.attitude_lag_s must be in [0, {ATTITUDE_LAG_MAX:g}] s, got {lag!r}"
                )
            object.__setattr__(self, "attitude_lag_s", lag)
        if self.position_noise_m is not None:
            at_most("estimator.position_noise_m", self.position_noise_m, 10.0, "m")
        if self.position_noise_m is not None:
            object.__setattr__(
                self,
                "position_noise_m",
                nonnegative("estimator.position_noise_m", self.position_noise_m, "m"),
            )


def _predict(a: float, b: float, c: float, T: float, q: float) -> tuple[float, float, float]:
    """``F P F^T + Q`` for ``P = [[a, b], [b, c]]`` and the DWNA ``Q = q G G^T``."""
    return (
        a + 2.0 * T * b + T * T * c + q * T**4 / 4.0,
        b + T * c + q * T**3 / 2.0,
        c + q * T * T,
    )


def lag_response(
    tau: float, h: float, u: float, x1: float, x2: float
) -> tuple[float, float, float, float]:
    """The lag ``a = u / (1 + tau s)^2`` over ``h`` [s] under a constant ``u``, exactly.

    State: ``x1`` the first lag's output, ``x2 = a`` the second's (``tau x1' = u - x1``,
    ``tau x2' = x1 - x2``). With ``d_i = x_i - u``, ``r = h / tau`` and ``e = exp(-r)`` the
    deviations decay as ``d1(h) = e d1``, ``d2(h) = e (d2 + r d1)`` (the transition
    ``e [[1, 0], [r, 1]]``, as the Dryden chain of :mod:`quadmpc.sim.conditions.wind`), so::

        int_0^h a        = u h + tau (d2 (1 - e) + d1 (1 - e (1 + r)))
        int_0^h int_0^t a = u h^2 / 2 + tau d2 (h - tau (1 - e))
                           + tau d1 (h - tau (2 - e (2 + r)))

    Returns ``(int a, int int a, x1(h), x2(h))`` [m/s, m, m/s^2, m/s^2]; ``tau = 0`` is no lag
    (``a = u``).
    """
    if tau == 0.0:
        return u * h, 0.5 * u * h * h, u, u
    d1, d2 = x1 - u, x2 - u
    r = h / tau
    e = math.exp(-r)
    om = -math.expm1(-r)  # 1 - e
    c1 = om - r * e  # 1 - e (1 + r)
    first = u * h + tau * (d2 * om + d1 * c1)
    second = 0.5 * u * h * h + tau * (d2 * (h - tau * om) + d1 * (h - tau * (om + c1)))
    return first, second, u + e * d1, u + e * (d2 + r * d1)


def _propagate(P: tuple, T: float, q: float, qb: float) -> tuple:
    """``F P F^T + Q`` of the 3-state (p, v, b) model over ``T``: ``F = [[1, T, T^2/2], [0, 1,
    T], [0, 0, 1]]``, DWNA ``Q = q G G^T`` (``G = [T^2/2, T, 0]``) plus ``qb`` on the bias."""
    h = 0.5 * T * T
    p11, p12, p13, p22, p23, p33 = P
    r11 = p11 + T * p12 + h * p13
    r12 = p12 + T * p22 + h * p23
    r13 = p13 + T * p23 + h * p33
    r22 = p22 + T * p23
    r23 = p23 + T * p33
    return (
        r11 + T * r12 + h * r13 + q * h * h,
        r12 + T * r13 + q * h * T,
        r13,
        r22 + T * r23 + q * T * T,
        r23,
        p33 + qb,
    )


def steady_state(
    accel_noise_mps2: float, period_s: float, position_noise_m: float, tol: float = 1e-15
) -> tuple[tuple[float, float], tuple[float, float, float]]:
    """Steady-state gain ``(k_p, k_v)`` and prior covariance ``(P11, P12, P22)`` of the filter.

    Iterates the Riccati recursion from zero covariance until it stops moving (at most 100000
    steps); needs ``accel_noise_mps2 > 0`` and ``position_noise_m > 0``.
    """
    q = positive("estimator.accel_noise_mps2", accel_noise_mps2, "m/s^2") ** 2
    r = positive("position_noise_m", position_noise_m, "m") ** 2
    T = positive("period_s", period_s, "s")
    a = b = c = 0.0
    for _ in range(100_000):
        pa, pb, pc = _predict(a, b, c, T, q)
        k1, k2 = pa / (pa + r), pb / (pa + r)
        na, nb, nc = (1.0 - k1) * pa, (1.0 - k1) * pb, pc - k2 * pb
        done = abs(na - a) <= tol * abs(na) and abs(nc - c) <= tol * abs(nc)
        a, b, c = na, nb, nc
        if done:
            break
    pa, pb, pc = _predict(a, b, c, T, q)
    return (pa / (pa + r), pb / (pa + r)), (pa, pb, pc)


class KalmanFilter:
    """Per-axis position/velocity/bias Kalman filter (module docstring), plain floats.

    Parameters
    ----------
    cfg : KalmanConfig
    period_s : float
        Time between position samples ``T`` [s], > 0 (``SensorConfig.sample_period(dt)``).
    position_noise_m : float
        The sensor's position noise std [m], used unless ``cfg.position_noise_m`` is set.
    lag_s : 3 floats
        Time constant [s] of the input lag ``1 / (1 + tau s)^2`` per world axis (x, y, z), each
        in [0, 1] (the cascade passes ``(tau, tau, 0)``, :attr:`KalmanConfig.attitude_lag_s`
        resolved for the run); default no lag.
    """

    __slots__ = ("T", "_P", "_P0", "_a", "_lag", "_q", "_qb", "_r", "_x", "count")

    def __init__(
        self,
        cfg: KalmanConfig,
        period_s: float,
        position_noise_m: float,
        lag_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        if not isinstance(cfg, KalmanConfig):
            raise ConfigError(f"cfg must be a KalmanConfig, got {cfg!r}")
        self.T = positive("period_s (time between position samples)", period_s, "s")
        sp = cfg.position_noise_m
        if sp is None:
            sp = nonnegative("sensors.position_noise_m", position_noise_m, "m")
        lag = tuple(nonnegative(f"lag_s[{i}]", t, "s") for i, t in enumerate(lag_s))
        if len(lag) != 3 or max(lag) > ATTITUDE_LAG_MAX:
            raise ConfigError(
                f"lag_s must be 3 times in [0, {ATTITUDE_LAG_MAX:g}] s, got {lag_s!r}"
            )
        self._lag = lag
        self._r = sp * sp
        self._q = cfg.accel_noise_mps2**2
        self._qb = cfg.bias_drift_mps2**2 * self.T  # random-walk variance per sample
        # P = (p11, p12, p13, p22, p23, p33) for the state (p, v, b), shared by the 3 axes
        self._P0 = (self._r, 0.0, 0.0, cfg.initial_velocity_std_mps**2, 0.0)
        self._P0 += (cfg.initial_bias_std_mps2**2,)
        self._P = self._P0
        self._x = [0.0] * 9  # px, py, pz, vx, vy, vz, bx, by, bz
        self._a = [0.0] * 6  # the lag's states x1 (x, y, z), then x2 = a (x, y, z)
        self.count = 0

    @property
    def covariance(self) -> tuple[float, float, float]:
        """Posterior ``(P11, P12, P22)`` per axis [m^2, m^2/s, m^2/s^2] (position, velocity)."""
        p = self._P
        return (p[0], p[1], p[3])

    def estimate(self) -> Six:
        """Latest estimate ``(px, py, pz, vx, vy, vz)`` at the last sample's time, world frame."""
        return tuple(self._x[:6])  # type: ignore[return-value]

    def bias(self) -> tuple[float, float, float]:
        """Latest estimate of the acceleration bias ``(bx, by, bz)`` [m/s^2], world frame."""
        return (self._x[6], self._x[7], self._x[8])

    def step(self, zx: float, zy: float, zz: float, ux: float, uy: float, uz: float) -> Six:
        """Take one position sample ``z`` [m]; ``u`` [m/s^2] = eq. (4), held since the last one.

        The first call initialises the filter at ``(z, v = 0, b = 0)``. Returns
        :meth:`estimate`. Same as :meth:`step_over` with the one piece ``(T, u)``.
        """
        return self.step_over(zx, zy, zz, ((self.T, ux, uy, uz),))

    def _inputs(
        self, pieces: Sequence[Piece], a: list[float]
    ) -> tuple[float, list[float], list[float]]:
        """Length, and the displacement and velocity change per axis that the modelled
        acceleration (the lagged command) gives over ``pieces``; advances the lag states ``a``."""
        lag = self._lag
        dp = [0.0, 0.0, 0.0]
        dv = [0.0, 0.0, 0.0]
        total = 0.0
        for h, ux, uy, uz in pieces:
            total += h
            for i, u in enumerate((ux, uy, uz)):
                first, second, a[i], a[3 + i] = lag_response(lag[i], h, u, a[i], a[3 + i])
                dp[i] += h * dv[i] + second
                dv[i] += first
        return total, dp, dv

    def step_over(self, zx: float, zy: float, zz: float, pieces: Sequence[Piece]) -> Six:
        """Take one position sample ``z`` [m] after the commands ``pieces`` since the last one.

        ``pieces``: ``(h, ux, uy, uz)`` in time order, the command of eq. (4) [m/s^2] held for
        ``h`` [s], the ``h`` summing to ``T`` (a command that changes between two samples is two
        pieces). The prediction integrates the modelled acceleration (the commands through the
        lag of ``lag_s``, plus the bias) exactly. The first call initialises the filter at
        ``(z, v = 0, b = 0)`` with the lag at rest. Returns :meth:`estimate`.
        """
        x = self._x
        if self.count == 0:
            x[:] = [zx, zy, zz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            self._a = [0.0] * 6
            self._P = self._P0
            self.count = 1
            return (zx, zy, zz, 0.0, 0.0, 0.0)
        T = self.T
        h = 0.5 * T * T
        _, dp, dv = self._inputs(pieces, self._a)
        a11, a12, a13, a22, a23, a33 = _propagate(self._P, T, self._q, self._qb)
        out = []
        for i, z in enumerate((zx, zy, zz)):
            pp, vv, bb = x[i], x[3 + i], x[6 + i]
            out.append((pp + T * vv + h * bb + dp[i], vv + T * bb + dv[i], bb, z))
        s = a11 + self._r
        if s > 0.0:  # update with H = [1, 0, 0]
            k1, k2, k3 = a11 / s, a12 / s, a13 / s
            for i, (pp, vv, bb, z) in enumerate(out):
                e = z - pp
                x[i], x[3 + i], x[6 + i] = pp + k1 * e, vv + k2 * e, bb + k3 * e
            self._P = (
                a11 - k1 * a11,
                a12 - k1 * a12,
                a13 - k1 * a13,
                a22 - k2 * a12,
                a23 - k2 * a13,
                a33 - k3 * a13,
            )
        else:  # nothing uncertain: the prediction is the measurement
            for i, (pp, vv, bb, _z) in enumerate(out):
                x[i], x[3 + i], x[6 + i] = pp, vv, bb
            self._P = (a11, a12, a13, a22, a23, a33)
        self.count += 1
        return (x[0], x[1], x[2], x[3], x[4], x[5])

    def predict_over(self, pieces: Sequence[Piece]) -> Six:
        """The estimate extrapolated over ``pieces`` (as in :meth:`step_over`, e.g. the commands
        of the latency window) under the modelled acceleration plus the estimated bias; the
        filter's state is unchanged. No pieces: :meth:`estimate`."""
        x = self._x
        if not pieces:
            return self.estimate()
        tau, dp, dv = self._inputs(pieces, list(self._a))
        h = 0.5 * tau * tau
        return (
            x[0] + tau * x[3] + h * x[6] + dp[0],
            x[1] + tau * x[4] + h * x[7] + dp[1],
            x[2] + tau * x[5] + h * x[8] + dp[2],
            x[3] + tau * x[6] + dv[0],
            x[4] + tau * x[7] + dv[1],
            x[5] + tau * x[8] + dv[2],
        )

    def predict_ahead(self, tau: float, ux: float, uy: float, uz: float) -> Six:
        """The estimate extrapolated by ``tau`` [s] (e.g. the latency) under the command ``u``
        held throughout (:meth:`predict_over` with one piece); the filter's state is unchanged."""
        return self.predict_over(((tau, ux, uy, uz),))

    def covariance_ahead(self, tau: float) -> tuple[float, float, float]:
        """``(P11, P12, P22)`` per axis of :meth:`predict_over` over ``tau`` [s]: the posterior
        propagated by ``F(tau)`` with the DWNA noise over ``tau`` taken as one period (and the
        bias random walk for ``tau``). ``tau = 0``: :attr:`covariance`."""
        if tau == 0.0:
            return self.covariance
        P = _propagate(self._P, tau, self._q, self._qb * tau / self.T)
        return (P[0], P[1], P[3])
