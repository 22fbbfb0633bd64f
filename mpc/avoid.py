"""Settings of the MPC's position rows: obstacles and other vehicles (issue 28), TOML ``[avoid]``.

The rows themselves are built by :mod:`quadmpc.mpc.obstacles` (a separating half-space per
obstacle and step, buffered Voronoi cells between vehicles) and kept by the MPC as soft rows
with an exact L1 penalty (:class:`quadmpc.mpc.controller.MPC`, ``position_rows``, ``penalty``).
"""

from __future__ import annotations

from dataclasses import dataclass

from quadmpc.errors import ConfigError
from quadmpc.settings import declare, owner
from quadmpc.validate import finite_number, whole_number

__all__ = [
    "MARGIN_RANGE",
    "PENALTY_MAX",
    "RIGHT_HAND_RANGE",
    "ROWS_RANGE",
    "SEPARATION_MAX",
    "VERTICAL_RANGE",
    "AvoidConfig",
]

MARGIN_RANGE = (0.0, 10.0)
"""Allowed clearance margins [m]."""
ROWS_RANGE = (0, 32)
"""Allowed rows per prediction step, for obstacles and for neighbours each."""
PENALTY_MAX = 1e8
"""Largest exact-penalty weight (the QP's conditioning bounds it); the smallest is > 0."""
RIGHT_HAND_RANGE = (0.0, 45.0)
"""Allowed turns of the buffered Voronoi cells' normals [deg]."""
SEPARATION_MAX = 100.0
"""Largest stated distance between vehicles' centres [m]."""
VERTICAL_RANGE = (1.0, 10.0)
"""Allowed vertical stretch of the separation ellipsoid."""

_OWNER = "avoid"


def _number(
    name: str,
    value: object,
    allowed: str,
    lo: float,
    hi: float,
    open_lo: bool = False,
    *,
    whole: bool = False,
) -> float:
    """``value`` as a float (an int with ``whole``) in [lo, hi] ((lo, hi] with ``open_lo``),
    else a ConfigError naming the field and ``allowed``."""
    what = "an integer" if whole else "a number"
    try:
        v = whole_number(name, value, owner=_OWNER) if whole else finite_number(name, value)
    except ConfigError:
        raise _bad(name, f"must be {what} in {allowed}, got {value!r}", value, allowed) from None
    if not ((lo < v) if open_lo else (lo <= v)) or not v <= hi:
        raise _bad(name, f"must be in {allowed}, got {v}", v, allowed)
    return v


def _bad(name: str, detail: str, value: object, allowed: str | None) -> ConfigError:
    return ConfigError(detail, field=name, owner=_OWNER, value=value, allowed=allowed)


@owner(_OWNER)
@dataclass(frozen=True)
class AvoidConfig:
    """How the MPC keeps clear of obstacles and other vehicles (TOML table ``[avoid]``).

    Parameters
    ----------
    enabled : bool
        Obstacle and separation rows in the MPC's QP; False: the paper's MPC, which sees no
        obstacle (the same world then shows what it would hit).
    margin_m : float
        Clearance kept beyond the vehicle's bounding radius [m], in [0, 10]: each obstacle is
        inflated by radius + margin_m.
    obstacle_rows : int
        The nearest obstacles constrained per prediction step, in [0, 32].
    neighbour_rows : int
        The nearest other vehicles constrained per prediction step, in [0, 32].
    penalty : float
        Exact-penalty weight on the rows' slack, in (0, 1e8] [cost per metre of violation].
        The soft rows give the hard rows' solution whenever that exists and the penalty
        exceeds the rows' Lagrange multipliers (the cost's sensitivity to moving a row by one
        metre); with the default 1e4 against the paper's weights this is the case by orders
        of magnitude.
    right_hand_deg : float
        The buffered Voronoi cells' right-hand rule [deg], in [0, 45]: every vehicle turns its
        separating normals by this angle about world z, so that vehicles meeting head-on pass
        on their right instead of stopping (deadlock breaking in symmetric swaps).
    separation_m : float or None
        Least distance between two vehicles' centres [m], in (0, 100]; None: the sum of the two
        bounding radii plus margin_m.
    vertical_scale : float
        The separation as an ellipsoid stretched this many times along z, in [1, 10]: two
        vehicles one above the other keep vertical_scale x the separation, for the rotor
        downwash a vehicle beneath meets. 2.5 is the Crazyswarm's ellipsoid (radii 0.12,
        0.12, 0.3 m: Preiss, Hoenig, Sukhatme and Ayanian, ICRA 2017); the default 1 is a
        sphere (with 2.5, an 8-vehicle swap to held goals needed 1.6 m of slack; on the 1 m/s
        lines of ``swap4`` / ``swap8`` both fly without). The downwash force itself is not
        simulated.
    """

    enabled: bool = declare(True, doc="obstacle and separation rows in the MPC's QP", kind="bool")
    margin_m: float = declare(
        0.1, doc="clearance kept beyond the vehicle's bounding radius", unit="m", range="[0, 10]"
    )
    obstacle_rows: int = declare(
        4, doc="nearest obstacles constrained per prediction step", kind="int", range="[0, 32]"
    )
    neighbour_rows: int = declare(
        4, doc="nearest other vehicles constrained per prediction step", kind="int", range="[0, 32]"
    )
    penalty: float = declare(
        1e4, doc="exact-penalty weight on the rows' slack (per metre)", range="(0, 1e8]"
    )
    right_hand_deg: float = declare(
        10.0,
        doc="turn of the separating normals about z (right-hand rule, breaks deadlocks)",
        unit="deg",
        range="[0, 45]",
    )
    separation_m: float | None = declare(
        None,
        doc="least centre distance between vehicles (default: the two bounding radii + margin)",
        unit="m",
        range="(0, 100] or unset",
    )

    vertical_scale: float = declare(
        1.0,
        doc="vertical stretch of the separation ellipsoid (downwash; Crazyswarm: 0.3 / 0.12)",
        range="[1, 10]",
    )

    def __post_init__(self) -> None:
        s = object.__setattr__
        if not isinstance(self.enabled, bool):
            raise _bad(
                "enabled", f"must be true or false, got {self.enabled!r}", self.enabled, None
            )
        lo, hi = MARGIN_RANGE
        s(self, "margin_m", _number("margin_m", self.margin_m, f"[{lo:g}, {hi:g}] m", lo, hi))
        for name in ("obstacle_rows", "neighbour_rows"):
            lo, hi = ROWS_RANGE
            s(self, name, _number(name, getattr(self, name), f"[{lo}, {hi}]", lo, hi, whole=True))
        allowed = f"(0, {PENALTY_MAX:g}]"
        s(
            self,
            "penalty",
            _number("penalty", self.penalty, allowed, 0.0, PENALTY_MAX, open_lo=True),
        )
        lo, hi = RIGHT_HAND_RANGE
        allowed = f"[{lo:g}, {hi:g}] deg"
        s(self, "right_hand_deg", _number("right_hand_deg", self.right_hand_deg, allowed, lo, hi))
        if self.separation_m is not None:
            allowed = f"(0, {SEPARATION_MAX:g}] m"
            sep = _number("separation_m", self.separation_m, allowed, 0.0, SEPARATION_MAX, True)
            s(self, "separation_m", sep)
        lo, hi = VERTICAL_RANGE
        allowed = f"[{lo:g}, {hi:g}]"
        s(self, "vertical_scale", _number("vertical_scale", self.vertical_scale, allowed, lo, hi))

    @property
    def position_rows(self) -> int:
        """Rows per prediction step the MPC needs: obstacle_rows + neighbour_rows, 0 when off
        (the ``position_rows`` of :class:`~quadmpc.mpc.controller.MPC`)."""
        return self.obstacle_rows + self.neighbour_rows if self.enabled else 0

    def separation(self, radius_own: float, radius_other: float) -> float:
        """The centre distance kept between two vehicles [m]: separation_m, or (None) the two
        bounding radii plus margin_m."""
        if self.separation_m is not None:
            return self.separation_m
        return radius_own + radius_other + self.margin_m
