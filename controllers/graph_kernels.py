"""Compiled kernel of the dense metric neighbour graph (numba, nopython, ``cache=True``; SPEC §1, eq. 2).

One call finds the metric edges of every world of a batch from the dense distance table: world ``w``'s
robot ``k`` is node ``w * n + k``, no edge joins two worlds, dead robots have none. Edges come out sorted
by receiving node, then neighbour, exactly as :func:`herdsim.controllers.graph.metric_graph` documents.
Two passes (each unordered pair once to find and count the edges, then both directions in order) so the
outputs are allocated once, at their final size.

Numerics match the numpy formulation kept as the test oracle (``tests/oracles/graph_numpy.py``): squared
distances summed one coordinate at a time from zero, an inclusive candidate test ``d² ≤ r² (1 + 1e-12)``,
then the strict ``‖p_j − p_i‖ < r`` of eq. 2 on the square root.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numba
import numpy as np

from herdsim.controllers.flight_kernels import cached_on_disk


@numba.njit(cache=True, nogil=True)
def dense_world_edges(
    positions: np.ndarray, alive: np.ndarray, radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Metric edges of ``n_worlds`` worlds from their dense distance tables.

    Args:
        positions: ``(n_worlds, n, d)`` float64 positions, metres (d ≥ 2).
        alive: ``(n_worlds, n)`` bool; dead robots have no edges.
        radius: r_s, metres (strict, as eq. 2).

    Returns:
        ``(i, j, offset, distance, azimuth)``: ``(e,)`` int64 receiving and neighbour nodes (``w * n + k``),
        ``(e, d)`` ``p_j − p_i``, ``(e,)`` ``‖p_j − p_i‖`` and ``(e,)`` atan2 of its (x, y), radians.
    """
    worlds, n, d = positions.shape
    threshold = radius * radius * (1.0 + 1e-12)
    close = np.zeros((worlds, n, n), dtype=np.bool_)  # pass 1: each unordered pair once
    count = 0
    for w in range(worlds):
        for a in range(n):
            if not alive[w, a]:
                continue
            for b in range(a + 1, n):
                if not alive[w, b]:
                    continue
                squared = 0.0
                for c in range(d):
                    delta = positions[w, b, c] - positions[w, a, c]
                    squared += delta * delta
                if squared <= threshold and math.sqrt(squared) < radius:  # inclusive candidate, strict neighbour
                    close[w, a, b] = True
                    close[w, b, a] = True
                    count += 2
    i = np.empty(count, dtype=np.int64)
    j = np.empty(count, dtype=np.int64)
    offset = np.empty((count, d))
    distance = np.empty(count)
    azimuth = np.empty(count)
    e = 0
    for w in range(worlds):  # pass 2: both directions, sorted by receiving node then neighbour
        for a in range(n):
            for b in range(n):
                if not close[w, a, b]:
                    continue
                squared = 0.0
                for c in range(d):
                    delta = positions[w, b, c] - positions[w, a, c]
                    offset[e, c] = delta
                    squared += delta * delta
                i[e] = w * n + a
                j[e] = w * n + b
                distance[e] = math.sqrt(squared)
                azimuth[e] = math.atan2(offset[e, 1], offset[e, 0])
                e += 1
    return i, j, offset, distance, azimuth


def warm_up(say: Callable[[str], None] | None = None) -> float:
    """Compile (or load from numba's cache) the graph kernel with a one-robot call; return seconds.

    ``say`` gets one line before a compilation from scratch (a cold cache: about 3 s on 2 cores), none when
    the machine code is loaded from the cache.
    """
    start = time.perf_counter()
    if say is not None and not (dense_world_edges.signatures or cached_on_disk(dense_world_edges)):
        say("compiling the neighbour-graph kernel (numba, first run only; cached afterwards) ...")
    dense_world_edges(np.zeros((1, 1, 2)), np.ones((1, 1), dtype=np.bool_), 1.0)
    return time.perf_counter() - start
