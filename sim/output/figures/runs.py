"""The figures of any single run (user scenarios included): position, constraints, 3D path."""

from __future__ import annotations

from pathlib import Path

from quadmpc.sim.output.figures.panels import (
    _duration,
    _end_markers,
    _mark_events,
    _min_span,
    _new_figure,
    _path3d,
    _plot_axis,
    _plot_ref,
    _plot_thrust,
    _plot_tilt,
    _ref3d,
    _save,
    _setup3d,
    _shade_disturbances,
    _thrust_signals,
)
from quadmpc.sim.output.figures.style import (
    ACT_COLOR,
)
from quadmpc.sim.run.result import RunResult

RUN_FIGURES = ("position", "constraints", "path3d")
"""Stems of :func:`run_figures`' output files, in order; file ``<stem>.png``."""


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
        in the order of :data:`RUN_FIGURES`; for a run in the shared sky also ``sky.png``
        (:func:`~quadmpc.sim.output.figures.sky.sky_figure`).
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
    if getattr(run, "sky", None) is not None:  # obstacles, gates, other vehicles (sim/sky)
        from quadmpc.sim.output.figures.sky import sky_figure

        paths.append(sky_figure(run, out_dir))
    return paths
