"""The numpy formulation of the dense metric graph, kept as the oracle of the compiled kernel
(:func:`herdsim.controllers.graph_kernels.dense_world_edges`)."""

from __future__ import annotations

import numpy as np


def dense_world_edges(positions: np.ndarray, alive: np.ndarray, radius: float):
    """``(i, j, offset, distance, azimuth)`` of ``(n_worlds, n, d)`` positions, as the kernel documents."""
    worlds, n, _ = positions.shape
    squared = np.zeros((worlds, n, n))
    for x in np.moveaxis(positions, -1, 0):  # one coordinate at a time
        delta = x[:, None, :] - x[:, :, None]
        squared += delta * delta
    close = squared <= radius * radius * (1.0 + 1e-12)
    close &= alive[:, :, None] & alive[:, None, :]
    close[:, np.arange(n), np.arange(n)] = False
    w, i, j = np.nonzero(close)
    i, j = w * n + i, w * n + j
    flat = positions.reshape(worlds * n, -1)
    offset = np.take(flat, j, axis=0) - np.take(flat, i, axis=0)
    distance = np.sqrt(np.einsum("ed,ed->e", offset, offset))
    keep = distance < radius
    i, j, offset, distance = i[keep], j[keep], offset[keep], distance[keep]
    return i, j, offset, distance, np.arctan2(offset[:, 1], offset[:, 0])


def first_min_per_key(key: np.ndarray, values: np.ndarray, n_keys: int) -> np.ndarray:
    """The scatter-min selection the line-of-sight graph used: the first edge of each key's minimum."""
    nearest = np.full(n_keys, np.inf)
    np.minimum.at(nearest, key, values)
    candidates = np.flatnonzero(values == nearest[key])
    if candidates.size > np.count_nonzero(np.isfinite(nearest)):
        candidates = candidates[np.unique(key[candidates], return_index=True)[1]]
    chosen = np.zeros(key.size, dtype=bool)
    chosen[candidates] = True
    return chosen
