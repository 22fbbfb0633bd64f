"""Assertions about runs and studies that explain themselves when they fail.

Each helper raises :class:`AssertionError` with one block: what was asked, what was measured,
where and when it was worst, and (under the quadmpc pytest plugin) where the run's files and a
recording were written, e.g.::

    pulse-N20-M3-ideal: assert_tracks(rms_below=0.01, after=20.0) failed
      rms error after 20.0 s is 4.70 cm, allowed 1.00 cm; worst 9.80 cm at t = 12.30 s on x
      run files: <basetemp>/quadmpc/test_pulse/pulse-N20-M3-ideal (each with recording.rrd)

They work in any test runner (they only raise); pytest hides their own frames from the
traceback. Errors are measured from the 1 kHz signals (the body position against the
scenario's command at the same instants), as ``metrics.json`` is.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.sim.studies.summary import FINISHED
from quadmpc.validate import is_real

if TYPE_CHECKING:
    from quadmpc._api import Result, StudyResult

__all__ = [
    "assert_no_solver_failures",
    "assert_percentile",
    "assert_settles",
    "assert_tracks",
    "assert_within_limits",
]

reporter: Callable[[Sequence[Result]], str | None] | None = None
"""Set by the pytest plugin while a test runs: writes the runs' files (and a recording) for a
failing assertion and returns the line that says where. None outside the plugin."""


def _positive(name: str, value: Any) -> float:
    if not is_real(value) or not math.isfinite(value):  # type: ignore[arg-type]
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    if value <= 0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    return float(value)


def _fail(head: str, lines: list[str], results: Sequence[Result] = ()) -> NoReturn:
    __tracebackhide__ = True
    where = reporter(results) if reporter is not None and results else None
    body = [head, *(f"  {line}" for line in lines)]
    if where:
        body.append(f"  {where}")
    raise AssertionError("\n".join(body))


def _cm(v: float) -> str:
    return f"{v * 100:.2f} cm"


def _ended(result: Result) -> str | None:
    """Why the run did not go to its end (diverged, controller failed), or None."""
    m = result.metrics
    if result.status == "diverged":
        return f"the run diverged at t = {m['diverged_at_s']:.3f} s ({m['diverged_cause']})"
    if result.status == "error":
        return f"the controller failed: {m['error']}"
    return None


def _args(**kw: Any) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in kw.items() if v is not None)


def assert_tracks(
    result: Result,
    rms_below: float,
    after: float | None = None,
    max_below: float | None = None,
) -> None:
    """The run tracks its command: RMS position error over ``t >= after`` below ``rms_below``.

    Parameters
    ----------
    result : Result
        A finished run (``quadmpc.run`` or the ``quadmpc_run`` fixture).
    rms_below : float
        Allowed RMS of the position error norm |p - r_d| [m], over the 1 kHz samples.
    after : float or None
        Start of the window [s]; None: the scenario's settle time (``metrics.json``'s
        ``rms_error_settled_m`` is the same number then).
    max_below : float or None
        Also bound the largest error norm in the window [m].

    Raises
    ------
    AssertionError
        The run diverged or failed, has no samples after ``after``, or an error is too large;
        the message gives the measured and allowed values and where the error was worst.
    """
    __tracebackhide__ = True
    rms_below = _positive("rms_below", rms_below)
    if max_below is not None:
        max_below = _positive("max_below", max_below)
    raw = result.raw
    sc = raw.scenario
    start = sc.settle_time if after is None else float(after)
    asked = _args(rms_below=rms_below, after=start, max_below=max_below)
    head = f"{result.name}: assert_tracks({asked}) failed"
    ended = _ended(result)
    if ended:
        _fail(head, [ended], [result])
    t = raw.t_phys
    err = raw.pos - sc.reference(t)
    norm = np.linalg.norm(err, axis=1)
    win = t >= start
    if not win.any():
        _fail(head, [f"no samples after {start:g} s (the run ends at {sc.duration:g} s)"], [result])
    tw, ew, nw = t[win], err[win], norm[win]
    rms = float(np.sqrt(np.mean(nw**2)))
    k = int(np.argmax(nw))
    axis = "xyz"[int(np.argmax(np.abs(ew[k])))]
    worst = f"worst {_cm(float(nw[k]))} at t = {tw[k]:.2f} s on {axis}"
    lines = []
    if not rms <= rms_below:
        lines.append(
            f"rms error after {start:.1f} s is {_cm(rms)}, allowed {_cm(rms_below)}; {worst}"
        )
    if max_below is not None and not nw[k] <= max_below:
        lines.append(
            f"max error after {start:.1f} s is {_cm(float(nw[k]))} at t = {tw[k]:.2f} s on "
            f"{axis}, allowed {_cm(max_below)} (rms {_cm(rms)})"
        )
    if lines:
        _fail(head, lines, [result])


def assert_within_limits(
    result: Result,
    real: bool = True,
    tilt_tol_deg: float = 1e-6,
    thrust_tol_N: float = 1e-6,
) -> None:
    """Every thrust command, and with ``real`` the real thrust, stays inside the true limits
    of Problem 1: tilt <= phi_max and f_min <= |f| <= f_max (the MPC's own, not its pyramid).

    Parameters
    ----------
    result : Result
        A finished run.
    real : bool
        Also check the thrust the vehicle really produced (1 kHz; the rotor sum along the body
        z in full mode, the applied force in ideal mode).
    tilt_tol_deg, thrust_tol_N : float
        Allowance before a sample counts [deg], [N] (default: round-off, as in metrics.json).

    Raises
    ------
    AssertionError
        Naming, per signal and limit, the worst value, when it happened, the limit and how
        many samples were outside.
    """
    __tracebackhide__ = True
    for name, v in (("tilt_tol_deg", tilt_tol_deg), ("thrust_tol_N", thrust_tol_N)):
        if not is_real(v) or not 0 <= v < math.inf:  # type: ignore[operator]
            raise ConfigError(f"{name} must be a finite number >= 0, got {v!r}")
    raw = result.raw
    cfg = raw.mpc_config
    phi = math.degrees(cfg.phi_max)
    signals = []
    if raw.f_cmd_ctrl is not None and len(raw.f_cmd_ctrl) != len(raw.t):
        n = len(raw.f_cmd_ctrl)
        period = raw.t_phys.size * raw.dt / n if n else 0.0
        signals.append(("commanded", raw.f_cmd_ctrl, np.arange(n) * period))
    else:
        cmd = raw.f_cmd if raw.f_cmd_ctrl is None else raw.f_cmd_ctrl
        signals.append(("commanded", cmd, raw.t))
    if real:
        signals.append(("real", raw.f_act, raw.t_phys))
    lines = []
    for label, f, t in signals:
        if len(f) == 0:
            continue
        mag = np.linalg.norm(f, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            tilt = np.degrees(np.arccos(np.clip(f[:, 2] / mag, -1.0, 1.0)))
        tilt = np.where(mag > 0, tilt, 0.0)
        for what, excess, value, limit, unit in (
            ("tilt", tilt - phi - tilt_tol_deg, tilt, phi, "deg"),
            ("thrust", mag - cfg.f_max - thrust_tol_N, mag, cfg.f_max, "N"),
            ("thrust", cfg.f_min - mag - thrust_tol_N, mag, cfg.f_min, "N"),
        ):
            bad = excess > 0
            if bad.any():
                k = int(np.argmax(excess))
                word = "fell to" if limit == cfg.f_min and what == "thrust" else "reached"
                bound = "min" if word == "fell to" else "max"
                lines.append(
                    f"{label} {what} {word} {value[k]:.3f} {unit} at t = {t[k]:.3f} s, "
                    f"{bound} {limit:.3f} {unit}; {int(bad.sum())} of {len(f)} samples outside"
                )
    if lines:
        head = f"{result.name}: assert_within_limits({_args(real=real)}) failed"
        _fail(head, lines, [result])


def assert_settles(result: Result, within: float, band: float = 0.02) -> None:
    """Every step of the command settles: the position stays within ``band`` (a fraction of
    the step) of its new value from at most ``within`` seconds after the step on.

    Each step (a ``steps`` command, the pulse's edges) is judged in its own window, up to the
    next step or the end of the run, per axis that steps (as ``metrics.json``'s ``steps``;
    with ``band = 0.02`` its ``settling_time_s`` is the same number to a sample).

    Raises
    ------
    AssertionError
        The command has no steps, the run ended early, or a step settles late or never: the
        message names the step, the time it took, the allowed time and the last moment the
        position was outside the band.
    """
    __tracebackhide__ = True
    within = _positive("within", within)
    band = _positive("band", band)
    if band >= 1:
        raise ConfigError(f"band must be in (0, 1) (a fraction of the step), got {band!r}")
    # imported on use, for import cost: mujoco
    from quadmpc.sim.run.metrics import step_edges

    raw = result.raw
    sc = raw.scenario
    head = f"{result.name}: assert_settles({_args(within=within, band=band)}) failed"
    ended = _ended(result)
    if ended:
        _fail(head, [ended], [result])
    edges = step_edges(sc.reference, sc.duration)
    if not edges:
        _fail(head, ["the command has no steps (assert_settles needs a pulse or steps)"])
    t = raw.t_phys
    lines = []
    for j, (t_e, p0, p1) in enumerate(edges):
        t_end = edges[j + 1][0] if j + 1 < len(edges) else sc.duration
        win = (t >= t_e) & (t < t_end)
        for i, axis in enumerate("xyz"):
            if p0[i] == p1[i]:
                continue
            size = abs(p1[i] - p0[i])
            tw, off = t[win], raw.pos[win, i] - p1[i]
            out = np.flatnonzero(np.abs(off) > band * size)
            step = f"the {axis} step at t = {t_e:.2f} s ({p0[i]:g} -> {p1[i]:g} m)"
            if out.size and out[-1] == tw.size - 1:
                lines.append(
                    f"{step} never settles within {band * 100:g} % ({_cm(band * size)}): "
                    f"still {_cm(abs(off[-1]))} off at t = {tw[-1]:.2f} s, allowed {within:g} s"
                )
                continue
            settle = 0.0 if out.size == 0 else float(tw[out[-1] + 1] - t_e)
            if settle > within:
                k = int(out[-1])
                lines.append(
                    f"{step} settles within {band * 100:g} % after {settle:.3f} s, allowed "
                    f"{within:g} s; last outside at t = {tw[k]:.3f} s, {_cm(abs(off[k]))} off"
                )
    if lines:
        _fail(head, lines, [result])


def assert_no_solver_failures(result: Result) -> None:
    """No MPC step fell back to its previous input because the QP was not solved.

    Raises
    ------
    AssertionError
        How many steps failed, with which statuses, and the first time.
    """
    __tracebackhide__ = True
    raw = result.raw
    bad = ~np.asarray(raw.qp_ok, dtype=bool)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        statuses = sorted({str(s) for s in np.asarray(raw.qp_status)[bad]})
        _fail(
            f"{result.name}: assert_no_solver_failures() failed",
            [
                f"{int(bad.sum())} of {bad.size} MPC steps were not solved "
                f"({', '.join(statuses)}); the first at t = {raw.t[k]:.3f} s"
            ],
            [result],
        )


def assert_percentile(study: StudyResult, metric: str, below: float, q: float = 95.0) -> None:
    """The ``q``-th percentile of a metric over a study's finished runs is below ``below``,
    and every run finished (a run that diverged or failed would otherwise drop out).

    Raises
    ------
    AssertionError
        The percentile measured and allowed, the worst run (index and factors), or the runs
        that did not finish.
    """
    __tracebackhide__ = True
    if not is_real(q) or not 0 <= q <= 100:  # type: ignore[operator]
        raise ConfigError(f"q must be a percentile in [0, 100], got {q!r}")
    if not is_real(below) or math.isnan(below):  # type: ignore[arg-type]
        raise ConfigError(f"below must be a number, got {below!r}")

    head = f"study {study.name}: assert_percentile({metric!r}, below={below!r}, q={q!r}) failed"
    values = study.metric(metric)  # ConfigError for an unknown metric
    rows = study.table.to_pylist()
    unfinished = [r for r in rows if r["status"] not in FINISHED]
    where = [f"study files: {study.folder}"] if study.folder is not None else []
    if unfinished:
        r = unfinished[0]
        _fail(
            head,
            [
                f"{len(unfinished)} of {len(rows)} runs did not finish; run {r['index']}: "
                f"{r['status']} ({r['error']})",
                *where,
            ],
        )
    if not values:
        _fail(head, [f"no run has a value of {metric}", *where])
    p = float(np.percentile(values, q))
    if not p < below:
        col = metric
        done = [r for r in rows if r[col] is not None and r["status"] in FINISHED]
        w = max(done, key=lambda r: r[col])
        text = ", ".join(f"{k} = {w[k]!r}" for k in study.factors)
        _fail(
            head,
            [
                f"{q:g}th percentile of {metric} over {len(values)} runs is {p:.6g}, allowed "
                f"below {below:.6g}; worst {w[col]:.6g} in run {w['index']}"
                + (f" ({text})" if text else ""),
                *where,
            ],
        )
