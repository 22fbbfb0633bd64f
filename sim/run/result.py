"""What a run produces: :class:`RunResult` (its time series, status and metrics' inputs), the
:class:`MPCSample` an observer sees at each MPC step, and a divergence's when and why."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from quadmpc.mpc.config import MPCConfig
from quadmpc.sim.run.naming import run_name
from quadmpc.sim.run.scenarios import Scenario
from quadmpc.sim.run.settings import RunSettings


class Divergence(NamedTuple):
    """Why and when a run stopped early: ``t`` [s] the last physics time kept, ``cause``."""

    t: float
    cause: str


@dataclass(frozen=True)
class RunResult:
    """What one run produced.

    MPC-rate arrays (K samples, t_k = k Ts, state before the step is applied):
    ``t`` (K,) [s]; ``x`` (K, 6) the paper's state; ``r_d`` (K, 3) command [m];
    ``f_cmd`` (K, 3) commanded thrust vector [N], world frame; ``mrp_ref`` (K, 3) MRP set-point;
    ``qp_status`` (K,) str; ``qp_ok`` (K,) bool; ``qp_iter`` (K,); ``qp_time`` (K,) [s];
    ``y_pred`` (K, N, 3) the MPC's predicted positions r(k+1..k+N) [m];
    ``x_est`` (K, 6) the state the MPC used (``x`` itself unless sensors or an estimator are
    on); ``x_cov`` (K, 3) with the Kalman filter, the covariance ``(P11, P12, P22)`` per axis
    [m^2, m^2/s, m^2/s^2] the filter gives that state (NaN before its first sample; None
    without the filter); ``wind`` (K, 3) the wind at the vehicle [m/s] and ``f_drag`` (K, 3)
    the drag force [N], world frame, at t_k; ``yaw_ref`` (K,) the heading command [rad]
    (zeros without one).

    Physics-rate arrays (n = K * steps per period samples, t_i = i dt, state at the start of
    step i and the force applied during it): ``t_phys`` (n,); ``pos`` (n, 3) [m], the body
    origin (:meth:`Plant.position`; not the centre of mass under ``[vehicle] com_offset_m``);
    ``quat`` (n, 4) (w, x, y, z); ``rotor`` (n, 4) rotor thrusts [N] (zeros in ideal mode);
    ``f_act`` (n, 3) the real thrust vector [N], world frame (body z times the rotor sum; in
    ideal mode the applied force); ``saturated`` (n,) mixer saturation flags. ``rotor`` is what
    the rotors produce: a rotor made weak by ``[vehicle] rotor_thrust_scale`` gives that share of
    its command.

    ``f_cmd_ctrl`` (n_c, 3) [N]: every command of the controller, one row per ``update`` (at
    t_j = j times its period: PX4's 50 Hz, or Ts), of which ``f_cmd`` holds the one in force at
    each t_k (for a controller at the MPC rate the two are the same); ``t_ctrl`` (n_c,) [s]
    their times t_j (written with them to ``commands.csv``). ``ctrl_time`` (n_c,)
    [s]: the wall time of every ``update`` call; ``ctrl_time_row`` (K,) that of the update in
    force at each t_k. ``q_ref_ctrl`` (n_c, 4): every command's attitude set-point q_r (w, x,
    y, z), body to world, as the inner loop holds it until the next command (the MRP set-point
    of eq. 48 as a quaternion; what an inner loop's :class:`~quadmpc.sim.inner.interface.
    SetPoint` carries), for the inner loop's tracking error (:mod:`.metrics`).

    ``sky``: a run in the shared sky (:func:`quadmpc.sim.sky.run.run_sky`), its
    :class:`~quadmpc.sim.sky.result.SkyResult` (every vehicle, clearance, separation, the
    first contact); None for a run in empty space.

    ``status`` is ``"ok"``, ``"collision"``, ``"diverged"`` or ``"error"``; a diverged (or
    collided) run's arrays end where it diverged (``divergence`` says when and why), a failed
    controller's where it failed (``error``: the exception's type, message, file and line, or
    what was wrong with the command), so they can be shorter than the scenario.
    """

    scenario: Scenario
    settings: RunSettings
    mpc_config: MPCConfig
    vehicle: dict[str, Any]
    t: np.ndarray
    x: np.ndarray
    r_d: np.ndarray
    f_cmd: np.ndarray
    mrp_ref: np.ndarray
    qp_status: np.ndarray
    qp_ok: np.ndarray
    qp_iter: np.ndarray
    qp_time: np.ndarray
    y_pred: np.ndarray
    t_phys: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    rotor: np.ndarray
    f_act: np.ndarray
    saturated: np.ndarray
    dt: float
    wall_s: float
    x_est: np.ndarray | None = None
    wind: np.ndarray | None = None
    f_drag: np.ndarray | None = None
    yaw_ref: np.ndarray | None = None
    divergence: Divergence | None = None
    x_cov: np.ndarray | None = None
    f_cmd_ctrl: np.ndarray | None = None
    t_ctrl: np.ndarray | None = None
    ctrl_time: np.ndarray | None = None
    ctrl_time_row: np.ndarray | None = None
    error: str | None = None
    q_ref_ctrl: np.ndarray | None = None
    sky: Any = None

    @property
    def status(self) -> str:
        """``"ok"``; ``"error"`` when the controller failed (``error`` says how; the run ended
        there); ``"collision"`` when a vehicle of the shared sky touched something
        (``sky.collision``; the run ended there); ``"diverged"`` when the vehicle did (see
        ``divergence``)."""
        if self.error is not None:
            return "error"
        if self.sky is not None and self.sky.collision is not None:
            return "collision"
        return "ok" if self.divergence is None else "diverged"

    @property
    def name(self) -> str:
        """Run name (a folder name): :func:`quadmpc.sim.run.naming.run_name`."""
        return run_name(self.scenario, self.settings)


class MPCSample(NamedTuple):
    """What an observer sees at each MPC step (for live streaming), world frame, SI units.

    ``x`` the state before the step (6,), ``r_d`` the current command (3,), ``f_cmd`` the
    commanded thrust (3,), ``y_pred`` the predicted positions r(k+1..k+N) (N, 3), ``quat`` the
    attitude (w, x, y, z) at t.
    """

    k: int
    t: float
    x: np.ndarray
    r_d: np.ndarray
    f_cmd: np.ndarray
    y_pred: np.ndarray
    quat: np.ndarray
    qp_status: str
    qp_iter: int
    qp_time: float


Observer = Callable[[MPCSample], None]


def body_z(quat: np.ndarray) -> np.ndarray:
    """Body z axis in the world frame for quaternions (w, x, y, z), shape (n, 3)."""
    w, x, y, z = quat.T
    return np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
