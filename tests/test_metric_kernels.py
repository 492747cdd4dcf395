"""The compiled metrics (nearest neighbours, components, the void, M1, M2, M3, the negotiation errors) equal
the numpy/scipy formulation they replaced (tests/oracles/metrics_numpy.py) to 1e-10 on random layouts: spread
and fragmented swarms, coincident robots, robots on a line, tight clusters far apart, n = 1 to 1000, 2-D and
3-D; and they are permutation-equivariant (the distances) or invariant (the counts and the void)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import metrics_numpy as oracle

from herdsim.envs.benchmark import metrics

R_S = 8.4
KINDS = ("uniform", "fragmented", "coincident", "line", "clusters")


def _layout(rng: np.random.Generator, kind: str, n: int, d: int) -> np.ndarray:
    """``(n, d)`` positions of one kind (metres)."""
    side = 2.5 * math.sqrt(n)
    if kind == "uniform":
        return rng.uniform(0.0, side, (n, d))
    if kind == "fragmented":  # sparse: many robots without a neighbour within r_s
        return rng.uniform(0.0, 10.0 * side, (n, d))
    if kind == "coincident":  # robots sharing a position (nearest distance 0), on a coarse lattice
        return np.round(rng.uniform(0.0, side, (n, d)) / 3.0) * 3.0
    if kind == "line":  # collinear in x, y: no triangulation
        p = np.zeros((n, d))
        p[:, 0] = rng.uniform(0.0, 10.0 * n, n)
        return p
    centres = rng.uniform(-1e4, 1e4, (3, d))  # tight clusters kilometres apart
    return centres[rng.integers(0, 3, n)] + rng.normal(scale=2.0, size=(n, d))


@settings(max_examples=120, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(KINDS), n=st.sampled_from([2, 3, 7, 50, 300, 1000]),
       d=st.sampled_from([2, 3]))
def test_kernels_equal_the_numpy_metrics(seed, kind, n, d):
    p = _layout(np.random.default_rng(seed), kind, n, d)
    np.testing.assert_allclose(metrics.nearest_neighbour_distances(p), oracle.nearest_neighbour_distances(p),
                               rtol=0, atol=1e-10)
    assert metrics.n_components(p, R_S) == oracle.n_components(p, R_S)
    got, expected = metrics.largest_void(p), oracle.largest_void(p)
    assert (math.isnan(got) and math.isnan(expected)) or abs(got - expected) <= 1e-10


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(KINDS), n=st.sampled_from([1, 2, 50, 1000]),
       d=st.sampled_from([2, 3]), speed=st.sampled_from([0.0, 1e-4, 1.0]))
def test_scalar_kernels_equal_numpy(seed, kind, n, d, speed):
    rng = np.random.default_rng(seed)
    p = _layout(rng, kind, n, d)
    v = speed * rng.normal(size=(n, d))
    values = rng.uniform(0.0, 5.0, n)
    u = metrics.uniformity_from_distances(values)
    np.testing.assert_allclose((u.mean, u.std, u.m1), oracle.spread(values), rtol=0, atol=1e-10)
    assert abs(metrics.swarm_radius_m2(p) - oracle.swarm_radius_m2(p)) <= 1e-10 * max(1.0, np.abs(p).max())
    got, expected = metrics.polarisation_m3(v), oracle.polarisation_m3(v)
    assert (math.isnan(got) and math.isnan(expected)) or abs(got - expected) <= 1e-10
    ref = rng.normal(size=d)
    for against in (ref, p + 0.5):  # one reference, and one per robot
        assert abs(metrics.negotiation_errors(p, p, against, against)[0] - oracle.max_deviation(p, against)) <= (
            1e-10 * max(1.0, np.abs(p).max()))


def test_scalars_propagate_nan_as_numpy_does():
    p = np.array([[0.0, 0.0], [np.nan, 1.0], [3.0, 4.0]])
    assert math.isnan(metrics.swarm_radius_m2(p)) and math.isnan(oracle.swarm_radius_m2(p))
    assert math.isnan(metrics.negotiation_errors(p, p, np.zeros(2), np.zeros(2))[0])
    assert math.isnan(metrics.polarisation_m3(p))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(KINDS), n=st.integers(2, 120))
def test_metrics_are_permutation_equivariant(seed, kind, n):
    rng = np.random.default_rng(seed)
    p = _layout(rng, kind, n, 2)
    perm = rng.permutation(n)
    np.testing.assert_array_equal(metrics.nearest_neighbour_distances(p[perm]),
                                  metrics.nearest_neighbour_distances(p)[perm])
    assert metrics.n_components(p[perm], R_S) == metrics.n_components(p, R_S)
    got, expected = metrics.largest_void(p[perm]), metrics.largest_void(p)
    assert (math.isnan(got) and math.isnan(expected)) or abs(got - expected) <= 1e-10


def test_non_finite_positions_have_no_nearest_distance():
    p = np.array([[0.0, 0.0], [3.0, 4.0], [np.nan, 1.0], [6.0, 8.0]])
    nn = metrics.nearest_neighbour_distances(p)
    assert math.isnan(nn[2])
    np.testing.assert_allclose(nn[[0, 1, 3]], [5.0, 5.0, 5.0])
