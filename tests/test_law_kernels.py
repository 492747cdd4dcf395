"""The compiled swarm laws against their numpy oracles (``tests/oracles/law_numpy.py``): the shepherding law over
an edge list (and the law of [11], the same without f_herd), Olfati-Saber's Algorithm 1, and the pair terms, on
random swarms with dead-end robots (no neighbours), coincident and near-coincident pairs, both readings of eqs.
13 and 16 and a saturation; then permuted."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import law_numpy

from herdsim.controllers.earlier_law import earlier_law_acceleration
from herdsim.controllers.graph import NeighbourGraph, line_of_sight, metric_graph
from herdsim.controllers.negotiation import VirtualCentre
from herdsim.controllers.olfati import OlfatiParams, alpha_acceleration
from herdsim.controllers.shepherding import ShepherdingParams, alignment_weight, pair_force, shepherding_acceleration


def swarm(seed: int, n: int, spread: float) -> tuple[np.ndarray, np.ndarray, VirtualCentre, np.ndarray]:
    """Positions (a cloud, some coincident, some 1e-12 apart, one far away), velocities, a centre, roles."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-spread, spread, (n, 2))
    if n >= 4:
        p[1] = p[0]  # coincident
        p[3] = p[2] + 1e-12  # nearly
        p[-1] = [1e4, 1e4]  # alone: no neighbour
    v = rng.normal(size=(n, 2))
    centre = VirtualCentre(*(rng.normal(size=(n, 2)) for _ in range(3)))
    return p, v, centre, rng.random(n) < 0.5


LAWS = st.builds(ShepherdingParams, repulsion=st.sampled_from(["rho", "as_printed"]),
                 alignment=st.sampled_from(["one_plus_cos", "as_printed"]),
                 max_acceleration=st.sampled_from([None, 0.5, 4.0]), kappa3=st.sampled_from([0.0, 0.45]),
                 r_b=st.sampled_from([0.5, 1.5]))


def permuted(graph: NeighbourGraph, order: np.ndarray) -> NeighbourGraph:
    """``graph`` with robot ``order[k]`` renamed k (edges re-sorted by receiver)."""
    rank = np.argsort(order)
    i, j = rank[graph.i], rank[graph.j]
    edges = np.lexsort((j, i))
    return NeighbourGraph(graph.n, i[edges], j[edges], graph.offset[edges], graph.distance[edges])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([2, 5, 50, 1000]), spread=st.sampled_from([1.0, 6.0, 30.0]),
       law=LAWS, sensed=st.booleans())
def test_shepherding_kernel_equals_the_numpy_law_and_is_permutation_equivariant(seed, n, spread, law, sensed):
    p, v, centre, herding = swarm(seed, n, spread)
    los, _ = line_of_sight(metric_graph(p, law.r_s), law.n_sectors)
    relative = np.random.default_rng(seed).normal(size=(los.i.size, 2)) if sensed else None
    got = shepherding_acceleration(p, v, los, herding, centre, law, relative)
    want = law_numpy.shepherding_acceleration(p, v, los, herding, centre, law, relative)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)
    if law.max_acceleration is not None:
        assert np.all(np.linalg.norm(got, axis=1) <= law.max_acceleration * (1 + 1e-12))
    order = np.random.default_rng(seed + 1).permutation(n)
    moved = VirtualCentre(centre.p_hat[order], centre.v_hat[order], centre.a_hat[order])
    np.testing.assert_allclose(
        shepherding_acceleration(p[order], v[order], permuted(los, order), herding[order], moved, law),
        shepherding_acceleration(p, v, los, herding, centre, law)[order], rtol=1e-10, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([2, 5, 50, 1000]), spread=st.sampled_from([1.0, 6.0, 30.0]),
       law=LAWS, metric=st.booleans())
def test_earlier_law_kernel_equals_the_numpy_law(seed, n, spread, law, metric):
    p, v, _, _ = swarm(seed, n, spread)
    graph = metric_graph(p, law.r_s)
    graph = graph if metric else line_of_sight(graph, law.n_sectors)[0]
    np.testing.assert_allclose(earlier_law_acceleration(graph, v, law),
                               law_numpy.earlier_law_acceleration(graph, v, law), rtol=1e-10, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([2, 5, 50, 1000]), spread=st.sampled_from([2.0, 8.0, 40.0]),
       a=st.sampled_from([2.0, 5.0]), h=st.sampled_from([0.2, 0.5]), d=st.sampled_from([2, 3]))
def test_olfati_kernel_equals_the_numpy_law_and_is_permutation_equivariant(seed, n, spread, a, h, d):
    params = OlfatiParams(a=a, h=h)
    rng = np.random.default_rng(seed)
    p, v = rng.uniform(-spread, spread, (n, d)), rng.normal(size=(n, d))
    if n >= 3:
        p[1] = p[0]
    graph = metric_graph(p, params.r)
    np.testing.assert_allclose(alpha_acceleration(graph, v, params), law_numpy.alpha_acceleration(graph, v, params),
                               rtol=1e-10, atol=1e-10)
    order = rng.permutation(n)
    np.testing.assert_allclose(alpha_acceleration(permuted(graph, order), v[order], params),
                               alpha_acceleration(graph, v, params)[order], rtol=1e-10, atol=1e-10)


@settings(max_examples=30, deadline=None)
@given(law=LAWS, scale=st.sampled_from([1e-12, 1.0, 1e3]))
def test_pair_terms_equal_the_numpy_formulas(law, scale):
    r = scale * np.concatenate([np.linspace(0.0, 12.0, 2001), [2 * law.r_b, law.r_s]])
    np.testing.assert_allclose(pair_force(r, law), law_numpy.pair_force(r, law), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(alignment_weight(r, law), law_numpy.alignment_weight(r, law), rtol=1e-12, atol=1e-12)
    assert np.shape(pair_force(2.0, law)) == ()


def test_the_shepherding_law_refuses_non_planar_inputs():
    p = np.random.default_rng(0).uniform(0.0, 5.0, (6, 3))
    graph = metric_graph(p, 8.4)
    with pytest.raises(ValueError, match=r"planar: positions and velocities must be \(6, 2\)"):
        shepherding_acceleration(p, np.zeros_like(p), graph, None, None, ShepherdingParams())
