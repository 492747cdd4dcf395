"""The numpy reward terms that the compiled kernel replaced (test oracle only; min-label propagation for
the components, ``np.minimum.at`` for the nearest distances)."""

from __future__ import annotations

import numpy as np

from herdsim.controllers.graph import NeighbourGraph
from herdsim.envs.benchmark.tasks import REWARD_TERMS, RewardParams, StepContext, compact_radius


def nearest_distances(los: NeighbourGraph, r_s: float) -> np.ndarray:
    """``(n,)`` nearest-neighbour distances within r_s (the nearest neighbour is always a line-of-sight
    one); r_s for a drone without neighbours."""
    nearest = np.full(los.n, float(r_s))
    np.minimum.at(nearest, los.i, los.distance)
    return nearest


def component_sizes(graph: NeighbourGraph) -> np.ndarray:
    """``(n,)`` size of the connected component of each node of a symmetric ``graph``.

    Min-label propagation with pointer jumping: every node takes the smallest label among itself and its
    neighbours, then the label of its label; labels only decrease, and at the fixed point each component
    carries its smallest node index. A few sweeps over the edges for compact swarms, no sparse matrix.
    """
    labels = np.arange(graph.n)
    while True:
        new = labels.copy()
        np.minimum.at(new, graph.i, labels[graph.j])
        new = new[new]
        if np.array_equal(new, labels):
            break
        labels = new
    return np.bincount(labels, minlength=graph.n)[labels]


def reward_terms(ctx: StepContext, params: RewardParams, r_s: float) -> np.ndarray:
    """``(len(REWARD_TERMS), ..., n)`` weighted terms, as ``tasks.reward_terms``."""
    alive = ctx.alive
    count = alive.sum(axis=-1)[..., None]  # (..., 1) live drones per world
    n_alive = np.maximum(count, 1)
    p_c, v_c = ctx.target
    radius = compact_radius(n_alive, 2.0 * params.safe_distance)
    nearest = nearest_distances(ctx.los, r_s).reshape(alive.shape)
    mean_nearest = np.where(count > 0, (nearest * alive).sum(axis=-1, keepdims=True) / n_alive, float(r_s))
    # squared norms of the cohesion gap, the velocity slip and the realised acceleration, in one pass
    vectors = np.stack((ctx.positions - p_c[..., None, :], ctx.velocities - v_c[..., None, :], ctx.acceleration))
    squared = np.einsum("...d,...d->...", vectors, vectors)  # (3, ..., n)
    penalty = np.empty((len(REWARD_TERMS), *alive.shape))  # each row in [0, 1], order of REWARD_TERMS
    penalty[0] = np.sqrt(squared[0]) / (2.0 * radius)
    penalty[1] = 1.0 - nearest / params.safe_distance
    penalty[2] = np.abs(nearest - mean_nearest) / params.safe_distance
    penalty[3] = np.sqrt(squared[1]) / params.speed_scale
    mean_velocity = (ctx.velocities * alive[..., None]).sum(axis=-2) / n_alive  # (..., 2) of the live drones
    drift = np.linalg.norm(mean_velocity - v_c, axis=-1)[..., None] / params.speed_scale
    penalty[4] = np.where(count > 0, drift, 0.0)
    penalty[5] = squared[2] / ctx.max_acceleration**2
    penalty[6] = 1.0 - component_sizes(ctx.graph).reshape(alive.shape) / n_alive
    penalty[7] = np.abs(ctx.altitude_error) / params.altitude_tolerance
    np.clip(penalty, 0.0, 1.0, out=penalty)
    penalty[8] = ctx.terminated
    penalty[9] = np.asarray(ctx.terminated, dtype=float) - 1.0  # the alive bonus: −(−1) · weight
    return penalty * (-params.weights.reshape(-1, *(1,) * alive.ndim) * ctx.acted)


def live_centroids(positions: np.ndarray, alive: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """``(..., 2)`` centroid of the live drones of ``(..., n, 2)`` positions, ``fallback`` where none lives
    (``tasks.Task.target``, the aggregation centre)."""
    count = alive.sum(axis=-1)[..., None]
    centre = (positions * alive[..., None]).sum(axis=-2) / np.maximum(count, 1)
    return np.where(count > 0, centre, fallback)
