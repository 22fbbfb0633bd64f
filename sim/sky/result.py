"""What a run in the shared sky adds to each vehicle's :class:`~quadmpc.sim.run.result.RunResult`:
the first contact (:class:`Contact`) and the world's own series (:class:`SkyResult`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from quadmpc.sim.sky.world import World


class Contact(NamedTuple):
    """The first contact of a vehicle geom with anything: ``t`` [s] the physics time after the
    step that made it, ``vehicle`` the vehicle's name, ``other`` the obstacle's name (a gate's
    part: ``gate.top`` ...), another vehicle's name, or ``"ground"``."""

    t: float
    vehicle: str
    other: str


@dataclass(frozen=True, eq=False)
class SkyResult:
    """The world's series of one run (every vehicle's).

    Attributes
    ----------
    world : World
        The world flown.
    names : tuple of str
        The vehicles' names, in order (V of them).
    runs : tuple of RunResult
        Each vehicle's own result, its arrays ending where the run ended for all (a contact,
        or any vehicle's divergence, which only the diverged vehicle's result records).
        ``run_sky`` returns vehicle 0's with ``sky`` set and, when another vehicle diverged,
        that divergence (``vehicle 'b': <cause>``); ``runs[0]`` is the same without them.
    t_sample : (K,) array
        The MPC sample times [s] (K samples, up to the run's end).
    clearance : (K, V) array
        Each vehicle's distance to the nearest obstacle or the ground [m] at every sample,
        geom to geom (``mujoco.mj_geomDistance``, capped at its ``distmax``); inf with none.
    separation : (n_phys,) array
        The least centre distance over the pairs of vehicles [m] at every physics step; inf
        for one vehicle.
    slack : (K, V) array
        The MPC's position-row slack (``MPCResult.slack``) [m]; 0 without rows.
    radius : (V,) array
        Each vehicle's bounding radius [m] (:func:`quadmpc.sim.sky.mjcf.bounding_radius`).
    goals : (V, 3) array
        Each vehicle's goal, its reference at the end of the run [m].
    collision : Contact or None
        The contact that ended the run, if one did.
    """

    world: World
    names: tuple[str, ...]
    runs: tuple[Any, ...]
    t_sample: np.ndarray
    clearance: np.ndarray
    separation: np.ndarray
    slack: np.ndarray
    radius: np.ndarray
    goals: np.ndarray
    collision: Contact | None = None

    def describe(self) -> str | None:
        """The collision as one line (``t = 3.21 s: a hit obstacles[2] 'wall'``), or None."""
        c = self.collision
        if c is None:
            return None
        return f"t = {c.t:.2f} s: {c.vehicle} hit {self.world.label(c.other)}"
