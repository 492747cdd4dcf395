"""The numpy formulation of the sequential fill that the compiled kernel replaced (test oracle only;
``graph_kernels.sequential_fill_batch`` behind ``scenarios._sequential_fill``): each batch's old points in a
k-d tree queried for every proposal at once, then the proposals that pass, or that may have a new parent,
walked in order against the batch's own new points."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree


def sequential_fill(
    first: np.ndarray,
    n: int,
    min_distance: float,
    draw: Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray]],
    attach: bool,
    max_proposals: int,
) -> tuple[np.ndarray, np.ndarray] | None:
    """``scenarios._sequential_fill`` (same arguments, same draws, same result)."""
    m, d = first.shape
    points = np.empty((n, d))
    parent = np.full(n, -1, dtype=np.int64)
    points[:m] = first
    min_sq, used, rate = min_distance**2, 0, 1.0
    while m < n:
        if used >= max_proposals:
            return None
        m0 = m
        cap = min(n - m0, max(1, m0 // 16))
        k = int(min(4096, 1.25 * cap / rate + 4))
        u_mix, u_idx, vec = draw(k)
        tree = cKDTree(points[:m0])
        old_parent = np.minimum((u_idx * m0).astype(np.int64), m0 - 1) if attach else np.full(k, -1)
        candidates = points[old_parent] + vec if attach else vec
        ok_old = tree.query(candidates, distance_upper_bound=2.0 * min_distance)[0] >= min_distance
        walk = ok_old | (u_mix * (m0 + cap) >= m0) if attach else ok_old
        last = k - 1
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
                last = j
                break
        used += last + 1
        rate = min(1.0, max(m - m0, 0.5) / (last + 1))
    return points, parent
