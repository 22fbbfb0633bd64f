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

The package's modules, by figure family: :mod:`~quadmpc.sim.output.figures.paper` (the paper's
figures), :mod:`~quadmpc.sim.output.figures.runs` (any single run),
:mod:`~quadmpc.sim.output.figures.conditions` (conditions beyond the paper), on the shared
:mod:`~quadmpc.sim.output.figures.style` and :mod:`~quadmpc.sim.output.figures.panels`. The names
below are the public ones.
"""

from quadmpc.sim.output.figures.conditions import conditions_figure
from quadmpc.sim.output.figures.panels import envelope, events, position_error, tilt_components_deg
from quadmpc.sim.output.figures.paper import (
    MODE_TITLE,
    PAPER_FIGURES,
    SWEEP_M,
    SWEEP_N,
    ZOOM_S,
    paper_figure,
    paper_figures,
    paper_runs,
    save_paper_figure,
)
from quadmpc.sim.output.figures.runs import RUN_FIGURES, run_figures
from quadmpc.sim.output.figures.style import DPI, FIGSIZE

__all__ = [
    "DPI",
    "FIGSIZE",
    "MODE_TITLE",
    "PAPER_FIGURES",
    "RUN_FIGURES",
    "SWEEP_M",
    "SWEEP_N",
    "ZOOM_S",
    "conditions_figure",
    "envelope",
    "events",
    "paper_figure",
    "paper_figures",
    "paper_runs",
    "position_error",
    "run_figures",
    "save_paper_figure",
    "tilt_components_deg",
]
