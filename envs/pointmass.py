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
from typing import ClassVar

import numpy as np

from herdsim.controllers.base import SwarmController, SwarmState, as_state, check_range
from herdsim.envs import metrics
from herdsim.envs.io import write_npz
from herdsim.envs.scenarios import Scenario


class PointMassSwarm:
    """n double integrators in d dimensions.

    Args:
        positions: ``(n, d)`` initial positions, m.
        velocities: ``(n, d)`` initial velocities, m/s (zeros if None).
        dt: integration step, s.
    """

    def __init__(self, positions: np.ndarray, velocities: np.ndarray | None = None, dt: float = 0.01) -> None:
        check_range("PointMassSwarm", "dt", dt, 0.0, low_open=True)
        velocities = np.zeros_like(positions, dtype=float) if velocities is None else velocities
        state = as_state(positions, velocities)
        self.positions, self.velocities = state.positions, state.velocities
        self.dt = float(dt)
        self.time = 0.0

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    def state(self) -> SwarmState:
        """The current state (copies, so a controller cannot alias the integrator's arrays)."""
        return SwarmState(self.positions.copy(), self.velocities.copy(), self.time)

    def step(self, accelerations: np.ndarray) -> None:
        """Advance by ``dt`` under ``(n, d)`` accelerations (m/s²): v += u dt, then p += v dt."""
        u = np.asarray(accelerations, dtype=float)
        if u.shape != self.positions.shape:
            raise ValueError(f"accelerations must have shape {self.positions.shape}; got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError("accelerations contain NaN or inf; the swarm state was left unchanged")
        self.velocities += u * self.dt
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
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    p_hat: np.ndarray | None
    v_hat: np.ndarray | None
    herding: np.ndarray | None
    metrics: dict[str, np.ndarray]
    info: dict = field(default_factory=dict)

    _ARRAYS: ClassVar[tuple[str, ...]] = ("times", "positions", "velocities", "p_hat", "v_hat", "herding")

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

    Returns:
        The recorded :class:`Trajectory`.
    """
    check_range("simulate", "record_every", record_every, 1)
    duration = scenario.duration if duration is None else duration
    check_range("simulate", "duration", duration, 0.0, low_open=True)
    swarm = PointMassSwarm(scenario.positions, scenario.velocities, dt)
    controller.reset(swarm.state(), informed=scenario.informed, reference=scenario.reference)
    if initialise and hasattr(controller, "initialise"):
        controller.initialise(swarm.state(), dt)
    total = round(duration / dt)
    rows: list[tuple] = []

    def record() -> None:
        centre = getattr(controller, "centre", None)
        herding = getattr(controller, "herding", None)
        p_ref, v_ref = centre_target(scenario, swarm.time)
        snap = metrics.snapshot(
            swarm.positions, swarm.velocities, scenario.r_s, herding=herding,
            p_hat=None if centre is None else centre.p_hat, v_hat=None if centre is None else centre.v_hat,
            p_ref=p_ref, v_ref=v_ref,
        )
        rows.append((
            swarm.time, swarm.positions.copy(), swarm.velocities.copy(),
            None if centre is None else centre.p_hat.copy(), None if centre is None else centre.v_hat.copy(),
            None if herding is None else herding.copy(), snap,
        ))

    record()
    for k in range(1, total + 1):
        swarm.step(controller(swarm.state(), dt))
        if k % record_every == 0 or k == total:
            record()
        if progress is not None:
            progress(k, total)
    return _stack(rows, info={"scenario": scenario.name, "controller": controller.name, "dt": dt})


def _stack(rows: list[tuple], info: dict) -> Trajectory:
    times, pos, vel, p_hat, v_hat, herding, snaps = zip(*rows, strict=True)

    def maybe(seq: tuple) -> np.ndarray | None:
        return None if seq[-1] is None or any(s is None for s in seq) else np.stack(seq)

    series = {k: np.array([s[k] for s in snaps], dtype=float) for k in snaps[0]}
    return Trajectory(np.array(times), np.stack(pos), np.stack(vel), maybe(p_hat), maybe(v_hat), maybe(herding),
                      series, info)
