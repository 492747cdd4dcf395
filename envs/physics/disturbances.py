"""Disturbances of the MuJoCo quadrotor swarm: wind with gusts, and per-drone vehicle randomisation.

**Wind** (:class:`WindConfig`, :class:`WindField`): the air velocity at drone i is a constant mean plus a
gust, ``w_i(t) = w̄ + g_i(t)``, each gust component an Ornstein–Uhlenbeck process (stationary standard
deviation σ per axis, correlation time τ; autocorrelation ``σ² exp(-|Δt|/τ)``). This is the Dryden model's
longitudinal component (a first-order filter of white noise with τ = L/V), used on all three axes. Gusts
are independent per drone, or share a common part with correlation ``correlation`` between any two
drones. The force on each drone is linear (rotor) drag in the air-relative velocity,
``F_i = c (w_i − v_i)`` N, held over one control step (``QuadrotorSwarm.external_force``); with it set,
leave ``FlightConfig.drag_coefficient`` at 0 (it would count the still-air part twice).

**Vehicle randomisation** (:class:`VehicleRandomization`): each drone draws uniform scale factors of its
mass, its inertia, each rotor's thrust constant and its motor time constant; :func:`apply_vehicles` writes
them into the swarm's own model copy and rotor model, while the flight stack keeps the nominal values
(the controller is tuned for the nominal vehicle). Hover then settles with the altitude-hold offset
``Δz = (1 − m / (m_0 k̄)) g / k_pz`` (k̄: the drone's mean thrust scale), e.g. −3.1 cm for +5 % mass.

    wind = WindField(WindConfig(mean=(2.0, 0.0, 0.0), gust_sigma=(0.5, 0.5, 0.2)), n=50, dt=0.02)
    wind.reset(rng)
    swarm.external_force = wind.force(swarm.velocities())    # then swarm.step_...; wind.step()
    apply_vehicles(swarm, VehicleRandomization(mass=(0.95, 1.05)).sample(50, rng))

All randomness comes from the generator passed in (the episode's; no config here holds a seed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from herdsim.controllers.base import check_range

if TYPE_CHECKING:  # MuJoCo is imported only where a swarm is built (the point-mass env never needs it)
    from herdsim.envs.physics.quadrotor import QuadrotorSwarm


def _vector(owner: str, name: str, value: object, low: float | None = None) -> tuple[float, float, float]:
    """A 3-vector of finite floats (each ``>= low``); ``ValueError`` naming the field otherwise."""
    try:
        values = tuple(float(x) for x in np.asarray(value, dtype=float).reshape(-1))
    except (TypeError, ValueError):
        values = ()
    if len(values) != 3:
        raise ValueError(f"{owner}.{name} = {value!r} is invalid: give three numbers (x, y, z)")
    for axis, x in zip("xyz", values, strict=True):
        check_range(owner, f"{name}[{axis}]", x, low)
    return values


def _interval(owner: str, name: str, value: object) -> tuple[float, float]:
    """A scale-factor range ``(low, high)`` with ``0 < low <= high``; ``ValueError`` naming the field."""
    try:
        low, high = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} = {value!r} is invalid: give a range (low, high)") from None
    check_range(owner, f"{name}[0]", low, 0.0, low_open=True)
    check_range(owner, f"{name}[1]", high, low)
    return low, high


# --- wind ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WindConfig:
    """Constant wind plus Ornstein–Uhlenbeck gusts, applied as air-relative drag (see the module docstring)."""

    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Constant wind velocity w̄ (m/s, world ENU; (2, 0, 0) blows towards +x at 2 m/s)."""
    gust_sigma: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Stationary standard deviation σ of each gust velocity component (m/s per axis, ≥ 0)."""
    gust_time_constant: float = 2.0
    """Correlation time τ of the gusts (s, > 0): autocorrelation exp(-Δt/τ)."""
    correlation: float = 0.0
    """Correlation in [0, 1] between two drones' gusts (0: independent per drone; 1: one gust for all)."""
    drag_coefficient: float = 0.35
    """c of the force F = c (w − v) (N·s/m; ≈ rotor drag of the 1.3 kg quadrotor: 2 m/s gives 0.7 N)."""

    def __post_init__(self) -> None:
        owner = "WindConfig"
        object.__setattr__(self, "mean", _vector(owner, "mean", self.mean))
        object.__setattr__(self, "gust_sigma", _vector(owner, "gust_sigma", self.gust_sigma, 0.0))
        check_range(owner, "gust_time_constant", self.gust_time_constant, 0.0, low_open=True)
        check_range(owner, "correlation", self.correlation, 0.0, 1.0)
        check_range(owner, "drag_coefficient", self.drag_coefficient, 0.0)


def ou_decay(dt: float, tau: float) -> tuple[float, float]:
    """Exact one-step factors of a unit-variance OU process: ``g ← a g + b ξ``, ``a = e^{-dt/τ}``,
    ``b = sqrt(1 − a²)`` (ξ standard normal); stationary for any ``dt``."""
    a = math.exp(-dt / tau)
    return a, math.sqrt(1.0 - a * a)


class WindField:
    """The wind at each of ``n`` drones, advanced once per control step of ``dt`` s.

    ``velocity`` ``(n, 3)`` m/s is the air velocity now; :meth:`force` the drag force for given drone
    velocities; :meth:`step` advances the gusts by ``dt`` (exact OU transition, so the statistics do not
    depend on ``dt``). :meth:`reset` draws the gusts from their stationary distribution.

    Args:
        config: the wind.
        n: number of drones.
        dt: control step (s).
    """

    def __init__(self, config: WindConfig, n: int, dt: float) -> None:
        check_range("WindField", "n", n, 1)
        check_range("WindField", "dt", dt, 0.0, low_open=True)
        self.config, self.n, self.dt = config, int(n), float(dt)
        self._mean = np.asarray(config.mean)
        self._sigma = np.asarray(config.gust_sigma)
        self._shared_weight = math.sqrt(config.correlation)
        self._own_weight = math.sqrt(1.0 - config.correlation)
        self._a, self._b = ou_decay(self.dt, config.gust_time_constant)
        self._own = np.zeros((self.n, 3))  # unit-variance OU states: per drone and common
        self._common = np.zeros(3)
        self._rng: np.random.Generator | None = None
        self.velocity = np.tile(self._mean, (self.n, 1))
        self._force = np.zeros((self.n, 3))

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new realisation from ``rng`` (gusts drawn from their stationary distribution)."""
        self._rng = rng
        self._own = rng.standard_normal((self.n, 3))
        self._common = rng.standard_normal(3)
        self._update_velocity()

    def step(self) -> np.ndarray:
        """Advance the gusts by ``dt``; returns the new ``(n, 3)`` wind velocity (m/s, a view)."""
        if self._rng is None:
            raise RuntimeError("WindField.step called before reset(rng)")
        a, b = self._a, self._b
        self._own *= a
        self._own += b * self._rng.standard_normal((self.n, 3))
        self._common = a * self._common + b * self._rng.standard_normal(3)
        self._update_velocity()
        return self.velocity

    def force(self, velocities: np.ndarray) -> np.ndarray:
        """``(n, 3)`` drag force ``c (w − v)`` (N) on drones moving at ``velocities`` ``(n, 3)`` m/s (a view)."""
        np.subtract(self.velocity, velocities, out=self._force)
        self._force *= self.config.drag_coefficient
        return self._force

    def _update_velocity(self) -> None:
        gust = self._own_weight * self._own + self._shared_weight * self._common
        np.multiply(gust, self._sigma, out=self.velocity)
        self.velocity += self._mean


# --- vehicle randomisation -----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class VehicleSample:
    """Drawn scale factors of each drone's parameters over the nominal vehicle.

    Attributes:
        mass: ``(n,)`` mass scale.
        inertia: ``(n,)`` inertia scale (all three principal moments).
        thrust: ``(n, 4)`` rotor thrust-constant scale (thrust produced over thrust commanded).
        motor_time_constant: ``(n,)`` motor time constant scale.
    """

    mass: np.ndarray
    inertia: np.ndarray
    thrust: np.ndarray
    motor_time_constant: np.ndarray


@dataclass(frozen=True)
class VehicleRandomization:
    """Uniform ranges ``(low, high)`` of per-drone scale factors over the nominal vehicle (1 = nominal)."""

    mass: tuple[float, float] = (1.0, 1.0)
    """Mass scale (gravity and inertia to forces both see it)."""
    inertia: tuple[float, float] = (1.0, 1.0)
    """Scale of the three principal moments of inertia (one factor per drone keeps the tensor physical)."""
    thrust: tuple[float, float] = (1.0, 1.0)
    """Thrust-constant scale, drawn per rotor (the rotors of one drone differ; yaw torque scales with it)."""
    motor_time_constant: tuple[float, float] = (1.0, 1.0)
    """Scale of the first-order motor lag τ, per drone."""

    def __post_init__(self) -> None:
        owner = "VehicleRandomization"
        for name in ("mass", "inertia", "thrust", "motor_time_constant"):
            object.__setattr__(self, name, _interval(owner, name, getattr(self, name)))

    def sample(self, n: int, rng: np.random.Generator) -> VehicleSample:
        """Scale factors for ``n`` drones, uniform in each range."""
        return VehicleSample(
            mass=rng.uniform(*self.mass, size=n), inertia=rng.uniform(*self.inertia, size=n),
            thrust=rng.uniform(*self.thrust, size=(n, 4)),
            motor_time_constant=rng.uniform(*self.motor_time_constant, size=n),
        )


def apply_vehicles(swarm: QuadrotorSwarm, sample: VehicleSample) -> None:
    """Give ``swarm``'s drones the sampled parameters (absolute: nominal × scale, so re-applying is safe).

    Writes the masses and principal inertias of the swarm's own model copy and its rotor gains and lags
    (:meth:`QuadrotorSwarm.set_vehicle_parameters`); the flight stack keeps the nominal vehicle.
    """
    from herdsim.envs.physics.quadrotor import build_model

    nominal = build_model(swarm.n, swarm.config)
    ids = swarm.body_ids
    swarm.set_vehicle_parameters(
        masses=nominal.body_mass[ids] * sample.mass,
        inertias=nominal.body_inertia[ids] * sample.inertia[:, None],
        thrust_scale=sample.thrust,
        motor_time_constants=swarm.config.motor_time_constant * sample.motor_time_constant,
    )


__all__ = ["VehicleRandomization", "VehicleSample", "WindConfig", "WindField", "apply_vehicles", "ou_decay"]
