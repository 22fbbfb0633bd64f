"""A PD position controller in the loop, as a user writes one (docs: "Controllers").

    quadmpc run spiral --preview --controller examples/pd_controller.py:make

The loop calls ``update`` every controller period (the scenario's Ts = 50 ms unless the
controller has a ``period``) with an Observation, and flies the returned world-frame thrust
through the paper's set-point (Sec. 3.4), the MRP attitude loop and the mixer. The limits are
the scenario's: this controller keeps its thrust inside them itself (tilt <= phi_max,
f_min <= f_z, |f| <= f_max); the testbed reports how far the real vehicle strays from them.
"""

import math

import numpy as np

from quadmpc.sim.control import Observation, ThrustCommand


class PD:
    """f = m (kp (r - p) + kd (v_r - v) + a_r + g e_z), clipped to the thrust cone."""

    def __init__(self, kp: float = 4.0, kd: float = 3.0) -> None:
        self.kp, self.kd = kp, kd

    def update(self, obs: Observation) -> ThrustCommand:
        s, ref, lim = obs.state, obs.reference, obs.limits
        acc = (
            self.kp * (ref.position[0] - s.position)
            + self.kd * (ref.velocity[0] - s.velocity)
            + ref.acceleration[0]
        )
        f = lim.mass * (acc + np.array([0.0, 0.0, lim.g]))
        f[2] = min(max(f[2], lim.f_min), lim.f_max)  # vertical first
        h, h_max = math.hypot(f[0], f[1]), math.tan(lim.phi_max) * f[2]
        h_max = min(h_max, math.sqrt(max(lim.f_max**2 - f[2] ** 2, 0.0)))
        if h > h_max:
            f[:2] *= h_max / h
        return ThrustCommand(thrust=f)


def make(kp: float = 4.0, kd: float = 3.0) -> PD:
    """The factory ``--controller examples/pd_controller.py:make`` names; a ``[controller]``
    table in a scenario file passes its keys (kp, kd) as keyword arguments."""
    return PD(kp=kp, kd=kd)
