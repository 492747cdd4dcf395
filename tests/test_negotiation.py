"""The negotiation protocol: Theorems 1 and 2 (SPEC §2)."""

import numpy as np
import pytest
from conftest import hex_lattice
from oracles.negotiation_numpy import adjacency_matrix, negotiation_operator

from herdsim.controllers.base import ReferenceSample
from herdsim.controllers.graph import metric_graph
from herdsim.controllers.negotiation import (
    NegotiationParams,
    Negotiator,
    VirtualCentre,
    negotiation_acceleration,
    velocity_gain,
)


def jittered_lattice(rng, rings=4, spacing=3.0):
    p = hex_lattice(rings, spacing)
    return p + rng.uniform(-0.5, 0.5, p.shape)


def test_velocity_gain_matches_table_1():
    gain = velocity_gain(np.array([0, 1, 3]), NegotiationParams())
    np.testing.assert_allclose(gain, [6.0, 6.0 + 4.0 / 6.0, 6.0 + 4.0 / 18.0])


def test_free_swarming_protocol_term_by_term(rng):
    """eq. 3 evaluated edge by edge equals the vectorised form."""
    p = jittered_lattice(rng, rings=2)
    g = metric_graph(p, 8.4)
    params = NegotiationParams()
    c = VirtualCentre(p + rng.normal(size=p.shape), rng.normal(size=p.shape), np.zeros_like(p))
    a = adjacency_matrix(g)
    packed = np.hstack([c.p_hat, c.v_hat, c.a_hat])
    got = negotiation_acceleration(c.p_hat, c.v_hat, c.a_hat, g.degree[:, None] * packed - a @ packed, g.degree,
                                   velocity_gain(g.degree, params), params)
    c2 = velocity_gain(g.degree, params)
    for i in range(len(p)):
        nbrs = g.j[g.i == i]
        expect = -sum(4.0 * (c.p_hat[i] - c.p_hat[j]) + c2[i] * (c.v_hat[i] - c.v_hat[j]) for j in nbrs) - c.v_hat[i]
        np.testing.assert_allclose(got[i], expect, atol=1e-12)


def test_theorem_1_estimates_converge_to_the_initial_mean(rng):
    p = jittered_lattice(rng)
    g = metric_graph(p, 8.4)
    neg = Negotiator(NegotiationParams())
    neg.reset(p)
    for _ in range(3000):  # 30 s of 10 ms control steps, 1 ms sub-steps
        neg.step(g, 0.0, 0.01)
    c = neg.centre
    assert np.ptp(c.p_hat, axis=0).max() < 1e-3  # consensus
    assert np.linalg.norm(c.p_hat - p.mean(0), axis=1).max() < 0.2  # near the initial mean (SPEC A10)
    assert np.abs(c.v_hat).max() < 1e-4


def test_uniform_degree_consensus_is_the_exact_mean():
    """With every γ_i equal the c2 term is sum-preserving and the consensus is exactly the mean."""
    p = np.array([[0.0, 0.0], [3.0, 0.0], [1.5, 2.6]])  # a triangle: every robot has degree 2
    neg = Negotiator()
    neg.reset(p)
    g = metric_graph(p, 8.4)
    for _ in range(3000):
        neg.step(g, 0.0, 0.01)
    np.testing.assert_allclose(neg.centre.p_hat, np.broadcast_to(p.mean(0), p.shape), atol=1e-6)


class Circle:
    def __init__(self, radius=20.0, omega=0.05):
        self.radius, self.omega = radius, omega

    def __call__(self, t):
        c, s = np.cos(self.omega * t), np.sin(self.omega * t)
        r, w = self.radius, self.omega
        return ReferenceSample(np.array([r * c, r * s]), np.array([-r * w * s, r * w * c]),
                               np.array([-r * w * w * c, -r * w * w * s]))


def test_theorem_2_estimates_track_a_moving_reference(rng):
    p = jittered_lattice(rng)
    g = metric_graph(p, 8.4)
    informed = np.zeros(len(p), dtype=bool)
    informed[rng.choice(len(p), len(p) // 5, replace=False)] = True
    ref = Circle()
    neg = Negotiator()
    neg.reset(p, informed=informed, reference=ref)
    t = 0.0
    for _ in range(2000):  # 20 s
        neg.step(g, t, 0.01)
        t += 0.01
    target = ref(t)
    assert np.linalg.norm(neg.centre.p_hat - target.position, axis=1).max() < 0.1
    assert np.linalg.norm(neg.centre.v_hat - target.velocity, axis=1).max() < 0.1


def test_explicit_ten_millisecond_step_is_unstable_on_a_compact_swarm(rng):
    """Why sub-steps exist (SPEC §2.3 rule 1): h = dt = 10 ms diverges on a dense lattice."""
    p = hex_lattice(rings=4, spacing=1.8)
    g = metric_graph(p, 8.4)
    for substeps, diverges in [(1, True), (10, False)]:
        neg = Negotiator(NegotiationParams(substeps=substeps))
        neg.reset(p + rng.normal(0, 0.1, p.shape))
        for _ in range(300):
            neg.step(g, 0.0, 0.01)
        assert (not np.all(np.isfinite(neg.centre.p_hat)) or np.abs(neg.centre.p_hat).max() > 1e3) == diverges


def test_initialisation_phase_stops_at_tolerance(rng):
    p = jittered_lattice(rng, rings=2)
    neg = Negotiator(NegotiationParams(init_time=60.0, init_tolerance=0.01))
    neg.reset(p)
    spent = neg.initialise(metric_graph(p, 8.4), 0.0, 0.01)
    assert 0 < spent < 60.0
    assert np.linalg.norm(np.ptp(neg.centre.p_hat, axis=0)) < 0.01


@pytest.mark.parametrize(("field", "value"), [("c1", 0.0), ("alpha1", -1.0), ("substeps", 0), ("substeps", 2.5)])
def test_invalid_parameters_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"NegotiationParams.{field}"):
        NegotiationParams(**{field: value})


def test_reference_without_informed_robot_is_rejected():
    with pytest.raises(ValueError, match="no robot is informed"):
        Negotiator().reset(np.zeros((3, 2)), informed=np.zeros(3, bool), reference=Circle())


@pytest.mark.parametrize("tracking", [False, True])
def test_operator_equals_the_equations(rng, tracking):
    """The oracle's operator K equals eqs. 3 / 8a / 8b term by term (so the compiled sub-steps, checked
    against K in test_negotiation_kernel.py, follow the paper's equations)."""
    from oracles.negotiation_numpy import reference_forcing

    p = jittered_lattice(rng, rings=2)
    p[0] += 100.0  # an isolated robot: γ = 0
    g = metric_graph(p, 8.4)
    params = NegotiationParams()
    c = VirtualCentre(p + rng.normal(size=p.shape), rng.normal(size=p.shape), rng.normal(size=p.shape))
    informed = rng.random(len(p)) < 0.3
    ref = (rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)) if tracking else None
    c2 = velocity_gain(g.degree, params)
    packed = np.hstack([c.p_hat, c.v_hat, c.a_hat])
    disagreement = g.degree[:, None] * packed - adjacency_matrix(g) @ packed
    expect = negotiation_acceleration(c.p_hat, c.v_hat, c.a_hat, disagreement,
                                      g.degree, c2, params, informed, ref)
    stacked = np.vstack([c.p_hat, c.v_hat, c.a_hat])
    for dense in (True, False):  # small swarms get a dense array, large ones CSR: the same entries
        got = negotiation_operator(g, params, informed, tracking, dense=dense) @ stacked
        if tracking:
            got += reference_forcing(c2, informed, params, ref)
        np.testing.assert_allclose(got, expect, atol=1e-10)
    np.testing.assert_array_equal(negotiation_operator(g, params, informed, tracking, dense=True),
                                  negotiation_operator(g, params, informed, tracking, dense=False).toarray())


def test_row_coefficients_are_reused_only_while_the_links_stay_the_same(rng):
    """The cached coefficients give the same estimates as fresh ones, and a changed link set rebuilds them."""
    p = jittered_lattice(rng, rings=2)
    informed = rng.random(len(p)) < 0.3
    cached, fresh = Negotiator(NegotiationParams(substeps=5)), Negotiator(NegotiationParams(substeps=5))
    for neg in (cached, fresh):
        neg.reset(p, informed=informed, reference=Circle())
    for k in range(6):
        q = p + 0.05 * k  # a rigid shift keeps the links; the fourth step drops a far robot's links
        if k >= 3:
            q = q.copy()
            q[0] += 100.0
        graph = metric_graph(q, 8.4)
        got = cached.step(graph, 0.02 * k, 0.02)
        fresh._rows = None
        expect = fresh.step(metric_graph(q, 8.4), 0.02 * k, 0.02)
        np.testing.assert_array_equal(got.p_hat, expect.p_hat)
        np.testing.assert_array_equal(got.a_hat, expect.a_hat)
    assert cached._rows[2].ptr.shape == (len(p) + 1,) and cached._rows[2].ptr[-1] == graph.i.size
