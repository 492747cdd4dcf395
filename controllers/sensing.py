"""Imperfect sensing: noisy neighbour and self measurements and a limited field of view.

The paper assumes each robot knows its own position and velocity and measures its metric neighbours'
relative positions and velocities exactly, all round. :class:`SensingModel` replaces that, once per
control step, with:

* per directed edge (i, j), independent isotropic Gaussian noise on the measured offset p_j − p_i
  (σ = ``position_noise`` per axis) and on the measured relative velocity v_j − v_i (``velocity_noise``);
  distances and bearings are recomputed from the noisy offsets, so roles and line-of-sight sectors see
  the noise too;
* per robot, noise on its own position and velocity (``self_position_noise``, ``self_velocity_noise``),
  used where the law needs absolute values (the herding term κ3 ς (p̂ − p) + κ4 (v̂ − v));
* a field of view of ``field_of_view`` rad centred on the robot's heading: a neighbour is seen only if
  its (noisy) bearing lies within ± fov / 2 of the heading.

Communication is not sensing: the negotiation protocol still talks over the true metric graph (radio
range r_s); see :mod:`herdsim.controllers.comms` for an imperfect network.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from herdsim.controllers.base import SwarmState, check_range
from herdsim.controllers.graph import TWO_PI, NeighbourGraph, relative_velocities


@dataclass(frozen=True)
class SensingParams:
    """Noise levels (standard deviations per axis) and field of view of the onboard sensing."""

    position_noise: float = 0.0
    """σ of the noise on each measured neighbour offset p_j − p_i, m per axis (≥ 0)."""
    velocity_noise: float = 0.0
    """σ of the noise on each measured relative velocity v_j − v_i, m/s per axis (≥ 0)."""
    self_position_noise: float = 0.0
    """σ of the noise on a robot's estimate of its own position, m per axis (≥ 0)."""
    self_velocity_noise: float = 0.0
    """σ of the noise on a robot's estimate of its own velocity, m/s per axis (≥ 0)."""
    field_of_view: float = TWO_PI
    """Angular width of the sensed sector in rad, centred on the heading, in (0, 2π] (2π: all round)."""

    def __post_init__(self) -> None:
        owner = "SensingParams"
        for name in ("position_noise", "velocity_noise", "self_position_noise", "self_velocity_noise"):
            check_range(owner, name, getattr(self, name), 0.0)
        check_range(owner, "field_of_view", self.field_of_view, 0.0, TWO_PI, low_open=True)

    @property
    def ideal(self) -> bool:
        """True for the paper's exact, all-round sensing."""
        noise = (self.position_noise, self.velocity_noise, self.self_position_noise, self.self_velocity_noise)
        return not any(noise) and self.field_of_view >= TWO_PI


@dataclass(frozen=True)
class Perception:
    """What the robots measure at one control step.

    Attributes:
        positions: ``(n, d)`` each robot's estimate of its own position, m.
        velocities: ``(n, d)`` each robot's estimate of its own velocity, m/s.
        graph: the sensed neighbour graph: noisy offsets, distances and bearings, field of view applied.
    """

    positions: np.ndarray
    velocities: np.ndarray
    graph: NeighbourGraph


def in_field_of_view(azimuth: np.ndarray, heading: float | np.ndarray, field_of_view: float) -> np.ndarray:
    """``(e,)`` bool: bearing ``azimuth`` (rad) within ± fov / 2 of ``heading`` (scalar or ``(e,)``, rad)."""
    relative = np.mod(azimuth - heading + np.pi, TWO_PI) - np.pi  # in [−π, π)
    return np.abs(relative) <= 0.5 * field_of_view


def noisy_graph(graph: NeighbourGraph, sigma: float, rng: np.random.Generator) -> NeighbourGraph:
    """``graph`` with independent N(0, σ²) noise on every edge's offset (per axis); distances and bearings
    recomputed."""
    if sigma == 0.0:
        return graph
    offset = graph.offset + rng.normal(0.0, sigma, graph.offset.shape)
    distance = np.sqrt(np.einsum("ed,ed->e", offset, offset))
    return NeighbourGraph(graph.n, graph.i, graph.j, offset, distance)


class SensingModel:
    """Applies :class:`SensingParams` to the true state and metric graph (module docstring).

    Args:
        params: noise levels and field of view.
        rng: generator for all noise draws.
    """

    def __init__(self, params: SensingParams | None = None, rng: np.random.Generator | None = None) -> None:
        if rng is None:
            raise ValueError("SensingModel needs an injected numpy.random.Generator (rng=...)")
        self.params = params or SensingParams()
        self.rng = rng

    def perceive(
        self, state: SwarmState, graph: NeighbourGraph, heading: float | np.ndarray = 0.0
    ) -> Perception:
        """Measure own state and neighbours.

        Args:
            state: the true state, ``(n, d)`` positions and velocities.
            graph: the true metric graph (within r_s) of ``state.positions``.
            heading: ``()`` or ``(n,)`` robot headings in rad (the field of view's centre).

        Returns:
            The :class:`Perception` (noise-free arrays are passed through, not copied).
        """
        params, rng = self.params, self.rng
        positions, velocities = state.positions, state.velocities
        if params.self_position_noise > 0.0:
            positions = positions + rng.normal(0.0, params.self_position_noise, positions.shape)
        if params.self_velocity_noise > 0.0:
            velocities = velocities + rng.normal(0.0, params.self_velocity_noise, velocities.shape)
        seen = noisy_graph(graph, params.position_noise, rng)
        if params.field_of_view < TWO_PI:
            heading_e = heading if np.ndim(heading) == 0 else np.asarray(heading)[seen.i]
            visible = in_field_of_view(seen.azimuth, heading_e, params.field_of_view)
            seen = seen.subset(np.flatnonzero(visible))
        return Perception(positions, velocities, seen)

    def relative_velocities(self, graph: NeighbourGraph, velocities: np.ndarray) -> np.ndarray:
        """Measured v_j − v_i on every edge of ``graph``: ``(e, d)`` m/s, true value plus fresh noise.

        Args:
            graph: the edges measured (e.g. the line-of-sight subset of :meth:`perceive`'s graph).
            velocities: ``(n, d)`` true velocities, m/s.
        """
        relative = relative_velocities(graph, velocities)
        if self.params.velocity_noise > 0.0:
            relative = relative + self.rng.normal(0.0, self.params.velocity_noise, relative.shape)
        return relative
