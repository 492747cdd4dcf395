"""Swarm metrics as plain functions of positions and velocities (SPEC §5).

Every backend, script and RL env computes its numbers here. Inputs are ``(n, d)`` arrays (d = 2 or 3,
metres and m/s); nothing builds an ``n × n`` matrix. The nearest neighbours, the components, the void's
circles and M1–M3 are compiled kernels (:mod:`herdsim.controllers.graph_kernels`: a grid of cells searched in
rings, a union-find over the grid's adjacent-cell pairs, one pass over the triangles), the triangulation is
scipy's ``Delaunay``; their numpy/scipy versions are the test oracle (``tests/oracles/metrics_numpy.py``).
:func:`snapshot` computes every scalar at once with stable key names; backends record it over time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, QhullError, cKDTree

from herdsim.controllers import graph_kernels

VOID_THRESHOLD = 2.0
""":func:`largest_void` above this means "the swarm has a void": an empty disc wider than the hole a
missing hexagon of 7 robots leaves in a lattice (√3 ≈ 1.73).

Measured here (void = largest empty circle radius / mean nearest-neighbour distance): triangular
lattice 0.577; lattice with 10 % / 20 % position jitter 0.84–0.97 / 1.16–1.55; random discs with a
minimum spacing (sequential adsorption) 1.0–1.2 (up to 2.2 when the minimum spacing is only half the
mean); *uniform* random discs without one 2.2–4.0 (Poisson gaps are real voids); SPEC §8 attachment
clouds 0.75–1.2 (n = 10), 1.1–2.1 (n = 50), 1.2–2.3 (n = 100), 2.4–3.0 (n = 1000); the case-4 ring
5.7–6.2. Point-mass end states on the reconstructed cases (100 s, SPEC defaults): shepherding
0.61–0.67 (cases 1–4), [11]-reconstructed 0–1.0 on cases 1–3 and 2.85 on case 4 (the persistent void).
"""

VOID_HULL_SLACK = 0.5
"""How far a circle of :func:`largest_void` may reach outside the hull, in mean nearest-neighbour spacings."""

SNAPSHOT_KEYS = (
    "m1",
    "m1_std",
    "m1_cv",
    "m2",
    "m3",
    "components",
    "min_distance",
    "mean_nn",
    "void",
    "herding_fraction",
    "negotiation_pos_error",
    "negotiation_vel_error",
)
"""Keys of :func:`snapshot`, in order (a stable schema for logs and result files)."""


def _positions(p: np.ndarray, name: str = "positions", min_n: int = 2) -> np.ndarray:
    """``p`` as a C-contiguous float ``(n, d)`` array (the kernels' layout) with n ≥ ``min_n``, else ``ValueError``."""
    p = np.ascontiguousarray(p, dtype=float)
    if p.ndim != 2 or p.shape[0] < min_n:
        raise ValueError(f"{name} must be an (n, d) array with n >= {min_n}, got shape {p.shape}")
    return p


def nearest_neighbour_distances(p: np.ndarray) -> np.ndarray:
    """Distance from each robot to its nearest other robot, d_i = min_{k≠i} ‖p_i − p_k‖ (SPEC §5).

    Args:
        p: ``(n, d)`` positions, metres, n ≥ 2.

    Returns:
        ``(n,)`` distances, metres (over all robots, not only those within r_s; NaN for a non-finite position).
    """
    p = _positions(p)
    out = np.empty(p.shape[0])
    graph_kernels.nearest_distances_into(p, out)
    return out


@dataclass(frozen=True)
class Uniformity:
    """Spread of nearest-neighbour distances (SPEC A4).

    Attributes:
        m1: mean absolute deviation (1/n) Σ |d_i − d̄|, metres (the paper's M1, corrected).
        std: standard deviation of d_i, metres.
        cv: coefficient of variation std / d̄ (dimensionless).
        mean: mean nearest-neighbour distance d̄, metres.
    """

    m1: float
    std: float
    cv: float
    mean: float


def uniformity_from_distances(nn: np.ndarray) -> Uniformity:
    """:class:`Uniformity` of given ``(n,)`` nearest-neighbour distances."""
    mean, std, m1 = graph_kernels.spread_of(np.ascontiguousarray(nn, dtype=float))
    return Uniformity(m1, std, std / mean if mean > 0 else math.nan, mean)


def uniformity(p: np.ndarray) -> Uniformity:
    """:class:`Uniformity` of the nearest-neighbour distances of ``(n, d)`` positions."""
    return uniformity_from_distances(nearest_neighbour_distances(p))


def uniformity_m1(p: np.ndarray) -> float:
    """M1 = (1/n) Σ_i |d_i − d̄|, metres (0 for a perfect lattice; SPEC §5, A4)."""
    return uniformity(p).m1


def swarm_radius_m2(p: np.ndarray) -> float:
    """M2 = max_i ‖p_i − c‖ with c the centroid, metres (SPEC §5)."""
    return graph_kernels.radius_about_centroid(_positions(p, min_n=1))


def polarisation_m3(v: np.ndarray, rest_speed: float = 1e-3) -> float:
    """M3 = ‖Σ v_i‖ / Σ ‖v_i‖ ∈ [0, 1] (1 = all robots move the same way; SPEC §5, A13).

    Args:
        v: ``(n, d)`` velocities, m/s.
        rest_speed: mean speed (m/s) below which the swarm counts as at rest.

    Returns:
        The polarisation, or NaN when Σ ‖v_i‖ < rest_speed · n (direction meaningless at rest).
    """
    return graph_kernels.polarisation(_positions(v, "velocities", min_n=1), float(rest_speed))


def n_components(p: np.ndarray, r_s: float) -> int:
    """Number of connected components of the metric graph ‖p_i − p_j‖ < r_s (fragmentation; d-dimensional
    distances)."""
    radius = float(r_s)
    if not radius > 0.0:
        raise ValueError(f"r_s = {r_s!r} is invalid: the sensing range must be a positive distance (m)")
    return int(graph_kernels.metric_components(_positions(p, min_n=1), radius))


def min_pairwise_distance(p: np.ndarray) -> float:
    """Smallest distance between two robots, metres (collisions)."""
    return float(nearest_neighbour_distances(p).min())


def collision_pairs(p: np.ndarray, distance: float) -> np.ndarray:
    """All robot pairs closer than ``distance`` (e.g. 2 r_b = 3 m, SPEC A7).

    Args:
        p: ``(n, d)`` positions, metres.
        distance: collision distance, metres (strict: pairs with ‖p_i − p_j‖ < distance).

    Returns:
        ``(k, 2)`` int64 pairs ``i < j``, sorted lexicographically.
    """
    p = _positions(p, min_n=1)
    pairs = cKDTree(p).query_pairs(distance, output_type="ndarray").astype(np.int64)
    if pairs.size:
        gap = p[pairs[:, 0]] - p[pairs[:, 1]]
        pairs = pairs[np.einsum("kd,kd->k", gap, gap) < distance**2]
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return pairs.reshape(-1, 2)


def herding_fraction(herding_mask: np.ndarray | None) -> float:
    """Fraction of robots in the herding (boundary) role, mean(ς); NaN for ``None`` or empty."""
    if herding_mask is None or np.size(herding_mask) == 0:
        return math.nan
    return np.count_nonzero(herding_mask) / np.size(herding_mask)


def negotiation_errors(
    p_hat: np.ndarray, v_hat: np.ndarray, p_ref: np.ndarray, v_ref: np.ndarray
) -> tuple[float, float]:
    """Worst disagreement of the virtual-centre estimates with a reference (Fig. 3c / 4b).

    Args:
        p_hat: ``(n, d)`` position estimates p̂_i, metres.
        v_hat: ``(n, d)`` velocity estimates v̂_i, m/s.
        p_ref: ``(d,)`` (or ``(n, d)``) reference position, e.g. p_t(t) or the initial mean, metres.
        v_ref: ``(d,)`` (or ``(n, d)``) reference velocity, m/s.

    Returns:
        ``(max_i ‖p̂_i − p_ref‖, max_i ‖v̂_i − v_ref‖)``.
    """
    return _max_deviation(p_hat, p_ref), _max_deviation(v_hat, v_ref)


def _max_deviation(x: np.ndarray, ref: np.ndarray) -> float:
    """``max_i ‖x_i − ref‖`` for ``(n, d)`` x and ``(d,)`` or ``(n, d)`` ``ref``."""
    x, ref = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(ref, dtype=float)
    if ref.ndim == 1:
        ref = ref.reshape(1, -1)
    if ref.shape[1:] != x.shape[1:] or ref.shape[0] not in (1, x.shape[0]):
        raise ValueError(f"a reference of shape {ref.shape} does not fit estimates of shape {x.shape}")
    return graph_kernels.max_deviation(x, ref)


def _triangulate(xy: np.ndarray) -> Delaunay | None:
    """Delaunay triangulation of ``(n, 2)`` points, or ``None`` when degenerate (n < 3, collinear)."""
    if xy.shape[0] < 3:
        return None
    try:
        return Delaunay(xy)
    except (QhullError, ValueError):
        return None


def largest_void(p: np.ndarray, nn: np.ndarray | None = None) -> float:
    """Largest empty circle inside the swarm, relative to the mean nearest-neighbour spacing (2-D).

    Every maximal empty circle through three robots is the circumcircle of a Delaunay triangle. A
    triangle counts when its circumcircle lies inside the convex hull of the swarm, up to a slack of
    :data:`VOID_HULL_SLACK` mean spacings (centre depth below every hull edge ≥ R − slack). Merely
    requiring the *centre* inside the hull is fooled by the concave rim of irregular swarms: flat
    triangles across a shallow bay have huge circumcircles centred just inside the hull (on SPEC §8
    clouds of 100 robots that rule reads up to ≈ 5, this one ≤ ≈ 2.3). Dropping triangles with a
    convex-hull vertex does not fix it (bay vertices are not hull vertices), and an alpha-shape
    boundary would also discard the rim of a real hole. A hole's circle lies well inside the hull and
    is kept; the slack keeps the rim triangles of small compact swarms (without it a 10-robot lattice
    would read 0).

    Returns ``max R / d̄``: 1/√3 ≈ 0.577 for a triangular lattice, 1 for a lattice missing one robot,
    √3 for one missing a hexagon of 7, √7 for 19, ≈ 1–1.6 for random compact swarms with a minimum
    spacing, ≈ 5.9 for the case-4 ring; see :data:`VOID_THRESHOLD`. Fragmented swarms read large too
    (the gaps between fragments are empty circles), so read it together with the component count.

    Args:
        p: ``(n, d)`` positions, metres; only x and y are used.
        nn: optional precomputed ``(n,)`` nearest-neighbour distances of ``p[:, :2]`` (planar).

    Returns:
        The void ratio (dimensionless); 0 when no circle qualifies; NaN for fewer than three points,
        collinear points or coincident robots only.
    """
    p = _positions(p)
    xy = np.ascontiguousarray(p[:, :2])
    nn = nearest_neighbour_distances(xy) if nn is None else nn
    mean_nn = float(np.mean(nn))
    tri = _triangulate(xy)
    if tri is None or not mean_nn > 0:
        return math.nan
    return float(graph_kernels.largest_void_ratio(tri.points, tri.simplices, tri.convex_hull, mean_nn,
                                                  VOID_HULL_SLACK))


def settle_time(
    times: np.ndarray,
    values: np.ndarray,
    tolerance: float,
    relative: bool = True,
    *,
    final: float | None = None,
    min_hold: float = 0.0,
) -> float:
    """First time after which a series stays within ``tolerance`` of its final value.

    Args:
        times: ``(T,)`` increasing sample times, s.
        values: ``(T,)`` samples (NaN samples count as outside the band).
        tolerance: band half-width: a fraction of ``|final|`` when ``relative``, else in the series' units.
        relative: interpret ``tolerance`` relative to ``|final|`` (use ``False`` for series settling to 0).
        final: the settled value (default: the last sample).
        min_hold: the series must have stayed in the band for at least this long at the end of the
            record, s (a record that only *ends* near its last value has not settled).

    Returns:
        ``times[k]`` for the first k with all of ``values[k:]`` inside the band; NaN when there is no such
        stretch, when it is shorter than ``min_hold``, when it is only the last sample (without ``final``:
        settling cannot be told from crossing), or when ``final`` is NaN.
    """
    t = np.asarray(times, dtype=float)
    x = np.asarray(values, dtype=float)
    if t.ndim != 1 or t.shape != x.shape or t.size == 0:
        raise ValueError(f"times and values must be equal-length 1-D arrays, got {t.shape} and {x.shape}")
    target = float(x[-1]) if final is None else float(final)
    if not math.isfinite(target):
        return math.nan
    band = tolerance * abs(target) if relative else tolerance
    outside = np.flatnonzero(~(np.abs(x - target) <= band))  # NaN compares False: outside
    k = outside[-1] + 1 if outside.size else 0
    if k == t.size or (final is None and k == t.size - 1 and t.size > 1) or t[-1] - t[k] < min_hold:
        return math.nan
    return float(t[k])


def snapshot(
    positions: np.ndarray,
    velocities: np.ndarray,
    r_s: float,
    herding: np.ndarray | None = None,
    p_hat: np.ndarray | None = None,
    v_hat: np.ndarray | None = None,
    p_ref: np.ndarray | None = None,
    v_ref: np.ndarray | None = None,
    *,
    void: bool = True,
) -> dict[str, float]:
    """All scalar metrics of one instant, keyed by :data:`SNAPSHOT_KEYS`.

    The nearest neighbours and the components come from compiled kernels (:func:`nearest_neighbour_distances`,
    :func:`n_components`), the void from one Delaunay triangulation of x and y (:func:`largest_void`).

    Args:
        positions: ``(n, d)`` positions, metres.
        velocities: ``(n, d)`` velocities, m/s.
        r_s: sensing range for the component count, metres.
        herding: optional ``(n,)`` bool role flags ς.
        p_hat, v_hat: optional ``(n, d)`` virtual-centre estimates.
        p_ref, v_ref: ``(d,)`` reference for the negotiation errors (each error needs both of its inputs).
        void: compute the void measure (``False`` gives NaN and saves the triangulation).

    Returns:
        ``{"m1", "m1_std", "m1_cv", "m2", "m3", "components", "min_distance", "mean_nn", "void",
        "herding_fraction", "negotiation_pos_error", "negotiation_vel_error"}`` as floats, NaN where an
        input is missing.
    """
    p = _positions(positions)
    nn = nearest_neighbour_distances(p)
    components = n_components(p, r_s)
    u = uniformity_from_distances(nn)
    return {
        "m1": u.m1,
        "m1_std": u.std,
        "m1_cv": u.cv,
        "m2": swarm_radius_m2(p),
        "m3": polarisation_m3(velocities),
        "components": float(components),
        "min_distance": float(nn.min()),
        "mean_nn": u.mean,
        "void": largest_void(p, nn if p.shape[1] == 2 else None) if void else math.nan,
        "herding_fraction": herding_fraction(herding),
        "negotiation_pos_error": math.nan if p_hat is None or p_ref is None else _max_deviation(p_hat, p_ref),
        "negotiation_vel_error": math.nan if v_hat is None or v_ref is None else _max_deviation(v_hat, v_ref),
    }
