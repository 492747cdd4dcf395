"""Swarm metrics (SPEC §5): known values on hand-made and lattice configurations."""

import math

import numpy as np
import pytest
from conftest import hex_lattice
from oracles import metrics_numpy as oracle
from scipy.spatial import Delaunay
from scipy.spatial.distance import cdist

from herdsim.envs.benchmark import metrics
from herdsim.envs.benchmark.scenarios import annulus, attachment_cloud


def jittered(p: np.ndarray, sigma: float, seed: int) -> np.ndarray:
    return p + sigma * np.random.default_rng(seed).standard_normal(p.shape)


def test_nearest_neighbour_distances_match_brute_force(rng):
    p = rng.uniform(0, 20, (80, 3))
    dense = cdist(p, p) + np.diag(np.full(80, np.inf))
    np.testing.assert_allclose(metrics.nearest_neighbour_distances(p), dense.min(axis=1))


def test_uniformity_is_zero_on_a_triangular_lattice():
    u = metrics.uniformity(hex_lattice(rings=5, spacing=2.5, rotation=0.3))
    assert u.m1 == pytest.approx(0.0, abs=1e-12)
    assert u.std == pytest.approx(0.0, abs=1e-12)
    assert u.cv == pytest.approx(0.0, abs=1e-12)
    assert u.mean == pytest.approx(2.5)


def test_uniformity_hand_computed():
    # nearest neighbours 1, 1, 2: mean 4/3, M1 = (1/3 + 1/3 + 2/3) / 3 = 4/9, std = sqrt(2)/3
    p = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    assert metrics.uniformity_m1(p) == pytest.approx(4 / 9)
    u = metrics.uniformity(p)
    assert u.std == pytest.approx(math.sqrt(2) / 3)
    assert u.cv == pytest.approx((math.sqrt(2) / 3) / (4 / 3))


def test_swarm_radius_hand_computed():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [2.0, 2.0]]) + np.array([5.0, -3.0])
    assert metrics.swarm_radius_m2(square) == pytest.approx(math.sqrt(2))
    line = np.array([[0.0, 0.0, 1.0], [4.0, 0.0, 1.0], [8.0, 0.0, 1.0], [12.0, 0.0, 1.0]])
    assert metrics.swarm_radius_m2(line) == pytest.approx(6.0)  # centroid at x = 6


def test_polarisation():
    assert metrics.polarisation_m3(np.tile([1.5, -0.5], (20, 1))) == pytest.approx(1.0)
    assert metrics.polarisation_m3(np.array([[1.0, 0.0], [-1.0, 0.0]])) == pytest.approx(0.0)
    orthogonal = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert metrics.polarisation_m3(orthogonal) == pytest.approx(1 / math.sqrt(2))
    assert math.isnan(metrics.polarisation_m3(np.zeros((10, 2))))
    assert math.isnan(metrics.polarisation_m3(np.full((10, 2), 0.5e-3 / math.sqrt(2))))  # mean speed 0.5 mm/s
    assert metrics.polarisation_m3(np.full((10, 2), 2e-3)) == pytest.approx(1.0)


def test_components_of_two_far_clusters():
    cluster = hex_lattice(rings=2, spacing=2.0)
    two = np.vstack([cluster, cluster + np.array([100.0, 0.0])])
    assert metrics.n_components(cluster, 8.4) == 1
    assert metrics.n_components(two, 8.4) == 2
    assert metrics.n_components(np.array([[0.0, 0.0], [8.4, 0.0]]), 8.4) == 2  # strict < r_s
    assert metrics.n_components(np.array([[0.0, 0.0], [8.39, 0.0]]), 8.4) == 1


def test_min_distance_and_collision_pairs():
    p = np.array([[0.0, 0.0], [2.0, 0.0], [10.0, 0.0], [10.0, 3.0], [30.0, 0.0]])
    assert metrics.min_pairwise_distance(p) == pytest.approx(2.0)
    np.testing.assert_array_equal(metrics.collision_pairs(p, 3.0), [[0, 1]])  # (2, 3) is exactly 3: not < 3
    np.testing.assert_array_equal(metrics.collision_pairs(p, 3.01), [[0, 1], [2, 3]])
    assert metrics.collision_pairs(p, 1.0).shape == (0, 2)


def test_herding_fraction_and_negotiation_errors():
    assert metrics.herding_fraction(np.array([True, False, False, True])) == 0.5
    assert math.isnan(metrics.herding_fraction(None))
    p_hat = np.array([[1.0, 0.0], [0.0, -2.0], [0.5, 0.5]])
    v_hat = np.array([[0.0, 0.1], [0.0, 0.0], [0.3, 0.4]])
    pos, vel = metrics.negotiation_errors(p_hat, v_hat, np.zeros(2), np.zeros(2))
    assert pos == pytest.approx(2.0)
    assert vel == pytest.approx(0.5)


def test_void_of_a_triangular_lattice_is_one_over_root_three():
    p = hex_lattice(rings=8, spacing=1.7, rotation=0.2)
    assert metrics.largest_void(p) == pytest.approx(1 / math.sqrt(3), rel=1e-9)
    assert metrics.largest_void(hex_lattice(rings=1, spacing=3.0)) == pytest.approx(1 / math.sqrt(3))


def test_void_counts_missing_robots_in_lattice_spacings():
    p = hex_lattice(rings=8, spacing=2.0)
    r = np.linalg.norm(p, axis=1)
    assert metrics.largest_void(p[r > 1e-9]) == pytest.approx(1.0, rel=1e-9)  # one robot missing
    assert metrics.largest_void(p[r > 2.0 + 1e-9]) == pytest.approx(math.sqrt(3), rel=1e-9)  # 7 missing
    assert metrics.largest_void(p[r > 4.0 + 1e-9]) == pytest.approx(math.sqrt(7), rel=1e-9)  # 19 missing
    assert metrics.largest_void(p[r > 6.0]) > 3.0


@pytest.mark.parametrize("seed", range(3))
def test_void_separates_compact_swarms_from_rings(seed):
    compact = jittered(hex_lattice(rings=7, spacing=1.8), 0.1 * 1.8, seed)  # M1 ≈ 0.1 spacing
    assert metrics.largest_void(compact) < 1.2
    ring = annulus(100, 18.0, 28.0, 2.5, np.random.default_rng(seed))  # the case-4 start
    assert metrics.largest_void(ring) > 5.0
    assert metrics.largest_void(ring) > metrics.VOID_THRESHOLD > metrics.largest_void(compact)


def test_void_ignores_shallow_bays_on_a_concave_rim():
    # Irregular attachment clouds (SPEC §8) have concave rims. The naive rule "circumcentre inside
    # the hull" reads their flat rim triangles as voids; circles must lie inside the hull instead.
    naive, kept = [], []
    for seed in range(20):
        p = attachment_cloud(100, 6.0, np.random.default_rng(seed))
        tri = Delaunay(p)
        centre, radius = oracle.circumcircles(tri.points, tri.simplices)
        nn = metrics.nearest_neighbour_distances(p)
        naive.append(radius[tri.find_simplex(centre) >= 0].max() / nn.mean())
        kept.append(metrics.largest_void(p))
    naive, kept = np.array(naive), np.array(kept)
    assert naive.max() > 4.0  # measured 4.91
    assert np.sum(naive > metrics.VOID_THRESHOLD) >= 10  # measured 12 of 20
    assert np.sum(kept > metrics.VOID_THRESHOLD) <= 5  # measured 4 of 20, all below 2.4
    assert kept.max() < 2.5
    assert np.all(kept <= naive + 1e-12)


def test_void_is_nan_when_degenerate_and_uses_xy_only():
    assert math.isnan(metrics.largest_void(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])))
    p = hex_lattice(rings=4, spacing=2.0)
    lifted = np.column_stack([p, np.random.default_rng(0).uniform(19.0, 21.0, len(p))])
    assert metrics.largest_void(lifted) == pytest.approx(1 / math.sqrt(3))


def test_settle_time_of_an_exponential():
    t = np.linspace(0.0, 30.0, 3001)
    x = 10.0 + 5.0 * np.exp(-t / 2.0)
    final = x[-1]
    expected = -2.0 * math.log((0.02 * final - (final - 10.0)) / 5.0)  # 5 e^{-t/2} + 10 - final = 2% final
    assert metrics.settle_time(t, x, 0.02) == pytest.approx(expected, abs=0.011)
    assert metrics.settle_time(t, 5.0 * np.exp(-t / 2.0), 0.1, relative=False) == pytest.approx(
        2 * math.log(50), abs=0.011
    )
    assert metrics.settle_time(t, np.full_like(t, 3.0), 0.01) == 0.0
    assert metrics.settle_time(t, x, 0.02, min_hold=20.0) == pytest.approx(expected, abs=0.011)
    assert math.isnan(metrics.settle_time(t, np.sin(t), 0.05, relative=False, min_hold=2.0))  # never settles
    assert math.isnan(metrics.settle_time(t, x, 0.02, final=12.0))  # never near that value
    with_gaps = x.copy()
    with_gaps[2500] = np.nan  # a NaN sample counts as outside the band
    assert metrics.settle_time(t, with_gaps, 0.02) == pytest.approx(t[2501])


def test_snapshot_keys_and_values_on_a_lattice():
    p = hex_lattice(rings=6, spacing=2.0)
    v = np.tile([0.3, 0.4], (len(p), 1))
    herding = np.linalg.norm(p, axis=1) > 10.0
    snap = metrics.snapshot(p, v, 8.4, herding=herding, p_hat=p * 0 + [0.1, 0.0], v_hat=v * 0,
                            p_ref=np.zeros(2), v_ref=np.zeros(2))
    assert tuple(snap) == metrics.SNAPSHOT_KEYS
    assert all(isinstance(x, float) for x in snap.values())
    assert snap["m1"] == pytest.approx(0.0, abs=1e-12)
    assert snap["mean_nn"] == pytest.approx(2.0)
    assert snap["min_distance"] == pytest.approx(2.0)
    assert snap["m2"] == pytest.approx(12.0)
    assert snap["m3"] == pytest.approx(1.0)
    assert snap["components"] == 1.0
    assert snap["void"] == pytest.approx(1 / math.sqrt(3))
    assert snap["herding_fraction"] == pytest.approx(herding.mean())
    assert snap["negotiation_pos_error"] == pytest.approx(0.1)
    assert snap["negotiation_vel_error"] == 0.0
    bare = metrics.snapshot(p, 0 * v, 8.4, void=False)
    for key in ("m3", "void", "herding_fraction", "negotiation_pos_error", "negotiation_vel_error"):
        assert math.isnan(bare[key])


@pytest.mark.parametrize("d", [2, 3])
def test_snapshot_agrees_with_the_single_metrics(d):
    # fragmented and duplicated layouts exercise both the Delaunay path and the k-d tree fallback
    rng = np.random.default_rng(d)
    for trial in range(6):
        p = rng.uniform(0.0, 40.0 + 20.0 * trial, (60, d))
        if trial == 5:
            p[7] = p[3]  # coincident robots
        v = rng.standard_normal((60, d))
        for void in (True, False):
            snap = metrics.snapshot(p, v, 8.4, void=void)
            nn = metrics.nearest_neighbour_distances(p)
            assert snap["components"] == metrics.n_components(p, 8.4)
            assert snap["min_distance"] == pytest.approx(nn.min(), abs=1e-12)
            assert snap["mean_nn"] == pytest.approx(nn.mean())
            assert snap["m1"] == pytest.approx(metrics.uniformity_m1(p))
            assert snap["m2"] == pytest.approx(metrics.swarm_radius_m2(p))
            if void:
                assert snap["void"] == pytest.approx(metrics.largest_void(p))


def test_components_match_scipy_on_the_pairs(rng):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    for n, spread, d in [(1, 1.0, 2), (5, 40.0, 2), (50, 60.0, 2), (200, 150.0, 3), (1000, 400.0, 2)]:
        p = rng.uniform(0.0, spread, (n, d))
        gap = np.linalg.norm(p[:, None] - p[None], axis=-1)
        i, j = np.nonzero((gap < 8.4) & ~np.eye(n, dtype=bool))
        expected = connected_components(coo_matrix((np.ones(i.size), (i, j)), shape=(n, n)), directed=False)[0]
        assert metrics.n_components(p, 8.4) == expected
    chain = np.column_stack([np.arange(1000) * 8.0, np.zeros(1000)])  # one long chain of 1000 (cells of the grid)
    assert metrics.n_components(chain, 8.4) == 1
    assert metrics.n_components(chain, 8.0) == 1000  # strict < r_s


def test_snapshot_does_not_modify_its_inputs():
    p = attachment_cloud(50, 6.0, np.random.default_rng(0))
    v = np.ones_like(p)
    p0, v0 = p.copy(), v.copy()
    metrics.snapshot(p, v, 8.4)
    np.testing.assert_array_equal(p, p0)
    np.testing.assert_array_equal(v, v0)


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match=r"\(n, d\)"):
        metrics.nearest_neighbour_distances(np.zeros(5))
    with pytest.raises(ValueError, match="n >= 2"):
        metrics.snapshot(np.zeros((1, 2)), np.zeros((1, 2)), 8.4)
    for r_s in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="sensing range must be a positive distance"):
            metrics.snapshot(np.eye(3)[:, :2], np.zeros((3, 2)), r_s)
    with pytest.raises(ValueError, match="equal-length"):
        metrics.settle_time(np.arange(3.0), np.arange(4.0), 0.1)
