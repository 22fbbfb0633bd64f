"""All the conditions of one run, beyond the paper's nominal flight, in one validated value.

A :class:`Conditions` is part of a scenario (``Scenario.conditions``); every field's default is
"off", so ``Conditions()`` is the paper's nominal run: the vehicle is the MJCF, the air is
still, the controllers read the true state. The TOML tables ``[vehicle]``, ``[wind]``,
``[aero]``, ``[sensors]`` and ``[estimator]`` map to the fields one to one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from quadmpc.errors import ConfigError
from quadmpc.sim.conditions import Vec3
from quadmpc.sim.conditions.aero import AeroConfig
from quadmpc.sim.conditions.estimator import KalmanConfig
from quadmpc.sim.conditions.sensors import SensorConfig
from quadmpc.sim.conditions.vehicle import VehicleConfig
from quadmpc.sim.conditions.wind import WindConfig

__all__ = ["Conditions"]


@dataclass(frozen=True)
class Conditions:
    """The conditions of one run (each off by default).

    Parameters
    ----------
    vehicle : VehicleConfig
        How the simulated vehicle differs from the MJCF that the controllers know.
    wind : WindConfig
        Mean wind, Dryden turbulence and gusts (world frame).
    aero : AeroConfig or None
        Rotor drag. None (no ``[aero]`` table): no drag in still air, and the vehicle's
        documented coefficients (the MJCF's ``rotor_drag``) as soon as there is wind, since
        wind acts on a multirotor only through drag. An explicit ``AeroConfig`` is used as
        given, also with wind (``drag = [0, 0, 0]`` then turns the wind's effect off).
    sensors : SensorConfig
        Noise, bias, latency and rate of what the controllers see.
    estimator : KalmanConfig
        ``enabled``: the MPC gets a Kalman filter's position and velocity instead of the
        measurement.
    """

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    aero: AeroConfig | None = None
    sensors: SensorConfig = field(default_factory=SensorConfig)
    estimator: KalmanConfig = field(default_factory=KalmanConfig)

    def __post_init__(self) -> None:
        for name, cls in (
            ("vehicle", VehicleConfig),
            ("wind", WindConfig),
            ("sensors", SensorConfig),
            ("estimator", KalmanConfig),
        ):
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"conditions.{name} must be a {cls.__name__}")
        if self.aero is not None and not isinstance(self.aero, AeroConfig):
            raise ConfigError("conditions.aero must be an AeroConfig or None")

    def drag(self, vehicle_default: Vec3) -> Vec3 | None:
        """The drag coefficients of the run [N/(m/s)], or None when there is no drag at all."""
        if self.aero is not None:
            return self.aero.drag if self.aero.enabled else None
        return vehicle_default if self.wind.enabled else None

    @property
    def sensed(self) -> bool:
        """True when the controllers do not read the true state (noise, latency, a filter)."""
        return self.sensors.enabled or self.estimator.enabled

    @property
    def nominal(self) -> bool:
        """True when nothing differs from the paper's nominal run."""
        return not (
            self.vehicle.enabled
            or self.wind.enabled
            or (self.aero is not None and self.aero.enabled)
            or self.sensed
        )
