"""References with their derivatives (sim/run/scenarios.py: ``setpoint(t)``), checked against
finite differences of the positions the references give."""

import numpy as np
import pytest

from quadmpc.sim.run.scenarios import ABRUPT_STEPS, Helix, Pulse, Steps, Waypoints

H = 1e-5


def _central(f, t: np.ndarray) -> np.ndarray:
    return (f(t + H) - f(t - H)) / (2 * H)


@pytest.mark.parametrize("printed", [False, True])
def test_helix_derivatives_are_those_of_its_positions(printed):
    hx = Helix(radius=2.5, omega=0.3, climb=-0.2, z0=4.0, printed=printed)
    t = np.linspace(0.0, 40.0, 81)
    sp = hx.setpoint(t)
    np.testing.assert_array_equal(sp.position, hx(t))
    np.testing.assert_allclose(sp.velocity, _central(hx, t), atol=1e-8)
    vel = lambda s: hx.setpoint(s).velocity  # noqa: E731
    np.testing.assert_allclose(sp.acceleration, _central(vel, t), atol=1e-8)
    # on the circle the acceleration points at the axis with R w^2 (centripetal)
    if not printed:
        np.testing.assert_allclose(np.linalg.norm(sp.acceleration, axis=1), 2.5 * 0.3**2)


def test_waypoint_velocity_is_the_slope_of_each_line():
    wp = Waypoints(((1.0, (0.0, 0.0, 1.0)), (3.0, (2.0, -4.0, 1.0)), (4.0, (2.0, -4.0, 3.0))))
    t = np.array([0.0, 1.5, 2.9, 3.2, 3.99, 5.0])
    sp = wp.setpoint(t)
    np.testing.assert_allclose(sp.velocity, _central(wp, t), atol=1e-8)  # inside the segments
    np.testing.assert_array_equal(sp.acceleration, 0.0)
    np.testing.assert_array_equal(sp.position, wp(t))
    # at a waypoint: the segment that starts there; at the last one and after: at rest
    np.testing.assert_allclose(
        wp.setpoint([1.0, 3.0, 4.0]).velocity, [[1, -2, 0], [0, 0, 2], [0] * 3]
    )
    np.testing.assert_array_equal(
        Waypoints(((0.0, (1.0, 2.0, 3.0)),)).setpoint([0, 1]).velocity, 0.0
    )


@pytest.mark.parametrize("ref", [ABRUPT_STEPS, Pulse(), Steps(((0.0, (0.0, 0.0, 1.0)),))])
def test_a_held_command_carries_no_derivatives(ref):
    t = np.linspace(0.0, 50.0, 1001)
    sp = ref.setpoint(t)
    assert sp.position.shape == sp.velocity.shape == sp.acceleration.shape == (t.size, 3)
    np.testing.assert_array_equal(sp.position, ref(t))
    np.testing.assert_array_equal(sp.velocity, 0.0)
    np.testing.assert_array_equal(sp.acceleration, 0.0)
    # ... which is the finite difference everywhere but at the jumps
    jumps = np.any(ref(t + H) != ref(t - H), axis=1)
    np.testing.assert_array_equal(_central(ref, t)[~jumps], 0.0)
