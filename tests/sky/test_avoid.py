"""The MPC's position rows in the shared sky (quadmpc.sim.sky.run with avoid on): the issue's
"done when" claims, asserted on runs.

- A corridor of cylinders between start and goal: with the rows, no collision and a minimum
  clearance of at least the margin (0.1 m); without them (the paper's MPC), a collision.
- Antipodal swaps of 4 (radius 3 m) and 8 (radius 4 m) vehicles: every vehicle within 0.2 m of
  its goal at the end, no collision, minimum centre distance at least the separation (two
  bounding radii + the margin); without the rows, a collision.
- A gate course (two gates off the straight line) and a command into the ground: with the rows,
  through the openings / above the ground by the margin; without them, a contact.

Choices (for time, on 2 cores): N = 40 (not the paper's 70), M = 10. The swaps fly the thrust
set f_max = 15 N, phi_max = 20 deg: the paper's 10 N / 10 deg for its 1 kg vehicle leaves
f_max cos(phi_max) - m g = 0.04 m/s^2 to climb, so a vehicle that dodges down cannot come back
within minutes (measured: 2 of 8 reach their goals in 20 s)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadmpc.mpc.avoid import AvoidConfig
from quadmpc.mpc.config import MPCConfig
from quadmpc.sim.run.cascade import run
from quadmpc.sim.run.metrics import compute
from quadmpc.sim.run.scenarios import Scenario, Waypoints
from quadmpc.sim.run.settings import RunSettings
from quadmpc.sim.sky.mjcf import bounding_radius
from quadmpc.sim.sky.world import Gate, Obstacle, World, held, parse_world

MARGIN = 0.1
AGILE = MPCConfig(N=40, f_max=15.0, phi_max=math.radians(20.0))


def _corridor(enabled: bool) -> Scenario:
    cyl = [((2.5, 0.3), 0.3), ((4.0, -0.4), 0.35), ((5.5, 0.25), 0.3)]
    obs = tuple(
        Obstacle("cylinder", (x, y, 1.5), (r, 1.5), name=f"pole{i}")
        for i, ((x, y), r) in enumerate(cyl)
    )
    world = World(obstacles=obs, ground=True, avoid=AvoidConfig(enabled=enabled, margin_m=MARGIN))
    return Scenario(
        name="corridor", duration=8.0, r0=(0.0, 0.0, 1.0), reference=held((8.0, 0.0, 1.0)),
        mpc=MPCConfig(N=40), world=world,
    )  # fmt: skip


def _swap(count: int, radius: float, duration: float, enabled: bool = True) -> Scenario:
    doc = {"world": {"swap": {"count": count, "radius": radius, "altitude": 1.5}}}
    doc["avoid"] = {"enabled": enabled, "margin_m": MARGIN}
    world = parse_world(doc, lambda t, p: held((0, 0, 0)), None)
    assert world is not None
    v0 = world.vehicles[0]
    return Scenario(
        name=f"swap{count}", duration=duration, r0=v0.start, reference=v0.reference, mpc=AGILE,
        world=world,
    )  # fmt: skip


def test_corridor_with_rows_keeps_the_margin_and_without_them_hits() -> None:
    on = run(_corridor(True), RunSettings())
    m = compute(on)
    assert on.status == "ok" and m["collision"] is False
    assert m["min_clearance_m"] >= MARGIN
    assert m["time_below_margin_s"] == 0.0
    assert m["reached_goals"] == 1 and m["solver_failures"] == 0
    off = run(_corridor(False), RunSettings())
    assert off.status == "collision"
    assert off.sky.collision.other.startswith("pole")
    assert compute(off)["max_slack_m"] == 0.0  # no rows, no slack


@pytest.mark.parametrize(("count", "radius", "duration"), [(4, 3.0, 10.0), (8, 4.0, 12.0)])
def test_antipodal_swap_reaches_every_goal_apart(
    count: int, radius: float, duration: float
) -> None:
    res = run(_swap(count, radius, duration), RunSettings())
    m = compute(res)
    sep = 2 * bounding_radius("quadrotor") + MARGIN
    assert res.status == "ok" and m["collision"] is False
    assert m["vehicles"] == count
    assert m["reached_goals"] == count and m["max_final_error_m"] <= 0.2
    assert m["min_separation_m"] >= sep
    # every vehicle's own run flew its own MPC without a failed solve
    assert all(int((~r.qp_ok).sum()) == 0 for r in res.sky.runs)
    # the plans keep to their rows within a small slack (measured 0.49 m at most on the 8-swap;
    # with rows on all N = 40 steps, not only the first 2 M = 20, it was 5-19 m)
    assert m["max_slack_m"] < 1.0


def test_antipodal_swap_without_rows_collides() -> None:
    res = run(_swap(4, 3.0, 10.0, enabled=False), RunSettings())
    assert res.status == "collision"
    c = res.sky.collision
    assert c.vehicle in res.sky.names and c.other in res.sky.names and c.other != c.vehicle
    # the contact is where two bounding balls overlap: the centres closer than 2 R at the
    # step that made it (the arrays hold the states before each step: one step of the two
    # vehicles' closing speed, under 1 cm, before)
    assert res.sky.separation.min() <= 2 * bounding_radius("quadrotor") + 0.01
    assert res.sky.separation.min() > 0.0


def _dip(enabled: bool) -> Scenario:
    """A command that dips 0.5 m into the ground and climbs back (its start and goal at
    1 m): the rows keep the vehicle above the ground, the paper's MPC flies into it. The agile
    thrust set: with the paper's a descent cannot be stopped (0.04 m/s^2 upwards)."""
    dip = Waypoints(((0.0, (0.0, 0.0, 1.0)), (2.0, (2.0, 0.0, -0.5)), (4.0, (4.0, 0.0, 1.0))))
    world = World(ground=True, avoid=AvoidConfig(enabled=enabled, margin_m=MARGIN))
    return Scenario(
        name="dip", duration=6.0, r0=(0.0, 0.0, 1.0), reference=dip, mpc=AGILE,
        world=world,
    )  # fmt: skip


def test_the_ground_is_a_row_too() -> None:
    on = run(_dip(True), RunSettings())
    m = compute(on)
    assert on.status == "ok" and m["min_clearance_m"] >= MARGIN
    # the body origin kept radius + margin above z = 0 at the samples, nearly so between them
    assert on.x[:, 4].min() >= bounding_radius("quadrotor") + MARGIN - 0.01
    off = run(_dip(False), RunSettings())
    assert off.status == "collision" and off.sky.collision.other == "ground"


def _gates(enabled: bool) -> Scenario:
    """Two 1.2 m gates 0.3 m either side of a straight ramp (the second turned 20 deg): the
    rows take the vehicle through both openings, the paper's MPC flies the line into a bar."""
    gates = (
        Gate((3.0, 0.3, 1.5), width=1.2, height=1.2, name="g1"),
        Gate((6.0, -0.3, 1.5), yaw_deg=20.0, width=1.2, height=1.2, name="g2"),
    )
    world = World(gates=gates, ground=True, avoid=AvoidConfig(enabled=enabled, margin_m=MARGIN))
    ramp = Waypoints(((0.0, (0.0, 0.0, 1.5)), (8.0, (8.0, 0.0, 1.5))))
    return Scenario(
        name="gates", duration=10.0, r0=(0.0, 0.0, 1.5), reference=ramp, mpc=AGILE, world=world
    )


def test_a_gate_course_through_both_openings() -> None:
    on = run(_gates(True), RunSettings())
    m = compute(on)
    assert on.status == "ok" and m["min_clearance_m"] >= MARGIN
    assert m["reached_goals"] == 1
    # it went through the openings: at each gate's plane, within its opening
    for g in on.sky.world.gates:
        yaw = math.radians(g.yaw_deg)
        n = np.array([math.cos(yaw), math.sin(yaw), 0.0])  # the gate's x axis
        side = (on.pos - np.array(g.position)) @ n
        i = int(np.argmax(side >= 0.0))  # the first step past the plane
        lateral = on.pos[i] - np.array(g.position)
        assert abs(lateral @ np.array([-n[1], n[0], 0.0])) < g.width / 2
        assert abs(lateral[2]) < g.height / 2
    off = run(_gates(False), RunSettings())
    assert off.status == "collision" and off.sky.collision.other.startswith("g")
