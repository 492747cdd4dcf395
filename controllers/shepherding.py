"""The shepherding-inspired swarm law u = f_inter + f_herd + f_align (SPEC §4; paper eqs. 12–16).

The law over an edge list (:func:`shepherding_acceleration`) and its pair terms (:func:`pair_force`,
:func:`alignment_weight`) are compiled kernels (``graph_kernels.shepherding_on_edges``, ``pair_terms_into``; the
numpy formulation they replaced is the oracle in ``tests/oracles/law_numpy.py``), plus
:class:`ShepherdingController`, which strings together metric graph → negotiation sub-steps → line-of-sight
roles → law, behind the shared controller call shape of :mod:`herdsim.controllers.base`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from herdsim.controllers.base import PAPER, Reference, SwarmState, check_choice, check_range
from herdsim.controllers.graph import NeighbourGraph, line_of_sight, metric_graph
from herdsim.controllers.graph_kernels import pair_terms_into, shepherding_on_edges
from herdsim.controllers.negotiation import NegotiationParams, Negotiator, VirtualCentre

if TYPE_CHECKING:
    from herdsim.controllers.sensing import SensingModel

REPULSION_CHOICES = ("rho", "as_printed")
ALIGNMENT_CHOICES = ("one_plus_cos", "as_printed")


@dataclass(frozen=True)
class ShepherdingParams:
    """Parameters of the shepherding law (paper Table 1 and §5.2; readings of SPEC §11)."""

    r_b: float = PAPER.r_b
    """Body size r_b in m (a radius: 2 r_b is the touching distance, SPEC A7)."""
    r_s: float = PAPER.r_s
    """Sensing range r_s in m; must exceed 2 r_b."""
    kappa1: float = 51.0
    """κ1, attraction gain of eq. 13."""
    kappa2: float = 151.0
    """κ2, repulsion gain of eq. 13."""
    kappa3: float = 0.45
    """κ3, herding position gain of eq. 14 (pull of boundary robots to the centre)."""
    kappa4: float = 2.36
    """κ4, herding velocity gain of eq. 14."""
    epsilon: float = 0.1
    """ε of the regularised norm ‖z‖_ε = sqrt(zᵀz + ε) (not given in the paper; SPEC A2)."""
    n_sectors: int = PAPER.n_sectors
    """Number m of vision sectors for line-of-sight neighbours (at least 3)."""
    heading: float = 0.0
    """Fixed orientation θ_i of every robot in rad, origin of the sectors (SPEC A12)."""
    repulsion: str = "rho"
    """'rho': κ2 ρ/‖·‖²_ε (recommended, SPEC A1); 'as_printed': κ2 ρ²/‖·‖²_ε as eq. 13 prints it."""
    alignment: str = "one_plus_cos"
    """'one_plus_cos': ã → 0 at r_s (recommended, A3); 'as_printed': eq. 16's '1 − cos'."""
    max_acceleration: float | None = None
    """Optional saturation ‖u_i‖ ≤ this, in m/s² (None: none, as in the paper)."""
    role_hold: float = 0.0
    """Role hysteresis in s: a robot takes a new herding/herded role only once the line-of-sight test has
    given it for this long (0: the paper's law, roles follow the test every step; SPEC §4.4, A21)."""

    def __post_init__(self) -> None:
        owner = "ShepherdingParams"
        check_range(owner, "r_b", self.r_b, 0.0, low_open=True)
        check_range(owner, "r_s", self.r_s, 2 * self.r_b, low_open=True)
        for name in ("kappa1", "kappa2", "kappa3", "kappa4"):
            check_range(owner, name, getattr(self, name), 0.0)
        check_range(owner, "epsilon", self.epsilon, 0.0)
        check_range(owner, "n_sectors", self.n_sectors, 3)
        check_range(owner, "heading", self.heading)
        check_choice(owner, "repulsion", self.repulsion, REPULSION_CHOICES)
        check_choice(owner, "alignment", self.alignment, ALIGNMENT_CHOICES)
        if self.max_acceleration is not None:
            check_range(owner, "max_acceleration", self.max_acceleration, 0.0, low_open=True)
        check_range(owner, "role_hold", self.role_hold, 0.0)

    def kernel_arguments(self) -> tuple[np.ndarray, bool, bool, float]:
        """``(gains, repulsion_squared, alignment_as_printed, limit)`` as the law's kernels take them
        (:func:`~herdsim.controllers.graph_kernels.shepherding_on_edges`, ``shepherding_on_observations``):
        ``(8,)`` κ1, κ2, κ3, κ4, ε, r_b, r_s, 0; the two readings of SPEC A1/A3; the saturation (0: none)."""
        gains = np.array([self.kappa1, self.kappa2, self.kappa3, self.kappa4, self.epsilon, self.r_b, self.r_s, 0.0])
        limit = 0.0 if self.max_acceleration is None else float(self.max_acceleration)
        return gains, self.repulsion == "as_printed", self.alignment == "as_printed", limit


def hold_roles(
    roles: np.ndarray, pending: np.ndarray, tested: np.ndarray, dt: float, hold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Role hysteresis (SPEC A21): a robot switches to the role the test gives only after ``hold`` s of it.

    Args:
        roles: ``(n,)`` bool current roles ς (True: herding).
        pending: ``(n,)`` seconds the test has disagreed with ``roles`` so far.
        tested: ``(n,)`` bool roles from this step's line-of-sight test.
        dt: step length, s.
        hold: how long a new role must persist, s (0: follow the test at once).

    Returns:
        ``(roles, pending)`` after this step (new arrays).
    """
    differs = tested != roles
    pending = np.where(differs, pending + dt, 0.0)
    switch = differs & (pending >= hold - 1e-9)
    return np.where(switch, tested, roles), np.where(switch, 0.0, pending)


def _evaluated_pair_terms(r: np.ndarray | float, params: ShepherdingParams) -> tuple[np.ndarray, np.ndarray]:
    """``(F(r), ã(r))`` of distances ``r`` (m, any shape) from the law's kernel (``graph_kernels.pair_terms_into``)."""
    distance = np.ascontiguousarray(np.asarray(r, dtype=float).reshape(-1))
    force, align = np.empty_like(distance), np.empty_like(distance)
    gains, squared, printed, _ = params.kernel_arguments()
    pair_terms_into(distance, gains, squared, printed, force, align)
    shape = np.shape(r)
    return force.reshape(shape), align.reshape(shape)


def pair_force(r: np.ndarray | float, params: ShepherdingParams) -> np.ndarray:
    """Signed magnitude F(r) of the attraction–repulsion pair force of eq. 13 (m/s²), for distances ``r`` (m).

    F(r) = κ1 ρ(r)/‖r‖_ε − κ2 ρ(r)/‖r‖²_ε with ρ the normal pdf of mean r_b and σ = (r_s − r_b)/3 and
    ‖r‖²_ε = r² + ε (ρ² in the repulsion with ``repulsion='as_printed'``). F > 0 pulls robot i towards j, F < 0
    pushes it away; with the defaults F = 0 at r ≈ κ2/κ1 = 2.96 m.
    """
    return _evaluated_pair_terms(r, params)[0]


def alignment_weight(r: np.ndarray | float, params: ShepherdingParams) -> np.ndarray:
    """ã(r) of eq. 16: 1 up to 2 r_b, a raised-cosine fall-off to 0 at r_s, 0 beyond."""
    return _evaluated_pair_terms(r, params)[1]


def saturate(u: np.ndarray, limit: float | None) -> np.ndarray:
    """Scale rows of ``u`` (n, d) so that ‖u_i‖ ≤ ``limit`` (no-op for None)."""
    if limit is None:
        return u
    norm = np.sqrt(np.einsum("nd,nd->n", u, u))
    return u * np.minimum(1.0, limit / np.maximum(norm, 1e-12))[:, None]


def shepherding_acceleration(
    positions: np.ndarray, velocities: np.ndarray, graph: NeighbourGraph, herding: np.ndarray | None,
    centre: VirtualCentre | None, params: ShepherdingParams, relative: np.ndarray | None = None,
) -> np.ndarray:
    """The full law u_i = f_inter + f_herd + f_align (eq. 12) over ``graph``'s edges, saturated if configured:
    ``(n, 2)`` m/s² (one compiled call, ``graph_kernels.shepherding_on_edges``).

    Args:
        positions, velocities: ``(n, 2)``.
        graph: the neighbours each robot sums over (line-of-sight for the scheme; [11] may use the metric graph).
        herding, centre: the roles ς ``(n,)`` and the negotiated estimates, for f_herd (eq. 14); both None: no
            f_herd (the law of [11]).
        relative: ``(e, 2)`` measured v_j − v_i of the edges (sensing), or None: from ``velocities``.
    """
    n = graph.n
    positions = np.ascontiguousarray(positions, dtype=float)
    velocities = np.ascontiguousarray(velocities, dtype=float)
    if positions.shape != (n, 2) or velocities.shape != (n, 2) or graph.offset.shape[1:] != (2,):
        raise ValueError(f"the shepherding law is planar: positions and velocities must be ({n}, 2) and the graph's "
                         f"offsets (e, 2); got {positions.shape}, {velocities.shape} and {graph.offset.shape}")
    herd = centre is not None
    flags = np.ascontiguousarray(herding, dtype=float) if herd else np.zeros(n)
    p_hat, v_hat, a_hat = ((np.ascontiguousarray(x, dtype=float) for x in (centre.p_hat, centre.v_hat, centre.a_hat))
                           if herd else (positions,) * 3)
    measured = np.zeros((0, 2)) if relative is None else np.ascontiguousarray(relative, dtype=float)
    out = np.empty((n, 2))
    shepherding_on_edges(graph.i, graph.j, np.ascontiguousarray(graph.offset, dtype=float),
                         np.ascontiguousarray(graph.distance, dtype=float), measured, positions, velocities, flags,
                         p_hat, v_hat, a_hat, *params.kernel_arguments(), herd, out)
    return out


class ShepherdingController:
    """The paper's integrated negotiation–control scheme behind the shared controller call shape.

    After each call, ``centre`` (the negotiated estimates), ``herding`` (``(n,)`` role flags ς) and
    ``graph`` (the metric graph) describe the step, for recording and metrics.

    Robustness hooks (:mod:`.comms`, :mod:`.sensing`, :mod:`herdsim.envs.benchmark.faults`): ``negotiator``
    replaces the ideal :class:`Negotiator` (e.g. a ``LossyNegotiator``; give it or ``negotiation``, not
    both); with ``sensing`` the law acts on measured quantities instead of the true ones.
    """

    name = "shepherding"

    def __init__(
        self, params: ShepherdingParams | None = None, negotiation: NegotiationParams | None = None, *,
        negotiator: Negotiator | None = None, sensing: SensingModel | None = None,
    ) -> None:
        if negotiator is not None and negotiation is not None:
            raise ValueError("ShepherdingController: give negotiation parameters or a negotiator, not both")
        self.params = params or ShepherdingParams()
        self.negotiator = negotiator if negotiator is not None else Negotiator(negotiation)
        self.sensing = sensing
        self.herding: np.ndarray | None = None
        self._pending: np.ndarray | None = None  # seconds each robot's tested role has differed (role_hold)
        self.graph: NeighbourGraph | None = None

    @property
    def centre(self) -> VirtualCentre | None:
        return self.negotiator.centre

    def reset(
        self, state: SwarmState, *, informed: np.ndarray | None = None, reference: Reference | None = None
    ) -> None:
        self.negotiator.reset(state.positions, informed=informed, reference=reference)
        self.graph = metric_graph(state.positions, self.params.r_s)
        _, self.herding = line_of_sight(self.graph, self.params.n_sectors, self.params.heading)
        self._pending = np.zeros(self.herding.shape[0])

    def retain(self, keep: np.ndarray) -> None:
        """Remove failed robots: keep those where ``keep`` ((n,) bool) is True; they negotiate on."""
        self.negotiator.retain(keep)
        self.herding = None if self.herding is None else self.herding[keep]
        self._pending = None if self._pending is None else self._pending[keep]
        self.graph = None

    def initialise(self, state: SwarmState, dt: float) -> float:
        """Run the negotiation-only initialisation phase at ``state`` (robots held still); returns seconds."""
        return self.negotiator.initialise(metric_graph(state.positions, self.params.r_s), state.time, dt)

    def __call__(self, state: SwarmState, dt: float) -> np.ndarray:
        self.graph = metric_graph(state.positions, self.params.r_s)
        centre = self.negotiator.step(self.graph, state.time, dt)
        if self.sensing is not None:
            return self._sensed_acceleration(state, centre, dt)
        los, tested = line_of_sight(self.graph, self.params.n_sectors, self.params.heading)
        self._update_roles(tested, dt)
        return shepherding_acceleration(state.positions, state.velocities, los, self.herding, centre, self.params)

    def _update_roles(self, tested: np.ndarray, dt: float) -> None:
        """The roles ς of this step: the line-of-sight test's, through the optional hysteresis."""
        hold = self.params.role_hold
        if hold <= 0.0 or self.herding is None or self.herding.shape != tested.shape:
            self.herding, self._pending = tested, np.zeros(tested.shape[0])
        else:
            self.herding, self._pending = hold_roles(self.herding, self._pending, tested, dt, hold)

    def _sensed_acceleration(self, state: SwarmState, centre: VirtualCentre, dt: float) -> np.ndarray:
        """eq. 12 on measurements: sensed graph and own state, measured relative velocities ``(n, d)``."""
        params = self.params
        seen = self.sensing.perceive(state, self.graph, params.heading)
        los, tested = line_of_sight(seen.graph, params.n_sectors, params.heading)
        self._update_roles(tested, dt)
        relative = self.sensing.relative_velocities(los, state.velocities)  # v_j − v_i per edge
        return shepherding_acceleration(seen.positions, seen.velocities, los, self.herding, centre, params, relative)
