"""Controllers in the loop: the public interface (:mod:`.interface`), loading by name
(:mod:`.loader`) and the built-ins behind it (:mod:`.builtin`).

A controller needs nothing from the project but the types it reads and returns::

    from quadmpc.sim.control import Observation, ThrustCommand

    class Hover:
        def update(self, obs: Observation) -> ThrustCommand:
            return ThrustCommand(thrust=[0.0, 0.0, obs.limits.mass * obs.limits.g])

and is flown with ``quadmpc run spiral --controller my_file.py:Hover``.
"""

from quadmpc.sim.control.interface import (
    AttitudeCommand,
    Command,
    Controller,
    Limits,
    Observation,
    Reference,
    RunInfo,
    State,
    ThrustCommand,
)

__all__ = [
    "AttitudeCommand",
    "Command",
    "Controller",
    "Limits",
    "Observation",
    "Reference",
    "RunInfo",
    "State",
    "ThrustCommand",
]
