"""Control allocation: collective thrust and body torques <-> n rotor thrusts (n >= 4).

Conventions: body frame with z along the rotor thrust (see :mod:`quadmpc.attitude.mrp`). Rotor ``i``
sits at ``(x_i, y_i, 0)`` [m] in the body frame and makes a force ``t_i`` [N] along body +z,
hence a torque ``(x_i, y_i, 0) x (0, 0, t_i) = (y_i t_i, -x_i t_i, 0)``, plus a reaction
(drag) torque ``k_i t_i`` about body +z with the signed yaw coefficient ``k_i`` [m] (MuJoCo's
``<motor gear="0 0 1 0 0 k_i">``). So ``[f, tau_x, tau_y, tau_z] = A t`` with the allocation
matrix rows ``[1 ... 1]``, ``[y_i]``, ``[-x_i]``, ``[k_i]`` (4 x n); the mixer applies ``A^-1``
for four rotors and the Moore-Penrose pseudo-inverse ``A^+ = A^T (A A^T)^-1`` (the
minimum-norm rotor thrusts, as PX4's control allocation for any rotor count) for more.

Saturation policy (sequential desaturation, in the spirit of PX4's
``ControlAllocationSequentialDesaturation``, with strict priorities
roll/pitch > collective thrust > yaw). Write ``t = F c + s r + y z`` with ``c, r, z`` the
rotor-thrust patterns of ``A^-1`` for the collective ``F``, the roll/pitch torque
``(tau_x, tau_y)`` and the yaw torque ``tau_z``:

1. If the unmodified ``t = A^-1 [f, tau]`` lies in ``[t_min, t_max]``, it is returned and
   ``saturated`` is False. Otherwise ``saturated`` is True and:
2. Only yaw, if that is enough: when the full roll/pitch torque and the demanded collective
   fit with some yaw factor ``y`` in [0, 1], they are kept and ``y`` is the largest such factor.
3. Otherwise roll/pitch authority first: ``s`` is the largest factor in [0, 1] for which *some*
   collective ``F`` fits ``F c + s r`` into the limits. ``s < 1`` scales ``(tau_x, tau_y)``
   down, keeping its direction.
3b. With a collective range ``(f_floor, f_ceil)`` (``Mixer(..., collective=)``; the cascade
   gives the run's thrust limits), the collective may move only within ``[min(f, f_floor),
   max(f, f_ceil)]``: where the collective that fits ``s r`` lies outside it, ``s`` is reduced
   further to the largest factor for which one inside fits (the conditions
   ``lo_i - s rho_i <= max(f, f_ceil)`` and ``min(f, f_floor) <= hi_j - s rho_j``), so that the
   mixer never pushes the real thrust past the limits the demand respects.
4. Collective next: ``F`` is the demanded ``f`` clipped to the interval of collectives that fit
   ``F c + s r`` (and the range of 3b; the collective shifts to make room for roll/pitch; it may
   be raised as well as lowered, as in PX4's roll/pitch airmode, so roll/pitch authority is kept
   at low thrust).
5. Yaw last: ``y`` is the largest factor in [0, 1] that keeps ``F c + s r + y z`` in the limits
   (yaw gets only the room that is left, with its sign kept).

Steps 3 and 4 plan with zero yaw torque, as PX4's sequential desaturation does: no yaw torque is
used to buy roll/pitch or collective room. Step 2 keeps the map continuous where the demand
leaves the feasible set (steps 1 and 2 agree there); where steps 2 and 3-5 meet, inside the
saturated region, the output can jump by about the yaw part of the demand. Each factor is the
exact optimum of its step (the tests check them against linear programs): ``s`` from the
pairwise conditions ``s (rho_j - rho_i) <= hi_j - lo_i`` (``rho_i = r_i / c_i``,
``lo_i = t_min / c_i``, ``hi_i = t_max / c_i``), ``y`` from the room of each rotor.

The result is always within ``[t_min, t_max]`` and its unmix is, up to round-off,
``(F, s tau_x, s tau_y, y tau_z)``. The per-step functions use plain floats (loops over the n
rotors; a dedicated unrolled path for four); ``A^-1`` / ``A^+`` and every per-rotor coefficient
are computed once in the constructor. The steps are unchanged for n > 4: the patterns ``c, r,
z`` are the columns of ``A^+`` and the pairwise conditions of step 3 run over all n (n - 1) / 2
pairs (the rotors' null space, which could buy more authority, is not used, as in PX4's
sequential desaturation).

A vehicle without rotors whose actuators are a body thrust and three body moments (MuJoCo
Menagerie's Crazyflie 2) takes :class:`WrenchMixer` instead: the same interface, each wrench
component straight onto its actuator within its range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.validate import finite_number as _finite

__all__ = [
    "Mixer",
    "MixerGeometry",
    "WrenchMixer",
    "desaturate4",
    "mix4",
    "mix_into",
    "yaw_interval",
]

_COND_MAX = 1e8
N_ROTORS_MAX = 64
"""Most rotors a geometry may have (a bound against typos, not a physical limit)."""


@dataclass(frozen=True)
class MixerGeometry:
    """Rotor layout and thrust limits of a multirotor (n >= 4 rotors), for :class:`Mixer`.

    Read these from the vehicle model (MJCF sites and actuator ``gear``/``ctrlrange``).

    Parameters
    ----------
    rotor_xy : n pairs of floats
        Rotor positions ``(x_i, y_i)`` [m], body frame, relative to the centre of mass, n in
        [4, 64]. Stored as a tuple of n tuples.
    yaw_coefficients : n floats
        Signed ``k_i`` [m]: rotor ``i`` makes the yaw torque ``k_i t_i`` about body +z.
    t_min, t_max : float
        Thrust limits of every rotor [N], finite, ``t_min < t_max``.

    Raises
    ------
    ConfigError
        If a value is not finite, the shapes are wrong, ``t_min >= t_max``, the allocation matrix
        does not have rank 4 (condition number >= 1e8), some rotor's share of the collective
        thrust is not > 0, or zero torque cannot be produced within the limits at any
        collective thrust.
    """

    rotor_xy: tuple[tuple[float, float], ...]
    yaw_coefficients: tuple[float, ...]
    t_min: float
    t_max: float

    def __post_init__(self) -> None:
        try:
            rows = tuple(tuple(p) for p in self.rotor_xy)
        except TypeError:
            raise ConfigError(
                f"rotor_xy must be 4 to {N_ROTORS_MAX} (x, y) pairs in m, got {self.rotor_xy!r}"
            ) from None
        if not 4 <= len(rows) <= N_ROTORS_MAX or any(len(p) != 2 for p in rows):
            raise ConfigError(
                f"rotor_xy must be 4 to {N_ROTORS_MAX} (x, y) pairs in m, got {self.rotor_xy!r}"
            )
        n = len(rows)
        xy = tuple(
            (_finite(f"rotor_xy[{i}][0]", p[0], "m"), _finite(f"rotor_xy[{i}][1]", p[1], "m"))
            for i, p in enumerate(rows)
        )
        try:
            ks = tuple(self.yaw_coefficients)
        except TypeError:
            raise ConfigError(
                f"yaw_coefficients must be {n} numbers in m, got {self.yaw_coefficients!r}"
            ) from None
        if len(ks) != n:
            raise ConfigError(
                f"yaw_coefficients must have {n} entries (one per rotor, m), got {len(ks)}"
            )
        k = tuple(_finite(f"yaw_coefficients[{i}]", v, "m") for i, v in enumerate(ks))
        t_min = _finite("t_min", self.t_min, "N")
        t_max = _finite("t_max", self.t_max, "N")
        if not t_min < t_max:
            raise ConfigError(f"t_max must be > t_min, got t_min={t_min}, t_max={t_max}")
        object.__setattr__(self, "rotor_xy", xy)
        object.__setattr__(self, "yaw_coefficients", k)
        object.__setattr__(self, "t_min", t_min)
        object.__setattr__(self, "t_max", t_max)

        A = self.allocation_matrix()
        cond = np.linalg.cond(A)
        if not cond < _COND_MAX:
            raise ConfigError(
                "rotor_xy / yaw_coefficients: the allocation matrix must have rank 4 "
                f"(condition number < {_COND_MAX:g}), got {cond:g}"
            )
        c = self.inverse()[:, 0]
        if not np.all(c > 0.0):
            raise ConfigError(
                "rotor_xy / yaw_coefficients: every rotor's share of the collective thrust "
                f"(first column of A^-1) must be > 0, got {c.tolist()}"
            )
        if not np.max(t_min / c) < np.min(t_max / c):
            raise ConfigError(
                f"t_min, t_max: no collective thrust gives zero torque within [t_min, t_max] "
                f"= [{t_min}, {t_max}] N (collective range would be "
                f"[{np.max(t_min / c):g}, {np.min(t_max / c):g}] N)"
            )

    @property
    def n_rotors(self) -> int:
        """Number of rotors n."""
        return len(self.rotor_xy)

    def inverse(self) -> np.ndarray:
        """``A^-1`` (n = 4) or the pseudo-inverse ``A^+`` (n > 4), shape (n, 4): the
        minimum-norm rotor thrusts of a wrench, ``t = A^+ [f, tau]``."""
        A = self.allocation_matrix()
        return np.linalg.inv(A) if A.shape[1] == 4 else np.linalg.pinv(A)

    def allocation_matrix(self) -> np.ndarray:
        """Allocation matrix ``A`` (4, n): ``[f, tau_x, tau_y, tau_z] = A @ t``.

        Returns
        -------
        numpy.ndarray, shape (4, n)
            Rows ``[1]*n``, ``[y_i]`` [m], ``[-x_i]`` [m], ``[k_i]`` [m].
        """
        return np.array(
            [
                [1.0] * len(self.rotor_xy),
                [p[1] for p in self.rotor_xy],
                [-p[0] for p in self.rotor_xy],
                list(self.yaw_coefficients),
            ]
        )


def clip(v: float, lo: float, hi: float) -> float:
    """``v`` clipped to ``[lo, hi]`` (guards the last ulp of round-off at a rotor limit)."""
    return lo if v < lo else (hi if v > hi else v)


def yaw_interval(b: Any, z: Any, t_min: float, t_max: float) -> tuple[float, float]:
    """Interval of yaw factors y in [0, 1] with ``t_min <= b_i + y z_i <= t_max`` for all i.

    ``b``, ``z``: sequences of n floats (tuples, lists or arrays). Empty when the returned
    lower end exceeds the upper end.
    """
    y_lo = 0.0
    y_hi = 1.0
    for i in range(len(b)):
        bi = b[i]
        zi = z[i]
        if zi > 0.0:
            up = (t_max - bi) / zi
            low = (t_min - bi) / zi
        elif zi < 0.0:
            up = (t_min - bi) / zi
            low = (t_max - bi) / zi
        elif t_min <= bi <= t_max:
            continue
        else:
            return (1.0, 0.0)
        if up < y_hi:
            y_hi = up
        if low > y_lo:
            y_lo = low
    return (y_lo, y_hi)


# The per-step functions below are module-level functions of plain floats and tuples (no
# objects): the Python path calls them through Mixer, and quadmpc.sim.run.jit compiles these
# same functions with numba for the compiled 1 kHz loop (one implementation of the math).
# Argument ``k`` is Mixer.kernel_args: (c, rx, ry, rz, lo, hi, t_min, t_max, uniform, f_floor,
# f_ceil).


def mix4(f: float, tau_x: float, tau_y: float, tau_z: float, k: tuple) -> tuple:
    """:meth:`Mixer.mix` for four rotors (unrolled): ``(t1, t2, t3, t4, saturated)``."""
    c, rx, ry, rz, _, _, lo, hi, _, _, _ = k
    c0, c1, c2, c3 = c
    x0, x1, x2, x3 = rx
    y0, y1, y2, y3 = ry
    z0, z1, z2, z3 = rz
    r0 = tau_x * x0 + tau_y * y0
    r1 = tau_x * x1 + tau_y * y1
    r2 = tau_x * x2 + tau_y * y2
    r3 = tau_x * x3 + tau_y * y3
    t0 = f * c0 + r0 + tau_z * z0
    t1 = f * c1 + r1 + tau_z * z1
    t2 = f * c2 + r2 + tau_z * z2
    t3 = f * c3 + r3 + tau_z * z3
    if lo <= t0 <= hi and lo <= t1 <= hi and lo <= t2 <= hi and lo <= t3 <= hi:
        return (t0, t1, t2, t3, False)
    return desaturate4(f, (r0, r1, r2, r3), (tau_z * z0, tau_z * z1, tau_z * z2, tau_z * z3), k)


def desaturate4(f: float, r: tuple, z: tuple, k: tuple) -> tuple:
    """Steps 2-5 of the saturation policy for four rotors; ``r``, ``z``: roll/pitch and yaw
    rotor patterns. Raises ValueError for a non-finite demand."""
    c, _, _, _, lo_, hi_, t_min, t_max, uniform, f_floor, f_ceil = k
    c0, c1, c2, c3 = c
    lo0, lo1, lo2, lo3 = lo_
    hi0, hi1, hi2, hi3 = hi_
    r0, r1, r2, r3 = r
    if not (math.isfinite(f) and math.isfinite(r0 + r1 + r2 + r3 + z[0] + z[1] + z[2] + z[3])):
        raise ValueError("Mixer.mix: the demand (f, tau_x, tau_y, tau_z) must be finite")
    # Step 2: full roll/pitch and collective with a reduced yaw y in [0, 1], if one fits.
    y_lo, y_hi = yaw_interval((f * c0 + r0, f * c1 + r1, f * c2 + r2, f * c3 + r3), z, t_min, t_max)
    if y_lo <= y_hi:
        return (
            clip(f * c0 + r0 + y_hi * z[0], t_min, t_max),
            clip(f * c1 + r1 + y_hi * z[1], t_min, t_max),
            clip(f * c2 + r2 + y_hi * z[2], t_min, t_max),
            clip(f * c3 + r3 + y_hi * z[3], t_min, t_max),
            True,
        )
    # Step 3: largest s in [0, 1] with max_i(lo_i - s rho_i) <= min_j(hi_j - s rho_j),
    # rho_i = r_i / c_i; s = 1 when the full roll/pitch torque fits.
    p0, p1, p2, p3 = r0 / c0, r1 / c1, r2 / c2, r3 / c3
    F_lo = max(lo0 - p0, lo1 - p1, lo2 - p2, lo3 - p3)
    F_hi = min(hi0 - p0, hi1 - p1, hi2 - p2, hi3 - p3)
    s = 1.0
    if F_lo > F_hi:
        # Pairwise: s (rho_j - rho_i) <= hi_j - lo_i whenever rho_j > rho_i
        # (hi_j - lo_i > 0 for every pair, checked by MixerGeometry).
        if uniform:  # equal shares: the binding pair is (min rho, max rho)
            s = (hi0 - lo0) / (max(p0, p1, p2, p3) - min(p0, p1, p2, p3))
        else:
            rho = (p0, p1, p2, p3)
            lo = (lo0, lo1, lo2, lo3)
            hi = (hi0, hi1, hi2, hi3)
            for i in range(3):
                for j in range(i + 1, 4):
                    d = rho[j] - rho[i]
                    if d > 0.0:
                        cand = (hi[j] - lo[i]) / d
                    elif d < 0.0:
                        cand = (lo[j] - hi[i]) / d
                    else:
                        continue
                    if cand < s:
                        s = cand
        p0, p1, p2, p3 = s * p0, s * p1, s * p2, s * p3
        r0, r1, r2, r3 = s * r0, s * r1, s * r2, s * r3
        F_lo = max(lo0 - p0, lo1 - p1, lo2 - p2, lo3 - p3)
        F_hi = min(hi0 - p0, hi1 - p1, hi2 - p2, hi3 - p3)
        if F_lo > F_hi:  # only by round-off, at the extreme s
            F_lo = F_hi = 0.5 * (F_lo + F_hi)
    if f_floor > -math.inf or f_ceil < math.inf:
        # Step 3b: the collective may move only within [min(f, f_floor), max(f, f_ceil)]
        # (the run's thrust limits): less roll/pitch where the shift would leave them.
        W_lo, W_hi = min(f, f_floor), max(f, f_ceil)
        if max(F_lo, W_lo) > min(F_hi, W_hi):
            u = window_factor((p0, p1, p2, p3), lo_, hi_, W_lo, W_hi)
            if u >= 0.0:
                p0, p1, p2, p3 = u * p0, u * p1, u * p2, u * p3
                r0, r1, r2, r3 = u * r0, u * r1, u * r2, u * r3
                F_lo = max(lo0 - p0, lo1 - p1, lo2 - p2, lo3 - p3, W_lo)
                F_hi = min(hi0 - p0, hi1 - p1, hi2 - p2, hi3 - p3, W_hi)
                if F_lo > F_hi:  # only by round-off, at the extreme factor
                    F_lo = F_hi = 0.5 * (F_lo + F_hi)
    # Step 4: collective clipped to the range that fits s r.
    F = F_lo if f < F_lo else (F_hi if f > F_hi else f)
    b0 = F * c0 + r0
    b1 = F * c1 + r1
    b2 = F * c2 + r2
    b3 = F * c3 + r3
    # Step 5: largest yaw factor in [0, 1] that the remaining room allows (0 always fits).
    y = yaw_interval((b0, b1, b2, b3), z, t_min, t_max)[1]
    if y < 0.0:  # round-off only: a rotor already at a limit
        y = 0.0
    return (
        clip(b0 + y * z[0], t_min, t_max),
        clip(b1 + y * z[1], t_min, t_max),
        clip(b2 + y * z[2], t_min, t_max),
        clip(b3 + y * z[3], t_min, t_max),
        True,
    )


def mix_into(out: Any, f: float, tau_x: float, tau_y: float, tau_z: float, k: tuple) -> bool:
    """:meth:`Mixer.mix_n` for any n: the n rotor thrusts go to ``out`` (a list or array of n
    floats, written in place); returns the saturation flag. Raises ValueError for a non-finite
    demand."""
    c, rx, ry, rz, lo_, hi_, t_min, t_max, uniform, f_floor, f_ceil = k
    n = len(c)
    lo = t_min
    hi = t_max
    inside = True
    for i in range(n):
        ti = f * c[i] + (tau_x * rx[i] + tau_y * ry[i]) + tau_z * rz[i]
        out[i] = ti
        if not lo <= ti <= hi:
            inside = False
    if inside:
        return False
    r = [tau_x * rx[i] + tau_y * ry[i] for i in range(n)]
    z = [tau_z * rz[i] for i in range(n)]
    total = 0.0
    for i in range(n):
        total += r[i]
    for i in range(n):
        total += z[i]
    if not (math.isfinite(f) and math.isfinite(total)):
        raise ValueError("Mixer.mix: the demand (f, tau_x, tau_y, tau_z) must be finite")
    # Step 2: full roll/pitch and collective with a reduced yaw y in [0, 1], if one fits.
    b = [f * c[i] + r[i] for i in range(n)]
    y_lo, y_hi = yaw_interval(b, z, t_min, t_max)
    if y_lo <= y_hi:
        for i in range(n):
            out[i] = clip(b[i] + y_hi * z[i], t_min, t_max)
        return True
    # Step 3: largest s in [0, 1] with max_i(lo_i - s rho_i) <= min_j(hi_j - s rho_j).
    p = [r[i] / c[i] for i in range(n)]
    F_lo, F_hi = _collective_range(lo_, hi_, p)
    s = 1.0
    if F_lo > F_hi:
        if uniform:  # equal shares: the binding pair is (min rho, max rho)
            p_max = p[0]
            p_min = p[0]
            for i in range(1, n):
                p_max = max(p_max, p[i])
                p_min = min(p_min, p[i])
            s = (hi_[0] - lo_[0]) / (p_max - p_min)
        else:
            for i in range(n - 1):
                for j in range(i + 1, n):
                    d = p[j] - p[i]
                    if d > 0.0:
                        cand = (hi_[j] - lo_[i]) / d
                    elif d < 0.0:
                        cand = (lo_[j] - hi_[i]) / d
                    else:
                        continue
                    if cand < s:
                        s = cand
        for i in range(n):
            p[i] = s * p[i]
            r[i] = s * r[i]
        F_lo, F_hi = _collective_range(lo_, hi_, p)
        if F_lo > F_hi:  # only by round-off, at the extreme s
            F_lo = F_hi = 0.5 * (F_lo + F_hi)
    if f_floor > -math.inf or f_ceil < math.inf:
        # Step 3b: the collective within [min(f, f_floor), max(f, f_ceil)] (see desaturate4)
        W_lo, W_hi = min(f, f_floor), max(f, f_ceil)
        if max(F_lo, W_lo) > min(F_hi, W_hi):
            u = window_factor(p, lo_, hi_, W_lo, W_hi)
            if u >= 0.0:
                for i in range(n):
                    p[i] = u * p[i]
                    r[i] = u * r[i]
                F_lo, F_hi = _collective_range(lo_, hi_, p)
                F_lo, F_hi = max(F_lo, W_lo), min(F_hi, W_hi)
                if F_lo > F_hi:  # only by round-off, at the extreme factor
                    F_lo = F_hi = 0.5 * (F_lo + F_hi)
    # Step 4: collective clipped to the range that fits s r.
    F = F_lo if f < F_lo else (F_hi if f > F_hi else f)
    b = [F * c[i] + r[i] for i in range(n)]
    # Step 5: largest yaw factor in [0, 1] that the remaining room allows (0 always fits).
    y = yaw_interval(b, z, t_min, t_max)[1]
    if y < 0.0:  # round-off only: a rotor already at a limit
        y = 0.0
    for i in range(n):
        out[i] = clip(b[i] + y * z[i], t_min, t_max)
    return True


def window_factor(p: Any, lo: Any, hi: Any, W_lo: float, W_hi: float) -> float:
    """The largest factor u in [0, 1] such that some collective F in ``[W_lo, W_hi]`` fits
    ``u p`` (step 3b): ``lo_i - u p_i <= W_hi`` and ``W_lo <= hi_i - u p_i`` for every rotor (the
    pairwise conditions of step 3 hold for every u <= 1 already). -1 when no F in the window
    fits even u = 0 (the window is then ignored)."""
    u = 1.0
    for i in range(len(p)):
        if lo[i] > W_hi or hi[i] < W_lo:
            return -1.0
        if p[i] < 0.0:
            cand = (W_hi - lo[i]) / -p[i]
        elif p[i] > 0.0:
            cand = (hi[i] - W_lo) / p[i]
        else:
            continue
        if cand < u:
            u = cand
    return u


def _collective_range(lo: Any, hi: Any, p: Any) -> tuple[float, float]:
    """``(max_i(lo_i - p_i), min_i(hi_i - p_i))``: the collectives that fit ``p``."""
    F_lo = lo[0] - p[0]
    F_hi = hi[0] - p[0]
    for i in range(1, len(p)):
        F_lo = max(F_lo, lo[i] - p[i])
        F_hi = min(F_hi, hi[i] - p[i])
    return F_lo, F_hi


class Mixer:
    """Allocate collective thrust and body torques to n rotors with priority desaturation.

    Parameters
    ----------
    geometry : MixerGeometry
        Rotor layout and limits.
    collective : (float, float), optional
        ``(f_floor, f_ceil)`` [N]: the range the desaturation may move the collective thrust
        into to keep roll/pitch authority (step 3b): never below ``min(f, f_floor)`` nor above
        ``max(f, f_ceil)`` for a demand ``f`` (the demand itself is never cut). The cascade
        passes the run's thrust limits (f_min, f_max), so that the mixer does not push the real
        thrust past them. Default: no range (the collective moves anywhere the rotors allow).

    Raises
    ------
    ConfigError
        If ``geometry`` is not a :class:`MixerGeometry`, or ``collective`` is not two numbers
        with f_floor <= f_ceil.
    """

    __slots__ = (
        "_A",
        "_c",
        "_hi",
        "_k",
        "_lo",
        "_n",
        "_rx",
        "_ry",
        "_rz",
        "_t_max",
        "_t_min",
        "_uniform",
        "geometry",
    )

    def __init__(
        self, geometry: MixerGeometry, collective: tuple[float, float] | None = None
    ) -> None:
        if not isinstance(geometry, MixerGeometry):
            raise ConfigError(f"geometry must be a MixerGeometry, got {type(geometry).__name__}")
        f_floor, f_ceil = -math.inf, math.inf
        if collective is not None:
            try:
                f_floor, f_ceil = (float(v) for v in collective)
            except (TypeError, ValueError):
                raise ConfigError(
                    f"collective must be (f_floor, f_ceil) in N, got {collective!r}"
                ) from None
            if math.isnan(f_floor) or math.isnan(f_ceil) or f_floor > f_ceil:
                raise ConfigError(
                    "collective must be (f_floor, f_ceil) with f_floor <= f_ceil, got "
                    f"{collective!r}"
                )
        self.geometry = geometry
        A = geometry.allocation_matrix()
        inv = geometry.inverse()
        self._n = A.shape[1]
        self._A = tuple(tuple(float(v) for v in row) for row in A)
        # Columns of A^-1: rotor thrust per unit collective / tau_x / tau_y / tau_z.
        self._c = tuple(float(v) for v in inv[:, 0])
        self._rx = tuple(float(v) for v in inv[:, 1])
        self._ry = tuple(float(v) for v in inv[:, 2])
        self._rz = tuple(float(v) for v in inv[:, 3])
        self._t_min = geometry.t_min
        self._t_max = geometry.t_max
        # Collective bounds of each rotor alone: t_min <= F c_i + ... <= t_max.
        self._lo = tuple(geometry.t_min / c for c in self._c)
        self._hi = tuple(geometry.t_max / c for c in self._c)
        # Equal collective shares (a symmetric layout): a shortcut in step 3.
        self._uniform = max(self._c) - min(self._c) <= 1e-12 * max(self._c)
        self._k = (
            self._c,
            self._rx,
            self._ry,
            self._rz,
            self._lo,
            self._hi,
            self._t_min,
            self._t_max,
            self._uniform,
            f_floor,
            f_ceil,
        )

    @property
    def coefficients(
        self,
    ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """Columns of A^-1: the rotor thrusts per unit collective, tau_x, tau_y and tau_z, so
        that the unsaturated mix is ``t_i = f c_i + tau_x rx_i + tau_y ry_i + tau_z rz_i``."""
        return self._c, self._rx, self._ry, self._rz

    @property
    def limits(self) -> tuple[float, float]:
        """Rotor thrust limits ``(t_min, t_max)`` [N]."""
        return self._t_min, self._t_max

    @property
    def kernel_args(self) -> tuple:
        """The coefficients the module-level per-step functions take (:func:`mix4`,
        :func:`mix_into`): ``(c, rx, ry, rz, lo, hi, t_min, t_max, uniform, f_floor,
        f_ceil)``, with ``c, rx, ry, rz`` the columns of A^-1 (A^+), ``lo_i = t_min / c_i``,
        ``hi_i = t_max / c_i``, ``uniform`` True for equal collective shares and ``f_floor,
        f_ceil`` the collective's range (``collective``; -inf, inf without one)."""
        return self._k

    def mix(self, f: float, tau_x: float, tau_y: float, tau_z: float) -> tuple[Any, ...]:
        """Rotor thrusts for a collective thrust and body torques (see the module's policy).

        Parameters
        ----------
        f : float
            Collective thrust demand [N] along body +z (eq. 46).
        tau_x, tau_y, tau_z : float
            Body torque demand [N m], body frame.

        Returns
        -------
        tuple
            ``(t1, ..., tn, saturated)``: rotor thrusts [N], each in ``[t_min, t_max]``, and
            whether the demand had to be changed to fit the limits.

        Raises
        ------
        ValueError
            If the demand is not finite (NaN or infinite).
        """
        if self._n != 4:
            return self.mix_n(f, tau_x, tau_y, tau_z)
        return mix4(f, tau_x, tau_y, tau_z, self._k)

    def mix_n(self, f: float, tau_x: float, tau_y: float, tau_z: float) -> tuple[Any, ...]:
        """:meth:`mix` for any n, in loops over the rotors (what :meth:`mix` runs for n > 4;
        for n = 4 the same policy, unrolled, agrees with it to round-off)."""
        out = [0.0] * self._n
        sat = mix_into(out, f, tau_x, tau_y, tau_z, self._k)
        return (*out, sat)

    def unmix(self, *t: float) -> tuple[float, float, float, float]:
        """Collective thrust and body torques produced by n rotor thrusts (``A t``).

        Parameters
        ----------
        *t : float
            n rotor thrusts [N], in the order of ``MixerGeometry.rotor_xy``.

        Returns
        -------
        tuple of 4 floats
            ``(f, tau_x, tau_y, tau_z)``: [N], [N m] body frame.
        """
        if len(t) != self._n:
            raise ValueError(f"Mixer.unmix: {self._n} rotor thrusts expected, got {len(t)}")
        if self._n != 4:
            return tuple(sum(a * ti for a, ti in zip(row, t, strict=True)) for row in self._A)  # type: ignore[return-value]
        t1, t2, t3, t4 = t
        a, b, c, d = self._A
        return (
            a[0] * t1 + a[1] * t2 + a[2] * t3 + a[3] * t4,
            b[0] * t1 + b[1] * t2 + b[2] * t3 + b[3] * t4,
            c[0] * t1 + c[1] * t2 + c[2] * t3 + c[3] * t4,
            d[0] * t1 + d[1] * t2 + d[2] * t3 + d[3] * t4,
        )


class WrenchMixer:
    """Allocate collective thrust and body torques straight onto a body thrust and three body
    moments (the body-wrench vehicle: MuJoCo Menagerie's Crazyflie 2, whose actuators are not
    rotors), each actuator within its ``ctrlrange``.

    ``allocation`` A (4 x 4) maps the actuator commands u to ``[f, tau_x, tau_y, tau_z] = A u``;
    each column has one non-zero entry and each row one (a scaled permutation: actuator a makes
    component r(a) alone, ``A[r(a), a] u_a``). The component ranges are ``ctrlrange x
    A[r(a), a]``. Saturation keeps the priorities of :class:`Mixer` where they still mean
    something: the roll/pitch torque ``(tau_x, tau_y)`` is scaled by the largest factor
    ``s`` in [0, 1] that fits both ranges (its direction kept), the collective and the yaw torque
    are each clipped to their range. Nothing trades between components (each actuator makes
    one), so each is the exact optimum of its own range, and ``unmix(mix(...))`` is
    ``(clip(f), s tau_x, s tau_y, clip(tau_z))``.

    Parameters
    ----------
    allocation : 4 x 4 floats
        A, as above (``VehicleParams.allocation``).
    ctrl_range : 4 pairs of floats
        Each actuator's ``(lo, hi)`` command range, lo < hi; the thrust's force range must be
        >= 0 N and each moment's range must contain both signs.

    Raises
    ------
    ConfigError
        If A is not a finite scaled permutation of shape (4, 4) or a range is not as above.
    """

    __slots__ = ("_A", "_C", "_gain", "_hi", "_lo", "_of")

    def __init__(self, allocation: Any, ctrl_range: Any) -> None:
        try:
            A = np.array(allocation, dtype=float)
            C = np.array(ctrl_range, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(
                f"allocation must be 4 x 4 numbers, ctrl_range 4 (lo, hi) pairs, got "
                f"{allocation!r}, {ctrl_range!r}"
            ) from None
        if A.shape != (4, 4) or not np.all(np.isfinite(A)):
            raise ConfigError(f"allocation must be 4 x 4 finite numbers, got {allocation!r}")
        nz = A != 0.0
        if not (np.all(nz.sum(axis=0) == 1) and np.all(nz.sum(axis=1) == 1)):
            raise ConfigError(
                "allocation must have one non-zero entry per row and per column (each actuator "
                f"makes one of thrust, tau_x, tau_y, tau_z), got {A.tolist()}"
            )
        if C.shape != (4, 2) or not np.all(np.isfinite(C)) or not np.all(C[:, 0] < C[:, 1]):
            raise ConfigError(
                f"ctrl_range must be 4 finite (lo, hi) pairs with lo < hi, got {ctrl_range!r}"
            )
        of = [int(np.flatnonzero(nz[r])[0]) for r in range(4)]  # the actuator of component r
        gain = [float(A[r, of[r]]) for r in range(4)]
        lo, hi = [], []
        for r in range(4):
            a, b = sorted((gain[r] * C[of[r], 0], gain[r] * C[of[r], 1]))
            lo.append(float(a))
            hi.append(float(b))
        if lo[0] < 0.0:
            raise ConfigError(
                f"ctrl_range: the thrust's range [{lo[0]:g}, {hi[0]:g}] N must be >= 0"
            )
        for r in (1, 2, 3):
            if not lo[r] < 0.0 < hi[r]:
                raise ConfigError(
                    f"ctrl_range: the range of tau_{'xyz'[r - 1]} [{lo[r]:g}, {hi[r]:g}] N m must "
                    f"contain both signs"
                )
        self._A = A
        self._C = tuple((float(a), float(b)) for a, b in C)
        self._of = tuple(of)
        self._gain = tuple(gain)
        self._lo = tuple(lo)
        self._hi = tuple(hi)

    @property
    def wrench_range(self) -> tuple[tuple[float, float], ...]:
        """The ranges of ``(f, tau_x, tau_y, tau_z)`` [N, N m] the actuators can make."""
        return tuple(zip(self._lo, self._hi, strict=True))

    def mix(self, f: float, tau_x: float, tau_y: float, tau_z: float) -> tuple[Any, ...]:
        """Actuator commands for a collective thrust [N] and body torques [N m].

        Returns
        -------
        tuple
            ``(u1, u2, u3, u4, saturated)``: the commands, each within its ``ctrlrange``, in
            actuator order, and whether the demand had to be changed to fit.

        Raises
        ------
        ValueError
            If the demand is not finite.
        """
        if not (math.isfinite(f) and math.isfinite(tau_x + tau_y + tau_z)):
            raise ValueError("Mixer.mix: the demand (f, tau_x, tau_y, tau_z) must be finite")
        lo, hi = self._lo, self._hi
        s = 1.0
        for r, t in ((1, tau_x), (2, tau_y)):
            if t > hi[r]:
                s = min(s, hi[r] / t)
            elif t < lo[r]:
                s = min(s, lo[r] / t)
        w = (clip(f, lo[0], hi[0]), s * tau_x, s * tau_y, clip(tau_z, lo[3], hi[3]))
        saturated = s < 1.0 or w[0] != f or w[3] != tau_z
        u = [0.0] * 4
        for r in range(4):
            a = self._of[r]  # clip: the last ulp of the division at a bound; + 0.0: no -0.0
            u[a] = clip(w[r] / self._gain[r], *self._C[a]) + 0.0
        return (*u, saturated)

    mix_n = mix

    def unmix(self, *u: float) -> tuple[float, float, float, float]:
        """Collective thrust and body torques ``A u`` of four actuator commands."""
        if len(u) != 4:
            raise ValueError(f"Mixer.unmix: 4 actuator commands expected, got {len(u)}")
        f, tx, ty, tz = (float(v) for v in self._A @ np.asarray(u, dtype=float))
        return (f, tx, ty, tz)
