"""The numpy terminations that ``graph_kernels.termination_flags`` replaced (test oracle only)."""

from __future__ import annotations

import numpy as np

from herdsim.controllers.graph import NeighbourGraph
from herdsim.envs.benchmark.tasks import TerminationParams


def terminations(
    positions: np.ndarray, altitude: np.ndarray, crashed: np.ndarray, alive: np.ndarray,
    graph: NeighbourGraph, params: TerminationParams, failed: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The causes of ``herdsim.envs.benchmark.tasks.terminations``, as array expressions."""
    if not params.enabled:
        none = np.zeros(graph.n, dtype=bool)
        failure = none.copy() if failed is None else failed & alive
        return {"crash": none, "collision": none.copy(), "out_of_arena": none.copy(), "failure": failure}
    close = graph.distance < params.collision_distance  # planar distance: a lower bound of the 3-D one
    i, j = graph.i[close], graph.j[close]
    dz = altitude[i] - altitude[j]
    hit = graph.distance[close] ** 2 + dz * dz < params.collision_distance**2
    collided = np.zeros(graph.n, dtype=bool)
    collided[i[hit]] = True
    radial = np.einsum("nd,nd->n", positions, positions)
    outside = ~np.isfinite(radial) | (radial > params.arena_radius**2) | (altitude > params.ceiling)
    failure = np.zeros(graph.n, dtype=bool) if failed is None else failed & alive
    own = alive & ~failure
    return {"crash": crashed & own, "collision": collided & own, "out_of_arena": outside & own, "failure": failure}

