"""Closed loop on the paper's plant (eq. 1, exact double integrator) with each thrust set:
how far the commanded tilt gets on the abrupt run's single-axis x step, and how fast the pulse
rises, for the square pyramid, more facets, the circumscribed pyramid and the exact cone."""

import math

import numpy as np
import pytest

from quadmpc.sim.run import scenarios
from quadmpc.sim.run.double_integrator import simulate

# make test, not make test-fast: closed-loop runs of whole scenarios
pytestmark = pytest.mark.slow

PHI = math.radians(12.0)  # the abrupt run's phi_max (decision 10)
F_MAX, F_MIN = 13.0, 2.0


def tilt(thrust: np.ndarray) -> np.ndarray:
    """Tilt of each commanded thrust from the vertical [rad]."""
    return np.arctan2(np.hypot(thrust[:, 0], thrust[:, 1]), thrust[:, 2])


@pytest.fixture(scope="module")
def abrupt_runs():
    sc = scenarios.get("abrupt")
    assert math.isclose(sc.mpc.phi_max, PHI) and sc.mpc.f_max == F_MAX and sc.mpc.f_min == F_MIN
    runs = {}
    for key, kw in {
        "square": {},
        "16": {"facets": 16},
        "circ4": {"constraint": "circumscribed"},
        "cone": {"constraint": "cone"},
        "cone-margin2": {"constraint": "cone", "tilt_margin_deg": 2.0},
        "16-margin2": {"facets": 16, "tilt_margin_deg": 2.0},
    }.items():
        run = simulate(sc.with_mpc(**kw))
        assert run.ok.all(), key
        runs[key] = run
    return runs


def x_step(run) -> np.ndarray:
    """Samples of the single-axis x step, 10 s <= t < 20 s."""
    return (run.t >= 10.0) & (run.t < 20.0)


def test_cone_reaches_phi_max_on_the_x_step_and_never_exceeds_it(abrupt_runs):
    run = abrupt_runs["cone"]
    th = tilt(run.thrust)
    assert th[x_step(run)].max() >= PHI - math.radians(0.01)
    assert th.max() <= PHI + 1e-6
    mag = np.linalg.norm(run.thrust, axis=1)
    assert mag.max() <= F_MAX + 1e-6
    assert run.thrust[:, 2].min() >= F_MIN - 1e-6 and mag.min() >= F_MIN - 1e-6
    # the disturbance phase (30 s on) drives f_z down to its bound, as with the pyramid
    assert run.thrust[:, 2].min() <= F_MIN + 1e-6


def test_square_pyramid_gets_only_about_8_5_deg_on_the_x_step(abrupt_runs):
    """Along one axis the inscribed square allows atan(tan(12 deg) cos(45 deg)) = 8.55 deg."""
    top = math.degrees(tilt(abrupt_runs["square"].thrust)[x_step(abrupt_runs["square"])].max())
    assert 8.0 < top < 9.0
    assert top <= math.degrees(math.atan(math.tan(PHI) * math.cos(math.pi / 4))) + 1e-6


def test_sixteen_facets_get_close_to_phi_max(abrupt_runs):
    run = abrupt_runs["16"]
    th = tilt(run.thrust)
    assert math.degrees(th[x_step(run)].max()) >= 11.7
    assert th.max() <= PHI + 1e-9  # still inscribed


def test_circumscribed_pyramid_exceeds_phi_max_up_to_its_corner(abrupt_runs):
    run = abrupt_runs["circ4"]
    th = tilt(run.thrust)
    corner = math.atan(math.tan(PHI) / math.cos(math.pi / 4))  # 16.73 deg
    assert th.max() > PHI + math.radians(1.0)
    assert th.max() <= corner + 1e-6
    # the magnitude stays within f_max: f_z is capped at f_max cos(corner tilt)
    assert np.linalg.norm(run.thrust, axis=1).max() <= F_MAX + 1e-6


@pytest.mark.parametrize("key", ["cone-margin2", "16-margin2"])
def test_tilt_margin_caps_the_commanded_tilt(abrupt_runs, key):
    run = abrupt_runs[key]
    th = tilt(run.thrust)
    assert th.max() <= PHI - math.radians(2.0) + 1e-6
    if key.startswith("cone"):  # the margin, not something else, is what limits it
        assert th[x_step(run)].max() >= PHI - math.radians(2.01)


def test_pulse_rises_faster_with_a_better_approximation_of_the_cone():
    """Position at 2.5 s (1.5 s after the 1 m step): facets 4 < 8 < 16 <= cone."""
    sc = scenarios.get("pulse")
    at = {}
    for key, kw in {
        "4": {},
        "8": {"facets": 8},
        "16": {"facets": 16},
        "cone": {"constraint": "cone"},
    }.items():
        run = simulate(sc.with_mpc(**kw))
        assert run.ok.all()
        k = int(np.argmin(np.abs(run.t - 2.5)))
        at[key] = run.position[k, 0]
        assert tilt(run.thrust).max() <= sc.mpc.phi_max + 1e-6
    assert at["4"] < at["8"] < at["16"] <= at["cone"] + 1e-9
    assert at["cone"] - at["4"] > 0.02  # a visible gain, not rounding
