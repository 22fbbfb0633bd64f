"""The conditions figure: one scenario flown nominally and with conditions beyond the paper on."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from quadmpc.sim.output.figures.panels import (
    _duration,
    _plot_log_error,
    _save,
    envelope,
    position_error,
)
from quadmpc.sim.output.figures.style import (
    DPI,
    ERROR_FLOOR_M,
    LIMIT_STYLE,
    PATH_COLORS,
)
from quadmpc.sim.run.metrics import tilt_deg
from quadmpc.sim.run.result import RunResult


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
