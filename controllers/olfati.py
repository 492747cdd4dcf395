"""Olfati-Saber flocking (IEEE TAC 51(3), 2006), the paper's baseline [22] (SPEC §6.1, A14).

Definitions, exactly as in Olfati-Saber §II–§VIII (σ-norm, bump ρ_h, action function φ, pair action
φ_α, adjacency a_ij):

    ‖z‖_σ = (1/ε)(sqrt(1 + ε‖z‖²) − 1),     σ_ε(z) = ∇‖z‖_σ = z / sqrt(1 + ε‖z‖²)
    φ_α(s) = ρ_h(s / r_α) φ(s − d_α),       a_ij = ρ_h(‖q_j − q_i‖_σ / r_α),   r_α = ‖r‖_σ, d_α = ‖d‖_σ

Algorithm 1 (the default, the baseline the paper compares against — it "generically leads to regular
fragmentation"):

    u_i = Σ_{j∈N_i} φ_α(‖q_j − q_i‖_σ) σ_ε(q_j − q_i) + Σ_{j∈N_i} a_ij (p_j − p_i)

over metric neighbours ‖q_j − q_i‖ < r (q: position, p: velocity in Olfati's notation). Algorithm 2 adds
the γ-agent navigation term f_γ = −c1 (q_i − q_r) − c2 (p_i − p_r); every robot knows the γ-agent
(Olfati's non-distributed assumption). The γ-agent is the scenario's reference when there is one, else a
static point at the initial centroid.

Note on the paper's Table 1 (SPEC A6): it lists "c = 4.5" for [22]. With a = b = 5 the offset
c = |a − b| / sqrt(4ab) of φ is 0, so 4.5 cannot be that c; it matches the obstacle gain c1^β = 4.5 of
public implementations, irrelevant without obstacles. It is recorded here and deliberately not used.

Algorithm 1's sum over the edges is one compiled call (``graph_kernels.olfati_on_edges``; the numpy functions
σ-norm, ρ_h, φ, φ_α it replaced are the oracle in ``tests/oracles/law_numpy.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from herdsim.controllers.base import PAPER, Reference, SwarmState, check_choice, check_range
from herdsim.controllers.graph import NeighbourGraph, metric_graph
from herdsim.controllers.graph_kernels import olfati_on_edges
from herdsim.controllers.shepherding import saturate

ALGORITHM_CHOICES = (1, 2)


@dataclass(frozen=True)
class OlfatiParams:
    """Parameters of Olfati-Saber's Algorithms 1 and 2 (paper Table 1 = Olfati §VIII defaults)."""

    d: float = 7.0
    """Desired inter-robot distance d in m (lattice spacing)."""
    r: float = PAPER.r_s
    """Interaction range r in m (= 1.2 d); must exceed d."""
    a: float = 5.0
    """a of the action function φ, 0 < a ≤ b."""
    b: float = 5.0
    """b of the action function φ."""
    h: float = 0.2
    """Bump-function parameter h ∈ (0, 1) of ρ_h, used for φ_α and a_ij."""
    epsilon: float = 0.1
    """ε > 0 of the σ-norm."""
    algorithm: int = 1
    """1: free flocking (Algorithm 1, the paper's baseline, SPEC A14); 2: with the γ-agent term."""
    c1_gamma: float = 1.0
    """Position gain c1 > 0 of the γ-agent term (Algorithm 2 only). Olfati leaves it free; unit gain."""
    c2_gamma: float = 2.0
    """Velocity gain c2 > 0 of the γ-agent term (Algorithm 2 only); the usual c2 = 2 sqrt(c1) convention."""
    max_acceleration: float | None = None
    """Optional saturation ‖u_i‖ ≤ this, in m/s² (None: none, as in Olfati-Saber)."""

    def __post_init__(self) -> None:
        owner = "OlfatiParams"
        check_range(owner, "d", self.d, 0.0, low_open=True)
        check_range(owner, "r", self.r, self.d, low_open=True)
        check_range(owner, "a", self.a, 0.0, low_open=True)
        check_range(owner, "b", self.b, self.a)
        check_range(owner, "h", self.h, 0.0, 1.0, low_open=True, high_open=True)
        check_range(owner, "epsilon", self.epsilon, 0.0, low_open=True)
        check_choice(owner, "algorithm", self.algorithm, ALGORITHM_CHOICES)
        check_range(owner, "c1_gamma", self.c1_gamma, 0.0, low_open=True)
        check_range(owner, "c2_gamma", self.c2_gamma, 0.0, low_open=True)
        if self.max_acceleration is not None:
            check_range(owner, "max_acceleration", self.max_acceleration, 0.0, low_open=True)

    @property
    def d_alpha(self) -> float:
        """d_α = ‖d‖_σ, the desired distance in σ-units (14.29 for the defaults)."""
        return sigma_distance(self.d, self.epsilon)

    @property
    def r_alpha(self) -> float:
        """r_α = ‖r‖_σ, the range in σ-units (18.38 for the defaults)."""
        return sigma_distance(self.r, self.epsilon)


def sigma_distance(length: float, epsilon: float) -> float:
    """‖z‖_σ = (sqrt(1 + ε‖z‖²) − 1)/ε of a vector of length ``length`` (m)."""
    return (math.sqrt(1.0 + epsilon * (length * length)) - 1.0) / epsilon


def alpha_acceleration(graph: NeighbourGraph, velocities: np.ndarray, params: OlfatiParams) -> np.ndarray:
    """Algorithm 1's u^α: gradient term plus velocity consensus over ``graph`` (metric within r), (n, d).

    Per edge, φ_α(s) = a_ij φ(s − d_α) shares the bump a_ij = ρ_h(s/r_α) with the consensus term (one compiled
    call, :func:`~herdsim.controllers.graph_kernels.olfati_on_edges`).
    """
    velocities = np.ascontiguousarray(velocities, dtype=float)
    out = np.empty((graph.n, velocities.shape[1]))
    olfati_on_edges(graph.i, graph.j, np.ascontiguousarray(graph.offset, dtype=float), velocities,
                    float(params.epsilon), params.r_alpha, params.d_alpha, float(params.h), float(params.a),
                    float(params.b), out)
    return out


def gamma_acceleration(
    positions: np.ndarray, velocities: np.ndarray, q_r: np.ndarray, p_r: np.ndarray, params: OlfatiParams
) -> np.ndarray:
    """Algorithm 2's navigation term f_γ = −c1 (q_i − q_r) − c2 (p_i − p_r), (n, d); q_r, p_r are (d,)."""
    return -params.c1_gamma * (positions - q_r) - params.c2_gamma * (velocities - p_r)


class OlfatiController:
    """Olfati-Saber's Algorithm 1 (or 2) behind the shared controller call shape.

    ``name`` is ``"olfati"`` (Algorithm 1) or ``"olfati_alg2"``. After each call ``graph`` is the metric
    graph within r and ``herding`` is None (the law has no roles). ``informed`` is ignored: in
    Algorithm 2 every robot knows the γ-agent.
    """

    def __init__(self, params: OlfatiParams | None = None) -> None:
        self.params = params or OlfatiParams()
        self.name = "olfati" if self.params.algorithm == 1 else "olfati_alg2"
        self.graph: NeighbourGraph | None = None
        self.herding: np.ndarray | None = None
        self.reference: Reference | None = None
        self._static_gamma: np.ndarray | None = None

    def reset(
        self, state: SwarmState, *, informed: np.ndarray | None = None, reference: Reference | None = None
    ) -> None:
        self.reference = reference
        self._static_gamma = np.mean(state.positions, axis=0)
        self.graph = metric_graph(state.positions, self.params.r)

    def gamma_agent(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """γ-agent position q_r (d,) and velocity p_r (d,) at time ``t``."""
        if self.reference is not None:
            sample = self.reference(t)
            return np.asarray(sample.position, dtype=float), np.asarray(sample.velocity, dtype=float)
        if self._static_gamma is None:
            raise RuntimeError("OlfatiController with algorithm=2 needs reset() before the first call")
        return self._static_gamma, np.zeros_like(self._static_gamma)

    def __call__(self, state: SwarmState, dt: float) -> np.ndarray:
        params = self.params
        self.graph = metric_graph(state.positions, params.r)
        u = alpha_acceleration(self.graph, state.velocities, params)
        if params.algorithm == 2:
            q_r, p_r = self.gamma_agent(state.time)
            u = u + gamma_acceleration(state.positions, state.velocities, q_r, p_r, params)
        return saturate(u, params.max_acceleration)
