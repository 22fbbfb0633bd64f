"""The default layout of a recording in the viewer: the 3D scene beside stacked time series."""

from __future__ import annotations

import numpy as np
import rerun.blueprint as rrb

from quadmpc.sim.output.recorder.entities import TIMELINE


def scene_eye(reference: np.ndarray) -> rrb.EyeControls3D:
    """A camera that frames the whole reference path: from the south-west, above, looking at the
    centre of its bounding box, far enough for the bounding sphere to fit (Rerun's 3D views
    open with a vertical field of view of about 60 deg).

    Parameters
    ----------
    reference
        Reference positions r_d [m], world frame, shape (K, 3).
    """
    ref = np.asarray(reference, dtype=float).reshape(-1, 3)
    lo, hi = ref.min(axis=0), ref.max(axis=0)
    centre = (lo + hi) / 2.0
    radius = max(float(np.linalg.norm(hi - lo)) / 2.0, 1.0)
    direction = np.array([-1.0, -1.6, 0.9])
    direction /= np.linalg.norm(direction)
    return rrb.EyeControls3D(
        position=centre + 2.4 * radius * direction,
        look_target=centre,
        eye_up=[0.0, 0.0, 1.0],
    )


def default_blueprint(
    reference: np.ndarray | None = None, trails: tuple[str, ...] = ()
) -> rrb.Blueprint:
    """The default layout: the 3D scene (left, 1/2 of the width) beside stacked time series.

    Right column, top to bottom: position with the reference [m]; the position error
    p - r_d per axis and its norm [m]; tilt commanded / real / phi_max [deg]; thrust
    magnitude commanded / real / limits [N]; the four rotor thrusts [N]; QP solve time [us]
    next to QP iterations. Legends sit in the right-hand corners, clear of the start of the
    run. The 3D view shows ``world/trajectory`` from the start up to the time cursor (the
    flown path grows) and everything else at the cursor; with ``reference`` its camera frames
    the whole path (:func:`scene_eye`); ``trails``: more paths drawn like
    ``world/trajectory`` (the other vehicles' of a shared sky). The time panel follows the
    newest data, so a file opens at the end of the run with the whole flown path drawn.
    """
    trail = rrb.VisibleTimeRanges(
        rrb.VisibleTimeRange(
            TIMELINE,
            start=rrb.TimeRangeBoundary.infinite(),
            end=rrb.TimeRangeBoundary.cursor_relative(),
        )
    )
    scene = rrb.Spatial3DView(
        name="scene: flown path (orange), reference (pale blue), MPC prediction (magenta)",
        origin="world",
        overrides={"world/trajectory": trail, **{p: trail for p in trails}},
        eye_controls=scene_eye(reference) if reference is not None else None,
    )
    right_bottom = rrb.PlotLegend(corner=rrb.Corner2D.RightBottom)
    right_top = rrb.PlotLegend(corner=rrb.Corner2D.RightTop)
    plots = rrb.Vertical(
        rrb.TimeSeriesView(
            name="position [m]",
            origin="plots",
            contents=["plots/position/**", "plots/reference/**"],
            plot_legend=right_bottom,
        ),
        rrb.TimeSeriesView(
            name="position error p - r_d [m]", origin="plots/error", plot_legend=right_top
        ),
        rrb.TimeSeriesView(name="tilt [deg]", origin="plots/tilt", plot_legend=right_bottom),
        rrb.TimeSeriesView(name="thrust [N]", origin="plots/thrust", plot_legend=right_bottom),
        rrb.TimeSeriesView(
            name="rotor thrusts [N]", origin="plots/rotors", plot_legend=right_bottom
        ),
        rrb.Horizontal(
            rrb.TimeSeriesView(
                name="QP solve [us]", origin="plots/qp/solve_us", plot_legend=right_top
            ),
            rrb.TimeSeriesView(
                name="QP iterations", origin="plots/qp/iterations", plot_legend=right_top
            ),
        ),
        row_shares=[4, 3, 2, 2, 2, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(scene, plots, column_shares=[1, 1]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="following"),
    )
