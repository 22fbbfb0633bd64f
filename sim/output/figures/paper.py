"""The paper's Figures 6a, 6b, 7, 8 and 9, drawn from runs held in memory."""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from quadmpc.sim.output.figures.panels import (
    _duration,
    _end_markers,
    _mark_events,
    _min_span,
    _missing,
    _new_figure,
    _path3d,
    _plot_axis,
    _plot_log_error,
    _plot_ref,
    _plot_thrust,
    _plot_tilt,
    _plot_tilt_components,
    _ref3d,
    _save,
    _setup3d,
    _shade_disturbances,
    _thrust_signals,
    envelope,
    position_error,
)
from quadmpc.sim.output.figures.style import (
    ACT_COLOR,
    CMD_COLOR,
    DPI,
    ERROR_FLOOR_M,
    PATH_COLORS,
    REF_STYLE,
)
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.metrics import step_edges, step_metrics
from quadmpc.sim.run.naming import run_name
from quadmpc.sim.run.result import RunResult
from quadmpc.sim.run.settings import RunSettings

PAPER_FIGURES = ("fig6a", "fig6b", "fig7", "fig8", "fig9")
"""Keys of :func:`paper_figures`' output, in the paper's order; file ``<key>.png``."""

SWEEP_N = (20, 40, 70, 80)
"""Fig. 6a: the prediction horizons of the sweep (M = 10)."""
SWEEP_M = (3, 5, 10)
"""Fig. 6b: the control horizons of the sweep (N = 70)."""

MODE_TITLE = {
    "ideal": "ideal plant (the paper's simulation: thrust vector on the CoM)",
    "full": "full cascade (MRP PD loop, mixer, four rotors)",
}
ZOOM_S = 8.0
"""Fig. 7: the tilt and thrust panels show t in [0, ZOOM_S] s, where the transient is."""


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
