"""The numpy formulation of the dense metric graph, kept as the oracle of the compiled kernel
(:func:`herdsim.controllers.graph_kernels.dense_world_edges`)."""

from __future__ import annotations

import numpy as np


def dense_world_edges(positions: np.ndarray, alive: np.ndarray, radius: float):
    """``(i, j, offset, distance)`` of ``(n_worlds, n, d)`` positions, as the kernel documents."""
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
    return i, j, offset, distance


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


def line_of_sight(graph, n_sectors: int = 6, heading=0.0):
    """The numpy line-of-sight selection and roles (sector keys, first minimum per key, occupied count)."""
    from herdsim.controllers.graph import sector_index

    heading_e = heading if np.ndim(heading) == 0 else np.asarray(heading)[graph.i]
    key = graph.i * n_sectors + sector_index(graph.azimuth, n_sectors, heading_e)
    los = graph._take(np.flatnonzero(first_min_per_key(key, graph.distance, graph.n * n_sectors)))
    return los, np.bincount(los.i, minlength=graph.n) < n_sectors


def build_observations(layout, velocities, altitude_error, centre, positions, los, herding, alive, heading=0.0,
                       measured_relative=None):
    """The numpy observation builder (one flat scatter of every line-of-sight edge into its sector)."""
    from herdsim.controllers.graph import relative_velocities, sector_index
    from herdsim.controllers.observation_layout import OBS_LIMIT

    n, m = velocities.shape[0], layout.n_sectors
    s = layout.slices
    obs = np.zeros((n, layout.size), dtype=np.float32)
    obs[:, :s["centre_acceleration"].stop] = np.concatenate(
        (velocities, altitude_error[:, None], centre.p_hat - positions, centre.v_hat - velocities[:, :2],
         centre.a_hat), axis=1)
    obs[:, s["herding"]] = herding[:, None]
    sector = sector_index(los.azimuth, m, heading)
    flat = (los.i * layout.size)[:, None] + layout.sector_columns[sector]
    if measured_relative is None:
        measured_relative = relative_velocities(los, velocities[:, :2])
    obs.reshape(-1)[flat] = np.concatenate((los.offset[:, :2], measured_relative, np.ones((los.i.size, 1))), axis=1)
    if not alive.all():
        obs[~alive] = 0.0
    np.minimum(obs, OBS_LIMIT, out=obs)
    return np.maximum(obs, -OBS_LIMIT, out=obs)


def close_pairs(i: np.ndarray, j: np.ndarray, distance: np.ndarray, positions: np.ndarray, inside: np.ndarray,
                limit: float) -> np.ndarray:
    """``graph_kernels.close_pairs`` (the flight's collision log) as array expressions."""
    close = np.flatnonzero(distance < limit)
    i, j = i[close], j[close]
    keep = (i < j) & inside[i] & inside[j]
    i, j = i[keep], j[keep]
    hit = np.linalg.norm(positions[i] - positions[j], axis=1) < limit
    return np.column_stack([i[hit], j[hit]])
