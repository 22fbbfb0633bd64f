"""The world's one MuJoCo model (quadmpc.sim.sky.mjcf): each vehicle's MJCF attached under its
name, its geoms colliding with the obstacles, the ground and the other vehicles but never with
themselves; the bounding radius from the MJCF's own numbers."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco
import pytest

from quadmpc.sim.run.vehicle_files import vehicle_files
from quadmpc.sim.sky.mjcf import bounding_radius, build
from quadmpc.sim.sky.world import GROUND, Obstacle, SkyVehicle, World, held


def _vehicles(*starts: tuple[float, float, float]) -> tuple[SkyVehicle, ...]:
    return tuple(
        SkyVehicle(f"v{i}", "quadrotor", s, held((s[0], s[1], s[2]))) for i, s in enumerate(starts)
    )


def _place(sky, d, i, pos):
    j = int(sky.model.body_jntadr[sky.bodies[i]])
    a = int(sky.model.jnt_qposadr[j])
    d.qpos[a : a + 7] = (*pos, 1.0, 0.0, 0.0, 0.0)


def _pairs(sky, d) -> set[tuple[str, str]]:
    return {
        tuple(sorted((sky.geom_owner[int(c.geom1)], sky.geom_owner[int(c.geom2)])))
        for c in d.contact[: d.ncon]
    }


def test_bounding_radius_from_the_mjcf_numbers() -> None:
    """max |geom centre| + geom bound, from the file's own numbers: the rotor discs (cylinders
    of radius r, half height h at the rotor sites) reach farthest, |p| + sqrt(r^2 + h^2)."""
    root = ET.parse(vehicle_files("quadrotor")[0]).getroot()
    rotor = next(d for d in root.iter("default") if d.get("class") == "rotor")
    r, h = (float(x) for x in rotor.find("geom").get("size").split())
    far = 0.0
    for g in root.iter("geom"):
        if (g.get("name") or "").startswith("rotor"):
            x, y, z = (float(c) for c in g.get("pos").split())
            far = max(far, math.sqrt(x * x + y * y + z * z) + math.hypot(r, h))
    assert bounding_radius("quadrotor") == pytest.approx(far, abs=1e-9)
    assert 0.3 < far < 0.4


def test_vehicles_collide_with_obstacles_ground_and_each_other_not_themselves() -> None:
    world = World(obstacles=(Obstacle("box", (0.0, 0.0, 1.0), (0.1, 0.1, 0.1), name="crate"),),
                  ground=True)  # fmt: skip
    vs = _vehicles((5.0, 0.0, 1.0), (10.0, 0.0, 1.0), (20.0, 0.0, 1.0))
    sky = build(world, vs, timestep=0.002)
    m = sky.model
    assert m.opt.timestep == 0.002
    assert sky.names == ("v0", "v1", "v2")
    assert {sky.geom_owner[g] for g in sky.obstacle_geoms} == {"crate", GROUND}
    d = mujoco.MjData(m)
    # apart, in the air: no contact at all, though each vehicle's own geoms overlap (the
    # arms pass through the frame)
    mujoco.mj_forward(m, d)
    assert d.ncon == 0
    # v0 on the crate, v1 into v2, nobody on the ground
    _place(sky, d, 0, (0.0, 0.0, 1.1))
    _place(sky, d, 1, (20.2, 0.0, 1.0))
    mujoco.mj_forward(m, d)
    assert _pairs(sky, d) == {("crate", "v0"), ("v1", "v2")}
    # v2 down on the ground
    _place(sky, d, 1, (10.0, 0.0, 1.0))
    _place(sky, d, 2, (20.0, 0.0, 0.01))
    mujoco.mj_forward(m, d)
    assert _pairs(sky, d) == {("crate", "v0"), (GROUND, "v2")}


def test_each_vehicle_keeps_its_own_actuators_and_mass() -> None:
    sky = build(World(), _vehicles((0.0, 0.0, 1.0), (3.0, 0.0, 1.0)))
    m = sky.model
    one = mujoco.MjModel.from_xml_path(str(vehicle_files("quadrotor")[0]))
    assert m.nu == 2 * one.nu
    assert m.opt.timestep == one.opt.timestep and m.opt.integrator == one.opt.integrator
    for b in sky.bodies:
        assert m.body_mass[b] == one.body_mass[1]
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in range(m.nu)]
    assert names[:4] == ["v0/thrust1", "v0/thrust2", "v0/thrust3", "v0/thrust4"]
    assert names[4:] == ["v1/thrust1", "v1/thrust2", "v1/thrust3", "v1/thrust4"]
