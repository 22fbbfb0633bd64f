"""What the vehicles of the shared sky know of each other (quadmpc.sim.sky.run): each one's
plan shifted one sample and moved to where it is, and the position rows built from those: two
vehicles' separating half-spaces are one plane (opposite normals, the separation between them);
and the combinations a world cannot fly, refused in one line."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from quadmpc.errors import ConfigError
from quadmpc.mpc import obstacles as ob
from quadmpc.mpc.avoid import AvoidConfig
from quadmpc.mpc.config import MPCConfig
from quadmpc.sim.conditions.bundle import Conditions
from quadmpc.sim.conditions.wind import WindConfig
from quadmpc.sim.run.cascade import run
from quadmpc.sim.run.scenarios import Scenario
from quadmpc.sim.run.settings import RunSettings
from quadmpc.sim.sky.run import REFUSED, halfspaces, shared_plan
from quadmpc.sim.sky.world import Obstacle, SkyVehicle, World, held

N = 12


def test_a_shared_plan_is_the_last_one_shifted_and_moved_to_the_vehicle() -> None:
    y = np.cumsum(np.ones((N, 3)), axis=0)  # y(k|k-1) .. y(k+N-1|k-1)
    p = np.array([1.5, 0.5, 1.0])  # where the vehicle is at t_k (y(k|k-1) = [1, 1, 1])
    v = SimpleNamespace(plant=SimpleNamespace(position=lambda: p), plan_prev=y)
    s = shared_plan(v, N)  # type: ignore[arg-type]
    np.testing.assert_allclose(s[:-1], y[1:] + (p - y[0]))
    np.testing.assert_allclose(s[-1], y[-1] + (p - y[0]))
    v.plan_prev = None  # before the first plan: the position held
    np.testing.assert_array_equal(shared_plan(v, N), np.tile(p, (N, 1)))  # type: ignore[arg-type]


@pytest.mark.parametrize("right_hand_deg", [0.0, 10.0])
def test_two_vehicles_separating_rows_are_one_plane(right_hand_deg: float) -> None:
    avoid = AvoidConfig(obstacle_rows=2, neighbour_rows=1, right_hand_deg=right_hand_deg)
    world = World(obstacles=(Obstacle("sphere", (0.0, 5.0, 1.0), (0.5,), name="s"),), avoid=avoid)
    rng = np.random.default_rng(3)
    plans = [rng.normal(size=(N, 3)), rng.normal(size=(N, 3)) + 2.0]
    radii = np.array([0.35, 0.2])
    dist = 0.35 + 0.2 + avoid.margin_m  # the pair's: its two radii and the margin
    A0, b0 = halfspaces(world, world.shapes(), plans, radii, 0)
    A1, b1 = halfspaces(world, world.shapes(), plans, radii, 1)
    assert A0.shape == (N, 3, 3) and b0.shape == (N, 3)
    a0, a1 = A0[:, 2], A1[:, 2]  # the neighbour rows follow the obstacle rows
    np.testing.assert_allclose(a0, -a1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(a0, axis=1), 1.0)
    np.testing.assert_allclose(b0[:, 2] + b1[:, 2], -dist, atol=1e-12)  # the gap between them
    # the obstacle rows: the sphere grown by radius + margin is outside each one
    for A, b, r in ((A0, b0, 0.35), (A1, b1, 0.2)):
        grown = 0.5 + r + avoid.margin_m
        for j in range(N):
            a, bb = A[j, 0], b[j, 0]
            assert a @ np.array([0.0, 5.0, 1.0]) - np.linalg.norm(a) * grown >= bb - 1e-9
        assert np.all(A[:, 1] == 0) and np.all(b[:, 1] == ob.FREE)  # one obstacle, two rows


def _world_scenario(**kw: object) -> Scenario:
    w = World(vehicles=(SkyVehicle("a", "quadrotor", (0.0, 0.0, 1.0), held((1.0, 0.0, 1.0))),))
    base = dict(name="w", duration=1.0, r0=(0.0, 0.0, 1.0), reference=held((1.0, 0.0, 1.0)),
                mpc=MPCConfig(N=20), world=w)  # fmt: skip
    base.update(kw)
    return Scenario(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("scenario", "settings", "what"),
    [
        (_world_scenario(), RunSettings(mode="ideal"), "mode = 'ideal'"),
        (_world_scenario(), RunSettings(controller="px4"), "controller = 'px4'"),
        (
            _world_scenario(conditions=Conditions(wind=WindConfig(mean=(1.0, 0.0, 0.0)))),
            RunSettings(),
            "[wind]",
        ),
    ],
)
def test_what_a_world_cannot_fly_is_refused(
    scenario: Scenario, settings: RunSettings, what: str
) -> None:
    with pytest.raises(ConfigError) as exc:
        run(scenario, settings)
    text = str(exc.value)
    assert text.startswith(REFUSED) and text.endswith(f"this one has {what}")
    assert "\n" not in text
