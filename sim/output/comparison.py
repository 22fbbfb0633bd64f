"""The constraint-set comparison: the paper's pyramid against finer polygons, the exact cone and
PX4's cascaded controller, on the paper's scenarios (issue 9).

``quadmpc reproduce`` runs :func:`comparison_plan` beside the paper's runs and writes
:func:`markdown_table` into ``report.md`` and :func:`comparison_figure` into ``figures/``. The
plan, the table and the figure consume runs held in memory; nothing here runs a simulation.

The sets (all with the scenario's phi_max, f_min and f_max):

- ``pyramid 4`` the paper's square pyramid inscribed in the cone (eq. 19-26, decision 2);
- ``pyramid 8``, ``pyramid 16`` inscribed regular polygons with more faces;
- ``circumscribed 4`` the square whose faces touch the cone from outside: it lets the tilt
  exceed phi_max in its corners, and the metrics count by how much. Its thrust cap is
  f_max cos(corner tilt), which on the pulse (10 deg, 10 N) is below hover: that case is not
  admissible and is listed as such;
- ``cone`` the exact set of Problem 1 as an SOCP (Clarabel);
- ``PX4`` PX4's position controller (:mod:`quadmpc.sim.baselines.px4`) with the same limits,
  three ways: ``PX4 20 Hz`` at the MPC's rate without feed-forward (the operating point of the
  first port; PX4's clamp makes it integrate 40 ms per 50 ms step), ``PX4 50 Hz`` at PX4's own
  rate with the position set-point only, and ``PX4 50 Hz + ff`` with the reference's velocity
  and acceleration as PX4's ``trajectory_setpoint`` carries them (what the MPC's preview knows;
  zero for a step command, so the step cases fly as ``PX4 50 Hz``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from matplotlib.figure import Figure

from quadmpc.errors import ConfigError
from quadmpc.mpc.config import MPCConfig
from quadmpc.mpc.constraints import tilt_towards
from quadmpc.sim.baselines.px4 import RATE_HZ
from quadmpc.sim.control.loader import controller_label
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.naming import run_name
from quadmpc.sim.run.result import RunResult
from quadmpc.sim.run.scenarios import Scenario
from quadmpc.sim.run.settings import RunSettings

__all__ = [
    "SETS",
    "ThrustSet",
    "comparison_figure",
    "comparison_plan",
    "markdown_table",
    "set_tilt",
]


class ThrustSet(NamedTuple):
    """One entry of the comparison: a label, the MPC changes, the controller and its settings
    (:class:`~quadmpc.sim.run.settings.RunSettings` fields; they name the run themselves)."""

    label: str
    mpc: dict[str, Any]
    controller: str = "mpc"
    run: tuple[tuple[str, Any], ...] = ()


SETS: tuple[ThrustSet, ...] = (
    ThrustSet("pyramid 4", {}),
    ThrustSet("pyramid 8", {"facets": 8}),
    ThrustSet("pyramid 16", {"facets": 16}),
    ThrustSet("circumscribed 4", {"constraint": "circumscribed"}),
    ThrustSet("cone", {"constraint": "cone"}),
    ThrustSet("PX4 20 Hz", {}, "px4", (("px4_rate_hz", 20.0), ("px4_feedforward", False))),
    ThrustSet(f"PX4 {RATE_HZ:g} Hz", {}, "px4", (("px4_feedforward", False),)),
    ThrustSet(f"PX4 {RATE_HZ:g} Hz + ff", {}, "px4", (("px4_feedforward", True),)),
    ThrustSet("SE(3)", {}, "se3"),
)
"""The compared sets, in table order."""

CASES: tuple[tuple[str, bool], ...] = (
    ("pulse", False),
    ("spiral", False),
    ("spiral", True),
    ("abrupt", False),
)
"""(paper scenario, preview) of the comparison."""


class Case(NamedTuple):
    """One run of the comparison, or the reason it cannot run."""

    scenario: str
    preview: bool
    mode: str
    thrust_set: ThrustSet
    run: tuple[Scenario, RunSettings] | None
    why_not: str = ""

    @property
    def label(self) -> str:
        return self.scenario + (" (preview)" if self.preview else "")


def comparison_plan(controllers: tuple[str, ...] = ()) -> list[Case]:
    """Every (case, mode, set) of the comparison; the paper's own runs (pyramid 4, MPC) are in
    it too and share their names with the paper part of ``reproduce`` (so they run once).
    ``controllers``: users' controller specs (``reproduce --controller``), one row each."""
    sets = SETS + tuple(ThrustSet(controller_label(c), {}, c) for c in controllers)
    out: list[Case] = []
    for mode in ("ideal", "full"):
        for name, preview in CASES:
            base = scenarios.get(name)
            for ts in sets:
                settings = RunSettings(
                    mode=mode, preview=preview, controller=ts.controller, **dict(ts.run)
                )
                try:
                    sc = replace(base, mpc=replace(base.mpc, **ts.mpc)) if ts.mpc else base
                except ConfigError as exc:
                    out.append(Case(name, preview, mode, ts, None, str(exc)))
                    continue
                out.append(Case(name, preview, mode, ts, (sc, settings)))
    return out


def set_tilt(cfg: MPCConfig, azimuth: np.ndarray | float) -> np.ndarray:
    """Largest tilt [rad] the MPC's thrust set allows towards ``azimuth`` [rad] (world frame):
    :func:`quadmpc.mpc.constraints.tilt_towards` for the config's set and phi_lim. The cone
    (and PX4's tilt limit, ``limitTilt``) is a circle."""
    return tilt_towards(cfg.constraint, cfg.phi_lim, cfg.facets, azimuth)


COLUMNS = (
    "case",
    "mode",
    "set",
    "rise 10-90 % [s]",
    "overshoot [%]",
    "settling 2 % [s]",
    "rms settled [cm]",
    "max tilt cmd / real [deg]",
    "thrust cmd [N]",
    "thrust real [N]",
    "real violations (count, worst tilt)",
    "solve median / p99 [us]",
    "failures",
)


def _fmt(v: Any, spec: str, scale: float = 1.0) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v * scale, spec)


def _first_step(m: Mapping[str, Any]) -> Mapping[str, Any]:
    steps = m.get("steps") or []
    return steps[0] if steps else {}


def table_cells(case: Case, m: Mapping[str, Any] | None) -> list[str]:
    """One row of the comparison table (``m``: the run's metrics, None if it could not run)."""
    head = [case.label, case.mode, case.thrust_set.label]
    if m is None:
        return [*head, "not admissible: " + case.why_not.split(";")[0], *[""] * (len(COLUMNS) - 4)]
    s = _first_step(m)
    va = m["violations_act"]
    return [
        *head,
        _fmt(s.get("rise_time_s"), ".2f"),
        _fmt(s.get("overshoot_pct"), ".1f"),
        _fmt(s.get("settling_time_s"), ".2f"),
        _fmt(m["rms_error_settled_m"], ".2f", 100.0),
        f"{_fmt(m['max_tilt_cmd_deg'], '.2f')} / {_fmt(m['max_tilt_act_deg'], '.2f')}",
        f"{_fmt(m['min_f_cmd_N'], '.2f')}-{_fmt(m['max_f_cmd_N'], '.2f')}",
        f"{_fmt(m['min_f_act_N'], '.2f')}-{_fmt(m['max_f_act_N'], '.2f')}",
        f"{va['count']}, {_fmt(va['worst_tilt_deg'], '.2f')} deg",
        f"{_fmt(m['qp_median_us'], '.0f')} / {_fmt(m['qp_p99_us'], '.0f')}",
        str(m["solver_failures"]),
    ]


def markdown_table(
    plan: Sequence[Case],
    metrics: Mapping[str, Mapping[str, Any]],
    modes: Sequence[str] = ("ideal", "full"),
) -> str:
    """The comparison as a markdown table; ``metrics`` by run name (a missing run is "not run")."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "| " + " | ".join("---" for _ in COLUMNS) + " |"]
    for case in plan:
        if case.mode not in modes:
            continue
        m = None
        if case.run is not None:
            name = run_name_of(case)
            m = metrics.get(name)
            if m is None:
                lines.append(
                    "| "
                    + " | ".join(
                        [case.label, case.mode, case.thrust_set.label, "not run"]
                        + [""] * (len(COLUMNS) - 4)
                    )
                    + " |"
                )
                continue
        lines.append("| " + " | ".join(table_cells(case, m)) + " |")
    return "\n".join(lines)


def run_name_of(case: Case) -> str:
    """The run (and folder) name of a case that can run."""
    sc, st = case.run  # type: ignore[misc]
    return run_name(sc, st)


COLOURS = {
    "pyramid 4": "#1f77b4",
    "pyramid 8": "#2ca02c",
    "pyramid 16": "#17becf",
    "circumscribed 4": "#ff7f0e",
    "cone": "#d62728",
    "PX4 20 Hz": "#c7c7c7",
    f"PX4 {RATE_HZ:g} Hz": "#7f7f7f",
    f"PX4 {RATE_HZ:g} Hz + ff": "#8c564b",
    "SE(3)": "#e377c2",
}
USER_COLOUR = "#9467bd"
"""The colour of a user's controller (``reproduce --controller``)."""


def comparison_figure(
    plan: Sequence[Case], runs: Mapping[str, RunResult], path: Path, mode: str = "full"
) -> Path:
    """Three panels: (a) each set's largest tilt against azimuth at hover thrust, beside the true
    cone; (b) the pulse's x(t) for each set (``mode``); (c) the MPC's median solve time on the
    pulse against the facet count, the cone as a line.

    The sets of (a) are drawn with the pulse's phi_max (10 deg), as (b) and (c) use the pulse.
    """
    fig = Figure(figsize=(15, 4.8), dpi=110, layout="constrained")
    ax_a = fig.add_subplot(1, 3, 1, projection="polar")
    ax_b = fig.add_subplot(1, 3, 2)
    ax_c = fig.add_subplot(1, 3, 3)
    pulse_cases = [c for c in plan if c.scenario == "pulse" and c.mode == mode and not c.preview]
    az = np.linspace(0.0, 2 * np.pi, 721)
    base = scenarios.get("pulse").mpc
    phi = math.degrees(base.phi_max)
    ax_a.plot(
        az, np.full(az.shape, phi), color="k", lw=4, alpha=0.25, label="true cone (= PX4's limit)"
    )
    for ts in SETS:
        if ts.controller != "mpc" or ts.mpc.get("constraint") == "cone":
            continue  # the cone is the true cone
        # the cross-section depends on phi_max and the facets only; the circumscribed square
        # needs a larger f_max than the pulse's to be a valid configuration at all
        extra = {"f_max": 13.0} if ts.mpc.get("constraint") == "circumscribed" else {}
        cfg = replace(base, **ts.mpc, **extra)
        ax_a.plot(
            az,
            np.degrees(set_tilt(cfg, az)),
            color=COLOURS.get(ts.label, USER_COLOUR),
            lw=1.4,
            label=ts.label,
        )
    ax_a.set_rmax(phi * 1.45)
    ax_a.set_title(f"(a) largest tilt [deg] by azimuth, phi_max = {phi:g} deg", fontsize=10)
    ax_a.set_rlabel_position(100)
    ax_a.legend(loc="upper center", bbox_to_anchor=(0.5, -0.06), fontsize=8, ncol=2)
    # (b) pulse responses
    any_run = None
    for c in pulse_cases:
        if c.run is None:
            continue
        res = runs.get(run_name_of(c))
        if res is None:
            continue
        any_run = res
        t = res.t_phys
        ax_b.plot(
            t,
            res.pos[:, 0],
            color=COLOURS.get(c.thrust_set.label, USER_COLOUR),
            lw=1.3,
            label=c.thrust_set.label,
        )
    if any_run is not None:
        t = any_run.t_phys
        ax_b.plot(t, any_run.scenario.reference(t)[:, 0], "k--", lw=1, label="command")
    ax_b.set_xlim(0.5, 6.0)
    ax_b.set_xlabel("t [s]")
    ax_b.set_ylabel("x [m]")
    ax_b.set_title(f"(b) pulse, {mode} mode: rise of the 1 m step", fontsize=10)
    ax_b.legend(fontsize=8, loc="lower right")
    ax_b.grid(alpha=0.3)
    # (c) solve time against facets
    pts = []
    cone_us = None
    for c in pulse_cases:
        if c.run is None or c.thrust_set.controller != "mpc":
            continue
        res = runs.get(run_name_of(c))
        if res is None:
            continue
        us = float(np.median(res.qp_time) * 1e6)
        cfg = res.mpc_config
        if cfg.constraint == "cone":
            cone_us = us
        elif cfg.constraint == "pyramid":
            pts.append((cfg.facets, us))
    if pts:
        pts.sort()
        ax_c.plot(
            [p[0] for p in pts],
            [p[1] for p in pts],
            "o-",
            color=COLOURS["pyramid 4"],
            label="pyramid, PIQP",
        )
    if cone_us is not None:
        ax_c.axhline(
            cone_us, color=COLOURS["cone"], lw=1.5, label=f"cone, Clarabel ({cone_us:.0f} us)"
        )
    ax_c.set_xlabel("facets")
    ax_c.set_ylabel("median solve time per MPC step [us]")
    ax_c.set_ylim(bottom=0.0)
    ax_c.set_xticks([4, 8, 16])
    ax_c.set_title(f"(c) solve time on the pulse, {mode} mode", fontsize=10)
    ax_c.legend(fontsize=8)
    ax_c.grid(alpha=0.3)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
