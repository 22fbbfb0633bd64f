"""``report.md``: one table of every run's metrics and the figures, with what the paper claims.

The report is a pure function of its inputs: the same metrics rows and figure paths give the
same bytes (no timestamps, no machine paths: figure links are relative to the report).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from quadmpc.sim.output.folders import write_file_atomically

REPORT_NAME = "report.md"

FIGURE_ORDER = ("fig6a", "fig6b", "fig7", "fig8", "fig9")
"""Paper figures first, in this order; other figure keys follow in sorted order."""

CAPTIONS: dict[str, tuple[str, str, str]] = {
    "constraint_sets": (
        "Constraint sets: pyramid, polygons, cone and PX4",
        "(a) the largest tilt each thrust set allows against the azimuth at the pulse's "
        "phi_max = 10 deg, beside the true cone: the square pyramid reaches 7.1 deg along the "
        "axes, 16 facets almost the whole circle, the circumscribed square passes it in its "
        "corners; (b) the pulse's x(t) in full mode with each set and PX4; (c) the median solve "
        "time per MPC step against the facet count, with the cone's as a line.",
        "",
    ),
    "sky_overview": (
        "The shared sky: corridor, gates, a swap of 4",
        "the built-in worlds from above (not in the paper): the corridor with the MPC's "
        "obstacle rows and without them (a red star at the contact), the gate course and the "
        "4-vehicle swap, obstacles dotted grown by the vehicle's radius plus the margin.",
        "",
    ),
    "inner_loops": (
        "Inner loops: MRP PD and Betaflight",
        "the paper's pulse (x against t) and spiral with preview (from above) flown by the same "
        "MPC over the MRP PD loop and over Betaflight's firmware, against the command, and "
        "below each the attitude loop's tracking error (the settle time dotted).",
        "",
    ),
    "fig6a": (
        "Fig. 6a: the prediction horizon N",
        "x(t) of the 1 m pulse for N = 20, 40, 70 and 80 (M = 10), ideal plant left, full "
        "cascade right.",
        "the difference between N = 70 and N = 80 is negligible, so N = 70 is chosen.",
    ),
    "fig6b": (
        "Fig. 6b: the control horizon M",
        "x(t) of the same pulse for M = 3, 5 and 10 (N = 70), ideal plant left, full cascade "
        "right.",
        "the best response is with M = 10.",
    ),
    "fig7": (
        "Fig. 7: the spiral",
        "the helix in full mode in 3D, with the paper's cost (current command stacked, eq. 36) "
        "and with preview of the future command, and for each the tilt and thrust magnitude, "
        "commanded and real, against phi_max and f_min, f_max (red).",
        "the vehicle follows the spiral without violating the constraints on phi and f (the red "
        "lines).",
    ),
    "fig8": (
        "Fig. 8: abrupt commands",
        "x, y and z of the abrupt run against the commands (x step at 10 s, y step at 20 s, all "
        "three at 40 s; +4 N along z from 30 s, shaded), ideal and full mode.",
        "each horizontal step causes only a slight variation of the altitude (v1 in the Z_R "
        "graphic), and after the change of all three commands at 40 s the controller stabilizes "
        "the vehicle.",
    ),
    "fig9": (
        "Fig. 9: tilt and thrust under abrupt commands",
        "tilt and thrust of the abrupt run, commanded and real (and the commanded f_z that "
        "eq. 18 bounds by f_min), limits in red, events at 10, 20, 30 and 40 s dotted; ideal "
        "mode left, full mode right.",
        "phi and f change abruptly at 10 s and 20 s but the constraints hold; at 30 s the "
        "thrust decreases to reject the disturbance; at 40 s phi saturates at its upper bound "
        "and f at its lower bound, and the constraints still hold.",
    ),
    "position": ("Position", "x, y and z against the command, disturbances shaded.", ""),
    "constraints": (
        "Tilt and thrust",
        "tilt and thrust magnitude, commanded and real, against phi_max and f_min, f_max (red).",
        "",
    ),
    "path3d": ("Path", "the 3D path with the command.", ""),
}
"""Figure key -> (title, what it shows, what the paper claims there or "")."""

COLUMNS = (
    "run",
    "rms [cm]",
    "max [cm]",
    "from t [s]",
    "tilt cmd / real / phi_max [deg]",
    "f cmd [N]",
    "f real [N]",
    "[f_min, f_max] [N]",
    "violations cmd / real",
    "solver failures",
    "real-time factor",
)
"""Header of the metrics table (one row per run, in the order given)."""

STEP_COLUMNS = (
    "run",
    "step at t [s]",
    "axis",
    "command [m]",
    "rise 10-90 % [s]",
    "overshoot [%]",
    "settling 2 % [s]",
)
"""Header of the step-response table (one row per step and axis of every step-like run)."""

STEPS_CELL = "(steps)"
"""The "max" cell of a run whose command steps: its max error is the step size itself."""

INTRO = """\
# quadmpc: the paper's simulations (Sec. 4)

Closed-loop runs of the paper's constrained linear MPC in MuJoCo, in two plant modes: `ideal`
(the paper's own simulation: the commanded thrust vector acts on the centre of mass) and `full`
(MRP PD attitude loop, mixer and four rotors). Metrics come from the 1 kHz signals. Tracking
errors (rms, max) are taken for t >= the scenario's settle time ("from t"). Constraints are
checked against the true limits of Problem 1 (tilt <= phi_max, f_min <= |f| <= f_max): the
commanded thrust at every MPC step, the real thrust (the rotor sum along the real body z; in
ideal mode the applied force) at every physics step. "f cmd" and "f real" are the ranges of
|f|; violations count the samples outside the limits.

For a run whose command steps (the pulse and its N/M sweeps, the abrupt run, user step
commands) the max error is only the size of the step (the command jumps, the vehicle cannot),
so its "max" cell reads "(steps)" and the step-response table below gives, for each step of the
command and each axis that steps, the rise time (10 % to 90 % of the step), the overshoot (in %
of the step) and the settling time (from the step until the position stays within 2 % of the
step about the new command), all from the 1 kHz position. A step's window ends at the next
step of the command (or the end of the run); "not in W s" means the response had not settled
when its window of W s closed.
"""


def _get(row: Mapping[str, Any], *keys: str) -> Any:
    v: Any = row
    for k in keys:
        if not isinstance(v, Mapping) or k not in v:
            return None
        v = v[k]
    return v


def _num(v: Any, fmt: str, scale: float = 1.0) -> str:
    if v is None or isinstance(v, bool):
        return "n/a"
    if fmt == "d":
        return str(int(v))
    x = float(v) * scale
    if math.isinf(x):
        return "inf"
    if math.isnan(x):
        return "nan"
    return format(x, fmt)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def table_row(row: Mapping[str, Any]) -> list[str]:
    """The cells of one run's table row (same order as :data:`COLUMNS`).

    Parameters
    ----------
    row : Mapping
        A metrics dict from :func:`quadmpc.sim.run.metrics.compute` plus a ``"name"`` key. A
        missing key shows as "n/a".

    Returns
    -------
    list of str
        Errors in cm with 2 decimals (the max error reads :data:`STEPS_CELL` when the row has
        step metrics), angles in deg and thrusts in N with 2 decimals (limits
        with ``:g``), counts as integers, the real-time factor with no decimals.
    """
    g = _get
    steps = bool(g(row, "steps"))
    return [
        _cell(str(row.get("name", "n/a"))),
        _num(g(row, "rms_error_settled_m"), ".2f", 100.0),
        STEPS_CELL if steps else _num(g(row, "max_error_settled_m"), ".2f", 100.0),
        _num(g(row, "settle_time_s"), "g"),
        f"{_num(g(row, 'max_tilt_cmd_deg'), '.2f')} / {_num(g(row, 'max_tilt_act_deg'), '.2f')}"
        f" / {_num(g(row, 'phi_max_deg'), 'g')}",
        f"{_num(g(row, 'min_f_cmd_N'), '.2f')} to {_num(g(row, 'max_f_cmd_N'), '.2f')}",
        f"{_num(g(row, 'min_f_act_N'), '.2f')} to {_num(g(row, 'max_f_act_N'), '.2f')}",
        f"[{_num(g(row, 'f_min_N'), 'g')}, {_num(g(row, 'f_max_N'), 'g')}]",
        f"{_num(g(row, 'violations_cmd', 'count'), 'd')} / "
        f"{_num(g(row, 'violations_act', 'count'), 'd')}",
        _num(g(row, "solver_failures"), "d"),
        _num(g(row, "real_time_factor"), ".0f"),
    ]


def step_rows(row: Mapping[str, Any]) -> list[list[str]]:
    """The step-response table's rows of one run (same order as :data:`STEP_COLUMNS`).

    Parameters
    ----------
    row : Mapping
        A metrics dict with a ``"steps"`` list (:func:`quadmpc.sim.run.metrics.step_metrics`)
        and a ``"name"``; no rows when it has none.

    Returns
    -------
    list of list of str
        One row per step and axis: times in s with 2 decimals, overshoot in % with 1 decimal;
        a rise time that is not defined reads "not reached", a settling time "not in W s"
        (W the step's window).
    """
    out = []
    name = _cell(str(row.get("name", "n/a")))
    for st in _get(row, "steps") or []:
        rise, settle = st.get("rise_time_s"), st.get("settling_time_s")
        out.append(
            [
                name,
                _num(st.get("t_s"), "g"),
                str(st.get("axis", "n/a")),
                f"{_num(st.get('from_m'), 'g')} to {_num(st.get('to_m'), 'g')}",
                "not reached" if rise is None else _num(rise, ".2f"),
                _num(st.get("overshoot_pct"), ".1f"),
                f"not in {_num(st.get('window_s'), 'g')} s"
                if settle is None
                else _num(settle, ".2f"),
            ]
        )
    return out


def _num_int(v: Any) -> int | None:
    return None if v is None else int(v)


def _summary(rows: list[dict[str, Any]]) -> str:
    n = len(rows)
    if n == 0:
        return "No runs were given."

    def inside(key: str) -> int:
        return sum(1 for r in rows if _num_int(_get(r, key, "count")) == 0)

    fails = [_num_int(_get(r, "solver_failures")) for r in rows]
    total_fails = sum(f for f in fails if f is not None)
    return (
        f"{n} run{'s' if n != 1 else ''}. The commanded thrust stayed inside the limits in "
        f"{inside('violations_cmd')} of {n}, the real thrust in {inside('violations_act')} of "
        f"{n}; solver failures in total: {total_fails}."
    )


def _link(path: Path, out_dir: Path) -> str:
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(out_dir))
    return Path(rel).as_posix()


def _figure_keys(figures: Mapping[str, Path]) -> list[str]:
    known = [k for k in FIGURE_ORDER if k in figures]
    return known + sorted(k for k in figures if k not in FIGURE_ORDER)


def _caption(key: str) -> tuple[str, str, str]:
    """Title, what it shows, paper claim; "<run>/<stem>" keys use the stem's caption."""
    if key in CAPTIONS:
        return CAPTIONS[key]
    prefix, _, stem = key.rpartition("/")
    if prefix and stem in CAPTIONS:
        title, shows, claim = CAPTIONS[stem]
        return f"{prefix}: {title.lower()}", shows, claim
    return key, "", ""


def render(
    rows: list[dict[str, Any]],
    figures: Mapping[str, Path],
    out_dir: Path,
    comparison: str | None = None,
    inner_loops: str | None = None,
    sky: str | None = None,
) -> str:
    """The text of ``report.md`` (see :func:`write_report`)."""
    lines = [INTRO, _summary(rows), "", "## Metrics", ""]
    lines.append("| " + " | ".join(COLUMNS) + " |")
    lines.append("| " + " | ".join("---" for _ in COLUMNS) + " |")
    for r in rows:
        lines.append("| " + " | ".join(table_row(r)) + " |")
    step_table = [cells for r in rows for cells in step_rows(r)]
    if step_table:
        lines += ["", "## Step responses", ""]
        lines.append("| " + " | ".join(STEP_COLUMNS) + " |")
        lines.append("| " + " | ".join("---" for _ in STEP_COLUMNS) + " |")
        lines += ["| " + " | ".join(cells) + " |" for cells in step_table]
    if comparison:
        lines += ["", "## Constraint sets", "", COMPARISON_INTRO, "", comparison]
    if inner_loops:  # its intro and table (inner_loops.section: the text lives with the table)
        lines += ["", "## Inner loops", "", inner_loops]
    if sky:  # the shared sky (sky_report.section: its intro and table)
        lines += ["", "## The shared sky", "", sky]
    keys = _figure_keys(figures)
    if keys:
        lines += ["", "## Figures"]
    for key in keys:
        title, shows, claim = _caption(key)
        text = f"Shows {shows}" if shows else ""
        if claim:
            text += f" The paper (Sec. 4): {claim}"
        lines += ["", f"### {title}", ""]
        if text:
            lines += [text.strip(), ""]
        lines.append(f"![{title}]({_link(figures[key], out_dir)})")
    return "\n".join(lines) + "\n"


COMPARISON_INTRO = (
    "The paper's square pyramid (pyramid 4) against inscribed polygons with 8 and 16 faces, the "
    "circumscribed square (whose corners exceed phi_max), the exact cone of Problem 1 (an SOCP "
    "solved by Clarabel) and PX4's cascaded position controller with the same limits, on the "
    "paper's scenarios: at the MPC's 20 Hz (as first ported), at PX4's own 50 Hz, and at 50 Hz "
    "with the reference's velocity and acceleration as feed-forward (PX4's trajectory set-point; "
    "zero for steps). Rise, overshoot and settling are those of the first step (x); the "
    "violations are of the real thrust against the true limits of Problem 1 (count of 1 kHz "
    "samples, worst tilt excess); solve times are per MPC step (PX4: the controller's step)."
)


def write_report(
    rows: list[dict],
    figures: Mapping[str, Path],
    out_dir: Path,
    comparison: str | None = None,
    inner_loops: str | None = None,
    sky: str | None = None,
) -> Path:
    """Write ``out_dir/report.md``: intro, the metrics table, the step-response table (when a run
    has steps), the figures with captions.

    Parameters
    ----------
    rows : list of dict
        One metrics dict per run (:func:`quadmpc.sim.run.metrics.compute` plus a ``"name"`` key, as
        :func:`quadmpc.sim.run.execute.run_one` returns it), in table order. Other keys (e.g.
        ``"folder"``) are not used.
    figures : Mapping[str, Path]
        Figure key ("fig6a", ..., "fig9", as :func:`quadmpc.sim.output.figures.paper_figures`
        returns them, or any other key) -> PNG path. Paper figures come first in the paper's order,
        the others follow sorted by key; each gets one line saying what it shows and, for the
        paper's figures, what the paper claims there.
    out_dir : Path
        Folder of the report (created if needed); figure links are relative to it.
    comparison : str or None
        The constraint-set comparison's markdown table (a section after the metrics).
    inner_loops : str or None
        The inner-loop comparison's markdown table
        (:func:`quadmpc.sim.output.inner_loops.section`: its intro and table; a section after it).
    sky : str or None
        The shared sky's section (:func:`quadmpc.sim.output.sky_report.section`), after that.

    Returns
    -------
    Path
        ``out_dir / "report.md"``. The text depends only on the inputs (and the figures'
        location relative to ``out_dir``): the same inputs give the same bytes.
    """
    out_dir = Path(out_dir)
    # through a temporary file and a rename: a failure never leaves half a report in place
    return write_file_atomically(
        out_dir / REPORT_NAME, render(rows, figures, out_dir, comparison, inner_loops, sky)
    )
