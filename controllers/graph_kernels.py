"""Compiled kernels of the neighbour graphs and the negotiation (numba, nopython, ``cache=True``; SPEC §1-2).

One call finds the metric edges of every world of a batch from the dense distance table: world ``w``'s
robot ``k`` is node ``w * n + k``, no edge joins two worlds, dead robots have none. Edges come out sorted
by receiving node, then neighbour, exactly as :func:`herdsim.controllers.graph.metric_graph` documents.
Two passes (each unordered pair once to find and count the edges, then both directions in order) so the
outputs are allocated once, at their final size.

Numerics match the numpy formulation kept as the test oracle (``tests/oracles/graph_numpy.py``): squared
distances summed one coordinate at a time from zero, an inclusive candidate test ``d² ≤ r² (1 + 1e-12)``,
then the strict ``‖p_j − p_i‖ < r`` of eq. 2 on the square root.

:func:`negotiation_substeps` runs every negotiation sub-step of a control step in one call, straight from
the edge list (the numpy protocol matrix it replaced is the oracle in ``tests/oracles/negotiation_numpy.py``),
:func:`line_of_sight_edges` and :func:`fill_observations` give the sectors, roles and observations,
:func:`shepherding_on_observations` is the shepherding law read from the drones' observations,
:func:`shepherding_on_edges` the same law (and that of [11]) over an edge list for the state-based controllers,
:func:`olfati_on_edges` Olfati-Saber's Algorithm 1, :func:`reward_terms_into` the reward terms,
:func:`termination_flags` the terminations, :func:`live_centroids_into` the aggregation centre and
:func:`sample_references_into` the built-in references and :func:`sequential_fill_batch` a batch of the random
start layouts' fill (numpy versions: ``tests/oracles/policy_numpy.py``, ``law_numpy.py``, ``graph_numpy.py``,
``reward_numpy.py``, ``termination_numpy.py``, ``reference_numpy.py``, ``layout_numpy.py``).

:func:`swarm_control_step` is a whole control step of the batched core after the physics (metric graph,
terminations, the survivors' graph, negotiation, line of sight, observations) in one call. Composed one
Python call per stage (``SwarmCore._composed_control_step``) these kernels cost ~100 numpy calls a step,
more than their arithmetic at n = 50; the fused kernel holds no formula of its own, only the same kernels
in sequence, and the core's tests check that both give the same numbers bit for bit. It lives in this file
because numba's cache is invalidated by its own file only: a kernel calling kernels of another module would
keep their old machine code after an edit.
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
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Metric edges of ``n_worlds`` worlds from their dense distance tables.

    Args:
        positions: ``(n_worlds, n, d)`` float64 positions, metres (d ≥ 2).
        alive: ``(n_worlds, n)`` bool; dead robots have no edges.
        radius: r_s, metres (strict, as eq. 2).

    Returns:
        ``(i, j, offset, distance)``: ``(e,)`` int64 receiving and neighbour nodes (``w * n + k``),
        ``(e, d)`` ``p_j − p_i`` and ``(e,)`` ``‖p_j − p_i‖``. The bearings are left to
        ``NeighbourGraph.azimuth`` (computed on first use): atan2 was most of this kernel's time.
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
                e += 1
    return i, j, offset, distance


DENSE_MAX = 64
"""Worlds up to this size find their metric pairs from the dense ``n × n`` distance table
(:func:`dense_world_edges`), faster there; larger ones from a grid of cells of side r_s (:func:`cell_world_edges`,
O(n·k)). Both give the same edges, offsets and order. (Measured in stop 24, 16 worlds: the dense table is 1.3-3.6×
faster up to n = 64 and 1.0-1.2× at 128, but its table holds ``n_worlds · n²`` flags: 16 MB at the most worlds,
4096, of 64.)"""
MAX_CELLS_PER_ROBOT = 4
"""A world's grid has at most this many cells per live robot (plus 16); a swarm spread wider gets larger cells."""


@numba.njit(cache=True, nogil=True)
def _grid(positions: np.ndarray, alive: np.ndarray, radius: float):
    """The cells of one world's live robots with finite positions: ``(cell, start, members, gx, gy)``.

    ``cell[a]`` is robot a's cell ``cx * gy + cy`` (−1: dead or not finite, no edges), ``members[start[c]:start[c
    + 1]]`` the robots of cell c in index order. Cells are squares of side greater than ``radius``, so every
    neighbour of a robot lies in its cell or one of the 8 around it.
    """
    n = alive.size
    lo_x = lo_y = np.inf
    hi_x = hi_y = -np.inf
    live = 0
    for a in range(n):
        x, y = positions[a, 0], positions[a, 1]
        if alive[a] and math.isfinite(x) and math.isfinite(y):
            lo_x, hi_x, lo_y, hi_y = min(lo_x, x), max(hi_x, x), min(lo_y, y), max(hi_y, y)
            live += 1
    limit = MAX_CELLS_PER_ROBOT * live + 16.0
    span_x, span_y = hi_x - lo_x, hi_y - lo_y
    # a hair wider than r_s: the rounding of (x − lo) / size (relative 3e-16 of at most ~4n cells per axis) then
    # cannot put two robots nearer than r_s two cells apart
    size = radius * (1.0 + 1e-6)
    one = not (span_x < 1e300 and span_y < 1e300) or live == 0  # (the spans overflow): one cell, every pair tried
    if not one:
        while (span_x / size + 1.0) * (span_y / size + 1.0) > limit:
            size *= 2.0
    gx = 1 if one else int(span_x / size) + 1
    gy = 1 if one else int(span_y / size) + 1
    cell = np.full(n, -1, dtype=np.int64)
    start = np.zeros(gx * gy + 1, dtype=np.int64)
    for a in range(n):
        x, y = positions[a, 0], positions[a, 1]
        if alive[a] and math.isfinite(x) and math.isfinite(y):
            cx = 0 if one else min(int((x - lo_x) / size), gx - 1)
            cy = 0 if one else min(int((y - lo_y) / size), gy - 1)
            cell[a] = cx * gy + cy
            start[cell[a] + 1] += 1
    for c in range(gx * gy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(start[-1], dtype=np.int64)
    for a in range(n):  # in index order: each cell's members stay sorted
        if cell[a] >= 0:
            members[fill[cell[a]]] = a
            fill[cell[a]] += 1
    return cell, start, members, gx, gy


FORWARD_CELLS = ((0, 1), (1, -1), (1, 0), (1, 1))
"""The cells after a cell (besides itself) whose robots can be its robots' neighbours: each pair of adjacent cells
is searched once, from the first of the two."""


@numba.njit(cache=True, nogil=True)
def _is_neighbour(positions: np.ndarray, a: int, b: int, radius: float, threshold: float) -> bool:
    """Eq. 2's strict test as :func:`dense_world_edges` makes it: squares summed from zero, an inclusive candidate
    test, then the strict one on the root (symmetric in a, b: the squares of ``p_b − p_a`` and ``p_a − p_b`` agree)."""
    squared = 0.0
    for q in range(positions.shape[1]):
        delta = positions[b, q] - positions[a, q]
        squared += delta * delta
    return squared <= threshold and math.sqrt(squared) < radius


@numba.njit(cache=True, nogil=True)
def _first_above(members: np.ndarray, lo: int, hi: int, a: int) -> int:
    """The first index in ``[lo, hi)`` whose member exceeds ``a`` (``members[lo:hi]`` ascending; hi if none)."""
    while lo < hi:
        mid = (lo + hi) // 2
        if members[mid] > a:
            hi = mid
        else:
            lo = mid + 1
    return lo


@numba.njit(cache=True, nogil=True)
def _higher_neighbours(positions: np.ndarray, cell: np.ndarray, start: np.ndarray, members: np.ndarray, gx: int,
                       gy: int, a: int, radius: float, threshold: float, found: np.ndarray) -> int:
    """Robot ``a``'s neighbours of higher index (in its cell of :func:`_grid` and the 8 around it) into
    ``found[:k]``, ascending within each cell (not overall); returns k (0 for a robot outside the grid).

    Each cell's members are ascending, so its robots above ``a`` are a suffix, found by bisection. The inclusive
    candidate test is counted, not branched on (a neighbour is a coin flip the CPU cannot predict), and the strict
    test on the root (rarely false) then compacts the candidates."""
    if cell[a] < 0:  # dead, or not finite
        return 0
    cx, cy = cell[a] // gy, cell[a] % gy
    ax, ay = positions[a, 0], positions[a, 1]
    planar = positions.shape[1] == 2
    k = 0
    for x in range(max(cx - 1, 0), min(cx + 2, gx)):
        for y in range(max(cy - 1, 0), min(cy + 2, gy)):
            end = start[x * gy + y + 1]
            for m in range(_first_above(members, start[x * gy + y], end, a), end):
                b = members[m]
                if planar:  # the squares summed from zero, as _is_neighbour sums them (0 + s is s exactly)
                    dx, dy = positions[b, 0] - ax, positions[b, 1] - ay
                    squared = dx * dx + dy * dy
                else:
                    squared = 0.0
                    for q in range(positions.shape[1]):
                        delta = positions[b, q] - positions[a, q]
                        squared += delta * delta
                found[k] = b
                k += squared <= threshold
    kept = 0
    for u in range(k):
        if _is_neighbour(positions, a, found[u], radius, threshold):
            found[kept] = found[u]
            kept += 1
    return kept


@numba.njit(cache=True, nogil=True)
def cell_world_edges(
    positions: np.ndarray, alive: np.ndarray, radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`dense_world_edges` (the same arguments, edges, offsets and order) from a grid of cells per world:
    O(n·k) for k neighbours instead of O(n²), for large worlds.

    No sort: each row of the edge list comes out ordered by two transpositions.

    1. The robots in index order, each testing the robots of higher index in its cell and the 8 around it (so
       each unordered pair once): its neighbours among them, in cell order, are its row of a list of higher
       neighbours, and each of them counts one lower neighbour more.
    2. ``j``, lower parts: every robot ``a``, in index order, is appended to the row of each of its higher
       neighbours, so each row's lower neighbours arrive in ascending order.
    3. ``j``, higher parts: every robot ``r``, in index order, is appended to the row of each of its lower
       neighbours (read from step 2's sorted parts), so each row's higher neighbours arrive in ascending order
       after its lower ones. (Steps 2 and 3 are the only scattered writes: one int64 array.)
    4. ``i``, the offsets and the lengths, row by row from ``j``. The offset of each direction is taken as the
       dense kernel takes it, ``p_j − p_i``, and the length from its squares (the same for both directions).
    """
    worlds, n, d = positions.shape
    nodes = worlds * n
    threshold = radius * radius * (1.0 + 1e-12)
    higher = np.empty(max(32 * nodes, n) + 16, dtype=np.int64)  # the rows of higher neighbours: grown if denser
    higher_start = np.zeros(nodes + 1, dtype=np.int64)
    lower_count = np.zeros(nodes, dtype=np.int64)
    pairs = 0
    for w in range(worlds):
        world = positions[w]
        cell, start, members, gx, gy = _grid(world, alive[w], radius)
        for a in range(n):
            if pairs + n > higher.size:  # room for a robot with every other as a neighbour
                higher = np.concatenate((higher, np.empty_like(higher)))
            found = higher[pairs:]
            k = _higher_neighbours(world, cell, start, members, gx, gy, a, radius, threshold, found)
            for q in range(k):
                found[q] += w * n
                lower_count[found[q]] += 1
            pairs += k
            higher_start[w * n + a + 1] = pairs
    row = np.empty(nodes + 1, dtype=np.int64)  # each robot's row start
    row[0] = 0
    for r in range(nodes):
        row[r + 1] = row[r] + lower_count[r] + higher_start[r + 1] - higher_start[r]
    count = row[nodes]
    j = np.empty(count, dtype=np.int64)
    free = row[:-1].copy()
    for a in range(nodes):
        for e in range(higher_start[a], higher_start[a + 1]):
            b = higher[e]
            j[free[b]] = a
            free[b] += 1
    for r in range(nodes):
        for e in range(row[r], row[r] + lower_count[r]):
            a = j[e]
            j[free[a]] = r
            free[a] += 1
    i = np.empty(count, dtype=np.int64)
    offset = np.empty((count, d))
    distance = np.empty(count)
    flat = positions.reshape(nodes, d)
    for a in range(nodes):
        for e in range(row[a], row[a + 1]):
            b = j[e]
            i[e] = a
            squared = 0.0
            for c in range(d):
                delta = flat[b, c] - flat[a, c]
                offset[e, c] = delta
                squared += delta * delta
            distance[e] = math.sqrt(squared)
    return i, j, offset, distance


@numba.njit(cache=True, nogil=True)
def world_edges(
    positions: np.ndarray, alive: np.ndarray, radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The metric edges of every world (see :func:`dense_world_edges`): from the dense table for worlds of up to
    :data:`DENSE_MAX` robots, else from cells."""
    if positions.shape[1] <= DENSE_MAX:
        return dense_world_edges(positions, alive, radius)
    return cell_world_edges(positions, alive, radius)


@numba.njit(cache=True, nogil=True)
def negotiation_substeps(
    ptr: np.ndarray, j: np.ndarray, c1: float, c2: np.ndarray, hear: np.ndarray, diag_p: np.ndarray,
    diag_v: np.ndarray, forcing: np.ndarray, h: float, substeps: int, p_hat: np.ndarray, v_hat: np.ndarray,
    a_hat: np.ndarray, new_a: np.ndarray,
) -> None:
    """Advance the negotiation (eqs. 3, 8a, 8b) by ``substeps`` sub-steps of ``h`` s on a frozen graph, in place.

    Each sub-step computes, for every robot i with neighbours ``j[ptr[i]:ptr[i + 1]]``,
    ``â_i = diag_p_i p̂_i + c1 Σ_j p̂_j + diag_v_i v̂_i + c2_i Σ_j v̂_j + hear_i Σ_j â_j + forcing_i`` from the
    previous sub-step's estimates, then ``v̂ += h â`` and ``p̂ += h v̂`` (semi-implicit Euler). The sums run
    over each robot's own neighbours only, so a robot's update does not depend on the other worlds of a batch.

    Args:
        ptr: ``(n + 1,)`` int64 row starts of the edge list (edges sorted by receiving robot).
        j: ``(e,)`` int64 neighbour of each edge.
        c1: position coupling gain.
        c2, hear, diag_p, diag_v: ``(n,)`` per-robot coefficients (``Negotiator``'s row coefficients).
        forcing: ``(substeps, n, d)`` reference forcing of each sub-step (eq. 8a), or ``(0, n, d)``: none.
        h: sub-step, s.
        substeps: number of sub-steps.
        p_hat, v_hat, a_hat: ``(n, d)`` estimates, updated in place.
        new_a: ``(n, d)`` float64 work space.
    """
    n, d = p_hat.shape
    tracking = forcing.shape[0] > 0
    if d == 2:  # the swarms' case, 2-3× faster: each robot's (p̂, v̂, â) packed in one row (one cache line per
        # neighbour read) and both axes summed in one pass over the edges; the same sums in the same order
        state = np.empty((n, 6))
        for i in range(n):
            for c in range(2):
                state[i, c], state[i, 2 + c], state[i, 4 + c] = p_hat[i, c], v_hat[i, c], a_hat[i, c]
        for k in range(substeps):
            for i in range(n):
                px = py = vx = vy = ax = ay = 0.0
                for e in range(ptr[i], ptr[i + 1]):
                    q = j[e]
                    px += state[q, 0]
                    py += state[q, 1]
                    vx += state[q, 2]
                    vy += state[q, 3]
                    ax += state[q, 4]
                    ay += state[q, 5]
                new_x = diag_p[i] * state[i, 0] + c1 * px + diag_v[i] * state[i, 2] + c2[i] * vx + hear[i] * ax
                new_y = diag_p[i] * state[i, 1] + c1 * py + diag_v[i] * state[i, 3] + c2[i] * vy + hear[i] * ay
                if tracking:
                    new_x += forcing[k, i, 0]
                    new_y += forcing[k, i, 1]
                new_a[i, 0] = new_x
                new_a[i, 1] = new_y
            for i in range(n):
                for c in range(2):
                    state[i, 4 + c] = new_a[i, c]
                    state[i, 2 + c] += h * new_a[i, c]
                    state[i, c] += h * state[i, 2 + c]
        for i in range(n):
            for c in range(2):
                p_hat[i, c], v_hat[i, c], a_hat[i, c] = state[i, c], state[i, 2 + c], state[i, 4 + c]
        return
    for k in range(substeps):
        for i in range(n):
            for c in range(d):
                sp = 0.0
                sv = 0.0
                sa = 0.0
                for e in range(ptr[i], ptr[i + 1]):
                    sp += p_hat[j[e], c]
                    sv += v_hat[j[e], c]
                    sa += a_hat[j[e], c]
                acc = diag_p[i] * p_hat[i, c] + c1 * sp + diag_v[i] * v_hat[i, c] + c2[i] * sv + hear[i] * sa
                if tracking:
                    acc += forcing[k, i, c]
                new_a[i, c] = acc
        for i in range(n):
            for c in range(d):
                a_hat[i, c] = new_a[i, c]
                v_hat[i, c] += h * new_a[i, c]
                p_hat[i, c] += h * v_hat[i, c]


@numba.njit(cache=True, nogil=True)
def velocity_gains(degree: np.ndarray, c1: float, alpha1: float, out: np.ndarray) -> None:
    """``out[i] = c2_i = α1 + c1 / (α1 γ_i)`` from ``(n,)`` int64 degrees γ_i; an isolated robot gets α1."""
    for r in range(degree.size):
        out[r] = alpha1 + c1 / (alpha1 * max(degree[r], 1)) if degree[r] > 0 else alpha1


@numba.njit(cache=True, nogil=True)
def negotiation_coefficients(
    degree: np.ndarray, informed: np.ndarray, tracking: bool, c1: float, alpha1: float, c2: np.ndarray,
    hear: np.ndarray, diag_p: np.ndarray, diag_v: np.ndarray,
) -> None:
    """The row coefficients of :func:`negotiation_substeps` (``NegotiationRows``) from the degrees, into the
    ``(n,)`` outputs ``c2, hear, diag_p, diag_v``.

    Args:
        degree: ``(n,)`` int64 γ_i; informed: ``(n,)`` bool, robots that know the reference (read only when
            ``tracking``); tracking: eqs. 8a/8b (True) or eq. 3 (False); c1, alpha1: protocol gains.
    """
    velocity_gains(degree, c1, alpha1, c2)
    free = 0.0 if tracking else 1.0
    for r in range(degree.size):
        knows = tracking and informed[r]
        gamma = float(degree[r])
        links = gamma + (1.0 if knows else 0.0)
        hear[r] = 1.0 / max(gamma, 1.0) if tracking and not knows and degree[r] > 0 else 0.0
        diag_p[r] = -c1 * links
        diag_v[r] = -c2[r] * links - free


@numba.njit(cache=True, nogil=True)
def reference_forcing_into(
    c2: np.ndarray, informed: np.ndarray, c1: float, p_t: np.ndarray, v_t: np.ndarray, a_t: np.ndarray,
    out: np.ndarray,
) -> None:
    """Eq. 8a's reference part ``c1 p_t + c2_i v_t + a_t`` on informed robots (0 elsewhere), into ``out``.

    Args:
        c2: ``(n,)`` velocity gains; informed: ``(n,)`` bool.
        p_t, v_t, a_t: ``(substeps, n, d)`` the reference at each sub-step per robot, or ``(substeps, 1, d)``
            (one clock for all).
        out: ``(substeps, n, d)`` float64, written.
    """
    substeps, n, d = out.shape
    for k in range(substeps):
        for r in range(n):
            mask = 1.0 if informed[r] else 0.0
            qp = r if p_t.shape[1] > 1 else 0
            qv = r if v_t.shape[1] > 1 else 0
            qa = r if a_t.shape[1] > 1 else 0
            for c in range(d):
                out[k, r, c] = mask * (c1 * p_t[k, qp, c] + a_t[k, qa, c]) + (mask * c2[r]) * v_t[k, qv, c]


@numba.njit(cache=True, nogil=True, inline="always")
def _pair_terms(r: float, k1: float, k2: float, eps: float, r_b: float, r_s: float, repulsion_squared: bool,
                alignment_as_printed: bool) -> tuple[float, float]:
    """``(F(r), ã(r))`` of one neighbour at distance ``r`` (m): the pair force of eq. 13 (F > 0 attracts; with
    ρ(r) the normal pdf of mean r_b and σ = (r_s − r_b)/3, ‖r‖²_ε = r² + ε) and the alignment weight of eq. 16
    (1 up to 2 r_b, a raised cosine to 0 at r_s)."""
    width = r_s - r_b
    z = (r - r_b) / width
    rho = 3.0 / (math.sqrt(2.0 * math.pi) * width) * math.exp(-4.5 * z * z)
    norm_sq = r * r + eps
    repulsion = rho * rho if repulsion_squared else rho
    force = k1 * rho / math.sqrt(norm_sq) - k2 * repulsion / norm_sq
    touch = 2.0 * r_b
    phase = math.pi * min(max((r - touch) / (r_s - touch), 0.0), 1.0)
    if not alignment_as_printed:
        align = 0.5 * (1.0 + math.cos(phase))
    elif r <= touch:
        align = 1.0
    elif r >= r_s:
        align = 0.0
    else:
        align = 0.5 * (1.0 - math.cos(phase))
    return force, align


@numba.njit(cache=True, nogil=True)
def pair_terms_into(r: np.ndarray, gains: np.ndarray, repulsion_squared: bool, alignment_as_printed: bool,
                    force: np.ndarray, align: np.ndarray) -> None:
    """:func:`_pair_terms` of every distance of ``r`` (``(k,)`` m) into ``force`` and ``align`` (``(k,)``);
    ``gains`` as :func:`shepherding_on_observations` takes them."""
    for q in range(r.size):
        force[q], align[q] = _pair_terms(r[q], gains[0], gains[1], gains[4], gains[5], gains[6], repulsion_squared,
                                         alignment_as_printed)


@numba.njit(cache=True, nogil=True, inline="always")
def _saturated(ux: float, uy: float, limit: float) -> tuple[float, float]:
    """``(ux, uy)`` scaled to ``‖u‖ ≤ limit`` when ``limit > 0``."""
    if limit > 0.0:
        scale = min(1.0, limit / max(math.sqrt(ux * ux + uy * uy), 1e-12))
        return ux * scale, uy * scale
    return ux, uy


@numba.njit(cache=True, nogil=True)
def shepherding_on_observations(
    obs: np.ndarray, sector_columns: np.ndarray, centre_column: int, herding: np.ndarray, gains: np.ndarray,
    repulsion_squared: bool, alignment_as_printed: bool, limit: float, out: np.ndarray,
) -> None:
    """The shepherding law (eqs. 12–16) of every drone from its own observation, into ``out``.

    Per drone, over the occupied sectors k with r_k = max(‖rel_pos_k‖, 1e-9):
    ``u = Σ_k F(r_k)/r_k rel_pos_k + κ3 ς (p̂ − p) + κ4 (v̂ − v) + â + Σ_k ã(r_k) rel_vel_k``, then scaled to
    ``‖u‖ ≤ limit`` when ``limit > 0``.

    Args:
        obs: ``(n, obs_dim)`` float64 observations.
        sector_columns: ``(m, 5)`` int64 columns of each sector's rel_pos x, y, rel_vel x, y and presence.
        centre_column: first column of ``centre_offset`` (then ``centre_velocity``, ``centre_acceleration``).
        herding: ``(n,)`` float64 role flags ς (0/1).
        gains: ``(8,)`` float64 κ1, κ2, κ3, κ4, ε, r_b, r_s, unused (``ShepherdingParams.kernel_arguments``).
        repulsion_squared: eq. 13 as printed (κ2 ρ²) instead of κ2 ρ.
        alignment_as_printed: eq. 16 as printed (1 − cos) instead of 1 + cos.
        limit: saturation ‖u‖ ≤ limit, m/s² (≤ 0: none).
        out: ``(n, 2)`` accelerations, m/s², written.
    """
    k1, k2, k3, k4, eps, r_b, r_s = gains[0], gains[1], gains[2], gains[3], gains[4], gains[5], gains[6]
    for i in range(obs.shape[0]):
        ux = k3 * herding[i] * obs[i, centre_column] + k4 * obs[i, centre_column + 2] + obs[i, centre_column + 4]
        uy = k3 * herding[i] * obs[i, centre_column + 1] + k4 * obs[i, centre_column + 3] + obs[i, centre_column + 5]
        fx = 0.0
        fy = 0.0
        ax = 0.0
        ay = 0.0
        for k in range(sector_columns.shape[0]):
            if not obs[i, sector_columns[k, 4]] > 0.5:
                continue
            px = obs[i, sector_columns[k, 0]]
            py = obs[i, sector_columns[k, 1]]
            r = max(math.sqrt(px * px + py * py), 1e-9)
            force, align = _pair_terms(r, k1, k2, eps, r_b, r_s, repulsion_squared, alignment_as_printed)
            attract = force / r
            fx += attract * px
            fy += attract * py
            ax += align * obs[i, sector_columns[k, 2]]
            ay += align * obs[i, sector_columns[k, 3]]
        out[i, 0], out[i, 1] = _saturated(fx + ux + ax, fy + uy + ay, limit)  # f_inter + f_herd + f_align


@numba.njit(cache=True, nogil=True)
def shepherding_on_edges(
    i: np.ndarray, j: np.ndarray, offset: np.ndarray, distance: np.ndarray, relative: np.ndarray,
    positions: np.ndarray, velocities: np.ndarray, herding: np.ndarray, p_hat: np.ndarray, v_hat: np.ndarray,
    a_hat: np.ndarray, gains: np.ndarray, repulsion_squared: bool, alignment_as_printed: bool, limit: float,
    herd: bool, out: np.ndarray,
) -> None:
    """The shepherding law (eqs. 12–16) of every robot over an edge list (the state-based controllers), into ``out``.

    ``u_i = Σ_e [F(r_e)/r_e offset_e + ã(r_e) dv_e] + κ3 ς_i (p̂_i − p_i) + κ4 (v̂_i − v_i) + â_i`` over the edges
    ``e`` of robot i (r_e = max(distance_e, 1e-9), dv_e = v_j − v_i or the measured ``relative``), the edge sum
    taken first, in edge order; without ``herd`` the centre terms are left out (the law of [11]); then scaled to
    ``‖u‖ ≤ limit`` when ``limit > 0``.

    Args:
        i, j, offset, distance: the neighbour edges (``(e,)`` receiving and neighbour robot, ``(e, 2)``
            p_j − p_i, ``(e,)`` length, m).
        relative: ``(e, 2)`` measured v_j − v_i, or ``(0, 2)``: from ``velocities``.
        positions, velocities, p_hat, v_hat, a_hat: ``(n, 2)``; herding: ``(n,)`` float64 ς (0/1).
        gains, repulsion_squared, alignment_as_printed, limit: as :func:`shepherding_on_observations`.
        herd: add f_herd (eq. 14).
        out: ``(n, 2)`` accelerations, m/s², written.
    """
    k1, k2, k3, k4, eps, r_b, r_s = gains[0], gains[1], gains[2], gains[3], gains[4], gains[5], gains[6]
    n = out.shape[0]
    for r in range(n):
        out[r, 0] = 0.0
        out[r, 1] = 0.0
    measured = relative.shape[0] > 0
    for e in range(i.size):
        a, b = i[e], j[e]
        length = max(distance[e], 1e-9)
        force, align = _pair_terms(length, k1, k2, eps, r_b, r_s, repulsion_squared, alignment_as_printed)
        attract = force / length
        dvx = relative[e, 0] if measured else velocities[b, 0] - velocities[a, 0]
        dvy = relative[e, 1] if measured else velocities[b, 1] - velocities[a, 1]
        out[a, 0] += attract * offset[e, 0] + align * dvx
        out[a, 1] += attract * offset[e, 1] + align * dvy
    for r in range(n):
        ux, uy = out[r, 0], out[r, 1]
        if herd:  # f_herd = (κ3 ς (p̂ − p) + κ4 (v̂ − v)) + â, added to the edge sums
            pull = k3 * herding[r]
            ux += pull * (p_hat[r, 0] - positions[r, 0]) + k4 * (v_hat[r, 0] - velocities[r, 0]) + a_hat[r, 0]
            uy += pull * (p_hat[r, 1] - positions[r, 1]) + k4 * (v_hat[r, 1] - velocities[r, 1]) + a_hat[r, 1]
        out[r, 0], out[r, 1] = _saturated(ux, uy, limit)


@numba.njit(cache=True, nogil=True)
def olfati_on_edges(
    i: np.ndarray, j: np.ndarray, offset: np.ndarray, velocities: np.ndarray, epsilon: float, r_alpha: float,
    d_alpha: float, h: float, a: float, b: float, out: np.ndarray,
) -> None:
    """Olfati-Saber's Algorithm 1, u^α_i = Σ_e φ_α(s_e) σ_ε(offset_e) + a_e (v_j − v_i), over the edges ``e`` of each
    robot i, into ``out`` (summed in edge order).

    Per edge, with z = offset_e and w = sqrt(1 + ε‖z‖²): the σ-distance s = (w − 1)/ε, σ_ε(z) = z / w, the bump
    a_e = ρ_h(s / r_α) (1 on [0, h), ½[1 + cos(π (x − h)/(1 − h))] on [h, 1], 0 elsewhere) and
    φ_α(s) = a_e φ(s − d_α), φ(y) = ½[(a + b) σ1(y + c) + (a − b)], σ1(y) = y / sqrt(1 + y²), c = |a − b|/sqrt(4ab).

    Args:
        i, j, offset: the metric edges (``(e,)`` receiving and neighbour robot, ``(e, d)`` p_j − p_i, m).
        velocities: ``(n, d)``; out: ``(n, d)`` accelerations, m/s², written.
        epsilon, r_alpha, d_alpha, h, a, b: ``OlfatiParams`` (r_α, d_α in σ-units).
    """
    n, d = out.shape
    for r in range(n):
        for c in range(d):
            out[r, c] = 0.0
    shift = abs(a - b) / math.sqrt(4.0 * a * b)
    for e in range(i.size):
        p, q = i[e], j[e]
        squared = 0.0
        for c in range(d):
            squared += offset[e, c] * offset[e, c]
        root = math.sqrt(1.0 + epsilon * squared)
        s = (root - 1.0) / epsilon
        x = s / r_alpha
        if 0.0 <= x < h:
            bump = 1.0
        elif h <= x <= 1.0:
            bump = 0.5 * (1.0 + math.cos(math.pi * (x - h) / (1.0 - h)))
        else:
            bump = 0.0
        y = s - d_alpha + shift
        action = bump * (0.5 * ((a + b) * (y / math.sqrt(1.0 + y * y)) + (a - b)))
        for c in range(d):
            out[p, c] += action * (offset[e, c] / root) + bump * (velocities[q, c] - velocities[p, c])


REFERENCE_ROW = 13
"""Width of a compiled reference's parameter row: kind, delay, d, two ``(3,)`` vectors, four scalars."""
REFERENCE_LINE, REFERENCE_STRAIGHT_THEN_CIRCLE, REFERENCE_TO_TARGET = 1.0, 2.0, 3.0
"""Kinds of compiled reference (``row[0]``): ``scenarios.StraightLine``, ``StraightThenCircle``, ``ToTarget``."""


@numba.njit(cache=True, nogil=True)
def sample_references_into(
    table: np.ndarray, times: np.ndarray, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
) -> None:
    """``(p_t, v_t, a_t)`` of one built-in reference per world at each time (``herdsim.envs.benchmark.scenarios``).

    Args:
        table: ``(B, REFERENCE_ROW)`` one row per world: ``[kind, delay, d, a (3), b (3), s0..s3]``;
            the reference is sampled at ``t − delay`` (``Delayed``). Line: ``a`` start, ``b`` velocity.
            Straight then circle: ``a`` start, ``b`` circle centre, ``s0..s3`` speed, straight time, radius,
            ω. To target: ``a`` start, ``b`` velocity while moving, ``s0`` arrival time.
        times: ``(T, B)`` s.
        position, velocity, acceleration: ``(T, B, d)`` float64 outputs, metres, m/s, m/s².
    """
    steps, worlds = times.shape
    for w in range(worlds):
        kind, delay, d = table[w, 0], table[w, 1], int(table[w, 2])
        for s in range(steps):
            t = times[s, w] - delay
            for k in range(d):
                a, b = table[w, 3 + k], table[w, 6 + k]
                ex, ey = (1.0 if k == 0 else 0.0), (1.0 if k == 1 else 0.0)
                if kind == REFERENCE_LINE:
                    position[s, w, k] = a + t * b
                    velocity[s, w, k] = b
                    acceleration[s, w, k] = 0.0
                elif kind == REFERENCE_STRAIGHT_THEN_CIRCLE:
                    speed, straight, radius, omega = table[w, 9], table[w, 10], table[w, 11], table[w, 12]
                    if t < straight:
                        position[s, w, k] = a + speed * t * ex
                        velocity[s, w, k] = speed * ex + 0.0 * t
                        acceleration[s, w, k] = 0.0
                    else:
                        theta = omega * max(t - straight, 0.0)
                        sin, cos = math.sin(theta), math.cos(theta)
                        position[s, w, k] = b + radius * (sin * ex - cos * ey)
                        velocity[s, w, k] = speed * (cos * ex + sin * ey)
                        acceleration[s, w, k] = speed * omega * (cos * ey - sin * ex)
                else:  # REFERENCE_TO_TARGET
                    arrival = table[w, 9]
                    position[s, w, k] = a + b * min(max(t, 0.0), arrival)
                    velocity[s, w, k] = b * (1.0 if 0.0 <= t < arrival else 0.0)
                    acceleration[s, w, k] = 0.0


@numba.njit(cache=True, nogil=True)
def live_centroids_into(positions: np.ndarray, alive: np.ndarray, fallback: np.ndarray, out: np.ndarray) -> None:
    """Each world's centroid of its live drones (``tasks.Task.target``, the aggregation centre), into ``out``.

    Args:
        positions: ``(B, n, 2)`` horizontal positions (any strides); alive: ``(B, n)`` bool.
        fallback: ``(B, 2)`` the centre of a world without a live drone (its initial centroid).
        out: ``(B, 2)`` float64.
    """
    worlds, n = alive.shape
    for w in range(worlds):
        count, x, y = 0, 0.0, 0.0
        for a in range(n):
            if alive[w, a]:
                count += 1
                x += positions[w, a, 0]
                y += positions[w, a, 1]
        if count > 0:
            out[w, 0], out[w, 1] = x / count, y / count
        else:
            out[w, 0], out[w, 1] = fallback[w, 0], fallback[w, 1]


@numba.njit(cache=True, nogil=True)
def climb_references_into(t: np.ndarray, start: np.ndarray, takeoff: np.ndarray, rate: float, altitude: float,
                          out: np.ndarray) -> None:
    """The take-off schedule's altitude references (``tasks.MissionTask.altitude_reference``), into ``out``.

    Each drone climbs from its start height at ``rate`` from its take-off time and stops at ``altitude`` (or
    stays at its start, if higher): ``z_ref = min(z0 + rate · max(t − t_takeoff, 0), max(z0, altitude))``.

    Args:
        t: ``(B,)`` episode times, s; start: ``(B, n)`` start heights (any strides); takeoff: ``(B, n)`` take-off
            times, s; rate: climb speed; altitude: cruise altitude.
        out: ``(B, n)`` float64.
    """
    worlds, n = start.shape
    for w in range(worlds):
        for a in range(n):
            z0 = start[w, a]
            climbed = rate * max(t[w] - takeoff[w, a], 0.0)
            out[w, a] = min(z0 + climbed, max(z0, altitude))


@numba.njit(cache=True, nogil=True)
def close_pairs(i: np.ndarray, j: np.ndarray, distance: np.ndarray, positions: np.ndarray, inside: np.ndarray,
                limit: float) -> np.ndarray:
    """The pairs of a metric graph nearer than ``limit`` in 3-D with both drones ``inside`` (the flight's
    collision log, ``FlightMission.collisions``).

    Args:
        i, j, distance: ``(e,)`` metric edges (each pair both ways) and their planar lengths, a lower bound of the
            3-D ones; positions: ``(n, d)`` float64; inside: ``(n,)`` bool; limit: the collision distance.

    Returns:
        ``(k, 2)`` int64 pairs ``i < j`` in edge order, ``‖p_i − p_j‖ < limit``.
    """
    keep = np.zeros(i.size, dtype=np.bool_)
    count = 0
    for e in range(i.size):
        a, b = i[e], j[e]
        if distance[e] < limit and a < b and inside[a] and inside[b]:
            squared = 0.0
            for q in range(positions.shape[1]):
                delta = positions[a, q] - positions[b, q]
                squared += delta * delta
            if math.sqrt(squared) < limit:
                keep[e] = True
                count += 1
    out = np.empty((count, 2), dtype=np.int64)
    k = 0
    for e in range(i.size):
        if keep[e]:
            out[k, 0], out[k, 1] = i[e], j[e]
            k += 1
    return out


@numba.njit(cache=True, nogil=True)
def termination_flags(
    i: np.ndarray, j: np.ndarray, distance: np.ndarray, positions: np.ndarray, altitude: np.ndarray,
    crashed: np.ndarray, alive: np.ndarray, failing: np.ndarray, enabled: bool, collision_distance: float,
    collision_squared: float, arena_squared: float, ceiling: float, crash: np.ndarray, collision: np.ndarray,
    outside: np.ndarray, failure: np.ndarray,
) -> None:
    """Which live drones terminate now, by cause (``herdsim.envs.benchmark.tasks.terminations``), in place.

    Args:
        i, j, distance: the metric edges over the live drones (``(e,)`` nodes, ``(e,)`` planar length).
        positions: ``(n, ≥2)`` horizontal positions; altitude: ``(n,)`` z (swarm units).
        crashed: ``(n,)`` bool backend crash flags; alive: ``(n,)`` bool, alive before this step's
            terminations; failing: ``(n,)`` bool drones whose failure time has come, or ``(0,)``: none.
        enabled: False: only failures terminate.
        collision_distance, collision_squared: d_c and d_c² (a pair nearer than d_c in 3-D collides);
        arena_squared: R² of the arena disc; ceiling: highest altitude.
        crash, collision, outside, failure: ``(n,)`` bool outputs, True only for live drones; a failing
            drone has the cause failure only.
    """
    n = alive.size
    for r in range(n):
        failure[r] = failing.size > 0 and failing[r] and alive[r]
        crash[r] = False
        collision[r] = False
        outside[r] = False
    if not enabled:
        return
    for e in range(i.size):  # the planar distance is a lower bound of the 3-D one
        if distance[e] < collision_distance:
            dz = altitude[i[e]] - altitude[j[e]]
            if distance[e] * distance[e] + dz * dz < collision_squared:
                collision[i[e]] = True
    for r in range(n):
        own = alive[r] and not failure[r]
        radial = positions[r, 0] * positions[r, 0] + positions[r, 1] * positions[r, 1]
        leaves = not math.isfinite(radial) or radial > arena_squared or altitude[r] > ceiling
        crash[r] = crashed[r] and own
        collision[r] = collision[r] and own
        outside[r] = leaves and own


@numba.njit(cache=True, nogil=True)
def _root(parent: np.ndarray, a: int) -> int:
    while parent[a] != a:
        parent[a] = parent[parent[a]]  # path halving
        a = parent[a]
    return a


@numba.njit(cache=True, nogil=True)
def reward_terms_into(
    positions: np.ndarray, velocities: np.ndarray, acceleration: np.ndarray, altitude_error: np.ndarray,
    alive: np.ndarray, acted: np.ndarray, terminated: np.ndarray, p_c: np.ndarray, v_c: np.ndarray,
    los_i: np.ndarray, los_distance: np.ndarray, graph_i: np.ndarray, graph_j: np.ndarray, weights: np.ndarray,
    safe: float, speed: float, tolerance: float, a_max: float, r_s: float, out: np.ndarray,
) -> None:
    """The weighted reward terms of every drone of every world (``herdsim.envs.benchmark.tasks``), into ``out``.

    Args:
        positions, velocities, acceleration: ``(B, n, 2)`` swarm units (any strides: the core passes views).
        altitude_error: ``(B, n)``; alive, acted, terminated: ``(B, n)`` bool.
        p_c, v_c: ``(B, 2)`` each world's target centre and velocity.
        los_i, los_distance: line-of-sight edges over the ``B n`` nodes (nearest distances).
        graph_i, graph_j: metric edges over the ``B n`` nodes, each pair in both directions (connected
            components; the direction with ``i < j`` is read).
        weights: ``(10,)`` term weights in ``REWARD_TERMS`` order.
        safe, speed, tolerance, a_max, r_s: d_safe, the speed scale, the altitude tolerance, a_max and r_s.
            Each world's compact radius R is ``tasks.compact_radius`` of its live drones at spacing 2 d_safe.
        out: ``(10, B, n)`` float64, written for drones that acted (0 otherwise): ``−weight · penalty`` for the
            eight penalties and the termination, ``+weight`` for ``alive`` unless the drone terminated.
    """
    worlds, n = alive.shape
    nodes = worlds * n
    nearest = np.full(nodes, r_s)
    for e in range(los_i.size):
        if los_distance[e] < nearest[los_i[e]]:
            nearest[los_i[e]] = los_distance[e]
    parent = np.arange(nodes)
    for e in range(graph_i.size):
        if graph_i[e] > graph_j[e]:  # the metric graph holds each pair both ways: one is enough
            continue
        ra, rb = _root(parent, graph_i[e]), _root(parent, graph_j[e])
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    size = np.zeros(nodes, dtype=np.int64)
    for a in range(nodes):
        size[_root(parent, a)] += 1
    for w in range(worlds):
        count = 0
        total = 0.0
        mean_vx, mean_vy = 0.0, 0.0
        for a in range(n):
            if alive[w, a]:
                count += 1
                total += nearest[w * n + a]
                mean_vx += velocities[w, a, 0]
                mean_vy += velocities[w, a, 1]
        live = max(count, 1)
        radius = 2.0 * safe * math.sqrt(live * math.sqrt(3.0) / (2.0 * math.pi)) + 0.5 * (2.0 * safe)
        mean_nearest = total / live if count > 0 else r_s
        dx, dy = mean_vx / live - v_c[w, 0], mean_vy / live - v_c[w, 1]
        drift = math.sqrt(dx * dx + dy * dy) / speed if count > 0 else 0.0
        for a in range(n):
            node = w * n + a
            gx, gy = positions[w, a, 0] - p_c[w, 0], positions[w, a, 1] - p_c[w, 1]
            sx, sy = velocities[w, a, 0] - v_c[w, 0], velocities[w, a, 1] - v_c[w, 1]
            ax, ay = acceleration[w, a, 0], acceleration[w, a, 1]
            penalty = (
                math.sqrt(gx * gx + gy * gy) / (2.0 * radius),
                1.0 - nearest[node] / safe,
                abs(nearest[node] - mean_nearest) / safe,
                math.sqrt(sx * sx + sy * sy) / speed,
                drift,
                (ax * ax + ay * ay) / (a_max * a_max),
                1.0 - size[_root(parent, node)] / live,
                abs(altitude_error[w, a]) / tolerance,
            )
            scale = 1.0 if acted[w, a] else 0.0
            for k in range(8):
                out[k, w, a] = min(max(penalty[k], 0.0), 1.0) * (-weights[k] * scale)
            out[8, w, a] = (1.0 if terminated[w, a] else 0.0) * (-weights[8] * scale)
            out[9, w, a] = (0.0 if terminated[w, a] else 1.0) * (weights[9] * scale)


@numba.njit(cache=True, nogil=True)
def nearest_distances_into(positions: np.ndarray, out: np.ndarray) -> None:
    """Each robot's distance to its nearest other robot, ``min_{k≠i} ‖p_i − p_k‖`` (the metrics' d_i), into ``out``.

    A grid of about one robot per cell over x, y (:func:`_grid`), searched in rings of cells outward from each
    robot until the next ring lies farther than the nearest robot found: O(n) for spread swarms, exact for any
    layout (a planar distance bounds the 3-D one from below). Squares summed one coordinate at a time from zero.

    Args:
        positions: ``(n, d)`` float64, n ≥ 2, d ≥ 2 (any units).
        out: ``(n,)`` float64; NaN for a robot whose position is not finite (and inf when it is the only finite one).
    """
    n, d = positions.shape
    finite = np.ones(n, dtype=np.bool_)
    lo_x = lo_y = np.inf
    hi_x = hi_y = -np.inf
    for a in range(n):
        x, y = positions[a, 0], positions[a, 1]
        finite[a] = math.isfinite(x) and math.isfinite(y)
        if finite[a]:
            lo_x, hi_x, lo_y, hi_y = min(lo_x, x), max(hi_x, x), min(lo_y, y), max(hi_y, y)
    area, span = (hi_x - lo_x) * (hi_y - lo_y), max(hi_x - lo_x, hi_y - lo_y)
    side = math.sqrt(area / n) if area > 0.0 else span / n  # about one robot per cell (a line: per length)
    cell, start, members, gx, gy = _grid(positions, finite, side if 0.0 < side < 1e300 else 1.0)
    size = (hi_x - lo_x) / gx if gx > 1 else np.inf  # cells are at least this wide (a lower bound per ring)
    if gy > 1:
        size = min(size, (hi_y - lo_y) / gy)
    for a in range(n):
        if cell[a] < 0:
            out[a] = np.nan
            continue
        cx, cy = cell[a] // gy, cell[a] % gy
        best = np.inf
        for ring in range(max(gx, gy)):
            if ring >= 2 and (ring - 1) * size > best:  # every robot of this ring is farther than the best
                break
            for x in range(cx - ring, cx + ring + 1):
                if x < 0 or x >= gx:
                    continue
                edge = x == cx - ring or x == cx + ring  # a whole column of the ring, else its two ends
                for y in range(cy - ring, cy + ring + 1, 1 if edge else 2 * ring):
                    if y < 0 or y >= gy:
                        continue
                    c = x * gy + y
                    for m in range(start[c], start[c + 1]):
                        b = members[m]
                        if b == a:
                            continue
                        squared = 0.0
                        for q in range(d):
                            delta = positions[b, q] - positions[a, q]
                            squared += delta * delta
                        best = min(best, math.sqrt(squared))
        out[a] = best


@numba.njit(cache=True, nogil=True, inline="always")
def _cell_of(v: float, cell: float) -> int:
    """``floor(v / cell)``, clamped to ±2^52 (a tiny ``cell`` must not overflow the integer: clamping keeps
    neighbours' cells at most one apart)."""
    return int(min(max(math.floor(v / cell), -4503599627370496.0), 4503599627370496.0))


@numba.njit(cache=True, nogil=True, inline="always")
def _bucket(cx: int, cy: int, mask: int) -> int:
    """The bucket of planar cell ``(cx, cy)`` in a table of ``mask + 1`` buckets (integer products wrap)."""
    return ((cx * 73856093) ^ (cy * 19349663)) & mask


@numba.njit(cache=True, nogil=True)
def sequential_fill_batch(
    points: np.ndarray, parent: np.ndarray, head: np.ndarray, chain: np.ndarray, hashed: int, m0: int, cap: int,
    u_mix: np.ndarray, u_idx: np.ndarray, vec: np.ndarray, min_distance: float, attach: bool,
) -> tuple[int, int]:
    """One batch of the one-at-a-time accept/reject fill (:func:`herdsim.envs.benchmark.scenarios._sequential_fill`):
    walk the ``k`` proposals in order, appending each accepted one, until ``cap`` are accepted.

    A proposal's candidate is ``vec[j]`` (``attach`` False) or ``points[parent] + vec[j]``, the parent being the
    old point ``floor(u_idx·m0)`` when ``u_mix·m < m0`` (m points now) and otherwise the new point
    ``m0 + floor(u_idx·(m − m0))``. It is accepted when it is at least ``min_distance`` from every point: from an
    old point by the distance ``sqrt(Σ (p − c)²)`` (a k-d tree's), from one of this batch's by its square against
    ``min_distance²`` (squares summed one coordinate at a time from zero), as the numpy formulation of
    ``tests/oracles/layout_numpy.py``. The points are found through a hash of planar cells a little wider than
    ``min_distance`` (``head``: a bucket's last point, ``chain``: the point before it in the same bucket),
    which this call extends with rows ``[hashed, m0)`` and with the points it accepts.

    Args:
        points: ``(n, d)`` float64, rows ``[0, m0)`` filled; accepted candidates written from row ``m0`` on.
        parent: ``(n,)`` int64, each accepted point's parent row (−1 without ``attach``), written alongside.
        head: ``(2^b,)`` int64 buckets (−1: empty); chain: ``(n,)`` int64; both updated.
        hashed: rows already in the hash (0 at the first batch, then the previous batch's m).
        m0: points before the batch (≥ 1); cap: most points this batch accepts (``m0 + cap <= n``).
        u_mix, u_idx: ``(k,)`` uniforms in [0, 1); vec: ``(k, d)`` offsets (or positions), metres.
        min_distance: rejection distance, metres (0: every proposal is accepted).

    Returns:
        ``(m, last)``: the points after the batch and the index of the proposal that reached ``cap``
        (``k − 1`` when it was not reached).
    """
    k, d = vec.shape
    m, min_sq, mask = m0, min_distance**2, head.size - 1
    cell = min_distance * (1.0 + 1e-6)  # a point within min_distance is in one of the 3 × 3 cells around
    checked = min_distance > 0.0
    if checked:
        for q in range(hashed, m0):
            b = _bucket(_cell_of(points[q, 0], cell), _cell_of(points[q, 1], cell), mask)
            chain[q], head[b] = head[b], q
    candidate = np.empty(d)
    for j in range(k):
        if attach and u_mix[j] * m >= m0:  # the parent is one of this batch's new points
            p = m0 + min(int(u_idx[j] * (m - m0)), m - m0 - 1)
        else:
            p = min(int(u_idx[j] * m0), m0 - 1) if attach else -1
        for c in range(d):
            candidate[c] = points[p, c] + vec[j, c] if attach else vec[j, c]
        rejected = False
        if checked:
            cx, cy = _cell_of(candidate[0], cell), _cell_of(candidate[1], cell)
            for x in range(cx - 1, cx + 2):
                for y in range(cy - 1, cy + 2):
                    q = head[_bucket(x, y, mask)]
                    while q >= 0 and not rejected:
                        squared = 0.0
                        for c in range(d):
                            delta = points[q, c] - candidate[c]
                            squared += delta * delta
                        rejected = math.sqrt(squared) < min_distance if q < m0 else squared < min_sq
                        q = chain[q]
        if rejected:
            continue
        for c in range(d):  # a loop: a slice assignment costs seconds of compilation
            points[m, c] = candidate[c]
        parent[m] = p
        if checked:
            b = _bucket(_cell_of(candidate[0], cell), _cell_of(candidate[1], cell), mask)
            chain[m], head[b] = head[b], m
        m += 1
        if m - m0 == cap:
            return m, j
    return m, k - 1


@numba.njit(cache=True, nogil=True)
def metric_components(positions: np.ndarray, radius: float) -> int:
    """Connected components of one swarm's metric graph ``‖p_i − p_j‖ < radius`` (d-dimensional distances).

    A union-find over the pairs of adjacent cells of :func:`_grid` (each unordered pair once, as
    :func:`cell_world_edges` visits them), testing a pair's distance (eq. 2's test, :func:`_is_neighbour`) only
    when its robots are not yet joined: no edge list is built, so a dense swarm costs little more than its pairs'
    root look-ups.

    Args:
        positions: ``(n, d)`` float64, d ≥ 2; radius: r_s (strict, as eq. 2). Robots whose x or y is not finite
            count as isolated.

    Returns:
        The number of components (every robot counts, each isolated one as its own).
    """
    n = positions.shape[0]
    threshold = radius * radius * (1.0 + 1e-12)
    parent = np.arange(n)
    _, start, members, gx, gy = _grid(positions, np.ones(n, dtype=np.bool_), radius)
    for cx in range(gx):
        for cy in range(gy):
            c = cx * gy + cy
            for k in range(start[c], start[c + 1]):
                a = members[k]
                for step in range(len(FORWARD_CELLS) + 1):
                    if step == 0:  # the cell itself: the robots after a
                        lo, hi = k + 1, start[c + 1]
                    else:
                        x, y = cx + FORWARD_CELLS[step - 1][0], cy + FORWARD_CELLS[step - 1][1]
                        if x >= gx or y < 0 or y >= gy:
                            continue
                        lo, hi = start[x * gy + y], start[x * gy + y + 1]
                    for m in range(lo, hi):
                        b = members[m]
                        ra, rb = _root(parent, a), _root(parent, b)
                        if ra != rb and _is_neighbour(positions, a, b, radius, threshold):
                            parent[max(ra, rb)] = min(ra, rb)
    count = 0
    for a in range(n):
        count += parent[a] == a
    return count


@numba.njit(cache=True, nogil=True)
def largest_void_ratio(points: np.ndarray, simplices: np.ndarray, hull: np.ndarray, mean_nn: float,
                       slack: float) -> float:
    """The void measure of ``herdsim.envs.benchmark.metrics.largest_void`` from a Delaunay triangulation.

    Args:
        points: ``(n, 2)`` float64 the triangulated points; simplices: ``(t, 3)`` its triangles; hull: ``(h, 2)``
            its convex-hull edges (``scipy.spatial.Delaunay``'s ``points``, ``simplices``, ``convex_hull``).
        mean_nn: the mean nearest-neighbour spacing d̄ (> 0); slack: how far a circle may reach outside the
            hull, in spacings.

    Returns:
        ``max R / d̄`` over the triangles whose circumcircle of radius R lies inside the hull up to the slack (the
        centre's depth below every hull edge ≥ R − slack d̄); 0 when none does.
    """
    n, h = points.shape[0], hull.shape[0]
    mx = my = 0.0
    for a in range(n):
        mx += points[a, 0]
        my += points[a, 1]
    mx, my = mx / n, my / n
    nx, ny, level = np.empty(h), np.empty(h), np.empty(h)  # inward unit normals and their offsets
    for e in range(h):
        sx, sy = points[hull[e, 0], 0], points[hull[e, 0], 1]
        ex, ey = points[hull[e, 1], 0] - sx, points[hull[e, 1], 1] - sy
        length = math.sqrt(ex * ex + ey * ey)
        if length == 0.0:  # no direction: no circle can be shown inside (numpy's NaN depths keep none)
            return 0.0
        ux, uy = ey / length, -ex / length
        side = ux * (mx - sx) + uy * (my - sy)
        sign = 1.0 if side > 0.0 else (-1.0 if side < 0.0 else 0.0)
        nx[e], ny[e] = ux * sign, uy * sign
        level[e] = nx[e] * sx + ny[e] * sy
    best = -1.0
    for t in range(simplices.shape[0]):
        ax, ay = points[simplices[t, 0], 0], points[simplices[t, 0], 1]
        bx, by = points[simplices[t, 1], 0] - ax, points[simplices[t, 1], 1] - ay
        qx, qy = points[simplices[t, 2], 0] - ax, points[simplices[t, 2], 1] - ay
        bb, qq = bx * bx + by * by, qx * qx + qy * qy
        det = 2.0 * (bx * qy - by * qx)
        if det == 0.0:  # a flat triangle: no finite circle
            continue
        ux, uy = (qy * bb - by * qq) / det, (bx * qq - qx * bb) / det
        radius = math.sqrt(ux * ux + uy * uy)
        if not math.isfinite(radius):
            continue
        cx, cy = ax + ux, ay + uy
        depth = np.inf
        for e in range(h):
            depth = min(depth, cx * nx[e] + cy * ny[e] - level[e])
        if depth >= radius - slack * mean_nn:
            best = max(best, radius)
    return best / mean_nn if best >= 0.0 else 0.0


@numba.njit(cache=True, nogil=True)
def spread_of(values: np.ndarray) -> tuple[float, float, float]:
    """``(mean, standard deviation, mean absolute deviation)`` of ``(n,)`` values, n ≥ 1 (the metrics' M1)."""
    n = values.size
    mean = 0.0
    for a in range(n):
        mean += values[a]
    mean /= n
    squares = absolute = 0.0
    for a in range(n):
        gap = values[a] - mean
        squares += gap * gap
        absolute += abs(gap)
    return mean, math.sqrt(squares / n), absolute / n


@numba.njit(cache=True, nogil=True)
def radius_about_centroid(positions: np.ndarray) -> float:
    """M2 = max_i ‖p_i − c‖ of ``(n, d)`` positions (n ≥ 1) about their centroid c."""
    n, d = positions.shape
    centre = np.zeros(d)
    for a in range(n):
        for q in range(d):
            centre[q] += positions[a, q]
    centre /= n
    largest = 0.0
    for a in range(n):
        squared = 0.0
        for q in range(d):
            gap = positions[a, q] - centre[q]
            squared += gap * gap
        if not squared <= largest:  # larger, or NaN (kept: numpy's max propagates it)
            largest = squared
            if math.isnan(squared):
                break
    return math.sqrt(largest)


@numba.njit(cache=True, nogil=True)
def polarisation(velocities: np.ndarray, rest_speed: float) -> float:
    """M3 = ‖Σ v_i‖ / Σ ‖v_i‖ of ``(n, d)`` velocities; NaN when Σ ‖v_i‖ < ``rest_speed`` · n (at rest)."""
    n, d = velocities.shape
    total = np.zeros(d)
    speeds = 0.0
    for a in range(n):
        squared = 0.0
        for q in range(d):
            total[q] += velocities[a, q]
            squared += velocities[a, q] * velocities[a, q]
        speeds += math.sqrt(squared)
    if speeds < rest_speed * n:
        return np.nan
    return math.sqrt(np.sum(total * total)) / speeds


@numba.njit(cache=True, nogil=True)
def max_deviation(x: np.ndarray, ref: np.ndarray) -> float:
    """``max_i ‖x_i − ref_i‖`` of ``(n, d)`` rows against ``(n, d)`` references, or one ``(1, d)`` for all."""
    one = ref.shape[0] == 1
    largest = 0.0
    for a in range(x.shape[0]):
        row = 0 if one else a
        squared = 0.0
        for q in range(x.shape[1]):
            gap = x[a, q] - ref[row, q]
            squared += gap * gap
        if not squared <= largest:  # larger, or NaN (kept: numpy's max propagates it)
            largest = squared
            if math.isnan(squared):
                break
    return math.sqrt(largest)

TWO_PI = 2.0 * math.pi
BEARING_ERROR = 0.004
"""Largest error of :func:`_approximate_bearing`, rad (measured 0.0038 on a 10⁷-point sweep of the circle)."""
SECTOR_MARGIN = 0.01
"""Bearings nearer than this to a sector edge (rad) take the exact ``atan2`` (2.5× :data:`BEARING_ERROR`)."""


@numba.njit(cache=True, nogil=True, inline="always")
def _sector(azimuth: float, heading: float, n_sectors: int) -> int:
    """The vision sector of a bearing (as ``graph.sector_index``: one wrap for heading 0, else a modulo)."""
    relative = azimuth - heading
    if heading == 0.0:
        if relative < 0.0:
            relative += TWO_PI
    else:
        relative = relative % TWO_PI
    return min(int(relative * (n_sectors / TWO_PI)), n_sectors - 1)


@numba.njit(cache=True, nogil=True)
def _approximate_bearing(dx: float, dy: float) -> float:
    """atan2(dy, dx) within :data:`BEARING_ERROR` rad, from atan t ≈ t (π/4 + 0.273 (1 − t)) on [0, 1].

    Written as selects, not branches: the quadrant of a neighbour is a coin flip the CPU cannot predict.
    """
    ax, ay = abs(dx), abs(dy)
    longer = max(ax, ay)
    t = min(ax, ay) / longer if longer > 0.0 else 0.0  # a coincident pair: 0 (the caller takes atan2 there)
    bearing = t * (0.25 * math.pi + 0.273 * (1.0 - t))
    bearing = 0.5 * math.pi - bearing if ay > ax else bearing
    bearing = math.pi - bearing if dx < 0.0 else bearing
    return -bearing if dy < 0.0 else bearing


SIDE_MARGIN = 1e-9
"""Offsets within this fraction of their largest coordinate of a sector edge's line take the exact ``atan2``
(:func:`_unturned_sectors_into`; rounding moves the sides by ~1e-15 of it)."""


@numba.njit(cache=True, nogil=True, inline="always")
def _near_a_side(side: float, tolerance: float) -> bool:
    """An offset's cross product ``side`` with a sector edge within ``tolerance`` of 0 (NaN: False)."""
    return abs(side) <= tolerance


@numba.njit(cache=True, nogil=True)
def _unturned_sectors_into(offset: np.ndarray, n_sectors: int, sector: np.ndarray, near: np.ndarray) -> None:
    """Sectors of robots with heading 0 from the side of each sector edge an offset lies on, no bearing.

    The sector is the number of sector edges (at 2πq/m, q = 1 … m − 1) an offset's bearing has passed. An
    offset in the upper half-plane (dy > 0) has passed an upper edge (2πq/m < π) when the cross product of the
    edge's direction with it is ≥ 0, and no lower edge; one in the lower half has passed every upper edge, and
    a lower edge on the same sign test. The count is exact wherever no side is within :data:`SIDE_MARGIN` (the
    rounding of ``atan2`` cannot cross an edge there either). ``near[e]`` is set for the others (on or next to a
    sector edge, on the x axis, of a coincident pair, tiny or not finite), which need atan2.

    The loop reads the offsets through a flat view (numba's 2-D indexing keeps LLVM from vectorising it), and the
    paper's m = 6 of planar offsets has its own loop, with the five edges' directions as scalars, several times faster
    than the loop over the edges: the same products and comparisons, so the same sectors.
    """
    cos_edge = np.empty(n_sectors)
    sin_edge = np.empty(n_sectors)
    for q in range(n_sectors):
        cos_edge[q] = math.cos(TWO_PI * q / n_sectors)
        sin_edge[q] = math.sin(TWO_PI * q / n_sectors)
    flat, stride, upper_edges = offset.reshape(-1), offset.shape[1], (n_sectors - 1) // 2  # 2q < m: q ≤ (m − 1)/2
    if n_sectors == 6 and stride == 2:  # a planar graph's offsets: the stride a constant, for the vectoriser
        c1, c2, c3, c4, c5 = cos_edge[1], cos_edge[2], cos_edge[3], cos_edge[4], cos_edge[5]
        s1, s2, s3, s4, s5 = sin_edge[1], sin_edge[2], sin_edge[3], sin_edge[4], sin_edge[5]
        for e in range(sector.size):
            dx, dy = flat[2 * e], flat[2 * e + 1]
            scale = max(abs(dx), abs(dy))
            tolerance = SIDE_MARGIN * scale
            side1, side2 = c1 * dy - s1 * dx, c2 * dy - s2 * dx
            side3, side4, side5 = c3 * dy - s3 * dx, c4 * dy - s4 * dx, c5 * dy - s5 * dx
            near[e] = ((not scale > 1e-150) | _near_a_side(dy, tolerance) | _near_a_side(side1, tolerance)
                       | _near_a_side(side2, tolerance) | _near_a_side(side3, tolerance)
                       | _near_a_side(side4, tolerance) | _near_a_side(side5, tolerance))  # also NaN
            upper = np.int64(side1 >= 0.0) + np.int64(side2 >= 0.0)
            lower = 2 + np.int64(side3 >= 0.0) + np.int64(side4 >= 0.0) + np.int64(side5 >= 0.0)
            sector[e] = upper if dy > 0.0 else lower
        return
    for e in range(sector.size):
        dx, dy = flat[stride * e], flat[stride * e + 1]
        scale = max(abs(dx), abs(dy))
        tolerance = SIDE_MARGIN * scale
        close = (not scale > 1e-150) | _near_a_side(dy, tolerance)  # also NaN
        upper = 0
        for q in range(1, upper_edges + 1):
            side = cos_edge[q] * dy - sin_edge[q] * dx
            close |= _near_a_side(side, tolerance)
            upper += side >= 0.0
        lower = upper_edges
        for q in range(upper_edges + 1, n_sectors):
            side = cos_edge[q] * dy - sin_edge[q] * dx
            close |= _near_a_side(side, tolerance)
            lower += side >= 0.0
        near[e] = close
        sector[e] = upper if dy > 0.0 else lower


@numba.njit(cache=True, nogil=True)
def edge_sectors_into(
    i: np.ndarray, offset: np.ndarray, heading: np.ndarray, n_sectors: int, sector: np.ndarray,
) -> None:
    """``sector[e] = _sector(atan2(dy, dx), heading[i[e]], n_sectors)`` for every edge, exactly, mostly without
    the atan2.

    Where every heading is 0 (the env's drones), :func:`_unturned_sectors_into` tells the sectors from the sides of
    the sector edges. Otherwise a first loop, without branches on the data, sectors each edge from the
    approximate bearing and flags the edges within :data:`SECTOR_MARGIN` of a sector edge (the bearing's error
    is far smaller, so elsewhere both bearings fall in the same sector), on an axis, or of a coincident pair.
    Either way a second loop gives the flagged edges the exact ``atan2`` (of a settled swarm, up to 8 % of the
    edges with the bearing, a handful with the sides).

    Args:
        i: ``(e,)`` receiving robot; offset: ``(e, ≥2)`` ``p_j − p_i``; heading: ``(n,)`` sector origins, rad.
        n_sectors: m; sector: ``(e,)`` int64 output.
    """
    near = np.empty(i.size, dtype=np.bool_)  # the edges that take atan2
    unturned = True
    for r in range(heading.size):
        unturned &= heading[r] == 0.0
    if unturned:
        _unturned_sectors_into(offset, n_sectors, sector, near)
    else:
        per_radian = n_sectors / TWO_PI
        margin = SECTOR_MARGIN * per_radian
        flat, stride = offset.reshape(-1), offset.shape[1]
        for e in range(i.size):
            dx, dy, turn = flat[stride * e], flat[stride * e + 1], heading[i[e]]
            relative = _approximate_bearing(dx, dy) - turn
            if turn == 0.0:
                relative += TWO_PI if relative < 0.0 else 0.0
            else:
                relative = relative % TWO_PI
            scaled = relative * per_radian
            below = int(scaled)
            fraction = scaled - below
            near[e] = not ((dx != 0.0) & (dy != 0.0) & (fraction > margin) & (fraction < 1.0 - margin))  # NaN: near
            sector[e] = min(below, n_sectors - 1)
    for e in range(i.size):
        if near[e]:
            sector[e] = _sector(math.atan2(offset[e, 1], offset[e, 0]), heading[i[e]], n_sectors)


@numba.njit(cache=True, nogil=True)
def line_of_sight_edges(
    i: np.ndarray, j: np.ndarray, offset: np.ndarray, distance: np.ndarray, heading: np.ndarray, n: int,
    n_sectors: int, herding: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The line-of-sight subset of a metric graph (eqs. 10–11) and the roles.

    Each robot's edges (a run of the edge list, which is sorted by receiving robot) are scanned while they are in
    cache: the nearest edge of each sector is kept (an exact tie keeps the first edge), and the kept edges are
    written out at once, in edge order, so the subset comes out as a mask of the edge list would give it.

    Args:
        i, j, offset, distance: ``(e,)`` receiving and neighbour robot, ``(e, ≥2)`` ``p_j − p_i`` and ``(e,)``
            length (m) of each edge, sorted by ``i``.
        heading: ``(n,)`` sector origin θ_i of each robot, rad.
        n: robots; n_sectors: sectors m.
        herding: ``(n,)`` bool, set True where a robot has fewer than m occupied sectors (ς_i).

    Returns:
        ``(i, j, offset, distance, sector)`` of the line-of-sight edges (``sector``: each edge's vision sector, as
        ``graph.sector_index`` of its bearing).
    """
    edges = i.size
    sector = np.empty(edges, dtype=np.int64)
    edge_sectors_into(i, offset, heading, n_sectors, sector)  # first: arithmetic without the branches below
    d = offset.shape[1]
    room = min(edges, n * n_sectors)
    los_i, los_j, los_sector = np.empty(room, dtype=np.int64), np.empty(room, dtype=np.int64), np.empty(
        room, dtype=np.int64)
    los_offset, los_distance = np.empty((room, d)), np.empty(room)
    best = np.empty(n_sectors, dtype=np.int64)
    for r in range(n):
        herding[r] = True  # a robot without neighbours has no occupied sector
    count = 0
    e = 0
    while e < edges:
        r = i[e]
        for q in range(n_sectors):
            best[q] = -1
        while e < edges and i[e] == r:
            k = sector[e]
            if best[k] < 0 or distance[e] < distance[best[k]]:
                best[k] = e
            e += 1
        occupied = 0
        for q in range(n_sectors):  # the kept edges in edge order (insertion sort of at most m)
            kept = best[q]
            if kept < 0:
                continue
            occupied += 1
            t = count
            while t > count - occupied + 1 and los_i[t - 1] > kept:  # los_i holds edge indices until filled
                los_i[t] = los_i[t - 1]
                t -= 1
            los_i[t] = kept
            count += 1
        for t in range(count - occupied, count):
            kept = los_i[t]
            los_i[t], los_j[t], los_distance[t], los_sector[t] = i[kept], j[kept], distance[kept], sector[kept]
            for c in range(d):
                los_offset[t, c] = offset[kept, c]
        herding[r] = occupied < n_sectors
    return los_i[:count], los_j[:count], los_offset[:count], los_distance[:count], los_sector[:count]


@numba.njit(cache=True, nogil=True)
def fill_observations(
    velocities: np.ndarray, altitude_error: np.ndarray, p_hat: np.ndarray, v_hat: np.ndarray, a_hat: np.ndarray,
    positions: np.ndarray, herding: np.ndarray, alive: np.ndarray, los_i: np.ndarray, los_j: np.ndarray,
    los_offset: np.ndarray, los_sector: np.ndarray, relative: np.ndarray,
    sector_columns: np.ndarray, herding_column: int, limit: float, obs: np.ndarray,
) -> None:
    """Every drone's observation (``ObservationLayout``) into ``obs``, clipped to ±``limit``.

    Args:
        velocities: ``(n, 3)``; altitude_error: ``(n,)``; p_hat, v_hat, a_hat, positions: ``(n, 2)``
            (swarm units).
        herding, alive: ``(n,)`` bool; rows of dead drones are zero.
        los_i, los_j, los_offset, los_sector: the line-of-sight edges (``(e,)``, ``(e,)``, ``(e, ≥2)``) and the
            ``(e,)`` int64 vision sector of each.
        relative: ``(e, 2)`` measured v_j − v_i of the edges, or ``(0, 2)``: from ``velocities``.
        sector_columns: ``(m, 5)`` columns of each sector's fields;
        herding_column: column of ς.
        limit: clip bound (``OBS_LIMIT``).
        obs: ``(n, obs_dim)`` float32, overwritten (columns 0–9 are the layout's fixed own-state fields:
            velocity, altitude error, centre offset, centre velocity, centre acceleration).
    """
    n = obs.shape[0]
    obs[:] = 0.0
    for r in range(n):
        if not alive[r]:
            continue
        for c in range(3):
            obs[r, c] = velocities[r, c]
        obs[r, 3] = altitude_error[r]
        for c in range(2):
            obs[r, 4 + c] = p_hat[r, c] - positions[r, c]
            obs[r, 6 + c] = v_hat[r, c] - velocities[r, c]
            obs[r, 8 + c] = a_hat[r, c]
        obs[r, herding_column] = 1.0 if herding[r] else 0.0
    measured = relative.shape[0] > 0
    for e in range(los_i.size):
        r = los_i[e]
        if not alive[r]:
            continue
        k = los_sector[e]
        obs[r, sector_columns[k, 0]] = los_offset[e, 0]
        obs[r, sector_columns[k, 1]] = los_offset[e, 1]
        for c in range(2):
            dv = relative[e, c] if measured else velocities[los_j[e], c] - velocities[r, c]
            obs[r, sector_columns[k, 2 + c]] = dv
        obs[r, sector_columns[k, 4]] = 1.0
    for r in range(n):
        for c in range(obs.shape[1]):
            if obs[r, c] > limit:
                obs[r, c] = limit
            elif obs[r, c] < -limit:
                obs[r, c] = -limit


@numba.njit(cache=True, nogil=True)
def _edges_among(keep: np.ndarray, i: np.ndarray, j: np.ndarray, offset: np.ndarray, distance: np.ndarray):
    """The edges ``(i, j, offset, distance)`` whose both ends are ``keep`` (order kept; new arrays)."""
    count = 0
    for e in range(i.size):
        if keep[i[e]] and keep[j[e]]:
            count += 1
    index = np.empty(count, dtype=np.int64)
    k = 0
    for e in range(i.size):
        if keep[i[e]] and keep[j[e]]:
            index[k] = e
            k += 1
    return i[index], j[index], offset[index], distance[index]


@numba.njit(cache=True, nogil=True)
def swarm_control_step(
    positions: np.ndarray, velocities: np.ndarray, altitude_error: np.ndarray, alive: np.ndarray,
    crashed: np.ndarray, failing: np.ndarray, radius: float, terminate: bool, collision_distance: float,
    collision_squared: float, arena_squared: float, ceiling: float, c1: float, alpha1: float,
    informed: np.ndarray, tracking: bool, p_t: np.ndarray, v_t: np.ndarray, a_t: np.ndarray, h: float,
    substeps: int, p_hat: np.ndarray, v_hat: np.ndarray, a_hat: np.ndarray, n_sectors: int,
    sector_columns: np.ndarray, herding_column: int, limit: float, obs: np.ndarray, herding: np.ndarray,
    causes: np.ndarray, centre: np.ndarray,
):
    """One control step of ``B`` worlds of ``n`` drones after the physics, world-major nodes ``w * n + k``.

    Args:
        positions: ``(B, n, 3)`` float64 positions, swarm units (the graph is planar: x, y).
        velocities: ``(B n, 3)``; altitude_error: ``(B n,)`` z − z_ref.
        alive: ``(B n,)`` bool, drones alive at the start of the step (the ones that acted).
        crashed: ``(B n,)`` bool backend crash flags; failing: ``(B n,)`` bool failures due now, or ``(0,)``.
        radius: r_s (strict, eq. 2).
        terminate, collision_distance, collision_squared, arena_squared, ceiling: the termination rules
            (:func:`~herdsim.controllers.graph_kernels.termination_flags`).
        c1, alpha1: negotiation gains; informed: ``(B n,)`` bool; tracking: eqs. 8a/8b instead of eq. 3.
        p_t, v_t, a_t: ``(substeps, B n or 1, 2)`` the reference at each sub-step (tracking), else ``(0, 1, 2)``.
        h, substeps: negotiation sub-step (s) and count.
        p_hat, v_hat, a_hat: ``(B n, 2)`` estimates at the step's start (not modified).
        n_sectors, sector_columns, herding_column, limit: the observation layout (``ObservationLayout``) and
            its clip bound.
        obs: ``(B n, obs_dim)`` float32, overwritten with the observations.
        herding: ``(B n,)`` bool, overwritten with the roles ς of the survivors.
        causes: ``(4, B n)`` bool, overwritten with the terminations (crash, collision, outside, failure).
        centre: ``(3, B n, 2)`` float64, overwritten with the new estimates (p̂, v̂, â).

    Returns:
        ``(graph, los)``: the survivors' metric graph ``(i, j, offset, distance)`` and its line-of-sight subset
        ``(i, j, offset, distance, sector)``. (The outputs of known size are the caller's arrays: each array a
        kernel returns costs about 1 µs to hand to Python.)
    """
    worlds, n, _ = positions.shape
    nodes = worlds * n
    xy = np.empty((worlds, n, 2))
    altitude = np.empty(nodes)
    for w in range(worlds):
        for k in range(n):
            xy[w, k, 0], xy[w, k, 1], altitude[w * n + k] = positions[w, k, 0], positions[w, k, 1], positions[w, k, 2]
    flat = xy.reshape(nodes, 2)
    i, j, offset, distance = world_edges(xy, alive.reshape(worlds, n), radius)

    crash, collision, outside, failure = causes[0], causes[1], causes[2], causes[3]
    termination_flags(i, j, distance, flat, altitude, crashed, alive, failing, terminate, collision_distance,
                      collision_squared, arena_squared, ceiling, crash, collision, outside, failure)
    survivors = np.empty(nodes, dtype=np.bool_)
    ended = False
    for r in range(nodes):
        survivors[r] = alive[r] and not (crash[r] or collision[r] or outside[r] or failure[r])
        ended |= survivors[r] != alive[r]
    if ended:  # the others negotiate on among themselves
        i, j, offset, distance = _edges_among(survivors, i, j, offset, distance)

    ptr = np.zeros(nodes + 1, dtype=np.int64)
    for e in range(i.size):
        ptr[i[e] + 1] += 1
    degree = ptr[1:].copy()
    for r in range(nodes):
        ptr[r + 1] += ptr[r]
    c2, hear, diag_p, diag_v = np.empty(nodes), np.empty(nodes), np.empty(nodes), np.empty(nodes)
    negotiation_coefficients(degree, informed, tracking, c1, alpha1, c2, hear, diag_p, diag_v)
    forcing = np.empty((substeps if tracking else 0, nodes, 2))
    if tracking:
        reference_forcing_into(c2, informed, c1, p_t, v_t, a_t, forcing)
    p_new, v_new, a_new = centre[0], centre[1], centre[2]
    for r in range(nodes):  # explicit loops: a slice assignment adds seconds of compilation
        for c in range(2):
            p_new[r, c], v_new[r, c], a_new[r, c] = p_hat[r, c], v_hat[r, c], a_hat[r, c]
    negotiation_substeps(ptr, j, c1, c2, hear, diag_p, diag_v, forcing, h, substeps, p_new, v_new, a_new,
                         np.empty_like(a_new))

    los_i, los_j, los_offset, los_distance, los_sector = line_of_sight_edges(i, j, offset, distance, np.zeros(nodes),
                                                                              nodes, n_sectors, herding)
    for r in range(nodes):
        herding[r] = herding[r] and survivors[r]
    fill_observations(velocities, altitude_error, p_new, v_new, a_new, flat, herding, survivors, los_i, los_j,
                      los_offset, los_sector, np.zeros((0, 2)), sector_columns, herding_column, limit, obs)
    return (i, j, offset, distance), (los_i, los_j, los_offset, los_distance, los_sector)


GRAPH_KERNELS = (dense_world_edges, cell_world_edges, world_edges, negotiation_substeps, negotiation_coefficients,
                 reference_forcing_into, termination_flags, shepherding_on_observations, shepherding_on_edges,
                 pair_terms_into, olfati_on_edges, line_of_sight_edges, fill_observations, reward_terms_into,
                 sample_references_into, live_centroids_into, swarm_control_step, nearest_distances_into,
                 metric_components, largest_void_ratio, spread_of, radius_about_centroid, polarisation, max_deviation,
                 climb_references_into, close_pairs, sequential_fill_batch)
"""The kernels every control step (and every reset's start layout) calls (compiled or loaded by :func:`warm_up`)."""


def warm_up(say: Callable[[str], None] | None = None) -> float:
    """Compile (or load from numba's cache) every swarm-step kernel with one-robot calls; return seconds.

    ``say`` gets one line before a compilation from scratch (a cold cache: about 10 s on 2 cores), none when
    the machine code is loaded from the cache.
    """
    start = time.perf_counter()
    if say is not None and not all(kernel.signatures or cached_on_disk(kernel) for kernel in GRAPH_KERNELS):
        say("compiling the swarm kernels: graph, terminations, negotiation, observations, law (numba, first run "
            "only; cached afterwards) ...")
    for edges in (dense_world_edges, cell_world_edges, world_edges):
        edges(np.zeros((1, 1, 2)), np.ones((1, 1), dtype=np.bool_), 1.0)
    one = np.zeros(1, dtype=np.int64)
    rows, x = np.zeros(1), np.zeros((1, 2))
    negotiation_substeps(np.zeros(2, dtype=np.int64), one[:0], 1.0, rows, rows, rows, rows, np.zeros((0, 1, 2)), 0.1,
                         1, x, x.copy(), x.copy(), x.copy())
    shepherding_on_observations(np.zeros((1, 11)), np.zeros((1, 5), dtype=np.int64), 0, rows,
                                np.array([1.0, 1.0, 1.0, 1.0, 0.1, 0.5, 2.0, 0.0]), False, False, 0.0,
                                np.zeros((1, 2), dtype=np.float32))
    law = np.array([1.0, 1.0, 1.0, 1.0, 0.1, 0.5, 2.0, 0.0])
    shepherding_on_edges(one, one, x, rows, np.zeros((0, 2)), x, x, rows, x, x, x, law, False, False, 0.0, True,
                         x.copy())
    pair_terms_into(rows, law, False, False, rows.copy(), rows.copy())
    olfati_on_edges(one, one, x, x, 0.1, 18.0, 14.0, 0.2, 5.0, 5.0, x.copy())
    line_of_sight_edges(one, one, x, rows, rows, 1, 3, np.zeros(1, dtype=np.bool_))
    flags = np.ones(1, dtype=np.bool_)
    # the core's positions and velocities: strided views (two drones: numpy calls a view of one drone contiguous,
    # and numba would compile the strided signature at the first env step)
    planar, pair = np.zeros((1, 2, 3))[..., :2], np.ones((1, 2), dtype=np.bool_)
    reward_terms_into(planar, planar, np.zeros((1, 2, 2)), np.zeros((1, 2)), pair, pair, pair, x, x, one[:0], rows[:0],
                      one[:0], one[:0], np.ones(10), 1.0, 1.0, 1.0, 1.0, 1.0, np.zeros((10, 1, 2)))
    sample_references_into(np.zeros((1, REFERENCE_ROW)), np.zeros((1, 1)), *(np.zeros((1, 1, 0)),) * 3)
    live_centroids_into(planar, pair, x, x.copy())
    fill_observations(np.zeros((1, 3)), rows, x, x, x, x, flags, flags, one, one, x, one, np.zeros((0, 2)),
                      np.arange(15, dtype=np.int64).reshape(3, 5) + 10, 25, 1e6, np.zeros((1, 26), dtype=np.float32))
    negotiation_coefficients(one, flags, True, 1.0, 1.0, rows.copy(), rows.copy(), rows.copy(), rows.copy())
    reference_forcing_into(rows, flags, 1.0, np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), np.zeros((1, 1, 2)),
                           np.zeros((1, 1, 2)))
    termination_flags(one[:0], one[:0], rows[:0], x, rows, flags, flags, flags[:0], True, 0.5, 0.25, 1.0, 1.0,
                      flags.copy(), flags.copy(), flags.copy(), flags.copy())
    for d in (2, 3):  # the metrics (herdsim.envs.benchmark.metrics), on C-contiguous float64 rows
        p = np.zeros((2, d))
        nearest_distances_into(p, np.empty(2))
        metric_components(p, 1.0)
        radius_about_centroid(p)
        polarisation(p, 1e-3)
        max_deviation(p, p[:1])
        sequential_fill_batch(np.zeros((2, d)), np.full(2, -1), np.full(2, -1), np.full(2, -1), 0, 1, 1, rows, rows,
                              np.zeros((1, d)), 0.5, True)
    spread_of(rows)
    close_pairs(one[:0], one[:0], rows[:0], np.zeros((1, 3)), flags, 1.0)
    climb_references_into(rows, np.zeros((1, 1, 3))[..., 2], x[:, :1], 1.0, 1.0, x[:, :1].copy())
    largest_void_ratio(np.eye(3)[:, :2].copy(), np.zeros((1, 3), dtype=np.int32), np.zeros((1, 2), dtype=np.int32),
                       1.0, 0.5)
    none, reference = flags[:0], np.zeros((0, 1, 2))
    swarm_control_step(np.zeros((1, 1, 3)), np.zeros((1, 3)), rows, flags, ~flags, none, 1.0, True, 0.5, 0.25, 1.0,
                       1.0, 1.0, 1.0, ~flags, False, reference, reference, reference, 0.1, 1, x, x.copy(), x.copy(), 3,
                       np.arange(15, dtype=np.int64).reshape(3, 5) + 10, 25, 1e6, np.zeros((1, 26), dtype=np.float32),
                       np.zeros(1, dtype=bool), np.zeros((4, 1), dtype=bool), np.zeros((3, 1, 2)))
    return time.perf_counter() - start
