"""Drawing helpers the figures share: the display envelope, the panels of position, error,
tilt and thrust, the events of a scenario, the 3D path."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from quadmpc.sim.output.figures.style import (
    ACT_COLOR,
    ACT_STYLE,
    CMD_COLOR,
    CMD_STYLE,
    DPI,
    ENVELOPE_POINTS,
    ERROR_FLOOR_M,
    FACE_STYLE,
    FIGSIZE,
    LIMIT_STYLE,
    MIN_POSITION_SPAN,
    PATH3D_POINTS,
    REF_STYLE,
)
from quadmpc.sim.run.metrics import tilt_deg
from quadmpc.sim.run.result import RunResult
from quadmpc.sim.run.scenarios import Pulse, Scenario, Steps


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
