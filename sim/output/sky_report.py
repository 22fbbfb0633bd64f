"""The shared sky in ``quadmpc reproduce`` (issue 28): the built-in worlds flown by the paper's
MPC with its obstacle and separation rows, and the corridor without them; the report's section
(:func:`section`) and figure (:func:`sky_overview_figure`).

The paper has no obstacles: this section shows what the testbed adds beside the reproduction,
with its own numbers (no claim of the paper is tested here).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from quadmpc.sim.output.figures.panels import _new_figure, _save
from quadmpc.sim.run.execute import fmt


class SkyCase(NamedTuple):
    """One run of the section: its label, the scenario and settings, and its run name."""

    label: str
    scenario: Any
    settings: Any
    name: str


CASES: tuple[tuple[str, dict[str, Any]], ...] = (
    ("corridor, rows on", {"base": "corridor"}),
    (
        "corridor, rows off (the paper's MPC)",
        {"base": "corridor", "name": "corridor-rows-off", "avoid": {"enabled": False}},
    ),
    ("gates", {"base": "gates"}),
    ("swap of 4", {"base": "swap4"}),
)
"""The section's runs: a label and the scenario table."""

COLUMNS = (
    "case",
    "status",
    "vehicles at goal",
    "min clearance [m]",
    "time below margin [s]",
    "min separation [m]",
    "max slack [m]",
    "QP median / p99 [us]",
)

INTRO = (
    "Not in the paper: the built-in worlds of the shared sky (`quadmpc run corridor`, `gates`, "
    "`swap4`; see docs/sky.md), full mode, the MPC with its obstacle and separation rows "
    "(margin 0.1 m beyond the vehicle's bounding radius), and the corridor without them (the "
    "paper's MPC, which sees no obstacle). Clearance is MuJoCo's geom distance to the nearest "
    "obstacle or the ground at the MPC samples; separation the least centre distance of two "
    "vehicles at 1 kHz; a collision ends the run at the contact. The QP times are vehicle 0's."
)
"""The report section's paragraph."""


def sky_plan() -> list[SkyCase]:
    """The section's runs, each resolved as ``quadmpc run`` resolves its file."""
    # imported on use: the API's plan (mujoco, numpy)
    from quadmpc._api import plan
    from quadmpc.sim.run.naming import run_name

    out = []
    for label, table in CASES:
        todo, settings, _, _ = plan(dict(table), {})
        sc = todo[0]
        out.append(SkyCase(label, sc, settings, run_name(sc, settings)))
    return out


def table_cells(case: SkyCase, m: Mapping[str, Any] | None) -> list[str]:
    if m is None:
        return [case.label, "not run", *["" for _ in COLUMNS[2:]]]
    status = m["status"]
    if status == "collision":
        status = f"collision at {m['collision_t_s']:.2f} s ({m['collision_with']})"
    return [
        case.label,
        status,
        f"{m.get('reached_goals', 0)}/{m.get('vehicles', 1)}",
        fmt(m.get("min_clearance_m"), ".2f"),
        fmt(m.get("time_below_margin_s"), ".2f"),
        fmt(m.get("min_separation_m"), ".2f"),
        fmt(m.get("max_slack_m"), ".3f"),
        f"{fmt(m.get('qp_median_us'), '.0f')} / {fmt(m.get('qp_p99_us'), '.0f')}",
    ]


def section(plan: Sequence[SkyCase], metrics: Mapping[str, Mapping[str, Any]]) -> str:
    """The report's "The shared sky" section: :data:`INTRO`, then the table."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "| " + " | ".join("---" for _ in COLUMNS) + " |"]
    for case in plan:
        lines.append("| " + " | ".join(table_cells(case, metrics.get(case.name))) + " |")
    return f"{INTRO}\n\n" + "\n".join(lines)


def sky_overview_figure(
    plan: Sequence[SkyCase], runs: Mapping[str, Any], path: Path
) -> Path | None:
    """One panel per case: the paths from above among the obstacles (as ``sky.png`` draws
    them). None when no run of ``plan`` is in ``runs``."""
    from quadmpc.sim.output.figures.sky import draw_top_view

    present = [(c, runs[c.name]) for c in plan if c.name in runs]
    if not present:
        return None
    fig = _new_figure("sky_overview")
    axes = fig.subplots(2, 2, squeeze=False).ravel()
    for ax, (case, run) in zip(axes, present, strict=False):
        draw_top_view(ax, run, legend=len(run.sky.names) <= 1)
        ax.set_title(f"{case.label}: {run.status}", fontsize=9)
    for ax in axes[len(present) :]:
        ax.set_visible(False)
    fig.suptitle("The shared sky: paths from above (obstacles dotted grown by radius + margin)")
    return _save(fig, path)
