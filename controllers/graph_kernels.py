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


@numba.njit(cache=True, nogil=True)
def first_min_per_key(key: np.ndarray, values: np.ndarray, n_keys: int) -> np.ndarray:
    """Mark, for each key, the first element holding its smallest value.

    Args:
        key: ``(e,)`` int64 in ``[0, n_keys)``.
        values: ``(e,)`` float64.
        n_keys: number of keys.

    Returns:
        ``(e,)`` bool, True at the first index of each key's minimum (exact ties keep the first).
    """
    best = np.full(n_keys, np.inf)
    first = np.full(n_keys, -1, dtype=np.int64)
    for e in range(key.size):
        if values[e] < best[key[e]]:
            best[key[e]] = values[e]
            first[key[e]] = e
    chosen = np.zeros(key.size, dtype=np.bool_)
    for k in range(n_keys):
        if first[k] >= 0:
            chosen[first[k]] = True
    return chosen


@numba.njit(cache=True, nogil=True)
def segment_min_into(out: np.ndarray, index: np.ndarray, values: np.ndarray) -> None:
    """``out[index[e]] = min(out[index[e]], values[e])`` for every e, in place (``np.minimum.at``)."""
    for e in range(index.size):
        if values[e] < out[index[e]]:
            out[index[e]] = values[e]


GRAPH_KERNELS = (dense_world_edges, first_min_per_key, segment_min_into)
"""The kernels every control step calls (compiled or loaded by :func:`warm_up`)."""


def warm_up(say: Callable[[str], None] | None = None) -> float:
    """Compile (or load from numba's cache) the graph kernels with one-robot calls; return seconds.

    ``say`` gets one line before a compilation from scratch (a cold cache: about 3 s on 2 cores), none when
    the machine code is loaded from the cache.
    """
    start = time.perf_counter()
    if say is not None and not all(kernel.signatures or cached_on_disk(kernel) for kernel in GRAPH_KERNELS):
        say("compiling the neighbour-graph kernels (numba, first run only; cached afterwards) ...")
    dense_world_edges(np.zeros((1, 1, 2)), np.ones((1, 1), dtype=np.bool_), 1.0)
    one = np.zeros(1, dtype=np.int64)
    first_min_per_key(one, np.zeros(1), 1)
    segment_min_into(np.zeros(1), one, np.zeros(1))  # nearest distances
    segment_min_into(one.copy(), one, one)  # component labels
    return time.perf_counter() - start
