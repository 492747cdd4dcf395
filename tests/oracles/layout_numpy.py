"""The numpy formulation of a batch of the sequential fill that the compiled kernel replaced (test oracle only;
``graph_kernels.sequential_fill_batch`` behind ``scenarios._sequential_fill``): the batch's old points in a k-d
tree queried for every proposal at once, then the proposals that pass, or that may have a new parent, walked in
order against the batch's own new points."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def sequential_fill_batch(points: np.ndarray, parent: np.ndarray, head: np.ndarray, chain: np.ndarray, hashed: int,
                          m0: int, cap: int, u_mix: np.ndarray, u_idx: np.ndarray, vec: np.ndarray,
                          min_distance: float, attach: bool) -> tuple[int, int]:
    """``graph_kernels.sequential_fill_batch`` (the same arguments; its hash, ``head``, ``chain`` and ``hashed``,
    unused): writes the accepted points and returns ``(m, last)``."""
    k = vec.shape[0]
    m, min_sq = m0, min_distance**2
    tree = cKDTree(points[:m0])
    old_parent = np.minimum((u_idx * m0).astype(np.int64), m0 - 1) if attach else np.full(k, -1)
    candidates = points[old_parent] + vec if attach else vec
    ok_old = tree.query(candidates, distance_upper_bound=2.0 * min_distance)[0] >= min_distance
    walk = ok_old | (u_mix * (m0 + cap) >= m0) if attach else ok_old
    for j in np.flatnonzero(walk):
        if attach and u_mix[j] * m >= m0:  # the parent is one of this batch's new points
            p = m0 + min(int(u_idx[j] * (m - m0)), m - m0 - 1)
            c = points[p] + vec[j]
            if tree.query(c, distance_upper_bound=2.0 * min_distance)[0] < min_distance:
                continue
        elif ok_old[j]:
            p, c = old_parent[j], candidates[j]
        else:
            continue
        if m > m0 and np.min(np.sum((points[m0:m] - c) ** 2, axis=1)) < min_sq:
            continue
        points[m], parent[m] = c, p
        m += 1
        if m - m0 == cap:
            return m, int(j)
    return m, k - 1
