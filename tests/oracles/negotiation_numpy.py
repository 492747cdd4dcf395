"""The numpy negotiation that the compiled sub-steps replaced (test oracle only).

One matrix K per control step (dense per world up to 200 robots, else CSR) and one product per sub-step:
``â = K @ [p̂; v̂; â_prev] + forcing``; :func:`negotiate` is the old ``Negotiator.step``.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix

from herdsim.controllers.base import sample_reference
from herdsim.controllers.graph import NeighbourGraph
from herdsim.controllers.negotiation import NegotiationParams, VirtualCentre


def velocity_gain(degree: np.ndarray, params: NegotiationParams) -> np.ndarray:
    """``(n,)`` c2_i = α1 + c1 / (α1 γ_i); α1 where γ_i = 0 (the numpy form of ``graph_kernels.velocity_gains``)."""
    safe = np.maximum(degree, 1)
    return np.where(degree > 0, params.alpha1 + params.c1 / (params.alpha1 * safe), params.alpha1)


def reference_forcing(
    c2: np.ndarray, informed: np.ndarray, params: NegotiationParams, reference: tuple[np.ndarray, ...]
) -> np.ndarray:
    """``(..., n, d)`` eq. 8a's reference part c1 p_t + c2_i v_t + a_t on informed robots (0 elsewhere); the numpy
    form of ``graph_kernels.reference_forcing_into``. ``reference``: ``(d,)`` arrays or ``(..., 1, d)``."""
    p_t, v_t, a_t = reference
    mask = informed[:, None].astype(float)
    return mask * (params.c1 * p_t + a_t) + (mask * c2[:, None]) * v_t


def adjacency_matrix(graph: NeighbourGraph) -> csr_matrix:
    """Sparse ``(n, n)`` 0/1 adjacency a_ij of a graph whose edges are sorted by ``i``."""
    indptr = np.zeros(graph.n + 1, dtype=np.int64)
    np.cumsum(graph.degree, out=indptr[1:])
    return csr_matrix((np.ones(graph.i.size), graph.j, indptr), shape=(graph.n, graph.n))


DENSE_OPERATOR_MAX = 200
"""Swarms up to this size get the operator as a dense array: building it is a few array writes and a
dense product beats a sparse one there. Larger swarms get CSR (O(e) memory and work)."""


def negotiation_operator(
    graph: NeighbourGraph, params: NegotiationParams, informed: np.ndarray | None = None, tracking: bool = False,
    dense: bool | None = None, world_size: int | None = None,
) -> csr_matrix | np.ndarray:
    """The protocol as one matrix: ``â = K @ [p̂; v̂; â_prev] + forcing`` (eqs. 3, 8a, 8b).

    The same equations as :func:`negotiation_acceleration`, assembled once per control step so that each
    sub-step costs one matrix product. Rows of robot i hold, in the stacked ``(3n, d)`` layout: −c1 γ_i on
    p̂_i and +c1 on each p̂_j; −c2_i γ_i (− 1 free, − c2_i informed) on v̂_i and +c2_i on each v̂_j; in
    tracking mode 1/γ_i on each â_j of an uninformed robot (eq. 8b); an informed robot also gets −c1 on
    p̂_i (eq. 8a), its reference terms going into :func:`reference_forcing`.

    Args:
        dense: return a dense array (True), CSR (False), or choose by size (None: dense up to
            :data:`DENSE_OPERATOR_MAX` robots per world).
        world_size: robots per world of a block-diagonal graph of several worlds (None: one world); the
            dense form is then one ``(size, 3 size)`` operator per world, ``(n_worlds, size, 3 size)``,
            acting on each world's own ``[p̂; v̂; â]``.

    Returns:
        ``(n, 3n)`` matrix K (a numpy array or a CSR matrix with the same entries), or the per-world
        ``(n_worlds, size, 3 size)`` array.
    """
    n = graph.n
    degree = graph.degree
    gamma = degree.astype(float)
    c2 = velocity_gain(degree, params)
    informed = np.zeros(n, bool) if informed is None or not tracking else np.asarray(informed, bool)
    hears = tracking & ~informed & (degree > 0)  # rows carrying the (8b) neighbour-acceleration term
    diag_p = -params.c1 * (gamma + informed)
    diag_v = -c2 * (gamma + informed) - (0.0 if tracking else 1.0)
    size = n if world_size is None else world_size
    if size <= DENSE_OPERATOR_MAX if dense is None else dense:
        operator = _dense_operator(graph, params.c1, c2, np.where(hears, 1.0 / np.maximum(gamma, 1.0), 0.0),
                                   diag_p, diag_v, tracking, size)
        return operator[0] if world_size is None else operator
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(degree, out=ptr[1:])
    local = np.arange(graph.i.size) - ptr[graph.i]  # index of each edge within its row
    per_row = 2 + 2 * degree + np.where(hears, degree, 0)
    start = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(per_row, out=start[1:])
    data = np.empty(start[-1])
    indices = np.empty(start[-1], dtype=np.int64)
    rows = np.arange(n)
    data[start[:-1]] = diag_p
    indices[start[:-1]] = rows
    pos = start[graph.i] + 1 + local
    data[pos], indices[pos] = params.c1, graph.j
    diag_v_at = start[:-1] + 1 + degree
    data[diag_v_at] = diag_v
    indices[diag_v_at] = n + rows
    pos = diag_v_at[graph.i] + 1 + local
    data[pos], indices[pos] = c2[graph.i], n + graph.j
    if tracking:
        edge_hears = hears[graph.i]
        pos = (diag_v_at[graph.i] + 1 + degree[graph.i] + local)[edge_hears]
        data[pos] = 1.0 / gamma[graph.i][edge_hears]
        indices[pos] = 2 * n + graph.j[edge_hears]
    return csr_matrix((data, indices, start), shape=(n, 3 * n))


def _dense_operator(
    graph: NeighbourGraph, c1: float, c2: np.ndarray, hear_weight: np.ndarray, diag_p: np.ndarray,
    diag_v: np.ndarray, tracking: bool, size: int,
) -> np.ndarray:
    """:func:`negotiation_operator` as ``(n_worlds, size, 3 size)`` arrays, one per world of ``size`` robots
    (edges never join two worlds): the adjacency scaled per block and row."""
    n = graph.n
    operator = np.zeros((n // size, size, 3 * size))
    rows = operator.reshape(n, 3 * size)  # row r: robot r of the batch, columns local to its world
    flat, blocks = operator.reshape(-1), operator.reshape(n, 3, size)
    flat[graph.i * (3 * size) + graph.j % size] = c1
    np.multiply(blocks[:, 0, :], (c2 / c1)[:, None], out=blocks[:, 1, :])
    if tracking:
        np.multiply(blocks[:, 0, :], (hear_weight / c1)[:, None], out=blocks[:, 2, :])
    local = np.arange(n) % size
    rows[np.arange(n), local] = diag_p
    rows[np.arange(n), size + local] = diag_v
    return operator


def _product_into(operator: csr_matrix | np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = operator @ x`` (``out`` may be a view of ``x``: numpy buffers the overlap)."""
    if isinstance(operator, np.ndarray):
        np.matmul(operator, x, out=out)
    else:  # one CSR over every robot of every world, x and out in the one-world layout
        out[:] = (operator @ x.reshape(-1, x.shape[-1])).reshape(out.shape)


def negotiate(
    centre: VirtualCentre, graph: NeighbourGraph, params: NegotiationParams, t, dt: float,
    informed: np.ndarray | None = None, reference=None, world_size: int | None = None,
) -> VirtualCentre:
    """The estimates after one control step of ``dt`` from ``centre`` (the old ``Negotiator.step``)."""
    tracking = reference is not None
    operator = negotiation_operator(graph, params, informed, tracking, world_size=world_size)
    c2 = velocity_gain(graph.degree, params)
    h = dt / params.substeps
    n = graph.n
    if tracking:
        offsets = h * np.arange(params.substeps)
        times = offsets + t if np.ndim(t) == 0 else offsets[:, None] + np.asarray(t)[None, :]
        samples = sample_reference(reference, times)
        forcing = reference_forcing(c2, informed, params, tuple(x if x.ndim == 3 else x[:, None, :] for x in samples))
    worlds = operator.shape[0] if isinstance(operator, np.ndarray) and operator.ndim == 3 else 1
    size = n // worlds
    d = centre.p_hat.shape[1]
    stacked = np.empty((worlds, 3, size, d))
    for row, x in enumerate((centre.p_hat, centre.v_hat, centre.a_hat)):
        stacked[:, row] = x.reshape(worlds, size, d)
    p_hat, v_hat, a_hat = stacked[:, 0], stacked[:, 1], stacked[:, 2]
    flat = stacked.reshape(worlds, 3 * size, d)
    forcing_w = forcing.reshape(params.substeps, worlds, size, d) if tracking else None
    for k in range(params.substeps):
        _product_into(operator, flat, a_hat)
        if tracking:
            a_hat += forcing_w[k]
        v_hat += h * a_hat
        p_hat += h * v_hat
    return VirtualCentre(p_hat.reshape(n, d), v_hat.reshape(n, d), a_hat.reshape(n, d))
