"""The figures' shared style: resolution, sizes, and the line styles and colours every figure
uses (the command black dashed, limits red, commanded thin over real thick)."""

from __future__ import annotations

from typing import Any

DPI = 130
"""Resolution of every PNG [pixels per inch]."""

FIGSIZE: dict[str, tuple[float, float]] = {
    "fig6a": (12.0, 7.4),
    "fig6b": (12.0, 7.4),
    "fig7": (15.0, 10.0),
    "fig8": (10.0, 8.6),
    "fig9": (13.0, 10.0),
    "position": (10.0, 8.0),
    "constraints": (10.0, 6.6),
    "path3d": (7.6, 7.0),
    "inner_loops": (12.0, 8.6),
    "sky": (13.0, 7.4),
    "sky_overview": (12.0, 10.0),
}
"""Size [in] of each figure (width, height); the PNG is ``round(size * DPI)`` pixels."""

ENVELOPE_POINTS = 2000
"""Buckets of the display envelope: at most 2 x this many points per physics-rate line."""
PATH3D_POINTS = 3000
"""At most this many points per 3D path (a smooth curve; thinned by stride)."""
MIN_POSITION_SPAN = 0.02
"""Smallest y range [m] of a position panel (a constant axis is not drawn as noise)."""

REF_STYLE: dict[str, Any] = {"color": "black", "ls": "--", "lw": 1.2, "label": "command $r_d$"}
LIMIT_STYLE: dict[str, Any] = {"color": "red", "lw": 1.3}
FACE_STYLE: dict[str, Any] = {"color": "red", "lw": 1.0, "ls": "--"}
CMD_COLOR = "tab:blue"
ACT_COLOR = "tab:orange"
ACT_STYLE: dict[str, Any] = {"lw": 2.8, "alpha": 0.55, "zorder": 2}
"""A real (vehicle) trace: thick and light, drawn beneath the commanded one, so that where the
two coincide both stay visible."""
CMD_STYLE: dict[str, Any] = {"lw": 1.0, "zorder": 3}
"""A commanded trace: thin, on top of the real one."""
PATH_COLORS = ("tab:purple", "tab:green")
ERROR_FLOOR_M = 1e-4
"""Lower end [m] of a log-scale error axis (an error that reaches 0 is drawn down to it)."""
