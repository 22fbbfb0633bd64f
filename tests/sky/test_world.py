"""The world of the shared sky read from a scenario file's tables (quadmpc.sim.sky.world):
what it builds, and every bad input refused in one line that names the key."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadmpc.errors import ConfigError
from quadmpc.mpc import obstacles as ob
from quadmpc.sim.run.scenarios import Steps, Waypoints
from quadmpc.sim.sky.mjcf import bounding_radius
from quadmpc.sim.sky.world import (
    FIELD_TRIES,
    MAX_SIZE,
    Gate,
    Obstacle,
    World,
    parse_world,
)


def make_reference(table: dict, path: str) -> Waypoints:
    """A stand-in for the scenario file's reader: waypoints only."""
    if set(table) != {"kind", "waypoints"} or table["kind"] != "waypoints":
        raise ConfigError(f"{path}: this test reads waypoints only")
    return Waypoints(tuple((p["t"], tuple(p["position"])) for p in table["waypoints"]))


def parse(doc: dict) -> World | None:
    return parse_world(doc, make_reference, None)


R = bounding_radius("quadrotor")
TWO = {
    "vehicles": [
        {"name": "a", "start": [0, 0, 1], "goal": [5, 0, 1]},
        {"name": "b", "start": [0, 2, 1], "goal": [5, 2, 1]},
    ]
}


def test_no_world_keys_is_none() -> None:
    assert parse({"duration": 5.0, "mpc": {"N": 40}}) is None


def test_obstacles_gates_vehicles_are_read() -> None:
    w = parse(
        {
            **TWO,
            "world": {"ground": True},
            "obstacles": [
                {"kind": "box", "position": [3, 1, 1], "size": [0.2, 0.3, 1], "name": "wall"},
                {"kind": "cylinder", "position": [3, 5, 1], "radius": 0.4, "height": 2},
                {"kind": "sphere", "position": [3, -4, 1], "radius": 0.5, "yaw_deg": 30},
            ],
            "gates": [{"position": [8, 0, 1.5], "width": 1.2, "height": 0.8, "name": "g"}],
            "avoid": {"margin_m": 0.2, "enabled": False},
        }
    )
    assert w is not None
    assert w.ground and not w.avoid.enabled and w.avoid.margin_m == 0.2
    assert [o.name for o in w.obstacles] == ["wall", "obstacle1", "obstacle2"]
    assert w.obstacles[1].size == (0.4, 1.0)  # radius, half height
    assert [v.name for v in w.vehicles] == ["a", "b"]
    assert isinstance(w.vehicles[0].reference, Steps)
    np.testing.assert_array_equal(w.vehicles[1].goal(7.0), [5, 2, 1])
    assert len(w.parts()) == 3 + 4 and len(w.shapes()) == 7
    assert isinstance(w.shapes()[1], ob.Cylinder)


def test_a_reference_table_goes_through_the_reader() -> None:
    ref = {"kind": "waypoints", "waypoints": [{"t": 0, "position": [0, 0, 1]}]}
    ref["waypoints"].append({"t": 4, "position": [4, 0, 1]})
    w = parse({"vehicles": [{"name": "a", "start": [0, 0, 1], "reference": ref}]})
    assert w is not None
    np.testing.assert_allclose(w.vehicles[0].goal(10.0), [4, 0, 1])


def test_gate_parts_frame_the_opening() -> None:
    """The four bars leave exactly the width x height opening about the gate's centre, in the
    gate's plane (turned by its yaw): the centre is clear by half the smaller side, points just
    inside the opening's edge are outside every bar, points just beyond it are inside one."""
    g = Gate((2.0, 1.0, 1.5), yaw_deg=90.0, width=1.2, height=0.8, bar=0.1, name="g")
    parts = g.parts()
    assert [p.name for p in parts] == ["g.top", "g.bottom", "g.left", "g.right"]
    c = np.array(g.position)
    across = np.array([-1.0, 0.0, 0.0])  # the gate's y axis, yawed 90 deg: world -x
    up = np.array([0.0, 0.0, 1.0])
    d = min(p.distance(c) for p in parts)
    assert d == pytest.approx(0.4)
    for e in (0.599, -0.599):
        assert min(p.distance(c + e * across) for p in parts) > 0
    for e in (0.601, -0.601):
        assert min(p.distance(c + e * across) for p in parts) < 0
    assert min(p.distance(c + 0.399 * up) for p in parts) > 0
    assert min(p.distance(c + 0.401 * up) for p in parts) < 0
    # and the shapes agree with mpc.obstacles' signed distance
    pts = c + np.random.default_rng(1).normal(scale=0.8, size=(50, 3))
    for p in parts:
        np.testing.assert_allclose(
            [p.distance(q) for q in pts], ob.signed_distance(p.shape(), pts), atol=1e-12
        )


def test_swap_puts_vehicles_on_a_circle_flying_to_the_antipode() -> None:
    w = parse({"world": {"swap": {"count": 4, "radius": 3.0, "altitude": 1.5}}})
    assert w is not None and len(w.vehicles) == 4
    for v in w.vehicles:
        assert math.hypot(v.start[0], v.start[1]) == pytest.approx(3.0)
        np.testing.assert_allclose(v.goal(1.0), [-v.start[0], -v.start[1], 1.5], atol=1e-12)


def test_swap_with_a_speed_moves_along_the_diameter() -> None:
    w = parse({"world": {"swap": {"count": 2, "radius": 2.0, "altitude": 1.0, "speed": 0.5}}})
    assert w is not None
    v = w.vehicles[1]  # from (-2, 0, 1) to (2, 0, 1) in 4 / 0.5 = 8 s
    want = [[-2, 0, 1], [0, 0, 1], [2, 0, 1], [2, 0, 1]]
    np.testing.assert_allclose(v.reference(np.array([0.0, 4.0, 8.0, 9.0])), want, atol=1e-12)


def test_random_field_is_drawn_from_the_seed_and_keeps_clear() -> None:
    doc = {
        **TWO,
        "world": {
            "field": {
                "count": 15,
                "seed": 7,
                "low": [0, -2],
                "high": [5, 4],
                "radius": [0.1, 0.3],
                "height": 2.5,
            }
        },
    }
    w1, w2 = parse(doc), parse(doc)
    assert w1 is not None and w2 is not None
    assert w1.obstacles == w2.obstacles and len(w1.obstacles) == 15
    doc["world"]["field"]["seed"] = 8
    w3 = parse(doc)
    assert w3 is not None and w3.obstacles != w1.obstacles
    for o in w1.obstacles:
        assert o.kind == "cylinder" and 0.1 <= o.size[0] <= 0.3 and o.position[2] == 1.25
        for v in w1.vehicles:
            for p in (v.start, v.goal(10.0)):
                assert o.distance(p) >= R + w1.avoid.margin_m


def test_to_tables_reads_back() -> None:
    w = parse(
        {
            **TWO,
            "world": {"ground": True},
            "obstacles": [{"kind": "cylinder", "position": [3, 5, 1], "radius": 0.4, "height": 2}],
            "gates": [{"position": [8, 0, 1.5], "name": "g"}],
            "avoid": {"separation_m": 1.0},
        }
    )
    assert w is not None
    assert parse(w.to_tables()) == w


BAD = [
    ({"obstacles": [{"kind": "cylinder", "position": [3, 9, 1], "radius": -1, "height": 1}]},
     r"^obstacles\[0\]\.radius must be in \(0, 100\] m, got -1$"),
    ({"obstacles": [{}, {}, {"kind": "sphere", "position": [9, 9, 1], "radius": 1e3}]},
     r"^obstacles\[0\]\.kind must be one of box, cylinder, sphere, got None$"),
    ({"obstacles": [{"kind": "sphere", "position": [9, 9, 1], "radius": 1e3}]},
     rf"^obstacles\[0\]\.radius must be in \(0, {MAX_SIZE:g}\] m, got 1000.0$"),
    ({"obstacles": [{"kind": "box", "position": [9, 9, 1], "size": [1, float("nan"), 1]}]},
     r"^obstacles\[0\]\.size\[1\] must be a finite number \[m\], got nan$"),
    ({"obstacles": [{"kind": "box", "position": [9, 9, 1], "size": [1, 1]}]},
     r"^obstacles\[0\]\.size of a box must be 3 numbers \[m\], got \[1, 1\]$"),
    ({"obstacles": [{"kind": "box", "position": [9, float("inf"), 1], "size": [1, 1, 1]}]},
     r"^obstacles\[0\]\.position\[1\] must be a finite number \[m\], got inf$"),
    ({"obstacles": [{"kind": "box", "position": [9, 9, 1], "size": [1, 1, 1], "colour": 1}]},
     r"^obstacles\[0\]\.colour is not a key of obstacles\[0\] \(allowed: kind, position"),
    ({"obstacles": [{"kind": "box", "position": [9, 9, 1], "radius": 1}]},
     r"^obstacles\[0\]\.radius applies to a cylinder or a sphere"),
    ({"obstacles": [{"kind": "cylinder", "position": [9, 9, 1], "radius": 1}]},
     r"^obstacles\[0\]\.height is missing"),
    ({"obstacles": [{"kind": "cone", "position": [9, 9, 1]}]},
     r"^obstacles\[0\]\.kind must be one of box, cylinder, sphere, got 'cone'$"),
    ({"obstacles": [{"kind": "box", "position": [9, 9, 1], "size": [1, 1, 1], "yaw_deg": 400}]},
     r"^obstacles\[0\]\.yaw_deg must be in \[-360, 360\] deg, got 400$"),
    ({"obstacles": {"kind": "box"}}, r"^obstacles must be an array of tables"),
    ({"gates": [{"position": [9, 9, 1], "width": 0}]},
     r"^gates\[0\]\.width must be in \(0, 100\] m, got 0$"),
    ({"gates": [{"position": [9, 9, 1], "depth": 1}]}, r"^gates\[0\]\.depth is not a key"),
    ({"world": {"sky": 1}}, r"^world\.sky is not a key of world \(allowed: ground, field, swap\)$"),
    ({"world": {"ground": 1}}, r"^world\.ground must be true or false, got 1$"),
    ({"world": {"swap": {"count": 1, "radius": 3}}},
     r"^world\.swap\.count must be a whole number in \[2, 64\], got 1$"),
    ({"world": {"swap": {"count": 4, "radius": 3, "velocity": 1}}},
     r"^world\.swap\.velocity is not a key of world\.swap \(allowed: count, radius, altitude"),
    ({"world": {"swap": {"count": 4, "radius": 3, "speed": 0}}},
     r"^world\.swap\.speed must be in \(0, 100\] m/s, got 0$"),
    ({"world": {"swap": {"count": 4, "radius": -3}}},
     r"^world\.swap\.radius must be in \(0, 100\] m, got -3$"),
    ({"world": {"field": {"count": 3, "low": [0, 0], "high": [0, 5]}}},
     r"^world\.field\.high\[0\] must exceed low\[0\] = 0 m"),
    ({"world": {"field": {"count": 3, "low": [0, 0], "high": [4, 4], "radius": [0.5, 0.2]}}},
     r"^world\.field\.radius\[1\] must be >= radius\[0\] = 0.5 m, got 0.2$"),
    ({"avoid": {"margin": 1}},
     r"^avoid\.margin is not a key of avoid \(allowed: enabled, margin_m"),
    ({"avoid": {"margin_m": -1}}, r"^avoid\.margin_m must be in \[0, 10\] m"),
    ({"vehicles": [{"name": "a", "start": [0, 0, 1]}]},
     r"^vehicles\[0\] needs either goal \(\[x, y, z\] m, held from t = 0\) or a reference table$"),
    ({"vehicles": [{"name": "a", "start": [0, 0], "goal": [1, 1, 1]}]},
     r"^vehicles\[0\]\.start must be 3 finite numbers \[m\], got \[0, 0\]$"),
    ({"vehicles": [{"name": "a", "start": [0, 0, 1], "goal": [1, 1, 1], "mass": 2}]},
     r"^vehicles\[0\]\.mass is not a key of vehicles\[0\]"),
    ({"vehicles": [{"name": "ground", "start": [0, 0, 1], "goal": [1, 1, 1]}]},
     r"^vehicles\[0\]\.name must not be 'ground'"),
    ({"vehicles": [{"name": "a", "start": [0, 0, 1], "goal": [1, 1, 1]}] * 2},
     r"^vehicles\[1\]\.name 'a' is already the name of vehicles\[0\]$"),
    ({"vehicles": []}, r"^vehicles must hold 1 to 64 vehicles, got 0$"),
    ({**TWO, "world": {"swap": {"count": 2, "radius": 2}}}, r"^world\.swap and vehicles are two"),
    # the world against the vehicles: a start or goal inside a grown obstacle, a start inside
    # another vehicle, a start in the ground
    ({**TWO, "obstacles": [{"kind": "sphere", "position": [0, 0, 1], "radius": 0.2}]},
     r"^vehicles\[0\]\.start lies within obstacles\[0\] 'obstacle0' grown by the vehicle's "
     r"bounding radius 0.354 m \+ margin 0.1 m$"),
    ({**TWO, "obstacles": [{"kind": "box", "position": [5, 2.5, 1], "size": [1, 0.1, 1]}]},
     r"^vehicles\[1\]\.goal lies within obstacles\[0\]"),
    ({**TWO, "gates": [{"position": [5.1, 0, 1], "width": 0.6, "name": "g"}]},
     r"^vehicles\[0\]\.goal lies within gates\[0\] 'g' \((top|bottom|left|right)\)"),
    ({"vehicles": [{"name": "a", "start": [0, 0, 1], "goal": [5, 0, 1]},
                   {"name": "b", "start": [0.5, 0.3, 1], "goal": [5, 2, 1]}]},
     r"^vehicles\[1\]\.start is 0.583 m from vehicles\[0\]'s start, within the separation "
     r"0.808 m$"),
    ({**TWO, "world": {"ground": True}, "vehicles": [
        {"name": "a", "start": [0, 0, 0.2], "goal": [5, 0, 1]}]},
     r"^vehicles\[0\]\.start z = 0.2 m is below the ground plus the vehicle's bounding radius"),
    ({**TWO, "world": {"ground": True}, "vehicles": [
        {"name": "a", "start": [0, 0, 1], "goal": [5, 0, 0.1]}]},
     r"^vehicles\[0\]\.goal z = 0.1 m is below the ground plus the vehicle's bounding radius"),
    ({**TWO, "world": {"field": {"count": 400, "low": [0, -1], "high": [5, 3],
                                 "radius": [0.3, 0.5]}}},
     rf"^world\.field no draw of 400 cylinders in {FIELD_TRIES} tries keeps clear"),
]  # fmt: skip


@pytest.mark.parametrize(("doc", "match"), BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_input_is_one_line_naming_the_key(doc: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as exc:
        parse(doc)
    assert "\n" not in str(exc.value)


def test_obstacle_dataclass_checks_itself() -> None:
    with pytest.raises(ConfigError, match=r"^size\[2\] must be in \(0, 100\] m, got 0$"):
        Obstacle("box", (0, 0, 0), (1, 1, 0))
    with pytest.raises(ConfigError, match=r"^obstacles\[1\]\.name 'x' is already the name"):
        World(obstacles=(Obstacle("sphere", (0, 0, 0), (1,), name="x"),) * 2)


@pytest.mark.parametrize(
    ("at", "match"),
    [
        ([0.0, 0.0, 1.5], r"^initial_position lies within obstacles\[0\] 'blocker' grown by"),
        ([5.0, 0.0, 1.5], r"^reference \(its goal, the end\) lies within obstacles\[0\] 'blocker'"),
    ],
    ids=["start", "goal"],
)
def test_the_scenarios_own_vehicle_is_named_by_the_keys_the_user_wrote(at, match) -> None:
    """A scenario without [[vehicles]] flies one vehicle from ``initial_position`` along its
    ``reference``: an obstacle over either names that key (not a made-up ``.start``/``.goal``)."""
    import quadmpc

    doc = {
        "duration": 6.0,
        "initial_position": [0.0, 0.0, 1.5],
        "reference": {"shape": "waypoints", "waypoints": [
            {"t": 0.0, "position": [0.0, 0.0, 1.5]}, {"t": 5.0, "position": [5.0, 0.0, 1.5]}]},
        "run": {"mode": "full"},
        "obstacles": [{"kind": "sphere", "name": "blocker", "position": at, "radius": 0.3}],
    }  # fmt: skip
    with pytest.raises(ConfigError, match=match) as exc:
        quadmpc.run(doc)
    assert "\n" not in str(exc.value)
