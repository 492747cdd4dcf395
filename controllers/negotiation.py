"""Distributed negotiation of the virtual group centre (SPEC §2; paper eqs. 3, 8a, 8b).

Each robot i keeps a private estimate ``(p̂_i, v̂_i)`` of the virtual centre and exchanges it with its
metric neighbours. The protocol is a second-order consensus, stiff once the swarm compacts, so it is
integrated with sub-steps of ``h = dt / substeps`` over a graph frozen for the control step (SPEC §2.3
rule 1, ambiguity A9) with semi-implicit Euler. In tracking mode the implicit neighbour term of (8b)
uses the neighbours' ``â_j`` from the previous sub-step, as a real message exchange would (A11).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from herdsim.controllers.base import Reference, check_range, sample_reference
from herdsim.controllers.graph import NeighbourGraph
from herdsim.controllers.graph_kernels import (
    negotiation_coefficients,
    negotiation_substeps,
    reference_forcing_into,
    velocity_gains,
)

MAX_SUBSTEPS = 10_000
"""Most negotiation sub-steps per control step (a sub-step is one pass over the swarm's edges)."""
MAX_INIT_TIME = 600.0
"""Longest initialisation phase, s (the flight mission uses 30 s)."""


@dataclass(frozen=True)
class NegotiationParams:
    """Gains and integration settings of the negotiation protocol (paper Table 1)."""

    c1: float = 4.0
    """Position coupling gain c1 > 0 (Table 1: 4)."""
    alpha1: float = 6.0
    """α1 > 0 of the velocity gain c2_i = α1 + c1 / (α1 γ_i) (Table 1: 6)."""
    substeps: int = 10
    """Negotiation sub-steps per control step, an integer in [1, MAX_SUBSTEPS] (h = dt / substeps; 10 at
    dt = 10 ms gives h = 1 ms)."""
    init_time: float = 0.0
    """Initialisation phase length in s, in [0, MAX_INIT_TIME]: negotiate with robots held still before
    control (0 = off)."""
    init_tolerance: float = 0.01
    """The initialisation phase stops early once all p̂_i lie within this many metres of each other."""

    def __post_init__(self) -> None:
        check_range("NegotiationParams", "c1", self.c1, 0.0, low_open=True)
        check_range("NegotiationParams", "alpha1", self.alpha1, 0.0, low_open=True)
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)) or not (
                1 <= self.substeps <= MAX_SUBSTEPS):
            raise ValueError(f"NegotiationParams.substeps = {self.substeps!r} is invalid: it must be an integer "
                             f"in [1, {MAX_SUBSTEPS}]")
        check_range("NegotiationParams", "init_time", self.init_time, 0.0, MAX_INIT_TIME)
        check_range("NegotiationParams", "init_tolerance", self.init_tolerance, 0.0, low_open=True)


@dataclass
class VirtualCentre:
    """Every robot's estimate of the virtual centre: ``(n, d)`` arrays p̂ (m), v̂ (m/s), â = dv̂/dt (m/s²)."""

    p_hat: np.ndarray
    v_hat: np.ndarray
    a_hat: np.ndarray

    @classmethod
    def at_positions(cls, positions: np.ndarray) -> VirtualCentre:
        """The paper's initial condition: p̂_i(t0) = p_i(t0), v̂_i(t0) = 0 (Theorem 1)."""
        p = np.array(positions, dtype=float)
        return cls(p, np.zeros_like(p), np.zeros_like(p))

    def copy(self) -> VirtualCentre:
        return VirtualCentre(self.p_hat.copy(), self.v_hat.copy(), self.a_hat.copy())


def velocity_gain(degree: np.ndarray, params: NegotiationParams) -> np.ndarray:
    """``(n,)`` c2_i = α1 + c1 / (α1 γ_i); an isolated robot (γ_i = 0) gets α1 (its sum is empty anyway)."""
    degree = np.ascontiguousarray(degree, dtype=np.int64)
    out = np.empty(degree.shape)
    velocity_gains(degree.reshape(-1), float(params.c1), float(params.alpha1), out.reshape(-1))
    return out


def stable_substeps(n: int, dt: float, params: NegotiationParams, safety: float = 0.7) -> int:
    """Fewest sub-steps of a ``dt`` control step that keep the explicit protocol stable for any graph of n robots.

    The fast eigenvalue of the frozen-graph protocol is about −(1 + c2 λ_max(L)) (SPEC §2.3), and a graph
    Laplacian of n nodes has λ_max ≤ n, so h < 2 / (1 + c2_max n) is stable whatever the layout;
    ``safety`` < 1 keeps a margin.
    """
    c2_max = params.alpha1 + params.c1 / params.alpha1
    h_max = 2.0 / (1.0 + c2_max * n)
    return max(1, math.ceil(dt / (safety * h_max) - 1e-9))


def negotiation_acceleration(
    p_hat: np.ndarray,
    v_hat: np.ndarray,
    a_hat: np.ndarray,
    disagreement: np.ndarray,
    degree: np.ndarray,
    c2: np.ndarray,
    params: NegotiationParams,
    informed: np.ndarray | None = None,
    reference: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """â_i of eq. 3 (no reference) or eqs. 8a/8b (with a reference), for all robots at once.

    Args:
        p_hat, v_hat: ``(n, d)`` current estimates.
        a_hat: ``(n, d)`` the previous sub-step's â (the neighbours' messages used by eq. 8b).
        disagreement: ``(n, 3d)`` ``L @ [p̂, v̂, â]``, i.e. Σ_j a_ij (x_i − x_j) for x = p̂, v̂, â.
        degree: ``(n,)`` γ_i.
        c2: ``(n,)`` velocity gains c2_i.
        params: protocol gains.
        informed: ``(n,)`` bool, robots that know the reference (eq. 8a); the rest use eq. 8b.
        reference: ``(p_t, v_t, a_t)``, each ``(d,)``, or None for free swarming (eq. 3).

    Returns:
        ``(n, d)`` â in m/s².
    """
    d = p_hat.shape[1]
    coupling = params.c1 * disagreement[:, :d] + c2[:, None] * disagreement[:, d:2 * d]
    if reference is None:
        return -coupling - v_hat
    p_t, v_t, a_t = reference
    informed_term = params.c1 * (p_hat - p_t) + c2[:, None] * (v_hat - v_t) - a_t
    # (1/γ_i) Σ_j a_ij â_j = â_i − (L â)_i / γ_i; an isolated robot hears nothing (0)
    neighbour_mean = np.where(degree[:, None] > 0, a_hat - disagreement[:, 2 * d:] / np.maximum(degree, 1)[:, None],
                              0.0)
    return -coupling + np.where(informed[:, None], -informed_term, neighbour_mean)


@dataclass(frozen=True)
class NegotiationRows:
    """The protocol's per-robot coefficients on a frozen graph (eqs. 3, 8a, 8b), for the compiled sub-steps
    (:func:`~herdsim.controllers.graph_kernels.negotiation_substeps`):
    ``â_i = diag_p_i p̂_i + c1 Σ_j p̂_j + diag_v_i v̂_i + c2_i Σ_j v̂_j + hear_i Σ_j â_j + forcing_i``.

    Attributes:
        ptr: ``(n + 1,)`` int64 start of each robot's edges in the graph's edge list.
        c2: ``(n,)`` velocity gains c2_i = α1 + c1 / (α1 γ_i).
        hear: ``(n,)`` 1/γ_i on an uninformed robot with neighbours in tracking mode (eq. 8b), else 0.
        diag_p: ``(n,)`` −c1 γ_i, and −c1 more on an informed robot (eq. 8a).
        diag_v: ``(n,)`` −c2_i γ_i (−c2_i more informed; −1 more free swarming, eq. 3).
    """

    ptr: np.ndarray
    c2: np.ndarray
    hear: np.ndarray
    diag_p: np.ndarray
    diag_v: np.ndarray


def negotiation_rows(
    graph: NeighbourGraph, params: NegotiationParams, informed: np.ndarray | None = None, tracking: bool = False,
) -> NegotiationRows:
    """The coefficients of :class:`NegotiationRows` for ``graph`` (edges sorted by receiving robot).

    Args:
        graph: the frozen metric graph.
        params: protocol gains.
        informed: ``(n,)`` bool, robots that know the reference (tracking only).
        tracking: eqs. 8a/8b (True) or eq. 3 (False).
    """
    n = graph.n
    c2, hear, diag_p, diag_v = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    knows = np.zeros(n, dtype=bool) if informed is None else np.ascontiguousarray(informed, dtype=bool)
    negotiation_coefficients(graph.degree, knows, bool(tracking), float(params.c1), float(params.alpha1), c2, hear,
                             diag_p, diag_v)
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(graph.degree, out=ptr[1:])
    return NegotiationRows(ptr=ptr, c2=c2, hear=hear, diag_p=diag_p, diag_v=diag_v)


def reference_samples(reference: Reference, t: float | np.ndarray, dt: float, substeps: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(p_t, v_t, a_t)`` at the start of each of ``substeps`` sub-steps of the control step ``[t, t + dt)``:
    ``(substeps, 1, d)`` for a scalar ``t``, ``(substeps, n, d)`` for ``(n,)`` per-robot clocks."""
    offsets = (dt / substeps) * np.arange(substeps)
    times = offsets + t if np.ndim(t) == 0 else offsets[:, None] + np.asarray(t)[None, :]
    return tuple(np.ascontiguousarray(x if x.ndim == 3 else x[:, None, :], dtype=float)
                 for x in sample_reference(reference, times))


class Negotiator:
    """Runs the negotiation protocol for one swarm: each robot's onboard communication layer.

    Usage::

        neg = Negotiator(params); neg.reset(positions, informed=mask, reference=ref)
        neg.step(graph, t, dt)          # once per control step, before the swarm law
        neg.centre.p_hat, neg.centre.v_hat, neg.centre.a_hat
    """

    def __init__(self, params: NegotiationParams | None = None) -> None:
        self.params = params or NegotiationParams()
        self.centre: VirtualCentre | None = None
        self.informed: np.ndarray | None = None
        self.reference: Reference | None = None
        self._rows: tuple[np.ndarray, np.ndarray, NegotiationRows] | None = None

    def reset(
        self, positions: np.ndarray, *, informed: np.ndarray | None = None, reference: Reference | None = None
    ) -> None:
        """Initialise p̂ = p, v̂ = â = 0. ``informed`` is required iff ``reference`` is given."""
        n = np.shape(positions)[0]
        if reference is not None:
            informed = np.zeros(n, dtype=bool) if informed is None else np.asarray(informed, dtype=bool)
            if informed.shape != (n,):
                raise ValueError(f"informed must be an (n,) = ({n},) bool mask; got shape {informed.shape}")
            if not informed.any():
                raise ValueError("a reference was given but no robot is informed: set at least one True in informed")
        self.centre = VirtualCentre.at_positions(positions)
        self.informed = informed if reference is not None else None
        self.reference = reference
        self._rows = None

    def set_reference(self, reference: Reference | None, informed: np.ndarray | None = None) -> None:
        """Switch between free swarming and tracking mid-episode, keeping the current estimates."""
        if self.centre is None:
            raise RuntimeError("Negotiator.set_reference called before reset()")
        estimates = self.centre
        self.reset(estimates.p_hat, informed=informed, reference=reference)
        self.centre = estimates

    def reset_rows(self, rows: np.ndarray, positions: np.ndarray, informed: np.ndarray | None = None) -> None:
        """Restart the robots ``rows`` ((k,) int) at ``(k, d)`` positions (p̂ = p, v̂ = â = 0) with a new
        ``(k,)`` informed mask, leaving the others as they are (a new episode in some worlds of a batch)."""
        if self.centre is None:
            raise RuntimeError("Negotiator.reset_rows called before reset()")
        c = self.centre
        c.p_hat[rows], c.v_hat[rows], c.a_hat[rows] = positions, 0.0, 0.0
        if self.informed is not None and informed is not None:
            self.informed[rows] = informed
        self._rows = None  # the informed robots may have changed

    def retain(self, keep: np.ndarray) -> None:
        """Remove failed robots: keep the rows where ``keep`` ((n,) bool) is True; the rest negotiate on."""
        if self.centre is None:
            raise RuntimeError("Negotiator.retain called before reset()")
        keep = np.asarray(keep, dtype=bool)
        c = self.centre
        self.centre = VirtualCentre(c.p_hat[keep], c.v_hat[keep], c.a_hat[keep])
        if self.informed is not None:
            self.informed = self.informed[keep]
        self._rows = None

    def step(self, graph: NeighbourGraph, t: float, dt: float) -> VirtualCentre:
        """Advance the estimates from ``t`` to ``t + dt`` with the graph frozen; returns the new centre.

        ``t`` is a scalar, or an ``(n,)`` array of each robot's clock (worlds of a batch run their own
        episodes); with an array the reference is sampled at ``(substeps, n)`` times and must return
        ``(substeps, n, d)`` arrays.
        """
        if self.centre is None:
            raise RuntimeError("Negotiator.step called before reset()")
        params = self.params
        tracking = self.reference is not None
        rows = self._rows_for(graph, tracking)
        h = dt / params.substeps
        c = self.centre
        d = c.p_hat.shape[1]
        forcing = np.zeros((params.substeps if tracking else 0, graph.n, d))
        if tracking:  # eq. 8a's reference terms of every sub-step, sampled at once
            reference_forcing_into(rows.c2, np.ascontiguousarray(self.informed), float(params.c1),
                                   *reference_samples(self.reference, t, dt, params.substeps), forcing)
        p_hat, v_hat, a_hat = (np.array(x, dtype=float, order="C") for x in (c.p_hat, c.v_hat, c.a_hat))
        negotiation_substeps(rows.ptr, graph.j, float(params.c1), rows.c2, rows.hear, rows.diag_p, rows.diag_v,
                             forcing, h, params.substeps, p_hat, v_hat, a_hat, np.empty_like(a_hat))
        self.centre = VirtualCentre(p_hat, v_hat, a_hat)
        return self.centre

    def _rows_for(self, graph: NeighbourGraph, tracking: bool) -> NegotiationRows:
        """The row coefficients of ``graph``, reused while its edges stay the same (they depend on the links
        only; in a settled swarm these rarely change from one control step to the next)."""
        cached = self._rows
        if (cached is not None and cached[2].c2.shape[0] == graph.n and cached[0].size == graph.i.size
                and np.array_equal(cached[0], graph.i) and np.array_equal(cached[1], graph.j)):
            return cached[2]
        rows = negotiation_rows(graph, self.params, self.informed, tracking)
        self._rows = (graph.i, graph.j, rows)
        return rows

    def initialise(self, graph: NeighbourGraph, t: float, dt: float) -> float:
        """Initialisation phase (SPEC §2.3 rule 4): negotiate with robots held still.

        Runs control steps of ``dt`` for up to ``params.init_time`` seconds, stopping early once every
        p̂_i is within ``params.init_tolerance`` of every other. Returns the time spent (s).
        """
        elapsed = 0.0
        while elapsed < self.params.init_time - 1e-12:
            self.step(graph, t, dt)
            elapsed += dt
            spread = np.ptp(self.centre.p_hat, axis=0)
            if np.linalg.norm(spread) < self.params.init_tolerance:
                break
        return elapsed
