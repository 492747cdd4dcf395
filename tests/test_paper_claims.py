"""The paper's numerical claims (§5.2, Figs. 3–4) on the reconstructed scenarios (SPEC §8).

Each test runs the point-mass backend and asserts the numbers the paper's figures show qualitatively.
"""

import numpy as np
import pytest

from herdsim.controllers.registry import make_controller
from herdsim.envs.benchmark.metrics import VOID_THRESHOLD
from herdsim.envs.benchmark.scenarios import make_scenario
from herdsim.envs.study import simulate


def run(case, method, seed=0, seconds=None, record_every=50):
    scenario = make_scenario(case, seed=seed)
    return simulate(scenario, make_controller(method), duration=seconds, record_every=record_every)


@pytest.mark.parametrize("case", ["case1", "case2", "case3", "case4"])
def test_shepherding_forms_one_integrated_uniform_stable_swarm(case):
    traj = run(case, "shepherding", seconds=60.0)
    m = traj.metrics
    last = traj.times >= traj.times[-1] - 10.0
    assert np.all(m["components"][last] == 1)  # integrated: no fragmentation
    assert m["void"][-1] < VOID_THRESHOLD  # no void
    assert m["m1"][-1] < 0.12  # uniform: nearest-neighbour distances within ~0.1 m of their mean
    assert np.ptp(m["m2"][last]) < 0.1 * m["m2"][-1]  # stable: the radius has settled
    assert m["min_distance"][-1] > 1.0  # compact but no overlap of robots


@pytest.mark.parametrize("case", ["case2", "case3"])
def test_olfati_algorithm_1_fragments_for_large_swarms(case):
    traj = run(case, "olfati", seconds=30.0)
    assert traj.metrics["components"][-1] >= 5


def test_earlier_law_fragments_from_the_sparse_start_where_shepherding_does_not():
    """The README's rate, over every seed it names: the reconstructed [11] ends case 2 (100 s) in two or more
    groups in 3 of seeds 0–5, seed 0 (its figure) intact; shepherding (60 s) ends in one group on all six.
    (Measured further: 7 of seeds 0–11 fragment, shepherding none.)"""
    seeds = range(6)
    earlier = [run("case2", "earlier_law", seed=seed).metrics["components"][-1] for seed in seeds]
    shepherd = [run("case2", "shepherding", seed=seed, seconds=60.0).metrics["components"][-1] for seed in seeds]
    fragmented = [seed for seed, groups in zip(seeds, earlier, strict=True) if groups >= 2]
    assert len(fragmented) == 3 and 0 not in fragmented, earlier
    assert shepherd == [1] * len(seeds), shepherd


def test_earlier_law_keeps_a_void_in_the_annulus_and_shepherding_closes_it():
    earlier = run("case4", "earlier_law", seconds=60.0)
    shepherd = run("case4", "shepherding", seconds=60.0)
    assert earlier.metrics["void"][-1] > VOID_THRESHOLD
    assert shepherd.metrics["void"][-1] < VOID_THRESHOLD
    assert shepherd.metrics["m2"][-1] < 0.7 * earlier.metrics["m2"][-1]  # and the swarm is tighter


def test_theorem_1_in_closed_loop_estimates_reach_consensus_near_the_initial_mean():
    traj = run("case3", "shepherding", seconds=30.0)
    p_hat = traj.p_hat[-1]
    assert np.ptp(p_hat, axis=0).max() < 1e-3
    assert traj.metrics["negotiation_pos_error"][-1] < 0.2
    assert traj.metrics["negotiation_vel_error"][-1] < 1e-3


def test_theorem_2_in_closed_loop_estimates_track_the_moving_reference():
    traj = run("track", "shepherding", seconds=40.0, record_every=10)
    after = traj.times >= 20.0
    assert traj.metrics["negotiation_pos_error"][after].max() < 0.1
    assert traj.metrics["components"][after].max() == 1
    assert traj.metrics["m3"][traj.times >= 30.0].min() > 0.95  # the swarm moves as one


def test_same_seed_same_trajectory_different_seed_differs():
    a = run("case1", "shepherding", seed=3, seconds=5.0)
    b = run("case1", "shepherding", seed=3, seconds=5.0)
    c = run("case1", "shepherding", seed=4, seconds=5.0)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.allclose(a.positions[0], c.positions[0])
