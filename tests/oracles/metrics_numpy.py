"""The numpy/scipy metrics that ``graph_kernels.nearest_distances_into``, ``metric_components`` and
``largest_void_ratio`` replaced (test oracle only): a k-d tree for the nearest neighbours and the metric pairs,
a vectorised union-find for the components, array expressions over the Delaunay triangles for the void."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import Delaunay, QhullError, cKDTree

from herdsim.envs.benchmark.metrics import VOID_HULL_SLACK


def nearest_neighbour_distances(p: np.ndarray) -> np.ndarray:
    """``(n,)`` distance from each robot to its nearest other robot."""
    return cKDTree(p).query(p, k=2)[0][:, 1]


def count_components(n: int, i: np.ndarray, j: np.ndarray) -> int:
    """Connected components of the undirected graph on n nodes with edges ``(i[e], j[e])``."""
    label = np.arange(n)
    while True:
        li, lj = label[i], label[j]
        cross = li != lj
        if not cross.any():
            return int(np.count_nonzero(label == np.arange(n)))
        np.minimum.at(label, np.maximum(li, lj)[cross], np.minimum(li, lj)[cross])
        while True:
            jumped = label[label]
            if np.array_equal(jumped, label):
                break
            label = jumped


def n_components(p: np.ndarray, r_s: float) -> int:
    """Components of the graph ‖p_i − p_j‖ < r_s, from the k-d tree's pairs."""
    pairs = cKDTree(p).query_pairs(r_s, output_type="ndarray")
    if pairs.size:
        gap = p[pairs[:, 0]] - p[pairs[:, 1]]
        pairs = pairs[np.einsum("kd,kd->k", gap, gap) < r_s**2]
    return count_components(p.shape[0], pairs[:, 0], pairs[:, 1])


def circumcircles(points: np.ndarray, simplices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Circumcentres ``(t, 2)`` and circumradii ``(t,)`` of triangles ``points[simplices]``."""
    a = points[simplices[:, 0]]
    b = points[simplices[:, 1]] - a
    c = points[simplices[:, 2]] - a
    bb = np.einsum("td,td->t", b, b)
    cc = np.einsum("td,td->t", c, c)
    det = 2.0 * (b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.stack([c[:, 1] * bb - b[:, 1] * cc, b[:, 0] * cc - c[:, 0] * bb], axis=1) / det[:, None]
    return a + u, np.sqrt(np.einsum("td,td->t", u, u))


def largest_void(p: np.ndarray) -> float:
    """``metrics.largest_void`` of ``(n, d)`` positions (x, y used), as array expressions."""
    xy = np.ascontiguousarray(p[:, :2])
    mean_nn = float(np.mean(nearest_neighbour_distances(xy)))
    try:
        tri = Delaunay(xy) if xy.shape[0] >= 3 else None
    except (QhullError, ValueError):
        tri = None
    if tri is None or not mean_nn > 0:
        return math.nan
    centre, radius = circumcircles(tri.points, tri.simplices)
    hull = tri.convex_hull
    start, edge = tri.points[hull[:, 0]], tri.points[hull[:, 1]] - tri.points[hull[:, 0]]
    with np.errstate(divide="ignore", invalid="ignore"):
        normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / np.linalg.norm(edge, axis=1)[:, None]
    normal *= np.sign(np.einsum("hd,hd->h", normal, tri.points.mean(axis=0) - start))[:, None]  # inward
    depth = (centre @ normal.T - np.einsum("hd,hd->h", normal, start)).min(axis=1)  # (t,) to the hull
    with np.errstate(invalid="ignore"):
        inside = (depth >= radius - VOID_HULL_SLACK * mean_nn) & np.isfinite(radius)
    return float(radius[inside].max() / mean_nn) if inside.any() else 0.0


def spread(values: np.ndarray) -> tuple[float, float, float]:
    """``(mean, std, mean absolute deviation)`` of ``(n,)`` values."""
    mean = float(values.mean())
    return mean, float(values.std()), float(np.abs(values - mean).mean())


def swarm_radius_m2(p: np.ndarray) -> float:
    """M2 = max_i ‖p_i − c‖ about the centroid c."""
    offset = p - p.mean(axis=0)
    return float(np.sqrt(np.einsum("nd,nd->n", offset, offset).max()))


def polarisation_m3(v: np.ndarray, rest_speed: float = 1e-3) -> float:
    """M3 = ‖Σ v_i‖ / Σ ‖v_i‖, NaN at rest."""
    total = float(np.sqrt(np.einsum("nd,nd->n", v, v)).sum())
    if total < rest_speed * v.shape[0]:
        return math.nan
    return float(np.linalg.norm(v.sum(axis=0))) / total


def max_deviation(x: np.ndarray, ref: np.ndarray) -> float:
    """``max_i ‖x_i − ref‖`` for broadcastable ``ref``."""
    gap = x - ref
    return float(np.sqrt(np.einsum("...d,...d->...", gap, gap).max()))
