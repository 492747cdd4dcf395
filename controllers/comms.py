"""Imperfect communication for the negotiation protocol: packet loss, delay, jitter, limited bandwidth.

The paper assumes every robot hears every metric neighbour's estimate (p̂_j, v̂_j, â_j) instantly at every
negotiation sub-step. :class:`LossyNegotiator` replaces that with a message model, per directed edge
(i, j) of the metric graph and per sub-step s of length h:

1. every robot broadcasts its current estimate x_j(s) = (p̂_j, v̂_j, â_j) (kept in a ring buffer);
2. the message on edge (i, j) is lost with probability ``loss``, independently of every other;
3. a delivered message is ``lag = round((delay + extra) / h)`` sub-steps old: it carries x_j(s − lag),
   ``extra`` being a fresh random delay per message (:class:`CommsParams` ``jitter``);
4. a receiver decodes at most ``bandwidth`` of the messages delivered to it per sub-step (a uniformly
   random subset);
5. each robot keeps, per neighbour, the newest message it has decoded (out-of-order arrivals older than
   the stored one are ignored) and uses it in place of x_j: Σ_j a_ij (x_i − x̃_ij). Its own x_i is
   current.

An edge that enters the graph is *not yet heard*: it is left out of the sums (and of γ_i, hence of c2_i
and of the 1/γ_i mean of eq. 8b) until its first message is decoded. An edge that leaves the graph is
forgotten. A message counts if its edge exists when it arrives (it may have been sent while the two were
out of range). Before t0 every robot is taken to have broadcast its initial estimate.

With ``loss = 0``, no delay and no bandwidth limit this is exactly :class:`Negotiator` (same operations
in the same order, equal to rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix

from herdsim.controllers.base import Reference, check_choice, check_range, sample_reference
from herdsim.controllers.graph import NeighbourGraph
from herdsim.controllers.negotiation import (
    NegotiationParams,
    Negotiator,
    VirtualCentre,
    negotiation_acceleration,
    velocity_gain,
)

JITTER_CHOICES = ("uniform", "exponential")

EXPONENTIAL_CUTOFF = 5.0
"""Exponential extra delays are clipped at this many means (clips a fraction e^−5 ≈ 0.7 % of messages)."""

NEVER = np.iinfo(np.int64).min // 2
"""Time stamp (sub-steps) of an edge that has not received a message yet."""


@dataclass(frozen=True)
class CommsParams:
    """Message model of the negotiation protocol (see the module docstring)."""

    loss: float = 0.0
    """Probability in [0, 1) that a message on a directed edge is lost (independent per edge and sub-step)."""
    delay: float = 0.0
    """Fixed transmission delay in s (≥ 0), rounded to whole negotiation sub-steps."""
    jitter: float = 0.0
    """Random extra delay in s (≥ 0), drawn per message: see ``jitter_distribution``."""
    jitter_distribution: str = "uniform"
    """'uniform': extra ~ U[0, jitter]; 'exponential': extra ~ Exp(mean jitter), clipped at 5 means."""
    bandwidth: int | None = None
    """At most this many neighbours (≥ 1) decoded per robot and sub-step, a random subset; None: unlimited."""

    def __post_init__(self) -> None:
        owner = "CommsParams"
        check_range(owner, "loss", self.loss, 0.0, 1.0, high_open=True)
        check_range(owner, "delay", self.delay, 0.0)
        check_range(owner, "jitter", self.jitter, 0.0)
        check_choice(owner, "jitter_distribution", self.jitter_distribution, JITTER_CHOICES)
        if self.bandwidth is not None:
            check_range(owner, "bandwidth", self.bandwidth, 1)
            if isinstance(self.bandwidth, bool) or int(self.bandwidth) != self.bandwidth:
                raise ValueError(f"{owner}.bandwidth = {self.bandwidth!r} is invalid: it must be an int ≥ 1")

    @property
    def ideal(self) -> bool:
        """True when the model is the paper's loss-free, instantaneous, unlimited network."""
        return self.loss == 0.0 and self.delay == 0.0 and self.jitter == 0.0 and self.bandwidth is None

    def max_lag(self, h: float) -> int:
        """Largest message age in sub-steps of length ``h`` s (sizes the broadcast ring buffer)."""
        extra = self.jitter * (EXPONENTIAL_CUTOFF if self.jitter_distribution == "exponential" else 1.0)
        return math.ceil((self.delay + extra) / h + 0.5)


@dataclass
class _Links:
    """Communication state: the broadcast ring buffer and, per directed edge, the last decoded message.

    Attributes:
        h: negotiation sub-step length, s (fixed by the first step).
        history: ``(D·n, 3d)`` broadcasts: row ``(s % D)·n + j`` is robot j's broadcast at sub-step s.
        count: index of the next sub-step.
        keys: ``(e,)`` int64 edge keys ``i·n + j`` of the last step's graph, in its edge order.
        stamp: ``(e,)`` int64 send sub-step of each edge's stored message (:data:`NEVER` if none).
        copy: ``(e, 3d)`` the stored messages x̃_ij.
    """

    h: float
    history: np.ndarray
    count: int
    keys: np.ndarray
    stamp: np.ndarray
    copy: np.ndarray


def _draw_lags(
    params: CommsParams, h: float, size: int, cap: int, rng: np.random.Generator
) -> np.ndarray | int:
    """Message ages in sub-steps: ``(size,)`` int64 with jitter, else one int; at most ``cap``."""
    if params.jitter == 0.0:
        return min(round(params.delay / h), cap)
    if params.jitter_distribution == "uniform":
        extra = rng.uniform(0.0, params.jitter, size)
    else:
        extra = np.minimum(rng.exponential(params.jitter, size), EXPONENTIAL_CUTOFF * params.jitter)
    return np.minimum(np.rint((params.delay + extra) / h).astype(np.int64), cap)


def bandwidth_mask(
    receiver: np.ndarray, delivered: np.ndarray, k: int, n: int, rng: np.random.Generator
) -> np.ndarray:
    """Keep a uniformly random subset of at most ``k`` delivered messages per receiver.

    Args:
        receiver: ``(e,)`` int64 receiving robot of each edge, sorted ascending.
        delivered: ``(e,)`` bool, messages that arrived this sub-step.
        k: bandwidth, messages per receiver.
        n: number of robots.
        rng: random generator.

    Returns:
        ``(e,)`` bool, the decoded messages (a subset of ``delivered``).
    """
    # within each receiver's block, delivered edges first in random order (keys in [3i, 3i+1)), then the rest
    order = np.argsort(3.0 * receiver + np.where(delivered, rng.random(receiver.size), 2.0))
    start = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(receiver, minlength=n), out=start[1:])
    rank = np.empty(receiver.size, dtype=np.int64)
    rank[order] = np.arange(receiver.size) - start[receiver[order]]
    return delivered & (rank < k)


class LossyNegotiator(Negotiator):
    """:class:`Negotiator` over an imperfect network (module docstring); same interface and call shape.

    Args:
        params: protocol gains and sub-steps.
        comms: the message model.
        rng: generator for losses, delays and bandwidth subsets (all randomness).

    The sub-step length h = dt / substeps is fixed by the first :meth:`step` after :meth:`reset`.
    """

    def __init__(
        self, params: NegotiationParams | None = None, comms: CommsParams | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        super().__init__(params)
        if rng is None:
            raise ValueError("LossyNegotiator needs an injected numpy.random.Generator (rng=...)")
        self.comms = comms or CommsParams()
        self.rng = rng
        self._links: _Links | None = None

    def reset(
        self, positions: np.ndarray, *, informed: np.ndarray | None = None, reference: Reference | None = None
    ) -> None:
        super().reset(positions, informed=informed, reference=reference)
        self._links = None

    def set_reference(self, reference: Reference | None, informed: np.ndarray | None = None) -> None:
        links = self._links
        super().set_reference(reference, informed)
        self._links = links

    def retain(self, keep: np.ndarray) -> None:
        """Drop robots (failures): keep the rows where ``keep`` (n,) bool is True, and their links."""
        keep = np.asarray(keep, dtype=bool)
        n = keep.size
        super().retain(keep)
        links = self._links
        if links is None:
            return
        new_index = np.cumsum(keep) - 1
        i, j = np.divmod(links.keys, n)
        survive = keep[i] & keep[j]
        m, width = int(keep.sum()), links.history.shape[1]
        history = np.ascontiguousarray(links.history.reshape(-1, n, width)[:, keep].reshape(-1, width))
        keys = new_index[i[survive]] * m + new_index[j[survive]]
        self._links = _Links(links.h, history, links.count, keys, links.stamp[survive], links.copy[survive])

    def _start_links(self, packed: np.ndarray, h: float) -> _Links:
        depth = self.comms.max_lag(h) + 1
        history = np.tile(packed, (depth, 1))
        empty = np.zeros(0, np.int64)
        return _Links(h, history, 0, empty, empty, np.zeros((0, packed.shape[1])))

    def _edge_state(self, graph: NeighbourGraph, links: _Links) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Carry stored messages over to ``graph``'s edges: ``(keys, stamp, copy)`` in graph edge order.

        Edges are matched by their key ``i·n + j`` (the edge list is rebuilt every control step); an edge
        not present at the previous step starts unheard, with a zero copy.
        """
        keys = graph.i * graph.n + graph.j
        if np.array_equal(keys, links.keys):  # same edges in the same order: the usual case
            return keys, links.stamp, links.copy
        stamp = np.full(keys.size, NEVER, dtype=np.int64)
        copy = np.zeros((keys.size, links.history.shape[1]))
        if links.keys.size:
            order = np.argsort(links.keys)
            sorted_keys = links.keys[order]
            pos = np.minimum(np.searchsorted(sorted_keys, keys), sorted_keys.size - 1)
            found = sorted_keys[pos] == keys
            source = order[pos[found]]
            stamp[found] = links.stamp[source]
            copy[found] = links.copy[source]
        return keys, stamp, copy

    def step(self, graph: NeighbourGraph, t: float, dt: float) -> VirtualCentre:
        """Advance the estimates from ``t`` to ``t + dt`` with the graph frozen, over the lossy network."""
        if self.centre is None:
            raise RuntimeError("LossyNegotiator.step called before reset()")
        params, comms, rng = self.params, self.comms, self.rng
        h = dt / params.substeps
        d = self.centre.p_hat.shape[1]
        packed = np.hstack([self.centre.p_hat, self.centre.v_hat, self.centre.a_hat])  # (n, 3d)
        p_hat, v_hat, a_hat = packed[:, :d], packed[:, d:2 * d], packed[:, 2 * d:]
        links = self._links or self._start_links(packed, h)
        if not math.isclose(h, links.h, rel_tol=1e-9):
            raise ValueError(
                f"LossyNegotiator: sub-step changed from {links.h} s to {h} s; keep dt fixed in an episode"
            )
        keys, stamp, copy = self._edge_state(graph, links)
        n, e = graph.n, graph.i.size
        depth = links.history.shape[0] // n
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(graph.degree, out=indptr[1:])
        incidence = csr_matrix((np.ones(e), np.arange(e), indptr), shape=(n, e))  # Σ over each robot's edges
        offsets = h * np.arange(params.substeps)  # t: a scalar, or (n,) robot clocks (the core's worlds)
        times = offsets + t if np.ndim(t) == 0 else offsets[:, None] + np.asarray(t)[None, :]
        samples = (sample_reference(self.reference, times)
                   if self.reference is not None else None)  # (substeps, d) or (substeps, n, d) p_t, v_t, a_t
        for k in range(params.substeps):
            s = links.count + k
            links.history[(s % depth) * n:(s % depth + 1) * n] = packed
            delivered = rng.random(e) >= comms.loss if comms.loss > 0.0 else np.ones(e, dtype=bool)
            if comms.bandwidth is not None:
                delivered = bandwidth_mask(graph.i, delivered, comms.bandwidth, n, rng)
            sent = s - _draw_lags(comms, h, e, depth - 1, rng)
            newer = delivered & (sent > stamp)
            np.copyto(stamp, sent, where=newer)
            received = links.history.take((sent % depth) * n + graph.j, axis=0)
            if newer.all():
                copy[:] = received
            else:  # flat copy with a repeated mask: much faster than a broadcast (e, 1) mask
                np.copyto(copy.reshape(-1), received.reshape(-1), where=np.repeat(newer, copy.shape[1]))
            degree = incidence @ (stamp > NEVER).astype(float)  # γ_i over heard edges
            disagreement = degree[:, None] * packed - incidence @ copy  # unheard copies are 0
            ref = None if samples is None else tuple(x[k] for x in samples)
            c2 = velocity_gain(degree, params)
            a_hat[:] = negotiation_acceleration(
                p_hat, v_hat, a_hat, disagreement, degree, c2, params, self.informed, ref
            )
            v_hat += h * a_hat
            p_hat += h * v_hat
        self._links = _Links(h, links.history, links.count + params.substeps, keys, stamp, copy)
        self.centre = VirtualCentre(p_hat, v_hat, a_hat)
        return self.centre
