"""The shared sky's figure (issue 28): every vehicle's path among the obstacles, seen from
above, with the clearance to the nearest obstacle and the separation between vehicles."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.patches import Circle, Polygon

from quadmpc.sim.output.figures.panels import _new_figure, _save
from quadmpc.sim.output.figures.style import LIMIT_STYLE

SKY_FIGURE = "sky"
"""Stem of the figure :func:`sky_figure` writes (``sky.png``), for a run in the shared sky."""

_OBSTACLE = {"facecolor": (0.55, 0.55, 0.6, 0.8), "edgecolor": "0.25", "lw": 0.8}
_GATE = {"facecolor": (0.95, 0.55, 0.1, 0.9), "edgecolor": "0.3", "lw": 0.8}
_INFLATED = {"fill": False, "edgecolor": "0.4", "ls": ":", "lw": 0.8}


def _footprint(ob: Any, grow: float = 0.0) -> np.ndarray | tuple[tuple[float, float], float]:
    """An obstacle's outline from above: a polygon (box) or (centre, radius) (cylinder,
    sphere), grown by ``grow`` [m] (a box's corners stay square: a drawing, not the set)."""
    x, y = float(ob.position[0]), float(ob.position[1])
    if ob.kind == "box":
        hx, hy = float(ob.size[0]) + grow, float(ob.size[1]) + grow
        c, s = math.cos(math.radians(ob.yaw_deg)), math.sin(math.radians(ob.yaw_deg))
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return corners @ np.array([[c, s], [-s, c]]) + [x, y]
    return (x, y), float(ob.size[0]) + grow


def _draw(ax: Any, ob: Any, style: dict[str, Any], grow: float = 0.0) -> None:
    shape = _footprint(ob, grow)
    if isinstance(shape, np.ndarray):
        ax.add_patch(Polygon(shape, closed=True, **style))
    else:
        ax.add_patch(Circle(shape[0], shape[1], **style))


def sky_figure(run: Any, out_dir: Path) -> Path:
    """Write ``sky.png`` for a run with a ``sky``: the paths from above (left), clearance and
    separation against time (right). Returns its path.

    Left: obstacles grey, gate bars orange, each drawn dotted grown by the vehicle's bounding
    radius plus the margin the MPC keeps (the set its predictions must stay out of, for vehicle
    0); each vehicle's path in its colour from its start (o) to its goal (x); a contact as a red
    star. Right top: each vehicle's clearance to the nearest obstacle [m] (MuJoCo's geom
    distance) with the margin; right bottom: the smallest centre distance between any two
    vehicles [m] with the separation the MPC keeps, or, for one vehicle, the largest slack of
    its position rows [m].
    """
    from quadmpc.sim.output.recorder.sky import vehicle_color

    sky = run.sky
    world = sky.world
    avoid = world.avoid
    fig = _new_figure("sky")
    grid = fig.add_gridspec(2, 2, width_ratios=[1.5, 1.0])
    ax = fig.add_subplot(grid[:, 0])
    ax_c = fig.add_subplot(grid[0, 1])
    ax_s = fig.add_subplot(grid[1, 1], sharex=ax_c)
    draw_top_view(ax, run)
    c = sky.collision

    t = np.asarray(sky.t_sample, dtype=float)
    finite = np.isfinite(sky.clearance)
    if finite.any():
        for i, name in enumerate(sky.names):
            ax_c.plot(t, sky.clearance[:, i], color=vehicle_color(i), lw=1.2, label=name)
        ax_c.axhline(avoid.margin_m, label=f"margin {avoid.margin_m:g} m", **LIMIT_STYLE)
        ax_c.set_ylim(bottom=min(0.0, float(np.nanmin(sky.clearance[finite]))))
    else:
        ax_c.text(0.5, 0.5, "no obstacles", ha="center", va="center", transform=ax_c.transAxes)
    ax_c.set_ylabel("clearance [m]")
    ax_c.grid(alpha=0.3)
    if finite.any():
        ax_c.legend(loc="best", fontsize=7)
    if len(sky.names) > 1:
        from quadmpc.sim.sky.metrics import stated_separation

        kept = stated_separation(sky)
        tp = sky.runs[0].t_phys[: sky.separation.size]
        ax_s.plot(tp, sky.separation, color="k", lw=1.2, label="min centre distance")
        ax_s.axhline(kept, label=f"separation stated {kept:.2f} m", **LIMIT_STYLE)
        ax_s.set_ylabel("separation [m]")
        ax_s.set_ylim(bottom=0.0)
    else:
        for i in range(sky.slack.shape[1]):
            ax_s.plot(t, sky.slack[:, i], color=vehicle_color(i), lw=1.2, label="max slack")
        ax_s.set_ylabel("slack of the position rows [m]")
    ax_s.legend(loc="best", fontsize=7)
    ax_s.grid(alpha=0.3)
    ax_s.set_xlabel("t [s]")
    status = "collision" if c is not None else run.status
    fig.suptitle(f"{run.name}: the shared sky ({status})", fontsize=11)
    return _save(fig, Path(out_dir) / f"{SKY_FIGURE}.png")


def draw_top_view(ax: Any, run: Any, legend: bool = True) -> None:
    """The paths from above among the obstacles on ``ax`` (the left panel of :func:`sky_figure`)."""
    from quadmpc.sim.output.recorder.sky import vehicle_color

    sky = run.sky
    world = sky.world
    avoid = world.avoid
    grow = float(sky.radius[0]) + avoid.margin_m
    parts = [(ob, _OBSTACLE) for ob in world.obstacles]
    parts += [(p, _GATE) for g in world.gates for p in g.parts()]
    for ob, style in parts:
        _draw(ax, ob, style)
        _draw(ax, ob, _INFLATED, grow)
    for i, (name, r) in enumerate(zip(sky.names, sky.runs, strict=True)):
        color = vehicle_color(i)
        p = r.pos[:: max(1, r.pos.shape[0] // 3000)]
        ax.plot(p[:, 0], p[:, 1], color=color, lw=1.6, label=name if len(sky.names) <= 8 else None)
        ax.plot(r.pos[0, 0], r.pos[0, 1], "o", color=color, ms=6, mfc="white")
        ax.plot(sky.goals[i, 0], sky.goals[i, 1], "x", color=color, ms=8, mew=2)
    c = sky.collision
    if c is not None and c.vehicle in sky.names:
        q = sky.runs[sky.names.index(c.vehicle)].pos[-1]
        ax.plot(q[0], q[1], "*", color="red", ms=18, label=f"contact: {c.vehicle} / {c.other}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    if legend:
        ax.legend(loc="best", fontsize=8)
    ax.set_title("paths from above (dotted: obstacles grown by radius + margin)", fontsize=9)
