"""Point-mass backend: the paper's double-integrator robots (SPEC §1, eq. 1), vectorised.

``PointMassSwarm`` integrates ṗ = v, v̇ = u with semi-implicit Euler at the control period ``dt``;
:func:`simulate` runs any :class:`~herdsim.controllers.base.SwarmController` on a
:class:`~herdsim.envs.scenarios.Scenario` and records a :class:`Trajectory` at a chosen stride.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from herdsim.controllers.base import SwarmController, SwarmState, as_state, check_range
from herdsim.envs import metrics
from herdsim.envs.io import write_npz
from herdsim.envs.scenarios import Scenario

if TYPE_CHECKING:
    from herdsim.envs.faults import FaultConfig


class PointMassSwarm:
    """n double integrators in d dimensions.

    Args:
        positions: ``(n, d)`` initial positions, m.
        velocities: ``(n, d)`` initial velocities, m/s (zeros if None).
        dt: integration step, s.

    ``alive`` is an ``(n,)`` bool mask; a robot removed with :meth:`fail` stops where it is (v = 0)
    and ignores further accelerations.
    """

    def __init__(self, positions: np.ndarray, velocities: np.ndarray | None = None, dt: float = 0.01) -> None:
        check_range("PointMassSwarm", "dt", dt, 0.0, low_open=True)
        velocities = np.zeros_like(positions, dtype=float) if velocities is None else velocities
        state = as_state(positions, velocities)
        self.positions, self.velocities = state.positions, state.velocities
        self.dt = float(dt)
        self.time = 0.0
        self.alive = np.ones(self.n, dtype=bool)

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    def state(self) -> SwarmState:
        """The current state (copies, so a controller cannot alias the integrator's arrays)."""
        return SwarmState(self.positions.copy(), self.velocities.copy(), self.time)

    def fail(self, robots: np.ndarray) -> None:
        """Remove ``robots`` (indices or an ``(n,)`` bool mask): frozen in place from now on."""
        self.alive[robots] = False
        self.velocities[robots] = 0.0

    def step(self, accelerations: np.ndarray) -> None:
        """Advance the alive robots by ``dt`` under ``(n, d)`` accelerations (m/s²): v += u dt, p += v dt."""
        u = np.asarray(accelerations, dtype=float)
        if u.shape != self.positions.shape:
            raise ValueError(f"accelerations must have shape {self.positions.shape}; got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError("accelerations contain NaN or inf; the swarm state was left unchanged")
        self.velocities += np.where(self.alive[:, None], u, 0.0) * self.dt
        self.positions += self.velocities * self.dt
        self.time += self.dt


@dataclass
class Trajectory:
    """A recorded run. Arrays are stacked over T recorded instants.

    Attributes:
        times: ``(T,)`` s.
        positions, velocities: ``(T, n, d)``.
        p_hat, v_hat: ``(T, n, d)`` virtual-centre estimates (None for laws without negotiation).
        herding: ``(T, n)`` bool role flags (None where the law has no roles).
        metrics: name → ``(T,)`` series of :func:`herdsim.envs.metrics.snapshot`.
        info: free-form description (scenario, controller, parameters).
        alive: ``(T, n)`` bool, robots not yet failed (None for runs without faults). A failed robot's
            position stays where it failed, its velocity is 0, its p̂ / v̂ are NaN and its role False;
            the metrics cover the alive robots only.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    p_hat: np.ndarray | None
    v_hat: np.ndarray | None
    herding: np.ndarray | None
    metrics: dict[str, np.ndarray]
    info: dict = field(default_factory=dict)
    alive: np.ndarray | None = None

    _ARRAYS: ClassVar[tuple[str, ...]] = (
        "times", "positions", "velocities", "p_hat", "v_hat", "herding", "alive",
    )

    def final_metrics(self) -> dict[str, float]:
        """The last recorded value of every metric."""
        return {k: float(v[-1]) for k, v in self.metrics.items()}

    def save(self, path: str | Path) -> None:
        """Write the trajectory to a compressed ``.npz`` atomically."""
        arrays = {k: getattr(self, k) for k in self._ARRAYS if getattr(self, k) is not None}
        arrays.update({f"metric_{k}": v for k, v in self.metrics.items()})
        write_npz(path, info=np.array(json.dumps(self.info)), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a trajectory written by :meth:`save`."""
        with np.load(path) as data:
            fields = {k: data.get(k) for k in cls._ARRAYS}
            series = {k[len("metric_"):]: data[k] for k in data.files if k.startswith("metric_")}
            return cls(**fields, metrics=series, info=json.loads(str(data["info"])))


def centre_target(scenario: Scenario, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the negotiated centre should be at ``t``: the reference, or the initial centroid at rest."""
    if scenario.reference is not None:
        s = scenario.reference(t)
        return s.position, s.velocity
    centroid = scenario.positions.mean(axis=0)
    return centroid, np.zeros_like(centroid)


def simulate(
    scenario: Scenario,
    controller: SwarmController,
    *,
    duration: float | None = None,
    dt: float = 0.01,
    record_every: int = 10,
    initialise: bool = False,
    progress: Callable[[int, int], None] | None = None,
    faults: FaultConfig | None = None,
) -> Trajectory:
    """Run ``controller`` on ``scenario`` with the point-mass backend.

    Args:
        scenario: initial state, informed mask and reference.
        controller: any law with the shared call shape.
        duration: simulated seconds (default: ``scenario.duration``).
        dt: control and integration step, s.
        record_every: record every this many steps (and the last one).
        initialise: run the controller's negotiation-only initialisation phase first, if it has one.
        progress: called as ``progress(step, total_steps)`` after each step.
        faults: failures, network and sensing faults (:mod:`herdsim.envs.faults`). Its comms and sensing
            models are installed in ``controller`` in place (:meth:`FaultConfig.equip`). A failed robot
            is removed: the controller sees only the alive robots and is told through its optional
            ``retain(keep)`` method (controllers without one must hold no per-robot state).

    Returns:
        The recorded :class:`Trajectory`.
    """
    check_range("simulate", "record_every", record_every, 1)
    duration = scenario.duration if duration is None else duration
    check_range("simulate", "duration", duration, 0.0, low_open=True)
    swarm = PointMassSwarm(scenario.positions, scenario.velocities, dt)
    fail_time = None
    if faults is not None:
        rng = faults.rng()
        fail_time = faults.schedule(swarm.n, rng).failure_times(swarm.n)
        if np.count_nonzero(np.isfinite(fail_time)) > swarm.n - 2:
            raise ValueError(f"simulate: the failure schedule leaves fewer than 2 of {swarm.n} robots alive")
        faults.equip(controller, rng)
    controller.reset(swarm.state(), informed=scenario.informed, reference=scenario.reference)
    if initialise and hasattr(controller, "initialise"):
        controller.initialise(swarm.state(), dt)
    total = round(duration / dt)
    rows: list[tuple] = []

    def record() -> None:
        centre = getattr(controller, "centre", None)
        herding = getattr(controller, "herding", None)
        p_ref, v_ref = centre_target(scenario, swarm.time)
        alive = swarm.alive
        snap = metrics.snapshot(
            swarm.positions[alive], swarm.velocities[alive], scenario.r_s, herding=herding,
            p_hat=None if centre is None else centre.p_hat, v_hat=None if centre is None else centre.v_hat,
            p_ref=p_ref, v_ref=v_ref,
        )
        if faults is not None:
            snap["alive"] = float(alive.sum())
        rows.append((
            swarm.time, swarm.positions.copy(), swarm.velocities.copy(),
            None if centre is None else _scatter(centre.p_hat, alive, np.nan),
            None if centre is None else _scatter(centre.v_hat, alive, np.nan),
            None if herding is None else _scatter(herding, alive, False), snap,
            None if faults is None else alive.copy(),
        ))

    def apply_failures() -> None:  # robots due by now: out of every step starting at or after t_f
        failing = swarm.alive & (fail_time <= swarm.time + 1e-9)
        if failing.any():
            if hasattr(controller, "retain"):
                controller.retain(~failing[swarm.alive])
            swarm.fail(failing)

    if fail_time is not None:
        apply_failures()
    record()
    for k in range(1, total + 1):
        swarm.step(_scatter(controller(_alive_state(swarm), dt), swarm.alive, 0.0))
        if fail_time is not None:
            apply_failures()
        if k % record_every == 0 or k == total:
            record()
        if progress is not None:
            progress(k, total)
    info = {"scenario": scenario.name, "controller": controller.name, "dt": dt}
    if faults is not None:
        info["faults"] = faults.describe()
    return _stack(rows, info=info)


def _alive_state(swarm: PointMassSwarm) -> SwarmState:
    """The state of the alive robots only (the whole swarm while none has failed)."""
    state = swarm.state()
    if swarm.alive.all():
        return state
    return SwarmState(state.positions[swarm.alive], state.velocities[swarm.alive], state.time)


def _scatter(values: np.ndarray, alive: np.ndarray, fill: float) -> np.ndarray:
    """Rows of the alive robots, ``(n_alive, ...)``, spread to ``(n, ...)`` with ``fill`` for the failed."""
    if alive.all():
        return values.copy()
    out = np.full((alive.size, *values.shape[1:]), fill, dtype=values.dtype)
    out[alive] = values
    return out


def _stack(rows: list[tuple], info: dict) -> Trajectory:
    times, pos, vel, p_hat, v_hat, herding, snaps, alive = zip(*rows, strict=True)

    def maybe(seq: tuple) -> np.ndarray | None:
        return None if seq[-1] is None or any(s is None for s in seq) else np.stack(seq)

    series = {k: np.array([s[k] for s in snaps], dtype=float) for k in snaps[0]}
    return Trajectory(np.array(times), np.stack(pos), np.stack(vel), maybe(p_hat), maybe(v_hat), maybe(herding),
                      series, info, maybe(alive))
