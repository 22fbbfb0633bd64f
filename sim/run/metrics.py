"""Metrics of a run, computed from the physics-rate signals (not only the MPC-rate rows).

Constraint checks use the true limits of Problem 1 (tilt <= phi_max, f_min <= |f| <= f_max):
the commanded thrust is checked at every controller step (every MPC sample; PX4 on its own
schedule: every PX4 step, ``RunResult.f_cmd_ctrl``), the real thrust (what the rotors produce,
along the real body z) at every physics step.

Runs whose command steps (a :class:`~quadmpc.sim.run.scenarios.Pulse` or
:class:`~quadmpc.sim.run.scenarios.Steps` reference: the pulse, the N/M sweeps, the abrupt run,
user step scenarios) also get step-response metrics per step and axis (:func:`step_response`):
for them the maximum position error is only the size of the step.
"""

from __future__ import annotations

import math
import typing
from typing import Any, NotRequired, TypedDict

import numpy as np

from quadmpc.mpc.constraints import largest_tilt, tilt_towards
from quadmpc.sim.run.result import RunResult
from quadmpc.sim.run.scenarios import Pulse, Steps

TILT_TOL_DEG = 1e-6
"""Round-off allowance [deg] before a tilt counts as a violation."""
THRUST_TOL_N = 1e-6
"""Round-off allowance [N] before a thrust magnitude counts as a violation."""
RISE_BAND = (0.1, 0.9)
"""Rise time: from the first crossing of 10 % of the step to the first crossing of 90 %."""
SETTLE_BAND = 0.02
"""Settling time: the response stays within +-2 % of the step about its final value."""


class Violations(TypedDict):
    """Samples outside the true limits (:func:`_violations`)."""

    count: int
    worst_tilt_deg: float
    worst_thrust_N: float


class StepMetric(TypedDict):
    """One step of the command on one axis (:func:`step_metrics`)."""

    t_s: float
    axis: str
    from_m: float
    to_m: float
    window_s: float
    rise_time_s: float | None
    overshoot_pct: float | None
    settling_time_s: float | None


class Metrics(TypedDict):
    """Every metric of :func:`compute` with its type, in its order: the one declaration of
    them (a study's results table takes its column names and types from it, whatever values a
    run happens to give; ``X | None``: may have no value, ``NotRequired``: only some runs have
    it). The units are in the names."""

    scenario: str
    mode: str
    preview: bool
    controller: str
    inner: str
    px4_rate_hz: float | None
    px4_feedforward: bool | None
    status: str
    diverged_at_s: float | None
    diverged_cause: str | None
    error: str | None
    duration_s: float
    settle_time_s: float
    rms_error_m: float | None
    max_error_m: float | None
    rms_error_settled_m: float | None
    max_error_settled_m: float | None
    final_error_m: float | None
    phi_max_deg: float
    f_min_N: float
    f_max_N: float
    max_tilt_cmd_deg: float | None
    max_tilt_act_deg: float | None
    min_f_cmd_N: float | None
    max_f_cmd_N: float | None
    min_f_act_N: float | None
    max_f_act_N: float | None
    violations_cmd: Violations
    violations_act: Violations
    solver_failures: int
    qp_median_us: float | None
    controller_median_us: float | None
    controller_p99_us: float | None
    qp_p99_us: float | None
    qp_iter_max: int
    mixer_saturated_s: float
    wall_s: float
    real_time_factor: float | None
    steps: list[StepMetric]
    step_rise_time_max_s: float | None
    step_overshoot_max_pct: float | None
    step_settling_time_max_s: float | None
    vehicle_mass_kg: float
    mpc_mass_kg: float
    vehicle_hover_thrust_N: float
    vehicle_hover_feasible: bool
    estimation_error_rms_m: NotRequired[float | None]
    estimation_error_max_m: NotRequired[float | None]
    estimation_error_rms_mps: NotRequired[float | None]
    estimation_error_max_mps: NotRequired[float | None]
    estimation_nees: float | None
    heading_error_rms_deg: float | None
    heading_error_max_deg: float | None
    wind_mean_mps: float | None
    wind_hold_tilt_deg: float | None
    wind_beyond_limits: bool | None
    attitude_error_rms_deg: float | None
    attitude_error_max_deg: float | None
    collision: NotRequired[bool]
    collision_t_s: NotRequired[float | None]
    collision_vehicle: NotRequired[str | None]
    collision_with: NotRequired[str | None]
    min_clearance_m: NotRequired[float | None]
    time_below_margin_s: NotRequired[float]
    min_separation_m: NotRequired[float | None]
    separation_stated_m: NotRequired[float | None]
    max_slack_m: NotRequired[float]
    vehicles: NotRequired[int]
    reached_goals: NotRequired[int]
    max_final_error_m: NotRequired[float | None]


def metric_types(declared: Any = Metrics, prefix: str = "") -> dict[str, Any]:
    """The metrics of :class:`Metrics` flattened as a study's table names them (a nested
    table's keys dotted: ``violations_act.count``) -> each one's type without ``None``
    (``float``, ``int``, ``bool``, ``str``, or ``list[StepMetric]``), in :func:`compute`'s
    order."""
    out: dict[str, Any] = {}
    for name, hint in typing.get_type_hints(declared).items():
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if typing.get_origin(hint) is not list and args:  # X | None -> X
            hint = args[0]
        if typing.is_typeddict(hint) and typing.get_origin(hint) is None:
            out.update(metric_types(hint, f"{prefix}{name}."))
        else:
            out[f"{prefix}{name}"] = hint
    return out


def tilt_deg(f: np.ndarray) -> np.ndarray:
    """Tilt of thrust vectors (eq. 2) [deg], shape (n,) from (n, 3)."""
    n = np.linalg.norm(f, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(n > 0, f[:, 2] / n, 1.0)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def yaw_deg(quat: np.ndarray) -> np.ndarray:
    """Heading of quaternions (w, x, y, z) [deg], shape (n,) from (n, 4): the angle of the body
    x axis projected on the horizontal plane, about world z (ZYX yaw), in (-180, 180]."""
    w, x, y, z = np.asarray(quat, dtype=float).reshape(-1, 4).T
    return np.degrees(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def condition_metrics(run: RunResult) -> dict[str, Any]:
    """Metrics of the conditions beyond the paper (issue 7).

    - ``vehicle_mass_kg`` / ``mpc_mass_kg``: the simulated vehicle's mass and the MPC's model;
      ``vehicle_hover_thrust_N``: the thrust the MPC must *command* to hold the real vehicle,
      m_real g / mean(rotor_thrust_scale) (weak rotors give less than commanded; the mean is
      exact for equal rotor commands and a first-order estimate otherwise);
      ``vehicle_hover_feasible``: whether that lies inside the thrust the MPC may command
      vertically (f_min <= it <= the set's largest f_z). False means the limits cannot carry
      this vehicle: it sinks (or climbs) whatever the controller does.
    - ``estimation_error_rms_m`` / ``_max_m`` (and ``_mps`` for velocity): what the MPC used
      against the true state, at the MPC samples (0 when it read the true state).
    - ``estimation_nees``: with the Kalman filter, the mean normalised estimation error squared
      of the (position, velocity) the MPC used, per axis and MPC sample, against the
      covariance the filter gave it (:func:`nees`); 2 for an honest filter (a chi-square mean
      with 2 degrees of freedom, Bar-Shalom, Li, Kirubarajan 2001, sec. 5.4.2), above it when
      the filter is overconfident. None without the filter.
    - ``heading_error_rms_deg`` / ``_max_deg``: real heading against the command, after the
      settle time (None without a heading command).
    - ``wind_mean_mps``, ``wind_hold_tilt_deg`` (the tilt that holds the vehicle against the
      mean wind's drag at hover: atan(|k_xy v_xy| / m g), level-body drag) and
      ``wind_beyond_limits`` (that tilt exceeds what the MPC's thrust set allows in the wind's
      direction), or None without wind.
    """
    sc, cfg = run.scenario, run.mpc_config
    real = run.vehicle.get("real", {})
    m_real = float(real.get("mass", run.vehicle["mass"]))
    g = cfg.g
    top = cfg.f_max * math.cos(largest_tilt(cfg.constraint, cfg.phi_lim, cfg.facets))
    if cfg.constraint == "cone":
        top = cfg.f_max
    scale = real.get("rotor_thrust_scale", [1.0] * 4)
    hover = m_real * g / (sum(scale) / len(scale))
    out: dict[str, Any] = {
        "vehicle_mass_kg": m_real,
        "mpc_mass_kg": cfg.mass,
        "vehicle_hover_thrust_N": hover,
        "vehicle_hover_feasible": bool(cfg.f_min <= hover <= top + 1e-9),
    }
    if run.x_est is not None and run.x_est.size:
        dp = np.linalg.norm((run.x_est - run.x)[:, 0::2], axis=1)
        dv = np.linalg.norm((run.x_est - run.x)[:, 1::2], axis=1)
        out |= {
            "estimation_error_rms_m": _stat(_rms, dp),
            "estimation_error_max_m": _stat(_max, dp),
            "estimation_error_rms_mps": _stat(_rms, dv),
            "estimation_error_max_mps": _stat(_max, dv),
        }
    out["estimation_nees"] = None if run.x_cov is None else _stat(np.mean, nees(run))
    if sc.heading is not None:
        spm = round(cfg.ts / run.dt)
        real_yaw = yaw_deg(run.quat[::spm][: run.t.size])
        err = np.abs(_wrap_deg(real_yaw - np.degrees(run.yaw_ref)))[run.t >= sc.settle_time]
        out |= {
            "heading_error_rms_deg": _stat(_rms, err),
            "heading_error_max_deg": _stat(_max, err),
        }
    else:
        out |= {"heading_error_rms_deg": None, "heading_error_max_deg": None}
    wind = sc.conditions.wind
    if wind.enabled:
        k = sc.conditions.drag(tuple(run.vehicle["rotor_drag"])) or (0.0, 0.0, 0.0)
        vx, vy, _ = wind.mean
        fxy = math.hypot(k[0] * vx, k[1] * vy)
        hold = math.degrees(math.atan2(fxy, m_real * g))
        az = math.atan2(vy, vx)
        lim = math.degrees(tilt_towards(cfg.constraint, cfg.phi_lim, cfg.facets, az)[0])
        out |= {
            "wind_mean_mps": math.hypot(*wind.mean),
            "wind_hold_tilt_deg": hold,
            "wind_beyond_limits": bool(hold > lim),
        }
    else:
        out |= {"wind_mean_mps": None, "wind_hold_tilt_deg": None, "wind_beyond_limits": None}
    return out


def nees(run: RunResult) -> np.ndarray:
    """NEES of the (position, velocity) the MPC used, per MPC sample and axis, shape (K, 3).

    ``e^T P^-1 e`` with ``e = (p_est - p, v_est - v)`` of one axis and ``P`` the filter's
    ``(P11, P12, P22)`` for it (``RunResult.x_cov``); samples without a covariance (before the
    filter's first sample) or with a singular one are left out, so the result may be shorter.
    Empty without the filter.
    """
    if run.x_cov is None:
        return np.empty((0, 3))
    e = run.x_est - run.x
    dp, dv = e[:, 0::2], e[:, 1::2]
    a, b, c = (run.x_cov[:, i : i + 1] for i in range(3))
    det = a * c - b * b
    ok = np.isfinite(det[:, 0]) & (det[:, 0] > 0.0)
    return ((c * dp * dp - 2.0 * b * dp * dv + a * dv * dv) / det)[ok]


def _violations(
    tilt: np.ndarray, mag: np.ndarray, phi_deg: float, f_min: float, f_max: float
) -> Violations:
    over_tilt = tilt - phi_deg
    under_f = f_min - mag
    over_f = mag - f_max
    bad = (over_tilt > TILT_TOL_DEG) | (under_f > THRUST_TOL_N) | (over_f > THRUST_TOL_N)
    return {
        "count": int(bad.sum()),
        "worst_tilt_deg": float(max(0.0, over_tilt.max(initial=0.0))),
        "worst_thrust_N": float(max(0.0, under_f.max(initial=0.0), over_f.max(initial=0.0))),
    }


def _stat(fn: Any, a: np.ndarray) -> float | None:
    """``fn(a)`` as a float, or None when ``a`` is empty or the result is not finite.

    A run that diverged at once has no samples; one that blew up can hold infinities. Either
    way metrics.json says ``null`` (strict JSON has no NaN or Infinity) and ``status`` says why.
    """
    if a.size == 0:
        return None
    v = float(fn(a))
    return v if math.isfinite(v) else None


def _rms(a: np.ndarray) -> float:
    return np.sqrt(np.mean(a**2))


def _max(a: np.ndarray) -> float:
    return a.max()


def _min(a: np.ndarray) -> float:
    return a.min()


StepEdge = tuple[float, tuple[float, float, float], tuple[float, float, float]]
"""(time [s], command before, command after [m]) of one discontinuity of the command."""


def step_edges(reference: Any, duration: float = math.inf) -> list[StepEdge]:
    """The discontinuities of a piecewise-constant command, in time order.

    Parameters
    ----------
    reference : Reference
        A :class:`~quadmpc.sim.run.scenarios.Steps` (each change from one position to the next)
        or :class:`~quadmpc.sim.run.scenarios.Pulse` (its two edges); any other reference
        (helix, waypoints: continuous) has none.
    duration : float
        Edges at t <= 0 or t >= duration [s] are left out.

    Returns
    -------
    list of (t, before, after)
        Time [s] and the command [m], world frame, just before and from t on. A step to the same
        position is not an edge.
    """
    out: list[StepEdge] = []
    if isinstance(reference, Steps):
        for (_, p0), (t1, p1) in zip(reference.steps, reference.steps[1:], strict=False):
            if p0 != p1:
                out.append((t1, p0, p1))
    elif isinstance(reference, Pulse):
        base = reference.base
        i = "xyz".index(reference.axis)
        high = tuple(v + reference.amplitude if j == i else v for j, v in enumerate(base))
        if reference.amplitude != 0.0:
            out += [(reference.t_on, base, high), (reference.t_off, high, base)]
    return [e for e in out if 0.0 < e[0] < duration]


def _first_crossing(t: np.ndarray, s: np.ndarray, level: float) -> float | None:
    """First time s reaches ``level`` (linear interpolation between samples), or None."""
    above = np.flatnonzero(s >= level)
    if above.size == 0:
        return None
    k = int(above[0])
    if k == 0 or s[k] == s[k - 1]:
        return float(t[k])
    return float(t[k - 1] + (level - s[k - 1]) / (s[k] - s[k - 1]) * (t[k] - t[k - 1]))


def step_response(
    t: np.ndarray, y: np.ndarray, t_step: float, y0: float, y1: float, t_end: float
) -> dict[str, float | None]:
    """Rise time (10-90 %), overshoot and settling time (2 %) of one step of one axis.

    Parameters
    ----------
    t, y : ndarray, shape (n,)
        Sample times [s] and the position along the axis [m] (the 1 kHz signal).
    t_step : float
        Time of the step of the command [s].
    y0, y1 : float
        Command before and after the step [m]; ``y1 != y0``.
    t_end : float
        End of the step's window [s]: the next step of the command, or the end of the run.
        Only samples with ``t_step <= t < t_end`` are used.

    Returns
    -------
    dict
        ``rise_time_s``: time from the first crossing of y0 + 10 % (y1 - y0) to the first
        crossing of y0 + 90 % (y1 - y0); ``overshoot_pct``: how far the response goes past y1, in
        % of |y1 - y0| (0 if it never passes y1); ``settling_time_s``: time from ``t_step``
        after which the response stays within 2 % of |y1 - y0| of y1 until ``t_end``. A value
        that the window does not define (the response never reaches 90 %, or is still outside
        the band at ``t_end``) is None (null in ``metrics.json``). Crossing times are
        interpolated linearly between samples.
    """
    if y1 == y0:
        raise ValueError("step_response: the step has zero size (y1 == y0)")
    win = (t >= t_step) & (t < t_end)
    tw = t[win]
    s = (y[win] - y0) / (y1 - y0)  # normalised: 0 before, 1 after the step
    if tw.size == 0:
        return {"rise_time_s": None, "overshoot_pct": None, "settling_time_s": None}
    t10 = _first_crossing(tw, s, RISE_BAND[0])
    t90 = _first_crossing(tw, s, RISE_BAND[1])
    rise = None if t10 is None or t90 is None else t90 - t10
    overshoot = 100.0 * max(0.0, float(s.max()) - 1.0)
    out_of_band = np.flatnonzero(np.abs(s - 1.0) > SETTLE_BAND)
    if out_of_band.size == 0:
        settle: float | None = 0.0
    elif out_of_band[-1] == s.size - 1:
        settle = None  # still outside the band at the end of the window
    else:
        k = int(out_of_band[-1])
        # where |s - 1| comes back to the band edge between samples k and k + 1
        e0, e1 = abs(s[k] - 1.0), abs(s[k + 1] - 1.0)
        frac = (e0 - SETTLE_BAND) / (e0 - e1) if e0 != e1 else 1.0
        settle = float(tw[k] + frac * (tw[k + 1] - tw[k]) - t_step)
    return {"rise_time_s": rise, "overshoot_pct": overshoot, "settling_time_s": settle}


def step_metrics(run: RunResult) -> list[StepMetric]:
    """Step-response metrics of every step of the command, per axis that steps.

    Each edge of the command (:func:`step_edges`) opens a window that ends at the next edge
    or at the end of the run; every axis whose command changes there gets one entry.

    Returns
    -------
    list of dict
        In time order, then x, y, z: ``t_s`` (time of the step [s]), ``axis`` ("x", "y", "z"),
        ``from_m``, ``to_m`` (command before and after [m]), ``window_s`` (length of the window
        [s]) and the three values of :func:`step_response`. Empty for a continuous command.
    """
    sc = run.scenario
    edges = step_edges(sc.reference, sc.duration)
    out: list[dict[str, Any]] = []
    for j, (t_e, p0, p1) in enumerate(edges):
        t_end = edges[j + 1][0] if j + 1 < len(edges) else sc.duration
        for i, axis in enumerate("xyz"):
            if p0[i] == p1[i]:
                continue
            resp = step_response(run.t_phys, run.pos[:, i], t_e, p0[i], p1[i], t_end)
            out.append(
                {
                    "t_s": t_e,
                    "axis": axis,
                    "from_m": p0[i],
                    "to_m": p1[i],
                    "window_s": t_end - t_e,
                    **resp,
                }
            )
    return out


def _ctrl_time(run: Any) -> np.ndarray:
    """The wall time of every controller update [s] (none for a run made without them)."""
    t = getattr(run, "ctrl_time", None)
    return np.zeros(0) if t is None else np.asarray(t, dtype=float)


def compute(run: RunResult) -> Metrics:
    """All metrics of a run as a JSON-ready dict (SI units, angles in degrees).

    ``status`` is ``"ok"`` or ``"diverged"`` (then ``diverged_at_s`` and ``diverged_cause``
    say when and why, and every other metric covers the run up to that moment). A metric
    that has no value (no samples, or not finite) is None. ``steps`` holds the step-response
    metrics (:func:`step_metrics`; an empty list for a continuous command); an undefined value
    there is None, never NaN. A run in the shared sky (``run.sky``) adds the world's metrics
    (:func:`quadmpc.sim.sky.metrics.sky_metrics`: collision, clearance, separation, slack,
    goals); its ``status`` is ``"collision"`` when a vehicle touched something.
    """
    sc, cfg = run.scenario, run.mpc_config
    ref = sc.reference(run.t_phys)
    err = np.linalg.norm(run.pos - ref, axis=1)
    settled = run.t_phys >= sc.settle_time
    phi_deg = math.degrees(cfg.phi_max)
    commands = run.f_cmd if run.f_cmd_ctrl is None else run.f_cmd_ctrl
    f_cmd = np.linalg.norm(commands, axis=1)
    tilt_cmd = tilt_deg(commands)
    f_act = np.linalg.norm(run.f_act, axis=1)
    tilt_act = tilt_deg(run.f_act)
    div = run.divergence
    px4 = run.settings.controller == "px4"
    out: dict[str, Any] = {
        "scenario": sc.name,
        "mode": run.settings.mode,
        "preview": run.settings.preview,
        "controller": run.settings.controller,
        "inner": run.settings.inner,
        "px4_rate_hz": run.settings.px4_rate if px4 else None,
        "px4_feedforward": run.settings.px4_ff if px4 else None,
        "status": run.status,
        "diverged_at_s": None if div is None else div.t,
        "diverged_cause": None if div is None else div.cause,
        "error": run.error,
        "duration_s": sc.duration,
        "settle_time_s": sc.settle_time,
        "rms_error_m": _stat(_rms, err),
        "max_error_m": _stat(_max, err),
        "rms_error_settled_m": _stat(_rms, err[settled]),
        "max_error_settled_m": _stat(_max, err[settled]),
        "final_error_m": _stat(lambda a: a[-1], err),
        "phi_max_deg": phi_deg,
        "f_min_N": cfg.f_min,
        "f_max_N": cfg.f_max,
        "max_tilt_cmd_deg": _stat(_max, tilt_cmd),
        "max_tilt_act_deg": _stat(_max, tilt_act),
        "min_f_cmd_N": _stat(_min, f_cmd),
        "max_f_cmd_N": _stat(_max, f_cmd),
        "min_f_act_N": _stat(_min, f_act),
        "max_f_act_N": _stat(_max, f_act),
        "violations_cmd": _violations(tilt_cmd, f_cmd, phi_deg, cfg.f_min, cfg.f_max),
        "violations_act": _violations(tilt_act, f_act, phi_deg, cfg.f_min, cfg.f_max),
        "solver_failures": int((~run.qp_ok).sum()),
        "qp_median_us": _stat(lambda a: np.median(a) * 1e6, run.qp_time),
        "controller_median_us": _stat(lambda a: np.median(a) * 1e6, _ctrl_time(run)),
        "controller_p99_us": _stat(lambda a: np.percentile(a, 99) * 1e6, _ctrl_time(run)),
        "qp_p99_us": _stat(lambda a: np.percentile(a, 99) * 1e6, run.qp_time),
        "qp_iter_max": int(run.qp_iter.max(initial=0)),
        "mixer_saturated_s": float(run.saturated.sum() * run.dt),
        "wall_s": run.wall_s,
        "real_time_factor": sc.duration / run.wall_s if run.wall_s > 0 else None,
        "steps": step_metrics(run),
    }
    out |= worst_step(out["steps"])
    out |= condition_metrics(run)
    out |= attitude_metrics(run)
    if run.sky is not None:  # the shared sky: collision, clearance, separation, goals
        from quadmpc.sim.sky.metrics import sky_metrics

        out |= sky_metrics(run.sky)
    return out


def attitude_error_deg(run: RunResult) -> np.ndarray | None:
    """The inner loop's attitude tracking error at every physics step [deg]: the angle of
    q_r^* q, q the real attitude (``RunResult.quat``) and q_r the set-point in force (the last
    command's, ``RunResult.q_ref_ctrl``, held from its step ``t_ctrl / dt`` on); None in ideal
    mode (no attitude loop) or for a run without the set-points."""
    q_ref, t_ctrl = run.q_ref_ctrl, run.t_ctrl
    if run.settings.mode != "full" or q_ref is None or t_ctrl is None or not len(q_ref):
        return None
    n = run.quat.shape[0]
    at = np.rint(np.asarray(t_ctrl) / run.dt).astype(np.int64)[: len(q_ref)]
    j = np.searchsorted(at, np.arange(n), side="right") - 1
    if n and j.min() < 0:  # no command yet (never: the first is at step 0)
        return None
    r, q = q_ref[j], run.quat
    # q_e = q_r^* (x) q (Hamilton product): w = r_w q_w + r_v . q_v,
    # v = r_w q_v - q_w r_v - r_v x q_v; its angle 2 atan2(|v|, |w|), the short way round
    # (atan2 keeps small angles exact, where acos of a number near 1 loses half the digits)
    w = np.einsum("ij,ij->i", r, q)
    v = r[:, :1] * q[:, 1:] - q[:, :1] * r[:, 1:] - np.cross(r[:, 1:], q[:, 1:])
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w)))


def attitude_metrics(run: RunResult) -> dict[str, float | None]:
    """``attitude_error_rms_deg``, ``attitude_error_max_deg``: the inner loop's attitude
    tracking error (:func:`attitude_error_deg`) over the settled part of the run (t >=
    ``settle_time``), RMS and largest; None in ideal mode."""
    err = attitude_error_deg(run)
    if err is None:
        return {"attitude_error_rms_deg": None, "attitude_error_max_deg": None}
    settled = err[run.t_phys[: err.size] >= run.scenario.settle_time]
    return {
        "attitude_error_rms_deg": _stat(_rms, settled),
        "attitude_error_max_deg": _stat(_max, settled),
    }


def worst_step(steps: list[dict[str, Any]]) -> dict[str, float | None]:
    """The largest rise time, overshoot and settling time over a run's ``steps`` (one number
    each, for a study to tabulate): ``step_rise_time_max_s``, ``step_overshoot_max_pct``,
    ``step_settling_time_max_s``.

    None for a continuous command (no steps), and when one step leaves the value undefined
    (it never reaches 90 %, or has not settled when its window ends): then there is no finite
    worst, and a number from the other steps would hide it.
    """
    out: dict[str, float | None] = {}
    for key, name in (
        ("rise_time_s", "step_rise_time_max_s"),
        ("overshoot_pct", "step_overshoot_max_pct"),
        ("settling_time_s", "step_settling_time_max_s"),
    ):
        vals = [s[key] for s in steps]
        out[name] = None if not vals or any(v is None for v in vals) else float(max(vals))
    return out
