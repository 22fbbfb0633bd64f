"""Figures of runs: the paper's Figures 6a, 6b, 7, 8 and 9, and a set for any single run.

The figures consume :class:`~quadmpc.sim.run.result.RunResult` objects held in memory; they never
run a simulation. Every figure is drawn on its own :class:`matplotlib.figure.Figure` with the Agg
canvas (no pyplot, no display, no global matplotlib state), at a fixed size and resolution, so
a figure's pixel size is ``FIGSIZE[key] * DPI`` and two renderings of the same runs give the
same PNG bytes.

Time series at the physics rate (1 kHz, 60000 samples for 60 s) are thinned for display only
by a min/max envelope (every extreme is kept, so a peak touching a limit line is drawn where it
is); the metrics are computed elsewhere from the full arrays.

Conventions in every figure: the command r_d is black dashed, limits of Problem 1 are red,
"commanded" is the MPC's thrust vector ``RunResult.f_cmd`` (held for Ts) and "real" is what the
vehicle produced (the rotor sum along the real body z; in ideal mode the applied force,
equal to the commanded one).
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from quadmpc.sim.run import scenarios
from quadmpc.sim.run.metrics import step_edges, step_metrics, tilt_deg
from quadmpc.sim.run.naming import run_name
from quadmpc.sim.run.result import RunResult
from quadmpc.sim.run.scenarios import Pulse, Scenario, Steps
from quadmpc.sim.run.settings import RunSettings

DPI = 130
"""Resolution of every PNG [pixels per inch]."""

FIGSIZE: dict[str, tuple[float, float]] = {
    "fig6a": (12.0, 7.4),
    "fig6b": (12.0, 7.4),
    "fig7": (15.0, 10.0),
    "fig8": (10.0, 8.6),
    "fig9": (13.0, 10.0),
    "position": (10.0, 8.0),
    "constraints": (10.0, 6.6),
    "path3d": (7.6, 7.0),
}
"""Size [in] of each figure (width, height); the PNG is ``round(size * DPI)`` pixels."""

PAPER_FIGURES = ("fig6a", "fig6b", "fig7", "fig8", "fig9")
"""Keys of :func:`paper_figures`' output, in the paper's order; file ``<key>.png``."""

RUN_FIGURES = ("position", "constraints", "path3d")
"""Stems of :func:`run_figures`' output files, in order; file ``<stem>.png``."""

SWEEP_N = (20, 40, 70, 80)
"""Fig. 6a: the prediction horizons of the sweep (M = 10)."""
SWEEP_M = (3, 5, 10)
"""Fig. 6b: the control horizons of the sweep (N = 70)."""

MODE_TITLE = {
    "ideal": "ideal plant (the paper's simulation: thrust vector on the CoM)",
    "full": "full cascade (MRP PD loop, mixer, four rotors)",
}
ENVELOPE_POINTS = 2000
"""Buckets of the display envelope: at most 2 x this many points per physics-rate line."""
PATH3D_POINTS = 3000
"""At most this many points per 3D path (a smooth curve; thinned by stride)."""
MIN_POSITION_SPAN = 0.02
"""Smallest y range [m] of a position panel (a constant axis is not drawn as noise)."""

REF_STYLE: dict[str, Any] = {"color": "black", "ls": "--", "lw": 1.2, "label": "command $r_d$"}
LIMIT_STYLE: dict[str, Any] = {"color": "red", "lw": 1.3}
FACE_STYLE: dict[str, Any] = {"color": "red", "lw": 1.0, "ls": "--"}
CMD_COLOR = "tab:blue"
ACT_COLOR = "tab:orange"
ACT_STYLE: dict[str, Any] = {"lw": 2.8, "alpha": 0.55, "zorder": 2}
"""A real (vehicle) trace: thick and light, drawn beneath the commanded one, so that where the
two coincide both stay visible."""
CMD_STYLE: dict[str, Any] = {"lw": 1.0, "zorder": 3}
"""A commanded trace: thin, on top of the real one."""
PATH_COLORS = ("tab:purple", "tab:green")
ZOOM_S = 8.0
"""Fig. 7: the tilt and thrust panels show t in [0, ZOOM_S] s, where the transient is."""
ERROR_FLOOR_M = 1e-4
"""Lower end [m] of a log-scale error axis (an error that reaches 0 is drawn down to it)."""


# ---------------------------------------------------------------------------------------------
# drawing helpers
# ---------------------------------------------------------------------------------------------


def _new_figure(key: str) -> Figure:
    fig = Figure(figsize=FIGSIZE[key], dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format="png")
    return path


def envelope(t: np.ndarray, y: np.ndarray, buckets: int = ENVELOPE_POINTS) -> tuple[Any, Any]:
    """A min/max envelope of a long series, for display only.

    Parameters
    ----------
    t, y : ndarray, shape (n,)
        Sample times and values.
    buckets : int
        Number of buckets; each keeps its minimum and maximum sample, in time order.

    Returns
    -------
    t_out, y_out : ndarray, shape (m,), m <= 2 * buckets + 1
        A subsequence of the input that contains the global (and every bucket's) extremes and
        the last sample; the input unchanged when it is short.
    """
    n = y.size
    if n <= 2 * buckets:
        return t, y
    w = n // buckets
    m = w * buckets
    blocks = y[:m].reshape(buckets, w)
    base = np.arange(buckets) * w
    lo = base + blocks.argmin(axis=1)
    hi = base + blocks.argmax(axis=1)
    idx = np.unique(np.concatenate([lo, hi, np.arange(m, n), [0]]))
    return t[idx], y[idx]


def _duration(run: RunResult) -> float:
    return float(run.scenario.duration)


def _shade_disturbances(ax: Axes, sc: Scenario, label: bool = True) -> None:
    for i, d in enumerate(sc.disturbances):
        t_end = min(d.t_end, sc.duration)
        if d.t_start >= sc.duration:
            continue
        text = f"disturbance {_force_text(d.force)}" if label and i == 0 else None
        ax.axvspan(d.t_start, t_end, color="0.85", alpha=0.6, lw=0, label=text, zorder=0)


def _force_text(f: Sequence[float]) -> str:
    nz = [i for i, v in enumerate(f) if v != 0.0]
    if len(nz) == 1:
        v = f[nz[0]]
        return f"{abs(v):g} N along {'+' if v > 0 else '-'}{'xyz'[nz[0]]}"
    return "[" + ", ".join(f"{v:g}" for v in f) + "] N"


def events(sc: Scenario) -> list[tuple[float, str]]:
    """Times [s] and short labels of a scenario's discrete events, in time order.

    Steps of a :class:`~quadmpc.sim.run.scenarios.Steps` command (naming the axes that change), the
    edges of a :class:`~quadmpc.sim.run.scenarios.Pulse`, and the start and end of each disturbance,
    inside (0, duration).
    """
    out: list[tuple[float, str]] = []
    ref = sc.reference
    if isinstance(ref, Steps):
        for (_, p0), (t1, p1) in zip(ref.steps, ref.steps[1:], strict=False):
            axes = [a for a, u, v in zip("xyz", p0, p1, strict=True) if u != v]
            if axes:
                out.append((t1, ", ".join(axes) + " step"))
    elif isinstance(ref, Pulse):
        out += [(ref.t_on, f"{ref.axis} pulse on"), (ref.t_off, f"{ref.axis} pulse off")]
    for d in sc.disturbances:
        out.append((d.t_start, _force_text(d.force)))
        if math.isfinite(d.t_end):
            out.append((d.t_end, "disturbance off"))
    return sorted((t, s) for t, s in out if 0.0 < t < sc.duration)


def _mark_events(ax: Axes, sc: Scenario, text: bool = True) -> None:
    evs = events(sc)
    if text and evs:  # head room for the labels above the data
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.12 * (hi - lo))
    for t, label in evs:
        ax.axvline(t, color="0.45", ls=":", lw=1.0, zorder=1)
        if text:
            ax.text(
                t,
                0.98,
                f" {label}",
                transform=ax.get_xaxis_transform(),
                ha="left",
                va="top",
                fontsize=8,
                color="0.3",
            )


def _missing(ax: Axes, what: str) -> None:
    # axis off, not empty ticks: the panel may share its x or y axis with a drawn one
    ax.set_axis_off()
    ax.text(0.5, 0.5, f"not run: {what}", transform=ax.transAxes, ha="center", va="center")


def _thrust_signals(run: RunResult) -> dict[str, np.ndarray]:
    return {
        "tilt_cmd": tilt_deg(run.f_cmd),
        "f_cmd": np.linalg.norm(run.f_cmd, axis=1),
        "tilt_act": tilt_deg(run.f_act),
        "f_act": np.linalg.norm(run.f_act, axis=1),
    }


def _plot_tilt(
    ax: Axes, run: RunResult, sig: dict[str, np.ndarray], t_max: float | None = None
) -> None:
    phi = math.degrees(run.mpc_config.phi_max)
    t, act = _window(run.t_phys, sig["tilt_act"], t_max)
    ax.plot(*envelope(t, act), color=ACT_COLOR, **ACT_STYLE, label="real")
    _step(ax, run, sig["tilt_cmd"], color=CMD_COLOR, **CMD_STYLE, label="commanded", t_max=t_max)
    ax.axhline(phi, **LIMIT_STYLE, label=rf"$\phi_{{max}}$ = {phi:g} deg")
    ax.set_ylim(0.0, max(phi, float(sig["tilt_act"].max()), float(sig["tilt_cmd"].max())) * 1.15)
    ax.set_ylabel(r"tilt $\phi$ [deg]")
    ax.set_xlim(0.0, _duration(run) if t_max is None else t_max)
    ax.grid(alpha=0.3)


def _window(t: np.ndarray, y: np.ndarray, t_max: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The samples with t <= t_max (all of them when t_max is None)."""
    if t_max is None:
        return t, y
    n = int(np.searchsorted(t, t_max, side="right"))
    return t[:n], y[:n]


def _face_deg(run: RunResult) -> float | None:
    """The single-axis tilt [deg] at a side face of the paper's 4-face pyramid (eq. 22-23),
    atan(tan(phi_max) / sqrt(2)); None for another number of facets."""
    cfg = run.mpc_config
    if getattr(cfg, "facets", 4) != 4:
        return None
    return math.degrees(math.atan(math.tan(cfg.phi_max) / math.sqrt(2.0)))


def tilt_components_deg(f: np.ndarray) -> np.ndarray:
    """Signed tilt of thrust vectors along x and y [deg], shape (n, 2) from (n, 3).

    Column 0 is atan2(f_x, f_z) (positive: the thrust leans towards +x, the vehicle pitches
    forward), column 1 atan2(f_y, f_z). The pyramid of eq. 22-23 bounds each by
    atan(tan(phi_max) / sqrt(2)); unlike the magnitude (eq. 2) they pass through zero smoothly
    when the thrust swings from one side to the other.
    """
    return np.degrees(np.arctan2(f[:, :2], f[:, 2:3]))


def _plot_tilt_components(ax: Axes, run: RunResult) -> None:
    cmd = tilt_components_deg(run.f_cmd)
    act = tilt_components_deg(run.f_act)
    colors = ("tab:blue", "tab:green")
    for i, axis in enumerate("xy"):
        ax.plot(
            *envelope(run.t_phys, act[:, i]), color=colors[i], **ACT_STYLE, label=f"{axis} real"
        )
    for i, axis in enumerate("xy"):
        # y dashed: where the two parts coincide (a diagonal step) both stay visible
        ls = "-" if axis == "x" else (0, (4, 3))
        _step(ax, run, cmd[:, i], color=colors[i], **CMD_STYLE, ls=ls, label=f"{axis} commanded")
    face = _face_deg(run)
    if face is not None:
        ax.axhline(face, **FACE_STYLE, label=rf"faces $\pm${face:.1f} deg (eq. 22-23)")
        ax.axhline(-face, **FACE_STYLE)
    hi = max(face or 0.0, float(np.abs(cmd).max()), float(np.abs(act).max())) * 1.15
    ax.set_ylim(-hi, hi)
    ax.axhline(0.0, color="0.5", lw=0.6, zorder=1)
    ax.set_ylabel(r"atan2($f_x$, $f_z$), atan2($f_y$, $f_z$) [deg]", fontsize=9)
    ax.set_xlim(0.0, _duration(run))
    ax.grid(alpha=0.3)


def _plot_thrust(
    ax: Axes,
    run: RunResult,
    sig: dict[str, np.ndarray],
    fz: bool = False,
    t_max: float | None = None,
) -> None:
    cfg = run.mpc_config
    t, act = _window(run.t_phys, sig["f_act"], t_max)
    ax.plot(*envelope(t, act), color=ACT_COLOR, **ACT_STYLE, label="real $|f|$")
    _step(ax, run, sig["f_cmd"], color=CMD_COLOR, **CMD_STYLE, label="commanded $|f|$", t_max=t_max)
    if fz:
        _step(
            ax,
            run,
            run.f_cmd[:, 2],
            color="tab:green",
            lw=0.9,
            ls="--",
            zorder=3,
            label="commanded $f_z$ (eq. 18)",
            t_max=t_max,
        )
    ax.axhline(
        cfg.f_max, **LIMIT_STYLE, label=f"$f_{{min}}$, $f_{{max}}$ = {cfg.f_min:g}, {cfg.f_max:g} N"
    )
    ax.axhline(cfg.f_min, **LIMIT_STYLE)
    # the limits and every sample stay in view (a violation must show)
    lo = min(cfg.f_min, float(sig["f_act"].min()), float(sig["f_cmd"].min()))
    hi = max(cfg.f_max, float(sig["f_act"].max()), float(sig["f_cmd"].max()))
    ax.set_ylim(lo - 0.08 * (hi - lo), hi + 0.12 * (hi - lo))
    ax.set_ylabel("thrust $f$ [N]")
    ax.set_xlim(0.0, _duration(run) if t_max is None else t_max)
    ax.grid(alpha=0.3)


def _plot_axis(ax: Axes, run: RunResult, i: int, label: str, color: str | None = None) -> None:
    ax.plot(*envelope(run.t_phys, run.pos[:, i]), lw=1.2, color=color, label=label)


def _step(
    ax: Axes, run: RunResult, y: np.ndarray, t_max: float | None = None, **style: Any
) -> None:
    """An MPC-rate signal, held for Ts from each sample (the last one up to the duration, or
    up to ``t_max`` [s] when given)."""
    t = np.append(run.t, max(_duration(run), float(run.t[-1])))
    y = np.append(y, y[-1])
    if t_max is not None:
        n = min(t.size, int(np.searchsorted(t, t_max, side="right")) + 1)
        t, y = t[:n], y[:n]
    ax.step(t, y, where="post", **style)


def position_error(run: RunResult) -> np.ndarray:
    """|p - r_d| [m] at the physics rate, shape (n,): the distance to the command r_d(t)."""
    return np.linalg.norm(run.pos - run.scenario.reference(run.t_phys), axis=1)


def _plot_log_error(ax: Axes, t: np.ndarray, e: np.ndarray, **style: Any) -> None:
    """An error on a log axis; samples below ERROR_FLOOR_M are drawn at it (not dropped)."""
    ax.plot(*envelope(t, np.maximum(e, ERROR_FLOOR_M)), **style)


def _plot_ref(ax: Axes, run: RunResult, i: int) -> None:
    _step(ax, run, run.r_d[:, i], **REF_STYLE)


def _min_span(ax: Axes, span: float = MIN_POSITION_SPAN) -> None:
    """Widen a y range narrower than ``span`` about its centre (no axis of round-off noise)."""
    lo, hi = ax.get_ylim()
    if hi - lo < span:
        c = 0.5 * (lo + hi)
        ax.set_ylim(c - 0.5 * span, c + 0.5 * span)


def _path3d(run: RunResult) -> np.ndarray:
    stride = max(1, math.ceil(run.pos.shape[0] / PATH3D_POINTS))
    p = run.pos[::stride]
    return np.vstack([p, run.pos[-1:]])


def _setup3d(ax: Any) -> None:
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def _end_markers(ax: Any, items: list[tuple[RunResult, str]]) -> None:
    """Mark where the command and each run are at the end: the lag along the path shows."""
    run0 = items[0][0]
    t_end = _duration(run0)
    r = run0.scenario.reference(np.array([t_end]))[0]
    ax.scatter([r[0]], [r[1]], [r[2]], color="k", marker="x", s=40, label=f"at t = {t_end:g} s")
    for run, color in items:
        p = run.pos[-1]
        ax.scatter([p[0]], [p[1]], [p[2]], color=color, marker="o", s=22)


def _ref3d(ax: Any, run: RunResult) -> None:
    ref = run.scenario.reference
    if isinstance(ref, Steps | Pulse):  # piecewise constant: the commanded points, not a path
        r = np.unique(run.r_d, axis=0)
        style = {k: v for k, v in REF_STYLE.items() if k not in ("ls", "lw")}
        ax.scatter(r[:, 0], r[:, 1], r[:, 2], marker="D", s=30, **style)
        return
    t = np.linspace(0.0, _duration(run), 1200)
    r = ref(t)
    ax.plot(r[:, 0], r[:, 1], r[:, 2], **REF_STYLE)


# ---------------------------------------------------------------------------------------------
# the paper's figures
# ---------------------------------------------------------------------------------------------


def _pulse_name(N: int, M: int, mode: str) -> str:

    return run_name(scenarios.pulse(N=N, M=M), RunSettings(mode=mode))


def _step_label(run: RunResult, lab: str) -> str:
    """``lab`` with the first step's rise time, overshoot and settling time (metrics.py)."""
    steps = step_metrics(run)
    if not steps:
        return lab
    st = steps[0]

    def sec(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f} s"

    return (
        f"{lab}: rise {sec(st['rise_time_s'])}, overshoot {st['overshoot_pct']:.1f} %, "
        f"settling {sec(st['settling_time_s'])}"
    )


def _fig6(runs: Mapping[str, RunResult], key: str) -> Figure | None:
    if key == "fig6a":
        cases = [(f"N = {n}", n, 10) for n in SWEEP_N]
        title = "Fig. 6a: effect of the prediction horizon N on the pulse response (M = 10)"
    else:
        cases = [(f"M = {m}", 70, m) for m in SWEEP_M]
        title = "Fig. 6b: effect of the control horizon M on the pulse response (N = 70)"
    names = {mode: [(lab, _pulse_name(N, M, mode)) for lab, N, M in cases] for mode in MODE_TITLE}
    if not any(n in runs for group in names.values() for _, n in group):
        return None
    fig = _new_figure(key)
    # one y range for both position panels, set by hand: sharey would hide the right panel's
    # tick labels, which are the only ones when the left panel is "not run"
    axes = fig.subplots(2, 2, height_ratios=(1.25, 1.0), sharex="col")
    drawn = []
    for c, mode in enumerate(MODE_TITLE):
        ax, ax_e = axes[0, c], axes[1, c]
        present = [(lab, runs[n]) for lab, n in names[mode] if n in runs]
        ax.set_title(MODE_TITLE[mode], fontsize=10)
        if not present:
            _missing(ax, f"pulse sweep, {mode} mode")
            _missing(ax_e, f"pulse sweep, {mode} mode")
            continue
        first = present[0][1]
        _plot_ref(ax, first, 0)
        t_end = _duration(first)
        for j, (lab, run) in enumerate(present):
            _plot_axis(ax, run, 0, lab, color=f"C{j}")
            e = np.abs(run.pos[:, 0] - run.scenario.reference(run.t_phys)[:, 0])
            _plot_log_error(ax_e, run.t_phys, e, lw=1.2, color=f"C{j}", label=_step_label(run, lab))
        for t_e, p0, p1 in step_edges(first.scenario.reference, t_end):
            band = 0.02 * abs(p1[0] - p0[0])
            if band > 0:
                ax_e.hlines(band, t_e, t_end, color="0.35", ls=":", lw=1.0)
        ax_e.text(
            0.995,
            0.02 * 1.15,
            "2 % band",
            transform=ax_e.get_yaxis_transform(),
            ha="right",
            va="bottom",
            fontsize=8,
            color="0.3",
        )
        ax.set_xlim(0.0, t_end)
        ax.set_ylabel("x [m]")
        ax.grid(alpha=0.3)
        # the empty middle of the pulse (after the rise, before the fall)
        ax.legend(loc="center", bbox_to_anchor=(0.37, 0.45), fontsize=9)
        ax_e.set_yscale("log")
        # head room above the largest error (1 m, the step) for the legend: it covers no data
        ax_e.set_ylim(ERROR_FLOOR_M, 10.0 ** (0.6 + 0.5 * (len(present) + 1)))
        ax_e.set_ylabel(r"$|x - r_{d,x}|$ [m] (log)")
        ax_e.set_xlabel("t [s]")
        ax_e.set_yticks([10.0**k for k in range(round(math.log10(ERROR_FLOOR_M)), 1)])
        ax_e.minorticks_off()  # no ticks or grid in the legend's head room
        ax_e.grid(alpha=0.3)
        ax_e.legend(
            loc="upper right", fontsize=7.5, title="first step (metrics.json)", title_fontsize=7.5
        )
        drawn.append(ax)
    lims = [ax.get_ylim() for ax in drawn]
    for ax in drawn:
        ax.set_ylim(min(lo for lo, _ in lims), max(hi for _, hi in lims))
    fig.suptitle(title)
    return fig


def _range_text(what: str, y: np.ndarray, unit: str) -> str:
    return f"{what} {float(y.min()):.2f} to {float(y.max()):.2f} {unit}"


def _fig7(runs: Mapping[str, RunResult]) -> Figure | None:
    cols = [("paper mode ($[r_d]_N$, eq. 36)", "spiral-full"), ("preview", "spiral-full-preview")]
    if not any(n in runs for _, n in cols):
        return None
    fig = _new_figure("fig7")
    gs = fig.add_gridspec(3, 3, width_ratios=(1.25, 1.0, 1.0), height_ratios=(1.0, 1.0, 1.0))
    ax3 = fig.add_subplot(gs[:2, 0], projection="3d")
    first = next(runs[n] for _, n in cols if n in runs)
    _ref3d(ax3, first)
    for j, (lab, n) in enumerate(cols):
        if n in runs:
            p = _path3d(runs[n])
            ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=PATH_COLORS[j], lw=1.2, label=f"{n}: {lab}")
    r0 = first.scenario.r0
    ax3.scatter([r0[0]], [r0[1]], [r0[2]], color="k", s=18, label="start")
    _end_markers(ax3, [(runs[n], PATH_COLORS[j]) for j, (_, n) in enumerate(cols) if n in runs])
    _setup3d(ax3)
    ax3.legend(loc="upper left", fontsize=8)
    ax3.set_title("trajectory, full mode", fontsize=10)

    # the tracking error, both runs on one log axis: the lag of paper mode against preview
    ax_e = fig.add_subplot(gs[2, 0])
    settle = first.scenario.settle_time
    for j, (lab, n) in enumerate(cols):
        if n not in runs:
            continue
        run = runs[n]
        e = position_error(run)
        after = run.t_phys >= settle
        rms = float(np.sqrt(np.mean(e[after] ** 2)))
        _plot_log_error(
            ax_e,
            run.t_phys,
            e,
            color=PATH_COLORS[j],
            lw=1.3,
            label=rf"{lab}: rms {rms * 100:.2f} cm for t $\geq$ {settle:g} s",
        )
        ax_e.hlines(rms, settle, _duration(run), color=PATH_COLORS[j], ls=":", lw=1.2)
    if settle > 0:
        ax_e.axvline(settle, color="0.45", ls=":", lw=1.0)
    ax_e.set_yscale("log")
    ax_e.set_ylim(1e-3, 5.0)
    ax_e.set_xlim(0.0, _duration(first))
    ax_e.set_xlabel("t [s]")
    ax_e.set_ylabel(r"$|p - r_d|$ [m] (log)")
    ax_e.grid(alpha=0.3, which="both")
    ax_e.legend(loc="upper right", fontsize=7.5)
    ax_e.set_title("position error", fontsize=10)

    for c, (lab, n) in enumerate(cols, start=1):
        ax_t = fig.add_subplot(gs[0, c])
        ax_f = fig.add_subplot(gs[1, c], sharex=ax_t)
        ax_z = fig.add_subplot(gs[2, c])
        ax_t.set_title(f"{n}: {lab}", fontsize=10)
        if n not in runs:
            for ax in (ax_t, ax_f, ax_z):
                _missing(ax, n)
            continue
        run = runs[n]
        sig = _thrust_signals(run)
        zoom = min(ZOOM_S, _duration(run))
        _plot_tilt(ax_t, run, sig, t_max=zoom)
        _plot_thrust(ax_f, run, sig, t_max=zoom)
        ax_f.set_xlabel(f"t [s] (the first {zoom:g} s)")
        ax_t.legend(loc="upper right", fontsize=8)
        ax_f.legend(loc="upper right", fontsize=8)
        later = run.t_phys > zoom
        if later.any():  # what the zoom leaves out, in numbers
            # placed where the zoomed signals have settled (mid-height, right)
            for ax, key, unit, what, y in (
                (ax_t, "tilt_act", "deg", "real tilt", 0.45),
                (ax_f, "f_act", "N", "real |f|", 0.3),
            ):
                ax.text(
                    0.98,
                    y,
                    f"after {zoom:g} s: {_range_text(what, sig[key][later], unit)}",
                    transform=ax.transAxes,
                    ha="right",
                    va="bottom",
                    fontsize=8,
                    color="0.25",
                    bbox={"facecolor": "white", "edgecolor": "0.8", "alpha": 0.9},
                )
        # the whole run: the distance to the command, per axis
        err = run.pos - run.scenario.reference(run.t_phys)
        for i, color in enumerate(("tab:blue", "tab:green", "tab:red")):
            ax_z.plot(
                *envelope(run.t_phys, err[:, i] * 100), color=color, lw=1.0, label=f"{'xyz'[i]}"
            )
        ax_z.set_xlim(0.0, _duration(run))
        ax_z.set_ylabel(r"$p - r_d$ [cm]")
        ax_z.set_xlabel("t [s]")
        ax_z.grid(alpha=0.3)
        ax_z.legend(loc="lower right", fontsize=8, ncols=3)
        tail = run.t_phys >= settle
        lo, hi = float(err[tail].min() * 100), float(err[tail].max() * 100)
        pad = 0.15 * max(hi - lo, 0.05)
        ax_z.set_ylim(lo - 2 * pad, hi + pad)
        ax_z.set_title(f"error per axis (y axis fitted to t $\\geq$ {settle:g} s)", fontsize=9)
    fig.suptitle("Fig. 7: spiral (helix) tracking; tilt and thrust against their limits")
    return fig


def _bump_peaks(run: RunResult, windows: Sequence[tuple[float, float]], z0: float) -> list[float]:
    """The largest z - z0 [m] inside each window (t0 <= t < t1)."""
    out = []
    for t0, t1 in windows:
        w = (run.t_phys >= t0) & (run.t_phys < t1)
        out.append(float((run.pos[w, 2] - z0).max()) if w.any() else math.nan)
    return out


def _fig8(runs: Mapping[str, RunResult]) -> Figure | None:
    names = [n for n in ("abrupt-ideal", "abrupt-full") if n in runs]
    if not names:
        return None
    fig = _new_figure("fig8")
    axes = fig.subplots(3, 1, sharex=True)
    first = runs[names[0]]
    colors = {n: CMD_COLOR if runs[n].settings.mode == "ideal" else ACT_COLOR for n in names}
    for i, ax in enumerate(axes):
        _shade_disturbances(ax, first.scenario)
        _plot_ref(ax, first, i)
        for n in names:
            _plot_axis(ax, runs[n], i, f"{runs[n].settings.mode} mode", color=colors[n])
        ax.set_ylabel(f"{'xyz'[i]} [m]")
        ax.grid(alpha=0.3)
        _min_span(ax)
        _mark_events(ax, first.scenario, text=i == 0)
    axes[0].legend(loc="center left", fontsize=9)
    axes[-1].set_xlabel("t [s]")
    axes[-1].set_xlim(0.0, _duration(first))
    _altitude_inset(axes[2], runs, names, colors)
    fig.suptitle("Fig. 8: abrupt commands per axis (grey: the external force on the CoM)")
    return fig


def _altitude_inset(ax: Axes, runs: Mapping[str, RunResult], names: list[str], colors) -> None:
    """Zoom on the altitude while its command is constant and the horizontal steps and the
    disturbance hit: the bumps (v1 in the paper) are a few cm on a 3 m axis."""
    sc = runs[names[0]].scenario
    edges = step_edges(sc.reference, sc.duration)
    z_edges = [t for t, p0, p1 in edges if p0[2] != p1[2]]
    t_hold = z_edges[0] if z_edges else sc.duration  # the altitude command holds until here
    z0 = float(sc.reference(np.array([0.0]))[0, 2])
    hits = sorted(
        {t for t, p0, p1 in edges if t < t_hold}
        | {d.t_start for d in sc.disturbances if d.t_start < t_hold}
    )
    if not hits:
        return
    t_lo, t_hi = max(0.0, hits[0] - 2.0), t_hold
    z_max = max(
        float(runs[n].pos[(runs[n].t_phys >= t_lo) & (runs[n].t_phys < t_hi), 2].max())
        for n in names
    )
    z_min = min(
        float(runs[n].pos[(runs[n].t_phys >= t_lo) & (runs[n].t_phys < t_hi), 2].min())
        for n in names
    )
    span = max(z_max - z0, z0 - z_min, 0.01)
    ins = ax.inset_axes((0.05, 0.12, 0.56, 0.62))
    _shade_disturbances(ins, sc, label=False)
    for n in names:
        run = runs[n]
        w = (run.t_phys >= t_lo) & (run.t_phys < t_hi)
        ins.plot(*envelope(run.t_phys[w], (run.pos[w, 2] - z0) * 100), color=colors[n], lw=1.2)
    ins.axhline(0.0, **{k: v for k, v in REF_STYLE.items() if k != "label"})
    for t in hits:
        ins.axvline(t, color="0.45", ls=":", lw=1.0)
    windows = [(t, nxt) for t, nxt in zip(hits, [*hits[1:], t_hold], strict=True)]
    peaks = {n: _bump_peaks(runs[n], windows, z0) for n in names}
    for k, (t, _) in enumerate(windows):
        top = max(peaks[n][k] for n in names)
        text = "\n".join(f"{runs[n].settings.mode} +{peaks[n][k] * 100:.1f} cm" for n in names)
        ins.annotate(text, (t + 0.4, top * 100), fontsize=7.5, va="bottom")
    ins.set_xlim(t_lo, t_hi)
    lo, hi = -0.25 * span, 1.75 * span
    ins.set_ylim(lo * 100, hi * 100)
    ins.set_ylabel(f"z - {z0:g} m [cm]", fontsize=8)
    ins.tick_params(labelsize=8)
    ins.grid(alpha=0.3)
    ins.set_title("zoom: the altitude while its command holds (peaks per event)", fontsize=8)
    # the zoomed box on the main axis, in its own units [m]
    ax.indicate_inset((t_lo, z0 + lo, t_hi - t_lo, hi - lo), inset_ax=ins, edgecolor="0.4")


def _fig9(runs: Mapping[str, RunResult]) -> Figure | None:
    names = ("abrupt-ideal", "abrupt-full")
    if not any(n in runs for n in names):
        return None
    fig = _new_figure("fig9")
    axes = fig.subplots(3, 2, sharex=True, height_ratios=(1.0, 1.0, 1.0))
    for c, n in enumerate(names):
        ax_t, ax_c, ax_f = axes[0, c], axes[1, c], axes[2, c]
        mode = n.split("-")[-1]
        ax_t.set_title(f"{n}: {MODE_TITLE[mode]}", fontsize=10)
        if n not in runs:
            for ax in (ax_t, ax_c, ax_f):
                _missing(ax, n)
            continue
        run = runs[n]
        sig = _thrust_signals(run)
        _plot_tilt(ax_t, run, sig)
        _plot_tilt_components(ax_c, run)
        _plot_thrust(ax_f, run, sig, fz=True)
        _mark_events(ax_t, run.scenario)
        _mark_events(ax_c, run.scenario, text=False)
        _mark_events(ax_f, run.scenario, text=False)
        ax_f.set_xlabel("t [s]")
        ax_t.legend(loc="center left", fontsize=8)
        # below the zero line, above the lower face: the quiet end of the run
        ax_c.legend(loc="lower right", bbox_to_anchor=(1.0, 0.1), fontsize=7.5)
        ax_f.legend(loc="center left", fontsize=8)
    fig.suptitle(
        "Fig. 9: tilt and thrust in the abrupt run (events dotted); middle: the tilt's signed "
        "x and y parts"
    )
    return fig


_PAPER: dict[str, Callable[[Mapping[str, RunResult]], Figure | None]] = {
    "fig6a": lambda runs: _fig6(runs, "fig6a"),
    "fig6b": lambda runs: _fig6(runs, "fig6b"),
    "fig7": _fig7,
    "fig8": _fig8,
    "fig9": _fig9,
}


def paper_figure(key: str, runs: Mapping[str, RunResult]) -> Figure | None:
    """One paper figure as a :class:`~matplotlib.figure.Figure` (not saved), for inspection.

    Parameters
    ----------
    key : {"fig6a", "fig6b", "fig7", "fig8", "fig9"}
    runs : Mapping[str, RunResult]
        As for :func:`paper_figures`.

    Returns
    -------
    Figure or None
        None when none of the figure's runs (:func:`paper_runs`) is given.
    """
    if key not in _PAPER:
        raise KeyError(f"unknown paper figure {key!r}; choose one of {', '.join(PAPER_FIGURES)}")
    return _PAPER[key](runs)


def paper_runs(key: str) -> tuple[str, ...]:
    """The run names (``RunResult.name``) that the paper figure ``key`` draws.

    Parameters
    ----------
    key : {"fig6a", "fig6b", "fig7", "fig8", "fig9"}

    Returns
    -------
    tuple of str
        Every run the figure can show; it is drawn when at least one of them is given.
    """
    if key == "fig6a":
        return tuple(_pulse_name(n, 10, m) for m in MODE_TITLE for n in SWEEP_N)
    if key == "fig6b":
        return tuple(_pulse_name(70, k, m) for m in MODE_TITLE for k in SWEEP_M)
    if key == "fig7":
        return ("spiral-full", "spiral-full-preview")
    if key in ("fig8", "fig9"):
        return ("abrupt-ideal", "abrupt-full")
    raise KeyError(f"unknown paper figure {key!r}; choose one of {', '.join(PAPER_FIGURES)}")


def save_paper_figure(key: str, runs: Mapping[str, RunResult], out_dir: Path) -> Path | None:
    """Write one paper figure to ``out_dir/<key>.png`` through a temporary file and a rename.

    Other files in ``out_dir`` are left alone (``quadmpc run sweep-N --plot`` adds Fig. 6a
    beside the figures of an earlier ``quadmpc reproduce``); a failure leaves no half PNG.

    Returns
    -------
    Path or None
        The PNG, or None (nothing written) when none of the figure's runs is given.
    """
    fig = paper_figure(key, runs)
    if fig is None:
        return None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{key}.png"
    fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=f".{key}-", suffix=".png")
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, dpi=DPI, format="png")
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def paper_figures(runs: Mapping[str, RunResult], out_dir: Path) -> dict[str, Path]:
    """Write the paper's Figures 6a, 6b, 7, 8 and 9 as PNGs from runs held in memory.

    Parameters
    ----------
    runs : Mapping[str, RunResult]
        Runs keyed by :attr:`RunResult.name` ("pulse-full", "pulse-N20-M10-ideal",
        "spiral-full-preview", "abrupt-ideal", ...), as ``quadmpc reproduce`` makes them. Other
        runs are ignored.
    out_dir : Path
        Folder for ``<key>.png`` (created if needed).

    Returns
    -------
    dict[str, Path]
        Key ("fig6a", ...) -> path of each PNG written, in the paper's order. A figure none of
        whose runs (:func:`paper_runs`) is given is skipped; a panel whose runs are all missing
        says "not run"; a missing curve is left out of its panel.

    Notes
    -----
    - fig6a / fig6b: x(t) of the pulse for N = 20, 40, 70, 80 (M = 10) / M = 3, 5, 10 (N = 70),
      with the command, and beneath it |x - r_d,x| on a log axis with the 2 % band, each curve
      labelled with the first step's rise time, overshoot and settling time; ideal mode left,
      full mode right.
    - fig7: the full-mode spiral in 3D with the command (paper mode and preview); the position
      error |p - r_d| of both on one log axis, with the rms after the settle time; for each,
      the tilt and thrust magnitude, commanded (thin) over real (thick), limits in red, zoomed
      on the first :data:`ZOOM_S` s (the range after that is printed in the panel), and the
      error per axis over the whole run.
    - fig8: the abrupt run, x, y, z against time with the commands, ideal and full mode, the
      disturbance window shaded, and an inset on z (in cm) while its command holds, with the
      peak of each bump.
    - fig9: tilt and thrust of the abrupt run, commanded and real (and commanded f_z, which
      eq. 18 bounds by f_min), limits in red, the events at 10, 20, 30 and 40 s dotted, and
      between them the signed tilt parts atan2(f_x, f_z), atan2(f_y, f_z) with the pyramid's
      faces (eq. 22-23); ideal mode left, full mode right.
    """
    out_dir = Path(out_dir)
    written: dict[str, Path] = {}
    for key in PAPER_FIGURES:
        fig = paper_figure(key, runs)
        if fig is not None:
            written[key] = _save(fig, out_dir / f"{key}.png")
    return written


# ---------------------------------------------------------------------------------------------
# any single run
# ---------------------------------------------------------------------------------------------


def _title(run: RunResult, what: str) -> str:
    sc = run.scenario
    return f"{run.name}: {what}" + (f"\n{sc.description}" if sc.description else "")


def run_figures(run: RunResult, out_dir: Path) -> list[Path]:
    """Write the figures of one run (any scenario, user scenarios included) as PNGs.

    Parameters
    ----------
    run : RunResult
        The run, held in memory.
    out_dir : Path
        Folder for the PNGs (created if needed), typically the run's own folder.

    Returns
    -------
    list of Path
        ``position.png`` (x, y, z against time with the command, disturbances shaded, events
        dotted), ``constraints.png`` (tilt and thrust magnitude, commanded and real, with
        phi_max and f_min, f_max in red) and ``path3d.png`` (the 3D path with the command),
        in the order of :data:`RUN_FIGURES`.
    """
    out_dir = Path(out_dir)
    sc = run.scenario
    paths: list[Path] = []

    fig = _new_figure("position")
    axes = fig.subplots(3, 1, sharex=True)
    for i, ax in enumerate(axes):
        _shade_disturbances(ax, sc)
        _plot_ref(ax, run, i)
        _plot_axis(ax, run, i, f"{run.settings.mode} mode", color=ACT_COLOR)
        _min_span(ax)
        _mark_events(ax, sc, text=i == 0)
        ax.set_ylabel(f"{'xyz'[i]} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=9)
    axes[-1].set_xlabel("t [s]")
    axes[-1].set_xlim(0.0, _duration(run))
    fig.suptitle(_title(run, "position against the command"), fontsize=11)
    paths.append(_save(fig, out_dir / "position.png"))

    fig = _new_figure("constraints")
    ax_t, ax_f = fig.subplots(2, 1, sharex=True)
    sig = _thrust_signals(run)
    _plot_tilt(ax_t, run, sig)
    _plot_thrust(ax_f, run, sig, fz=True)
    for ax in (ax_t, ax_f):
        _mark_events(ax, sc, text=ax is ax_t)
        ax.legend(loc="best", fontsize=8)
    ax_f.set_xlabel("t [s]")
    fig.suptitle(_title(run, "tilt and thrust against the limits of Problem 1"), fontsize=11)
    paths.append(_save(fig, out_dir / "constraints.png"))

    fig = _new_figure("path3d")
    ax3 = fig.add_subplot(projection="3d")
    _ref3d(ax3, run)
    p = _path3d(run)
    ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=ACT_COLOR, lw=1.2, label=f"{run.settings.mode} mode")
    ax3.scatter([sc.r0[0]], [sc.r0[1]], [sc.r0[2]], color="k", s=18, label="start")
    _end_markers(ax3, [(run, ACT_COLOR)])
    _setup3d(ax3)
    ax3.legend(loc="upper left", fontsize=9)
    fig.suptitle(_title(run, "path"), fontsize=11)
    paths.append(_save(fig, out_dir / "path3d.png"))
    return paths


# ---------------------------------------------------------------------------------------------
# conditions beyond the paper (README)
# ---------------------------------------------------------------------------------------------


def conditions_figure(nominal: RunResult, loaded: RunResult, path: Path | None = None) -> Figure:
    """The same scenario flown nominally and under conditions beyond the paper (issue 7).

    Two panels against time, both runs on each: the position error |p - r_d| [m] on a log axis
    (1 kHz, true position against the command; the rms after the settle time drawn dotted and
    given in the legend) and the real tilt [deg] (the rotor sum along the real body z), with
    phi_max in red and each run's maximum in the legend.

    Parameters
    ----------
    nominal, loaded : RunResult
        The nominal run and the same scenario with conditions on (``scenario.conditions``;
        the legend lists the ones that are on).
    path : Path, optional
        Where to write the PNG (folders created); nothing is written without it.

    Returns
    -------
    Figure
        The figure (Agg canvas), axes ``[error, tilt]``.
    """
    fig = Figure(figsize=(11.0, 7.6), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax_e, ax_t = fig.subplots(2, 1, sharex=True, height_ratios=(1.15, 1.0))
    c = loaded.scenario.conditions
    parts = []
    if c.wind.enabled:
        w = c.wind
        speed = math.hypot(*w.mean)
        turb = "" if w.turbulence == "none" else f" + {w.turbulence} Dryden turbulence"
        if w.sigma is not None:
            turb = " + turbulence sigma " + "/".join(f"{s:g}" for s in w.sigma) + " m/s"
        parts.append(f"mean wind {speed:g} m/s{turb}")
    if c.sensors.position_noise_m or c.sensors.rate_hz is not None:
        s = c.sensors
        rate = "" if s.rate_hz is None else f" at {s.rate_hz:g} Hz"
        parts.append(f"{s.position_noise_m * 100:g} cm position noise{rate}")
    if c.estimator.enabled:
        parts.append("Kalman filter")
    if c.vehicle.mass_kg is not None:
        m_mpc = loaded.mpc_config.mass
        parts.append(f"vehicle {c.vehicle.mass_kg:g} kg (MPC: {m_mpc:g} kg)")
    runs = ((nominal, "nominal", PATH_COLORS[1]), (loaded, "loaded", PATH_COLORS[0]))
    phi = math.degrees(nominal.mpc_config.phi_max)
    top = phi
    for run, lab, color in runs:
        settle = run.scenario.settle_time
        e = position_error(run)
        after = run.t_phys >= settle
        rms = float(np.sqrt(np.mean(e[after] ** 2))) if after.any() else math.nan
        peak = float(e[after].max()) if after.any() else math.nan
        unit, scale = ("m", 1.0) if peak >= 1.0 else ("cm", 100.0)
        _plot_log_error(
            ax_e,
            run.t_phys,
            e,
            color=color,
            lw=1.2,
            label=rf"{lab}: rms {rms * scale:.2f} {unit}, max {peak * scale:.2f} {unit}, "
            rf"t $\geq$ {settle:g} s",
        )
        if after.any():
            ax_e.hlines(rms, settle, _duration(run), color=color, ls=":", lw=1.6)
        tilt = tilt_deg(run.f_act)
        top = max(top, float(tilt.max()))
        ax_t.plot(
            *envelope(run.t_phys, tilt),
            color=color,
            lw=1.1,
            label=f"{lab}: real tilt, max {float(tilt.max()):.2f} deg",
        )
    # what the wind asks for: the tilt that holds a vehicle at rest against the wind's drag
    # (level body, atan(k_xy |w_xy| / m g)); above phi_max the vehicle is blown away
    k = c.drag(tuple(loaded.vehicle["rotor_drag"]))
    if c.wind.enabled and k is not None and loaded.wind is not None and loaded.wind.size:
        m_real = float(loaded.vehicle.get("real", {}).get("mass", loaded.vehicle["mass"]))
        fxy = np.hypot(k[0] * loaded.wind[:, 0], k[1] * loaded.wind[:, 1])
        hold = np.degrees(np.arctan2(fxy, m_real * loaded.mpc_config.g))
        top = max(top, float(hold.max()))
        ax_t.plot(
            loaded.t,
            hold,
            color="0.35",
            lw=1.0,
            ls="--",
            label=r"loaded: tilt to hold against the wind, atan($k\,|w_{xy}|$ / $m g$)",
        )
    settle = nominal.scenario.settle_time
    if settle > 0:
        for ax in (ax_e, ax_t):
            ax.axvline(settle, color="0.45", ls=":", lw=1.0)
    ax_e.set_yscale("log")
    lo, hi = ax_e.get_ylim()
    ax_e.set_ylim(max(lo, ERROR_FLOOR_M), hi * 6.0)  # head room for the legend
    ax_e.set_ylabel(r"$|p - r_d|$ [m] (log)")
    ax_e.grid(alpha=0.3, which="both")
    ax_e.legend(loc="upper right", fontsize=8.5)
    ax_e.set_title("position error (true position against the command)", fontsize=10)
    ax_t.axhline(phi, **LIMIT_STYLE, label=rf"$\phi_{{max}}$ = {phi:g} deg")
    ax_t.set_ylim(0.0, top * 1.3)
    ax_t.set_ylabel(r"real tilt $\phi$ [deg]")
    ax_t.set_xlabel("t [s]")
    ax_t.set_xlim(0.0, max(_duration(nominal), _duration(loaded)))
    ax_t.grid(alpha=0.3)
    ax_t.legend(loc="upper right", fontsize=8.5, ncols=2)
    ax_t.set_title(
        "tilt the vehicle really flies (rotor thrust along the real body z)", fontsize=10
    )
    mode = "preview" if nominal.settings.preview else "paper mode"
    fig.suptitle(
        f"{nominal.scenario.name}, {nominal.settings.mode} mode, {mode}: nominal against loaded\n"
        + ("loaded: " + ", ".join(parts) if parts else "loaded: conditions on"),
        fontsize=11,
    )
    if path is not None:
        _save(fig, Path(path))
    return fig
