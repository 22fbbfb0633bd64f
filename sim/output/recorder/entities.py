"""What a recording holds: the timeline, the entity paths and their rates, the display colours.

The table of every path is the package's docstring (:mod:`quadmpc.sim.output.recorder`).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Final

APP_ID: Final[str] = "quadmpc"
"""Rerun application id of every recording (the viewer groups recordings by it)."""

TIMELINE: Final[str] = "sim_time"
"""The one timeline: simulated time since the start of the run, a duration in seconds."""


THRUST_ARROW_SCALE: Final[float] = 0.1
"""Length of the thrust arrows per newton [m/N]: hover (~9.8 N) draws a ~1 m arrow."""

FLOOR_GEOM: Final[str] = "floor"
"""Name of the floor plane in ``scene.xml``; ``world/ground`` is drawn at its height."""

_AXES: Final[tuple[str, ...]] = ("x", "y", "z")
_ROTORS: Final[tuple[str, ...]] = ("1", "2", "3", "4")

ENTITY_PATHS: Final[Mapping[str, str]] = MappingProxyType(
    {
        "world": "static",
        "world/ground": "static",
        "world/vehicle": "physics",
        "world/reference": "static",
        "world/reference/marks": "static",
        "world/target": "mpc",
        "world/trajectory": "mpc",
        "world/prediction": "mpc",
        "world/thrust_cmd": "mpc",
        "world/thrust_act": "physics",
        **{f"plots/position/{a}": "physics" for a in _AXES},
        **{f"plots/reference/{a}": "mpc" for a in _AXES},
        **{f"plots/error/{a}": "mpc" for a in _AXES},
        "plots/error/norm": "mpc",
        "plots/tilt/cmd": "mpc",
        "plots/tilt/act": "physics",
        "plots/tilt/limit": "mpc",
        "plots/thrust/cmd": "mpc",
        "plots/thrust/act": "physics",
        "plots/thrust/f_min": "mpc",
        "plots/thrust/f_max": "mpc",
        **{f"plots/rotors/{i}": "physics" for i in _ROTORS},
        "plots/qp/solve_us": "mpc",
        "plots/qp/iterations": "mpc",
    }
)
"""Stable entity paths (without the leading ``/``) -> rate (``static``, ``mpc`` or ``physics``).

The geoms under ``world/vehicle`` depend on the model: see :func:`entity_paths`."""

# Display choices only (no vehicle numbers): RGB(A) in [0, 1].
_AXIS_COLORS = ((0.85, 0.2, 0.2), (0.2, 0.7, 0.25), (0.2, 0.4, 0.9))
_REF_COLORS = ((1.0, 0.6, 0.6), (0.6, 0.9, 0.6), (0.6, 0.75, 1.0))
_ROTOR_COLORS = ((0.9, 0.5, 0.1), (0.6, 0.3, 0.8), (0.1, 0.7, 0.7), (0.7, 0.7, 0.2))
_CMD, _ACT, _LIMIT = (0.95, 0.6, 0.1), (0.2, 0.5, 0.95), (0.85, 0.15, 0.15)
_GROUND_COLOR = (0.55, 0.6, 0.65, 0.5)
# the 3D scene: the reference a thin pale-blue line with beads (visible where the flown path
# covers it), the flown path a thicker orange line, the prediction and the target apart
REFERENCE_COLOR: Final = (0.55, 0.75, 1.0)
TRAJECTORY_COLOR: Final = (1.0, 0.55, 0.0)
PREDICTION_COLOR: Final = (0.85, 0.25, 0.85)
TARGET_COLOR: Final = (0.95, 0.15, 0.15)
_ERROR_NORM_COLOR = (0.95, 0.95, 0.95)
REFERENCE_MARK_EVERY: Final[int] = 20
"""``world/reference/marks``: one bead every this many reference samples (1 s at 50 ms)."""
_GROUND_MARGIN_M = 1.0
_SERIES: Final[dict[str, tuple[str, tuple[float, ...]]]] = {
    **{f"plots/position/{a}": (a, c) for a, c in zip(_AXES, _AXIS_COLORS, strict=True)},
    **{f"plots/reference/{a}": (f"{a} ref", c) for a, c in zip(_AXES, _REF_COLORS, strict=True)},
    **{f"plots/error/{a}": (f"{a} - {a} ref", c) for a, c in zip(_AXES, _AXIS_COLORS, strict=True)},
    "plots/error/norm": ("|p - r_d|", _ERROR_NORM_COLOR),
    "plots/tilt/cmd": ("commanded", _CMD),
    "plots/tilt/act": ("real", _ACT),
    "plots/tilt/limit": ("phi_max", _LIMIT),
    "plots/thrust/cmd": ("|f_cmd|", _CMD),
    "plots/thrust/act": ("|f_act|", _ACT),
    "plots/thrust/f_min": ("f_min", _LIMIT),
    "plots/thrust/f_max": ("f_max", _LIMIT),
    **{f"plots/rotors/{i}": (f"rotor {i}", c) for i, c in zip(_ROTORS, _ROTOR_COLORS, strict=True)},
    "plots/qp/solve_us": ("solve time [us]", _CMD),
    "plots/qp/iterations": ("iterations", _ACT),
}
