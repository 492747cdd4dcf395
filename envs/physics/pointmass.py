"""Point-mass backend: the paper's double-integrator robots (SPEC §1, eq. 1), vectorised.

``PointMassSwarm`` integrates ṗ = v, v̇ = u with semi-implicit Euler at the control period ``dt`` (the
integrator of the core's point-mass backend).
"""

from __future__ import annotations

import math

import numpy as np

from herdsim.controllers.base import SwarmState, as_state, check_range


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
        if not math.isfinite(u.sum()) and not np.isfinite(u).all():  # one reduction first; a finite overflow passes
            raise ValueError("accelerations contain NaN or inf; the swarm state was left unchanged")
        self.velocities += (u if self.alive.all() else np.where(self.alive[:, None], u, 0.0)) * self.dt
        self.positions += self.velocities * self.dt
        self.time += self.dt
