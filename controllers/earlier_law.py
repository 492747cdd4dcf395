"""The authors' earlier swarm law, ref. [11] of the paper — a RECONSTRUCTION, unverified (SPEC §6.2, A15).

Why a reconstruction: the paper compares against "our previous scheme [11]" but the reference could not
be identified (SPEC §0), so its exact law is unknown. What the paper does say: Table 1 gives [11] a
safety radius r_s = 1.5, a communication radius r_c = 8.4 and gains α = 51, β = 151 — numerically the
(r_b, r_s, κ1, κ2) of the new scheme — and the new scheme's potential "has a similar form as eq. (3) in
[11]". The best reading is therefore the new law without negotiation and herding:

    u_i = Σ_{j∈S_i} F(r_ij) n_ij − Σ_{j∈S_i} ã(r_ij)(v_i − v_j)

with the pair force F and alignment weight ã of eqs. 13 and 16 (r_b → r_safe, r_s → r_comm, κ1 → α,
κ2 → β) and S_i the line-of-sight neighbours (default: only that version reproduces both failure modes
the paper reports for [11], fragmentation from a sparse start and a persistent void from a ring start)
or the metric neighbours. Whether [11] used line-of-sight neighbours, or had a navigation term, is
unknown. Results must call it "[11]-reconstructed". The maths lives in :mod:`.shepherding`; this module
only maps parameters and picks the neighbour set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from herdsim.controllers.base import PAPER, Reference, SwarmState, check_choice, check_range
from herdsim.controllers.graph import NeighbourGraph, line_of_sight, metric_graph
from herdsim.controllers.shepherding import (
    ALIGNMENT_CHOICES,
    REPULSION_CHOICES,
    ShepherdingParams,
    shepherding_acceleration,
)

NEIGHBOUR_CHOICES = ("line_of_sight", "metric")


@dataclass(frozen=True)
class EarlierLawParams:
    """Parameters of the reconstructed law of [11] (paper Table 1 names; readings of SPEC §11)."""

    r_safe: float = PAPER.r_b
    """Safety radius in m (Table 1's "r_s" of [11]; plays r_b of the new scheme)."""
    r_comm: float = PAPER.r_s
    """Communication radius in m (Table 1's "r_c" of [11]); must exceed 2 r_safe."""
    alpha: float = 51.0
    """α, attraction gain (Table 1)."""
    beta: float = 151.0
    """β, repulsion gain (Table 1)."""
    epsilon: float = 0.1
    """ε of the regularised norm ‖z‖_ε = sqrt(zᵀz + ε) (not given; SPEC A2)."""
    repulsion: str = "rho"
    """'rho': β ρ/‖·‖²_ε (recommended, A1); 'as_printed': β ρ²/‖·‖²_ε (the new paper's eq. 13 as printed)."""
    alignment: str = "one_plus_cos"
    """'one_plus_cos': ã → 0 at r_comm (recommended, A3); 'as_printed': eq. 16's '1 − cos'."""
    neighbours: str = "line_of_sight"
    """'line_of_sight': sum over Ñ_i (recommended, A15); 'metric': sum over all N_i within r_comm."""
    n_sectors: int = PAPER.n_sectors
    """Number m of vision sectors for line-of-sight neighbours (at least 3)."""
    heading: float = 0.0
    """Fixed orientation of every robot in rad, origin of the sectors (SPEC A12)."""
    max_acceleration: float | None = None
    """Optional saturation ‖u_i‖ ≤ this, in m/s² (None: none)."""

    def __post_init__(self) -> None:
        owner = "EarlierLawParams"
        check_range(owner, "r_safe", self.r_safe, 0.0, low_open=True)
        check_range(owner, "r_comm", self.r_comm, 2 * self.r_safe, low_open=True)
        check_range(owner, "alpha", self.alpha, 0.0)
        check_range(owner, "beta", self.beta, 0.0)
        check_range(owner, "epsilon", self.epsilon, 0.0)
        check_choice(owner, "repulsion", self.repulsion, REPULSION_CHOICES)
        check_choice(owner, "alignment", self.alignment, ALIGNMENT_CHOICES)
        check_choice(owner, "neighbours", self.neighbours, NEIGHBOUR_CHOICES)
        check_range(owner, "n_sectors", self.n_sectors, 3)
        check_range(owner, "heading", self.heading)
        if self.max_acceleration is not None:
            check_range(owner, "max_acceleration", self.max_acceleration, 0.0, low_open=True)

    def to_shepherding(self) -> ShepherdingParams:
        """The same law as :class:`ShepherdingParams` with the herding gains κ3 = κ4 = 0."""
        return ShepherdingParams(
            r_b=self.r_safe, r_s=self.r_comm, kappa1=self.alpha, kappa2=self.beta, kappa3=0.0, kappa4=0.0,
            epsilon=self.epsilon, n_sectors=self.n_sectors, heading=self.heading, repulsion=self.repulsion,
            alignment=self.alignment, max_acceleration=self.max_acceleration,
        )


def earlier_law_acceleration(
    neighbours: NeighbourGraph, velocities: np.ndarray, params: ShepherdingParams
) -> np.ndarray:
    """u_i = f_inter + f_align summed over ``neighbours`` (line-of-sight or metric graph), (n, d) m/s²."""
    return shepherding_acceleration(velocities, velocities, neighbours, None, None, params)  # no f_herd: no positions


class EarlierLawController:
    """The reconstructed law of [11] behind the shared controller call shape (label: "[11]-reconstructed").

    ``name`` is ``"earlier_law_reconstructed"`` (line-of-sight neighbours) or
    ``"earlier_law_reconstructed_metric"``. After each call ``graph`` is the metric graph within r_comm
    and ``herding`` is None (the law has no herding roles). ``informed`` and ``reference`` are ignored:
    the reconstruction has no navigation term.
    """

    def __init__(self, params: EarlierLawParams | None = None) -> None:
        self.params = params or EarlierLawParams()
        self.law = self.params.to_shepherding()
        suffix = "" if self.params.neighbours == "line_of_sight" else "_metric"
        self.name = "earlier_law_reconstructed" + suffix
        self.graph: NeighbourGraph | None = None
        self.herding: np.ndarray | None = None

    def reset(
        self, state: SwarmState, *, informed: np.ndarray | None = None, reference: Reference | None = None
    ) -> None:
        self.graph = metric_graph(state.positions, self.law.r_s)

    def neighbour_graph(self, graph: NeighbourGraph) -> NeighbourGraph:
        """The set S_i the law sums over: line-of-sight subset of ``graph`` or ``graph`` itself."""
        if self.params.neighbours == "metric":
            return graph
        return line_of_sight(graph, self.law.n_sectors, self.law.heading)[0]

    def __call__(self, state: SwarmState, dt: float) -> np.ndarray:
        self.graph = metric_graph(state.positions, self.law.r_s)
        return earlier_law_acceleration(self.neighbour_graph(self.graph), state.velocities, self.law)
