"""The closed loop of the paper's Figure 1 in MuJoCo: MPC -> set-point -> PD -> mixer -> rotors.

Two plant modes:

- ``ideal``: the paper's own simulation. The commanded thrust vector acts on the body's centre
  of mass in the world frame (``xfrc_applied``), held for Ts; attitude plays no part.
- ``full``: every Ts the MPC's u becomes a thrust magnitude and an MRP set-point (Sec. 3.4,
  eq. 45-48); at the inner-loop rate the MRP PD law gives body torques, the mixer four rotor
  thrusts, and MuJoCo integrates the rigid body under them (RK4, 1 ms).

Rates: MPC Ts (50 ms) / inner loop (1 ms) / physics (the model's 1 ms); each must be a whole
multiple of the next. PX4's position controller (``controller = "px4"``) runs at its own rate
(``px4_rate_hz``, 50 Hz by default), whose period must be a whole multiple of the inner-loop
period; it steps on the physics steps n with n % (period / physics step) == 0, its set-point
(position, and with feed-forward the reference's velocity and acceleration) taken at that
step's time. A run returns a :class:`RunResult` (time series at the MPC rate and at the
physics rate, plus metrics); recorders and writers consume it.

The 1 kHz loop does its arithmetic in plain floats; per step it only reads and writes cached views
into MjData (one ``tolist`` per read, item assignments for the four rotor commands).

A run that diverges (the vehicle flips, leaves the 1 km box, or MuJoCo's instability check
fires, after which MuJoCo would silently reset the state) ends there: the result holds
everything up to that moment and says ``status = "diverged"`` with the time and the cause
(:meth:`quadmpc.sim.run.plant.Plant.divergence`, checked once per MPC period).

This module holds :func:`run`, which ties the pieces together; each piece is a module of its
own: :mod:`.settings` (:class:`RunSettings`), :mod:`.validate` (:func:`validate`, the
:class:`Plan`), :mod:`.parts` (the controller, inner loop and mixer of a run),
:mod:`.simulation` (:class:`Simulation`, the stepping API), :mod:`.loop` and :mod:`.loop_full`
(the loops) and :mod:`.result` (:class:`RunResult`). The names a caller of :func:`run` needs
are importable from here too.
"""

from __future__ import annotations

import time

from quadmpc.errors import ConfigError
from quadmpc.sim.control.loader import USER_ERRORS
from quadmpc.sim.control.loader import where as _where
from quadmpc.sim.run.parts import make_controller, run_info
from quadmpc.sim.run.result import MPCSample, Observer, RunResult
from quadmpc.sim.run.scenarios import Scenario
from quadmpc.sim.run.settings import RunSettings
from quadmpc.sim.run.simulation import Simulation
from quadmpc.sim.run.validate import Plan, validate

__all__ = ["MPCSample", "Plan", "RunResult", "RunSettings", "Simulation", "run", "validate"]


def run(
    scenario: Scenario,
    settings: RunSettings | None = None,
    observer: Observer | None = None,
    seed: int = 0,
    plan: Plan | None = None,
) -> RunResult:
    """Run a scenario in MuJoCo and return its time series (no files are written).

    The run's controller (``settings.controller``) is made by its factory, reset with the
    run's :class:`RunInfo` and called at its period; a controller that raises ends the run
    with status ``"error"`` (``RunResult.error`` names the exception, file and line).
    ``observer``, if given, is called after every MPC step with an :class:`MPCSample` (a live
    recorder streams these); it runs inside the timed loop, so it should be quick. ``plan``:
    the run as :func:`validate` resolved it for this scenario and these settings (vehicle, MPC
    settings, step counts, the controller its factory made), so that nothing is resolved twice.
    A scenario with a ``world`` (obstacles, gates, several vehicles) is flown by
    :func:`quadmpc.sim.sky.run.run_sky` (``plan`` unused).
    """
    settings = settings if settings is not None else RunSettings()
    if scenario.world is not None:  # the shared sky: every vehicle's cascade in one model
        from quadmpc.sim.sky.run import run_sky

        return run_sky(scenario, settings, seed=seed, observer=observer)
    sim = Simulation(scenario, settings, observer=observer, plan=plan, seed=seed)
    # the controller the plan's factory call made (validate makes it once), else a new one
    ctrl = sim.plan.controller if sim.plan.controller is not None else make_controller(settings)
    try:
        reset = getattr(ctrl, "reset", None)
        if callable(reset):
            reset(run_info(sim.cfg, settings, seed))
    except ConfigError:
        raise
    except USER_ERRORS as exc:
        raise ConfigError(
            f"controller {settings.controller_label}: reset raised "
            f"{type(exc).__name__}: {exc}{_where(exc)}"
        ) from None
    update = ctrl.update
    clock = time.perf_counter
    obs = sim.start()
    try:
        while obs is not None:
            t0 = clock()
            try:
                cmd = update(obs)
            except USER_ERRORS as exc:  # the user's code: any error ends the run, as a status
                sim.fail(f"controller raised {type(exc).__name__}: {exc}{_where(exc)}")
                break
            obs = sim.send(cmd, clock() - t0)
    except BaseException:  # Ctrl-C, the CLI's SIGTERM: the run ends with the process's state
        sim.close()
        raise
    return sim.result()
