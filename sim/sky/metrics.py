"""The metrics of a run in the shared sky (:func:`sky_metrics`), merged into
:func:`quadmpc.sim.run.metrics.compute`'s dict when ``RunResult.sky`` is set."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadmpc.sim.sky.result import SkyResult

GOAL_TOLERANCE = 0.2
"""Distance [m] from its goal within which a vehicle counts as having reached it at the end."""


def _finite_min(a: np.ndarray) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.min()) if a.size else None


def stated_separation(sky: SkyResult) -> float | None:
    """The centre distance the world states between its vehicles (the largest pairwise
    :func:`~quadmpc.sim.sky.world.separation`); None for one vehicle."""
    r = [float(v) for v in sky.radius]
    avoid = sky.world.avoid
    pairs = [avoid.separation(a, b) for i, a in enumerate(r) for b in r[i + 1 :]]
    return max(pairs) if pairs else None


def sky_metrics(sky: SkyResult) -> dict[str, Any]:
    """The world's metrics of a run (SI units; None where there is nothing to measure).

    ``collision`` (bool), ``collision_t_s``, ``collision_vehicle``, ``collision_with`` (the
    first contact); ``min_clearance_m`` (least clearance to an obstacle or the ground over the
    vehicles and the MPC samples; None without obstacles), ``time_below_margin_s`` (MPC
    samples with some vehicle's clearance below ``avoid.margin_m``, times Ts);
    ``min_separation_m`` (least centre distance between two vehicles at the physics rate; None
    for one vehicle), ``separation_stated_m`` (the distance the world states, which the MPC's
    rows keep plus the margin); ``max_slack_m`` (largest slack of the MPC's position rows);
    ``vehicles``; ``reached_goals`` (vehicles within :data:`GOAL_TOLERANCE` of their goal at the
    end); ``max_final_error_m`` (the largest distance from a goal at the end).
    """
    c = sky.collision
    margin = sky.world.avoid.margin_m
    ts = float(sky.t_sample[1] - sky.t_sample[0]) if sky.t_sample.size > 1 else 0.0
    if sky.runs:
        ts = sky.runs[0].mpc_config.ts
    below = (sky.clearance < margin).any(axis=1) if sky.clearance.size else np.zeros(0, bool)
    final = []
    for run, goal in zip(sky.runs, sky.goals, strict=True):
        final.append(float(np.linalg.norm(run.pos[-1] - goal)) if len(run.pos) else math.inf)
    return {
        "collision": c is not None,
        "collision_t_s": None if c is None else c.t,
        "collision_vehicle": None if c is None else c.vehicle,
        "collision_with": None if c is None else c.other,
        "min_clearance_m": _finite_min(sky.clearance),
        "time_below_margin_s": float(below.sum() * ts),
        "min_separation_m": _finite_min(sky.separation),
        "separation_stated_m": stated_separation(sky),
        "max_slack_m": float(sky.slack.max()) if sky.slack.size else 0.0,
        "vehicles": len(sky.names),
        "reached_goals": int(sum(e <= GOAL_TOLERANCE for e in final)),
        "max_final_error_m": max(final) if final and math.isfinite(max(final)) else None,
    }
