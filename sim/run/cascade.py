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
"""

from __future__ import annotations

import gc
import math
import time
from array import array
from collections.abc import Callable, Generator
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import mujoco
import numpy as np

from quadmpc.attitude.control import AttitudeController, AttitudeGains
from quadmpc.attitude.inner_loop import InnerLoop
from quadmpc.attitude.mixer import Mixer, MixerGeometry, WrenchMixer
from quadmpc.attitude.mrp import mrp_from_quat
from quadmpc.attitude.setpoint import force_setpoint
from quadmpc.mpc.config import MPCConfig
from quadmpc.mpc.errors import ConfigError
from quadmpc.mpc.qp import QP_SOLVERS
from quadmpc.mpc.validate import as_float, is_real
from quadmpc.settings import declare, owner
from quadmpc.sim.baselines import px4 as px4_port
from quadmpc.sim.conditions.aero import AeroConfig
from quadmpc.sim.conditions.estimator import KalmanFilter
from quadmpc.sim.conditions.sensors import SensorModel
from quadmpc.sim.conditions.wind import wind_series
from quadmpc.sim.control import loader
from quadmpc.sim.control.interface import (
    CommandError,
    Limits,
    Observation,
    Reference,
    RunInfo,
    State,
    check_command,
    check_period,
    read_only,
)
from quadmpc.sim.control.loader import USER_ERRORS, controller_label, resolve_spec
from quadmpc.sim.control.loader import where as _where
from quadmpc.sim.run import jit
from quadmpc.sim.run.model import ROTOR_LAG_MAX, VehicleParams
from quadmpc.sim.run.plant import Plant
from quadmpc.sim.run.scenarios import MIN_STEP, Scenario

MODES = ("ideal", "full")


class Divergence(NamedTuple):
    """Why and when a run stopped early: ``t`` [s] the last physics time kept, ``cause``."""

    t: float
    cause: str


def whole_multiple(name: str, slow: float, fast: float) -> int:
    """``slow / fast`` as an int, or a ConfigError naming the two rates (dm_control style)."""
    n = round(slow / fast)
    if n < 1 or abs(n * fast - slow) > 1e-9 * slow:
        raise ConfigError(f"{name}: {slow:g} s must be a whole multiple of {fast:g} s")
    return int(n)


def _bad(name: str, detail: str) -> ConfigError:
    """The error about RunSettings' field ``name``; ``detail`` is what follows the name."""
    return ConfigError(detail, field=name, owner="run")


@owner("run")
@dataclass(frozen=True)
class RunSettings:
    """How a scenario is run (everything but the scenario itself).

    Parameters
    ----------
    mode : {"ideal", "full"}
        Plant mode (module docstring).
    preview : bool
        Give the MPC the future reference r_d(k+1..k+N) (decision 4) instead of [r_d(k)]_N.
    solver : {"piqp", "daqp"}
        QP backend of the MPC (a ``cone`` constraint set uses Clarabel whatever is given).
    controller : str
        Outer loop, any :class:`quadmpc.sim.control.interface.Controller`, by name
        (:mod:`quadmpc.sim.control.loader`): ``"mpc"`` (the paper's), ``"px4"`` (PX4's
        multicopter position controller), ``"se3"`` (the geometric SE(3) controller), or a
        user's ``"package.module:factory"`` / ``"/path/to/file.py:factory"`` (a relative file
        path is taken against the working folder; the scenario reader resolves it against the
        scenario file).
    controller_options : tuple of (key, value)
        The ``[controller]`` table: keyword arguments of the controller's factory.
    inner_dt : float
        Inner attitude-loop period [s], > 0; Ts must be a whole multiple of it.
    physics_dt : float or None
        Physics step [s]; None keeps the model's (1 ms). inner_dt must be a whole multiple.
    rotor_lag_tau : float or None
        First-order rotor lag [s] (MuJoCo actuator dynamics), None = off; full mode only (ideal
        mode has no rotors in the loop, so giving it there is an error); >= the physics step.
    gains : AttitudeGains
        Inner-loop gains.
    px4_rate_hz : float or None
        Rate of PX4's controller [Hz] in [20, 500] (:data:`quadmpc.sim.baselines.px4.RATE_RANGE`);
        its period must be a whole multiple of inner_dt. None: 50 Hz (``px4.RATE_HZ``).
        Controller px4 only.
    px4_feedforward : bool or None
        Give PX4 the reference's velocity and acceleration with its position (PX4's
        ``trajectory_setpoint``). None: when ``preview`` is on (the MPC then sees the future
        too), else not. Controller px4 only.
    """

    mode: str = declare(
        "full",
        doc="plant mode: ideal (the paper's point mass) or full (attitude and rotors)",
        kind="choice",
        choices=MODES,
        option="mode",
        help="plant mode (default: full)",
    )
    preview: bool = declare(
        False,
        doc="the MPC sees the future reference r_d(k+1..k+N)",
        kind="bool",
        option="preview",
        help="the MPC sees the future reference r_d(k+1..k+N) (default: off, as in the paper)",
    )
    solver: str = declare(
        "piqp",
        doc="QP backend of the MPC (the cone runs on Clarabel)",
        kind="choice",
        choices=QP_SOLVERS,
        option="solver",
        controllers=("mpc",),
        constraints=("pyramid", "circumscribed"),
        tag="{}",
        tag_order=50,
        help="QP backend (default: piqp)",
    )
    controller: str = declare(
        "mpc",
        doc="outer loop: mpc, px4, se3, or package.module:factory / file.py:factory",
        kind="str",
        option="controller",
        metavar="SPEC",
        help="outer loop: mpc (the paper's), px4 (PX4's position controller), se3 (the "
        "geometric SE(3) controller), or your own as package.module:factory or "
        "path/to/file.py:factory; the others take none of the built-in MPC's options "
        "(default: mpc)",
    )
    controller_options: tuple[tuple[str, Any], ...] = ()
    inner_dt: float = declare(
        0.001, doc="inner attitude-loop period; Ts a whole multiple", unit="s", range="[1e-5, 0.05]"
    )
    physics_dt: float | None = declare(
        None, doc="physics step (None: the model's)", unit="s", range="[1e-5, 0.05]"
    )
    rotor_lag_tau: float | None = declare(
        None,
        doc="first-order rotor lag, mode full only (None: none)",
        unit="s",
        range=f"(0, {ROTOR_LAG_MAX:g}]",
        option="rotor-lag",
        tag="lag{}",
        tag_order=60,
        metavar="TAU",
        help="first-order rotor lag [s], full mode only (default: none)",
    )
    gains: AttitudeGains = field(default_factory=AttitudeGains)
    px4_rate_hz: float | None = declare(
        None,
        doc="rate of PX4's controller, a whole number of inner-loop periods (None: 50 Hz)",
        unit="Hz",
        range="[20, 500]",
        option="px4-rate",
        controllers=("px4",),
        metavar="HZ",
        help="rate of PX4's controller, 20-500 Hz, a whole number of 1 ms steps (default: 50)",
    )
    px4_feedforward: bool | None = declare(
        None,
        doc="give PX4 the reference's velocity and acceleration (None: as preview)",
        kind="bool",
        option="px4-feedforward",
        controllers=("px4",),
        help="give PX4 the reference's velocity and acceleration with its position "
        "(default: with --preview)",
    )

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise _bad("mode", f"must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.solver not in QP_SOLVERS:
            names = ", ".join(QP_SOLVERS)
            raise _bad("solver", f"must be one of {names}, got {self.solver!r}")
        object.__setattr__(self, "controller", resolve_spec(self.controller))
        opts = self.controller_options
        if isinstance(opts, dict):
            opts = tuple(sorted(opts.items()))
        if not isinstance(opts, tuple) or not all(
            isinstance(kv, tuple) and len(kv) == 2 and isinstance(kv[0], str) for kv in opts
        ):
            raise ConfigError("controller_options must be a table of keyword arguments")
        object.__setattr__(self, "controller_options", opts)
        if not isinstance(self.preview, bool):
            raise _bad("preview", f"must be true or false, got {self.preview!r}")
        for name in ("inner_dt", "physics_dt"):
            v = getattr(self, name)
            if v is None and name == "physics_dt":
                continue
            if not is_real(v) or not math.isfinite(v):
                raise _bad(name, f"must be a finite time in s, got {v!r}")
            if not MIN_STEP <= v <= 0.05:
                raise _bad(name, f"must be in [{MIN_STEP:g}, 0.05] s, got {v}")
            object.__setattr__(self, name, as_float(v))  # numpy's numbers by value
        if not isinstance(self.gains, AttitudeGains):
            raise ConfigError("gains must be an AttitudeGains")
        if self.rotor_lag_tau is not None:
            tau = self.rotor_lag_tau
            if not is_real(tau) or not math.isfinite(tau):
                raise _bad("rotor_lag_tau", f"must be a finite time in s, got {tau!r}")
            if not 0.0 < tau <= ROTOR_LAG_MAX:
                raise _bad("rotor_lag_tau", f"must be in (0, {ROTOR_LAG_MAX:g}] s, got {tau}")
            object.__setattr__(self, "rotor_lag_tau", as_float(tau))
        if self.rotor_lag_tau is not None and self.mode == "ideal":
            raise _bad(
                "rotor_lag_tau",
                "applies to mode full only (ideal mode has no rotors in the loop)",
            )
        self._check_px4()

    def _check_px4(self) -> None:
        rate, ff = self.px4_rate_hz, self.px4_feedforward
        if rate is not None:
            object.__setattr__(self, "px4_rate_hz", px4_port.check_rate(rate))
        px4_port.check_feedforward(ff)
        if self.controller != "px4" and (rate is not None or ff is not None):
            given = (
                "px4_rate_hz (--px4-rate)"
                if rate is not None
                else "px4_feedforward (--px4-feedforward)"
            )
            raise ConfigError(f"{given} applies to controller px4 only (--controller px4)")

    @property
    def px4_rate(self) -> float:
        """PX4's rate [Hz]: ``px4_rate_hz``, or PX4's default 50 Hz."""
        return px4_port.RATE_HZ if self.px4_rate_hz is None else self.px4_rate_hz

    @property
    def px4_ff(self) -> bool:
        """Whether PX4 gets the reference's derivatives: ``px4_feedforward``, else ``preview``."""
        return self.preview if self.px4_feedforward is None else self.px4_feedforward

    @property
    def controller_label(self) -> str:
        """The controller as run names show it: ``mpc``, or ``px4`` with its rate when not
        50 Hz (``px4-20hz``) and ``-ff`` / ``-noff`` when the feed-forward is not the one the
        preview flag gives."""
        if self.controller != "px4":
            return controller_label(self.controller)
        label = "px4"
        if self.px4_rate != px4_port.RATE_HZ:
            label += f"-{self.px4_rate:g}hz"
        if self.px4_ff != self.preview:
            label += "-ff" if self.px4_ff else "-noff"
        return label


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
    force at each t_k.

    ``status`` is ``"ok"``, ``"diverged"`` or ``"error"``; a diverged run's arrays end where it
    diverged (``divergence`` says when and why), a failed controller's where it failed
    (``error``: the exception's type, message, file and line, or what was wrong with the
    command), so they can be shorter than the scenario.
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

    @property
    def status(self) -> str:
        """``"ok"``; ``"error"`` when the controller failed (``error`` says how; the run ended
        there); ``"diverged"`` when the vehicle did (see ``divergence``)."""
        if self.error is not None:
            return "error"
        return "ok" if self.divergence is None else "diverged"

    @property
    def name(self) -> str:
        """Run name (a folder name): :func:`quadmpc.sim.run.naming.run_name`."""
        return run_name(self.scenario, self.settings)


def run_name(scenario: Scenario, settings: RunSettings) -> str:
    """The name of a run (and of its folder), ``<scenario>[-<tags>]-<mode>[-preview][-px4]``,
    from its resolved configuration (:mod:`quadmpc.sim.run.naming`)."""
    from quadmpc.sim.run import naming

    return naming.run_name(scenario, settings)


def controller_factory_options(settings: RunSettings) -> dict[str, Any]:
    """The keyword arguments of the run's controller factory: the ``[controller]`` table, and
    for the built-ins the command-line settings that belong to them (``--solver`` for the
    MPC, ``--px4-rate`` / ``--px4-feedforward`` for PX4)."""
    opts = dict(settings.controller_options)
    if settings.controller == "mpc" and settings.solver != "piqp":
        opts.setdefault("solver", settings.solver)
    if settings.controller == "px4":
        if settings.px4_rate_hz is not None:
            opts.setdefault("rate_hz", settings.px4_rate_hz)
        if settings.px4_feedforward is not None:
            opts.setdefault("feedforward", settings.px4_feedforward)
    return opts


def make_controller(settings: RunSettings) -> Any:
    """A new controller of the run (its factory called with its options; not yet reset)."""
    return loader.make(settings.controller, controller_factory_options(settings))


def controller_period(ctrl: Any, ts: float) -> float:
    """The controller's ``period`` [s] (:func:`~quadmpc.sim.control.interface.check_period`),
    or the scenario's Ts when it has none; ConfigError when it is not a time or raises."""
    try:
        period = getattr(ctrl, "period", None)
    except USER_ERRORS as exc:  # a property of the user's code
        raise ConfigError(
            f"period: reading it raised {type(exc).__name__}: {exc}{_where(exc)}"
        ) from None
    period = check_period(period)
    return ts if period is None else period


def run_info(cfg: MPCConfig, settings: RunSettings, seed: int = 0) -> RunInfo:
    """What the controller is told before the run (:meth:`Controller.reset`)."""
    return RunInfo(
        limits=Limits(
            mass=cfg.mass, g=cfg.g, f_min=cfg.f_min, f_max=cfg.f_max, phi_max=cfg.phi_max
        ),
        ts=cfg.ts,
        horizon=cfg.N,
        preview=settings.preview,
        mpc=cfg,
        seed=seed,
    )


def inner_loop_for(
    vp: VehicleParams, gains: AttitudeGains, collective: tuple[float, float] | None = None
) -> InnerLoop:
    """The PD law and the mixer of the vehicle read from the MJCF (inertia, rotors, limits);
    ``collective``: the run's thrust limits (f_min, f_max), the range the mixer's desaturation
    may move the collective into (:class:`~quadmpc.attitude.mixer.Mixer`)."""
    return InnerLoop(
        AttitudeController(gains, tuple(vp.inertia.tolist())), mixer_for(vp, collective)
    )


def mixer_for(
    vp: VehicleParams, collective: tuple[float, float] | None = None
) -> Mixer | WrenchMixer:
    """The vehicle's mixer: :class:`~quadmpc.attitude.mixer.Mixer` on its rotors (geometry and
    thrust range from the MJCF), or, for a body thrust and three body moments
    (``VehicleParams.body_wrench``), :class:`~quadmpc.attitude.mixer.WrenchMixer` on those."""
    if vp.body_wrench:
        return WrenchMixer(vp.allocation, vp.ctrl_range)
    return Mixer(
        MixerGeometry(
            rotor_xy=tuple((float(p[0]), float(p[1])) for p in vp.rotor_pos),
            yaw_coefficients=tuple(float(k) for k in vp.yaw_coeff),
            t_min=vp.thrust_min,
            t_max=vp.thrust_max,
        ),
        collective=collective,
    )


def _frozen(arrays: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The reference's derivatives, read-only (computed on first access)."""
    read_only(*arrays)
    return arrays


def body_z(quat: np.ndarray) -> np.ndarray:
    """Body z axis in the world frame for quaternions (w, x, y, z), shape (n, 3)."""
    w, x, y, z = quat.T
    return np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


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


def check_run(scenario: Scenario, settings: RunSettings) -> None:
    """Refuse, before anything runs, the combinations a run cannot have (ConfigError)."""
    c = scenario.conditions
    if settings.mode == "ideal":
        if scenario.heading is not None:
            raise ConfigError(
                "reference.yaw_deg (a heading) applies to mode full only: in ideal mode the "
                "thrust vector acts directly and attitude plays no part"
            )
        if c.vehicle.needs_rotors:
            raise ConfigError(
                "vehicle.inertia_scale, com_offset_m and rotor_thrust_scale apply to mode full "
                "only (ideal mode has no attitude or rotors in the loop)"
            )
        if (
            c.sensors.attitude_noise_deg
            or c.sensors.gyro_noise_radps
            or any(c.sensors.gyro_bias_radps)
        ):
            raise ConfigError(
                "sensors.attitude_noise_deg, gyro_noise_radps and gyro_bias_radps apply to mode "
                "full only (ideal mode has no attitude loop)"
            )


def mpc_config_for(scenario: Scenario, settings: RunSettings, vp: VehicleParams) -> MPCConfig:
    """The MPC's settings of a run: the scenario's, with its own model of the vehicle.

    The MPC's mass and g are ``scenario.mpc_mass`` / ``mpc_g`` when given, else the MJCF's
    nominal values (``vp``): the MJCF is the source of truth for what the controllers know,
    and ``[vehicle]`` may make the simulated vehicle differ from it.
    """
    check_run(scenario, settings)
    check_vehicle(scenario, settings, vp)
    f_min, f_max = vehicle_limits(scenario, vp)
    return replace(
        scenario.mpc,
        mass=vp.mass if scenario.mpc_mass is None else scenario.mpc_mass,
        g=vp.gravity if scenario.mpc_g is None else scenario.mpc_g,
        preview=settings.preview,
        f_min=f_min,
        f_max=f_max,
    )


def vehicle_limits(scenario: Scenario, vp: VehicleParams) -> tuple[float, float]:
    """The thrust limits ``(f_min, f_max)`` [N] of the scenario on the vehicle ``vp``.

    The paper's limits are newtons for its 1 kg vehicle (the default MJCF): on another vehicle
    they scale with its weight, ``f * (m g) / (m_0 g_0)``, the same thrust-to-weight limits,
    unless the scenario gives its own (``[mpc] f_min`` / ``f_max`` in a file,
    ``Scenario.mpc_limits_given``). The default vehicle keeps them as they are. Raises
    ConfigError (exit 2) when the limits cannot hold the vehicle or exceed its rotors.
    """
    from quadmpc.sim.run.model import nominal_params

    f_min, f_max = scenario.mpc.f_min, scenario.mpc.f_max
    # the default vehicle is model None (a file named quadrotor.xml is another vehicle)
    if scenario.conditions.vehicle.model is not None and not scenario.mpc_limits_given:
        ref = nominal_params()
        w = (vp.mass * vp.gravity) / (ref.mass * ref.gravity)
        f_min, f_max = f_min * w, f_max * w
    weight = vp.mass * vp.gravity
    what = f"vehicle {vp.label!r}"
    if not f_min < weight < f_max:
        raise ConfigError(
            f"mpc.f_min, f_max = [{f_min:.4g}, {f_max:.4g}] N cannot hold {what}: its weight "
            f"m g = {weight:.4g} N must lie between them"
        )
    top = vp.collective_max
    if f_max > top and vp.body_wrench and not scenario.mpc_limits_given:
        # the weight-scaled paper limit above what the body thrust gives (Menagerie's cf2:
        # 0.351 N for its 0.35 N): the vehicle's own limit
        f_max = top
    if f_max > top:
        gives = (
            f"its body thrust's {top:.4g} N"
            if vp.body_wrench
            else f"{vp.n_rotors} x {vp.thrust_max:g} N = {top:.4g} N"
        )
        raise ConfigError(
            f"mpc.f_max = {f_max:.4g} N exceeds what the rotors of {what} can give ({gives})"
        )
    return f_min, f_max


def check_vehicle(scenario: Scenario, settings: RunSettings, vp: VehicleParams) -> None:
    """Refuse a ``[vehicle]`` table the vehicle ``vp`` cannot have: a ``rotor_thrust_scale``
    without one entry per rotor, or with lost rotors (scale 0) that leave the allocation
    below rank 4 (thrust and the three torques)."""
    scale = scenario.conditions.vehicle.rotor_thrust_scale
    if scale is None:
        return
    n = vp.n_rotors
    if len(scale) != n:
        raise ConfigError(
            f"vehicle.rotor_thrust_scale must have one entry per rotor ({n} for vehicle "
            f"{vp.label!r}), got {len(scale)}"
        )
    lost = [i for i, v in enumerate(scale) if v == 0.0]
    if lost:
        rank = int(np.linalg.matrix_rank(vp.effectiveness_matrix() * np.asarray(scale), tol=1e-9))
        if rank < 4:
            names = ", ".join(f"vehicle.rotor_thrust_scale[{i}]" for i in lost)
            raise ConfigError(
                f"{names} = 0: without that rotor vehicle {vp.label!r} cannot produce thrust "
                f"and all three torques (allocation rank {rank} < 4); use a scale in "
                f"(0, 1.5], or a vehicle with more rotors"
            )


class Plan(NamedTuple):
    """What :func:`validate` found a run needs: its MPC settings and its step counts."""

    cfg: MPCConfig
    dt: float
    spm: int  # physics steps per MPC period
    ipp: int  # physics steps per inner-loop period
    K: int  # MPC periods
    cpp: int  # physics steps per outer-controller step (spm for the MPC; PX4: its period)


def validate(scenario: Scenario, settings: RunSettings, vp: VehicleParams | None = None) -> Plan:
    """Everything a run checks before its loop, without running it (ConfigError naming the
    first problem): the combinations of :func:`check_run`, the MPC's own model, the rates
    (Ts, inner loop, physics step and duration whole multiples of each other; PX4's period a
    whole multiple of the inner loop's), the sensors' latency and rate against the physics
    step, and the solver for the thrust set.

    ``quadmpc run`` and studies call it for every configuration before the first run starts;
    :func:`run` calls it too.
    """
    if vp is None:
        from quadmpc.sim.run.model import nominal_params

        lag = settings.rotor_lag_tau if settings.mode == "full" else None
        vp = nominal_params(
            rotor_lag_tau=lag,
            timestep=settings.physics_dt,
            model=scenario.conditions.vehicle.model,
        )
    cfg = mpc_config_for(scenario, settings, vp)
    dt = vp.timestep
    spm = whole_multiple("Ts / physics_dt", cfg.ts, dt)
    ipp = whole_multiple("inner_dt / physics_dt", settings.inner_dt, dt)
    whole_multiple("Ts / inner_dt", cfg.ts, settings.inner_dt)
    K = whole_multiple("duration / Ts", scenario.duration, cfg.ts)
    sensors = scenario.conditions.sensors
    sensors.latency_steps(dt)
    sensors.hold_steps(dt)
    if cfg.constraint == "cone" and settings.solver == "daqp" and settings.controller == "mpc":
        raise ConfigError("solver daqp takes no cones: constraint = 'cone' runs on Clarabel")
    ctrl = make_controller(settings)  # a spec that does not load fails here, before any run
    try:
        period = controller_period(ctrl, cfg.ts)
    except ConfigError as exc:
        raise ConfigError(f"controller {settings.controller_label}: {exc}") from None
    try:
        cpp = whole_multiple("controller period", period, dt)
        whole_multiple("controller period", period, settings.inner_dt)
    except ConfigError:
        what = (
            f"px4_rate_hz (--px4-rate) = {1.0 / period:g} Hz: its period"
            if settings.controller == "px4"
            else f"controller {settings.controller_label}: its period"
        )
        raise ConfigError(
            f"{what} {period:.6g} s must be a whole multiple of the inner-loop period "
            f"{settings.inner_dt:g} s and the physics step {dt:g} s"
        ) from None
    return Plan(cfg, dt, spm, ipp, K, cpp)


def run(
    scenario: Scenario,
    settings: RunSettings | None = None,
    observer: Observer | None = None,
    seed: int = 0,
) -> RunResult:
    """Run a scenario in MuJoCo and return its time series (no files are written).

    The run's controller (``settings.controller``) is made by its factory, reset with the
    run's :class:`RunInfo` and called at its period; a controller that raises ends the run
    with status ``"error"`` (``RunResult.error`` names the exception, file and line).
    ``observer``, if given, is called after every MPC step with an :class:`MPCSample` (a live
    recorder streams these); it runs inside the timed loop, so it should be quick.
    """
    settings = settings if settings is not None else RunSettings()
    sim = Simulation(scenario, settings, observer=observer)
    ctrl = make_controller(settings)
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


class Simulation:
    """A run stepped from outside, one controller period at a time: what :func:`run` drives
    with the run's controller, and what the Gymnasium environment drives with an agent.

    ``start()`` returns the first :class:`Observation`; ``send(command)`` applies a command
    (a :class:`ThrustCommand` or :class:`AttitudeCommand`) until the controller's next step
    and returns its observation, or None when the run has ended (its duration, a divergence,
    or a command the loop refused); ``result()`` is the :class:`RunResult`. The controller's
    period is ``settings.controller``'s (its factory is called once to read it).
    """

    def __init__(
        self, scenario: Scenario, settings: RunSettings, observer: Observer | None = None
    ) -> None:
        self.scenario, self.settings = scenario, settings
        self.plant = Plant(
            rotor_lag_tau=settings.rotor_lag_tau if settings.mode == "full" else None,
            timestep=settings.physics_dt,
            vehicle=scenario.conditions.vehicle,
        )
        self.cfg, _, spm, self.ipp, K, cpp = validate(scenario, settings, self.plant.params)
        self.plant.reset(scenario.r0)
        loop = _Loop(self.plant, scenario, self.cfg, K, spm, settings)
        loop.schedule(cpp)
        loop.observer = observer
        self.loop = loop
        self._gen: Generator[Observation, Any, None] | None = None
        self._t0 = 0.0
        self._gc = False
        self.done = False

    def _pause_gc(self) -> None:
        # The loops allocate only small lists and tuples that never form cycles; the cyclic
        # garbage collector's passes over the growing logs cost ~1 us per step, so it is
        # paused while the loop runs (between start and the end of the run).
        self._gc = gc.isenabled()
        gc.disable()

    def _resume_gc(self) -> None:
        if self._gc:
            gc.enable()
            self._gc = False

    def start(self) -> Observation | None:
        """Begin the run: the first observation (None if the run ends before one)."""
        if self._gen is not None:
            raise RuntimeError("Simulation.start: already started")
        loop = self.loop
        if self.settings.mode == "ideal":
            self._gen = loop.run_ideal()
        else:
            # the compiled loop (its start-up: numba's import, the cache's load or the compile,
            # once per process; its kernel for this run's argument types, in run_full) is
            # resolved here, outside the run's wall time; a controller on its own schedule
            # (e.g. PX4's rate) steps inside a period and takes the Python loop, and so does a
            # body-wrench vehicle (the compiled loop mixes onto rotors only)
            python_only = loop.ticks or loop.plant.params.body_wrench
            loop.kernels = None if python_only else jit.kernels(loop.K * loop.spm)
            self._gen = loop.run_full(self.settings, self.ipp)
        self._t0 = time.perf_counter()
        self._pause_gc()
        return self._advance(None)

    def _advance(self, cmd: Any) -> Observation | None:
        assert self._gen is not None
        try:
            obs = next(self._gen) if cmd is None else self._gen.send(cmd)
        except StopIteration:
            self._end()
            return None
        except BaseException:
            self._end()
            raise
        return obs

    def _end(self) -> None:
        if not self.done:
            self.done = True
            self.wall = time.perf_counter() - self._t0
            self._resume_gc()

    def send(self, command: Any, wall: float = 0.0) -> Observation | None:
        """Apply ``command`` (``wall``: the controller's compute time [s], logged); the next
        observation, or None when the run has ended."""
        if self._gen is None or self.done:
            raise RuntimeError("Simulation.send: the run has not started or has ended")
        self.loop.last_wall = wall
        if command is None:
            command = _NoCommand()
        return self._advance(command)

    def fail(self, why: str) -> None:
        """End the run at the pending observation with status ``"error"`` and ``why``."""
        self.loop._fail(self.loop.pending_n, why)
        if self._gen is not None:
            self._gen.close()
        self._end()

    def diverge(self, cause: str) -> None:
        """End the run at the pending observation with status ``"diverged"`` and ``cause``: a
        test of the driver's own, at the controller's period (the Gymnasium environment's
        floor), recorded as :meth:`Plant.divergence`'s are (``RunResult.divergence``)."""
        if self._gen is None or self.done:
            raise RuntimeError("Simulation.diverge: the run has not started or has ended")
        self.loop._diverged(self.loop.pending_n, cause)
        self._gen.close()
        self._end()

    def close(self) -> None:
        """End the run where it is, with no result (an interrupt): the loop is closed and
        Python's garbage collector runs again, as after the run's end."""
        if self._gen is not None:
            self._gen.close()
        self._end()

    def result(self) -> RunResult:
        """The run's :class:`RunResult` (the whole run, or up to where it ended)."""
        if not self.done:
            self.fail("the run was stopped before its end")
        return self.loop.result(self.scenario, self.settings, self.cfg, self.wall)


class _NoCommand:
    """What ``send(None)`` passes on: refused by the loop like any non-command."""


class _Held:
    """A controller's command as the loop holds it until the next controller step."""

    __slots__ = (
        "f",
        "f_vec",
        "iterations",
        "m_ref",
        "ok",
        "solve_time",
        "status",
        "wall",
        "y_pred",
    )

    def __init__(
        self,
        f_vec: tuple[float, float, float],
        f: float,
        m_ref: tuple[float, float, float],
        y_pred: np.ndarray | None,
        status: str,
        ok: bool,
        iterations: int,
        solve_time: float | None,
    ) -> None:
        self.f_vec, self.f, self.m_ref, self.y_pred = f_vec, f, m_ref, y_pred
        self.status, self.ok, self.iterations, self.solve_time = status, ok, iterations, solve_time
        self.wall = 0.0


class _Env:
    """What a run meets besides the controllers: wind, drag and sensors (issue 7).

    Built once per run; every series is drawn before the loop starts, so the loop only indexes
    lists of floats. With every condition off, ``air`` and ``sensed`` are False and the loops
    skip all of it.
    """

    def __init__(
        self, plant: Plant, sc: Scenario, n: int, spm: int, settings: RunSettings | None = None
    ) -> None:
        c = sc.conditions
        dt = plant.timestep
        drag = c.drag(plant.params.rotor_drag)
        self.air = drag is not None
        self.wind_on = c.wind.enabled
        # the wind at the vehicle, one row per physics step (zeros when there is none)
        # as an (n, 3) array for the compiled loop and as lists of floats for the Python loop
        self.W_array = (
            np.ascontiguousarray(wind_series(c.wind, dt, n), dtype=float)
            if self.wind_on
            else np.zeros((1, 3))
        )
        self.W: list[list[float]] = self.W_array.tolist()
        self.drag = AeroConfig(drag=drag).force_function() if drag is not None else None
        self.sensed = c.sensed
        self.sm = SensorModel(c.sensors, dt, n) if self.sensed else None
        self.latency = self.sm.latency if self.sm is not None else 0
        self.onboard = bool(
            c.sensors.attitude_noise_deg
            or c.sensors.gyro_noise_radps
            or any(c.sensors.gyro_bias_radps)
        )
        self.kf = (
            KalmanFilter(
                c.estimator,
                c.sensors.sample_period(dt),
                c.sensors.position_noise_m,
                lag_s=_filter_lag(c.estimator.attitude_lag_s, settings),
            )
            if c.estimator.enabled
            else None
        )


def _filter_lag(lag: float | None, settings: RunSettings | None) -> tuple[float, float, float]:
    """The filter's input lag per world axis: the thrust direction follows the attitude loop's
    critically damped ``wn^2 / (s + wn)^2`` (:class:`AttitudeGains`), so the horizontal
    acceleration lags the command by ``1 / (1 + s / wn)^2``; the magnitude does not lag (z).
    ``lag`` (``estimator.attitude_lag_s``) None: ``1 / wn`` of roll/pitch in full mode, none
    in ideal mode."""
    if lag is None:
        if settings is None or settings.mode != "full":
            return (0.0, 0.0, 0.0)
        wn_x, wn_y, _ = settings.gains.wn
        lag = 2.0 / (wn_x + wn_y)
    return (lag, lag, 0.0)


class _Loop:
    """The time loops and their logs (kept in lists of floats, turned into arrays once)."""

    def __init__(
        self,
        plant: Plant,
        sc: Scenario,
        cfg: MPCConfig,
        K: int,
        spm: int,
        settings: RunSettings | None = None,
    ) -> None:
        self.plant, self.sc, self.cfg, self.K, self.spm = plant, sc, cfg, K, spm
        self.observer: Observer | None = None
        self.dt = plant.timestep
        self.t = cfg.ts * np.arange(K)
        self.r_now = sc.reference(self.t)
        self.yaw_ref = sc.heading(self.t) if sc.heading is not None else np.zeros(K)
        self.xs = np.empty((K, 6))
        self.x_est = np.empty((K, 6))
        self.wind = np.zeros((K, 3))
        self.f_drag = np.zeros((K, 3))
        self.f_cmd = np.empty((K, 3))
        self.mrp_ref = np.zeros((K, 3))
        self.u_hist: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)] * K
        self.status: list[str] = []
        self.ok = np.empty(K, dtype=bool)
        self.iters = np.empty(K, dtype=int)
        self.qp_time = np.empty(K)
        self.row_ctrl_time = np.full(K, np.nan)
        self.y_pred = np.empty((K, cfg.N, 3))
        # physics-rate logs: flat arrays of doubles, extended in the loop (cheaper than a list of
        # rows turned into an array at the end, and viewed as arrays without a copy)
        self.qlog = array("d")  # pose rows (x, y, z, qw, qx, qy, qz)
        self.flog = array("d")  # ideal: force rows (3); full: rotor commands + saturation (5)
        self.laglog = array("d")  # lagged rotors' real thrusts (4)
        # external force by physics step index: {n: total force from step n on}
        self.forces = sc.force_schedule(self.dt, K * spm)
        self.env = _Env(plant, sc, K * spm, spm, settings)
        # with the filter: the (P11, P12, P22) per axis of the state the MPC used, and the
        # physics step the filter's estimate describes (its latest sample's)
        self.x_cov = np.full((K, 3), np.nan) if self.env.kf is not None else None
        self.kf_at = 0
        self.divergence: Divergence | None = None
        self.n_keep = K * spm  # physics samples kept (fewer when the run diverged)
        self.k_keep = K  # MPC samples kept
        # what the MPC sees at the next MPC step (set by _sense when the state is not true)
        self.seen: Any = None
        # the outer controller's schedule: every MPC period, or its own (schedule)
        self.cpp = spm  # physics steps per controller step
        self.ticks = False  # True: the controller steps on its own schedule (not the rows')
        self.kernels: Any = None  # the compiled loop's kernels (quadmpc.sim.run.jit), or None
        self.held: _Held | None = None  # the controller's command in force
        self.ctrl_f: list[tuple[float, float, float]] = []  # every command's thrust vector
        self.ctrl_time: list[float] = []  # the wall time of every update [s]
        self.error: str | None = None  # why the controller failed, when it did
        self.pending_n = 0  # the physics step of the observation the controller has now
        self.last_wall = 0.0  # the wall time of the controller's last update [s]
        self.limits = Limits(
            mass=cfg.mass, g=cfg.g, f_min=cfg.f_min, f_max=cfg.f_max, phi_max=cfg.phi_max
        )
        self.schedule(spm)

    def schedule(self, cpp: int) -> None:
        """Step the controller every ``cpp`` physics steps, at t_j = j cpp dt (the MPC-rate rows'
        own times t_k when cpp is the MPC period): the reference, its derivatives and the
        heading are sampled at those times once, before the loop."""
        self.cpp, self.ticks = cpp, cpp != self.spm
        if self.ticks:
            n_ticks = -(-self.K * self.spm // cpp)
            self.tick_t = self.dt * cpp * np.arange(n_ticks)
            self.r_tick = self.sc.reference(self.tick_t)
            h = self.sc.heading
            self.yaw_tick = h(self.tick_t) if h is not None else np.zeros(n_ticks)
        else:
            n_ticks = self.K
            self.tick_t, self.r_tick, self.yaw_tick = self.t, self.r_now, self.yaw_ref
        self.n_ticks = n_ticks
        self.u_hist = [(0.0, 0.0, 0.0)] * n_ticks
        self._sp_tick: Any = None  # the reference's derivatives at the ticks, on first use
        self._ts_steps = self.cfg.ts * np.arange(self.cfg.N + 1)  # ts i, i = 0..N

    def _derivatives_now(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        if self._sp_tick is None:
            self._sp_tick = self.sc.reference.setpoint(self.tick_t)
        return self._sp_tick.velocity[j], self._sp_tick.acceleration[j]

    def _reference(self, j: int) -> Reference:
        """The Reference of controller step ``j``: now (row 0) and the window (rows 1..N)."""
        cfg, sc = self.cfg, self.sc
        N, tj = cfg.N, float(self.tick_t[j])
        # the window's times, t[1:] exactly as Scenario.window computes them (tj + ts i)
        t = tj + self._ts_steps
        ahead = t[1:]
        now = self.r_tick[j]
        if cfg.preview:
            pos = np.empty((N + 1, 3))
            pos[0] = now
            pos[1:] = sc.reference(ahead)
            yaw = (
                np.concatenate([[self.yaw_tick[j]], sc.heading(ahead)])
                if sc.heading is not None
                else np.zeros(N + 1)
            )

            def fill() -> tuple[np.ndarray, np.ndarray]:
                v0, a0 = self._derivatives_now(j)
                sp = sc.reference.setpoint(ahead)
                return np.vstack([v0, sp.velocity]), np.vstack([a0, sp.acceleration])

        else:
            # a fresh array filled with row 0 (np.broadcast_to and np.full cost ~5 us more)
            pos = np.empty((N + 1, 3))
            pos[:] = now
            yaw = np.empty(N + 1)
            yaw.fill(self.yaw_tick[j])

            def fill() -> tuple[np.ndarray, np.ndarray]:
                v0, a0 = self._derivatives_now(j)
                v, a = np.zeros((N + 1, 3)), np.zeros((N + 1, 3))
                v[0], a[0] = v0, a0
                return v, a

        read_only(t, pos, yaw)
        return Reference(t=t, position=pos, yaw=yaw, fill=lambda: _frozen(fill()))

    def _fail(self, n: int, why: str) -> None:
        """The controller failed at physics step ``n``: the run ends there (status error)."""
        self.error = why
        self.n_keep = n
        self.k_keep = min(self.K, -(-n // self.spm))

    def _diverged(self, n: int, cause: str | None = None) -> bool:
        """After ``n`` physics steps: record and return True when the run has diverged.

        ``cause`` (from the loop itself, e.g. a non-finite rotor demand) marks step ``n`` as
        the first bad one; otherwise the plant is asked (:meth:`Plant.divergence`).
        """
        ago = 0
        if cause is None:
            k = min(self.K - 1, max(0, (n - 1) // self.spm))  # the period that just ended
            found = self.plant.divergence(tuple(self.r_now[k].tolist()))
            if found is None:
                return False
            ago, cause = found
        n_keep = max(0, n - ago)
        self.n_keep = n_keep
        self.k_keep = min(self.K, -(-n_keep // self.spm))  # MPC samples with t_k < t of n_keep
        self.divergence = Divergence(t=n_keep * self.dt, cause=cause)
        return True

    def _sense(self, n: int, qp: list[float], v: list[float]) -> None:
        """Step ``n``'s measurement (and filter update): what the MPC will see (``seen``)."""
        env = self.env
        m = env.sm.position_velocity(n, qp[0], qp[1], qp[2], v[0], v[1], v[2])
        kf = env.kf
        if kf is None:
            self.seen = m
        elif env.sm.fresh(n):
            # the sample is from step s = n - L; the commands since the last sample's step
            s = n - env.latency
            kf.step_over(m[0], m[1], m[2], self._pieces(self.kf_at, s))
            self.kf_at = s
        elif kf.count == 0:  # no sample has arrived yet: the delay line's initial measurement
            self.seen = m

    def _pieces(self, a: int, b: int) -> list[tuple[float, float, float, float]]:
        """The commands applied over physics steps ``a .. b-1``: ``(h, ux, uy, uz)`` per
        controller step touched (physics step ``j`` runs under the u of controller step
        ``j // cpp``: the MPC's period, or PX4's on its own schedule)."""
        cpp, dt, out = self.cpp, self.dt, []
        while a < b:
            end = min(b, (a // cpp + 1) * cpp)
            out.append(((end - a) * dt, *self.u_hist[a // cpp]))
            a = end
        return out

    def _estimate_now(self, n: int, k: int | None = None) -> Any:
        """The filter's estimate brought to step ``n`` (the present): the latest sample's
        estimate extrapolated over the latency (and hold) window with the commands applied
        since, which are known (:meth:`KalmanFilter.predict_over`); at an MPC-rate row ``k``
        its covariance goes to ``x_cov[k]``."""
        kf = self.env.kf
        if kf.count == 0:
            return self.seen
        pieces = self._pieces(self.kf_at, n)
        if k is not None:
            self.x_cov[k] = kf.covariance_ahead((n - self.kf_at) * self.dt)
        return kf.predict_over(pieces)

    def _observed(self, x: np.ndarray, n: int, k: int | None = None) -> np.ndarray:
        """What the controller sees at physics step ``n`` of the true state ``x``: a
        measurement, or the filter's estimate brought to the present (at MPC-rate row ``k``
        its covariance is logged)."""
        p = self.seen if self.env.kf is None else self._estimate_now(n, k)
        if p is not None:  # a measurement or an estimate, not the true state
            x = np.array((p[0], p[3], p[1], p[4], p[2], p[5]))
        return x

    def _observe(self, n: int, x: np.ndarray | None = None) -> Observation:
        """The controller's observation at physics step ``n`` (n % cpp == 0). ``x``: the state
        the controller sees, when the MPC-rate row has it already."""
        j = n // self.cpp
        plant, env = self.plant, self.env
        if x is None:
            x = self._observed(plant.state(), n)
        q = plant.quaternion()
        w = plant.body_rates()
        if env.onboard:
            q = np.array(env.sm.attitude(n, *q.tolist()))
            w = np.array(env.sm.gyro(n, *w.tolist()))
        # the controller reads, it does not write: x may be the true state the row logs
        read_only(x, q, w)
        return Observation(
            t=float(self.tick_t[j]),
            state=State(position=x[0::2], velocity=x[1::2], quaternion=q, body_rates=w, x=x),
            reference=self._reference(j),
            limits=self.limits,
            period=self.cpp * self.dt,
        )

    def _control(self, n: int, x: np.ndarray | None = None) -> Generator[Any, Any, _Held | None]:
        """Controller step at physics step ``n`` (n % cpp == 0): yield the observation, receive
        the command (:class:`Simulation` drives this), check it and hold it. None when it is
        not a command: the run ends at ``n``."""
        self.pending_n = n
        cmd = yield self._observe(n, x)
        j = n // self.cpp
        held = self._command(cmd, float(self.yaw_tick[j]))
        if isinstance(held, str):
            self._fail(n, f"controller returned {held}")
            return None
        held.wall = self.last_wall
        fx, fy, fz = held.f_vec
        m = self.cfg.mass
        self.u_hist[j] = (fx / m, fy / m, fz / m - self.cfg.g)
        self.ctrl_f.append(held.f_vec)
        self.ctrl_time.append(self.last_wall)
        self.held = held
        return held

    def _command(self, cmd: Any, yaw_now: float) -> _Held | str:
        """What the loop holds for a command, or why it cannot (a one-line reason): the
        interface's checks (:func:`~quadmpc.sim.control.interface.check_command`), then the
        set-point (Sec. 3.4 for a thrust vector; the attitude as given otherwise)."""
        try:
            c = check_command(cmd, self.limits)
        except CommandError as exc:
            return str(exc)
        if c.quaternion is None:
            fx, fy, fz = c.thrust  # type: ignore[misc]
            sp = force_setpoint(fx, fy, fz, yaw_now if c.yaw is None else c.yaw)
            f_vec, f_mag, m_ref = (fx, fy, fz), sp.f, sp.m_ref
        else:
            f_mag = c.thrust  # type: ignore[assignment]
            qw, qx, qy, qz = c.quaternion
            m_ref = mrp_from_quat(qw, qx, qy, qz)
            f_vec = (
                f_mag * 2 * (qx * qz + qw * qy),
                f_mag * 2 * (qy * qz - qw * qx),
                f_mag * (1 - 2 * (qx * qx + qy * qy)),
            )
        return _Held(
            f_vec=f_vec,
            f=f_mag,
            m_ref=m_ref,
            y_pred=c.predicted_path,
            status=c.status or "ok",
            ok=c.ok,
            iterations=c.iterations,
            solve_time=c.solve_time,
        )

    def _row(self, k: int, n: int) -> None:
        """Log MPC-rate row ``k`` (at physics step n = k spm) with the command in force (its
        states are logged before the controller sees them, :meth:`_mpc_step`)."""
        held = self.held
        assert held is not None
        env = self.env
        if env.wind_on:
            self.wind[k] = env.W[n]
        self.f_cmd[k] = held.f_vec
        self.mrp_ref[k] = held.m_ref
        self.status.append(held.status)
        self.ok[k] = held.ok
        self.iters[k] = held.iterations
        self.qp_time[k] = held.wall if held.solve_time is None else held.solve_time
        self.row_ctrl_time[k] = held.wall
        y = held.y_pred
        N = self.cfg.N
        if y is None:
            self.y_pred[k] = self.r_now[k]
        elif y.shape[0] >= N:
            self.y_pred[k] = y[:N]
        else:
            self.y_pred[k, : y.shape[0]] = y
            self.y_pred[k, y.shape[0] :] = y[-1] if y.shape[0] else self.r_now[k]
        if self.observer is not None:
            self.observer(
                MPCSample(
                    k=k,
                    t=float(self.t[k]),
                    x=self.xs[k],
                    r_d=self.r_now[k],
                    f_cmd=self.f_cmd[k],
                    y_pred=self.y_pred[k],
                    quat=self.plant.quaternion(),
                    qp_status=held.status,
                    qp_iter=held.iterations,
                    qp_time=float(self.qp_time[k]),
                )
            )

    def _mpc_step(self, k: int, n: int) -> Generator[Any, Any, _Held | None]:
        """MPC-rate row ``k``: the controller's step when it falls here, then the row."""
        x_true = self.plant.state()
        x = self._observed(x_true, n, k)
        self.xs[k] = x_true  # logged before the controller has them (read-only, _observe)
        self.x_est[k] = x
        if n % self.cpp == 0:
            held = yield from self._control(n, x)
            if held is None:
                return None
        self._row(k, n)
        return self.held

    def run_ideal(self) -> Generator[Observation, Any, None]:
        """Thrust vector + disturbance as one world-frame force, held for Ts (the paper's plant)."""
        plant, spm, env = self.plant, self.spm, self.env
        m, d = plant.model, plant.data
        read_q = plant.fast_io()[0]
        read_v = plant.fast_velocity()
        step = mujoco.mj_step
        qlog, flog = self.qlog.extend, self.flog.extend
        plant.rotors_off()
        forces = self.forces
        air, sensed, W, drag = env.air, env.sensed, env.W, env.drag
        wind_on = env.wind_on
        ticks, cpp = self.ticks, self.cpp
        dx = dy = dz = 0.0
        ax = ay = az = 0.0  # drag force [N], world frame
        wx = wy = wz = 0.0
        n = 0
        for k in range(self.K):
            if k and self._diverged(n):
                return
            if sensed or air:
                qp, v = read_q(), read_v()
                if sensed:
                    self._sense(n, qp, v)
            held = yield from self._mpc_step(k, n)
            if held is None:  # the controller failed: the run ends here
                return
            fx, fy, fz = held.f_vec
            thrust = (fx, fy, fz)
            for i in range(spm):
                if n in forces:
                    dx, dy, dz = forces[n]
                if air or sensed:
                    if i:
                        qp, v = read_q(), read_v()
                        if sensed:
                            self._sense(n, qp, v)
                    if air:
                        if wind_on:
                            wx, wy, wz = W[n]
                        ax, ay, az = drag(
                            qp[3], qp[4], qp[5], qp[6], v[0] - wx, v[1] - wy, v[2] - wz
                        )
                        if i == 0:
                            self.f_drag[k] = (ax, ay, az)
                new = i == 0 or n in forces
                if ticks and i and n % cpp == 0:  # the controller's own steps between the rows
                    held = yield from self._control(n)
                    if held is None:
                        return
                    fx, fy, fz = held.f_vec
                    thrust = (fx, fy, fz)
                    new = True
                if air:  # the drag changes every step
                    plant.set_world_force((fx + dx + ax, fy + dy + ay, fz + dz + az))
                elif new:
                    plant.set_world_force((fx + dx, fy + dy, fz + dz))
                qlog(read_q())
                flog(thrust)
                step(m, d)
                n += 1
        self._diverged(n)

    def run_full(self, settings: RunSettings, ipp: int) -> Generator[Observation, Any, None]:
        """The cascade of Figure 1 at the inner-loop rate: the generator of the compiled loop
        when :attr:`kernels` is set, else of the Python loop. Not itself a generator: what the
        compiled loop needs before its first step (its kernel compiled for this run's argument
        types, or loaded from the cache) is done here, when :meth:`Simulation.start` calls it,
        before the run's clock starts."""
        vp = self.plant.params
        inner = inner_loop_for(vp, settings.gains, (self.cfg.f_min, self.cfg.f_max))
        if self.kernels is not None:
            compiled = self._run_compiled(self.kernels, inner, ipp)
            if compiled is not None:
                return compiled
            self.kernels = None  # its kernel could not be had (jit.compile_for warned)
        return self._run_python(inner, ipp)

    def _run_python(self, inner: InnerLoop, ipp: int) -> Generator[Observation, Any, None]:
        """The Python loop of :meth:`run_full` (plain floats in the hot loop)."""
        plant, spm, env = self.plant, self.spm, self.env
        vp = plant.params
        m, d = plant.model, plant.data
        read_q, read_w, rotor_ctrl, read_f = plant.fast_io()
        read_v = plant.fast_velocity()
        xfrc = plant.xfrc
        lagged = m.na > 0
        step = mujoco.mj_step
        thrust_of = inner.rotor_thrusts
        qappend, fappend, lappend = self.qlog.extend, self.flog.extend, self.laglog.extend
        forces = self.forces
        air, sensed, W, drag = env.air, env.sensed, env.W, env.drag
        wind_on, onboard, sm = env.wind_on, env.onboard, env.sm
        ticks, cpp = self.ticks, self.cpp
        ex = ey = ez = 0.0  # scenario force [N], world frame
        wx = wy = wz = 0.0
        n = 0
        nr = vp.n_rotors
        quad = nr == 4
        r: tuple = (0.0,) * nr + (False,)
        for k in range(self.K):
            if k and self._diverged(n):
                return
            if sensed:
                self._sense(n, read_q(), read_v())
            held = yield from self._mpc_step(k, n)
            if held is None:  # the controller failed: the run ends here
                return
            inner.set_reference(held.f, held.m_ref)
            for i in range(spm):
                if n in forces:
                    ex, ey, ez = forces[n]
                    if not air:
                        plant.set_world_force(forces[n])
                qp = read_q()
                if air or (sensed and i):
                    v = read_v()
                    if sensed and i:
                        self._sense(n, qp, v)
                    if air:
                        if wind_on:
                            wx, wy, wz = W[n]
                        ax, ay, az = drag(
                            qp[3], qp[4], qp[5], qp[6], v[0] - wx, v[1] - wy, v[2] - wz
                        )
                        xfrc[0] = ex + ax
                        xfrc[1] = ey + ay
                        xfrc[2] = ez + az
                        if i == 0:
                            self.f_drag[k] = (ax, ay, az)
                if ticks and i and n % cpp == 0:  # the controller's own steps between the rows
                    held = yield from self._control(n)
                    if held is None:
                        return
                    inner.set_reference(held.f, held.m_ref)
                if ipp == 1 or i % ipp == 0:
                    wx_b, wy_b, wz_b = read_w()
                    qw, qx, qy, qz = qp[3], qp[4], qp[5], qp[6]
                    if onboard:
                        qw, qx, qy, qz = sm.attitude(n, qw, qx, qy, qz)
                        wx_b, wy_b, wz_b = sm.gyro(n, wx_b, wy_b, wz_b)
                    try:
                        r = thrust_of(qw, qx, qy, qz, wx_b, wy_b, wz_b)
                    except ValueError as exc:  # non-finite demand: the vehicle diverged
                        self._diverged(n, f"non-finite rotor demand ({exc})")
                        return
                    if quad:
                        rotor_ctrl[0] = r[0]
                        rotor_ctrl[1] = r[1]
                        rotor_ctrl[2] = r[2]
                        rotor_ctrl[3] = r[3]
                    else:
                        for j in range(nr):
                            rotor_ctrl[j] = r[j]
                step(m, d)
                qappend(qp)
                fappend(r)  # rotor commands and the mixer's saturation flag
                if lagged:
                    lappend(read_f())  # what the lagged rotors really produced
                n += 1
        self._diverged(n)

    def _run_compiled(
        self, kern: Any, inner: InnerLoop, ipp: int
    ) -> Generator[Observation, Any, None] | None:
        """:meth:`run_full` with each controller period's physics steps in compiled code
        (:func:`quadmpc.sim.run._jit_kernels.period`): scenario forces, drag with the wind
        series, the onboard attitude and gyro errors and rotor lag act in the compiled step; the
        position / velocity measurements and the filter are fed, after each period, from the
        logged states of its steps (the MPC reads them only at its period); the MPC-rate rows,
        the controller and the divergence test stay here. The compiled step also ends a period
        at the step the vehicle flips or leaves the box (the Python loop sees that at the
        period's end). Same logs, in the same order, as the Python loop.

        Not itself a generator: the buffers are made and the kernel compiled (or loaded) for
        their types now (:func:`quadmpc.sim.run.jit.compile_for`), so that the first period
        does not compile inside the run's clock; None when that fails (the Python loop then)."""
        plant, spm, env = self.plant, self.spm, self.env
        m, d = plant.model, plant.data
        nr = plant.params.n_rotors
        a0 = plant.params.actuator_ids[0]
        q0, v0 = plant.params.qpos_adr, plant.params.dof_adr
        io = (
            d.qpos[q0 : q0 + 7],
            d.qvel[v0 + 3 : v0 + 6],
            d.qvel[v0 : v0 + 3],
            d.ctrl[a0 : a0 + nr],
            d.actuator_force[a0 : a0 + nr],
            plant.xfrc,
        )
        lagged = m.na > 0
        sensed = env.sensed
        total = self.K * spm
        qbuf = np.zeros(total * 7)
        fbuf = np.zeros(total * (nr + 1))
        lbuf = np.zeros(total * nr if lagged else 1)
        vbuf = np.zeros(total * 3 if sensed else 1)
        opts = (spm, ipp, lagged, sensed)
        steps = sorted(s for s in self.forces if 0 <= s < total)
        fstep = np.array(steps, dtype=np.int64)
        fval = np.array([self.forces[s] for s in steps], dtype=float).reshape(-1, 3)
        kx, ky, kz = env.drag.args if env.drag is not None else (0.0, 0.0, 0.0)
        W = env.W_array
        air = (env.air, env.wind_on, W, float(kx), float(ky), float(kz))
        att, gyr = env.sm.onboard_draws() if env.onboard else (np.zeros((1, 4)), np.zeros((1, 3)))
        onboard = (env.onboard, att, gyr)
        st = np.zeros(2, dtype=np.int64)  # next physics step, next scenario force
        fst = np.zeros(3)  # the scenario force in force [N]
        rbuf = np.zeros(nr + 1)  # the commands in force and the saturation flag
        rout = np.zeros(nr)
        ref = np.zeros(5)
        gains, mk = inner.kernel_args
        mp, dp = m._address, d._address
        period = kern.period
        sense = self._sense
        read_q, read_v = plant.fast_io()[0], plant.fast_velocity()
        if self.K:  # compiled for the first period's arguments (every period's types)
            logs0 = (qbuf, fbuf, lbuf, vbuf, self.f_drag[0])
            first = (mp, dp, io, logs0, st, fst, opts, fstep, fval, air, onboard, ref, gains, mk)
            if not jit.compile_for(period, *first, rbuf, rout, self.r_now[0]):
                return None

        def keep(n: int) -> None:
            self.qlog = qbuf[: n * 7]  # type: ignore[assignment]
            self.flog = fbuf[: n * (nr + 1)]  # type: ignore[assignment]
            if lagged:
                self.laglog = lbuf[: n * nr]  # type: ignore[assignment]

        sm = env.sm
        hold = sm.hold if sm is not None else 1
        lat = sm.latency if sm is not None else 0

        def replay(a: int, b: int) -> None:
            """The measurements of steps a .. b-1 (and the filter's updates), from the logs.
            Only the steps that take a sample or bring one to the filter change anything: at
            the others ``_sense`` only sets ``seen``, which the next period's first step
            (sensed live, before the MPC reads it) overwrites, so they are skipped."""
            # the steps j with j % hold == 0 (a sample is taken) or j - latency >= 0 and
            # (j - latency) % hold == 0 (one arrives, SensorModel.fresh), in order
            taken = range(a + (-a) % hold, b, hold)
            a2 = max(a, lat)
            arrive = range(a2 + (lat - a2) % hold, b, hold)
            for j in sorted({*taken, *arrive}) if lat % hold else taken:
                sense(j, qbuf[7 * j : 7 * j + 7].tolist(), vbuf[3 * j : 3 * j + 3].tolist())

        # the compiled step tests the flip, the box and finiteness at every physics step (code
        # 1 ends its period there); MuJoCo's instability warning is the one test left to
        # Plant.divergence between periods, so it runs only when either has fired
        unstable = plant.unstable

        def periods() -> Generator[Observation, Any, None]:
            n = 0
            for k in range(self.K):
                if k and unstable() and self._diverged(n):
                    return
                if sensed:
                    sense(n, read_q(), read_v())
                held = yield from self._mpc_step(k, n)
                if held is None:  # the controller failed: the run ends here
                    return
                inner.set_reference(held.f, held.m_ref)
                ref[:] = inner.reference
                logs = (qbuf, fbuf, lbuf, vbuf, self.f_drag[k])
                n0 = n
                try:
                    code = period(
                        mp, dp, io, logs, st, fst, opts, fstep, fval, air, onboard, ref, gains, mk,
                        rbuf, rout, self.r_now[k],
                    )  # fmt: skip
                except ValueError as exc:  # non-finite demand: the vehicle diverged
                    n = int(st[0])
                    keep(n)
                    if sensed:
                        replay(n0 + 1, n + 1)
                    self._diverged(n, f"non-finite rotor demand ({exc})")
                    return
                n = int(st[0])
                keep(n)
                if sensed:
                    replay(n0 + 1, n)
                if code and self._diverged(n):
                    return
            self._diverged(n)

        return periods()

    def result(self, sc: Scenario, settings: RunSettings, cfg: MPCConfig, wall: float) -> RunResult:
        nk, kk = self.n_keep, self.k_keep

        def rows(log: array, width: int) -> np.ndarray:
            return np.frombuffer(log, dtype=float).reshape(-1, width)[:nk]

        q = rows(self.qlog, 7)
        pos, quat = q[:, 0:3], q[:, 3:7]
        n = q.shape[0]
        nr = self.plant.params.n_rotors
        if settings.mode == "ideal":
            rotor = np.zeros((n, nr))
            f_act = rows(self.flog, 3)
            saturated = np.zeros(n, dtype=bool)
        else:
            cmd = rows(self.flog, nr + 1)
            saturated = cmd[:, nr] > 0.5
            rotor = rows(self.laglog, nr) if len(self.laglog) else cmd[:, :nr]
            # what the rotors produce: a weak rotor ([vehicle] rotor_thrust_scale) gives less
            # than its command (MuJoCo's gear scales the actuator force)
            scale = self.plant.real["rotor_thrust_scale"]
            if any(s != 1.0 for s in scale):
                rotor = rotor * np.asarray(scale)
            # the collective: the rotors' sum (a body-wrench vehicle: its thrust actuator's)
            f_act = body_z(quat) * (rotor @ self.plant.params.effectiveness_matrix()[0])[:, None]
        vp = self.plant.params
        # the controller steps before the end (ceil(nk / cpp): those at physics steps < nk)
        n_ctrl = min(len(self.ctrl_f), -(-nk // self.cpp))
        return RunResult(
            scenario=sc,
            settings=settings,
            mpc_config=cfg,
            vehicle={
                "mass": vp.mass,
                "inertia": vp.inertia.tolist(),
                "thrust_min": vp.thrust_min,
                "thrust_max": vp.thrust_max,
                "rotor_lag_tau": vp.rotor_lag_tau,
                "timestep": self.dt,
                "rotor_drag": list(vp.rotor_drag),
                "real": self.plant.real,
            },
            t=self.t[:kk],
            x=self.xs[:kk],
            r_d=self.r_now[:kk],
            f_cmd=self.f_cmd[:kk],
            mrp_ref=self.mrp_ref[:kk],
            qp_status=np.asarray(self.status[:kk], dtype=object),
            qp_ok=self.ok[:kk],
            qp_iter=self.iters[:kk],
            qp_time=self.qp_time[:kk],
            y_pred=self.y_pred[:kk],
            x_est=self.x_est[:kk],
            x_cov=None if self.x_cov is None else self.x_cov[:kk],
            wind=self.wind[:kk],
            f_drag=self.f_drag[:kk],
            yaw_ref=self.yaw_ref[:kk],
            t_phys=self.dt * np.arange(n),
            pos=pos,
            quat=quat,
            rotor=rotor,
            f_act=f_act,
            saturated=saturated,
            dt=self.dt,
            wall_s=wall,
            divergence=self.divergence,
            error=self.error,
            ctrl_time_row=self.row_ctrl_time[:kk],
            ctrl_time=np.array(self.ctrl_time[:n_ctrl], dtype=float),
            f_cmd_ctrl=np.array(self.ctrl_f[:n_ctrl], dtype=float).reshape(-1, 3),
            t_ctrl=np.array(self.tick_t[:n_ctrl], dtype=float),
        )
