"""Wind: a mean wind, Dryden turbulence and 1-cosine gusts, generated once per run.

``wind_series(cfg, dt, n)`` returns the wind velocity [m/s], world frame (z up), at ``t_i = i dt``
for ``i = 0 .. n-1``, shape ``(n, 3)``: ``mean + turbulence + sum of gusts``. The plant turns it
into a force through the air-relative velocity (:mod:`quadmpc.sim.conditions.aero`).

Turbulence: the Dryden model, low-altitude form (MIL-F-8785C, sec. 3.7.2-3.7.3, and its
successor MIL-HDBK-1797, sec. 3.7), with ``h`` the altitude in ft::

    L_u = L_v = h / (0.177 + 0.000823 h)^1.2,   L_w = h                 [ft]
    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    W20 (wind speed at 20 ft) = 15 / 30 / 45 kt for light / moderate / severe

and the spectra (one-sided, spatial frequency Omega [rad/m]), written here in time through the
frozen-turbulence hypothesis ``Omega = omega / V`` (Taylor), with ``T_i = L_i / V``::

    Phi_u = sigma_u^2 (2 L_u / pi) / (1 + (L_u Omega)^2)
        -> H_u(s) ~ 1 / (1 + T_u s)
    Phi_v = sigma_v^2 (L_v / pi) (1 + 3 (L_v Omega)^2) / (1 + (L_v Omega)^2)^2
        -> H_v(s) ~ (1 + sqrt(3) T_v s) / (1 + T_v s)^2
    (w as v, with L_w, sigma_w)

Autocorrelations: ``R_u(tau) = sigma_u^2 exp(-tau / T_u)`` (integral time scale ``T_u = L_u/V``)
and ``R_v(tau) = sigma_v^2 (1 - tau / (2 T_v)) exp(-tau / T_v)``, whose integral time scale is
``T_v / 2 = L_v / (2 V)`` (the transverse scale of isotropic turbulence is half the longitudinal
one; MIL-HDBK-1797 writes the same spectrum with ``L_v = L_u / 2`` and ``2 L_v``).

Frame: at low altitude the Dryden axes follow the mean wind (MIL-HDBK-1797): ``u`` along the
horizontal mean-wind direction (world x when the horizontal mean is zero), ``v`` horizontal to
its left (``z x u``), ``w`` up. The series is rotated into the world frame.

Simplifications (this is a hovering / slow multirotor, not an aircraft):

- One fixed reference altitude ``altitude_m`` (default 10 m, the pulse scenario's height; the
  paper's runs fly between 0 and 19 m) for the scales and intensities, instead of the vehicle's
  current height: the low-altitude scales vary slowly with h and are only defined for
  10 ft <= h <= 1000 ft, which the validator enforces (3.048 m to 304.8 m).
- Reference speed ``V`` of the frozen-turbulence hypothesis: an aircraft's airspeed in the
  standard; a hovering vehicle has almost none, and ``V -> 0`` freezes the gusts in time. The
  eddies are carried past a hovering vehicle by the mean wind, so the default is
  ``V = max(|mean|, 1 m/s)``; ``reference_speed_mps`` overrides it. Peers: RotorPy
  (``rotorpy/wind/dryden_utils.py``, from goromal/wind-dynamics) fixes ``V = 1 m/s`` and
  ``altitude = 2 m``, applies the second-order (v-type) filter on every world axis with
  user-given sigmas, discretises with Tustin and draws *uniform* noise from numpy's global
  state; PX4's Gazebo-classic SITL wind plugin (``src/gazebo_wind_plugin.cpp``) has no Dryden
  spectrum at all: a mean wind plus a rectangular gust window (start, duration).
- The turbulence does not depend on the vehicle's motion through it (a frozen field would be
  sampled at ``x - V t``; here it is sampled at the hover point only).

Discretisation: exact (the continuous filters driven by white noise, sampled at ``dt``, give a
discrete process with exactly the continuous autocorrelation at the sample lags), started from
the stationary distribution, so the series is stationary from ``t = 0``:

- u: ``y_{k+1} = a y_k + sigma_u sqrt(1 - a^2) xi_k``, ``a = exp(-dt / T_u)``;
- v, w: the chain ``z1' = (-z1 + xi) / T``, ``z2' = (z1 - z2) / T``, output
  ``y = sigma sqrt(T) (sqrt(3) z1 + (1 - sqrt(3)) z2)`` (partial fractions of
  ``(1 + sqrt(3) T s) / (1 + T s)^2``), with transition ``exp(-x) [[1, 0], [x, 1]]``,
  ``x = dt / T``, and noise covariance ``[[J0, J1], [J1, J2]] / T``,
  ``J_n = int_0^x u^n exp(-2u) du`` (series for small ``x``, so no digits cancel); the start
  is drawn from the chain's stationary covariance ``[[1/2, 1/4], [1/4, 1/4]] / T``
  (``_CHAIN_STATIONARY_FACTOR``), so ``Var(y) = sigma^2`` at every sample.

Gusts: the discrete 1-cosine shape of MIL-F-8785C sec. 3.7.4, ``v = (v_m / 2)(1 - cos(pi x /
d_m))`` for ``0 <= x <= d_m``, which rises to ``v_m`` and stays there; here the *full* 1-cosine
(rise and fall, as the design gust of EASA CS-25.341, ``U = (U_ds / 2)(1 - cos(pi s / H))`` for
``0 <= s <= 2H``), in time::

    v(t) = (A / 2) (1 - cos(2 pi (t - t_start) / duration))   for t_start <= t <= t_start + duration
    v(t) = 0                                                    otherwise

so ``duration = 2 d_m``, the peak ``A`` (3 numbers, world frame [m/s]) is reached at
mid-duration, and ``v`` and its slope are continuous at both ends.

Randomness: three independent streams (u, v, w) spawned from ``numpy.random.SeedSequence(seed)``
(or from a ``Generator`` passed in): the same seed gives a bit-identical series, a longer run
extends a shorter one's series unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.settings import declare, owner
from quadmpc.sim.conditions import (
    Vec3,
    at_most,
    bad,
    child_generators,
    nonnegative,
    positive,
    seed_value,
    steps_count,
    vec3,
)
from quadmpc.validate import finite_number

__all__ = [
    "ALTITUDE_RANGE_M",
    "TURBULENCE_W20_KT",
    "Gust",
    "WindConfig",
    "dryden_intensities",
    "dryden_scales",
    "gust_series",
    "wind_series",
]

FT = 0.3048
"""One foot [m] (exact)."""
KNOT = 1852.0 / 3600.0
"""One knot [m/s] (exact)."""

TURBULENCE_W20_KT = MappingProxyType({"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0})
"""Wind speed at 20 ft, W20 [kt], per turbulence level (MIL-F-8785C fig. 11 / MIL-HDBK-1797)."""

ALTITUDE_RANGE_M = (10.0 * FT, 1000.0 * FT)
"""Domain of the low-altitude Dryden forms, 10 ft to 1000 ft [m]."""

MIN_REFERENCE_SPEED = 1.0
"""Floor of the default frozen-turbulence speed [m/s] (RotorPy's fixed V)."""


def dryden_scales(altitude_m: float) -> Vec3:
    """Length scales ``(L_u, L_v, L_w)`` [m] of the low-altitude Dryden model (MIL-F-8785C)."""
    h = altitude_m / FT
    L_uv = h / (0.177 + 0.000823 * h) ** 1.2
    return (L_uv * FT, L_uv * FT, h * FT)


def dryden_intensities(level: str, altitude_m: float) -> Vec3:
    """Intensities ``(sigma_u, sigma_v, sigma_w)`` [m/s] for a level, low-altitude form."""
    h = altitude_m / FT
    sigma_w = 0.1 * TURBULENCE_W20_KT[level] * KNOT
    sigma_u = sigma_w / (0.177 + 0.000823 * h) ** 0.4
    return (sigma_u, sigma_u, sigma_w)


@owner("wind.gust")
@dataclass(frozen=True)
class Gust:
    """One full 1-cosine gust (module docstring).

    Parameters
    ----------
    t_start : float
        Start [s], >= 0.
    duration : float
        Length of the whole rise and fall [s], > 0 (``2 d_m`` of MIL-F-8785C).
    amplitude : 3 floats
        Peak wind velocity added at ``t_start + duration / 2`` [m/s], world frame.
    """

    t_start: float = declare(doc="start of the gust", unit="s", range=">= 0")
    duration: float = declare(doc="length of the whole rise and fall", unit="s", range="> 0")
    amplitude: Vec3 = declare(
        doc="peak wind velocity added at mid-duration, world frame",
        kind="vector",
        unit="m/s",
        range="+-100 each",
    )

    def __post_init__(self) -> None:
        # named wind.gusts.<field> (the list WindConfig holds them in); of the table wind.gust
        s, own = object.__setattr__, "wind.gust"
        s(self, "t_start", nonnegative("wind.gusts.t_start", self.t_start, "s", own))
        s(self, "duration", positive("wind.gusts.duration", self.duration, "s", own))
        amp = vec3("wind.gusts.amplitude", self.amplitude, "m/s, world frame", owner=own)
        at_most("wind.gusts.amplitude", amp, 100.0, "m/s", own)
        s(self, "amplitude", amp)


@owner("wind")
@dataclass(frozen=True)
class WindConfig:
    """Wind of one run (TOML table ``[wind]``); the defaults are no wind at all.

    Parameters
    ----------
    mean : 3 floats
        Constant wind velocity [m/s], world frame (where the air goes: +x blows towards +x).
    turbulence : {"none", "light", "moderate", "severe"}
        Dryden turbulence level (W20 = 0 / 15 / 30 / 45 kt).
    sigma : None or 3 floats
        Turbulence intensities ``(sigma_u, sigma_v, sigma_w)`` [m/s], each >= 0, in the Dryden
        axes (u along the mean wind, v lateral, w up); overrides ``turbulence``.
    altitude_m : float
        Reference altitude of the low-altitude scales and intensities [m], 3.048 to 304.8
        (10 ft to 1000 ft). Default 10 m.
    reference_speed_mps : None or float
        Frozen-turbulence speed ``V`` [m/s], > 0; None: ``max(|mean|, 1 m/s)``.
    seed : int
        Seed of the turbulence (>= 0); ignored when ``rng`` is passed to :func:`wind_series`.
    gusts : tuple of Gust (or of mappings with keys t_start, duration, amplitude)
        Discrete gusts, added to the rest.
    """

    mean: Vec3 = declare(
        (0.0, 0.0, 0.0), doc="constant wind velocity, world frame", kind="vector", unit="m/s"
    )
    turbulence: str = declare(
        "none", doc="Dryden turbulence level", kind="choice", choices=tuple(TURBULENCE_W20_KT)
    )
    sigma: Vec3 | None = declare(
        None,
        doc="turbulence intensities (u, v, w), overriding the level",
        kind="vector",
        unit="m/s",
        range=">= 0 each",
    )
    altitude_m: float = declare(
        10.0, doc="reference altitude of the Dryden scales", unit="m", range="[3.048, 304.8]"
    )
    reference_speed_mps: float | None = declare(
        None,
        doc="frozen-turbulence speed V (None: max(|mean|, 1 m/s))",
        unit="m/s",
        range="> 0",
    )
    seed: int = declare(0, doc="seed of the turbulence", kind="int", range=">= 0")
    gusts: tuple[Gust, ...] = declare(
        (),
        doc="1-cosine gusts [[wind.gust]]: t_start [s], duration [s], amplitude [m/s]",
        kind="tables",
        toml="gust",
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean", vec3("wind.mean", self.mean, "m/s, world frame"))
        at_most("wind.mean", self.mean, 100.0, "m/s")
        if not isinstance(self.turbulence, str) or self.turbulence not in TURBULENCE_W20_KT:
            raise ConfigError(
                f"wind.turbulence must be one of {', '.join(map(repr, TURBULENCE_W20_KT))}, "
                f"got {self.turbulence!r}"
            )
        if self.sigma is not None:
            object.__setattr__(self, "sigma", vec3("wind.sigma", self.sigma, "m/s", nonneg=True))
            at_most("wind.sigma", self.sigma, 50.0, "m/s")
        h = finite_number("wind.altitude_m", self.altitude_m, "m")
        lo, hi = ALTITUDE_RANGE_M
        if not lo <= h <= hi:
            raise ConfigError(
                f"wind.altitude_m must be in [{lo:g}, {hi:g}] m (10 to 1000 ft, the domain of "
                f"the low-altitude Dryden model), got {h!r}"
            )
        object.__setattr__(self, "altitude_m", h)
        if self.reference_speed_mps is not None:
            object.__setattr__(
                self,
                "reference_speed_mps",
                positive("wind.reference_speed_mps", self.reference_speed_mps, "m/s"),
            )
        object.__setattr__(self, "seed", seed_value("wind.seed", self.seed))
        if isinstance(self.gusts, str | bytes | Mapping) or not hasattr(self.gusts, "__iter__"):
            raise bad("wind.gusts", f"must be a list of gusts, got {self.gusts!r}", self.gusts)
        gusts = []
        keys = {f.name for f in fields(Gust)}
        for i, g in enumerate(self.gusts):
            try:
                if isinstance(g, Mapping):
                    extra = set(g) - keys
                    if extra:
                        raise ConfigError(f"unknown key(s) {sorted(extra)}")
                    g = Gust(**g)
                elif not isinstance(g, Gust):
                    raise ConfigError(f"must be a Gust or a table, got {g!r}")
            except TypeError as exc:  # a missing key
                raise bad(f"wind.gusts[{i}]", f": {exc}", g) from None
            except ConfigError as exc:  # the gust's own error, its field named at the edge too
                raise ConfigError(
                    "", field="gusts", owner="wind", index=f"[{i}]", name="wind.gusts", inner=exc
                ) from None
            gusts.append(g)
        object.__setattr__(self, "gusts", tuple(gusts))

    @property
    def intensities(self) -> Vec3:
        """Effective ``(sigma_u, sigma_v, sigma_w)`` [m/s]."""
        if self.sigma is not None:
            return self.sigma
        return dryden_intensities(self.turbulence, self.altitude_m)

    @property
    def speed(self) -> float:
        """Frozen-turbulence reference speed ``V`` [m/s]."""
        if self.reference_speed_mps is not None:
            return self.reference_speed_mps
        return max(math.hypot(*self.mean), MIN_REFERENCE_SPEED)

    @property
    def time_constants(self) -> Vec3:
        """Filter time constants ``T_i = L_i / V`` [s] of u, v, w (integral time scales are
        ``T_u``, ``T_v / 2``, ``T_w / 2``)."""
        V = self.speed
        L_u, L_v, L_w = dryden_scales(self.altitude_m)
        return (L_u / V, L_v / V, L_w / V)

    @property
    def heading(self) -> float:
        """Direction of the Dryden u axis [rad] from world x (the horizontal mean wind)."""
        if self.mean[0] == 0.0 and self.mean[1] == 0.0:
            return 0.0
        return math.atan2(self.mean[1], self.mean[0])

    @property
    def enabled(self) -> bool:
        """True when the wind is not identically zero."""
        return any(self.mean) or any(self.intensities) or bool(self.gusts)


def _exp_moment(n: int, x: float) -> float:
    """``J_n(x) = int_0^x u^n exp(-2u) du`` for n = 0, 1, 2, accurate for every x >= 0."""
    if x < 0.5:  # alternating series sum_k (-2)^k x^(n+k+1) / (k! (n+k+1)), no cancellation
        total, term, k = 0.0, x ** (n + 1), 0
        while True:
            add = term / (n + k + 1)
            total += add
            if abs(add) <= 1e-17 * abs(total):
                return total
            k += 1
            term *= -2.0 * x / k
    e = math.exp(-2.0 * x)
    if n == 0:
        return -math.expm1(-2.0 * x) / 2.0
    if n == 1:
        return (1.0 - e * (1.0 + 2.0 * x)) / 4.0
    return (1.0 - e * (1.0 + 2.0 * x + 2.0 * x * x)) / 4.0


def _chain_discretisation(x: float) -> tuple[Vec3, Vec3]:
    """Exact discretisation of the normalised chain ``T z1' = -z1 + xi``, ``T z2' = z1 - z2``.

    The states are scaled by ``sqrt(T)`` so that the result depends on ``x = dt / T`` only.
    Returns the transition ``(phi11, phi21, phi22)`` (``phi12 = 0``) and the lower Cholesky factor
    ``(l11, l21, l22)`` of the one-step noise covariance ``[[J0, J1], [J1, J2]]``.
    """
    e = math.exp(-x)
    J0, J1, J2 = (_exp_moment(k, x) for k in range(3))
    l11 = math.sqrt(J0)
    l21 = J1 / l11
    l22 = math.sqrt(max(J2 - l21 * l21, 0.0))
    return (e, x * e, e), (l11, l21, l22)


_S3 = math.sqrt(3.0)

_CHAIN_STATIONARY_FACTOR = (
    (math.sqrt(0.5), 0.0),
    (0.5 * math.sqrt(0.5), 0.5 * math.sqrt(0.5)),
)
"""Lower Cholesky factor of the chain's stationary covariance (the v/w start).

The normalised chain ``z' = A z + B xi`` with ``A = [[-1, 0], [1, -1]]``, ``B = [1, 0]^T`` (time
in units of T, states scaled by ``sqrt(T)``) has the stationary covariance ``P`` of the Lyapunov
equation ``A P + P A^T + B B^T = 0``: ``P11 = 1/2``, ``P12 = P11 / 2 = 1/4``, ``P22 = P12 = 1/4``,
so ``chol(P) = [[s, 0], [s/2, s/2]]`` with ``s = sqrt(1/2)``. The exact discretisation keeps
that covariance (``P = Phi P Phi^T + Q`` for every ``dt``), so a start drawn from it is
stationary, and the output ``sigma (sqrt(3) z1 + (1 - sqrt(3)) z2)`` has variance
``sigma^2 (3/2 + sqrt(3) (1 - sqrt(3)) / 2 + (1 - sqrt(3))^2 / 4) = sigma^2`` from ``t = 0``.
"""


def _first_order(sigma: float, T: float, dt: float, xi: np.ndarray) -> list[float]:
    """u-type Dryden series (stationary AR(1)) from n + 1 unit normals ``xi``."""
    a = math.exp(-dt / T)
    b = sigma * math.sqrt(-math.expm1(-2.0 * dt / T))
    noise = (b * xi[1:]).tolist()
    y = sigma * float(xi[0])
    out = [0.0] * len(noise)
    for k, e in enumerate(noise):
        out[k] = y
        y = a * y + e
    return out


def _second_order(sigma: float, T: float, dt: float, xi: np.ndarray) -> list[float]:
    """v/w-type Dryden series from a (2, n + 1) array of unit normals ``xi``."""
    (p11, p21, p22), (l11, l21, l22) = _chain_discretisation(dt / T)
    (s11, _), (s21, s22) = _CHAIN_STATIONARY_FACTOR
    z1 = s11 * float(xi[0, 0])
    z2 = s21 * float(xi[0, 0]) + s22 * float(xi[1, 0])
    e1 = (l11 * xi[0, 1:]).tolist()
    e2 = (l21 * xi[0, 1:] + l22 * xi[1, 1:]).tolist()
    c1, c2 = sigma * _S3, sigma * (1.0 - _S3)
    out = [0.0] * len(e1)
    for k in range(len(e1)):
        out[k] = c1 * z1 + c2 * z2
        z1, z2 = p11 * z1 + e1[k], p21 * z1 + p22 * z2 + e2[k]
    return out


def gust_series(gusts: tuple[Gust, ...], dt: float, n: int) -> np.ndarray:
    """Sum of the 1-cosine gusts at ``t_i = i dt``, shape ``(n, 3)`` [m/s], world frame."""
    out = np.zeros((n, 3))
    t = dt * np.arange(n)
    for g in gusts:
        inside = (t >= g.t_start) & (t <= g.t_start + g.duration)
        shape = 0.5 * (1.0 - np.cos(2.0 * math.pi * (t[inside] - g.t_start) / g.duration))
        out[inside] += shape[:, None] * np.asarray(g.amplitude)[None, :]
    return out


def wind_series(
    cfg: WindConfig, dt: float, n: int, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Wind velocity at ``t_i = i dt``, ``i = 0 .. n-1``: shape ``(n, 3)`` [m/s], world frame.

    ``mean + turbulence + gusts`` (module docstring). ``rng``, when given, replaces
    ``cfg.seed`` (three streams are spawned from it). No draws are made when the turbulence
    intensities are all zero.
    """
    dt = positive("dt (physics step)", dt, "s")
    n = steps_count(n)
    out = np.empty((n, 3))
    out[:] = np.asarray(cfg.mean)
    sig_u, sig_v, sig_w = cfg.intensities
    if n and (sig_u or sig_v or sig_w):
        g_u, g_v, g_w = child_generators(cfg.seed, rng, 3)
        T_u, T_v, T_w = cfg.time_constants
        u = np.asarray(_first_order(sig_u, T_u, dt, g_u.standard_normal(n + 1)))
        v = np.asarray(_second_order(sig_v, T_v, dt, g_v.standard_normal((n + 1, 2)).T))
        w = np.asarray(_second_order(sig_w, T_w, dt, g_w.standard_normal((n + 1, 2)).T))
        c, s = math.cos(cfg.heading), math.sin(cfg.heading)
        out[:, 0] += c * u - s * v
        out[:, 1] += s * u + c * v
        out[:, 2] += w
    if cfg.gusts:
        out += gust_series(cfg.gusts, dt, n)
    return out
