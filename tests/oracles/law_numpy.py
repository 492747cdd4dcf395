"""The numpy swarm laws that the compiled kernels replaced (test oracles only): the shepherding law of eqs.
12–16 over an edge list, the law of [11] and Olfati-Saber's Algorithm 1 (kernels:
:func:`herdsim.controllers.graph_kernels.shepherding_on_edges`, ``pair_terms_into``, ``olfati_on_edges``)."""

from __future__ import annotations

import math

import numpy as np

from herdsim.controllers.graph import NeighbourGraph, relative_velocities
from herdsim.controllers.negotiation import VirtualCentre
from herdsim.controllers.olfati import OlfatiParams
from herdsim.controllers.shepherding import ShepherdingParams, saturate

# --- the shepherding law (SPEC §4) --------------------------------------------------------------------------


def gaussian_rho(z: np.ndarray, r_b: float, r_s: float) -> np.ndarray:
    """ρ(z) of eq. 13: a normal pdf with mean r_b and σ = (r_s − r_b)/3, for distances ``z`` (m)."""
    width = r_s - r_b
    return 3.0 / (np.sqrt(2.0 * np.pi) * width) * np.exp(-4.5 * ((z - r_b) / width) ** 2)


def pair_force(r: np.ndarray, params: ShepherdingParams) -> np.ndarray:
    """Signed magnitude F(r) of the pair force of eq. 13 (m/s²): F > 0 attracts."""
    rho = gaussian_rho(r, params.r_b, params.r_s)
    norm_sq = r * r + params.epsilon
    repulsion = rho * rho if params.repulsion == "as_printed" else rho
    return params.kappa1 * rho / np.sqrt(norm_sq) - params.kappa2 * repulsion / norm_sq


def alignment_weight(r: np.ndarray, params: ShepherdingParams) -> np.ndarray:
    """ã(r) of eq. 16: 1 up to 2 r_b, a raised-cosine fall-off to 0 at r_s, 0 beyond."""
    touch = 2.0 * params.r_b
    phase = np.pi * np.clip((r - touch) / (params.r_s - touch), 0.0, 1.0)
    if params.alignment != "as_printed":
        return 0.5 * (1.0 + np.cos(phase))
    return np.where(r <= touch, 1.0, np.where(r >= params.r_s, 0.0, 0.5 * (1.0 - np.cos(phase))))


def edge_terms(graph: NeighbourGraph, relative: np.ndarray, params: ShepherdingParams) -> np.ndarray:
    """``(e, d)`` F(r)/r (p_j − p_i) + ã(r) (v_j − v_i) of every edge (eqs. 13 and 15)."""
    r = np.maximum(graph.distance, 1e-9)
    return ((pair_force(r, params) / r)[:, None] * graph.offset
            + alignment_weight(graph.distance, params)[:, None] * relative)


def shepherding_acceleration(
    positions: np.ndarray, velocities: np.ndarray, graph: NeighbourGraph, herding: np.ndarray | None,
    centre: VirtualCentre | None, params: ShepherdingParams, relative: np.ndarray | None = None,
) -> np.ndarray:
    """eq. 12 over ``graph`` (without f_herd where ``centre`` is None), saturated: ``(n, d)``."""
    relative = relative_velocities(graph, velocities) if relative is None else relative
    u = graph.sum_over_edges(edge_terms(graph, relative, params))
    if centre is not None:
        pull = params.kappa3 * herding[:, None] * (centre.p_hat - positions)
        u = u + (pull + params.kappa4 * (centre.v_hat - velocities) + centre.a_hat)
    return saturate(u, params.max_acceleration)


def earlier_law_acceleration(graph: NeighbourGraph, velocities: np.ndarray, params: ShepherdingParams) -> np.ndarray:
    """The law of [11] as it was written: f_inter and f_align summed over the edges apart, then added."""
    r = np.maximum(graph.distance, 1e-9)
    f_inter = graph.sum_over_edges((pair_force(r, params) / r)[:, None] * graph.offset)
    f_align = graph.sum_over_edges(alignment_weight(graph.distance, params)[:, None]
                                   * relative_velocities(graph, velocities))
    return saturate(f_inter + f_align, params.max_acceleration)


# --- Olfati-Saber (SPEC §6.1) -------------------------------------------------------------------------------


def sigma_norm(z: np.ndarray, epsilon: float) -> np.ndarray:
    """σ-norm ‖z‖_σ = (sqrt(1 + ε‖z‖²) − 1)/ε of vectors ``z`` (..., d) → (...)."""
    z = np.asarray(z, dtype=float)
    return (np.sqrt(1.0 + epsilon * np.einsum("...d,...d->...", z, z)) - 1.0) / epsilon


def sigma_grad(z: np.ndarray, epsilon: float) -> np.ndarray:
    """σ_ε(z) = ∇‖z‖_σ = z / sqrt(1 + ε‖z‖²) for ``z`` (..., d) → (..., d)."""
    z = np.asarray(z, dtype=float)
    return z / np.sqrt(1.0 + epsilon * np.einsum("...d,...d->...", z, z))[..., None]


def rho_h(s: np.ndarray, h: float) -> np.ndarray:
    """Bump function ρ_h(s): 1 on [0, h), ½[1 + cos(π (s − h)/(1 − h))] on [h, 1], 0 elsewhere."""
    s = np.asarray(s, dtype=float)
    bump = 0.5 * (1.0 + np.cos(np.pi * (s - h) / (1.0 - h)))
    return np.where((s >= 0.0) & (s < h), 1.0, np.where((s >= h) & (s <= 1.0), bump, 0.0))


def sigma1(z: np.ndarray) -> np.ndarray:
    """Scalar σ1(z) = z / sqrt(1 + z²), elementwise."""
    z = np.asarray(z, dtype=float)
    return z / np.sqrt(1.0 + z * z)


def phi(z: np.ndarray, a: float, b: float) -> np.ndarray:
    """Uneven sigmoid φ(z) = ½[(a + b) σ1(z + c) + (a − b)], c = |a − b|/sqrt(4ab); φ(0) = 0."""
    c = abs(a - b) / math.sqrt(4.0 * a * b)
    return 0.5 * ((a + b) * sigma1(np.asarray(z, dtype=float) + c) + (a - b))


def phi_alpha(s: np.ndarray, r_alpha: float, d_alpha: float, h: float, a: float, b: float) -> np.ndarray:
    """Pair action φ_α(s) = ρ_h(s / r_α) φ(s − d_α) of σ-distances ``s``: < 0 repels, > 0 attracts."""
    return rho_h(np.asarray(s, dtype=float) / r_alpha, h) * phi(np.asarray(s, dtype=float) - d_alpha, a, b)


def adjacency(s: np.ndarray, r_alpha: float, h: float) -> np.ndarray:
    """Spatial adjacency a_ij = ρ_h(s / r_α) ∈ [0, 1] of σ-distances ``s``."""
    return rho_h(np.asarray(s, dtype=float) / r_alpha, h)


def alpha_acceleration(graph: NeighbourGraph, velocities: np.ndarray, params: OlfatiParams) -> np.ndarray:
    """Algorithm 1's u^α over ``graph``: gradient term plus velocity consensus, (n, d)."""
    s = sigma_norm(graph.offset, params.epsilon)
    a_ij = adjacency(s, params.r_alpha, params.h)[:, None]
    gradient = (a_ij * phi(s - params.d_alpha, params.a, params.b)[:, None]) * sigma_grad(graph.offset, params.epsilon)
    consensus = a_ij * (velocities[graph.j] - velocities[graph.i])
    return graph.sum_over_edges(gradient + consensus)
