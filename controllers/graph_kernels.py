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
:func:`shepherding_on_observations` is the shepherding law read from the drones' observations and
:func:`reward_terms_into` the reward terms (numpy versions: ``tests/oracles/policy_numpy.py``,
``graph_numpy.py``, ``reward_numpy.py``).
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
        gains: ``(8,)`` float64 κ1, κ2, κ3, κ4, ε, r_b, r_s, unused.
        repulsion_squared: eq. 13 as printed (κ2 ρ²) instead of κ2 ρ.
        alignment_as_printed: eq. 16 as printed (1 − cos) instead of 1 + cos.
        limit: saturation ‖u‖ ≤ limit, m/s² (≤ 0: none).
        out: ``(n, 2)`` accelerations, m/s², written.
    """
    k1, k2, k3, k4, eps, r_b, r_s = gains[0], gains[1], gains[2], gains[3], gains[4], gains[5], gains[6]
    width = r_s - r_b
    rho_scale = 3.0 / (math.sqrt(2.0 * math.pi) * width)
    touch = 2.0 * r_b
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
            z = (r - r_b) / width
            rho = rho_scale * math.exp(-4.5 * z * z)
            norm_sq = r * r + eps
            repulsion = rho * rho if repulsion_squared else rho
            attract = (k1 * rho / math.sqrt(norm_sq) - k2 * repulsion / norm_sq) / r
            phase = math.pi * min(max((r - touch) / (r_s - touch), 0.0), 1.0)
            if not alignment_as_printed:
                align = 0.5 * (1.0 + math.cos(phase))
            elif r <= touch:
                align = 1.0
            elif r >= r_s:
                align = 0.0
            else:
                align = 0.5 * (1.0 - math.cos(phase))
            fx += attract * px
            fy += attract * py
            ax += align * obs[i, sector_columns[k, 2]]
            ay += align * obs[i, sector_columns[k, 3]]
        ux = fx + ux + ax  # f_inter + f_herd + f_align
        uy = fy + uy + ay
        if limit > 0.0:
            scale = min(1.0, limit / max(math.sqrt(ux * ux + uy * uy), 1e-12))
            ux *= scale
            uy *= scale
        out[i, 0] = ux
        out[i, 1] = uy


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
    los_i: np.ndarray, los_distance: np.ndarray, graph_i: np.ndarray, graph_j: np.ndarray, radius: np.ndarray,
    weights: np.ndarray, scales: np.ndarray, out: np.ndarray,
) -> None:
    """The weighted reward terms of every drone of every world (``herdsim.envs.benchmark.tasks``), into ``out``.

    Args:
        positions, velocities, acceleration: ``(B, n, 2)`` swarm units.
        altitude_error: ``(B, n)``; alive, acted, terminated: ``(B, n)`` bool.
        p_c, v_c: ``(B, 2)`` each world's target centre and velocity.
        los_i, los_distance: line-of-sight edges over the ``B n`` nodes (nearest distances).
        graph_i, graph_j: metric edges over the ``B n`` nodes (connected components).
        radius: ``(B,)`` each world's compact radius R (``tasks.compact_radius`` of its live drones).
        weights: ``(9,)`` term weights in ``REWARD_TERMS`` order.
        scales: ``(5,)`` d_safe, speed scale, altitude tolerance, a_max, r_s.
        out: ``(9, B, n)`` float64, written for drones that acted (0 otherwise): ``−weight · penalty`` for the
            seven penalties and the termination, ``+weight`` for ``alive`` unless the drone terminated.
    """
    worlds, n = alive.shape
    safe, speed, tolerance, a_max, r_s = scales[0], scales[1], scales[2], scales[3], scales[4]
    nodes = worlds * n
    nearest = np.full(nodes, r_s)
    for e in range(los_i.size):
        if los_distance[e] < nearest[los_i[e]]:
            nearest[los_i[e]] = los_distance[e]
    parent = np.arange(nodes)
    for e in range(graph_i.size):
        ra, rb = _root(parent, graph_i[e]), _root(parent, graph_j[e])
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    size = np.zeros(nodes, dtype=np.int64)
    for a in range(nodes):
        size[_root(parent, a)] += 1
    for w in range(worlds):
        count = 0
        total = 0.0
        for a in range(n):
            if alive[w, a]:
                count += 1
                total += nearest[w * n + a]
        live = max(count, 1)
        mean_nearest = total / live if count > 0 else r_s
        for a in range(n):
            node = w * n + a
            gx, gy = positions[w, a, 0] - p_c[w, 0], positions[w, a, 1] - p_c[w, 1]
            sx, sy = velocities[w, a, 0] - v_c[w, 0], velocities[w, a, 1] - v_c[w, 1]
            ax, ay = acceleration[w, a, 0], acceleration[w, a, 1]
            penalty = (
                math.sqrt(gx * gx + gy * gy) / (2.0 * radius[w]),
                1.0 - nearest[node] / safe,
                abs(nearest[node] - mean_nearest) / safe,
                math.sqrt(sx * sx + sy * sy) / speed,
                (ax * ax + ay * ay) / (a_max * a_max),
                1.0 - size[_root(parent, node)] / live,
                abs(altitude_error[w, a]) / tolerance,
            )
            scale = 1.0 if acted[w, a] else 0.0
            for k in range(7):
                out[k, w, a] = min(max(penalty[k], 0.0), 1.0) * (-weights[k] * scale)
            out[7, w, a] = (1.0 if terminated[w, a] else 0.0) * (-weights[7] * scale)
            out[8, w, a] = (0.0 if terminated[w, a] else 1.0) * (weights[8] * scale)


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


@numba.njit(cache=True, nogil=True)
def _sector_of_offset(dx: float, dy: float, heading: float, n_sectors: int, per_radian: float, margin: float) -> int:
    """``_sector(atan2(dy, dx), heading, n_sectors)`` exactly, mostly without the atan2 (7 ns instead of 24).

    The approximate bearing decides wherever it is more than ``margin`` sectors (:data:`SECTOR_MARGIN` in
    radians) from a sector edge (its error is far smaller, so both bearings fall in the same sector); nearer
    an edge, on an axis, or for a coincident pair the exact bearing does. ``per_radian`` is ``n_sectors / 2π``.
    """
    relative = _approximate_bearing(dx, dy) - heading
    if heading == 0.0:
        relative += TWO_PI if relative < 0.0 else 0.0
    else:
        relative = relative % TWO_PI
    scaled = relative * per_radian
    below = int(scaled)
    fraction = scaled - below
    if (dx != 0.0) & (dy != 0.0) & (fraction > margin) & (fraction < 1.0 - margin):  # False for NaN
        return min(below, n_sectors - 1)
    return _sector(math.atan2(dy, dx), heading, n_sectors)


@numba.njit(cache=True, nogil=True)
def line_of_sight_edges(
    i: np.ndarray, offset: np.ndarray, distance: np.ndarray, heading: np.ndarray, n: int, n_sectors: int,
    chosen: np.ndarray, herding: np.ndarray, sector: np.ndarray,
) -> None:
    """The line-of-sight subset of a metric graph (eqs. 10–11), the roles and every edge's sector, in place.

    Args:
        i, offset, distance: ``(e,)`` receiving robot, ``(e, ≥2)`` ``p_j − p_i`` and ``(e,)`` length (m) of
            each edge.
        heading: ``(n,)`` sector origin θ_i of each robot, rad.
        n: robots; n_sectors: sectors m.
        chosen: ``(e,)`` bool, set True on the nearest edge of each (robot, sector); an exact tie keeps the
            first edge.
        herding: ``(n,)`` bool, set True where a robot has fewer than m occupied sectors (ς_i).
        sector: ``(e,)`` int64, set to each edge's vision sector (as ``graph.sector_index`` of its bearing).
    """
    per_radian = n_sectors / TWO_PI
    margin = SECTOR_MARGIN * per_radian
    for e in range(i.size):  # the sectors first: a loop of arithmetic without the data-dependent branches below
        sector[e] = _sector_of_offset(offset[e, 0], offset[e, 1], heading[i[e]], n_sectors, per_radian, margin)
    best = np.full(n * n_sectors, -1, dtype=np.int64)
    for e in range(i.size):
        k = i[e] * n_sectors + sector[e]
        if best[k] < 0 or distance[e] < distance[best[k]]:
            best[k] = e
        chosen[e] = False
    for r in range(n):
        occupied = 0
        for k in range(n_sectors):
            if best[r * n_sectors + k] >= 0:
                chosen[best[r * n_sectors + k]] = True
                occupied += 1
        herding[r] = occupied < n_sectors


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


GRAPH_KERNELS = (dense_world_edges, negotiation_substeps,
                 shepherding_on_observations, line_of_sight_edges, fill_observations, reward_terms_into)
"""The kernels every control step calls (compiled or loaded by :func:`warm_up`)."""


def warm_up(say: Callable[[str], None] | None = None) -> float:
    """Compile (or load from numba's cache) the swarm-step kernels with one-robot calls; return seconds.

    ``say`` gets one line before a compilation from scratch (a cold cache: about 5 s on 2 cores), none when
    the machine code is loaded from the cache.
    """
    start = time.perf_counter()
    if say is not None and not all(kernel.signatures or cached_on_disk(kernel) for kernel in GRAPH_KERNELS):
        say("compiling the swarm kernels: graph, negotiation, observations, law (numba, first run only; "
            "cached afterwards) ...")
    dense_world_edges(np.zeros((1, 1, 2)), np.ones((1, 1), dtype=np.bool_), 1.0)
    one = np.zeros(1, dtype=np.int64)
    rows, x = np.zeros(1), np.zeros((1, 2))
    negotiation_substeps(np.zeros(2, dtype=np.int64), one[:0], 1.0, rows, rows, rows, rows, np.zeros((0, 1, 2)), 0.1,
                         1, x, x.copy(), x.copy(), x.copy())
    shepherding_on_observations(np.zeros((1, 11)), np.zeros((1, 5), dtype=np.int64), 0, rows,
                                np.array([1.0, 1.0, 1.0, 1.0, 0.1, 0.5, 2.0, 0.0]), False, False, 0.0,
                                np.zeros((1, 2), dtype=np.float32))
    line_of_sight_edges(one, x, rows, rows, 1, 3, np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.bool_), one.copy())
    flags = np.ones(1, dtype=np.bool_)
    reward_terms_into(np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), np.zeros((1, 1)), flags[None],
                      flags[None], flags[None], x, x, one[:0], rows[:0], one[:0], one[:0], np.ones(1), np.ones(9),
                      np.ones(5), np.zeros((9, 1, 1)))
    fill_observations(np.zeros((1, 3)), rows, x, x, x, x, flags, flags, one, one, x, one, np.zeros((0, 2)),
                      np.arange(15, dtype=np.int64).reshape(3, 5) + 10, 25, 1e6, np.zeros((1, 26), dtype=np.float32))
    return time.perf_counter() - start
