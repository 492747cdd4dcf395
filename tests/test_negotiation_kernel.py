"""The compiled negotiation sub-steps equal the numpy protocol matrix they replaced
(tests/oracles/negotiation_numpy.py) to 1e-10, on random swarms with dead robots (isolated nodes), coincident
robots, tracking with random informed sets, batches of worlds, n = 2 and n = 1000; and they are
permutation-equivariant."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import negotiation_numpy as oracle
from test_negotiation import Circle

from herdsim.controllers.base import ReferenceSample
from herdsim.controllers.graph import metric_graph, world_metric_graph
from herdsim.controllers.negotiation import NegotiationParams, Negotiator, VirtualCentre
from herdsim.envs.core import without

R_S = 8.4


class _WorldClockCircle(Circle):
    """The circle sampled at ``(substeps, n)`` times at once (each world on its own clock), as the core's."""

    vectorized = True

    def __call__(self, t):
        sample = super().__call__(np.asarray(t))
        return ReferenceSample(*(np.moveaxis(getattr(sample, field), 0, -1)
                                 for field in ("position", "velocity", "acceleration")))


def _swarm(rng: np.random.Generator, n: int, spread: float, dead: float, coincident: bool):
    """Random positions, estimates near them, a dead fraction (no edges) and optionally two robots on one spot."""
    p = rng.uniform(-spread, spread, size=(n, 2))
    if coincident and n >= 2:
        p[1] = p[0]
    alive = rng.random(n) >= dead
    centre = VirtualCentre(p + rng.normal(size=p.shape), rng.normal(size=p.shape), rng.normal(size=p.shape))
    return p, alive, centre


def _both(centre, graph, params, t, dt, informed=None, reference=None, world_size=None):
    neg = Negotiator(params)
    neg.reset(centre.p_hat, informed=informed, reference=reference)
    neg.centre = centre.copy()
    got = neg.step(graph, t, dt)
    want = oracle.negotiate(centre.copy(), graph, params, t, dt, informed if reference is not None else None,
                            reference, world_size)
    return got, want


def _assert_close(got: VirtualCentre, want: VirtualCentre) -> None:
    for name in ("p_hat", "v_hat", "a_hat"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0, atol=1e-10, err_msg=name)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 80), spread=st.sampled_from([3.0, 12.0, 40.0]),
       dead=st.sampled_from([0.0, 0.3]), coincident=st.booleans(), tracking=st.booleans(),
       substeps=st.integers(1, 12))
def test_kernel_equals_the_numpy_operator(seed, n, spread, dead, coincident, tracking, substeps):
    rng = np.random.default_rng(seed)
    p, alive, centre = _swarm(rng, n, spread, dead, coincident)
    graph = without(metric_graph(p, R_S), alive)
    params = NegotiationParams(substeps=substeps)
    informed = rng.random(n) < 0.3
    informed[0] = True
    reference = Circle() if tracking else None
    got, want = _both(centre, graph, params, 1.3, 0.02, informed, reference)
    _assert_close(got, want)


@pytest.mark.parametrize("tracking", [False, True])
def test_kernel_equals_the_sparse_operator_at_1000_robots(tracking):
    rng = np.random.default_rng(7)
    p, alive, centre = _swarm(rng, 1000, 60.0, 0.1, True)
    graph = without(metric_graph(p, R_S), alive)
    informed = rng.random(1000) < 0.2
    got, want = _both(centre, graph, NegotiationParams(), 0.0, 0.01, informed, Circle() if tracking else None)
    assert graph.n == 1000 and graph.i.size > 5000
    _assert_close(got, want)


@pytest.mark.parametrize("tracking", [False, True])
def test_a_batch_of_worlds_equals_the_per_world_dense_operators(tracking):
    rng = np.random.default_rng(3)
    worlds, n = 5, 20
    positions = rng.uniform(-10.0, 10.0, size=(worlds, n, 2))
    alive = rng.random((worlds, n)) > 0.15
    graph = world_metric_graph(positions, alive, R_S)
    flat = positions.reshape(-1, 2)
    centre = VirtualCentre(flat + rng.normal(size=flat.shape), rng.normal(size=flat.shape), rng.normal(size=flat.shape))
    informed = rng.random(worlds * n) < 0.3
    t = np.repeat(rng.uniform(0.0, 5.0, worlds), n)  # each world on its own clock
    got, want = _both(centre, graph, NegotiationParams(), t, 0.02, informed,
                      _WorldClockCircle() if tracking else None, world_size=n)
    _assert_close(got, want)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 60), tracking=st.booleans())
def test_kernel_is_permutation_equivariant(seed, n, tracking):
    rng = np.random.default_rng(seed)
    p, alive, centre = _swarm(rng, n, 12.0, 0.2, False)
    informed = rng.random(n) < 0.3
    informed[0] = True
    reference = Circle() if tracking else None
    perm = rng.permutation(n)

    def run(order):
        neg = Negotiator()
        neg.reset(p[order], informed=informed[order], reference=reference)
        neg.centre = VirtualCentre(centre.p_hat[order], centre.v_hat[order], centre.a_hat[order])
        return neg.step(without(metric_graph(p[order], R_S), alive[order]), 0.5, 0.02)

    plain, permuted = run(np.arange(n)), run(perm)
    for name in ("p_hat", "v_hat", "a_hat"):
        np.testing.assert_allclose(getattr(permuted, name), getattr(plain, name)[perm], rtol=0, atol=1e-10)


def test_three_dimensional_estimates_take_the_general_kernel_and_equal_the_oracle(rng):
    """Swarms negotiate in the plane (a faster packed loop); estimates of any other width take the general loop."""
    p = rng.uniform(-12.0, 12.0, size=(30, 3))
    centre = VirtualCentre(p + rng.normal(size=p.shape), rng.normal(size=p.shape), rng.normal(size=p.shape))
    got, want = _both(centre, metric_graph(p, R_S), NegotiationParams(), 0.0, 0.02)
    _assert_close(got, want)


@settings(max_examples=30, deadline=None)
@given(degree=st.lists(st.integers(0, 5000), min_size=1, max_size=50), c1=st.floats(1e-3, 1e3),
       alpha1=st.floats(1e-3, 1e3))
def test_velocity_gains_equal_the_numpy_formula(degree, c1, alpha1):
    from herdsim.controllers.negotiation import velocity_gain

    params = NegotiationParams(c1=c1, alpha1=alpha1)
    np.testing.assert_array_equal(velocity_gain(np.array(degree), params), oracle.velocity_gain(np.array(degree),
                                                                                                  params))
