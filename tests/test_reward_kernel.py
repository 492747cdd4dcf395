"""The compiled reward terms equal the numpy formulation they replaced (tests/oracles/reward_numpy.py) to
1e-10, on random batches of worlds: dead drones, drones that did not act, terminations, fragmented swarms,
drones without neighbours, one world without a world axis; and they are permutation-equivariant."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import reward_numpy as oracle

from herdsim.controllers.graph import line_of_sight, world_metric_graph
from herdsim.envs.benchmark.tasks import REWARD_TERMS, RewardParams, StepContext, reward_terms
from herdsim.envs.core import without

R_S = 8.4


def _context(rng: np.random.Generator, worlds: int, n: int, spread: float) -> StepContext:
    positions = rng.uniform(-spread, spread, size=(worlds, n, 2))
    alive = rng.random((worlds, n)) > 0.2
    acted = alive | (rng.random((worlds, n)) < 0.2)  # drones that terminated this step acted but are not alive
    graph = without(world_metric_graph(positions, acted, R_S), alive.reshape(-1))
    los, _ = line_of_sight(graph, 6)
    return StepContext(
        positions=positions, velocities=rng.normal(size=(worlds, n, 2)),
        acceleration=rng.normal(scale=3.0, size=(worlds, n, 2)),
        altitude_error=rng.normal(size=(worlds, n)), graph=graph, los=los, acted=acted, alive=alive,
        terminated=acted & ~alive, target=(rng.normal(size=(worlds, 2)), rng.normal(size=(worlds, 2))),
        max_acceleration=4.0,
    )


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), worlds=st.sampled_from([1, 3, 16]), n=st.sampled_from([2, 5, 20, 50]),
       spread=st.sampled_from([3.0, 15.0, 60.0]))
def test_kernel_equals_the_numpy_terms(seed, worlds, n, spread):
    ctx = _context(np.random.default_rng(seed), worlds, n, spread)
    params = RewardParams(separation=2.0, altitude=0.3, drift=0.5)  # every term on
    np.testing.assert_allclose(reward_terms(ctx, params, R_S), oracle.reward_terms(ctx, params, R_S), rtol=0,
                               atol=1e-10)


def test_one_world_without_a_world_axis():
    ctx = _context(np.random.default_rng(4), 1, 30, 12.0)
    flat = StepContext(ctx.positions[0], ctx.velocities[0], ctx.acceleration[0], ctx.altitude_error[0], ctx.graph,
                       ctx.los, ctx.acted[0], ctx.alive[0], ctx.terminated[0], (ctx.target[0][0], ctx.target[1][0]),
                       4.0)
    got = reward_terms(flat, RewardParams(), R_S)
    assert got.shape == (len(REWARD_TERMS), 30)
    np.testing.assert_array_equal(got, reward_terms(ctx, RewardParams(), R_S)[:, 0])
    np.testing.assert_allclose(got, oracle.reward_terms(flat, RewardParams(), R_S), rtol=0, atol=1e-10)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 40))
def test_terms_are_permutation_equivariant(seed, n):
    rng = np.random.default_rng(seed)
    ctx = _context(rng, 2, n, 12.0)
    perm = rng.permutation(n)

    def permuted(x):
        return x[:, perm]

    alive, acted = permuted(ctx.alive), permuted(ctx.acted)
    positions = permuted(ctx.positions)
    graph = without(world_metric_graph(positions, acted, R_S), alive.reshape(-1))
    other = StepContext(positions, permuted(ctx.velocities), permuted(ctx.acceleration), permuted(ctx.altitude_error),
                        graph, line_of_sight(graph, 6)[0], acted, alive, permuted(ctx.terminated), ctx.target, 4.0)
    np.testing.assert_allclose(reward_terms(other, RewardParams(), R_S),
                               reward_terms(ctx, RewardParams(), R_S)[:, :, perm], rtol=0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), worlds=st.sampled_from([1, 4]), n=st.sampled_from([1, 2, 20, 1000]),
       dead=st.sampled_from([0.0, 0.5, 1.0]))
def test_the_aggregation_centre_equals_the_numpy_centroid(seed, worlds, n, dead):
    """``Task.target`` (the compiled live centroid) against numpy, with dead drones, whole dead worlds (the
    initial centroid then) and the core's strided ``(B, n, 3)[..., :2]`` views; one world without a world axis."""
    from herdsim.envs.benchmark.tasks import TASKS, Episode

    rng = np.random.default_rng(seed)
    positions = rng.normal(0.0, 30.0, (worlds, n, 3))[..., :2]
    alive = rng.random((worlds, n)) >= dead
    fallback = rng.normal(0.0, 5.0, (worlds, 2))
    task = TASKS["aggregate"]()
    centre, velocity = task.target(np.zeros(worlds), Episode(None, None, None, fallback, None), positions, alive)
    np.testing.assert_allclose(centre, oracle.live_centroids(positions, alive, fallback), rtol=0, atol=1e-10)
    assert not velocity.any()
    single, _ = task.target(0.0, Episode(None, None, None, fallback[0], None), positions[0], alive[0])
    assert single.shape == (2,)
    np.testing.assert_allclose(single, oracle.live_centroids(positions[0], alive[0], fallback[0]), atol=1e-10)
