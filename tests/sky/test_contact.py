"""Contacts and clearance in the shared sky (quadmpc.sim.sky.run), with the MPC's position rows
off: a vehicle flown straight into a wall ends its run with status collision at the time the
reference brings it there (within the loop's lag), touching the wall; the clearance logged at
every sample lies between the body centre's distance and that minus the bounding radius; the
study engine's row says collision.

N = 40 (not the paper's 70: the runs only need to track a slow ramp) to keep the file short."""

from __future__ import annotations

import numpy as np
import pytest

from quadmpc.mpc import obstacles as ob
from quadmpc.mpc.avoid import AvoidConfig
from quadmpc.mpc.config import MPCConfig
from quadmpc.sim.run.cascade import run
from quadmpc.sim.run.metrics import compute
from quadmpc.sim.run.scenarios import Scenario, Waypoints
from quadmpc.sim.run.settings import RunSettings
from quadmpc.sim.sky.mjcf import bounding_radius
from quadmpc.sim.sky.world import Obstacle, SkyVehicle, World, held
from quadmpc.sim.studies.engine import execute
from quadmpc.sim.studies.spec import RunSpec

SPEED = 1.0  # [m/s] of the ramp
WALL_X = 3.0  # the wall's centre; its face at WALL_X - HALF
HALF = 0.2
FRONT = 0.159099026 + 0.127  # the rotor discs' reach along body x (quadrotor.xml)


def _scenario(duration: float = 6.0) -> Scenario:
    wall = Obstacle("box", (WALL_X, 0.0, 1.0), (HALF, 1.0, 1.0), name="wall")
    world = World(obstacles=(wall,), avoid=AvoidConfig(enabled=False))
    ramp = Waypoints(((0.0, (0.0, 0.0, 1.0)), (6.0, (6.0 * SPEED, 0.0, 1.0))))
    return Scenario(
        name="wall", duration=duration, r0=(0.0, 0.0, 1.0), reference=ramp,
        mpc=MPCConfig(N=40), world=world,
    )  # fmt: skip


@pytest.fixture(scope="module")
def hit():
    return run(_scenario(), RunSettings())


def test_straight_into_a_wall_is_a_collision_at_the_time_the_reference_gets_there(hit) -> None:
    sky = hit.sky
    assert hit.status == "collision"
    assert sky.collision is not None
    assert sky.collision.vehicle == "vehicle" and sky.collision.other == "wall"
    # the reference brings the rotors' front to the wall's face at t_ref; the vehicle follows
    # the ramp with the cascade's lag (well under a second at 1 m/s)
    t_ref = (WALL_X - HALF - FRONT) / SPEED
    assert t_ref < sky.collision.t < t_ref + 1.0
    # the arrays end at the contact, and the vehicle is at the wall there: its front (tilted a
    # little while it accelerates) at the face
    assert hit.t_phys[-1] == pytest.approx(sky.collision.t - hit.dt)
    assert hit.pos[-1, 0] + FRONT == pytest.approx(WALL_X - HALF, abs=0.02)
    assert hit.t[-1] <= sky.collision.t < hit.t[-1] + hit.mpc_config.ts
    m = compute(hit)
    assert m["status"] == "collision" and m["collision"] is True
    assert m["collision_t_s"] == sky.collision.t and m["collision_with"] == "wall"
    assert m["min_clearance_m"] < 0.02 and m["time_below_margin_s"] > 0
    assert m["vehicles"] == 1 and m["min_separation_m"] is None
    assert sky.describe() == f"t = {sky.collision.t:.2f} s: vehicle hit obstacles[0] 'wall'"


def test_clearance_lies_between_the_centre_distance_and_that_minus_the_radius(hit) -> None:
    """The vehicle lies within its bounding ball about the body origin, and its frame box holds
    the origin: so centre distance - R <= clearance <= centre distance, at every sample."""
    sky = hit.sky
    box = sky.world.shapes()[0]
    centre = hit.x[:, 0::2]
    s = ob.signed_distance(box, centre)
    c = sky.clearance[:, 0]
    R = bounding_radius("quadrotor")
    assert c.shape == s.shape == (hit.t.size,)
    assert np.all(c <= s + 1e-9)
    assert np.all(c >= s - R - 1e-9)
    # and it is the geometry of the rotors in front: level flight, so the gap is the centre's
    # distance minus the discs' reach to within the small tilt of the ramp
    assert np.allclose(c, s - FRONT, atol=0.02)


def test_a_study_row_of_a_collision() -> None:
    sc = _scenario()
    row = execute(RunSpec(0, 0, 0, 0, {}, sc, RunSettings()))
    assert row["status"] == "collision"
    assert row["error"].startswith("t = 3.")
    assert row["error"].endswith("vehicle hit obstacles[0] 'wall'")
    assert row["metric.collision_with"] == "wall"


def test_a_clear_run_is_ok() -> None:
    res = run(_scenario(duration=1.5), RunSettings())
    assert res.status == "ok" and res.sky.collision is None
    assert compute(res)["collision"] is False
    assert res.t.size == 30 and res.pos.shape[0] == 1500


def test_one_vehicle_diverging_ends_every_vehicle_there() -> None:
    """A vehicle whose command is 2 km away is outside the plant's 1 km box at the first check
    (the end of the first MPC period): the run ends there for both, and vehicle 0's result
    names the other vehicle and the cause."""
    world = World(
        vehicles=(
            SkyVehicle("a", "quadrotor", (0.0, 0.0, 1.0), held((1.0, 0.0, 1.0))),
            SkyVehicle("b", "quadrotor", (0.0, 3.0, 1.0), held((2000.0, 3.0, 1.0))),
        ),
        avoid=AvoidConfig(enabled=False),
    )
    sc = Scenario(
        name="far", duration=2.0, r0=(0.0, 0.0, 1.0), reference=held((1.0, 0.0, 1.0)),
        mpc=MPCConfig(N=20), world=world,
    )  # fmt: skip
    res = run(sc, RunSettings())
    assert res.status == "diverged"
    assert res.divergence.cause.startswith("vehicle 'b': left the 1000 m box")
    spm = round(res.mpc_config.ts / res.dt)
    for r in res.sky.runs:
        assert r.pos.shape[0] == spm and r.t.size == 1
    assert res.sky.runs[1].status == "diverged" and res.sky.runs[0].divergence is None
