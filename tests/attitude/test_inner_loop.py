"""The fused 1 kHz inner loop equals the composition of its parts (MRP, PD law, mixer)."""

import math

import numpy as np
from scipy.spatial.transform import Rotation

from quadmpc.attitude.control import AttitudeGains
from quadmpc.attitude.inner_loop import InnerLoop
from quadmpc.attitude.mrp import mrp_from_quat
from quadmpc.sim.run.model import load_model, vehicle_params
from quadmpc.sim.run.parts import inner_loop_for


def _parts():
    loop = inner_loop_for(vehicle_params(load_model()), AttitudeGains())
    return loop.controller, loop.mixer


def test_fused_loop_equals_the_composition():
    ctl, mixer = _parts()
    loop = InnerLoop(ctl, mixer)
    rng = np.random.default_rng(21)
    n_sat = 0
    for _ in range(2000):
        m_ref = tuple(Rotation.from_rotvec(rng.normal(scale=0.2, size=3)).as_mrp())
        f = float(rng.uniform(2.0, 13.0))
        loop.set_reference(f, m_ref)
        q = Rotation.from_rotvec(rng.normal(scale=0.5, size=3)).as_quat(scalar_first=True)
        if rng.random() < 0.5:
            q = -q  # the double cover must not matter
        w = rng.normal(scale=2.0, size=3)
        got = loop.rotor_thrusts(*q, *w)
        want = mixer.mix(f, *ctl.torque(mrp_from_quat(*q), w, m_ref))
        np.testing.assert_allclose(got[:4], want[:4], atol=1e-12)
        assert got[4] == want[4]
        n_sat += want[4]
    assert 0 < n_sat < 2000  # both branches were exercised


def test_level_at_the_set_point_gives_hover_thrusts():
    ctl, mixer = _parts()
    loop = InnerLoop(ctl, mixer)
    loop.set_reference(9.81, (0.0, 0.0, 0.0))
    t = loop.rotor_thrusts(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert not t[4]
    for ti in t[:4]:
        assert math.isclose(ti, 9.81 / 4, rel_tol=1e-12)


def test_model_effectiveness_equals_the_mixer_allocation():
    """Two views of the same physics: the model's wrench map and the mixer's allocation."""
    vp = vehicle_params(load_model())
    loop = inner_loop_for(vp, AttitudeGains())
    np.testing.assert_allclose(
        vp.effectiveness_matrix(), loop.mixer.geometry.allocation_matrix(), atol=1e-15
    )
