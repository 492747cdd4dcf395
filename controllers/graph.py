"""Neighbour graphs: the metric graph within r_s and the line-of-sight subset (SPEC §1, §3).

Every graph is an edge list of *directed* pairs ``(i, j)``, both directions present, sorted by ``i``
so that per-robot sums are ``np.bincount`` reductions. The metric pairs come from one compiled call: the
dense distance table for worlds of up to ``graph_kernels.DENSE_MAX`` robots, a grid of cells of side r_s
above (O(n·k) for k neighbours).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from herdsim.controllers.graph_kernels import line_of_sight_edges, world_edges

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class NeighbourGraph:
    """Directed edge list of a neighbour graph over ``n`` robots.

    Attributes:
        n: number of robots.
        i: ``(e,)`` int64, receiving robot of each edge (sorted ascending).
        j: ``(e,)`` int64, neighbour robot of each edge.
        offset: ``(e, d)`` float, ``p_j − p_i`` in metres.
        distance: ``(e,)`` float, ``‖p_j − p_i‖`` in metres.
        sector: ``(e,)`` int64 vision sector of each edge where known (a line-of-sight graph, from
            :func:`line_of_sight` with its ``n_sectors`` and ``heading``), else None.
    """

    n: int
    i: np.ndarray
    j: np.ndarray
    offset: np.ndarray
    distance: np.ndarray
    sector: np.ndarray | None = None

    @functools.cached_property
    def azimuth(self) -> np.ndarray:
        """``(e,)`` float, world-frame bearing atan2 of ``p_j − p_i`` (x, y), radians in [−π, π] (on first use:
        the line-of-sight kernels find sectors from the offsets and rarely need it)."""
        return np.arctan2(self.offset[:, 1], self.offset[:, 0])

    @functools.cached_property
    def degree(self) -> np.ndarray:
        """``(n,)`` int64, number of neighbours of each robot (γ_i of eq. 2)."""
        return np.bincount(self.i, minlength=self.n)

    def subset(self, edges: np.ndarray) -> NeighbourGraph:
        """The graph restricted to ``edges`` (indices into this graph's edges, kept in ``i`` order)."""
        return self._take(np.sort(edges))

    def _take(self, edges: np.ndarray) -> NeighbourGraph:
        """The graph restricted to ``edges``, already sorted ascending."""
        return NeighbourGraph(
            self.n, self.i[edges], self.j[edges], np.take(self.offset, edges, axis=0), self.distance[edges],
            None if self.sector is None else self.sector[edges])

    def sum_over_edges(self, values: np.ndarray) -> np.ndarray:
        """Sum per-edge ``values`` into their receiving robot.

        Args:
            values: ``(e,)`` or ``(e, d)`` array, one row per edge.

        Returns:
            ``(n,)`` or ``(n, d)`` array: ``out[i] = Σ_{edges (i, j)} values``.
        """
        return segment_sum(self.i, values, self.n)


def relative_velocities(graph: NeighbourGraph, velocities: np.ndarray) -> np.ndarray:
    """``(e, d)`` v_j − v_i on every edge of ``graph``, from ``(n, d)`` velocities."""
    return np.take(velocities, graph.j, axis=0) - np.take(velocities, graph.i, axis=0)


def segment_sum(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """``out[k] = Σ_{e: index[e] = k} values[e]`` for ``(e,)`` or ``(e, d)`` values (bincount per column)."""
    if index.size == 0:  # bincount of nothing is int64; keep float zeros
        return np.zeros((n, *values.shape[1:]))
    if values.ndim == 1:
        return np.bincount(index, weights=values, minlength=n)
    return np.stack([np.bincount(index, weights=values[:, c], minlength=n) for c in range(values.shape[1])], 1)


def metric_graph(positions: np.ndarray, radius: float) -> NeighbourGraph:
    """Metric neighbours ``N_i = {j ≠ i : ‖p_i − p_j‖ < radius}`` (eq. 2).

    Args:
        positions: ``(n, d)`` robot positions in metres.
        radius: sensing range r_s in metres (strict inequality, as in the paper).

    Returns:
        The symmetric graph as a directed edge list sorted by receiving robot, then by neighbour.
    """
    positions = np.ascontiguousarray(positions, dtype=float)
    n = positions.shape[0]
    return NeighbourGraph(n, *world_edges(positions[None], np.ones((1, n), dtype=bool), float(radius)))


def world_metric_graph(positions: np.ndarray, alive: np.ndarray, radius: float) -> NeighbourGraph:
    """Metric graphs of ``n_worlds`` independent worlds as one block-diagonal graph over all their robots.

    Node ``w * n + k`` is robot k of world w; an edge never joins two worlds, and dead robots have none.
    Each world's block holds exactly the edges, offsets and order that :func:`metric_graph` gives for the
    live robots of that world alone, so a batch of worlds and the same worlds one at a time agree bit for
    bit. One compiled call for all worlds (:func:`~herdsim.controllers.graph_kernels.world_edges`: the dense
    distance table up to :data:`~herdsim.controllers.graph_kernels.DENSE_MAX` robots per world, a grid of cells above).

    Args:
        positions: ``(n_worlds, n, d)`` positions, metres.
        alive: ``(n_worlds, n)`` bool.
        radius: r_s, metres (strict, as eq. 2).

    Returns:
        The graph over ``n_worlds * n`` nodes, edges sorted by receiving node then neighbour.
    """
    positions = np.ascontiguousarray(positions, dtype=float)
    edges = world_edges(positions, np.ascontiguousarray(alive, dtype=bool), float(radius))
    return NeighbourGraph(positions.shape[0] * positions.shape[1], *edges)


def sector_index(azimuth: np.ndarray, n_sectors: int, heading: float | np.ndarray = 0.0) -> np.ndarray:
    """Vision sector of each neighbour: k such that ⟨θ_ij − θ_i⟩ ∈ [k·2π/m, (k+1)·2π/m) (SPEC A5).

    Args:
        azimuth: ``(e,)`` world-frame bearing θ_ij of each neighbour, radians.
        n_sectors: number of sectors m.
        heading: orientation θ_i of the receiving robot, radians (scalar or ``(e,)``).

    Returns:
        ``(e,)`` int64 sector indices in ``[0, m)``.
    """
    relative = azimuth - heading
    if np.ndim(heading) == 0 and heading == 0.0:  # relative ∈ [−π, π]: one wrap is np.mod, 5× cheaper
        relative = np.where(relative < 0.0, relative + TWO_PI, relative)
    else:
        relative = np.mod(relative, TWO_PI)
    return np.minimum((relative * (n_sectors / TWO_PI)).astype(np.int64), n_sectors - 1)


def line_of_sight(
    graph: NeighbourGraph, n_sectors: int = 6, heading: float | np.ndarray = 0.0
) -> tuple[NeighbourGraph, np.ndarray]:
    """Line-of-sight neighbours: the nearest metric neighbour in each of m sectors (eqs. 10–11).

    Args:
        graph: metric graph (from :func:`metric_graph`).
        n_sectors: number of vision sectors m.
        heading: ``()`` or ``(n,)`` robot orientations θ_i in radians (SPEC A12: fixed yaw).

    Returns:
        ``(los, herding)``: the line-of-sight graph (a subset of ``graph``, at most m edges per robot;
        not symmetric in general) and the ``(n,)`` bool role flag ς_i, True for a herding (boundary)
        robot, i.e. one with fewer than m occupied sectors.
    """
    if np.ndim(heading) == 0:
        headings = np.full(graph.n, float(heading))
    else:
        headings = np.ascontiguousarray(np.broadcast_to(np.asarray(heading, dtype=float), (graph.n,)))
    herding = np.empty(graph.n, dtype=bool)
    # nearest per (robot, sector) in one compiled pass, O(e); exact distance ties keep the first edge
    los = line_of_sight_edges(graph.i, graph.j, np.ascontiguousarray(graph.offset), graph.distance, headings, graph.n,
                              int(n_sectors), herding)
    return NeighbourGraph(graph.n, *los), herding


def sector_table(los: NeighbourGraph, n_sectors: int = 6, heading: float | np.ndarray = 0.0) -> np.ndarray:
    """The line-of-sight neighbour of each robot in each sector, as a dense table.

    Args:
        los: line-of-sight graph from :func:`line_of_sight`.
        n_sectors: number of sectors m.
        heading: as in :func:`line_of_sight`.

    Returns:
        ``(n, m)`` int64 table of neighbour indices, −1 where a sector is empty.
    """
    table = np.full((los.n, n_sectors), -1, dtype=np.int64)
    table[los.i, edge_sectors(los, n_sectors, heading)] = los.j
    return table


def edge_sectors(graph: NeighbourGraph, n_sectors: int, heading: float | np.ndarray = 0.0) -> np.ndarray:
    """``(e,)`` int64 vision sector of each edge: those :func:`line_of_sight` found (``graph.sector``, for its
    own ``n_sectors`` and ``heading``), else from the bearings (``heading``: scalar or ``(n,)`` per robot)."""
    if graph.sector is not None:
        return graph.sector
    return sector_index(graph.azimuth, n_sectors, heading if np.ndim(heading) == 0 else np.asarray(heading)[graph.i])


def connected_components(graph: NeighbourGraph) -> tuple[int, np.ndarray]:
    """Number of connected components and ``(n,)`` component labels of an (undirected) graph."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as _cc

    adjacency = coo_matrix((np.ones(graph.i.size), (graph.i, graph.j)), shape=(graph.n, graph.n))
    return _cc(adjacency, directed=False)
